"""Train a defender (the plant operator choosing when to switch) against a DoS attacker, and
compare it with the scripted defenders on the same seeds.

    python examples/train_defender.py [--quick]
"""

from __future__ import annotations

import argparse
import tempfile

from swq_gym.experiments.evaluate import evaluate
from swq_gym.experiments.train import train


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="a short run (the tests use it)")
    quick = ap.parse_args().quick
    env_kwargs = {"attacker": "greedy",
                  **({"t_end": 3.0, "max_episode_steps": 60} if quick else {})}
    episodes = 2 if quick else 30
    with tempfile.TemporaryDirectory() as tmp:
        run = train("defender", "S1", "maskable-ppo", 512 if quick else 50_000, seed=0,
                    n_envs=2, run_dir=f"{tmp}/defender", env_kwargs=env_kwargs,
                    eval_episodes=1, progress=False)
        for name in ("fixed-dwell", "attack-aware", run["run_dir"]):
            r = evaluate("S1", name, episodes=episodes, seed=500, env_kwargs=env_kwargs,
                         side="defender")
            label = "trained" if name == run["run_dir"] else name
            print(f"{label:>14}: mean return {r['mean_return']:+.2f}, damage "
                  f"{r['damage_mean']['mean']:+.2f}")


if __name__ == "__main__":
    main()
