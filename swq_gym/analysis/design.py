"""Design synthesis: the reverse of :func:`~swq_gym.analysis.conditions.check`.

Given a plant and a strategy, which quantizer size ``N``, dwell time ``tau_d`` and DoS budget does
the strategy's theorem certify, and with which decay constants?

**Decay constants chosen to serve the theorem.** Every decay bound of the paper is a pair
``(c, r)`` with ``||M^k|| <= c r^k`` for all ``k`` (``(rho_p, lambda_p)`` for ``A_p^d``, ``(xi_pq,
eta_pq)`` for ``[A_pq^d(tau_s); 0]``, ``(hat rho_p, hat lambda_p)`` for ``hat A_p^cl``, ``(hat
xi_p, hat eta_p)`` for ``hat A_p^d``; equ_xtk1_ds, equ_closed_asy, Tables table12 and table121).
For one matrix the valid pairs form a family: for every rate ``r`` above the spectral radius the
least valid constant is ``c(r) = sup_k ||M^k|| / r^k`` (:func:`~swq_gym.bounds.certify`,
which proves it for every ``k``). The paper's Appendix "Parameters chosen" picks one point of
each family by a fixed rule ("minimise lambda while keeping rho close to 1";
:func:`~swq_gym.bounds.fit`, the ``"appendix"`` rule here). The theorems do not need that
point: any point of each family is valid. Rule ``"optimised"`` (default) picks, for every matrix
the theorem uses, the point that minimises the theorem's condition margins: coordinate descent
over a grid of :data:`RATES` rates per family (the appendix point included, and the start), the
objective being, in this order, the sum of the scaled excesses of the failing conditions
(``margin / max(1, |rhs|)``, an infinite one counting :data:`INF_PENALTY`), then the worst scaled
margin. The search is a heuristic: ``certified: true`` is a proof (the returned constants are
certified for every ``k`` and every condition holds at them; :func:`check` with them passes), and
``certified: false`` means that no point of the searched grid certifies the setting.

**What can be left free** (:func:`design`):

* nothing: is the setting certified by some constants, and with which margins;
* ``N``: the least odd ``N`` that certifies (doubling, then bisection, assuming that a setting
  certified at ``N`` stays certified at larger ``N``; the answer's ``N - 2`` is evaluated and
  reported);
* ``tau_d``: the least dwell time (geometric scan, then bisection to relative ``1e-4``);
* ``budget``: the largest DoS budget at the given ``N`` and ``tau_d``, as the Pareto front over its
  two parameters: for ``(tau_D, T)`` (S1, S1-cor, S2, S3) the least ``T`` at each ``tau_D`` of a
  grid; for ``(n_min, n_max)`` (S4-TT, S4-ET) the least ``n_min`` at each ``n_max``.

Where nothing certifies, :attr:`Design.blocking` names the conditions that fail at the most
favourable end of the searched range and says whether a larger ``N`` moves them at all (a
condition whose margin does not change with ``N`` is one no ``N`` can repair).

The chosen constants can be written to a JSON file (:func:`write_constants`), read back with
:func:`load_constants` (every pair is certified again on reading), and passed to ``swq-gym check
--constants FILE`` and to the strategies (``--option constants=FILE``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import bounds as bd
from .._cache import per_system
from .._io import atomic_write_text
from .._types import FloatArray, JSONDict
from ..errors import OptionError
from ..model import SwitchedSystem
from ..strategies.decay import (
    CONSTANTS_FORMAT,
    decay_from_values,
    load_constants,
    system_digest,
)
from .conditions import ConditionResult, check, default_params, theorem_of

__all__ = [
    "RULES",
    "FREE",
    "Design",
    "FrontPoint",
    "design",
    "optimise_constants",
    "write_constants",
    "load_constants",
    "system_digest",
    "budget_names",
]

RULES = ("optimised", "appendix")
"""How the decay constants are chosen: minimise the margins (default) or the appendix rule."""

FREE = ("none", "N", "tau_d", "budget")
"""What :func:`design` may leave free."""

RATES = 24
"""Rates tried per decay-bound family (plus the appendix rule's own rate)."""

INF_PENALTY = 1e6
"""Excess counted for a failing condition whose margin is infinite or NaN."""

MAX_SWEEPS = 4
"""Coordinate-descent sweeps over the families (stops earlier when a sweep improves nothing)."""

N_LIMIT = 20001
"""Largest ``N`` searched when ``N`` is free."""


_FAMILIES: dict[str, tuple[str, ...]] = {
    "thm1": ("rho_lambda", "xi_eta"),
    "coro1": ("rho_lambda", "xi_eta"),
    "thm1_ori": ("rho_lambda", "xi_eta"),
    "thm1_zero": ("rho_hat_lambda_hat", "xi_hat_eta_hat"),
    "thm_time": ("rho_hat_lambda_hat", "xi_hat_eta_hat"),
    "thm1_ET": ("rho_hat_lambda_hat", "xi_hat_eta_hat"),
}
"""The decay-bound families each theorem's conditions read (tests check this against the
constants each :class:`~swq_gym.analysis.conditions.ConditionResult` reports)."""

_CONTRACTING = ("rho_lambda", "rho_hat_lambda_hat")  # the paper requires lambda < 1 there


def budget_names(strategy: str) -> tuple[str, str]:
    """The two DoS-budget parameters of ``strategy``: ``("tau_D", "T")`` or ``("n_min",
    "n_max")``."""
    return ("n_min", "n_max") if theorem_of(strategy) in ("thm_time", "thm1_ET") else ("tau_D", "T")


# --------------------------------------------------------------------------- the families
@dataclass(frozen=True)
class _Curve:
    """The candidate points ``(c(r), r)`` of one matrix's family of valid bounds."""

    family: str
    c_name: str
    r_name: str
    symbol: str
    spectral_radius: float
    rates: FloatArray
    cs: FloatArray
    Ks: tuple[int, ...]
    start: int  # index of the appendix rule's point


def _curves(system: SwitchedSystem, families: tuple[str, ...], reading: str) -> list[_Curve]:
    def build() -> list[_Curve]:
        appendix = _appendix(system, reading)
        out = []
        for fm in bd.family_matrices(system, reading):
            if fm.family not in families:
                continue
            entry = appendix.get(fm.c_name)
            la = bd._log_power_norms(fm.M, bd.DEFAULT_K_CAP)
            rho = bd.spectral_radius(fm.M)
            hi = bd.inf_norm(fm.M)
            if fm.family in _CONTRACTING and rho < 1.0:
                hi = min(hi, 1.0 - 1e-9)
            cand = [float(entry.r)] if entry.r is not None else []
            if hi > rho:
                gaps = np.geomspace(1e-4, 1.0, RATES) * (hi - rho)
                cand += [float(rho + g) for g in gaps]
            pts: dict[float, tuple[float, int]] = {}
            for r in cand:
                if r <= 0.0:
                    continue
                got = bd._from_log_norms(la, r)
                if got is not None:
                    pts[r] = got
            rates = np.array(sorted(pts))
            start = int(np.argmin(np.abs(rates - entry.r))) if entry.r is not None else 0
            out.append(_Curve(fm.family, fm.c_name, fm.r_name, fm.symbol, rho, rates,
                              np.array([pts[r][0] for r in rates]),
                              tuple(pts[r][1] for r in rates), start))
        return out

    return per_system(system, ("design-curves", families, reading), build)


def _values(system: SwitchedSystem, curves: list[_Curve], idx: list[int],
            reading: str) -> dict[str, float]:
    """Printed-style values: the chosen points, the appendix rule's for every other family."""
    vals = _appendix_values(system, reading)
    for cv, i in zip(curves, idx):
        vals[cv.c_name] = float(cv.cs[i])
        vals[cv.r_name] = float(cv.rates[i])
    return vals


def _appendix(system: SwitchedSystem, reading: str) -> bd.SystemBounds:
    """The appendix rule's bounds (:func:`~swq_gym.bounds.system_bounds`), cached."""
    return per_system(system, ("design-appendix", reading),
                      lambda: bd.system_bounds(system, "computed", reading))


def _appendix_values(system: SwitchedSystem, reading: str) -> dict[str, float]:
    return _appendix(system, reading).values()


# --------------------------------------------------------------------------- the objective
def _key(res: ConditionResult) -> tuple[int, float, float]:
    """Sort key of a verdict: certified first; then the summed scaled excess of the failing
    conditions; then the worst scaled margin."""
    excess = 0.0
    for i in res.inequalities:
        if i.holds:
            continue
        m = i.margin
        s = m / max(1.0, abs(i.rhs)) if math.isfinite(i.rhs) else m
        excess += max(s, 1e-15) if math.isfinite(s) else INF_PENALTY
    wm = res.worst_margin
    return (0 if res.passed else 1, excess, wm if math.isfinite(wm) else INF_PENALTY)


@dataclass(frozen=True)
class _Opt:
    result: ConditionResult
    values: dict[str, float]
    idx: tuple[int, ...]
    evaluations: int


def _reading(theorem: str, options: Mapping[str, Any]) -> str:
    if theorem in ("thm1", "thm1_ori"):
        return str(options.get("reading", "as-printed"))
    return "as-printed"


def optimise_constants(system: SwitchedSystem, strategy: str, params: Mapping[str, Any],
                       options: Mapping[str, Any] | None = None, rule: str = "optimised",
                       start: tuple[int, ...] | None = None, until_certified: bool = False,
                       ) -> _Opt:
    """The decay constants (printed-style values) that minimise the margins of ``strategy``'s
    theorem at ``params`` (every parameter given; none filled in), and the verdict there.

    ``rule="appendix"`` evaluates the appendix rule's constants only. ``start`` is a starting
    point (indices into the families, from an earlier call); ``until_certified`` stops as soon as
    some point certifies.
    """
    if rule not in RULES:
        raise OptionError(f"unknown value {rule!r} for option 'rule'; choose one of {list(RULES)}")
    opts = dict(options or {})
    theorem = theorem_of(strategy)
    reading = _reading(theorem, opts)
    curves = _curves(system, _FAMILIES[theorem], reading)
    idx = list(start) if start is not None and len(start) == len(curves) else \
        [cv.start for cv in curves]
    n_eval = 0

    def run(ix: list[int]) -> tuple[ConditionResult, dict[str, float]]:
        nonlocal n_eval
        n_eval += 1
        vals = _values(system, curves, ix, reading)
        return check(system, strategy,
                     constants=decay_from_values(system, vals, source="designed"),
                     options=opts, fill_defaults=False, **params), vals

    best, vals = run(idx)
    best_key = _key(best)
    if rule == "optimised":
        for _ in range(MAX_SWEEPS):
            improved = False
            for j, cv in enumerate(curves):
                for t in range(cv.rates.size):
                    if t == idx[j]:
                        continue
                    trial = idx.copy()
                    trial[j] = t
                    res, v = run(trial)
                    k = _key(res)
                    if k < best_key:
                        best, vals, best_key, idx, improved = res, v, k, trial, True
                if until_certified and best.passed:
                    return _Opt(best, vals, tuple(idx), n_eval)
            if not improved:
                break
    return _Opt(best, vals, tuple(idx), n_eval)


# --------------------------------------------------------------------------- results
@dataclass(frozen=True)
class FrontPoint:
    """One point of the budget front: the most frequent/longest DoS the theorem certifies along
    one budget parameter, the other fixed."""

    params: dict[str, float]
    worst_margin: float

    def as_dict(self) -> JSONDict:
        return {**self.params, "worst_margin": self.worst_margin}


@dataclass(frozen=True)
class Design:
    """The answer of :func:`design`.

    ``setting`` holds the parameters under the flag names ``check`` takes (the answer's value of
    the free one; for ``free="budget"`` the fixed ones only, the budget being :attr:`front`).
    ``certified``: the theorem certifies ``setting`` with :attr:`constants` (for the front: some
    point of it exists). ``result`` is the verdict at ``setting`` (for the front: at its most
    frequent certified point). ``below`` is the verdict just below the answer (``N - 2``, or the
    last failing point of the bisection). ``blocking`` lists the conditions that fail at the most
    favourable end of the search, each with why.
    """

    system: str
    strategy: str
    theorem: str
    free: str
    rule: str
    setting: dict[str, Any]
    certified: bool
    constants: dict[str, float]
    result: ConditionResult
    below: dict[str, Any] | None = None
    front: tuple[FrontPoint, ...] = ()
    blocking: tuple[dict[str, Any], ...] = ()
    options: dict[str, Any] = field(default_factory=dict)
    evaluations: int = 0
    method: str = ""

    @property
    def margins(self) -> dict[str, float]:
        return {i.label: i.margin for i in self.result.inequalities}

    def as_dict(self) -> JSONDict:
        def js(v: Any) -> Any:
            return v if not isinstance(v, float) or math.isfinite(v) else str(v)

        out: JSONDict = {"system": self.system, "strategy": self.strategy,
                         "theorem": self.theorem, "free": self.free, "rule": self.rule,
                         "certified": self.certified}
        out.update({k: js(v) for k, v in self.setting.items()})
        out["margins"] = {k: js(v) for k, v in self.margins.items()}
        out["failed"] = list(self.result.failed)
        if self.below is not None:
            out["below"] = {k: js(v) for k, v in self.below.items()}
        if self.free == "budget":
            out["front"] = [{k: js(v) for k, v in p.as_dict().items()} for p in self.front]
        if self.blocking:
            out["blocking"] = [dict(b) for b in self.blocking]
        out["constants"] = {k: js(v) for k, v in self.constants.items()}
        out["options"] = dict(self.options)
        out["evaluations"] = self.evaluations
        out["method"] = self.method
        return out


def _blocking(system: SwitchedSystem, strategy: str, params: dict[str, Any],
              options: Mapping[str, Any], rule: str, at: _Opt) -> tuple[dict[str, Any], ...]:
    """The failing conditions of ``at`` and whether ``N`` moves them (compared at ``N`` and about
    ``N / 10``)."""
    N = int(params["N"])
    lower = max(3, (N // 10) | 1)
    other = optimise_constants(system, strategy, {**params, "N": lower}, options, rule).result \
        if lower < N else None
    out = []
    for ineq in at.result.inequalities:
        if ineq.holds:
            continue
        why = ineq.note
        if other is not None:
            m0 = other.inequality(ineq.label).margin
            m1 = ineq.margin
            same = (m0 == m1) or (math.isfinite(m0) and math.isfinite(m1)
                                  and abs(m1 - m0) <= 1e-9 * max(1.0, abs(m0)))
            if same:
                why = (f"its margin is the same at N = {lower} and N = {N} ({_f(m1)}): it does "
                       f"not depend on N, so no N repairs it") + (f"; {ineq.note}" if ineq.note
                                                                 else "")
            else:
                why = (f"its margin moves from {_f(m0)} at N = {lower} to {_f(m1)} at N = {N}, "
                       f"still > 0") + (f"; {ineq.note}" if ineq.note else "")
        out.append({"label": ineq.label, "text": ineq.text, "margin": _f(ineq.margin),
                    "why": why + _dwell_hint(ineq, params)})
    return tuple(out)


def _dwell_hint(ineq: Any, params: Mapping[str, Any]) -> str:
    """For a dwell-time condition (``bound <= tau_d``): the dwell that would satisfy it."""
    tau_d = params.get("tau_d")
    if tau_d is not None and ineq.rhs == float(tau_d) and math.isfinite(ineq.lhs):
        return (f"; it is a dwell-time condition: tau_d >= {ineq.lhs:.6g} s satisfies it at "
                f"this N (--free tau_d finds the least dwell)")
    return ""


def _f(v: float) -> str:
    return f"{v:.6g}"


# --------------------------------------------------------------------------- design
def _base(system: SwitchedSystem, strategy: str, params: Mapping[str, Any]) -> dict[str, Any]:
    out = default_params(system, strategy)
    out.update({k: v for k, v in params.items() if v is not None})
    return out


def design(system: SwitchedSystem | str, strategy: str, free: str = "none",
           rule: str = "optimised", options: Mapping[str, Any] | None = None,
           points: int = 12, N_limit: int = N_LIMIT, **params: Any) -> Design:
    """Search the design space of ``strategy`` on ``system`` for settings its theorem certifies.

    ``params`` (``N``, ``tau_d``, ``tau_D``, ``T``, ``n_min``, ``n_max``, ``kappa``, ``n0``,
    ``N_max``) fix parameters; unset ones take the paper's settings for the example
    (:func:`~swq_gym.analysis.conditions.default_params`). ``free`` (:data:`FREE`) names what is
    searched. ``points`` is the number of budget grid points for ``free="budget"``.
    """
    from .. import systems

    s = systems.resolve(system) if isinstance(system, str) else system
    theorem = theorem_of(strategy)
    if free not in FREE:
        raise OptionError(f"unknown value {free!r} for option 'free'; choose one of {list(FREE)}")
    if rule not in RULES:
        raise OptionError(f"unknown value {rule!r} for option 'rule'; choose one of {list(RULES)}")
    if isinstance(points, bool) or not isinstance(points, int) or points < 2:
        raise OptionError(f"points must be an int >= 2, got {points!r}")
    opts = dict(options or {})
    base = _base(s, strategy, params)
    required = ("N", "tau_d") + budget_names(strategy)
    missing = [k for k in required
               if k not in base and not (k == free or (free == "budget"
                                                       and k in budget_names(strategy)))]
    if missing:
        raise OptionError(f"design {strategy} on system {s.name!r}: parameter(s) "
                          f"{', '.join(missing)} required (the paper has no setting for them)")
    if free == "N":
        return _least_N(s, strategy, base, opts, rule, N_limit)
    if free == "tau_d":
        return _least_dwell(s, strategy, base, opts, rule)
    if free == "budget":
        return _front(s, strategy, base, opts, rule, points)
    got = optimise_constants(s, strategy, base, opts, rule)
    blocking = () if got.result.passed else tuple(
        {"label": i.label, "text": i.text, "margin": _f(i.margin),
         "why": i.note + _dwell_hint(i, base)}
        for i in got.result.inequalities if not i.holds)
    return Design(s.name, strategy, theorem, free, rule, _setting(strategy, base),
                  got.result.passed, got.values, got.result, blocking=blocking, options=opts,
                  evaluations=got.evaluations, method="constants by " + _rule_text(rule))


def _rule_text(rule: str) -> str:
    return ("coordinate descent over the family of valid (c, r) of each matrix" if
            rule == "optimised" else "the appendix rule (bounds.fit)")


def _setting(strategy: str, params: Mapping[str, Any]) -> dict[str, Any]:
    keys = ("N", "tau_d") + budget_names(strategy) + ("kappa", "n0", "N_max", "n_max")
    return {k: params[k] for k in dict.fromkeys(keys) if k in params}


def _least_N(s: SwitchedSystem, strategy: str, base: dict[str, Any], opts: dict[str, Any],
             rule: str, N_limit: int) -> Design:
    theorem = theorem_of(strategy)
    start = 3 if theorem in ("thm1", "coro1") else 1
    if isinstance(N_limit, bool) or not isinstance(N_limit, int) or N_limit < start \
            or N_limit % 2 == 0:
        raise OptionError(f"N_limit must be an odd int >= {start}, got {N_limit!r}")
    cache: dict[int, _Opt] = {}
    n_eval = 0

    def f(N: int) -> _Opt:
        nonlocal n_eval
        if N not in cache:
            prev = cache[max(cache)] if cache else None
            cache[N] = optimise_constants(s, strategy, {**base, "N": N}, opts, rule,
                                          start=prev.idx if prev else None)
            n_eval += cache[N].evaluations
        return cache[N]

    how = "doubling + bisection over odd N, constants by " + _rule_text(rule)
    if f(start).result.passed:
        hi = start
    else:
        lo, hi = start, start
        while True:
            nxt = min(2 * hi + 1, N_limit)
            lo, hi = hi, nxt
            if f(hi).result.passed:
                break
            if hi >= N_limit:
                at = f(hi)
                block = _blocking(s, strategy, {**base, "N": hi}, opts, rule, at)
                return Design(s.name, strategy, theorem, "N", rule,
                              {**_setting(strategy, base), "N": math.inf}, False, at.values,
                              at.result, blocking=block, options=opts, evaluations=n_eval,
                              method=how + f"; not certified at N = {N_limit}")
        while hi - lo > 2:
            mid = (lo + hi) // 2
            mid += 1 - mid % 2
            if mid >= hi:
                mid -= 2
            if mid <= lo:
                break
            if f(mid).result.passed:
                hi = mid
            else:
                lo = mid
    at = f(hi)
    below = None
    if hi - 2 >= start:
        b = f(hi - 2)
        below = {"N": hi - 2, "certified": b.result.passed, "failed": list(b.result.failed)}
    return Design(s.name, strategy, theorem, "N", rule, {**_setting(strategy, base), "N": hi},
                  True, at.values, at.result, below=below, options=opts, evaluations=n_eval,
                  method=how)


def _bisect(f: Any, lo: float, hi: float, rtol: float, points: int = 13,
            ) -> tuple[float, float | None, str]:
    """Least ``x`` in ``[lo, hi]`` with ``f(x).result.passed``: geometric scan, then bisection.
    Returns ``(x, last failing x or None, note)``; ``x = inf`` if none passes."""
    grid = np.geomspace(lo, hi, points)
    ok = [f(float(x)).result.passed for x in grid]
    if not any(ok):
        return math.inf, float(grid[-1]), "none in range"
    i = ok.index(True)
    if i == 0:
        return float(grid[0]), None, "holds at the lower end of the range"
    a, b = float(grid[i - 1]), float(grid[i])
    while b - a > rtol * b:
        mid = 0.5 * (a + b)
        if f(mid).result.passed:
            b = mid
        else:
            a = mid
    note = "geometric scan + bisection"
    if not all(ok[i:]):
        note += "; not monotone in the range (fails again above the answer)"
    return b, a, note


_RANGES = {"tau_d": (1e-3, 1e4), "tau_D": (1e-3, 1e4), "T": (1.0 + 1e-9, 1e4)}


def _least_dwell(s: SwitchedSystem, strategy: str, base: dict[str, Any], opts: dict[str, Any],
                 rule: str) -> Design:
    theorem = theorem_of(strategy)
    memo: dict[float, _Opt] = {}
    n_eval = 0

    def f(x: float) -> _Opt:
        nonlocal n_eval
        if x not in memo:
            memo[x] = optimise_constants(s, strategy, {**base, "tau_d": x}, opts, rule,
                                         until_certified=True)
            n_eval += memo[x].evaluations
        return memo[x]

    lo, hi = _RANGES["tau_d"]
    x, below, note = _bisect(f, lo, hi, 1e-4)
    how = f"least tau_d: {note}, constants by {_rule_text(rule)}"
    if not math.isfinite(x):
        at = f(hi)
        block = tuple({"label": i.label, "text": i.text, "margin": _f(i.margin),
                       "why": f"fails at tau_d = {hi:g} s" + (f"; {i.note}" if i.note else "")}
                      for i in at.result.inequalities if not i.holds)
        return Design(s.name, strategy, theorem, "tau_d", rule,
                      {**_setting(strategy, base), "tau_d": math.inf}, False, at.values,
                      at.result, blocking=block, options=opts, evaluations=n_eval, method=how)
    at = optimise_constants(s, strategy, {**base, "tau_d": x}, opts, rule)
    b = None if below is None else {"tau_d": below, "certified": f(below).result.passed}
    return Design(s.name, strategy, theorem, "tau_d", rule, {**_setting(strategy, base),
                  "tau_d": x}, True, at.values, at.result, below=b, options=opts,
                  evaluations=n_eval + at.evaluations, method=how)


def _front(s: SwitchedSystem, strategy: str, base: dict[str, Any], opts: dict[str, Any],
           rule: str, points: int) -> Design:
    theorem = theorem_of(strategy)
    a_name, b_name = budget_names(strategy)
    fixed = {k: v for k, v in base.items() if k not in (a_name, b_name)}
    front: list[FrontPoint] = []
    best: tuple[_Opt, dict[str, Any]] | None = None
    n_eval = 0
    last: tuple[int, ...] | None = None
    p: dict[str, Any]
    far: dict[str, Any]

    def f(p: dict[str, Any]) -> _Opt:
        nonlocal n_eval, last
        got = optimise_constants(s, strategy, {**fixed, **p}, opts, rule, start=last,
                                 until_certified=True)
        n_eval += got.evaluations
        if got.result.passed:
            last = got.idx
        return got

    if theorem in ("thm_time", "thm1_ET"):
        # least n_min at each n_max (both in periods)
        n_hi = 4 * max(int(base.get("n_min", 10)), int(base.get("n_max", 4)), 10)
        for n_max in range(1, points + 1):
            lo_n = n_max + 1 if theorem == "thm1_ET" else 1
            got_n: int | None = None
            ok_hi = f({"n_max": n_max, "n_min": n_hi})
            if not ok_hi.result.passed:
                continue
            lo, hi = lo_n - 1, n_hi  # invariant: hi passes, lo fails (or below the range)
            while hi - lo > 1:
                mid = (lo + hi) // 2
                if f({"n_max": n_max, "n_min": mid}).result.passed:
                    hi = mid
                else:
                    lo = mid
            got_n = hi
            p = {"n_min": got_n, "n_max": n_max}
            at = optimise_constants(s, strategy, {**fixed, **p}, opts, rule)
            n_eval += at.evaluations
            front.append(FrontPoint({k: float(v) for k, v in p.items()},
                                    at.result.worst_margin))
            if best is None or n_max >= best[1]["n_max"]:
                best = (at, p)
        how = (f"least n_min in [{'n_max + 1' if theorem == 'thm1_ET' else '1'}, {n_hi}] at "
               f"n_max = 1..{points} (bisection), constants by {_rule_text(rule)}")
        far = {"n_max": 1, "n_min": n_hi}
    else:
        tau_s = s.tau_s
        grid = np.geomspace(tau_s, 1e3 * tau_s, points)
        for tD in grid:
            x, _, _ = _bisect(lambda T, tD=tD: f({"tau_D": float(tD), "T": T}),
                              *_RANGES["T"], 1e-3, points=9)
            if not math.isfinite(x):
                continue
            p = {"tau_D": float(tD), "T": x}
            at = optimise_constants(s, strategy, {**fixed, **p}, opts, rule)
            n_eval += at.evaluations
            front.append(FrontPoint({k: float(v) for k, v in p.items()},
                                    at.result.worst_margin))
            if best is None:
                best = (at, p)
        how = (f"least T (geometric scan + bisection, rtol 1e-3) at {points} tau_D in "
               f"[tau_s, 1000 tau_s], constants by {_rule_text(rule)}")
        far = {"tau_D": float(grid[-1]), "T": _RANGES["T"][1]}
    if best is None:
        at = optimise_constants(s, strategy, {**fixed, **far}, opts, rule)
        block = tuple({"label": i.label, "text": i.text, "margin": _f(i.margin),
                       "why": "fails at the mildest budget searched (" + ", ".join(
                           f"{k} = {v:g}" for k, v in far.items()) + ")"
                       + (f"; {i.note}" if i.note else "")}
                      for i in at.result.inequalities if not i.holds)
        return Design(s.name, strategy, theorem, "budget", rule, _setting(strategy, fixed),
                      False, at.values, at.result, blocking=block, options=opts,
                      evaluations=n_eval + at.evaluations, method=how)
    at, p = best
    return Design(s.name, strategy, theorem, "budget", rule, {**_setting(strategy, fixed), **p},
                  True, at.values, at.result, front=tuple(front), options=opts,
                  evaluations=n_eval, method=how)


# --------------------------------------------------------------------------- files
def write_constants(d: Design, path: str | Path, system: SwitchedSystem) -> Path:
    """Write the design's decay constants (and the setting they certify) as JSON."""
    out = {
        "format": CONSTANTS_FORMAT,
        "system": system.name,
        "system_digest": system_digest(system),
        "strategy": d.strategy,
        "theorem": d.theorem,
        "rule": d.rule,
        "certified": d.certified,
        "setting": {k: (v if not isinstance(v, float) or math.isfinite(v) else str(v))
                    for k, v in d.setting.items()},
        "options": dict(d.options),
        "constants": dict(d.constants),
    }
    return atomic_write_text(Path(path), json.dumps(out, indent=2) + "\n")


def plot(d: Design, path: str | Path) -> Path:
    """A figure of the answer: the budget front (certified region shaded), the margins against
    ``N``, or the worst margin at the answer."""
    import matplotlib

    matplotlib.use(matplotlib.get_backend())
    import matplotlib.pyplot as plt

    from .._io import atomic_path

    fig, ax = plt.subplots(figsize=(5.5, 4))
    if d.free == "budget" and d.front:
        a_name, b_name = budget_names(d.strategy)
        xs = [p.params[a_name if a_name == "tau_D" else b_name] for p in d.front]
        ys = [p.params[b_name if a_name == "tau_D" else a_name] for p in d.front]
        ax.plot(xs, ys, "o-", color="C0", label="least certified " +
                (b_name if a_name == "tau_D" else a_name))
        top = max(ys) * 3
        ax.fill_between(xs, ys, top, color="C0", alpha=0.2, label="certified")
        if a_name == "tau_D":
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("tau_D (s): DoS frequency parameter")
            ax.set_ylabel("T: DoS duration parameter")
        else:
            ax.set_xlabel("n_max (periods of DoS)")
            ax.set_ylabel("n_min (periods of sleep)")
        ax.legend()
    else:
        labels = [i.label for i in d.result.inequalities]
        ms = [i.margin / max(1.0, abs(i.rhs)) if math.isfinite(i.rhs) else i.margin
              for i in d.result.inequalities]
        ms = [m if math.isfinite(m) else INF_PENALTY for m in ms]
        ax.barh(labels, ms, color=["C2" if m <= 0 else "C3" for m in ms])
        ax.axvline(0.0, color="k", lw=0.8)
        ax.set_xscale("symlog", linthresh=1e-3)
        ax.set_xlabel("scaled margin (<= 0 holds)")
    ax.set_title(f"{d.strategy} ({d.theorem}) on {d.system}: "
                 + ("certified" if d.certified else "not certified"), fontsize=9)
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return path


# --------------------------------------------------------------------------- regions
#: Strategies whose update laws do not read the decay constants (S1's laws use Lemma 1's
#: Gamma constants only): their certificate may use constants chosen per setting.
LAWS_FREE_OF_DECAY = ("S1", "S1-cor")


def certified_grid(system: SwitchedSystem | str, strategy: str, tau_D_grid: Any, T_grid: Any,
                   constants: Any = None, rule: str = "optimised",
                   options: Mapping[str, Any] | None = None, **params: Any) -> np.ndarray:
    """``mask[i, j]``: the theorem certifies ``T = T_grid[i]``, ``tau_D = tau_D_grid[j]`` (rows
    T, columns tau_D, as :func:`~swq_gym.analysis.feasibility.certified_region`), the other
    parameters given (unset: the paper's).

    Which constants: for S1 and S1-cor, whose laws do not read decay constants, the constants
    are chosen per point (:func:`optimise_constants` with ``rule``); for S2, S3 and S4, whose
    laws do, the run and the certificate must share one set, so every point is checked with the
    fixed ``constants`` (``"computed"``, ``"paper"`` or a constants file; default computed).
    Per column the least certified ``T`` is found by bisection over the rows, assuming (as the
    conditions show) that a larger ``T`` never breaks a certificate; a fixed-constants grid is
    evaluated at every point."""
    from .. import systems

    s = systems.resolve(system) if isinstance(system, str) else system
    xs = [float(v) for v in tau_D_grid]
    ys = [float(v) for v in T_grid]
    if budget_names(strategy) != ("tau_D", "T"):
        raise OptionError(f"{strategy} has an intermittent budget (n_min, n_max), not "
                          f"(tau_D, T)")
    base = _base(s, strategy, params)
    mask = np.zeros((len(ys), len(xs)), dtype=bool)
    if strategy not in LAWS_FREE_OF_DECAY:
        src = "computed" if constants is None else constants
        for i, T in enumerate(ys):
            for j, tD in enumerate(xs):
                mask[i, j] = check(s, strategy, constants=src, options=options,
                                   fill_defaults=False, **{**base, "tau_D": tD, "T": T}).passed
        return mask
    order = np.argsort(ys)

    def ok(i: int, tD: float) -> bool:
        return optimise_constants(s, strategy, {**base, "tau_D": tD, "T": ys[i]}, options, rule,
                                  until_certified=True).result.passed

    for j, tD in enumerate(xs):
        lo, hi = -1, len(ys)  # order[hi:] certified, order[:lo + 1] not
        if not ok(int(order[-1]), tD):
            continue
        hi = len(ys) - 1
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if ok(int(order[mid]), tD):
                hi = mid
            else:
                lo = mid
        mask[order[hi:], j] = True
    return mask


#: The strategy whose certified region the studies use on each example (the first of the
#: example's strategies, in the paper's order, for which :func:`study_design` finds one).
STUDY_ORDER = {"A": ("S1-cor", "S1", "S2", "S3"), "B": ("S3",), "C": ("S3", "S2", "S1-cor")}

#: The sweep grid's mildest budget (largest tau_D, largest T; swq_gym.experiments.sweep).
MILDEST = {"tau_D": 40.0, "T": 40.0}


def certified_setting(example: str, strategy: str) -> dict[str, Any]:
    """A setting of ``strategy`` on ``example`` inside a certified region (the rule of
    :func:`study_design`; where no dwell time certifies the mildest budget at that ``N``, ``N``
    becomes the least ``N`` certified there with the longest dwell searched, and ``tau_d`` the
    least dwell at it): ``{"N", "tau_d", "t_end", "design"}`` (``design`` a :class:`Design`
    certified at the paper's budget or at :data:`MILDEST`), or ``{"why": ...}`` when nothing
    certifies even the mildest budget."""
    from .. import paper, systems

    s = systems.get(example)
    st = paper.settings(example, strategy)
    dN = design(s, strategy, free="N", N_limit=2001)
    N = int(dN.setting["N"]) if dN.certified else int(st["N"])
    here: dict[str, Any] = {"N": N, **({"tau_D": MILDEST["tau_D"], "T": MILDEST["T"]}
                                       if budget_names(strategy) == ("tau_D", "T") else {})}
    if design(s, strategy, **here).certified:
        tau_d = float(st["tau_d"])
    else:
        dd = design(s, strategy, free="tau_d", **here)
        if not dd.certified:
            # no dwell at this N: the least N at the mildest budget and the longest dwell
            mild = {k: v for k, v in here.items() if k != "N"}
            dN2 = design(s, strategy, free="N", N_limit=2001, tau_d=_RANGES["tau_d"][1], **mild)
            if dN2.certified:
                here["N"] = N = int(dN2.setting["N"])
                dd = design(s, strategy, free="tau_d", **here)
        if not dd.certified:
            return {"why": f"{strategy}: no dwell time certifies the mildest budget at N = {N}"
                           f" ({', '.join(b['label'] for b in dd.blocking)}), nor does any "
                           f"N up to 2001 with tau_d = {_RANGES['tau_d'][1]:g} s"}
        tau_d = math.ceil(dd.setting["tau_d"] * 10.0) / 10.0
    chosen = design(s, strategy, N=N, tau_d=tau_d)
    if not chosen.certified:
        chosen = design(s, strategy, **{**here, "tau_d": tau_d})
    t_end = round(max(float(paper.T_END_DEFAULT[example]), 3.0 * tau_d), 6)
    return {"N": N, "tau_d": tau_d, "t_end": t_end, "design": chosen}


def study_design(example: str, out: str | Path | None = None) -> dict[str, Any]:
    """A setting of ``example`` inside a certified region, for the sweeps, the demo and the
    falsifier: the first strategy of :data:`STUDY_ORDER` for which :func:`certified_setting`
    finds one. There ``N`` is the least ``N`` certified at the paper's setting when there is
    one, else the paper's ``N``; ``tau_d`` is the paper's when the sweep grid's mildest budget
    (:data:`MILDEST`) is certified there, else the least dwell certified at that budget rounded
    up to 0.1 s; the horizon covers three dwell times. The constants are those the design chose
    at the paper's budget (or at the mildest one), written to ``out/constants.json``. Returns
    ``{"strategy", "N", "tau_d", "t_end", "constants", "design"}`` or ``{"strategy": None,
    "why": ...}``."""
    from .. import systems

    whys = []
    for strategy in STUDY_ORDER[example]:
        cs = certified_setting(example, strategy)
        if "why" in cs:
            whys.append(cs["why"])
            continue
        chosen = cs["design"]
        res: dict[str, Any] = {"strategy": strategy, "N": cs["N"], "tau_d": cs["tau_d"],
                               "t_end": cs["t_end"], "design": chosen.as_dict(),
                               "constants": None}
        if out is not None:
            res["constants"] = str(write_constants(chosen, Path(out) / "constants.json",
                                                   systems.get(example)))
        return res
    return {"strategy": None, "why": "; ".join(whys)}
