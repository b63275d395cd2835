"""docs/yardstick.md is rendered from its committed results (docs/yardstick/results.json) and
says what they say: the yardstick beaten on no seed."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _study():
    spec = importlib.util.spec_from_file_location("yardstick_study",
                                                  ROOT / "scripts" / "yardstick_study.py")
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_page_matches_its_results() -> None:
    res = json.loads((ROOT / "docs" / "yardstick" / "results.json").read_text())
    assert _study().render(res) == (ROOT / "docs" / "yardstick.md").read_text(), (
        "docs/yardstick.md is stale: python scripts/yardstick_study.py --render-only")


def test_nothing_beat_the_yardstick_on_any_seed() -> None:
    res = json.loads((ROOT / "docs" / "yardstick" / "results.json").read_text())
    assert len(res["ids"]) == 6 and all(len(rows) >= 12 for rows in res["ids"].values())
    for strat, rows in res["ids"].items():
        for r in rows:
            assert not r["beaten_by"], (strat, r["seed"], r["beaten_by"])
            assert r["search"] >= r["beam=256"] and r["search"] >= r["old"]
