"""swq_gym.engines: the one engine interface, its engines, bit for bit, and make_engine.

The engines (:class:`~swq_gym.engines.batch.BatchLoop`, :class:`~swq_gym.engines.compiled.CompiledRows`,
:class:`~swq_gym.engines.ReferenceRows`) satisfy :class:`~swq_gym.engines.Engine`. The batched
and the reference engine, fed the same per-row inputs (random switching with switches inside
periods or on the grid, bursty or intermittent DoS, resets mid-run), are equal bit for bit in
every observed array, for every batched strategy; a clone stepped equals its source rows
stepped, and leaves them alone. The compiled engine equals the reference to rounding
(tests/test_compiled_engine.py).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from engine_checks import RowInputs, differences
from test_batch import _scenario
from test_batch_s4 import _Schedule

from swq_gym import paper, systems
from swq_gym.engines import (
    ENGINE_METHODS,
    ENGINE_STATE,
    ENGINES,
    Engine,
    ReferenceRows,
    clone_loop,
    make_engine,
)
from swq_gym.engines.batch import BATCHED, BatchLoop
from swq_gym.engines.compiled import CompiledRows
from swq_gym.errors import OptionError, ScheduleError
from swq_gym.loop import ClosedLoop
from swq_gym.robustness import Robustness

SYS = {name: systems.get(name) for name in "ABC"}
BOOL = ("stopped", "premise_ok", "saturated", "uniform", "delivered")
INT = ("q", "k", "case")


def _setup(strategy: str) -> tuple[Any, int, float]:
    """System, N and dwell time of a strategy's scenarios (S4 on Example B, as in
    tests/test_batch_s4.py; the others at the paper's settings on Example A)."""
    if strategy.startswith("S4"):
        return SYS["B"], 3, 0.8
    st = paper.settings("A", strategy)
    return SYS["A"], int(st["N"]), min(float(st["tau_d"]), 0.6)


class _Inputs(RowInputs):
    """Per-row inputs over ``K`` periods (each row in its own local time, restarted by a
    reset)."""

    def __init__(self, strategy: str, B: int, K: int, seed: int) -> None:
        self.system, self.N, self.tau_d = _setup(strategy)
        self.strategy, self.K = strategy, K
        self.rng = np.random.default_rng(seed)
        self._start(B)

    def _draw(self, i: int) -> tuple[np.ndarray, list[Any], np.ndarray, np.ndarray, int]:
        if self.strategy.startswith("S4"):
            s = _Schedule(self.system, self.K, self.rng)
            return s.mode, list(s.inside), s.grid, s.lost, s.initial_mode
        mode, inside, grid, lost = _scenario(self.system, self.strategy,
                                             int(self.rng.integers(2**31)), self.K, self.tau_d)
        return mode, list(inside), grid, lost, int(mode[0])




# --------------------------------------------------------------------------- the protocol
def test_the_protocol_names_exactly_the_documented_members() -> None:
    members = {n for n in vars(Engine) if not n.startswith("_")}
    assert members == set(ENGINE_STATE) | set(ENGINE_METHODS) | {"name"}
    assert ENGINES == ("auto", "batched", "compiled", "reference")


@pytest.mark.parametrize("engine", ["batched", "compiled", "reference"])
@pytest.mark.parametrize("strategy", ["S1", "S2", "S4-ET"])
def test_every_engine_satisfies_the_protocol(engine: str, strategy: str) -> None:
    system, N, _ = _setup(strategy)
    eng = make_engine(system, strategy, N, 3, engine)
    assert isinstance(eng, Engine)
    assert isinstance(eng, {"batched": BatchLoop, "compiled": CompiledRows,
                            "reference": ReferenceRows}[engine])
    n, B = system.n_x, 3
    for name in ENGINE_STATE + ENGINE_METHODS:
        assert hasattr(eng, name), name
    assert eng.B == B and eng.system is system and eng.strategy == strategy and eng.N == N
    for name in ("x", "enc_centre", "dec_centre", "enc_offset"):
        assert np.asarray(getattr(eng, name)).shape == (n, B), name
    for name in ("q", "k", "enc_range", "dec_range", "norm", "sent_range") + BOOL + INT:
        assert np.asarray(getattr(eng, name)).shape == (B,), name
    for name in BOOL:
        assert np.asarray(getattr(eng, name)).dtype == bool, name
    for name in INT:
        assert np.asarray(getattr(eng, name)).dtype == np.int64, name
    assert list(eng.stop_reason) == [""] * B
    for name in ENGINE_METHODS:
        assert callable(getattr(eng, name))
    assert isinstance(eng.clone([0, 0]), Engine)


