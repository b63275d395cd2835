"""swq_gym.engines.compiled: the compiled engine (CompiledRows) behind the Engine interface.

It runs the fused kernels' period code (swq_gym.engines.kernels.engine_step), so it equals the
reference (ReferenceRows, one ClosedLoop per row) to rounding, not bit for bit: fed the same
per-row inputs (random switching with switches inside periods or on the grid, bursty or
intermittent DoS, resets mid-run with new initial modes), every discrete record (q, k, case,
stopped, stop_reason, premise_ok, saturated, uniform, delivered) is identical at every step and
the states, ranges, centres and quantized offsets agree to 1e-9 of the row's state. Example B
is open-loop unstable and magnifies the two engines' rounding (tests/test_fused_s4.py), so it
runs fewer periods. A row's result never depends on the batch around it, and a clone stepped
equals its source rows stepped, bit for bit (the same compiled code on the same row data).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from engine_checks import RowInputs, differences

from swq_gym import paper, systems
from swq_gym.adversary.attack import AttackSetting, worst_case
from swq_gym.adversary.rollout import fresh_rows
from swq_gym.engines import ENGINE_METHODS, ENGINE_STATE, ENGINES, Engine, kernels, make_engine
from swq_gym.engines.batch import BatchLoop
from swq_gym.engines.compiled import COMPILED_STRATEGIES, CompiledRows
from swq_gym.errors import OptionError, ScheduleError
from swq_gym.robustness import Robustness
from swq_gym.timing import corollary1_switching, random_switching

SYS = {name: systems.get(name) for name in "ABC"}
#: the records that must be identical (not merely close) to the reference's
EXACT = ("q", "k", "case", "stopped", "premise_ok", "saturated", "uniform", "delivered")
#: the float state compared to rounding, relative to the row's state
STATE = ("x", "enc_centre", "dec_centre", "enc_offset")
RANGES = ("enc_range", "dec_range", "sent_range", "norm")


def _N(system: str, strategy: str) -> int:
    try:
        return int(paper.settings(system, strategy)["N"])
    except OptionError:  # no panel of the paper (S4 on A and C): the Example B setting's N
        return 3


class _Inputs(RowInputs):
    """Per-row inputs over ``K`` periods, each row in its own local time (restarted by
    :meth:`redraw`): half the rows switch at random times (switches inside periods; S1-cor:
    on the grid only), the others on the grid (Corollary 1's switching); DoS bursty,
    intermittent, random or none."""

    def __init__(self, system: str, strategy: str, B: int, K: int, seed: int) -> None:
        self.system, self.strategy, self.K = SYS[system], strategy, K
        self.rng = np.random.default_rng(seed)
        self._start(B)

    def _draw(self, i: int) -> tuple[Any, ...]:
        sysm, K, rng = self.system, self.K, self.rng
        tau = sysm.tau_s
        dwell = float(rng.choice([0.3, 0.6, 2.0]))
        if i % 2 == 0 and self.strategy != "S1-cor":
            sw = random_switching(dwell, K * tau, rng, n_modes=sysm.n_modes)
        else:
            sw = corollary1_switching(dwell, K * tau, tau, n_modes=sysm.n_modes, rng=rng)
        mode, inside = sw.periods(tau, K)
        grid = sw.on_grid(tau, K)
        kind = int(rng.integers(4))
        if kind == 0:  # bursty: long outages (Cases 7-8, zoom-outs heard of late)
            lost = np.zeros(K, dtype=bool)
            jam, ps, pc = False, rng.uniform(0.1, 0.3), rng.uniform(0.5, 0.9)
            for k in range(K):
                jam = bool(rng.random() < (pc if jam else ps))
                lost[k] = jam
        elif kind == 1:  # the paper's intermittent DoS, random phase
            lost = ((np.arange(K) + rng.integers(14)) % 14 >= 10) & (rng.random(K) < 0.9)
        elif kind == 2:
            lost = rng.random(K) < 0.3
        else:
            lost = np.zeros(K, dtype=bool)
        return np.asarray(mode), list(inside), np.asarray(grid), lost, int(sw.initial_mode)


def _agree(a: Engine, b: Engine, rtol: float = 1e-9, where: Any = "") -> None:
    """``a`` equals ``b`` to rounding: the discrete records identical, the states within
    ``rtol`` of the row's state (``max |x|``, the scale of its centres and offsets: an offset
    ``x - x^{e*}`` is a difference of two such numbers), the ranges and norms within ``rtol``."""
    for name in EXACT:
        va, vb = getattr(a, name), getattr(b, name)
        assert va.dtype == vb.dtype and np.array_equal(va, vb), (where, name, va, vb)
    assert list(a.stop_reason) == list(b.stop_reason), where
    scale = np.maximum(np.abs(b.x).max(axis=0), 1e-300)
    for name in STATE:
        va, vb = getattr(a, name), getattr(b, name)
        assert va.shape == vb.shape, (where, name)
        err = float(np.max(np.abs(va - vb) / scale)) if va.size else 0.0
        assert err <= rtol, (where, name, err)
    for name in RANGES:
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=rtol, atol=0,
                                   err_msg=f"{where} {name}")




# --------------------------------------------------------------------------- the protocol
@pytest.mark.parametrize("strategy", ["S1", "S2", "S4-ET"])
def test_the_compiled_engine_satisfies_the_protocol(strategy: str) -> None:
    system = SYS["B" if strategy.startswith("S4") else "A"]
    eng = make_engine(system, strategy, 3, 3, "compiled")
    assert "compiled" in ENGINES
    assert isinstance(eng, Engine) and isinstance(eng, CompiledRows)
    n, B = system.n_x, 3
    for name in ENGINE_STATE + ENGINE_METHODS:
        assert hasattr(eng, name), name
    assert eng.B == B and eng.system is system and eng.strategy == strategy and eng.N == 3
    for name in ("x", "enc_centre", "dec_centre", "enc_offset"):
        assert np.asarray(getattr(eng, name)).shape == (n, B), name
    for name in ("q", "k", "enc_range", "dec_range", "norm", "sent_range") + EXACT:
        assert np.asarray(getattr(eng, name)).shape == (B,), name
    for name in ("stopped", "premise_ok", "saturated", "uniform", "delivered"):
        assert np.asarray(getattr(eng, name)).dtype == bool, name
    for name in ("q", "k", "case"):
        assert np.asarray(getattr(eng, name)).dtype == np.int64, name
    assert list(eng.stop_reason) == [""] * B
    assert isinstance(eng.clone([0, 0]), CompiledRows)
    # the state arrays are copies: writing into them changes nothing
    eng.x[:] = 7.0
    eng.enc_offset[:] = 7.0
    assert not (eng.x == 7.0).any() and not (eng.enc_offset == 7.0).any()


def test_auto_never_picks_the_compiled_engine() -> None:
    for strategy in COMPILED_STRATEGIES:
        assert not isinstance(make_engine("B" if strategy.startswith("S4") else "A", strategy,
                                          3, 2), CompiledRows)


# --------------------------------------------------------------------------- to rounding
#: (system, strategy, periods): every strategy on Example A; B (open-loop unstable: rounding
#: grows about 10x every 25 periods) over fewer periods; C (n = 4) for the ACK strategies
PARITY = [("A", s, 60) for s in COMPILED_STRATEGIES] + \
    [("B", s, 25) for s in ("S3", "S4-TT", "S4-ET")] + \
    [("C", s, 40) for s in ("S1", "S1-cor", "S2", "S3")]


@pytest.mark.parametrize(("system", "strategy", "K"), PARITY,
                         ids=[f"{s}-{st}" for s, st, _ in PARITY])
def test_compiled_rows_equal_the_reference_to_rounding(system: str, strategy: str,
                                                       K: int) -> None:
    """The same per-row inputs, resets mid-run with new initial modes: the discrete records
    identical and the states close at every step; the inputs reach switches inside periods
    (but under S1-cor), switches at t_k and jams, and the encoder's non-nominal cases."""
    B = 8
    inp = _Inputs(system, strategy, B, K, seed=1)
    N = _N(system, strategy)
    kw: dict[str, Any] = {"initial_mode": inp.modes0}
    a = make_engine(system, strategy, N, B, "compiled", **kw)
    b = make_engine(system, strategy, N, B, "reference", **kw)
    _agree(a, b, where="t_0")
    seen = {"inside": 0, "at": 0, "lost": 0}
    cases: set[int] = set()
    for j in range(K):
        lost, mode, at, inside = inp.period()
        a.step(lost, mode, at, inside)
        b.step(lost, mode, at, inside)
        inp.advance()
        _agree(a, b, where=j)
        seen["inside"] += len(inside)
        seen["at"] += int(at.sum())
        seen["lost"] += int(lost.sum())
        cases |= set(a.case.tolist())
        if j == K // 2:
            rows = [1, 4]
            inp.redraw(rows)
            a.reset(np.array(rows), inp.modes0)
            b.reset(np.array(rows), inp.modes0)
            _agree(a, b, where=("reset", j))
    assert seen["at"] and seen["lost"], seen
    assert (seen["inside"] == 0) == (strategy == "S1-cor"), seen
    # beyond the attack-free cases (S4-ET zooms out, case 2, on Example B only: A and C stay
    # inside the no-trigger law's ranges)
    assert len(cases) >= (2 if strategy.startswith("S4") and system != "B" else 3), cases
    if strategy.startswith("S4"):
        assert not a.premise_ok.all()  # a switch inside a period breaks S4's premise


