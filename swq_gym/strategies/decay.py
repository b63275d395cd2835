"""Decay constants used by the update laws of Strategies 2-4, from one source.

``||(A_p^d)^k|| <= rho_p lambda_p^k``, ``||[A_pq^d(tau_s); 0]^k|| <= xi_pq eta_pq^k``,
``||(hat A_p^cl)^k|| <= rhohat_p lambdahat_p^k``, ``||(hat A_p^d)^k|| <= xihat_p etahat_p^k``
(Sec. "Closed-loop System Using Active Controller", table12, table121). ``constants="computed"``
(default) certifies them for every k (:mod:`swq_gym.analysis.bounds`); ``constants="paper"``
takes the printed values, which may be invalid (the bound check reports it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._cache import per_system
from .._types import FloatArray
from ..errors import OptionError
from ..model import SwitchedSystem

CONSTANT_SOURCES = ("computed", "paper")


@dataclass(frozen=True)
class Decay:
    """Per mode (0-based) and per pair ``[p][q]``; NaN where the source has no value."""

    source: str
    rho: FloatArray
    lam: FloatArray
    xi: FloatArray
    eta: FloatArray
    rho_hat: FloatArray
    lam_hat: FloatArray
    xi_hat: FloatArray
    eta_hat: FloatArray
    failing: tuple[str, ...]  # bounds whose check fails (paper constants)

    def require(self, *names: str) -> None:
        """Raise if a family the law needs is missing from the source."""
        for name in names:
            arr = getattr(self, name)
            vals = arr[~np.eye(arr.shape[0], dtype=bool)] if arr.ndim == 2 else arr
            if np.any(~np.isfinite(vals)):
                raise OptionError(
                    f"constants={self.source!r}: the paper prints no {name} for this example; "
                    "use constants='computed'"
                )


def decay_constants(system: SwitchedSystem, source: str = "computed") -> Decay:
    """The decay constants of ``system`` from ``source`` (cached per system): ``"computed"``,
    ``"paper"``, or the path of a ``.json`` constants file written by ``swq-gym design --out``
    (:func:`swq_gym.analysis.design.load_constants`, which certifies every pair again)."""
    if isinstance(source, str) and source.endswith(".json"):
        from ..analysis.design import decay_for

        return decay_for(system, source)
    if source not in CONSTANT_SOURCES:
        raise OptionError(f"constants must be one of {CONSTANT_SOURCES} or a .json constants "
                          f"file (swq-gym design --out), got {source!r}")
    return per_system(system, ("decay", source), lambda: _build(system, source))


def _build(system: SwitchedSystem, source: str) -> Decay:
    from ..analysis.bounds import system_bounds

    sb = system_bounds(system, constants=source)
    vals = sb.values()
    m = system.n_modes
    nan = np.full(m, np.nan)

    def per_mode(name: str) -> FloatArray:
        out = nan.copy()
        for p in range(m):
            out[p] = vals.get(f"{name}_{p + 1}", np.nan)
        return out

    def per_pair(name: str) -> FloatArray:
        out = np.full((m, m), np.nan)
        for p in range(m):
            for q in range(m):
                if p != q:
                    out[p, q] = vals.get(f"{name}_{p + 1}{q + 1}", np.nan)
        return out

    failing = tuple(e.c_name + "/" + e.r_name for e in sb.failing())
    return Decay(source, per_mode("rho"), per_mode("lambda"), per_pair("xi"), per_pair("eta"),
                 per_mode("rho_hat"), per_mode("lambda_hat"), per_mode("xi_hat"),
                 per_mode("eta_hat"), failing)