# --------------------------------------------------------------------------- bit for bit
@pytest.mark.parametrize("strategy", BATCHED)
@pytest.mark.parametrize("seed", [0, 1])
def test_reference_rows_are_the_batched_rows_bit_for_bit(strategy: str, seed: int) -> None:
    """Both engines from make_engine, the same per-row inputs, resets mid-run: every observed
    array equal, bit for bit, at every step."""
    B, K = 6, 120
    inp = _Inputs(strategy, B, K, seed)
    kw: dict[str, Any] = {"initial_mode": inp.modes0}
    a = make_engine(inp.system, strategy, inp.N, B, "batched", **kw)
    b = make_engine(inp.system, strategy, inp.N, B, "reference", **kw)
    assert not differences(a, b)
    cases: set[int] = set()
    for j in range(K):
        lost, mode, at, inside = inp.period()
        a.step(lost, mode, at, inside)
        b.step(lost, mode, at, inside)
        inp.advance()
        bad = differences(a, b)
        assert not bad, (j, bad)
        cases |= set(a.case.tolist())
        if j % 50 == 49:
            rows = sorted({int(inp.rng.integers(B)), int(inp.rng.integers(B))})
            inp.redraw(rows)
            a.reset(np.array(rows), inp.modes0)
            b.reset(np.array(rows), inp.modes0)
            assert not differences(a, b), ("reset", rows)
    assert len(cases) > 2  # the schedules reach beyond the attack-free cases


def test_stopped_reference_rows_keep_their_state() -> None:
    """Rows that diverge stop in both engines alike and stay frozen, records included."""
    system = SYS["A"]
    x0 = float(np.abs(system.x0).max())
    a = make_engine(system, "S1", 3, 4, "batched", divergence_threshold=1.5 * x0)
    b = make_engine(system, "S1", 3, 4, "reference", divergence_threshold=1.5 * x0)
    lost = np.array([True, True, False, True])
    for _ in range(60):
        a.step(lost, np.ones(4, dtype=np.int64))
        b.step(lost, np.ones(4, dtype=np.int64))
        assert not differences(a, b)
    assert b.stopped.any() and all(r.startswith("diverged") for r in np.array(
        b.stop_reason)[b.stopped])
    snap = b.clone(np.arange(4))
    s = b.stopped.copy()
    a.step(~lost, np.zeros(4, dtype=np.int64))
    b.step(~lost, np.zeros(4, dtype=np.int64))
    assert not differences(a, b)
    assert not differences(b, snap.clone(np.flatnonzero(s)), np.flatnonzero(s))


