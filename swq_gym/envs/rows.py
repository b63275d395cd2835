"""The reference shell: a batch of :class:`~swq_gym.loop.ClosedLoop` rows, under the scalar
defender env, the S2-S4 scalar attacker envs and every env made with ``engine="reference"`` (and the
defender vector envs the batched engine cannot run: robustness options, rendering, the search or
a model opponent).

:class:`AttackerRows` and :class:`DefenderRows` hold ``B`` closed loops on the reference
engine (:class:`~swq_gym.engines.ReferenceRows`, ``engine``: one
:class:`~swq_gym.loop.ClosedLoop` per env row, built at reset from the row's generator and
:meth:`~swq_gym.engines.ReferenceRows.put` in; every period runs through its
:meth:`~swq_gym.engines.ReferenceRows.step`, with ``rows=`` for the rows that step; the physics is
the loop's, never copied), the defender's attack-free twins on a second one (``twin_engine``,
row ``i`` the twin of row ``i``), and the DoS budget as batched arrays
(``Budget.init_state(B)``, ``allowed_with``, ``advance_with``, ``observe``). The scalar envs use
``B = 1``. By default the S1 / S1-cor attacker envs run on the fused engine
(:mod:`swq_gym.envs.fused`, equal to these rows to rounding; tests/test_fused.py) and the
S2-S4 attacker vector envs on the batched engine (:mod:`swq_gym.envs.batched`, whose rows are
these rows bit for bit; tests/test_envs.py), and the defender vector envs on the batched
defender core (:mod:`swq_gym.envs.batched_defender`, bit for bit these rows and their twins;
tests/test_batched_defender.py).
No gymnasium import here.

The engine steps each row's loop in a Python loop anyway, so what a row reports afterwards
(observation features, reward terms) is computed for that row in Python floats, reading its loop
(``engine.loops[i]``) and the engine's records: the same code for a scalar env and for row ``i``
of a vector env (parity by construction), and no tiny-array numpy calls on the scalar path.
Only the budget is batched. ``loops`` and ``twins`` are read-only views of the engines' loops
(traces, rendering, the search opponent read them).

Numerical contract: every observation feature is clipped to the finite range of its Box bound
(constants below; documented in the env cards) and the observation is checked finite; rewards
are finite by the same clips.
"""

from __future__ import annotations

import copy
import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._types import FloatArray
from ..engines import ReferenceRows
from ..errors import OptionError, check_batch
from ..features import (
    RANGE_FEATURE_CLIP,
    SINCE_CLIP,
    STATE_LOG_CLIP,
    dwell_kept,
    dwell_threshold,
    log_horizon,
    log_norm,
    range_feature,
    since_feature,
    since_switch,
    time_feature,
)
from ..features import log_scaled as _log_scaled_one
from ..loop import ClosedLoop
from ..rules import switch_allowed_rows
from ..timing import DoSSchedule, SwitchingSignal
from .config import LoopConfig
from .opponents import Opponent
from .options import OBS_PRESETS, AttackerOptions, DefenderOptions
from .schedule import ModePlan


def log_scaled(x: list[float], scale: float) -> list[float]:
    """:func:`swq_gym.features.log_scaled` of each entry."""
    return [_log_scaled_one(v, scale) for v in x]


def inf_norm(x: list[float]) -> float:
    """Infinity norm of a list, NaN mapped to +inf."""
    m = 0.0
    for v in x:
        a = abs(v)
        if not a <= m:
            m = a if a == a else math.inf
    return m


def quadratic(x: FloatArray, Q: FloatArray, clip: float) -> float:
    """``min(x' Q x, clip)``; NaN or huge states give ``clip``."""
    xc = np.fmin(np.fmax(x, -1e100), 1e100)  # NaN -> -1e100: finite; x'Qx then hits the clip
    q = float(xc @ Q @ xc)
    return clip if not q <= clip else q


def mission_plan(cfg: LoopConfig, opts: DefenderOptions, rng: np.random.Generator) -> ModePlan:
    """The demanded modes of one defender episode (``opts.mission``: random gaps uniform in
    ``mission_gap``, or a given signal), drawn from the row's generator."""
    lo, hi = opts.mission_gap
    return ModePlan(opts.mission, lo, cfg.tau_s, cfg.horizon, cfg.n_modes, cfg.initial_mode,
                    rng, spread=hi / lo - 1.0)


@dataclass(frozen=True)
class Features:
    """Names and bounds of an observation vector (fixed at construction)."""

    names: tuple[str, ...]
    low: np.ndarray
    high: np.ndarray

    @property
    def size(self) -> int:
        return len(self.names)


