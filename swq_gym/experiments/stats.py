"""Confidence intervals over episodes (scipy.stats.bootstrap, BCa, 95 %, seeded), and the rule
for claims: one attacker is called stronger than another only where their intervals separate.

Damage of an episode: ``log(||x(t_K)|| / ||x(t_0)||)`` (the env's ``growth`` return). The
*excess* damage of an attacker on a seed is its damage minus the attack-free damage on the same
seed; the **fraction of the search attacker's damage** is the ratio of the mean excess damages
(``none`` is 0, the search attacker, the yardstick of :mod:`swq_gym.adversary.yardstick`, 1),
with a paired bootstrap interval over seeds.

What the data can carry (issue 26):

* no interval from fewer than :data:`MIN_DISTINCT` distinct values (the bootstrap of three
  identical episodes is a zero-width interval that would "separate" from anything): the
  interval is NaN and ``reason`` says "not enough episodes" (or "not enough distinct values");
* :func:`separated` claims nothing from a missing or zero-width interval, and two equal means
  are a tie;
* :func:`strongest` names the strongest of several only where its interval separates from the
  runner-up's, else it reports the tie;
* shares (stable runs, saturated runs) carry a binomial interval (:func:`share_ci`, Wilson's,
  scipy.stats.binomtest);
* :func:`identical_groups` finds attackers whose per-seed values are identical (the same
  schedule played), to be flagged as such.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from scipy import stats

CONFIDENCE = 0.95
RESAMPLES = 2000
#: Seed of the bootstrap's generator (intervals are reproducible).
BOOT_SEED = 12345
#: The fewest distinct values an interval is computed from.
MIN_DISTINCT = 3
NOT_ENOUGH = "not enough episodes"


def _too_few(a: np.ndarray) -> str:
    """Why no interval can be drawn from ``a`` ("" if one can)."""
    if a.size < MIN_DISTINCT:
        return f"{NOT_ENOUGH} (n = {a.size} < {MIN_DISTINCT})"
    if np.unique(a).size < MIN_DISTINCT:
        return (f"{NOT_ENOUGH}: {np.unique(a).size} distinct value(s) in {a.size} episodes "
                f"(< {MIN_DISTINCT})")
    return ""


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
    why = _too_few(a)
    if why:  # the interval stays NaN: no claim can be made from it
        out["reason"] = why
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
    pairs = np.unique(np.stack([a, b], axis=1), axis=0)
    why = _too_few(a) if a.size < MIN_DISTINCT else (
        "" if pairs.shape[0] >= MIN_DISTINCT else
        f"{NOT_ENOUGH}: {pairs.shape[0]} distinct pair(s) in {a.size} episodes")
    if why:
        out["reason"] = why
        return out

    def stat(x: np.ndarray, y: np.ndarray, axis: int = -1) -> np.ndarray:
        return np.mean(x, axis=axis) / np.mean(y, axis=axis)

    res = stats.bootstrap((a, b), stat, paired=True, vectorized=True,
                          confidence_level=CONFIDENCE, n_resamples=RESAMPLES,
                          method="percentile", random_state=np.random.default_rng(BOOT_SEED))
    lo, hi = res.confidence_interval
    out["low"], out["high"] = float(lo), float(hi)
    return out


def _width_ok(d: dict[str, Any]) -> bool:
    """A real interval: finite ends and a positive width (a point, such as the constant 0 a
    paired difference is compared with, is given as ``{"low": c, "high": c, "point": True}``)."""
    if not all(math.isfinite(d.get(k, math.nan)) for k in ("low", "high")):
        return False
    return d["high"] > d["low"] or bool(d.get("point"))


def point(c: float = 0.0) -> dict[str, Any]:
    """A constant to compare an interval with (:func:`separated`)."""
    return {"low": c, "high": c, "mean": c, "point": True}


def separated(a: dict[str, Any], b: dict[str, Any]) -> int:
    """+1 if interval ``a`` lies entirely above ``b``, -1 if below, 0 if they overlap, if
    either is missing or of zero width (not an interval: :data:`NOT_ENOUGH`), or if the means
    are equal (a tie)."""
    if not (_width_ok(a) and _width_ok(b)):
        return 0
    if "mean" in a and "mean" in b and a["mean"] == b["mean"]:
        return 0
    if a["low"] > b["high"]:
        return 1
    if a["high"] < b["low"]:
        return -1
    return 0


def fmt_ci(d: dict[str, Any], key: str = "mean", digits: int = 2) -> str:
    """``+v [+low, +high]``; a missing end (NaN, or None as a JSON file stores NaN) is "not
    enough episodes"."""
    def num(x: Any) -> float:
        return math.nan if x is None else float(x)

    v, lo, hi = num(d.get(key)), num(d.get("low")), num(d.get("high"))
    if not math.isfinite(v):
        return "n/a"
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return f"{v:+.{digits}f} [{NOT_ENOUGH}]"
    return f"{v:+.{digits}f} [{lo:+.{digits}f}, {hi:+.{digits}f}]"