# --------------------------------------------------------------------------- clone
@pytest.mark.parametrize(("engine", "strategy", "opts"), [
    ("batched", "S1", {}), ("batched", "S3", {}), ("batched", "S4-ET", {}),
    ("reference", "S1", {}), ("reference", "S2", {}), ("reference", "S4-TT", {}),
    ("reference", "S1", {"robustness": Robustness(noise=1e-3, disturbance=1e-3,
                                                  range_floor=1e-6), "seed": 3}),
])
def test_clone_then_step_is_the_source_stepped(engine: str, strategy: str, opts: dict) -> None:
    """A clone's row j stepped with row idx[j]'s inputs equals row idx[j] of the original
    stepped (bit for bit), and the original equals an engine never cloned (independence)."""
    B, K1, K2 = 4, 30, 40
    inp = _Inputs(strategy, B, K1 + K2, 5)
    kw = {"initial_mode": inp.modes0, **opts}
    orig = make_engine(inp.system, strategy, inp.N, B, engine, **kw)
    ctrl = make_engine(inp.system, strategy, inp.N, B, engine, **kw)
    for _ in range(K1):
        args = inp.period()
        orig.step(*args)
        ctrl.step(*args)
        inp.advance()
    idx = [2, 0, 2, 3, 1]
    twin = orig.clone(idx)
    assert twin.B == len(idx) and not differences(orig, twin, idx)
    for _ in range(K2):
        twin.step(*inp.period(idx))  # first: the clone must not move its source
        args = inp.period()
        orig.step(*args)
        ctrl.step(*args)
        inp.advance()
        assert not differences(orig, twin, idx)
        assert not differences(orig, ctrl)


def test_clone_loop_copies_the_random_streams() -> None:
    lp = ClosedLoop("A", "S1", 3, robustness=Robustness(noise=1e-2), seed=1)
    cp = clone_loop(lp)
    for _ in range(5):
        cp.step(False, 0)
    for _ in range(5):
        lp.step(False, 0)
    assert np.array_equal(lp.x, cp.x) and lp.enc.range == cp.enc.range


# --------------------------------------------------------------------------- make_engine
def test_auto_picks_the_batched_engine_unless_a_robustness_option_is_on() -> None:
    for strategy in BATCHED:
        system, N, _ = _setup(strategy)
        assert isinstance(make_engine(system, strategy, N, 2), BatchLoop)
    rob = Robustness(noise=1e-3)
    assert isinstance(make_engine("A", "S1", 3, 2, robustness=rob, seed=0), ReferenceRows)
    assert isinstance(make_engine("A", "S1", 3, 2, robustness=Robustness()), BatchLoop)
    # the reference ignores the batched engine's ring, the batched the reference's buffers
    assert isinstance(make_engine("A", "S1", 3, 1, "reference", history=8), ReferenceRows)
    assert isinstance(make_engine("A", "S1", 3, 1, "batched", capacity=8, ring=True), BatchLoop)


@pytest.mark.parametrize(("args", "kw", "match"), [
    (("A", "S1", 3, 1, "numba"), {}, "engine must be one of"),
    (("A", "S1", 3, 1, "batch"), {}, "engine='batch' is now engine='batched'"),
    (("A", "S1", 3, 1, "rows"), {}, "engine='rows' is now engine='reference'"),
    (("A", "S1", 3, 1, "loop"), {}, "engine='loop' is now engine='reference'"),
    (("A", "S1", 3, 1, "fused"), {}, "engine='fused' is now engine='compiled'"),
    (("A", "S1", 3, 1, "batched"), {"robustness": Robustness(noise=1e-3)}, "robustness"),
    (("A", "S9", 3, 1, "batched"), {}, "S9"),
    (("A", "S1", 3, 1, "reference"), {"exact": False}, "exact=False"),
    (("A", "S1", 3, 1, "auto"), {"exact": False, "robustness": Robustness(noise=1e-3)},
     "exact=False"),
    (("A", "S1", 3, 0, "reference"), {}, "batch"),
    (("A", "S1", 3, 2, "reference"), {"initial_mode": 5}, "initial_mode"),
    (("A", "S1", 3, 1, "reference"), {"colour": 1}, "colour"),
])
def test_make_engine_errors_name_the_culprit(args: tuple, kw: dict, match: str) -> None:
    with pytest.raises(OptionError, match=match):
        make_engine(*args, **kw)


@pytest.mark.parametrize("engine", ["batched", "compiled", "reference"])
def test_engine_errors_name_the_culprit(engine: str) -> None:
    eng = make_engine("A", "S1", 3, 2, engine)
    with pytest.raises(OptionError, match="shape"):
        eng.step(np.zeros(3, dtype=bool), np.zeros(3, dtype=np.int64))
    with pytest.raises(ScheduleError, match="mode outside"):
        eng.step(np.zeros(2, dtype=bool), np.array([0, 7]))
    with pytest.raises(OptionError, match="row indices"):
        eng.clone([0, 2])
    with pytest.raises(OptionError, match="row indices"):
        eng.clone([])
    with pytest.raises(OptionError, match="initial_mode"):
        eng.reset(initial_mode=9)


