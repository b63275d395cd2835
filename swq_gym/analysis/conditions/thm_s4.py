"""Theorems ``thm_time`` (Strategy 4, time-triggered: equ_DoS) and ``thm1_ET`` (Strategy 4,
event-triggered: equ_DoS2, n_max < n_min)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..._types import FloatArray
from ...errors import check_positive
from ...model import SwitchedSystem
from ...strategies.decay import Decay
from .base import (
    ConditionResult,
    Inequality,
    _hat_BK,
    _int1,
    _levels,
    _log,
    _names_p,
    _need,
    _options,
    _phi_cached,
    _source,
    resolve_decay,
)


def s4_values(system: SwitchedSystem, N: int, d: Decay) -> dict[str, float]:
    """varphi_1..varphi_5 of Table ``table124`` (= varphi^1, varphi^2 of thm1_ET for the first
    two), as :func:`swq_gym.strategies.s4.s4_constants` (``rho-tilde_p = max(rho-hat_p, 1)`` per
    mode)."""
    m = system.n_modes
    BK = _hat_BK(system)
    rho_t = np.maximum(d.rho_hat, 1.0)
    xi_t = np.maximum(d.xi_hat, 1.0)
    first = rho_t * d.lam_hat + d.rho_hat * BK / N
    later = d.lam_hat + d.rho_hat * BK / N
    with np.errstate(divide="ignore"):
        nb = np.where(d.lam_hat < 1, d.rho_hat * BK / (1.0 - d.lam_hat), np.inf)
    return {
        "varphi_1": float(first.max()),
        "varphi_2": float(later.max()),
        "varphi_3": float((xi_t * d.eta_hat).max()),
        "varphi_4": float(d.eta_hat.max()),
        "varphi_5": float(max(max(d.xi_hat[p], first[p] / later[p], 1.0) for p in range(m))),
        "N_bound": float(nb.max()),
    }


def _s4_common(
    system: SwitchedSystem, N: Any, tau_d: Any, n_min: Any, n_max: Any, constants: Any
) -> tuple[int, float, int, int, Decay]:
    N = _levels(N)
    tau_d = check_positive("tau_d", _need("tau_d", tau_d), " of seconds")
    n_min = _int1("n_min", _need("n_min", n_min))
    n_max = _int1("n_max", _need("n_max", n_max))
    d = resolve_decay(system, constants)
    d.require("rho_hat", "lam_hat", "xi_hat", "eta_hat")
    return N, tau_d, n_min, n_max, d


def _s4_consts(d: Decay, BK: FloatArray, v: dict[str, float]) -> dict[str, float]:
    consts: dict[str, float] = {}
    consts.update(_names_p("rho_hat", d.rho_hat))
    consts.update(_names_p("lambda_hat", d.lam_hat))
    consts.update(_names_p("xi_hat", d.xi_hat))
    consts.update(_names_p("eta_hat", d.eta_hat))
    consts.update(_names_p("||hat B^d K||", BK))
    consts.update(v)
    return consts


def thm_time(
    system: SwitchedSystem,
    N: int,
    tau_d: float,
    n_min: int,
    n_max: int,
    constants: Any = "computed",
    **options: Any,
) -> ConditionResult:
    """Theorem ``thm_time`` (Strategy 4, time-triggered).

    Condition (equ_DoS, strict): ``log(varphi_1 varphi_3) + (n_min - 1) log varphi_2 + (n_max -
    1) log varphi_4 + s log varphi_5 < 0`` with ``s = 1/tau_d`` as printed or ``(n_min + n_max)
    tau_s / tau_d`` (option ``switch_term``). The theorem states no bound on N;
    ``N_bound`` (that of thm1_zero / thm1_ET) is reported for information only.
    ``derived``: the least ``tau_d`` equ_DoS allows.
    """
    opts = _options("thm_time", options)
    N, tau_d, n_min, n_max, d = _s4_common(system, N, tau_d, n_min, n_max, constants)
    return _thm_time_eval(system, N, tau_d, n_min, n_max, d, _source(constants), opts)


def _thm_time_eval(
    system: SwitchedSystem,
    N: int,
    tau_d: float,
    n_min: int,
    n_max: int,
    d: Decay,
    source: str,
    opts: dict[str, Any],
) -> ConditionResult:
    tau = system.tau_s
    v = s4_values(system, N, d)
    calT = (n_min + n_max) * tau
    per = 1.0 if opts["switch_term"] == "as-printed" else calT
    base = (
        _log(v["varphi_1"] * v["varphi_3"])
        + (n_min - 1) * _log(v["varphi_2"])
        + (n_max - 1) * _log(v["varphi_4"])
    )
    sw = _log(v["varphi_5"]) * per
    lhs = base + sw / tau_d
    if sw <= 0:
        tau_d_min = 0.0 if base < 0 else math.inf
    else:
        tau_d_min = sw / -base if base < 0 else math.inf
    consts = _s4_consts(d, _hat_BK(system), v)
    consts["calT"] = calT
    ineq = (
        Inequality(
            "equ_DoS",
            "log(varphi_1 varphi_3) + (n_min-1) log varphi_2 + (n_max-1) "
            "log varphi_4 + "
            + ("(1/tau_d)" if per == 1.0 else "(calT/tau_d)")
            + " log varphi_5 < 0",
            lhs,
            0.0,
            strict=True,
        ),
    )
    return ConditionResult(
        "thm_time",
        "S4-TT",
        system.name,
        source,
        {"N": N, "tau_d": tau_d, "n_min": n_min, "n_max": n_max, "tau_s": tau},
        dict(opts),
        consts,
        ineq,
        {"tau_d_min_equ_DoS": tau_d_min, "equ_DoS_without_switching": base},
        ("thm_time states no bound on N; N_bound is thm1_ET's, for information",),
    )


def thm1_ET(
    system: SwitchedSystem,
    N: int,
    tau_d: float,
    n_min: int,
    n_max: int,
    constants: Any = "computed",
    **options: Any,
) -> ConditionResult:
    """Theorem ``thm1_ET`` (Strategy 4, event-triggered).

    Conditions: ``N >= max_p rho-hat_p ||hat B_p^d K_p|| / (1 - lambda-hat_p)``; ``n_max <
    n_min``; (equ_DoS2) ``(varphi^1)^{calT/tau_d} ((varphi^2)^{calT (1/tau_s - 1/tau_d) - 1}
    varphi^1 + (varphi^2)^{n_min - 1 - calT/tau_d} phi) <= 1`` with ``calT = (n_min + n_max)
    tau_s``; ``phi`` as :func:`swq_gym.strategies.s4._phi` with ``l`` up to ``n_max`` or ``n_max
    - 1`` (option ``phi_l_max``).
    """
    opts = _options("thm1_ET", options)
    N, tau_d, n_min, n_max, d = _s4_common(system, N, tau_d, n_min, n_max, constants)
    return _thm1_ET_eval(system, N, tau_d, n_min, n_max, d, _source(constants), opts)


def _thm1_ET_eval(
    system: SwitchedSystem,
    N: int,
    tau_d: float,
    n_min: int,
    n_max: int,
    d: Decay,
    source: str,
    opts: dict[str, Any],
) -> ConditionResult:
    tau = system.tau_s
    v = s4_values(system, N, d)
    l_max = n_max if opts["phi_l_max"] == "n_max" else n_max - 1
    phi = _phi_cached(system, N, l_max)
    calT = (n_min + n_max) * tau
    v1, v2 = v["varphi_1"], v["varphi_2"]
    lhs = v1 ** (calT / tau_d) * (
        v2 ** (calT * (1.0 / tau - 1.0 / tau_d) - 1.0) * v1 + v2 ** (n_min - 1 - calT / tau_d) * phi
    )
    consts = _s4_consts(d, _hat_BK(system), v)
    consts.update({"varphi^1": v1, "varphi^2": v2, "phi": phi, "calT": calT})
    ineq = (
        Inequality(
            "N >= N_bound",
            "max_p rho_hat_p ||hat B_p^d K_p|| / (1 - lambda_hat_p) <= N (N odd)",
            v["N_bound"],
            float(N),
        ),
        Inequality("n_max < n_min", "n_max < n_min", float(n_max), float(n_min), strict=True),
        Inequality(
            "equ_DoS2",
            "(varphi^1)^(calT/tau_d) ((varphi^2)^(calT(1/tau_s - 1/tau_d)"
            " - 1) varphi^1 + (varphi^2)^(n_min - 1 - calT/tau_d) phi) <= 1",
            lhs,
            1.0,
        ),
    )
    return ConditionResult(
        "thm1_ET",
        "S4-ET",
        system.name,
        source,
        {"N": N, "tau_d": tau_d, "n_min": n_min, "n_max": n_max, "tau_s": tau},
        dict(opts),
        consts,
        ineq,
        {"phi_l_max": l_max},
    )


# --------------------------------------------------------------------------- dispatch
