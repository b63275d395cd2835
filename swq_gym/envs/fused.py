"""The fused attacker core: budget, period (S1, S1-cor, S2, S3, S4-TT, S4-ET), observation and reward of every
row in one compiled call (numba), for the scalar and the vector attacker env alike.

:class:`FusedAttackerRows` has the interface of :class:`~swq_gym.envs.rows.AttackerRows` (and
of :class:`~swq_gym.envs.batched.BatchedAttackerRows`). Each :meth:`~FusedAttackerRows.step` is
one call of :func:`swq_gym.engines.kernels.attacker_step`, which for every row

1. enforces the DoS budget (the token buckets of
   :class:`~swq_gym.timing.FrequencyDurationBudget`, Assumptions DoSF/DoSD; a maximum DoS
   length, :class:`~swq_gym.timing.MaxLengthBudget`, alone or after DoSF/DoSD as S2's envs
   combine them; the intermittent DoS of :class:`~swq_gym.timing.IntermittentBudget`; or no
   budget: :func:`budget_parts`),
2. runs the period (:func:`swq_gym.engines.kernels.s1_period`: Strategy 1 or S1-cor, Lemmas 1-2;
   :func:`swq_gym.engines.kernels.origin_period`: Strategy 2 or 3, Lemmas lemma4 / lemma5;
   :func:`swq_gym.engines.kernels.s4_period`: Strategy 4-TT or 4-ET, Theorems thm_time / thm1_ET),
3. computes the observation (``obs="full"`` or ``"channel"``, the features of
   :class:`~swq_gym.envs.rows.AttackerFullObs` / ``AttackerChannelObs`` with the same clips)
   and the reward terms (``growth`` or ``quadratic`` plus the bonuses).

Rows are independent (the same compiled code runs row after row), so row ``i`` of a vector env
is bit for bit a scalar env with the same seed and actions, and a step can run as contiguous
row ranges on several threads with the same results (``threads``; the kernel releases the GIL,
each thread has its own scratch space, and every row is checked before any range runs).
Against the reference engine (one :class:`~swq_gym.loop.ClosedLoop` per row, ``engine="reference"``)
the trajectories agree to rounding:
the budget, the jams and every discrete event are the same, states and ranges agree to about
1e-12 relative (tests/test_fused.py, tests/test_fused_origin.py, tests/test_fused_s4.py).
Where the fused engine does not apply (other budgets, S4-ET's as-printed decoder, robustness
options, rendering: :func:`fused_unsupported`), the envs use the batched or the row cores.

Switching plans are drawn per row at reset, with the same draws as the other cores
(:class:`~swq_gym.envs.schedule.ModePlan`; two-mode ``random`` switching, the default, through
:func:`~swq_gym.envs.schedule.draw_random_chunks`, which makes the same calls for all rows at
once), and kept as each row's switch events in order: ``EV_KEY[i, e]`` the key (``2 k`` for a
switch exactly at ``t_k``, ``2 k + 1`` for one inside period ``k``; :data:`~swq_gym.engines.kernels.NO_EVENT`
after the last), ``EV_MODE[i, e]`` the new mode and ``EV_OFFSET[i, e]`` the offset from ``t_k``. The kernel
walks them with a pointer per row as :meth:`ModePlan.advance` walks its plan (the mode at
``t_k``, a switch at ``t_k``, the time of the last switch are row columns), so a reset writes a
few entries per row, not a table over the horizon.
"""

from __future__ import annotations

import math
from typing import Any, cast

import numpy as np

