"""The batched attacker core's switching plans (swq_gym/envs/batched.py over
swq_gym/envs/schedule.py's RowEvents): the events walked over rows give what ModePlan.current /
advance give row by row, with the same draws from the same generators."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swq_gym.envs.attacker import attacker_setup
from swq_gym.envs.batched import BatchedAttackerRows
from swq_gym.envs.schedule import (
    ModePlan,
    RowEvents,
    draws_nothing,
    lean_events,
    plan_events,
)
from swq_gym.timing import SwitchingSignal, random_switching

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_envs import _parity  # noqa: E402


def _given_signal(tau: float) -> SwitchingSignal:
    """Switches inside periods (two in one), exactly on the grid, next to it, past the chunk."""
    return SwitchingSignal(0, np.array([tau * 7 + 0.013, tau * 7 + 0.031, tau * 9,
                                        tau * 19 + 0.04, tau * 20, tau * 31 + 0.02,
                                        tau * 50 + 1e-12, tau * 707 + 0.02]),
                           np.array([1, 0, 1, 0, 1, 0, 1, 0]))


@pytest.mark.parametrize("switching", ["random", "random-spread0", "given", "periodic",
                                       "corollary"])
def test_batched_plans_walk_as_the_mode_plan(switching: str) -> None:
    """The batched engine's events (one list for every row when the law draws nothing, drawn by
    draw_random_chunks for random switching, from ModePlan otherwise) against ModePlan.current /
    advance with the same generators, per period: sigma(t_k), the switches inside, the switch at
    t_k, the last switch time; past the first drawn chunk, with rows reset together and out of
    order; and every generator is left in the state ModePlan leaves it in."""
    kw: dict[str, object] = {"tau_d": 0.5, "t_end": 2.0}
    if switching == "given":
        kw["switching"] = _given_signal(0.05)
    elif switching in ("periodic", "corollary"):
        kw["switching"] = switching
    elif switching == "random-spread0":
        kw["switching_spread"] = 0.0
    cfg, opts = attacker_setup("S3", budget="none", **kw)
    tau = cfg.tau_s
    B = 5
    core = BatchedAttackerRows(cfg, B, opts)
    core.reset_rows(list(range(B)), [np.random.default_rng(99) for _ in range(B)])
    rows = [3, 0, 4, 1]
    seeds = [11, 12, 13, 14]
    rngs = [np.random.default_rng(s) for s in seeds]
    core.reset_rows(rows, rngs)
    assert core._lean(rngs) == switching.startswith("random")
    assert (core._same is not None) == (switching in ("given", "periodic", "corollary"))
    refs = [ModePlan(opts.switching, cfg.tau_d, tau, cfg.horizon, cfg.n_modes,
                     cfg.initial_mode, np.random.default_rng(s), spread=opts.switching_spread)
            for s in seeds]
    for rng, ref in zip(rngs, refs):
        assert rng.bit_generator.state == ref.rng.bit_generator.state
    K = core.chunk + 40  # past the first chunk: the plan is extended on the way
    ev = core.events
    act = np.zeros(B, dtype=np.int64)
    seen = set()
    live = set(rows)
    for k in range(K):
        ins = ev.inside(core.k, np.ones(B, dtype=bool))
        for i, ref in zip(rows, refs):
            if i not in live:
                continue
            mode, inside, grid = ref.current()
            assert (int(ev.plant[i]), bool(ev.at[i])) == (mode, grid), (i, k)
            assert ins.get(i, []) == inside, (i, k)
            assert ev.last_t[i] == ref.last_switch_t, (i, k)
            seen.add((bool(inside), grid))
            ref.advance()
        live -= {i for i in live if core.stopped[i]}
        core.step(act, rows=np.array(sorted(live), dtype=np.int64))
    assert (True, False) in seen or switching in ("periodic", "random-spread0", "corollary")
    assert (False, True) in seen or switching == "random"
    assert live
    for i, ref in zip(rows, refs):
        assert core.modeplan(i).rng.bit_generator.state == ref.rng.bit_generator.state
        assert np.array_equal(core.switching_signal(i).times,
                              ref.signal(int(core.k[i])).times)
        assert core.modeplan(i).drawn_periods == ref.drawn_periods


def test_draws_nothing_is_what_the_plan_draws() -> None:
    for kind, n_modes, nothing in [("corollary", 2, True), ("corollary", 3, False),
                                   ("periodic", 3, True), ("none", 2, True),
                                   ("random", 2, False), (_given_signal(0.05), 2, True)]:
        assert draws_nothing(kind, n_modes) == nothing
        rng = np.random.default_rng(0)
        before = rng.bit_generator.state
        plan = ModePlan(kind, 0.5, 0.05, 40, n_modes, 0, rng)
        for _ in range(3):
            plan._extend()
        assert (rng.bit_generator.state == before) == nothing, kind


def test_lean_events_read_switches_as_mode_plan() -> None:
    """lean_events (every switch at once) against ModePlan._extend's reading of a first chunk."""
    tau, K = 0.05, 60
    for seed in range(20):
        sig = random_switching(0.07, K * tau, np.random.default_rng(seed), spread=2.0)
        times = np.unique(np.concatenate([sig.times, [1e-13, 3 * tau, K * tau,
                                                      K * tau + 0.01]]))
        sig = SwitchingSignal(0, times, (np.arange(times.size) + 1) % 2)
        plan = ModePlan(sig, 0.07, tau, K, 2, 0, np.random.default_rng(0))
        kept, key, off = lean_events(sig.times, tau, plan.chunk)
        got = list(zip(key[kept].tolist(), off[kept].tolist(), sig.modes[kept].tolist()))
        assert got == plan_events(plan)