class _FeatureBuilder:
    def __init__(self) -> None:
        self.names: list[str] = []
        self.low: list[float] = []
        self.high: list[float] = []

    def add(self, names: Sequence[str], low: float, high: float) -> None:
        self.names.extend(names)
        self.low.extend([low] * len(names))
        self.high.extend([high] * len(names))

    def done(self) -> Features:
        return Features(tuple(self.names), np.array(self.low, dtype=np.float32),
                        np.array(self.high, dtype=np.float32))


@dataclass
class StepOut:
    """What one batched step produced. Per-row lists (rows not stepped hold zeros / False);
    ``applied`` and ``blocked`` are (B,) bool arrays."""

    reward: list[float]
    terms: list[tuple[float, ...]]
    term_names: tuple[str, ...]
    terminated: list[bool]
    blocked: np.ndarray
    applied: np.ndarray  # attacker: jams applied; defender: switches applied
    norm: FloatArray | None = None  # (B,) ||x(t_k)|| after the step, where the core has it


# ---------------------------------------------------------------------------------------------
class BudgetRows:
    """The DoS budget of ``B`` env rows as batched arrays (``Budget.init_state(B)``,
    ``allowed_with``, ``advance_with``, ``observe``), shared by the row cores and the batched
    core: ``bstate``, ``jamming`` (the last period was jammed), :meth:`allowed_jam`,
    :meth:`_apply_budget` and the remaining budget per row."""

    B: int
    tau_s: float

    def _init_shell(self, cfg: LoopConfig, batch: int, history: int) -> int:
        """What every row shell sets first: ``B`` (checked), ``cfg``, ``tau_s``, the
        since-features' ``log_horizon``, ``n_x``, ``n_modes``, the channel ``history`` and the
        budget; returns ``B``."""
        B = self.B = check_batch(batch)
        self.cfg = cfg
        self.tau_s = cfg.tau_s
        self.log_horizon = log_horizon(cfg.horizon)  # of the since-features, once per env
        self.n_x, self.n_modes = cfg.system.n_x, cfg.n_modes
        self.history = int(history)
        self._init_budget(cfg.budget)
        return B

    def _init_budget(self, budget: Any) -> None:
        B = self.B
        self.budget = budget
        b: Any = budget
        self._b_allowed: Callable[..., np.ndarray] | None = b.allowed_with if b else None
        self._b_advance: Callable[..., None] | None = b.advance_with if b else None
        self.bstate: dict[str, np.ndarray] = b.init_state(B) if b else {}
        self._binit: dict[str, np.ndarray] = b.init_state(1) if b else {}
        self.budget_keys: tuple[str, ...] = tuple(b.observe(self._binit)) if b else ()
        self._bobs: list[np.ndarray] = []
        self.jamming = np.zeros(B, dtype=bool)
        self._jamming_before = self.jamming
        self._allowed: np.ndarray | None = None

    def _reset_budget(self, rows: Any) -> None:
        """Rows ``rows`` (an index or indices) start with a full budget and no attack."""
        self.jamming[rows] = False
        for key, v in self._binit.items():
            self.bstate[key][rows] = v[0]
        self._allowed = None
        self._observe_budget()

    def allowed_jam(self) -> np.ndarray:
        """(B,) bool: jamming the next period keeps the budget (cached until the next step)."""
        if self._allowed is None:
            if self._b_allowed is None:
                self._allowed = np.ones(self.B, dtype=bool)
            else:
                self._allowed = np.asarray(
                    self._b_allowed(self.bstate, self.jamming, self.tau_s), dtype=bool)
        return self._allowed

    def _apply_budget(self, want: np.ndarray, active: np.ndarray | None) -> tuple[np.ndarray,
                                                                                  np.ndarray]:
        """Enforce the budget: ``jam = want & allowed``; a blocked jam is returned, never used.

        Rows outside ``active`` neither jam nor count; the caller resets them right after (their
        budget rows are re-initialised there).
        """
        if active is not None:
            want = want & active
        allowed = self.allowed_jam()
        jam = want & allowed
        blocked = want ^ jam
        if self._b_advance is not None:
            self._b_advance(self.bstate, jam, self.jamming, self.tau_s)
        self._jamming_before = self.jamming
        self.jamming = jam
        self._allowed = None
        self._observe_budget()
        return jam, blocked

    def _observe_budget(self) -> None:
        """Remaining budget (``Budget.observe``, batched), read per row by :meth:`budget_row`."""
        if self.budget_keys:
            assert self.budget is not None
            obs = self.budget.observe(self.bstate)
            self._bobs = [obs[key] for key in self.budget_keys]

    def budget_row(self, i: int) -> list[float]:
        """Row ``i``'s remaining budget, each entry clipped to [0, 1]."""
        return [max(0.0, min(float(v[i]), 1.0)) for v in self._bobs]


