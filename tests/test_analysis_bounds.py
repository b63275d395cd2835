"""Tests of swq_gym.analysis: the paper's discrete-time matrices and the decay bounds
``||M^k|| <= c r^k`` (certify / fit / check / system_bounds)."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.integrate import quad_vec
from scipy.linalg import expm

from swq_gym import matrices as mx
from swq_gym import systems
from swq_gym.analysis import (
    FAMILIES,
    BoundError,
    SystemBounds,
    certify,
    check,
    family_matrices,
    fit,
    inf_norm,
    spectral_radius,
    system_bounds,
)
from swq_gym.errors import OptionError
from swq_gym.flows import Flows, abar

RTOL = 1e-9


@cache
def bounds_of(name: str, constants: str, reading: str = "as-printed") -> SystemBounds:
    return system_bounds(systems.get(name), constants=constants, reading=reading)


def power_norms(M: np.ndarray, k_max: int) -> np.ndarray:
    """||M^k|| for k = 0..k_max by plain repeated multiplication (independent of the library)."""
    out = np.empty(k_max + 1)
    P = np.eye(M.shape[0])
    for k in range(k_max + 1):
        out[k] = np.abs(P).sum(axis=1).max()
        P = M @ P
    return out


def assert_bound(M: np.ndarray, c: float, r: float, k_max: int) -> None:
    norms = power_norms(M, k_max)
    bound = c * r ** np.arange(k_max + 1)
    bad = np.nonzero(norms > bound * (1 + RTOL) + 1e-300)[0]
    assert bad.size == 0, f"fails at k = {bad[0]}: {norms[bad[0]]} > {bound[bad[0]]}"


square = st.integers(1, 4).flatmap(
    lambda n: arrays(np.float64, (n, n), elements=st.floats(-2.0, 2.0, allow_nan=False))
)


# --------------------------------------------------------------------------- certify / fit
@settings(max_examples=40, deadline=None)
@given(M=square, margin=st.floats(0.01, 1.0))
def test_certify_random_matrices_hold_for_k_up_to_200(M: np.ndarray, margin: float) -> None:
    r = spectral_radius(M) * (1.0 + margin) + 1e-3
    b = certify(M, r)
    assume(b is not None)
    assert b is not None
    assert b.c >= 1.0 and b.r == r and 1 <= b.K
    assert_bound(M, b.c, b.r, 200)
    # c is the least constant: it is attained at some j < K
    ratios = power_norms(M / r, b.K)  # ||M^j|| / r^j, no overflow
    assert ratios[b.K] <= 1.0 + 1e-9
    assert np.max(ratios[: b.K]) == pytest.approx(b.c, rel=1e-9)


@settings(max_examples=25, deadline=None)
@given(M=square, c_max=st.floats(1.0, 5.0))
def test_fit_random_matrices_certified(M: np.ndarray, c_max: float) -> None:
    b = fit(M, c_max=c_max)
    assert b.c <= c_max * (1 + 1e-12)
    assert b.r >= b.spectral_radius * (1 - 1e-9)
    if b.r > 0:
        assert_bound(M, b.c, b.r, 200)
        assert check(M, b.c, b.r, k_max=200).holds


def test_fit_rule_least_rate_under_c_max() -> None:
    M = np.array([[0.9, 1.0], [0.0, 0.8]])  # non-normal: transient growth
    b = fit(M, c_max=2.0)
    assert b.c <= 2.0 and b.spectral_radius == pytest.approx(0.9)
    slower = certify(M, b.r * (1 - 1e-4))
    assert slower is None or slower.c > 2.0  # a smaller rate needs a larger constant
    assert fit(M, c_max=1.0).r == pytest.approx(inf_norm(M), rel=1e-5)
    assert fit(M, c_max=50.0).r < b.r
    given_r = fit(M, r=0.95)
    assert given_r.r == 0.95 and given_r.c == certify(M, 0.95).c  # type: ignore[union-attr]
    capped = fit(M, c_max=2.0, r_max=0.95)
    assert capped.r == 0.95 and capped.c > 2.0 and "r_max" in capped.rule
    assert set(b.as_dict()) == {"c", "r", "K", "spectral_radius", "rule"}
    with pytest.raises(BoundError, match="c_max"):
        fit(M, c_max=0.5)
    with pytest.raises(BoundError, match="no certificate"):
        fit(M, r=0.85)


# --------------------------------------------------------------------------- check
def test_rate_below_spectral_radius_fails_forever() -> None:
    M = np.array([[1.0, 0.5], [0.0, 0.5]])  # spectral radius 1
    assert certify(M, 0.99) is None
    rep = check(M, c=100.0, r=0.99, k_max=100)
    # 100 * 0.99^k < ||M^k|| >= 1 from k = 459 on: found beyond k_max
    assert not rep.holds and not rep.certified_all_k and rep.below_spectral_radius
    assert rep.first_failing_k is not None and rep.first_failing_k > 100
    assert rep.norm_at_failure > rep.bound_at_failure  # type: ignore[operator]
    assert "no c can rescue it" in rep.message
    norms = power_norms(M, rep.first_failing_k)
    k = rep.first_failing_k
    assert norms[k] > 100 * 0.99**k and np.all(norms[:k] <= 100 * 0.99 ** np.arange(k))


def test_check_constant_too_small_and_certified_pass() -> None:
    M = np.array([[0.5, 1.0], [0.0, 0.5]])  # Jordan block: ||M^k|| = (k + 0.5) 0.5^(k-1)...
    least = certify(M, 0.6)
    assert least is not None
    bad = check(M, c=least.c * 0.9, r=0.6, k_max=2)
    assert not bad.holds and not bad.below_spectral_radius
    assert bad.least_c == pytest.approx(least.c)
    k = bad.first_failing_k
    assert k is not None and power_norms(M, k)[k] > least.c * 0.9 * 0.6**k
    good = check(M, c=least.c, r=0.6, k_max=10)
    assert good.holds and good.certified_all_k
    # k = 0 needs c >= 1
    zero = check(M, c=0.5, r=0.9)
    assert not zero.holds and zero.first_failing_k == 0
    # nilpotent: certified through the zero power even at r = 0
    nil = check(np.array([[0.0, 2.0], [0.0, 0.0]]), c=2.0, r=1.0)
    assert nil.holds and nil.certified_all_k


# --------------------------------------------------------------------------- matrices
@pytest.mark.parametrize("name", ["A", "B", "C"])
def test_van_loan_B_d_matches_quadrature(name: str) -> None:
    s = systems.get(name)
    tau = s.tau_s
    for p, mode in enumerate(s.modes):
        F, G = abar(s, p, p), mode.B @ mode.K

        def integrand(t: float, F=F, G=G, A=mode.A) -> np.ndarray:
            return expm(F * (tau - t)) @ G @ expm(A * t)

        ref, _ = quad_vec(integrand, 0.0, tau, epsabs=1e-14, epsrel=1e-13)
        np.testing.assert_allclose(mx.B_d(s, p), ref, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(mx.B_d(s, p, reading="derived"), -mx.B_d(s, p))
        np.testing.assert_allclose(mx.A_d(s, p), expm(F * tau), rtol=1e-13, atol=1e-15)


def test_block_matrices_as_printed_and_derived() -> None:
    s = systems.get("A")
    n = s.n_x
    p, q = 0, 1
    Ap, Bp, Kp, Kq = s.modes[p].A, s.modes[p].B, s.modes[p].K, s.modes[q].K
    a_pq, a_qq = abar(s, p, q), abar(s, q, q)
    T = mx.cal_A_tilde(s, p, q)
    np.testing.assert_array_equal(T[:n, :n], Ap + Bp @ Kq)
    np.testing.assert_array_equal(T[:n, n:], Bp @ Kq)
    np.testing.assert_array_equal(T[n:, :n], a_pq - a_qq)  # Pi^1
    np.testing.assert_array_equal(T[n:, n:], Bp @ Kq - a_qq)  # Pi^2
    Td = mx.cal_A_tilde(s, p, q, reading="derived")
    np.testing.assert_array_equal(Td[:n, n:], -Bp @ Kq)
    np.testing.assert_array_equal(Td[n:, n:], a_qq - Bp @ Kq)
    Bar = mx.cal_A_bar(s, p)
    np.testing.assert_array_equal(Bar[:n, :n], Ap)
    np.testing.assert_array_equal(Bar[:n, n:], Bp @ Kp)
    np.testing.assert_array_equal(Bar[n:, :n], 0.0)
    np.testing.assert_array_equal(mx.cal_A_bar(s, p, "derived")[:n, :n], abar(s, p, p))
    tb = 0.4 * s.tau_s
    A_pq = mx.A_pq_d(s, p, q, tb)
    assert A_pq.shape == (n, 2 * n)
    ref = (expm(T * tb) @ expm(Bar * (s.tau_s - tb)))[:n]
    np.testing.assert_allclose(A_pq, ref, rtol=1e-13, atol=1e-15)
    np.testing.assert_array_equal(mx.B_pq_d(s, p, q, tb), A_pq)
    tA = mx.tilde_A_pq_d(s, p, q, tb)
    assert tA.shape == (2 * n, 2 * n)
    np.testing.assert_array_equal(tA[:n], A_pq)
    np.testing.assert_array_equal(tA[n:], 0.0)
    np.testing.assert_array_equal(mx.tilde_B_pq_d(s, p, q, tb), tA)
    e_part = mx.tilde_B_pq_d(s, p, q, tb, columns="e")
    np.testing.assert_array_equal(e_part[:n, :n], 0.0)
    np.testing.assert_array_equal(e_part[:n, n:], A_pq[:, n:])
    x_part = mx.tilde_A_pq_d(s, p, q, tb, columns="x")
    np.testing.assert_array_equal(x_part[:n, n:], 0.0)
    assert not np.allclose(
        mx.tilde_A_pq_d(s, p, q, s.tau_s), mx.tilde_A_pq_d(s, p, q, s.tau_s, reading="derived")
    )


@pytest.mark.parametrize("name", ["A", "C"])
def test_derived_reading_is_the_exact_flow(name: str) -> None:
    s = systems.get(name)
    n, tau = s.n_x, s.tau_s
    flows = Flows(s)
    for p, q in [(0, 1), (1, 0)]:
        for tb in (0.25 * tau, 0.7 * tau):
            segs = ((q, tau - tb), (p, tb))  # old mode q until t_s, then plant mode p
            np.testing.assert_allclose(
                mx.A_pq_d(s, p, q, tb, reading="derived"),
                flows.active(segs, q)[:n],
                rtol=1e-12,
                atol=1e-14,
            )
            ZOH = flows.passive(segs)
            np.testing.assert_allclose(
                mx.hat_A_pq_d(s, p, q, tb, reading="derived"), ZOH[:n, :n], rtol=1e-12, atol=1e-14
            )
            np.testing.assert_allclose(
                mx.hat_B_pq_d(s, p, q, tb), ZOH[:n, n:], rtol=1e-12, atol=1e-14
            )
            printed = mx.hat_A_pq_d(s, p, q, tb)
            np.testing.assert_allclose(
                printed, expm(s.modes[p].A * tb + s.modes[q].A * (tau - tb)), rtol=1e-13, atol=1e-15
            )
            assert not np.allclose(printed, ZOH[:n, :n], rtol=0, atol=1e-12)  # sum != product
        np.testing.assert_allclose(
            mx.A_pq_d(s, p, q, tau, reading="derived"),
            flows.active(((p, tau),), q)[:n],
            rtol=1e-12,
            atol=1e-14,
        )
        # tbar = tau: both readings of hat A_pq^d are e^{A_p tau_s}
        np.testing.assert_allclose(mx.hat_A_pq_d(s, p, q, tau), mx.hat_A_d(s, p), rtol=1e-12)
        np.testing.assert_allclose(
            mx.hat_A_pq_cl(s, p, q, tau),
            mx.hat_A_d(s, p) + mx.hat_B_d(s, p) @ s.modes[q].K,
            rtol=1e-12,
            atol=1e-14,
        )
    for p in range(s.n_modes):
        Ad, Bd = mx.hat_A_d(s, p), mx.hat_B_d(s, p)
        np.testing.assert_allclose(Ad, expm(s.modes[p].A * tau), rtol=1e-13)
        np.testing.assert_allclose(mx.hat_A_cl(s, p), Ad + Bd @ s.modes[p].K, rtol=1e-13)


def test_inf_norm_and_bad_arguments() -> None:
    assert inf_norm(np.array([[1.0, -2.0, 0.5], [3.0, 0.0, -0.25]])) == 3.5
    s = systems.get("A")
    with pytest.raises(OptionError, match="'reading'"):
        mx.A_pq_d(s, 0, 1, 0.01, reading="paper")
    with pytest.raises(OptionError, match="'columns'"):
        mx.tilde_A_pq_d(s, 0, 1, 0.01, columns="u")
    with pytest.raises(OptionError, match="'constants'"):
        system_bounds(s, constants="printed")
    with pytest.raises(OptionError, match="'reading'"):
        system_bounds(s, reading="sum")
    with pytest.raises(mx.AnalysisError, match="mode index q = 2"):
        mx.A_pq_d(s, 0, 2, 0.01)
    with pytest.raises(mx.AnalysisError, match="tbar"):
        mx.hat_A_pq_d(s, 0, 1, 2 * s.tau_s)


# --------------------------------------------------------------------------- paper constants
@pytest.mark.parametrize("name", ["A", "C"])
def test_paper_printed_constants_checked(name: str) -> None:
    sb = bounds_of(name, "paper")
    assert not sb.missing()
    failing = sb.failing()
    print(f"\nExample {name}: printed pairs that fail ||M^k|| <= c r^k:")
    for e in failing:
        ch = e.check
        assert ch is not None
        below = f" (r below spectral radius {ch.spectral_radius:.6g})"
        print(
            f"  {e.c_name}={e.c}, {e.r_name}={e.r} for {e.matrix}: first k = "
            f"{ch.first_failing_k}, ||M^k|| = {ch.norm_at_failure:.6g} > {ch.bound_at_failure:.6g}"
            + (below if ch.below_spectral_radius else "")
        )
        # the failure is real: recompute it independently
        M = {f.c_name: f.M for f in family_matrices(systems.get(name))}[e.c_name]
        k = ch.first_failing_k
        assert k is not None
        assert power_norms(M, k)[k] > e.c * e.r**k  # type: ignore[operator]
    assert len(failing) >= 1
    if name == "A":  # NOTES.md: some lambda are below the spectral radius
        assert any(e.check.below_spectral_radius and e.r_name.startswith("lambda") for e in failing)  # type: ignore[union-attr]
    for e in sb.entries:
        assert e.source == "paper" and e.check is not None
        if e.family == "xi_eta":
            assert e.paper_keys == (e.c_name, "eta_" + str(e.modes[0] + 1))  # eta_pq = eta_p


def test_paper_constants_failing_families_across_examples() -> None:
    fams = {e.family for name in "AC" for e in bounds_of(name, "paper").failing()}
    # NOTES.md: several (rho, lambda), (rho-hat, lambda-hat), (xi-hat, eta-hat) pairs fail
    assert {"rho_lambda", "rho_hat_lambda_hat", "xi_hat_eta_hat"} <= fams


def test_paper_constants_example_b_missing_families_not_invented() -> None:
    sb = bounds_of("B", "paper")
    missing = {e.family for e in sb.missing()}
    assert missing == {"rho_lambda", "xi_eta"}
    for e in sb.missing():
        assert e.c is None and e.r is None and e.check is None and "prints no" in e.note
    checked = [e for e in sb.entries if e.source == "paper"]
    assert {e.family for e in checked} == {"rho_hat_lambda_hat", "xi_hat_eta_hat"}
    print(
        "\nExample B:",
        [
            (e.c_name, e.check.holds, e.check.first_failing_k)  # type: ignore[union-attr]
            for e in checked
        ],
    )


# --------------------------------------------------------------------------- computed bounds
@pytest.mark.parametrize("name", ["A", "B", "C"])
def test_computed_bounds_pass_their_own_check(name: str) -> None:
    sb = bounds_of(name, "computed")
    s = systems.get(name)
    mats = {f.c_name: f.M for f in family_matrices(s)}
    assert {e.family for e in sb.entries} == set(FAMILIES)
    assert len(sb.entries) == 3 * s.n_modes + s.n_modes * (s.n_modes - 1)
    for e in sb.entries:
        assert e.source == "computed" and e.c is not None and e.r is not None
        assert e.check is not None and e.check.holds and e.check.certified_all_k
        rep = check(mats[e.c_name], e.c, e.r, k_max=500)
        assert rep.holds and rep.k_checked >= 500
        assert_bound(mats[e.c_name], e.c, e.r, 500)
        assert e.r >= e.spectral_radius * (1 - 1e-9)
        if e.family in ("rho_lambda", "rho_hat_lambda_hat") and e.spectral_radius < 1:
            assert e.r < 1  # the paper requires 0 < lambda < 1
    assert sb.values()[sb.entries[0].c_name] == sb.entries[0].c
    assert sb.as_dict()["entries"][0]["check"]["holds"] is True
