"""The defender env (issue 17): the realistic observation holds no plant state, its bounds hold,
the checkers pass with both presets, the reward is the documented formula, bad options name the
culprit."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import swq_gym  # noqa: F401
from swq_gym.envs import DEFENDER_IDS, registered_ids
from swq_gym.errors import OptionError

S1 = "SwqDoSDefender-Strategy1-v0"
DEFENDERS = [i for i in registered_ids() if i in DEFENDER_IDS.values()]
#: Names that would leak the plant state, the controller's internals or the attacker's state.
HIDDEN = ("x1", "controller_mode1", "log10_enc_range", "budget", "jamming", "since_attack")


class JamPeriods:
    """Jams exactly the periods in ``ks`` (with ``budget="none"`` nothing cuts them)."""

    def __init__(self, *ks: int) -> None:
        self.ks = set(ks)

    def act(self, core, rows):
        return np.array([core.k[i] in self.ks for i in range(core.B)])


def _quiet_make(env_id: str, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return gym.make(env_id, **kw)


# --------------------------------------------------------------------------- observation
def test_realistic_is_the_default_and_names_only_what_the_operator_sees() -> None:
    u = gym.make(S1).unwrapped
    names = u.feature_names
    assert u.opts.obs == "realistic"
    assert names == (*[f"ack_t-{j}" for j in range(8, 0, -1)], "since_loss", "since_ack",
                     "informed",
                     "plant_mode1", "plant_mode2", "demanded_mode1", "demanded_mode2",
                     "since_switch", "dwell_ok", "time")
    assert not any(h in n for n in names for h in HIDDEN)
    # without ACK (S4, Network ii) the operator learns nothing of its channel
    s4 = gym.make("SwqDoSDefender-Strategy4TT-v0", ack_history=3).unwrapped.feature_names
    assert not any(n.startswith(("ack", "since_loss", "since_ack", "informed")) for n in s4)
    assert gym.make(S1, ack_history=3).unwrapped.feature_names[:3] == (
        "ack_t-3", "ack_t-2", "ack_t-1")


def test_realistic_obs_is_blind_to_the_plant_state() -> None:
    """Two loops from different initial states, with the same mission, channel and switches,
    give the same observations step by step (while their states and rewards differ)."""
    kw = {"attacker": JamPeriods(*range(130, 150), *range(300, 303)), "budget": "none",
          "mission": [0] * 125 + [1] * 200 + [0] * 300, "max_episode_steps": 400,
          "reward": "growth"}
    a = gym.make(S1, **kw)
    b = gym.make(S1, x0=[3.0, -0.2, 0.1, 2.0], **kw)
    oa, _ = a.reset(seed=3)
    ob, _ = b.reset(seed=3)
    rewards = []
    for k in range(400):
        assert np.array_equal(oa, ob), f"observations differ at k = {k}"
        act = int(a.unwrapped.action_masks()[1] and oa[7] > 0.5)  # hold while jammed
        oa, ra, *_ = a.step(act)
        ob, rb, *_ = b.step(act)
        rewards.append(ra - rb)
    assert not np.allclose(a.unwrapped.rows.x[0], b.unwrapped.rows.x[0])
    assert any(abs(r) > 1e-9 for r in rewards)
    # and the observation function never reads the state: overwrite it, nothing changes
    c = a.unwrapped.rows
    before = c.obs_row(0)
    c.x[0] = np.full(4, 1e6)
    c.ctrl[0] = 1 - c.ctrl[0]
    c.enc_range[0] = 1e-9
    assert c.obs_row(0) == before


def test_informed_means_the_controller_runs_the_plant_mode() -> None:
    """``informed`` comes from the operator's own switches and ACKs; when it is set the
    controller runs the plant's mode (unset, it may too: a switch back to the mode the
    controller never left)."""
    env = gym.make(S1, attacker="max-duration-first", mission_gap=(0.3, 0.6), tau_d=0.3)
    env.reset(seed=0)
    u = env.unwrapped
    c, i_inf = u.rows, u.feature_names.index("informed")
    seen = set()
    for _ in range(600):
        obs, _, term, trunc, _ = env.step(1)
        inf = bool(obs[i_inf])
        if inf:
            assert c.ctrl[0] == c.plant[0]
        seen.add((inf, c.ctrl[0] == c.plant[0]))
        if term or trunc:
            break
    assert {(True, True), (False, False)} <= seen


@pytest.mark.parametrize("env_id", ["SwqDoSDefender-Strategy1-v0",
                                    "SwqDoSDefender-Strategy3-v0",
                                    "SwqDoSDefender-Strategy4TT-v0"])
@pytest.mark.parametrize("obs", ["realistic", "full"])
def test_observations_stay_inside_their_box(env_id: str, obs: str) -> None:
    env = gym.make(env_id, obs=obs, attacker="max-duration-first", max_episode_steps=250)
    space = env.observation_space
    o, _ = env.reset(seed=1)
    rng = np.random.default_rng(0)
    for _ in range(250):
        assert o.dtype == np.float32 and space.contains(o), o
        o, _, term, trunc, _ = env.step(int(rng.integers(0, 2)))
        if term or trunc:
            break
    i = env.unwrapped.feature_names.index("time")
    assert 0.0 < o[i] <= 1.0


@pytest.mark.parametrize("env_id", DEFENDERS)
def test_checkers_pass_with_the_full_preset(env_id: str) -> None:
    env = _quiet_make(env_id, obs="full")
    gym_check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(_quiet_make(env_id, obs="full"), warn=True, skip_render_check=True)


@pytest.mark.parametrize("env_id", ["SwqDoSDefender-Strategy1-v0",
                                    "SwqDoSDefender-Strategy4ET-v0"])
def test_checkers_pass_with_a_short_ack_history(env_id: str) -> None:
    if env_id not in DEFENDERS:
        pytest.skip(f"{env_id} not registered")
    gym_check_env(_quiet_make(env_id, ack_history=2).unwrapped, skip_render_check=True)
    sb3_check_env(_quiet_make(env_id, ack_history=2), warn=True, skip_render_check=True)


# --------------------------------------------------------------------------- reward
def test_excess_reward_by_hand() -> None:
    """Periods 0-2 by hand: a jammed period with the plant held, a switch (to the demand of
    t_1), a held period; the twin is a fresh loop stepped with every packet delivered."""
    w, lw, sc = 2.5, 1.5, 0.3
    env = gym.make(S1, attacker=JamPeriods(0, 1), budget="none", mission=[0] + [1] * 599,
                   dwell_from_start=False, state_weight=w, lag_weight=lw, switch_cost=sc,
                   saturation_penalty=0.7)
    env.reset(seed=0)
    u = env.unwrapped
    c, tau = u.rows, u.cfg.tau_s
    twin = u.cfg.new_loop()
    log_n = math.log(c.norm[0])
    log_t = math.log(np.max(np.abs(twin.x)))
    for k, (action, mode, switched) in enumerate([(0, 0, False), (1, 1, True), (0, 1, False)]):
        demand = c.demand[0]
        _, r, *_, info = env.step(action)
        twin.step(False, mode, (), switched)
        g = math.log(c.norm[0]) - log_n
        g_twin = math.log(np.max(np.abs(twin.x))) - log_t
        log_n, log_t = math.log(c.norm[0]), math.log(np.max(np.abs(twin.x)))
        lag = lw * tau if mode != demand else 0.0
        expected = -w * (g - g_twin) - lag - (sc if switched else 0.0)
        terms = info["reward_terms"]
        assert info["switched"] is switched and info["jammed"] is (k < 2)
        assert terms["saturation"] == 0.0 and terms["divergence"] == 0.0
        assert r == pytest.approx(expected, rel=1e-9, abs=1e-12)
        assert r == pytest.approx(sum(terms.values()), rel=1e-12, abs=1e-15)
    # period 0: the demand (mode 1 from t_1) was not there yet: no lag; jammed: excess growth
    # period 1: switched at t_1 while jammed (asynchrony), no lag


@pytest.mark.parametrize("robust", [{}, {"disturbance": 0.01, "noise": 1e-3}])
def test_attack_free_excess_is_zero_and_lag_is_all_that_costs(robust: dict) -> None:
    """The twin draws the row's own disturbance and noise, so without attack it is the row."""
    from swq_gym.envs.defender import DEFENDER_KWARGS

    if not set(robust) <= DEFENDER_KWARGS:
        pytest.skip("no robustness options here")
    env = gym.make(S1, attacker="none", mission=[0] * 50 + [1] * 550, max_episode_steps=200,
                   **robust)
    env.reset(seed=0)
    total: dict[str, float] = {}
    for _ in range(200):
        *_, info = env.step(0)  # never switch: lag from k = 50 on
        for n, v in info["reward_terms"].items():
            total[n] = total.get(n, 0.0) + v
    assert total["state"] == 0.0
    assert total["lag"] == pytest.approx(-1.0 * 0.05 * 150)


