"""RL Zoo trains on the swq-gym ids with the shipped hyperparameters (swq_gym/hyperparams)."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

# found, not imported: importing rl_zoo3 runs rl_zoo3.gym_patches, which replaces Gymnasium's
# TimeLimit in this process (every later gym.make then adds info["TimeLimit.truncated"], and
# tests/test_fidelity.py's env traces gain keys); the training runs in a subprocess anyway
pytestmark = pytest.mark.skipif(importlib.util.find_spec("rl_zoo3") is None,
                                reason="rl_zoo3 is not installed")

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "swq_gym" / "hyperparams" / "ppo.yml"


@pytest.mark.slow  # trains in a subprocess; fast: the ids' hyperparameters (below), SB3 training
@pytest.mark.parametrize("env_id", ["SwqDoS-Strategy1-v0", "SwqDoSDefender-Strategy1-v0"])
def test_rl_zoo_trains(env_id, tmp_path):
    env = {**os.environ, "MPLBACKEND": "Agg"}
    r = subprocess.run(
        [sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", env_id,
         "--gym-packages", "swq_gym", "--conf-file", str(CONF), "-n", "512",
         "--eval-freq", "-1", "-f", str(tmp_path), "--hyperparams", "n_envs:2",
         "n_steps:64", "--seed", "0"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    assert list((tmp_path / "ppo").glob(f"{env_id}_*/{env_id}.zip")), r.stdout[-2000:]


def test_every_id_has_tuned_hyperparameters():
    from swq_gym.envs.registration import ATTACKER_IDS, DEFENDER_IDS
    from swq_gym.experiments.train import tuned_ppo
    from swq_gym.strategies import BUILTIN

    # the built-in strategies' ids (a plug-in loaded by another test has no tuned entry)
    for eid in [*(ATTACKER_IDS[s] for s in BUILTIN), *(DEFENDER_IDS[s] for s in BUILTIN)]:
        hp = tuned_ppo(eid)
        assert {"n_steps", "learning_rate", "gamma"} <= set(hp), eid
