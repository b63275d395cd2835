"""Theorem ``thm1_ori`` (Strategy 2): equ_con1_origin, equ_con2_origin, with Lemma
``lemma4``'s constants (Table ``tab6``, computed by :func:`swq_gym.strategies.s2.s2_constants`)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..._types import FloatArray
from ...model import SwitchedSystem
from ...strategies.decay import Decay
from ...strategies.s2 import s2_constants, s2_matrix_terms
from .base import (
    ConditionResult,
    Inequality,
    _active_max,
    _common,
    _doSD,
    _dwell,
    _int1,
    _log,
    _names_p,
    _names_pq,
    _options,
    _pairs,
    _source,
    resolve_decay,
)


def thm1_ori(
    system: SwitchedSystem,
    N: int,
    tau_d: float,
    tau_D: float,
    T: float,
    N_max: int = 2,
    n_max: int = 18,
    constants: Any = "computed",
    **options: Any,
) -> ConditionResult:
    """Theorem ``thm1_ori`` (Strategy 2), constants of Lemma ``lemma4`` / Table ``tab6``.

    Conditions: ``N >= max_p rho_p ||B_p^d|| / (1 - lambda_p)``; (equ_con1_origin)
    ``(1/tau_d) (log(L5/L6) + N_max log(L6/L3)) + (1/tau_D) log(L1/L2) + (1/(T tau_s) +
    1/tau_D) log(L3/L2) + (1/tau_s) log L2 <= 0`` with ``L_i = Lambda-bar^i`` (max over p for
    1-3, over p != q for 5-6); (equ_con2_origin) ``tau_d >= max_pq [log(rho_p xi_pq mathbb
    A_pq^d) + N_max (log eta_pq - log lambda_p)] / (-log lambda_p) * tau_s``; ``T > 1``.

    ``derived``: the printed form ``c_D / tau_D + c_T / T <= r`` of equ_con1_origin at this
    ``tau_d`` (``equ_con1_origin_coef_tau_D``, ``..._coef_T``, ``..._rhs``), so Example C's
    ``0.1071/tau_D + 0.3208/T <= 0.0627`` can be read off, and the least ``tau_d`` equ_con1_origin
    allows at this ``(tau_D, T)``.
    """
    opts = _options("thm1_ori", options)
    N, tau_d, tau_D, T = _common(system, N, tau_d, tau_D, T)
    N_max = _int1("N_max", N_max)
    n_max = _int1("n_max", n_max)
    d = resolve_decay(system, constants, opts["eta_pq"])
    d.require("rho", "lam", "xi", "eta")
    return _thm1_ori_eval(system, N, tau_d, tau_D, T, N_max, n_max, d, _source(constants), opts)


def s2_values(
    system: SwitchedSystem, N: int, n_max: int, d: Decay, opts: Mapping[str, Any]
) -> dict[str, FloatArray]:
    """Lambda^1..6, Psi-bar, Psi-underbar of Lemma lemma4 for the decay constants ``d``: read
    from :func:`swq_gym.strategies.s2.s2_constants`, the one place they are computed (the
    theorem's ``lambda6_reading`` is the strategy's option of that name)."""
    c = s2_constants(system, N, n_max, constants=d, psi_l_min=int(opts["psi_l_min"]),
                     lambda4=opts["lambda4"], lambda5_mode=opts["lambda5_mode"],
                     lambda6_reading=opts["lambda6_reading"])
    L6 = c.L6.copy()
    np.fill_diagonal(L6, np.nan)  # the theorem reads Lambda^6_pq for p != q only
    return {"Bd": s2_matrix_terms(system, opts["lambda4"], opts["lambda6_reading"]).Bd,
            "L1": c.L1, "L2": c.L2, "L3": c.L3, "L4": c.L4, "L5": c.L5, "L6": L6,
            "Psi_bar": c.Psi_bar, "Psi_under": c.Psi_under}


def _thm1_ori_eval(
    system: SwitchedSystem,
    N: int,
    tau_d: float,
    tau_D: float,
    T: float,
    N_max: int,
    n_max: int,
    d: Decay,
    source: str,
    opts: dict[str, Any],
) -> ConditionResult:
    m, tau = system.n_modes, system.tau_s
    v = s2_values(system, N, n_max, d, opts)
    Bd = v["Bd"]
    off = ~np.eye(m, dtype=bool)
    L1b, L2b, L3b = float(v["L1"].max()), float(v["L2"].max()), float(v["L3"].max())
    L5b, L6b = float(v["L5"][off].max()), float(v["L6"][off].max())
    with np.errstate(divide="ignore"):
        nb = np.where(d.lam < 1, d.rho * Bd / (1.0 - d.lam), np.inf)
    N_bound = float(nb.max())
    c_d = _log(L5b / L6b) + N_max * _log(L6b / L3b)
    c_D = _log(L1b / L2b) + _log(L3b / L2b)
    c_T = _log(L3b / L2b) / tau
    c_0 = _log(L2b) / tau
    lhs1 = c_d / tau_d + c_D / tau_D + c_T / T + c_0
    rhs_form = -c_0 - c_d / tau_d
    AA, _ = _active_max(system, opts["reading"], opts["tilde_A_columns"])
    dwell = np.full((m, m), np.nan)
    for p, q in _pairs(m):
        num = _log(d.rho[p] * d.xi[p, q] * AA[p, q]) + N_max * (_log(d.eta[p, q]) - _log(d.lam[p]))
        dwell[p, q] = _dwell(num, -_log(d.lam[p]), tau)
    tau_d_min = float(np.nanmax(dwell))
    rest = c_D / tau_D + c_T / T + c_0
    if c_d <= 0:
        tau_d_con1 = 0.0 if rest <= 0 else math.inf
    else:
        tau_d_con1 = c_d / -rest if rest < 0 else math.inf
    consts: dict[str, float] = {}
    consts.update(_names_p("rho", d.rho))
    consts.update(_names_p("lambda", d.lam))
    consts.update(_names_pq("xi", d.xi))
    consts.update(_names_pq("eta", d.eta))
    consts.update(_names_p("||B^d||", Bd))
    consts.update(_names_p("Lambda1", v["L1"]))
    consts.update(_names_p("Lambda2", v["L2"]))
    consts.update(_names_p("Psi_bar", v["Psi_bar"]))
    consts.update(_names_p("Psi_under", v["Psi_under"]))
    consts.update(_names_p("Lambda3", v["L3"]))
    consts.update(_names_pq("Lambda4", v["L4"], diag=True))
    consts.update(_names_pq("Lambda5", v["L5"], diag=True))
    consts.update(_names_pq("Lambda6", v["L6"]))
    consts.update(
        {
            "Lambda_bar1": L1b,
            "Lambda_bar2": L2b,
            "Lambda_bar3": L3b,
            "Lambda_bar5": L5b,
            "Lambda_bar6": L6b,
            "N_bound": N_bound,
        }
    )
    consts.update(_names_pq("AA^d", AA))
    ineq = (
        Inequality(
            "N >= N_bound", "max_p rho_p ||B_p^d|| / (1 - lambda_p) <= N (N odd)", N_bound, float(N)
        ),
        Inequality(
            "equ_con1_origin",
            "(1/tau_d)(log L5/L6 + N_max log L6/L3) + (1/tau_D) log "
            "L1/L2 + (1/(T tau_s) + 1/tau_D) log L3/L2 + (1/tau_s) log L2 <= 0",
            lhs1,
            0.0,
        ),
        Inequality(
            "equ_con2_origin",
            "max_pq [log(rho_p xi_pq AA_pq) + N_max (log eta_pq - "
            "log lambda_p)] / (-log lambda_p) * tau_s <= tau_d",
            tau_d_min,
            tau_d,
            note="" if math.isfinite(tau_d_min) else "some lambda_p >= 1",
        ),
        _doSD(T),
    )
    derived: dict[str, Any] = {
        "equ_con1_origin_coef_tau_d": c_d,
        "equ_con1_origin_coef_tau_D": c_D,
        "equ_con1_origin_coef_T": c_T,
        "equ_con1_origin_const": c_0,
        "equ_con1_origin_rhs": rhs_form,
        "equ_con1_origin_form": f"{c_D:.4f}/tau_D + {c_T:.4f}/T <= {rhs_form:.4f}",
        "tau_d_min_equ_con1_origin": tau_d_con1,
        "tau_d_min_equ_con2_origin": tau_d_min,
    }
    derived.update(_names_pq("tau_d_min_equ_con2_origin", dwell))
    return ConditionResult(
        "thm1_ori",
        "S2",
        system.name,
        source,
        {
            "N": N,
            "tau_d": tau_d,
            "tau_D": tau_D,
            "T": T,
            "N_max": N_max,
            "n_max": n_max,
            "tau_s": tau,
        },
        dict(opts),
        consts,
        ineq,
        derived,
    )


# --------------------------------------------------------------------------- Theorem thm1_zero
