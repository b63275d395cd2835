"""Strategy 1's laws, each written once (strategies/s1.py, issue 16): every law gives the same
result bit for bit on one row's Python numbers (the reference S1Encoder / S1Decoder), elementwise
on numpy arrays over rows (BatchLoop._step_s1) and compiled by numba (the fused kernel,
kernels.s1_period), and the engines call the law itself, not a copy."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from law_checks import compiled

from swq_gym import elementwise
from swq_gym._numba_cache import KERNEL_SOURCES
from swq_gym.engines import batch, periods
from swq_gym.strategies import origin, s1

LAW_NAMES = ["synchronous_range", "asynchronous_range", "continued_range", "centre_is_predictor",
             "s1_encoder_case", "s1_encoder_range", "s1_encoder_premise", "s1_decoder_case",
             "s1_decoder_range", "case8_periods", "case8_start_range", "centre_modes",
             "reset_predictor", "encoder_z_tilde", "case8_rebuild"]

def _compiled(name: str):  # type: ignore[no-untyped-def]
    """The law called from compiled code, as the kernel does (tests/law_checks.py)."""
    return compiled(getattr(s1, name))


def _three_ways(name: str, rows: list[tuple], flags: tuple = ()) -> None:
    """``name`` on each row's Python values, compiled, and once on arrays over the rows (the
    trailing ``flags`` are per-engine constants, not per-row values)."""
    fn = getattr(s1, name)
    cfn = _compiled(name)
    one = [fn(*r, *flags) for r in rows]
    comp = [cfn(*r, *flags) for r in rows]
    cols = [np.array(c) for c in zip(*rows)]
    arr = fn(*cols, *flags)

    def parts(v):
        return v if isinstance(v, tuple) else (v,)

    for j, (a, b) in enumerate(zip(one, comp)):
        for u, v in zip(parts(a), parts(b)):
            assert np.array_equal(np.float64(u), np.float64(v), equal_nan=True), (name, rows[j])
    for part, a in enumerate(zip(*[parts(v) for v in one])):
        got = np.broadcast_to(parts(arr)[part], (len(rows),))
        assert np.array_equal(np.array(a, dtype=np.float64), got.astype(np.float64),
                              equal_nan=True), (name, part)


def test_every_law_is_marked_and_compiles_from_a_kernel_source() -> None:
    for name in LAW_NAMES:
        fn = getattr(s1, name)
        assert fn in elementwise.LAWS, name
        assert fn.__code__.co_filename in KERNEL_SOURCES, name
    for name in ("synchronous", "encoder_case", "decoder_case"):
        assert getattr(origin, name) in elementwise.LAWS


def test_the_engines_call_the_laws_themselves() -> None:
    """One definition: the batched engine and the kernels import the functions of s1.py; the
    two range laws they call as the encoder's and decoder's ``range_law`` (the batched engine
    on arrays, the compiled one through its slots), not by import."""
    from swq_gym.engines.batch import BatchLoop
    from swq_gym.engines.compiled import strategy_slots
    from swq_gym.engines.layout import SLOT_DEC, SLOT_S1_ENC

    own = {"s1_encoder_range", "s1_decoder_range"}
    for name in LAW_NAMES:
        if name in ("synchronous_range", "asynchronous_range", "continued_range"):
            continue  # reached through s1_encoder_range / s1_decoder_range / case8_rebuild
        if name in own:
            assert not hasattr(batch, name) and not hasattr(periods, name), name
            continue
        assert getattr(batch, name) is getattr(s1, name), name
        assert getattr(periods, name) is getattr(s1, name), name
    assert s1.S1Encoder.range_law is s1.s1_encoder_range
    assert s1.S1Decoder.range_law is s1.s1_decoder_range
    for strategy in ("S1", "S1-cor"):
        loop = BatchLoop("A", strategy, 3, batch=1)
        assert (loop.enc_law, loop.dec_law) == (s1.s1_encoder_range, s1.s1_decoder_range)
        keys = strategy_slots(loop).keys
        assert keys[SLOT_S1_ENC][0] is s1.s1_encoder_range and keys[SLOT_DEC][0] is \
            s1.s1_decoder_range
    src = open(periods.__file__).read()
    assert "g / N * E" not in src and "gam[3, mode, q] * eE" not in src  # no copy left


CASES_E = [1, 2, 3, 5, 7]
CASES_D = [1, 2, 3, 6, 8]
floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
pos = st.floats(min_value=0.0, max_value=1e300, allow_nan=False)


@settings(max_examples=40, deadline=None)
@given(E=floats, gamma=pos, g1=pos, g2=pos, cn=floats, g3=pos, rebuilt=floats)
def test_range_laws_agree_three_ways(E, gamma, g1, g2, cn, g3, rebuilt) -> None:
    N = 3.0
    rows_e = [(c, a, E, N, gamma, g1, g2, cn, g3) for c in CASES_E for a in (True, False)]
    with np.errstate(all="ignore"):
        _three_ways("s1_encoder_range", rows_e)
        rows_d = [(c, a, E, N, gamma, g1, g2, cn, rebuilt) for c in CASES_D for a in (True, False)]
        _three_ways("s1_decoder_range", rows_d)
        _three_ways("synchronous_range", [(a, E, N, gamma) for a in (True, False)])
        _three_ways("asynchronous_range", [(E, g1, g2, cn)])
        _three_ways("continued_range", [(E, g3)])
        for cor in (True, False):
            _three_ways("case8_start_range", [(E, cn, g1, g2)], (cor,))


def test_range_laws_are_the_lemmas() -> None:
    """Lemma 1 (equ_Eke): Cases 1-2 Gamma E / N or Gamma E, Cases 3-6 Gamma^1 E + Gamma^2
    ||x^{e*}||, Cases 7-8 Gamma^3 E; Lemma 2 (equ_Ekd) Case 8 the rebuilt range."""
    E, N, g, g1, g2, cn, g3 = 2.0, 3, 1.5, 4.0, 0.5, 10.0, 1.25
    assert s1.s1_encoder_range(1, True, E, N, g, g1, g2, cn, g3) == g / N * E
    assert s1.s1_encoder_range(2, False, E, N, g, g1, g2, cn, g3) == g * E
    assert s1.s1_encoder_range(3, True, E, N, g, g1, g2, cn, g3) == g1 * E + g2 * cn
    assert s1.s1_encoder_range(5, False, E, N, g, g1, g2, cn, g3) == g1 * E + g2 * cn
    assert s1.s1_encoder_range(7, False, E, N, g, g1, g2, cn, g3) == g3 * E
    assert s1.s1_decoder_range(6, False, E, N, g, g1, g2, cn, 99.0) == g1 * E + g2 * cn
    assert s1.s1_decoder_range(8, True, E, N, g, g1, g2, cn, 99.0) == 99.0
    assert s1.case8_start_range(E, cn, g1, g2, True) == E
    assert s1.case8_start_range(E, cn, g1, g2, False) == g1 * E + g2 * cn


def test_case_laws_agree_three_ways_on_every_input() -> None:
    bools = (False, True)
    _three_ways("centre_is_predictor", [(c,) for c in sorted(set(CASES_E + CASES_D))])
    for cor in bools:
        _three_ways("s1_encoder_case", list(itertools.product(bools, bools, bools)), (cor,))
        _three_ways("s1_encoder_premise",
                    list(itertools.product(CASES_E, bools, (0, 1, 2), bools, bools)), (cor,))
        rows = list(itertools.product(bools, bools, (0, 1), (0, 1), (-1, 0, 3, 4, 5), (4, 5)))
        _three_ways("s1_decoder_case", rows, (cor,))
        for cons in bools:
            _three_ways("case8_periods", [(kp, ks) for kp in (4, 9) for ks in (0, 2, 4)],
                        (cor, cons))
    for cons in bools:
        _three_ways("centre_modes", [(0, 1), (1, 0), (1, 1)], (cons,))


@pytest.mark.parametrize("corollary", [False, True])
def test_case_laws_read_the_table(corollary: bool) -> None:
    """Table ``Table:case`` read row by row; under Corollary 1 every asynchronous period is
    Cases 7-8 and every revealed switch the decoder's Case 8 (docs/paper-mapping.md)."""
    enc = s1.s1_encoder_case
    assert enc(True, True, False, corollary) == 1 and enc(True, False, True, corollary) == 2
    assert enc(False, True, True, corollary) == (7 if corollary else 3)
    assert enc(False, False, True, corollary) == (7 if corollary else 5)
    assert enc(False, False, False, corollary) == 7
    # packet k_prev + 1 = 6 reveals a switch in period 5 (= k_prev) or in period 3
    assert s1.s1_decoder_case(True, True, 1, 0, 5, 5, corollary) == (8 if corollary else 3, 1)
    assert s1.s1_decoder_case(False, True, 1, 0, 5, 5, corollary) == (8 if corollary else 6, 1)
    assert s1.s1_decoder_case(True, True, 1, 0, 3, 5, corollary) == (8, 1)
    assert s1.s1_decoder_case(False, False, 1, 0, 3, 5, corollary) == (2, 0)  # lost: unseen
    n, start = s1.case8_periods(9, 4, corollary, True)
    assert (n, start) == ((6, 4) if corollary else (5, 5))
    assert s1.case8_periods(9, 4, corollary, False) == ((5, 4) if corollary else (5, 5))
