"""The fused attacker core (swq_gym/envs/fused.py, swq_gym/engines/kernels.py) against the reference.

The reference is the batched engine with exact products, whose rows are bit for bit the scalar
ClosedLoop (tests/test_batch.py). The fused engine uses plain loops and its own split flows (a
table of scipy's expm times a Taylor series), so states agree to rounding; every discrete event (the budget, jams, blocked jams, the
encoder's case, terminations) must be the same.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import swq_gym  # noqa: F401
from swq_gym.engines import kernels
from swq_gym.envs.attacker import attacker_setup
from swq_gym.envs.batched import BatchedAttackerRows
from swq_gym.envs.fused import FusedAttackerRows
from swq_gym.errors import OptionError, ScheduleError
from swq_gym.timing import SwitchingSignal


def _run_pair(strategy: str = "S1", B: int = 12, steps: int | None = None, seed: int = 1,
              p_jam: float = 0.5, **kw):
    cfg, opts = attacker_setup(strategy, **kw)
    ref, fu = BatchedAttackerRows(cfg, B, opts), FusedAttackerRows(cfg, B, opts)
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


def test_decoder_case_8_in_a_period_with_a_switch_inside() -> None:
    """A decoder Case 8 rebuild and a switch strictly inside the same period, with dwell times
    short enough to make it common (tau_d = 0.3 s). The kernel once named the rebuild's plant
    mode ``p``, the argument that points into the row's switch events, so the period's switch
    offsets were read from the wrong events: this setting failed on every one of 6 seeds
    before the S1 laws moved to strategies/s1.py (2026-12-17)."""
    for seed in (0, 3):
        _run_pair(B=16, steps=200, seed=seed, p_jam=0.6, tau_d=0.3, budget="none")


def test_terminations_and_reasons_match() -> None:
    ref, fu, _ = _run_pair(budget="none", divergence_threshold=1.05, p_jam=0.9)
    assert any(r.startswith("diverged") for r in fu.stop_reason)


def test_rows_do_not_depend_on_the_batch() -> None:
    """Row i of a batch of 6 is bit for bit a batch of one with the same seed and actions."""
    cfg, opts = attacker_setup("S1")
    big = FusedAttackerRows(cfg, 6, opts)
    big.reset_rows(list(range(6)), [np.random.default_rng(s) for s in range(6)])
    one = FusedAttackerRows(cfg, 1, opts)
    one.reset_rows([0], [np.random.default_rng(4)])
    acts = np.random.default_rng(0).integers(0, 2, size=(200, 6))
    for t in range(200):
        big.step(acts[t])
        one.step(acts[t, 4:5])
        assert np.array_equal(big.F[4], one.F[0]) and np.array_equal(big.obs[4], one.obs[0])


def test_trace_replays_the_episode_on_the_reference_core() -> None:
    env = gym.make("SwqDoS-Strategy1-v0")
    assert env.unwrapped.engine_kind == "compiled"
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    norms = []
    for _ in range(150):
        _, _, term, _, info = env.step(int(rng.integers(0, 2)))
        norms.append(float(env.unwrapped.rows.norm[0]))
    tr = env.unwrapped.trace()
    assert tr.n_steps == 150
    np.testing.assert_allclose(tr.norms[1:150], norms[:149], rtol=1e-9)  # x(t_150): not yet
    sched = env.unwrapped.rows.dos_schedule(0)
    assert np.array_equal(~tr.delivered[:150], sched.lost_mask(tr.system.tau_s, 150))


def test_fused_errors_name_the_culprit() -> None:
    cfg, opts = attacker_setup("S4-ET", strategy_options={"et_decoder": "as-printed"})
    with pytest.raises(OptionError, match="engine='compiled' cannot run S4-ET's et_decoder"):
        FusedAttackerRows(cfg, 2, opts)
    cfg, opts = attacker_setup("S1")
    with pytest.raises(OptionError, match="batch must be a positive integer"):
        FusedAttackerRows(cfg, 0, opts)
    core = FusedAttackerRows(cfg, 2, opts)
    with pytest.raises(RuntimeError, match="reset"):
        core.step(np.zeros(2))
    with pytest.raises(OptionError, match="S1-cor does not allow"):
        attacker_setup("S1-cor", switching="random")
    cfg, opts = attacker_setup("S1-cor", switching="corollary")
    core = FusedAttackerRows(cfg, 3, opts)
    core.reset_rows([0, 1, 2], [np.random.default_rng(s) for s in range(3)])
    core.EV_KEY[1, :2] = [1, kernels.NO_EVENT]  # a switch inside period 0 of row 1 (Cor. 1: none)
    core.I[1, kernels.EVP] = 0
    core._set_next(np.array([1]))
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


def _given_signal(tau: float) -> SwitchingSignal:
    # every kind of switch: two inside one period, inside followed by one exactly on the next
    # instant, on the grid, near the grid, and one inside the last period of the first chunk
    return SwitchingSignal(0, np.array([tau * 7 + 0.013, tau * 7 + 0.031, tau * 9,
                                        tau * 19 + 0.04, tau * 20, tau * 31 + 0.02,
                                        tau * 200 + 1e-12, tau * 707 + 0.02]),
                           np.array([1, 0, 1, 0, 1, 0, 1, 0]))


@pytest.mark.parametrize("switching", ["random", "given", "periodic", "random-spread0",
                                       "corollary"])
def test_switch_events_walk_as_the_mode_plan(switching: str) -> None:
    """The fused engine's switch events (drawn by draw_random_chunks for random switching, from
    ModePlan otherwise) against the reference walk of ModePlan.current / advance with the same
    generators: what the events give per period (FusedAttackerRows.periods), what the kernel
    keeps per row as it steps (sigma(t_k), the switch at t_k, the last switch time), past the
    first drawn chunk, with rows reset together and out of order; and every generator is left
    in the state ModePlan leaves it in."""
    from swq_gym.envs.schedule import ModePlan

    kw: dict[str, object] = {}
    if switching == "given":
        kw["switching"] = _given_signal(0.05)
    elif switching in ("periodic", "corollary"):
        kw["switching"] = switching
    elif switching == "random-spread0":
        kw["switching_spread"] = 0.0
    cfg, opts = attacker_setup("S1", budget="none", **kw)
    tau = cfg.tau_s
    B = 5
    fu = FusedAttackerRows(cfg, B, opts)
    fu.reset_rows(list(range(B)), [np.random.default_rng(99) for _ in range(B)])
    rows = [3, 0, 4, 1]
    seeds = [11, 12, 13, 14]
    rngs = [np.random.default_rng(s) for s in seeds]
    fu.reset_rows(rows, rngs)
    assert fu._lean(rngs) == (switching in ("random", "random-spread0"))
    # a plan that draws nothing: one event list for every row (schedule.draws_nothing)
    assert (fu._same is not None) == (switching in ("given", "periodic", "corollary"))
    refs = [ModePlan(opts.switching, cfg.tau_d, tau, cfg.horizon, cfg.n_modes,
                     cfg.initial_mode, np.random.default_rng(s), spread=opts.switching_spread)
            for s in seeds]
    for rng, ref in zip(rngs, refs):  # the same draws: the generators agree afterwards
        assert rng.bit_generator.state == ref.rng.bit_generator.state
    K = fu.chunk + 40  # past the first chunk: the plan is extended on the way
    walks = {i: fu.periods(i, fu.chunk) for i in rows}
    kinds = {(bool(w[k][1]), w[k][2]) for w in walks.values() for k in range(fu.chunk)}
    assert (True, False) in kinds or switching in ("periodic", "random-spread0",
                                                   "corollary")  # inside
    assert (False, True) in kinds or switching == "random"  # ... or exactly on the grid
    act = np.zeros(B, dtype=np.int64)
    live = set(rows)  # a row that stops (the given signal breaks the dwell time) is left out
    for k in range(K):
        for i, ref in zip(rows, refs):
            if i not in live:
                continue
            mode, inside, grid = ref.current()
            assert (int(fu.I[i, kernels.PLANT]), bool(fu.I[i, kernels.AT])) == (mode, grid), \
                (i, k)
            assert fu.F[i, fu._base + kernels.E_LAST_T] == ref.last_switch_t, (i, k)
            if k < fu.chunk:
                assert walks[i][k] == (mode, inside, grid), (i, k)
            ref.advance()
        live -= {i for i in live if fu.stopped[i]}
        fu.step(act, rows=sorted(live))
    assert live or switching in ("given", "periodic", "corollary")  # random: past the chunk
    for i, ref in zip(rows, refs):
        assert fu.modeplan(i).rng.bit_generator.state == ref.rng.bit_generator.state
        assert np.array_equal(fu.switching_signal(i).times,
                              ref.signal(int(fu.I[i, kernels.PERIOD])).times)


# --------------------------------------------------------------------------- threads
def _vector_rollout(threads: int | str, steps: int = 150, **kw) -> tuple[list, object]:
    """Everything a vector env returns over ``steps`` steps (autoresets, terminations, plans
    extended past the first chunk), and its core."""
    venv = gym.make_vec("SwqDoS-Strategy1-v0", num_envs=10, vectorization_mode="vector_entry_point",
                        threads=threads, max_episode_steps=60, t_end=2.0, tau_d=0.2, budget="none",
                        divergence_threshold=1.05, **kw)
    acts = (np.random.default_rng(5).random((steps, 10)) < 0.85).astype(np.int64)  # jam a lot
    out: list = [venv.reset(seed=list(range(10)))]
    for a in acts:
        out.append(venv.step(a))
    return out, venv.unwrapped.rows


def _assert_same(a: object, b: object, where: str = "") -> None:
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), where
        for key in a:
            _assert_same(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, (tuple, list)):
        assert len(a) == len(b), where
        for j, (x, y) in enumerate(zip(a, b)):
            _assert_same(x, y, f"{where}[{j}]")
    else:
        x, y = np.asarray(a), np.asarray(b)
        assert x.dtype == y.dtype and x.shape == y.shape, where
        assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), where


@pytest.mark.parametrize("obs", ["full", "channel"])
def test_threads_do_not_change_a_trajectory(obs: str) -> None:
    """Row ranges stepped on 3 threads (uneven: 3, 4, 3 rows) give, bit for bit, what one
    thread gives: observations, rewards, ends, infos, and the row state."""
    one, c1 = _vector_rollout(1, obs=obs)
    three, c3 = _vector_rollout(3, obs=obs)
    assert c1.threads == 1 and c3.threads == 3
    assert c3._ranges == [(0, 3), (3, 7), (7, 10)]
    _assert_same(one, three)
    ends = sum(int(np.sum(r[2])) for r in one[1:])
    assert ends > 0  # some rows diverged and were reset
    assert int(c1.I[:, kernels.WIDTH].max()) > c1.chunk + 1  # some plans were extended
    for name in ("F", "I", "HIST", "AUX", "EV_KEY", "obs"):
        _assert_same(getattr(c1, name), getattr(c3, name), name)


def test_threads_option() -> None:
    """``threads``: 'auto' gives each thread MIN_ROWS_PER_THREAD rows at least; bad values and
    threads on a core that has none are errors that name them."""
    from swq_gym.engines import threads as fused

    usable = fused.usable_cpus()
    assert fused.resolve_threads("auto", 1) == 1
    assert fused.resolve_threads("auto", fused.MIN_ROWS_PER_THREAD - 1) == 1
    assert fused.resolve_threads("auto", 2 * fused.MIN_ROWS_PER_THREAD) == min(usable, 2)
    assert fused.resolve_threads(2, 2) == 2

    def make(**kw):
        return gym.make_vec("SwqDoS-Strategy1-v0", num_envs=3,
                            vectorization_mode="vector_entry_point", **kw)

    for bad in (0, -1, 1.5, "many", True, None):
        with pytest.raises(OptionError, match="threads must be 'auto' or a positive integer"):
            make(threads=bad)
    with pytest.raises(OptionError, match="threads=4 is more than the 3 rows"):
        make(threads=4)
    with pytest.raises(OptionError, match="only the fused engine"):
        make(threads=2, engine="batched")
    with pytest.raises(OptionError, match="only the fused engine"):
        gym.make_vec("SwqDoS-Strategy4ET-v0", num_envs=3,
                     vectorization_mode="vector_entry_point", threads=2,
                     strategy_options={"et_decoder": "as-printed"})  # not fused: batched
    assert make(engine="batched").unwrapped.engine_kind == "batched"  # 'auto' fits every core
    assert make(threads=1, engine="reference").unwrapped.engine_kind == "reference"


def test_threaded_errors_leave_every_row_unstepped() -> None:
    """A row that cannot step stops the whole step before any range runs: S1-cor's switch inside
    a period (Corollary 1), and a terminated row."""
    cfg, opts = attacker_setup("S1-cor", switching="corollary")
    core = FusedAttackerRows(cfg, 6, opts, threads=2)
    core.reset_rows(list(range(6)), [np.random.default_rng(s) for s in range(6)])
    core.EV_KEY[4, :2] = [1, kernels.NO_EVENT]  # a switch inside period 0 of row 4
    core.I[4, kernels.EVP] = 0
    core._set_next(np.array([4]))
    F, I = core.F.copy(), core.I.copy()
    with pytest.raises(ScheduleError, match="row 4, period 0"):
        core.step(np.ones(6))
    assert np.array_equal(core.F, F) and np.array_equal(core.I, I)
    cfg, opts = attacker_setup("S1", budget="none", divergence_threshold=1.01)
    core = FusedAttackerRows(cfg, 4, opts, threads=2)
    core.reset_rows(list(range(4)), [np.random.default_rng(s) for s in range(4)])
    while not core.stopped.any():
        core.step(np.ones(4))
    F = core.F.copy()
    with pytest.raises(RuntimeError, match="terminated"):
        core.step(np.ones(4))
    assert np.array_equal(core.F, F, equal_nan=True)


def _child_steps(q) -> None:  # pragma: no cover - runs in a forked process
    out, _ = _vector_rollout(2, steps=20)
    q.put(out[-1][1].tolist())


def test_threads_work_in_a_forked_child() -> None:
    """After a fork (SB3's SubprocVecEnv), the child makes its own pool: the parent's threads do
    not exist there, and handing work to them would hang."""
    import multiprocessing as mp

    if "fork" not in mp.get_all_start_methods():
        pytest.skip("no fork on this platform")
    parent, _ = _vector_rollout(2, steps=20)  # the parent's pool exists now
    ctx = mp.get_context("fork")
    q = ctx.Queue()
    p = ctx.Process(target=_child_steps, args=(q,))
    p.start()
    p.join(timeout=120)
    assert p.exitcode == 0
    assert q.get(timeout=5) == parent[-1][1].tolist()


def test_threads_at_scale_run_at_once_and_agree() -> None:
    """2048 rows on 2 threads, whose ranges do run at the same time (each has its own scratch
    space), against one thread, bit for bit."""
    cores = []
    for threads in (1, 2):
        cfg, opts = attacker_setup("S1")
        core = FusedAttackerRows(cfg, 2048, opts, threads=threads)
        core.reset_rows(list(range(2048)), [np.random.default_rng(s) for s in range(2048)])
        acts = np.random.default_rng(0).integers(0, 2, size=(40, 2048))
        outs = [core.step(a) for a in acts]
        cores.append((core, outs))
    (c1, o1), (c2, o2) = cores
    for a, b in zip(o1, o2):
        assert np.array_equal(a.reward, b.reward) and np.array_equal(a.terms, b.terms)
    for name in ("F", "I", "HIST", "AUX", "obs"):
        _assert_same(getattr(c1, name), getattr(c2, name), name)


def test_a_threads_error_reaches_the_step() -> None:
    """An error in any range (here range 5, on whichever thread takes it) is raised by the step,
    after every other range has stepped."""
    cfg, opts = attacker_setup("S1")
    core = FusedAttackerRows(cfg, 2048, opts, threads=2)
    core.reset_rows(list(range(2048)), [np.random.default_rng(s) for s in range(2048)])
    real, seen = core._rows, []

    def rows(act, active, outf, outb, r, t):
        seen.append(r)
        if r == 5:
            raise FloatingPointError("non-finite observation")
        return real(act, active, outf, outb, r, t)

    core._rows = rows
    with pytest.raises(FloatingPointError, match="non-finite observation"):
        core.step(np.zeros(2048))
    assert sorted(seen) == list(range(len(core._ranges))) and len(core._ranges) == 8


def test_threaded_vector_env_pickles_mid_episode() -> None:
    """The pool is the process's, not the env's: a threaded env pickles and goes on the same."""
    import pickle

    venv = gym.make_vec("SwqDoS-Strategy1-v0", num_envs=16, threads=2,
                        vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    acts = np.random.default_rng(0).integers(0, 2, size=(30, 16))
    for a in acts[:10]:
        venv.step(a)
    twin = pickle.loads(pickle.dumps(venv.unwrapped))
    assert twin.rows.threads == 2
    for a in acts[10:]:
        _assert_same(venv.step(a), twin.step(a))
