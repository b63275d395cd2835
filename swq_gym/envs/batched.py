"""The attacker rows of the vector env on the batched engine (:class:`~swq_gym.engines.batch.BatchLoop`),
and the shell that the batched attacker and defender cores share.

:class:`BatchedAttackerRows` is :class:`~swq_gym.envs.rows.AttackerRows` with every per-row
Python step replaced by numpy over rows: the closed loops are one :class:`BatchLoop` (S1, S1-cor,
S2, S3, S4-TT, S4-ET), the switching plans are each row's switch events walked over rows
(:class:`~swq_gym.envs.schedule.RowEvents`), and observations, masks and rewards are computed
for all rows at once. Nothing about the physics is new: the loop is the batched engine, the
switching signals come from the same :class:`~swq_gym.envs.schedule.ModePlan` draws, the budget
is the same batched API. The defender's batched engine (:mod:`swq_gym.envs.batched_defender`) is
built on the shared pieces (:class:`BatchedRows`, :class:`PlanTables`, :func:`make_batch_loop`,
:class:`Columns`).

Parity with the scalar env (one :class:`AttackerRows` row per env, tests/test_envs.py): with
``exact=True`` (the default) the trajectories - states, ranges, jams, blocked jams, terminations
and their reasons - are bit for bit those of scalar envs with the same seeds and actions. The
observation features are :mod:`swq_gym.features`' (the ufuncs compiled from the functions the
scalar env calls), so observations are bit for bit too; the rewards' arithmetic is numpy's
over rows (checked to 1e-12).
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import partial
from typing import Any

import numpy as np

from .._types import FloatArray, IntArray
from ..engines import Engine, make_engine
from ..errors import OptionError
from ..features import (
    log_norm_rows,
    range_feature_rows,
    since_feature_rows,
    since_switch_rows,
    time_feature_rows,
)
from ..features import log_scaled_rows as _log_scaled_ufunc
from ..strategies import law_family
from ..timing import DoSSchedule, SwitchingSignal
from .config import LoopConfig, robustness_unsupported
from .options import AttackerOptions, DefenderOptions
from .rows import (
    AttackerChannelObs,
    AttackerFullObs,
    BudgetRows,
    StepOut,
    mission_plan,
)
from .schedule import (
    SAME_PLAN,
    LazyPlans,
    ModePlan,
    RowEvents,
    draw_random_chunks,
    drawn_in_one_pass,
    lean_events,
    plan_events,
    plan_from_first_chunk,
)


def log_scaled_rows(x: FloatArray, scale: float) -> FloatArray:
    """:func:`swq_gym.features.log_scaled` over an (n, B) array (its ufunc)."""
    return np.asarray(_log_scaled_ufunc(x, scale))


def make_batch_loop(cfg: LoopConfig, rows: int, exact: bool,
                    history: int | None = None) -> Engine:
    """``rows`` closed loops of ``cfg`` on the batched engine (:func:`swq_gym.engines.make_engine`,
    ``engine="batched"``: a :class:`~swq_gym.engines.batch.BatchLoop`; an ``OptionError`` for the
    robustness options, which only the reference rows engine runs). The shells read it through
    the :class:`~swq_gym.engines.Engine` interface alone.

    The decoder's ring holds 256 instants (a Case 8 rebuild reaching further back stops the row,
    where the reference loop runs on); S4-ET's decoder rebuilds zoom-outs from its ring of
    ranges, so there it keeps an episode's horizon. ``history``: another ring size (tests drive
    a rebuild past a small ring); None, the rule above."""
    why = robustness_unsupported(cfg)
    if why:
        raise OptionError(f"engine='batched' cannot run {why}; use engine='reference' or "
                          "'auto'")
    if history is None:
        history = max(256, cfg.horizon + 2) if law_family(cfg.strategy) == "S4-ET" else 256
    return make_engine(cfg.system, cfg.strategy, cfg.N, rows, engine="batched", x0=cfg.x0,
                       E0=cfg.E0, divergence_threshold=cfg.divergence_threshold,
                       initial_mode=cfg.initial_mode, exact=exact, history=history,
                       **cfg.strategy_options)


class _PlanArrays:
    """One row's :class:`ModePlan`, materialised over its drawn periods: ``mode[k]`` =
    sigma(t_k), ``grid[k]`` = a switch exactly at t_k, ``last[k]`` = the time of the last switch
    at or before t_k, ``inside[k]`` = the switches strictly inside period k. The walk is the one
    of :meth:`ModePlan.current` / :meth:`ModePlan.advance` (tests pin the two together)."""

    def __init__(self, plan: ModePlan) -> None:
        self.plan = plan
        self.build()

    def build(self) -> None:
        plan = self.plan
        W = plan.drawn_periods + 1
        mode = np.full(W, plan.initial_mode, dtype=np.int64)
        last = np.zeros(W)
        grid = np.zeros(W, dtype=bool)
        events = plan.switch_events()
        for j, m, t, on in events:
            if j < W:
                mode[j:] = m
                last[j:] = t
                if on:
                    grid[j] = True
        self.mode, self.last, self.grid = mode, last, grid
        self.inside = plan._inside
        self.width = W


class _LeanPlanArrays:
    """A row's first chunk as :func:`draw_random_chunks` drew it, its tables written at once by
    :meth:`PlanTables.store_missions`; its :class:`ModePlan` is made from the chunk's switch
    times (:func:`plan_from_first_chunk`) only when asked for (a later chunk); then it is
    :class:`_PlanArrays`."""

    def __init__(self, make: Any, width: int) -> None:
        self._make = make
        self._plan: ModePlan | None = None
        self.width = width
        self.inside: dict[int, list[tuple[float, int]]] = {}

    @property
    def plan(self) -> ModePlan:
        if self._plan is None:
            plan: ModePlan = self._make()
            self._plan, self.inside = plan, plan._inside
            return plan
        return self._plan

    def build(self) -> None:
        pa = _PlanArrays(self.plan)
        self.mode, self.last, self.grid, self.inside = pa.mode, pa.last, pa.grid, pa.inside
        self.width = pa.width


class PlanTables:
    """The :class:`ModePlan` of each of ``B`` rows, materialised per instant (rows on the last
    axis, so one instant of every row is one contiguous read): ``MODE[k, i]`` = sigma_i(t_k),
    ``LAST[k, i]`` the time of the last switch at or before t_k, ``GRID[k, i]`` a switch exactly
    at t_k, ``HAS_IN[k, i]`` switches strictly inside period k (``inside(k)`` gives them);
    ``widths[i]`` instants drawn (plan periods + 1). Used for the attacker's switching plans and
    the defender's missions."""

    def __init__(self, B: int, width: int) -> None:
        self.B, self.W = B, width
        self.plans: list[_PlanArrays | _LeanPlanArrays | None] = [None] * B
        self.MODE = np.zeros((width, B), dtype=np.int64)
        self.LAST = np.zeros((width, B))
        self.GRID = np.zeros((width, B), dtype=bool)
        self.HAS_IN = np.zeros((width, B), dtype=bool)
        self.widths = np.zeros(B, dtype=np.int64)
        self._ar = np.arange(B)

    def plan(self, i: int) -> ModePlan:
        pa = self.plans[i]
        assert pa is not None
        return pa.plan

    def store(self, rows: Sequence[int], plans: Sequence[ModePlan]) -> None:
        """Materialise ``plans`` as the plans of ``rows``, all rows in one assignment per
        table when their widths agree."""
        pas = [_PlanArrays(p) for p in plans]
        for i, pa in zip(rows, pas):
            self.plans[i] = pa
        w = pas[0].width
        if any(pa.width != w for pa in pas):
            for i, pa in zip(rows, pas):
                self._store_one(i, pa)
            return
        self._grow(w)
        r = np.asarray(rows)
        self.widths[r] = w
        mode = np.stack([pa.mode for pa in pas], axis=1)
        last = np.stack([pa.last for pa in pas], axis=1)
        self.MODE[:w, r], self.MODE[w:, r] = mode, mode[-1]
        self.LAST[:w, r], self.LAST[w:, r] = last, last[-1]
        self.GRID[:, r] = False
        self.GRID[:w, r] = np.stack([pa.grid for pa in pas], axis=1)
        self.HAS_IN[:, r] = False
        for i, pa in zip(rows, pas):
            ks = [k for k, ins in pa.inside.items() if ins and k < self.W]
            self.HAS_IN[ks, i] = True

    def store_missions(self, rows: Sequence[int], rngs: Sequence[np.random.Generator],
                       cfg: LoopConfig, opts: DefenderOptions) -> None:
        """The defender's missions of ``rows`` (:func:`~swq_gym.envs.rows.mission_plan`), drawn
        from their generators: two-mode ``random`` missions in one pass
        (:func:`draw_random_chunks`, the same ``random()`` calls) with their tables written
        for all rows at once, as :class:`_PlanArrays` would write them (a ModePlan per row
        costs 0.15 ms; tests/test_batched_defender.py pins the two ways together); others one
        :class:`ModePlan` per row."""
        lo, hi = opts.mission_gap
        spread = hi / lo - 1.0
        tau = cfg.tau_s
        if not (isinstance(opts.mission, str) and
                drawn_in_one_pass(opts.mission, cfg.n_modes, cfg.initial_mode, lo, tau,
                                  list(rngs))):
            self.store(rows, [mission_plan(cfg, opts, rng) for rng in rngs])
            return
        chunk = ModePlan.chunk_periods(cfg.horizon, lo, tau, spread)
        per_row, T, c, modes = draw_random_chunks(list(rngs), lo, chunk * tau, cfg.initial_mode,
                                                  spread)
        keep, key, off = lean_events(T, tau, chunk)
        ks, on = key // 2, key % 2 == 0  # key = 2 ks + (not on)
        first = ks + (~on)  # the first instant in the new mode (ModePlan.switch_events)
        t_ev = np.where(on, ks * tau, ks * tau + off)
        W = chunk + 1
        self._grow(W)
        R = len(rows)
        e = keep & (first < W)
        cnt = np.zeros((W, R), dtype=np.int64)
        np.add.at(cnt, (first[e], c[e]), 1)
        parity = np.cumsum(cnt, axis=0) % 2  # two modes, alternating from the initial one
        mode = parity if cfg.initial_mode == 0 else 1 - parity
        last = np.zeros((W, R))
        last[first[e], c[e]] = t_ev[e]
        last = np.maximum.accumulate(last, axis=0)  # switch times increase along a row
        r = np.asarray(rows, dtype=np.int64)
        self.widths[r] = W
        self.MODE[:W, r], self.MODE[W:, r] = mode, mode[-1]
        self.LAST[:W, r], self.LAST[W:, r] = last, last[-1]
        self.GRID[:, r] = False
        g = e & on
        self.GRID[first[g], r[c[g]]] = True
        self.HAS_IN[:, r] = False
        h = keep & ~on & (ks < self.W)
        self.HAS_IN[ks[h], r[c[h]]] = True
        for i, times, rng in zip(rows, per_row, rngs, strict=True):
            self.plans[i] = _LeanPlanArrays(partial(  # picklable (the envs pickle)
                plan_from_first_chunk, times, "random", lo, tau, cfg.horizon, cfg.n_modes,
                cfg.initial_mode, rng, spread), W)

    def _grow(self, width: int) -> None:
        """Make the per-instant tables at least ``width`` instants long."""
        if width > self.W:
            grow = width - self.W
            self.MODE = np.pad(self.MODE, ((0, grow), (0, 0)), mode="edge")
            self.LAST = np.pad(self.LAST, ((0, grow), (0, 0)), mode="edge")
            self.GRID = np.pad(self.GRID, ((0, grow), (0, 0)))
            self.HAS_IN = np.pad(self.HAS_IN, ((0, grow), (0, 0)))
            self.W = width

    def _store_one(self, i: int, pa: Any) -> None:
        self._grow(pa.width)
        w = self.widths[i] = pa.width
        self.MODE[:w, i], self.MODE[w:, i] = pa.mode, pa.mode[-1]
        self.LAST[:w, i], self.LAST[w:, i] = pa.last, pa.last[-1]
        self.GRID[:, i] = False
        self.GRID[:w, i] = pa.grid
        self.HAS_IN[:, i] = False
        ks = [k for k, ins in pa.inside.items() if ins and k < self.W]
        self.HAS_IN[ks, i] = True

    def cover_next(self, k: np.ndarray, active: np.ndarray) -> None:
        """``active`` rows at instant ``k_i`` whose plan ends there (instant ``k_i + 1`` not
        drawn yet): draw their next chunk, where and as :meth:`ModePlan.advance` draws it (only
        rows that step: a row waiting for its reset draws nothing, as in the rows engine)."""
        late = (k + 2 > self.widths) & active
        if not late.any():
            return
        for i in np.flatnonzero(late).tolist():
            pa = self.plans[i]
            assert pa is not None
            while pa.plan.drawn_periods < int(k[i]) + 1:
                pa.plan._extend()
            pa.build()
            self._store_one(i, pa)

    def at(self, A: np.ndarray, k: np.ndarray) -> np.ndarray:
        """Row ``i``'s entry of instant ``k_i`` of a (W, B) table (one read if all rows are at
        the same instant, as they are unless rows were reset at different times)."""
        k0 = int(k[0])
        if (k == k0).all():
            return A[k0]
        return A[k, self._ar]

    def inside(self, k: np.ndarray) -> dict[int, list[tuple[float, int]]]:
        """``{row: [(offset, new mode), ...]}`` of the rows with switches inside period
        ``k_i``."""
        rows = np.flatnonzero(self.at(self.HAS_IN, k)).tolist()
        return {i: self.plans[i].inside[int(k[i])] for i in rows}  # type: ignore[union-attr]