class ClosedLoopRows(BudgetRows):
    """``B`` closed loops with a batched DoS budget; rows are reset and stepped independently.

    The loops are the rows of :attr:`engine` (a :class:`~swq_gym.engines.ReferenceRows` made
    :meth:`~swq_gym.engines.ReferenceRows.unfilled`): :meth:`reset_row` puts the row's new loop
    in, the subclasses' ``step`` runs the period of every row it steps in one
    ``engine.step(..., rows=...)``; :attr:`loops` is a read-only view of the engine's loops.

    Per row (Python lists): ``x`` = x(t_k), ``norm`` and ``log_norm`` of it, ``plant`` =
    sigma(t_k), ``ctrl`` = the controller mode sigma-hat, ``enc_range`` = E^e_k, ``dec_range`` =
    E^d as last updated (the decoder updates lazily at the next instant), ``saturated`` /
    ``desync`` / ``delivered`` at the last instant, ``k``, the time of the last switch, the start
    of the last attack and the delivered flags of the last ``history`` packets. Batched arrays:
    the budget state and ``jamming`` (the last period was jammed); :meth:`budget_row` reads the
    remaining budget of a row.
    """

    features: Features
    term_names: tuple[str, ...]
    _obs_fn: Callable[[int], list[float]]

    def __init__(self, cfg: LoopConfig, batch: int, history: int = 8) -> None:
        B = self._init_shell(cfg, batch, history)
        #: the rows' loops on the reference engine (one ClosedLoop per row, each built at
        #: reset from the row's generator and put in; every step goes through engine.step)
        self.engine = ReferenceRows.unfilled(cfg.system, cfg.strategy, cfg.N, B)
        self.rngs: list[np.random.Generator | None] = [None] * B
        # per row
        self.x: list[FloatArray] = [np.zeros(self.n_x)] * B
        self.norm = [1.0] * B
        self.log_norm = [0.0] * B
        self.plant = [0] * B
        self.ctrl = [0] * B
        self.enc_range = [1.0] * B
        self.dec_range = [1.0] * B
        self.saturated = [False] * B
        self.desync = [False] * B
        self.delivered = [True] * B
        self.k = [0] * B
        self.last_switch_t = [0.0] * B
        self.last_attack_k = [-1] * B
        self.hist: list[deque[float]] = [deque([1.0] * self.history, maxlen=self.history)
                                         for _ in range(B)]
        self.stopped = [False] * B
        self.stop_reason = [""] * B

    @property
    def loops(self) -> list[ClosedLoop | None]:
        """The rows' loops (read-only view of :attr:`engine`'s; ``None`` before a row's first
        reset). Step them through :attr:`engine`, never directly."""
        return self.engine.loops  # type: ignore[return-value]

    # ---------------------------------------------------------------- rows
    def reset_row(self, i: int, rng: np.random.Generator) -> None:
        loop = self.cfg.new_loop(rng)
        self.engine.put(i, loop)
        self.rngs[i] = rng
        x = loop.x
        self.x[i] = x
        self.norm[i] = n = inf_norm(x.tolist())
        self.log_norm[i] = log_norm(n)
        self.ctrl[i] = loop.q
        self.enc_range[i] = loop.enc.range
        self.dec_range[i] = loop.dec.range
        self.saturated[i] = self.desync[i] = False
        self.delivered[i] = True
        self.k[i] = 0
        self.last_switch_t[i] = 0.0
        self.last_attack_k[i] = -1
        self.hist[i].extend([1.0] * self.history)
        self.stopped[i] = False
        self.stop_reason[i] = ""
        self._reset_budget(i)

    def _record(self, i: int, loop: ClosedLoop, k: int, jam: bool, started: bool) -> float:
        """Read row ``i``'s loop (``engine.loops[i]``) and the engine's records after the row
        stepped period ``k``; returns log ||x(t_k)||."""
        eng = self.engine
        x = loop.x
        self.x[i] = x
        prev = self.log_norm[i]
        self.norm[i] = n = inf_norm(x.tolist())
        self.log_norm[i] = log_norm(n)
        self.enc_range[i] = loop.enc.range
        self.dec_range[i] = loop.dec.range
        self.ctrl[i] = loop.q
        self.saturated[i] = bool(eng.saturated[i])
        self.delivered[i] = delivered = not jam
        self.desync[i] = delivered and not eng.uniform[i]
        self.hist[i].append(0.0 if jam else 1.0)
        if started:
            self.last_attack_k[i] = k
        self.k[i] = k + 1
        if loop.stop_reason:
            self.stopped[i] = True
            self.stop_reason[i] = loop.stop_reason
        return prev

    def _rows(self, rows: np.ndarray | None) -> tuple[Sequence[int], np.ndarray | None]:
        idx: Sequence[int] = range(self.B) if rows is None else [int(i) for i in rows]
        filled = self.engine.filled
        for i in idx:
            if not filled(i):
                raise RuntimeError("call reset() before step()")
            if self.stopped[i]:
                raise RuntimeError(f"the episode has terminated ({self.stop_reason[i]}); call "
                                   "reset() before step()")
        active = None
        if rows is not None:
            active = np.zeros(self.B, dtype=bool)
            active[list(idx)] = True
        return idx, active

    # ---------------------------------------------------------------- per-row features
    def since_switch(self, i: int) -> float:
        return float(since_switch(self.k[i], self.tau_s, self.last_switch_t[i], self.cfg.tau_d))

    def time_feature(self, i: int) -> float:
        return float(time_feature(self.k[i], self.cfg.horizon))

    def since_attack(self, i: int) -> float:
        if self.last_attack_k[i] < 0:
            return 1.0
        return float(since_feature(float(self.k[i] - self.last_attack_k[i]), self.log_horizon))

    def observe(self) -> np.ndarray:
        """(B, d) float32 observations, checked finite."""
        row = self._obs_fn
        if self.B == 1:
            r = row(0)
            total = sum(r)  # inf or NaN if any feature is (the clips keep every one finite)
            if total - total != 0.0:  # pragma: no cover
                raise FloatingPointError(f"non-finite observation {r}")
            return np.array([r], dtype=np.float32)
        out = np.empty((self.B, self.features.size), dtype=np.float32)
        for i in range(self.B):
            out[i] = row(i)
        if not np.isfinite(out).all():  # pragma: no cover - guarded by the clips
            raise FloatingPointError("non-finite observation")
        return out

    def obs_row(self, i: int) -> list[float]:
        """Row ``i``'s observation as Python floats."""
        return self._obs_fn(i)

    # ---------------------------------------------------------------- traces
    def dos_schedule(self, i: int) -> DoSSchedule:
        """The jams applied so far in row ``i`` (from the loop's own record of lost packets)."""
        loop = self.loops[i]
        if loop is None:
            return DoSSchedule()
        return DoSSchedule.from_mask(~loop.h_deliv[: loop.k], self.tau_s)

    def switching_signal(self, i: int) -> SwitchingSignal:
        raise NotImplementedError

    def trace(self, i: int) -> Any:
        loop = self.loops[i]
        if loop is None:
            raise RuntimeError("call reset() first")
        return loop.trace(self.switching_signal(i), self.dos_schedule(i))


