"""Cold start: how long a fresh install's first env step takes, with an empty numba cache and
after ``python -m swq_gym.warm`` (each in a fresh process, with its own ``NUMBA_CACHE_DIR``).

``python scripts/bench_cold_start.py --out results/bench_cold_start.json``; the same run times
``gym.make("CartPole-v1")``'s first step as the reference.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

FIRST_STEP = """
import time
t0 = time.perf_counter()
import gymnasium as gym
import {module}
env = gym.make({env_id!r})
env.reset(seed=0)
env.step(1)
print(time.perf_counter() - t0)
"""


def first_step(env_id: str, module: str, cache: str) -> float:
    """Seconds from interpreter start to the end of the first step, in a fresh process."""
    env = {**os.environ, "NUMBA_CACHE_DIR": cache}
    out = subprocess.run([sys.executable, "-c", FIRST_STEP.format(module=module, env_id=env_id)],
                         env=env, capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default="results/bench_cold_start.json")
    ap.add_argument("--env-id", default="SwqDoS-Strategy1-v0")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as cache:
        cold = first_step(a.env_id, "swq_gym", cache)
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        subprocess.run([sys.executable, "-m", "swq_gym.warm"], env=env, check=True,
                       capture_output=True)
        warm = first_step(a.env_id, "swq_gym", cache)
    ref = first_step("CartPole-v1", "gymnasium", tempfile.gettempdir())
    res = {"env_id": a.env_id, "first_step_seconds_cold_cache": cold,
           "first_step_seconds_after_warm": warm, "cartpole_first_step_seconds": ref,
           "ratio_after_warm_to_cartpole": warm / ref, "target_seconds": 10.0}
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(res, indent=2) + "\n")
    print(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
