"""The numpy shell under every env: a batch of :class:`~swq_gym.loop.ClosedLoop` rows.

DESIGN.md: "the scalar env is the batched core with one row". :class:`AttackerCore` and
:class:`DefenderCore` hold ``B`` closed loops (one per env row; the physics is the core's, never
copied), the DoS budget as batched arrays (``Budget.init_state(B)``, ``allowed_with``,
``advance_with``), and the bookkeeping the observations and rewards need. The scalar envs use
``B = 1``; the vector envs use ``B = num_envs``. No gymnasium import here.

Numerical contract: observation features are clipped to the finite ranges in :data:`BOUNDS`
(documented in the env cards) and checked finite; rewards are clipped finite too.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from .._types import FloatArray
from ..errors import OptionError
from ..loop import ClosedLoop
from ..timing import DoSSchedule, SwitchingSignal
from .config import LoopConfig, check_switching, finite
from .schedule import ModePlan

#: |log-scaled state feature| <= STATE_LOG_CLIP (sign(x) log1p(|x| / state_scale)).
STATE_LOG_CLIP = 40.0
#: log10 of a quantizer range is divided by RANGE_LOG10_SCALE and clipped to +-RANGE_FEATURE_CLIP
#: (the core keeps 1e-290 < E < 1e300, so the clip only bites on the terminal step).
RANGE_LOG10_SCALE = 100.0
RANGE_FEATURE_CLIP = 3.2
#: Time since the last switch, in units of the dwell time tau_d, is clipped to [0, SINCE_CLIP].
SINCE_CLIP = 10.0
#: Norms enter logarithms clipped to [NORM_FLOOR, NORM_CEIL].
NORM_FLOOR, NORM_CEIL = 1e-300, 1e300
OBS_PRESETS = ("full", "channel")
REWARDS = ("growth", "quadratic")


def log_scaled(X: FloatArray, scale: float) -> FloatArray:
    """``sign(x) log1p(|x| / scale)`` clipped to ``+-STATE_LOG_CLIP``; NaN counts as huge."""
    a = np.abs(X)
    a = np.where(np.isnan(a), np.inf, a)
    s = np.where(X < 0, -1.0, 1.0)
    with np.errstate(over="ignore", invalid="ignore"):
        v = np.log1p(np.minimum(a / scale, 1e300))
    return s * np.minimum(v, STATE_LOG_CLIP)


def range_feature(E: FloatArray) -> FloatArray:
    with np.errstate(divide="ignore", invalid="ignore"):
        v = np.log10(np.clip(np.nan_to_num(E, nan=NORM_CEIL), NORM_FLOOR, NORM_CEIL))
    return np.clip(v / RANGE_LOG10_SCALE, -RANGE_FEATURE_CLIP, RANGE_FEATURE_CLIP)


def safe_norm(x: FloatArray) -> FloatArray:
    """Row-wise infinity norm, NaN mapped to +inf."""
    a = np.abs(x)
    return np.where(np.isnan(a), np.inf, a).max(axis=-1)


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

    def add(self, names: Sequence[str], low: float, high: float) -> slice:
        start = len(self.names)
        self.names.extend(names)
        self.low.extend([low] * len(names))
        self.high.extend([high] * len(names))
        return slice(start, len(self.names))

    def done(self) -> Features:
        return Features(tuple(self.names), np.array(self.low, dtype=np.float32),
                        np.array(self.high, dtype=np.float32))


def quadratic_weight(Q: Any, n: int) -> FloatArray:
    """``Q`` as an (n, n) symmetric PSD-checked matrix (None: identity; scalar: q I)."""
    if Q is None:
        return np.eye(n)
    M = np.asarray(Q, dtype=np.float64)
    if M.ndim == 0:
        M = float(M) * np.eye(n)
    elif M.ndim == 1 and M.shape == (n,):
        M = np.diag(M)
    if M.shape != (n, n):
        raise OptionError(f"Q has shape {M.shape}, expected ({n}, {n}) (or a scalar, or a "
                          f"diagonal of length {n})")
    if not np.all(np.isfinite(M)):
        raise OptionError("Q has a non-finite entry")
    if not np.allclose(M, M.T) or np.linalg.eigvalsh(0.5 * (M + M.T)).min() < -1e-12:
        raise OptionError("Q must be symmetric positive semi-definite")
    return M


# ---------------------------------------------------------------------------------------------
class LoopBatch:
    """``B`` closed loops with a batched DoS budget; rows are reset and stepped independently.

    Per row it keeps what the observations need: ``X`` = x(t_k), ``plant`` = sigma(t_k),
    ``ctrl`` = the controller mode sigma-hat, ``enc_range`` = E^e_k, ``dec_range`` = E^d as last
    updated (the decoder updates lazily at the next instant), ``saturated`` / ``desync`` at the
    last instant, the budget state, whether the last period was jammed, the delivered flags of
    the last ``history`` packets, the time of the last switch and the start of the last attack.
    """

    def __init__(self, cfg: LoopConfig, batch: int, history: int = 8) -> None:
        if int(batch) != batch or batch < 1:
            raise OptionError(f"batch must be a positive integer, got {batch!r}")
        B = self.B = int(batch)
        self.cfg = cfg
        self.tau_s = cfg.tau_s
        n, m = cfg.system.n_x, cfg.n_modes
        self.n_x, self.n_modes = n, m
        self.history = int(history)
        self.loops: list[ClosedLoop | None] = [None] * B
        self.rngs: list[np.random.Generator | None] = [None] * B
        self.budget = cfg.budget
        b: Any = cfg.budget
        self._b_allowed: Callable[..., np.ndarray] | None = b.allowed_with if b else None
        self._b_advance: Callable[..., None] | None = b.advance_with if b else None
        self.bstate: dict[str, np.ndarray] = b.init_state(B) if b else {}
        self._binit: dict[str, np.ndarray] = b.init_state(1) if b else {}
        self.budget_keys: tuple[str, ...] = tuple(b.observe(self._binit)) if b else ()
        self.jamming = np.zeros(B, dtype=bool)
        self.X = np.zeros((B, n))
        self.norm = np.ones(B)
        self.plant = np.zeros(B, dtype=np.int64)
        self.ctrl = np.zeros(B, dtype=np.int64)
        self.enc_range = np.ones(B)
        self.dec_range = np.ones(B)
        self.saturated = np.zeros(B, dtype=bool)
        self.desync = np.zeros(B, dtype=bool)
        self.delivered = np.ones(B, dtype=bool)  # ACK of the last packet
        self.k = np.zeros(B, dtype=np.int64)
        self.last_switch_t = np.zeros(B)
        self.last_attack_k = np.full(B, -1, dtype=np.int64)
        self.deliv_hist = np.ones((B, self.history), dtype=bool)
        self.stopped = np.zeros(B, dtype=bool)
        self.stop_reason: list[str] = [""] * B
        self._allowed: np.ndarray | None = None
        self._row_idx = np.arange(B)

    # ---------------------------------------------------------------- rows
    def reset_row(self, i: int, rng: np.random.Generator) -> None:
        loop = self.cfg.new_loop()
        self.loops[i] = loop
        self.rngs[i] = rng
        self.X[i] = loop.x
        self.norm[i] = loop.norm
        self.ctrl[i] = loop.q
        self.enc_range[i] = loop.enc.range
        self.dec_range[i] = loop.dec.range
        self.saturated[i] = False
        self.desync[i] = False
        self.delivered[i] = True
        self.k[i] = 0
        self.last_switch_t[i] = 0.0
        self.last_attack_k[i] = -1
        self.deliv_hist[i] = True
        self.jamming[i] = False
        self.stopped[i] = False
        self.stop_reason[i] = ""
        for key, v in self._binit.items():
            self.bstate[key][i] = v[0]
        self._allowed = None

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
        blocked = want & ~allowed
        if self._b_advance is not None:
            self._b_advance(self.bstate, jam, self.jamming, self.tau_s)
        started = jam & ~self.jamming
        if started.any():
            self.last_attack_k = np.where(started, self.k, self.last_attack_k)
        self.jamming = jam
        self._allowed = None
        return jam, blocked

    def _record(self, i: int, loop: ClosedLoop, k: int) -> None:
        """Read row ``i``'s loop after it stepped period ``k``."""
        self.X[i] = loop.x
        self.enc_range[i] = loop.enc.range
        self.dec_range[i] = loop.dec.range
        self.ctrl[i] = loop.q
        self.saturated[i] = loop.h_sat[k]
        delivered = bool(loop.h_deliv[k])
        self.delivered[i] = delivered
        self.desync[i] = delivered and not loop.h_uni[k]
        if loop.stop_reason:
            self.stopped[i] = True
            self.stop_reason[i] = loop.stop_reason

    def _after_rows(self, rows: np.ndarray | None, jam: np.ndarray) -> FloatArray:
        """Batched bookkeeping after the rows stepped; returns the norms before the step."""
        prev = self.norm.copy()
        if rows is None:
            self.k += 1
            self.norm = safe_norm(self.X)
            self.deliv_hist[:, :-1] = self.deliv_hist[:, 1:]
            self.deliv_hist[:, -1] = ~jam
        else:
            self.k[rows] += 1
            self.norm[rows] = safe_norm(self.X[rows])
            self.deliv_hist[rows, :-1] = self.deliv_hist[rows, 1:]
            self.deliv_hist[rows, -1] = ~jam[rows]
        return prev

    def _check_rows(self, rows: np.ndarray | None) -> np.ndarray:
        idx = self._row_idx if rows is None else rows
        for i in idx:
            if self.loops[i] is None:
                raise RuntimeError("call reset() before step()")
            if self.stopped[i]:
                raise RuntimeError(f"the episode has terminated ({self.stop_reason[i]}); call "
                                   "reset() before step()")
        return idx

    # ---------------------------------------------------------------- shared views
    def budget_features(self) -> FloatArray:
        if not self.budget_keys:
            return np.zeros((self.B, 0))
        assert self.budget is not None
        obs = self.budget.observe(self.bstate)
        return np.clip(np.stack([np.asarray(obs[k], dtype=np.float64) for k in self.budget_keys],
                                axis=1), 0.0, 1.0)

    def since_switch(self) -> FloatArray:
        return np.clip((self.k * self.tau_s - self.last_switch_t) / self.cfg.tau_d, 0.0,
                       SINCE_CLIP)

    def time_feature(self) -> FloatArray:
        return np.minimum(self.k / self.cfg.horizon, 1.0)

    def since_attack(self) -> FloatArray:
        periods = (self.k - self.last_attack_k).astype(np.float64)
        v = np.log1p(periods) / math.log1p(self.cfg.horizon)
        return np.where(self.last_attack_k < 0, 1.0, np.clip(v, 0.0, 1.0))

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
def attacker_features(core: LoopBatch, preset: str, state_scale: float) -> tuple[Features,
                                                                                 Callable[[],
                                                                                          np.ndarray]]:
    """The attacker's observation vector for ``preset`` and a function computing it (B, d).

    ``full`` (omniscient): log-scaled state, plant and controller modes one-hot, scaled log10 of
    the encoder and decoder ranges, remaining budget, time since the last switch / tau_d,
    jamming, saturation and desynchronisation at the last instant, normalised time.
    ``channel`` (an eavesdropper): delivered flags of the last ``history`` packets, time since
    the last attack start, remaining budget, normalised time.
    """
    n, m, H = core.n_x, core.n_modes, core.history
    fb = _FeatureBuilder()
    bnames = [f"budget_{k}" for k in core.budget_keys]
    if preset == "full":
        s_x = fb.add([f"x{j + 1}" for j in range(n)], -STATE_LOG_CLIP, STATE_LOG_CLIP)
        s_p = fb.add([f"plant_mode{p + 1}" for p in range(m)], 0.0, 1.0)
        s_q = fb.add([f"controller_mode{p + 1}" for p in range(m)], 0.0, 1.0)
        s_E = fb.add(["log10_enc_range", "log10_dec_range"], -RANGE_FEATURE_CLIP,
                     RANGE_FEATURE_CLIP)
        s_b = fb.add(bnames, 0.0, 1.0)
        s_s = fb.add(["since_switch"], 0.0, SINCE_CLIP)
        s_f = fb.add(["jamming", "saturated", "desync", "time"], 0.0, 1.0)
        feats = fb.done()
        eye = np.eye(m)

        def compute() -> np.ndarray:
            out = np.empty((core.B, feats.size))
            out[:, s_x] = log_scaled(core.X, state_scale)
            out[:, s_p] = eye[core.plant]
            out[:, s_q] = eye[core.ctrl]
            out[:, s_E.start] = range_feature(core.enc_range)
            out[:, s_E.start + 1] = range_feature(core.dec_range)
            out[:, s_b] = core.budget_features()
            out[:, s_s.start] = core.since_switch()
            out[:, s_f.start] = core.jamming
            out[:, s_f.start + 1] = core.saturated
            out[:, s_f.start + 2] = core.desync
            out[:, s_f.start + 3] = core.time_feature()
            return out

        return feats, compute
    if preset == "channel":
        s_h = fb.add([f"delivered_t-{H - j}" for j in range(H)], 0.0, 1.0)
        s_a = fb.add(["since_attack"], 0.0, 1.0)
        s_b = fb.add(bnames, 0.0, 1.0)
        s_t = fb.add(["time"], 0.0, 1.0)
        feats = fb.done()

        def compute() -> np.ndarray:
            out = np.empty((core.B, feats.size))
            out[:, s_h] = core.deliv_hist
            out[:, s_a.start] = core.since_attack()
            out[:, s_b] = core.budget_features()
            out[:, s_t.start] = core.time_feature()
            return out

        return feats, compute
    raise OptionError(f"obs must be one of {OBS_PRESETS}, got {preset!r}")


