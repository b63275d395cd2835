"""The yardstick (swq_gym.adversary.yardstick, issue 26): the beams of several widths in one batch
equal separate beams bit for bit; the search keeps the budget; nothing the project has beats
it on the same seed (scripted attackers, the beams, the receding search, a seed of the
caller's); bad input is named."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import agents
import swq_gym  # noqa: F401  (registers the ids)
from agents.attackers import ScheduleAttacker, _rollout
from swq_gym.adversary.attack import AttackSetting
from swq_gym.adversary.exhaustive import beams, exhaustive
from swq_gym.adversary.rollout import fresh_rows, periods_of
from swq_gym.adversary.yardstick import (
    EFFORTS,
    Effort,
    builtin_seeds,
    moves,
    score_masks,
    strongest,
)
from swq_gym.errors import BudgetViolation, OptionError
from swq_gym.scenarios import make_budget
from swq_gym.systems import get
from swq_gym.timing import DoSSchedule, IntermittentBudget, SwitchingSignal

FD = make_budget(tau_D=1.2, T=1.5, n0=1, kappa=0.5)
SW_A = SwitchingSignal(0, np.array([0.93, 2.41]), np.array([1, 0]))


def _setting(strategy: str = "S1", system: str = "A", budget=FD, sw=SW_A, **opts):
    return AttackSetting.make(system, strategy, 3, sw, budget, options=opts)


@pytest.mark.parametrize("engine", ["batched", "compiled"])
@pytest.mark.parametrize("objective", ["growth", "margin"])
def test_beams_in_one_batch_equal_separate_beams(engine: str, objective: str) -> None:
    s = _setting()
    pers = periods_of(s.switching, s.tau_s, 0, 60)
    together = beams(fresh_rows("A", "S1", 3, engine=engine), pers, FD, s.tau_s,
                     (1, 3, 8, 32), objective)
    for w, r in together.items():
        alone = exhaustive(fresh_rows("A", "S1", 3, engine=engine), pers, FD, s.tau_s,
                           objective, beam=w)
        assert (r.jam, r.value, r.growth) == (alone.jam, alone.value, alone.growth)


def test_score_masks_equals_the_reference_replay() -> None:
    s = _setting()
    rng = np.random.default_rng(1)
    masks = np.zeros((3, 50), dtype=bool)
    masks[1, 5:9] = True
    masks[2] = rng.random(50) < 0.3
    sc = score_masks(s, masks, engine="batched")
    for i in range(3):
        lost_ok = FD.check(DoSSchedule.from_mask(masks[i], s.tau_s), 50 * s.tau_s, s.tau_s).ok
        assert bool(sc.admissible[i]) == lost_ok
        tr = s.replay(masks[i])
        x0, xK = np.max(np.abs(tr.x[0])), np.max(np.abs(tr.x[50]))
        assert sc.growth[i] == pytest.approx(math.log(xK / x0), rel=1e-12, abs=1e-12)


def test_strongest_beats_every_stage_and_keeps_the_budget() -> None:
    s = _setting()
    K = 120
    y = strongest(s, K, effort=EFFORTS["quick"])
    assert y.value >= max(y.by_method.values()) - 1e-12
    assert y.refinement[0] == max(y.by_method.values())
    assert all(b >= a for a, b in zip(y.refinement, y.refinement[1:]))
    FD.validate(DoSSchedule.from_mask(y.jam, s.tau_s), K * s.tau_s, s.tau_s)
    tr = s.replay(y.jam)
    xK = np.max(np.abs(tr.x[K]))
    assert y.growth == pytest.approx(math.log(xK / np.max(np.abs(tr.x[0]))), rel=1e-9)
    assert "beam" in y.as_dict()["searched"]


def test_a_stronger_seed_is_kept() -> None:
    """A seed of the caller's that beats the search's own stages becomes its start."""
    s = _setting()
    K = 80
    weak = Effort(beams=(1,), refine_rounds=0)
    first = strongest(s, K, effort=weak, builtin=False)
    strong = strongest(s, K, effort=EFFORTS["quick"])
    again = strongest(s, K, seeds={"mine": strong.jam}, effort=weak, builtin=False)
    assert again.value >= strong.value - 1e-12 >= first.value - 1e-12
    if strong.value > first.value:
        assert again.start == "seed:mine"


def test_moves_are_new_and_distinct() -> None:
    mask = np.zeros(40, dtype=bool)
    mask[5:9] = mask[20:22] = True
    m = moves(mask, np.random.default_rng(0), 64)
    assert m.shape[1] == 40 and 0 < m.shape[0] <= 64
    assert not np.any(np.all(m == mask, axis=1))
    assert np.unique(m, axis=0).shape[0] == m.shape[0]


def test_builtin_seeds_keep_the_budget() -> None:
    b = IntermittentBudget(10, 4)
    for name, m in builtin_seeds(b, 0.1, 200).items():
        assert b.check(DoSSchedule.from_mask(m, 0.1), 20.0, 0.1).ok, name


def test_errors_are_named() -> None:
    s = _setting()
    with pytest.raises(OptionError, match="effort must be one of"):
        strongest(s, 10, effort="huge")
    with pytest.raises(OptionError, match="beams"):
        Effort(beams=(0,))
    with pytest.raises(OptionError, match="refine_rounds"):
        Effort(refine_rounds=-1)
    with pytest.raises(OptionError, match="periods"):
        strongest(s, 0)
    with pytest.raises(OptionError, match="seed 'long'"):
        strongest(s, 5, seeds={"long": np.ones(9, bool)}, effort="quick")
    with pytest.raises(BudgetViolation, match="seed:greedy-by-hand"):
        strongest(s, 60, seeds={"greedy-by-hand": np.ones(60, bool)}, effort="quick")
    with pytest.raises(OptionError, match="masks"):
        score_masks(s, np.zeros((0, 5), bool))


# ------------------------------------------------------------------------------ in the envs
ENV_CASES = [("SwqDoS-Strategy1-v0", {"t_end": 6.0}), ("SwqDoS-Strategy3-v0", {"t_end": 6.0}),
             ("SwqDoS-Strategy4ET-v0", {"t_end": 12.0})]


@pytest.mark.parametrize("env_id,kw", ENV_CASES)
def test_nothing_beats_the_yardstick_on_the_same_seed(env_id: str, kw: dict) -> None:
    """Per seed: the yardstick's damage (measured in the env) is at least every scripted
    attacker's, the receding search's and the whole-episode beam's of every width of its
    effort (issue 26, 'Nothing the project has beats it')."""
    K = int(round(kw["t_end"] / get("A" if "4" not in env_id else "B").tau_s))
    env = gym.make(env_id, max_episode_steps=K, **kw)
    for seed in (3, 4):
        ys = agents.make_attacker("search", effort="quick").bind(env)
        d_y, jams = _rollout(env, ys, seed)
        assert ys.last_plan["damage"][ys.last_plan["played"]] == d_y
        for name in ("none", "periodic", "random", "max-duration-first"):
            d, _ = _rollout(env, agents.make_attacker(name).bind(env), seed)
            assert d <= d_y, (name, d, d_y)
        rec = agents.make_attacker("search", plan="receding", horizon=3).bind(env)
        d_rec, _ = _rollout(env, rec, seed)
        assert d_rec <= d_y + 1e-9
        # the whole-episode beams, scored in the env
        u = env.unwrapped
        cfg = u.cfg
        sw = agents.attackers.drawn_switching(u.rows, 0, cfg.initial_mode)
        for w in EFFORTS["quick"].beams:
            r = exhaustive(fresh_rows(cfg.system, cfg.strategy, cfg.N, cfg.initial_mode,
                                      engine="batched", **cfg.strategy_options),
                           periods_of(sw, cfg.tau_s, 0, K), cfg.budget, cfg.tau_s, beam=w)
            d_b, _ = _rollout(env, ScheduleAttacker(r.jam).bind(env), seed)
            assert d_b <= d_y + 1e-9, (w, d_b, d_y)
    env.close()


def test_search_attacker_takes_seeds_of_the_callers() -> None:
    env = gym.make("SwqDoS-Strategy1-v0", t_end=4.0, max_episode_steps=80)
    mine = np.zeros(80, dtype=bool)
    mine[10:20] = True
    att = agents.make_attacker("search", effort="quick",
                               seeds=lambda seed: {"mine": mine}).bind(env)
    _rollout(env, att, 0)
    assert "seed:mine" in att.last_plan["damage"]
    assert att.last_plan["damage"][att.last_plan["played"]] >= att.last_plan["damage"]["seed:mine"]
    assert "beam" in att.last_plan["searched"]
    with pytest.raises(ValueError, match="plan must be one of"):
        agents.make_attacker("search", plan="everything")
