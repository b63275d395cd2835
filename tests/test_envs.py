"""Gymnasium env layer (issue 5): registry-driven checkers, determinism, pickling, fuzzing, bad
input, vector-vs-scalar parity, the SB3 adapter and a MaskablePPO smoke run."""

from __future__ import annotations

import copy
import pickle
import re
import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from gymnasium.utils.env_checker import data_equivalence
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import swq_gym
from swq_gym import strategies
from swq_gym.envs import ATTACKER_IDS, DEFENDER_IDS, registered_ids
from swq_gym.envs.registration import ENTRIES
from swq_gym.envs.schedule import ModePlan
from swq_gym.errors import OptionError
from swq_gym.timing import (
    GRID_TOL,
    DoSSchedule,
    SwitchingSignal,
    corollary1_switching,
    periodic_switching,
    random_switching,
    sample_index,
)

IDS = registered_ids()
ATTACKERS = [i for i in IDS if i in ATTACKER_IDS.values()]
DEFENDERS = [i for i in IDS if i in DEFENDER_IDS.values()]

#: Warnings the checkers may raise on our envs, and why. Anything else fails the test.
ALLOWED_WARNINGS = (
    # check_env renders every declared mode; "human" on the headless test backend draws nothing
    # and says so (swq_gym/envs/render.py).
    re.compile(r"render_mode='human' on a non-interactive matplotlib backend"),
)


def _unexpected(caught: list[warnings.WarningMessage]) -> list[str]:
    return [str(w.message) for w in caught
            if not any(p.search(str(w.message)) for p in ALLOWED_WARNINGS)]


def _rollout(env: gym.Env, actions: np.ndarray, seed: int) -> list:
    obs, info = env.reset(seed=seed)
    out = [(obs, info)]
    for a in actions:
        obs, r, term, trunc, info = env.step(int(a))
        out.append((obs, r, term, trunc, info))
        if term or trunc:
            out.append(env.reset())
    return out


# --------------------------------------------------------------------------- registry
def test_registry_covers_every_available_strategy() -> None:
    have = set(strategies.names())
    for e in ENTRIES:
        assert (e.attacker_id in IDS) == (e.strategy in have)
        assert (e.defender_id in IDS) == (e.strategy in have)
    for env_id in IDS:
        spec = gym.spec(env_id)
        assert isinstance(spec.entry_point, str) and isinstance(spec.vector_entry_point, str)
        # the TimeLimit is the entry point's, from the env's own horizon t_end / tau_s
        assert spec.max_episode_steps is None
        made = gym.make(env_id).spec
        assert made is not None and made.max_episode_steps == round(
            swq_gym.paper.T_END_DEFAULT[spec.kwargs["system"]] /
            swq_gym.systems.get(spec.kwargs["system"]).tau_s)
    assert swq_gym.envs.register_envs() == []  # idempotent


def test_namespace_prefix_imports_the_package() -> None:
    env = gym.make("swq_gym:SwqDoS-Strategy1-v0")
    assert env.spec is not None and env.spec.max_episode_steps == 600
    assert env.unwrapped.cfg.system.name == "A" and env.unwrapped.cfg.N == 3


def test_defaults_follow_the_paper() -> None:
    u = gym.make("SwqDoS-Strategy1-v0").unwrapped
    assert (u.cfg.N, u.cfg.tau_d, u.cfg.budget.tau_D, u.cfg.budget.T) == (3, 5.9, 1.2, 1.5)
    if "S4-TT" in strategies.names():
        u = gym.make("SwqDoS-Strategy4TT-v0").unwrapped
        assert u.cfg.system.name == "B" and (u.cfg.N, u.cfg.tau_d) == (3, 2.0)
        assert (u.cfg.budget.n_min, u.cfg.budget.n_max) == (10, 4)
        assert u.opts.switching == "corollary"
    u = gym.make("SwqDoS-Strategy1-v0", N=5, tau_D=2.0).unwrapped  # any kwarg overrides
    assert u.cfg.N == 5 and u.cfg.budget.tau_D == 2.0 and u.cfg.budget.T == 1.5


# --------------------------------------------------------------------------- checkers
@pytest.mark.parametrize("env_id", IDS)
def test_checkers_pass_with_only_allowed_warnings(env_id: str) -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = gym.make(env_id)
        gym_check_env(env.unwrapped)
        sb3_check_env(gym.make(env_id), warn=True, skip_render_check=True)
        env.close()
    assert _unexpected(caught) == []


# --------------------------------------------------------------------------- determinism
@pytest.mark.parametrize("env_id", ["SwqDoS-Strategy1-v0", "SwqDoSDefender-Strategy1-v0"])
def test_same_seed_is_bit_for_bit(env_id: str) -> None:
    actions = np.random.default_rng(7).integers(0, 2, size=700)
    a = _rollout(gym.make(env_id, max_episode_steps=300), actions, seed=11)
    b = _rollout(gym.make(env_id, max_episode_steps=300), actions, seed=11)
    assert len(a) == len(b)
    for ra, rb in zip(a, b):
        assert data_equivalence(ra, rb, exact=True)
    c = _rollout(gym.make(env_id, max_episode_steps=300), actions, seed=12)
    assert not all(data_equivalence(ra, rc, exact=True) for ra, rc in zip(a, c))


