"""The exhaustive attacker against an independent enumeration: every 0/1 mask of the window,
kept if the whole-schedule budget check (Budget.check, every window) admits it, simulated by the
reference simulator (swq_gym.simulate) and scored from its trace."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

from swq_gym.adversary.attack import AttackSetting, trace_objectives, worst_case
from swq_gym.adversary.exhaustive import exhaustive
from swq_gym.adversary.rollout import fresh_rows, periods_of
from swq_gym.engines import ReferenceRows
from swq_gym.engines.batch import BatchLoop
from swq_gym.errors import BudgetViolation, OptionError
from swq_gym.timing import (
    CombinedBudget,
    DoSSchedule,
    FrequencyDurationBudget,
    IntermittentBudget,
    MaxLengthBudget,
    SwitchingSignal,
)

START, H = 4, 8


def _switch(tau: float, k: int, offset: float, mode: int = 1) -> SwitchingSignal:
    return SwitchingSignal(0, np.array([(k + offset) * tau]), np.array([mode]))


FD = FrequencyDurationBudget(tau_D=1.2, T=1.5, n0=2.0, kappa=0.5)
CASES = {
    "A-S1": ("A", "S1", 3, {}, 0.4, FD),
    "A-S1-cor": ("A", "S1-cor", 3, {}, 0.0, FD),
    "A-S2": ("A", "S2", 125, {"n_max": 3},
             0.4, CombinedBudget((FrequencyDurationBudget(6.0, 12.0, 2.0, 0.5),
                                  MaxLengthBudget(3)))),
    "A-S3": ("A", "S3", 175, {}, 0.4, FD),
    "B-S3": ("B", "S3", 3, {}, 0.4, IntermittentBudget(1, 3, initial_sleep=False)),
    "B-S4-TT": ("B", "S4-TT", 3, {"n_min": 1, "n_max": 3, "tau_d": 2.0}, 0.0,
                IntermittentBudget(1, 3, initial_sleep=False)),
    "B-S4-ET": ("B", "S4-ET", 3, {"n_min": 1, "n_max": 3, "tau_d": 2.0}, 0.0,
                IntermittentBudget(1, 3, initial_sleep=False)),
    "C-S1": ("C", "S1", 3, {}, 0.4, FD),
    "C-S2": ("C", "S2", 105, {}, 0.4, FD),
    "C-S3": ("C", "S3", 155, {}, 0.4, FD),
}


def _setting(name: str) -> AttackSetting:
    system, strategy, N, opts, offset, budget = CASES[name]
    s = AttackSetting.make(system, strategy, N, None, budget, options=opts)
    sw = _switch(s.tau_s, START + 3, offset)
    return AttackSetting.make(system, strategy, N, sw, budget, options=opts)


def _enumerate(s: AttackSetting, objective: str) -> tuple[list[int], float, int]:
    """Best mask, its value and the number of admissible masks, by brute force: the largest
    objective, ties to the largest growth, then to fewer jams, then to the first mask of
    ``itertools.product`` (exhaustive.rank)."""
    best: tuple[list[int], tuple[float, float, int]] | None = None
    count = 0
    t_end = (START + H) * s.tau_s
    for bits in itertools.product((0, 1), repeat=H):
        full = np.zeros(START + H, dtype=bool)
        full[START:] = bits
        if s.budget is not None and not s.budget.check(
                DoSSchedule.from_mask(full, s.tau_s), t_end, s.tau_s).ok:
            continue
        count += 1
        obj = trace_objectives(s.replay(full), START, H)
        key = (obj[objective], obj["growth"], -sum(bits))
        if best is None or key > best[1]:
            best = (list(bits), key)
    assert best is not None
    return best[0], best[1][0], count


@pytest.mark.parametrize("name", sorted(CASES))
def test_exhaustive_equals_enumeration(name: str) -> None:
    s = _setting(name)
    res, tr = worst_case(s, H, start=START)
    jam, value, count = _enumerate(s, "growth")
    assert res.schedules_evaluated == count
    assert res.jam == jam
    assert res.value == value  # bit for bit: the batched rows are the reference loop
    assert res.extras["replayed"]["growth"] == res.value
    assert tr.n_steps == START + H


@pytest.mark.parametrize("name", ["A-S1", "B-S4-TT", "C-S3"])
@pytest.mark.parametrize("objective", ["margin", "desync"])
def test_exhaustive_other_objectives(name: str, objective: str) -> None:
    s = _setting(name)
    res, _ = worst_case(s, H, start=START, objective=objective)
    _, value, count = _enumerate(s, objective)
    assert res.schedules_evaluated == count
    assert res.value == pytest.approx(value, rel=1e-12, abs=1e-12)
    assert res.extras["replayed"][objective] == pytest.approx(res.value, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("name", ["A-S1", "A-S2", "B-S3", "B-S4-TT", "B-S4-ET"])
def test_batch_and_loop_engines_agree(name: str) -> None:
    s = _setting(name)
    a, _ = worst_case(s, H, start=START, engine="batched")
    b, _ = worst_case(s, H, start=START, engine="reference")
    assert a.extras["engine"] == "batched" and b.extras["engine"] == "reference"
    assert (a.jam, a.value, a.schedules_evaluated) == (b.jam, b.value, b.schedules_evaluated)


def test_no_budget_enumerates_every_mask() -> None:
    s = AttackSetting.make("A", "S1", 3, None, None)
    res, _ = worst_case(s, 6)
    assert res.schedules_evaluated == 2 ** 6


def test_clones_are_independent() -> None:
    for rows in (fresh_rows("A", "S1", 3, engine="batched"), fresh_rows("B", "S4-ET", 3,
                                                                     n_min=1, n_max=3,
                                                                     tau_d=2.0)):
        pers = periods_of(SwitchingSignal(0, np.empty(0), np.empty(0, dtype=np.int64)),
                          0.05, 0, 3)
        two = rows.clone(np.array([0, 0]))
        two.step_period(np.array([True, False]), pers[0])
        again = rows.clone(np.array([0]))
        again.step_period(np.array([False]), pers[0])
        assert two.norm[1] == again.norm[0]
        assert isinstance(rows, (BatchLoop, ReferenceRows))


def test_bad_arguments_are_named() -> None:
    s = AttackSetting.make("A", "S1", 3, None, FD)
    with pytest.raises(OptionError, match="horizon"):
        worst_case(s, 0)
    with pytest.raises(OptionError, match="start"):
        worst_case(s, 4, start=-1)
    with pytest.raises(OptionError, match="objective"):
        worst_case(s, 4, objective="loudest")
    root = fresh_rows("A", "S1", 3)
    two = root.clone(np.array([0, 0]))
    with pytest.raises(OptionError, match="one row"):
        exhaustive(two, periods_of(s.switching, s.tau_s, 0, 2), None, s.tau_s)
    with pytest.raises(BudgetViolation):
        s.check_budget(np.ones(200, dtype=bool))
    assert math.isfinite(worst_case(s, 2)[0].value)


@pytest.mark.parametrize("strategy", ["S1", "S3", "S4-ET"])
def test_attack_cli_prints_the_documented_json(capsys, strategy: str, tmp_path) -> None:
    from swq_gym.cli import main

    system = "B" if strategy.startswith("S4") else "A"
    assert main(["attack", "--system", system, "--strategy", strategy, "--horizon", "6",
                 "--json", "--out", str(tmp_path / "w")]) == 0
    body = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for key in ("jam", "damage", "schedules_evaluated", "seconds", "exact"):
        assert key in body
    assert len(body["jam"]) == 6 and set(body["jam"]) <= {0, 1}
    assert body["replayed"]["growth"] == body["damage"]
    for f in ("schedule.json", "trace.npz", "trace.png"):
        assert (tmp_path / "w" / f).is_file()


def test_attack_cli_beam_and_errors(capsys) -> None:
    from swq_gym.cli import main

    assert main(["attack", "--horizon", "8", "--search", "beam", "--beam", "4", "--json"]) == 0
    body = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert body["exact"] is False and body["schedules_evaluated"] <= 8
    assert main(["attack", "--horizon", "0"]) == 2
    assert "--horizon" in capsys.readouterr().err
    assert main(["attack", "--search", "beam"]) == 2
    assert "--beam" in capsys.readouterr().err


def test_beam_never_beats_the_exact_search() -> None:
    s = _setting("C-S1")
    exact, _ = worst_case(s, H, start=START)
    for width in (1, 3, 10):
        b, _ = worst_case(s, H, start=START, beam=width)
        assert b.value <= exact.value and b.extras["exact"] is False
    wide, _ = worst_case(s, H, start=START, beam=10 ** 6)
    assert wide.value == exact.value and wide.extras["exact"] is True


@pytest.mark.parametrize("name", ["A-S1", "C-S3", "B-S4-ET"])
def test_margin_scores_only_what_the_window_changes(name: str) -> None:
    """Issue 29: the margin at t_{k0} is fixed before the window's first jam; scored, it tied
    every mask (with E0 = ||x0|| it is exactly 1 at t_0). From t_0 the two first actions now
    score differently, and the best mask's margin is the largest over t_1 .. t_H alone."""
    system, strategy, N, opts, _, budget = CASES[name]
    s = AttackSetting.make(system, strategy, N, None, budget, options=opts)
    res, tr = worst_case(s, 12, objective="margin")
    v0, v1 = res.extras["best_by_first_action"]
    assert v0 != v1
    margins = [float(np.max(np.abs(tr.x[k] - tr.enc_centre[k])) / tr.enc_range[k])
               for k in range(13)]
    assert res.value == pytest.approx(max(margins[1:]), rel=1e-12)
    g0, g1 = res.extras["growth_by_first_action"]
    assert math.isfinite(g0) and (math.isfinite(g1) or v1 == -math.inf)


def test_rank_breaks_ties_by_growth_then_fewer_jams() -> None:
    from swq_gym.adversary.exhaustive import rank

    values = np.array([1.0, 1.0, 1.0, 0.5, np.nan])
    growth = np.array([0.1, 0.3, 0.3, 9.0, 0.0])
    jams = np.array([0, 2, 1, 0, 5])
    assert rank(values, growth, jams).tolist() == [4, 2, 1, 0, 3]


@pytest.mark.parametrize(("engine", "message"), [
    ("loop", "engine='loop' is now engine='reference'"),
    ("batch", "engine='batch' is now engine='batched'"),
    ("fused", "engine='fused' is now engine='compiled'"),
    ("numba", "engine must be one of"),
])
def test_fresh_rows_takes_the_engine_names(engine: str, message: str) -> None:
    """The searches' rows take make_engine's names; the former ones name the new one."""
    with pytest.raises(OptionError, match=message):
        fresh_rows("A", "S1", 3, engine=engine)
    assert isinstance(fresh_rows("A", "S1", 3, engine="reference"), ReferenceRows)
