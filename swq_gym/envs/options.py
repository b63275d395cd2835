"""Validated options of the attacker and defender envs (the env-specific part; the closed loop
and budget are in :mod:`swq_gym.envs.config`). Plain numpy, no gymnasium import."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._types import FloatArray
from ..errors import OptionError
from ..strategies import settings_name
from ..timing import SwitchingSignal
from .config import GRID_SWITCHING, LoopConfig, check_switching, finite

OBS_PRESETS = ("full", "channel")
REWARDS = ("growth", "quadratic")
#: State terms of the defender's reward: ``excess`` (the default: log growth beyond an
#: attack-free twin loop under the same switches), ``growth`` (log growth), ``quadratic``.
DEFENDER_REWARDS = ("excess", "growth", "quadratic")
#: Observation presets of the defender env: ``realistic`` (the default: what a plant operator
#: sees - its own channel's ACKs, the demanded and current modes, the dwell clock, the time)
#: and ``full`` (adds the plant state, the controller mode and the encoder range).
DEFENDER_OBS_PRESETS = ("realistic", "full")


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
    if switching is None:
        switching = "corollary" if settings_name(cfg.strategy) in GRID_SWITCHING else "random"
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


@dataclass(frozen=True)
class DefenderOptions:
    mission: str | SwitchingSignal
    mission_gap: tuple[float, float]
    dwell_from_start: bool
    obs: str
    ack_history: int
    reward: str
    state_weight: float
    lag_weight: float
    switch_cost: float
    saturation_penalty: float
    divergence_penalty: float
    Q: FloatArray
    cost_clip: float
    state_scale: float


def defender_options(cfg: LoopConfig, mission: Any, mission_gap: Any, dwell_from_start: bool,
                     state_weight: float, lag_weight: float, switch_cost: float,
                     divergence_penalty: float, Q: Any, cost_clip: float,
                     state_scale: float, obs: str = "realistic", ack_history: int = 8,
                     reward: str = "excess",
                     saturation_penalty: float = 0.0) -> DefenderOptions:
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
    if obs not in DEFENDER_OBS_PRESETS:
        raise OptionError(f"obs must be one of {DEFENDER_OBS_PRESETS}, got {obs!r}")
    if reward not in DEFENDER_REWARDS:
        raise OptionError(f"reward must be one of {DEFENDER_REWARDS}, got {reward!r}")
    if isinstance(ack_history, bool) or not isinstance(ack_history, (int, np.integer)) or \
            ack_history < 1:
        raise OptionError(f"ack_history must be an integer >= 1, got {ack_history!r}")
    weights = {name: finite(name, v) for name, v in (
        ("state_weight", state_weight), ("lag_weight", lag_weight),
        ("switch_cost", switch_cost), ("saturation_penalty", saturation_penalty),
        ("divergence_penalty", divergence_penalty))}
    negative = sorted(k for k, v in weights.items() if v < 0)
    if negative:
        raise OptionError(f"{', '.join(negative)} must be >= 0 (each is a cost), got "
                          f"{ {k: weights[k] for k in negative} }")
    return DefenderOptions(
        mission=mission, mission_gap=(lo, hi), dwell_from_start=bool(dwell_from_start),
        obs=obs, ack_history=int(ack_history), reward=reward, **weights,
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
    return SwitchingSignal(int(arr[0]), (change * cfg.tau_s).astype(np.float64),
                           arr[change].astype(np.int64))