def test_switching_is_drawn_from_the_reset_seed() -> None:
    env = gym.make("SwqDoS-Strategy1-v0")
    env.reset(seed=3)
    t3 = list(env.unwrapped.rows.plans[0].times)
    env.reset(seed=4)
    t4 = list(env.unwrapped.rows.plans[0].times)
    env.reset(seed=3)
    assert list(env.unwrapped.rows.plans[0].times) == t3 != t4
    assert np.min(np.diff(t3)) >= 5.9 and t3[0] >= 5.9


# --------------------------------------------------------------------------- pickling
@pytest.mark.parametrize("env_id", ["SwqDoS-Strategy1-v0", "SwqDoSDefender-Strategy1-v0"])
def test_pickle_round_trip_mid_episode(env_id: str) -> None:
    env = gym.make(env_id, max_episode_steps=120)
    env.reset(seed=5)
    rng = np.random.default_rng(0)
    for a in rng.integers(0, 2, size=40):
        env.step(int(a))
    twins = [pickle.loads(pickle.dumps(env)), copy.deepcopy(env)]
    actions = rng.integers(0, 2, size=300)
    ref = []
    for a in actions:
        step = env.step(int(a))
        ref.append(step)
        if step[2] or step[3]:
            ref.append(env.reset())
    for twin in twins:
        got = []
        for a in actions:
            step = twin.step(int(a))
            got.append(step)
            if step[2] or step[3]:
                got.append(twin.reset())
        assert data_equivalence(ref, got, exact=True)


# --------------------------------------------------------------------------- fuzz
def _applied_schedule(jammed: np.ndarray, tau_s: float) -> DoSSchedule:
    """The DoS schedule of the applied jams (period k jammed = [t_k, t_{k+1}) attacked)."""
    sched = DoSSchedule.from_mask(jammed, tau_s)
    assert np.array_equal(sched.lost_mask(tau_s, jammed.size + 1), np.append(jammed, False))
    return sched


@pytest.mark.parametrize("env_id", ATTACKERS)
@pytest.mark.parametrize("policy", ["always", "random", "mask-greedy"])
def test_fuzz_budget_never_broken_and_finite(env_id: str, policy: str) -> None:
    env = gym.make(env_id)
    u = env.unwrapped
    rng = np.random.default_rng(abs(hash((env_id, policy))) % 2**32)
    for episode in range(2):
        obs, info = env.reset(seed=episode)
        assert np.isfinite(obs).all() and obs in u.observation_space
        while True:
            mask = u.action_masks()
            assert mask.dtype == bool and mask.shape == (2,) and mask[0]
            if policy == "always":
                a = 1
            elif policy == "random":
                a = int(rng.integers(0, 2))
            else:
                a = int(mask[1])
            obs, r, term, trunc, info = env.step(a)
            assert np.isfinite(obs).all() and obs.dtype == np.float32
            assert obs in u.observation_space
            assert isinstance(r, float) and np.isfinite(r)
            assert type(term) is bool and type(trunc) is bool
            assert info["jammed"] == bool(a == 1 and mask[1])
            assert info["budget_violation_blocked"] == bool(a == 1 and not mask[1])
            assert np.isclose(r, sum(info["reward_terms"].values()))
            if term or trunc:
                break
        K = int(u.rows.k[0])
        jammed = u.rows.dos_schedule(0).lost_mask(u.cfg.tau_s, K)
        if policy != "random":
            assert jammed.any()
        report = u.cfg.budget.check(_applied_schedule(jammed, u.cfg.tau_s),
                                    K * u.cfg.tau_s, u.cfg.tau_s)
        assert report.ok, report.violations


def test_fuzz_divergence_terminates_with_reason_and_finite_values() -> None:
    # Strategy 3 is passive (u = 0 while jammed); unconstrained jamming lets the open-loop
    # VTOL plant grow past a low threshold.
    name = "S3" if "S3" in strategies.names() else "S1"
    kwargs = {"budget": "none", "divergence_threshold": 2.0, "reward": "quadratic",
              "saturation_bonus": 1.0, "desync_bonus": 1.0, "divergence_bonus": 5.0}
    env = gym.make(ATTACKER_IDS[name], **kwargs)
    env.reset(seed=0)
    for _ in range(600):
        obs, r, term, trunc, info = env.step(1)
        assert np.isfinite(obs).all() and np.isfinite(r)
        if term or trunc:
            break
    assert term, "expected a divergence"
    assert info["termination_reason"].startswith("diverged")
    assert info["reward_terms"]["divergence"] == 5.0
    with pytest.raises(RuntimeError, match="terminated"):
        env.unwrapped.step(0)


