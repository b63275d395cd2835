"""The fused defender engine: switch, opponent, budget, the period of each row and of its
attack-free twin, reward and observation of every row in one compiled call (numba), for the
scalar and the vector defender env alike (issue 16).

:class:`FusedDefenderRows` has the interface of :class:`~swq_gym.envs.rows.DefenderRows` (and
of :class:`~swq_gym.envs.batched_defender.BatchedDefenderRows`) that the envs, their SB3
adapter and the scripted opponents use. Its loops are the rows of a
:class:`~swq_gym.envs.fused.FusedAttackerRows` (``loops``) of ``2B`` rows with
``reward="excess"`` (row ``B + i`` is row ``i``'s twin: the same plant modes and switches, every
packet delivered), ``B`` otherwise; the attacker engine's plans are empty (the defender sets the
plant's mode), and its channel history is the defender's ``ack_history``. Each :meth:`step` is
one call of :func:`swq_gym.engines.kernels.defender_step`, which for every row makes the defender's
switch, the scripted opponent's wish (:func:`~swq_gym.engines.kernels._opponent_wants`), then runs the
fused attacker's step of the row and its twin (budget, period: :func:`swq_gym.engines.kernels._step_row`)
and computes the reward terms and the observation of :meth:`DefenderRows.step` and its
observation classes, with the features of :mod:`swq_gym.features`.

Opponents: the scripted ones of :mod:`swq_gym.envs.opponents` that the kernel knows by type
(``none``, ``greedy`` and ``max-duration-first``, ``periodic``, ``random``, ``switch-aware``);
others (``search``, a trained model, any other object) run on the batched or rows engines
(:func:`fused_defender_unsupported`). The random opponent draws one uniform per row and period
from the row's generator, the same values as :meth:`RandomAttack.act`: the engine reads them
ahead in blocks of :data:`DRAWS_AHEAD` (PCG64 and PCG64DXSM generators: gymnasium's) and gives
back what it did not use (``advance(-unused)``) before anything else draws from the generator
(a reset, a mission chunk: the same order of draws as the rows engine's) and on
:meth:`sync_generators`. Other generators are drawn one value at a time.

Against the rows engine (one :class:`~swq_gym.loop.ClosedLoop` and twin per row) the trajectories
agree to rounding, as the fused attacker's do: the switches, jams, blocks, terminations and the
generators' draws are the same, states, ranges and rewards agree to about 1e-12 relative
(tests/test_fused_defender.py). Rows are independent, so row ``i`` of a vector env is bit for bit
a scalar env with the same seed and actions, whatever the number of threads.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.random import PCG64, PCG64DXSM

from .._numba_cache import COMPILED, compile_notice
from .._types import FloatArray
from ..engines import kernels as kn
from ..engines.kernels import defender_observe, defender_ready, defender_step
from ..engines.threads import row_ranges, run_ranges
from ..errors import OptionError, check_batch
from ..features import dwell_threshold
from ..rules import switch_allowed_rows
from ..timing import DoSSchedule, SwitchingSignal
from .batched import PlanTables
from .config import LoopConfig
from .fused import FusedAttackerRows, fused_unsupported
from .opponents import GreedyAttack, NoAttack, PeriodicAttack, RandomAttack, SwitchAwareAttack
from .options import AttackerOptions, DefenderOptions
from .rows import DefenderObs, DefenderRealisticObs, StepOut

#: uniform draws read ahead per row for the random opponent (given back when unused)
DRAWS_AHEAD = 256
#: generators whose ``advance(-d)`` undoes ``d`` of ``random()``'s draws (one 64-bit output each)
REWINDABLE = (PCG64, PCG64DXSM)


def opponent_code(opponent: Any, cfg: LoopConfig) -> tuple[int, tuple[int, int, int, int],
                                                           tuple[float, float]]:
    """The kernel's code of a scripted opponent, its integer parameters (period, duration,
    offset, lead; the periodic cycle against ``cfg``'s budget) and its probabilities (p_start,
    p_continue), all from its rule (:mod:`swq_gym.attackers`); code -1 if the kernel does not
    know it (an exact type check: a subclass may act otherwise)."""
    t = type(opponent)
    if t is NoAttack:
        return kn.OPP_NONE, (1, 0, 0, 0), (0.0, 0.0)
    if t is GreedyAttack:
        return kn.OPP_GREEDY, (1, 0, 0, 0), (0.0, 0.0)
    if t is PeriodicAttack:
        period, duration, offset = opponent.cycle(cfg)
        return kn.OPP_PERIODIC, (period, duration, offset, 0), (0.0, 0.0)
    if t is RandomAttack:
        return kn.OPP_RANDOM, (1, 0, 0, 0), (float(opponent.rule.p_start),
                                             float(opponent.rule.p_continue))
    if t is SwitchAwareAttack:
        return kn.OPP_SWITCH_AWARE, (1, 0, 0, int(opponent.rule.lead)), (0.0, 0.0)
    return -1, (1, 0, 0, 0), (0.0, 0.0)


def fused_defender_unsupported(cfg: LoopConfig, opponent: Any,
                               render_mode: str | None = None) -> str:
    """Why :class:`FusedDefenderRows` cannot run this env ("" if it can)."""
    why = fused_unsupported(cfg)
    if why:
        return why
    if render_mode is not None:
        return (f"render_mode={render_mode!r} (it keeps no per-instant history, so it cannot "
                "render)")
    if opponent_code(opponent, cfg)[0] < 0:
        return (f"the attacker {type(opponent).__name__} (fused: none, greedy, "
                "max-duration-first, periodic, random, switch-aware)")
    return ""


class FusedDefenderRows:
    """Defender rows (and their twins) on the fused kernel (see the module docstring); the
    interface of :class:`~swq_gym.envs.rows.DefenderRows` that the envs use."""

    #: :meth:`step` returns arrays that are fresh each step and held by nobody else
    fresh_outputs = True

    def __init__(self, cfg: LoopConfig, batch: int, opts: DefenderOptions, opponent: Any,
                 threads: int | str = 1) -> None:
        why = fused_defender_unsupported(cfg, opponent)
        if why:
            raise OptionError(f"engine='compiled' cannot run {why}; use engine='batched' or "
                              "'reference'")
        B = self.B = check_batch(batch)
        self.threads, self._ranges = row_ranges(threads, B)
        self.cfg, self.opts, self.opponent = cfg, opts, opponent
        self.tau_s = cfg.tau_s
        n = self.n_x = cfg.system.n_x
        self.n_modes = cfg.n_modes
        self.history = opts.ack_history
        self.twinned = opts.reward == "excess"
        # the loops: fused attacker rows without switching plans (the defender switches), the
        # defender's ACKs as their channel history, their growth as the reward's base term
        aopts = AttackerOptions(
            switching="none", switching_spread=0.0, obs="channel", reward="growth",
            saturation_bonus=0.0, desync_bonus=0.0, jam_cost=0.0, divergence_bonus=0.0,
            Q=np.eye(n), quadratic_clip=1.0, state_scale=opts.state_scale,
            channel_history=opts.ack_history)
        self.loops = FusedAttackerRows(cfg, 2 * B if self.twinned else B, aopts)
        self.budget, self.budget_keys = self.loops.budget, self.loops.budget_keys
        me: Any = self  # the feature lists read n_x, n_modes, cfg, history only
        fn = DefenderRealisticObs(me) if opts.obs == "realistic" else DefenderObs(me)
        self.features = fn.features
        self.term_names = ("state", "lag", "switch", "saturation", "divergence")
        code, (period, duration, offset, lead), (p_start, p_cont) = opponent_code(opponent, cfg)
        self._random = code == kn.OPP_RANDOM
        self.dpar = np.concatenate([np.array(
            [dwell_threshold(cfg.tau_d), cfg.tau_d, opts.state_weight, opts.lag_weight,
             opts.switch_cost, opts.saturation_penalty, opts.divergence_penalty, p_start, p_cont,
             opts.state_scale, opts.cost_clip]), np.asarray(opts.Q, dtype=np.float64).ravel()])
        assert self.dpar.size == kn.DP_Q + n * n
        self.dipar = np.array(
            [code, period, duration, offset, lead,
             {"growth": kn.DR_GROWTH, "excess": kn.DR_EXCESS,
              "quadratic": kn.DR_QUADRATIC}[opts.reward],
             0 if opts.obs == "realistic" else 1, 1 if cfg.ack else 0, opts.ack_history,
             1 if self.twinned else 0], dtype=np.int64)
        self.DF = np.zeros((B, kn.N_DEF_FLOAT))
        self.DI = np.zeros((B, kn.N_DEF_INT), dtype=np.int64)
        M = DRAWS_AHEAD if self._random else 1
        self.U = np.zeros((B, M))
        self.DI[:, kn.D_UPTR] = M
        self.missions = PlanTables(B, cfg.horizon + 2)
        self.rngs: list[np.random.Generator | None] = [None] * B
        self.switch_times: list[list[float]] = [[] for _ in range(B)]
        self.switch_modes: list[list[int]] = [[] for _ in range(B)]
        self.stop_reason = [""] * B
        self.obs = np.zeros((B, self.features.size), dtype=np.float32)
        self.dout = np.zeros((6, B))
        self.doutb = np.zeros((4, B), dtype=np.bool_)
        self._outf = np.zeros((7, self.loops.B))
        self._outb = np.zeros((3, self.loops.B), dtype=np.bool_)
        self._act = np.zeros(self.loops.B, dtype=np.int8)
        self._dact = np.zeros(B, dtype=np.int8)
        self._all = np.ones(B, dtype=np.int8)
        self.S = np.zeros((self.threads, kn.N_SCRATCH, 2 * n))
        self.ready = np.zeros(B, dtype=bool)
        self._ready_all = False
        self._cold = "fused defender step" not in COMPILED

    # ---------------------------------------------------------------- generators
    def _give_back(self, i: int) -> None:
        """Undo row ``i``'s unused read-ahead draws on its generator (the buffer is then empty)."""
        M = self.U.shape[1]
        unused = M - int(self.DI[i, kn.D_UPTR])
        rng = self.rngs[i]
        if unused and rng is not None:
            rng.bit_generator.advance(-unused)  # type: ignore[attr-defined]
        self.DI[i, kn.D_UPTR] = M

    def _refill(self, i: int) -> None:
        """Row ``i``'s draws are used up: read the next ones (ahead where the generator can give
        them back, else one)."""
        rng = self.rngs[i]
        assert rng is not None
        M = self.U.shape[1]
        p = 0 if isinstance(rng.bit_generator, REWINDABLE) else M - 1
        self.U[i, p:] = rng.random(M - p)
        self.DI[i, kn.D_UPTR] = p

    def sync_generators(self) -> None:
        """Give every row's unused read-ahead draws back, so that each generator is where the
        rows engine leaves it (a step reads ahead again)."""
        if self._random:
            for i in range(self.B):
                self._give_back(i)

    # ---------------------------------------------------------------- rows
    def reset_rows(self, rows: list[int], rngs: list[np.random.Generator]) -> None:
        """Reset ``rows`` with their generators (the draws of :meth:`DefenderRows.reset_row`:
        the mission; the opponent's draws follow in the steps)."""
        if not rows:
            return
        cfg, o, B = self.cfg, self.opts, self.B
        r = np.asarray(rows, dtype=np.int64)
        if self._random:
            for i in rows:
                self._give_back(i)
        both = list(rows) + [B + i for i in rows] if self.twinned else list(rows)
        self.loops.reset_rows(both, list(rngs) * (2 if self.twinned else 1))
        for i, rng in zip(rows, rngs):
            self.rngs[i] = rng
            self.switch_times[i] = []
            self.switch_modes[i] = []
            self.stop_reason[i] = ""
        self.missions.store_missions(rows, rngs, cfg, o)
        DI = self.DI
        DI[r] = 0
        DI[r, kn.D_DEMAND] = self.missions.MODE[0, r]
        DI[r, kn.D_LAST_LOSS] = DI[r, kn.D_LAST_ACK] = -1
        DI[r, kn.D_INFORMED] = DI[r, kn.D_DELIVERED] = 1
        DI[r, kn.D_UPTR] = self.U.shape[1]
        self.DF[r, kn.D_LAST_SW] = 0.0 if o.dwell_from_start else -math.inf
        self._set_width(r)
        self.ready[r] = True
        self._ready_all = bool(self.ready.all())
        L = self.loops
        with compile_notice("fused defender"):
            defender_observe(L.F, L.I, L.fpar, L.ipar, self.DF, DI, self.dpar, self.dipar,
                             self.obs, r)

    def reset_row(self, i: int, rng: np.random.Generator) -> None:
        self.reset_rows([i], [rng])

    def _set_width(self, r: np.ndarray) -> None:
        """The instants rows ``r`` may reach before the kernel asks for more: those the loops'
        traces and the missions hold."""
        L = self.loops
        w = np.minimum(L.I[r, kn.WIDTH], self.missions.widths[r])
        L.I[r, kn.WIDTH] = w
        if self.twinned:
            L.I[r + self.B, kn.WIDTH] = w

    def _extend(self, i: int) -> None:
        """Row ``i`` reached the end of what is drawn: its uniform draws (read ahead again), or
        the mission's next chunk (drawn after the row's draw of this period, as
        :meth:`DefenderRows.step` draws it) and the loops' traces."""
        M = self.U.shape[1]
        if self._random and self.DI[i, kn.D_UPTR] >= M:
            self._refill(i)
        L = self.loops
        k = int(L.I[i, kn.PERIOD])
        if k + 2 <= int(L.I[i, kn.WIDTH]):
            return
        if k + 2 > self.missions.widths[i]:
            rng = self.rngs[i]
            assert rng is not None
            # the draw of period k comes before the chunk: the rest goes back, then is redrawn
            p = int(self.DI[i, kn.D_UPTR])
            after = M - p - 1 if self._random else 0
            if after:
                rng.bit_generator.advance(-after)  # type: ignore[attr-defined]
            row = np.zeros(self.B, dtype=bool)
            row[i] = True
            self.missions.cover_next(L.k[: self.B], row)
            if after:
                self.U[i, p + 1:] = rng.random(after)
        for j in ([i, self.B + i] if self.twinned else [i]):
            if k + 2 > L.modeplan(j).drawn_periods + 1:  # the loops' (empty) plans and traces
                L._extend(j)
            else:
                L.I[j, kn.WIDTH] = L.modeplan(j).drawn_periods + 1
        self._set_width(np.array([i]))

    # ---------------------------------------------------------------- step
    def step(self, actions: np.ndarray, rows: np.ndarray | None = None) -> StepOut:
        """Switch where ``actions`` is 1 and allowed, let the opponent jam, step the rows and
        their twins (rows outside ``rows`` neither switch, jam nor report; the env resets them
        right after). The reward is :meth:`DefenderRows.step`'s."""
        if not self._ready_all:
            raise RuntimeError("call reset() before step()")
        np.copyto(self._dact, actions, casting="unsafe")
        active = self._all
        if rows is not None:
            active = np.zeros(self.B, dtype=np.int8)
            active[np.asarray(rows, dtype=np.int64)] = 1
        dout, doutb = np.empty((6, self.B)), np.empty((4, self.B), dtype=np.bool_)
        self._run(active, dout, doutb)
        self.dout, self.doutb = dout, doutb
        self._after(doutb)
        return StepOut(dout[0], dout[1:6].T, self.term_names,  # type: ignore[arg-type]
                       doutb[0], doutb[1], doutb[2], norm=self.norm)

    def step_one(self, action: int) -> tuple[float, list[float], bool, bool, bool, bool]:
        """:meth:`step` of a batch of one, in Python scalars (the scalar env's fast path):
        ``(reward, reward terms, terminated, switch blocked, switched, jammed)``."""
        if not self._ready_all:
            raise RuntimeError("call reset() before step()")
        self._dact[0] = action
        self._run(self._all, self.dout, self.doutb)
        o = self.dout[:, 0].tolist()
        term, blocked, switched, jam = self.doutb[:, 0].tolist()
        if term or switched:
            self._after(self.doutb)
        return o[0], o[1:], term, blocked, switched, jam

    def _after(self, doutb: np.ndarray) -> None:
        """The stop reasons and the switch times of the step just made."""
        L = self.loops
        if doutb[0].any():
            for i in np.flatnonzero(doutb[0]).tolist():
                L._reason(i)
                self.stop_reason[i] = L.stop_reason[i]
        if doutb[2].any():
            tau = self.tau_s
            for i in np.flatnonzero(doutb[2]).tolist():
                self.switch_times[i].append((int(L.I[i, kn.PERIOD]) - 1) * tau)
                self.switch_modes[i].append(int(L.I[i, kn.PLANT]))

    def _run(self, active: np.ndarray, dout: FloatArray, doutb: np.ndarray) -> None:
        """The compiled step, after drawing what rows need; an error for stepping a
        terminated row."""
        if self._cold:  # the first step of the process compiles the kernel (or loads it)
            self._cold = False
            with compile_notice("fused defender step"):
                return self._run(active, dout, doutb)
        L = self.loops
        while True:
            if self.threads == 1:
                code = self._rows(active, dout, doutb, 0, 0, True)
            else:  # check every row first: a range that stops must not leave others stepped
                code = defender_ready(L.I, self.DI, self.U, self.dipar, active)
                if code == 0:
                    run_ranges(len(self._ranges), self.threads,
                               lambda r, t: self._rows(active, dout, doutb, r, t))
            if code == 0:
                return
            if code > 0:
                B, M = self.B, self.U.shape[1]
                I = L.I[:B]  # noqa: E741
                need = ((I[:, kn.PERIOD] + 2 > I[:, kn.WIDTH]) |
                        ((self.DI[:, kn.D_UPTR] >= M) & self._random)) & (active == 1)
                for i in np.flatnonzero(need).tolist():
                    self._extend(i)
                continue
            i = -code - 1
            L._reason(i)
            raise RuntimeError(f"the episode has terminated ({L.stop_reason[i]}); call "
                               "reset() before step()")

    def _rows(self, active: np.ndarray, dout: FloatArray, doutb: np.ndarray, r: int, t: int,
              check: bool = False) -> int:
        """:func:`~swq_gym.engines.kernels.defender_step` on range ``r`` of the rows, with thread
        ``t``'s scratch space."""
        lo, hi = self._ranges[r]
        L = self.loops
        return defender_step(  # type: ignore[no-any-return]
            L.F, L.AUX, L.I, L.HIST, L.EV_KEY, L.EV_MODE, L.EV_OFFSET, L.LOST, L.mats, L.gam,
            L.fpar, L.ipar, L.GT, L.FT, self._act, self._outf, self._outb, self.S[t], self.DF,
            self.DI, self.missions.MODE, self.U, self.dpar, self.dipar, self._dact, active,
            dout, doutb, self.obs, lo, hi, check, L.laws.addresses)

    # ---------------------------------------------------------------- views
    def observe(self) -> np.ndarray:
        """(B, d) float32 observations (a copy), checked finite in the kernel."""
        return self.obs.copy()

    def allowed_jam(self) -> np.ndarray:
        """(B,) bool: jamming the next period keeps the budget."""
        return self.loops.I[: self.B, kn.ALLOWED] == 1

    def switch_allowed(self) -> np.ndarray:
        """(B,) bool: switching to the demanded mode now keeps the dwell time and changes mode."""
        return switch_allowed_rows(self.k, self.tau_s, self.last_switch_t,  # type: ignore[no-any-return]
                                   self.dpar[kn.DP_DWELL], self.demand, self.plant)

    def _col(self, c: int) -> np.ndarray:
        return self.loops.I[: self.B, c].astype(np.int64)

    @property
    def k(self) -> np.ndarray:
        return self._col(kn.PERIOD)

    @property
    def plant(self) -> np.ndarray:
        """(B,) sigma(t_k), as the defender set it."""
        return self._col(kn.PLANT)

    @property
    def ctrl(self) -> np.ndarray:
        """(B,) the controller mode sigma-hat."""
        return self._col(kn.CTRL_MODE)

    @property
    def demand(self) -> np.ndarray:
        return self.DI[:, kn.D_DEMAND].copy()

    @property
    def last_switch_t(self) -> FloatArray:
        return self.DF[:, kn.D_LAST_SW].copy()

    @property
    def delivered(self) -> np.ndarray:
        return self.DI[:, kn.D_DELIVERED] == 1

    @property
    def informed(self) -> np.ndarray:
        return self.DI[:, kn.D_INFORMED] == 1

    @property
    def last_loss_k(self) -> np.ndarray:
        return self.DI[:, kn.D_LAST_LOSS].copy()

    @property
    def last_ack_k(self) -> np.ndarray:
        return self.DI[:, kn.D_LAST_ACK].copy()

    @property
    def jamming(self) -> np.ndarray:
        return self.loops.I[: self.B, kn.JAMMING] == 1

    @property
    def saturated(self) -> np.ndarray:
        return self.loops.I[: self.B, kn.SAT] == 1

    @property
    def desync(self) -> np.ndarray:
        return self.loops.I[: self.B, kn.DESYNC] == 1

    @property
    def stopped(self) -> np.ndarray:
        return self.loops.I[: self.B, kn.STOP] != kn.STOP_NONE

    @property
    def x(self) -> FloatArray:
        """(B, n) x(t_k)."""
        return self.loops.F[: self.B, : self.n_x].copy()

    @property
    def norm(self) -> FloatArray:
        return self.loops.F[: self.B, self.loops._base + kn.E_NORM].copy()

    @property
    def enc_range(self) -> FloatArray:
        return self.loops.F[: self.B, kn.float_columns(self.n_x)["enc_range"]][:, 0].copy()

    @property
    def dec_range(self) -> FloatArray:
        return self.loops.F[: self.B, kn.float_columns(self.n_x)["dec_range"]][:, 0].copy()

    @property
    def hist(self) -> FloatArray:
        """(B, H) the ACKs of the last ``ack_history`` packets (1: arrived), oldest first."""
        base = self.loops._base + kn.E_HIST
        return self.loops.F[: self.B, base:base + self.history].copy()

    def budget_row(self, i: int) -> list[float]:
        return self.loops.budget_row(i)

    # ---------------------------------------------------------------- traces
    def switching_signal(self, i: int) -> SwitchingSignal:
        return SwitchingSignal(self.cfg.initial_mode, np.asarray(self.switch_times[i]),
                               np.asarray(self.switch_modes[i], dtype=np.int64))

    def dos_schedule(self, i: int) -> DoSSchedule:
        return self.loops.dos_schedule(i)

    def trace(self, i: int) -> Any:
        """Row ``i``'s episode so far as a :class:`~swq_gym.loop.Trace`, by replaying its
        switches and jams on the reference engine (as
        :meth:`~swq_gym.envs.fused.FusedAttackerRows.trace`)."""
        if not self.ready[i]:
            raise RuntimeError("call reset() first")
        K = int(self.loops.I[i, kn.PERIOD])
        at = {round(t / self.tau_s): m for t, m in zip(self.switch_times[i],
                                                      self.switch_modes[i], strict=True)}
        loop = self.cfg.new_loop()
        mode = self.cfg.initial_mode
        for k in range(K):
            sw = k in at
            if sw:
                mode = at[k]
            loop.step(bool(self.loops.LOST[k, i]), mode, (), sw)
            if loop.stop_reason:
                break
        return loop.trace(self.switching_signal(i), self.dos_schedule(i))
