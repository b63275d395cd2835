"""Env benchmarks (issue 5): every figure is a ratio against Gymnasium's CartPole-v1 measured in
the same process, never an absolute threshold (the machine is shared and noisy).

* scalar: ``gym.make("CartPole-v1")`` steps/s vs ``gym.make("SwqDoS-Strategy1-v0")`` steps/s;
* vector: CartPole's native vector env (``make_vec(..., vectorization_mode="vector_entry_point")``)
  env-steps/s vs ours, both at ``num_envs`` (4096 by default); ours with its default
  ``threads="auto"`` (the fused engine steps row ranges on the usable CPUs; CartPole's env is one
  numpy thread) and with ``threads=1``, both reported;
* SB3: PPO frames/s with identical settings on both (and MaskablePPO on ours), with one env
  and with 8 envs (SB3's DummyVecEnv for CartPole, our batched env through the SB3 adapter);
  S1's one-env figure is the median of five alternating (CartPole, ours) pairs;
* every id (``ids_table``, or those matching ``--ids``): scalar and vector ratios, and PPO's
  as the median of ``--ppo-pairs`` alternating (CartPole, id) pair ratios with their range;
* a cProfile of the scalar step: the top functions by own time, and the share per layer.

``python -m swq_gym.bench_envs --seconds 3 --out results/bench_envs.json``. BLAS threads
oversubscribe a shared machine (scipy's ``expm`` in the flows then stalls): run with
``OMP_NUM_THREADS=1`` for stable figures; the result records the setting.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import platform
import pstats
import time
from pathlib import Path
from typing import Any

import numpy as np

from .engines.threads import MIN_ROWS_PER_THREAD, resolve_threads, usable_cpus
from .errors import OptionError

ENV_ID = "SwqDoS-Strategy1-v0"


def _scalar_rate(env_id: str, seconds: float, **kwargs: Any) -> float:
    import gymnasium as gym

    env = gym.make(env_id, **kwargs)
    env.reset(seed=0)
    for _ in range(5):  # warm up (our compiled kernels load from numba's cache on first use)
        env.step(0)
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, 2, size=65536).tolist()
    n, t0 = 0, time.perf_counter()
    while True:
        for _ in range(500):
            _, _, term, trunc, _ = env.step(actions[n & 65535])
            n += 1
            if term or trunc:
                env.reset()
        dt = time.perf_counter() - t0
        if dt >= seconds:
            env.close()
            return n / dt


def _vector_rate(env_id: str, num_envs: int, seconds: float, min_steps: int = 2,
                 **kwargs: Any) -> dict[str, float]:
    """Env-steps per second of a vector env over at least ``seconds`` and ``min_steps`` steps
    (pass more than an episode to include the autoresets)."""
    import gymnasium as gym

    t0 = time.perf_counter()
    envs = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point",
                        **kwargs)
    envs.reset(seed=0)
    envs.step(np.zeros(num_envs, dtype=np.int64))  # warm up (kernels load on first use)
    setup = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    steps, t0 = 0, time.perf_counter()
    while True:
        envs.step(rng.integers(0, 2, size=num_envs))
        steps += 1
        dt = time.perf_counter() - t0
        if dt >= seconds and steps >= max(2, min_steps):
            envs.close()
            return {"env_steps_per_s": steps * num_envs / dt, "vector_steps": steps,
                    "setup_s": setup}


def _ppo_fps(env_id: str, timesteps: int, maskable: bool = False) -> float:
    import gymnasium as gym
    import torch

    torch.set_num_threads(1)
    algo: Any
    if maskable:
        from sb3_contrib import MaskablePPO

        algo = MaskablePPO
    else:
        from stable_baselines3 import PPO

        algo = PPO
    env = gym.make(env_id)
    model = algo("MlpPolicy", env, n_steps=512, batch_size=64, n_epochs=4, seed=0, verbose=0,
                 device="cpu")
    t0 = time.perf_counter()
    model.learn(timesteps)
    dt = time.perf_counter() - t0
    env.close()
    return timesteps / dt


def _ppo_vec_fps(env_id: str, n_envs: int, timesteps: int) -> float:
    """PPO on ``n_envs`` copies: SB3's DummyVecEnv for CartPole, our batched env (through the
    :class:`~swq_gym.envs.sb3.SB3VecEnv` adapter) for ours."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    torch.set_num_threads(1)
    if env_id.startswith("SwqDoS"):
        from .envs.sb3 import make_sb3_vec_env

        venv: Any = make_sb3_vec_env(env_id, num_envs=n_envs, seed=0)
    else:
        venv = make_vec_env(env_id, n_envs=n_envs, seed=0)
    model = PPO("MlpPolicy", venv, n_steps=512 // n_envs, batch_size=64, n_epochs=4, seed=0,
                verbose=0, device="cpu")
    t0 = time.perf_counter()
    model.learn(timesteps)
    dt = time.perf_counter() - t0
    venv.close()
    return timesteps / dt


