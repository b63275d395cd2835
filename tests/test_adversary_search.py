"""The search attacker: receding exact search, the episode planner, the defender env's
opponent, the sweep, and the comparison statistics."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import swq_gym  # noqa: F401
from swq_gym.adversary.attack import AttackSetting
from swq_gym.adversary.rollout import periods_of
from swq_gym.adversary.search import SearchPolicy, Shadow, fresh_shadow, search_episode
from swq_gym.errors import OptionError
from swq_gym.experiments._common import agents_module
from swq_gym.experiments.stats import mean_ci, ratio_ci, separated
from swq_gym.timing import FrequencyDurationBudget, SwitchingSignal

agents = agents_module()
FD = FrequencyDurationBudget(tau_D=1.2, T=1.5, n0=1.0, kappa=0.5)


def _episode(env_id: str, policy, seed: int) -> tuple[float, list[int]]:
    env = gym.make(env_id)
    policy.bind(env)
    obs, _ = env.reset(seed=seed)
    policy.reset(seed)
    x0 = float(env.unwrapped.rows.norm[0])
    jams = []
    while True:
        a, _ = policy.predict(obs, action_masks=env.unwrapped.action_masks())
        obs, _, te, tr, info = env.step(int(a))
        jams.append(int(info["jammed"]))
        if te or tr:
            break
    u = env.unwrapped
    assert u.cfg.budget.check(u.trace().dos, u.trace().t[-1], u.cfg.tau_s).ok
    return math.log(float(u.rows.norm[0]) / x0), jams


@pytest.mark.parametrize("seed", [0, 1])
def test_episode_search_does_at_least_as_much_damage_as_every_scripted_attacker(seed):
    search = agents.make_attacker("search", horizon=4)
    d_search, _ = _episode("SwqDoS-Strategy1-v0", search, seed)
    played = search.last_plan["played"]
    assert search.last_plan["damage"][played] == d_search  # the env replays the plan exactly
    for name in ("periodic", "random", "switch-aware", "max-duration-first"):
        d, _ = _episode("SwqDoS-Strategy1-v0", agents.make_attacker(name), seed)
        assert d <= d_search, name


def test_receding_search_is_deterministic_and_keeps_the_budget():
    a = _episode("SwqDoS-Strategy3-v0", agents.make_attacker("search", horizon=3,
                                                             plan="receding"), 2)
    b = _episode("SwqDoS-Strategy3-v0", agents.make_attacker("search", horizon=3,
                                                             plan="receding"), 2)
    assert a == b and sum(a[1]) > 0


def test_shadow_follows_the_env_bit_for_bit_on_the_rows_core():
    env = gym.make("SwqDoS-Strategy1-v0", engine="reference")
    att = agents.make_attacker("search", horizon=2, plan="receding").bind(env)
    obs, _ = env.reset(seed=4)
    att.reset(4)
    for _ in range(60):
        a, _ = att.predict(obs, action_masks=env.unwrapped.action_masks())
        obs, *_ = env.step(int(a))
    att.predict(obs, action_masks=np.array([True, True]))
    sh = att._shadows[0]
    loop = env.unwrapped.rows.loops[0]
    assert sh.k == loop.k
    assert np.array_equal(sh.row.x[:, 0], loop.x)  # BatchLoop row = ClosedLoop


def test_search_policy_keeps_its_budget_when_indifferent():
    # no switch ahead and an exact predictor: jamming now gains nothing within the horizon
    sh = fresh_shadow("A", "S1", 3, FD)
    pers = periods_of(SwitchingSignal(0, np.empty(0), np.empty(0, dtype=np.int64)), 0.05, 0, 4)
    pol = SearchPolicy(4, tol=math.inf)
    assert pol.act(sh, pers) == 0
    with pytest.raises(OptionError, match="horizon"):
        SearchPolicy(0)
    with pytest.raises(OptionError, match="objective"):
        SearchPolicy(3, "noise")
    with pytest.raises(RuntimeError, match="period"):
        Shadow.step(sh, False, pers[2])


def test_search_episode_over_a_setting():
    sw = SwitchingSignal(0, np.array([0.52]), np.array([1]))
    s = AttackSetting.make("A", "S1", 3, sw, FD)
    jam = search_episode(s, 30, SearchPolicy(4))
    assert jam.shape == (30,)
    s.check_budget(jam)


def test_defender_env_takes_the_search_opponent():
    env = gym.make("SwqDoSDefender-Strategy1-v0", attacker="search",
                   attacker_kwargs={"horizon": 3}, t_end=3.0)
    env.reset(seed=0)
    for _ in range(20):
        *_, info = env.step(1)
    tr = env.unwrapped.trace()
    assert env.unwrapped.cfg.budget.check(tr.dos, tr.t[-1], tr.system.tau_s).ok


def test_sweep_search_is_the_strongest_row():
    from swq_gym.experiments.sweep import SEARCH_CANDIDATES, run_batch, run_task

    task = {"strategy": "S3", "attacker": "search", "seed": 0, "tau_D": 20.0, "T": 20.0}
    r = run_task(task)
    assert r["attacker"] == "search" and r["budget_ok"]
    for c in SEARCH_CANDIDATES:
        assert run_task({**task, "attacker": c})["log10_final_over_x0"] <= \
            r["log10_final_over_x0"]
    assert run_batch([task])[0] == r


def test_statistics():
    rng = np.random.default_rng(0)
    a = mean_ci(list(rng.normal(1.0, 0.1, 40)))
    b = mean_ci(list(rng.normal(0.0, 0.1, 40)))
    assert a["low"] < a["mean"] < a["high"] and separated(a, b) == 1 and separated(b, a) == -1
    c = mean_ci(list(rng.normal(0.02, 0.1, 40)))
    assert separated(b, c) == 0
    assert mean_ci([1.0, math.inf, 2.0, 3.0])["n_nonfinite"] == 1
    r = ratio_ci([0.5, 0.4, 0.6, 0.5], [1.0, 0.9, 1.1, 1.0])
    assert r["value"] == pytest.approx(0.5) and r["low"] <= 0.5 <= r["high"]
    assert math.isnan(ratio_ci([1.0, 2.0], [0.0, 0.0])["value"])


def test_duel_takes_the_search_baseline(tmp_path):
    from swq_gym.experiments.train import duel

    out = duel("S1", rounds=1, timesteps=128, seed=0, run_dir=tmp_path / "duel",
               eval_episodes=2, progress=False, baseline="search", env_kwargs={"t_end": 2.0})
    e = out["log"][0]
    assert out["baseline"] == "search"
    assert e["damage_previous_attacker"] == e["damage_search"]  # A_0 is the search attacker


def test_too_few_episodes_give_no_interval():
    from swq_gym.experiments.stats import fmt_ci

    d = mean_ci([1.0, 2.0])
    assert math.isnan(d["low"]) and d["mean"] == 1.5 and "not enough episodes" in fmt_ci(d)
    assert separated(d, mean_ci([5.0, 6.0, 7.0, 8.0])) == 0


def test_the_episode_plan_uses_the_envs_own_time_limit():
    env = gym.make("SwqDoS-Strategy1-v0", t_end=3.0, max_episode_steps=60)
    att = agents.make_attacker("search", horizon=3).bind(env)
    obs, _ = env.reset(seed=1)
    att.reset(1)
    x0 = float(env.unwrapped.rows.norm[0])
    n = 0
    while True:
        a, _ = att.predict(obs, action_masks=env.unwrapped.action_masks())
        obs, _, te, tr, _ = env.step(int(a))
        n += 1
        if te or tr:
            break
    assert n == 60
    played = att.last_plan["played"]
    assert att.last_plan["damage"][played] == math.log(float(env.unwrapped.rows.norm[0]) / x0)


@pytest.mark.parametrize("attacker", sorted(agents.ATTACKERS))
def test_the_defender_env_takes_every_scripted_attacker(attacker):
    kw = {"horizon": 3} if attacker == "search" else {}
    env = gym.make("SwqDoSDefender-Strategy1-v0", attacker=attacker, attacker_kwargs=kw,
                   t_end=3.0, max_episode_steps=60)
    env.reset(seed=0)
    done = False
    while not done:
        *_, te, tr, _ = env.step(int(env.unwrapped.action_masks()[1]))
        done = te or tr
    t = env.unwrapped.trace()
    assert env.unwrapped.cfg.budget.check(t.dos, t.t[-1], t.system.tau_s).ok
