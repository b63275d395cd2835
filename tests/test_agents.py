"""Scripted baselines: predict interface, masks, budgets."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import swq_gym  # noqa: F401
from swq_gym.experiments._common import agents_module

agents = agents_module()


def _run(env_id: str, policy, seed: int = 0, **kw):
    env = gym.make(env_id, **kw)
    policy.bind(env)
    obs, _ = env.reset(seed=seed)
    policy.reset(seed)
    blocked = 0
    actions = []
    while True:
        m = env.unwrapped.action_masks()
        a, state = policy.predict(obs, action_masks=m)
        assert state is None
        a = int(a)
        assert m[a], "a masked action was returned"
        actions.append(a)
        obs, _, te, tr, info = env.step(a)
        blocked += info.get("budget_violation_blocked", False) or info.get("switch_blocked",
                                                                            False)
        if te or tr:
            break
    return env, actions, blocked


@pytest.mark.parametrize("name", sorted(agents.ATTACKERS))
@pytest.mark.parametrize("env_id", ["SwqDoS-Strategy1-v0", "SwqDoS-Strategy2-v0",
                                    "SwqDoS-Strategy4TT-v0"])
def test_attackers_respect_masks_and_budget(name, env_id):
    env, actions, blocked = _run(env_id, agents.make_attacker(name), seed=3)
    assert blocked == 0
    u = env.unwrapped
    tr = u.trace()
    assert u.cfg.budget.check(tr.dos, tr.t[-1], tr.system.tau_s).ok
    assert sum(actions) == int((~tr.delivered[: tr.n_steps]).sum())


def test_attack_strength_ordering():
    jams = {n: sum(_run("SwqDoS-Strategy1-v0", agents.make_attacker(n), 1)[1])
            for n in ("none", "periodic", "max-duration-first")}
    assert jams["none"] == 0 < jams["periodic"]
    assert jams["max-duration-first"] > 0


def test_random_is_seeded():
    a1 = _run("SwqDoS-Strategy1-v0", agents.make_attacker("random"), 5)[1]
    a2 = _run("SwqDoS-Strategy1-v0", agents.make_attacker("random"), 5)[1]
    a3 = _run("SwqDoS-Strategy1-v0", agents.make_attacker("random"), 6)[1]
    assert a1 == a2 and a1 != a3


def test_budget_cycle():
    from swq_gym.scenarios import make_budget

    assert agents.budget_cycle(make_budget(tau_D=1.2, T=1.5), 0.05) == (24, 16, 0)
    assert agents.budget_cycle(make_budget(n_min=10, n_max=4), 0.1) == (14, 4, 10)
    assert agents.budget_cycle(make_budget(tau_D=6, T=12, max_length=3), 0.05)[1] == 3


def test_switch_aware_needs_full_obs():
    env = gym.make("SwqDoS-Strategy1-v0", obs="channel")
    with pytest.raises(ValueError, match="full observation"):
        agents.make_attacker("switch-aware").bind(env)


def test_switch_aware_jams_during_asynchrony():
    env = gym.make("SwqDoS-Strategy1-v0")
    pol = agents.make_attacker("switch-aware", lead=0).bind(env)
    names = env.unwrapped.feature_names
    obs = np.zeros(len(names), dtype=np.float32)
    obs[names.index("plant_mode1")] = 1
    obs[names.index("controller_mode2")] = 1
    assert int(pol.predict(obs)[0]) == 1
    assert int(pol.predict(obs, action_masks=[True, False])[0]) == 0
    obs[names.index("controller_mode2")] = 0
    obs[names.index("controller_mode1")] = 1
    assert int(pol.predict(obs)[0]) == 0


def test_batched_predict():
    pol = agents.make_attacker("periodic", period=4, duration=2)
    obs = np.zeros((3, 17), dtype=np.float32)
    masks = np.array([[True, True], [True, False], [True, True]])
    a, _ = pol.predict(obs, action_masks=masks)
    assert a.tolist() == [1, 0, 1]


@pytest.mark.parametrize("name", sorted(agents.DEFENDERS))
def test_defenders_respect_masks(name):
    env, actions, blocked = _run("SwqDoSDefender-Strategy1-v0", agents.make_defender(name),
                                 seed=2, attacker="greedy")
    assert blocked == 0
    assert (sum(actions) == 0) if name == "never" else (sum(actions) > 0)
    sw = env.unwrapped.trace().switching
    sw.check_dwell(env.unwrapped.cfg.tau_d * (1 - 1e-9))


def test_attack_aware_defers_more_than_corollary():
    n_cor = sum(_run("SwqDoSDefender-Strategy1-v0", agents.make_defender("corollary1"), 4,
                     attacker="random")[1])
    n_aw = sum(_run("SwqDoSDefender-Strategy1-v0", agents.make_defender("attack-aware",
                                                                        window=5), 4,
                    attacker="random")[1])
    assert n_aw <= n_cor


def test_registry_errors():
    with pytest.raises(KeyError, match="unknown attacker"):
        agents.make_attacker("nope")
    with pytest.raises(TypeError, match="bad keyword"):
        agents.make_attacker("none", foo=1)
    with pytest.raises(ValueError):
        agents.make_attacker("random", p_start=2.0)
