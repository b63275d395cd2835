"""The few operations a law needs to be written once for one row and for ``B`` rows.

A law in :mod:`swq_gym.strategies` is a function of numbers that returns numbers (DESIGN.md,
"Laws once, engines many"). Written with these helpers, the same function runs on Python
numbers (the reference :class:`~swq_gym.loop.ClosedLoop`, one row) and elementwise on numpy
arrays over rows (:class:`~swq_gym.batch.BatchLoop`): the arithmetic is the same IEEE
operations in the same order either way, so a row of the batch is bit for bit the scalar law.

``Elementwise`` marks such an argument or result: a Python ``int``/``float``/``bool`` or a numpy
array over rows (all array arguments of one call share a shape).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

#: A Python number (one row) or a numpy array over rows.
Elementwise = Any


def select(cond: Elementwise, if_true: Elementwise, if_false: Elementwise) -> Elementwise:
    """``if_true if cond else if_false``; ``np.where`` when ``cond`` is an array. Both values
    are computed by the caller (a law's branches are pure arithmetic)."""
    if isinstance(cond, np.ndarray):
        return np.where(cond, if_true, if_false)
    return if_true if cond else if_false


def lookup(table: Sequence[float], index: Elementwise) -> Elementwise:
    """``table[index]``, per row when ``index`` is an integer array."""
    if isinstance(index, np.ndarray):
        return np.asarray(table, dtype=np.float64)[index]
    return table[index]


def floor_int(v: Elementwise) -> Elementwise:
    """``math.floor(v)`` as an int (an int64 array for an array)."""
    if isinstance(v, np.ndarray):
        return np.floor(v).astype(np.int64)
    return math.floor(v)


def at_least(v: Elementwise, low: int) -> Elementwise:
    """``max(v, low)`` for integers."""
    if isinstance(v, np.ndarray):
        return np.maximum(v, low)
    return max(v, low)


def negate(b: Elementwise) -> Elementwise:
    """``not b`` for a truth value (``~b`` for a boolean array)."""
    if isinstance(b, np.ndarray):
        return ~b
    return not b


def most(n: Elementwise) -> int:
    """The largest count of a per-row count (itself for one row): how many times a masked
    loop runs."""
    if isinstance(n, np.ndarray):
        return int(n.max()) if n.size else 0
    return int(n)


__all__ = ["Elementwise", "at_least", "floor_int", "lookup", "most", "negate", "select"]
