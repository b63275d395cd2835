"""swq_gym.flows: exact period maps against scipy's ODE solver and python-control's ZOH."""

from __future__ import annotations

import control
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from swq_gym import flows, systems
from swq_gym.flows import Flows, segments_of

SYSTEMS = {name: systems.get(name) for name in "ABC"}
FLOWS = {name: Flows(s) for name, s in SYSTEMS.items()}
RTOL, ATOL = 1e-10, 1e-12


def _rhs_x_xhat(system, plant_mode, q):
    """[x; xhat] from first principles: x' = A_p x + B_p K_q xhat, xhat' = (A_q + B_q K_q) xhat."""
    mp, mq = system.modes[plant_mode], system.modes[q]

    def f(_t, z):
        n = system.n_x
        x, xhat = z[:n], z[n:]
        return np.concatenate([mp.A @ x + mp.B @ (mq.K @ xhat), mq.A @ xhat + mq.B @ (mq.K @ xhat)])
    return f


def _rhs_x_u(system, plant_mode):
    mp = system.modes[plant_mode]

    def f(_t, z):
        n = system.n_x
        return np.concatenate([mp.A @ z[:n] + mp.B @ z[n:], np.zeros(system.n_u)])
    return f


def _integrate(rhs_of_mode, z0, segments):
    z = np.array(z0, dtype=float)
    for mode, dt in segments:
        if dt <= 0:
            continue
        sol = solve_ivp(rhs_of_mode(mode), (0.0, dt), z, method="DOP853", rtol=RTOL, atol=ATOL)
        assert sol.success
        z = sol.y[:, -1]
    return z


@st.composite
def period_segments(draw, system):
    """A period of length tau_s with 0, 1 or 2 plant switches at real offsets."""
    tau = system.tau_s
    n_sw = draw(st.integers(0, 2))
    offs = sorted(draw(st.lists(st.floats(0.01 * tau, 0.99 * tau), min_size=n_sw,
                                max_size=n_sw, unique=True)))
    start = draw(st.integers(0, system.n_modes - 1))
    inside, cur = [], start
    for off in offs:
        cur = 1 - cur
        inside.append((off, cur))
    return start, inside


@pytest.mark.parametrize("name", ["A", "C"])
@given(data=st.data())
def test_active_map_matches_ode_solver(name, data):
    system, fl = SYSTEMS[name], FLOWS[name]
    n = system.n_x
    start, inside = data.draw(period_segments(system))
    q = data.draw(st.integers(0, 1))
    x0 = np.array(data.draw(st.lists(st.floats(-2, 2), min_size=n, max_size=n)))
    e0 = np.array(data.draw(st.lists(st.floats(-1, 1), min_size=n, max_size=n)))
    segs = segments_of(start, inside, system.tau_s)
    assert sum(dt for _, dt in segs) == pytest.approx(system.tau_s, abs=1e-15)
    z = fl.active(segs, q) @ np.concatenate([x0, e0])
    ref = _integrate(lambda p: _rhs_x_xhat(system, p, q), np.concatenate([x0, x0 - e0]), segs)
    x_ref, xhat_ref = ref[:n], ref[n:]
    scale = max(1.0, np.abs(ref).max())
    assert np.abs(z[:n] - x_ref).max() <= 1e-9 * scale
    assert np.abs(z[n:] - (x_ref - xhat_ref)).max() <= 1e-9 * scale


@pytest.mark.parametrize("name", ["A", "C"])
@given(data=st.data())
def test_passive_map_matches_ode_solver(name, data):
    system, fl = SYSTEMS[name], FLOWS[name]
    n, nu = system.n_x, system.n_u
    start, inside = data.draw(period_segments(system))
    x0 = np.array(data.draw(st.lists(st.floats(-2, 2), min_size=n, max_size=n)))
    u0 = np.array(data.draw(st.lists(st.floats(-1, 1), min_size=nu, max_size=nu)))
    segs = segments_of(start, inside, system.tau_s)
    z = fl.passive(segs) @ np.concatenate([x0, u0])
    ref = _integrate(lambda p: _rhs_x_u(system, p), np.concatenate([x0, u0]), segs)
    assert np.abs(z - ref).max() <= 1e-9 * max(1.0, np.abs(ref).max())
    assert np.array_equal(z[n:], u0)  # u is held