def _finite_obs(obs: np.ndarray) -> np.ndarray:
    out = obs.astype(np.float32)
    if not np.isfinite(out).all():  # pragma: no cover - guarded by the clips above
        raise FloatingPointError(f"non-finite observation {out}")
    return out


# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class AttackerOptions:
    switching: str | SwitchingSignal
    switching_spread: float
    obs: str
    reward: str
    saturation_bonus: float
    desync_bonus: float
    jam_cost: float
    divergence_bonus: float
    Q: FloatArray
    quadratic_clip: float
    state_scale: float
    channel_history: int


def attacker_options(cfg: LoopConfig, switching: str | SwitchingSignal | None,
                     switching_spread: float, obs: str, reward: str, saturation_bonus: float,
                     desync_bonus: float, jam_cost: float, divergence_bonus: float, Q: Any,
                     quadratic_clip: float, state_scale: float,
                     channel_history: int) -> AttackerOptions:
    from .config import GRID_SWITCHING

    if switching is None:
        switching = "corollary" if cfg.strategy in GRID_SWITCHING else "random"
    check_switching(switching, cfg)
    if obs not in OBS_PRESETS:
        raise OptionError(f"obs must be one of {OBS_PRESETS}, got {obs!r}")
    if reward not in REWARDS:
        raise OptionError(f"reward must be one of {REWARDS}, got {reward!r}")
    spread = finite("switching_spread", switching_spread)
    if spread < 0:
        raise OptionError(f"switching_spread must be >= 0, got {switching_spread!r}")
    if isinstance(channel_history, bool) or int(channel_history) != channel_history or \
            channel_history < 1:
        raise OptionError(f"channel_history must be an integer >= 1, got {channel_history!r}")
    qc = finite("quadratic_clip", quadratic_clip)
    sc = finite("state_scale", state_scale)
    if qc <= 0 or sc <= 0:
        raise OptionError(f"quadratic_clip and state_scale must be > 0, got {qc}, {sc}")
    return AttackerOptions(
        switching=switching, switching_spread=spread, obs=obs, reward=reward,
        saturation_bonus=finite("saturation_bonus", saturation_bonus),
        desync_bonus=finite("desync_bonus", desync_bonus),
        jam_cost=finite("jam_cost", jam_cost),
        divergence_bonus=finite("divergence_bonus", divergence_bonus),
        Q=quadratic_weight(Q, cfg.system.n_x), quadratic_clip=qc, state_scale=sc,
        channel_history=int(channel_history),
    )


