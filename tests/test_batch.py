"""swq_gym.engines.batch: the batched engine against the scalar core, row by row, bit for bit.

The scalar :class:`~swq_gym.loop.ClosedLoop` is the reference (its laws are tested against the
lemmas elsewhere); :class:`~swq_gym.engines.batch.BatchLoop` with ``exact=True`` must reproduce every
row exactly: state, encoder and decoder ranges and centres, saturation and uniformity flags, the
case of every period, premise flags and stop reasons. Scenarios mix random switching (switches
inside periods, so Cases 3-8), bursty packet loss (long outages: Case 8 rebuilds) and grid
switching for Corollary 1.
"""

from __future__ import annotations

import numpy as np
import pytest

from swq_gym import paper, systems
from swq_gym.engines.batch import BATCHED, BatchLoop
from swq_gym.errors import OptionError, ScheduleError
from swq_gym.loop import ClosedLoop
from swq_gym.timing import corollary1_switching, random_switching

SYS = {name: systems.get(name) for name in "ABC"}


def _scenario(system, strategy: str, seed: int, K: int, tau_d: float, p_start: float = 0.3,
              p_continue: float = 0.8):
    tau = system.tau_s
    rng = np.random.default_rng(seed)
    if strategy == "S1-cor":
        sw = corollary1_switching(tau_d, K * tau, tau, n_modes=system.n_modes, rng=rng)
    else:
        sw = random_switching(tau_d, K * tau, rng, n_modes=system.n_modes)
    mode_at, inside = sw.periods(tau, K)
    on_grid = sw.on_grid(tau, K)
    lost = np.zeros(K, dtype=bool)
    jam = False
    for k in range(K):
        jam = bool(rng.random() < (p_continue if jam else p_start))
        lost[k] = jam
    return mode_at, inside, on_grid, lost


def _compare(sysname: str, strategy: str, N: int, B: int, K: int, tau_d: float,
             exact: bool = True, **opts) -> tuple[BatchLoop, list[ClosedLoop], int]:
    system = SYS[sysname]
    scen = [_scenario(system, strategy, s, K, tau_d) for s in range(B)]
    bl = BatchLoop(system, strategy, N, batch=B, exact=exact,
                   initial_mode=[int(s[0][0]) for s in scen], **opts)
    loops = [ClosedLoop(system, strategy, N, initial_mode=int(s[0][0]), **opts) for s in scen]
    mismatches = 0
    for k in range(K):
        lost = np.array([s[3][k] for s in scen])
        mode = np.array([s[0][k] for s in scen])
        at = np.array([s[2][k] for s in scen])
        ins = {i: s[1][k] for i, s in enumerate(scen) if s[1][k]}
        for i, L in enumerate(loops):
            if not L.stop_reason:
                L.step(bool(lost[i]), int(mode[i]), scen[i][1][k], bool(at[i]))
        bl.step(lost, mode, at, ins)
        for i, L in enumerate(loops):
            if L.stop_reason and L.k <= k:  # stopped earlier: the batch row is frozen
                continue
            same = (np.array_equal(L.x, bl.x[:, i]) and L.enc.range == bl.enc_range[i]
                    and L.dec.range == bl.dec_range[i]
                    and np.array_equal(L.enc.centre, bl.enc_centre[:, i])
                    and np.array_equal(L.dec.centre, bl.dec_centre[:, i])
                    and bool(L.h_sat[k]) == bool(bl.saturated[i])
                    and bool(L.h_uni[k]) == bool(bl.uniform[i])
                    and int(L.h_case[k]) == int(bl.case[i]) and L.q == bl.q[i]
                    and L.stop_reason == bl.stop_reason[i]
                    and bool(L.enc.premise_ok) == bool(bl.premise_ok[i]))
            if L.active:
                same = same and np.array_equal(L.e, bl.e[:, i])
            mismatches += not same
    return bl, loops, mismatches


CASES = [("A", "S1"), ("A", "S1-cor"), ("A", "S2"), ("A", "S3"), ("B", "S3"), ("C", "S1"),
         ("C", "S2"), ("C", "S3")]


@pytest.mark.parametrize(("sysname", "strategy"), CASES)
def test_exact_rows_are_the_scalar_core(sysname: str, strategy: str) -> None:
    st = paper.settings(sysname, strategy)
    bl, loops, bad = _compare(sysname, strategy, st["N"], 8, 300, st["tau_d"])
    assert bad == 0
    # the scenarios do reach the asynchronous cases
    cases = set().union(*(set(np.unique(L.h_case[: L.k]).tolist()) for L in loops))
    if strategy != "S1-cor":
        assert {1, 2} <= cases and cases & {3, 5, 7}