def _layer(filename: str) -> str:
    f = filename.replace("\\", "/")
    for key, name in (("swq_gym/engines/kernels.py", "swq_gym.engines.kernels (the compiled step)"),
                      ("swq_gym/envs/fused.py", "swq_gym.envs.fused (the compiled step's shell)"),
                      ("swq_gym/envs/", "swq_gym.envs (env shell)"),
                      ("swq_gym/loop.py", "swq_gym.loop (ClosedLoop)"),
                      ("swq_gym/strategies/", "swq_gym.strategies"),
                      ("swq_gym/quantizer.py", "swq_gym.quantizer"),
                      ("swq_gym/timing.py", "swq_gym.timing (budgets)"),
                      ("swq_gym/flows.py", "swq_gym.flows"),
                      ("gymnasium/", "gymnasium wrappers"),
                      ("numpy/", "numpy (Python side)"),
                      ("scipy/", "scipy")):
        if key in f:
            return name
    return "builtins / C" if f.startswith("~") or f.startswith("<") else "other"


def profile_step(steps: int = 20000, top: int = 15) -> dict[str, Any]:
    """cProfile of ``gym.make(ENV_ID)`` stepping with random actions (resets included)."""
    import gymnasium as gym

    env = gym.make(ENV_ID)
    env.reset(seed=0)
    actions = np.random.default_rng(1).integers(0, 2, size=steps).tolist()

    def run() -> None:
        for a in actions:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()

    run()  # warm the flow caches
    prof = cProfile.Profile()
    prof.enable()
    run()
    prof.disable()
    st = pstats.Stats(prof)
    raw: dict[Any, Any] = st.stats  # type: ignore[attr-defined]
    total = sum(v[2] for v in raw.values())
    rows = sorted(raw.items(), key=lambda kv: -kv[1][2])[:top]
    hot = [{"function": f"{Path(fn).name}:{line}({name})" if not fn.startswith("~") else name,
            "own_pct": round(100 * v[2] / total, 1), "cum_pct": round(100 * v[3] / total, 1),
            "calls_per_step": round(v[1] / steps, 2)} for (fn, line, name), v in rows]
    layers: dict[str, float] = {}
    for (fn, _, _), v in raw.items():
        layers[_layer(fn)] = layers.get(_layer(fn), 0.0) + v[2]
    env.close()
    return {
        "steps": steps,
        "profiled_us_per_step": round(1e6 * total / steps, 1),
        "top_own_time": hot,
        "own_time_pct_by_layer": {k: round(100 * v / total, 1) for k, v in
                                  sorted(layers.items(), key=lambda kv: -kv[1])},
    }


PPO_ID_PAIRS = 3  # alternating (CartPole, id) PPO runs per id in the table of every id


