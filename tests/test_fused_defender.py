"""The fused defender engine (swq_gym.envs.fused_defender, kernels.defender_step) against the
reference rows engine (one ClosedLoop and its attack-free twin per row): every discrete event
identical (switches, blocked switches, jams, deliveries, terminations), the generators' draws
identical, states, rewards and observations equal to rounding; and the fused scalar env is bit
for bit a row of the fused vector env, whatever the number of threads."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from numpy.random import MT19937, PCG64, Generator

import swq_gym  # noqa: F401 - registers the ids
from swq_gym.envs.defender import defender_setup
from swq_gym.envs.fused_defender import DRAWS_AHEAD, FusedDefenderRows
from swq_gym.envs.registration import DEFENDER_IDS
from swq_gym.envs.rows import DefenderRows
from swq_gym.errors import OptionError


def _pair(strategy: str, B: int, rng_kind: type = PCG64, **kw):
    cfg, opts, opp = defender_setup(strategy, **kw)
    f = FusedDefenderRows(cfg, B, opts, opp)
    r = DefenderRows(cfg, B, opts, opp)
    gf = [Generator(rng_kind(s)) for s in range(B)]
    gr = [Generator(rng_kind(s)) for s in range(B)]
    f.reset_rows(list(range(B)), gf)
    for i in range(B):
        r.reset_row(i, gr[i])
    return f, r, gf, gr


def _compare(strategy: str, steps: int, B: int = 4, close_until: int | None = None,
             rtol: float = 1e-9, rng_kind: type = PCG64, **kw) -> dict[str, int]:
    """Step both engines with the same random actions; events must be identical every step,
    values close (while ``t < close_until``, default every step). Returns event counts."""
    f, r, gf, gr = _pair(strategy, B, rng_kind, **kw)
    acts = np.random.default_rng(7).integers(0, 2, size=(steps, B))
    counts = {"switched": 0, "blocked": 0, "jammed": 0, "terminated": 0}
    close_until = steps if close_until is None else close_until
    for t in range(steps):
        of, orr = f.step(acts[t]), r.step(acts[t])
        assert np.array_equal(of.applied, orr.applied), t
        assert np.array_equal(of.blocked, orr.blocked), t
        assert np.array_equal(np.asarray(of.terminated), np.asarray(orr.terminated)), t
        assert np.array_equal(f.delivered, np.asarray(r.delivered)), t
        assert np.array_equal(f.plant, np.asarray(r.plant)), t
        assert np.array_equal(f.demand, np.asarray(r.demand)), t
        assert np.array_equal(f.ctrl, np.asarray(r.ctrl)), t
        assert np.array_equal(f.saturated, np.asarray(r.saturated)), t
        if t < close_until:
            np.testing.assert_allclose(of.reward, orr.reward, rtol=rtol, atol=1e-12,
                                       err_msg=f"step {t}")
            np.testing.assert_allclose(np.asarray(of.terms), np.asarray(orr.terms), rtol=rtol,
                                       atol=1e-12)
            np.testing.assert_allclose(f.norm, r.norm, rtol=rtol)
            np.testing.assert_allclose(f.observe(), r.observe(), rtol=1e-6, atol=1e-6)
        counts["switched"] += int(of.applied.sum())
        counts["blocked"] += int(of.blocked.sum())
        counts["jammed"] += int((~f.delivered).sum())
        counts["terminated"] += int(np.sum(of.terminated))
        if np.any(of.terminated):
            assert f.stop_reason == r.stop_reason
            break
    f.sync_generators()
    for a, b in zip(gf, gr, strict=True):  # each generator where the rows engine left it
        assert np.array_equal(a.random(3), b.random(3))
    assert [f.switching_signal(i).times.tolist() for i in range(B)] == \
        [r.switching_signal(i).times.tolist() for i in range(B)]
    return counts


@pytest.mark.parametrize("strategy", ["S1", "S1-cor", "S2", "S3"])
def test_every_strategy_of_example_a_matches_the_rows_engine(strategy: str) -> None:
    counts = _compare(strategy, 250)
    assert counts["switched"] > 0 and counts["blocked"] > 0 and counts["jammed"] > 0


@pytest.mark.parametrize("strategy", ["S4-TT", "S4-ET"])
def test_s4_on_example_b_matches_the_rows_engine(strategy: str) -> None:
    """Example B's open loop magnifies rounding (tests/test_fused_s4.py): values are compared
    over the first 20 periods, events over the whole run."""
    counts = _compare(strategy, 150, close_until=20)
    assert counts["switched"] > 0 and counts["jammed"] > 0


@pytest.mark.parametrize(("attacker", "kwargs"), [
    ("none", {}), ("greedy", {}), ("max-duration-first", {}),
    ("periodic", {"period": 13, "duration": 4, "offset": 20}),
    ("random", {"p_start": 0.3, "p_continue": 0.5}), ("switch-aware", {"lead": 3}),
])
def test_every_scripted_opponent(attacker: str, kwargs: dict) -> None:
    counts = _compare("S1", 200, attacker=attacker, attacker_kwargs=kwargs)
    assert (counts["jammed"] == 0) == (attacker == "none")


@pytest.mark.parametrize("kw", [
    {"reward": "growth"}, {"reward": "quadratic", "Q": [1.0, 2.0, 0.5, 3.0]},
    {"obs": "full"}, {"obs": "full", "reward": "growth"}, {"dwell_from_start": False},
    {"ack_history": 3, "switch_cost": 0.5, "lag_weight": 2.0},
])
def test_every_reward_and_observation_option(kw: dict) -> None:
    _compare("S2", 150, **kw)


def test_s4_full_observation_and_quadratic_reward() -> None:
    _compare("S4-ET", 60, close_until=20, obs="full", reward="quadratic")


def test_a_generator_that_cannot_give_draws_back_is_drawn_one_at_a_time() -> None:
    """MT19937 has no ``advance``: the random opponent then draws at each step, and the
    generators still match the rows engine's."""
    _compare("S1", 120, rng_kind=MT19937)