# ---------------------------------------------------------------------------------------------
class AttackerFullObs:
    """``obs="full"``: log-scaled state, plant and controller modes one-hot, scaled log10 of the
    encoder and decoder ranges, remaining budget, time since the last switch / tau_d, jamming,
    saturation and desynchronisation at the last instant, normalised time."""

    def __init__(self, core: ClosedLoopRows, state_scale: float) -> None:
        n, m = core.n_x, core.n_modes
        fb = _FeatureBuilder()
        fb.add([f"x{j + 1}" for j in range(n)], -STATE_LOG_CLIP, STATE_LOG_CLIP)
        fb.add([f"plant_mode{p + 1}" for p in range(m)], 0.0, 1.0)
        fb.add([f"controller_mode{p + 1}" for p in range(m)], 0.0, 1.0)
        fb.add(["log10_enc_range", "log10_dec_range"], -RANGE_FEATURE_CLIP, RANGE_FEATURE_CLIP)
        fb.add([f"budget_{k}" for k in core.budget_keys], 0.0, 1.0)
        fb.add(["since_switch"], 0.0, SINCE_CLIP)
        fb.add(["jamming", "saturated", "desync", "time"], 0.0, 1.0)
        self.features = fb.done()
        self.rows, self.state_scale = core, state_scale
        self.onehot = [[1.0 if q == p else 0.0 for q in range(m)] for p in range(m)]

    def __call__(self, i: int) -> list[float]:
        c = self.rows
        return [
            *log_scaled(c.x[i].tolist(), self.state_scale),
            *self.onehot[c.plant[i]], *self.onehot[c.ctrl[i]],
            range_feature(c.enc_range[i]), range_feature(c.dec_range[i]),
            *c.budget_row(i),
            c.since_switch(i),
            1.0 if c.jamming[i] else 0.0, 1.0 if c.saturated[i] else 0.0,
            1.0 if c.desync[i] else 0.0, c.time_feature(i),
        ]


