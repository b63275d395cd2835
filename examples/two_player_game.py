"""The attacker-defender game with PettingZoo's Parallel API: two random players that respect
their action masks, over one episode.

    python examples/two_player_game.py [--quick]
"""

from __future__ import annotations

import argparse

import numpy as np

from swq_gym import game


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="a short run (the tests use it)")
    quick = ap.parse_args().quick
    env = game.parallel_env(strategy="S1", t_end=3.0 if quick else 30.0)
    obs, infos = env.reset(seed=0)
    rng = np.random.default_rng(0)
    totals = {a: 0.0 for a in env.possible_agents}
    while env.agents:
        actions = {a: int(rng.random() < 0.3 and obs[a]["action_mask"][1]) for a in env.agents}
        obs, rewards, terms, truncs, infos = env.step(actions)
        for a, r in rewards.items():
            totals[a] += r
    print("returns (zero-sum):", {a: round(v, 3) for a, v in totals.items()})


if __name__ == "__main__":
    main()
