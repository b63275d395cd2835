"""What the theorems allow: the least dwell time, the least N, the admissible DoS region, the
paper's table "Allowable DoS Attack and Switching Signal Parameters" regenerated, and figures.

Everything here evaluates :func:`swq_gym.analysis.conditions.check` (every condition of the
strategy's theorem, with the same options and constants source) over one or two parameters, the
others held at the values given or, when unset, at the paper's settings for the example.

Searches assume what the formulas show: each condition gets easier as ``tau_d``, ``tau_D``,
``T`` or ``N`` grows (over the searched range). The continuous searches scan a geometric grid and
bisect between the last failing and the first passing point (relative accuracy ``1e-9``); the
``N`` search doubles then bisects over odd integers. Each result says how it was found and carries
the :class:`~swq_gym.analysis.conditions.ConditionResult` at the answer.

:func:`certified_region` is the form meant for the resilience sweeps: ``mask[i, j]`` is True iff
the theorem certifies stability at ``T = T_grid[i]``, ``tau_D = tau_D_grid[j]`` (rows = T,
columns = tau_D, like an image with ``tau_D`` on the x axis); ``margin`` the scaled worst margin
(``<= 0`` inside, strict inequalities aside); ``boundary_T[j]`` the least certified ``T`` at
``tau_D_grid[j]``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import paper, systems
from .._types import BoolArray, FloatArray, JSONDict
from ..errors import OptionError
from ..model import SwitchedSystem
from .conditions import THEOREMS, ConditionResult, check, default_params, theorem_of

__all__ = [
    "Least",
    "Region",
    "AllowableTable",
    "least_dwell_time",
    "least_N",
    "least_tau_D",
    "least_T",
    "admissible_region",
    "certified_region",
    "intermittent_region",
    "allowable_table",
    "plot_regions",
    "TABLE_STRATEGIES",
]

TABLE_STRATEGIES = ("S1", "S1-cor", "S2", "S3")
"""Strategies of the regenerated table (Examples A and C)."""

DOS_STRATEGIES = ("S1", "S1-cor", "S2", "S3")  # those with the (tau_D, T) budget
N_LIMIT = 100001
SEARCH_RANGE = {"tau_d": (1e-3, 1e4), "tau_D": (1e-3, 1e4), "T": (1.0, 1e4)}


@dataclass(frozen=True)
class Least:
    """The least value of one parameter for which every condition holds, the others fixed.

    ``value`` is ``inf`` when none in the searched range works (``reason`` names the failing
    conditions at the top of the range) and the lower end of the range when everything works
    there. ``explicit`` is the theorem's own closed-form bound for that parameter where it prints
    one (equ_con2 / equ_con2_1 / equ_con2_origin for ``tau_d``; the N bound for ``N``), which
    ignores the other conditions.
    """

    parameter: str
    value: float
    strategy: str
    system: str
    constants: str
    fixed: dict[str, Any]
    explicit: float | None
    method: str
    result: ConditionResult | None
    reason: str = ""

    def as_dict(self) -> JSONDict:
        def js(v: float | None) -> float | str | None:
            return v if v is None or math.isfinite(v) else str(v)

        return {"parameter": self.parameter, "value": js(self.value), "strategy": self.strategy,
                "system": self.system, "constants": self.constants, "fixed": dict(self.fixed),
                "explicit": js(self.explicit), "method": self.method, "reason": self.reason}


def _sys(system: SwitchedSystem | str) -> SwitchedSystem:
    return systems.resolve(system) if isinstance(system, str) else system


def _merged(system: SwitchedSystem, strategy: str, params: Mapping[str, Any]) -> dict[str, Any]:
    out = default_params(system, strategy)
    out.update({k: v for k, v in params.items() if v is not None})
    return out


def _src(constants: Any) -> str:
    return constants if isinstance(constants, str) else "custom"


def _least_continuous(f: Callable[[float], ConditionResult], lo: float, hi: float,
                      points: int = 121) -> tuple[float, ConditionResult, str]:
    grid = np.geomspace(lo, hi, points)
    res = [f(float(x)) for x in grid]
    ok = [r.passed for r in res]
    if not any(ok):
        return math.inf, res[-1], "none in range"
    i = ok.index(True)
    if i == 0:
        return float(grid[0]), res[0], "holds at the lower end of the range"
    a, b, rb = float(grid[i - 1]), float(grid[i]), res[i]
    while b - a > 1e-9 * b:
        mid = 0.5 * (a + b)
        rm = f(mid)
        if rm.passed:
            b, rb = mid, rm
        else:
            a = mid
    note = "geometric scan + bisection"
    if not all(ok[i:]):
        note += "; not monotone in the range (fails again above the answer)"
    return b, rb, note


def _least(parameter: str, system: SwitchedSystem | str, strategy: str, constants: Any,
           options: Mapping[str, Any] | None, params: Mapping[str, Any],
           explicit_key: str | None) -> Least:
    s = _sys(system)
    base = _merged(s, strategy, params)
    lo, hi = SEARCH_RANGE[parameter]
    if parameter == "T":
        lo = 1.0 + 1e-9

    def f(x: float) -> ConditionResult:
        return check(s, strategy, constants, options, fill_defaults=False,
                     **{**base, parameter: x})

    value, res, how = _least_continuous(f, lo, hi)
    explicit = None
    if explicit_key:
        r0 = check(s, strategy, constants, options, fill_defaults=False, **base)
        ex = r0.derived.get(explicit_key)
        explicit = float(ex) if isinstance(ex, float) else None
    fixed = {k: v for k, v in base.items() if k != parameter}
    reason = "" if math.isfinite(value) else "fails at the top of the range: " + ", ".join(
        res.failed)
    return Least(parameter, value, strategy, s.name, _src(constants), fixed, explicit, how, res,
                 reason)


_DWELL_KEY = {"thm1": "tau_d_min_equ_con2", "coro1": "tau_d_min_equ_con2_1",
              "thm1_ori": "tau_d_min_equ_con2_origin", "thm1_zero": "tau_d_min_equ_con1_zero",
              "thm_time": "tau_d_min_equ_DoS", "thm1_ET": None}


def least_dwell_time(system: SwitchedSystem | str, strategy: str, constants: Any = "computed",
                     options: Mapping[str, Any] | None = None, **params: Any) -> Least:
    """The least dwell time ``tau_d`` (s) for which every condition of the strategy's theorem
    holds, the other parameters fixed (given, or the paper's). ``explicit`` is the theorem's own
    dwell-time bound at those parameters (equ_con2, equ_con2_1, equ_con2_origin; for S3 and
    S4-TT the least ``tau_d`` of the DoS condition), which ignores the other conditions."""
    return _least("tau_d", system, strategy, constants, options, params,
                  _DWELL_KEY[theorem_of(strategy)])


def least_tau_D(system: SwitchedSystem | str, strategy: str, constants: Any = "computed",
                options: Mapping[str, Any] | None = None, **params: Any) -> Least:
    """The least DoS frequency parameter ``tau_D`` (s) for which every condition holds."""
    if theorem_of(strategy) in ("thm_time", "thm1_ET"):
        raise OptionError(f"{strategy} has no tau_D (its DoS budget is n_min, n_max)")
    key = "tau_D_min" if strategy == "S1-cor" else None
    return _least("tau_D", system, strategy, constants, options, params, key)


def least_T(system: SwitchedSystem | str, strategy: str, constants: Any = "computed",
            options: Mapping[str, Any] | None = None, **params: Any) -> Least:
    """The least DoS duration parameter ``T`` (> 1) for which every condition holds."""
    if theorem_of(strategy) in ("thm_time", "thm1_ET"):
        raise OptionError(f"{strategy} has no T (its DoS budget is n_min, n_max)")
    return _least("T", system, strategy, constants, options, params, None)


def least_N(system: SwitchedSystem | str, strategy: str, constants: Any = "computed",
            options: Mapping[str, Any] | None = None, N_limit: int = N_LIMIT,
            **params: Any) -> Least:
    """The least odd ``N`` for which every condition holds (doubling, then bisection over odd
    integers, up to ``N_limit``). ``explicit`` is the theorem's N bound (``Gamma`` for S1,
    ``N_bound`` for S2, S3, S4-ET)."""
    s = _sys(system)
    base = _merged(s, strategy, params)
    base.pop("N", None)
    start = 3 if strategy in ("S1", "S1-cor") else 1

    def f(N: int) -> ConditionResult:
        return check(s, strategy, constants, options, fill_defaults=False, N=N, **base)

    r = f(start)
    explicit_v = r.constants.get("N_bound", r.constants.get("Gamma"))
    explicit = float(explicit_v) if explicit_v is not None else None
    how = "doubling + bisection over odd N"
    if r.passed:
        return Least("N", float(start), strategy, s.name, _src(constants), base, explicit,
                     how, r)
    lo, hi, rh = start, start, r
    while True:
        nxt = 2 * hi + 1
        if nxt > N_limit:
            rl = f(N_limit)
            if not rl.passed:
                return Least("N", math.inf, strategy, s.name, _src(constants), base, explicit,
                             how, rl, f"fails at N = {N_limit}: " + ", ".join(rl.failed))
            lo, hi, rh = hi, N_limit, rl
            break
        lo, hi = hi, nxt
        rh = f(hi)
        if rh.passed:
            break
    while hi - lo > 2:
        mid = (lo + hi) // 2
        if mid % 2 == 0:
            mid += 1
        if mid >= hi:
            mid -= 2
        if mid <= lo:
            break
        rm = f(mid)
        if rm.passed:
            hi, rh = mid, rm
        else:
            lo = mid
    return Least("N", float(hi), strategy, s.name, _src(constants), base, explicit, how, rh)


# --------------------------------------------------------------------------- regions
@dataclass(frozen=True)
class Region:
    """A theorem's certified region over a grid of two parameters.

    ``mask[i, j]``: certified at ``y[i]``, ``x[j]`` (rows = ``y_name``, columns = ``x_name``).
    ``margin[i, j]``: :attr:`ConditionResult.worst_margin` (``<= 0`` inside, strict inequalities
    aside). ``boundary[j]``: the least certified ``y`` at ``x[j]`` (NaN if none in the y-range),
    refined by bisection when ``y`` is continuous. For the (tau_D, T) plane ``x = tau_D``,
    ``y = T``; for Strategy 4 ``x = n_min``, ``y = n_max`` and ``boundary`` is the *largest*
    certified ``n_max``.
    """

    strategy: str
    system: str
    constants: str
    x_name: str
    y_name: str
    x: FloatArray
    y: FloatArray
    mask: BoolArray
    margin: FloatArray
    boundary: FloatArray
    fixed: dict[str, Any]
    options: dict[str, Any] = field(default_factory=dict)

    @property
    def tau_D(self) -> FloatArray:
        return self.x

    @property
    def T(self) -> FloatArray:
        return self.y

    @property
    def boundary_T(self) -> FloatArray:
        return self.boundary

    def fraction(self) -> float:
        """Share of grid points certified."""
        return float(self.mask.mean()) if self.mask.size else 0.0

    def as_arrays(self) -> dict[str, np.ndarray]:
        """``{x_name: x, y_name: y, "mask": mask, "margin": margin, "boundary": boundary}``
        (for ``np.savez`` or an overlay on a measured-stability grid of the same shape)."""
        return {self.x_name: self.x, self.y_name: self.y, "mask": self.mask,
                "margin": self.margin, "boundary": self.boundary}

    def as_dict(self) -> JSONDict:
        return {"strategy": self.strategy, "system": self.system, "constants": self.constants,
                "x_name": self.x_name, "y_name": self.y_name, "x": self.x.tolist(),
                "y": self.y.tolist(), "mask": self.mask.tolist(),
                "boundary": [None if not math.isfinite(v) else v for v in self.boundary],
                "fixed": dict(self.fixed), "options": dict(self.options)}


def admissible_region(system: SwitchedSystem | str, strategy: str,
                      tau_D_grid: Sequence[float] | np.ndarray | None = None,
                      T_grid: Sequence[float] | np.ndarray | None = None,
                      constants: Any = "computed",
                      options: Mapping[str, Any] | None = None, refine: bool = True,
                      **params: Any) -> Region:
    """The admissible DoS region in the ``(tau_D, T)`` plane for fixed ``N``, ``tau_d`` (given,
    or the paper's) and the other parameters: a boolean mask on the grid plus the boundary (the
    least certified ``T`` for each ``tau_D``, bisected to relative accuracy 1e-9 when
    ``refine``). Default grids: 60 log-spaced points, ``tau_D`` in [0.01, 100] s, ``T`` in
    (1, 100]."""
    s = _sys(system)
    if theorem_of(strategy) in ("thm_time", "thm1_ET"):
        raise OptionError(f"{strategy} has no (tau_D, T) budget; use intermittent_region "
                          "(n_min, n_max)")
    base = _merged(s, strategy, params)
    xs = np.asarray(tau_D_grid if tau_D_grid is not None else np.geomspace(0.01, 100.0, 60),
                    dtype=float)
    ys = np.asarray(T_grid if T_grid is not None else np.geomspace(1.0 + 1e-6, 100.0, 60),
                    dtype=float)
    if xs.ndim != 1 or ys.ndim != 1 or xs.size == 0 or ys.size == 0:
        raise OptionError("tau_D_grid and T_grid must be non-empty 1-d sequences")

    def f(tD: float, T: float) -> ConditionResult:
        return check(s, strategy, constants, options, fill_defaults=False,
                     **{**base, "tau_D": tD, "T": T})

    mask = np.zeros((ys.size, xs.size), dtype=bool)
    margin = np.zeros((ys.size, xs.size))
    for i, T in enumerate(ys):
        for j, tD in enumerate(xs):
            r = f(float(tD), float(T))
            mask[i, j] = r.passed
            margin[i, j] = r.worst_margin
    boundary = np.full(xs.size, np.nan)
    for j, tD in enumerate(xs):
        col = mask[:, j]
        if not col.any():
            continue
        i = int(np.argmax(col))
        if i == 0 or not refine:
            boundary[j] = ys[i]
            continue
        a, b = float(ys[i - 1]), float(ys[i])
        while b - a > 1e-9 * b:
            mid = 0.5 * (a + b)
            if f(float(tD), mid).passed:
                b = mid
            else:
                a = mid
        boundary[j] = b
    fixed = {k: v for k, v in base.items() if k not in ("tau_D", "T")}
    return Region(strategy, s.name, _src(constants), "tau_D", "T", xs, ys, mask, margin,
                  boundary, fixed, dict(options or {}))


def certified_region(system: SwitchedSystem | str, strategy: str, N: int | None = None,
                     tau_d: float | None = None,
                     tau_D_grid: Sequence[float] | np.ndarray | None = None,
                     T_grid: Sequence[float] | np.ndarray | None = None,
                     constants: Any = "computed",
                     options: Mapping[str, Any] | None = None, **params: Any) -> Region:
    """The region the theorem of ``strategy`` certifies, on the grid a resilience sweep uses:
    ``mask[i, j]`` for ``T_grid[i]``, ``tau_D_grid[j]`` (see :class:`Region`). For ``S4-TT`` /
    ``S4-ET`` use :func:`intermittent_region`."""
    return admissible_region(system, strategy, tau_D_grid, T_grid, constants, options,
                             N=N, tau_d=tau_d, **params)


def intermittent_region(system: SwitchedSystem | str, strategy: str,
                        n_min_grid: Sequence[int] | np.ndarray | None = None,
                        n_max_grid: Sequence[int] | np.ndarray | None = None,
                        constants: Any = "computed",
                        options: Mapping[str, Any] | None = None, **params: Any) -> Region:
    """Strategy 4's certified region over the intermittent DoS budget: ``mask[i, j]`` for
    ``n_max = n_max_grid[i]`` (longest attack, periods) and ``n_min = n_min_grid[j]`` (shortest
    sleep); ``boundary[j]``: the largest certified ``n_max`` at ``n_min_grid[j]`` (NaN if none).
    Defaults: ``n_min`` in 1..30, ``n_max`` in 1..15."""
    s = _sys(system)
    if theorem_of(strategy) not in ("thm_time", "thm1_ET"):
        raise OptionError(f"{strategy} has a (tau_D, T) budget; use admissible_region")
    base = _merged(s, strategy, params)
    xs = np.asarray(n_min_grid if n_min_grid is not None else np.arange(1, 31), dtype=float)
    ys = np.asarray(n_max_grid if n_max_grid is not None else np.arange(1, 16), dtype=float)
    mask = np.zeros((ys.size, xs.size), dtype=bool)
    margin = np.zeros((ys.size, xs.size))
    for i, nM in enumerate(ys):
        for j, nm in enumerate(xs):
            r = check(s, strategy, constants, options, fill_defaults=False,
                      **{**base, "n_min": int(nm), "n_max": int(nM)})
            mask[i, j] = r.passed
            margin[i, j] = r.worst_margin
    boundary = np.array([ys[mask[:, j]].max() if mask[:, j].any() else np.nan
                         for j in range(xs.size)])
    fixed = {k: v for k, v in base.items() if k not in ("n_min", "n_max")}
    return Region(strategy, s.name, _src(constants), "n_min", "n_max", xs, ys, mask, margin,
                  boundary, fixed, dict(options or {}))


# --------------------------------------------------------------------------- the paper's table
@dataclass(frozen=True)
class AllowableTable:
    """The paper's table "Allowable DoS Attack and Switching Signal Parameters", regenerated.

    For each strategy: the paper's ``(tau_D, T, tau_d, N)``, whether the theorem certifies that
    point, and the least value of each parameter with the other three at the paper's values
    (:class:`Least`)."""

    example: str
    constants: str
    strategies: tuple[str, ...]
    paper: dict[str, dict[str, Any]]
    certified: dict[str, bool]
    failed: dict[str, tuple[str, ...]]
    least: dict[str, dict[str, Least]]

    def as_dict(self) -> JSONDict:
        return {"example": self.example, "constants": self.constants,
                "strategies": list(self.strategies), "paper": self.paper,
                "certified": self.certified, "failed": {k: list(v) for k, v in
                                                        self.failed.items()},
                "least": {s: {k: v.as_dict() for k, v in d.items()}
                          for s, d in self.least.items()}}

    def to_markdown(self) -> str:
        """The paper's layout (rows tau_D, T, tau_d, N; one column per strategy), each cell
        ``paper value / least certified value`` with the others at the paper's values."""
        head = "| parameter | " + " | ".join(self.strategies) + " |"
        sep = "|---|" + "---|" * len(self.strategies)
        rows = [head, sep]
        for key, label in (("tau_D", "tau_D (s)"), ("T", "T"), ("tau_d", "tau_d (s)"),
                           ("N", "N")):
            cells = []
            for s in self.strategies:
                pv = self.paper[s].get(key)
                lv = self.least[s][key].value
                cells.append(f"{_num(pv)} / {_least_txt(lv, key)}")
            rows.append(f"| {label} | " + " | ".join(cells) + " |")
        rows.append("| certified at the paper's point | " + " | ".join(
            "yes" if self.certified[s] else "no (" + ", ".join(self.failed[s]) + ")"
            for s in self.strategies) + " |")
        return "\n".join(rows)


