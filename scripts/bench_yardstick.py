"""Time the yardstick (swq_gym.adversary.yardstick.strongest) on one episode of every attacker id,
with a reference (CartPole-v1 steps through ``gym.make``) measured in the same process.

For each id (its default setting: 600 periods, the paper's budget) and seed it plays the
episode once attack-free to draw its switching plan, then runs the whole-episode search at the
effort given (``default``) and reports its seconds, split into the beams and the rest, and the
damage found; wall and CPU seconds (the process's, a steadier figure on a shared machine).
Target (issue 26): one 600-period episode of S1 at the default effort in at most
10 s on this 2-core machine.

Usage: ``python scripts/bench_yardstick.py [--effort default] [--seeds 1000 1001] [--out
results/bench_yardstick.json]``; prints a table.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import gymnasium as gym  # noqa: E402

import agents  # noqa: E402
import swq_gym  # noqa: E402,F401
from agents.attackers import _rollout, episode_setting  # noqa: E402
from swq_gym._io import atomic_write_text  # noqa: E402
from swq_gym.adversary.yardstick import resolve_effort, strongest  # noqa: E402
from swq_gym.envs.registration import ATTACKER_IDS  # noqa: E402
from swq_gym.strategies import BUILTIN  # noqa: E402

#: The attacker id of every built-in strategy (the registry's table).
IDS = {s: ATTACKER_IDS[s] for s in BUILTIN}
TARGET_SECONDS = 10.0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--effort", default="default")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1000, 1001])
    ap.add_argument("--out", default="results/bench_yardstick.json")
    a = ap.parse_args(argv)
    from swq_gym.bench import cartpole_steps_per_s

    eff = resolve_effort(a.effort)
    cart = cartpole_steps_per_s(2.0)
    rows = []
    for strat, eid in IDS.items():
        env = gym.make(eid)
        K = int(env.spec.max_episode_steps)
        for seed in a.seeds:
            _rollout(env, agents.make_attacker("none").bind(env), seed)
            s = episode_setting(env)
            t0, c0 = time.perf_counter(), time.process_time()
            y = strongest(s, K, effort=eff)
            secs, cpu = time.perf_counter() - t0, time.process_time() - c0
            rows.append({"strategy": strat, "seed": seed, "periods": K, "seconds": secs,
                         "cpu_seconds": cpu,
                         "beam_seconds": y.extras["beam_seconds"], "damage": y.value,
                         "refinement_rounds": len(y.refinement) - 1,
                         "moves_scored": y.moves_scored})
        env.close()
    cart_after = cartpole_steps_per_s(2.0)
    res = {"effort": a.effort, "searched": eff.describe(), "target_seconds": TARGET_SECONDS,
           "cartpole_steps_per_s_before": cart, "cartpole_steps_per_s_after": cart_after,
           "machine": platform.platform(), "cpus": os.cpu_count(), "rows": rows}
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, json.dumps(res, indent=1))
    print(f"CartPole reference: {cart:.0f} / {cart_after:.0f} steps/s (before / after)")
    print("| strategy | seed | seconds | CPU seconds | beams s | rounds | damage | CartPole "
          "steps in the same time |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['strategy']} | {r['seed']} | {r['seconds']:.2f} | {r['cpu_seconds']:.2f} | "
              f"{r['beam_seconds']:.2f} | {r['refinement_rounds']} | {r['damage']:+.3f} | "
              f"{r['seconds'] * (cart + cart_after) / 2:.0f} |")
    print(f"written: {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
