"""The exact worst-case attack over a short horizon: every admissible jam mask, enumerated.

From one closed loop at ``t_{k0}`` the search walks the tree of per-period jam decisions level by
level. Each level clones every admissible prefix into its children (no jam; a jam where the
budget allows it, :meth:`swq_gym.timing.Budget.allowed_with`) and steps all of them as one batch
(:mod:`swq_gym.adversary.rollout`), so a shared prefix is simulated once. The leaves are
exactly the masks the budget admits over ``H`` periods; the result is the one with the largest
objective, ties going to the lexicographically first mask (``0`` before ``1``, the earliest
period first), which is what an enumeration of ``itertools.product((0, 1), repeat=H)`` finds.

Objectives (``OBJECTIVES``) score only the instants the window's jams can change,
``t_{k0+1} .. t_{k0+H}`` (issue 29): the state, ranges and centres at ``t_{k0}`` are fixed before
the first jam, so an objective that included them would tie every mask whenever ``t_{k0}`` is
the window's worst instant (with ``E0 = ||x0||`` the margin at ``t_0`` is exactly 1).

* ``"growth"`` (default): ``log(||x(t_{k0+H})||_inf / ||x(t_{k0})||_inf)``, the damage;
* ``"margin"``: ``max_k ||x(t_k) - x^{e*}_k||_inf / E^e_k`` (above 1 the quantizer saturates,
  equ_bound), ``k = k0+1 .. k0+H`` (the last instant is encoded by a period the horizon does
  not jam);
* ``"desync"``: the number of instants ``k0+1 .. k0+H`` whose delivered packet found encoder
  and decoder out of step (``E^e != E^d`` or different centres: Lemma 2's uniformity broken).

Masks are ranked by the objective, ties by the growth (a secondary score that still measures
the attack), then by fewer jams, then by the lexicographically first mask (:func:`rank`); the
beam keeps its prefixes by the same order on what it has scored so far.

A period jammed means its packet (sent at ``t_k``) is lost: the attack covers ``[t_k,
t_{k+1})``, which is how the attacker envs and :meth:`DoSSchedule.from_mask` read a mask.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._types import FloatArray, JSONDict
from ..errors import OptionError
from ..timing import Budget
from .rollout import Period, Rows, StepRecord

OBJECTIVES = ("growth", "margin", "desync")
#: Leaves beyond which the exhaustive search refuses to run (memory: one engine row each).
MAX_LEAVES = 1 << 18


@dataclass
class SearchResult:
    """The best admissible mask and what it does; ``value`` is the objective's value and
    ``schedules_evaluated`` the number of complete masks scored (every admissible one when
    the search is exact)."""

    jam: list[int]
    value: float
    objective: str
    schedules_evaluated: int
    seconds: float
    k0: int
    horizon: int
    growth: float
    margin: float
    desyncs: int
    saturated: bool
    extras: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> JSONDict:
        d: JSONDict = {
            "jam": self.jam, "damage": self.value, "objective": self.objective,
            "schedules_evaluated": self.schedules_evaluated, "seconds": self.seconds,
            "start_period": self.k0, "horizon": self.horizon, "growth": self.growth,
            "margin": self.margin, "desyncs": self.desyncs, "saturated": self.saturated,
        }
        d.update(self.extras)
        return d


def check_objective(objective: str) -> str:
    if objective not in OBJECTIVES:
        raise OptionError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    return objective


def _take(state: dict[str, np.ndarray], idx: np.ndarray) -> dict[str, np.ndarray]:
    return {k: v[idx] for k, v in state.items()}


@dataclass
class _Level:
    """The frontier of the tree: ``B`` rows, their masks so far and running objectives."""

    rows: Rows
    masks: np.ndarray  # (B, depth) bool
    budget: dict[str, np.ndarray]
    jamming: np.ndarray
    margin: FloatArray
    desyncs: np.ndarray
    #: the frontier's row ``i`` is ``rows``' row ``sel[i]`` (None: every row, in order): the
    #: beam selects without cloning, and the next level clones once from ``rows``
    sel: np.ndarray | None = None
    #: which beam each row belongs to (:func:`beams`: several widths in one batch)
    group: np.ndarray | None = None

    def _at(self, v: np.ndarray) -> np.ndarray:
        return v if self.sel is None else v[self.sel]

    @property
    def stopped(self) -> np.ndarray:
        return self._at(np.asarray(self.rows.stopped, dtype=bool))

    @property
    def norm(self) -> FloatArray:
        return self._at(np.asarray(self.rows.norm))

    def parents(self, idx: np.ndarray) -> np.ndarray:
        """``rows``' indices of the frontier's rows ``idx``."""
        return idx if self.sel is None else self.sel[idx]


def expand(level: _Level, budget: Budget | None, tau_s: float, period: Period,
           branch: bool, score: bool = True) -> _Level:
    """Children of every row of ``level`` over ``period`` (both actions where ``branch`` and
    the budget allow a jam, else no jam), stepped. ``score``: fold the period's instant
    ``t_k`` into the margin and desync counts (False for the window's first instant, which no
    jam of the window changes)."""
    B = level.masks.shape[0]
    if branch:
        can = np.ones(B, dtype=bool) if budget is None else \
            budget.allowed_with(level.budget, level.jamming, tau_s)
        can &= ~level.stopped
        counts = 1 + can.astype(np.int64)
        parent = np.repeat(np.arange(B), counts)
        # child order: no jam first, then jam (lexicographic order of the masks)
        first = np.concatenate(([0], np.cumsum(counts)[:-1]))
        act = np.zeros(parent.size, dtype=bool)
        act[first[can] + 1] = True
    else:
        parent, act = np.arange(B), np.zeros(B, dtype=bool)
    if branch or level.sel is not None:
        rows = level.rows.clone(level.parents(parent))
    else:
        rows = level.rows
    st = _take(level.budget, parent) if level.budget else {}
    jamming = level.jamming[parent]
    rec: StepRecord = rows.step_period(act, period)
    if budget is not None and branch:
        budget.advance_with(st, act, jamming, tau_s)
    margin = np.fmax(level.margin[parent], rec.margin) if score else level.margin[parent]
    desyncs = level.desyncs[parent] + (rec.delivered & ~rec.uniform) if score else \
        level.desyncs[parent]
    masks = np.concatenate([level.masks[parent], act[:, None]], axis=1) if branch else \
        level.masks
    group = level.group[parent] if level.group is not None else None
    return _Level(rows, masks, st, act if branch else jamming, margin, desyncs, group=group)


def rank(values: FloatArray, growth: FloatArray, jams: np.ndarray) -> np.ndarray:
    """Row indices, best first: the largest ``values`` (NaN counts as the worst case, +inf),
    ties to the largest ``growth`` (NaN: +inf), then to fewer ``jams``, then to the earlier
    row (in an exact search the lexicographically first mask)."""
    v = np.where(np.isnan(values), math.inf, values)
    g = np.where(np.isnan(growth), math.inf, growth)
    return np.lexsort((np.arange(v.size), jams, -g, -v))


def _level_scores(lvl: _Level, objective: str) -> tuple[FloatArray, FloatArray]:
    """The objective so far and the log-norm (the growth's numerator) of every row."""
    with np.errstate(divide="ignore", invalid="ignore"):
        lognorm = np.log(lvl.norm)
    return {"growth": lognorm, "margin": lvl.margin,
            "desync": lvl.desyncs.astype(np.float64)}[objective], lognorm


def _keep(lvl: _Level, objective: str, widths: np.ndarray) -> _Level:
    """Per beam (``lvl.group``; one beam if None), the ``widths[g]`` rows that rank best
    (:func:`rank`) on what they have scored so far, in their original order. Rows of one beam
    never meet another's: each beam keeps what it would keep alone."""
    score, lognorm = _level_scores(lvl, objective)
    order = rank(score, lognorm, lvl.masks.sum(axis=1))
    g = lvl.group if lvl.group is not None else np.zeros(order.size, dtype=np.int64)
    order = order[np.argsort(g[order], kind="stable")]  # by beam, each in rank order
    gs = g[order]
    pos = np.arange(order.size) - np.searchsorted(gs, gs, side="left")
    idx = np.sort(order[pos < widths[gs]])
    return _Level(lvl.rows, lvl.masks[idx], _take(lvl.budget, idx), lvl.jamming[idx],
                  lvl.margin[idx], lvl.desyncs[idx], sel=lvl.parents(idx),
                  group=None if lvl.group is None else lvl.group[idx])


def _check_width(beam: Any) -> int:
    if isinstance(beam, bool) or int(beam) != beam or beam < 1:
        raise OptionError(f"beam must be a positive integer (prefixes kept), got {beam!r}")
    return int(beam)


def _search(root: Rows, periods: list[Period], budget: Budget | None, tau_s: float,
            objective: str, budget_state: dict[str, np.ndarray] | None, jamming: bool,
            max_leaves: int, widths: list[int] | None) -> tuple[_Level, FloatArray, FloatArray,
                                                                   bool]:
    """The tree walk of :func:`exhaustive` (``widths`` None: exact) and :func:`beams` (one
    beam per width, in one batch): the final level, every leaf's objective and growth, and
    whether the walk was exact."""
    check_objective(objective)
    if root.B != 1:
        raise OptionError(f"the search starts from one row, got {root.B}")
    H = len(periods) - 1
    if H < 1:
        raise OptionError(f"the horizon must be at least one period, got {H}")
    st = budget.init_state(1) if (budget is not None and budget_state is None) else \
        dict(budget_state or {})
    n0 = float(root.norm[0])
    lvl = _Level(root, np.zeros((1, 0), dtype=bool), st, np.array([bool(jamming)]),
                 np.zeros(1), np.zeros(1, dtype=np.int64))
    w = None if widths is None else np.asarray(widths, dtype=np.int64)
    if w is not None and w.size > 1:  # one copy of the root per beam
        G = w.size
        lvl = _Level(root, np.zeros((G, 0), dtype=bool), _take(st, np.zeros(G, np.int64)),
                     np.full(G, bool(jamming)), np.zeros(G), np.zeros(G, dtype=np.int64),
                     sel=np.zeros(G, dtype=np.int64), group=np.arange(G, dtype=np.int64))
    exact = True
    for d in range(H):
        lvl = expand(lvl, budget, tau_s, periods[d], branch=True, score=d > 0)
        if w is not None:
            counts = np.bincount(lvl.group, minlength=w.size) if lvl.group is not None \
                else np.array([lvl.masks.shape[0]])
            if np.any(counts > w):
                lvl = _keep(lvl, objective, w)
                exact = False
        if lvl.masks.shape[0] > max_leaves:
            raise OptionError(f"the exhaustive search passed {max_leaves} admissible prefixes "
                              f"at period {d + 1} of {H}: shorten the horizon or use a beam")
    with np.errstate(divide="ignore"):
        growth = np.log(lvl.norm / n0)
    # encode x(t_{k0+H}) as well (its margin): one more period, never jammed
    lvl = expand(lvl, budget, tau_s, periods[H], branch=False)
    values = {"growth": growth, "margin": lvl.margin,
              "desync": lvl.desyncs.astype(np.float64)}[objective]
    # NaN (a row that blew up to NaN) counts as the worst case
    values = np.where(np.isnan(values), math.inf, values)
    return lvl, values, growth, exact


def exhaustive(root: Rows, periods: list[Period], budget: Budget | None, tau_s: float,
               objective: str = "growth", budget_state: dict[str, np.ndarray] | None = None,
               jamming: bool = False, max_leaves: int = MAX_LEAVES,
               beam: int | None = None) -> SearchResult:
    """The admissible mask over ``len(periods) - 1`` periods with the largest ``objective``,
    from the single row ``root`` (at instant ``periods[0].k``); ``budget_state`` is the
    budget's state there (default: a fresh budget) and ``jamming`` whether the period before
    was jammed. ``periods`` comes from :func:`~swq_gym.adversary.rollout.periods_of`.

    With ``beam`` (an integer) only that many prefixes survive each level, those that score
    best so far (the largest norm for ``growth``): no longer exact (``extras["exact"]`` is
    False), but linear in the horizon."""
    t0 = time.perf_counter()
    widths = None if beam is None else [_check_width(beam)]
    lvl, values, growth, exact = _search(root, periods, budget, tau_s, objective, budget_state,
                                         jamming, max_leaves, widths)
    H = len(periods) - 1
    order = rank(values, growth, lvl.masks.sum(axis=1))
    best = int(order[0])
    first = lvl.masks[:, 0]
    # per first action, its best mask by the same ranking (-inf: that action is not admissible)
    ranked_first = first[order]
    best_of = [int(order[np.argmax(ranked_first == a)]) if (ranked_first == a).any() else -1
               for a in (False, True)]
    by_first = [float(values[i]) if i >= 0 else -math.inf for i in best_of]
    growth_by_first = [float(np.nan_to_num(growth[i], nan=math.inf)) if i >= 0 else -math.inf
                       for i in best_of]
    return SearchResult(
        jam=[int(v) for v in lvl.masks[best]], value=float(values[best]), objective=objective,
        schedules_evaluated=int(lvl.masks.shape[0]), seconds=time.perf_counter() - t0,
        k0=periods[0].k, horizon=H, growth=float(growth[best]),
        margin=float(lvl.margin[best]), desyncs=int(lvl.desyncs[best]),
        saturated=bool(lvl.margin[best] > 1.0), extras={"exact": exact, "best_by_first_action": by_first,
                "growth_by_first_action": growth_by_first})


def beams(root: Rows, periods: list[Period], budget: Budget | None, tau_s: float,
          widths: Any, objective: str = "growth",
          budget_state: dict[str, np.ndarray] | None = None,
          jamming: bool = False) -> dict[int, SearchResult]:
    """One beam search per width of ``widths``, all in one batch (a row of one beam never meets
    another's, so each result is the one :func:`exhaustive` with ``beam=w`` finds), keyed by
    width. Running them together costs one pass over the periods instead of one per width."""
    ws = sorted({_check_width(b) for b in widths})
    if not ws:
        raise OptionError("beams needs at least one width")
    t0 = time.perf_counter()
    lvl, values, growth, _ = _search(root, periods, budget, tau_s, objective, budget_state,
                                     jamming, MAX_LEAVES, ws)
    secs = time.perf_counter() - t0
    g = lvl.group if lvl.group is not None else np.zeros(values.size, dtype=np.int64)
    order = rank(values, growth, lvl.masks.sum(axis=1))
    out: dict[int, SearchResult] = {}
    for gi, w in enumerate(ws):
        mine = order[g[order] == gi]
        b = int(mine[0])
        out[w] = SearchResult(
            jam=[int(v) for v in lvl.masks[b]], value=float(values[b]), objective=objective,
            schedules_evaluated=int(mine.size), seconds=secs, k0=periods[0].k,
            horizon=len(periods) - 1, growth=float(growth[b]), margin=float(lvl.margin[b]),
            desyncs=int(lvl.desyncs[b]), saturated=bool(lvl.margin[b] > 1.0),
            extras={"exact": False, "beam": w})
    return out
