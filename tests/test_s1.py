"""swq_gym.strategies.s1.s1_constants: Lemma 1's constants (lemma1, table5).

Norms are the paper's: induced infinity norm (max absolute row sum). Block matrices are rebuilt
here from the system matrices, independently of swq_gym.flows.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from swq_gym import strategies, systems
from swq_gym.errors import OptionError
from swq_gym.strategies.s1 import s1_constants


def norm_inf(M) -> float:
    return float(np.abs(np.asarray(M)).sum(axis=1).max())


def calA(system, p, q):
    """calA_pq = [[A_p, B_p K_q], [0, A_q + B_q K_q]] (equ_asy_error_asy)."""
    mp, mq = system.modes[p], system.modes[q]
    n = system.n_x
    return np.block([[mp.A, mp.B @ mq.K], [np.zeros((n, n)), mq.A + mq.B @ mq.K]])


def calA_hat(system, q):
    mq = system.modes[q]
    n = system.n_x
    a = mq.A + mq.B @ mq.K
    return np.block([[a, np.zeros((n, n))], [np.zeros((n, n)), a]])


@pytest.fixture(scope="module")
def consts():
    """s1_constants is costly (thousands of expm): compute each case once."""
    out = {}
    for name in ("A", "C"):
        s = systems.get(name)
        out[name, "lemma"] = s1_constants(s, 3, "lemma")
        out[name, "proof"] = s1_constants(s, 3, "proof")
    return out


def test_example_a_gamma_printed(consts):
    """Example A, Strategy 1: "N > 1.1541" with Gamma = max_p ||e^{A_p tau_s}||."""
    c = consts["A", "lemma"]
    assert round(float(c.Gamma.max()), 4) == 1.1541


def test_example_c_gamma_printed(consts):
    """Example C, Strategy 1: "N > 1.2393" (the same bound, Gamma = max_p ||e^{A_p tau_s}||)."""
    c = consts["C", "lemma"]
    assert round(float(c.Gamma.max()), 4) == 1.2393


@pytest.mark.parametrize("name", ["A", "C"])
def test_gamma_p_is_open_loop_norm(consts, name):
    s = systems.get(name)
    c = consts[name, "lemma"]
    for p, mode in enumerate(s.modes):
        assert c.Gamma[p] == pytest.approx(norm_inf(expm(mode.A * s.tau_s)), rel=1e-12)


@pytest.mark.parametrize("name", ["A", "C"])
def test_gamma1_factor_lemma_vs_proof(consts, name):
    """Gamma^1 = Gamma-hat^1 + Gamma^2 N/(N-1) (lemma) or (N-1)/N (proof); nothing else moves."""
    lem, prf = consts[name, "lemma"], consts[name, "proof"]
    N = 3
    assert lem.gamma1_factor == "lemma" and prf.gamma1_factor == "proof"
    assert np.array_equal(lem.Gamma1_hat, prf.Gamma1_hat)
    assert np.array_equal(lem.Gamma2, prf.Gamma2)
    assert np.array_equal(lem.Gamma3, prf.Gamma3)
    diff = lem.Gamma1 - prf.Gamma1
    assert np.allclose(diff, lem.Gamma2 * (N / (N - 1) - (N - 1) / N), rtol=1e-13, atol=1e-15)
    assert np.allclose(lem.Gamma1, lem.Gamma1_hat + lem.Gamma2 * N / (N - 1), rtol=1e-13)
    assert np.all(diff > 0)


@pytest.mark.parametrize("name", ["A", "C"])
def test_gamma_max_over_tbar_bounds_its_endpoints_and_grid(consts, name):
    """Gamma-hat^1_pq = max_tbar ||e^{calA_pq tbar} e^{calA_qq (tau - tbar)}|| is at least the
    function at tbar = 0 and tbar = tau_s, and at every point of an independent grid; likewise
    Gamma^2_pq for ||... - e^{calA-hat_q tau}||. Gamma^3_pq = ||e^{calA_pq tau_s}||."""
    s = systems.get(name)
    c = consts[name, "lemma"]
    tau = s.tau_s
    for p in range(2):
        for q in range(2):
            Apq, Aqq, hat = calA(s, p, q), calA(s, q, q), expm(calA_hat(s, q) * tau)

            def M(t, Apq=Apq, Aqq=Aqq):
                return expm(Apq * t) @ expm(Aqq * (tau - t))

            at0, at_tau = norm_inf(expm(Aqq * tau)), norm_inf(expm(Apq * tau))
            assert c.Gamma1_hat[p, q] >= at0 * (1 - 1e-12)
            assert c.Gamma1_hat[p, q] >= at_tau * (1 - 1e-12)
            grid = np.linspace(0.0, tau, 41)
            g1 = max(norm_inf(M(t)) for t in grid)
            g2 = max(norm_inf(M(t) - hat) for t in grid)
            assert c.Gamma1_hat[p, q] >= g1 * (1 - 1e-9)
            assert c.Gamma2[p, q] >= g2 * (1 - 1e-9)
            # and no gross over-estimate: within 1% of the grid maximum
            assert c.Gamma1_hat[p, q] <= g1 * 1.01
            assert c.Gamma2[p, q] <= g2 * 1.01 + 1e-12
            assert c.Gamma3[p, q] == pytest.approx(at_tau, rel=1e-12)
            assert 0.0 <= c.tbar_argmax[p, q] <= tau


@pytest.mark.parametrize("name", ["A", "C"])
def test_transition_matrices_kept(consts, name):
    s = systems.get(name)
    c = consts[name, "lemma"]
    for p in range(2):
        for q in range(2):
            assert np.allclose(c.Phi_cal[p][q], expm(calA(s, p, q) * s.tau_s), rtol=1e-12,
                               atol=1e-14)
        mq = s.modes[p]
        assert np.allclose(c.Phi_cl[p], expm((mq.A + mq.B @ mq.K) * s.tau_s), rtol=1e-12,
                           atol=1e-14)


def test_as_dict_is_json_ready(consts):
    import json
    d = consts["A", "lemma"].as_dict()
    back = json.loads(json.dumps(d))
    assert back["N"] == 3 and back["gamma1_factor"] == "lemma"
    assert np.array_equal(np.array(back["Gamma1_pq"]), consts["A", "lemma"].Gamma1)


def test_unknown_gamma1_factor_rejected():
    with pytest.raises(OptionError, match="gamma1_factor.*'paper'"):
        s1_constants(systems.get("B"), 3, "paper")


@pytest.mark.parametrize("N", [2, 0])
def test_bad_levels_rejected(N):
    with pytest.raises(OptionError, match="odd"):
        s1_constants(systems.get("B"), N)


def test_one_level_needs_the_proof_factor():
    with pytest.raises(OptionError, match="N = 1"):
        s1_constants(systems.get("B"), 1, "lemma")


def test_strategy_registry():
    assert {"S1", "S1-cor"} <= set(strategies.names())
    sp = strategies.spec("S1")
    assert sp.loop == "active" and sp.ack
    assert "cor_n" in strategies.spec("S1-cor").options and "cor_n" not in sp.options
    with pytest.raises(OptionError, match="unknown strategy 'S9'"):
        strategies.spec("S9")
    with pytest.raises(OptionError, match=r"unknown keyword argument\(s\) \['colour'\]"):
        strategies.build("S1", systems.get("B"), 3, 1.0, colour="red")
