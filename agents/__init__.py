"""Scripted baselines with SB3's ``predict`` interface, so evaluators treat them like models.

>>> import gymnasium as gym, swq_gym, agents
>>> env = gym.make("SwqDoS-Strategy1-v0")
>>> att = agents.make_attacker("periodic").bind(env)
>>> obs, _ = env.reset(seed=0); att.reset(0)
>>> action, _ = att.predict(obs, action_masks=env.unwrapped.action_masks())

Attackers (``make_attacker``): ``none``, ``periodic``, ``random``, ``switch-aware``,
``max-duration-first`` (the rules and defaults of :data:`swq_gym.attackers.SCRIPTED`, shared
with the defender env and the sweeps), ``search`` (omniscient look-ahead,
swq_gym.adversary.search).
Defenders (``make_defender``): ``never`` (never switch), ``corollary1`` (switch as soon as
allowed), ``hold-while-jammed`` (switch when allowed and the last packet was acknowledged;
reads only the ACKs), ``attack-aware`` (hold while any of the last 3 packets was lost, at most
40 periods), ``fixed-dwell`` (switch once 1.25 tau_d have passed).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from .attackers import (
    MaxDurationFirst,
    NoAttack,
    PeriodicAtLimit,
    RandomWithinBudget,
    SearchAttacker,
    SwitchAware,
    budget_cycle,
)
from .base import ScriptedPolicy
from .defenders import (
    AttackAwareDeferral,
    Corollary1Aligned,
    FixedDwell,
    HoldWhileJammed,
    NeverSwitch,
)

ATTACKERS: dict[str, Callable[..., ScriptedPolicy]] = {
    "none": NoAttack,
    "periodic": PeriodicAtLimit,
    "random": RandomWithinBudget,
    "switch-aware": SwitchAware,
    "max-duration-first": MaxDurationFirst,
    "search": SearchAttacker,
}
DEFENDERS: dict[str, Callable[..., ScriptedPolicy]] = {
    "fixed-dwell": FixedDwell,
    "corollary1": Corollary1Aligned,
    "attack-aware": AttackAwareDeferral,
    "hold-while-jammed": HoldWhileJammed,
    "never": NeverSwitch,
}


def _make(table: dict[str, Callable[..., ScriptedPolicy]], what: str, name: str,
          kw: dict[str, Any]) -> ScriptedPolicy:
    if name not in table:
        raise KeyError(f"unknown {what} {name!r}; choose from {sorted(table)}")
    try:
        return table[name](**kw)
    except TypeError as e:
        raise TypeError(f"{what} {name!r}: bad keyword arguments {kw}: {e}") from None


def make_attacker(name: str, **kw: Any) -> ScriptedPolicy:
    """A scripted attacker by name (see :data:`ATTACKERS`)."""
    return _make(ATTACKERS, "attacker", name, kw)


def make_defender(name: str, **kw: Any) -> ScriptedPolicy:
    """A scripted defender by name (see :data:`DEFENDERS`)."""
    return _make(DEFENDERS, "defender", name, kw)


__all__ = [
    "ATTACKERS", "DEFENDERS", "AttackAwareDeferral", "Corollary1Aligned", "FixedDwell",
    "HoldWhileJammed", "MaxDurationFirst", "NeverSwitch", "NoAttack", "PeriodicAtLimit",
    "RandomWithinBudget", "ScriptedPolicy",
    "SearchAttacker", "SwitchAware", "budget_cycle", "make_attacker", "make_defender",
]
