"""The scripted defenders of agents/defenders.py behave as named (issue 17)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import swq_gym  # noqa: F401
from swq_gym.experiments._common import agents_module

agents = agents_module()
S1 = "SwqDoSDefender-Strategy1-v0"


def _play(env_id: str, name: str, seed: int = 0, **kw):
    """(obs before each step, mask, action, info) for one episode of a scripted defender."""
    env = gym.make(env_id, **kw)
    pol = agents.make_defender(name).bind(env)
    obs, _ = env.reset(seed=seed)
    pol.reset(seed)
    out = []
    while True:
        m = env.unwrapped.action_masks()
        a, _ = pol.predict(obs, action_masks=m)
        nxt, _, term, trunc, info = env.step(int(a))
        out.append((obs, m, int(a), info))
        obs = nxt
        if term or trunc:
            return env, out


@pytest.mark.parametrize("obs", ["realistic", "full"])
def test_hold_while_jammed_switches_only_after_an_ack(obs: str) -> None:
    # demands that change often, a dwell that allows them, the greedy jammer's long bursts
    env, steps = _play(S1, "hold-while-jammed", attacker="max-duration-first", obs=obs,
                       tau_d=0.5, mission_gap=(0.5, 1.0))
    last_ack = 1.0
    held, switched = 0, 0
    for k, (_, mask, a, info) in enumerate(steps):
        if mask[1]:
            if last_ack > 0.5:
                assert a == 1, f"k = {k}: allowed, last packet acknowledged, but it held"
                switched += 1
            else:
                assert a == 0, f"k = {k}: switched while the last packet was lost"
                held += 1
        last_ack = 0.0 if info["jammed"] else 1.0
    assert held > 0 and switched > 0


def test_hold_while_jammed_reads_only_acks() -> None:
    names = gym.make(S1).unwrapped.feature_names
    pol = agents.make_defender("hold-while-jammed", window=3).bind(gym.make(S1))
    assert [names[i] for i in pol._acks] == ["ack_t-1", "ack_t-2", "ack_t-3"]
    with pytest.raises(ValueError, match="window must be an integer >= 1"):
        agents.make_defender("hold-while-jammed", window=0)


def test_hold_while_jammed_without_ack_is_switch_asap() -> None:
    """Strategy 4 has no ACK: the operator cannot see the channel."""
    env_id = "SwqDoSDefender-Strategy4TT-v0"
    _, a = _play(env_id, "hold-while-jammed", attacker="max-duration-first")
    _, b = _play(env_id, "corollary1", attacker="max-duration-first")
    assert [s[2] for s in a] == [s[2] for s in b]
    assert any(s[2] for s in a)


def test_baselines_named_by_the_issue_exist() -> None:
    assert {"never", "corollary1", "hold-while-jammed"} <= set(agents.DEFENDERS)
    _, steps = _play(S1, "never", attacker="none")
    assert not any(s[2] for s in steps)
    _, steps = _play(S1, "corollary1", attacker="max-duration-first")
    assert all(s[2] == int(s[1][1]) for s in steps)  # switches whenever allowed
    assert np.sum([s[2] for s in steps]) > 0
