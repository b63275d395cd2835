"""A custom switched system from python-control: two modes of a damped oscillator, gains from
``control.lqr``, then the theorem check, a simulation and the attacker env on it.

Sign convention: the controller applies ``u = K x``, so the closed loop of mode p is
``A_p + B_p K_p``. ``control.lqr`` returns ``K_lqr`` for ``u = -K_lqr x``: use ``K = -K_lqr``.

    python examples/custom_system.py [--quick]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import control
import gymnasium as gym
import numpy as np

import swq_gym
from swq_gym.analysis.conditions import check
from swq_gym.model import SwitchedSystem
from swq_gym.scenarios import make_budget, make_scenario


def build() -> SwitchedSystem:
    plants = [control.ss([[0, 1], [-1, -0.5]], [[0], [1]], np.eye(2), 0),
              control.ss([[0, 1], [-2, -0.2]], [[0], [1.5]], np.eye(2), 0)]
    A = [np.asarray(p.A) for p in plants]
    B = [np.asarray(p.B) for p in plants]
    K = [-np.asarray(control.lqr(p, np.eye(2), np.eye(1))[0]) for p in plants]  # u = K x
    return SwitchedSystem.from_matrices(A, B, K, tau_s=0.1, x0=[1.0, -0.5], name="oscillator")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="a short run (the tests use it)")
    quick = ap.parse_args().quick
    system = build()
    with tempfile.TemporaryDirectory() as tmp:  # the file format: examples/system_template.json
        path = Path(tmp) / "oscillator.json"
        system.save(path)
        system = SwitchedSystem.load(path)
    res = check(system, "S1", N=3, tau_d=4.0, tau_D=2.0, T=2.0)
    print(f"Theorem 1 on the custom system: {'holds' if res.passed else 'fails'} "
          f"({', '.join(res.failed) or 'every condition holds'})")
    t_end = 5.0 if quick else 30.0
    budget = make_budget(tau_D=2.0, T=2.0)
    sc = make_scenario(system, t_end, seed=0, tau_d=4.0, budget=budget)
    tr = swq_gym.simulate(system, "S1", 3, t_end, sc.switching, sc.dos)
    s = tr.summary()
    print(f"simulate: ||x(t_K)|| = {s['final_norm']:.3g}, saturations {s['saturations']}")
    env = gym.make("SwqDoS-Strategy1-v0", system=system, N=3, tau_d=4.0, tau_D=2.0, T=2.0,
                   t_end=t_end, max_episode_steps=round(t_end / system.tau_s))
    obs, _ = env.reset(seed=0)
    steps = 0
    done = False
    while not done:
        obs, r, term, trunc, _ = env.step(int(env.unwrapped.action_masks()[1]))
        done = term or trunc
        steps += 1
    print(f"attacker env on the custom system: {steps} steps")


if __name__ == "__main__":
    main()