def _num(v: Any) -> str:
    if v is None:
        return "-"
    x = float(v)
    return f"{x:g}"


def _least_txt(v: float, key: str) -> str:
    if not math.isfinite(v):
        return "none"
    if key == "N":
        return f"{int(v)}"
    return f"{v:.4g}"


def allowable_table(example: str, constants: Any = "computed",
                    options: Mapping[str, Mapping[str, Any]] | None = None,
                    strategies: Sequence[str] = TABLE_STRATEGIES) -> AllowableTable:
    """Regenerate the paper's table for Example ``"A"`` or ``"C"``: per strategy the paper's
    ``(tau_D, T, tau_d, N)``, the verdict there, and the least ``tau_D``, ``T``, ``tau_d``, ``N``
    with the others at the paper's values. ``options`` maps a strategy name to its theorem's
    options; ``constants`` as in :func:`~swq_gym.analysis.conditions.check`."""
    if example not in ("A", "C"):
        raise OptionError(f"the table exists for Examples 'A' and 'C', got {example!r}")
    s = systems.get(example)
    opts = dict(options or {})
    paper_pts: dict[str, dict[str, Any]] = {}
    certified: dict[str, bool] = {}
    failed: dict[str, tuple[str, ...]] = {}
    least: dict[str, dict[str, Least]] = {}
    for strat in strategies:
        if strat not in DOS_STRATEGIES:
            raise OptionError(f"the table covers {list(DOS_STRATEGIES)}, got {strat!r}")
        o = opts.get(strat)
        pt = default_params(s, strat)
        paper_pts[strat] = {k: pt.get(k) for k in ("tau_D", "T", "tau_d", "N")}
        r = check(s, strat, constants, o)
        certified[strat] = r.passed
        failed[strat] = r.failed
        least[strat] = {
            "tau_D": least_tau_D(s, strat, constants, o),
            "T": least_T(s, strat, constants, o),
            "tau_d": least_dwell_time(s, strat, constants, o),
            "N": least_N(s, strat, constants, o),
        }
    return AllowableTable(example, _src(constants), tuple(strategies), paper_pts, certified,
                          failed, least)