def test_enc_offset_is_the_offset_the_encoder_quantized() -> None:
    """S2 quantizes x(t_k) itself: the offset recorded by a step is the state before it, bit
    for bit; S1 quantizes ``x - x^{e*}`` (the predictor error while the centre is the
    predictor): its margin ``max |offset| / E`` is the digits' (a margin above 1 is a
    saturation, the kernel's own flag)."""
    eng = make_engine("A", "S2", 125, 4, "compiled")
    rng = np.random.default_rng(0)
    for _ in range(30):
        x = eng.x
        eng.step(rng.random(4) < 0.4, np.zeros(4, dtype=np.int64))
        assert np.array_equal(eng.enc_offset, x)
    eng.reset([2])
    assert not eng.enc_offset[:, 2].any() and eng.enc_offset[:, 0].any()
    s1 = make_engine("A", "S1", 3, 6, "compiled")
    sat = []
    for _ in range(60):
        s1.step(rng.random(6) < 0.6, rng.integers(0, 2, 6))
        margin = np.max(np.abs(s1.enc_offset), axis=0) / s1.sent_range
        assert np.array_equal(margin > 1.0, s1.saturated)
        sat.append(s1.saturated.any())
    assert any(sat)


# --------------------------------------------------------------------------- bit for bit
def test_rows_do_not_depend_on_the_batch() -> None:
    """Row i of a batch of 6 is bit for bit a batch of one given row i's inputs."""
    inp = _Inputs("A", "S1", 6, 80, seed=3)
    big = make_engine("A", "S1", 3, 6, "compiled", initial_mode=inp.modes0)
    one = make_engine("A", "S1", 3, 1, "compiled", initial_mode=inp.modes0[4:5])
    for _ in range(80):
        lost, mode, at, inside = inp.period()
        big.step(lost, mode, at, inside)
        lo, mo, a1, ins = inp.period([4])
        one.step(lo, mo, a1, ins)
        inp.advance()
        assert not differences(big, one, [4])