def share_ci(k: int, n: int) -> dict[str, Any]:
    """The share ``k / n`` and its 95 % Wilson interval (scipy.stats.binomtest); NaN for
    ``n = 0``."""
    out: dict[str, Any] = {"share": math.nan, "low": math.nan, "high": math.nan, "k": int(k),
                           "n": int(n), "confidence": CONFIDENCE}
    if n <= 0:
        out["reason"] = f"{NOT_ENOUGH} (n = 0)"
        return out
    ci = stats.binomtest(int(k), int(n)).proportion_ci(confidence_level=CONFIDENCE,
                                                       method="wilson")
    out.update(share=k / n, low=float(ci.low), high=float(ci.high))
    return out


def fmt_share(d: dict[str, Any]) -> str:
    if not math.isfinite(d.get("share", math.nan)):
        return "n/a"
    return f"{d['share']:.0%} [{d['low']:.0%}, {d['high']:.0%}] ({d['k']}/{d['n']})"


def strongest(cis: dict[str, dict[str, Any]], key: str = "mean",
              higher: bool = True) -> dict[str, Any]:
    """The best of several intervals (the largest ``key`` if ``higher``): named only where its
    interval separates from the runner-up's. Returns ``{"name": best or None, "runner_up":
    ..., "tied": [names not separated from the best], "text": ...}``."""
    vals = {n: d.get(key, math.nan) for n, d in cis.items()}
    ok = [n for n in cis if math.isfinite(vals[n])]
    if not ok:
        return {"name": None, "runner_up": None, "tied": [], "text": "no finite value"}
    order = sorted(ok, key=lambda n: -vals[n] if higher else vals[n])
    best = order[0]
    if len(order) == 1:
        return {"name": best, "runner_up": None, "tied": [], "text": best}
    sign = 1 if higher else -1
    tied = [n for n in order[1:] if separated(cis[best], cis[n]) != sign]
    if not tied:
        return {"name": best, "runner_up": order[1], "tied": [],
                "text": f"{best} (separated from the runner-up {order[1]})"}
    exact = [n for n in tied if vals[n] == vals[best]]
    how = "an exact tie" if exact and len(exact) == len(tied) else "intervals overlap"
    return {"name": None, "runner_up": order[1], "tied": [best, *tied],
            "text": f"no single strongest: {', '.join([best, *tied])} ({how})"}


def identical_groups(per_seed: Mapping[str, Sequence[Any]]) -> list[list[str]]:
    """Groups (of two or more) of names whose per-seed values are identical, in order."""
    groups: dict[tuple[Any, ...], list[str]] = {}
    for n, v in per_seed.items():
        groups.setdefault(tuple(float(x) for x in v), []).append(n)
    return [g for g in groups.values() if len(g) > 1]
