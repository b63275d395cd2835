"""Theorem ``thm1_zero`` (Strategy 3): equ_con1_zero, with Lemma ``lemma5``'s constants
(Table ``table122``, computed by :func:`swq_gym.strategies.s3.s3_constants`)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from ...model import SwitchedSystem
from ...strategies.decay import Decay
from ...strategies.s3 import s3_constants
from .base import (
    ConditionResult,
    Inequality,
    _common,
    _doSD,
    _hat_BK,
    _log,
    _names_p,
    _names_pq,
    _options,
    _pairs,
    _source,
    resolve_decay,
)


def thm1_zero(
    system: SwitchedSystem,
    N: int,
    tau_d: float,
    tau_D: float,
    T: float,
    constants: Any = "computed",
    **options: Any,
) -> ConditionResult:
    """Theorem ``thm1_zero`` (Strategy 3), constants of Lemma ``lemma5`` / Table ``table122``.

    Conditions: ``N >= max_p rho-hat_p ||hat B_p^d K_p|| / (1 - lambda-hat_p)``;
    (equ_con1_zero) ``(1/tau_d) log(U~/U~2) + (1/tau_D) log(U~1 xi-bar/U~2) + (1/(T tau_s) +
    1/tau_D) log(eta-bar/U~2) + log(U~2)/tau_s <= 0`` with ``U~ = max_pq max(Upsilon-hat_pq
    xi-tilde_p, Upsilon^3_pq Upsilon^1_p / Upsilon^2_p)``, ``U~i = max_p Upsilon^i_p``,
    ``xi-bar = max_p max(xi-hat_p, 1)``, ``eta-bar = max_p eta-hat_p``; ``T > 1``.

    ``derived``: the coefficients of ``1/tau_d``, ``1/tau_D``, ``1/T`` and the constant term,
    and the least ``tau_d`` equ_con1_zero allows at this ``(tau_D, T)``.
    """
    opts = _options("thm1_zero", options)
    N, tau_d, tau_D, T = _common(system, N, tau_d, tau_D, T)
    d = resolve_decay(system, constants)
    d.require("rho_hat", "lam_hat", "xi_hat", "eta_hat")
    return _thm1_zero_eval(system, N, tau_d, tau_D, T, d, _source(constants), opts)


def s3_values(system: SwitchedSystem, N: int, d: Decay, opts: Mapping[str, Any]) -> dict[str, Any]:
    """Upsilon^1..4, Upsilon-hat, xi-tilde and the maxima of Theorem thm1_zero for ``d``; the
    table122 constants are read from :func:`swq_gym.strategies.s3.s3_constants`, the one place
    they are computed."""
    m = system.n_modes
    c = s3_constants(system, N, constants=d, hat_A_pq=opts["hat_A_pq"],
                     upsilon3=opts["upsilon3"], upsilon4=opts["upsilon4"])
    BK = _hat_BK(system)
    U1, U2, U3, U4, U_hat, xi_t = c.U1, c.U2, c.U3, c.U4, c.U_hat, c.xi_tilde
    pairs = (
        [(p, q) for p in range(m) for q in range(m)]
        if opts["upsilon_tilde_pairs"] == "all"
        else _pairs(m)
    )
    Ut = max(max(U_hat[p, q] * xi_t[p], U3[p, q] * U1[p] / U2[p]) for p, q in pairs)
    with np.errstate(divide="ignore"):
        nb = np.where(d.lam_hat < 1, d.rho_hat * BK / (1.0 - d.lam_hat), np.inf)
    return {
        "BK": BK,
        "U1": U1,
        "U2": U2,
        "U3": U3,
        "U4": U4,
        "U_hat": U_hat,
        "xi_tilde": xi_t,
        "U_tilde": float(Ut),
        "U1_tilde": float(U1.max()),
        "U2_tilde": float(U2.max()),
        "xi_bar": float(xi_t.max()),
        "eta_bar": float(d.eta_hat.max()),
        "N_bound": float(nb.max()),
    }


def _thm1_zero_eval(
    system: SwitchedSystem,
    N: int,
    tau_d: float,
    tau_D: float,
    T: float,
    d: Decay,
    source: str,
    opts: dict[str, Any],
) -> ConditionResult:
    tau = system.tau_s
    v = s3_values(system, N, d, opts)
    Ut, U1t, U2t = v["U_tilde"], v["U1_tilde"], v["U2_tilde"]
    c_d = _log(Ut / U2t)
    c_D = _log(U1t * v["xi_bar"] / U2t) + _log(v["eta_bar"] / U2t)
    c_T = _log(v["eta_bar"] / U2t) / tau
    c_0 = _log(U2t) / tau
    lhs = c_d / tau_d + c_D / tau_D + c_T / T + c_0
    rest = c_D / tau_D + c_T / T + c_0
    if c_d <= 0:
        tau_d_min = 0.0 if rest <= 0 else math.inf
    else:
        tau_d_min = c_d / -rest if rest < 0 else math.inf
    consts: dict[str, float] = {}
    consts.update(_names_p("rho_hat", d.rho_hat))
    consts.update(_names_p("lambda_hat", d.lam_hat))
    consts.update(_names_p("xi_hat", d.xi_hat))
    consts.update(_names_p("eta_hat", d.eta_hat))
    consts.update(_names_p("||hat B^d K||", v["BK"]))
    consts.update(_names_p("xi_tilde", v["xi_tilde"]))
    consts.update(_names_p("Upsilon1", v["U1"]))
    consts.update(_names_p("Upsilon2", v["U2"]))
    consts.update(_names_pq("Upsilon3", v["U3"], diag=True))
    consts.update(_names_pq("Upsilon4", v["U4"], diag=True))
    consts.update(_names_pq("Upsilon_hat", v["U_hat"], diag=True))
    consts.update(
        {
            "Upsilon_tilde": Ut,
            "Upsilon_tilde1": U1t,
            "Upsilon_tilde2": U2t,
            "xi_bar": v["xi_bar"],
            "eta_bar": v["eta_bar"],
            "N_bound": v["N_bound"],
        }
    )
    ineq = (
        Inequality(
            "N >= N_bound",
            "max_p rho_hat_p ||hat B_p^d K_p|| / (1 - lambda_hat_p) <= N (N odd)",
            v["N_bound"],
            float(N),
        ),
        Inequality(
            "equ_con1_zero",
            "(1/tau_d) log(U~/U~2) + (1/tau_D) log(U~1 xi_bar/U~2) + "
            "(1/(T tau_s) + 1/tau_D) log(eta_bar/U~2) + log(U~2)/tau_s <= 0",
            lhs,
            0.0,
        ),
        _doSD(T),
    )
    derived = {
        "equ_con1_zero_coef_tau_d": c_d,
        "equ_con1_zero_coef_tau_D": c_D,
        "equ_con1_zero_coef_T": c_T,
        "equ_con1_zero_const": c_0,
        "tau_d_min_equ_con1_zero": tau_d_min,
    }
    return ConditionResult(
        "thm1_zero",
        "S3",
        system.name,
        source,
        {"N": N, "tau_d": tau_d, "tau_D": tau_D, "T": T, "tau_s": tau},
        dict(opts),
        consts,
        ineq,
        derived,
    )


# --------------------------------------------------------------------------- Strategy 4