from .._numba_cache import COMPILED, compile_notice
from .._types import FloatArray
from ..engines import kernels as kn
from ..engines.batch import BatchLoop
from ..engines.compiled import (
    COMPILED_STRATEGIES,
    STRATEGY_KIND,
    STRATEGY_TABLES,
    compiled_unsupported,
    initial_rows,
    strategy_slots,
)
from ..engines.kernels import (
    ALLOWED,
    DESYNC,
    JAM,
    JAMMING,
    LAST_ATT,
    N_INT_ENV,
    NO_EVENT,
    TERM,
    WIDTH,
    attacker_observe,
    attacker_ready,
    attacker_step,
)
from ..engines.threads import row_ranges, run_ranges
from ..errors import OptionError, ScheduleError, check_batch
from ..features import log_norm
from ..strategies import law_family
from ..timing import (
    Budget,
    CombinedBudget,
    DoSSchedule,
    FrequencyDurationBudget,
    IntermittentBudget,
    MaxLengthBudget,
    SwitchingSignal,
)
from .batched import make_batch_loop
from .config import LoopConfig, robustness_unsupported
from .options import AttackerOptions
from .rows import AttackerChannelObs, AttackerFullObs, StepOut
from .schedule import (
    SAME_PLAN,
    LazyPlans,
    ModePlan,
    draw_random_chunks,
    lean_events,
    plan_events,
)

#: strategies the fused engine runs (the compiled engine's: the same period code)
FUSED_STRATEGIES = COMPILED_STRATEGIES


def fused_unsupported(cfg: LoopConfig) -> str:
    """Why the fused engine cannot run this configuration ("" if it can)."""
    why = robustness_unsupported(cfg)
    if why:
        return why
    why = compiled_unsupported(cfg.strategy, {}) or cfg.engine_fallback  # a plug-in's reason
    if why:
        return why
    if law_family(cfg.strategy) == "S4-ET" and \
            cfg.strategy_options.get("et_decoder", "replay") != "replay":
        return ("S4-ET's et_decoder='as-printed' (per row, the C library's powers; fused: the "
                "default 'replay')")
    b = cfg.budget
    if b is not None and budget_parts(b) is None:
        return (f"budget {type(b).__name__} (fused: FrequencyDurationBudget, MaxLengthBudget, "
                "their CombinedBudget in that order, IntermittentBudget, or none)")
    return ""


def budget_parts(b: Budget | None) -> tuple[FrequencyDurationBudget | None,
                                            MaxLengthBudget | IntermittentBudget | None] | None:
    """``(frequency-duration part, run part)`` of a budget the kernel enforces (each None if
    absent), or None if it cannot: DoSF/DoSD, a maximum DoS length (Strategy 2's Assumption),
    both as ``CombinedBudget((FrequencyDurationBudget, MaxLengthBudget))``, or the intermittent
    DoS of Assumption (ass_attacknum) (Example B's budget)."""
    if b is None:
        return None, None
    if type(b) is FrequencyDurationBudget:
        return b, None
    if type(b) in (MaxLengthBudget, IntermittentBudget):
        return None, b  # type: ignore[return-value]
    if type(b) is CombinedBudget and len(b.parts) == 2 and \
            type(b.parts[0]) is FrequencyDurationBudget and type(b.parts[1]) is MaxLengthBudget:
        return b.parts[0], b.parts[1]
    return None


