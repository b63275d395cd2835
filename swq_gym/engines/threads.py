"""Rows stepped on several threads: how many threads step ``B`` rows (:func:`resolve_threads`),
the contiguous row ranges they take (:func:`row_ranges`) and the threaded run over them
(:func:`run_ranges`: this thread and a process-wide pool; the kernels release the GIL). Rows
are independent, so a trajectory never depends on the threads, bit for bit. Used by the
compiled engine (:class:`~swq_gym.engines.compiled.CompiledRows`) and the fused env shells
(:mod:`swq_gym.envs.fused`, :mod:`swq_gym.envs.fused_defender`)."""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ..errors import OptionError

#: ``threads="auto"`` gives each thread at least this many rows (below it one thread steps
#: them all: handing a range to a thread costs some tens of microseconds)
MIN_ROWS_PER_THREAD = 512
#: rows per range that a thread takes at a time (a few ranges per thread: a thread that the
#: machine runs late leaves its ranges to the others; a range costs a 2 us kernel call)
RANGE_ROWS = 256


def usable_cpus() -> int:
    """The CPUs this process may run on (``os.sched_getaffinity`` where it exists)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        return os.cpu_count() or 1


def resolve_threads(threads: int | str, batch: int) -> int:
    """How many threads step a fused engine of ``batch`` rows: ``"auto"`` (the usable CPUs, with
    at least :data:`MIN_ROWS_PER_THREAD` rows each, at least one thread) or a positive integer
    no larger than ``batch``."""
    if isinstance(threads, str):
        if threads != "auto":
            raise OptionError(f"threads must be 'auto' or a positive integer, got {threads!r}")
        return max(1, min(usable_cpus(), batch // MIN_ROWS_PER_THREAD))
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
        raise OptionError(f"threads must be 'auto' or a positive integer, got {threads!r}")
    if threads > batch:
        raise OptionError(f"threads={threads} is more than the {batch} rows to step; "
                          f"use threads <= num_envs or 'auto'")
    return int(threads)


_POOL: tuple[int, ThreadPoolExecutor] | None = None
_POOL_LOCK = threading.Lock()


def _pool(workers: int) -> ThreadPoolExecutor:
    """The process's shared pool of at least ``workers`` threads (a new one after a fork: the
    parent's threads do not exist in the child)."""
    global _POOL
    with _POOL_LOCK:
        pid = os.getpid()
        if _POOL is None or _POOL[0] != pid or _POOL[1]._max_workers < workers:
            _POOL = (pid, ThreadPoolExecutor(max_workers=workers,
                                             thread_name_prefix="swq-fused"))
        return _POOL[1]


def row_ranges(threads: int | str, batch: int) -> tuple[int, list[tuple[int, int]]]:
    """The threads that step ``batch`` rows (:func:`resolve_threads`) and the contiguous row
    ranges they take one at a time: one range for one thread, else at least one per thread and
    at most :data:`RANGE_ROWS` rows each."""
    n = resolve_threads(threads, batch)
    pieces = 1 if n == 1 else max(n, -(-batch // RANGE_ROWS))
    cuts = np.linspace(0, batch, pieces + 1).round().astype(np.int64).tolist()
    return n, list(zip(cuts[:-1], cuts[1:], strict=True))


def run_ranges(n_ranges: int, threads: int, step: Callable[[int, int], object]) -> None:
    """``step(r, t)`` for every range ``r``, taken one at a time by this thread and ``threads -
    1`` of the shared pool (``t``: the thread's scratch space; the kernels release the GIL).
    Returns once every range has stepped, without waiting for a pool thread that took none;
    the caller has checked the rows, so every range steps. A range's error is raised here."""
    work = _Shares(n_ranges, step)
    pool = _pool(threads - 1)
    for t in range(1, threads):
        pool.submit(work.run, t)
    work.run(0)
    work.wait()


class _Shares:
    """The ranges of one threaded step, handed out one at a time to whichever thread asks
    (:meth:`run`); :meth:`wait` returns once all have stepped and raises a thread's error."""

    def __init__(self, n: int, step: Callable[[int, int], object]) -> None:
        self.n, self.step = n, step
        self.taken = self.done = 0
        self.errors: list[BaseException] = []
        self.cond = threading.Condition()

    def run(self, t: int) -> None:
        """Step ranges on thread ``t`` (its scratch space) until none is left."""
        while True:
            with self.cond:
                r = self.taken
                if r >= self.n:
                    return
                self.taken += 1
            err: BaseException | None = None
            try:
                self.step(r, t)
            except BaseException as e:  # noqa: BLE001 - handed to wait()'s caller
                err = e
            with self.cond:
                if err is not None:
                    self.errors.append(err)
                self.done += 1
                if self.done == self.n:
                    self.cond.notify_all()

    def wait(self) -> None:
        with self.cond:
            self.cond.wait_for(lambda: self.done == self.n)
        if self.errors:
            raise self.errors[0]