class AttackerChannelObs:
    """``obs="channel"`` (an eavesdropper): delivered flags of the last ``history`` packets,
    time since the last attack start, remaining budget, normalised time."""

    def __init__(self, core: ClosedLoopRows) -> None:
        H = core.history
        fb = _FeatureBuilder()
        fb.add([f"delivered_t-{H - j}" for j in range(H)], 0.0, 1.0)
        fb.add(["since_attack"], 0.0, 1.0)
        fb.add([f"budget_{k}" for k in core.budget_keys], 0.0, 1.0)
        fb.add(["time"], 0.0, 1.0)
        self.features = fb.done()
        self.rows = core

    def __call__(self, i: int) -> list[float]:
        c = self.rows
        return [*c.hist[i], c.since_attack(i), *c.budget_row(i), c.time_feature(i)]


def attacker_obs(core: ClosedLoopRows, preset: str,
                 state_scale: float) -> AttackerFullObs | AttackerChannelObs:
    """The attacker's per-row observation function for ``preset``."""
    if preset == "full":
        return AttackerFullObs(core, state_scale)
    if preset == "channel":
        return AttackerChannelObs(core)
    raise OptionError(f"obs must be one of {OBS_PRESETS}, got {preset!r}")


class AttackerRows(ClosedLoopRows):
    """Batch of attacker rows: the plant switches by a seeded law, the agent jams packets."""

    def __init__(self, cfg: LoopConfig, batch: int, opts: AttackerOptions) -> None:
        super().__init__(cfg, batch, history=opts.channel_history)
        self.opts = opts
        self.plans: list[ModePlan | None] = [None] * self.B
        fn = attacker_obs(self, opts.obs, opts.state_scale)
        self._obs_fn, self.features = fn, fn.features
        self.term_names = (opts.reward, "saturation", "desync", "jam_cost", "divergence")

    def reset_row(self, i: int, rng: np.random.Generator) -> None:
        super().reset_row(i, rng)
        cfg, o = self.cfg, self.opts
        plan = ModePlan(o.switching, cfg.tau_d, cfg.tau_s, cfg.horizon, cfg.n_modes,
                        cfg.initial_mode, rng, spread=o.switching_spread)
        self.plans[i] = plan
        self.plant[i] = plan.mode

    def switching_signal(self, i: int) -> SwitchingSignal:
        plan = self.plans[i]
        assert plan is not None
        return plan.signal(self.k[i])

    def step(self, actions: np.ndarray, rows: np.ndarray | None = None) -> StepOut:
        """Jam where ``actions`` is 1 and the budget allows; step every row (or ``rows``)."""
        idx, active = self._rows(rows)
        a = np.asarray(actions)
        jam, blocked = self._apply_budget(a if a.dtype == np.bool_ else a == 1, active)
        jl, before = jam.tolist(), self._jamming_before.tolist()
        o = self.opts
        growth = o.reward == "growth"
        sat_b, des_b, jam_c, div_b = (o.saturation_bonus, o.desync_bonus, o.jam_cost,
                                      o.divergence_bonus)
        B = self.B
        reward = [0.0] * B
        zero = (0.0, 0.0, 0.0, 0.0, 0.0)
        terms: list[tuple[float, ...]] = [zero] * B
        terminated = [False] * B
        # the plant's law of each row for this period, then one engine step of the rows
        plans = self.plans
        modes, grids = [0] * B, [False] * B
        inside: dict[int, list[tuple[float, int]]] = {}
        for i in idx:
            plan = plans[i]
            assert plan is not None
            mode, ins, grids[i] = plan.current()
            modes[i] = mode
            if ins:
                inside[i] = ins
        eng = self.engine
        eng.step(jam, modes, grids, inside, None if rows is None else idx)
        loops = eng.loops
        for i in idx:
            loop = loops[i]
            plan = plans[i]
            assert plan is not None
            k = loop.k - 1  # the period just run (the row had not stopped: _rows)
            j = jl[i]
            plan.advance()
            self.plant[i] = plan.mode
            self.last_switch_t[i] = plan.last_switch_t
            prev = self._record(i, loop, k, j, j and not before[i])
            base = self.log_norm[i] - prev if growth else \
                self.tau_s * quadratic(loop.x, o.Q, o.quadratic_clip)
            t_sat = sat_b if self.saturated[i] else 0.0
            t_des = des_b if self.desync[i] else 0.0
            t_jam = -jam_c if j else 0.0
            t_div = 0.0
            if self.stopped[i]:
                terminated[i] = True
                r = self.stop_reason[i]
                if r.startswith("diverged") or "overflow" in r:
                    t_div = div_b
            terms[i] = (base, t_sat, t_des, t_jam, t_div)
            reward[i] = base + t_sat + t_des + t_jam + t_div
        return StepOut(reward, terms, self.term_names, terminated, blocked, jam)


