"""numba's on-disk cache, made safe for compiled code spread over several files.

numba stamps a cached function with the modification time and size of *its own* source file
only. A kernel that inlines or calls a compiled function from another file therefore keeps a
stale copy of it when only that other file changes: the cache still looks fresh. This is why all
compiled code of swq-gym used to live in one file (issue 16).

:class:`SourceSet` fixes it at the root: the stamp of every function compiled from one of its
files is a digest of the *contents* of all of them, so a change to any file of the set makes
every cached kernel of the set stale, and numba recompiles it (and overwrites the stale entry).
The cache stays where numba puts it (``NUMBA_CACHE_DIR`` if set, else the file's
``__pycache__``, or the user-wide cache directory when that is not writable). :data:`KERNEL_SOURCES` is the package's set; a kernel
compiled from a file outside it is refused (``swq_gym.engines.kernels.kernel``), so no file can be
forgotten.

This plugs into numba's cache locators (``CacheImpl._locator_classes``, the mechanism numba's
own locators use). If a numba version lacks that hook, :meth:`SourceSet.cache_ok` is False and
the kernels compile without a disk cache: slower to start, never stale.
"""

from __future__ import annotations

import hashlib
import os
import warnings
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar

_PACKAGE = Path(__file__).resolve().parent


class SourceSet:
    """A set of source files whose compiled functions share one cache stamp (the sha256 of the
    files' contents, read once per process: the files of a running process do not change)."""

    def __init__(self, files: Iterable[str | Path]) -> None:
        self.files = tuple(sorted({os.path.realpath(str(f)) for f in files}))
        missing = [f for f in self.files if not os.path.isfile(f)]
        if missing:
            raise FileNotFoundError(f"SourceSet: no such source file(s): {missing}")
        self._stamp: str | None = None
        self.cache_ok = _install(self)

    def __contains__(self, path: object) -> bool:
        return isinstance(path, (str, Path)) and os.path.realpath(str(path)) in self.files

    @property
    def stamp(self) -> str:
        """sha256 over the (name, contents) of every file of the set."""
        if self._stamp is None:
            h = hashlib.sha256()
            for f in self.files:
                h.update(os.path.basename(f).encode())
                h.update(b"\0")
                h.update(Path(f).read_bytes())
                h.update(b"\0")
            self._stamp = h.hexdigest()
        return self._stamp

    def check(self, func: Any) -> None:
        """Raise if ``func`` is not defined in a file of the set (its cache would go stale)."""
        path = func.__code__.co_filename
        if path not in self:
            raise RuntimeError(
                f"compiled function {func.__qualname__} is defined in {path}, which is not in "
                f"its SourceSet ({[os.path.basename(f) for f in self.files]}); add the file "
                "to the set (swq_gym._numba_cache.KERNEL_SOURCES for the package's kernels) "
                "so that a change to it invalidates the cache")


#: Every SourceSet made in this process, most recent first (the locators consult them).
_SETS: list[SourceSet] = []


def _install(sset: SourceSet) -> bool:
    """Put the SourceSet-aware locators first in numba's list (once); False if this numba has
    no such hook."""
    try:
        from numba.core import caching
    except ImportError:  # pragma: no cover - numba is a dependency
        return False
    impl = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl", None)
    bases = [getattr(caching, name, None) or getattr(caching, "_" + name, None)
             for name in ("UserProvidedCacheLocator", "InTreeCacheLocator",
                          "UserWideCacheLocator")]  # numba's order: NUMBA_CACHE_DIR first
    classes = getattr(impl, "_locator_classes", None)
    if impl is None or None in bases or not isinstance(classes, list):
        warnings.warn("swq-gym: this numba version has no cache-locator hook; compiled "
                      "kernels are not cached on disk (they compile at every start)",
                      RuntimeWarning, stacklevel=3)
        return False
    _SETS.insert(0, sset)
    if not any(getattr(c, "_swq_gym", False) for c in classes):
        classes[0:0] = [_locator(b) for b in bases if b is not None]
    return True


def _locator(base: type) -> type:
    """``base`` (a numba locator) restricted to the files of a SourceSet, stamped by it."""

    class SourceSetLocator(base):  # type: ignore[misc, valid-type]
        _swq_gym = True

        @classmethod
        def from_function(cls, py_func: Any, py_file: str) -> Any:
            sset = next((s for s in _SETS if py_file in s), None)
            if sset is None:
                return None  # not ours: numba's own locators handle it
            self = super().from_function(py_func, py_file)
            if self is not None:
                self._swq_gym_set = sset
            return self

        def get_source_stamp(self) -> str:
            return str(self._swq_gym_set.stamp)

    SourceSetLocator.__name__ = SourceSetLocator.__qualname__ = f"SourceSet{base.__name__}"
    return SourceSetLocator


