"""Benchmarks. Figures are ratios against a reference measured in the same process (Gymnasium's
CartPole-v1), never absolute thresholds in unit tests (the machine is shared and noisy)."""

from __future__ import annotations

import platform
import time
from typing import Any

import numpy as np

from . import systems
from .loop import ClosedLoop


def _rate(fn: Any, seconds: float) -> tuple[float, int]:
    """Calls per second of ``fn()`` (each call returns the number of steps it made)."""
    steps, t0 = 0, time.perf_counter()
    while True:
        steps += fn()
        dt = time.perf_counter() - t0
        if dt >= seconds:
            return steps / dt, steps


def cartpole_steps_per_s(seconds: float) -> float:
    import gymnasium as gym

    env = gym.make("CartPole-v1")
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, 2, size=100_000)
    i = [0]

    def run() -> int:
        for _ in range(1000):
            a = int(actions[i[0] % actions.size])
            i[0] += 1
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()
        return 1000

    return _rate(run, seconds)[0]


def s1_periods_per_s(seconds: float, system: str = "A") -> float:
    """Periods per second of the S1 closed loop (ClosedLoop.step), with DoS and switches."""
    sysm = systems.get(system)
    rng = np.random.default_rng(0)
    K = 600
    lost = rng.random(K) < 0.3

    def run() -> int:
        loop = ClosedLoop(sysm, "S1", 3)
        mode = 0
        for k in range(K):
            inside: list[tuple[float, int]] = []
            if k % 118 == 117:  # a switch inside the period every 5.9 s
                inside = [(0.37 * sysm.tau_s, 1 - mode)]
            loop.step(bool(lost[k]), mode, inside)
            if inside:
                mode = 1 - mode
            if loop.stop_reason:
                break
        return loop.k

    return _rate(run, seconds)[0]


def s1_batch_periods_per_s(seconds: float, batch: int = 4096, exact: bool = True,
                           system: str = "A", engine: str = "batched") -> float:
    """Row-periods per second of the batched engine (:class:`~swq_gym.engines.batch.BatchLoop`, S1) on
    ``batch`` rows, the same pattern as :func:`s1_periods_per_s` in every row; ``engine=
    "compiled"``: the compiled engine (:class:`~swq_gym.engines.compiled.CompiledRows`, ``exact``
    unused) on the same inputs."""
    from .engines import make_engine

    sysm = systems.get(system)
    opts = {"exact": exact} if engine == "batched" else {}
    rng = np.random.default_rng(0)
    K = 600
    lost = rng.random((K, batch)) < 0.3

    def run() -> int:
        loop = make_engine(sysm, "S1", 3, batch, engine, **opts)
        mode = np.zeros(batch, dtype=np.int64)
        for k in range(K):
            inside = {i: [(0.37 * sysm.tau_s, 1 - int(mode[0]))] for i in range(batch)} \
                if k % 118 == 117 else None
            loop.step(lost[k], mode, None, inside)
            if inside:
                mode = 1 - mode
        return K * batch

    return _rate(run, seconds)[0]


def run_core_bench(seconds: float = 3.0) -> dict[str, Any]:
    cp = cartpole_steps_per_s(seconds)
    s1 = s1_periods_per_s(seconds)
    b_exact = s1_batch_periods_per_s(seconds)
    b_fast = s1_batch_periods_per_s(seconds, exact=False)
    s1_batch_periods_per_s(0.0, batch=2, engine="compiled")  # compile or load the kernel first
    b_comp = s1_batch_periods_per_s(seconds, engine="compiled")
    cp2 = cartpole_steps_per_s(seconds)  # before and after: the machine's speed drifts
    ref = 0.5 * (cp + cp2)
    return {
        "machine": f"{platform.machine()} {platform.processor() or ''} python "
                   f"{platform.python_version()}",
        "cartpole_v1_gym_make_steps_per_s": round(ref, 1),
        "cartpole_before_after": [round(cp, 1), round(cp2, 1)],
        "s1_exampleA_closed_loop_periods_per_s": round(s1, 1),
        "ratio_s1_over_cartpole": round(s1 / ref, 4),
        "s1_batch4096_exact_row_periods_per_s": round(b_exact, 1),
        "ratio_batch_exact_over_cartpole": round(b_exact / ref, 3),
        "s1_batch4096_fast_row_periods_per_s": round(b_fast, 1),
        "ratio_batch_fast_over_cartpole": round(b_fast / ref, 3),
        "s1_compiled4096_row_periods_per_s": round(b_comp, 1),
        "ratio_compiled_over_cartpole": round(b_comp / ref, 3),
        "ratio_compiled_over_batch_exact": round(b_comp / b_exact, 3),
    }
