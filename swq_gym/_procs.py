"""Child processes that do not outlive their parent (issue 27).

A worker process started by swq-gym (a sweep's pool workers, the local Ray workers, a training
run's subprocess envs) calls :func:`die_with_parent` first: on Linux the kernel then sends it
SIGKILL when the process that started it dies, however it dies (SIGKILL included:
``prctl(PR_SET_PDEATHSIG, SIGKILL)``), and it exits at once if that parent already died before
the call (the race the prctl alone leaves open). Elsewhere it does nothing (no such call).
"""

from __future__ import annotations

import os
import signal
import sys
from typing import Any

#: ``PR_SET_PDEATHSIG`` of ``<linux/prctl.h>``.
PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int | None = None) -> bool:
    """Have this process killed (SIGKILL) when its parent dies; exit now if ``parent_pid``
    (default: the parent at the call) is no longer the parent. Returns False where the
    platform has no such mechanism (not Linux), True once armed."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
        err = ctypes.get_errno()
        raise OSError(err, f"prctl(PR_SET_PDEATHSIG) failed: {os.strerror(err)}")
    expected = os.getppid() if parent_pid is None else parent_pid
    if os.getppid() != expected:  # the parent died before the prctl: we were reparented
        os._exit(1)
    return True


def process_pool(workers: int) -> Any:
    """A ``ProcessPoolExecutor`` of ``workers`` processes that each :func:`die_with_parent`
    (this process) first: a pool never outlives the command that started it, even killed by
    SIGKILL. Start it from the main thread (the kernel's parent-death signal follows the
    thread that forked the worker)."""
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(max_workers=workers, initializer=die_with_parent,
                               initargs=(os.getpid(),))