@st.composite
def _signals(draw: st.DrawFn) -> tuple[SwitchingSignal, int]:
    tau = 0.05
    n_modes = draw(st.integers(2, 3))
    slots = draw(st.lists(st.tuples(st.integers(0, 45), st.sampled_from([0.0, 0.01, 0.02,
                                                                          0.03, 0.049])),
                          max_size=12, unique=True))
    times = sorted(k * tau + f for k, f in slots if k * tau + f > 0)
    modes, cur = [], 0
    for _ in times:
        cur = (cur + draw(st.integers(1, n_modes - 1))) % n_modes
        modes.append(cur)
    return SwitchingSignal(0, np.array(times), np.array(modes, dtype=np.int64)), n_modes


@settings(max_examples=60, deadline=None)
@given(plans=st.lists(_signals(), min_size=1, max_size=4),
       masks=st.lists(st.lists(st.booleans(), min_size=4, max_size=4), min_size=60,
                      max_size=60))
def test_row_events_walk_as_mode_plans(plans: list[tuple[SwitchingSignal, int]],
                                       masks: list[list[bool]]) -> None:
    """RowEvents over rows stepped at different times (random masks) against one ModePlan each
    (given signals: switches inside periods, several in one, exactly on the grid, at t_0)."""
    tau, K = 0.05, 40
    B = len(plans)
    refs = [ModePlan(sig, 0.5, tau, K, n, 0, np.random.default_rng(0)) for sig, n in plans]
    ev = RowEvents(B, tau, 0, width=2)
    lists = [plan_events(p) for p in refs]
    c = np.repeat(np.arange(B), [len(v) for v in lists])
    flat = [e for v in lists for e in v]
    r = np.arange(B)
    ev.set_rows(r, c, np.array([e[0] for e in flat], dtype=np.int64),
                np.array([e[1] for e in flat], dtype=np.float64),
                np.array([e[2] for e in flat], dtype=np.int64))
    ev.start(r)
    k = np.zeros(B, dtype=np.int64)
    for m in masks:
        step = np.array(m[:B]) & (k < K)
        ins = ev.inside(k, step)
        for i, ref in enumerate(refs):
            mode, inside, grid = ref.current()
            assert (int(ev.plant[i]), bool(ev.at[i]), float(ev.last_t[i])) == \
                (mode, grid, ref.last_switch_t)
            assert ins.get(i, []) == (inside if step[i] else [])
            if step[i]:
                ref.advance()
        ev.advance(k, step)
        k = k + step
    assert (ev.next_key[k >= K] >= 2 * K).all()


def test_batched_rows_being_reset_keep_their_generators() -> None:
    """Rows that the vector env resets in a step (NEXT_STEP autoreset) still run in the batched
    loop, but their plans are not extended past the drawn chunk: extending a random plan draws
    from the row's generator, which the reset then continues (the scalar env never draws it).
    t_end = 5 s (100 periods) = the chunk, episodes of 100 steps, terminations out of phase."""
    _parity("SwqDoS-Strategy2-v0", [0, 1, 2, 3], 400, ("batched", "reference"), tau_d=0.5,
            t_end=5.0, max_episode_steps=100, budget="none", divergence_threshold=1.05)