@dataclass
class StepOut:
    """What one batched step produced (arrays over the batch; rows not stepped are zero)."""

    reward: FloatArray
    terms: dict[str, FloatArray]
    terminated: np.ndarray
    blocked: np.ndarray
    applied: np.ndarray  # attacker: jams applied; defender: switches applied


class AttackerCore(LoopBatch):
    """Batch of attacker rows: the plant switches by a seeded law, the agent jams packets."""

    def __init__(self, cfg: LoopConfig, batch: int, opts: AttackerOptions) -> None:
        super().__init__(cfg, batch, history=opts.channel_history)
        self.opts = opts
        self.plans: list[ModePlan | None] = [None] * self.B
        self.features, self._compute_obs = attacker_features(self, opts.obs, opts.state_scale)
        self.term_names = (opts.reward, "saturation", "desync", "jam_cost", "divergence")

    def reset_row(self, i: int, rng: np.random.Generator) -> None:
        super().reset_row(i, rng)
        cfg, o = self.cfg, self.opts
        plan = ModePlan(o.switching, cfg.tau_d, cfg.tau_s, cfg.horizon, cfg.n_modes,
                        cfg.initial_mode, rng, spread=o.switching_spread)
        self.plans[i] = plan
        self.plant[i] = plan.mode_at[0]

    def switching_signal(self, i: int) -> SwitchingSignal:
        plan = self.plans[i]
        assert plan is not None
        return plan.signal(int(self.k[i]))

    def observe(self) -> np.ndarray:
        return _finite_obs(self._compute_obs())

    def step(self, actions: np.ndarray, rows: np.ndarray | None = None) -> StepOut:
        """Jam where ``actions`` is 1 and the budget allows; step every row (or ``rows``)."""
        idx = self._check_rows(rows)
        active = None
        if rows is not None:
            active = np.zeros(self.B, dtype=bool)
            active[rows] = True
        jam, blocked = self._apply_budget(np.asarray(actions) == 1, active)
        tau = self.tau_s
        for i in idx:
            loop = self.loops[i]
            plan = self.plans[i]
            assert loop is not None and plan is not None
            k = loop.k
            plan.ensure(k)
            inside = plan.inside[k]
            loop.step(bool(jam[i]), plan.mode_at[k], inside, plan.on_grid[k])
            self._record(i, loop, k)
            if plan.on_grid[k + 1]:
                self.last_switch_t[i] = (k + 1) * tau
            elif inside:
                self.last_switch_t[i] = k * tau + inside[-1][0]
            self.plant[i] = plan.mode_at[k + 1]
        prev = self._after_rows(rows, jam)
        return self._rewards(prev, jam, blocked, active)

    def _rewards(self, prev: FloatArray, jam: np.ndarray, blocked: np.ndarray,
                 active: np.ndarray | None) -> StepOut:
        o = self.opts
        terminated = self.stopped.copy() if active is None else self.stopped & active
        if o.reward == "growth":
            base = np.log(np.clip(self.norm, NORM_FLOOR, NORM_CEIL)) - \
                np.log(np.clip(prev, NORM_FLOOR, NORM_CEIL))
        else:
            X = np.clip(np.nan_to_num(self.X, nan=NORM_CEIL), -1e150, 1e150)
            quad = np.einsum("bi,ij,bj->b", X, o.Q, X)
            base = self.tau_s * np.minimum(quad, o.quadratic_clip)
        diverged = terminated & np.array([r.startswith("diverged") or "overflow" in r
                                          for r in self.stop_reason]) if terminated.any() \
            else terminated
        terms = {
            o.reward: base,
            "saturation": o.saturation_bonus * self.saturated,
            "desync": o.desync_bonus * self.desync,
            "jam_cost": -o.jam_cost * jam,
            "divergence": o.divergence_bonus * diverged,
        }
        reward = base + terms["saturation"] + terms["desync"] + terms["jam_cost"] + \
            terms["divergence"]
        if active is not None:
            reward = np.where(active, reward, 0.0)
            terms = {k: np.where(active, v, 0.0) for k, v in terms.items()}
        if not np.isfinite(reward).all():  # pragma: no cover - the clips above keep it finite
            raise FloatingPointError(f"non-finite reward {reward}")
        return StepOut(reward, terms, terminated, blocked, jam)


