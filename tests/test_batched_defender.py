"""The defender vector env on the batched engine (issue 16, swq_gym/envs/batched_defender.py)
against the rows engine (one reference ClosedLoop and its twin per row): every strategy, both
observation presets, each reward, the batchable opponents, several seeds and random actions,
episodes that end (divergence, truncation) and their autoresets; masks, observations,
terminations, truncations and infos bit for bit, rewards bit for bit but ``"quadratic"``'s
(to 1e-12); and the errors for what the batched engine does not run."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import swq_gym  # noqa: F401
from swq_gym.envs import DEFENDER_IDS
from swq_gym.errors import OptionError


def _make(env_id: str, n: int, core: str, **kw):
    return gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", engine=core,
                        **kw)


def _same_infos(ia: dict, ib: dict, t: int, rtol: float) -> None:
    assert ia.keys() == ib.keys(), (t, sorted(ia), sorted(ib))
    for key, va in ia.items():
        vb = ib[key]
        if key == "reward_terms":
            assert va.keys() == vb.keys()
            for name in va:
                if rtol and not name.startswith("_"):
                    np.testing.assert_allclose(va[name], vb[name], rtol=rtol, atol=1e-300)
                else:
                    assert np.array_equal(va[name], vb[name]), (t, name)
        else:
            assert np.array_equal(va, vb), (t, key, va, vb)


def _parity(env_id: str, seeds: list[int], steps: int, action_seed: int = 1, **kw) -> int:
    """Step the batched and the rows vector env with the same seeds and random actions;
    returns the number of episode ends seen."""
    n = len(seeds)
    a, b = _make(env_id, n, "batched", **kw), _make(env_id, n, "reference", **kw)
    assert a.unwrapped.engine_kind == "batched" and b.unwrapped.engine_kind == "reference"
    quad = kw.get("reward") == "quadratic"
    oa, _ = a.reset(seed=seeds)
    ob, _ = b.reset(seed=seeds)
    assert np.array_equal(oa, ob)
    acts = np.random.default_rng(action_seed).integers(0, 2, size=(steps, n))
    ends = 0
    for t in range(steps):
        assert np.array_equal(a.unwrapped.action_masks(), b.unwrapped.action_masks()), t
        ra, rb = a.step(acts[t]), b.step(acts[t])
        assert np.array_equal(ra[0], rb[0]), (t, np.argwhere(ra[0] != rb[0]))
        if quad:  # x' Q x: one einsum over rows against a product per row
            np.testing.assert_allclose(ra[1], rb[1], rtol=1e-12, atol=1e-300)
        else:
            assert np.array_equal(ra[1], rb[1]), (t, ra[1] - rb[1])
        assert np.array_equal(ra[2], rb[2]) and np.array_equal(ra[3], rb[3]), t
        _same_infos(ra[4], rb[4], t, 1e-12 if quad else 0.0)
        ends += int((ra[2] | ra[3]).sum())
    # the loops themselves, row by row: states, ranges, modes
    ca, cb = a.unwrapped.rows, b.unwrapped.rows
    for i in range(n):
        loop = cb.loops[i]
        assert np.array_equal(ca.x[:, i], loop.x)
        assert ca.enc_range[i] == loop.enc.range and ca.loop.dec_range[i] == loop.dec.range
        assert ca.ctrl[i] == loop.q and ca.plant[i] == cb.plant[i]
        assert ca.demand[i] == cb.demand[i] and ca.last_switch_t[i] == cb.last_switch_t[i]
        assert ca.switching_signal(i).times.tolist() == cb.switching_signal(i).times.tolist()
        if cb.twins[i] is not None:
            assert np.array_equal(ca.loop.x[:, n + i], cb.twins[i].x)
    return ends


STRATEGIES = list(DEFENDER_IDS)


@pytest.mark.parametrize("obs", ["realistic", "full"])
@pytest.mark.parametrize("strategy", STRATEGIES)
def test_batched_defender_matches_rows(strategy: str, obs: str) -> None:
    """Default opponent (random), excess reward; truncation at 40 steps and the autoresets."""
    ends = _parity(DEFENDER_IDS[strategy], [3, 5, 7], 95, obs=obs, max_episode_steps=40)
    assert ends >= 6


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_batched_defender_divergence_terminates_like_rows(strategy: str) -> None:
    """No budget and a greedy jammer: loops diverge past a low threshold (terminations with
    their reasons, the divergence penalty), while the twins run on; episodes reset."""
    thr = 1.05 if strategy in ("S1", "S1-cor", "S2", "S3") else 3.0
    env_id = DEFENDER_IDS[strategy]
    ends = _parity(env_id, [0, 1, 2], 90, attacker="greedy", budget="none",
                   divergence_threshold=thr, max_episode_steps=80)
    assert ends >= 3
    venv = _make(env_id, 2, "batched", attacker="greedy", budget="none",
                 divergence_threshold=thr, max_episode_steps=80)
    venv.reset(seed=0)
    for _ in range(80):
        *_, term, _, info = venv.step(np.zeros(2, dtype=np.int64))
        if term.any():
            assert all(r.startswith("diverged") for r in info["termination_reason"][term])
            assert (info["reward_terms"]["divergence"][term] == -100.0).all()
            break
    else:  # pragma: no cover
        pytest.fail("no divergence")


@pytest.mark.parametrize(("reward", "attacker", "kwargs"), [
    ("growth", "periodic", {"attacker_kwargs": {"period": 7, "duration": 3}}),
    ("quadratic", "switch-aware", {}),
    ("excess", "none", {"dwell_from_start": False}),
    ("excess", "max-duration-first", {"switch_cost": 0.5, "ack_history": 3}),
])
@pytest.mark.parametrize("strategy", ["S1", "S3", "S4-ET"])
def test_batched_defender_rewards_and_opponents(strategy: str, reward: str, attacker: str,
                                                kwargs: dict) -> None:
    _parity(DEFENDER_IDS[strategy], [11, 12, 13, 14], 70, action_seed=2, reward=reward,
            attacker=attacker, max_episode_steps=30, **kwargs)


def test_batched_defender_mission_past_its_first_chunk() -> None:
    """t_end = 2 s (40 periods) and 100-step episodes: the mission draws its next chunk where
    ModePlan.advance draws it, after the random opponent's draw of the period; a given mission
    too."""
    _parity(DEFENDER_IDS["S1"], [4, 8], 130, t_end=2.0, max_episode_steps=100)
    _parity(DEFENDER_IDS["S3"], [4, 8], 60, mission=[0] * 10 + [1] * 20 + [0] * 5,
            max_episode_steps=50, obs="full")


def test_auto_chooses_fused_then_batched_where_they_can() -> None:
    def kind(sid: str = DEFENDER_IDS["S1"], **kw) -> str:
        return str(_make(sid, 2, "auto", **kw).unwrapped.engine_kind)

    for sid in DEFENDER_IDS.values():
        assert kind(sid) == "compiled"
    for name in ("none", "greedy", "periodic", "random", "switch-aware", "max-duration-first"):
        assert kind(attacker=name) == "compiled"
    # the fused engine does not run S4-ET's as-printed decoder; the batched one does
    assert kind(DEFENDER_IDS["S4-ET"], strategy_options={"et_decoder": "as-printed"}) == \
        "batched"
    assert kind(attacker="search", attacker_kwargs={"horizon": 2}) == "reference"
    assert kind(mismatch=0.01) == "reference"
    assert kind(render_mode="rgb_array") == "reference"

    class Custom:
        def act(self, core, rows):
            return np.zeros(core.B, dtype=bool)

    assert kind(attacker=Custom()) == "reference"
    Custom.batchable = True  # type: ignore[attr-defined]
    assert kind(attacker=Custom()) == "batched"
    assert _make(DEFENDER_IDS["S1"], 2, "reference").unwrapped.engine_kind == "reference"


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"attacker": "search", "attacker_kwargs": {"horizon": 2}}, "attacker SearchAttack"),
    ({"mismatch": 0.01}, "robustness options"),
    ({"noise": 0.01}, "robustness options"),
    ({"render_mode": "rgb_array"}, "render"),
])
def test_batched_core_names_what_it_cannot_run(kwargs: dict, message: str) -> None:
    with pytest.raises(OptionError, match=f"engine='batched' cannot run .*{message}"):
        _make(DEFENDER_IDS["S1"], 2, "batched", **kwargs)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"engine": "gpu"}, "engine must be one of"),
    ({"engine": "numba"}, "engine must be one of"),
    ({"exact": "yes"}, "exact must be True or False"),
    ({"threads": 0}, "threads must be"),
    ({"engine": "batched", "threads": 2}, "only the fused engine"),
])
def test_bad_engine_options(kwargs: dict, message: str) -> None:
    with pytest.raises(OptionError, match=message):
        gym.make_vec(DEFENDER_IDS["S1"], num_envs=2, vectorization_mode="vector_entry_point",
                     **kwargs)


def test_batched_defender_order_and_trace_errors() -> None:
    venv = _make(DEFENDER_IDS["S1"], 2, "batched")
    with pytest.raises(RuntimeError, match="reset"):
        venv.unwrapped.rows.step(np.zeros(2, dtype=np.int64))
    venv.reset(seed=0)
    with pytest.raises(OptionError, match="no per-instant history"):
        venv.unwrapped.rows.trace(0)


def test_batched_defender_fast_products_stay_close() -> None:
    """``exact=False``: grouped products, equal to the rows engine to rounding."""
    a = _make(DEFENDER_IDS["S1"], 3, "batched", exact=False, obs="full", max_episode_steps=500)
    b = _make(DEFENDER_IDS["S1"], 3, "reference", obs="full", max_episode_steps=500)
    a.reset(seed=1)
    b.reset(seed=1)
    acts = np.random.default_rng(3).integers(0, 2, size=(80, 3))
    for t in range(80):
        ra, rb = a.step(acts[t]), b.step(acts[t])
        np.testing.assert_allclose(ra[0], rb[0], rtol=1e-5, atol=1e-6)
        assert np.allclose(ra[1], rb[1], rtol=0, atol=1e-9) and np.array_equal(ra[2], rb[2])


def test_batched_defender_pickles_mid_episode() -> None:
    import copy

    venv = _make(DEFENDER_IDS["S2"], 3, "batched")
    venv.reset(seed=0)
    acts = np.random.default_rng(0).integers(0, 2, size=(30, 3))
    for a in acts[:10]:
        venv.step(a)
    twin = copy.deepcopy(venv.unwrapped)
    for a in acts[10:]:
        o1, r1, *_ = venv.step(a)
        o2, r2, *_ = twin.step(a)
        assert np.array_equal(o1, o2) and np.array_equal(r1, r2)


class _PerRowSwitchAware:
    """The switch-aware rule as it was written per row (the oracle of the vectorised one)."""

    def __init__(self, lead: int = 2) -> None:
        self.lead = lead

    def act(self, core, rows):
        want = np.zeros(core.B, dtype=bool)
        tau, tau_d = core.tau_s, core.cfg.tau_d
        for i in np.asarray(rows).tolist():
            if core.ctrl[i] != core.plant[i]:
                want[i] = True
                continue
            since = core.k[i] * tau - core.last_switch_t[i]
            want[i] = tau_d - self.lead * tau - 1e-9 <= since < tau_d + 1e-9
        return want


class _PerRowRandom:
    """The random attacker as it was written per row (the oracle of the list pass)."""

    def act(self, core, rows):
        want = np.zeros(core.B, dtype=bool)
        for i in rows:
            p = 0.8 if core.jamming[i] else 0.1
            want[i] = core.rngs[i].random() < p
        return want


@pytest.mark.parametrize(("name", "oracle"), [("switch-aware", _PerRowSwitchAware),
                                              ("random", _PerRowRandom)])
@pytest.mark.parametrize("core", ["batched", "reference"])
def test_array_opponents_equal_their_per_row_rules(name: str, oracle: type, core: str) -> None:
    env_id = DEFENDER_IDS["S1"]
    kw = {"obs": "full", "max_episode_steps": 45}
    a = _make(env_id, 3, core, attacker=name, **kw)
    b = _make(env_id, 3, "reference", attacker=oracle(), **kw)
    oa, _ = a.reset(seed=5)
    ob, _ = b.reset(seed=5)
    acts = np.random.default_rng(4).integers(0, 2, size=(100, 3))
    for t in range(100):
        assert np.array_equal(oa, ob), t
        oa, ra, *_ = a.step(acts[t])
        ob, rb, *_ = b.step(acts[t])
        assert np.array_equal(ra, rb), t


@pytest.mark.parametrize("bit_generator", [np.random.PCG64, np.random.MT19937, np.random.Philox])
def test_uniform_draws_equal_random_calls(bit_generator) -> None:
    from swq_gym.envs.opponents import uniform_draws

    a = [np.random.Generator(bit_generator(s)) for s in range(50)]
    b = [np.random.Generator(bit_generator(s)) for s in range(50)]
    for _ in range(3):
        assert np.array_equal(uniform_draws(a), np.array([g.random() for g in b]))
    for x, y in zip(a, b):  # the generators are left in the same states
        assert np.array_equal(x.bit_generator.random_raw(4), y.bit_generator.random_raw(4))
        assert x.random() == y.random()
    assert uniform_draws([]).shape == (0,)


@pytest.mark.parametrize(("strategy", "kw"), [
    ("S1", {}), ("S4-TT", {}), ("S2", {"mission_gap": (0.05, 0.05)}),
    ("S1", {"mission_gap": (0.3, 2.0), "t_end": 3.0}), ("S1", {"initial_mode": 1}),
])
def test_missions_drawn_in_one_pass_equal_a_modeplan_per_row(strategy: str, kw: dict) -> None:
    """PlanTables.store_missions' one-pass draw writes the tables _PlanArrays writes from a
    ModePlan per row, leaves every generator where mission_plan leaves it, and its lazily made
    plan draws the same later chunks."""
    from swq_gym.envs.batched import PlanTables
    from swq_gym.envs.defender import defender_setup
    from swq_gym.envs.rows import mission_plan

    cfg, opts, _ = defender_setup(strategy, **kw)
    B = 64
    lean, ref = PlanTables(B, cfg.horizon + 2), PlanTables(B, cfg.horizon + 2)
    ga = [np.random.default_rng(s) for s in range(B)]
    gb = [np.random.default_rng(s) for s in range(B)]
    lean.store_missions(list(range(B)), ga, cfg, opts)
    ref.store(list(range(B)), [mission_plan(cfg, opts, g) for g in gb])
    for name in ("MODE", "LAST", "GRID", "HAS_IN", "widths"):
        assert np.array_equal(getattr(lean, name), getattr(ref, name)), name
    assert lean.GRID.any() or lean.HAS_IN.any()
    for a, b in zip(ga, gb, strict=True):
        assert a.bit_generator.state == b.bit_generator.state
    k = np.full(B, int(lean.widths[0]) - 1)
    lean.cover_next(k, np.ones(B, dtype=bool))
    ref.cover_next(k, np.ones(B, dtype=bool))
    for name in ("MODE", "LAST", "GRID", "HAS_IN", "widths"):
        assert np.array_equal(getattr(lean, name), getattr(ref, name)), name
    assert [lean.plan(i).times for i in range(B)] == [ref.plan(i).times for i in range(B)]
