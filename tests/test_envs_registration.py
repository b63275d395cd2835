"""env.spec survives a SwitchedSystem object (issue 27: no silent surprises), and the ids keep
working with gym.make_vec's vector entry point."""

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


def test_vector_entry_point_still_works() -> None:
    """gym.make_vec(..., vectorization_mode="vector_entry_point") refuses a spec with
    additional wrappers: the ids must have none."""
    assert gym.spec("SwqDoS-Strategy1-v0").additional_wrappers == ()
    envs = gym.make_vec("SwqDoS-Strategy1-v0", num_envs=2,
                        vectorization_mode="vector_entry_point")
    envs.reset(seed=0)
    envs.close()


def test_spec_survives_a_system_object() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # gymnasium warns when it cannot copy the spec
        env = gym.make("SwqDoS-Strategy1-v0", system=SLOW, t_end=2.0, **SETTING)
        spec = env.spec
    assert spec is not None and spec.kwargs["system"] is SLOW
    again = gym.make(spec)  # the spec makes the same env
    assert again.unwrapped.cfg.system.tau_s == 0.1  # type: ignore[attr-defined]
    assert again.spec is not None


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


def _episode_length(env: gym.Env) -> tuple[int, bool]:
    env.reset(seed=0)
    n = 0
    while True:
        n += 1
        _, _, term, trunc, _ = env.step(0)
        if term or trunc:
            return n, bool(trunc)


@pytest.mark.parametrize(("env_id", "kw", "steps"), [
    ("SwqDoS-Strategy1-v0", {}, 600),
    ("SwqDoS-Strategy1-v0", {"t_end": 20.0}, 400),        # Example A: tau_s = 0.05 s
    ("SwqDoS-Strategy1-v0", {"system": "C", "t_end": 20.0}, 200),  # Example C: tau_s = 0.1 s
    ("SwqDoSDefender-Strategy3-v0", {"t_end": 5.0}, 100),
])
def test_t_end_and_system_set_the_time_limit(env_id: str, kw: dict, steps: int) -> None:
    """Issue 27: gym.make(..., t_end=...) (and system=...) set the episode's TimeLimit."""
    env = gym.make(env_id, budget="none", **kw)
    assert env.spec is not None and env.spec.max_episode_steps == steps
    assert _episode_length(env) == (steps, True)


def test_max_episode_steps_only_shortens() -> None:
    env = gym.make("SwqDoS-Strategy1-v0", t_end=2.0, max_episode_steps=15)
    assert _episode_length(env) == (15, True)
    env = gym.make("SwqDoS-Strategy1-v0", t_end=2.0, max_episode_steps=100)
    assert _episode_length(env) == (40, True)  # the env's horizon t_end / tau_s comes first