class Columns:
    """An observation built feature by feature as a (d, B) float32 buffer (each value rounds
    once, as a cast of the whole would round it; the transposition then moves half the bytes),
    handed out as (B, d) and checked finite."""

    def __init__(self, d: int, B: int) -> None:
        self.buf = np.empty((d, B), dtype=np.float32)
        self.j = 0

    def put(self, v: Any, rows: int = 1) -> None:
        self.buf[self.j:self.j + rows] = v
        self.j += rows

    def done(self) -> np.ndarray:
        assert self.j == self.buf.shape[0]
        out = np.ascontiguousarray(self.buf.T)
        if not np.isfinite(out).all():  # pragma: no cover - guarded by the clips
            raise FloatingPointError("non-finite observation")
        return out


class BatchedRows(BudgetRows):
    """What the batched attacker and defender cores share: ``B`` env rows over a
    :class:`BatchLoop` (its first ``B`` rows are the env rows), the batched DoS budget
    (:class:`~swq_gym.envs.rows.BudgetRows`), a channel history ``hist`` (B, H) (1: the packet
    of ``t_{k-H+j}`` arrived), ``k`` and the checks of :meth:`_active`."""

    loop: Engine

    def _init_rows(self, cfg: LoopConfig, batch: int, history: int) -> None:
        B = self._init_shell(cfg, batch, history)
        self.ready = np.zeros(B, dtype=bool)
        self.k = np.zeros(B, dtype=np.int64)
        self.hist = np.ones((B, history), dtype=np.float32)

    @property
    def stop_reason(self) -> list[str]:
        return list(self.loop.stop_reason)

    @property
    def stopped(self) -> np.ndarray:
        return self.loop.stopped[: self.B]

    def _active(self, rows: np.ndarray | None) -> np.ndarray:
        """(B,) bool: the rows to step (``rows``, default all), checked reset and running."""
        if not self.ready.all():
            raise RuntimeError("call reset() before step()")
        B = self.B
        active = np.ones(B, dtype=bool)
        if rows is not None:
            active = np.zeros(B, dtype=bool)
            active[np.asarray(rows, dtype=np.int64)] = True
        bad = self.stopped & active
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise RuntimeError(f"the episode has terminated ({self.loop.stop_reason[i]}); call "
                               "reset() before step()")
        return active

    def _push_history(self, lost: np.ndarray) -> None:
        """The channel history after a period: shift, and 0 where the packet was lost."""
        self.hist[:, :-1] = self.hist[:, 1:]
        self.hist[:, -1] = np.where(lost, 0.0, 1.0)

    def _budget_rows(self) -> list[FloatArray]:
        """Every row's remaining budget (as :meth:`budget_row`), one array per budget key."""
        return [np.clip(np.asarray(v, dtype=np.float64), 0.0, 1.0) for v in self._bobs]

    def _time(self) -> FloatArray:
        return time_feature_rows(self.k, self.cfg.horizon)  # type: ignore[no-any-return]

    def trace(self, i: int) -> Any:
        raise OptionError("the batched vector env keeps no per-instant history; make it with "
                          "render_mode='rgb_array' (or engine='reference') to render or trace rows")