@pytest.mark.parametrize("opts", [{"decoder_centre": "as-printed"}, {"gamma1_factor": "proof"}])
def test_exact_rows_under_s1_options(opts: dict) -> None:
    assert _compare("A", "S1", 5, 6, 300, 0.6, **opts)[2] == 0


@pytest.mark.parametrize(("strategy", "opts"), [("S1-cor", {"cor_n": "as-printed"}),
                                                ("S2", {"constants": "paper"}),
                                                ("S3", {"constants": "paper"})])
def test_exact_rows_under_other_options(strategy: str, opts: dict) -> None:
    st = paper.settings("A", strategy)
    assert _compare("A", strategy, st["N"], 6, 300, st["tau_d"], **opts)[2] == 0


def test_case8_rebuilds_are_exercised_and_exact() -> None:
    """Long outages with a switch inside: the decoder rebuilds from its ring (Case 8)."""
    system = SYS["A"]
    B, K = 6, 200
    loops = [ClosedLoop(system, "S1", 3) for _ in range(B)]
    bl = BatchLoop(system, "S1", 3, batch=B)
    mode, dec_cases = 0, set()
    for k in range(K):
        # row i: an outage of 5 + i periods every 40 periods, the plant switching inside it
        lost = np.array([(k % 40) < 5 + i for i in range(B)])
        ins = {i: [(0.013, 1 - mode)] for i in range(B)} if k % 40 == 2 else {}
        modes = np.full(B, mode)
        for i, L in enumerate(loops):
            L.step(bool(lost[i]), mode, ins.get(i, []), False)
            dec_cases.add(L.dec.last_case)
        bl.step(lost, modes, None, ins)
        for i, L in enumerate(loops):
            assert np.array_equal(L.x, bl.x[:, i]) and L.dec.range == bl.dec_range[i], (k, i)
            assert np.array_equal(L.dec.centre, bl.dec_centre[:, i]), (k, i)
        if ins:
            mode = 1 - mode
    assert 8 in dec_cases


def test_fast_mode_is_deterministic_close_and_uniform() -> None:
    """``exact=False``: the same inputs give the same bits; states agree with the exact mode to
    rounding; encoder and decoder never desynchronise from rounding (uniform wherever the exact
    mode is)."""
    system = SYS["A"]
    K, B = 200, 6
    scen = [_scenario(system, "S1", s, K, 1.0) for s in range(B)]
    fast = [BatchLoop(system, "S1", 3, batch=B, exact=False) for _ in range(2)]
    exact = BatchLoop(system, "S1", 3, batch=B, exact=True)
    for k in range(K):
        lost = np.array([s[3][k] for s in scen])
        mode = np.array([s[0][k] for s in scen])
        at = np.array([s[2][k] for s in scen])
        ins = {i: s[1][k] for i, s in enumerate(scen) if s[1][k]}
        for bl in (*fast, exact):
            bl.step(lost, mode, at, ins)
        assert np.array_equal(fast[0].uniform, exact.uniform)
        assert np.array_equal(fast[0].case, exact.case)
    assert np.array_equal(fast[0].x, fast[1].x)
    assert np.array_equal(fast[0].enc_range, fast[1].enc_range)
    np.testing.assert_allclose(fast[0].x, exact.x, rtol=1e-9, atol=1e-12)


def test_reset_rows_equal_a_fresh_batch() -> None:
    """A reset row is exactly a new row (no state survives, whatever arrays the step shared)."""
    for strategy, N in (("S1", 3), ("S3", 175)):
        used = BatchLoop(SYS["A"], strategy, N, batch=3)
        fresh = BatchLoop(SYS["A"], strategy, N, batch=3)
        rng = np.random.default_rng(0)
        for _ in range(40):
            used.step(rng.random(3) < 0.4, np.zeros(3, dtype=np.int64))
        used.reset(rows=np.array([0, 1, 2]))
        for name in used._state_names:
            assert np.array_equal(getattr(used, name), getattr(fresh, name), equal_nan=True), \
                name


def test_stopped_rows_are_frozen_and_reset() -> None:
    bl = BatchLoop(SYS["A"], "S3", 175, batch=3, divergence_threshold=2.0)
    lost = np.array([True, False, False])
    for _ in range(400):
        bl.step(lost, np.zeros(3, dtype=np.int64))
        if bl.stopped[0]:
            break
    assert bl.stopped[0] and bl.stop_reason[0].startswith("diverged")
    x_stop, k_stop = bl.x[:, 0].copy(), int(bl.k[0])
    for _ in range(5):
        bl.step(lost, np.zeros(3, dtype=np.int64))
    assert np.array_equal(bl.x[:, 0], x_stop) and int(bl.k[0]) == k_stop
    bl.reset(rows=np.array([True, False, False]))
    assert not bl.stopped[0] and bl.stop_reason[0] == "" and int(bl.k[0]) == 0
    assert np.array_equal(bl.x[:, 0], bl.x0)