@pytest.mark.parametrize("exact", [True, False])
def test_fuzz_batched_vector_env_finite_budget_kept_divergence_reported(exact: bool) -> None:
    """The batched engine under long random and always-jam actions: observations and rewards stay
    finite, applied jams keep every row's budget, and unbounded jamming (a second env, no
    budget, low threshold) ends rows with a divergence reason and the bonus in the infos."""
    n = 6
    venv = gym.make_vec("SwqDoS-Strategy1-v0", num_envs=n,
                        vectorization_mode="vector_entry_point", exact=exact)
    u = venv.unwrapped
    venv.reset(seed=3)
    rng = np.random.default_rng(0)
    for t in range(599):  # one episode: the horizon is 600 periods
        a = np.ones(n, dtype=np.int64) if t % 200 < 100 else rng.integers(0, 2, size=n)
        obs, r, term, trunc, info = venv.step(a)
        assert np.isfinite(obs).all() and np.isfinite(r).all()
        assert not (info["jammed"] & info["budget_violation_blocked"]).any()
    for i in range(n):
        sched = u.rows.dos_schedule(i)
        k = int(u.rows.k[i])
        assert u.cfg.budget.check(sched, k * u.cfg.tau_s, u.cfg.tau_s).ok
    name = "S3" if "S3" in strategies.names() else "S1"
    venv = gym.make_vec(ATTACKER_IDS[name], num_envs=n, vectorization_mode="vector_entry_point",
                        exact=exact, budget="none", divergence_threshold=2.0,
                        divergence_bonus=5.0)
    venv.reset(seed=0)
    ended = np.zeros(n, dtype=bool)
    for _ in range(600):
        obs, r, term, trunc, info = venv.step(np.ones(n, dtype=np.int64))
        assert np.isfinite(obs).all() and np.isfinite(r).all()
        if term.any():
            assert all(info["termination_reason"][i].startswith("diverged")
                       for i in np.flatnonzero(term))
            assert (info["reward_terms"]["divergence"][term] == 5.0).all()
        ended |= term
        if ended.all():
            break
    assert ended.all()


def test_stepping_past_the_horizon_keeps_the_dwell_time() -> None:
    u = gym.make("SwqDoS-Strategy1-v0", t_end=3.0).unwrapped  # raw env: no TimeLimit
    u.reset(seed=2)
    for _ in range(900):  # 45 s, past the first 35.4 s chunk (jamming keeps E off its floor)
        obs, *_ = u.step(1)
    assert u.rows.plans[0].drawn_periods > u.rows.plans[0].chunk
    sig = u.rows.switching_signal(0)
    assert sig.n_switches >= 3 and sig.min_dwell() >= 5.9 and sig.times[0] >= 5.9
    assert obs[u.feature_names.index("time")] == 1.0


def _plan_periods(plan: ModePlan, n: int) -> tuple[list[int], list[list], list[bool]]:
    modes, inside, grid = [], [], []
    for _ in range(n):
        m, ins, g = plan.current()
        modes.append(m)
        inside.append(list(ins))
        grid.append(g)
        plan.advance()
    return modes, inside, grid


@pytest.mark.parametrize("kind", ["random", "corollary", "periodic", "given"])
def test_mode_plan_reads_signals_like_switching_signal_periods(kind: str) -> None:
    tau_s, K = 0.05, 400
    rng = np.random.default_rng(3)
    given = SwitchingSignal(0, np.array([0.05 * 7, 0.05 * 7 + 0.013, 0.05 * 7 + 0.031, 3.2,
                                         0.05 * 130, 0.05 * 200 + 1e-12]),
                            np.array([1, 0, 1, 0, 1, 0]))
    plan = ModePlan(given if kind == "given" else kind, 0.9, tau_s, K, 2, 0,
                    np.random.default_rng(3))
    if kind == "given":
        sig = given
    elif kind == "random":
        sig = random_switching(0.9, plan.chunk * tau_s, rng, n_modes=2, spread=0.5)
    elif kind == "corollary":
        sig = corollary1_switching(0.9, plan.chunk * tau_s, tau_s, n_modes=2, rng=rng)
    else:
        sig = periodic_switching(0.9, plan.chunk * tau_s, n_modes=2)
    mode_at, inside = sig.periods(tau_s, K)
    grid = [False] * (K + 1)
    for ts in sig.times:
        ks = sample_index(float(ts), tau_s)
        if ks <= K and abs(ts - ks * tau_s) <= GRID_TOL * tau_s:
            grid[ks] = True
    got_modes, got_inside, got_grid = _plan_periods(plan, K)
    assert got_modes == mode_at[:K].tolist()
    assert got_inside == inside and got_grid == grid[:K]
    assert plan.mode == mode_at[K]


@pytest.mark.parametrize("tau_s", [0.05, 0.1])
def test_dos_mask_round_trip(tau_s: float) -> None:
    # the fuzz test reads the applied jams back through DoSSchedule.from_mask / lost_mask
    for k in range(0, 400, 7):
        for length in range(1, 12):
            jam = np.zeros(k + length + 2, dtype=bool)
            jam[k : k + length] = True
            sched = DoSSchedule.from_mask(jam, tau_s)
            assert np.array_equal(sched.lost_mask(tau_s, jam.size), jam), (k, length)


