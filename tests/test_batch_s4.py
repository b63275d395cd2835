"""swq_gym.engines.batch for Strategy 4 (S4-TT, S4-ET): BatchLoop rows against ClosedLoop, bit for bit.

The reference is the scalar :class:`~swq_gym.loop.ClosedLoop` (its S4 laws are pinned against
the paper elsewhere); with ``exact=True`` every row of :class:`~swq_gym.engines.batch.BatchLoop` must be
the scalar loop given the same inputs: state, held input, controller mode, encoder and decoder
ranges, the records of the instant (saturated, uniform, delivered, case, sent range), the
premise flag, stop reasons, and for S4-ET the zoom-out instant and the decoder's history of
ranges. Rows draw their own schedules: switches at sampling instants, or inside periods (which
break S4's premise), bursty, intermittent (the paper's n_min / n_max pattern at a random phase)
or no DoS. Rows stop (divergence), stay frozen, and are reset mid-run with new schedules.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swq_gym import systems
from swq_gym.engines.batch import BATCHED, BatchLoop
from swq_gym.errors import OptionError
from swq_gym.loop import ClosedLoop
from swq_gym.robustness import Robustness
from swq_gym.timing import corollary1_switching, random_switching

SYS = {name: systems.get(name) for name in "ABC"}

#: The S4 readings: both strategies, both readings of the ET decoder (equ_Ekd_ack_et).
READINGS = [("S4-TT", {}), ("S4-ET", {}), ("S4-ET", {"et_decoder": "as-printed"})]


class _Schedule:
    """One row's inputs over ``T`` periods."""

    def __init__(self, system: Any, T: int, rng: np.random.Generator) -> None:
        tau = system.tau_s
        dwell = float(rng.choice([0.35, 0.8, 2.0]))
        if rng.random() < 0.3:  # switches inside periods: S4's premise breaks
            sw = random_switching(dwell, T * tau, rng, n_modes=system.n_modes)
        else:
            sw = corollary1_switching(dwell, T * tau, tau, n_modes=system.n_modes, rng=rng)
        self.initial_mode = int(sw.initial_mode)
        self.mode, self.inside = sw.periods(tau, T)
        self.grid = sw.on_grid(tau, T)
        kind = rng.integers(4)
        if kind == 0:  # bursty: long outages, zoom-outs the decoder hears of late
            lost = np.zeros(T, dtype=bool)
            jam, ps, pc = False, rng.uniform(0.05, 0.25), rng.uniform(0.5, 0.9)
            for k in range(T):
                jam = bool(rng.random() < (pc if jam else ps))
                lost[k] = jam
        elif kind == 1:  # the paper's intermittent DoS (10 free, up to 4 jammed), random phase
            lost = ((np.arange(T) + rng.integers(14)) % 14 >= 10) & (rng.random(T) < 0.9)
        elif kind == 2:
            lost = rng.random(T) < 0.25
        else:
            lost = np.zeros(T, dtype=bool)
        self.lost = lost


