"""The two-player game: PettingZoo's API tests on every strategy, zero-sum rewards, masks."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pettingzoo")

from pettingzoo.test import api_test, parallel_api_test  # noqa: E402

from swq_gym import game  # noqa: E402
from swq_gym.errors import OptionError  # noqa: E402

STRATEGIES = ["S1", "S1-cor", "S2", "S3", "S4-TT", "S4-ET"]


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_parallel_api(strategy):
    parallel_api_test(game.parallel_env(strategy=strategy, t_end=3.0), num_cycles=80)


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_aec_api(strategy):
    api_test(game.env(strategy=strategy, t_end=3.0), num_cycles=80, verbose_progress=False)


def test_zero_sum_masks_and_determinism():
    def play(seed):
        g = game.parallel_env(strategy="S1", t_end=4.0)
        obs, _ = g.reset(seed=seed)
        rng = np.random.default_rng(0)
        total, trace = {"attacker": 0.0, "defender": 0.0}, []
        while g.agents:
            acts = {a: int(rng.integers(0, 2)) for a in g.agents}
            obs, rew, term, trunc, info = g.step(acts)
            assert rew["attacker"] == -rew["defender"]
            for a in rew:
                total[a] += rew[a]
                if acts[a] == 1 and info[a]["blocked"]:
                    trace.append(a)
            for a in ("attacker", "defender"):
                m = obs[a]["action_mask"]
                assert m.dtype == np.int8 and m[0] == 1
        return total, trace

    t1, b1 = play(3)
    t2, b2 = play(3)
    assert t1 == t2 and b1 == b2
    assert t1["attacker"] == -t1["defender"]


def test_the_attacker_is_a_player():
    with pytest.raises(OptionError, match="player"):
        game.parallel_env(strategy="S1", attacker="greedy")
    g = game.parallel_env(strategy="S1", t_end=1.0)
    g.reset(seed=0)
    with pytest.raises(OptionError, match="missing"):
        g.step({"attacker": 1})