@pytest.mark.parametrize("strategy", ["S1", "S3", "S4-ET"])
def test_clone_then_step_is_the_source_stepped(strategy: str) -> None:
    """A clone's row j stepped with row idx[j]'s inputs equals row idx[j] of the original
    stepped (bit for bit), and the original equals an engine never cloned (independence)."""
    system = "B" if strategy.startswith("S4") else "A"
    B, K1, K2 = 4, 30, 30
    inp = _Inputs(system, strategy, B, K1 + K2, seed=5)
    N = _N(system, strategy)
    orig = make_engine(system, strategy, N, B, "compiled", initial_mode=inp.modes0)
    ctrl = make_engine(system, strategy, N, B, "compiled", initial_mode=inp.modes0)
    for _ in range(K1):
        args = inp.period()
        orig.step(*args)
        ctrl.step(*args)
        inp.advance()
    idx = [2, 0, 2, 3, 1]
    twin = orig.clone(idx)
    assert twin.B == 5 and not differences(orig, twin, idx)
    for _ in range(K2):
        twin.step(*inp.period(idx))  # first: the clone must not move its source
        args = inp.period()
        orig.step(*args)
        ctrl.step(*args)
        inp.advance()
        assert not differences(orig, twin, idx)
        assert not differences(orig, ctrl)


