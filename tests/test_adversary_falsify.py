"""The falsifier: premises as per-period budgets, the S4-TT counterexample, replay, errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from swq_gym.adversary.attack import AttackSetting
from swq_gym.adversary.falsify import (
    AsynchronyBudget,
    WindowBudget,
    asynchrony,
    falsify,
    replay,
)
from swq_gym.cli import main
from swq_gym.errors import OptionError
from swq_gym.timing import DoSSchedule, IntermittentBudget, SwitchingSignal

ROOT = Path(__file__).resolve().parents[1]

TAU = 0.05


def _walk(budget, K, want):
    st, jamming, lost = budget.init_state(1), np.zeros(1, dtype=bool), []
    for k in range(K):
        j = np.array([bool(want(k)) and bool(budget.allowed_with(st, jamming, TAU)[0])])
        budget.advance_with(st, j, jamming, TAU)
        jamming = j
        lost.append(bool(j[0]))
    return np.array(lost)


def test_asynchrony_budget_forbids_a_late_delivery():
    sw = SwitchingSignal(0, np.array([5.4 * TAU]), np.array([1]))  # inside period 5
    b = AsynchronyBudget(None, sw, TAU, N_max=2)
    lost = _walk(b, 12, lambda k: k >= 4)
    # t_s = 5.4 tau: packets 6 may be lost (delivery at 7: 1.6 tau < 2 tau), 7 may not
    assert lost[:8].tolist() == [False] * 4 + [True, True, True, False]
    assert lost[8:].all()  # after the delivery at t_7 nothing is pending
    assert [round(d / TAU, 6) for _, d in asynchrony(lost, sw, TAU)] == [1.6]
    bad = lost.copy()
    bad[7] = True
    assert not b.check(DoSSchedule.from_mask(bad, TAU), 12 * TAU, TAU).ok
    assert b.check(DoSSchedule.from_mask(lost, TAU), 12 * TAU, TAU).ok
    grid = SwitchingSignal(0, np.array([5 * TAU]), np.array([1]))  # exactly at t_5
    lost_g = _walk(AsynchronyBudget(None, grid, TAU, 2), 12, lambda k: k >= 4)
    assert lost_g[:7].tolist() == [False] * 4 + [True, True, False]


def test_window_budget_keeps_attacks_in_the_virtual_windows():
    b = WindowBudget(IntermittentBudget(2, 2, initial_sleep=False), 2, 2)
    lost = _walk(b, 12, lambda k: True)
    assert np.all(~lost[np.arange(12) % 4 < 2])
    assert b.check(DoSSchedule.from_mask(lost, TAU), 12 * TAU, TAU).ok
    assert not b.check(DoSSchedule.from_mask(np.ones(12, bool), TAU), 12 * TAU, TAU).ok


def test_s4_tt_counterexample_is_found_minimised_and_replays(tmp_path, capsys):
    res = falsify("B", "S4-TT", out=tmp_path / "cex")
    assert res.conditions_hold and res.verdict == "counterexample (saturation)"
    c = res.counterexample
    assert c is not None and c["instant"] == 17 and c["jams"] == 2
    assert c["offset_norm"] > c["range"]
    body = json.loads((tmp_path / "cex" / "schedule.json").read_text())
    assert np.flatnonzero(body["jam"]).tolist() == [15, 16]
    assert replay(tmp_path / "cex" / "schedule.json")["reproduced"]
    assert main(["falsify", "--replay", str(tmp_path / "cex" / "schedule.json")]) == 0
    body["jam"] = [0] * len(body["jam"])
    (tmp_path / "cex" / "schedule.json").write_text(json.dumps(body))
    assert main(["falsify", "--replay", str(tmp_path / "cex" / "schedule.json")]) == 1
    assert "NOT reproduced" in capsys.readouterr().out


def test_the_extra_premise_repairs_thm_time():
    res = falsify("B", "S4-TT", extra_premise="aligned")
    assert res.counterexample is None and res.runs > 100
    assert res.violations == {"saturation": 0, "desync": 0, "growth": 0}


def test_invalid_printed_constants_explain_the_s2_saturations():
    res = falsify("C", "S2", constants="paper")
    assert res.conditions_hold and res.invalid_constants
    assert res.verdict.startswith("violation (saturation) explained")


def test_falsify_cli_json_and_errors(capsys, tmp_path):
    assert main(["falsify", "--system", "C", "--strategy", "S3", "--json"]) == 0
    d = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert d["verdict"] == "no violation found" and d["conditions_hold"] is True
    assert set(d["searched"]) == {"greedy", "periodic", "around-switches", "random", "search",
                                 "yardstick"}
    with pytest.raises(OptionError, match="effort"):
        falsify("B", "S4-TT", effort="huge")
    with pytest.raises(OptionError, match="repairs thm_time"):
        falsify("A", "S1", extra_premise="aligned")
    assert main(["falsify", "--replay", str(tmp_path / "nope.json")]) == 2
    assert "no counterexample file" in capsys.readouterr().err


def test_a_stop_at_the_range_floor_is_not_growth() -> None:
    """S1's range can shrink below the smallest double (Example A after ~35 s): the loop stops
    with "quantizer range underflow"; that run is judged at the stop, not counted as growth. A
    divergence stop still is growth."""
    from types import SimpleNamespace

    import numpy as np

    from swq_gym.adversary.falsify import violations
    from swq_gym.loop import FLOOR_STOP

    K = 5
    base = dict(n_steps=K, saturated=np.zeros(K + 1, bool), delivered=np.ones(K, bool),
                uniform=np.ones(K, bool), x=np.ones((K + 1, 2)))
    floor = SimpleNamespace(**base, stop_reason=FLOOR_STOP + " at t_5 (numerical floor)")
    assert violations(floor, 0.5) == {}
    diverged = SimpleNamespace(**base, stop_reason="diverged: ||x(t_5)|| = 1e9 > 1e8")
    assert violations(diverged, 1e9) == {"growth": K}
    grew = SimpleNamespace(**base, stop_reason=FLOOR_STOP)
    assert violations(grew, 2.0) == {"growth": K}


def test_closest_margin_ignores_a_range_below_the_states_rounding():
    """On a range shrinking to the numerical floor (A, S1-cor) the trace's x - centre is rounding
    noise: the raw ratio is astronomically large though the encoder never saturated; max_margin
    counts only instants where the range is above the state's rounding."""
    from swq_gym.adversary.falsify import _simulate, max_margin

    d = json.loads((ROOT / "docs" / "counterexamples" / "A_S1-cor_computed" / "closest-margin" /
                    "schedule.json").read_text())
    sw = SwitchingSignal(int(d["initial_mode"]), np.asarray(d["switch_times"], float),
                         np.asarray(d["switch_modes"], dtype=np.int64))
    s = AttackSetting.make(d["system"], d["strategy"], int(d["N"]), sw, None,
                           options=dict(d["options"]))
    tr, _ = _simulate(s, np.asarray(d["jam"], dtype=bool))
    K = tr.n_steps
    with np.errstate(all="ignore"):
        raw = np.max(np.abs(tr.x[1:K + 1] - tr.enc_centre[1:K + 1]), axis=1) / tr.enc_range[1:K + 1]
    assert np.nanmax(raw) > 1e100 and not tr.saturated.any()
    assert max_margin(tr) == pytest.approx(d["value"]) and max_margin(tr) < 1.0