# ---------------------------------------------------------------------------------------------
class DefenderObs:
    """``obs="full"``: the defender's view with the plant state (see
    :class:`~swq_gym.envs.defender.SwqDefenderEnv`)."""

    def __init__(self, core: DefenderRows) -> None:
        n, m = core.n_x, core.n_modes
        self.ack = ack = core.cfg.ack
        fb = _FeatureBuilder()
        fb.add([f"x{j + 1}" for j in range(n)], -STATE_LOG_CLIP, STATE_LOG_CLIP)
        fb.add([f"plant_mode{p + 1}" for p in range(m)], 0.0, 1.0)
        fb.add([f"demanded_mode{p + 1}" for p in range(m)], 0.0, 1.0)
        if ack:
            fb.add([f"controller_mode{p + 1}" for p in range(m)], 0.0, 1.0)
        fb.add(["since_switch"], 0.0, SINCE_CLIP)
        fb.add(["dwell_ok"] + (["ack"] if ack else []), 0.0, 1.0)
        fb.add(["log10_enc_range"], -RANGE_FEATURE_CLIP, RANGE_FEATURE_CLIP)
        fb.add(["time"], 0.0, 1.0)
        self.features = fb.done()
        self.rows = core
        self.onehot = [[1.0 if q == p else 0.0 for q in range(m)] for p in range(m)]

    def __call__(self, i: int) -> list[float]:
        c = self.rows
        out = [*log_scaled(c.x[i].tolist(), c.opts.state_scale),
               *self.onehot[c.plant[i]], *self.onehot[c.demand[i]]]
        if self.ack:
            out.extend(self.onehot[c.ctrl[i]])
        out.append(c.since_switch(i))
        out.append(1.0 if c.dwell_ok_row(i) else 0.0)
        if self.ack:
            out.append(1.0 if c.delivered[i] else 0.0)
        out.append(range_feature(c.enc_range[i]))
        out.append(c.time_feature(i))
        return out


class DefenderRealisticObs:
    """``obs="realistic"`` (the default): only what the plant operator can see.

    With ACK (Network i, S1-S3): the ACKs of its own channel, ``ack_t-H .. ack_t-1`` (1: the
    packet of ``t_{k-j}`` arrived; ``H = ack_history``; ``ack_t-1`` is the ``ack`` of the
    ``full`` preset), ``since_loss`` and ``since_ack`` (``log1p(periods since the last lost /
    acknowledged packet) / log1p(K)``, 1 before any; so the length of the current run of losses
    or deliveries is known beyond ``H``) and ``informed`` (a packet has arrived since the operator's
    last switch, so the controller knows the plant's mode; from the operator's own switch
    times and ACKs). Without ACK (S4) these are absent: the operator learns nothing of the
    channel. Always: the plant mode it set and the demanded mode (one-hot), the dwell clock
    ``since_switch`` (time since the last switch / ``tau_d``, clipped to ``SINCE_CLIP``) and
    ``dwell_ok``, and ``time`` = ``t_k / t_end`` (the mission's deadline is the horizon). No
    plant state, no controller internals, no attacker state: every feature is a function of
    the operator's own actions, the ACKs and the clock.
    """

    def __init__(self, core: DefenderRows) -> None:
        m = core.n_modes
        self.ack = ack = core.cfg.ack
        H = core.history
        fb = _FeatureBuilder()
        if ack:
            fb.add([f"ack_t-{H - j}" for j in range(H)], 0.0, 1.0)
            fb.add(["since_loss", "since_ack", "informed"], 0.0, 1.0)
        fb.add([f"plant_mode{p + 1}" for p in range(m)], 0.0, 1.0)
        fb.add([f"demanded_mode{p + 1}" for p in range(m)], 0.0, 1.0)
        fb.add(["since_switch"], 0.0, SINCE_CLIP)
        fb.add(["dwell_ok", "time"], 0.0, 1.0)
        self.features = fb.done()
        self.rows = core
        self.onehot = [[1.0 if q == p else 0.0 for q in range(m)] for p in range(m)]

    def _since(self, i: int, last: int) -> float:
        if last < 0:
            return 1.0
        return float(since_feature(float(self.rows.k[i] - 1 - last), self.rows.log_horizon))

    def __call__(self, i: int) -> list[float]:
        c = self.rows
        out: list[float] = []
        if self.ack:
            out.extend(c.hist[i])
            out.append(self._since(i, c.last_loss_k[i]))
            out.append(self._since(i, c.last_ack_k[i]))
            out.append(1.0 if c.informed[i] else 0.0)
        out.extend(self.onehot[c.plant[i]])
        out.extend(self.onehot[c.demand[i]])
        out.append(c.since_switch(i))
        out.append(1.0 if c.dwell_ok_row(i) else 0.0)
        out.append(c.time_feature(i))
        return out