class BatchedAttackerRows(LazyPlans, BatchedRows):
    """Attacker rows over one :class:`BatchLoop` (see the module docstring); the interface of
    :class:`~swq_gym.envs.rows.AttackerRows` that the vector env and its SB3 adapter use."""

    #: every array a step returns is made in that step and held by nobody else, so the vector
    #: env hands them out without copying them
    fresh_outputs = True

    def __init__(self, cfg: LoopConfig, batch: int, opts: AttackerOptions,
                 exact: bool = True) -> None:
        self._init_rows(cfg, batch, opts.channel_history)
        B = self.B
        self.opts = opts
        self.loop = make_batch_loop(cfg, B, exact)
        me: Any = self  # the feature lists read n_x, n_modes, budget_keys, history only
        fn = AttackerFullObs(me, opts.state_scale) if opts.obs == "full" else \
            AttackerChannelObs(me)
        self.features = fn.features
        self.term_names = (opts.reward, "saturation", "desync", "jam_cost", "divergence")
        # each row's plan: its ModePlan, the switch times of its first chunk as
        # draw_random_chunks drew them, or SAME_PLAN (a ModePlan is made from them when needed)
        self._plans: list[ModePlan | list[float] | str | None] = [None] * B
        self._rngs: list[np.random.Generator | None] = [None] * B
        self.chunk = ModePlan.chunk_periods(cfg.horizon, cfg.tau_d, cfg.tau_s,
                                            opts.switching_spread)
        self._same: tuple[IntArray, FloatArray, IntArray] | None = None  # SAME_PLAN's events
        #: the rows' switch events and walks (sigma(t_k), a switch at t_k, the last switch)
        self.events = RowEvents(B, cfg.tau_s, cfg.initial_mode)
        self.drawn = np.zeros(B, dtype=np.int64)  # periods of each row's plan drawn so far
        self.norm = np.ones(B)
        self.log_norm = np.zeros(B)
        self.saturated = np.zeros(B, dtype=bool)
        self.desync = np.zeros(B, dtype=bool)
        self.last_attack_k = np.full(B, -1, dtype=np.int64)
        # jammed periods of the episode so far (rows on the last axis)
        self.LOST = np.zeros((max(cfg.horizon, self.chunk) + 2, B), dtype=bool)
        self._ar = np.arange(B)
        self._onehot = np.eye(self.n_modes, dtype=np.float64)

    # ---------------------------------------------------------------- plans
    def _store_plans(self, rows: list[int], rngs: list[np.random.Generator]) -> None:
        """Draw the first chunk of the plans of ``rows`` (the draws of ModePlan, row by row,
        each from its own generator) and write their events; the walks start at t_0."""
        cfg, o, ev = self.cfg, self.opts, self.events
        r = np.asarray(rows, dtype=np.int64)
        same = self._same_events()
        if same is not None:
            ev.set_same(r, *same)
            for i, rng in zip(rows, rngs):
                self._plans[i] = SAME_PLAN
                self._rngs[i] = rng
        elif self._lean(rngs):
            per_row, T, c, mode = draw_random_chunks(rngs, cfg.tau_d, self.chunk * self.tau_s,
                                                     cfg.initial_mode, o.switching_spread)
            kept, key, off = lean_events(T, self.tau_s, self.chunk)
            for i, times, rng in zip(rows, per_row, rngs):
                self._plans[i] = times
                self._rngs[i] = rng
            ev.set_rows(r, c[kept], key[kept], off[kept], mode[kept])
        else:
            cs: list[int] = []
            keys: list[int] = []
            offs: list[float] = []
            modes: list[int] = []
            for ci, (i, rng) in enumerate(zip(rows, rngs)):
                plan = self._new_plan(rng)
                self._plans[i] = plan
                self._rngs[i] = rng
                for kk, ff, mm in plan_events(plan):
                    cs.append(ci)
                    keys.append(kk)
                    offs.append(ff)
                    modes.append(mm)
            ev.set_rows(r, np.asarray(cs, dtype=np.int64), np.asarray(keys, dtype=np.int64),
                        np.asarray(offs, dtype=np.float64), np.asarray(modes, dtype=np.int64))
        ev.start(r)
        self.drawn[r] = self.chunk

    def _extend(self, i: int) -> None:
        """Row ``i`` outgrew its drawn plan: draw the next chunk (ModePlan._extend) and write
        the row's events again, its walk after those already applied up to ``t_k``."""
        plan = self.modeplan(i)
        k = int(self.k[i])
        while plan.drawn_periods < k + 1:
            plan._extend()
        ev = plan_events(plan)
        self.events.set_rows(np.array([i]), np.zeros(len(ev), dtype=np.int64),
                             np.array([e[0] for e in ev], dtype=np.int64),
                             np.array([e[1] for e in ev], dtype=np.float64),
                             np.array([e[2] for e in ev], dtype=np.int64))
        self.events.seek(i, sum(1 for e in ev if e[0] <= 2 * k))
        self.drawn[i] = plan.drawn_periods
        W = plan.drawn_periods + 2
        if W > self.LOST.shape[0]:
            self.LOST = np.pad(self.LOST, ((0, W - self.LOST.shape[0]), (0, 0)))

    def reset_rows(self, rows: list[int], rngs: list[np.random.Generator]) -> None:
        """Reset ``rows`` with their generators (the draws of :meth:`AttackerRows.reset_row`)."""
        if not rows:
            return
        if len(rows) == self.B and np.array_equal(rows, np.arange(self.B)):
            self.loop.reset()  # every row: slices, much faster than indices into the rings
        else:
            self.loop.reset(rows=np.asarray(rows))
        self._store_plans(list(rows), list(rngs))
        r = np.asarray(rows)
        self.LOST[:, r] = False
        self.ready[r] = True
        self.k[r] = 0
        self.norm[r] = self.loop.norm[r]
        self.log_norm[r] = log_norm_rows(self.norm[r])
        self.saturated[r] = False
        self.desync[r] = False
        self.last_attack_k[r] = -1
        self.hist[r] = 1.0
        self._reset_budget(r)

    def reset_row(self, i: int, rng: np.random.Generator) -> None:
        self.reset_rows([i], [rng])

    # ---------------------------------------------------------------- step
    def step(self, actions: np.ndarray, rows: np.ndarray | None = None) -> StepOut:
        """Jam where ``actions`` is 1 and the budget allows; step every row (rows outside
        ``rows`` neither jam nor report; the env resets them right after)."""
        active = self._active(rows)
        B, o, tau = self.B, self.opts, self.tau_s
        a = np.asarray(actions)
        jam, blocked = self._apply_budget(a if a.dtype == np.bool_ else a == 1, active)
        before = self._jamming_before
        k, ev = self.k, self.events
        late = active & (k >= self.drawn)  # period k not drawn yet: past the first chunk
        if late.any():  # (rows outside ``rows`` are reset next: their plans are not extended)
            for i in np.flatnonzero(late).tolist():
                self._extend(i)
        loop = self.loop
        was_stopped = loop.stopped.copy()
        # the frozen rows' states are restored by the loop: no split maps for them
        loop.step(jam, ev.plant.copy(), ev.at.copy(), ev.inside(k, ~was_stopped))
        stepped = active & ~was_stopped
        prev = self.log_norm
        norm = loop.norm
        self.norm = np.where(stepped, norm, self.norm)
        self.log_norm = np.where(stepped, log_norm_rows(norm), prev)
        self.saturated = np.where(stepped, loop.saturated, self.saturated)
        self.desync = np.where(stepped, ~jam & ~loop.uniform, self.desync)
        self._push_history(jam)
        started = jam & ~before
        self.last_attack_k = np.where(started, k, self.last_attack_k)
        if (jam & stepped).any():
            r = np.flatnonzero(jam & stepped)
            self.LOST[k[r], r] = True
        ev.advance(k, stepped)
        self.k = np.where(stepped, k + 1, k)
        if o.reward == "growth":
            base = self.log_norm - prev
        else:
            xc = np.fmin(np.fmax(loop.x, -1e100), 1e100)
            qf = np.einsum("ib,ij,jb->b", xc, o.Q, xc)
            base = tau * np.where(qf <= o.quadratic_clip, qf, o.quadratic_clip)
        t_sat = np.where(self.saturated, o.saturation_bonus, 0.0)
        t_des = np.where(self.desync, o.desync_bonus, 0.0)
        t_jam = np.where(jam, -o.jam_cost, 0.0)
        terminated = loop.stopped & stepped
        t_div = np.zeros(B)
        for i in np.flatnonzero(terminated).tolist():
            why = loop.stop_reason[i]
            if why.startswith("diverged") or "overflow" in why:
                t_div[i] = o.divergence_bonus
        reward = base + t_sat + t_des + t_jam + t_div
        terms = np.empty((5, B))  # term-major: one contiguous row a term (handed out as .T)
        for j, col in enumerate((base, t_sat, t_des, t_jam, t_div)):
            terms[j] = col
        off = ~stepped
        if off.any():
            reward[off] = 0.0
            terms[:, off] = 0.0
        # every array is made in this step and held by nobody else (fresh_outputs): jam is
        # kept as self.jamming and the norms as self.norm, which resets write into, so copies
        return StepOut(reward, terms.T, self.term_names, terminated, blocked,  # type: ignore[arg-type]
                       jam.copy(), self.norm.copy())

    # ---------------------------------------------------------------- observations
    def observe(self) -> np.ndarray:
        """(B, d) float32 observations, checked finite (built feature by feature as (d, B))."""
        cols = Columns(self.features.size, self.B)
        put = cols.put
        if self.opts.obs == "full":
            loop, n, m = self.loop, self.n_x, self.n_modes
            plant = self.events.plant
            put(log_scaled_rows(loop.x, self.opts.state_scale), n)
            for mm in range(m):
                put(plant == mm)
            for mm in range(m):
                put(loop.q == mm)
            put(range_feature_rows(loop.enc_range))
            put(range_feature_rows(loop.dec_range))
            for v in self._budget_rows():
                put(v)
            put(since_switch_rows(self.k, self.tau_s, self.events.last_t, self.cfg.tau_d))
            put(self.jamming)
            put(self.saturated)
            put(self.desync)
            put(self._time())
        else:
            la = self.last_attack_k
            put(self.hist.T, self.history)
            put(np.where(la < 0, 1.0, since_feature_rows(
                (self.k - la).astype(float), self.log_horizon)))
            for v in self._budget_rows():
                put(v)
            put(self._time())
        return cols.done()

    # ---------------------------------------------------------------- traces
    def dos_schedule(self, i: int) -> DoSSchedule:
        return DoSSchedule.from_mask(self.LOST[: int(self.k[i]), i], self.tau_s)

    def switching_signal(self, i: int) -> SwitchingSignal:
        return self.modeplan(i).signal(int(self.k[i]))
