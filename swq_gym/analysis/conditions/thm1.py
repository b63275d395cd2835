"""Theorem ``thm1`` (Strategy 1) and Corollary ``coro1`` (Strategy 1 with switches on the
sampling grid): equ_con1, equ_con2, Lemma ``lemme3``; equ_con1_1, equ_con2_1."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ...errors import OptionError
from ...model import SwitchedSystem
from ...strategies.decay import Decay
from .base import (
    ConditionResult,
    Inequality,
    _active_max,
    _B_d_norms,
    _common,
    _doSD,
    _dwell,
    _gamma1,
    _int1,
    _log,
    _names_p,
    _names_pq,
    _nonneg,
    _options,
    _pairs,
    _s1_base,
    _source,
    resolve_decay,
)


def thm1(
    system: SwitchedSystem,
    N: int,
    tau_d: float,
    tau_D: float,
    T: float,
    kappa: float = 0.5,
    n0: float = 1.0,
    N_max: int = 2,
    constants: Any = "computed",
    **options: Any,
) -> ConditionResult:
    """Theorem ``thm1`` (Strategy 1), with Lemma ``lemme3``'s ``a`` and ``b``.

    Conditions, in the paper's order: ``N > Gamma``; ``rho_p ||B_p^d|| + b < 1`` for every p;
    (equ_con1) ``(tau_s/tau_d) log(Gamma-bar / Gamma^N_max) + (1/T + tau_s/tau_D - 1) log N +
    log Gamma <= log b``; (equ_con2) ``tau_d >= max_pq [(N_max - 1) log(nu_p / mu^3_pq) -
    log(nu-hat_p mu^2_pq mu^1_pq / mu^3_pq)] / log nu_p * tau_s`` (the bound is ``inf`` when
    ``nu_p >= 1``, which no dwell time can compensate). Also ``T > 1`` (Assumption DoSD).

    Constants (table5): ``Gamma_p = ||e^{A_p tau_s}||``, ``Gamma = max Gamma_p``, Gamma^1..3
    (Lemma 1, :func:`~swq_gym.strategies.s1.s1_constants`), ``Gamma-bar = max_{p != q, m in
    [m_min, N_max - 1]} (Gamma^3_pq)^{m-1} Gamma^1_pq``, ``Gamma-bar_2 = max_pq Gamma^2_pq``,
    ``kappa-bar = kappa + tau_s (n0 + 1)``, ``1/T-bar = 1/T + tau_s/tau_D``,
    ``a = N^{kappa-bar / tau_s}``, ``b = (Gamma-bar/Gamma^N_max)^{tau_s/tau_d} N^{1/T-bar}
    Gamma/N`` (option ``b``), ``nu_p = max(lambda_p, rho_p ||B_p^d|| + b)``, ``nu-hat_p =
    max(rho_p lambda_p, rho_p ||B_p^d|| + b)``, ``mu^1_pq = max(mathbb A_pq^d + a Gamma-bar_2,
    mathbb B_pq^d + b + a Gamma-bar_2)``, ``mu^2_pq = max(xi_pq eta_pq, xi_pq ||tilde
    B_pq^d(tau_s)|| + b)``, ``mu^3_pq = max(eta_pq, xi_pq ||tilde B_pq^d(tau_s)|| + b)``.

    Options: see ``OPTIONS["thm1"]``.
    """
    opts = _options("thm1", options)
    N, tau_d, tau_D, T = _common(system, N, tau_d, tau_D, T)
    kappa = _nonneg("kappa", kappa, " of seconds")
    n0 = _nonneg("n0", n0)
    N_max = _int1("N_max", N_max)
    d = resolve_decay(system, constants, opts["eta_pq"])
    d.require("rho", "lam", "xi", "eta")
    return _thm1_eval(system, N, tau_d, tau_D, T, kappa, n0, N_max, d, _source(constants), opts)


def _thm1_eval(
    system: SwitchedSystem,
    N: int,
    tau_d: float,
    tau_D: float,
    T: float,
    kappa: float,
    n0: float,
    N_max: int,
    d: Decay,
    source: str,
    opts: dict[str, Any],
) -> ConditionResult:
    m, tau = system.n_modes, system.tau_s
    base = _s1_base(system)
    G1 = _gamma1(base, N, opts["gamma1_factor"])
    G3 = base.Gamma3
    Gp = base.Gamma
    Gamma = float(Gp.max())
    ms = range(int(opts["gamma_bar_m_min"]), N_max)
    if len(ms) == 0:
        ms = range(0, 1)
    Gbar = max(G3[p, q] ** (mm - 1) * G1[p, q] for p, q in _pairs(m) for mm in ms)
    Gbar2 = float(base.Gamma2.max())
    kbar = kappa + tau * (n0 + 1)
    inv_Tbar = 1.0 / T + tau / tau_D
    a = float(N) ** (kbar / tau)
    b_lemma = (Gbar / Gamma**N_max) ** (tau / tau_d) * float(N) ** inv_Tbar * Gamma / N
    notes: list[str] = []
    if opts["b"] == "lemma":
        b = b_lemma
        notes.append(
            "b from Lemma lemme3's formula: equ_con1 then holds with equality by "
            "construction; the binding DoS condition is rho_p ||B_p^d|| + b < 1"
        )
    elif opts["b"] == "printed":
        if "b" not in system.paper_constants:
            raise OptionError(
                f"option b='printed': the paper prints no b for system "
                f"{system.name!r}; use b='lemma' or a number"
            )
        b = float(system.paper_constants["b"])
    else:
        b = float(opts["b"])
    Bd = _B_d_norms(system)
    rBd = d.rho * Bd
    nu = np.maximum(d.lam, rBd + b)
    nu_hat = np.maximum(d.rho * d.lam, rBd + b)
    AA, _ = _active_max(system, opts["reading"], opts["tilde_A_columns"])
    BB, Bt = _active_max(system, opts["reading"], opts["tilde_B_columns"])
    mu1 = np.maximum(AA + a * Gbar2, BB + b + a * Gbar2)
    mu2 = np.maximum(d.xi * d.eta, d.xi * Bt + b)
    mu3 = np.maximum(d.eta, d.xi * Bt + b)
    dwell = np.full((m, m), np.nan)
    for p, q in _pairs(m):
        num = (N_max - 1) * _log(nu[p] / mu3[p, q]) - _log(
            nu_hat[p] * mu2[p, q] * mu1[p, q] / mu3[p, q]
        )
        dwell[p, q] = _dwell(-num, -_log(nu[p]), tau)  # num / log(nu) = (-num) / (-log nu)
    tau_d_min = float(np.nanmax(dwell))
    lhs1 = (
        (tau / tau_d) * _log(Gbar / Gamma**N_max) + (inv_Tbar - 1.0) * math.log(N) + math.log(Gamma)
    )
    consts: dict[str, float] = {}
    consts.update(_names_p("Gamma", Gp))
    consts["Gamma"] = Gamma
    consts.update(_names_pq("Gamma1_hat", base.Gamma1_hat, diag=True))
    consts.update(_names_pq("Gamma2", base.Gamma2, diag=True))
    consts.update(_names_pq("Gamma1", G1, diag=True))
    consts.update(_names_pq("Gamma3", G3, diag=True))
    consts.update(
        {
            "Gamma_bar": float(Gbar),
            "Gamma_bar_2": Gbar2,
            "kappa_bar": kbar,
            "1/T_bar": inv_Tbar,
            "a": a,
            "b": b,
            "b_lemma": b_lemma,
        }
    )
    consts.update(_names_p("rho", d.rho))
    consts.update(_names_p("lambda", d.lam))
    consts.update(_names_pq("xi", d.xi))
    consts.update(_names_pq("eta", d.eta))
    consts.update(_names_p("||B^d||", Bd))
    consts.update(_names_p("rho||B^d||", rBd))
    consts.update(_names_p("nu", nu))
    consts.update(_names_p("nu_hat", nu_hat))
    consts.update(_names_pq("AA^d", AA))
    consts.update(_names_pq("BB^d", BB))
    consts.update(_names_pq("||tilde B^d(tau_s)||", Bt))
    consts.update(_names_pq("mu1", mu1))
    consts.update(_names_pq("mu2", mu2))
    consts.update(_names_pq("mu3", mu3))
    ineq = (
        Inequality("N > Gamma", "Gamma < N (N odd)", Gamma, float(N), strict=True),
        Inequality(
            "rho||B^d||+b<1",
            "max_p rho_p ||B_p^d|| + b < 1",
            float(np.max(rBd + b)),
            1.0,
            strict=True,
        ),
        Inequality(
            "equ_con1",
            "(tau_s/tau_d) log(Gamma_bar/Gamma^N_max) + (1/T + tau_s/tau_D"
            " - 1) log N + log Gamma <= log b",
            lhs1,
            _log(b),
        ),
        Inequality(
            "equ_con2",
            "max_pq [(N_max-1) log(nu_p/mu3_pq) - log(nu_hat_p mu2_pq "
            "mu1_pq/mu3_pq)] / log(nu_p) * tau_s <= tau_d",
            tau_d_min,
            tau_d,
            note=""
            if math.isfinite(tau_d_min)
            else "some nu_p >= 1: the Lyapunov function does not decrease in synchronous "
            "stages, no dwell time satisfies equ_con2",
        ),
        _doSD(T),
    )
    derived: dict[str, Any] = {"tau_d_min_equ_con2": tau_d_min}
    derived.update(_names_pq("tau_d_min_equ_con2", dwell))
    derived["b_max"] = float(1.0 - np.max(rBd))
    return ConditionResult(
        "thm1",
        "S1",
        system.name,
        source,
        {
            "N": N,
            "tau_d": tau_d,
            "tau_D": tau_D,
            "T": T,
            "kappa": kappa,
            "n0": n0,
            "N_max": N_max,
            "tau_s": tau,
        },
        dict(opts),
        consts,
        ineq,
        derived,
        tuple(notes),
    )


# --------------------------------------------------------------------------- Corollary coro1
def coro1(
    system: SwitchedSystem,
    N: int,
    tau_d: float,
    tau_D: float,
    T: float,
    N_max: int = 2,
    constants: Any = "computed",
    **options: Any,
) -> ConditionResult:
    """Corollary ``coro1`` (Strategy 1, switches only at sampling instants).

    Conditions: ``N > Gamma``; (equ_con1_1) ``(N_max tau_s / tau_d) log(Gamma-hat / Gamma) +
    (1/T + tau_s/tau_D - 1) log N + log Gamma <= 0``; (equ_con2_1) ``tau_d >= max_pq
    [log(rho_p xi_pq) + N_max log(eta_pq / lambda_p)] / (-log lambda_p) * tau_s``; ``T > 1``.
    ``Gamma-hat = max Gamma^3_pq`` (option ``gamma_hat_pairs``).

    ``derived``: the printed form ``c0 + (1/T + tau_s/tau_D - 1) log N <= 0`` (``c0 =
    equ_con1_1_constant``, ``log N = equ_con1_1_log_N``) and the least ``tau_D`` it allows at
    this ``T`` (``tau_D_min``, ``inf`` when no ``tau_D`` does).
    """
    opts = _options("coro1", options)
    N, tau_d, tau_D, T = _common(system, N, tau_d, tau_D, T)
    N_max = _int1("N_max", N_max)
    d = resolve_decay(system, constants, opts["eta_pq"])
    d.require("rho", "lam", "xi", "eta")
    return _coro1_eval(system, N, tau_d, tau_D, T, N_max, d, _source(constants), opts)


def _coro1_eval(
    system: SwitchedSystem,
    N: int,
    tau_d: float,
    tau_D: float,
    T: float,
    N_max: int,
    d: Decay,
    source: str,
    opts: dict[str, Any],
) -> ConditionResult:
    m, tau = system.n_modes, system.tau_s
    base = _s1_base(system)
    Gp, G3 = base.Gamma, base.Gamma3
    Gamma = float(Gp.max())
    if opts["gamma_hat_pairs"] == "all":
        Ghat = float(G3.max())
    else:
        Ghat = max(float(G3[p, q]) for p, q in _pairs(m))
    logN = math.log(N)
    c0 = (N_max * tau / tau_d) * _log(Ghat / Gamma) + math.log(Gamma)
    lhs1 = c0 + (1.0 / T + tau / tau_D - 1.0) * logN
    dwell = np.full((m, m), np.nan)
    for p, q in _pairs(m):
        num = _log(d.rho[p] * d.xi[p, q]) + N_max * _log(d.eta[p, q] / d.lam[p])
        dwell[p, q] = _dwell(num, -_log(d.lam[p]), tau)
    tau_d_min = float(np.nanmax(dwell))
    den = 1.0 - 1.0 / T - c0 / logN  # tau_s/tau_D <= den
    tau_D_min = tau / den if den > 0 else math.inf
    consts: dict[str, float] = {}
    consts.update(_names_p("Gamma", Gp))
    consts["Gamma"] = Gamma
    consts.update(_names_pq("Gamma3", G3, diag=True))
    consts["Gamma_hat"] = Ghat
    consts.update(_names_p("rho", d.rho))
    consts.update(_names_p("lambda", d.lam))
    consts.update(_names_pq("xi", d.xi))
    consts.update(_names_pq("eta", d.eta))
    ineq = (
        Inequality("N > Gamma", "Gamma < N (N odd)", Gamma, float(N), strict=True),
        Inequality(
            "equ_con1_1",
            "(N_max tau_s/tau_d) log(Gamma_hat/Gamma) + (1/T + "
            "tau_s/tau_D - 1) log N + log Gamma <= 0",
            lhs1,
            0.0,
        ),
        Inequality(
            "equ_con2_1",
            "max_pq [log(rho_p xi_pq) + N_max log(eta_pq/lambda_p)] / "
            "(-log lambda_p) * tau_s <= tau_d",
            tau_d_min,
            tau_d,
            note="" if math.isfinite(tau_d_min) else "some lambda_p >= 1",
        ),
        _doSD(T),
    )
    derived: dict[str, Any] = {
        "equ_con1_1_constant": c0,
        "equ_con1_1_log_N": logN,
        "equ_con1_1_form": f"{c0:.4f} + (1/T + tau_s/tau_D - 1) {logN:.4f} <= 0",
        "tau_D_min": tau_D_min,
        "tau_d_min_equ_con2_1": tau_d_min,
    }
    derived.update(_names_pq("tau_d_min_equ_con2_1", dwell))
    return ConditionResult(
        "coro1",
        "S1-cor",
        system.name,
        source,
        {"N": N, "tau_d": tau_d, "tau_D": tau_D, "T": T, "N_max": N_max, "tau_s": tau},
        dict(opts),
        consts,
        ineq,
        derived,
    )


# --------------------------------------------------------------------------- Theorem thm1_ori
