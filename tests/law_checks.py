"""What the law tests share (tests/test_laws_once.py, tests/test_s1_laws.py,
tests/test_budget_laws.py): a law called from compiled code, as the kernels call it."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

from numba import njit

from swq_gym import elementwise

elementwise.compiled_forms()  # the helpers' numba forms, as the kernels have them


@functools.cache
def compiled(fn: Callable[..., Any]) -> Any:
    """An njit wrapper that calls the law ``fn`` from compiled code, as the kernels do; one per
    law, so a property test's examples compile it once (each signature once)."""
    ns = {"fn": fn}
    args = ", ".join(f"a{i}" for i in range(fn.__code__.co_argcount))
    exec(f"def call({args}):\n    return fn({args})", ns)
    return njit(ns["call"])