class _Harness:
    """``B`` reference loops and one BatchLoop fed the same inputs, each row in its own local
    time (a reset row starts a new schedule at ``t_0``)."""

    def __init__(self, system: Any, strategy: str, N: int, B: int, T: int, seed: int,
                 opts: dict[str, Any], history: int = 64, threshold: float = 1e8) -> None:
        self.system, self.strategy, self.N, self.opts = system, strategy, N, opts
        self.T, self.threshold = T, threshold
        self.rng = np.random.default_rng(seed)
        self.sched = [_Schedule(system, T, self.rng) for _ in range(B)]
        self.bl = BatchLoop(system, strategy, N, batch=B, history=history,
                            initial_mode=[s.initial_mode for s in self.sched],
                            divergence_threshold=threshold, **opts)
        self.loops = [self._loop(s) for s in self.sched]
        self.t = [0] * B
        self.mismatches: list[tuple[int, int, list[str]]] = []
        self.cases: set[int] = set()
        self.late_news = 0  # ET: packets reporting a zoom-out older than t_k (a real replay)
        self.frozen_checks = 0
        self.stops = 0
        self.exhausted: set[int] = set()

    def _loop(self, s: _Schedule) -> ClosedLoop:
        return ClosedLoop(self.system, self.strategy, self.N, initial_mode=s.initial_mode,
                          divergence_threshold=self.threshold, **self.opts)

    def reset(self, rows: list[int]) -> None:
        modes = self.bl.modes0.copy()
        for i in rows:
            self.sched[i] = s = _Schedule(self.system, self.T, self.rng)
            self.loops[i] = self._loop(s)
            self.t[i] = 0
            modes[i] = s.initial_mode
            self.exhausted.discard(i)
        self.bl.reset(rows=np.array(rows), initial_mode=modes)

    def step(self) -> None:
        bl = self.bl
        ks = [min(t, self.T - 1) for t in self.t]
        lost = np.array([s.lost[k] for s, k in zip(self.sched, ks)])
        mode = np.array([s.mode[k] for s, k in zip(self.sched, ks)])
        at = np.array([s.grid[k] for s, k in zip(self.sched, ks)])
        inside = {i: s.inside[k] for i, (s, k) in enumerate(zip(self.sched, ks)) if s.inside[k]}
        stepped = []
        for i, L in enumerate(self.loops):
            if L.stop_reason:
                stepped.append(False)
                continue
            enc, dec = L.enc, L.dec
            if getattr(enc, "zoom_at", None) is not None and not lost[i] and \
                    enc.zoom_at > dec.last_delivery and enc.zoom_at < L.k:
                self.late_news += 1
            L.step(bool(lost[i]), int(mode[i]), inside.get(i, []), bool(at[i]))
            self.stops += bool(L.stop_reason)
            stepped.append(True)
        bl.step(lost, mode, at, inside)
        for i, L in enumerate(self.loops):
            if i in self.exhausted:
                continue
            if not stepped[i]:  # stopped earlier: the batch row is frozen
                self.frozen_checks += 1
                bad = [] if (np.array_equal(L.x, bl.x[:, i]) and L.k == bl.k[i]
                             and L.stop_reason == bl.stop_reason[i]) else ["frozen"]
            elif bl.stop_reason[i].startswith("decoder history exhausted"):
                self.exhausted.add(i)
                continue
            else:
                bad = _differences(L, bl, i, self.t[i])
                self.cases.add(int(L.h_case[self.t[i]]))
                self.t[i] += 1
            if bad:
                self.mismatches.append((i, self.t[i], bad))

    def run(self, steps: int, reset_every: int = 0) -> _Harness:
        for j in range(steps):
            self.step()
            if reset_every and j % reset_every == reset_every - 1:
                stopped = [i for i, L in enumerate(self.loops) if L.stop_reason]
                rows = sorted({*stopped[:2], int(self.rng.integers(len(self.loops)))})
                self.reset(rows)
        return self


def _differences(L: ClosedLoop, bl: BatchLoop, i: int, k: int) -> list[str]:
    """The fields where batch row ``i`` differs from loop ``L`` after the period ``k``."""
    checks = {
        "x": np.array_equal(L.x, bl.x[:, i]),
        "u": np.array_equal(L.u, bl.u[:, i]),
        "q": L.q == bl.q[i],
        "k": L.k == bl.k[i],
        "enc_range": L.enc.range == bl.enc_range[i],
        "dec_range": L.dec.range == bl.dec_range[i],
        "sent_range": L.h_encE[k] == bl.sent_range[i],
        "saturated": bool(L.h_sat[k]) == bool(bl.saturated[i]),
        "uniform": bool(L.h_uni[k]) == bool(bl.uniform[i]),
        "delivered": bool(L.h_deliv[k]) == bool(bl.delivered[i]),
        "case": int(L.h_case[k]) == int(bl.case[i]),
        "premise_ok": bool(L.enc.premise_ok) == bool(bl.premise_ok[i]),
        "stop_reason": L.stop_reason == bl.stop_reason[i],
    }
    if bl.et:
        za = L.enc.zoom_at
        checks["zoom_at"] = (-1 if za is None else za) == bl.enc_zoom_at[i]
        H, hist = bl.H, L.dec.history
        span = range(max(0, k - H + 1), k + 1)  # the decoder's ring holds t_{k-H+1} .. t_k
        checks["dec_history"] = all(hist[j] == bl.hist_range[j % H, i] for j in span)
    return [name for name, ok in checks.items() if not ok]