@pytest.mark.parametrize("strategy", ["S1", "S2", "S4-ET"])
def test_reset_rows_are_fresh_rows(strategy: str) -> None:
    """reset(rows, modes) puts exactly those rows back to t_0 (a fresh engine's rows, bit for
    bit, with the new initial modes) and leaves the others alone."""
    system = "B" if strategy.startswith("S4") else "A"
    N = _N(system, strategy)
    inp = _Inputs(system, strategy, 5, 40, seed=2)
    eng = make_engine(system, strategy, N, 5, "compiled", initial_mode=inp.modes0)
    for _ in range(40):
        eng.step(*inp.period())
        inp.advance()
    before = eng.clone(np.arange(5))
    modes = np.array([1, 0, 1, 0, 1])
    eng.reset(np.array([False, True, False, True, False]), modes)
    fresh = make_engine(system, strategy, N, 5, "compiled", initial_mode=modes)
    assert not differences(eng, fresh.clone([1, 3]), [1, 3])
    assert eng.q[[1, 3]].tolist() == [0, 0] and eng.k[[1, 3]].tolist() == [0, 0]
    assert not differences(eng, before.clone([0, 2, 4]), [0, 2, 4])
    eng.reset()
    assert not differences(eng, make_engine(system, strategy, N, 5, "compiled",
                                      initial_mode=np.where([0, 1, 0, 1, 0], modes,
                                                            inp.modes0)))


# --------------------------------------------------------------------------- stops
def test_stopped_rows_keep_their_state_and_stop_as_the_reference() -> None:
    system = SYS["A"]
    x0 = float(np.abs(system.x0).max())
    a = make_engine(system, "S1", 3, 4, "compiled", divergence_threshold=1.5 * x0)
    b = make_engine(system, "S1", 3, 4, "reference", divergence_threshold=1.5 * x0)
    lost = np.array([True, True, False, True])
    for j in range(60):
        a.step(lost, np.ones(4, dtype=np.int64))
        b.step(lost, np.ones(4, dtype=np.int64))
        _agree(a, b, where=j)
    assert a.stopped.any() and all(r.startswith("diverged") for r in np.array(
        a.stop_reason)[a.stopped])
    s = np.flatnonzero(a.stopped)
    snap = a.clone(s)
    a.step(~lost, np.zeros(4, dtype=np.int64))
    assert not differences(a, snap, s)


@pytest.mark.parametrize("strategy", ["S1", "S2", "S4-ET"])
def test_a_rebuild_past_the_ring_stops_as_the_batched_engine(strategy: str) -> None:
    """A decoder rebuild (Case 8; S4-ET's zoom-out replay) reaching back further than the
    ring: the row stops at the same instant with BatchLoop's reason, word for word."""
    system = "B" if strategy.startswith("S4") else "A"
    N, H = _N(system, strategy), 12 if strategy == "S4-ET" else 6
    opts = {"n_max": 3} if strategy == "S4-ET" else {}
    B, K = 6, 120
    inp = _Inputs(system, strategy, B, K, seed=7)
    for i in range(B):  # long outages after a switch: rebuilds reach far back
        inp.rows[i][3][:] = (np.arange(K) % 40) >= 20 + i
    a = make_engine(system, strategy, N, B, "compiled", history=H, **opts)
    b = BatchLoop(system, strategy, N, batch=B, history=H, **opts)
    for j in range(K):
        lost, mode, at, inside = inp.period()
        a.step(lost, mode, at, inside)
        b.step(lost, mode, at, inside)
        inp.advance()
        assert a.stop_reason == b.stop_reason, j
        assert np.array_equal(a.k, b.k) and np.array_equal(a.case, b.case), j
    assert any("decoder history exhausted" in r for r in a.stop_reason), a.stop_reason