# --------------------------------------------------------------------------- masks, obs
def test_blocked_jam_is_flagged_never_applied() -> None:
    env = gym.make("SwqDoS-Strategy1-v0")
    env.reset(seed=0)
    u = env.unwrapped
    seen_blocked = False
    for _ in range(200):
        allowed = bool(u.action_masks()[1])
        _, _, _, _, info = env.step(1)
        assert info["jammed"] is allowed and info["budget_violation_blocked"] is (not allowed)
        seen_blocked |= not allowed
    assert seen_blocked


def test_channel_observation_carries_no_state() -> None:
    kw = {"obs": "channel", "switching": "none"}
    a = gym.make("SwqDoS-Strategy1-v0", **kw)
    b = gym.make("SwqDoS-Strategy1-v0", x0=[0.1, 0.2, -0.3, 0.05], **kw)
    oa, _ = a.reset(seed=0)
    ob, _ = b.reset(seed=0)
    assert a.unwrapped.feature_names[:8] == tuple(f"delivered_t-{8 - j}" for j in range(8))
    for act in np.random.default_rng(0).integers(0, 2, size=100):
        oa, *_ = a.step(int(act))
        ob, *_ = b.step(int(act))
        assert np.array_equal(oa, ob)


@pytest.mark.parametrize("env_id", IDS)
def test_feature_names_match_the_space(env_id: str) -> None:
    u = gym.make(env_id).unwrapped
    assert len(u.feature_names) == u.observation_space.shape[0]
    assert u.observation_space.dtype == np.float32
    assert np.all(np.isfinite(u.observation_space.low))
    assert np.all(np.isfinite(u.observation_space.high))


def test_defender_masks_the_dwell_time() -> None:
    env = gym.make("SwqDoSDefender-Strategy1-v0", attacker="none",
                   mission=[0] * 10 + [1] * 600)
    env.reset(seed=0)
    u = env.unwrapped
    tau_d, tau_s = u.cfg.tau_d, u.cfg.tau_s
    switched_at = []
    for k in range(600):
        mask = u.action_masks()
        _, r, term, trunc, info = env.step(1)
        assert info["switch_blocked"] is (not mask[1])
        if info["switched"]:
            switched_at.append(k)
        if term or trunc:
            break
    # the demand changes at k = 10; the first switch waits for tau_d from t = 0
    assert switched_at == [int(np.ceil(tau_d / tau_s - 1e-9))]
    assert info["reward_terms"]["lag"] == 0.0


def test_defender_opponents_registry() -> None:
    for name, kw in (("none", {}), ("greedy", {}), ("periodic", {"period": 20, "duration": 5}),
                     ("random", {"p_start": 0.3})):
        env = gym.make("SwqDoSDefender-Strategy1-v0", attacker=name, attacker_kwargs=kw)
        env.reset(seed=1)
        jams = [env.step(0)[4]["jammed"] for _ in range(100)]
        assert (sum(jams) == 0) == (name == "none")


# --------------------------------------------------------------------------- bad input
BAD_KWARGS = [
    ({"bogus": 1, "other": 2}, OptionError, r"unknown keyword argument\(s\) \['bogus', 'other'\]"),
    ({"N": 4}, OptionError, "odd"),
    ({"obs": "radar"}, OptionError, "obs must be one of"),
    ({"reward": "fun"}, OptionError, "reward must be one of"),
    ({"budget": "lots"}, OptionError, "budget must be one of"),
    ({"budget": "given", "tau_D": 1.0}, OptionError, "give both tau_D and T"),
    ({"budget": "none", "T": 2.0}, OptionError, "contradicts"),
    ({"T": 0.5}, Exception, "T must be > 1"),
    ({"switching": "chaotic"}, OptionError, "switching must be one of"),
    ({"tau_d": -1}, OptionError, "tau_d must be a positive number"),
    ({"channel_history": 0}, OptionError, "channel_history"),
    ({"Q": np.eye(3)}, OptionError, r"Q has shape \(3, 3\), expected \(4, 4\)"),
    ({"x0": [1, 2]}, OptionError, "x0 has shape"),
    ({"E0": 0.1}, OptionError, "E0"),
    ({"strategy_options": {"nope": 1}}, OptionError, "nope"),
    ({"system": "Z"}, OptionError, "unknown system"),
    ({"render_mode": "ansi"}, OptionError, "render_mode"),
]


@pytest.mark.parametrize(("kwargs", "exc", "message"), BAD_KWARGS)
def test_bad_kwargs_name_the_culprit(kwargs: dict, exc: type, message: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # gym.make warns about an undeclared render_mode first
        with pytest.raises(exc, match=message):
            gym.make("SwqDoS-Strategy1-v0", **kwargs)
    with pytest.raises(exc, match=message):
        gym.make_vec("SwqDoS-Strategy1-v0", num_envs=2, vectorization_mode="vector_entry_point",
                     **kwargs)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"mission": "chaos"}, "mission must be"),
    ({"mission": [1, 0]}, "initial_mode"),
    ({"mission_gap": (2.0, 1.0)}, "mission_gap"),
    ({"attacker": "nobody"}, "attacker must be one of"),
    ({"attacker": "periodic", "attacker_kwargs": {"period": 2, "duration": 5}}, "duration"),
    ({"attacker": "random", "attacker_kwargs": {"rate": 1}}, "bad attacker_kwargs"),
    ({"attacker": "/no/such/model.zip"}, "does not exist"),
    ({"lag_weight": float("nan")}, "lag_weight"),
    ({"obs": "radar"}, r"obs must be one of \('realistic', 'full'\)"),
    ({"channel_history": 4}, r"unknown keyword argument\(s\) \['channel_history'\]"),
])
def test_bad_defender_kwargs_name_the_culprit(kwargs: dict, message: str) -> None:
    with pytest.raises(OptionError, match=message):
        gym.make("SwqDoSDefender-Strategy1-v0", **kwargs)