# ------------------------------------------------------------------------------- parity
def test_s4_is_batched() -> None:
    assert {"S4-TT", "S4-ET"} <= set(BATCHED)


@pytest.mark.parametrize(("strategy", "opts"), READINGS)
@settings(max_examples=6)
@given(seed=st.integers(0, 2**31 - 1))
def test_rows_are_the_scalar_core(strategy: str, opts: dict, seed: int) -> None:
    """Random schedules per row (switches at instants and inside periods, DoS of four kinds),
    resets mid-run: every row equals its reference loop at every step."""
    h = _Harness(SYS["B"], strategy, 3, 6, 160, seed, opts).run(160, reset_every=45)
    assert h.mismatches == [], h.mismatches[:5]
    assert not h.exhausted


@pytest.mark.parametrize(("strategy", "opts"), READINGS)
def test_rows_reach_every_branch(strategy: str, opts: dict) -> None:
    """A longer seeded run whose rows reach every branch of the laws, stop, stay frozen and are
    reset: Scenarios 1-4 (TT) or cases 1-3 (ET, zoom-outs included), and replays of zoom-outs
    that happened during an outage (``n_z > 0``)."""
    h = _Harness(SYS["B"], strategy, 3, 8, 300, 20240611, opts).run(300, reset_every=60)
    assert h.mismatches == [], h.mismatches[:5]
    assert h.cases >= ({1, 2, 3, 4} if strategy == "S4-TT" else {1, 2, 3})
    assert h.stops > 0 and h.frozen_checks > 0
    assert not all(bool(p) for p in h.bl.premise_ok)  # in-period switches were seen
    if strategy == "S4-ET":
        assert h.late_news > 0


@pytest.mark.parametrize(("sysname", "strategy", "N", "opts"), [
    ("B", "S4-TT", 3, {"n_min": 3, "n_max": 2, "tau_d": 0.07}),  # 1 or 2 varphi_5 jumps a period
    ("B", "S4-ET", 5, {"n_min": 3, "n_max": 2, "tau_d": 0.35}),
    ("B", "S4-ET", 5, {"n_min": 3, "n_max": 2, "tau_d": 0.35, "et_decoder": "as-printed"}),
    ("B", "S4-TT", 3, {"constants": "paper"}),
    ("B", "S4-ET", 3, {"constants": "paper", "et_decoder": "as-printed"}),
    ("A", "S4-TT", 5, {"n_min": 6, "n_max": 3}),
    ("A", "S4-ET", 5, {"n_min": 6, "n_max": 3}),
    ("C", "S4-ET", 7, {"et_decoder": "as-printed"}),
])
def test_rows_under_options_and_systems(sysname: str, strategy: str, N: int, opts: dict) -> None:
    h = _Harness(SYS[sysname], strategy, N, 5, 200, 7, opts).run(200, reset_every=70)
    assert h.mismatches == [], h.mismatches[:5]


def test_fast_mode_is_deterministic_and_close() -> None:
    """``exact=False`` (grouped products): the same inputs give the same bits; states agree
    with the exact mode to rounding over a short horizon (later a rounding difference can move
    a state across a quantizer cell boundary, and the trajectories part)."""
    system = SYS["B"]
    rng = np.random.default_rng(3)
    sched = [_Schedule(system, 150, rng) for _ in range(6)]
    a, b, c = (BatchLoop(system, "S4-ET", 3, batch=6, exact=e,
                         initial_mode=[s.initial_mode for s in sched]) for e in (True, False,
                                                                                 False))
    for k in range(150):
        args = (np.array([s.lost[k] for s in sched]), np.array([s.mode[k] for s in sched]),
                np.array([s.grid[k] for s in sched]),
                {i: s.inside[k] for i, s in enumerate(sched) if s.inside[k]})
        for bl in (a, b, c):
            bl.step(*args)
        if k < 20:
            np.testing.assert_allclose(b.x, a.x, rtol=1e-9, atol=1e-12)
            assert np.array_equal(a.case, b.case) and np.array_equal(a.uniform, b.uniform)
    assert np.array_equal(b.x, c.x, equal_nan=True)
    assert np.array_equal(b.enc_range, c.enc_range, equal_nan=True)