#: The package's compiled sources: every file with an ``@kernel`` function, and every file such
#: a function's code depends on. Add a file here when it gets compiled code.
KERNEL_SOURCES = SourceSet([
    # the kernels, by what they hold (engines/kernels.py gathers their names)
    _PACKAGE / "engines" / "kernels.py", _PACKAGE / "engines" / "layout.py",
    _PACKAGE / "engines" / "kernel_flows.py", _PACKAGE / "engines" / "periods.py",
    _PACKAGE / "engines" / "env_steps.py", _PACKAGE / "engines" / "slot_call.py",
    _PACKAGE / "features.py", _PACKAGE / "rules.py",
    _PACKAGE / "budget_laws.py",
    # the laws the kernels compile (written once, also run by the reference and batched engines)
    _PACKAGE / "strategies" / "s1.py", _PACKAGE / "strategies" / "origin.py",
    _PACKAGE / "strategies" / "s2.py", _PACKAGE / "strategies" / "s3.py",
    _PACKAGE / "strategies" / "s4.py",
    _PACKAGE / "strategies" / "base.py", _PACKAGE / "elementwise.py", _PACKAGE / "quantizer.py",
])


#: numba options of every kernel: cached on disk, IEEE division (inf and NaN, as numpy does,
#: never ZeroDivisionError), and no reference counting: the kernels allocate nothing, and
#: NRT's incref/decref calls on the array arguments took half of the step's time.
#: They release the GIL, so the fused engine can step disjoint row ranges from several threads.
KERNEL_OPTIONS: dict[str, Any] = {"cache": True, "error_model": "numpy", "_nrt": False,
                                  "nogil": True}

_F = TypeVar("_F", bound=Callable[..., Any])


def kernel(fn: _F | None = None, *, inline: bool = False) -> Any:
    """``@kernel`` / ``@kernel(inline=True)``: compile with :data:`KERNEL_OPTIONS` (``inline``:
    numba inlines the function into its callers; called from Python it runs compiled too). The
    function's file must be in :data:`KERNEL_SOURCES` (else its cache could go stale): an
    error names it."""
    from numba import njit

    opts = dict(KERNEL_OPTIONS, inline="always") if inline else dict(KERNEL_OPTIONS)
    if not KERNEL_SOURCES.cache_ok:
        opts["cache"] = False

    def wrap(f: _F) -> _F:
        KERNEL_SOURCES.check(f)
        return njit(**opts)(f)  # type: ignore[no-any-return]

    return wrap(fn) if fn is not None else wrap


def rows(signature: str) -> Callable[[Callable[..., Any]], Any]:
    """A numpy ufunc compiled from a scalar kernel's Python function (numba's ``vectorize``,
    cached like the kernels): the numpy engine's form of a law written once for one row. It is
    called with numpy's floating-point warnings off: the compiled loop may evaluate both sides
    of a branch (``log`` of an input the branch replaces), which sets the "invalid" flag
    without changing any result."""
    import functools

    import numpy as np
    from numba import vectorize

    def wrap(k: Any) -> Any:
        f = getattr(k, "py_func", k)
        KERNEL_SOURCES.check(f)
        uf = vectorize([signature], cache=KERNEL_SOURCES.cache_ok)(f)

        @functools.wraps(f)
        def call(*args: Any) -> Any:
            with np.errstate(all="ignore"):
                return uf(*args)

        call.ufunc = uf  # type: ignore[attr-defined]
        return call

    return wrap


#: The plain functions :func:`register_laws` has made callable from compiled code.
_REGISTERED: set[Callable[..., Any]] = set()


def register_laws(fns: Iterable[Callable[..., Any]]) -> None:
    """Make plain Python functions of numbers (laws written once, run by numpy over rows)
    callable from compiled code: numba's ``register_jitable``, once each (LLVM inlines them
    into the kernels). Their files must be in :data:`KERNEL_SOURCES`, so that a change to one
    recompiles the kernels (checked)."""
    from numba.extending import register_jitable

    for fn in fns:
        if fn in _REGISTERED:
            continue
        KERNEL_SOURCES.check(fn)
        register_jitable(fn)
        _REGISTERED.add(fn)


#: The kernel groups whose first call (a compile or a cache load) this process has made.
COMPILED: set[str] = set()


@contextmanager
def compile_notice(what: str, after: float = 1.5) -> Iterator[None]:
    """Around the first call of ``what``'s kernels in a process: if it takes longer than
    ``after`` seconds (numba compiling, not loading its cache), print one line saying so."""
    if what in COMPILED:
        yield
        return
    import sys
    import threading

    def say() -> None:
        print(f"swq-gym: compiling the {what} kernels with numba (first use on this machine, "
              "up to a minute; cached in the package's __pycache__ folders afterwards)...", file=sys.stderr,
              flush=True)

    timer = threading.Timer(after, say)
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()
        COMPILED.add(what)
