"""The fused attacker core: budget, S1 period, observation and reward of every row in one
compiled call (numba), for the scalar and the vector attacker env alike.

:class:`FusedAttackerCore` has the interface of :class:`~swq_gym.envs.core.AttackerCore` (and
of :class:`~swq_gym.envs.batched.BatchedAttackerCore`). Each :meth:`~FusedAttackerCore.step` is
one call of :func:`swq_gym.kernels.attacker_step`, which for every row

1. enforces the DoS budget (the token buckets of
   :class:`~swq_gym.timing.FrequencyDurationBudget`, Assumptions DoSF/DoSD, or no budget),
2. runs the period (:func:`swq_gym.kernels.s1_period`: Strategy 1 or S1-cor, Lemmas 1-2),
3. computes the observation (``obs="full"`` or ``"channel"``, the features of
   :class:`~swq_gym.envs.core.AttackerFullObs` / ``AttackerChannelObs`` with the same clips)
   and the reward terms (``growth`` or ``quadratic`` plus the bonuses).

Rows are independent (the same compiled code runs row after row), so row ``i`` of a vector env
is bit for bit a scalar env with the same seed and actions. Against the reference core (one
:class:`~swq_gym.loop.ClosedLoop` per row, ``core="rows"``) the trajectories agree to rounding:
the budget, the jams and every discrete event are the same, states and ranges agree to about
1e-12 relative (tests/test_fused.py). Where the fused core does not apply (S2-S4, other
budgets, rendering, traces), the envs use the batched or the row cores.

Switching plans are drawn per row at reset by :class:`~swq_gym.envs.schedule.ModePlan` (the
same draws as the other cores) and materialised into per-instant tables: ``PI[k, i]`` =
``[mode, switch at t_k, switches inside, their new modes...]`` and ``PF[k, i]`` = ``[time of
the last switch at or before t_k, the offsets of the switches inside...]``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .. import kernels as kn
from .._types import FloatArray
from ..batch import BatchLoop
from ..errors import OptionError, ScheduleError
from ..kernels import (
    ALLOWED,
    DESYNC,
    I_J,
    JAM,
    JAMMING,
    LAST_ATT,
    N_INT_ENV,
    NORM_CEIL,
    NORM_FLOOR,
    TERM,
    WIDTH,
    attacker_observe,
    attacker_step,
    fill_plans,
)
from ..timing import DoSSchedule, FrequencyDurationBudget, SwitchingSignal
from .config import LoopConfig
from .core import AttackerChannelObs, AttackerFullObs, StepOut
from .options import AttackerOptions
from .schedule import ModePlan

#: strategies the fused core runs
FUSED_STRATEGIES = ("S1", "S1-cor")


def fused_unsupported(cfg: LoopConfig) -> str:
    """Why the fused core cannot run this configuration ("" if it can)."""
    if cfg.strategy not in FUSED_STRATEGIES:
        return f"strategy {cfg.strategy} (fused: {FUSED_STRATEGIES})"
    b = cfg.budget
    if b is not None and type(b) is not FrequencyDurationBudget:
        return f"budget {type(b).__name__} (fused: FrequencyDurationBudget or none)"
    return ""


class FusedAttackerCore:
    """Attacker rows on the fused kernel (see the module docstring); the interface of
    :class:`~swq_gym.envs.core.AttackerCore` that the envs and the SB3 adapter use."""

    #: :meth:`step` returns arrays that are fresh each step and held by nobody else, so the
    #: vector env hands them out without copying them
    fresh_outputs = True

    def __init__(self, cfg: LoopConfig, batch: int, opts: AttackerOptions) -> None:
        why = fused_unsupported(cfg)
        if why:
            raise OptionError(f"core='fused' cannot run {why}; use core='batched' or 'rows'")
        if isinstance(batch, bool) or int(batch) != batch or batch < 1:
            raise OptionError(f"batch must be a positive integer, got {batch!r}")
        B = self.B = int(batch)
        self.cfg, self.opts = cfg, opts
        self.tau_s = cfg.tau_s
        self.n_x, self.n_modes = n, _ = cfg.system.n_x, cfg.n_modes
        self.history = opts.channel_history if opts.obs == "channel" else 0
        # the constants, validated and built as the batched core does
        proto = BatchLoop(cfg.system, cfg.strategy, cfg.N, batch=1, x0=cfg.x0, E0=cfg.E0,
                          divergence_threshold=cfg.divergence_threshold,
                          initial_mode=cfg.initial_mode, **cfg.strategy_options)
        self.H = proto.H
        self.mats, self.gam, fp, ip, self.GT, self.FT = kn.s1_tables(proto)
        b = cfg.budget
        self.budget = b
        self.budget_keys: tuple[str, ...] = ("frequency_tokens", "duration_tokens") if b else ()
        fd: Any = b
        Q = np.asarray(opts.Q, dtype=np.float64).reshape(n, n) if opts.reward == "quadratic" \
            else np.zeros((n, n))
        env_f = [cfg.tau_s, fd.tau_D if b else 1.0, fd.T if b else 2.0, fd.n0 if b else 0.0,
                 fd.kappa if b else 0.0, fd.tol if b else 0.0, opts.state_scale,
                 opts.saturation_bonus, opts.desync_bonus, opts.jam_cost, opts.divergence_bonus,
                 opts.quadratic_clip, float(cfg.horizon), cfg.tau_d, math.log1p(cfg.horizon)]
        self.fpar = np.concatenate([fp, np.array(env_f, dtype=np.float64), Q.reshape(-1)])
        self.J = 1
        self.ipar = np.concatenate([ip, np.array([1 if b else 0, 0 if opts.obs == "full" else 1,
                                                  0 if opts.reward == "growth" else 1,
                                                  self.history, self.J], dtype=np.int64)])
        me: Any = self
        fn = AttackerFullObs(me, opts.state_scale) if opts.obs == "full" else \
            AttackerChannelObs(me)
        self.features = fn.features
        self.term_names = (opts.reward, "saturation", "desync", "jam_cost", "divergence")
        cols = kn.float_columns(n)
        self._base = cols["end"].start
        assert self._base == 9 * n + 4
        nf = self._base + 4 + self.history
        # the initial row (BatchLoop.reset, BatchedAttackerCore.reset_rows)
        self.F0 = np.zeros(nf)
        self.F0[cols["x"]] = proto.x0
        self.F0[cols["e"]] = proto.x0
        self.F0[cols["enc_range"]] = proto.E0
        self.F0[cols["dec_range"]] = proto.E0
        self.F0[cols["sent_range"]] = proto.E0
        x0n = float(np.max(np.abs(proto.x0)))
        self.F0[self._base] = x0n
        self.F0[self._base + 1] = math.log(min(max(x0n, NORM_FLOOR), NORM_CEIL))
        if b:
            self.F0[self._base + 2], self.F0[self._base + 3] = fd.n0, fd.kappa
        self.F0[self._base + 4:] = 1.0
        self.I0 = np.zeros(N_INT_ENV, dtype=np.int64)
        self.I0[kn.LSP] = -1
        self.I0[kn.SYNC_PREV] = self.I0[kn.UNIFORM] = self.I0[kn.DELIVERED] = 1
        self.I0[kn.PREMISE] = 1
        self.I0[LAST_ATT] = -1
        self.I0[kn.Q] = self.I0[kn.ENC_Q] = self.I0[kn.DEC_Q] = int(proto.modes0[0])
        self.H0 = np.full((self.H, 2 * n + 1), np.nan)
        self.H0[0, 0] = proto.E0
        self.H0[0, 1:] = 0.0
        self.F = np.tile(self.F0, (B, 1))
        self.I = np.tile(self.I0, (B, 1))
        self.HIST = np.tile(self.H0[:, None, :], (1, B, 1))
        W = cfg.horizon + 2
        self.PI = np.zeros((W, B, 3 + self.J), dtype=np.int64)
        self.PF = np.zeros((W, B, 1 + self.J))
        self.LOST = np.zeros((W, B), dtype=bool)
        self.plans: list[ModePlan | None] = [None] * B
        self.obs = np.zeros((B, self.features.size), dtype=np.float32)
        # what a step reports, one contiguous row each (attacker_step): the reward, its terms
        # and the norm; terminated, blocked, jammed. step() hands out fresh ones each time
        self.outf = np.zeros((7, B))
        self.outb = np.zeros((3, B), dtype=np.bool_)
        self.S = np.zeros((kn.N_SCRATCH, 2 * n))  # the kernel's scratch space
        self.stop_reason = [""] * B
        self._act = np.zeros(B, dtype=np.int64)
        self._all = np.ones(B, dtype=np.int64)
        self.ready = np.zeros(B, dtype=bool)
        self._ready_all = False

    # ---------------------------------------------------------------- plans
    def _grow(self, width: int, J: int) -> None:
        """Make the plan tables at least ``width`` instants long and ``J`` switches wide."""
        W, B, J0 = self.PI.shape[0], self.B, self.J
        if width <= W and J <= J0:
            return
        W2, J2 = max(W, width), max(J0, J)
        PI = np.zeros((W2, B, 3 + J2), dtype=np.int64)
        PF = np.zeros((W2, B, 1 + J2))
        PI[:W, :, :3 + J0], PF[:W, :, :1 + J0] = self.PI, self.PF
        PI[W:, :, 0], PF[W:, :, 0] = self.PI[-1, :, 0], self.PF[-1, :, 0]
        LOST = np.zeros((W2, B), dtype=bool)
        LOST[:W] = self.LOST
        self.PI, self.PF, self.LOST, self.J = PI, PF, LOST, J2
        self.ipar[I_J] = J2

    def _store_plans(self, rows: list[int], plans: list[ModePlan]) -> None:
        """Materialise the drawn plans of ``rows`` (the walk of ModePlan.current / advance),
        every table written once for all rows: the mode and the time of the last switch are
        forward-filled from their change points."""
        J = max([len(v) for p in plans for v in p._inside.values()] + [1])
        self._grow(max(p.drawn_periods + 1 for p in plans), J)
        PI, PF = self.PI, self.PF
        Wt, R = PI.shape[0], len(rows)
        tau = self.tau_s
        # change points (first instant in the new mode, row, mode, switch time): the switches
        # inside period k act from k + 1, those exactly at t_k from k; where both meet at one
        # instant the one on the grid wins (ModePlan.advance applies it last), so the other
        # is left out
        ch_j, ch_c, ch_m, ch_t = [], [], [], []
        g_j, g_c = [], []  # switches exactly at t_k
        n_k, n_c, n_n = [], [], []  # switches inside period k: how many
        s_k, s_c, s_s, s_off, s_m = [], [], [], [], []  # ... and each one
        widths = []
        for c, plan in enumerate(plans):
            W = plan.drawn_periods + 1
            widths.append(W)
            grid = plan._grid
            for k, ins in plan._inside.items():
                if not ins:
                    continue
                if k + 1 < W and (k + 1) not in grid:
                    ch_j.append(k + 1)
                    ch_c.append(c)
                    ch_m.append(ins[-1][1])
                    ch_t.append(k * tau + ins[-1][0])
                if k < Wt:
                    n_k.append(k)
                    n_c.append(c)
                    n_n.append(len(ins))
                    for si, (off, mm) in enumerate(ins):
                        s_k.append(k)
                        s_c.append(c)
                        s_s.append(si)
                        s_off.append(off)
                        s_m.append(mm)
            for k, mm in grid.items():
                if 1 <= k < W:
                    ch_j.append(k)
                    ch_c.append(c)
                    ch_m.append(mm)
                    ch_t.append(k * tau)
                    g_j.append(k)
                    g_c.append(c)
        r = np.asarray(rows, dtype=np.int64)
        cj, cc = np.asarray(ch_j, dtype=np.int64), np.asarray(ch_c, dtype=np.int64)
        order = np.lexsort((cj, cc))
        ptr = np.searchsorted(cc[order], np.arange(R + 1))
        # ptr[c + 1] is read before row c + 1 moves ptr[c + 1]: keep the ends apart
        ends = ptr[1:].copy()
        fill_plans(PI, PF, r, np.array([p.initial_mode for p in plans], dtype=np.int64),
                    ptr[:-1].copy(), ends, cj[order], np.asarray(ch_m, dtype=np.int64)[order],
                    np.asarray(ch_t, dtype=np.float64)[order], np.empty(R))
        PI[g_j, r[g_c], 1] = 1
        PI[n_k, r[n_c], 2] = n_n
        if s_k:
            sc = r[s_c]
            ss = np.asarray(s_s, dtype=np.int64)
            PF[s_k, sc, 1 + ss] = s_off
            PI[s_k, sc, 3 + ss] = s_m
        self.I[r, WIDTH] = widths

    def reset_rows(self, rows: list[int], rngs: list[np.random.Generator]) -> None:
        """Reset ``rows`` with their generators (the draws of AttackerCore.reset_row)."""
        if not rows:
            return
        cfg, o = self.cfg, self.opts
        r = np.asarray(rows, dtype=np.int64)
        rs: Any = slice(int(r[0]), int(r[0]) + len(r)) if bool((np.diff(r) == 1).all()) else r
        self.F[rs] = self.F0
        self.I[rs] = self.I0
        # only slot 0 (instant 0): the kernel reads a slot only after this episode wrote it
        # (Case 8 reads instants ks..k - 1; a rebuild reaching back H instants stops the row)
        self.HIST[0, rs] = self.H0[0]
        self.LOST[:, rs] = False
        plans = []
        for i, rng in zip(rows, rngs):
            plan = ModePlan(o.switching, cfg.tau_d, cfg.tau_s, cfg.horizon, cfg.n_modes,
                            cfg.initial_mode, rng, spread=o.switching_spread)
            self.plans[i] = plan
            plans.append(plan)
            self.stop_reason[i] = ""
        self._store_plans(list(rows), plans)
        self.ready[r] = True
        self._ready_all = bool(self.ready.all())
        attacker_observe(self.F, self.I, self.PI, self.PF, self.fpar, self.ipar, self.obs, r)

    def reset_row(self, i: int, rng: np.random.Generator) -> None:
        self.reset_rows([i], [rng])

    def _extend(self, i: int) -> None:
        """Row ``i`` outgrew its drawn plan: draw the next chunk (ModePlan._extend)."""
        plan = self.plans[i]
        assert plan is not None
        k = int(self.I[i, kn.K])
        while plan.drawn_periods < k + 1:
            plan._extend()
        self._store_plans([i], [plan])

    # ---------------------------------------------------------------- step
    def step(self, actions: np.ndarray, rows: np.ndarray | None = None) -> StepOut:
        """Jam where ``actions`` is 1 and the budget allows; step every row (rows outside
        ``rows`` neither jam nor step nor report; the env resets them right after)."""
        if not self._ready_all:
            raise RuntimeError("call reset() before step()")
        act = self._act
        np.copyto(act, actions, casting="unsafe")
        active = self._all
        if rows is not None:
            active = np.zeros(self.B, dtype=np.int64)
            active[np.asarray(rows, dtype=np.int64)] = 1
        # fresh, contiguous outputs: nothing below is a strided read of the row tables (those
        # cost about 0.1 ms each at B = 4096, once the kernel has streamed the rows), and the
        # StepOut owns its arrays
        outf, outb = np.empty((7, self.B)), np.empty((3, self.B), dtype=np.bool_)
        self._run(act, active, outf, outb)
        self.outf, self.outb = outf, outb
        term = outb[0]
        if term.any():
            for i in np.flatnonzero(term).tolist():
                self._reason(i)
        return StepOut(outf[0], outf[1:6].T, self.term_names,  # type: ignore[arg-type]
                       term, outb[1], outb[2], norm=outf[6])

    def step_one(self, action: int) -> tuple[float, list[float], bool, bool, bool]:
        """:meth:`step` of a batch of one, in Python scalars (the scalar env's fast path):
        ``(reward, reward terms, terminated, blocked, jammed)``."""
        if not self._ready_all:
            raise RuntimeError("call reset() before step()")
        self._act[0] = action
        self._run(self._act, self._all, self.outf, self.outb)
        o = self.outf[:6, 0].tolist()
        term, blocked, jam = self.I[0, TERM:JAM + 1].tolist()
        if term:
            self._reason(0)
        return o[0], o[1:], term == 1, blocked == 1, jam == 1

    def _run(self, act: np.ndarray, active: np.ndarray, outf: FloatArray,
             outb: np.ndarray) -> None:
        """The compiled step, after drawing the plans of rows that outgrew them; errors for
        stepping a terminated row or a switch inside a period under S1-cor."""
        while True:
            code = attacker_step(self.F, self.I, self.HIST, self.PI, self.PF, self.LOST,
                                 self.mats, self.gam, self.fpar, self.ipar, self.GT, self.FT,
                                 act, active, outf, outb, self.obs, self.S)
            if code == 0:
                return
            if code > 0:
                late = (self.I[:, kn.K] + 2 > self.I[:, WIDTH]) & (active == 1)
                for i in np.flatnonzero(late).tolist():
                    self._extend(i)
                continue
            if code >= -self.B:
                i = -code - 1
                raise RuntimeError(f"the episode has terminated ({self.stop_reason[i]}); call "
                                   "reset() before step()")
            i = -code - self.B - 1
            k = int(self.I[i, kn.K])
            raise ScheduleError(
                f"S1-cor (Corollary 1) needs switches at sampling instants; row {i}, period "
                f"{k} has a switch {self.PF[k, i, 1]:.6g} s after t_k")

    def _reason(self, i: int) -> None:
        r = self.I[i]
        self.stop_reason[i] = kn.stop_message(
            int(r[kn.STOP]), int(r[kn.STOP_K]), float(self.F[i, 9 * self.n_x + 3]),
            self.cfg.divergence_threshold, int(r[kn.EXHAUST]), self.H)

    # ---------------------------------------------------------------- views
    def observe(self) -> np.ndarray:
        """(B, d) float32 observations (a copy), checked finite in the kernel."""
        return self.obs.copy()

    def allowed_jam(self) -> np.ndarray:
        """(B,) bool: jamming the next period keeps the budget."""
        return self.I[:, ALLOWED] == 1

    @property
    def stopped(self) -> np.ndarray:
        return self.I[:, kn.STOP] != kn.STOP_NONE

    @property
    def x(self) -> FloatArray:
        """(B, n) x(t_k)."""
        return self.F[:, : self.n_x].copy()

    @property
    def norm(self) -> FloatArray:
        return self.F[:, self._base].copy()

    @property
    def enc_range(self) -> FloatArray:
        return self.F[:, 2 * self.n_x].copy()

    @property
    def dec_range(self) -> FloatArray:
        return self.F[:, 3 * self.n_x + 1].copy()

    @property
    def k(self) -> np.ndarray:
        return self.I[:, kn.K].copy()

    @property
    def ctrl(self) -> np.ndarray:
        return self.I[:, kn.Q].copy()

    @property
    def plant(self) -> np.ndarray:
        kk = np.minimum(self.I[:, kn.K], self.PI.shape[0] - 1)
        return self.PI[kk, np.arange(self.B), 0]

    @property
    def saturated(self) -> np.ndarray:
        return self.I[:, kn.SAT] == 1

    @property
    def desync(self) -> np.ndarray:
        return self.I[:, DESYNC] == 1

    @property
    def jamming(self) -> np.ndarray:
        return self.I[:, JAMMING] == 1

    def budget_row(self, i: int) -> list[float]:
        """Row ``i``'s remaining budget, each entry clipped to [0, 1]."""
        if not self.budget_keys:
            return []
        fd: Any = self.budget
        f = self.F[i]
        return [max(0.0, min(float(f[self._base + 2]) / max(fd.n0, 1.0), 1.0)),
                max(0.0, min(float(f[self._base + 3]) / max(fd.kappa, 1e-12), 1.0))]

    # ---------------------------------------------------------------- traces
    def dos_schedule(self, i: int) -> DoSSchedule:
        return DoSSchedule.from_mask(self.LOST[: int(self.I[i, kn.K]), i], self.tau_s)

    def switching_signal(self, i: int) -> SwitchingSignal:
        plan = self.plans[i]
        assert plan is not None
        return plan.signal(int(self.I[i, kn.K]))

    def trace(self, i: int) -> Any:
        """Row ``i``'s episode so far as a :class:`~swq_gym.loop.Trace`, by replaying its
        switching plan and its applied jams on the reference core (one
        :class:`~swq_gym.loop.ClosedLoop`): the fused core keeps no per-instant history, and
        the replay equals its trajectory to rounding (tests/test_fused.py)."""
        K = int(self.I[i, kn.K])
        if not self.ready[i]:
            raise RuntimeError("call reset() first")
        loop = self.cfg.new_loop()
        PI, PF = self.PI, self.PF
        for k in range(K):
            nins = int(PI[k, i, 2])
            inside = [(float(PF[k, i, 1 + s]), int(PI[k, i, 3 + s])) for s in range(nins)]
            loop.step(bool(self.LOST[k, i]), int(PI[k, i, 0]), inside, bool(PI[k, i, 1]))
            if loop.stop_reason:
                break
        return loop.trace(self.switching_signal(i), self.dos_schedule(i))