class FusedAttackerRows(LazyPlans):
    """Attacker rows on the fused kernel (see the module docstring); the interface of
    :class:`~swq_gym.envs.rows.AttackerRows` that the envs and the SB3 adapter use."""

    #: :meth:`step` returns arrays that are fresh each step and held by nobody else, so the
    #: vector env hands them out without copying them
    fresh_outputs = True

    def __init__(self, cfg: LoopConfig, batch: int, opts: AttackerOptions,
                 threads: int | str = 1, ring: int | None = None) -> None:
        """``ring``: the instants the decoder's ring holds (``BatchLoop(history=...)``, the
        prototype's); None, :func:`~swq_gym.envs.batched.make_batch_loop`'s rule. A rebuild
        reaching back further stops the row (tests set a small one)."""
        why = fused_unsupported(cfg)
        if why:
            raise OptionError(f"engine='compiled' cannot run {why}; use engine='batched' or "
                              "'reference'")
        B = self.B = check_batch(batch)
        #: threads that step the rows (:func:`resolve_threads`) and the contiguous row ranges
        #: they take one at a time (one range: all rows); rows are independent, so the
        #: trajectories do not depend on them, bit for bit
        self.threads, self._ranges = row_ranges(threads, B)
        self.cfg, self.opts = cfg, opts
        self.tau_s = cfg.tau_s
        self.n_x, self.n_modes = n, _ = cfg.system.n_x, cfg.n_modes
        self.history = opts.channel_history if opts.obs == "channel" else 0
        # the constants, validated and built as the batched engine does
        # (and with the ring the batched engine keeps: S4-ET's covers an episode)
        # the constants tables are read off a batched loop's internals (not the Engine interface)
        proto = cast(BatchLoop, make_batch_loop(cfg, 1, exact=True) if ring is None else
                     make_batch_loop(cfg, 1, exact=True, history=ring))
        self.H = proto.H
        kind = self.kind = STRATEGY_KIND[law_family(cfg.strategy)]
        self.mats, self.gam, fp, ip, self.GT, self.FT = STRATEGY_TABLES[kind](proto)
        self.laws = strategy_slots(proto)  # the range laws the period code calls
        self.budget = cfg.budget
        parts = budget_parts(cfg.budget)
        assert parts is not None
        b, ml = parts  # the frequency-duration part (b) and the maximum-length part (ml)
        self._max_length = ml
        sleep = ml if isinstance(ml, IntermittentBudget) else None
        self.budget_keys: tuple[str, ...] = \
            (("frequency_tokens", "duration_tokens") if b else ()) + \
            (("run_left",) if ml else ()) + (("sleep_left",) if sleep else ())
        fd: Any = b
        Q = np.asarray(opts.Q, dtype=np.float64).reshape(n, n) if opts.reward == "quadratic" \
            else np.zeros((n, n))
        env_f = [cfg.tau_s, fd.tau_D if b else 1.0, fd.T if b else 2.0, fd.n0 if b else 0.0,
                 fd.kappa if b else 0.0, fd.tol if b else 0.0, opts.state_scale,
                 opts.saturation_bonus, opts.desync_bonus, opts.jam_cost, opts.divergence_bonus,
                 opts.quadratic_clip, float(cfg.horizon), cfg.tau_d, math.log1p(cfg.horizon)]
        self.fpar = np.concatenate([fp, np.array(env_f, dtype=np.float64), Q.reshape(-1)])
        self.ipar = np.concatenate([ip, np.array([1 if b else 0, 0 if opts.obs == "full" else 1,
                                                  0 if opts.reward == "growth" else 1,
                                                  self.history], dtype=np.int64),
                                    np.array([kind, proto.c.n_max if kind == kn.KIND_S2 else 0,
                                              ml.n_max if ml else 0,
                                              sleep.n_min if sleep else -1], dtype=np.int64)])
        assert self.ipar.size == kn.I_SLEEP_MIN + 1
        me: Any = self
        fn = AttackerFullObs(me, opts.state_scale) if opts.obs == "full" else \
            AttackerChannelObs(me)
        self.features = fn.features
        self.term_names = (opts.reward, "saturation", "desync", "jam_cost", "divergence")
        cols = kn.float_columns(n)
        self._base = cols["end"].start
        self._stop_col = cols["stop_value"].start
        assert self._base == kn.env_base(n)
        nf = self._base + kn.E_HIST + self.history
        # the initial row (BatchLoop.reset, BatchedAttackerRows.reset_rows): the period's
        # columns as the compiled engine's rows start, then the env's
        self.F0, self.I0, self.H0 = initial_rows(proto, kind, nf, N_INT_ENV)
        x0n = float(np.max(np.abs(proto.x0)))
        base = self._base
        self.F0[base + kn.E_NORM] = x0n
        self.F0[base + kn.E_LOGN] = float(log_norm(x0n))
        if b:
            self.F0[base + kn.E_TOKF], self.F0[base + kn.E_TOKD] = fd.n0, fd.kappa
        self.F0[base + kn.E_LAST_T] = 0.0
        self.F0[base + kn.E_HIST:] = 1.0
        self.I0[LAST_ATT] = -1
        if sleep is not None:  # IntermittentBudget.init_state
            self.I0[kn.JAM_SLEEP] = 0 if sleep.initial_sleep else sleep.n_min
        self.I0[kn.PLANT] = cfg.initial_mode
        self.chunk = ModePlan.chunk_periods(cfg.horizon, cfg.tau_d, cfg.tau_s,
                                            opts.switching_spread)
        self.I0[WIDTH] = self.chunk + 1
        self.F = np.tile(self.F0, (B, 1))
        # Cases 7-8: z-tilde, the open-loop offset
        self.AUX = np.zeros((B, kn.columns(kn.AUX_LAYOUT, n)["end"].start))
        self.I = np.tile(self.I0, (B, 1))
        self.HIST = np.tile(self.H0[:, None, :], (1, B, 1))
        # the rows' switch events (see the module docstring), a few columns, grown as needed
        self.EV_KEY = np.full((B, 8), NO_EVENT, dtype=np.int64)
        self.EV_MODE = np.zeros((B, 8), dtype=np.int64)
        self.EV_OFFSET = np.zeros((B, 8))
        self.LOST = np.zeros((self.chunk + 2, B), dtype=bool)  # jammed periods, for traces
        # each row's plan: its ModePlan, the switch times of its first chunk as
        # draw_random_chunks drew them, or SAME_PLAN (a plan that draws nothing: every such row has
        # the core's one event list, _same); a ModePlan is made from them when one is needed
        self._plans: list[ModePlan | list[float] | str | None] = [None] * B
        self._rngs: list[np.random.Generator | None] = [None] * B
        self._same: tuple[np.ndarray, FloatArray, np.ndarray] | None = None
        self.obs = np.zeros((B, self.features.size), dtype=np.float32)
        # what a step reports, one contiguous row each (attacker_step): the reward, its terms
        # and the norm; terminated, blocked, jammed. step() hands out fresh ones each time
        self.outf = np.zeros((7, B))
        self.outb = np.zeros((3, B), dtype=np.bool_)
        # the kernel's scratch space, one per thread
        self.S = np.zeros((self.threads, kn.N_SCRATCH, 2 * n))
        self.stop_reason = [""] * B
        self._act = np.zeros(B, dtype=np.int8)  # one byte a row: the kernel streams them
        self._all = np.ones(B, dtype=np.int8)
        self.ready = np.zeros(B, dtype=bool)
        self._cold = "fused attacker step" not in COMPILED
        self._ready_all = False

    # ---------------------------------------------------------------- plans
    #: a ModePlan's switches as ``(key, offset, new mode)`` (the kernel's keys)
    _plan_events = staticmethod(plan_events)

    def _set_events(self, r: np.ndarray, c: np.ndarray, key: np.ndarray, off: FloatArray,
                    mode: np.ndarray, pointer: int = 0) -> None:
        """Write the events of rows ``r`` (entry ``e`` is of row ``r[c[e]]``, in order), with
        ``pointer`` events already applied."""
        R = r.size
        counts = np.bincount(c, minlength=R)
        E = int(counts.max()) if R else 0
        if E > self.EV_KEY.shape[1]:
            grow = E - self.EV_KEY.shape[1]
            self.EV_KEY = np.pad(self.EV_KEY, ((0, 0), (0, grow)), constant_values=NO_EVENT)
            self.EV_MODE = np.pad(self.EV_MODE, ((0, 0), (0, grow)))
            self.EV_OFFSET = np.pad(self.EV_OFFSET, ((0, 0), (0, grow)))
        self.EV_KEY[r] = NO_EVENT
        pos = np.arange(c.size) - np.repeat(np.cumsum(counts) - counts, counts)
        rr = r[c]
        self.EV_KEY[rr, pos] = key
        self.EV_MODE[rr, pos] = mode
        self.EV_OFFSET[rr, pos] = off
        self.I[r, kn.EVP] = pointer
        self._set_next(r)

    def _set_next(self, r: np.ndarray) -> None:
        """The copy of the next event's key that the kernel reads (kernels.E_NEXT)."""
        p = self.I[r, kn.EVP].astype(np.int64)
        E = self.EV_KEY.shape[1]
        key = np.where(p < E, self.EV_KEY[r, np.minimum(p, E - 1)], NO_EVENT)
        self.F[r, self._base + kn.E_NEXT] = key.astype(np.float64)

    def _store_plans(self, rows: list[int], rngs: list[np.random.Generator]) -> None:
        """Draw the first chunk of the plans of ``rows`` and write their events."""
        cfg, o = self.cfg, self.opts
        r = np.asarray(rows, dtype=np.int64)
        tau = self.tau_s
        same = self._same_events()
        if same is not None:  # one event list for every row (a ModePlan per row: 0.15 ms)
            key, off, mode = same
            R, E = r.size, key.size
            for i, rng in zip(rows, rngs):
                self._plans[i] = SAME_PLAN
                self._rngs[i] = rng
            self._set_events(r, np.repeat(np.arange(R, dtype=np.int64), E), np.tile(key, R),
                             np.tile(off, R), np.tile(mode, R))
            return
        if self._lean(rngs):
            per_row, T, c, mode = draw_random_chunks(rngs, cfg.tau_d, self.chunk * tau,
                                                     cfg.initial_mode, o.switching_spread)
            # ModePlan._extend's reading of each switch, for all of them at once
            keep, key, off = lean_events(T, tau, self.chunk)
            for i, times, rng in zip(rows, per_row, rngs):
                self._plans[i] = times
                self._rngs[i] = rng
            self._set_events(r, c[keep], key[keep], off[keep], mode[keep])
            return
        cs, keys, offs, modes = [], [], [], []
        for ci, (i, rng) in enumerate(zip(rows, rngs)):
            plan = self._new_plan(rng)
            self._plans[i] = plan
            self._rngs[i] = rng
            for kk, ff, mm in self._plan_events(plan):
                cs.append(ci)
                keys.append(kk)
                offs.append(ff)
                modes.append(mm)
        self._set_events(r, np.asarray(cs, dtype=np.int64), np.asarray(keys, dtype=np.int64),
                         np.asarray(offs, dtype=np.float64), np.asarray(modes, dtype=np.int64))

    def reset_rows(self, rows: list[int], rngs: list[np.random.Generator]) -> None:
        """Reset ``rows`` with their generators (the draws of AttackerRows.reset_row)."""
        if not rows:
            return
        r = np.asarray(rows, dtype=np.int64)
        rs: Any = slice(int(r[0]), int(r[0]) + len(r)) if bool((np.diff(r) == 1).all()) else r
        self.F[rs] = self.F0
        self.AUX[rs] = 0.0
        self.I[rs] = self.I0
        # only slot 0 (instant 0): the kernel reads a slot only after this episode wrote it
        # (Case 8 reads instants ks..k - 1; a rebuild reaching back H instants stops the row)
        self.HIST[0, rs] = self.H0[0]
        self.LOST[:, rs] = False
        for i in rows:
            self.stop_reason[i] = ""
        self._store_plans(list(rows), list(rngs))
        self.ready[r] = True
        self._ready_all = bool(self.ready.all())
        with compile_notice("fused attacker"):
            attacker_observe(self.F, self.I, self.fpar, self.ipar, self.obs, r)

    def reset_row(self, i: int, rng: np.random.Generator) -> None:
        self.reset_rows([i], [rng])

    def _extend(self, i: int) -> None:
        """Row ``i`` outgrew its drawn plan: draw the next chunk (ModePlan._extend) and write
        the row's events again, the pointer after those already applied."""
        plan = self.modeplan(i)
        k = int(self.I[i, kn.PERIOD])
        while plan.drawn_periods < k + 1:
            plan._extend()
        ev = self._plan_events(plan)
        self._set_events(np.array([i]), np.zeros(len(ev), dtype=np.int64),
                         np.array([e[0] for e in ev], dtype=np.int64),
                         np.array([e[1] for e in ev], dtype=np.float64),
                         np.array([e[2] for e in ev], dtype=np.int64),
                         pointer=sum(1 for e in ev if e[0] <= 2 * k))  # applied up to t_k
        self.I[i, WIDTH] = plan.drawn_periods + 1
        W = plan.drawn_periods + 2
        if W > self.LOST.shape[0]:
            self.LOST = np.concatenate([self.LOST, np.zeros((W - self.LOST.shape[0], self.B),
                                                            dtype=bool)])

    def periods(self, i: int, K: int) -> list[tuple[int, list[tuple[float, int]], bool]]:
        """Row ``i``'s periods ``0..K-1`` as ``(sigma(t_k), [(offset, new mode), ...] inside,
        switch exactly at t_k)``: the walk of its events that the kernel makes (what
        ModePlan.current gives, tests/test_fused.py)."""
        EV_KEY, EV_MODE, EV_OFFSET = self.EV_KEY[i], self.EV_MODE[i], self.EV_OFFSET[i]
        E = EV_KEY.size
        mode, at, p = self.cfg.initial_mode, False, 0
        out = []
        for k in range(K):
            inside = []
            while p < E and EV_KEY[p] == 2 * k + 1:
                inside.append((float(EV_OFFSET[p]), int(EV_MODE[p])))
                p += 1
            out.append((mode, inside, at))
            if inside:
                mode = inside[-1][1]
            at = bool(p < E and EV_KEY[p] == 2 * (k + 1))
            if at:
                mode = int(EV_MODE[p])
                p += 1
        return out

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
            active = np.zeros(self.B, dtype=np.int8)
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
        if self._cold:  # the first step of the process compiles the kernel (or loads it)
            self._cold = False
            with compile_notice("fused attacker step"):
                return self._run(act, active, outf, outb)
        while True:
            if self.threads == 1:
                code = self._rows(act, active, outf, outb, 0, 0, True)
            else:  # check every row first: a range that stops must not leave others stepped
                code = attacker_ready(self.F, self.I, self.ipar, active)
                if code == 0:
                    self._threaded(act, active, outf, outb)
            if code == 0:
                return
            if code > 0:
                late = (self.I[:, kn.PERIOD] + 2 > self.I[:, WIDTH]) & (active == 1)
                for i in np.flatnonzero(late).tolist():
                    self._extend(i)
                continue
            if code >= -self.B:
                i = -code - 1
                raise RuntimeError(f"the episode has terminated ({self.stop_reason[i]}); call "
                                   "reset() before step()")
            i = -code - self.B - 1
            k = int(self.I[i, kn.PERIOD])
            raise ScheduleError(
                f"S1-cor (Corollary 1) needs switches at sampling instants; row {i}, period "
                f"{k} has a switch {self.EV_OFFSET[i, self.I[i, kn.EVP]]:.6g} s after t_k")

    def _rows(self, act: np.ndarray, active: np.ndarray, outf: FloatArray, outb: np.ndarray,
              r: int, t: int, check: bool = False) -> int:
        """:func:`~swq_gym.engines.kernels.attacker_step` on range ``r`` of the rows, with thread
        ``t``'s scratch space (``check``: check the rows first, else the caller has)."""
        lo, hi = self._ranges[r]
        return attacker_step(self.F, self.AUX, self.I, self.HIST, self.EV_KEY, self.EV_MODE, self.EV_OFFSET,  # type: ignore[no-any-return]
                             self.LOST, self.mats, self.gam, self.fpar, self.ipar, self.GT,
                             self.FT, act, active, outf, outb, self.obs, self.S[t], lo, hi,
                             check, self.laws.addresses)

    def _threaded(self, act: np.ndarray, active: np.ndarray, outf: FloatArray,
                  outb: np.ndarray) -> None:
        """Every range on the threads (:func:`run_ranges`; the rows were checked)."""
        run_ranges(len(self._ranges), self.threads,
                   lambda r, t: self._rows(act, active, outf, outb, r, t))

    def _reason(self, i: int) -> None:
        r = self.I[i]
        self.stop_reason[i] = kn.stop_message(
            int(r[kn.STOP]), int(r[kn.STOP_K]), float(self.F[i, self._stop_col]),
            self.cfg.divergence_threshold, int(r[kn.EXHAUST]), self.H,
            "an S4-ET zoom-out rebuild (equ_Ekd_ack_et, et_decoder='replay')"
            if self.kind == kn.KIND_S4_ET else "a Case 8 rebuild")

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
        return self.F[:, self._base + kn.E_NORM].copy()

    @property
    def enc_range(self) -> FloatArray:
        return self.F[:, kn.float_columns(self.n_x)["enc_range"]][:, 0].copy()

    @property
    def dec_range(self) -> FloatArray:
        return self.F[:, kn.float_columns(self.n_x)["dec_range"]][:, 0].copy()

    @property
    def k(self) -> np.ndarray:
        return self.I[:, kn.PERIOD].astype(np.int64)

    @property
    def ctrl(self) -> np.ndarray:
        return self.I[:, kn.CTRL_MODE].astype(np.int64)

    @property
    def plant(self) -> np.ndarray:
        return self.I[:, kn.PLANT].astype(np.int64)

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
        fd, ml = budget_parts(self.budget) or (None, None)
        f = self.F[i]
        out = []
        if fd is not None:
            out += [max(0.0, min(float(f[self._base + kn.E_TOKF]) / max(fd.n0, 1.0), 1.0)),
                    max(0.0, min(float(f[self._base + kn.E_TOKD]) / max(fd.kappa, 1e-12), 1.0))]
        if ml is not None:
            out.append(max(0.0, min((ml.n_max - int(self.I[i, kn.JAM_RUN])) / ml.n_max, 1.0)))
        if isinstance(ml, IntermittentBudget):
            left = max(ml.n_min - int(self.I[i, kn.JAM_SLEEP]), 0) / max(ml.n_min, 1)
            out.append(max(0.0, min(left, 1.0)))
        return out

    # ---------------------------------------------------------------- traces
    def dos_schedule(self, i: int) -> DoSSchedule:
        return DoSSchedule.from_mask(self.LOST[: int(self.I[i, kn.PERIOD]), i], self.tau_s)

    def switching_signal(self, i: int) -> SwitchingSignal:
        return self.modeplan(i).signal(int(self.I[i, kn.PERIOD]))

    def trace(self, i: int) -> Any:
        """Row ``i``'s episode so far as a :class:`~swq_gym.loop.Trace`, by replaying its
        switching plan and its applied jams on the reference engine (one
        :class:`~swq_gym.loop.ClosedLoop`): the fused engine keeps no per-instant history, and
        the replay equals its trajectory to rounding (tests/test_fused.py)."""
        K = int(self.I[i, kn.PERIOD])
        if not self.ready[i]:
            raise RuntimeError("call reset() first")
        loop = self.cfg.new_loop()
        for k, (mode, inside, at) in enumerate(self.periods(i, K)):
            loop.step(bool(self.LOST[k, i]), mode, inside, at)
            if loop.stop_reason:
                break
        return loop.trace(self.switching_signal(i), self.dos_schedule(i))