def test_rows_over_given_loops_cannot_reset() -> None:
    rows = ReferenceRows.from_loops([ClosedLoop("A", "S1", 3)])
    rows.step(np.array([False]), np.array([1]))
    assert rows.k.tolist() == [1] and rows.clone([0, 0]).B == 2
    with pytest.raises(OptionError, match="cannot be reset"):
        rows.reset()
    with pytest.raises(OptionError, match="at least one"):
        ReferenceRows.from_loops([])


# --------------------------------------------------------------------------- rows= and put
@pytest.mark.parametrize("engine", ["batched", "compiled", "reference"])
@pytest.mark.parametrize("strategy", ["S1", "S2", "S4-ET"])
def test_step_rows_steps_only_those_rows(engine: str, strategy: str) -> None:
    """``step(..., rows=)``: the rows named (indices or a mask) step as in a step of every
    row; the others keep their state and records, bit for bit, whatever their inputs say."""
    B, K = 5, 60
    inp = _Inputs(strategy, B, K, 2)
    kw: dict[str, Any] = {"initial_mode": inp.modes0}
    a = make_engine(inp.system, strategy, inp.N, B, engine, **kw)
    full = make_engine(inp.system, strategy, inp.N, B, engine, **kw)
    rng = np.random.default_rng(0)
    for j in range(K):
        on = rng.random(B) < 0.6
        rows: Any = on if j % 2 else np.flatnonzero(on).tolist()
        before = a.clone(np.arange(B))
        lost, mode, at, inside = inp.period()
        a.step(lost, mode, at, inside, rows=rows)
        # full: the same rows stepped, the others frozen by a clone taken before
        full = before.clone(np.arange(B))
        full.step(lost, mode, at, inside)
        on_idx, off_idx = np.flatnonzero(on), np.flatnonzero(~on)
        if on_idx.size:
            assert not differences(a, full.clone(on_idx), on_idx), j
        if off_idx.size:
            assert not differences(a, before.clone(off_idx), off_idx), j
        inp.advance()
    assert int(a.k.max()) > int(a.k.min())  # rows ran apart


@pytest.mark.parametrize("engine", ["batched", "compiled", "reference"])
def test_step_rows_errors_name_the_culprit(engine: str) -> None:
    eng = make_engine("A", "S1", 3, 3, engine)
    z, m = np.zeros(3, dtype=bool), np.zeros(3, dtype=np.int64)
    with pytest.raises(OptionError, match=r"row indices in 0\.\.2, got \[3\]"):
        eng.step(z, m, rows=[3])
    with pytest.raises(OptionError, match=r"mask must have shape \(3,\)"):
        eng.step(z, m, rows=np.array([True, False]))
    with pytest.raises(OptionError, match="bool mask or integer indices"):
        eng.step(z, m, rows=np.array([0.5]))
    # a row not stepped may carry any mode; a row stepped may not
    eng.step(z, np.array([0, 9, 0]), rows=[0, 2])
    with pytest.raises(ScheduleError, match="mode outside"):
        eng.step(z, np.array([0, 9, 0]), rows=[1])
    assert eng.k.tolist() == [1, 0, 1]