def test_grid_strategies_refuse_off_grid_switching() -> None:
    if "S1-cor" not in strategies.names():
        pytest.skip("S1-cor not registered")
    with pytest.raises(OptionError, match="sampling instants"):
        gym.make("SwqDoS-Strategy1Cor-v0", switching="random")


def test_bad_actions_and_order() -> None:
    env = gym.make("SwqDoS-Strategy1-v0").unwrapped
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    env.reset(seed=0)
    for bad in (2, -1, 0.5, "1", None):
        with pytest.raises(ValueError, match="action must be 0 or 1"):
            env.step(bad)
    env.step(np.int64(1))


# --------------------------------------------------------------------------- vector env
#: (vector core, scalar core) pairs whose trajectories are bit for bit equal: the fused engine
#: against itself row by row, the batched engine against the reference rows
CORE_PAIRS = [("auto", "auto"), ("batched", "reference")]


def _scalar(env_id: str, engine: str, max_episode_steps: int | None = None,
            **kwargs: Any) -> gym.Env:
    """The scalar env of the parity tests: the id's own (its TimeLimit is t_end / tau_s), or
    with ``max_episode_steps`` the env class itself under a TimeLimit of that many steps (it may
    run past t_end, as the vector env's own limit does)."""
    env = gym.make(env_id, engine=engine, **kwargs)
    if max_episode_steps is None:
        return env
    from gymnasium.wrappers import TimeLimit

    return TimeLimit(env.unwrapped, max_episode_steps)


def _parity(env_id: str, seeds: list[int], steps: int, cores: tuple[str, str] = ("auto", "auto"),
            **kwargs) -> None:
    n = len(seeds)
    venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point",
                        engine=cores[0], **kwargs)
    assert venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    envs = [_scalar(env_id, cores[1], **kwargs) for _ in range(n)]
    actions = np.random.default_rng(1).integers(0, 2, size=(steps, n))
    vobs, _ = venv.reset(seed=seeds)
    for i, e in enumerate(envs):
        obs, _ = e.reset(seed=seeds[i])
        assert np.array_equal(obs, vobs[i])
    pending = [False] * n
    ends = 0
    for t in range(steps):
        vobs, vrew, vterm, vtrunc, vinfo = venv.step(actions[t])
        for i, e in enumerate(envs):
            if pending[i]:  # NEXT_STEP: this step resets row i and ignores its action
                obs, _ = e.reset()
                rew, term, trunc = 0.0, False, False
                pending[i] = False
            else:
                obs, rew, term, trunc, info = e.step(int(actions[t, i]))
                pending[i] = term or trunc
                ends += pending[i]
                assert bool(vinfo["reward_terms"]["_" + next(iter(info["reward_terms"]))][i])
            assert np.array_equal(obs, vobs[i]), (t, i)
            # rewards through numpy's vectorised logs / einsum agree to rounding
            # (swq_gym/envs/batched.py); observations (float32) and episode ends exactly
            assert abs(rew - vrew[i]) <= 1e-12 * max(1.0, abs(rew)), (t, i, rew, vrew[i])
            assert term == vterm[i] and trunc == vtrunc[i], (t, i)
    assert ends > 0


@pytest.mark.parametrize("cores", CORE_PAIRS)
def test_vector_matches_scalar_attacker(cores: tuple[str, str]) -> None:
    _parity("SwqDoS-Strategy1-v0", [3, 5, 7, 11], 140, cores, max_episode_steps=45)


def test_vector_matches_scalar_defender() -> None:
    n = 3
    venv = gym.make_vec("SwqDoSDefender-Strategy1-v0", num_envs=n, max_episode_steps=40,
                        vectorization_mode="vector_entry_point", attacker="random")
    envs = [gym.make("SwqDoSDefender-Strategy1-v0", max_episode_steps=40, attacker="random")
            for _ in range(n)]
    actions = np.random.default_rng(1).integers(0, 2, size=(100, n))
    vobs, _ = venv.reset(seed=[1, 2, 3])
    pending = [False] * n
    for i, e in enumerate(envs):
        assert np.array_equal(e.reset(seed=i + 1)[0], vobs[i])
    for t in range(100):
        vobs, vrew, vterm, vtrunc, _ = venv.step(actions[t])
        for i, e in enumerate(envs):
            if pending[i]:
                obs, rew, term, trunc = e.reset()[0], 0.0, False, False
                pending[i] = False
            else:
                obs, rew, term, trunc, _ = e.step(int(actions[t, i]))
                pending[i] = term or trunc
            assert np.array_equal(obs, vobs[i]) and rew == vrew[i], (t, i)
            assert term == vterm[i] and trunc == vtrunc[i]


