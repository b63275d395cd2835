"""Defender vector envs against CartPole's vector env, in one process (issue 16).

For every defender id: env-steps/s of ``gym.make_vec(id, num_envs=N,
vectorization_mode="vector_entry_point", engine=...)`` with random actions, at least ``--seconds``
and ``--min-steps`` vector steps (pass more than an episode, 600 periods for Example A and B's
defaults, to include the autoresets), as a ratio to CartPole-v1's ``vector_entry_point`` env at
the same N, measured before and after ours and averaged. ``--cores default`` uses each env's
default core. Optionally a cProfile of one id (``--profile ID``).

``OMP_NUM_THREADS=1 python scripts/bench_defender_vec.py --out results/bench_defender_vec.json``
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import gymnasium as gym  # noqa: E402

import swq_gym  # noqa: E402,F401  (registers the ids)
from swq_gym.bench_envs import _vector_rate  # noqa: E402
from swq_gym.envs.registration import DEFENDER_IDS  # noqa: E402

#: extra keyword arguments of every defender env (``--env-kwargs '{"attacker": "none"}'``)
EXTRA: dict[str, Any] = {}


def _kw(core: str) -> dict[str, Any]:
    return {**EXTRA, **({} if core == "default" else {"engine": core})}


def profile(env_id: str, num_envs: int, steps: int, core: str, top: int = 25) -> list[str]:
    envs = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point",
                        **_kw(core))
    envs.reset(seed=0)
    rng = np.random.default_rng(0)
    envs.step(np.zeros(num_envs, dtype=np.int64))
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(steps):
        envs.step(rng.integers(0, 2, size=num_envs))
    prof.disable()
    st = pstats.Stats(prof)
    raw: dict[Any, Any] = st.stats  # type: ignore[attr-defined]
    total = sum(v[2] for v in raw.values())
    rows = sorted(raw.items(), key=lambda kv: -kv[1][2])[:top]
    out = [f"total {total:.3f} s over {steps} steps ({1e3 * total / steps:.2f} ms a step)"]
    for (fn, line, name), v in rows:
        out.append(f"{100 * v[2] / total:5.1f}% own {100 * v[3] / total:5.1f}% cum "
                   f"{v[1] / steps:8.1f}/step  {Path(fn).name}:{line}({name})")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument("--seconds", type=float, default=2.0)
    p.add_argument("--num-envs", type=int, default=4096)
    p.add_argument("--min-steps", type=int, default=2)
    p.add_argument("--cores", nargs="+", default=["reference", "default"])
    p.add_argument("--ids", nargs="*", default=None, help="strategies (default: all)")
    p.add_argument("--profile", default=None, help="strategy to profile (cProfile)")
    p.add_argument("--profile-steps", type=int, default=50)
    p.add_argument("--env-kwargs", default="{}", help="JSON keyword arguments of the envs")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    EXTRA.update(json.loads(args.env_kwargs))
    N = args.num_envs
    cp1 = _vector_rate("CartPole-v1", N, args.seconds)["env_steps_per_s"]
    res: dict[str, Any] = {"num_envs": N, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS"),
                           "env_kwargs": EXTRA, "min_steps": args.min_steps, "ids": {}}
    for strategy, env_id in DEFENDER_IDS.items():
        if args.ids and strategy not in args.ids:
            continue
        row: dict[str, Any] = {}
        for core in args.cores:
            v = _vector_rate(env_id, N, args.seconds, min_steps=args.min_steps, **_kw(core))
            probe = gym.make_vec(env_id, num_envs=1, vectorization_mode="vector_entry_point",
                                 **_kw(core))
            row[core] = {"env_steps_per_s": round(v["env_steps_per_s"], 1),
                         "vector_steps": v["vector_steps"], "setup_s": round(v["setup_s"], 2),
                         "engine_kind": getattr(probe.unwrapped, "engine_kind", "reference")}
            probe.close()
            print(env_id, core, row[core], flush=True)
        res["ids"][env_id] = row
    cp2 = _vector_rate("CartPole-v1", N, args.seconds)["env_steps_per_s"]
    cp = 0.5 * (cp1 + cp2)
    res["cartpole_vector_env_steps_per_s"] = round(cp, 1)
    res["cartpole_before_after"] = [round(cp1, 1), round(cp2, 1)]
    for row in res["ids"].values():
        for v in row.values():
            v["ratio"] = round(v["env_steps_per_s"] / cp, 5)
    if args.profile:
        res["profile"] = profile(DEFENDER_IDS[args.profile], N, args.profile_steps,
                                 args.cores[-1])
    text = json.dumps(res, indent=2)
    print(text)
    if args.out:
        Path(args.out).write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
