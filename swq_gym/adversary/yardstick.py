"""The yardstick: the strongest attack the project computes over a whole episode (issue 26).

Every "fraction of the worst case" the project reports is a fraction of what :func:`strongest`
finds. It searches the whole episode of ``K`` periods, not a short window, in three stages:

1. **Beams** over all ``K`` periods (:func:`~swq_gym.adversary.exhaustive.exhaustive` with a
   beam), at every width of :attr:`Effort.beams` (1, 2, 4, ..., 256 by default, so no
   ``worst_case(..., beam=W)`` of such a width can beat it), on the fastest engine
   (``compiled`` by default).
2. **Seeds**: schedules given by the caller (the scripted attackers' schedules on the same
   episode, a trained attacker's, the receding search's: whatever the caller has that might
   beat the beams) and the built-in ones (the greedy attack and the periodic attack at the
   budget's limit at several phases). Each is scored on the same engine; a seed that breaks the
   budget is an error that names it.
3. **Local refinement** of the best of all of them: each round scores a batch of admissible
   moves of the incumbent's jam runs (shift a run, extend or shrink it at either end, remove
   it, merge two runs, add a short run in a gap, flip one period) and of combinations of the
   previous round's best moves, and accepts the best only if it improves the incumbent; it
   stops after :attr:`Effort.refine_rounds` rounds or when no move improves.

The result is the best schedule found, its objective (``growth`` by default: log
``||x(t_K)|| / ||x(t_0)||``; ``margin`` and ``desync`` as in
:mod:`~swq_gym.adversary.exhaustive`, over ``t_1 .. t_K``), the score of every stage
(``by_method``), the refinement's trajectory and the time spent. Masks are ranked by
:func:`~swq_gym.adversary.exhaustive.rank` (objective, then growth, then fewer jams).

What it knows: like the search attacker, everything (the plant state, both quantizer sides,
the budget and the whole switching signal of the episode). It never breaks the budget: every
scored mask is checked period by period against :meth:`Budget.allowed_with`, and the winner
again by the whole-schedule check (:meth:`Budget.validate`).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from .._types import FloatArray, JSONDict
from ..errors import BudgetViolation, EngineFallback, EngineMismatch, OptionError
from ..timing import Budget
from .exhaustive import beams, check_objective, rank
from .rollout import fresh_rows, periods_of

__all__ = ["EFFORTS", "Effort", "Yardstick", "automaton_mask", "builtin_seeds", "score_masks",
           "strongest"]


@dataclass(frozen=True)
class Effort:
    """How hard :func:`strongest` searches.

    ``beams``: the beam widths run over the whole episode; ``refine_rounds``: the most rounds
    of local refinement; ``moves``: the candidate moves scored a round (a random subset of the
    structured moves when there are more, seeded by ``seed``); ``engine``: the engine of every
    stage (``compiled``: equal to the reference to rounding; ``batched``: bit for bit);
    ``history``: the decoders' ring of past instants (Case 8 rebuilds); ``patience``: the
    refinement stops after that many rounds in a row without an improvement (each round draws
    a new subset of moves); ``bound_seed``: where the theorem's damage bound is computed by
    dynamic programming (:func:`swq_gym.analysis.bracket.damage_bound`, Strategy 3), its
    schedule that maximises the quantizer range is a seed too."""

    beams: tuple[int, ...] = (1, 2, 4, 8, 16, 32, 64, 128, 256)
    refine_rounds: int = 20
    moves: int = 256
    patience: int = 2
    bound_seed: bool = True
    seed: int = 0
    engine: str = "compiled"
    history: int = 64

    def __post_init__(self) -> None:
        if not self.beams or any(isinstance(b, bool) or int(b) != b or b < 1
                                 for b in self.beams):
            raise OptionError(f"effort: beams must be positive integers, got {self.beams!r}")
        for nm in ("refine_rounds", "moves", "history", "patience"):
            v = getattr(self, nm)
            if isinstance(v, bool) or int(v) != v or v < (0 if nm == "refine_rounds" else 1):
                raise OptionError(f"effort: {nm} must be an integer >= "
                                  f"{0 if nm == 'refine_rounds' else 1}, got {v!r}")
        if self.engine not in ("compiled", "batched", "reference", "auto"):
            raise OptionError(f"effort: engine must be 'compiled', 'batched', 'reference' or "
                              f"'auto', got {self.engine!r}")

    def describe(self) -> str:
        b = self.beams
        widths = f"{b[0]}" if len(b) == 1 else f"{b[0]}..{b[-1]} ({len(b)} widths)"
        return (f"whole-episode beams of width {widths}, then up to {self.refine_rounds} rounds "
                f"of {self.moves} local moves (patience {self.patience}), seeded with the scripted "
                f"attacks; "
                f"{self.engine} engine")


#: Named efforts (``--effort``): ``default`` meets the benchmark's target (one 600-period S1
#: episode in at most 10 s on two cores); ``high`` is for convergence checks.
EFFORTS: dict[str, Effort] = {
    "quick": Effort(beams=(1, 4, 16, 64), refine_rounds=8, moves=128, patience=1,
                    bound_seed=False),
    "default": Effort(),
    "high": Effort(beams=(1, 2, 4, 8, 16, 32, 64, 128, 256, 512, 1024), refine_rounds=100,
                   moves=512),
}


def resolve_effort(effort: Effort | str | None) -> Effort:
    if effort is None:
        return EFFORTS["default"]
    if isinstance(effort, Effort):
        return effort
    if effort not in EFFORTS:
        raise OptionError(f"effort must be one of {sorted(EFFORTS)} or an Effort, got "
                          f"{effort!r}")
    return EFFORTS[effort]


@dataclass
class Yardstick:
    """What :func:`strongest` found (see the module docstring)."""

    jam: np.ndarray
    objective: str
    value: float
    growth: float
    margin: float
    desyncs: int
    #: the stage whose schedule the refinement started from ("beam=64", "seed:periodic", ...)
    start: str
    #: the objective of every beam and seed
    by_method: dict[str, float]
    #: the incumbent's objective after each accepted refinement round
    refinement: list[float]
    moves_scored: int
    seconds: float
    effort: Effort
    extras: dict[str, Any] = field(default_factory=dict)

    @property
    def jams(self) -> int:
        return int(np.sum(self.jam))

    def as_dict(self) -> JSONDict:
        return {
            "jam": [int(v) for v in self.jam], "objective": self.objective,
            "value": self.value, "growth": self.growth, "margin": self.margin,
            "desyncs": self.desyncs, "jams": self.jams, "start": self.start,
            "by_method": self.by_method, "refinement": self.refinement,
            "moves_scored": self.moves_scored, "seconds": self.seconds,
            "effort": asdict(self.effort), "searched": self.effort.describe(), **self.extras,
        }


# ------------------------------------------------------------------------------ seeds
def automaton_mask(budget: Budget | None, tau_s: float, K: int, want: Any) -> np.ndarray:
    """A mask over ``K`` periods: jam where ``want(k, jamming)`` and the budget allows (the
    scripted attackers' rule: a forbidden jam is no jam)."""
    st = budget.init_state(1) if budget is not None else {}
    jamming = np.zeros(1, dtype=bool)
    lost = np.zeros(K, dtype=bool)
    for k in range(K):
        w = bool(want(k, bool(jamming[0])))
        ok = True if budget is None else bool(budget.allowed_with(st, jamming, tau_s)[0])
        j = np.array([w and ok])
        if budget is not None:
            budget.advance_with(st, j, jamming, tau_s)
        jamming = j
        lost[k] = j[0]
    return lost


def builtin_seeds(budget: Budget | None, tau_s: float, K: int,
                  phases: int = 4) -> dict[str, np.ndarray]:
    """The greedy attack (jam whenever the budget allows: ``max-duration-first``) and the
    periodic attack at the budget's limit (:func:`swq_gym.attackers.budget_cycle`'s cycle) at
    ``phases`` phases."""
    from ..attackers import budget_cycle  # the scripted periodic attacker's cycle

    out = {"greedy": automaton_mask(budget, tau_s, K, lambda k, j: True)}  # max-duration-first
    if budget is not None:
        period, duration, offset = budget_cycle(budget, tau_s)
        period, duration = max(period, 1), max(duration, 1)
        for i in range(phases):
            ph = offset + (i * period) // max(phases, 1)
            out[f"periodic(phase={ph})"] = automaton_mask(
                budget, tau_s, K, lambda k, j, ph=ph: k >= ph and (k - ph) % period < duration)
    return out


def range_maximiser(setting: Any, K: int) -> np.ndarray | None:
    """The admissible schedule that maximises the encoder's range at ``t_K``
    (:func:`swq_gym.analysis.bracket.damage_bound`'s dynamic programme; for an origin-centred
    quantizer ``||x|| <= E^e`` without saturation, so it aims at the largest state the range
    allows), or None where the bound has no such schedule (a strategy it does not cover, a
    signal outside its premises, too many states)."""
    from ..analysis.bracket import damage_bound
    from ..errors import SwqError

    try:
        b = damage_bound(setting.system, setting.strategy, K, setting.switching, setting.budget,
                         N=setting.N, x0=setting.x0, E0=setting.E0,
                         options={k: v for k, v in setting.options.items()
                                  if k != "divergence_threshold"})
    except SwqError:
        return None
    m = b.extras.get("range_maximiser")
    return None if m is None else np.asarray(m, dtype=bool).reshape(-1)[:K]


# ------------------------------------------------------------------------------ scoring
@dataclass
class Scores:
    """Per mask: the objectives and whether the budget admits it (period by period)."""

    growth: FloatArray
    margin: FloatArray
    desyncs: np.ndarray
    admissible: np.ndarray

    def values(self, objective: str) -> FloatArray:
        return {"growth": self.growth, "margin": self.margin,
                "desync": self.desyncs.astype(np.float64)}[objective]


def score_masks(setting: Any, masks: np.ndarray, engine: str = "compiled",
                history: int = 64) -> Scores:
    """Every row of ``masks`` ((M, K) bool) played from ``t_0`` of ``setting`` (an
    :class:`~swq_gym.adversary.attack.AttackSetting`) as one batch of ``M`` rows: growth over
    ``[t_0, t_K]``, the largest margin at ``t_1 .. t_K`` and the desynchronised deliveries at
    ``t_1 .. t_K`` (the last instant encoded by one more, unjammed, period), and whether the
    budget admits the mask (checked before every jam, as the envs do). The compiled engine
    falls back to ``engine="auto"``, with a warning, where it cannot run the strategy
    (:func:`_fresh`)."""
    masks = np.asarray(masks, dtype=bool)
    if masks.ndim != 2 or masks.shape[0] < 1 or masks.shape[1] < 1:
        raise OptionError(f"masks must be a non-empty (M, K) array, got shape {masks.shape}")
    M, K = masks.shape
    tau = setting.tau_s
    root, _ = _fresh(setting, engine, history)
    n0 = float(root.norm[0])
    rows = root.clone(np.zeros(M, dtype=np.int64))
    pers = periods_of(setting.switching, tau, 0, K)
    budget = setting.budget
    st = budget.init_state(M) if budget is not None else {}
    jamming = np.zeros(M, dtype=bool)
    ok = np.ones(M, dtype=bool)
    margin = np.zeros(M)
    desyncs = np.zeros(M, dtype=np.int64)
    for k in range(K + 1):
        act = masks[:, k] if k < K else np.zeros(M, dtype=bool)
        if budget is not None and k < K:
            ok &= budget.allowed_with(st, jamming, tau) | ~act
            budget.advance_with(st, act, jamming, tau)
        if k == K:
            with np.errstate(divide="ignore", invalid="ignore"):
                growth = np.log(np.asarray(rows.norm) / n0)
        rec = rows.step_period(act, pers[k])
        if k > 0:
            margin = np.fmax(margin, rec.margin)
            desyncs += rec.delivered & ~rec.uniform
        jamming = act
    return Scores(growth, margin, desyncs, ok)


def _better(a: tuple[float, float], b: tuple[float, float], tol: float = 1e-9) -> bool:
    """(objective, growth) ``a`` beats ``b`` beyond rounding (NaN counts as +inf)."""
    a = tuple(math.inf if math.isnan(v) else v for v in a)  # type: ignore[assignment]
    b = tuple(math.inf if math.isnan(v) else v for v in b)  # type: ignore[assignment]
    def gt(u: float, v: float) -> bool:
        if u == v:
            return False
        return u > v + tol * max(1.0, abs(v)) if math.isfinite(v) else u > v
    if gt(a[0], b[0]):
        return True
    if gt(b[0], a[0]):
        return False
    return gt(a[1], b[1])


# ------------------------------------------------------------------------------ moves
def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """The jam runs ``[s, e)`` of a mask."""
    d = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def _set(mask: np.ndarray, s: int, e: int, v: bool) -> np.ndarray | None:
    K = mask.size
    s, e = max(s, 0), min(e, K)
    if s >= e:
        return None
    m = mask.copy()
    m[s:e] = v
    return m


def moves(mask: np.ndarray, rng: np.random.Generator, n: int,
          extra: list[np.ndarray] | None = None) -> np.ndarray:
    """Up to ``n`` distinct neighbours of ``mask`` (different from it): every run shifted by
    1, 2 or 4 periods either way, extended or shrunk by 1 or 2 at either end, removed, merged
    with the next run; a run of 1..4 periods added at random gap positions; random single
    flips; and ``extra`` (combinations the caller wants scored) first."""
    K = mask.size
    cands: list[np.ndarray] = list(extra or [])
    runs = _runs(mask)
    structured: list[np.ndarray | None] = []
    for i, (s, e) in enumerate(runs):
        for d in (1, 2, 4):
            for sgn in (-1, 1):
                m = _set(mask, s, e, False)
                if m is not None:
                    lo, hi = max(s + sgn * d, 0), min(e + sgn * d, K)
                    if lo < hi:
                        m[lo:hi] = True
                        structured.append(m)
        for d in (1, 2):
            structured.append(_set(mask, s - d, s, True))   # extend left
            structured.append(_set(mask, e, e + d, True))   # extend right
            if e - s > d:
                structured.append(_set(mask, s, s + d, False))  # shrink left
                structured.append(_set(mask, e - d, e, False))  # shrink right
        structured.append(_set(mask, s, e, False))  # remove
        if i + 1 < len(runs):
            structured.append(_set(mask, e, runs[i + 1][0], True))  # merge with the next
    gaps = np.flatnonzero(~mask)
    if gaps.size:
        for k in rng.choice(gaps, size=min(gaps.size, max(n // 4, 1)), replace=False).tolist():
            structured.append(_set(mask, k, k + int(rng.integers(1, 5)), True))
    ms = [m for m in structured if m is not None]
    if len(ms) > n:
        ms = [ms[i] for i in rng.choice(len(ms), size=n, replace=False).tolist()]
    cands += ms
    for k in rng.integers(0, K, size=max(n // 8, 1)).tolist():
        m = mask.copy()
        m[k] = ~m[k]
        cands.append(m)
    out = np.unique(np.array(cands, dtype=bool), axis=0) if cands else np.zeros((0, K), bool)
    keep = ~np.all(out == mask[None, :], axis=1)
    return out[keep][: n + len(extra or [])]


# ------------------------------------------------------------------------------ the search
def strongest(setting: Any, periods: int, seeds: dict[str, Any] | None = None,
              effort: Effort | str | None = None, objective: str = "growth",
              builtin: bool = True, progress: bool | None = False) -> Yardstick:
    """The strongest admissible attack on ``setting`` (an
    :class:`~swq_gym.adversary.attack.AttackSetting`: plant, strategy, the whole switching
    signal and the budget) over ``periods`` periods from ``t_0`` (module docstring).
    ``seeds``: named masks to start from (each of ``periods`` entries; shorter masks are
    padded with "no jam"); ``builtin``: add the greedy and periodic seeds."""
    check_objective(objective)
    eff = resolve_effort(effort)
    if isinstance(periods, bool) or int(periods) != periods or periods < 1:
        raise OptionError(f"periods must be a positive integer, got {periods!r}")
    K = int(periods)
    t_start = time.perf_counter()
    tau = setting.tau_s
    budget: Budget | None = setting.budget
    named: dict[str, np.ndarray] = {}
    for name, m in (seeds or {}).items():
        a = np.asarray(m, dtype=bool).reshape(-1)
        if a.size > K:
            raise OptionError(f"seed {name!r} has {a.size} periods, more than the episode's "
                              f"{K}")
        named[f"seed:{name}"] = np.concatenate([a, np.zeros(K - a.size, dtype=bool)])
    if builtin:
        for name, m in builtin_seeds(budget, tau, K).items():
            named.setdefault(f"seed:{name}", m)
        if eff.bound_seed:
            m = range_maximiser(setting, K)
            if m is not None:
                named.setdefault("seed:range-maximiser", m)
    pers = periods_of(setting.switching, tau, 0, K)
    t0 = time.perf_counter()
    root, engine = _root(setting, eff)
    for w, res in beams(root, pers, budget, tau, eff.beams, objective).items():
        named[f"beam={w}"] = np.asarray(res.jam, dtype=bool)
    beam_seconds = time.perf_counter() - t0
    names = list(named)
    allm = np.stack([named[n] for n in names])
    sc = score_masks(setting, allm, engine, eff.history)
    bad = [n for n, ok in zip(names, sc.admissible.tolist()) if not ok]
    if bad:
        raise BudgetViolation(f"the seed schedule(s) {bad} break the budget {budget!r}")
    vals = sc.values(objective)
    by_method = {n: float(v) for n, v in zip(names, vals.tolist())}
    order = rank(vals, sc.growth, allm.sum(axis=1))
    best = int(order[0])
    inc = allm[best].copy()
    inc_key = (float(vals[best]), float(sc.growth[best]))
    start = names[best]
    rng = np.random.default_rng([eff.seed, K])
    trajectory = [inc_key[0]]  # the incumbent's objective after each improving round
    scored, misses = 0, 0
    extra: list[np.ndarray] = []
    from .._io import progress_bar

    for _ in progress_bar(range(eff.refine_rounds), progress=progress,
                          desc="yardstick refinement", unit="round"):
        cand = moves(inc, rng, eff.moves, extra)
        if cand.shape[0] == 0:
            break
        c = score_masks(setting, cand, engine, eff.history)
        scored += cand.shape[0]
        v = np.where(c.admissible, c.values(objective), -math.inf)
        g = np.where(c.admissible, c.growth, -math.inf)
        order = rank(v, g, cand.sum(axis=1))
        top = int(order[0])
        if not (c.admissible[top] and _better((float(v[top]), float(g[top])), inc_key)):
            misses += 1
            if misses >= eff.patience:
                break
            extra = []
            continue
        misses = 0
        # combinations: the accepted move with each of the next improving ones
        improving = [int(i) for i in order[1:9]
                     if c.admissible[i] and _better((float(v[i]), float(g[i])), inc_key)]
        old = inc
        inc = cand[top].copy()
        inc_key = (float(v[top]), float(g[top]))
        trajectory.append(inc_key[0])
        extra = [np.where(cand[i] != old, cand[i], inc) for i in improving]
    if budget is not None:
        from ..timing import DoSSchedule

        budget.validate(DoSSchedule.from_mask(inc, tau), K * tau, tau)
    final = score_masks(setting, inc[None, :], engine, eff.history)
    return Yardstick(
        jam=inc, objective=objective, value=float(final.values(objective)[0]),
        growth=float(final.growth[0]), margin=float(final.margin[0]),
        desyncs=int(final.desyncs[0]), start=start, by_method=by_method,
        refinement=trajectory, moves_scored=scored,
        seconds=time.perf_counter() - t_start, effort=eff,
        extras={"beam_seconds": beam_seconds, "engine": root.name})


def _root(setting: Any, eff: Effort) -> tuple[Any, str]:
    """The search's fresh rows and the engine that runs them (:func:`_fresh`)."""
    return _fresh(setting, eff.engine, eff.history)


def _fresh(setting: Any, engine: str, history: int) -> tuple[Any, str]:
    """Fresh rows of ``setting`` at ``t_0`` and the engine that runs them: ``engine``, or,
    where that is the compiled engine and it cannot run the setting's strategy (a plug-in with
    laws of its own, one off its template), ``engine="auto"`` (batched or reference), with an
    :class:`~swq_gym.errors.EngineFallback` warning that names why."""
    def rows(engine: str) -> Any:
        return fresh_rows(setting.system, setting.strategy, setting.N,
                          setting.switching.initial_mode, engine=engine, history=history,
                          **setting.loop_kwargs())

    if engine != "compiled":
        return rows(engine), engine
    from ..engines.compiled import compiled_unsupported

    why = compiled_unsupported(setting.strategy, setting.loop_kwargs())
    if not why:
        try:
            return rows("compiled"), "compiled"
        except EngineMismatch as err:
            why = str(err)
    warnings.warn(f"the yardstick's compiled engine cannot run {why}; engine='auto' runs it",
                  EngineFallback, stacklevel=3)
    return rows("auto"), "auto"