@pytest.mark.parametrize("name", ["S1", "S3"])
def test_vector_matches_scalar_with_terminations(name: str) -> None:
    _parity(ATTACKER_IDS[name], [0, 1], 160, max_episode_steps=70, budget="none",
            divergence_threshold=1.05)


@pytest.mark.parametrize(("name", "kwargs"), [
    ("S4-TT", {}), ("S4-ET", {}), ("S4-ET", {"strategy_options": {"et_decoder": "as-printed"}}),
    ("S4-TT", {"budget": "none", "divergence_threshold": 3.0}),
    ("S4-ET", {"budget": "none", "divergence_threshold": 3.0, "obs": "channel"}),
])
def test_s4_vector_env_on_the_batched_core_matches_scalar_rows(name: str, kwargs: dict) -> None:
    """S4-TT and S4-ET (no ACK): the batched vector core (the default) against scalar envs on
    the reference rows engine, with the paper's intermittent budget or none (long jams, so
    divergence terminations and S4-ET zoom-outs heard of late)."""
    _parity(ATTACKER_IDS[name], [3, 5, 7, 11, 13], 130, ("batched", "reference"),
            max_episode_steps=50, **kwargs)


@pytest.mark.parametrize("cores", CORE_PAIRS)
def test_vector_matches_scalar_channel_quadratic_past_the_first_plan(
        cores: tuple[str, str]) -> None:
    """The channel observation and the quadratic reward; episodes longer than the drawn
    switching plan (t_end = 2 s = 40 periods, 100 steps) extend it as the scalar env's ModePlan
    does."""
    _parity("SwqDoS-Strategy1-v0", [4, 8], 130, cores, max_episode_steps=100, obs="channel",
            reward="quadratic", t_end=2.0)


