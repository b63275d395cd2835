"""Laws written once (issue 28, items 3 and 5): the quantizer's encode and decode
(quantizer.py), the S2/S3 decoder's Case 8 rebuild (strategies/origin.py), S1's centre updates
(strategies/s1.py) and the kernels' column layout (engines/layout.py). Every law gives the same
result bit for bit on one row's numbers, on arrays over rows and compiled by numba (as the
kernels call it), and the engines call the law itself: no copy is left in them."""

from __future__ import annotations

import inspect
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from law_checks import compiled

from swq_gym import elementwise, quantizer
from swq_gym._numba_cache import KERNEL_SOURCES
from swq_gym.engines import batch, env_steps, kernel_flows, kernels, layout, periods
from swq_gym.strategies import origin, s1, s2, s3
from swq_gym.systems import resolve

elementwise.compiled_forms()


_compiled = compiled  # one njit wrapper per law (tests/law_checks.py)


def _bits(v) -> bytes:  # type: ignore[no-untyped-def]
    return np.asarray(v, dtype=np.float64).tobytes()


# ------------------------------------------------------------------------- the quantizer

LAWS_Q = ("quantize", "box_centre", "saturated")


def test_quantizer_laws_are_marked_and_in_the_kernel_sources() -> None:
    for name in LAWS_Q:
        fn = getattr(quantizer, name)
        assert fn in elementwise.LAWS
        assert fn.__code__.co_filename in KERNEL_SOURCES
        assert getattr(batch, name) is fn and getattr(periods, name) is fn


finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(d=st.lists(finite, min_size=1, max_size=6), E=st.floats(1e-6, 1e3),
       N=st.sampled_from([1, 3, 5, 9]))
def test_quantize_and_box_centre_three_ways(d: list[float], E: float, N: int) -> None:
    """One row (Python numbers, as quantizer.encode), rows (numpy, as BatchLoop) and compiled
    (as the kernels: N a float) agree bit for bit."""
    q, b, sat = (_compiled(getattr(quantizer, name)) for name in LAWS_Q)
    one = [quantizer.quantize(v, E, N) for v in d]
    assert all(isinstance(i, int) and 0 <= i <= N - 1 for i in one)
    rows = quantizer.quantize(np.array(d), np.full(len(d), E), N)
    comp = [q(v, E, float(N)) for v in d]
    assert _bits(one) == _bits(rows) == _bits(comp)
    cen_one = [quantizer.box_centre(i, E, N) for i in one]
    cen_rows = quantizer.box_centre(rows, np.full(len(d), E), N)
    cen_comp = [b(float(i), E, float(N)) for i in one]
    assert _bits(cen_one) == _bits(cen_rows) == _bits(cen_comp)
    norm = max(abs(v) for v in d)
    assert quantizer.saturated(norm, E) == sat(norm, E) == (norm > E)


@pytest.mark.parametrize(("d", "E", "N", "digit"), [
    (0.0, 1.0, 3, 1), (-1.0, 1.0, 3, 0), (1.0, 1.0, 3, 2), (0.34, 1.0, 3, 2),
    (0.33, 1.0, 3, 1), (-7.0, 1.0, 5, 0), (7.0, 1.0, 5, 4), (0.5, 2.0, 1, 0)])
def test_quantize_is_equ_bound(d: float, E: float, N: int, digit: int) -> None:
    """(equ_bound): segment floor((d + E) N / 2E), clipped to the edge boxes; the box centre
    E (2i + 1 - N) / N is within E / N of every offset inside the range (equ_error_bound)."""
    i = quantizer.quantize(d, E, N)
    assert i == digit
    if abs(d) <= E:
        assert abs(d - quantizer.box_centre(i, E, N)) <= E / N * (1 + 1e-15)


def test_encode_and_decode_call_the_laws() -> None:
    for fn in (quantizer.encode, quantizer.decode_digits):
        assert "2.0 *" not in inspect.getsource(fn) and "math.floor" not in inspect.getsource(fn)
    for src in (inspect.getsource(periods), inspect.getsource(batch)):
        assert "(2.0 * " not in src and "np.floor" not in src


# ------------------------------------------------------------ S2 / S3 decoder's Case 8

def test_case8_range_is_the_lemmas_product() -> None:
    """S2 (equ_Ekd_origin): Lambda^5 (Lambda^6)^n E; S3 (equ_Ekd_zero): Upsilon-hat xi-tilde
    etahat^n E; each step floored."""
    assert origin.case8_range(2.0, 3.0, 0.5, 3, 0.0) == 3.0 * 2.0 * 0.5 * 0.5 * 0.5
    assert origin.case8_range(2.0, 3.0, 0.5, 0, 0.0) == 6.0
    assert origin.case8_range(2.0, 3.0, 0.5, 3, 1.0) == 1.0  # floored at each step
    assert origin.case8_range(2.0, 3.0, 0.5, 1, 4.0) == 4.0


