"""The few operations a law needs to be written once for one row and for ``B`` rows.

A law (:mod:`swq_gym.strategies`, :mod:`swq_gym.quantizer`) is a function of numbers that returns numbers (docs/architecture.md,
"Laws once, engines many"). Written with these helpers, the same function runs on Python
numbers (the reference :class:`~swq_gym.loop.ClosedLoop`, one row) and elementwise on numpy
arrays over rows (:class:`~swq_gym.engines.batch.BatchLoop`): the arithmetic is the same IEEE
operations in the same order either way, so a row of the batch is bit for bit the scalar law.

``Elementwise`` marks such an argument or result: a Python ``int``/``float``/``bool`` or a numpy
array over rows (all array arguments of one call share a shape).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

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


def floor(v: Elementwise) -> Elementwise:
    """``math.floor(v)``: an int for one row, a float array (``np.floor``) for rows, a float
    compiled (``np.floor``); the same integer value every way."""
    if isinstance(v, np.ndarray):
        return np.floor(v)
    return math.floor(v)


def clip(v: Elementwise, low: Elementwise, high: Elementwise) -> Elementwise:
    """``min(max(v, low), high)`` (``np.minimum(np.maximum(v, low), high)`` for arrays; NaN
    stays NaN every way)."""
    if isinstance(v, np.ndarray) or isinstance(low, np.ndarray):
        return np.minimum(np.maximum(v, low), high)
    return min(max(v, low), high)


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


def at_most(v: Elementwise, high: Elementwise) -> Elementwise:
    """``min(v, high)`` for integers."""
    if isinstance(v, np.ndarray) or isinstance(high, np.ndarray):
        return np.minimum(v, high)
    return min(v, high)


def ring_read(ring: Any, j: Elementwise, col: Elementwise, before: float) -> Elementwise:
    """The entry of instant ``j`` in column ``col`` of ``ring``, an (H, columns) array whose
    slot ``j % H`` holds instant ``j``; ``before`` for ``j < 0`` (an instant before the start).
    Per row when ``j`` and ``col`` are integer arrays."""
    H = ring.shape[0]
    if isinstance(j, np.ndarray):
        return np.where(j >= 0, ring[j % H, col], before)
    return ring[j % H, col] if j >= 0 else before


def ring_write(ring: Any, j: Elementwise, col: Elementwise, value: Elementwise,
               where: Elementwise) -> None:
    """Write ``value`` as instant ``j``'s entry in column ``col`` of ``ring`` (slot ``j % H``)
    where ``where`` holds (per row for arrays)."""
    H = ring.shape[0]
    if isinstance(j, np.ndarray):
        w = np.broadcast_to(np.asarray(where, dtype=bool), j.shape)
        ring[j[w] % H, np.broadcast_to(col, j.shape)[w]] = \
            np.broadcast_to(value, j.shape)[w]
    elif where:
        ring[j % H, col] = value


def apply_map(maps: Any, index: Elementwise, src: Any, dst: Any, where: Elementwise) -> None:
    """``dst = maps[index] @ src`` where ``where`` holds (else ``dst = src``): a matrix of a
    stacked table ``maps`` (P, r, r) applied to a vector. One row: ``src`` and ``dst`` are (r,)
    and ``@`` is the scalar core's BLAS call; rows: they are (r, R), ``index`` and ``where``
    (R,), one BLAS call per row (``np.matmul`` over the stack: bit for bit the one-row call).
    Compiled, ``maps`` is the kernels' transposed table (``maps[index, v, u] = M[u, v]``,
    :func:`swq_gym.engines.kernels.s1_tables`), each output summed over ``v = 0, 1, ...`` in
    order; ``src`` and ``dst`` must not overlap there."""
    if src.ndim == 1:
        if where:
            dst[:] = maps[index] @ src
        elif dst is not src:
            dst[:] = src
        return
    y = np.matmul(maps[index], np.ascontiguousarray(src.T)[:, :, None])[:, :, 0].T
    dst[:] = np.where(where, y, src)


def copy_where(src: Any, dst: Any, where: Elementwise) -> None:
    """``dst = src`` where ``where`` holds (per row, the last axis, for arrays over rows)."""
    if src.ndim == 1 and not isinstance(where, np.ndarray):
        if where:
            dst[:] = src
        return
    np.copyto(dst, src, where=where)


def stack_twice(v: Any, dst: Any) -> None:
    """``dst = [v; v]`` (``v`` (n,) or (n, R), ``dst`` (2n,) or (2n, R))."""
    n = v.shape[0]
    dst[:n] = v
    dst[n:] = v


def most(n: Elementwise) -> int:
    """The largest count of a per-row count (itself for one row): how many times a masked
    loop runs."""
    if isinstance(n, np.ndarray):
        return int(n.max()) if n.size else 0
    return int(n)


#: Every function marked :func:`law`, in definition order.
LAWS: list[Any] = []

_L = TypeVar("_L", bound=Callable[..., Any])


def law(fn: _L) -> _L:
    """Mark ``fn`` as a law written with these helpers: it stays the plain Python function
    (the reference and batched engines call it), and :func:`compiled_forms` makes it callable
    from numba-compiled code too (the fused kernels inline it). Its file must be in
    :data:`swq_gym._numba_cache.KERNEL_SOURCES`, so that a change to it recompiles the kernels
    (:func:`compiled_forms` checks); a law of a plug-in (a file outside the package) stays
    plain Python (:func:`is_package_law`)."""
    LAWS.append(fn)
    if _COMPILED_FORMS:  # defined after compiled_forms ran: register it at once
        _register(fn)
    return fn


def _register(fn: Any) -> None:
    from ._numba_cache import register_laws

    if not is_package_law(fn):
        return  # a plug-in's law: the compiled kernels do not call it (docs/plugins.md)
    register_laws((fn,))


def is_package_law(fn: Any) -> bool:
    """Whether ``fn`` is defined in the swq_gym package (a plug-in's laws are not: the
    reference engine calls them as plain Python, and the compiled kernels, written for the
    built-in strategies, do not call them)."""
    pkg = os.path.dirname(os.path.realpath(__file__))  # this file lies in swq_gym/ itself
    return os.path.realpath(fn.__code__.co_filename).startswith(pkg + os.sep)


def compiled_forms() -> None:
    """Give :func:`select`, :func:`negate`, :func:`lookup`, :func:`floor_int`, :func:`floor`,
    :func:`clip`, :func:`apply_map`, :func:`copy_where`, :func:`stack_twice`, :func:`at_least`,
    :func:`at_most`, :func:`ring_read`, :func:`ring_write` and :func:`most` numba forms (their one-row branch) and make every :func:`law` callable
    from compiled code (numba's ``register_jitable``; LLVM inlines these small functions), so that the
    fused kernels call the laws themselves (:mod:`swq_gym.engines.kernels` calls this at import, before
    it compiles anything; idempotent). The reference and the batched engine never import numba
    through here."""
    global _COMPILED_FORMS
    if _COMPILED_FORMS:
        return
    from numba.extending import overload

    @overload(select)
    def _select(cond: Any, if_true: Any, if_false: Any) -> Any:
        def impl(cond: Any, if_true: Any, if_false: Any) -> Any:  # pragma: no cover - compiled
            if cond:
                return if_true
            return if_false
        return impl

    @overload(negate)
    def _negate(b: Any) -> Any:
        def impl(b: Any) -> Any:  # pragma: no cover - compiled
            return not b
        return impl

    @overload(lookup)
    def _lookup(table: Any, index: Any) -> Any:
        def impl(table: Any, index: Any) -> Any:  # pragma: no cover - compiled
            return table[index]
        return impl

    @overload(floor_int)
    def _floor_int(v: Any) -> Any:
        def impl(v: Any) -> Any:  # pragma: no cover - compiled
            return math.floor(v)
        return impl

    @overload(floor)
    def _floor(v: Any) -> Any:
        def impl(v: Any) -> Any:  # pragma: no cover - compiled
            return np.floor(v)
        return impl

    @overload(clip)
    def _clip(v: Any, low: Any, high: Any) -> Any:
        def impl(v: Any, low: Any, high: Any) -> Any:  # pragma: no cover - compiled
            return min(max(v, low), high)
        return impl

    @overload(at_least)
    def _at_least(v: Any, low: Any) -> Any:
        def impl(v: Any, low: Any) -> Any:  # pragma: no cover - compiled
            return max(v, low)
        return impl

    @overload(at_most)
    def _at_most(v: Any, high: Any) -> Any:
        def impl(v: Any, high: Any) -> Any:  # pragma: no cover - compiled
            return min(v, high)
        return impl

    @overload(ring_read)
    def _ring_read(ring: Any, j: Any, col: Any, before: Any) -> Any:
        def impl(ring: Any, j: Any, col: Any, before: Any) -> Any:  # pragma: no cover
            return ring[j % ring.shape[0], col] if j >= 0 else before
        return impl

    @overload(ring_write)
    def _ring_write(ring: Any, j: Any, col: Any, value: Any, where: Any) -> Any:
        def impl(ring: Any, j: Any, col: Any, value: Any,
                 where: Any) -> None:  # pragma: no cover - compiled
            if where:
                ring[j % ring.shape[0], col] = value
        return impl

    @overload(apply_map)
    def _apply_map(maps: Any, index: Any, src: Any, dst: Any, where: Any) -> Any:
        def impl(maps: Any, index: Any, src: Any, dst: Any,
                 where: Any) -> None:  # pragma: no cover - compiled
            size = src.shape[0]
            if where:
                for u in range(size):
                    acc = 0.0
                    for v in range(size):
                        acc += maps[index, v, u] * src[v]
                    dst[u] = acc
            else:
                for u in range(size):
                    dst[u] = src[u]
        return impl

    @overload(copy_where)
    def _copy_where(src: Any, dst: Any, where: Any) -> Any:
        def impl(src: Any, dst: Any, where: Any) -> None:  # pragma: no cover - compiled
            if where:
                for u in range(src.shape[0]):
                    dst[u] = src[u]
        return impl

    @overload(stack_twice)
    def _stack_twice(v: Any, dst: Any) -> Any:
        def impl(v: Any, dst: Any) -> None:  # pragma: no cover - compiled
            n = v.shape[0]
            for u in range(n):
                dst[u] = v[u]
                dst[n + u] = v[u]
        return impl

    @overload(most)
    def _most(n: Any) -> Any:
        def impl(n: Any) -> Any:  # pragma: no cover - compiled
            return int(n)
        return impl

    for fn in LAWS:
        _register(fn)
    _COMPILED_FORMS = True


_COMPILED_FORMS = False

__all__ = ["LAWS", "Elementwise", "apply_map", "at_least", "at_most", "clip", "compiled_forms",
           "copy_where", "floor", "floor_int", "is_package_law", "law", "lookup", "most",
           "negate", "ring_read", "ring_write", "select", "stack_twice"]