def test_errors_name_the_culprit() -> None:
    with pytest.raises(OptionError, match="no batched engine"):
        BatchLoop("B", "S9", 3)
    with pytest.raises(OptionError, match="batch"):
        BatchLoop("A", "S1", 3, batch=0)
    with pytest.raises(OptionError, match="history"):
        BatchLoop("A", "S1", 3, history=1)
    with pytest.raises(OptionError, match="N must be an odd"):
        BatchLoop("A", "S1", 4)
    with pytest.raises(OptionError, match="unknown"):
        BatchLoop("A", "S1", 3, bogus=1)
    bl = BatchLoop("A", "S1", 3, batch=2)
    with pytest.raises(OptionError, match="shape"):
        bl.step(np.zeros(3, dtype=bool), np.zeros(3, dtype=np.int64))
    with pytest.raises(ScheduleError, match="mode outside"):
        bl.step(np.zeros(2, dtype=bool), np.array([0, 5]))
    cor = BatchLoop("A", "S1-cor", 3, batch=2)
    with pytest.raises(ScheduleError, match="Corollary 1"):
        cor.step(np.zeros(2, dtype=bool), np.zeros(2, dtype=np.int64), None, {1: [(0.01, 1)]})


def test_batched_strategies_listed() -> None:
    assert set(BATCHED) == {"S1", "S1-cor", "S2", "S3", "S4-TT", "S4-ET"}


def test_fast_split_exponential_matches_scipy() -> None:
    """The fast mode's batched Padé-13 exponential (``_expm_stack``) against scipy's expm on the
    generators the split maps use (every system, offsets over the period, and large norms)."""
    from scipy.linalg import expm

    from swq_gym.engines.batch import _expm_stack

    rng = np.random.default_rng(0)
    for name in "ABC":
        bl = BatchLoop(SYS[name], "S1", 3, batch=1)
        G = bl.G_active.reshape(-1, *bl.G_active.shape[2:])
        for scale in (SYS[name].tau_s, 10.0):
            A = G[rng.integers(0, len(G), 64)] * rng.uniform(0, scale, 64)[:, None, None]
            ref = expm(A)
            err = np.abs(_expm_stack(A) - ref).max(axis=(1, 2)) / np.abs(ref).max(axis=(1, 2))
            assert err.max() < 1e-12, (name, scale, err.max())


def test_bench_batch_rate_runs() -> None:
    """The benchmark's batched-core rate (a smoke test: speed is never asserted in tests)."""
    from swq_gym.bench import s1_batch_periods_per_s

    assert s1_batch_periods_per_s(0.0, batch=4) > 0
    assert s1_batch_periods_per_s(0.0, batch=4, exact=False) > 0


@pytest.mark.parametrize("active", [True, False])
def test_split_maps_are_the_scalar_flows_bit_for_bit(active: bool) -> None:
    """split_maps (distinct segments exponentiated once, in one stacked expm call, and looked
    up in a cache kept across calls) against the scalar core's Flows.active / Flows.passive per
    row, bit for bit: one, two and three switches in a period, plant and controller modes
    equal or not, offsets repeated across rows and calls, on every system."""
    from swq_gym.engines.batch import SEGMENT_CACHE, split_maps
    from swq_gym.flows import Flows, segments_of

    rng = np.random.default_rng(4)
    for name in "ABC":
        sysm = SYS[name]
        bl = BatchLoop(sysm, "S1" if active else "S3", 3, batch=1)
        flows = Flows(sysm)
        G = bl.G_active if active else bl.G_passive
        tau, m, n = sysm.tau_s, sysm.n_modes, sysm.n_x
        pool = rng.uniform(0.01, 0.99, 5) * tau  # a few offsets, so rows repeat them
        cache: dict = {}
        for _ in range(4):
            R = 12
            mode = rng.integers(0, m, R)
            q = rng.integers(0, m, R)
            inside = []
            for _r in range(R):
                offs = np.sort(rng.choice(pool, rng.integers(1, 4), replace=False)).tolist()
                inside.append([(o, int(rng.integers(0, m))) for o in offs])
            for c in (None, cache):
                M = split_maps(G, active, n, tau, q, mode, inside, True, c)
                for r in range(R):
                    segs = segments_of(int(mode[r]), inside[r], tau)
                    ref = flows.active(segs, int(q[r])) if active else flows.passive(segs)
                    assert M[r].tobytes() == np.ascontiguousarray(ref).tobytes(), (name, r)
        assert 0 < len(cache) <= SEGMENT_CACHE
