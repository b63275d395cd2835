"""scripts/defender_study.py: the quick run writes the doc's sections from the stored model, and
the committed doc's claims are the ones its committed results support."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "defender.md"
RESULTS = ROOT / "docs" / "defender" / "results.json"


@pytest.mark.slow  # about a minute: every defender against every scripted attacker, 3-4 episodes
def test_quick_run_writes_the_doc(tmp_path: Path) -> None:
    out = subprocess.run([sys.executable, str(ROOT / "scripts" / "defender_study.py"), "--quick",
                          "--out", str(tmp_path)], capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-2000:]
    doc = (tmp_path / "defender.md").read_text()
    for section in ("## The task", "## Which attacker is strongest", "## A trained defender"):
        assert section in doc
    res = json.loads((tmp_path / "defender" / "results.json").read_text())
    assert "trained" in res["main"]["rows"] and res["main"]["episodes"] == 4


def test_committed_claims_follow_from_the_committed_results() -> None:
    """Each "beats" line of docs/defender.md is backed by a paired interval above 0 in
    docs/defender/results.json, and each interval-above-0 is claimed (nothing hand-edited)."""
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import defender_study as ds
    finally:
        sys.path.pop(0)
    res = json.loads(RESULTS.read_text())
    lines = ds.claims(res["main"], res["trained_label"])
    doc = DOC.read_text()
    for line in lines:
        assert line in doc
    beats = [n for n in ds.SCRIPTED if f"beats **{n}**" in doc]
    for n in ds.SCRIPTED:
        d = ds.negate(res["main"]["rows"][n]["return_vs_first"])
        assert (n in beats) == (d["low"] > 0), n