def select_ids(patterns: str | None = None) -> dict[str, dict[str, str]]:
    """The registered ids by side (``{"attacker": {strategy: id}, "defender": {...}}``), kept
    only where an id matches one of ``patterns``: a comma list of env ids or shell globs
    (``"SwqDoS-Strategy*"`` is every attacker id, ``"SwqDoSDefender-*"`` every defender id);
    ``None`` or empty keeps every id. A pattern matching no registered id is an error."""
    from fnmatch import fnmatchcase

    from .envs.registration import ATTACKER_IDS, DEFENDER_IDS

    sides = {"attacker": dict(ATTACKER_IDS), "defender": dict(DEFENDER_IDS)}
    pats = [q.strip() for q in (patterns or "").split(",") if q.strip()]
    if not pats:
        return sides
    every = [i for ids in sides.values() for i in ids.values()]
    for q in pats:
        if not any(fnmatchcase(i, q) for i in every):
            raise OptionError(f"--ids: {q!r} matches no registered id (ids: "
                              f"{', '.join(every)})")
    return {side: {s: i for s, i in ids.items() if any(fnmatchcase(i, q) for q in pats)}
            for side, ids in sides.items()}


def ppo_pair_ratios(env_id: str, timesteps: int, pairs: int) -> dict[str, Any]:
    """``pairs`` alternating PPO runs, CartPole-v1 then ``env_id`` (the settings of
    :func:`_ppo_fps`, this process), and their ratios: the median of the per-pair ratios (the
    figure), the min and max pair ratio, and the raw fps of every run. PPO's fps moves by about
    30% between runs on a shared machine; a pair's two runs are close in time, so the pair's
    ratio cancels the slow drift, and the median drops a pair hit by a burst of load."""
    if pairs < 1:
        raise OptionError(f"pairs must be at least 1, got {pairs}")
    cp: list[float] = []
    ours: list[float] = []
    for _ in range(pairs):
        cp.append(_ppo_fps("CartPole-v1", timesteps))
        ours.append(_ppo_fps(env_id, timesteps))
    ratios = [o / c for c, o in zip(cp, ours)]
    return {
        "ppo_fps": round(float(np.median(ours)), 1),
        "ratio_ppo": round(float(np.median(ratios)), 4),
        "ratio_ppo_min": round(min(ratios), 4),
        "ratio_ppo_max": round(max(ratios), 4),
        "ppo_ratio_is": f"median of {pairs} alternating (CartPole-v1, id) pair ratios",
        "ppo_pairs": pairs,
        "ppo_pair_ratios": [round(r, 4) for r in ratios],
        "ppo_fps_runs": [round(f, 1) for f in ours],
        "cartpole_ppo_fps_runs": [round(f, 1) for f in cp],
        "cartpole_ppo_fps": round(float(np.median(cp)), 1),
    }


def ids_table(seconds: float, num_envs: int, cartpole_steps_per_s: float,
              cartpole_vec_env_steps_per_s: float, ppo_timesteps: int = 0,
              cartpole_ppo_fps: float = 0.0, ppo_pairs: int = PPO_ID_PAIRS,
              ids: str | None = None) -> dict[str, Any]:
    """Every registered attacker and defender id (or those matching ``ids``, see
    :func:`select_ids`): ``gym.make`` steps/s and the vector env's env-steps/s at ``num_envs``
    (its default core; at least 2 vector steps and ``seconds``, so the slowest cores are timed
    on fewer steps than an episode), each with its ratio to the CartPole figure measured in the
    same process. With ``ppo_timesteps``, also SB3 PPO's fps on the id: ``ppo_pairs``
    alternating (CartPole-v1, id) runs of :func:`_ppo_fps` (see :func:`ppo_pair_ratios`;
    ``ratio_ppo`` is the median pair ratio, ``ratio_ppo_min`` / ``ratio_ppo_max`` the range);
    ``ppo_pairs=0`` is the old single run against ``cartpole_ppo_fps``."""
    import gymnasium as gym

    out: dict[str, Any] = {}
    for side, sel in select_ids(ids).items():
        for strategy, env_id in sel.items():
            sc = _scalar_rate(env_id, seconds)
            vec = _vector_rate(env_id, num_envs, seconds)
            probe = gym.make_vec(env_id, num_envs=1, vectorization_mode="vector_entry_point")
            kind = getattr(probe, "engine_kind", "reference")
            probe.close()
            out[env_id] = {
                "side": side, "strategy": strategy,
                "scalar_steps_per_s": round(sc, 1),
                "ratio_scalar": round(sc / cartpole_steps_per_s, 4), "target_scalar": 1.0,
                "vector_env_steps_per_s": round(vec["env_steps_per_s"], 1),
                "vector_steps_measured": vec["vector_steps"],
                "vector_setup_and_reset_s": round(vec["setup_s"], 2),
                "ratio_vector": round(vec["env_steps_per_s"] / cartpole_vec_env_steps_per_s, 5),
                "target_vector": 0.25, "vector_core": kind,
            }
            if ppo_timesteps and ppo_pairs:
                out[env_id].update(ppo_pair_ratios(env_id, ppo_timesteps, ppo_pairs))
                out[env_id]["target_ppo"] = 0.9
            elif ppo_timesteps:
                fps = _ppo_fps(env_id, ppo_timesteps)
                out[env_id].update({"ppo_fps": round(fps, 1),
                                    "ratio_ppo": round(fps / cartpole_ppo_fps, 4),
                                    "ppo_ratio_is": "one run against cartpole_ppo_fps",
                                    "target_ppo": 0.9})
    return out


