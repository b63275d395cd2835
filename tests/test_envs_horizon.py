"""The episode ends at the env's own horizon t_end / tau_s (issue 27: gym.make(..., t_end=20) on
a 0.1 s system ran 600 steps). A longer t_end than the id's still needs max_episode_steps
(gym.make's TimeLimit is outside the env: docs/guide/envs.md)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import swq_gym  # noqa: F401


def _length(env: gym.Env, seed: int = 0) -> tuple[int, bool, bool]:
    env.reset(seed=seed)
    n = 0
    while True:
        _, _, term, trunc, _ = env.step(0)
        n += 1
        if term or trunc:
            return n, term, trunc


@pytest.mark.parametrize("env_id", ["SwqDoS-Strategy1-v0", "SwqDoSDefender-Strategy1-v0"])
def test_t_end_and_system_set_the_episode_length(env_id: str) -> None:
    env = gym.make(env_id, system="C", t_end=20.0)  # C: tau_s = 0.1 s
    n, term, trunc = _length(env)
    assert (n, term, trunc) == (200, False, True)
    env.close()


def test_the_vector_env_ends_at_the_horizon_too() -> None:
    env = gym.make_vec("SwqDoS-Strategy1-v0", num_envs=2, vectorization_mode="vector_entry_point",
                       system="C", t_end=3.0)
    env.reset(seed=0)
    for _ in range(29):
        _, _, term, trunc, _ = env.step(np.zeros(2, dtype=np.int64))
        assert not (trunc.any() or term.any())
    _, _, term, trunc, _ = env.step(np.zeros(2, dtype=np.int64))
    assert trunc.all() and not term.any()
    env.close()

