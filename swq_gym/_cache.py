"""Per-system caches of derived matrices (computed once in a factory, docs/architecture.md style 2)."""

from __future__ import annotations

from collections.abc import Callable, Hashable
from typing import Any, TypeVar

T = TypeVar("T")
_CACHE: dict[tuple[int, Hashable], tuple[Any, Any]] = {}
_MAX = 256


def per_system(system: Any, key: Hashable, factory: Callable[[], T]) -> T:
    """``factory()`` cached per (system object, key). Systems are frozen, so identity is safe."""
    hit = _CACHE.get((id(system), key))
    if hit is not None and hit[0] is system:
        return hit[1]  # type: ignore[no-any-return]
    if len(_CACHE) >= _MAX:
        _CACHE.clear()
    value = factory()
    _CACHE[(id(system), key)] = (system, value)
    return value