def test_unfilled_rows_are_filled_by_put() -> None:
    """``ReferenceRows.unfilled`` then ``put``: the rows are the loops put (kept, not copied),
    their records read off the loops; stepping them steps the loops, bit for bit a loop
    stepped alone."""
    system = SYS["A"]
    rows = ReferenceRows.unfilled(system, "S2", 3, 3)
    assert [rows.filled(i) for i in range(3)] == [False] * 3 and rows.loops == [None] * 3
    loops = [ClosedLoop(system, "S2", 3, initial_mode=m) for m in (0, 1, 0)]
    alone = [clone_loop(lp) for lp in loops]
    for i in (2, 0):
        rows.put(i, loops[i])
    assert rows.filled(0) and not rows.filled(1) and rows.loops[0] is loops[0]
    # the unfilled row does not step (rows=), nor may it be read
    rows.step(np.array([False, False, True]), [1, 0, 1], rows=[0, 2])
    for i in (0, 2):
        alone[i].step(i == 2, 1)
    with pytest.raises(RuntimeError, match=r"rows \[1\] have no loop yet.*put"):
        _ = rows.x
    with pytest.raises(RuntimeError, match=r"rows \[1\] have no loop yet"):
        rows.step(np.zeros(3, dtype=bool), [0, 0, 0])
    with pytest.raises(RuntimeError, match=r"rows \[1\] have no loop yet"):
        rows.clone([1])
    rows.put(1, loops[1])
    assert rows.k.tolist() == [1, 0, 1] and rows.modes0.tolist() == [0, 1, 0]
    assert rows.delivered.tolist() == [True, True, False]
    assert rows.sent_range[1] == loops[1].E0 and rows.sent_range[2] == loops[2].h_encE[0]
    for i in (0, 2):
        assert np.array_equal(rows.loops[i].x, alone[i].x)
    # a loop put mid-run: its records are its last instant's
    fresh = ReferenceRows.unfilled(system, "S2", 3, 1)
    fresh.put(0, clone_loop(loops[2]))
    assert not differences(rows, fresh, [2])
    with pytest.raises(OptionError, match="cannot be reset"):
        rows.reset()


def test_put_errors_name_the_culprit() -> None:
    rows = ReferenceRows.unfilled("A", "S1", 3, 2)
    with pytest.raises(OptionError, match=r"row index in 0\.\.1, got 2"):
        rows.put(2, ClosedLoop("A", "S1", 3))
    with pytest.raises(OptionError, match=r"row index in 0\.\.1, got True"):
        rows.put(True, ClosedLoop("A", "S1", 3))
    with pytest.raises(OptionError, match=r"put\(row 1\): a ClosedLoop is needed, got str"):
        rows.put(1, "loop")  # type: ignore[arg-type]
    with pytest.raises(OptionError, match=r"put\(row 0\): the loop's strategy is 'S2', these "
                       r"rows' is 'S1'"):
        rows.put(0, ClosedLoop("A", "S2", 3))
    with pytest.raises(OptionError, match=r"put\(row 0\): the loop's N is 5"):
        rows.put(0, ClosedLoop("A", "S1", 5))
    with pytest.raises(OptionError, match=r"put\(row 1\): the loop's system is 'B'"):
        rows.put(1, ClosedLoop("B", "S1", 3))
    with pytest.raises(OptionError, match="batch must be a positive integer"):
        ReferenceRows.unfilled("A", "S1", 3, 0)


@pytest.mark.parametrize("engine", ["batched", "compiled", "reference"])
def test_every_engine_steps_a_shared_period_and_knows_its_name(engine: str) -> None:
    """step_period is written once (engines.period_step) and every engine has it: the searches
    run on the engines themselves (issue 28: the search adapters folded into the interface)."""
    from swq_gym.engines.period_step import PeriodStep, periods_of
    from swq_gym.timing import SwitchingSignal

    eng = make_engine("A", "S1", 3, 2, engine)
    assert eng.name == engine and isinstance(eng, PeriodStep)
    sw = SwitchingSignal(0, np.array([0.12]), np.array([1]))
    ref = make_engine("A", "S1", 3, 2, "reference")
    for p in periods_of(sw, 0.05, 0, 6):
        lost = np.array([p.k % 2 == 0, p.k == 3])
        a, b = eng.step_period(lost, p), ref.step_period(lost, p)
        np.testing.assert_allclose(a.norm, b.norm, rtol=1e-12)
        np.testing.assert_array_equal(a.delivered, b.delivered)
        np.testing.assert_allclose(a.margin, b.margin, rtol=1e-9)
