"""swq_gym.timing: switching signals, DoS schedules and DoS budgets."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import assume, event, given, settings
from hypothesis import strategies as st

from swq_gym.errors import BudgetViolation, ScheduleError
from swq_gym.timing import (
    CombinedBudget,
    DoSSchedule,
    FrequencyDurationBudget,
    IntermittentBudget,
    MaxLengthBudget,
    SwitchingSignal,
    corollary1_switching,
    periodic_dos,
    periodic_switching,
    random_dos,
    random_switching,
    sample_index,
)

# =============================================================================================
# Switching signals
# =============================================================================================
_BAD_SIGNALS = [
    ((0, [1.0, 1.0], [1, 0]), "increase strictly"),
    ((0, [2.0, 1.0], [1, 0]), "increase strictly"),
    ((0, [1.0, 2.0], [1, 1]), "keeps mode 1"),
    ((0, [1.0], [0]), "keeps mode 0"),
    ((0, [-1.0, 2.0], [1, 0]), "> 0"),
    ((0, [0.0], [1]), "> 0"),
    ((0, [float("nan")], [1]), "finite"),
    ((0, [1.0], [-1]), ">= 0"),
    ((-1, [1.0], [0]), ">= 0"),
    ((0, [1.0, 2.0], [1]), "2 switch times but 1 modes"),
]


@pytest.mark.parametrize(("args", "fragment"), _BAD_SIGNALS)
def test_switching_signal_validation(args, fragment):
    with pytest.raises(ScheduleError) as info:
        SwitchingSignal(*args)
    assert fragment in str(info.value)


def test_switching_signal_error_names_the_pair():
    with pytest.raises(ScheduleError, match=r"times\[1\] = 2\.0 >= times\[2\] = 1\.5"):
        SwitchingSignal(0, [1.0, 2.0, 1.5], [1, 0, 1])


def test_mode_at_is_right_continuous():
    sw = SwitchingSignal(0, [1.0, 2.5], [1, 0])
    assert sw.mode_at(0.0) == 0
    assert sw.mode_at(math.nextafter(1.0, 0.0)) == 0
    assert sw.mode_at(1.0) == 1
    assert sw.mode_at(2.0) == 1
    assert sw.mode_at(math.nextafter(2.5, 0.0)) == 1
    assert sw.mode_at(2.5) == 0
    assert sw.mode_at(1e9) == 0
    assert sw.n_switches == 2 and sw.max_mode() == 1


def test_min_dwell_and_check_dwell():
    sw = SwitchingSignal(0, [1.0, 1.4, 3.0], [1, 0, 1])
    assert sw.min_dwell() == pytest.approx(0.4)
    sw.check_dwell(0.4)
    with pytest.raises(ScheduleError, match="dwell time broken.*1.*1.4"):
        sw.check_dwell(0.5)
    assert SwitchingSignal(0, [1.0], [1]).min_dwell() == math.inf


def test_periods_split_offsets_and_grid_switches():
    tau = 0.1
    # 0.25: inside period 2; 0.3 = 3 tau (on the grid, written in decimal); 0.47 inside period 4;
    # 0.6 + 1e-13: on the grid within GRID_TOL; two switches inside period 8.
    sw = SwitchingSignal(0, [0.25, 0.3, 0.47, 0.6 + 1e-13, 0.82, 0.87], [1, 0, 1, 0, 1, 0])
    mode_at, inside = sw.periods(tau, 10)
    assert mode_at.tolist() == [0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0]
    assert [len(v) for v in inside] == [0, 0, 1, 0, 1, 0, 0, 0, 2, 0]
    assert inside[2][0][1] == 1 and inside[2][0][0] == pytest.approx(0.05, abs=1e-12)
    assert inside[4][0][1] == 1 and inside[4][0][0] == pytest.approx(0.07, abs=1e-12)
    assert [m for _, m in inside[8]] == [1, 0]
    assert [o for o, _ in inside[8]] == pytest.approx([0.02, 0.07], abs=1e-12)
    # period 3 starts at the grid switch 0.3 in mode 0 and has nothing inside
    assert inside[3] == []


@given(seed=st.integers(0, 2**32 - 1), tau_s=st.sampled_from([0.05, 0.1, 0.03]),
       tau_d=st.floats(0.02, 1.0))
def test_periods_agree_with_mode_at(seed, tau_s, tau_d):
    """mode at t_k and the inside switches reproduce sigma(t) at every offset."""
    rng = np.random.default_rng(seed)
    sw = random_switching(tau_d, 3.0, rng, n_modes=3)
    K = 30
    mode_at, inside = sw.periods(tau_s, K)
    for k in range(K):
        assert mode_at[k] == sw.mode_at(k * tau_s + 1e-12)
        for off, new in inside[k]:
            assert 0 < off < tau_s
            assert sw.mode_at(k * tau_s + off + 1e-12) == new
        # every switch strictly inside period k is listed
        n_in = np.sum((sw.times > k * tau_s + 1e-9 * tau_s) &
                      (sw.times < (k + 1) * tau_s - 1e-9 * tau_s))
        assert len(inside[k]) == n_in


@given(seed=st.integers(0, 2**32 - 1), tau_d=st.floats(0.01, 5.0),
       spread=st.sampled_from([0.0, 0.1, 0.5, 2.0]), n_modes=st.integers(2, 4))
def test_random_switching_dwell_and_reproducibility(seed, tau_d, spread, n_modes):
    t_end = 40.0
    sw = random_switching(tau_d, t_end, np.random.default_rng(seed), n_modes=n_modes,
                          spread=spread)
    again = random_switching(tau_d, t_end, np.random.default_rng(seed), n_modes=n_modes,
                             spread=spread)
    assert np.array_equal(sw.times, again.times) and np.array_equal(sw.modes, again.modes)
    assert sw.n_switches >= 1  # the largest gap, 15 s, is below t_end
    assert sw.times[0] >= tau_d * (1 - 1e-12)
    assert sw.times[-1] < t_end
    assert 0 <= sw.modes.min() and sw.modes.max() < n_modes
    assert t_end - sw.times[-1] <= tau_d * (1 + spread) * (1 + 1e-12)  # no gap left unused
    gaps = np.diff(sw.times)
    assert np.all(gaps >= tau_d * (1 - 1e-12))
    assert np.all(gaps <= tau_d * (1 + spread) * (1 + 1e-12))
    sw.check_dwell(tau_d)


def test_random_switching_differs_between_seeds():
    a = random_switching(0.5, 20.0, np.random.default_rng(1))
    b = random_switching(0.5, 20.0, np.random.default_rng(2))
    assert not (a.times.shape == b.times.shape and np.array_equal(a.times, b.times))


@pytest.mark.parametrize("bad", [dict(tau_d=0.0), dict(tau_d=-1.0), dict(spread=-0.1)])
def test_random_switching_rejects_bad_arguments(bad):
    kw = dict(tau_d=1.0, t_end=5.0, rng=np.random.default_rng(0)) | bad
    with pytest.raises(ScheduleError):
        random_switching(**kw)


def test_switching_needs_two_modes():
    with pytest.raises(ScheduleError, match="two modes"):
        random_switching(1.0, 5.0, np.random.default_rng(0), n_modes=1)


_DECIMALS = ["0.05", "0.1", "0.02", "0.2", "0.03"]


@given(tau_s=st.sampled_from(_DECIMALS), tau_d_hundredths=st.integers(1, 600),
       seeded=st.booleans())
def test_corollary1_switching_rule(tau_s, tau_d_hundredths, seeded):
    """t_{s+1} = first k tau_s strictly after t_s + tau_d (Corollary 1), from t_0 = 0.

    The expected indices are computed in exact rational arithmetic."""
    ts, td = Fraction(tau_s), Fraction(tau_d_hundredths, 100)
    t_end = 12.0
    rng = np.random.default_rng(7) if seeded else None
    sw = corollary1_switching(float(td), t_end, float(ts), rng=rng)
    k_prev, expected = 0, []
    while True:
        k = math.floor((k_prev * ts + td) / ts) + 1  # smallest k with k ts > t_prev + td
        if k * ts >= t_end:
            break
        expected.append(k)
        k_prev = k
    ks = np.round(sw.times / float(ts)).astype(int)
    assert ks.tolist() == expected
    assert np.allclose(sw.times, ks * float(ts), rtol=0, atol=1e-12)
    # all switches on the grid: no switch strictly inside any period
    _, inside = sw.periods(float(ts), int(round(t_end / float(ts))))
    assert all(not v for v in inside)
    if not seeded:
        assert sw.modes.tolist() == [(i + 1) % 2 for i in range(sw.n_switches)]


def test_corollary1_switching_exact_multiple_is_strict():
    """tau_d = 60 tau_s: the next switch is the 61st instant, not the 60th (strict '>')."""
    sw = corollary1_switching(3.0, 10.0, 0.05)
    assert np.round(sw.times / 0.05).astype(int).tolist() == [61, 122, 183]


def test_periodic_switching():
    sw = periodic_switching(1.5, 6.0, n_modes=3)
    assert np.allclose(sw.times, [1.5, 3.0, 4.5])
    assert sw.modes.tolist() == [1, 2, 0]
    with pytest.raises(ScheduleError):
        periodic_switching(0.0, 6.0)


def test_sample_index_tolerance():
    assert sample_index(0.3, 0.1) == 3  # 0.3 / 0.1 = 2.9999999999999996
    assert sample_index(0.29, 0.1) == 2
    assert sample_index(0.0, 0.1) == 0


# =============================================================================================
# DoS schedules
# =============================================================================================
_BAD_SCHEDULES = [
    (([0.0, 1.0], [1.5, 0.2]), "attack 1 starts at 1.0 before attack 0 ends at 1.5"),
    (([0.0, 1.0], [1.0, 0.2]), "attack 1 starts at 1.0 before attack 0 ends"),  # touching
    (([1.0, 0.5], [0.1, 0.1]), "before attack 0 ends"),  # out of order
    (([0.0, 1.0], [0.5, -0.1]), "attack 1 has negative length -0.1"),
    (([-0.5], [0.1]), "first attack starts at -0.5 < 0"),
    (([0.0], [float("inf")]), "finite"),
    (([0.0, 1.0], [0.5]), "2 starts but 1 lengths"),
]


@pytest.mark.parametrize(("args", "fragment"), _BAD_SCHEDULES)
def test_dos_schedule_validation(args, fragment):
    with pytest.raises(ScheduleError) as info:
        DoSSchedule(np.array(args[0]), np.array(args[1]))
    assert fragment in str(info.value)


def test_lost_mask_half_open_intervals():
    tau = 0.1
    # [0.15, 0.35) blocks t_2, t_3; [0.5, 0.7) blocks t_5, t_6 but not t_7.
    s = DoSSchedule([0.15, 0.5], [0.2, 0.2])
    assert np.nonzero(s.lost_mask(tau, 10))[0].tolist() == [2, 3, 5, 6]
    assert DoSSchedule().lost_mask(tau, 4).tolist() == [False] * 4


def test_zero_length_attack_blocks_exactly_its_start_instant():
    tau = 0.1
    h = 3 * tau  # the sampling instant t_3 as the grid computes it
    s = DoSSchedule([h], [0.0])
    assert np.nonzero(s.lost_mask(tau, 8))[0].tolist() == [3]
    # instants closer than the tolerance (1e-12 s) are the same instant (absorbs k*tau rounding)
    assert s.jammed(h) and not s.jammed(h + 1e-9)
    assert not s.jammed(h - 1e-9)
    # off the grid it blocks nothing
    assert not DoSSchedule([0.25], [0.0]).lost_mask(tau, 8).any()


def test_zero_length_attack_at_decimal_start_blocks_t3():
    s = DoSSchedule([0.3], [0.0])
    assert s.jammed(0.3)  # the packet "sent exactly at h_n" by the schedule's own account
    assert np.nonzero(s.lost_mask(0.1, 8))[0].tolist() == [3]


def test_jammed_matches_lost_mask_on_the_grid():
    tau = 0.125  # binary fraction: k * tau is exact
    s = DoSSchedule([0.25, 0.9, 1.5], [0.25, 0.0, 0.6])
    mask = s.lost_mask(tau, 20)
    assert mask.tolist() == [s.jammed(k * tau) for k in range(20)]
    assert np.nonzero(mask)[0].tolist() == [2, 3, 12, 13, 14, 15, 16]


def test_duration_and_count_helpers():
    s = DoSSchedule([1.0, 3.0, 5.0], [0.5, 1.0, 0.0])
    assert s.total_duration(0.0, 10.0) == pytest.approx(1.5)
    assert s.total_duration(1.25, 3.5) == pytest.approx(0.75)
    assert s.count_starts(1.0, 5.0) == 2
    assert s.count_starts(1.0, 5.0 + 1e-9) == 3
    assert s.n_attacks == 3


@given(bits=st.lists(st.booleans(), min_size=0, max_size=80),
       tau_s=st.sampled_from([0.125, 0.25, 0.0625, 0.5]))
def test_from_mask_round_trip_dyadic_periods(bits, tau_s):
    """from_mask merges runs into intervals; lost_mask gives the mask back (k tau exact)."""
    mask = np.array(bits, dtype=bool)
    s = DoSSchedule.from_mask(mask, tau_s)
    assert np.array_equal(s.lost_mask(tau_s, mask.size), mask)
    runs = np.sum(mask[1:] & ~mask[:-1]) + (1 if mask.size and mask[0] else 0)
    assert s.n_attacks == runs
    assert s.total_duration(0.0, 1e9) == pytest.approx(mask.sum() * tau_s)


def test_from_mask_round_trip_decimal_period():
    mask = np.zeros(20, dtype=bool)
    mask[1:13] = True
    s = DoSSchedule.from_mask(mask, 0.1)
    assert np.nonzero(s.lost_mask(0.1, 20))[0].tolist() == list(range(1, 13))


def test_periodic_dos():
    s = periodic_dos(1.0, 0.25, 3.1, offset=0.5)
    assert np.allclose(s.starts, [0.5, 1.5, 2.5]) and np.allclose(s.lengths, 0.25)
    with pytest.raises(ScheduleError, match="period > duration"):
        periodic_dos(1.0, 1.0, 5.0)


# =============================================================================================
# Budgets: Assumptions DoSF / DoSD, brute force over windows
# =============================================================================================
def brute_force_margin(sched: DoSSchedule, t_end: float, tau_D: float, T: float, n0: float,
                       kappa: float, t0_only: float | None = None,
                       singletons: bool = True) -> float:
    """Smallest slack of (DoSF) and (DoSD) over the decisive windows [t0, t), 0 <= t0 < t <= t_end.

    t0 in {0, every start, every end}; t in {every start + tiny, every end, t_end}.
    n(t, t0) counts starts in [t0, t); with t = h_j + tiny this is the starts in [t0, h_j] and
    the allowance tends to n0 + (h_j - t0)/tau_D. |Xi(t, t0)| is the attack time in [t0, t).
    Negative means violated. ``t0_only`` restricts to windows starting there. The singleton
    windows [h_j, h_j + tiny) (slack exactly n0 - 1) are left out with ``singletons=False``.
    """
    h = np.asarray(sched.starts, dtype=float)
    keep = h < t_end
    h = h[keep]
    e = np.minimum(h + np.asarray(sched.lengths, dtype=float)[keep], t_end)
    t0s = sorted({0.0, *h.tolist(), *e.tolist()}) if t0_only is None else [t0_only]
    worst = math.inf
    for t0 in t0s:
        # frequency, t just after each start h_j >= t0
        for hj in h[h >= t0]:
            if hj == t0 and not singletons:
                continue
            count = int(np.sum((h >= t0) & (h <= hj)))
            worst = min(worst, n0 + (hj - t0) / tau_D - count)
        for t in [*e.tolist(), t_end]:
            if t > t0:
                count = int(np.sum((h >= t0) & (h < t)))
                worst = min(worst, n0 + (t - t0) / tau_D - count)
        # duration
        for t in [*h.tolist(), *e.tolist(), t_end]:
            if t > t0:
                xi = float(np.sum(np.clip(np.minimum(e, t) - np.maximum(h, t0), 0.0, None)))
                worst = min(worst, kappa + (t - t0) / T - xi)
    return worst


@st.composite
def schedules(draw, max_attacks=8):
    n = draw(st.integers(0, max_attacks))
    t, starts, lengths = 0.0, [], []
    for i in range(n):
        gap = draw(st.floats(0.0 if i == 0 else 1e-3, 4.0))
        t += gap
        L = draw(st.one_of(st.just(0.0), st.floats(0.0, 2.5)))
        starts.append(t)
        lengths.append(L)
        t += L
    tail = draw(st.floats(-1.0, 3.0))
    t_end = max(t + tail, 0.5)
    return DoSSchedule(np.array(starts), np.array(lengths)), t_end


budget_params = st.tuples(
    st.floats(0.2, 4.0),  # tau_D
    st.floats(1.05, 6.0),  # T
    st.one_of(st.floats(0.0, 1.0), st.floats(1.0, 4.0), st.floats(1.0, 4.0)),  # n0
    st.floats(0.0, 3.0),  # kappa
)
generous_params = st.tuples(st.floats(0.05, 2.0), st.floats(1.05, 6.0), st.floats(1.0, 4.0),
                            st.floats(0.0, 2.0))


@settings(max_examples=80)
@given(sched_t=schedules(), params=budget_params)
def test_frequency_duration_check_equals_brute_force(sched_t, params):
    sched, t_end = sched_t
    tau_D, T, n0, kappa = params
    margin = brute_force_margin(sched, t_end, tau_D, T, n0, kappa, singletons=False)
    assume(abs(margin) > 1e-7)
    any_attack = bool(np.any(sched.starts < t_end))
    # a window holding one start needs n0 >= 1 (slack n0 - 1, exact; n0 = 1 is admissible)
    assume(not any_attack or n0 == 1.0 or abs(n0 - 1.0) > 1e-7)
    expected = margin > 0 and (not any_attack or n0 >= 1.0)
    report = FrequencyDurationBudget(tau_D=tau_D, T=T, n0=n0, kappa=kappa).check(sched, t_end)
    event("admissible" if expected else "violated")
    assert report.ok == expected
    assert report.ok == (len(report.violations) == 0)


def test_brute_force_finds_both_outcomes():
    """The brute-force reference is not vacuous: it accepts and rejects."""
    s = DoSSchedule([1.0, 5.0], [0.5, 0.5])
    assert brute_force_margin(s, 10.0, 1.0, 2.0, 1.5, 0.5) > 0
    assert brute_force_margin(s, 10.0, 1.0, 2.0, 1.0, 0.5) == 0.0  # one start, n0 = 1: tight
    assert brute_force_margin(s, 10.0, 1.0, 2.0, 1.0, 0.1) < 0
    assert brute_force_margin(s, 10.0, 10.0, 2.0, 0.5, 1.0) < 0  # n0 < 1: one start too many


def test_frequency_violation_only_in_a_late_window():
    """Quiet for 10 s, then two starts 0.1 s apart: every window from 0 is fine."""
    s = DoSSchedule([10.0, 10.1], [0.01, 0.01])
    args = dict(tau_D=1.0, T=2.0, n0=1.0, kappa=0.5)
    assert brute_force_margin(s, 20.0, **args, t0_only=0.0) > 0
    assert brute_force_margin(s, 20.0, **args) < 0
    report = FrequencyDurationBudget(**args).check(s, 20.0)
    assert not report.ok
    assert report.violations[0].assumption == "DoSF"
    assert "DoSF" in report.violations[0].message
    with pytest.raises(BudgetViolation, match="DoSF"):
        report.raise_if_broken()


def test_duration_violation_only_in_a_late_window():
    """Quiet for 10 s, then 1.5 s of attack: [10, 11.5) holds 1.5 > 0.5 + 1.5/2."""
    s = DoSSchedule([10.0], [1.5])
    args = dict(tau_D=1.0, T=2.0, n0=1.0, kappa=0.5)
    assert brute_force_margin(s, 20.0, **args, t0_only=0.0) > 0
    assert brute_force_margin(s, 20.0, **args) < 0
    report = FrequencyDurationBudget(**args).check(s, 20.0)
    assert not report.ok and report.violations[0].assumption == "DoSD"


@pytest.mark.parametrize(("starts", "lengths"), [([10.0, 10.1], [0.01, 0.01]), ([10.0], [1.5])])
def test_reported_violation_window_is_a_witness(starts, lengths):
    s = DoSSchedule(starts, lengths)
    report = FrequencyDurationBudget(tau_D=1.0, T=2.0, n0=1.0, kappa=0.5).check(s, 20.0)
    v = report.violations[0]
    assert v.observed > v.allowed
    assert brute_force_margin(s, 20.0, 1.0, 2.0, 1.0, 0.5, t0_only=v.t0) < 0


def test_reported_violation_window_from_zero_is_a_witness():
    """When the worst window does start at 0 the report is consistent."""
    s = DoSSchedule([0.0], [1.5])
    v = FrequencyDurationBudget(tau_D=1.0, T=2.0, n0=1.0, kappa=0.5).check(s, 20.0).violations[0]
    assert v.t0 == 0.0 and v.observed == pytest.approx(1.5) and v.allowed == pytest.approx(1.25)


def test_n0_below_one_admits_no_attack():
    """Documented literal reading of (DoSF): the window [h, h + eps) holds one start."""
    b = FrequencyDurationBudget(tau_D=1.0, T=2.0, n0=0.99, kappa=1.0)
    report = b.check(DoSSchedule([100.0], [0.0]), 200.0)
    assert not report.ok and "n0 < 1 admits no attack" in report.violations[0].message
    assert b.check(DoSSchedule(), 200.0).ok
    assert FrequencyDurationBudget(tau_D=1.0, T=2.0, n0=1.0, kappa=1.0).check(
        DoSSchedule([100.0], [0.0]), 200.0).ok
    state = b.init_state(3)
    assert not b.allowed_with(state, np.zeros(3, dtype=bool), 0.1).any()


@pytest.mark.parametrize("T", [1.0, 0.5])
def test_T_must_exceed_one(T):
    with pytest.raises(BudgetViolation, match=r"T must be > 1"):
        FrequencyDurationBudget(tau_D=1.0, T=T)


@pytest.mark.parametrize(("kw", "name"), [
    (dict(tau_D=0.0, T=2.0), "tau_D"), (dict(tau_D=-1.0, T=2.0), "tau_D"),
    (dict(tau_D=1.0, T=float("nan")), "T"), (dict(tau_D=1.0, T=2.0, n0=-1.0), "n0"),
    (dict(tau_D=1.0, T=2.0, kappa=-0.1), "kappa"),
])
def test_frequency_duration_parameter_errors(kw, name):
    with pytest.raises(BudgetViolation, match=name):
        FrequencyDurationBudget(**kw)


def test_attacks_after_t_end_are_ignored():
    b = FrequencyDurationBudget(tau_D=1.0, T=2.0, n0=1.0, kappa=0.5)
    s = DoSSchedule([1.0, 1.05, 9.0], [0.01, 0.01, 5.0])
    assert not b.check(s, 10.0).ok
    assert b.check(DoSSchedule([9.0, 10.0], [0.5, 5.0]), 10.0).ok  # the 2nd starts at t_end


@given(seed=st.integers(0, 2**32 - 1), params=generous_params,
       tau_s=st.sampled_from([0.05, 0.1]))
def test_random_dos_passes_its_budget_by_brute_force(seed, params, tau_s):
    tau_D, T, n0, kappa = params
    b = FrequencyDurationBudget(tau_D=tau_D, T=T, n0=n0, kappa=kappa)
    t_end = 8.0
    s = random_dos(b, t_end, tau_s, np.random.default_rng(seed))
    assert b.check(s, t_end, tau_s).ok
    assert brute_force_margin(s, t_end, tau_D, T, n0, kappa) > -1e-7
    again = random_dos(b, t_end, tau_s, np.random.default_rng(seed))
    assert np.array_equal(s.starts, again.starts) and np.array_equal(s.lengths, again.lengths)
    event(f"attacks: {min(s.n_attacks, 3)}{'+' if s.n_attacks >= 3 else ''}")


def test_random_dos_with_n0_below_one_is_empty():
    b = FrequencyDurationBudget(tau_D=0.5, T=3.0, n0=0.9, kappa=1.0)
    assert random_dos(b, 20.0, 0.1, np.random.default_rng(0)).n_attacks == 0


def test_random_dos_produces_attacks():
    b = FrequencyDurationBudget(tau_D=1.0, T=2.0, n0=2.0, kappa=1.0)
    s = random_dos(b, 20.0, 0.1, np.random.default_rng(3))
    assert s.n_attacks >= 3 and s.total_duration(0, 20.0) > 0.5


# ----------------------------------------------------------------------- batched, per period
def greedy_mask(budget, n_periods, tau_s, want=None):
    """Jam period k whenever ``allowed_with`` says so (and ``want[k]``, if given)."""
    state = budget.init_state(1)
    jamming = np.zeros(1, dtype=bool)
    mask = np.zeros(n_periods, dtype=bool)
    for k in range(n_periods):
        ok = budget.allowed_with(state, jamming, tau_s)
        jam = ok & (True if want is None else bool(want[k]))
        budget.advance_with(state, jam, jamming, tau_s)
        mask[k] = bool(jam[0])
        jamming = jam
    return mask


def replay_allowed(budget, mask, tau_s):
    """Whether the batched API allows every jammed period of ``mask``."""
    state = budget.init_state(1)
    jamming = np.zeros(1, dtype=bool)
    for j in mask:
        jam = np.array([bool(j)])
        if j and not budget.allowed_with(state, jamming, tau_s)[0]:
            return False
        budget.advance_with(state, jam, jamming, tau_s)
        jamming = jam
    return True


# per-period masks: dense (about half jammed) or sparse (about one in five)
masks = st.one_of(st.lists(st.booleans(), min_size=40, max_size=40),
                  st.lists(st.integers(0, 9).map(lambda v: v < 2), min_size=40, max_size=40))
fd_params = st.tuples(st.floats(0.1, 3.0), st.floats(1.05, 5.0), st.floats(1.0, 3.0),
                      st.floats(0.0, 1.5))


@given(params=fd_params, tau_s=st.sampled_from([0.05, 0.1, 0.2]),
       want=st.lists(st.booleans(), min_size=60, max_size=60))
def test_frequency_duration_greedy_mask_passes_check(params, tau_s, want):
    tau_D, T, n0, kappa = params
    b = FrequencyDurationBudget(tau_D=tau_D, T=T, n0=n0, kappa=kappa)
    n = len(want)
    for w in (None, want):
        mask = greedy_mask(b, n, tau_s, w)
        s = DoSSchedule.from_mask(mask, tau_s)
        assert b.check(s, n * tau_s, tau_s).ok
        assert brute_force_margin(s, n * tau_s, tau_D, T, n0, kappa) > -1e-7


@given(params=fd_params, tau_s=st.sampled_from([0.05, 0.1, 0.2]),
       bits=masks)
def test_frequency_duration_batched_agrees_with_check(params, tau_s, bits):
    """On any per-period mask: replaying it through allowed_with == check() on from_mask."""
    tau_D, T, n0, kappa = params
    b = FrequencyDurationBudget(tau_D=tau_D, T=T, n0=n0, kappa=kappa)
    mask = np.array(bits)
    s = DoSSchedule.from_mask(mask, tau_s)
    margin = brute_force_margin(s, mask.size * tau_s, tau_D, T, n0, kappa)
    assume(abs(margin) > 1e-7)
    verdict = b.check(s, mask.size * tau_s, tau_s).ok
    event("admissible" if verdict else "violated")
    assert replay_allowed(b, mask, tau_s) == verdict


def test_greedy_frequency_duration_jams_something():
    b = FrequencyDurationBudget(tau_D=1.0, T=2.0, n0=1.0, kappa=0.5)
    mask = greedy_mask(b, 100, 0.1)
    assert 0 < mask.sum() < 100
    st_ = b.init_state(2)
    obs = b.observe(st_)
    assert np.allclose(obs["frequency_tokens"], 1.0) and np.allclose(obs["duration_tokens"], 1.0)


# ------------------------------------------------------------------ intermittent, max length
def test_intermittent_messages():
    b = IntermittentBudget(n_min=3, n_max=2)
    tau = 0.125
    early = DoSSchedule.from_mask([False, True], tau)
    r = b.check(early, 4 * tau, tau)
    assert not r.ok and "after only 1 attack-free period(s) < n_min = 3" in r.violations[0].message
    long = DoSSchedule.from_mask([False] * 3 + [True] * 3, tau)
    r = b.check(long, 8 * tau, tau)
    assert not r.ok and "blocks 3 consecutive packets > n_max = 2" in r.violations[0].message
    ok = DoSSchedule.from_mask([False] * 3 + [True] * 2 + [False] * 3 + [True] * 2, tau)
    assert b.check(ok, 12 * tau, tau).ok
    no_sleep = IntermittentBudget(n_min=3, n_max=2, initial_sleep=False)
    assert no_sleep.check(DoSSchedule.from_mask([True, True], tau), 4 * tau, tau).ok


@pytest.mark.parametrize(("cls", "kw", "name"), [
    (IntermittentBudget, dict(n_min=-1, n_max=2), "n_min"),
    (IntermittentBudget, dict(n_min=1.5, n_max=2), "n_min"),
    (IntermittentBudget, dict(n_min=1, n_max=0), "n_max"),
    (MaxLengthBudget, dict(n_max=0), "n_max"),
    (MaxLengthBudget, dict(n_max=2.5), "n_max"),
])
def test_integer_budget_parameter_errors(cls, kw, name):
    with pytest.raises(BudgetViolation, match=name):
        cls(**kw)


def test_max_length_message():
    b = MaxLengthBudget(n_max=3)
    r = b.check(DoSSchedule([0.5, 2.0], [0.3, 0.31]), 5.0, 0.1)
    assert not r.ok
    assert "maximum DoS length broken by attack 1" in r.violations[0].message
    assert "n_max tau_s = 0.3" in r.violations[0].message
    assert b.check(DoSSchedule([0.5, 2.0], [0.3, 0.3]), 5.0, 0.1).ok


# dyadic tau_s: k * tau_s is exact, so from_mask is not hit by the rounding bug above
_DYADIC = st.sampled_from([0.125, 0.0625, 0.25])


@given(n_min=st.integers(0, 5), n_max=st.integers(1, 5), initial_sleep=st.booleans(),
       tau_s=_DYADIC, bits=masks)
def test_intermittent_batched_agrees_with_check(n_min, n_max, initial_sleep, tau_s, bits):
    b = IntermittentBudget(n_min=n_min, n_max=n_max, initial_sleep=initial_sleep)
    mask = np.array(bits)
    s = DoSSchedule.from_mask(mask, tau_s)
    verdict = b.check(s, mask.size * tau_s, tau_s).ok
    event("admissible" if verdict else "violated")
    assert replay_allowed(b, mask, tau_s) == verdict
    greedy = greedy_mask(b, mask.size, tau_s, mask)
    assert b.check(DoSSchedule.from_mask(greedy, tau_s), mask.size * tau_s, tau_s).ok
    full = greedy_mask(b, mask.size, tau_s)
    assert full.any()
    assert b.check(DoSSchedule.from_mask(full, tau_s), mask.size * tau_s, tau_s).ok


def test_intermittent_batched_agrees_with_check_decimal_tau():
    b = IntermittentBudget(n_min=1, n_max=12)
    mask = np.zeros(20, dtype=bool)
    mask[1:13] = True
    assert replay_allowed(b, mask, 0.1)
    assert b.check(DoSSchedule.from_mask(mask, 0.1), 2.0, 0.1).ok


@given(n_max=st.integers(1, 5), tau_s=st.sampled_from([0.05, 0.1, 0.125]),
       bits=masks)
def test_max_length_batched_agrees_with_check(n_max, tau_s, bits):
    b = MaxLengthBudget(n_max=n_max)
    mask = np.array(bits)
    s = DoSSchedule.from_mask(mask, tau_s)
    verdict = b.check(s, mask.size * tau_s, tau_s).ok
    event("admissible" if verdict else "violated")
    assert replay_allowed(b, mask, tau_s) == verdict
    greedy = greedy_mask(b, mask.size, tau_s)
    assert b.check(DoSSchedule.from_mask(greedy, tau_s), mask.size * tau_s, tau_s).ok
    # the greedy attacker jams n_max periods, must free one, and starts again
    pattern = ([True] * n_max + [False]) * mask.size
    assert greedy.tolist() == pattern[: mask.size]


@pytest.mark.parametrize("budget", [
    FrequencyDurationBudget(tau_D=1.0, T=2.0), IntermittentBudget(n_min=1, n_max=2),
    MaxLengthBudget(n_max=2),
])
def test_documented_per_period_api_is_implemented(budget):
    state = budget.init_state(2)
    jamming = np.zeros(2, dtype=bool)
    ok = budget.allowed_with(state, jamming, 0.1)
    budget.advance_with(state, ok, jamming, 0.1)
    assert ok.dtype == bool and ok.shape == (2,)


def test_combined_budget_batched_and_check():
    tau = 0.125
    b = CombinedBudget((FrequencyDurationBudget(tau_D=1.0, T=2.0, n0=2.0, kappa=1.0),
                        MaxLengthBudget(n_max=3)))
    mask = greedy_mask(b, 80, tau)
    s = DoSSchedule.from_mask(mask, tau)
    assert b.check(s, 80 * tau, tau).ok
    runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]]))))[::2]
    assert runs.max() <= 3
    bad = DoSSchedule([0.0], [3.0])  # 3 > kappa + 3/T = 2.5 and 3 > 3 tau_s
    r = b.check(bad, 10.0, tau)
    assert {v.assumption for v in r.violations} == {"DoSD", "max-length"}


def test_two_mode_switching_skips_a_draw_that_consumes_nothing() -> None:
    """With two modes _next_mode does not call rng.integers(0, 1): that call always gives 0 and
    leaves the generator where it was, so the signals and the generator's later draws are those
    of the generic rule (choice = integers(0, n - 1), skipping the current mode)."""
    from swq_gym.timing import _next_mode

    rng = np.random.default_rng(11)
    for cur in (0, 1):
        before = rng.bit_generator.state
        choice = int(rng.integers(0, 1))
        assert rng.bit_generator.state == before
        assert _next_mode(cur, 2, rng) == (choice if choice < cur else choice + 1)
        assert rng.bit_generator.state == before


def test_random_switching_made_unchecked_equals_the_checked_signal() -> None:
    """random_switching builds its signal without the constructor's checks (valid by
    construction): the same times, modes and read-only arrays as the checked constructor."""
    from swq_gym.timing import SwitchingSignal, random_switching

    for seed in range(20):
        sig = random_switching(0.7, 30.0, np.random.default_rng(seed), initial_mode=seed % 2)
        ref = SwitchingSignal(sig.initial_mode, sig.times.copy(), sig.modes.copy())
        assert np.array_equal(sig.times, ref.times) and np.array_equal(sig.modes, ref.modes)
        assert sig.times.dtype == ref.times.dtype and sig.modes.dtype == ref.modes.dtype
        assert not sig.times.flags.writeable and not sig.modes.flags.writeable
        assert sig.min_dwell() >= 0.7


@pytest.mark.parametrize("kw", [{"tau_d": math.nan}, {"tau_d": math.inf}, {"spread": math.nan},
                                {"spread": -0.1}, {"t_end": math.inf}])
def test_random_switching_rejects_values_that_never_end_the_draw(kw: dict) -> None:
    from swq_gym.timing import random_switching

    args = {"tau_d": 0.7, "t_end": 10.0, "spread": 0.5} | kw
    name = next(iter(kw))
    with pytest.raises(ScheduleError, match=name):
        random_switching(args["tau_d"], args["t_end"], np.random.default_rng(0),
                         spread=args["spread"])
