"""The defender rows of the vector env on the batched engine (:class:`~swq_gym.engines.batch.BatchLoop`).

:class:`BatchedDefenderRows` is :class:`~swq_gym.envs.rows.DefenderRows` with the per-row Python
step replaced by numpy over rows (issue 16). The ``B`` closed loops and, with
``reward="excess"``, their ``B`` attack-free twins are the rows of one :class:`BatchLoop` of
``2B`` rows (row ``B + i`` is row ``i``'s twin: the same plant modes and switches, every packet
delivered), so one batched period steps both. The missions are the same
:class:`~swq_gym.envs.schedule.ModePlan` draws as the rows engine's, materialised per instant
(:class:`~swq_gym.envs.batched.PlanTables`); the defender's switch at ``t_k`` (action 1 where
the dwell time is kept and another mode is demanded) is a ``switch_at`` of both rows; the
opponent acts on the core's arrays (the scripted attackers of :mod:`swq_gym.envs.opponents` that
declare ``batchable``); observations (:class:`~swq_gym.envs.rows.DefenderObs` and
:class:`~swq_gym.envs.rows.DefenderRealisticObs`' layouts) and rewards are computed over rows.
Nothing of the physics is new, and no law is touched.

Parity with the rows engine (tests/test_batched_defender.py): with ``exact=True`` (the default)
the trajectories - states, ranges, modes, switches, blocked switches, jams, terminations and
their reasons - and the observations are bit for bit those of :class:`DefenderRows` rows with
the same seeds and actions, and so are the rewards of ``reward="excess"`` and ``"growth"``
(the same operations in the same order, elementwise). ``reward="quadratic"``'s ``x' Q x`` is
one ``einsum`` over rows instead of a product per row: equal to 1e-12 (relative).

Not batched (``engine="auto"`` then runs the rows engine; ``engine="batched"`` is an
``OptionError`` naming the reason): the robustness options, rendering, and opponents that read
a row's :class:`~swq_gym.loop.ClosedLoop` or its attacker observation (``"search"``, a trained
model) or any opponent object without ``batchable = True``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._types import FloatArray
from ..errors import OptionError
from ..features import (
    dwell_kept_rows,
    dwell_threshold,
    log_norm_rows,
    range_feature_rows,
    since_feature_rows,
    since_switch_rows,
)
from ..rules import switch_allowed_rows
from ..timing import SwitchingSignal
from .batched import BatchedRows, Columns, PlanTables, log_scaled_rows, make_batch_loop
from .config import LoopConfig, robustness_unsupported
from .opponents import Opponent
from .options import DefenderOptions
from .rows import (
    DefenderObs,
    DefenderRealisticObs,
    StepOut,
)


def batched_defender_unsupported(cfg: LoopConfig, opponent: Any,
                                 render_mode: str | None = None) -> str:
    """Why :class:`BatchedDefenderRows` cannot run this env ("" if it can)."""
    why = cfg.engine_fallback or robustness_unsupported(cfg)  # a plug-in's reason first
    if why:
        return why
    if render_mode is not None:
        return (f"render_mode={render_mode!r} (it keeps no per-instant history, so it cannot "
                "render)")
    if not getattr(opponent, "batchable", False):
        return (f"the attacker {type(opponent).__name__} (it reads a row's closed loop or its "
                "attacker observation; batched opponents: none, greedy, periodic, random, "
                "switch-aware, max-duration-first)")
    return ""


class BatchedDefenderRows(BatchedRows):
    """Defender rows and their twins over one :class:`BatchLoop` (see the module docstring);
    the interface of :class:`~swq_gym.envs.rows.DefenderRows` that the vector env, its SB3
    adapter and the batchable opponents use. Per-row state as (B,) arrays: ``k``, ``plant``
    (sigma(t_k), set by the defender), ``demand``, ``ctrl`` (the controller mode),
    ``last_switch_t`` (0, or -inf when the first switch need not wait), ``enc_range``,
    ``delivered``, ``saturated``, ``last_loss_k``, ``last_ack_k``, ``informed``, ``norm``,
    ``jamming``; ``rngs`` the rows' generators; ``hist`` (B, H) the ACKs."""

    def __init__(self, cfg: LoopConfig, batch: int, opts: DefenderOptions,
                 opponent: Opponent, exact: bool = True) -> None:
        why = batched_defender_unsupported(cfg, opponent)
        if why:
            raise OptionError(f"engine='batched' cannot run {why}; use engine='reference' or "
                              "'auto'")
        self._init_rows(cfg, batch, opts.ack_history)
        B = self.B
        self.opts, self.opponent = opts, opponent
        self.twinned = opts.reward == "excess"
        self.loop = make_batch_loop(cfg, 2 * B if self.twinned else B, exact)
        me: Any = self  # the feature lists read n_x, n_modes, cfg, history only
        fn = DefenderRealisticObs(me) if opts.obs == "realistic" else DefenderObs(me)
        self.features = fn.features
        self.term_names = ("state", "lag", "switch", "saturation", "divergence")
        self._dwell = dwell_threshold(cfg.tau_d)
        self.missions = PlanTables(B, cfg.horizon + 2)
        self.rngs: list[np.random.Generator | None] = [None] * B
        self.plant = np.full(B, cfg.initial_mode, dtype=np.int64)
        self.demand = np.full(B, cfg.initial_mode, dtype=np.int64)
        self.last_switch_t = np.zeros(B)
        self.switch_times: list[list[float]] = [[] for _ in range(B)]
        self.switch_modes: list[list[int]] = [[] for _ in range(B)]
        self.last_loss_k = np.full(B, -1, dtype=np.int64)
        self.last_ack_k = np.full(B, -1, dtype=np.int64)
        self.informed = np.ones(B, dtype=bool)
        self.delivered = np.ones(B, dtype=bool)
        self.saturated = np.zeros(B, dtype=bool)
        self.norm = np.ones(B)
        self.log_norm = np.zeros(B)
        self.twin_log_norm = np.zeros(B)
        self._no_loss = np.zeros(B, dtype=bool)

    # ---------------------------------------------------------------- the loop's rows
    @property
    def ctrl(self) -> np.ndarray:
        """(B,) the controller mode sigma-hat."""
        return self.loop.q[: self.B]

    @property
    def enc_range(self) -> FloatArray:
        return self.loop.enc_range[: self.B]

    @property
    def x(self) -> FloatArray:
        """(n, B) x(t_k) (rows on the last axis, as in :class:`BatchLoop`)."""
        return self.loop.x[:, : self.B]

    # ---------------------------------------------------------------- rows
    def reset_rows(self, rows: list[int], rngs: list[np.random.Generator]) -> None:
        """Reset ``rows`` with their generators (the draws of :meth:`DefenderRows.reset_row`:
        the mission only, as the loops draw nothing without the robustness options)."""
        if not rows:
            return
        cfg, o, B = self.cfg, self.opts, self.B
        r = np.asarray(rows, dtype=np.int64)
        if r.size == B and np.array_equal(r, np.arange(B)):
            self.loop.reset()  # every row: slices, much faster than indices into the rings
        else:
            self.loop.reset(rows=np.concatenate([r, r + B]) if self.twinned else r)
        for i, rng in zip(rows, rngs):
            self.rngs[i] = rng
        self.missions.store_missions(rows, rngs, cfg, o)
        self.ready[r] = True
        self.k[r] = 0
        self.plant[r] = cfg.initial_mode
        self.demand[r] = self.missions.MODE[0, r]
        self.last_switch_t[r] = 0.0 if o.dwell_from_start else -np.inf
        for i in rows:
            self.switch_times[i] = []
            self.switch_modes[i] = []
        self.last_loss_k[r] = -1
        self.last_ack_k[r] = -1
        self.informed[r] = True
        self.delivered[r] = True
        self.saturated[r] = False
        self.norm[r] = norm = self.loop.norm[r]
        self.log_norm[r] = self.twin_log_norm[r] = log_norm_rows(norm)
        self.hist[r] = 1.0
        self._reset_budget(r)

    def reset_row(self, i: int, rng: np.random.Generator) -> None:
        self.reset_rows([i], [rng])

    # ---------------------------------------------------------------- masks
    def dwell_ok(self) -> np.ndarray:
        """(B,) bool: the dwell time since the last switch has passed."""
        return dwell_kept_rows(self.k, self.tau_s, self.last_switch_t, self._dwell)  # type: ignore[no-any-return]

    def switch_allowed(self) -> np.ndarray:
        """(B,) bool: switching to the demanded mode now keeps the dwell time and changes mode."""
        return switch_allowed_rows(self.k, self.tau_s, self.last_switch_t,  # type: ignore[no-any-return]
                                   self._dwell, self.demand, self.plant)

    # ---------------------------------------------------------------- step
    def step(self, actions: np.ndarray, rows: np.ndarray | None = None) -> StepOut:
        """Switch where ``actions`` is 1 and allowed, let the opponent jam, step the rows and
        their twins (rows outside ``rows`` neither switch, jam nor report; the env resets them
        right after). The reward is :meth:`DefenderRows.step`'s."""
        active = self._active(rows)
        B, o, tau = self.B, self.opts, self.tau_s
        want = (np.asarray(actions) == 1) & active
        switch = want & self.switch_allowed()
        blocked = want ^ switch
        idx = np.flatnonzero(active)
        me: Any = self  # a batchable opponent reads only fields both defender cores have
        jam, _ = self._apply_budget(np.asarray(self.opponent.act(me, idx), dtype=bool),
                                    active)
        k = self.k
        # the mission's next chunk is drawn after the opponent's draws of this period, as
        # ModePlan.advance draws it in the rows engine
        self.missions.cover_next(k, active)
        demand_now = self.demand
        if switch.any():
            s = np.flatnonzero(switch)
            self.plant[s] = demand_now[s]
            self.last_switch_t[s] = k[s] * tau
            self.informed[s] = False
            for i in s.tolist():
                self.switch_times[i].append(int(k[i]) * tau)
                self.switch_modes[i].append(int(demand_now[i]))
        mode = self.plant.copy()
        loop = self.loop
        twin_was_stopped = loop.stopped[B:].copy() if self.twinned else None
        if self.twinned:
            loop.step(np.concatenate([jam, self._no_loss]), np.concatenate([mode, mode]),
                      np.concatenate([switch, switch]))
        else:
            loop.step(jam, mode, switch)
        norms = loop.norm
        norm = norms[:B]
        prev = self.log_norm
        self.norm = np.where(active, norm, self.norm)
        self.log_norm = np.where(active, log_norm_rows(norm), prev)
        self.saturated = np.where(active, loop.saturated[:B], self.saturated)
        self.delivered = np.where(active, ~jam, self.delivered)
        self._push_history(jam)
        lost, acked = jam & active, ~jam & active
        self.last_loss_k = np.where(lost, k, self.last_loss_k)
        self.last_ack_k = np.where(acked, k, self.last_ack_k)
        self.informed = self.informed | acked
        self.k = k = np.where(active, k + 1, k)
        self.demand = self.missions.at(self.missions.MODE, k).copy()  # reset writes rows of it
        # reward (DefenderRows.step): state + lag + switch + saturation + divergence
        if o.reward == "quadratic":
            xc = np.fmin(np.fmax(loop.x[:, :B], -1e100), 1e100)
            qf = np.einsum("ib,ij,jb->b", xc, o.Q, xc)
            t_state = -o.state_weight * tau * np.where(qf <= o.cost_clip, qf, o.cost_clip)
        else:
            g = self.log_norm - prev
            if twin_was_stopped is not None:
                twin_new = log_norm_rows(norms[B:])
                run = active & ~twin_was_stopped  # a stopped twin grows no more
                g = g - np.where(run, twin_new - self.twin_log_norm, 0.0)
                self.twin_log_norm = np.where(run, twin_new, self.twin_log_norm)
            t_state = -o.state_weight * g
        t_lag = np.where(mode != demand_now, -o.lag_weight * tau, 0.0)
        t_sw = np.where(switch, -o.switch_cost, 0.0)
        t_sat = np.where(self.saturated, -o.saturation_penalty, 0.0)
        terminated = loop.stopped[:B] & active
        t_div = np.where(terminated, -o.divergence_penalty, 0.0)
        reward = t_state + t_lag + t_sw + t_sat + t_div
        terms = np.stack([t_state, t_lag, t_sw, t_sat, t_div], axis=1)
        off = ~active
        if off.any():
            reward[off] = 0.0
            terms[off] = 0.0
        return StepOut(reward, terms, self.term_names, terminated, blocked,  # type: ignore[arg-type]
                       switch, norm=self.norm)

    # ---------------------------------------------------------------- observations
    def _since_switch(self) -> FloatArray:
        """:meth:`DefenderRows.since_switch` over rows."""
        return since_switch_rows(self.k, self.tau_s, self.last_switch_t, self.cfg.tau_d)  # type: ignore[no-any-return]

    def _since(self, last: np.ndarray) -> FloatArray:
        """:meth:`DefenderRealisticObs._since` over rows."""
        never = last < 0
        periods = np.where(never, 0, self.k - 1 - last).astype(float)
        return np.where(never, 1.0, since_feature_rows(periods, self.log_horizon))

    def observe(self) -> np.ndarray:
        """(B, d) float32 observations in the layout of :class:`DefenderRealisticObs` or
        :class:`DefenderObs`, checked finite."""
        cols = Columns(self.features.size, self.B)
        put, m, ack = cols.put, self.n_modes, self.cfg.ack
        if self.opts.obs == "realistic":
            if ack:
                put(self.hist.T, self.history)
                put(self._since(self.last_loss_k))
                put(self._since(self.last_ack_k))
                put(self.informed)
            for p in range(m):
                put(self.plant == p)
            for p in range(m):
                put(self.demand == p)
            put(self._since_switch())
            put(self.dwell_ok())
            put(self._time())
        else:
            put(log_scaled_rows(self.x, self.opts.state_scale), self.n_x)
            for p in range(m):
                put(self.plant == p)
            for p in range(m):
                put(self.demand == p)
            if ack:
                ctrl = self.ctrl
                for p in range(m):
                    put(ctrl == p)
            put(self._since_switch())
            put(self.dwell_ok())
            if ack:
                put(self.delivered)
            put(range_feature_rows(self.enc_range))
            put(self._time())
        return cols.done()

    # ---------------------------------------------------------------- traces
    def switching_signal(self, i: int) -> SwitchingSignal:
        return SwitchingSignal(self.cfg.initial_mode, np.asarray(self.switch_times[i]),
                               np.asarray(self.switch_modes[i], dtype=np.int64))