# --------------------------------------------------------------------------- errors
@pytest.mark.parametrize(("args", "kw", "match"), [
    (("A", "S9", 3, 1, "compiled"), {}, "S9"),
    (("A", "S1", 3, 1, "compiled"), {"robustness": Robustness(noise=1e-3)}, "robustness"),
    (("A", "S1", 3, 1, "compiled"), {"exact": False}, "exact=False"),
    (("B", "S4-ET", 3, 1, "compiled"), {"et_decoder": "as-printed"}, "as-printed"),
    (("A", "S1", 3, 0, "compiled"), {}, "batch"),
    (("A", "S1", 3, 2, "compiled"), {"initial_mode": 5}, "initial_mode"),
    (("A", "S1", 3, 1, "compiled"), {"colour": 1}, "colour"),
    (("B", "S4-ET", 3, 1, "compiled"), {"history": 3}, "history"),
])
def test_make_engine_errors_name_the_culprit(args: tuple, kw: dict, match: str) -> None:
    with pytest.raises(OptionError, match=match):
        make_engine(*args, **kw)
    if args[4] == "compiled" and "initial_mode" not in kw and args[3] > 0:
        with pytest.raises(OptionError, match=match):  # the class itself, too
            CompiledRows(*args[:4], **kw)


def test_robustness_off_and_the_reference_options_are_accepted() -> None:
    assert isinstance(make_engine("A", "S1", 3, 2, "compiled", robustness=Robustness(),
                                  capacity=8, ring=True, exact=True), CompiledRows)


def test_step_errors_name_the_culprit_and_step_no_row() -> None:
    eng = make_engine("A", "S1", 3, 2, "compiled")
    tau = SYS["A"].tau_s
    before = eng.clone([0, 1])
    z = np.zeros(2, dtype=bool)
    m0 = np.zeros(2, dtype=np.int64)
    with pytest.raises(OptionError, match="shape"):
        eng.step(np.zeros(3, dtype=bool), np.zeros(3, dtype=np.int64))
    with pytest.raises(OptionError, match="switch_at must have shape"):
        eng.step(z, m0, np.zeros(3, dtype=bool))
    with pytest.raises(ScheduleError, match="mode outside"):
        eng.step(z, np.array([0, 7]))
    with pytest.raises(ScheduleError, match="in order"):
        eng.step(z, m0, None, {1: [(2 * tau, 1)]})
    with pytest.raises(ScheduleError, match="in order"):
        eng.step(z, m0, None, {1: [(0.6 * tau, 1), (0.2 * tau, 0)]})
    with pytest.raises(ScheduleError, match="in order"):
        eng.step(z, m0, None, {0: [(float("nan"), 1)]})
    with pytest.raises(ScheduleError, match="mode 3"):
        eng.step(z, m0, None, {0: [(0.5 * tau, 3)]})
    with pytest.raises(OptionError, match="row 2"):
        eng.step(z, m0, None, {2: [(0.5 * tau, 1)]})
    assert not differences(eng, before)  # nothing stepped
    with pytest.raises(OptionError, match="row indices"):
        eng.clone([0, 2])
    with pytest.raises(OptionError, match="row indices"):
        eng.clone([])
    with pytest.raises(OptionError, match="initial_mode"):
        eng.reset(initial_mode=9)
    eng.step(z, m0, None, {0: [(0.5 * tau, 1)], 1: []})  # a valid switch inside: it steps
    assert eng.k.tolist() == [1, 1]


def test_s1_cor_refuses_a_switch_inside_a_period_by_row() -> None:
    """Corollary 1 needs switches at sampling instants: a switch inside a period of a running
    row is a ScheduleError naming the row and the period (as BatchLoop's and the fused
    engine's), before any row steps; a stopped row's inputs are not read."""
    eng = make_engine("A", "S1-cor", 3, 3, "compiled")
    tau = SYS["A"].tau_s
    z, m0 = np.zeros(3, dtype=bool), np.zeros(3, dtype=np.int64)
    for _ in range(4):
        eng.step(z, m0, np.array([False, True, False]))
    with pytest.raises(ScheduleError, match=r"S1-cor .*row 2, period 4 has a switch"):
        eng.step(z, m0, None, {2: [(0.25 * tau, 1)]})
    assert eng.k.tolist() == [4, 4, 4]
    with pytest.raises(ScheduleError, match="S1-cor"):
        BatchLoop("A", "S1-cor", 3, batch=3).step(z, m0, None, {2: [(0.25 * tau, 1)]})