@settings(max_examples=40, deadline=None)
@given(E=st.lists(st.floats(1e-3, 1e3), min_size=1, max_size=5), first=st.floats(0.0, 10.0),
       step=st.floats(0.0, 3.0), seed=st.integers(0, 2**16),
       floor=st.sampled_from([0.0, 0.5]))
def test_case8_range_three_ways(E: list[float], first: float, step: float, seed: int,
                                floor: float) -> None:
    n = np.random.default_rng(seed).integers(0, 7, size=len(E))
    one = [origin.case8_range(e, first, step, int(k), floor) for e, k in zip(E, n)]
    rows = origin.case8_range(np.array(E), np.full(len(E), first), np.full(len(E), step), n,
                              floor)
    comp = _compiled(origin.case8_range)
    assert _bits(one) == _bits(rows) == _bits([comp(e, first, step, int(k), floor)
                                               for e, k in zip(E, n)])


def test_s2_s3_decoders_and_engines_call_case8_range() -> None:
    system = resolve("A")
    c2 = s2.s2_constants(system, 5)
    c3 = s3.s3_constants(system, 5)
    first, step = s2.S2Decoder(system, c2, 1.0).case8_factors
    assert first is c2.L5 and step is c2.L6
    first, step = s3.S3Decoder(system, c3, 1.0).case8_factors
    assert np.array_equal(first, c3.switch_lost)
    assert np.array_equal(step, np.broadcast_to(np.asarray(c3.decay.eta_hat)[:, None],
                                                step.shape))
    for fn in (s2.S2Decoder.law, s3.S3Decoder.law, batch.BatchLoop._dec_law,
               periods.origin_period.py_func):
        src = inspect.getsource(fn)
        assert "case8_range(" in src and "for _ in range" not in src


# ------------------------------------------------------------------ S1's centre updates

def _maps(P: int, size: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(P, size, size))


def _loop_product(M: np.ndarray, z: np.ndarray) -> np.ndarray:
    """``M @ z`` with each output summed v = 0, 1, ... in order (the compiled product's)."""
    out = np.empty(M.shape[0])
    for u in range(M.shape[0]):
        acc = 0.0
        for v in range(M.shape[1]):
            acc += float(M[u, v]) * float(z[v])
        out[u] = acc
    return out


def test_reset_predictor_three_ways() -> None:
    c, o = np.array([0.1, -2.5, 3e-300]), np.array([1e-17, 2.5, -3e-300])
    one = [s1.reset_predictor(float(a), float(b)) for a, b in zip(c, o)]
    comp = _compiled(s1.reset_predictor)
    assert _bits(one) == _bits(s1.reset_predictor(c, o)) == _bits([comp(a, b) for a, b in zip(c, o)])


@pytest.mark.parametrize("had", [False, True])
def test_encoder_z_tilde_three_ways(had: bool) -> None:
    """Lemma 1 Cases 7-8 (equ_xke): z-tilde <- e^{calA_pq tau_s} z-tilde, from [xhat; xhat] at
    the first asynchronous instant. One row and rows (BLAS per row) bit for bit; compiled
    (the kernels' transposed table) bit for bit the in-order product, and close to BLAS."""
    n, P, R = 3, 4, 5
    M = _maps(P, 2 * n, 1)
    rng = np.random.default_rng(2)
    pred, aux0 = rng.normal(size=(n, R)), rng.normal(size=(2 * n, R))
    idx = np.array([0, 3, 1, 2, 3])
    rows = aux0.copy()
    s1.encoder_z_tilde(M, idx, np.full(R, had), rows, pred, np.empty_like(rows))
    comp = _compiled(s1.encoder_z_tilde)
    MT = np.ascontiguousarray(M.transpose(0, 2, 1))
    for r in range(R):
        one = aux0[:, r].copy()
        s1.encoder_z_tilde(M, int(idx[r]), had, one, pred[:, r].copy(), np.empty(2 * n))
        assert _bits(one) == _bits(rows[:, r])
        start = aux0[:, r] if had else np.concatenate([pred[:, r], pred[:, r]])
        assert _bits(one) == _bits(M[idx[r]] @ start)
        c = aux0[:, r].copy()
        comp(MT, int(idx[r]), had, c, pred[:, r].copy(), np.empty(2 * n))
        assert _bits(c) == _bits(_loop_product(M[idx[r]], start))
        assert np.allclose(c, one, rtol=1e-13, atol=1e-13)


