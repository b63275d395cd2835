"""Confidence intervals over episodes (scipy.stats.bootstrap, BCa, 95 %, seeded), and the rule
for claims: one attacker is called stronger than another only where their intervals separate.

Damage of an episode: ``log(||x(t_K)|| / ||x(t_0)||)`` (the env's ``growth`` return). The
*excess* damage of an attacker on a seed is its damage minus the attack-free damage on the same
seed; the **fraction of the search attacker's damage** is the ratio of the mean excess damages
(``none`` is 0, the search attacker 1), with a paired bootstrap interval over seeds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy import stats

CONFIDENCE = 0.95
RESAMPLES = 2000
#: Seed of the bootstrap's generator (intervals are reproducible).
BOOT_SEED = 12345


def _finite(v: Sequence[float]) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64)
    return a[np.isfinite(a)]


def mean_ci(values: Sequence[float]) -> dict[str, Any]:
    """Mean and its bootstrap interval; ``n_nonfinite`` episodes (a loop that blew up to
    inf/NaN) are left out and counted (they are rare: divergence stops at a finite norm)."""
    a = _finite(values)
    out: dict[str, Any] = {"mean": math.nan, "low": math.nan, "high": math.nan, "n": int(a.size),
                           "n_nonfinite": int(len(values) - a.size), "confidence": CONFIDENCE}
    if a.size == 0:
        return out
    out["mean"] = float(a.mean())
    if a.size < 3:  # too few episodes for an interval: it stays NaN (no claim can be made)
        return out
    if np.all(a == a[0]):
        out["low"] = out["high"] = float(a.mean())
        return out
    res = stats.bootstrap((a,), np.mean, confidence_level=CONFIDENCE, n_resamples=RESAMPLES,
                          method="BCa", random_state=np.random.default_rng(BOOT_SEED))
    lo, hi = res.confidence_interval
    out["low"], out["high"] = float(lo), float(hi)
    return out


def ratio_ci(num: Sequence[float], den: Sequence[float]) -> dict[str, Any]:
    """``mean(num) / mean(den)`` over paired episodes (seeds) and its bootstrap (percentile)
    interval; NaN where the denominator's mean is not positive."""
    a, b = np.asarray(num, dtype=np.float64), np.asarray(den, dtype=np.float64)
    ok = np.isfinite(a) & np.isfinite(b)
    a, b = a[ok], b[ok]
    out: dict[str, Any] = {"value": math.nan, "low": math.nan, "high": math.nan,
                           "n": int(a.size), "confidence": CONFIDENCE}
    if a.size == 0 or not b.mean() > 0:
        return out
    out["value"] = float(a.mean() / b.mean())
    if a.size < 3:  # too few episodes for an interval
        return out

    def stat(x: np.ndarray, y: np.ndarray, axis: int = -1) -> np.ndarray:
        return np.mean(x, axis=axis) / np.mean(y, axis=axis)

    res = stats.bootstrap((a, b), stat, paired=True, vectorized=True,
                          confidence_level=CONFIDENCE, n_resamples=RESAMPLES,
                          method="percentile", random_state=np.random.default_rng(BOOT_SEED))
    lo, hi = res.confidence_interval
    out["low"], out["high"] = float(lo), float(hi)
    return out


def separated(a: dict[str, Any], b: dict[str, Any]) -> int:
    """+1 if interval ``a`` lies entirely above ``b``, -1 if below, 0 if they overlap."""
    if not all(math.isfinite(v) for v in (a["low"], a["high"], b["low"], b["high"])):
        return 0
    if a["low"] > b["high"]:
        return 1
    if a["high"] < b["low"]:
        return -1
    return 0


def fmt_ci(d: dict[str, Any], key: str = "mean", digits: int = 2) -> str:
    v = d.get(key, math.nan)
    if not math.isfinite(v):
        return "n/a"
    if not (math.isfinite(d["low"]) and math.isfinite(d["high"])):
        return f"{v:+.{digits}f} [no interval: n = {d['n']}]"
    return f"{v:+.{digits}f} [{d['low']:+.{digits}f}, {d['high']:+.{digits}f}]"
