"""Gymnasium envs over the closed-loop core: a DoS attacker and a switching defender, scalar and
vectorized, for every strategy (registration in :mod:`swq_gym.envs.registration`).

>>> import gymnasium as gym
>>> import swq_gym  # registers the ids
>>> env = gym.make("SwqDoS-Strategy1-v0")  # or gym.make("swq_gym:SwqDoS-Strategy1-v0")

The classes are imported lazily (``swq_gym.envs.SwqAttackerEnv`` and so on).
"""

from __future__ import annotations

from typing import Any

from .registration import ATTACKER_IDS, DEFENDER_IDS, register_envs, registered_ids

_LAZY = {
    "SwqAttackerEnv": "attacker",
    "SwqDefenderEnv": "defender",
    "DecisionPoints": "defender",
    "SwqAttackerVectorEnv": "vector",
    "SwqDefenderVectorEnv": "vector",
    "SB3VecEnv": "sb3",
    "make_sb3_vec_env": "sb3",
}

__all__ = ["ATTACKER_IDS", "DEFENDER_IDS", "register_envs", "registered_ids", *_LAZY]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
