"""Decay constants used by the update laws of Strategies 2-4, from one source.

``||(A_p^d)^k|| <= rho_p lambda_p^k``, ``||[A_pq^d(tau_s); 0]^k|| <= xi_pq eta_pq^k``,
``||(hat A_p^cl)^k|| <= rhohat_p lambdahat_p^k``, ``||(hat A_p^d)^k|| <= xihat_p etahat_p^k``
(Sec. "Closed-loop System Using Active Controller", table12, table121). ``constants="computed"``
(default) certifies them for every k (:mod:`swq_gym.bounds`); ``constants="paper"``
takes the printed values, which may be invalid (the bound check reports it); a ``.json``
constants file (written by ``swq-gym design --out``, :func:`load_constants`) gives designed
values, each pair certified again on reading.

This is the one place decay constants come from: the laws (strategies) and the analysis
(conditions, design) read them through :func:`decay_constants` and :func:`decay_from_values`.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import bounds as bd
from .._cache import per_system
from .._types import FloatArray
from ..errors import OptionError
from ..model import SwitchedSystem

CONSTANT_SOURCES = ("computed", "paper")
#: The ``format`` field of a constants file (``swq-gym design --out``).
CONSTANTS_FORMAT = "swq-gym-constants/1"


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
    (:func:`load_constants`, which certifies every pair again; cached per file version)."""
    if is_constants_file(source):
        p = Path(str(source))
        stamp = p.stat().st_mtime_ns if p.is_file() else -1
        return per_system(system, ("decay-file", str(p.resolve()), stamp),
                          lambda: load_constants(p, system))
    if source not in CONSTANT_SOURCES:
        raise OptionError(f"constants must be one of {CONSTANT_SOURCES} or a .json constants "
                          f"file (swq-gym design --out), got {source!r}")
    return per_system(system, ("decay", source), lambda: _build(system, source))


def _build(system: SwitchedSystem, source: str) -> Decay:
    sb = bd.system_bounds(system, constants=source)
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


def decay_from_values(
    system: SwitchedSystem, values: Mapping[str, float], eta_pq: str = "p", source: str = "custom"
) -> Decay:
    """A :class:`Decay` from printed-style values (1-based keys ``rho_1``, ``lambda_1``,
    ``xi_12``, ``eta_1`` or ``eta_12``, ``rho_hat_1``, ``lambda_hat_1``, ``xi_hat_1``,
    ``eta_hat_1``). ``eta_pq`` reads ``eta_pq`` from ``eta_p`` (``"p"``) or ``eta_q`` (``"q"``)
    when no ``eta_12``-style key is given. Missing values are NaN (never invented)."""
    m = system.n_modes
    if eta_pq not in ("p", "q"):
        raise OptionError(f"unknown value {eta_pq!r} for option 'eta_pq'; choose one of ['p', 'q']")

    def mode(name: str) -> FloatArray:
        return np.array([float(values.get(f"{name}_{p + 1}", np.nan)) for p in range(m)])

    xi = np.full((m, m), np.nan)
    eta = np.full((m, m), np.nan)
    for p in range(m):
        for q in range(m):
            if p == q:
                continue
            xi[p, q] = float(values.get(f"xi_{p + 1}{q + 1}", np.nan))
            key = f"eta_{p + 1}{q + 1}"
            r = p if eta_pq == "p" else q
            eta[p, q] = float(values.get(key, values.get(f"eta_{r + 1}", np.nan)))
    return Decay(
        source,
        mode("rho"),
        mode("lambda"),
        xi,
        eta,
        mode("rho_hat"),
        mode("lambda_hat"),
        mode("xi_hat"),
        mode("eta_hat"),
        (),
    )


def system_digest(system: SwitchedSystem) -> str:
    """A short hash of the matrices and the sampling period: a constants file is valid only for
    the system it was computed on."""
    d = system.to_dict()
    core = json.dumps({k: d[k] for k in ("tau_s", "A", "B", "K")}, sort_keys=True)
    return hashlib.sha256(core.encode()).hexdigest()[:16]


def is_constants_file(source: Any) -> bool:
    """Whether a ``constants`` value names a file (rather than ``"computed"``/``"paper"``)."""
    return isinstance(source, (str, Path)) and str(source).endswith(".json")


def load_constants(path: str | Path, system: SwitchedSystem) -> Decay:
    """The :class:`Decay` of a constants file written by
    :func:`swq_gym.analysis.design.write_constants`. The file must be for ``system`` (same matrices and ``tau_s``), and
    every ``(c, r)`` pair in it is certified again (:func:`swq_gym.bounds.check`):
    a pair that does not bound its matrix for every ``k`` is an error naming it."""
    p = Path(path)
    if not p.is_file():
        raise OptionError(f"constants file {str(p)!r} does not exist")
    try:
        d = json.loads(p.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise OptionError(f"constants file {str(p)!r} is not valid JSON: {e}") from None
    if not isinstance(d, dict) or d.get("format") != CONSTANTS_FORMAT:
        raise OptionError(f"constants file {str(p)!r} is not a {CONSTANTS_FORMAT!r} file "
                          f"(written by `swq-gym design --out DIR`)")
    if d.get("system_digest") != system_digest(system):
        raise OptionError(f"constants file {str(p)!r} was computed for system "
                          f"{d.get('system')!r} (digest {d.get('system_digest')}), not for "
                          f"system {system.name!r} (digest {system_digest(system)})")
    vals = d.get("constants")
    if not isinstance(vals, dict) or not all(isinstance(v, (int, float)) for v in vals.values()):
        raise OptionError(f"constants file {str(p)!r}: 'constants' must map names to numbers")
    bad = []
    for fm in bd.family_matrices(system, str(d.get("options", {}).get("reading",
                                                                       "as-printed"))):
        if fm.c_name in vals and fm.r_name in vals:
            rep = bd.check(fm.M, float(vals[fm.c_name]), float(vals[fm.r_name]))
            if not rep.holds:
                bad.append(f"{fm.c_name}/{fm.r_name} ({rep.message})")
    if bad:
        raise OptionError(f"constants file {str(p)!r}: these pairs do not bound their matrix "
                          f"for every k: {'; '.join(bad)}")
    base = decay_from_values(system, {k: float(v) for k, v in vals.items()}, source=f"file:{p}")
    return base
