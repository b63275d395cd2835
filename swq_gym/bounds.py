"""Decay bounds ``||M^k|| <= c r^k``, certified for all ``k >= 0`` (the paper's ``(rho, lambda)``,
``(xi, eta)``, ``(hat rho, hat lambda)``, ``(hat xi, hat eta)``; Appendix "Parameters chosen",
Tables ``table12`` and ``table121``).

The norm is the induced infinity norm (:func:`swq_gym.matrices.inf_norm`). ``k = 0`` is
included (the paper's proofs use ``||M^0|| = 1 <= c``, e.g. the ``i = n - 1`` term of the sum in
the proof of Theorem ``thm1``), so every valid ``c`` is at least 1.

Three tools:

* :func:`certify` -- for a given rate ``r``, the least ``c`` valid for *every* ``k``, with a proof
  (or ``None``);
* :func:`fit` -- choose ``(c, r)`` by a documented rule (least ``r`` whose certified ``c`` is at
  most ``c_max``);
* :func:`check` -- test a given pair (e.g. the paper's printed constants) and say where it fails.

:func:`system_bounds` assembles the four families for a :class:`~swq_gym.model.SwitchedSystem`,
either computed here (``constants="computed"``, the default) or read from the paper's printed
values (``constants="paper"``), always with the check report attached.

Floating point: powers are formed by repeated multiplication with renormalisation (no overflow);
"certified" means certified up to the rounding of those products (relative errors of a few ulps
per step), which the tests' tolerance of ``1e-9`` covers by a wide margin.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, NamedTuple

import numpy as np

from . import matrices as mx
from ._types import FloatArray, JSONDict
from .errors import OptionError
from .matrices import AnalysisError, inf_norm, spectral_radius
from .model import SwitchedSystem

DEFAULT_C_MAX = 2.0
"""Default ``c_max`` of :func:`fit`: the constant (``rho``, ``xi`` ...) may be at most 2."""

DEFAULT_K_CAP = 20000
"""Largest power ``K`` searched by :func:`certify` (and hence :func:`fit`, :func:`check`)."""

DEFAULT_K_MAX = 500
"""Powers ``k = 0..k_max`` that :func:`check` always scans explicitly."""

DEFAULT_RTOL = 1e-9
"""Relative tolerance of :func:`check`: ``||M^k|| <= c r^k (1 + rtol)`` counts as holding."""

CONSTANTS = ("computed", "paper")

FAMILIES = ("rho_lambda", "xi_eta", "rho_hat_lambda_hat", "xi_hat_eta_hat")
"""The four bound families of the paper: ``(rho_p, lambda_p)`` for ``A_p^d``; ``(xi_pq,
eta_pq)`` for ``[A_pq^d(tau_s); 0]`` (``p != q``); ``(hat rho_p, hat lambda_p)`` for
``hat A_p^cl``; ``(hat xi_p, hat eta_p)`` for ``hat A_p^d``."""

__all__ = [
    "BoundError",
    "DecayBound",
    "CheckReport",
    "FamilyBound",
    "FamilyMatrix",
    "SystemBounds",
    "family_matrices",
    "certify",
    "fit",
    "check",
    "system_bounds",
    "DEFAULT_C_MAX",
    "DEFAULT_K_CAP",
    "DEFAULT_K_MAX",
    "DEFAULT_RTOL",
    "FAMILIES",
]


class BoundError(AnalysisError):
    """A decay bound cannot be formed (bad ``c``/``r``, no certificate within the cap ...)."""


# --------------------------------------------------------------------------- results
@dataclass(frozen=True)
class DecayBound:
    """``||M^k|| <= c r^k`` for every ``k >= 0``.

    ``K`` is the power with ``||M^K|| <= r^K`` that proves it (see :func:`certify`);
    ``spectral_radius`` is that of ``M`` (``r`` is never below it); ``rule`` says how ``r`` was
    chosen.
    """

    c: float
    r: float
    K: int
    spectral_radius: float
    rule: str

    def as_dict(self) -> JSONDict:
        return asdict(self)


@dataclass(frozen=True)
class CheckReport:
    """What :func:`check` found for a given pair ``(c, r)``.

    ``holds``: no ``k`` with ``||M^k|| > c r^k (1 + rtol)`` was found. ``certified_all_k``: it
    holds and this is proved for every ``k`` (certificate of :func:`certify`, or a zero power);
    when ``holds`` is true but ``certified_all_k`` false, it was verified only for
    ``k <= k_checked``. ``first_failing_k``, ``norm_at_failure`` (``||M^k||``) and
    ``bound_at_failure`` (``c r^k``) describe the first failure. ``below_spectral_radius``:
    ``r < spectral radius``, so the bound fails for all large ``k`` and no ``c`` can rescue it.
    ``least_c``: the least valid constant for this ``r`` (``None`` if ``r`` is below the
    spectral radius or no certificate was found within the cap). ``worst_ratio`` is
    ``max ||M^k|| / (c r^k)`` over the scanned ``k``, attained at ``worst_k``.
    """

    holds: bool
    certified_all_k: bool
    c: float
    r: float
    spectral_radius: float
    below_spectral_radius: bool
    first_failing_k: int | None
    norm_at_failure: float | None
    bound_at_failure: float | None
    least_c: float | None
    worst_ratio: float
    worst_k: int
    k_checked: int
    message: str

    def as_dict(self) -> JSONDict:
        return asdict(self)


# --------------------------------------------------------------------------- helpers
def _square(M: Any) -> FloatArray:
    a = np.asarray(M, dtype=np.float64)
    if a.ndim != 2 or a.shape[0] != a.shape[1] or a.shape[0] == 0:
        raise BoundError(f"a decay bound needs a non-empty square matrix, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise BoundError("the matrix has a non-finite entry")
    return a


def _positive(value: Any, name: str, allow_zero: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise BoundError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v) or v < 0.0 or (v == 0.0 and not allow_zero):
        raise BoundError(
            f"{name} must be a {'non-negative' if allow_zero else 'positive'} finite number, got {value!r}"
        )
    return v


def _cap(k_cap: Any) -> int:
    if isinstance(k_cap, bool) or not isinstance(k_cap, (int, np.integer)) or k_cap < 1:
        raise BoundError(f"k_cap must be a positive int, got {k_cap!r}")
    return int(k_cap)


def _log_power_norms(M: FloatArray, k_stop: int, r: float | None = None) -> FloatArray:
    """``log ||M^k||`` for ``k = 0, 1, ...`` up to ``k_stop`` (``-inf`` for a zero power).

    Powers are renormalised after every product (``P_k = M^k / ||M^k||``), so nothing overflows.
    If ``r`` is given, stop at the first ``k >= 1`` with ``||M^k|| <= r^k``. After a zero power
    every later power is zero; the array is cut there (its last entry is ``-inf``).
    """
    out = [0.0]
    P = np.eye(M.shape[0])
    scale = 0.0
    log_r = math.log(r) if r is not None else 0.0
    for k in range(1, k_stop + 1):
        P = M @ P
        nrm = float(np.abs(P).sum(axis=1).max())
        if nrm == 0.0 or not math.isfinite(nrm):
            out.append(-math.inf if nrm == 0.0 else math.inf)
            break
        scale += math.log(nrm)
        out.append(scale)
        P /= nrm
        if r is not None and scale <= k * log_r:
            break
    return np.asarray(out)


def _from_log_norms(la: FloatArray, r: float) -> tuple[float, int] | None:
    """The least ``c`` and the power ``K`` of the certificate of :func:`certify`, read from
    ``la[k] = log ||M^k||``; ``None`` if no ``k >= 1`` in ``la`` has ``||M^k|| <= r^k``."""
    ks = np.arange(la.size)
    d = la - ks * math.log(r)  # log(||M^k|| / r^k)
    hit = np.nonzero(d[1:] <= 0.0)[0]
    if hit.size == 0:
        return None
    K = int(hit[0]) + 1
    return float(math.exp(float(d[:K].max()))), K


# --------------------------------------------------------------------------- certify
def certify(M: Any, r: float, k_cap: int = DEFAULT_K_CAP) -> DecayBound | None:
    """Certify ``||M^k|| <= c r^k`` for ALL ``k >= 0`` at the given rate ``r``.

    Search the least ``K`` in ``1..k_cap`` with ``||M^K|| <= r^K`` and set
    ``c = max_{0 <= j < K} ||M^j|| / r^j`` (so ``c >= ||M^0|| = 1``).

    Proof for every ``k``: write ``k = a K + j`` with ``a >= 0`` and ``0 <= j < K``. By
    submultiplicativity of the induced norm,
    ``||M^k|| <= ||M^K||^a ||M^j|| <= (r^K)^a (c r^j) = c r^k``.
    Conversely ``c`` is attained at some ``j < K``, so it is the least constant valid for all
    ``k`` at this ``r`` (the bound is tight).

    Such a ``K`` exists whenever ``r`` exceeds the spectral radius (``||M^k||^{1/k} -> rho(M)``,
    Gelfand), but may exceed ``k_cap`` when ``r`` is very close to it; it can never exist when
    ``r`` is below it (``||M^k|| >= rho(M)^k``). Returns ``None`` in those cases.
    """
    A = _square(M)
    rr = _positive(r, "r")
    cap = _cap(k_cap)
    rho = spectral_radius(A)
    if rr < rho * (1.0 - 1e-9):
        return None
    la = _log_power_norms(A, cap, rr)
    res = _from_log_norms(la, rr)
    if res is None:
        return None
    c, K = res
    return DecayBound(c=c, r=rr, K=K, spectral_radius=rho, rule=f"certify at the given r = {rr:g}")


# --------------------------------------------------------------------------- fit
def fit(
    M: Any,
    c_max: float = DEFAULT_C_MAX,
    r: float | None = None,
    r_max: float | None = None,
    k_cap: int = DEFAULT_K_CAP,
    rtol: float = 1e-6,
) -> DecayBound:
    """Choose ``(c, r)`` with ``||M^k|| <= c r^k`` for every ``k``, certified by :func:`certify`.

    Rule (the paper's Appendix "Parameters chosen": "minimise lambda and eta while keeping rho
    and xi close to 1"): ``r`` is the *least* rate whose certified (least) constant is at most
    ``c_max``; ``c`` is then that certified constant. Default ``c_max = 2``
    (:data:`DEFAULT_C_MAX`).

    How: the least constant ``c(r) = sup_k ||M^k|| / r^k`` is non-increasing in ``r``, equals 1
    at ``r = ||M||`` (``||M^k|| <= ||M||^k``) and blows up as ``r`` falls to the spectral
    radius. So the feasible rates form an interval ``[r*, ||M||]`` and ``r*`` is found by
    bisection on ``(spectral radius, ||M||]`` to relative accuracy ``rtol``; the returned ``r``
    is the feasible end (never below ``r*``). A rate counts as infeasible when its certificate
    needs ``K > k_cap``, so ``r*`` can sit slightly above the true least rate when ``r*`` is very
    close to the spectral radius. ``c_max = 1`` gives ``r = ||M||``; a large ``c_max`` pushes
    ``r`` toward the spectral radius.

    ``r_max`` (optional) caps the rate: if the least rate under ``c_max`` exceeds ``r_max``, the
    rate ``r_max`` is taken instead, with the least constant certified there (then ``c >
    c_max``; the ``rule`` string says so). :func:`system_bounds` uses it to keep ``lambda_p`` and
    ``hat lambda_p`` below 1, as the paper requires (Tables ``table12``, ``table121``).

    With ``r`` given, no search is made: ``c`` is the least constant certified at that ``r``
    (:class:`BoundError` if there is none within ``k_cap``, e.g. ``r`` at or below the spectral
    radius).
    """
    A = _square(M)
    cap = _cap(k_cap)
    if r is not None:
        res = certify(A, r, cap)
        if res is None:
            raise BoundError(
                f"no certificate ||M^k|| <= c r^k at r = {r!r}: the spectral radius is "
                f"{spectral_radius(A):.6g} and no K <= {cap} has ||M^K|| <= r^K"
            )
        return DecayBound(
            res.c,
            res.r,
            res.K,
            res.spectral_radius,
            f"fit: r given (r = {res.r:g}); c = least constant certified for all k",
        )
    cm = _positive(c_max, "c_max")
    if cm < 1.0:
        raise BoundError(f"c_max = {c_max!r} < 1 is impossible: ||M^0|| = 1 <= c for every bound")
    rt = _positive(rtol, "rtol")
    rho = spectral_radius(A)
    rule = (
        f"fit: least r in (spectral radius, ||M||] with certified c <= c_max = {cm:g} "
        f"(bisection, rtol {rt:g}, K <= {cap})"
    )
    norm = inf_norm(A)
    if norm == 0.0:
        return DecayBound(c=1.0, r=0.0, K=1, spectral_radius=rho, rule=rule + "; M = 0")
    la = _log_power_norms(A, cap)

    def feasible(rate: float) -> tuple[float, int] | None:
        res = _from_log_norms(la, rate)
        return res if res is not None and res[0] <= cm else None

    hi = norm
    best = feasible(hi)
    if best is None:  # rounding only: ||M^k|| <= ||M||^k in exact arithmetic
        hi = norm * (1.0 + 1e-9)
        best = feasible(hi)
        if best is None:
            raise BoundError(f"no certificate even at r = ||M|| = {norm:.6g} (rounding?)")
    lo = rho
    for _ in range(200):  # bisection; the cap only matters for (sub)normal-range r
        if not hi - lo > rt * hi:
            break
        mid = 0.5 * (lo + hi)
        if not lo < mid < hi:  # no float strictly between: done
            break
        got = feasible(mid) if mid > 0.0 else None
        if got is not None:
            hi, best = mid, got
        else:
            lo = mid
    if r_max is not None and hi > _positive(r_max, "r_max"):
        capped = certify(A, float(r_max), cap)
        if capped is None:
            raise BoundError(
                f"r_max = {r_max!r} cannot be certified: the spectral radius is {rho:.6g} and no "
                f"K <= {cap} has ||M^K|| <= r_max^K"
            )
        return DecayBound(
            c=capped.c,
            r=capped.r,
            K=capped.K,
            spectral_radius=rho,
            rule=f"{rule}; that r = {hi:.6g} exceeds r_max, so r = r_max = "
            f"{capped.r:.6g} with its least certified c (> c_max)",
        )
    return DecayBound(c=best[0], r=hi, K=best[1], spectral_radius=rho, rule=rule)


# --------------------------------------------------------------------------- check
def check(
    M: Any,
    c: float,
    r: float,
    k_max: int = DEFAULT_K_MAX,
    rtol: float = DEFAULT_RTOL,
    k_cap: int = DEFAULT_K_CAP,
) -> CheckReport:
    """Check ``||M^k|| <= c r^k`` and report where it fails.

    Scans ``k = 0..k_max`` explicitly (``k = 0`` included: it needs ``c >= 1``). Then:

    * ``r`` below the spectral radius: the bound fails for all large ``k`` whatever ``c`` is
      (``||M^k|| >= rho(M)^k``); if no failure was seen up to ``k_max`` the scan goes on to the
      first failure, which comes by ``k = log(c) / log(rho / r) + 1`` (within ``k_cap``).
    * otherwise the certificate of :func:`certify` at this ``r`` gives the least valid
      constant ``least_c``: the pair holds for ALL ``k`` iff ``c >= least_c`` (then
      ``certified_all_k``); if ``c < least_c`` the first failure lies below the certificate's
      ``K`` and is reported even when it is beyond ``k_max``. Without a certificate within
      ``k_cap`` (``r`` very close to the spectral radius), a pass is reported as verified only
      for ``k <= k_checked``.
    """
    A = _square(M)
    cc = _positive(c, "c")
    rr = _positive(r, "r", allow_zero=True)
    if isinstance(k_max, bool) or not isinstance(k_max, (int, np.integer)) or k_max < 0:
        raise BoundError(f"k_max must be a non-negative int, got {k_max!r}")
    cap = max(_cap(k_cap), int(k_max))
    tol = math.log1p(_positive(rtol, "rtol", allow_zero=True))
    rho = spectral_radius(A)
    below = rr < rho * (1.0 - 1e-9)
    log_c = math.log(cc)

    def excess(la: FloatArray) -> FloatArray:
        """``log(||M^k|| / (c r^k))`` for ``k = 0..len(la) - 1``."""
        ks = np.arange(la.size)
        if rr == 0.0:
            lb = np.where(ks == 0, log_c, -math.inf)
        else:
            lb = log_c + ks * math.log(rr)
        with np.errstate(invalid="ignore"):
            d = la - lb
        return np.where(np.isneginf(la), -math.inf, d)

    la = _log_power_norms(A, int(k_max))
    zero_power = bool(np.isneginf(la[-1]))
    least_c: float | None = None
    certified = zero_power
    extra = ""
    d = excess(la)
    fails = np.nonzero(d > tol)[0]
    if fails.size == 0 and not zero_power:
        if below:
            k_star = cap
            if rho > 0.0 and rr > 0.0:
                k_star = min(cap, int(math.ceil(log_c / math.log(rho / rr))) + 2)
            if k_star > la.size - 1:
                la = _log_power_norms(A, k_star)
                d = excess(la)
                fails = np.nonzero(d > tol)[0]
        elif rr > 0.0:
            cert = certify(A, rr, cap)
            if cert is None:
                extra = (
                    f"; no certificate within K <= {cap} (r is very close to the spectral "
                    f"radius): verified only for k <= {la.size - 1}"
                )
            else:
                least_c = cert.c
                if cc * (1.0 + _positive(rtol, "rtol", allow_zero=True)) >= cert.c:
                    certified = True
                else:
                    la = _log_power_norms(A, cert.K)
                    d = excess(la)
                    fails = np.nonzero(d > tol)[0]
    elif not below and rr > 0.0:
        cert_f = certify(A, rr, cap)
        least_c = cert_f.c if cert_f is not None else None
    holds = fails.size == 0 and not (below and not zero_power)
    finite = np.where(np.isfinite(d), d, -math.inf)
    worst_k = int(np.argmax(finite))
    worst_ratio = float(math.exp(finite[worst_k])) if np.isfinite(finite[worst_k]) else 0.0
    first = int(fails[0]) if fails.size else None
    norm_f = bound_f = None
    if first is not None:
        norm_f = float(math.exp(la[first]))
        bound_f = cc * rr**first
    k_checked = int(la.size - 1)
    if holds:
        scope = "for all k (certified)" if certified else f"for k <= {k_checked}"
        msg = f"holds {scope}: ||M^k|| <= {cc:g} * {rr:g}^k" + extra
    else:
        msg = f"FAILS: ||M^k|| <= {cc:g} * {rr:g}^k"
        if first is not None:
            msg += (
                f" is violated first at k = {first}: ||M^{first}|| = {norm_f:.6g} > {bound_f:.6g}"
            )
        if below:
            msg += (
                f"; r = {rr:g} is below the spectral radius {rho:.6g}, so it fails for all "
                "large k; no c can rescue it"
            )
        elif least_c is not None:
            msg += f"; the least valid c at this r is {least_c:.6g}"
    return CheckReport(
        holds=bool(holds),
        certified_all_k=bool(holds and certified),
        c=cc,
        r=rr,
        spectral_radius=rho,
        below_spectral_radius=bool(below),
        first_failing_k=first,
        norm_at_failure=norm_f,
        bound_at_failure=bound_f,
        least_c=least_c,
        worst_ratio=worst_ratio,
        worst_k=worst_k,
        k_checked=k_checked,
        message=msg,
    )


# --------------------------------------------------------------------------- system bounds
@dataclass(frozen=True)
class FamilyBound:
    """One bound ``||M^k|| <= c r^k`` of :func:`system_bounds`.

    ``family`` is one of :data:`FAMILIES`; ``modes`` the 0-based ``(p,)`` or ``(p, q)``;
    ``matrix`` the paper symbol of ``M`` (1-based); ``c_name``/``r_name`` the paper symbols
    (``"rho_1"``/``"lambda_1"``, ``"xi_12"``/``"eta_12"``, ``"rho_hat_1"``/``"lambda_hat_1"``,
    ``"xi_hat_1"``/``"eta_hat_1"``). ``source`` is ``"computed"``, ``"paper"`` or ``"missing"``
    (the paper prints no value: ``c``, ``r`` and ``check`` are then ``None``). ``paper_keys``
    names the ``system.paper_constants`` entries read (``eta_pq`` is read from ``eta_p``).
    ``fit`` is the :class:`DecayBound` of a computed entry.
    """

    family: str
    modes: tuple[int, ...]
    matrix: str
    c_name: str
    r_name: str
    c: float | None
    r: float | None
    source: str
    spectral_radius: float
    check: CheckReport | None
    fit: DecayBound | None = None
    paper_keys: tuple[str, ...] = ()
    note: str = ""

    @property
    def holds(self) -> bool | None:
        """The check verdict (``None`` for a missing entry)."""
        return None if self.check is None else self.check.holds

    def as_dict(self) -> JSONDict:
        return {
            "family": self.family,
            "modes": list(self.modes),
            "matrix": self.matrix,
            "c_name": self.c_name,
            "r_name": self.r_name,
            "c": self.c,
            "r": self.r,
            "source": self.source,
            "spectral_radius": self.spectral_radius,
            "check": None if self.check is None else self.check.as_dict(),
            "fit": None if self.fit is None else self.fit.as_dict(),
            "paper_keys": list(self.paper_keys),
            "note": self.note,
        }


@dataclass(frozen=True)
class SystemBounds:
    """The four families of bounds of one system (:func:`system_bounds`)."""

    system: str
    constants: str
    reading: str
    entries: tuple[FamilyBound, ...]
    options: JSONDict = field(default_factory=dict)

    def family(self, name: str) -> tuple[FamilyBound, ...]:
        if name not in FAMILIES:
            raise OptionError(
                f"unknown value {name!r} for option 'family'; choose one of {list(FAMILIES)}"
            )
        return tuple(e for e in self.entries if e.family == name)

    def get(self, name: str) -> FamilyBound:
        """The entry whose ``c_name`` or ``r_name`` is ``name`` (e.g. ``"lambda_1"``)."""
        for e in self.entries:
            if name in (e.c_name, e.r_name):
                return e
        raise OptionError(f"no bound named {name!r} in {[e.c_name for e in self.entries]}")

    def failing(self) -> tuple[FamilyBound, ...]:
        return tuple(e for e in self.entries if e.check is not None and not e.check.holds)

    def missing(self) -> tuple[FamilyBound, ...]:
        return tuple(e for e in self.entries if e.source == "missing")

    def values(self) -> dict[str, float]:
        """``{c_name: c, r_name: r}`` for every entry that has values (missing ones left out)."""
        out: dict[str, float] = {}
        for e in self.entries:
            if e.c is not None and e.r is not None:
                out[e.c_name] = e.c
                out[e.r_name] = e.r
        return out

    def as_dict(self) -> JSONDict:
        return {
            "system": self.system,
            "constants": self.constants,
            "reading": self.reading,
            "options": dict(self.options),
            "entries": [e.as_dict() for e in self.entries],
        }


class FamilyMatrix(NamedTuple):
    """One matrix ``M`` bounded by a family of :data:`FAMILIES` (see :func:`family_matrices`)."""

    family: str
    modes: tuple[int, ...]
    symbol: str
    c_name: str
    r_name: str
    paper_keys: tuple[str, str]
    M: FloatArray


def family_matrices(system: SwitchedSystem, reading: str = "as-printed") -> list[FamilyMatrix]:
    """Every matrix the paper bounds, in the order of :data:`FAMILIES`: ``A_p^d`` for each
    ``p``; ``[A_pq^d(tau_s); 0]`` for each ``p != q`` (``reading`` as in
    :mod:`swq_gym.matrices`); ``hat A_p^cl``; ``hat A_p^d``. Names are 1-based like
    the paper (``c_name="xi_12"`` for ``modes=(0, 1)``); ``paper_keys`` are the
    ``system.paper_constants`` keys holding the printed ``(c, r)`` (``eta_pq`` is read from
    ``eta_p``)."""
    if reading not in mx.READINGS:
        raise OptionError(
            f"unknown value {reading!r} for option 'reading'; choose one of {list(mx.READINGS)}"
        )
    m = system.n_modes
    tau = system.tau_s

    def per_mode(family: str, symbol: str, c: str, r: str, matrix: Any) -> list[FamilyMatrix]:
        return [FamilyMatrix(family, (p,), symbol.format(i=p + 1), f"{c}_{p + 1}",
                             f"{r}_{p + 1}", (f"{c}_{p + 1}", f"{r}_{p + 1}"), matrix(system, p))
                for p in range(m)]

    out = per_mode("rho_lambda", "A_{i}^d", "rho", "lambda", mx.A_d)
    for p in range(m):
        for q in range(m):
            if p != q:
                i, j = p + 1, q + 1
                out.append(
                    FamilyMatrix(
                        "xi_eta",
                        (p, q),
                        f"[A_{i}{j}^d(tau_s); 0]",
                        f"xi_{i}{j}",
                        f"eta_{i}{j}",
                        (f"xi_{i}{j}", f"eta_{i}"),
                        mx.tilde_A_pq_d(system, p, q, tau, reading),
                    )
                )
    out += per_mode("rho_hat_lambda_hat", "hat A_{i}^cl", "rho_hat", "lambda_hat", mx.hat_A_cl)
    out += per_mode("xi_hat_eta_hat", "hat A_{i}^d", "xi_hat", "eta_hat", mx.hat_A_d)
    return out


def system_bounds(
    system: SwitchedSystem,
    constants: str = "computed",
    reading: str = "as-printed",
    c_max: float = DEFAULT_C_MAX,
    k_max: int = DEFAULT_K_MAX,
    k_cap: int = DEFAULT_K_CAP,
    lambda_below_one: bool = True,
) -> SystemBounds:
    """The paper's four decay-bound families for every mode / pair, each with its check report.

    * ``(rho_p, lambda_p)``: ``||(A_p^d)^k|| <= rho_p lambda_p^k`` (equ_xtk1_ds, table12);
    * ``(xi_pq, eta_pq)``, ``p != q``: ``||[A_pq^d(tau_s); 0]^k|| <= xi_pq eta_pq^k``
      (equ_closed_asy, Appendix "Parameters chosen"); ``reading`` selects the as-printed or
      derived ``tilde calA_pq`` (:mod:`swq_gym.matrices`);
    * ``(hat rho_p, hat lambda_p)``: ``||(hat A_p^cl)^k|| <= hat rho_p hat lambda_p^k``
      (table121);
    * ``(hat xi_p, hat eta_p)``: ``||(hat A_p^d)^k|| <= hat xi_p hat eta_p^k`` (table121).

    ``constants="computed"`` (default): every pair is chosen by :func:`fit` (``c_max``,
    ``k_cap``) and so holds for all ``k``. The paper requires ``0 < lambda_p < 1`` and
    ``0 < hat lambda_p < 1``; with ``lambda_below_one=True`` (default), when the spectral radius
    ``rho(M)`` is below 1 but the least rate under ``c_max`` is not, those two families are
    refitted with ``r_max = (1 + rho(M)) / 2`` (halfway between the spectral radius and 1), which
    raises ``c`` above ``c_max`` (Example A: ``A_1^d`` and ``hat A_1^cl``, ``c`` about 10). ``constants="paper"``: the values printed in the
    paper, from ``system.paper_constants``. The paper prints ``eta`` per mode only (``eta_1``,
    ``eta_2``); ``eta_pq`` is read as ``eta_p`` (``eta_12 = eta_1``), the reading that
    reproduces its ``mu^2_pq = xi_pq eta_pq`` (NOTES.md). A family the paper does not print for
    the example (Example B prints only the hat families) is returned with
    ``source="missing"`` and no values -- nothing is invented. Every entry with values carries
    :func:`check` (``k_max``, ``k_cap``).

    Unknown ``constants`` or ``reading`` raise :class:`~swq_gym.errors.OptionError` naming the
    option.
    """
    if constants not in CONSTANTS:
        raise OptionError(
            f"unknown value {constants!r} for option 'constants'; choose one of {list(CONSTANTS)}"
        )
    if reading not in mx.READINGS:
        raise OptionError(
            f"unknown value {reading!r} for option 'reading'; choose one of {list(mx.READINGS)}"
        )
    entries = []
    printed = system.paper_constants or {}
    for family, modes, symbol, c_name, r_name, keys, M in family_matrices(system, reading):
        rho = spectral_radius(M)
        if constants == "computed":
            b = fit(M, c_max=c_max, k_cap=k_cap)
            contracting = family in ("rho_lambda", "rho_hat_lambda_hat")
            if lambda_below_one and contracting and rho < 1.0 <= b.r:
                b = fit(M, c_max=c_max, r_max=0.5 * (1.0 + rho), k_cap=k_cap)
            rep = check(M, b.c, b.r, k_max=k_max, k_cap=k_cap)
            entries.append(
                FamilyBound(
                    family,
                    modes,
                    symbol,
                    c_name,
                    r_name,
                    b.c,
                    b.r,
                    "computed",
                    rho,
                    rep,
                    fit=b,
                    note=b.rule,
                )
            )
            continue
        if not all(k in printed for k in keys):
            absent = [k for k in keys if k not in printed]
            entries.append(
                FamilyBound(
                    family,
                    modes,
                    symbol,
                    c_name,
                    r_name,
                    None,
                    None,
                    "missing",
                    rho,
                    None,
                    paper_keys=keys,
                    note=f"the paper prints no {', '.join(absent)} for system {system.name!r}",
                )
            )
            continue
        c, r = float(printed[keys[0]]), float(printed[keys[1]])
        rep = check(M, c, r, k_max=k_max, k_cap=k_cap)
        note = "eta_pq read as eta_p (NOTES.md)" if family == "xi_eta" else ""
        entries.append(
            FamilyBound(
                family,
                modes,
                symbol,
                c_name,
                r_name,
                c,
                r,
                "paper",
                rho,
                rep,
                paper_keys=keys,
                note=note,
            )
        )
    return SystemBounds(
        system=system.name,
        constants=constants,
        reading=reading,
        entries=tuple(entries),
        options={
            "c_max": c_max,
            "k_max": k_max,
            "k_cap": k_cap,
            "lambda_below_one": lambda_below_one,
        },
    )
