"""Every Gymnasium registration of swq-gym, as data (docs/architecture.md style 6).

An id is registered only if its strategy exists in :func:`swq_gym.strategies.names` when this
module runs (so ids appear as strategies land); a strategy registered later (a plug-in,
docs/plugins.md) gets its ids at once, ``SwqDoS-<name>-v0`` and ``SwqDoSDefender-<name>-v0``
(:func:`plugin_entry`), and :func:`register_envs` may be called again at any time. Each id's ``kwargs`` name the strategy and its paper example; the
env fills every other parameter from the paper's setting (``swq_gym.paper.SETTINGS``), and any
keyword given to ``gym.make`` overrides it. The episode's length is the env's own horizon
``t_end / tau_s``: the entry points (:func:`make_attacker_env`, :func:`make_defender_env`) wrap
the env in a ``TimeLimit`` of that many steps, so ``gym.make(..., t_end=20)`` and
``gym.make(..., system=...)`` set it (the ids register no ``max_episode_steps`` of their own; a
``max_episode_steps`` given to ``gym.make`` adds Gymnasium's TimeLimit outside and can only
shorten the episode: set ``t_end`` to lengthen it). ``vector_entry_point`` gives the batched env
for ``gym.make_vec`` (its ``max_episode_steps`` defaults to the same horizon).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym

from .. import strategies
from .config import default_system


@dataclass(frozen=True)
class EnvEntry:
    strategy: str
    attacker_id: str
    defender_id: str


#: (strategy, attacker id, defender id): the stable names of docs/architecture.md, plus the Corollary 1 pair.
ENTRIES: tuple[EnvEntry, ...] = (
    EnvEntry("S1", "SwqDoS-Strategy1-v0", "SwqDoSDefender-Strategy1-v0"),
    EnvEntry("S1-cor", "SwqDoS-Strategy1Cor-v0", "SwqDoSDefender-Strategy1Cor-v0"),
    EnvEntry("S2", "SwqDoS-Strategy2-v0", "SwqDoSDefender-Strategy2-v0"),
    EnvEntry("S3", "SwqDoS-Strategy3-v0", "SwqDoSDefender-Strategy3-v0"),
    EnvEntry("S4-TT", "SwqDoS-Strategy4TT-v0", "SwqDoSDefender-Strategy4TT-v0"),
    EnvEntry("S4-ET", "SwqDoS-Strategy4ET-v0", "SwqDoSDefender-Strategy4ET-v0"),
)
ATTACKER_ENTRY_POINT = "swq_gym.envs.registration:make_attacker_env"
ATTACKER_VECTOR_ENTRY_POINT = "swq_gym.envs.vector:SwqAttackerVectorEnv"
DEFENDER_ENTRY_POINT = "swq_gym.envs.registration:make_defender_env"
DEFENDER_VECTOR_ENTRY_POINT = "swq_gym.envs.vector:SwqDefenderVectorEnv"
#: strategy -> id, the built-in ones' and every plug-in's registered so far
ATTACKER_IDS = {e.strategy: e.attacker_id for e in ENTRIES}
DEFENDER_IDS = {e.strategy: e.defender_id for e in ENTRIES}


def _in_its_horizon(env: Any) -> gym.Env[Any, Any]:
    """``env`` in a ``TimeLimit`` of its own horizon ``t_end / tau_s`` (so ``t_end`` and
    ``system`` set the episode's length)."""
    from gymnasium.wrappers import TimeLimit

    return TimeLimit(env, env.cfg.horizon)


def make_attacker_env(**kwargs: Any) -> gym.Env[Any, Any]:
    """The entry point of the attacker ids: :class:`~swq_gym.envs.attacker.SwqAttackerEnv`
    in a ``TimeLimit`` of its horizon."""
    from .attacker import SwqAttackerEnv

    return _in_its_horizon(SwqAttackerEnv(**kwargs))


def make_defender_env(**kwargs: Any) -> gym.Env[Any, Any]:
    """The entry point of the defender ids: :class:`~swq_gym.envs.defender.SwqDefenderEnv` in a
    ``TimeLimit`` of its horizon."""
    from .defender import SwqDefenderEnv

    return _in_its_horizon(SwqDefenderEnv(**kwargs))


def plugin_entry(strategy: str) -> EnvEntry:
    """The ids of a plug-in strategy: ``SwqDoS-<name>-v0``, ``SwqDoSDefender-<name>-v0``."""
    return EnvEntry(strategy, f"SwqDoS-{strategy}-v0", f"SwqDoSDefender-{strategy}-v0")


def entries() -> list[EnvEntry]:
    """The entries of every registered strategy: :data:`ENTRIES`, then the plug-ins'."""
    have = strategies.names()
    builtin = {e.strategy for e in ENTRIES}
    return [e for e in ENTRIES if e.strategy in have] + \
        [plugin_entry(s) for s in have if s not in builtin]


def register_envs() -> list[str]:
    """Register the ids of every strategy present now; returns the ids newly registered."""
    new: list[str] = []
    for e in entries():
        ATTACKER_IDS[e.strategy], DEFENDER_IDS[e.strategy] = e.attacker_id, e.defender_id
        system = default_system(e.strategy)
        for env_id, entry, vec in (
            (e.attacker_id, ATTACKER_ENTRY_POINT, ATTACKER_VECTOR_ENTRY_POINT),
            (e.defender_id, DEFENDER_ENTRY_POINT, DEFENDER_VECTOR_ENTRY_POINT),
        ):
            if env_id in gym.registry:
                continue
            gym.register(
                id=env_id,
                entry_point=entry,
                vector_entry_point=vec,
                kwargs={"strategy": e.strategy, "system": system},
                nondeterministic=False,
            )
            new.append(env_id)
    return new


def registered_ids() -> list[str]:
    """Our ids currently in Gymnasium's registry (attacker ids first)."""
    es = entries()
    ids = [e.attacker_id for e in es] + [e.defender_id for e in es]
    return [i for i in ids if i in gym.registry]


register_envs()


def _on_register(spec: strategies.StrategySpec) -> None:
    register_envs()


strategies.on_register(_on_register)
