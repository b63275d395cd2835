"""Warm numba's on-disk cache of the compiled kernels (``python -m swq_gym.warm``; ``make venv``
runs it after installing), so that a fresh install's first env step loads compiled code instead
of compiling it (issue "One law, every engine", item 5: first env step <= 10 s).

It steps every env id whose default core is compiled (the fused core: S1 and S1-cor), scalar
via ``gym.make`` and vectorised, once each; numba writes what it compiles into
``swq_gym/__pycache__`` (or ``NUMBA_CACHE_DIR``). Running it again costs only the cache loads.
"""

from __future__ import annotations

import time


def warm(verbose: bool = True) -> float:
    """Compile (or load) every kernel the default env paths use; returns the seconds taken."""
    import gymnasium as gym
    import numpy as np

    from .envs.registration import ATTACKER_IDS

    t0 = time.perf_counter()
    for strategy in ("S1", "S1-cor"):
        env_id = ATTACKER_IDS[strategy]
        env = gym.make(env_id)
        env.reset(seed=0)
        env.step(1)
        env.close()
        envs = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point")
        envs.reset(seed=0)
        envs.step(np.ones(2, dtype=np.int64))
        envs.close()
    dt = time.perf_counter() - t0
    if verbose:
        print(f"swq-gym: numba kernels compiled or loaded in {dt:.1f} s (cache warm)")
    return dt


if __name__ == "__main__":  # pragma: no cover - `python -m swq_gym.warm`
    warm()