def test_case8_rebuild_three_ways() -> None:
    """Lemma 2 Case 8 (equ_Ekd, equ_xkd): n steps of Gamma^3 (floored) and of
    e^{calA_ab tau_s}; rows with a shorter n keep their values."""
    n, R = 2, 4
    M = _maps(3, 2 * n, 7) * 0.5
    rng = np.random.default_rng(8)
    E0, z0 = rng.uniform(0.5, 2.0, R), rng.normal(size=(2 * n, R))
    steps, idx, g3 = np.array([0, 1, 4, 2]), np.array([2, 0, 1, 2]), rng.uniform(0.5, 2, R)
    z = z0.copy()
    E = s1.case8_rebuild(E0, g3, steps, 0.0, M, idx, z, np.empty_like(z))
    comp = _compiled(s1.case8_rebuild)
    MT = np.ascontiguousarray(M.transpose(0, 2, 1))
    for r in range(R):
        zr = z0[:, r].copy()
        Er = s1.case8_rebuild(float(E0[r]), float(g3[r]), int(steps[r]), 0.0, M, int(idx[r]), zr,
                              np.empty(2 * n))
        assert _bits(Er) == _bits(E[r]) and _bits(zr) == _bits(z[:, r])
        expect_E, expect_z = float(E0[r]), z0[:, r].copy()
        for _ in range(int(steps[r])):
            expect_E = float(g3[r]) * expect_E
            expect_z = _loop_product(M[idx[r]], expect_z)
        zc = z0[:, r].copy()
        Ec = comp(float(E0[r]), float(g3[r]), int(steps[r]), 0.0, MT, int(idx[r]), zc,
                  np.empty(2 * n))
        assert Ec == Er == expect_E
        assert _bits(zc) == _bits(expect_z)
        assert np.allclose(zc, zr, rtol=1e-12, atol=1e-12)
    assert s1.case8_rebuild(1.0, 0.5, 3, 0.3, M, 0, z0[:, 0].copy(), np.empty(2 * n)) == 0.3


def test_s1_engines_call_the_centre_laws() -> None:
    for fn, laws in [(s1.S1Encoder.acknowledge, ["reset_predictor("]),
                     (s1.S1Encoder.advance, ["encoder_z_tilde("]),
                     (s1.S1Decoder.receive, ["reset_predictor("]),
                     (s1.S1Decoder._case8, ["case8_rebuild("]),
                     (batch.BatchLoop._step_s1, ["reset_predictor(", "encoder_z_tilde("]),
                     (batch.BatchLoop._case8, ["case8_rebuild("]),
                     (periods.s1_period.py_func, ["reset_predictor(", "encoder_z_tilde(",
                                                  "case8_rebuild("])]:
        src = inspect.getsource(fn)
        for name in laws:
            assert name in src, (fn, name)
        assert "np.concatenate" not in src and "continued_range(" not in src, fn


def test_helpers_one_row_and_rows() -> None:
    M = _maps(2, 3, 5)
    z = np.random.default_rng(6).normal(size=(3, 2))
    out = np.empty_like(z)
    elementwise.apply_map(M, np.array([1, 0]), z, out, np.array([True, False]))
    assert _bits(out[:, 0]) == _bits(M[1] @ z[:, 0]) and _bits(out[:, 1]) == _bits(z[:, 1])
    one = np.empty(3)
    elementwise.apply_map(M, 1, z[:, 0], one, True)
    assert _bits(one) == _bits(out[:, 0])
    elementwise.copy_where(z, out, np.array([False, True]))
    assert _bits(out[:, 1]) == _bits(z[:, 1])
    two = np.empty(6)
    elementwise.stack_twice(z[:, 0], two)
    assert two.tolist() == z[:, 0].tolist() * 2
    assert elementwise.clip(5.0, -1.0, 1.0) == 1.0 and elementwise.floor(2.7) == 2
    assert elementwise.clip(np.array([-3.0, 0.5]), -1.0, 1.0).tolist() == [-1.0, 0.5]


# ------------------------------------------------------------------ the column layout

@pytest.mark.parametrize(("prefix", "decl"), [("C_", layout.FLOAT_LAYOUT),
                                              ("A_", layout.AUX_LAYOUT),
                                              ("HIST_", layout.HIST_LAYOUT)])
def test_every_column_constant_is_its_layout_entry(prefix: str, decl: layout.Layout) -> None:
    st_ = layout.starts(decl)
    for name, start in st_.items():
        assert getattr(layout, prefix + name.upper()) == start, name
    for n in (1, 2, 4):
        cols = layout.columns(decl, n)
        for name, start in st_.items():
            assert cols[name].start == layout.column(n, start)
        assert list(cols) == [name for name, _, _ in decl] + ["end"]


def test_layout_is_read_not_retyped() -> None:
    for n in (2, 4):
        assert layout.env_base(n) == kernels.float_columns(n)["end"].start
    for mod in (periods, env_steps, kernel_flows):
        src = inspect.getsource(mod)
        assert not re.search(r"\b\d \* n \+ \d", src), mod.__name__
        assert not re.search(r"[if]par\[\d\]", src), mod.__name__


def test_kernels_module_keeps_its_names() -> None:
    for name in ("s1_period", "origin_period", "s4_period", "attacker_step", "defender_step",
                 "engine_step", "flow_tables", "float_columns", "env_base", "N_INT", "STOP",
                 "_et_rebuild", "_step_row", "kernel", "BUDGET_LAWS"):
        assert hasattr(kernels, name), name
    for mod in (layout, kernel_flows, periods, env_steps):
        assert mod.__file__ in KERNEL_SOURCES