def test_growth_and_quadratic_state_terms() -> None:
    for reward in ("growth", "quadratic"):
        env = gym.make(S1, reward=reward, state_weight=3.0, attacker="greedy",
                       Q=np.diag([1.0, 2.0, 3.0, 4.0]), max_episode_steps=120)
        env.reset(seed=2)
        c = env.unwrapped.rows
        n0, states = c.norm[0], 0.0
        for _ in range(120):
            *_, info = env.step(0)
            s = info["reward_terms"]["state"]
            if reward == "quadratic":
                x = c.x[0]
                assert s == pytest.approx(-3.0 * 0.05 * float(x @ np.diag([1, 2, 3, 4.0]) @ x))
            states += s
        if reward == "growth":  # telescopes to minus the weighted damage
            assert states == pytest.approx(-3.0 * math.log(c.norm[0] / n0), rel=1e-9)


def test_saturation_is_charged() -> None:
    # Strategy 3 with the paper's printed constants (not valid bounds, NOTES.md): the state
    # leaves the quantizer's range and the quantizer clips
    env = gym.make("SwqDoSDefender-Strategy3-v0", attacker="none",
                   strategy_options={"constants": "paper"}, saturation_penalty=0.7,
                   max_episode_steps=120)
    env.reset(seed=0)
    seen = []
    for _ in range(120):  # the first clip comes at k = 107
        *_, term, _, info = env.step(0)
        seen.append(info["reward_terms"]["saturation"])
        if term:
            break
    assert -0.7 in seen and set(seen) <= {0.0, -0.7}


