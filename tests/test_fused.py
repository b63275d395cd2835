"""The fused attacker core (swq_gym/envs/fused.py, swq_gym/kernels.py) against the reference.

The reference is the batched core with exact products, whose rows are bit for bit the scalar
ClosedLoop (tests/test_batch.py). The fused core uses plain loops and its own Padé exponential,
so states agree to rounding; every discrete event (the budget, jams, blocked jams, the
encoder's case, terminations) must be the same.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import swq_gym  # noqa: F401
from swq_gym import kernels
from swq_gym.envs.attacker import attacker_setup
from swq_gym.envs.batched import BatchedAttackerCore
from swq_gym.envs.fused import FusedAttackerCore
from swq_gym.errors import OptionError, ScheduleError


def _run_pair(strategy: str = "S1", B: int = 12, steps: int | None = None, seed: int = 1,
              p_jam: float = 0.5, **kw):
    cfg, opts = attacker_setup(strategy, **kw)
    ref, fu = BatchedAttackerCore(cfg, B, opts), FusedAttackerCore(cfg, B, opts)
    ref.reset_rows(list(range(B)), [np.random.default_rng(s) for s in range(B)])
    fu.reset_rows(list(range(B)), [np.random.default_rng(s) for s in range(B)])
    assert np.array_equal(ref.observe(), fu.observe())
    rng = np.random.default_rng(seed)
    cases: list[np.ndarray] = []
    worst = 0.0
    for k in range(steps or cfg.horizon):
        act = (rng.random(B) < p_jam).astype(np.int64)
        assert np.array_equal(ref.allowed_jam(), fu.allowed_jam()), k
        a, b = ref.step(act), fu.step(act)
        assert np.array_equal(a.applied, b.applied) and np.array_equal(a.blocked, b.blocked), k
        assert np.array_equal(np.array(a.terminated), b.terminated), k
        assert np.array_equal(ref.loop.case, fu.I[:, kernels.CASE]), k
        cases.append(fu.I[:, kernels.CASE].copy())
        x_ref, x = ref.loop.x.T, fu.x
        scale = np.maximum(np.abs(x_ref).max(axis=1, keepdims=True), 1e-300)
        worst = max(worst, float((np.abs(x - x_ref) / scale).max()))
        np.testing.assert_allclose(fu.enc_range, ref.loop.enc_range, rtol=1e-9)
        np.testing.assert_allclose(fu.dec_range, ref.loop.dec_range, rtol=1e-9)
        np.testing.assert_allclose(b.reward, a.reward, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(fu.observe(), ref.observe(), rtol=1e-5, atol=1e-5)
        if np.array(a.terminated).any():
            assert [ref.stop_reason[i] for i in np.flatnonzero(a.terminated)] == \
                [fu.stop_reason[i] for i in np.flatnonzero(b.terminated)]
            break
    assert worst < 1e-9
    return ref, fu, np.array(cases)


@pytest.mark.parametrize("kw", [{}, {"obs": "channel", "reward": "quadratic"},
                                {"strategy_options": {"decoder_centre": "as-printed"}},
                                {"strategy_options": {"gamma1_factor": "proof"}}])
def test_fused_rows_equal_the_reference_to_rounding(kw: dict) -> None:
    _, _, cases = _run_pair(**kw)
    # the episodes reach the encoder's Cases 1, 2, 3, 5 and 7 (Lemma 1)
    assert {1, 2, 3, 5, 7} <= set(np.unique(cases).tolist())


@pytest.mark.parametrize("kw", [{"system": "C", "steps": 300},
                                {"system": "B", "N": 75, "tau_d": 2.0, "tau_D": 1.5, "T": 3.0,
                                 "steps": 100}])
def test_fused_rows_equal_the_reference_on_examples_b_and_c(kw: dict) -> None:
    """Other state dimensions and constants: C (n = 4, the paper's S1 setting) and B (n = 2: the
    generic product loop and the 4-wide one; the paper gives no S1 setting for B, these are
    ours). On B the two cores' rounding differences grow about 10x every 25 periods (1e-13 of
    the state at 50 periods, 1e-11 at 100, beyond the 1e-9 of _run_pair near 130), so B runs
    100 periods."""
    _run_pair(**kw)


def test_fused_corollary_rows_equal_the_reference() -> None:
    _, _, cases = _run_pair("S1-cor", switching="corollary")
    assert 7 in cases


def test_decoder_case_8_reaches_the_kernel() -> None:
    """Case 8 of the decoder (Lemma 2) happens in these episodes: its two readings of the
    printed centre matrix give different trajectories, and each equals the reference."""
    _, a, _ = _run_pair(steps=300)
    _, b, _ = _run_pair(steps=300, strategy_options={"decoder_centre": "as-printed"})
    assert not np.array_equal(a.x, b.x)


def test_terminations_and_reasons_match() -> None:
    ref, fu, _ = _run_pair(budget="none", divergence_threshold=1.05, p_jam=0.9)
    assert any(r.startswith("diverged") for r in fu.stop_reason)


def test_rows_do_not_depend_on_the_batch() -> None:
    """Row i of a batch of 6 is bit for bit a batch of one with the same seed and actions."""
    cfg, opts = attacker_setup("S1")
    big = FusedAttackerCore(cfg, 6, opts)
    big.reset_rows(list(range(6)), [np.random.default_rng(s) for s in range(6)])
    one = FusedAttackerCore(cfg, 1, opts)
    one.reset_rows([0], [np.random.default_rng(4)])
    acts = np.random.default_rng(0).integers(0, 2, size=(200, 6))
    for t in range(200):
        big.step(acts[t])
        one.step(acts[t, 4:5])
        assert np.array_equal(big.F[4], one.F[0]) and np.array_equal(big.obs[4], one.obs[0])


def test_trace_replays_the_episode_on_the_reference_core() -> None:
    env = gym.make("SwqDoS-Strategy1-v0")
    assert env.unwrapped.core_kind == "fused"
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    norms = []
    for _ in range(150):
        _, _, term, _, info = env.step(int(rng.integers(0, 2)))
        norms.append(float(env.unwrapped.core.norm[0]))
    tr = env.unwrapped.trace()
    assert tr.n_steps == 150
    np.testing.assert_allclose(tr.norms[1:150], norms[:149], rtol=1e-9)  # x(t_150): not yet
    sched = env.unwrapped.core.dos_schedule(0)
    assert np.array_equal(~tr.delivered[:150], sched.lost_mask(tr.system.tau_s, 150))


def test_fused_errors_name_the_culprit() -> None:
    cfg, opts = attacker_setup("S2")
    with pytest.raises(OptionError, match="core='fused' cannot run strategy S2"):
        FusedAttackerCore(cfg, 2, opts)
    cfg, opts = attacker_setup("S1")
    with pytest.raises(OptionError, match="batch must be a positive integer"):
        FusedAttackerCore(cfg, 0, opts)
    core = FusedAttackerCore(cfg, 2, opts)
    with pytest.raises(RuntimeError, match="reset"):
        core.step(np.zeros(2))
    with pytest.raises(OptionError, match="S1-cor does not allow"):
        attacker_setup("S1-cor", switching="random")
    cfg, opts = attacker_setup("S1-cor", switching="corollary")
    core = FusedAttackerCore(cfg, 3, opts)
    core.reset_rows([0, 1, 2], [np.random.default_rng(s) for s in range(3)])
    core.PI[0, 1, 2] = 1  # a switch inside period 0 of row 1, which Corollary 1 excludes
    with pytest.raises(ScheduleError, match="S1-cor .*row 1, period 0"):
        core.step(np.zeros(3))
    env = gym.make("SwqDoS-Strategy1-v0", budget="none", divergence_threshold=1.01)
    env.reset(seed=0)
    for _ in range(600):
        *_, term, _, info = env.step(1)
        if term:
            break
    assert term and info["termination_reason"].startswith("diverged")
    with pytest.raises(RuntimeError, match="terminated"):
        env.unwrapped.step(1)


def test_plan_tables_equal_a_walk_of_the_mode_plan() -> None:
    """The plan tables of the fused core (_store_plans, _fill_plans) against the reference walk
    of ModePlan.current / advance, on a given signal with every kind of switch: two inside one
    period, inside followed by one exactly on the next instant, on the grid, and near the
    grid; rows stored together and out of order."""
    from swq_gym.envs.schedule import ModePlan
    from swq_gym.timing import SwitchingSignal

    cfg, opts = attacker_setup("S1")
    tau = cfg.tau_s
    given = SwitchingSignal(0, np.array([tau * 7 + 0.013, tau * 7 + 0.031, tau * 9,
                                         tau * 19 + 0.04, tau * 20, tau * 31 + 0.02,
                                         tau * 200 + 1e-12]),
                            np.array([1, 0, 1, 0, 1, 0, 1]))

    def plan(kind: object, seed: int) -> ModePlan:
        return ModePlan(kind, cfg.tau_d, tau, cfg.horizon, cfg.n_modes, 0,  # type: ignore[arg-type]
                        np.random.default_rng(seed), spread=opts.switching_spread)

    fu = FusedAttackerCore(cfg, 5, opts)
    fu.reset_rows(list(range(5)), [np.random.default_rng(s) for s in range(5)])
    kinds = [given, "random", given, "random"]
    rows = [3, 0, 4, 1]
    fu._store_plans(rows, [plan(k, s) for s, k in enumerate(kinds)])
    for s, (k, i) in enumerate(zip(kinds, rows)):
        ref = plan(k, s)
        for kk in range(cfg.horizon):
            mode, inside, grid = ref.current()
            assert fu.PI[kk, i, 0] == mode and bool(fu.PI[kk, i, 1]) == grid, (i, kk)
            assert fu.PF[kk, i, 0] == ref.last_switch_t, (i, kk)
            assert fu.PI[kk, i, 2] == len(inside), (i, kk)
            for j, (off, m) in enumerate(inside):
                assert fu.PF[kk, i, 1 + j] == off and fu.PI[kk, i, 3 + j] == m, (i, kk)
            ref.advance()
