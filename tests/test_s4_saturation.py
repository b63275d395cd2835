"""Strategy 4, time-triggered (Theorem ``thm_time``): saturation under admissible DoS.

Verdict: a gap in the paper's proof, not a bug in the code. The proof of thm_time argues that
the real DoS happens less often and for less time than the virtual DoS ("the frequency of virtue
DoS attack ... is higher than the actual ones ... the duration ... longer"), so ``E_k >= hat E_k``.
Having fewer and shorter attacks does not give ``E_k >= hat E_k`` at every instant: the TT law
``equ_Eke_ack`` multiplies by varphi_2 < 1 at every instant of a *virtual* sleeping interval,
while a real attack there (allowed by Assumption ``ass_attacknum``) makes the state grow with
the open loop ``hat A^d_p`` (passive controller: u = 0). Counterexample, Example B, N = 3,
n_min = 10, n_max = 4, tau_d = 2, no switching: packets t_15, t_16 lost (15 delivered before):
``x(t_17) = (hat A^d_1)^2 x(t_15)``, ``||x(t_17)|| = 0.375 > E_17 = varphi_2^2 E_15 = 0.238``.

Extra premise under which the guarantee holds (and the tests below check it): every real DoS
run lies inside one virtual attack window ``{k : k mod (n_min + n_max) >= n_min}``.
The argument and the numbers are in docs/falsification.md (`swq-gym falsify --report`).
"""

from __future__ import annotations

import numpy as np
import pytest

from swq_gym import matrices as mx
from swq_gym import systems
from swq_gym.analysis.conditions import check
from swq_gym.loop import simulate
from swq_gym.strategies.s4 import s4_constants
from swq_gym.timing import DoSSchedule, IntermittentBudget, periodic_switching, random_dos

N, N_MIN, N_MAX, TAU_D, T_END = 3, 10, 4, 2.0, 15.0
OPTS = {"n_min": N_MIN, "n_max": N_MAX, "tau_d": TAU_D}


def _virtual_window(K: int) -> np.ndarray:
    """Instants of the virtual attack intervals of thm_time (sleeping first)."""
    return (np.arange(K + 1) % (N_MIN + N_MAX)) >= N_MIN


def _inf(v: np.ndarray) -> float:
    return float(np.abs(v).max())


@pytest.mark.parametrize("constants", ["computed", "paper"])
def test_theorem_premises_hold_for_the_counterexample(constants):
    """equ_DoS holds, the schedule satisfies ass_attacknum under both readings of "less than
    n_max" (<= 4 and <= 3 consecutive losses), and there is no switching at all."""
    assert check("B", "S4-TT", constants, N=N, tau_d=TAU_D, n_min=N_MIN, n_max=N_MAX).passed
    dos = DoSSchedule(np.array([1.45]), np.array([0.2]))  # blocks t_15, t_16
    assert np.flatnonzero(dos.lost_mask(0.1, 151)).tolist() == [15, 16]
    IntermittentBudget(N_MIN, N_MAX).validate(dos, T_END, 0.1)
    IntermittentBudget(N_MIN, N_MAX - 1).validate(dos, T_END, 0.1)


def test_counterexample_two_lost_packets_in_a_virtual_sleeping_interval():
    """FINDING (paper): thm_time's ||x(t_k)|| <= E_k fails at k = 17, computed constants."""
    B = systems.get("B")
    dos = DoSSchedule(np.array([1.45]), np.array([0.2]))
    tr = simulate(B, "S4-TT", N, T_END, None, dos, **OPTS)
    sat = np.flatnonzero(tr.saturated)
    assert sat.size > 0 and sat[0] == 17
    assert tr.premise_ok  # switches at sampling instants (there are none)
    assert not tr.delivered[15] and not tr.delivered[16] and tr.delivered[:15].all()
    # 15, 16 are virtual *sleeping* instants (Scenario 2): the clock law shrinks the range
    assert not _virtual_window(20)[15:17].any()
    v = s4_constants(B, N, N_MIN, N_MAX, TAU_D, "computed").varphi
    assert tr.enc_range[17] == pytest.approx(v[1] ** 2 * tr.enc_range[15], rel=1e-12)
    # while the plant runs open loop (passive controller, u = 0)
    Ad = mx.hat_A_d(B, 0)
    assert tr.x[17] == pytest.approx(Ad @ Ad @ tr.x[15], rel=1e-9, abs=1e-12)
    assert _inf(tr.x[15]) <= tr.enc_range[15]  # inside the range at the attack's start
    assert _inf(tr.x[17]) == pytest.approx(0.37495, abs=1e-4)
    assert tr.enc_range[17] == pytest.approx(0.23802, abs=1e-4)
    assert _inf(tr.x[17]) > tr.enc_range[17]
    # and the loop does not recover: the quantizer stays saturated and the state diverges
    assert tr.norms[-1] > 1e6


def test_counterexample_from_the_invariants_report_seed_0():
    """The schedule of scripts/invariants_report.py, seed 0: first saturation at k = 17 after the
    real attack t_15..t_18 that falls in the virtual sleeping interval [1.4, 2.4) s."""
    B = systems.get("B")
    rng = np.random.default_rng(0)
    sw = periodic_switching(2.0, T_END)
    dos = random_dos(IntermittentBudget(N_MIN, N_MAX), T_END, 0.1, rng, mean_gap=1.1,
                     mean_length=0.4)
    tr = simulate(B, "S4-TT", N, T_END, sw, dos, **OPTS)
    assert np.flatnonzero(tr.saturated)[0] == 17
    assert np.flatnonzero(~tr.delivered[:20]).tolist() == [15, 16, 17, 18]


@pytest.mark.parametrize("constants", ["computed", "paper"])
def test_extra_premise_attacks_inside_virtual_windows_remove_the_saturations(constants):
    """Fix-premise: the same 10 seeded schedules as the report, with every loss outside the
    virtual attack windows removed (so the real DoS is contained in the virtual one), never
    saturate; the losses outside the windows alone do."""
    B = systems.get("B")
    K = int(round(T_END / 0.1))
    win = _virtual_window(K)
    sw = periodic_switching(2.0, T_END)
    inside, outside = 0, 0
    for seed in range(10):
        rng = np.random.default_rng(seed)
        dos = random_dos(IntermittentBudget(N_MIN, N_MAX), T_END, 0.1, rng, mean_gap=1.1,
                         mean_length=0.4)
        lost = dos.lost_mask(0.1, K + 1)
        tr_in = simulate(B, "S4-TT", N, T_END, sw, lost & win, constants=constants, **OPTS)
        tr_out = simulate(B, "S4-TT", N, T_END, sw, lost & ~win, constants=constants, **OPTS)
        inside += int(tr_in.saturated.any())
        outside += int(tr_out.saturated.any())
    assert inside == 0
    assert outside >= 5


@pytest.mark.parametrize("a,b", [(a, b) for a in range(N_MAX) for b in range(1, N_MAX - a + 1)])
def test_extra_premise_every_periodic_sub_run_of_the_window(a, b):
    """Worst cases inside the premise: in every virtual period the attack blocks the instants
    n_min + a .. n_min + a + b - 1 (mid-window starts included), switching every tau_d."""
    B = systems.get("B")
    K = int(round(T_END / 0.1))
    j = np.arange(K + 1) % (N_MIN + N_MAX)
    lost = (j >= N_MIN + a) & (j < N_MIN + a + b)
    tr = simulate(B, "S4-TT", N, T_END, periodic_switching(2.0, T_END), lost, **OPTS)
    assert not tr.saturated.any()
    assert tr.norms[-1] < 1e-2
