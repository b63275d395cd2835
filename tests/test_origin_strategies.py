"""Invariants of the origin-centred strategies (Lemmas 4, 5; Theorems thm_time, thm1_ET).

Property: ``||x(t_k)|| <= E^e_k`` at every instant (no saturation) and ``E^e_k = E^d_k`` at every
delivered instant, with *computed* (certified) decay constants, over random admissible
schedules. Premises named per test. Findings about the paper's printed constants and the
time-triggered law are pinned separately.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swq_gym import systems
from swq_gym.errors import OptionError
from swq_gym.loop import simulate
from swq_gym.scenarios import attacks_around_switches
from swq_gym.timing import (
    DoSSchedule,
    IntermittentBudget,
    periodic_switching,
    random_dos,
    random_switching,
)

N_PAPER = {("A", "S2"): 125, ("A", "S3"): 175, ("C", "S2"): 105, ("C", "S3"): 155,
           ("B", "S3"): 3}


def _assert_invariants(tr):
    s = tr.summary()
    assert s["premise_ok"], s
    assert s["saturations"] == 0, s
    assert s["uniformity_violations"] == 0, s


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 10_000), example=st.sampled_from(["A", "C"]),
       strategy=st.sampled_from(["S2", "S3"]), no_attack=st.booleans())
def test_s2_s3_invariants_hold_with_computed_constants(seed, example, strategy, no_attack):
    """Premises: dwell 3 s >> attacks; one switch per asynchronous interval; S2's attacks last
    at most n_max = 18 periods (Assumption "Maximum DoS attack interval")."""
    system = systems.get(example)
    rng = np.random.default_rng(seed)
    sw = random_switching(3.0, 12.0, rng)
    dos = None if no_attack else attacks_around_switches(sw, system.tau_s, rng, 18)
    opts = {"n_max": 18} if strategy == "S2" else {}
    tr = simulate(system, strategy, N_PAPER[(example, strategy)], 12.0, sw, dos, **opts)
    _assert_invariants(tr)


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_s3_example_b_invariants(seed):
    system = systems.get("B")
    rng = np.random.default_rng(seed)
    sw = random_switching(2.0, 15.0, rng)
    tr = simulate(system, "S3", 3, 15.0, sw, attacks_around_switches(sw, 0.1, rng, 8))
    _assert_invariants(tr)


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_s4_et_invariants_under_intermittent_dos(seed):
    """Premises (thm1_ET): switches at sampling instants with dwell tau_d = 2 s; intermittent DoS
    with n_min = 10, n_max = 4 (Assumption ass_attacknum), not aligned with anything."""
    system = systems.get("B")
    rng = np.random.default_rng(seed)
    sw = periodic_switching(2.0, 15.0, phase=0.1 * int(rng.integers(5, 25)))
    dos = random_dos(IntermittentBudget(10, 4), 15.0, 0.1, rng, mean_gap=1.1, mean_length=0.4)
    tr = simulate(system, "S4-ET", 3, 15.0, sw, dos, n_min=10, n_max=4, tau_d=2.0)
    _assert_invariants(tr)


def aligned_attacks(rng, n_min, n_max, tau, t_end):
    """Attacks inside the virtual attack windows [T n + n_min tau, (n+1) T) of thm_time."""
    P = n_min + n_max
    starts, lens = [], []
    for n in range(int(t_end / (P * tau)) + 1):
        a = P * n + n_min + int(rng.integers(0, n_max))
        L = int(rng.integers(1, P * n + P - a + 1))
        if rng.random() < 0.8:
            starts.append(a * tau)
            lens.append(L * tau - 1e-9)
    return DoSSchedule(np.array(starts), np.array(lens))


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_s4_tt_invariants_when_attacks_lie_in_the_virtual_windows(seed):
    """Premises (thm_time's argument "the virtual DoS dominates the real one"): real attacks lie
    inside the virtual attack windows and real switches happen at virtual switching instants."""
    rng = np.random.default_rng(seed)
    sw = periodic_switching(2.0, 15.0)
    dos = aligned_attacks(rng, 10, 4, 0.1, 15.0)
    tr = simulate(systems.get("B"), "S4-TT", 3, 15.0, sw, dos, n_min=10, n_max=4, tau_d=2.0)
    _assert_invariants(tr)


def test_finding_s4_tt_saturates_under_unaligned_intermittent_dos():
    """FINDING: an intermittent DoS that satisfies ass_attacknum but falls in a *virtual*
    sleeping interval drives the state out of the TT range (seeded reproducer)."""
    system = systems.get("B")
    sw = periodic_switching(2.0, 20.0)
    # blocks t = 1.5 .. 1.8 s (4 packets after 14 delivered ones), which the virtual DoS of
    # period 1.4 s counts as sleeping time [1.4, 2.4): found by `swq-gym reproduce --example B`
    dos = DoSSchedule(np.array([1.42807242]), np.array([0.47192758]))
    IntermittentBudget(10, 4).validate(dos, 20.0, 0.1)
    tr = simulate(system, "S4-TT", 3, 20.0, sw, dos, n_min=10, n_max=4, tau_d=2.0)
    assert tr.summary()["saturations"] > 0


def test_finding_paper_constants_break_s2_on_example_a():
    """FINDING: with the printed (rho, lambda) of Example A (invalid decay bounds, NOTES.md), the
    Strategy 2 range misses the state; with certified ones it does not."""
    system = systems.get("A")
    rng = np.random.default_rng(3)
    sw = random_switching(3.0, 12.0, rng)
    dos = attacks_around_switches(sw, system.tau_s, rng, 18)
    paper = simulate(system, "S2", 125, 12.0, sw, dos, n_max=18, constants="paper")
    computed = simulate(system, "S2", 125, 12.0, sw, dos, n_max=18)
    assert paper.summary()["saturations"] > 0
    assert computed.summary()["saturations"] == 0


def test_paper_constants_missing_for_example_b_strategy_2():
    with pytest.raises(OptionError, match="prints no rho"):
        simulate(systems.get("B"), "S2", 3, 1.0, constants="paper")


@pytest.mark.parametrize("strategy,opt,value", [
    ("S2", "lambda4", "bogus"), ("S3", "upsilon3", "bogus"), ("S4-ET", "et_decoder", "bogus"),
    ("S2", "psi_l_min", 2), ("S3", "constants", "printed"),
])
def test_bad_strategy_options_name_the_culprit(strategy, opt, value):
    system = systems.get("B" if strategy.startswith("S4") else "C")
    with pytest.raises(OptionError, match=opt):
        simulate(system, strategy, 3, 1.0, **{opt: value})


def test_unknown_option_is_an_error():
    with pytest.raises(OptionError, match="gamma1_factor"):
        simulate(systems.get("C"), "S3", 3, 1.0, gamma1_factor="proof")


def test_s3_post_ack_correction_changes_the_range_after_a_lost_switch_period():
    """Cases 3/4 differ only by ACK_{t_{k+1}}: the encoder quantizes with Upsilon^3 and, when the
    packet is lost, continues from Upsilon-hat xi-tilde (docs/paper-mapping.md)."""
    system = systems.get("C")
    sw = random_switching(3.0, 6.0, np.random.default_rng(1))
    ts = float(sw.times[0])
    k = int(ts / system.tau_s)
    lost = np.zeros(61, dtype=bool)
    lost[k + 1] = True  # delivered at t_k, switch inside, lost at t_{k+1}: Case 4
    tr = simulate(system, "S3", 155, 6.0, sw, lost)
    c = tr.constants
    assert tr.case[k] == 4
    E_k = tr.enc_range[k]
    p, q = int(tr.sigma[k + 1]), int(tr.sigma[k])
    assert tr.enc_range[k + 1] == pytest.approx(c["Upsilon3_pq"][p][q] * E_k, rel=1e-12)
    assert tr.enc_range[k + 2] > c["Upsilon3_pq"][p][q] * E_k * c["eta_hat"][p] * (1 - 1e-12)
    _assert_invariants(tr)


def test_finding_no_certified_pair_makes_example_a_s2_s3_contract_at_the_papers_N():
    """FINDING: for Example A, mode 1, *every* certified decay pair (rho, lambda) leaves the
    attack-free zoom-in factor Lambda^2 = lambda + rho ||B^d|| / N of Strategy 2 (N = 125) and
    Upsilon^2 of Strategy 3 (N = 175) above 1, so their ranges grow even without attack; the
    printed (invalid) pairs give factors below 1. Scanned over rates from the spectral radius to 1."""
    from swq_gym import matrices as mx
    from swq_gym.bounds import certify

    system = systems.get("A")
    for M, b, N in [(mx.A_d(system, 0), mx.inf_norm(mx.B_d(system, 0)), 125),
                    (mx.hat_A_cl(system, 0),
                     mx.inf_norm(mx.hat_B_d(system, 0) @ system.modes[0].K), 175)]:
        sr = mx.spectral_radius(M)
        factors = [r + d.c * b / N for r in np.linspace(sr + 1e-5, 1.0, 60)
                   if (d := certify(M, r)) is not None]
        assert factors and min(factors) > 1.0


def test_interpretation_defaults_are_pinned():
    """docs/paper-mapping.md: the defaults of Strategies 2-3 are the proof's / physical readings,
    and each differs from the alternative reading (so the option matters)."""
    from swq_gym.strategies.s2 import s2_constants
    from swq_gym.strategies.s3 import s3_constants

    C = systems.get("C")
    d3 = s3_constants(C, 155)
    assert d3.options == {"hat_A_pq": "derived", "upsilon3": "proof", "upsilon4": "proof"}
    assert not np.allclose(d3.U3, s3_constants(C, 155, upsilon3="table").U3)
    assert not np.allclose(d3.U4, s3_constants(C, 155, upsilon4="table").U4)
    # the sum and product readings of hat A_pq^d differ inside the period (for Example C the
    # max over tbar sits at an end point, where they agree, so Upsilon^4 does not move)
    from swq_gym import matrices as mx

    half = C.tau_s / 2
    assert not np.allclose(mx.hat_A_pq_d(C, 0, 1, half, "derived"),
                           mx.hat_A_pq_d(C, 0, 1, half, "as-printed"))
    d2 = s2_constants(C, 105, 18)
    assert d2.options == {"psi_l_min": 0, "lambda4": "physical", "lambda5_mode": "pre-switch",
                          "lambda6_reading": "derived"}
    assert not np.allclose(d2.L4, s2_constants(C, 105, 18, lambda4="calA_pp").L4)
    assert not np.allclose(d2.L6, s2_constants(C, 105, 18, lambda6_reading="as-printed").L6)
    # the old name of the option is an error that names it (the strategy option and Theorem
    # thm1_ori's are one option, lambda6_reading)
    from swq_gym import strategies as strat
    from swq_gym.errors import OptionError

    with pytest.raises(OptionError, match="reading"):
        strat.build("S2", C, 105, 1.0, reading="as-printed")
