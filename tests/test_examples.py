"""Every script in examples/ runs (short mode) and prints what it promises."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))
EXPECT = {
    "attack_a_strategy.py": "search attacker played",
    "custom_system.py": "attacker env on the custom system: 50 steps",
    "train_and_evaluate_attacker.py": "claims (intervals separate)",
    "train_defender.py": "trained:",
    "two_player_game.py": "returns (zero-sum)",
}


def test_every_example_is_listed():
    assert {p.name for p in EXAMPLES} == set(EXPECT) and TRAINING <= set(EXPECT)


#: Examples that train: slow (make test-slow); the training and evaluation they call are
#: tested fast in tests/test_experiments.py (train, resume, evaluate a trained model).
TRAINING = {"train_and_evaluate_attacker.py", "train_defender.py"}


@pytest.mark.parametrize("path", [
    pytest.param(p, id=p.name, marks=[pytest.mark.slow] if p.name in TRAINING else [])
    for p in EXAMPLES])
def test_example_runs(path):
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONPATH": str(ROOT)}
    r = subprocess.run([sys.executable, str(path), "--quick"], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert EXPECT[path.name] in r.stdout, r.stdout[-2000:]


def test_the_system_template_loads():
    from swq_gym.model import SwitchedSystem

    s = SwitchedSystem.load(ROOT / "examples" / "system_template.json")
    assert s.n_modes == 2 and s.n_x == 2 and s.tau_s == 0.1