# --------------------------------------------------------------------------- figures
def plot_regions(example: str, path: str | Path, constants: Sequence[str] = ("computed",
                                                                             "paper"),
                 n_grid: int = 48) -> Path:
    """Draw the certified regions of the example's strategies side by side (one panel per
    strategy) at the paper's ``N`` and ``tau_d``: the ``(tau_D, T)`` plane for S1, S1-cor, S2,
    S3 (Examples A, C; S3 for B) and the ``(n_min, n_max)`` plane for S4-TT, S4-ET (Example B).
    Certified points are filled, one colour per constants source; the paper's point is a star.
    Returns the path of the PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    strats = [st for (ex, st) in paper.SETTINGS if ex == example]
    if not strats:
        raise OptionError(f"the paper has no settings for example {example!r}")
    s = systems.get(example)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, len(strats), figsize=(4.2 * len(strats), 4.0), squeeze=False)
    colours = {"computed": "tab:blue", "paper": "tab:orange"}
    for ax, strat in zip(axes[0], strats):
        pt = default_params(s, strat)
        legend = []
        theorem = THEOREMS[strat]
        for src in constants:
            try:
                if theorem in ("thm_time", "thm1_ET"):
                    reg = intermittent_region(s, strat, constants=src)
                else:
                    reg = admissible_region(
                        s, strat, np.geomspace(0.01, 100.0, n_grid),
                        np.geomspace(1.0 + 1e-6, 100.0, n_grid), constants=src, refine=False)
            except OptionError as exc:  # e.g. the paper prints no such constants
                legend.append(f"{src}: {exc}")
                continue
            X, Y = np.meshgrid(reg.x, reg.y)
            ax.contourf(X, Y, reg.mask.astype(float), levels=[0.5, 1.5],
                        colors=[colours.get(src, "grey")], alpha=0.35)
            ax.contour(X, Y, reg.mask.astype(float), levels=[0.5],
                       colors=[colours.get(src, "grey")], linewidths=1.2)
            legend.append(f"{src} constants: {100 * reg.fraction():.0f}% of grid certified")
        if theorem in ("thm_time", "thm1_ET"):
            ax.plot([pt["n_min"]], [pt["n_max"]], "k*", ms=12)
            ax.set_xlabel("n_min (shortest sleep, periods)")
            ax.set_ylabel("n_max (longest attack, periods)")
            sub = f"N = {pt['N']}, tau_d = {pt['tau_d']} s"
        else:
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.plot([pt["tau_D"]], [pt["T"]], "k*", ms=12)
            ax.set_xlabel("tau_D (s)")
            ax.set_ylabel("T")
            sub = f"N = {pt['N']}, tau_d = {pt['tau_d']} s"
        ax.set_title(f"{strat} ({theorem})\n{sub}", fontsize=9)
        ax.text(0.02, 0.02, "\n".join(legend), transform=ax.transAxes, fontsize=6.5,
                va="bottom")
    fig.suptitle(f"Example {example}: certified DoS regions (blue: computed constants, orange: "
                 "printed constants; star: the paper's setting)", fontsize=10)
    fig.tight_layout()
    from .._io import atomic_savefig

    atomic_savefig(fig, out, dpi=110)
    plt.close(fig)
    return out
