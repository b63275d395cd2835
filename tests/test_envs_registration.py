"""gym.make's TimeLimit follows the env's own t_end and system (envs.registration.episode_limit),
and env.spec survives a SwitchedSystem object (issue 27: no silent surprises)."""

from __future__ import annotations

import copy
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest

import swq_gym
from swq_gym.model import SwitchedSystem

A = swq_gym.systems.get("A")
#: Example A's modes sampled every 0.1 s (twice its own period)
SLOW = SwitchedSystem(A.modes, 0.1, A.x0, "slow")
#: the paper's setting of Example A for S1 (a custom system takes no paper defaults)
SETTING = {"N": 3, "tau_d": 5.9, "tau_D": 1.2, "T": 1.5}


def _steps(env: gym.Env) -> int:
    env.reset(seed=0)
    for n in range(1, 10_000):
        _, _, terminated, truncated, _ = env.step(0)
        if terminated or truncated:
            assert truncated and not terminated
            return n
    raise AssertionError("no truncation in 10000 steps")


@pytest.mark.parametrize("env_id, kwargs, steps", [
    ("SwqDoS-Strategy1-v0", {"system": SLOW, "t_end": 20.0, **SETTING}, 200),
    ("SwqDoS-Strategy1-v0", {"t_end": 5.0}, 100),  # Example A: tau_s = 0.05 s
    ("SwqDoS-Strategy1-v0", {"system": "B", **SETTING}, 200),  # Example B: 20 s of 0.1 s
    ("SwqDoS-Strategy1-v0", {"t_end": 3.0, "max_episode_steps": 40}, 40),  # given: it wins
    ("SwqDoSDefender-Strategy1-v0", {"t_end": 4.0}, 80),
])
def test_time_limit_follows_t_end_and_system(env_id: str, kwargs: dict, steps: int) -> None:
    env = gym.make(env_id, **kwargs)
    assert env.spec is not None and env.spec.max_episode_steps == steps
    assert _steps(env) == steps


def test_default_limit_and_no_limit() -> None:
    assert gym.spec("SwqDoS-Strategy1-v0").max_episode_steps == 600
    assert gym.make("SwqDoS-Strategy1-v0").spec.max_episode_steps == 600  # type: ignore[union-attr]
    env = gym.make("SwqDoS-Strategy1-v0", t_end=1.0, max_episode_steps=-1)
    assert not isinstance(env, gym.wrappers.TimeLimit)
    assert env.spec is not None and env.spec.max_episode_steps is None


def test_spec_survives_a_system_object() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # gymnasium warns when it cannot copy the spec
        env = gym.make("SwqDoS-Strategy1-v0", system=SLOW, t_end=2.0, **SETTING)
        spec = env.spec
    assert spec is not None and spec.kwargs["system"] is SLOW
    again = gym.make(spec)  # the spec makes the same env
    assert again.unwrapped.cfg.system.tau_s == 0.1  # type: ignore[attr-defined]
    assert again.spec is not None and again.spec.max_episode_steps == 20


def test_system_copies_and_pickles() -> None:
    assert copy.deepcopy(A) is A  # frozen, read-only arrays
    b = pickle.loads(pickle.dumps(A))
    assert b.name == "A" and b.tau_s == A.tau_s and dict(b.paper_constants) == dict(
        A.paper_constants)
    for m, n in zip(b.modes, A.modes, strict=True):
        assert np.array_equal(m.K, n.K) and not m.K.flags.writeable
    assert not b.x0.flags.writeable
    with pytest.raises(TypeError):
        b.paper_constants["lambda_1"] = 0.0  # type: ignore[index]