def test_read_ahead_is_given_back_before_the_next_episode_draws() -> None:
    """Vector envs whose rows end out of phase (terminations, 37-step episodes) and continue
    their generators: every episode's mission and draws equal the rows engine's, across more
    than DRAWS_AHEAD draws per row."""
    kw = {"num_envs": 3, "vectorization_mode": "vector_entry_point", "max_episode_steps": 37}
    ef = gym.make_vec(DEFENDER_IDS["S1"], engine="compiled", **kw)
    er = gym.make_vec(DEFENDER_IDS["S1"], engine="reference", **kw)
    of, _ = ef.reset(seed=3)
    orr, _ = er.reset(seed=3)
    acts = np.random.default_rng(1).integers(0, 2, size=(2 * DRAWS_AHEAD, 3))
    ends = 0
    for a in acts:
        of, rf, tf, uf, inf = ef.step(a)
        orr, rr, tr, ur, inr = er.step(a)
        assert np.array_equal(tf, tr) and np.array_equal(uf, ur)
        assert inf.keys() == inr.keys()
        assert np.array_equal(inf.get("switched", ()), inr.get("switched", ()))
        np.testing.assert_allclose(of, orr, atol=1e-6)
        np.testing.assert_allclose(rf, rr, rtol=1e-9, atol=1e-12)
        ends += int(np.sum(tf | uf))
    assert ends >= 3 * (2 * DRAWS_AHEAD // 37) - 3


def test_mission_past_its_first_chunk() -> None:
    """t_end = 2 s (40 periods) and 100-step episodes: the mission draws its next chunk after
    the random opponent's draw of the period (the read-ahead goes back first, then is redrawn)."""
    kw = {"num_envs": 2, "vectorization_mode": "vector_entry_point", "max_episode_steps": 100,
          "t_end": 2.0}
    ef = gym.make_vec(DEFENDER_IDS["S1"], engine="compiled", **kw)
    er = gym.make_vec(DEFENDER_IDS["S1"], engine="reference", **kw)
    ef.reset(seed=5)
    er.reset(seed=5)
    for a in np.random.default_rng(2).integers(0, 2, size=(130, 2)):
        of, rf, tf, uf, inf = ef.step(a)
        orr, rr, tr, ur, inr = er.step(a)
        assert inf.keys() == inr.keys()
        assert np.array_equal(inf.get("switched", ()), inr.get("switched", ()))
        assert np.array_equal(tf | uf, tr | ur)
        np.testing.assert_allclose(of, orr, atol=1e-6)
    core = ef.unwrapped._core
    assert core.missions.widths.max() > 42  # a second chunk was drawn


def test_scalar_env_is_a_row_of_the_vector_env_bit_for_bit_on_any_threads() -> None:
    sid = DEFENDER_IDS["S1"]
    acts = np.random.default_rng(4).integers(0, 2, size=(120, 4))
    runs = []
    for threads in (1, 2):
        env = gym.make_vec(sid, num_envs=4, vectorization_mode="vector_entry_point",
                           threads=threads)
        assert env.unwrapped.engine_kind == "compiled"
        obs, _ = env.reset(seed=11)
        rec = [obs]
        for a in acts:
            obs, rew, *_ = env.step(a)
            rec += [obs, rew]
        runs.append(rec)
    for x, y in zip(*runs, strict=True):
        assert np.array_equal(x, y)
    scalar = gym.make(sid)
    assert scalar.unwrapped.engine_kind == "compiled"
    obs, _ = scalar.reset(seed=12)  # row 1 of the vector env (seed 11 + 1)
    assert np.array_equal(obs, runs[0][0][1])
    for t, a in enumerate(acts[:, 1]):
        obs, rew, term, trunc, info = scalar.step(int(a))
        assert np.array_equal(obs, runs[0][1 + 2 * t][1]), t
        assert rew == runs[0][2 + 2 * t][1], t
        assert isinstance(rew, float) and isinstance(info["switched"], bool)


def test_the_fused_scalar_env_passes_gymnasiums_checker() -> None:
    from gymnasium.utils.env_checker import check_env

    for sid in DEFENDER_IDS.values():
        env = gym.make(sid)
        assert env.unwrapped.engine_kind == "compiled"
        check_env(env.unwrapped, skip_render_check=True)


def test_trace_replays_the_rows_engines_trajectory() -> None:
    f, r, _, _ = _pair("S1", 2)
    acts = np.random.default_rng(3).integers(0, 2, size=(80, 2))
    for a in acts:
        f.step(a)
        r.step(a)
    tf, tr = f.trace(1), r.trace(1)
    np.testing.assert_allclose(tf.x, tr.x, rtol=1e-9, atol=1e-12)
    assert np.array_equal(tf.sigma_hat, tr.sigma_hat)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"attacker": "search", "attacker_kwargs": {"horizon": 2}}, "attacker SearchAttack"),
    ({"mismatch": 0.01}, "robustness options"),
    ({"render_mode": "rgb_array"}, "render"),
    ({"strategy_options": {"et_decoder": "as-printed"}}, "as-printed"),
])
def test_the_fused_engine_names_what_it_cannot_run(kwargs: dict, message: str) -> None:
    sid = DEFENDER_IDS["S4-ET"]
    with pytest.raises(OptionError, match=f"engine='compiled' cannot run .*{message}"):
        gym.make(sid, engine="compiled", **kwargs)
    with pytest.raises(OptionError, match=f"engine='compiled' cannot run .*{message}"):
        gym.make_vec(sid, num_envs=2, vectorization_mode="vector_entry_point", engine="compiled",
                     **kwargs)
    assert gym.make(sid, **kwargs).unwrapped.engine_kind == "reference"  # auto falls back


def test_a_subclass_of_a_scripted_opponent_is_not_taken_for_it() -> None:
    from swq_gym.envs.opponents import GreedyAttack

    class Shy(GreedyAttack):
        def act(self, core, rows):
            return np.zeros(core.B, dtype=bool)

    assert gym.make(DEFENDER_IDS["S1"], attacker=Shy()).unwrapped.engine_kind == "reference"


def test_stepping_a_terminated_row_is_an_error() -> None:
    env = gym.make(DEFENDER_IDS["S2"], attacker="greedy", divergence_threshold=1.1)
    env.reset(seed=0)
    for _ in range(600):
        _, _, term, trunc, info = env.step(1)
        if term:
            break
    assert term and info["termination_reason"].startswith("diverged")
    with pytest.raises(RuntimeError, match="terminated"):
        env.unwrapped.step(0)