# ---------------------------------------------------------------------------------------------
class Opponent(Protocol):
    """A DoS attacker facing the defender: which rows it wants to jam this period."""

    def act(self, core: DefenderCore, rows: np.ndarray) -> np.ndarray: ...


class NoAttack:
    """Never jams."""

    def act(self, core: DefenderCore, rows: np.ndarray) -> np.ndarray:
        return np.zeros(core.B, dtype=bool)


class GreedyAttack:
    """Jams whenever the budget allows (the most aggressive attacker within the budget)."""

    def act(self, core: DefenderCore, rows: np.ndarray) -> np.ndarray:
        return core.allowed_jam().copy()


@dataclass(frozen=True)
class PeriodicAttack:
    """Wants to jam periods ``k`` with ``(k - offset) mod period < duration`` (in periods); the
    budget cuts what it does not allow."""

    period: int = 40
    duration: int = 10
    offset: int = 0

    def __post_init__(self) -> None:
        if not (int(self.period) == self.period and int(self.duration) == self.duration and
                0 < self.duration <= self.period):
            raise OptionError(f"periodic attacker needs integers 0 < duration <= period, got "
                              f"period={self.period}, duration={self.duration}")

    def act(self, core: DefenderCore, rows: np.ndarray) -> np.ndarray:
        return ((core.k - self.offset) % self.period) < self.duration


