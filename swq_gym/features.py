"""Observation features of the envs, each written once (issue 16).

Each feature is a function of numbers, compiled by numba (:func:`~swq_gym._numba_cache.kernel`)
and used three ways: inlined into the fused kernels (:mod:`swq_gym.engines.kernels`), called on one
row's numbers by the reference shell (:mod:`swq_gym.envs.rows`), and as a numpy ufunc over rows
(the ``*_rows`` forms, :func:`~swq_gym._numba_cache.rows`) by the batched shell
(:mod:`swq_gym.envs.batched`). All three run the same compiled arithmetic, so the three shells
give the same features bit for bit.

The features are not in the paper: they are how the envs show the loop to an agent (scaled
logarithms, clipped so that no inf or NaN leaves an env). The clips are below.
"""

from __future__ import annotations

import math

from ._numba_cache import compile_notice, kernel, rows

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
#: 1 / ln(10): ``log10(E) = log(E) / ln(10)`` (to an ulp; libm's ``log10`` is 2x ``log`` here)
_INV_LN10 = 1.0 / math.log(10.0)


@kernel(inline=True)
def log1p_pos(u: float) -> float:  # pragma: no cover - compiled
    """``log1p(u)`` for ``u >= 0`` through ``log`` (Goldberg's identity ``log(1 + u) u / ((1 +
    u) - 1)``, accurate to a few ulps): libm's ``log1p`` costs four times ``log`` here, and the
    features are float32."""
    w = 1.0 + u
    if w == 1.0:
        return u
    return math.log(w) * (u / (w - 1.0))


@kernel(inline=True)
def log_scaled(v: float, scale: float) -> float:  # pragma: no cover - compiled
    """``sign(v) log1p(|v| / scale)`` clipped to ``+-STATE_LOG_CLIP``; NaN counts as huge."""
    a = abs(v)
    if a != a:  # NaN first: a quiet comparison (an ordered one would raise numpy's "invalid")
        return STATE_LOG_CLIP
    if not a <= 1e300 * scale:
        return math.copysign(STATE_LOG_CLIP, v)
    return math.copysign(min(log1p_pos(a * (1.0 / scale)), STATE_LOG_CLIP), v)


@kernel(inline=True)
def log_norm(x: float) -> float:  # pragma: no cover - compiled
    """``log(x)`` with ``x`` clipped to ``[NORM_FLOOR, NORM_CEIL]`` (NaN: the ceiling)."""
    if x != x:  # NaN: the ceiling (tested first: a quiet comparison)
        x = NORM_CEIL
    elif not x >= NORM_FLOOR:
        x = NORM_FLOOR
    return math.log(min(x, NORM_CEIL))


@kernel(inline=True)
def range_feature(E: float) -> float:  # pragma: no cover - compiled
    """``log10(E) / RANGE_LOG10_SCALE`` clipped to ``+-RANGE_FEATURE_CLIP`` (NaN: the top):
    ``log_norm(E) / ln 10`` scaled."""
    v = log_norm(E) * _INV_LN10 / RANGE_LOG10_SCALE
    return max(-RANGE_FEATURE_CLIP, min(v, RANGE_FEATURE_CLIP))


@kernel(inline=True)
def clip01(v: float) -> float:  # pragma: no cover - compiled
    """``v`` clipped to [0, 1]."""
    return min(max(v, 0.0), 1.0)


@kernel(inline=True)
def since_feature(periods: float, log_horizon: float) -> float:  # pragma: no cover - compiled
    """``log1p(periods) / log1p(horizon)`` clipped to [0, 1]: how long ago an event was (the
    last attack, the last lost or acknowledged packet), on a log scale of the episode."""
    return clip01(log1p_pos(periods) / log_horizon)


@kernel(inline=True)
def since_switch(k: int, tau_s: float, last_switch_t: float,
                 tau_d: float) -> float:  # pragma: no cover - compiled
    """``(t_k - t_s) / tau_d`` clipped to ``[0, SINCE_CLIP]``: the time since the last switch
    ``t_s`` in dwell times (``t_s = -inf``, no switch to wait for, gives ``SINCE_CLIP``)."""
    return min(max((k * tau_s - last_switch_t) / tau_d, 0.0), SINCE_CLIP)


@kernel(inline=True)
def dwell_kept(k: int, tau_s: float, last_switch_t: float,
               dwell: float) -> bool:  # pragma: no cover - compiled
    """``t_k - t_s >= dwell``: a switch at ``t_k`` keeps the dwell time (``dwell``:
    :func:`dwell_threshold`; ``t_s = -inf``: always)."""
    return k * tau_s - last_switch_t >= dwell


def dwell_threshold(tau_d: float) -> float:
    """The dwell time a switch must keep, less a relative 1e-12 (so ``t_k - t_s`` rounded just
    below ``tau_d`` on the sampling grid still counts; computed once per env)."""
    return tau_d * (1 - 1e-12)


@kernel(inline=True)
def time_feature(k: int, horizon: float) -> float:  # pragma: no cover - compiled
    """``t_k / t_end = k / horizon`` clipped to 1 (an env stepped past its horizon)."""
    return min(k / horizon, 1.0)


def log_horizon(horizon: float) -> float:
    """The ``log_horizon`` of :func:`since_feature` for an episode of ``horizon`` periods
    (computed once per env, in Python: libm's ``log1p``)."""
    return math.log1p(horizon)


#: The numpy forms over rows (ufuncs compiled from the same functions, at import: a cache load
#: after ``python -m swq_gym.warm``, a compile with a one-line notice before).
with compile_notice("observation feature"):
    log_scaled_rows = rows("float64(float64, float64)")(log_scaled)
    range_feature_rows = rows("float64(float64)")(range_feature)
    log_norm_rows = rows("float64(float64)")(log_norm)
    since_feature_rows = rows("float64(float64, float64)")(since_feature)
    since_switch_rows = rows("float64(int64, float64, float64, float64)")(since_switch)
    dwell_kept_rows = rows("boolean(int64, float64, float64, float64)")(dwell_kept)
    time_feature_rows = rows("float64(int64, float64)")(time_feature)