class DefenderRows(ClosedLoopRows):
    """Batch of defender rows: the agent switches the plant at sampling instants toward the
    demanded mode; an opponent attacker jams within the budget."""

    def __init__(self, cfg: LoopConfig, batch: int, opts: DefenderOptions,
                 opponent: Opponent) -> None:
        super().__init__(cfg, batch, history=opts.ack_history)
        self.opts = opts
        self.opponent = opponent
        self.missions: list[ModePlan | None] = [None] * self.B
        self.demand = [0] * self.B
        self.switch_times: list[list[float]] = [[] for _ in range(self.B)]
        self.switch_modes: list[list[int]] = [[] for _ in range(self.B)]
        self.last_loss_k = [-1] * self.B  # the last period whose packet was lost
        self.last_ack_k = [-1] * self.B  # the last period whose packet was acknowledged
        self.informed = [True] * self.B  # a packet arrived since the last switch
        # reward="excess": per row an attack-free twin of the loop, switched like it, on a
        # second reference engine (row i of twin_engine is row i's twin)
        self.twin_engine: ReferenceRows | None = ReferenceRows.unfilled(
            cfg.system, cfg.strategy, cfg.N, self.B) if opts.reward == "excess" else None
        self._no_loss = np.zeros(self.B, dtype=bool)
        self.twin_log_norm = [0.0] * self.B
        fn: DefenderObs | DefenderRealisticObs = (
            DefenderRealisticObs(self) if opts.obs == "realistic" else DefenderObs(self))
        self._obs_fn, self.features = fn, fn.features
        self.term_names = ("state", "lag", "switch", "saturation", "divergence")
        self._dwell = dwell_threshold(cfg.tau_d)

    @property
    def twins(self) -> list[ClosedLoop | None]:
        """The rows' attack-free twins (read-only view of :attr:`twin_engine`'s loops; ``None``
        without a twin: ``reward`` other than ``"excess"``, or before a row's first reset)."""
        if self.twin_engine is None:
            return [None] * self.B
        return self.twin_engine.loops  # type: ignore[return-value]

    def reset_row(self, i: int, rng: np.random.Generator) -> None:
        # the twin's random parts (robustness options) must be the row's own: spawn them from
        # a copy of the generator as it is before the row's loop spawns its children
        twin_rng = copy.deepcopy(rng) if self.twin_engine is not None else None
        super().reset_row(i, rng)
        cfg, o = self.cfg, self.opts
        plan = mission_plan(cfg, o, rng)
        self.missions[i] = plan
        self.demand[i] = plan.mode
        self.plant[i] = cfg.initial_mode
        self.last_switch_t[i] = 0.0 if o.dwell_from_start else -math.inf
        self.switch_times[i] = []
        self.switch_modes[i] = []
        self.last_loss_k[i] = -1
        self.last_ack_k[i] = -1
        self.informed[i] = True
        if twin_rng is not None:
            assert self.twin_engine is not None
            twin = cfg.new_loop(twin_rng)
            self.twin_engine.put(i, twin)
            self.twin_log_norm[i] = log_norm(inf_norm(twin.x.tolist()))

    def switching_signal(self, i: int) -> SwitchingSignal:
        return SwitchingSignal(self.cfg.initial_mode, np.asarray(self.switch_times[i]),
                               np.asarray(self.switch_modes[i], dtype=np.int64))

    def dwell_ok_row(self, i: int) -> bool:
        return bool(dwell_kept(self.k[i], self.tau_s, self.last_switch_t[i], self._dwell))

    def switch_allowed(self) -> np.ndarray:
        """(B,) bool: switching to the demanded mode now keeps the dwell time and changes mode."""
        return switch_allowed_rows(np.asarray(self.k, dtype=np.int64), self.tau_s,  # type: ignore[no-any-return]
                                   np.asarray(self.last_switch_t, dtype=np.float64),
                                   self._dwell, np.asarray(self.demand, dtype=np.int64),
                                   np.asarray(self.plant, dtype=np.int64))

    def step(self, actions: np.ndarray, rows: np.ndarray | None = None) -> StepOut:
        """Switch where ``actions`` is 1 and allowed, let the opponent jam, step the rows.

        Reward of period ``[t_k, t_{k+1})`` (``opts``; the env card has the table):
        ``state + lag + switch + saturation + divergence`` with ``state = -state_weight *
        (g_k - g'_k)``, ``g_k = log ||x(t_{k+1})|| - log ||x(t_k)||`` and ``g'_k`` the same
        growth of the row's attack-free twin loop, stepped with the same plant modes and
        switches but every packet delivered (``reward="excess"``; the state terms sum over an
        episode to ``-state_weight`` times the damage in excess of the twin's), ``-state_weight
        g_k`` (``"growth"``: sums to ``-state_weight`` times the damage) or ``-state_weight
        tau_s min(x' Q x, cost_clip)`` (``"quadratic"``), ``lag = -lag_weight tau_s`` if the
        plant's mode over
        the period differs from the mode demanded at ``t_k``, ``switch = -switch_cost`` per
        switch, ``saturation = -saturation_penalty`` if the quantizer clipped at ``t_k``,
        ``divergence = -divergence_penalty`` when the loop stops.
        """
        idx, active = self._rows(rows)
        want = np.asarray(actions) == 1
        if active is not None:
            want &= active
        allowed = self.switch_allowed()
        switch = want & allowed
        blocked = want ^ switch
        jam, _ = self._apply_budget(np.asarray(self.opponent.act(self, np.asarray(idx)),
                                               dtype=bool), active)
        jl, before, sl = jam.tolist(), self._jamming_before.tolist(), switch.tolist()
        o, tau = self.opts, self.tau_s
        quad = o.reward == "quadratic"
        B = self.B
        reward = [0.0] * B
        zero = (0.0, 0.0, 0.0, 0.0, 0.0)
        terms: list[tuple[float, ...]] = [zero] * B
        terminated = [False] * B
        # the switches, then one step of the rows and one of their twins on the engines
        eng, twin_eng = self.engine, self.twin_engine
        loops = eng.loops
        plant = self.plant
        for i in idx:
            if sl[i]:
                t = loops[i].k * tau
                plant[i] = d = self.demand[i]
                self.last_switch_t[i] = t
                self.switch_times[i].append(t)
                self.switch_modes[i].append(d)
                self.informed[i] = False
        sel = None if rows is None else idx
        eng.step(jam, plant, switch, None, sel)
        twin_ran: list[bool] = []
        if twin_eng is not None:  # a stopped twin stays (growth 0)
            tl = twin_eng.loops
            twin_ran = [False] * B
            for i in idx:
                twin_ran[i] = not tl[i].stop_reason
            live = [i for i in idx if twin_ran[i]]
            twin_eng.step(self._no_loss, plant, switch, None,
                          sel if len(live) == len(idx) else live)
        for i in idx:
            loop = loops[i]
            plan = self.missions[i]
            assert plan is not None
            k = loop.k - 1  # the period just run (the row had not stopped: _rows)
            sw = sl[i]
            demand_now = self.demand[i]
            mode = plant[i]
            j = jl[i]
            prev = self._record(i, loop, k, j, j and not before[i])
            if j:
                self.last_loss_k[i] = k
            else:
                self.last_ack_k[i] = k
                self.informed[i] = True
            plan.advance()
            self.demand[i] = plan.mode
            if quad:
                t_state = -o.state_weight * tau * quadratic(loop.x, o.Q, o.cost_clip)
            else:
                g = self.log_norm[i] - prev
                if twin_ran and twin_ran[i]:
                    g -= self._twin_growth(i)
                t_state = -o.state_weight * g
            t_lag = -o.lag_weight * tau if mode != demand_now else 0.0
            t_sw = -o.switch_cost if sw else 0.0
            t_sat = -o.saturation_penalty if self.saturated[i] else 0.0
            t_div = 0.0
            if self.stopped[i]:
                terminated[i] = True
                t_div = -o.divergence_penalty
            terms[i] = (t_state, t_lag, t_sw, t_sat, t_div)
            reward[i] = t_state + t_lag + t_sw + t_sat + t_div
        return StepOut(reward, terms, self.term_names, terminated, blocked, switch)

    def _twin_growth(self, i: int) -> float:
        """The log growth of row ``i``'s attack-free twin over the period it has just run on
        :attr:`twin_engine` (in the row's mode, switched at ``t_k`` like the row)."""
        assert self.twin_engine is not None
        prev = self.twin_log_norm[i]
        self.twin_log_norm[i] = new = log_norm(inf_norm(self.twin_engine.loops[i].x.tolist()))
        return new - prev
