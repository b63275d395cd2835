"""The scripted attackers are defined once (swq_gym/attackers.py, issue 28 item 4): the defender
env's opponents, ``agents`` and the sweeps use the same table objects as their defaults, and
the same name jams the same periods everywhere."""

from __future__ import annotations

import importlib

import gymnasium as gym
import numpy as np
import pytest

import agents
import swq_gym  # noqa: F401 - registers the ids
from swq_gym import attackers
from swq_gym.attackers import ATTACKER_NAMES, SCRIPTED, budget_cycle, scripted
from swq_gym.envs.opponents import SCRIPTED_ATTACKERS
from swq_gym.errors import OptionError
from swq_gym.scenarios import make_budget

sweep = importlib.import_module("swq_gym.experiments.sweep")  # the package exports sweep()
STEPS = 60
#: the defender env's engines: the reference rows and the compiled kernel
ENGINES = ("reference", "compiled")


def test_every_name_everywhere() -> None:
    assert ATTACKER_NAMES == ("none", "periodic", "random", "switch-aware",
                              "max-duration-first", "search")
    assert tuple(agents.ATTACKERS) == ATTACKER_NAMES
    assert set(ATTACKER_NAMES) <= set(SCRIPTED_ATTACKERS)
    assert sweep.SWEEP_ATTACKERS == ATTACKER_NAMES
    assert sweep.CORE_ATTACKERS == tuple(SCRIPTED)
    assert sweep.SEARCH_CANDIDATES == agents.SearchAttacker.CANDIDATES


@pytest.mark.parametrize("name", list(SCRIPTED))
def test_defaults_are_the_same_object(name: str) -> None:
    """Without parameters, the env opponent and the agents' attacker hold the table's object."""
    rule = SCRIPTED[name]
    assert scripted(name) is rule
    assert agents.make_attacker(name).rule is rule
    assert SCRIPTED_ATTACKERS[name]().rule is rule


def test_parameters_over_defaults() -> None:
    r = scripted("random", p_start=0.3)
    assert (r.p_start, r.p_continue) == (0.3, SCRIPTED["random"].p_continue)
    assert agents.make_attacker("random", p_start=0.3).rule == r
    assert SCRIPTED_ATTACKERS["random"](p_start=0.3).rule == r
    assert scripted("greedy") is SCRIPTED["max-duration-first"]


@pytest.mark.parametrize(("name", "params", "message"), [
    ("random", {"p_start": 2.0}, "p_start must be in"),
    ("random", {"rate": 1}, "has no parameter 'rate'"),
    ("periodic", {"period": 0}, "period must be an integer >= 1"),
    ("periodic", {"offset": 1.5}, "offset must be an integer"),
    ("switch-aware", {"lead": -1}, "lead must be an integer >= 0"),
    ("none", {"lead": 1}, "its parameters: none"),
    ("nope", {}, "unknown scripted attacker 'nope'"),
])
def test_bad_parameters(name: str, params: dict, message: str) -> None:
    with pytest.raises(OptionError, match=message):
        scripted(name, **params)


def test_periodic_cycle_needs_duration_within_period() -> None:
    with pytest.raises(OptionError, match="0 < duration <= period"):
        scripted("periodic", period=4, duration=5).cycle(None, 0.05)
    assert scripted("periodic").cycle(make_budget(n_min=10, n_max=4), 0.1) == (14, 4, 10)
    assert budget_cycle(make_budget(tau_D=1.2, T=1.5), 0.05) == (24, 16, 0)


def _defender_jams(name: str, engine: str) -> list[bool]:
    """Jams of the defender env's opponent ``name`` against a defender that never switches."""
    env = gym.make("SwqDoSDefender-Strategy1-v0", attacker=name, engine=engine,
                   max_episode_steps=STEPS)
    env.reset(seed=3)
    out = []
    for _ in range(STEPS):
        _, _, term, trunc, info = env.step(0)
        out.append(bool(info["jammed"]))
        if term or trunc:
            break
    env.close()
    return out


def _attacker_jams(name: str) -> list[bool]:
    """Jams of ``agents.make_attacker(name)`` on the attacker env (same budget)."""
    env = gym.make("SwqDoS-Strategy1-v0", obs="full", max_episode_steps=STEPS)
    pol = agents.make_attacker(name).bind(env)
    obs, _ = env.reset(seed=3)
    pol.reset(3)
    out = []
    for _ in range(STEPS):
        a, _ = pol.predict(obs, action_masks=env.unwrapped.action_masks())
        obs, _, term, trunc, info = env.step(int(np.asarray(a).reshape(-1)[0]))
        out.append(bool(info["jammed"]))
        if term or trunc:
            break
    env.close()
    return out


@pytest.mark.parametrize("name", ["none", "periodic", "max-duration-first"])
def test_same_jams_in_defender_env_agents_and_sweep(name: str) -> None:
    """Attackers whose wish depends on the period and the budget only jam the same periods as
    the defender env's opponent (both engines), as ``agents``' attacker, and in the sweep."""
    ref = _attacker_jams(name)
    for engine in ENGINES:
        d = _defender_jams(name, engine)
        m = min(len(d), len(ref))
        assert m > STEPS // 2 and d[:m] == ref[:m], engine
    _, lost = sweep._run_task({"strategy": "S1", "attacker": name, "seed": 0})
    assert lost[:len(ref)].tolist() == ref
    if name != "none":
        assert any(ref)


def test_random_same_draws_same_jams() -> None:
    """The agents' random attacker and the sweep's draw once a period and apply the same rule:
    with the sweep's generator in the agents' row, both jam the same periods."""
    _, lost = sweep._run_task({"strategy": "S1", "attacker": "random", "seed": 4})
    env = gym.make("SwqDoS-Strategy1-v0", max_episode_steps=STEPS)
    pol = agents.make_attacker("random").bind(env)
    obs, _ = env.reset(seed=4)
    pol.reset(4)
    pol._row(0)["rng"] = np.random.default_rng([4, 1])  # the sweep's stream for seed 4
    jams = []
    for _ in range(STEPS):
        a, _ = pol.predict(obs, action_masks=env.unwrapped.action_masks())
        obs, _, term, trunc, info = env.step(int(np.asarray(a).reshape(-1)[0]))
        jams.append(bool(info["jammed"]))
        if term or trunc:
            break
    env.close()
    assert lost[:len(jams)].tolist() == jams
    assert 0 < sum(jams) < len(jams)


def test_module_docstring_states_the_random_defaults() -> None:
    r = SCRIPTED["random"]
    assert f"{r.p_start}, {r.p_continue}" in (attackers.__doc__ or "")