# --------------------------------------------------------------------------- the searches
def test_fresh_rows_take_the_compiled_engine() -> None:
    row = fresh_rows("A", "S1", 3, engine="compiled")
    assert isinstance(row, CompiledRows) and row.name == "compiled"
    assert isinstance(row.clone(np.array([0, 0])), CompiledRows)
    assert row.H == 64  # fresh_rows' ring
    assert fresh_rows("B", "S4-ET", 3, engine="compiled", history=32).H == 32
    with pytest.raises(OptionError, match="compiled"):
        fresh_rows("A", "S1", 3, engine="gpu")
    with pytest.raises(OptionError, match="robustness"):
        fresh_rows("A", "S1", 3, engine="compiled", robustness=Robustness(noise=1e-3))


def test_the_worst_case_search_on_the_compiled_engine_finds_the_batched_one() -> None:
    """The exact search (exhaustive over a short horizon) on the compiled engine: the same
    mask and, to rounding, the same objective as on the batched engine."""
    setting = AttackSetting.make("A", "S1", 3, None, None)
    res_b, _ = worst_case(setting, 8, start=4, engine="batched")
    res_c, _ = worst_case(setting, 8, start=4, engine="compiled")
    assert res_c.extras["engine"] == "compiled"
    assert np.array_equal(np.asarray(res_b.jam), np.asarray(res_c.jam))
    assert res_c.value == pytest.approx(res_b.value, rel=1e-9)


def test_the_kernel_layout_is_the_fused_one() -> None:
    """The row tables are the kernels' (the columns the properties read)."""
    eng = make_engine("A", "S1", 3, 2, "compiled")
    n = SYS["A"].n_x
    assert eng.F.shape == (2, kernels.float_columns(n)["end"].start)
    assert eng.I.shape == (2, kernels.N_INT) and eng.HIST.shape == (256, 2, 2 * n + 1)
    assert eng.I[:, kernels.STOP].tolist() == [kernels.STOP_NONE] * 2


def test_bench_compiled_rate_runs() -> None:
    """The benchmark's compiled-engine rate (a smoke test: speed is never asserted in tests)."""
    from swq_gym.bench import s1_batch_periods_per_s

    assert s1_batch_periods_per_s(0.0, batch=4, engine="compiled") > 0


@pytest.mark.parametrize("strategy", ["S1", "S2", "S4-ET"])
def test_threads_give_the_same_rows_bit_for_bit(strategy: str) -> None:
    """``threads=2`` (and a clone of such rows) steps every row exactly as one thread does;
    bad values are errors that name them."""
    system = "B" if strategy.startswith("S4") else "A"
    B, K = 1100, 40
    one = make_engine(system, strategy, _N(system, strategy), B, "compiled")
    two = make_engine(system, strategy, _N(system, strategy), B, "compiled", threads=2)
    assert two.threads == 2 and len(two._ranges) > 2
    rng = np.random.default_rng(5)
    for _ in range(K):
        lost, mode = rng.random(B) < 0.3, rng.integers(0, 2, B)
        at = rng.random(B) < 0.1
        one.step(lost, mode, at)
        two.step(lost, mode, at)
    assert not differences(one, two)
    idx = np.arange(0, B, 3)
    c1, c2 = one.clone(idx), two.clone(idx)
    assert c2.threads == 2
    lost, mode = rng.random(idx.size) < 0.3, rng.integers(0, 2, idx.size)
    c1.step(lost, mode)
    c2.step(lost, mode)
    assert not differences(c1, c2)
    with pytest.raises(OptionError, match="threads must be 'auto' or a positive integer"):
        make_engine("A", "S1", 3, 4, "compiled", threads=0)
    with pytest.raises(OptionError, match="more than the 4 rows"):
        make_engine("A", "S1", 3, 4, "compiled", threads=8)