def run_env_bench(seconds: float = 3.0, num_envs: int = 4096, ppo_timesteps: int = 4096,
                  profile_steps: int = 20000, every_id: bool = True,
                  ppo_pairs: int = PPO_ID_PAIRS, ids: str | None = None) -> dict[str, Any]:
    """All figures of issue 5, in one process. ``num_envs`` is used for both vector envs;
    ``ppo_pairs`` and ``ids`` go to :func:`ids_table` (the S1 figures above it always use
    five pairs)."""
    import swq_gym  # noqa: F401  (registers the ids)

    # the reference is measured before and after ours and averaged: this shared machine's speed
    # drifts within a run, and a ratio against one side alone moved by 30%
    cp1 = _scalar_rate("CartPole-v1", seconds)
    ours = _scalar_rate(ENV_ID, seconds)
    ours_rows = _scalar_rate(ENV_ID, seconds, engine="reference")
    cp = 0.5 * (cp1 + _scalar_rate("CartPole-v1", seconds))
    cpv1 = _vector_rate("CartPole-v1", num_envs, seconds)
    episode = 650  # > the 600-period horizon of Example A: one episode and its autoreset
    our_vec = _vector_rate(ENV_ID, num_envs, seconds, min_steps=episode)
    our_vec_1t = _vector_rate(ENV_ID, num_envs, seconds, min_steps=episode, threads=1)
    our_vec_batched = _vector_rate(ENV_ID, num_envs, seconds, min_steps=episode, engine="batched")
    our_vec_fast = _vector_rate(ENV_ID, num_envs, seconds, min_steps=episode, engine="batched",
                                exact=False)
    cpv2 = _vector_rate("CartPole-v1", num_envs, seconds)
    cp_vec = {"env_steps_per_s": 0.5 * (cpv1["env_steps_per_s"] + cpv2["env_steps_per_s"])}
    # PPO's fps moves by 30% between runs here (the env's own share of PPO's time is about 4%,
    # ours smaller than CartPole's): alternate five pairs and take medians
    s1_pairs = [(_ppo_fps("CartPole-v1", ppo_timesteps), _ppo_fps(ENV_ID, ppo_timesteps))
                for _ in range(5)]
    ppo_cp = float(np.median([c for c, _ in s1_pairs]))
    ppo_ours = float(np.median([o for _, o in s1_pairs]))
    mppo_ours = _ppo_fps(ENV_ID, ppo_timesteps, maskable=True)
    vec_cp = _ppo_vec_fps("CartPole-v1", 8, ppo_timesteps)
    vec_ours = _ppo_vec_fps(ENV_ID, 8, ppo_timesteps)
    return {
        "machine": f"{platform.machine()} {platform.processor() or ''} python "
                   f"{platform.python_version()}, {os.cpu_count()} cpus",
        "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "unset"),
        "seconds_per_measurement": seconds,
        "scalar": {
            "cartpole_v1_gym_make_steps_per_s": round(cp, 1),
            "swq_attacker_s1_gym_make_steps_per_s": round(ours, 1),
            "ratio": round(ours / cp, 4),
            "target": 0.5,
            "core": "compiled (swq_gym.envs.fused), the default",
            "swq_core_rows_steps_per_s": round(ours_rows, 1),
            "ratio_core_rows": round(ours_rows / cp, 4),
        },
        "vector": {
            "num_envs": num_envs,
            "cartpole_vector_entry_point_env_steps_per_s": round(cp_vec["env_steps_per_s"], 1),
            "cartpole_before_after": [round(cpv1["env_steps_per_s"], 1),
                                      round(cpv2["env_steps_per_s"], 1)],
            "swq_attacker_s1_vector_env_steps_per_s": round(our_vec["env_steps_per_s"], 1),
            "swq_vector_steps_measured": our_vec["vector_steps"],
            "swq_setup_and_reset_s": round(our_vec["setup_s"], 2),
            "ratio": round(our_vec["env_steps_per_s"] / cp_vec["env_steps_per_s"], 5),
            "target": 0.25,
            "core": "compiled (swq_gym.envs.fused), the default; one episode + autoreset",
            "threads": resolve_threads("auto", num_envs),
            "threads_are": "the default threads='auto': the usable CPUs, at least "
                           f"{MIN_ROWS_PER_THREAD} rows each (CartPole's env is one thread)",
            "usable_cpus": usable_cpus(),
            "swq_threads_1_env_steps_per_s": round(our_vec_1t["env_steps_per_s"], 1),
            "ratio_threads_1": round(our_vec_1t["env_steps_per_s"] / cp_vec["env_steps_per_s"],
                                     5),
            "swq_core_batched_env_steps_per_s": round(our_vec_batched["env_steps_per_s"], 1),
            "ratio_core_batched": round(our_vec_batched["env_steps_per_s"] /
                                        cp_vec["env_steps_per_s"], 5),
            "swq_core_batched_exact_false_env_steps_per_s":
                round(our_vec_fast["env_steps_per_s"], 1),
            "ratio_core_batched_exact_false": round(our_vec_fast["env_steps_per_s"] /
                                                    cp_vec["env_steps_per_s"], 5),
        },
        "sb3_ppo": {
            "settings": {"n_steps": 512, "batch_size": 64, "n_epochs": 4,
                         "timesteps": ppo_timesteps, "torch_threads": 1},
            "cartpole_fps": round(ppo_cp, 1),
            "swq_attacker_s1_fps": round(ppo_ours, 1),
            "ratio": round(ppo_ours / ppo_cp, 4),
            "ratio_is": "median of 5 alternating runs each",
            "pairwise_ratios": [round(o / c, 3) for c, o in s1_pairs],
            "target": 0.9,
            "swq_attacker_s1_maskable_ppo_fps": round(mppo_ours, 1),
            "8_envs_cartpole_dummyvecenv_fps": round(vec_cp, 1),
            "8_envs_swq_sb3vecenv_adapter_fps": round(vec_ours, 1),
            "8_envs_ratio": round(vec_ours / vec_cp, 4),
        },
        "profile": profile_step(profile_steps),
        "ids": ids_table(seconds, num_envs, cp, cp_vec["env_steps_per_s"], ppo_timesteps,
                         ppo_cp, ppo_pairs=ppo_pairs, ids=ids) if every_id else {},
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument("--seconds", type=float, default=3.0)
    p.add_argument("--num-envs", type=int, default=4096)
    p.add_argument("--ppo-timesteps", type=int, default=4096)
    p.add_argument("--ppo-pairs", type=int, default=PPO_ID_PAIRS)
    p.add_argument("--ids", default=None)
    p.add_argument("--out", default="results/bench_envs.json")
    args = p.parse_args(argv)
    res = run_env_bench(args.seconds, args.num_envs, args.ppo_timesteps,
                        ppo_pairs=args.ppo_pairs, ids=args.ids)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    from ._io import atomic_write_text

    atomic_write_text(out, json.dumps(res, indent=2))
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
