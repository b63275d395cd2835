"""Train a MaskablePPO attacker against Strategy 1 and compare it with the scripted attackers and
the search attacker, with 95 % bootstrap intervals.

    python examples/train_and_evaluate_attacker.py [--quick]
"""

from __future__ import annotations

import argparse
import tempfile

from swq_gym.experiments.compare import compare_attackers, table
from swq_gym.experiments.train import train


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="a short run (the tests use it)")
    quick = ap.parse_args().quick
    # a t_end of our own needs its TimeLimit too (max_episode_steps = t_end / tau_s)
    env_kwargs = {"t_end": 3.0, "max_episode_steps": 60} if quick else {}
    with tempfile.TemporaryDirectory() as tmp:
        run = train("attacker", "S1", "maskable-ppo", 512 if quick else 50_000, seed=0,
                    n_envs=2, run_dir=f"{tmp}/attacker", env_kwargs=env_kwargs,
                    eval_episodes=1, progress=False)
        print(f"trained {run['num_timesteps']} steps at {run['fps']:.0f} steps/s")
        res = compare_attackers("S1", ["periodic", "switch-aware", run["run_dir"]],
                                episodes=3 if quick else 30, seed=1000, env_kwargs=env_kwargs,
                                labels=["periodic", "switch-aware", "trained"],
                                search_kwargs={"horizon": 4})
    print(table(res))
    print("claims (intervals separate):", [f"{c['stronger']} > {c['weaker']}"
                                           for c in res["claims"]] or "none")


if __name__ == "__main__":
    main()
