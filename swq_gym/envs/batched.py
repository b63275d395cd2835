"""The attacker rows of the vector env on the batched core (:class:`~swq_gym.batch.BatchLoop`).

:class:`BatchedAttackerCore` is :class:`~swq_gym.envs.core.AttackerCore` with every per-row
Python step replaced by numpy over rows: the closed loops are one :class:`BatchLoop` (S1, S1-cor,
S2, S3, S4-TT, S4-ET), the mode plans are materialised per row at reset into arrays (mode at each instant,
grid switches, switches inside periods, time of the last switch), and observations, masks and
rewards are computed for all rows at once. Nothing about the physics is new: the loop is the
batched core, the switching signals come from the same :class:`~swq_gym.envs.schedule.ModePlan`
draws, the budget is the same batched API.

Parity with the scalar env (one :class:`AttackerCore` row per env, tests/test_envs.py): with
``exact=True`` (the default) the trajectories - states, ranges, jams, blocked jams, terminations
and their reasons - are bit for bit those of scalar envs with the same seeds and actions. The
observation features are :mod:`swq_gym.features`' (the ufuncs compiled from the functions the
scalar env calls), so observations are bit for bit too; the rewards' arithmetic is numpy's
over rows (checked to 1e-12).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._types import FloatArray, IntArray
from ..batch import BatchLoop
from ..errors import OptionError
from ..features import (
    SINCE_CLIP,
    log_horizon,
    log_norm_rows,
    range_feature_rows,
    since_feature_rows,
)
from ..features import log_scaled_rows as _log_scaled_ufunc
from ..timing import DoSSchedule, SwitchingSignal
from .config import LoopConfig, robustness_unsupported
from .core import (
    AttackerChannelObs,
    AttackerFullObs,
    BudgetRows,
    StepOut,
)
from .options import AttackerOptions
from .schedule import (
    ModePlan,
    RowEvents,
    draw_random_chunks,
    drawn_in_one_pass,
    draws_nothing,
    lean_events,
    plan_events,
    plan_from_first_chunk,
)


def log_scaled_rows(x: FloatArray, scale: float) -> FloatArray:
    """:func:`swq_gym.features.log_scaled` over an (n, B) array (its ufunc)."""
    return np.asarray(_log_scaled_ufunc(x, scale))


#: a row whose plan draws nothing from its generator (:func:`draws_nothing`): every such row
#: has the core's one event list, and its ModePlan is made when asked for
_SAME = "same"


class BatchedAttackerCore(BudgetRows):
    """Attacker rows over one :class:`BatchLoop` (see the module docstring); the interface of
    :class:`~swq_gym.envs.core.AttackerCore` that the vector env and its SB3 adapter use."""

    #: every array a step returns is made in that step and held by nobody else, so the vector
    #: env hands them out without copying them
    fresh_outputs = True

    def __init__(self, cfg: LoopConfig, batch: int, opts: AttackerOptions,
                 exact: bool = True) -> None:
        if isinstance(batch, bool) or int(batch) != batch or batch < 1:
            raise OptionError(f"batch must be a positive integer, got {batch!r}")
        why = robustness_unsupported(cfg)
        if why:
            raise OptionError(f"core='batched' cannot run {why}; use core='rows' or 'auto'")
        B = self.B = int(batch)
        self.cfg, self.opts = cfg, opts
        self.tau_s = cfg.tau_s
        self.log_horizon = log_horizon(cfg.horizon)  # of the since-features, once per env
        self.n_x, self.n_modes = cfg.system.n_x, cfg.n_modes
        self.history = opts.channel_history
        # S4-ET's decoder rebuilds zoom-outs from its ring of ranges: keep an episode's horizon
        # (a rebuild reaching further back stops the row, where the scalar env runs on)
        history = max(256, cfg.horizon + 2) if cfg.strategy == "S4-ET" else 256
        self.loop = BatchLoop(cfg.system, cfg.strategy, cfg.N, batch=B, x0=cfg.x0, E0=cfg.E0,
                              divergence_threshold=cfg.divergence_threshold,
                              initial_mode=cfg.initial_mode, exact=exact, history=history,
                              **cfg.strategy_options)
        self._init_budget(cfg.budget)
        me: Any = self  # the feature lists read n_x, n_modes, budget_keys, history only
        fn = AttackerFullObs(me, opts.state_scale) if opts.obs == "full" else \
            AttackerChannelObs(me)
        self.features = fn.features
        self.term_names = (opts.reward, "saturation", "desync", "jam_cost", "divergence")
        # each row's plan: its ModePlan, the switch times of its first chunk as
        # draw_random_chunks drew them, or _SAME (a ModePlan is made from them when needed)
        self._plans: list[ModePlan | list[float] | str | None] = [None] * B
        self._rngs: list[np.random.Generator | None] = [None] * B
        self.chunk = ModePlan.chunk_periods(cfg.horizon, cfg.tau_d, cfg.tau_s,
                                            opts.switching_spread)
        self._same: tuple[IntArray, FloatArray, IntArray] | None = None  # _SAME's events
        #: the rows' switch events and walks (sigma(t_k), a switch at t_k, the last switch)
        self.events = RowEvents(B, cfg.tau_s, cfg.initial_mode)
        self.drawn = np.zeros(B, dtype=np.int64)  # periods of each row's plan drawn so far
        self.ready = np.zeros(B, dtype=bool)
        self.k = np.zeros(B, dtype=np.int64)
        self.norm = np.ones(B)
        self.log_norm = np.zeros(B)
        self.saturated = np.zeros(B, dtype=bool)
        self.desync = np.zeros(B, dtype=bool)
        self.last_attack_k = np.full(B, -1, dtype=np.int64)
        self.hist = np.ones((B, self.history), dtype=np.float32)
        # jammed periods of the episode so far (rows on the last axis)
        self.LOST = np.zeros((max(cfg.horizon, self.chunk) + 2, B), dtype=bool)
        self._ar = np.arange(B)
        self._onehot = np.eye(self.n_modes, dtype=np.float64)

    # ---------------------------------------------------------------- rows
    @property
    def stop_reason(self) -> list[str]:
        return self.loop.stop_reason

    @property
    def stopped(self) -> np.ndarray:
        return self.loop.stopped

    # ---------------------------------------------------------------- plans
    def _lean(self, rngs: list[np.random.Generator]) -> bool:
        """Whether the plans are drawn by :func:`draw_random_chunks` (as the fused core's)."""
        cfg = self.cfg
        return drawn_in_one_pass(self.opts.switching, cfg.n_modes, cfg.initial_mode,
                                 cfg.tau_d, cfg.tau_s, rngs)

    def _new_plan(self, rng: np.random.Generator) -> ModePlan:
        cfg, o = self.cfg, self.opts
        return ModePlan(o.switching, cfg.tau_d, cfg.tau_s, cfg.horizon, cfg.n_modes,
                        cfg.initial_mode, rng, spread=o.switching_spread)

    def _same_events(self) -> tuple[IntArray, FloatArray, IntArray] | None:
        """The one event list of every row when the switching law draws nothing
        (:func:`draws_nothing`), made once; None otherwise."""
        cfg = self.cfg
        if self._same is None and draws_nothing(self.opts.switching, cfg.n_modes):
            probe = np.random.default_rng(0)
            before = probe.bit_generator.state
            ev = plan_events(self._new_plan(probe))
            if probe.bit_generator.state == before:  # it drew nothing indeed
                self._same = (np.array([e[0] for e in ev], dtype=np.int64),
                              np.array([e[1] for e in ev], dtype=np.float64),
                              np.array([e[2] for e in ev], dtype=np.int64))
        return self._same

    def modeplan(self, i: int) -> ModePlan:
        """Row ``i``'s :class:`ModePlan` (made from its drawn first chunk if need be)."""
        plan = self._plans[i]
        if plan is None:
            raise RuntimeError("call reset() first")
        if isinstance(plan, ModePlan):
            return plan
        rng = self._rngs[i]
        assert rng is not None
        if isinstance(plan, str):  # _SAME: the plan draws nothing from rng
            made = self._new_plan(rng)
        else:
            cfg, o = self.cfg, self.opts
            made = plan_from_first_chunk(plan, o.switching, cfg.tau_d, cfg.tau_s, cfg.horizon,
                                         cfg.n_modes, cfg.initial_mode, rng, o.switching_spread)
        self._plans[i] = made
        return made

    @property
    def plans(self) -> list[ModePlan | None]:
        """Every row's :class:`ModePlan` (None before its first reset)."""
        return [None if p is None else self.modeplan(i) for i, p in enumerate(self._plans)]

    def _store_plans(self, rows: list[int], rngs: list[np.random.Generator]) -> None:
        """Draw the first chunk of the plans of ``rows`` (the draws of ModePlan, row by row,
        each from its own generator) and write their events; the walks start at t_0."""
        cfg, o, ev = self.cfg, self.opts, self.events
        r = np.asarray(rows, dtype=np.int64)
        same = self._same_events()
        if same is not None:
            ev.set_same(r, *same)
            for i, rng in zip(rows, rngs):
                self._plans[i] = _SAME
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
        """Reset ``rows`` with their generators (the draws of :meth:`AttackerCore.reset_row`)."""
        if not rows:
            return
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
        if not self.ready.all():
            raise RuntimeError("call reset() before step()")
        B, o, tau = self.B, self.opts, self.tau_s
        active = np.ones(B, dtype=bool)
        if rows is not None:
            active = np.zeros(B, dtype=bool)
            active[np.asarray(rows, dtype=np.int64)] = True
        if (self.loop.stopped & active).any():
            i = int(np.flatnonzero(self.loop.stopped & active)[0])
            raise RuntimeError(f"the episode has terminated ({self.loop.stop_reason[i]}); call "
                               "reset() before step()")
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
        self.hist[:, :-1] = self.hist[:, 1:]
        self.hist[:, -1] = np.where(jam, 0.0, 1.0)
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
    def _budget_rows(self) -> list[FloatArray]:
        """Every row's remaining budget (as :meth:`budget_row`), one array per budget key."""
        return [np.clip(np.asarray(v, dtype=np.float64), 0.0, 1.0) for v in self._bobs]

    def _time(self) -> FloatArray:
        return np.minimum(self.k / self.cfg.horizon, 1.0)

    def observe(self) -> np.ndarray:
        """(B, d) float32 observations, checked finite (built feature by feature as (d, B))."""
        # float32 from the start (each value rounds once, as a cast of the whole would round
        # it): the transposition below then moves half the bytes
        buf = np.empty((self.features.size, self.B), dtype=np.float32)
        j = 0

        def put(v: Any, rows: int = 1) -> None:
            nonlocal j
            buf[j:j + rows] = v
            j += rows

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
            since = (self.k * self.tau_s - self.events.last_t) / self.cfg.tau_d
            put(np.clip(since, 0.0, SINCE_CLIP))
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
        out = np.ascontiguousarray(buf.T)
        if not np.isfinite(out).all():  # pragma: no cover - guarded by the clips
            raise FloatingPointError("non-finite observation")
        return out

    # ---------------------------------------------------------------- traces
    def dos_schedule(self, i: int) -> DoSSchedule:
        return DoSSchedule.from_mask(self.LOST[: int(self.k[i]), i], self.tau_s)

    def switching_signal(self, i: int) -> SwitchingSignal:
        return self.modeplan(i).signal(int(self.k[i]))

    def trace(self, i: int) -> Any:
        raise OptionError("the batched vector env keeps no per-instant history; make it with "
                          "render_mode='rgb_array' (or core='rows') to render or trace rows")
