"""scripts/baselines.py and docs/baselines.md: the committed page is what the committed results
JSON renders to (not stale, nothing hand-edited), its analysis is what the stored per-seed
damages give, and its statistics behave (no training here: fast)."""

from __future__ import annotations

import json
import math
import struct
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy import stats

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "baselines.md"
RESULTS = ROOT / "docs" / "baselines" / "results.json"

sys.path.insert(0, str(ROOT / "scripts"))
try:
    import baselines as bl
finally:
    sys.path.pop(0)


@pytest.fixture(scope="module")
def res() -> dict[str, Any]:
    return json.loads(RESULTS.read_text())


def test_page_is_not_stale(res: dict[str, Any]) -> None:
    """Regenerate: `python scripts/baselines.py --render` (or rerun the study)."""
    assert DOC.read_text() == bl.render(res) + "\n"


def test_analysis_follows_from_the_per_seed_damages(res: dict[str, Any]) -> None:
    from swq_gym.experiments._common import jsonable

    assert jsonable(bl.analyse(res)) == res["analysis"]


def test_page_covers_every_id_attacker_and_budget(res: dict[str, Any]) -> None:
    doc = DOC.read_text()
    assert set(res["ids"]) == set(bl.IDS)
    for eid in bl.IDS.values():
        assert eid in doc
    for n in bl.SCRIPTED:
        assert f"| {n} |" in doc
        for s in res["ids"]:
            assert n in res["per_id"][s]["rows"]
    for s in res["ids"]:  # every cell's compute was measured (compare_attackers' compute)
        for n, row in res["per_id"][s]["rows"].items():
            assert row["compute"]["wall_s"] > 0 and row["compute"]["cpu_s"] > 0, (s, n)
    for key, t in res["train"].items():  # SB3 ends a run on a whole rollout
        budget = int(key.split("_")[-2])
        assert budget in res["budgets"] and budget <= t["num_timesteps"] < budget + 8192, key
        assert t["wall_s"] > 0 and t["cpu_s"] > 0
    for b in res["budgets"]:
        assert f"| MaskablePPO {b} steps |" in doc
    assert len(res["budgets"]) == 3 and res["train_seeds"] == 3
    png = ROOT / "docs" / res["figure"]
    assert f"]({res['figure']})" in doc
    head = png.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    w, h = struct.unpack(">II", head[16:24])
    assert w > 100 and h > 100


def test_yardstick_is_one_and_nothing_exceeds_it(res: dict[str, Any]) -> None:
    """The search row is the unit of every fraction and, seeded with every other schedule,
    no attacker does more damage on any seed."""
    for s, r in res["per_id"].items():
        rows = r["rows"]
        assert rows["search"]["fraction"]["value"] == pytest.approx(1.0), s
        yard = rows["search"]["per_seed_damage"]
        for n, row in rows.items():
            assert all(x <= y + 1e-9 for x, y in zip(row["per_seed_damage"], yard)), (s, n)


def test_separation_words_follow_the_intervals(res: dict[str, Any]) -> None:
    """"above" / "below" only where the pooled interval and the best scripted attacker's
    separate (stats.separated recomputed from the stored intervals)."""
    from swq_gym.experiments.stats import separated

    doc = DOC.read_text()
    for s, per in res["analysis"]["trained"].items():
        rows = res["per_id"][s]["rows"]
        for b, cell in per.items():
            best = max(bl.SCRIPTED, key=lambda n: bl._num(rows[n]["fraction"]["value"]))
            sep = separated(bl._as_mean(cell["fraction_pooled"]),
                            bl._as_mean(rows[best]["fraction"]))
            word = {1: "above", -1: "below", 0: "not separated from"}[sep]
            assert f"- {s}, {b} steps: the pooled fraction" in doc
            assert f"is **{word}** the best scripted attacker's (`{best}`" in doc


def test_iqm_is_rliables_with_a_stratified_interval() -> None:
    rng = np.random.default_rng(0)
    tasks = [rng.normal(0.5, 0.1, 12).tolist(), rng.normal(0.8, 0.1, 12).tolist()]
    d = bl.iqm_ci(tasks)
    assert d["iqm"] == pytest.approx(stats.trim_mean(np.concatenate(tasks), 0.25))
    assert d["low"] < d["iqm"] < d["high"] and d["n"] == 24 and d["tasks"] == 2


def test_iqm_gives_no_interval_from_identical_scores() -> None:
    d = bl.iqm_ci([[0.5] * 12, [0.2, 0.3, 0.4] * 4])
    assert d["iqm"] == pytest.approx(stats.trim_mean([0.5] * 12 + [0.2, 0.3, 0.4] * 4, 0.25))
    assert math.isnan(d["low"]) and "not enough episodes" in d["reason"]


def test_per_seed_fractions_leave_out_seeds_without_excess() -> None:
    rows = {"none": {"per_seed_damage": [0.0, 0.0, 1.0]},
            "search": {"per_seed_damage": [2.0, 1.0, 1.0]},
            "a": {"per_seed_damage": [1.0, 1.0, 0.5]}}
    assert bl.per_seed_fractions(rows, "a") == ([0.5, 1.0], 1)


@pytest.mark.parametrize("args, message", [
    (["--budgets", "0,16"], "--budgets: positive integers"),
    (["--budgets", "4k"], "--budgets: a comma list of integers"),
    (["--ids", "S9"], "--ids: unknown strategy"),
    (["--train-ids", "S2", "--ids", "S1"], "are not among --ids"),
    (["--episodes", "0"], "--episodes must be >= 1"),
    (["--curve-id", "S7"], "--curve-id: unknown strategy"),
    (["--bogus"], "unrecognized arguments"),
])
def test_bad_arguments(args: list[str], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        bl.parse(args)
    assert message in str(e.value) + capsys.readouterr().err
