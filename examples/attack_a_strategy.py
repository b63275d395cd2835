"""Attack a strategy: the exact worst case over a window, then the search attacker in the env.

    python examples/attack_a_strategy.py [--quick]
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import agents
import swq_gym
from swq_gym.adversary.attack import AttackSetting, worst_case
from swq_gym.scenarios import make_budget
from swq_gym.timing import SwitchingSignal


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="a short run (the tests use it)")
    quick = ap.parse_args().quick
    system = swq_gym.systems.get("A")
    # Example A under Strategy 1, a switch inside period 20, the paper's DoS budget
    switching = SwitchingSignal(0, np.array([20.4 * system.tau_s]), np.array([1]))
    budget = make_budget(tau_D=1.2, T=1.5, n0=1.0, kappa=0.5)
    setting = AttackSetting.make(system, "S1", 3, switching, budget)
    res, trace = worst_case(setting, horizon=8 if quick else 16, start=16)
    print(f"worst case over {res.horizon} periods from t_{res.k0}: jam {res.jam}, damage "
          f"{res.value:+.3f} ({res.schedules_evaluated} admissible masks, {res.seconds:.2f} s)")
    # the search attacker in the env: omniscient, at least as strong as every scripted one
    t_end = 3.0 if quick else 30.0  # a t_end of our own needs its TimeLimit too
    env = gym.make("SwqDoS-Strategy1-v0", t_end=t_end,
                   max_episode_steps=round(t_end / system.tau_s))
    attacker = agents.make_attacker("search", horizon=4).bind(env)
    obs, _ = env.reset(seed=0)
    attacker.reset(0)
    done = False
    while not done:
        action, _ = attacker.predict(obs, action_masks=env.unwrapped.action_masks())
        obs, reward, terminated, truncated, info = env.step(int(action))
        done = terminated or truncated
    print(f"search attacker played {attacker.last_plan['played']}; damage by candidate: "
          + ", ".join(f"{k} {v:+.2f}" for k, v in attacker.last_plan["damage"].items()))


if __name__ == "__main__":
    main()