def test_batched_vector_env_pickles_mid_episode() -> None:
    import copy

    venv = gym.make_vec("SwqDoS-Strategy3-v0", num_envs=4, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    acts = np.random.default_rng(0).integers(0, 2, size=(30, 4))
    for a in acts[:10]:
        venv.step(a)
    twin = copy.deepcopy(venv.unwrapped)
    for a in acts[10:]:
        o1, r1, *_ = venv.step(a)
        o2, r2, *_ = twin.step(a)
        assert np.array_equal(o1, o2) and np.array_equal(r1, r2)


def test_vector_core_choice() -> None:
    """The attacker vector env runs on the fused engine where it applies (S1, S1-cor, S2, S3),
    else on the batched engine (S4-TT, S4-ET), else on
    scalar rows; the parity tests above run each against the scalar env."""
    def make(sid: str, **kw):
        return gym.make_vec(sid, num_envs=3, vectorization_mode="vector_entry_point", **kw)

    assert make("SwqDoS-Strategy1-v0").unwrapped.engine_kind == "compiled"
    assert make("SwqDoS-Strategy2-v0").unwrapped.engine_kind == "compiled"
    assert make("SwqDoS-Strategy2-v0", engine="batched").unwrapped.engine_kind == "batched"
    assert make("SwqDoS-Strategy3-v0", system="B").unwrapped.engine_kind == "compiled"
    assert make("SwqDoS-Strategy1-v0", engine="batched").unwrapped.engine_kind == "batched"
    assert make("SwqDoS-Strategy1-v0", engine="reference").unwrapped.engine_kind == "reference"
    assert gym.make("SwqDoS-Strategy1-v0").unwrapped.engine_kind == "compiled"
    assert gym.make("SwqDoS-Strategy2-v0").unwrapped.engine_kind == "compiled"
    assert gym.make("SwqDoS-Strategy3-v0", system="B").unwrapped.engine_kind == "compiled"
    assert gym.make("SwqDoS-Strategy1-v0",
                    render_mode="rgb_array").unwrapped.engine_kind == "reference"
    with pytest.raises(OptionError, match="engine='compiled' cannot run S4-ET's et_decoder"):
        make("SwqDoS-Strategy4ET-v0", engine="compiled",
             strategy_options={"et_decoder": "as-printed"})
    with pytest.raises(OptionError, match="engine='compiled' cannot run budget CombinedBudget"):
        gym.make("SwqDoS-Strategy1-v0", engine="compiled", budget="given", n_min=3, n_max=2,
                 max_length=3)
    with pytest.raises(OptionError, match="render"):
        gym.make("SwqDoS-Strategy1-v0", engine="compiled", render_mode="rgb_array")
    with pytest.raises(OptionError, match="engine"):
        gym.make("SwqDoS-Strategy1-v0", engine="gpu")
    assert make("SwqDoS-Strategy1-v0", render_mode="rgb_array").unwrapped.engine_kind == "reference"
    for name in ("S4-TT", "S4-ET"):
        assert make(ATTACKER_IDS[name]).unwrapped.engine_kind == "compiled"
        assert make(ATTACKER_IDS[name], engine="batched").unwrapped.engine_kind == "batched"
        assert make(ATTACKER_IDS[name], engine="reference").unwrapped.engine_kind == "reference"
        assert make(ATTACKER_IDS[name],
                    render_mode="rgb_array").unwrapped.engine_kind == "reference"
    with pytest.raises(OptionError, match="engine"):
        make("SwqDoS-Strategy1-v0", engine="gpu")
    with pytest.raises(OptionError, match="render"):
        make("SwqDoS-Strategy1-v0", engine="batched", render_mode="rgb_array")
    with pytest.raises(OptionError, match="exact"):
        make("SwqDoS-Strategy1-v0", exact="yes")
    a, b = make("SwqDoS-Strategy2-v0"), make("SwqDoS-Strategy2-v0", engine="reference")
    acts = np.random.default_rng(0).integers(0, 2, size=(80, 3))
    oa, _ = a.reset(seed=9)
    ob, _ = b.reset(seed=9)
    assert np.array_equal(oa, ob)
    for t in range(80):
        ra, rb = a.step(acts[t]), b.step(acts[t])
        assert np.array_equal(ra[0], rb[0]) and np.allclose(ra[1], rb[1], rtol=0, atol=1e-12)
        assert np.array_equal(ra[2], rb[2]) and np.array_equal(ra[3], rb[3])


def test_vector_fast_products_stay_close_to_scalar() -> None:
    """``exact=False``: trajectories equal the scalar envs' to rounding."""
    n, steps = 3, 120
    venv = gym.make_vec("SwqDoS-Strategy1-v0", num_envs=n, vectorization_mode="vector_entry_point",
                        engine="batched", exact=False, max_episode_steps=500)
    envs = [gym.make("SwqDoS-Strategy1-v0", max_episode_steps=500, engine="reference")
            for _ in range(n)]
    acts = np.random.default_rng(2).integers(0, 2, size=(steps, n))
    vobs, _ = venv.reset(seed=[1, 2, 3])
    for i, e in enumerate(envs):
        e.reset(seed=i + 1)
    for t in range(steps):
        vobs, vrew, vterm, _, _ = venv.step(acts[t])
        for i, e in enumerate(envs):
            obs, rew, term, _, _ = e.step(int(acts[t, i]))
            np.testing.assert_allclose(obs, vobs[i], rtol=1e-5, atol=1e-6)
            assert abs(rew - vrew[i]) < 1e-9 and term == vterm[i]


def test_vector_env_api() -> None:
    venv = gym.make_vec("SwqDoS-Strategy1-v0", num_envs=6,
                        vectorization_mode="vector_entry_point")
    obs, _ = venv.reset(seed=0)
    assert obs.shape == (6, 17) and obs.dtype == np.float32 and obs in venv.observation_space
    masks = venv.unwrapped.action_masks()
    assert masks.shape == (6, 2) and masks.dtype == bool
    obs, rew, term, trunc, info = venv.step(np.ones(6, dtype=np.int64))
    assert rew.shape == term.shape == trunc.shape == (6,)
    assert info["jammed"].all() and info["_jammed"].all()
    o2, _ = venv.reset(seed=0, options={"reset_mask": np.array([1, 0, 0, 0, 0, 0], bool)})
    assert np.array_equal(o2[1:], obs[1:]) and not np.array_equal(o2[0], obs[0])
    with pytest.raises(ValueError, match="actions"):
        venv.step(np.full(6, 3))
    with pytest.raises(OptionError, match="unknown keyword"):
        gym.make_vec("SwqDoS-Strategy1-v0", num_envs=2, vectorization_mode="vector_entry_point",
                     bogus=1)


@pytest.mark.parametrize("core", ["compiled", "batched", "reference"])
def test_vector_step_arrays_belong_to_the_caller(core: str) -> None:
    """What a step returns is never shared with the env (the fused engine's arrays are handed
    out uncopied, so they must be fresh): overwriting every returned array changes nothing."""
    kw = dict(num_envs=4, vectorization_mode="vector_entry_point", max_episode_steps=5)
    a, b = (gym.make_vec("SwqDoS-Strategy1-v0", engine=core, **kw) for _ in range(2))
    a.reset(seed=2)
    b.reset(seed=2)
    acts = np.random.default_rng(0).integers(0, 2, size=(12, 4))
    held: list[tuple[np.ndarray, np.ndarray]] = []
    for t in range(12):
        out_a = a.step(acts[t])
        out_b = b.step(acts[t])
        for x, x0 in held:  # b's last step is not overwritten by this one
            assert np.array_equal(x, x0), t
        held = [(x, x.copy()) for x in out_b[:4]] + \
            [(out_b[4][k], out_b[4][k].copy()) for k in ("jammed", "norm") if k in out_b[4]]
        for x, y in zip(out_a[:4], out_b[:4]):
            assert np.array_equal(x, y), t
        assert out_a[4].keys() == out_b[4].keys()  # {} where every row resets
        for key in set(out_a[4]) & {"jammed", "budget_violation_blocked", "norm"}:
            assert np.array_equal(out_a[4][key], out_b[4][key]), (t, key)
        # scribble over everything a handed out; b is left alone
        for x in out_a[:4]:
            x[...] = 1 if x.dtype == bool else 7.0
        for key in set(out_a[4]) & {"jammed", "budget_violation_blocked", "norm"}:
            out_a[4][key][...] = 1
        for key, v in out_a[4].get("reward_terms", {}).items():
            if not key.startswith("_"):
                v[...] = 3.0
    assert np.array_equal(a.unwrapped.rows.observe(), b.unwrapped.rows.observe())


def test_sb3_vecenv_adapter() -> None:
    from stable_baselines3.common.vec_env import VecEnv

    from swq_gym.envs.sb3 import make_sb3_vec_env

    venv = make_sb3_vec_env("SwqDoS-Strategy1-v0", num_envs=3, seed=4, max_episode_steps=25)
    assert isinstance(venv, VecEnv)
    obs = venv.reset()
    ref = gym.make("SwqDoS-Strategy1-v0", max_episode_steps=25)
    assert np.array_equal(obs[1], ref.reset(seed=5)[0])
    assert np.stack(venv.env_method("action_masks")).shape == (3, 2)
    dones_seen = 0
    for _ in range(30):
        obs, rew, dones, infos = venv.step(np.ones(3, dtype=np.int64))
        assert rew.dtype == np.float32 and len(infos) == 3
        for i in np.flatnonzero(dones):
            dones_seen += 1
            assert infos[i]["TimeLimit.truncated"] is True
            assert infos[i]["terminal_observation"].shape == (17,)
            assert obs[i][-1] == 0.0  # already the next episode (time feature 0)
    assert dones_seen == 3


def test_render_rgb_array() -> None:
    env = gym.make("SwqDoS-Strategy1-v0", render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(40):
        env.step(1)
    frame = env.render()
    assert isinstance(frame, np.ndarray) and frame.dtype == np.uint8
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.shape[0] > 100
    assert frame.std() > 0
    d = gym.make("SwqDoSDefender-Strategy1-v0", render_mode="rgb_array")
    d.reset(seed=0)
    d.step(0)
    assert d.render().shape == frame.shape


def test_render_human_saves_to_a_path(tmp_path) -> None:
    path = tmp_path / "frame.png"
    env = gym.make("SwqDoS-Strategy1-v0", render_mode="human", render_path=str(path))
    env.reset(seed=0)
    env.step(1)
    assert path.is_file() and path.stat().st_size > 1000
    env.close()


# --------------------------------------------------------------------------- learning smoke
def test_maskable_ppo_smoke_2000_steps(tmp_path) -> None:
    import torch
    from sb3_contrib import MaskablePPO

    torch.set_num_threads(1)
    env = gym.make("SwqDoS-Strategy1-v0", obs="channel")
    model = MaskablePPO("MlpPolicy", env, n_steps=500, batch_size=100, n_epochs=2, seed=0,
                        verbose=0, device="cpu")
    model.learn(2000)
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, action_masks=env.unwrapped.action_masks(), deterministic=True)
    assert int(action) in (0, 1)
    # the trained attacker can face the defender, loaded from the path we name
    path = tmp_path / "attacker.zip"
    model.save(path)
    d = gym.make("SwqDoSDefender-Strategy1-v0", attacker=str(path), attacker_obs="channel")
    d.reset(seed=0)
    for _ in range(20):
        d.step(0)


@pytest.mark.parametrize("module", ["attacker", "defender", "vector", "__init__"])
def test_env_card_examples_run(module: str) -> None:
    import doctest
    import importlib

    mod = importlib.import_module("swq_gym.envs" + ("" if module == "__init__" else f".{module}"))
    result = doctest.testmod(mod, optionflags=doctest.ELLIPSIS)
    assert result.failed == 0 and (result.attempted > 0 or module == "__init__")


@pytest.mark.parametrize(("make", "kw", "message"), [
    ("scalar", {"core": "rows"}, "core= is gone, pass engine="),
    ("vector", {"core": "batched"}, "core= is gone, pass engine="),
    ("defender", {"core": "rows"}, "core= is gone, pass engine="),
    ("scalar", {"engine": "rows"}, "engine='rows' is now engine='reference'"),
    ("scalar", {"engine": "fused"}, "engine='fused' is now engine='compiled'"),
    ("vector", {"engine": "rows"}, "engine='rows' is now engine='reference'"),
    ("defender", {"engine": "fused"}, "engine='fused' is now engine='compiled'"),
    ("defender-vector", {"engine": "rows"}, "engine='rows' is now engine='reference'"),
    ("defender-vector", {"engine": "numba"}, "engine must be one of"),
])
def test_engine_names_and_no_core_keyword(make: str, kw: dict, message: str) -> None:
    """Engines are reference / batched / compiled / auto in every env (issue 28, item 5); the
    former names and the former keyword ``core=`` are errors that name the new ones."""
    with pytest.raises(OptionError, match=message):
        if make == "scalar":
            gym.make("SwqDoS-Strategy1-v0", **kw)
        elif make == "defender":
            gym.make("SwqDoSDefender-Strategy1-v0", **kw)
        else:
            sid = "SwqDoS-Strategy4TT-v0" if make == "vector" else "SwqDoSDefender-Strategy1-v0"
            gym.make_vec(sid, num_envs=2, vectorization_mode="vector_entry_point", **kw)