# --------------------------------------------------------------------------- bad options
@pytest.mark.parametrize(("kwargs", "message"), [
    ({"obs": "channel"}, r"obs must be one of \('realistic', 'full'\)"),
    ({"reward": "fun"}, r"reward must be one of \('excess', 'growth', 'quadratic'\)"),
    ({"ack_history": 0}, "ack_history must be an integer >= 1"),
    ({"ack_history": 2.5}, "ack_history must be an integer >= 1"),
    ({"ack_history": True}, "ack_history must be an integer >= 1"),
    ({"state_weight": -1.0}, "state_weight must be >= 0"),
    ({"saturation_penalty": float("nan")}, "saturation_penalty must be a finite number"),
    ({"switch_cost": "x"}, "switch_cost must be a finite number"),
    ({"lag_weight": -0.5, "divergence_penalty": -1}, "divergence_penalty, lag_weight must be"),
])
def test_bad_options_name_the_culprit(kwargs: dict, message: str) -> None:
    with pytest.raises(OptionError, match=message):
        gym.make(S1, **kwargs)
    with pytest.raises(OptionError, match=message):
        gym.make_vec(S1, num_envs=2, vectorization_mode="vector_entry_point", **kwargs)


# --------------------------------------------------------------------------- decision points
def test_decision_points_wrapper_keeps_the_return() -> None:
    """The wrapped env asks only where a switch is allowed and sums the periods between: a
    policy's return is the same on both."""
    from swq_gym.envs import DecisionPoints

    rule = lambda o: int(o[7] > 0.5)  # noqa: E731 - switch when the last packet arrived
    env = gym.make(S1, attacker="max-duration-first")
    o, _ = env.reset(seed=4)
    ret = 0.0
    while True:
        a = rule(o) if env.unwrapped.action_masks()[1] else 0
        o, r, term, trunc, _ = env.step(a)
        ret += r
        if term or trunc:
            break
    w = DecisionPoints(gym.make(S1, attacker="max-duration-first"))
    o, info = w.reset(seed=4)
    wret, periods, decisions = info["reward_before_first_decision"], 0, 0
    while True:
        assert w.unwrapped.action_masks()[1] and list(w.action_masks()) == [True, True]
        o, r, term, trunc, info = w.step(rule(o))
        wret, periods, decisions = wret + r, periods + info["periods"], decisions + 1
        if term or trunc:
            break
    assert wret == pytest.approx(ret, rel=1e-12, abs=1e-12)
    assert 0 < decisions < periods <= 600