# --------------------------------------------------------------------- history and resets
def test_a_replay_beyond_the_ring_stops_the_row() -> None:
    """An S4-ET rebuild that reads further back than the decoder's ring stops the row with a
    stop reason naming the ring (never a silently wrong range); until then, and with a ring
    that is long enough, the row is the reference loop."""
    system = SYS["B"]
    B, K = 6, 80
    lost = np.zeros((B, K), dtype=bool)
    for i in range(B):  # an outage of 3 + 3 i periods from t_20 (in mode 2, the longer ones
        lost[i, 20:23 + 3 * i] = True  # see a zoom-out 10-15 periods before the next delivery)
    mode = np.ones(B, dtype=np.int64)
    for H, expect_stop in ((8, True), (64, False)):
        bl = BatchLoop(system, "S4-ET", 3, batch=B, history=H, initial_mode=1)
        loops = [ClosedLoop(system, "S4-ET", 3, initial_mode=1) for _ in range(B)]
        stopped_at: dict[int, int] = {}
        for k in range(K):
            for L, ls in zip(loops, lost[:, k]):
                if not L.stop_reason:
                    L.step(bool(ls), 1, [], False)
            bl.step(lost[:, k], mode)
            for i, L in enumerate(loops):
                if i in stopped_at:
                    continue
                if bl.stop_reason[i]:
                    stopped_at[i] = k
                    assert "decoder history exhausted" in bl.stop_reason[i]
                    assert "zoom-out rebuild" in bl.stop_reason[i]
                    assert f"the ring holds {H}" in bl.stop_reason[i]
                    assert not L.stop_reason  # the reference runs on: the batch refused
                    continue
                assert _differences(L, bl, i, k) == [], (H, k, i)
        assert bool(stopped_at) == expect_stop, (H, stopped_at)
        if expect_stop:  # the short outages fit the ring
            assert min(stopped_at) >= 3, stopped_at


def test_reset_rows_equal_a_fresh_batch() -> None:
    for strategy, opts in READINGS:
        used = BatchLoop(SYS["B"], strategy, 3, batch=3, **opts)
        fresh = BatchLoop(SYS["B"], strategy, 3, batch=3, **opts)
        rng = np.random.default_rng(0)
        for k in range(60):
            used.step(rng.random(3) < 0.4, np.full(3, (k // 20) % 2), np.full(3, k % 20 == 0))
        used.reset(rows=np.array([0, 1, 2]))
        for name in used._state_names:
            assert np.array_equal(getattr(used, name), getattr(fresh, name), equal_nan=True), \
                (strategy, name)


# ------------------------------------------------------------------------------- options
def test_options_are_honoured_or_refused_by_name() -> None:
    with pytest.raises(OptionError, match="range_floor"):
        BatchLoop("B", "S4-ET", 3, robustness=Robustness(range_floor=1e-3))
    with pytest.raises(OptionError, match="noise"):
        BatchLoop("B", "S2", 3, robustness=Robustness(noise=1e-3))
    BatchLoop("B", "S4-TT", 3, robustness=Robustness())  # all off: the paper's loop
    with pytest.raises(OptionError, match="n_max"):
        BatchLoop("B", "S4-ET", 3, history=4)  # the encoder reads E_{k - n_max}
    BatchLoop("B", "S4-TT", 3, history=2)  # the TT clock needs no history
    with pytest.raises(OptionError, match="et_decoder"):
        BatchLoop("B", "S4-ET", 3, et_decoder="guess")
    with pytest.raises(OptionError, match="et_decoder"):
        BatchLoop("B", "S4-TT", 3, et_decoder="replay")  # an ET option, unknown to TT
    with pytest.raises(OptionError, match="n_min"):
        BatchLoop("B", "S4-TT", 3, n_min=0)
    with pytest.raises(OptionError, match="tau_d"):
        BatchLoop("B", "S4-TT", 3, tau_d=-1.0)
    bl = BatchLoop("B", "S4-ET", 3, n_min=3, n_max=2, tau_d=0.5, et_decoder="as-printed")
    assert (bl.c.n_min, bl.c.n_max, bl.c.tau_d, bl.et_decoder) == (3, 2, 0.5, "as-printed")
