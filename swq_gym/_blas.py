"""The BLAS and OpenMP thread limit of swq-gym's own entry points (issue 27).

The package's linear algebra is on matrices of a few rows (2x2 to 6x6 flows, 64x64 policy
layers): a BLAS or OpenMP library that starts one thread per core for them only loses time, and
on a machine where another job holds a core it loses a factor of ten or more (each call waits
for a thread that does not run). So every entry point (the ``swq-gym`` command, the
construction of an env, :func:`swq_gym.simulate`) calls :func:`limit_blas_threads`, which
limits the thread pools of the BLAS and OpenMP libraries loaded in the process (numpy's
OpenBLAS, torch's OpenMP, ...) through threadpoolctl.

The limit is :data:`DEFAULT_THREADS` unless the user says otherwise, in this order:

* :func:`set_blas_threads` (``swq_gym.set_blas_threads(4)``; ``None``: leave the libraries'
  own thread counts alone, and put back the counts swq-gym changed);
* the environment variable ``SWQ_GYM_BLAS_THREADS`` (a positive integer, or ``0`` / ``none``:
  leave the threads alone).

Applying the limit is idempotent and costs a dictionary look-up when no module was imported
since the last call (a new module may have loaded a new library, whose pool is then limited
too).
"""

from __future__ import annotations

import os
import sys
from typing import Any

from .errors import OptionError

#: The thread limit when neither :func:`set_blas_threads` nor ``SWQ_GYM_BLAS_THREADS`` says
#: otherwise: one thread, the fastest for small matrices on a busy machine and a quiet one.
DEFAULT_THREADS = 1
#: The environment variable that overrides :data:`DEFAULT_THREADS`.
ENV_VAR = "SWQ_GYM_BLAS_THREADS"
#: The values of ``SWQ_GYM_BLAS_THREADS`` that mean "leave the threads alone".
OFF_VALUES = ("0", "none")

_UNSET: Any = object()
#: The user's :func:`set_blas_threads` choice (``_UNSET``: none made).
_user: Any = _UNSET
#: What the last application did: (pid, limit, number of modules then imported).
_applied: tuple[int, int | None, int] | None = None
#: The thread count of each library (by file) before swq-gym first limited it.
_original: dict[str, int] = {}


def _check(value: Any, what: str) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise OptionError(f"{what} must be a positive integer or None (leave the threads "
                          f"alone), got {value!r}")
    return int(value)


def blas_thread_limit() -> int | None:
    """The limit in force: :func:`set_blas_threads`'s, else ``SWQ_GYM_BLAS_THREADS``'s, else
    :data:`DEFAULT_THREADS` (``None``: leave the threads alone). A bad variable is an
    ``OptionError`` naming it."""
    if _user is not _UNSET:
        return _user  # type: ignore[no-any-return]
    raw = os.environ.get(ENV_VAR)
    if raw is None or raw.strip() == "":
        return DEFAULT_THREADS
    if raw.strip().lower() in OFF_VALUES:
        return None
    try:
        n = int(raw)
    except ValueError:
        n = 0
    if n < 1:
        raise OptionError(f"{ENV_VAR} must be a positive integer, or 0 / none to leave the "
                          f"BLAS and OpenMP threads alone, got {raw!r}")
    return n


def limit_blas_threads() -> int | None:
    """Apply :func:`blas_thread_limit` to every BLAS and OpenMP library loaded now; returns the
    limit (``None``: the threads are left alone). Idempotent: a second call in the same process
    with the same limit and no module imported since does nothing."""
    global _applied
    limit = blas_thread_limit()
    key = (os.getpid(), limit, len(sys.modules))
    if _applied == key:
        return limit
    from threadpoolctl import ThreadpoolController

    libs = ThreadpoolController().lib_controllers
    for lib in libs:
        _original.setdefault(lib.filepath, lib.num_threads)
    for lib in libs:
        n = _original[lib.filepath] if limit is None else limit
        if lib.num_threads != n:
            lib.set_num_threads(n)
    _applied = (os.getpid(), limit, len(sys.modules))  # threadpoolctl's modules included
    return limit


def set_blas_threads(threads: int | None) -> None:
    """Set the BLAS/OpenMP thread limit of swq-gym's entry points, in this process, now and at
    every later entry (overriding ``SWQ_GYM_BLAS_THREADS``): a positive integer, or ``None`` to
    leave the libraries' own thread counts alone (those swq-gym already changed are put back).

    >>> import swq_gym
    >>> swq_gym.set_blas_threads(None)  # e.g. before a large-matrix job of your own
    """
    global _user
    _user = _check(threads, "set_blas_threads(threads)")
    limit_blas_threads()