@dataclass(frozen=True)
class RandomAttack:
    """Wants to start an attack with probability ``p_start`` and to go on with ``p_continue``
    each period, drawn from the row's generator (the env's ``np_random``); the budget cuts what
    it does not allow."""

    p_start: float = 0.1
    p_continue: float = 0.8

    def __post_init__(self) -> None:
        for name in ("p_start", "p_continue"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise OptionError(f"random attacker: {name} must be in [0, 1], got {v}")

    def act(self, core: DefenderCore, rows: np.ndarray) -> np.ndarray:
        want = np.zeros(core.B, dtype=bool)
        for i in rows:
            rng = core.rngs[i]
            assert rng is not None
            p = self.p_continue if core.jamming[i] else self.p_start
            want[i] = rng.random() < p
        return want


#: Scripted attacker policies for the defender env, by name (kwargs go to the constructor).
SCRIPTED_ATTACKERS: dict[str, Callable[..., Any]] = {
    "none": NoAttack, "greedy": GreedyAttack, "periodic": PeriodicAttack, "random": RandomAttack,
}


@dataclass(frozen=True)
class DefenderOptions:
    mission: str | SwitchingSignal
    mission_gap: tuple[float, float]
    dwell_from_start: bool
    state_weight: float
    lag_weight: float
    switch_cost: float
    divergence_penalty: float
    Q: FloatArray
    cost_clip: float
    state_scale: float


def defender_options(cfg: LoopConfig, mission: Any, mission_gap: Any, dwell_from_start: bool,
                     state_weight: float, lag_weight: float, switch_cost: float,
                     divergence_penalty: float, Q: Any, cost_clip: float,
                     state_scale: float) -> DefenderOptions:
    if cfg.n_modes < 2:
        raise OptionError(f"the defender env needs at least two modes; system "
                          f"{cfg.system.name} has {cfg.n_modes}")
    if mission is None:
        mission = "random"
    if isinstance(mission, str):
        if mission != "random":
            raise OptionError(f"mission must be 'random', a SwitchingSignal of demanded modes or "
                              f"a per-instant sequence of modes, got {mission!r}")
    elif not isinstance(mission, SwitchingSignal):
        mission = mission_signal(mission, cfg)
    if isinstance(mission, SwitchingSignal):
        if mission.max_mode() >= cfg.n_modes or mission.initial_mode != cfg.initial_mode:
            raise OptionError(f"mission: demanded modes must lie in 0..{cfg.n_modes - 1} and "
                              f"start in initial_mode = {cfg.initial_mode}")
    if mission_gap is None:
        mission_gap = (0.5 * cfg.tau_d, 2.0 * cfg.tau_d)
    try:
        lo, hi = (float(v) for v in mission_gap)
    except (TypeError, ValueError):
        raise OptionError(f"mission_gap must be a pair (min, max) of seconds, got "
                          f"{mission_gap!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
        raise OptionError(f"mission_gap must satisfy 0 < min <= max, got {mission_gap!r}")
    cc = finite("cost_clip", cost_clip)
    sc = finite("state_scale", state_scale)
    if cc <= 0 or sc <= 0:
        raise OptionError(f"cost_clip and state_scale must be > 0, got {cc}, {sc}")
    return DefenderOptions(
        mission=mission, mission_gap=(lo, hi), dwell_from_start=bool(dwell_from_start),
        state_weight=finite("state_weight", state_weight),
        lag_weight=finite("lag_weight", lag_weight),
        switch_cost=finite("switch_cost", switch_cost),
        divergence_penalty=finite("divergence_penalty", divergence_penalty),
        Q=quadratic_weight(Q, cfg.system.n_x), cost_clip=cc, state_scale=sc,
    )


def mission_signal(modes: Any, cfg: LoopConfig) -> SwitchingSignal:
    """A per-instant sequence of demanded modes (instant k = t_k) as a switching signal."""
    arr = np.asarray(modes)
    if arr.ndim != 1 or arr.size == 0 or not np.issubdtype(arr.dtype, np.integer):
        raise OptionError(f"mission as a sequence must be a 1-d sequence of integer modes, got "
                          f"{modes!r}")
    if arr[0] != cfg.initial_mode:
        raise OptionError(f"mission[0] = {arr[0]} must equal initial_mode = {cfg.initial_mode}")
    change = np.nonzero(arr[1:] != arr[:-1])[0] + 1
    return SwitchingSignal(int(arr[0]), change * cfg.tau_s, arr[change].astype(np.int64))


class DefenderCore(LoopBatch):
    """Batch of defender rows: the agent switches the plant at sampling instants toward the
    demanded mode; an opponent attacker jams within the budget."""

    def __init__(self, cfg: LoopConfig, batch: int, opts: DefenderOptions,
                 opponent: Opponent) -> None:
        super().__init__(cfg, batch)
        self.opts = opts
        self.opponent = opponent
        self.missions: list[ModePlan | None] = [None] * self.B
        self.demand = np.zeros(self.B, dtype=np.int64)
        self.switch_times: list[list[float]] = [[] for _ in range(self.B)]
        self.switch_modes: list[list[int]] = [[] for _ in range(self.B)]
        self.features, self._compute_obs = self._defender_features()
        self.term_names = ("state", "lag", "switch", "divergence")

    def reset_row(self, i: int, rng: np.random.Generator) -> None:
        super().reset_row(i, rng)
        cfg, o = self.cfg, self.opts
        lo, hi = o.mission_gap
        kind: str | SwitchingSignal = o.mission
        plan = ModePlan(kind, lo, cfg.tau_s, cfg.horizon, cfg.n_modes, cfg.initial_mode, rng,
                        spread=hi / lo - 1.0)
        self.missions[i] = plan
        self.demand[i] = plan.mode_at[0]
        self.plant[i] = cfg.initial_mode
        self.last_switch_t[i] = 0.0 if o.dwell_from_start else -math.inf
        self.switch_times[i] = []
        self.switch_modes[i] = []

    def switching_signal(self, i: int) -> SwitchingSignal:
        return SwitchingSignal(self.cfg.initial_mode, np.asarray(self.switch_times[i]),
                               np.asarray(self.switch_modes[i], dtype=np.int64))

    def dwell_ok(self) -> np.ndarray:
        return self.k * self.tau_s - self.last_switch_t >= self.cfg.tau_d * (1 - 1e-12)

    def switch_allowed(self) -> np.ndarray:
        """(B,) bool: switching to the demanded mode now keeps the dwell time and changes mode."""
        return self.dwell_ok() & (self.demand != self.plant)

    def _defender_features(self) -> tuple[Features, Callable[[], np.ndarray]]:
        n, m = self.n_x, self.n_modes
        ack = self.cfg.ack
        fb = _FeatureBuilder()
        s_x = fb.add([f"x{j + 1}" for j in range(n)], -STATE_LOG_CLIP, STATE_LOG_CLIP)
        s_p = fb.add([f"plant_mode{p + 1}" for p in range(m)], 0.0, 1.0)
        s_d = fb.add([f"demanded_mode{p + 1}" for p in range(m)], 0.0, 1.0)
        s_q = fb.add([f"controller_mode{p + 1}" for p in range(m)], 0.0, 1.0) if ack else None
        s_s = fb.add(["since_switch"], 0.0, SINCE_CLIP)
        s_f = fb.add(["dwell_ok"] + (["ack"] if ack else []), 0.0, 1.0)
        s_E = fb.add(["log10_enc_range"], -RANGE_FEATURE_CLIP, RANGE_FEATURE_CLIP)
        s_t = fb.add(["time"], 0.0, 1.0)
        feats = fb.done()
        eye = np.eye(m)
        scale = self.opts.state_scale

        def compute() -> np.ndarray:
            out = np.empty((self.B, feats.size))
            out[:, s_x] = log_scaled(self.X, scale)
            out[:, s_p] = eye[self.plant]
            out[:, s_d] = eye[self.demand]
            if s_q is not None:
                out[:, s_q] = eye[self.ctrl]
            out[:, s_s.start] = self.since_switch()
            out[:, s_f.start] = self.dwell_ok()
            if ack:
                out[:, s_f.start + 1] = self.delivered
            out[:, s_E.start] = range_feature(self.enc_range)
            out[:, s_t.start] = self.time_feature()
            return out

        return feats, compute

    def observe(self) -> np.ndarray:
        return _finite_obs(self._compute_obs())

    def step(self, actions: np.ndarray, rows: np.ndarray | None = None) -> StepOut:
        idx = self._check_rows(rows)
        active = None
        if rows is not None:
            active = np.zeros(self.B, dtype=bool)
            active[rows] = True
        want = np.asarray(actions) == 1
        if active is not None:
            want &= active
        allowed = self.switch_allowed()
        switch = want & allowed
        blocked = want & ~allowed
        mode = np.where(switch, self.demand, self.plant)
        demand_now = self.demand.copy()
        jam, _ = self._apply_budget(np.asarray(self.opponent.act(self, idx), dtype=bool), active)
        tau = self.tau_s
        for i in idx:
            loop = self.loops[i]
            plan = self.missions[i]
            assert loop is not None and plan is not None
            k = loop.k
            sw = bool(switch[i])
            if sw:
                self.last_switch_t[i] = k * tau
                self.switch_times[i].append(k * tau)
                self.switch_modes[i].append(int(mode[i]))
            loop.step(bool(jam[i]), int(mode[i]), (), sw)
            self._record(i, loop, k)
            plan.ensure(k)
            self.demand[i] = plan.mode_at[k + 1]
        self.plant = mode
        self._after_rows(rows, jam)
        o = self.opts
        terminated = self.stopped.copy() if active is None else self.stopped & active
        X = np.clip(np.nan_to_num(self.X, nan=NORM_CEIL), -1e150, 1e150)
        quad = np.minimum(np.einsum("bi,ij,bj->b", X, o.Q, X), o.cost_clip)
        terms = {
            "state": -o.state_weight * tau * quad,
            "lag": -o.lag_weight * tau * (mode != demand_now),
            "switch": -o.switch_cost * switch,
            "divergence": -o.divergence_penalty * terminated,
        }
        reward = terms["state"] + terms["lag"] + terms["switch"] + terms["divergence"]
        if active is not None:
            reward = np.where(active, reward, 0.0)
            terms = {k: np.where(active, v, 0.0) for k, v in terms.items()}
        if not np.isfinite(reward).all():  # pragma: no cover
            raise FloatingPointError(f"non-finite reward {reward}")
        return StepOut(reward, terms, terminated, blocked, switch)
