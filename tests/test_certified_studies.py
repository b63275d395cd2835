"""Certified regions in the studies: the design tool's region on a sweep grid, sweeps of a preset
at a designed setting with its constants file, and the demo's certified finding."""

from __future__ import annotations

import numpy as np
import pytest

from swq_gym import systems
from swq_gym.analysis.design import certified_grid, design, write_constants
from swq_gym.errors import OptionError
from swq_gym.experiments.demo import _certified_finding
from swq_gym.experiments.sweep import _budget_params, base_setting, sweep


def test_certified_grid_matches_pointwise_design() -> None:
    """S1-cor (laws free of decay constants): each cell equals design's verdict there."""
    tD = [0.5, 3.0, 40.0]
    T = [1.2, 2.0, 40.0]
    mask = certified_grid("A", "S1-cor", tD, T, N=3, tau_d=40.0)
    for i, t in enumerate(T):
        for j, d in enumerate(tD):
            assert mask[i, j] == design("A", "S1-cor", N=3, tau_d=40.0, tau_D=d, T=t).certified
    assert mask.any() and not mask.all()
    # a larger T never loses a certificate (the bisection's assumption, checked here)
    assert np.all(mask[1:] >= mask[:-1])


def test_certified_grid_fixed_constants_for_laws_that_read_them(tmp_path) -> None:
    s = systems.get("C")
    d = design(s, "S3", N=45, tau_d=20.0)
    assert d.certified
    path = str(write_constants(d, tmp_path / "c.json", s))
    from swq_gym.analysis.conditions import check

    mask = certified_grid(s, "S3", [5.0, 20.0], [3.0, 20.0], constants=path, N=45, tau_d=20.0)
    for i, t in enumerate([3.0, 20.0]):
        for j, dd in enumerate([5.0, 20.0]):
            assert mask[i, j] == check(s, "S3", constants=path, N=45, tau_d=20.0, tau_D=dd,
                                       T=t).passed
    assert mask[1, 1]
    with pytest.raises(OptionError, match="intermittent"):
        certified_grid("B", "S4-TT", [1.0], [2.0])


def test_preset_sweep_at_a_designed_setting(tmp_path) -> None:
    """`sweep --system B --N 5 --constants FILE`: the rows run at N = 5, the strategy reads the
    file, and the certified region drawn is the file's."""
    s = systems.get("B")
    d = design(s, "S3", N=5)
    assert d.certified
    path = str(write_constants(d, tmp_path / "c.json", s))
    base = {"N": 5, "constants": path, "t_end": 2.0}
    sysm, st, t_end = base_setting("S3", "B", base)
    assert sysm.name == "B" and st["N"] == 5 and t_end == 2.0 and st["constants"] == path
    res = sweep("tauD-T", ["S3"], ["none"], seeds=1, size=2, workers=1, system="B", base=base)
    assert {r["N"] for r in res["rows"]} == {5}
    share = res["summary"]["strategies"]["S3"]["certified_share"]
    assert share is not None and share > 0


def test_grid_budget_wins_over_the_paper_intermittent_one() -> None:
    """B/S3's paper budget is intermittent; a (tau_D, T) grid point replaces it."""
    st = {"n_min": 10, "n_max": 4}
    assert _budget_params("S3", st, 2.0, 3.0) == {"tau_D": 2.0, "T": 3.0}
    assert _budget_params("S3", st, None, None) == {"n_min": 10, "n_max": 4}
    assert _budget_params("S4-TT", st, 2.0, 3.0) == {"n_min": 10, "n_max": 4}


def test_certified_finding_text() -> None:
    fake = {"B": {"design": {"strategy": "S3", "N": 5, "tau_d": 2.0, "t_end": 20.0},
                  "summary": {"certified_share": 0.5, "n_certified_but_unstable": 0,
                              "certified_but_unstable": [],
                              "stable_share_by_attacker": {"none": 1.0}}, "runs": 12},
            "A": {"design": {"strategy": None, "why": "S1: blocked"}}}
    txt = "\n".join(_certified_finding(fake))
    assert "certified share of the grid 50%" in txt and "**0** of 12" in txt
    assert "no strategy certifies" in txt and "S1: blocked" in txt


def test_a_sweep_run_at_the_range_floor_is_judged_at_the_stop() -> None:
    """Example A, S1-cor at the studies' dwell: the range falls below the smallest double after
    about 35 s; the run stops there (loop.FLOOR_STOP) and is judged at the stop, not as a
    divergence."""
    from swq_gym.experiments.sweep import run_task

    row = run_task({"strategy": "S1-cor", "attacker": "none", "seed": 0, "i": 0, "j": 0,
                    "tau_D": 40.0, "T": 40.0, "system": "A",
                    "base": {"N": 3, "tau_d": 34.6, "t_end": 40.0}})
    assert row["stopped_at_floor"] and not row["stopped"]
    assert row["periods"] < 800 and row["stabilised"]


def test_batched_sweep_keeps_the_whole_history() -> None:
    """A long DoS makes S1-cor's decoder rebuild from hundreds of periods back (Case 8): the
    batched sweep keeps the whole horizon, so its rows equal the reference's (before, its
    256-period ring stopped such rows as 'decoder history exhausted' in the demo's sweep)."""
    from swq_gym.experiments.sweep import make_tasks, run_batch, run_task

    base = {"N": 3, "tau_d": 34.6, "t_end": 103.8}
    tasks = make_tasks("tauD-T", ["S1-cor"], ["max-duration-first"], 2, 5, "A", base)
    # the rows the 256-period ring stopped, batched on their own (a row does not depend on the
    # batch around it; all 50 rows batched took 28 s, these three 0.5 s)
    long = [tasks[i] for i in (6, 10, 12)]
    assert all(t["base"]["t_end"] == 103.8 for t in long)  # the horizon (the history) of all 50
    for row, task in zip(run_batch(long), long):
        assert row == run_task(task)
        assert not row["stopped"]


def test_batched_sweep_rows_read_the_constants_file(tmp_path) -> None:
    """With ``constants`` in the base, the batched sweep's laws read the file as run_task's
    do (one helper gives both their strategy options): the rows are equal."""
    from swq_gym.experiments.sweep import make_tasks, run_batch, run_task

    s = systems.get("B")
    d = design(s, "S3", N=5)
    path = str(write_constants(d, tmp_path / "c.json", s))
    base = {"N": 5, "constants": path, "t_end": 3.0}
    tasks = make_tasks("tauD-T", ["S3"], ["random", "max-duration-first"], 1, 2, system="B",
                       base=base)
    assert run_batch(tasks) == [run_task(t) for t in tasks]
