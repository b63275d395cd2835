"""Warm numba's on-disk cache of the compiled kernels (``python -m swq_gym.warm``; ``make venv``
runs it after installing), so that a fresh install's first env step loads compiled code instead
of compiling it (issue "One law, every engine", item 5: first env step <= 10 s).

It steps an attacker and a defender id on their default engine (the fused kernels, one for
every strategy), scalar via ``gym.make`` and vectorised, once each, and the compiled engine
(:class:`~swq_gym.engines.compiled.CompiledRows`) one step, and compiles every built-in
strategy's range laws for their slots (:mod:`swq_gym.engines.law_slots`); numba writes what it compiles into
``swq_gym/__pycache__`` (or ``NUMBA_CACHE_DIR``). Running it again costs only the cache loads.

It compiles in one process, on purpose. numba's cache index is not safe when two processes save
entries of one function at once (``IndexDataCacheFile.save`` reads the index, takes the first
free data-file number and writes both back, with no lock), and the kernel groups share compiled
helpers with several signatures (``_flow_segment``, ``_matvec_call``): two processes compiling
the groups side by side could leave an index entry pointing at another signature's code. For the
same reason the test suite runs this before its pytest-xdist workers start (tests/conftest.py),
so that the workers only read the cache (docs/testing.md).
"""

from __future__ import annotations

import time


def warm(verbose: bool = True) -> float:
    """Compile (or load) every kernel the default env paths use; returns the seconds taken."""
    import gymnasium as gym
    import numpy as np

    from .envs.registration import ATTACKER_IDS, DEFENDER_IDS

    t0 = time.perf_counter()
    for env_id in (ATTACKER_IDS["S1"], ATTACKER_IDS["S1-cor"], DEFENDER_IDS["S1"]):
        env = gym.make(env_id)
        env.reset(seed=0)
        env.step(1)
        env.close()
        for threads in (1, 2):  # one thread, and the check made before threads step
            envs = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point",
                                threads=threads)
            envs.reset(seed=0)
            envs.step(np.ones(2, dtype=np.int64))
            envs.close()
    # the compiled engine behind swq_gym.engines.Engine (searches with engine="compiled")
    from .engines import make_engine

    eng = make_engine("A", "S1", 3, 1, "compiled")
    eng.step(np.zeros(1, dtype=bool), np.zeros(1, dtype=np.int64))
    # every built-in strategy's range laws, compiled for their slots (law_slots._jitted caches
    # them on disk; the slots' wrappers are compiled in each process)
    from . import strategies
    from .engines.law_slots import slots_for
    from .systems import resolve

    for name in strategies.BUILTIN:
        enc, dec, _ = strategies.build(name, resolve("B"), 3, 1.0)
        slots_for(strategies.law_family(name), enc, dec)
    # the reference rows call the compiled features on Python numbers (the attacker's and the
    # defender's: each compiles its own features' signatures)
    for env_id in (ATTACKER_IDS["S1"], DEFENDER_IDS["S1"]):
        env = gym.make(env_id, engine="reference")
        env.reset(seed=0)
        env.step(1)
        env.close()
    dt = time.perf_counter() - t0
    if verbose:
        print(f"swq-gym: numba kernels compiled or loaded in {dt:.1f} s (cache warm)")
    return dt


if __name__ == "__main__":  # pragma: no cover - `python -m swq_gym.warm`
    warm()
