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

from .._types import FloatArray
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
from .schedule import ModePlan


def log_scaled_rows(x: FloatArray, scale: float) -> FloatArray:
    """:func:`swq_gym.features.log_scaled` over an (n, B) array (its ufunc)."""
    return np.asarray(_log_scaled_ufunc(x, scale))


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


class BatchedAttackerCore(BudgetRows):
    """Attacker rows over one :class:`BatchLoop` (see the module docstring); the interface of
    :class:`~swq_gym.envs.core.AttackerCore` that the vector env and its SB3 adapter use."""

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
        self.plans: list[_PlanArrays | None] = [None] * B
        W = cfg.horizon + 2
        self.W = W
        # per instant (rows on the last axis, so one instant of every row is one contiguous read)
        self.MODE = np.zeros((W, B), dtype=np.int64)
        self.LAST = np.zeros((W, B))
        self.GRID = np.zeros((W, B), dtype=bool)
        self.HAS_IN = np.zeros((W, B), dtype=bool)
        self.widths = np.zeros(B, dtype=np.int64)  # instants drawn per row (plan periods + 1)
        self.ready = np.zeros(B, dtype=bool)
        self.k = np.zeros(B, dtype=np.int64)
        self.norm = np.ones(B)
        self.log_norm = np.zeros(B)
        self.saturated = np.zeros(B, dtype=bool)
        self.desync = np.zeros(B, dtype=bool)
        self.last_attack_k = np.full(B, -1, dtype=np.int64)
        self.hist = np.ones((B, self.history), dtype=np.float32)
        self.LOST = np.zeros((W, B), dtype=bool)  # jammed periods of the episode so far
        self._ar = np.arange(B)
        self._onehot = np.eye(self.n_modes, dtype=np.float64)

    # ---------------------------------------------------------------- rows
    @property
    def stop_reason(self) -> list[str]:
        return self.loop.stop_reason

    @property
    def stopped(self) -> np.ndarray:
        return self.loop.stopped

    def _store_plans(self, rows: list[int], pas: list[_PlanArrays]) -> None:
        """Write the plans of ``rows`` into the per-instant tables, all rows in one assignment
        per table."""
        w = pas[0].width
        if any(pa.width != w for pa in pas):
            for i, pa in zip(rows, pas):
                self._store_plan(i, pa)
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

    def _grow(self, width: int) -> None:
        """Make the per-instant tables at least ``width`` instants long."""
        if width > self.W:
            grow = width - self.W
            self.MODE = np.pad(self.MODE, ((0, grow), (0, 0)), mode="edge")
            self.LAST = np.pad(self.LAST, ((0, grow), (0, 0)), mode="edge")
            self.GRID = np.pad(self.GRID, ((0, grow), (0, 0)))
            self.LOST = np.pad(self.LOST, ((0, grow), (0, 0)))
            self.HAS_IN = np.pad(self.HAS_IN, ((0, grow), (0, 0)))
            self.W = width

    def _store_plan(self, i: int, pa: _PlanArrays) -> None:
        self._grow(pa.width)
        w = self.widths[i] = pa.width
        self.MODE[:w, i], self.MODE[w:, i] = pa.mode, pa.mode[-1]
        self.LAST[:w, i], self.LAST[w:, i] = pa.last, pa.last[-1]
        self.GRID[:, i] = False
        self.GRID[:w, i] = pa.grid
        self.HAS_IN[:, i] = False
        ks = [k for k, ins in pa.inside.items() if ins and k < self.W]
        self.HAS_IN[ks, i] = True

    def reset_rows(self, rows: list[int], rngs: list[np.random.Generator]) -> None:
        """Reset ``rows`` with their generators (the draws of :meth:`AttackerCore.reset_row`)."""
        if not rows:
            return
        cfg, o = self.cfg, self.opts
        self.loop.reset(rows=np.asarray(rows))
        pas = []
        for i, rng in zip(rows, rngs):
            plan = ModePlan(o.switching, cfg.tau_d, cfg.tau_s, cfg.horizon, cfg.n_modes,
                            cfg.initial_mode, rng, spread=o.switching_spread)
            pa = _PlanArrays(plan)
            self.plans[i] = pa
            pas.append(pa)
        self._store_plans(list(rows), pas)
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
    def _at(self, A: np.ndarray, k: np.ndarray) -> np.ndarray:
        """Row ``i``'s entry of instant ``k_i`` of a (W, B) table (one read if all rows are at
        the same instant, as they are unless rows were reset at different times)."""
        k0 = int(k[0])
        if (k == k0).all():
            return A[k0]
        return A[k, self._ar]

    def _extend_rows(self, rows: np.ndarray) -> None:
        """Rows whose episode outgrew the drawn plan: draw the next chunk (ModePlan._extend)."""
        for i in rows.tolist():
            pa = self.plans[i]
            assert pa is not None
            while pa.plan.drawn_periods < int(self.k[i]) + 1:
                pa.plan._extend()
            pa.build()
            self._store_plan(i, pa)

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
        k = self.k
        late = k + 2 > self.widths  # instant k + 1 not drawn yet: past the first chunk
        if late.any():
            self._extend_rows(np.flatnonzero(late))
        mode = self._at(self.MODE, k)
        grid = self._at(self.GRID, k)
        ins_rows = np.flatnonzero(self._at(self.HAS_IN, k)).tolist()
        inside = {i: self.plans[i].inside[int(k[i])] for i in ins_rows}  # type: ignore[union-attr]
        loop = self.loop
        was_stopped = loop.stopped.copy()
        loop.step(jam, mode, grid, inside)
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
        terms = np.empty((B, 5))
        for j, col in enumerate((base, t_sat, t_des, t_jam, t_div)):
            terms[:, j] = col
        off = ~stepped
        if off.any():
            reward[off] = 0.0
            terms[off] = 0.0
        return StepOut(reward, terms, self.term_names, terminated, blocked, jam)  # type: ignore[arg-type]

    # ---------------------------------------------------------------- observations
    def _budget_rows(self) -> list[FloatArray]:
        """Every row's remaining budget (as :meth:`budget_row`), one array per budget key."""
        return [np.clip(np.asarray(v, dtype=np.float64), 0.0, 1.0) for v in self._bobs]

    def _time(self) -> FloatArray:
        return np.minimum(self.k / self.cfg.horizon, 1.0)

    def observe(self) -> np.ndarray:
        """(B, d) float32 observations, checked finite (built feature by feature as (d, B))."""
        buf = np.empty((self.features.size, self.B))
        j = 0

        def put(v: Any, rows: int = 1) -> None:
            nonlocal j
            buf[j:j + rows] = v
            j += rows

        if self.opts.obs == "full":
            loop, n, m = self.loop, self.n_x, self.n_modes
            kk = np.minimum(self.k, self.W - 1)
            plant = self._at(self.MODE, kk)
            put(log_scaled_rows(loop.x, self.opts.state_scale), n)
            for mm in range(m):
                put(plant == mm)
            for mm in range(m):
                put(loop.q == mm)
            put(range_feature_rows(loop.enc_range))
            put(range_feature_rows(loop.dec_range))
            for v in self._budget_rows():
                put(v)
            since = (self.k * self.tau_s - self._at(self.LAST, kk)) / self.cfg.tau_d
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
        out = np.ascontiguousarray(buf.T, dtype=np.float32)
        if not np.isfinite(out).all():  # pragma: no cover - guarded by the clips
            raise FloatingPointError("non-finite observation")
        return out

    # ---------------------------------------------------------------- traces
    def dos_schedule(self, i: int) -> DoSSchedule:
        return DoSSchedule.from_mask(self.LOST[: int(self.k[i]), i], self.tau_s)

    def switching_signal(self, i: int) -> SwitchingSignal:
        pa = self.plans[i]
        assert pa is not None
        return pa.plan.signal(int(self.k[i]))

    def trace(self, i: int) -> Any:
        raise OptionError("the batched vector env keeps no per-instant history; make it with "
                          "render_mode='rgb_array' (or core='rows') to render or trace rows")