def test_segments_of():
    segs = segments_of(0, [(0.02, 1), (0.07, 0)], 0.1)
    assert [m for m, _ in segs] == [0, 1, 0]
    assert [dt for _, dt in segs] == pytest.approx([0.02, 0.05, 0.03])
    assert segments_of(1, [], 0.1) == ((1, 0.1),)


def test_cached_multi_segment_map_is_stable():
    fl = FLOWS["C"]
    segs = segments_of(0, [(0.031, 1)], 0.1)
    M1 = fl.active(segs, 0).copy()
    M2 = fl.active(segs, 0)
    assert np.array_equal(M1, M2)
    # a segment list covering the period in one mode equals the single-period map
    split = ((1, 0.04), (1, 0.06))
    assert np.allclose(fl.active(split, 0), fl.active(((1, 0.1),), 0), rtol=0, atol=1e-13)


# ------------------------------------------------------------------------------ ZOH
@pytest.mark.parametrize("name", ["A", "B", "C"])
@pytest.mark.parametrize("p", [0, 1])
def test_zoh_matches_python_control(name, p):
    system = SYSTEMS[name]
    mode, n = system.modes[p], system.n_x
    ref = control.c2d(control.ss(mode.A, mode.B, np.eye(n), 0), system.tau_s, "zoh")
    Ad, Bd = flows.zoh_matrices(system, p)
    assert np.abs(Ad - ref.A).max() <= 1e-12
    assert np.abs(Bd - ref.B).max() <= 1e-12
    M = FLOWS[name].passive(((p, system.tau_s),))
    assert np.abs(M[:n, :n] - ref.A).max() <= 1e-12
    assert np.abs(M[:n, n:] - ref.B).max() <= 1e-12
    assert np.array_equal(M[n:, :n], np.zeros((system.n_u, n)))
    assert np.array_equal(M[n:, n:], np.eye(system.n_u))


def test_zoh_other_step():
    system = SYSTEMS["C"]
    mode = system.modes[1]
    ref = control.c2d(control.ss(mode.A, mode.B, np.eye(4), 0), 0.37, "zoh")
    Ad, Bd = flows.zoh_matrices(system, 1, 0.37)
    assert np.abs(Ad - ref.A).max() <= 1e-12 and np.abs(Bd - ref.B).max() <= 1e-12


# ------------------------------------------------------------------------------ structure
@pytest.mark.parametrize("name", ["A", "B", "C"])
@pytest.mark.parametrize("p", [0, 1])
def test_synchronous_active_map_has_exactly_zero_x_to_e_block(name, p):
    """p == q: e' = A_p e exactly (equ_edot), a documented design property."""
    system, fl = SYSTEMS[name], FLOWS[name]
    n = system.n_x
    M = fl.active(((p, system.tau_s),), p)
    assert np.all(M[n:, :n] == 0.0)
    # and the e -> e block is e^{A_p tau_s}
    Ad, _ = flows.zoh_matrices(system, p)
    assert np.allclose(M[n:, n:], Ad, rtol=0, atol=1e-13)
    # a split period in the same mode keeps the zero block as well
    M2 = fl.active(((p, 0.3 * system.tau_s), (p, 0.7 * system.tau_s)), p)
    assert np.all(M2[n:, :n] == 0.0)


def test_asynchronous_active_map_couples_x_into_e():
    system, fl = SYSTEMS["C"], FLOWS["C"]
    n = system.n_x
    assert np.abs(fl.active(((1, system.tau_s),), 0)[n:, :n]).max() > 1e-3


@pytest.mark.parametrize("name", ["A", "C"])
def test_generators_follow_cal_A(name):
    """[x; e] generator is calA_pq of (equ_asy_error_asy) in the coordinates e = x - xhat."""
    system = SYSTEMS[name]
    n = system.n_x
    Tm = np.block([[np.eye(n), np.zeros((n, n))], [np.eye(n), -np.eye(n)]])  # [x; e] = Tm [x; xhat]
    for p in range(2):
        for q in range(2):
            mp, mq = system.modes[p], system.modes[q]
            calA = np.block([[mp.A, mp.B @ mq.K], [np.zeros((n, n)), mq.A + mq.B @ mq.K]])
            assert np.allclose(flows.cal_A(system, p, q), calA, rtol=0, atol=1e-14)
            G = flows.active_generator_xe(system, p, q)
            assert np.allclose(G, Tm @ calA @ np.linalg.inv(Tm), rtol=0, atol=1e-12)
