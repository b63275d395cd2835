"""Shared test configuration and helpers for the swq-gym core tests.

* BLAS threads are pinned to one before numpy is imported: on a busy 2-core machine OpenBLAS'
  spinning worker threads made ``s1_constants`` (thousands of 8x8 ``expm``) take 5-20 s instead
  of 0.25 s.
* One hypothesis profile: modest example counts, no deadline, derandomized so that every run
  explores the same examples (strict-xfail bug reports stay reproducible). Override with
  ``HYPOTHESIS_PROFILE=explore`` for a randomized, longer search. The default profile keeps no
  example database, so parallel workers share nothing; ``explore``'s directory database writes
  each example to its own file by an atomic rename, which is safe across processes.
* Under pytest-xdist (``make test`` runs ``-n auto``) the controller loads or compiles the numba
  kernels (``swq_gym.warm``) before the workers start, so that the workers only read numba's
  on-disk cache: its index is not safe when two processes save entries of one function at once
  (swq_gym/warm.py; docs/testing.md).
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from hypothesis import HealthCheck, settings  # noqa: E402

settings.register_profile(
    "swq",
    max_examples=30,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
settings.register_profile(
    "explore",
    max_examples=200,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "swq"))


def pytest_configure(config) -> None:  # type: ignore[no-untyped-def]
    """The controller of an xdist run warms the numba cache before its workers start."""
    if getattr(config.option, "numprocesses", None) and not hasattr(config, "workerinput"):
        from swq_gym.warm import warm

        warm(verbose=False)
