"""The S2/S3 case selection is written once (issue 16; docs/architecture.md, "Laws once, engines many").

``strategies/origin.py``'s case functions (``synchronous``, ``encoder_case``,
``encoder_premise``, ``decoder_case``, ``first_lost``, ``fresh_after``) are what
``OriginEncoder`` / ``OriginDecoder`` call on one row's Python values and what
``BatchLoop._step_origin`` calls on arrays over rows. Here, over a grid of every combination of
their inputs: (1) on Python values they give Table ``Table:case`` as read in
docs/paper-mapping.md (spelled out below as ``if`` chains, the reading the scalar classes had
before the functions existed), and (2) on arrays over the grid they give, row by row, the same
values and integer/boolean dtypes. The reference traces (tests/test_fidelity.py) pin the two
engines' use of them.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
import pytest

from swq_gym.engines import batch
from swq_gym.strategies import origin
from swq_gym.strategies.origin import (
    decoder_case,
    encoder_case,
    encoder_premise,
    first_lost,
    fresh_after,
    synchronous,
)

B = (False, True)
MODES = (0, 1, 2)
CASES = (1, 2, 3, 5, 6, 7, 8)


def _on_arrays(fn: Any, grid: list[tuple[Any, ...]]) -> Any:
    """``fn`` applied once to the grid's columns as numpy arrays."""
    cols = [np.array(c) for c in zip(*grid)]
    return fn(*cols)


def _same(scalar: list[Any], arrays: Any) -> None:
    """The array result equals the per-row Python results, value by value."""
    arr = np.asarray(arrays)
    assert arr.shape == (len(scalar),)
    assert arr.dtype.kind in "bi"
    assert arr.tolist() == [int(v) if arr.dtype.kind == "i" else bool(v) for v in scalar]


# ------------------------------------------------------- Table:case, as the scalar code read it
def _encoder_table(sync_next: bool, ack: bool, sync_prev: bool) -> int:
    if sync_next:
        return 1 if ack else 2
    if ack or sync_prev:
        return 3 if ack else 5
    return 7


def _decoder_table(ack: bool, delivered: bool, mode: int, q: int, ks: int,
                   k_prev: int) -> tuple[int, int, int]:
    case, p, n = (1 if ack else 2), q, 0
    if delivered and mode != q and 0 <= ks <= k_prev:
        p = mode
        if ks == k_prev:
            case = 3 if ack else 6
        else:
            case, n = 8, k_prev - ks
    return case, p, n


ENC_GRID = list(itertools.product(B, B, B))
SYNC_GRID = list(itertools.product((0, 1, 2), MODES, MODES))
PREMISE_GRID = list(itertools.product((1, 2, 3, 5, 7), (0, 1, 2), B))
DEC_GRID = list(itertools.product(B, B, MODES, MODES, (-1, 0, 1, 2, 3, 4), (0, 1, 2, 3)))
LOST_GRID = list(itertools.product(CASES, B, (0, 1, 2)))
FRESH_GRID = list(itertools.product(B, CASES))


def test_encoder_case_is_the_table_on_scalars_and_arrays() -> None:
    scalar = [encoder_case(*a) for a in ENC_GRID]
    assert scalar == [_encoder_table(*a) for a in ENC_GRID]
    assert all(type(c) is int for c in scalar)
    _same(scalar, _on_arrays(encoder_case, ENC_GRID))


def test_synchronous_on_scalars_and_arrays() -> None:
    scalar = [synchronous(*a) for a in SYNC_GRID]
    assert scalar == [n == 0 and m == q for n, m, q in SYNC_GRID]
    _same(scalar, _on_arrays(synchronous, SYNC_GRID))


def test_encoder_premise_on_scalars_and_arrays() -> None:
    scalar = [encoder_premise(*a) for a in PREMISE_GRID]
    assert scalar == [n <= 1 and not (c == 7 and (n > 0 or at)) for c, n, at in PREMISE_GRID]
    _same(scalar, _on_arrays(encoder_premise, PREMISE_GRID))


def test_decoder_case_is_the_table_on_scalars_and_arrays() -> None:
    scalar = [decoder_case(*a) for a in DEC_GRID]
    assert scalar == [_decoder_table(*a) for a in DEC_GRID]
    arrays = _on_arrays(decoder_case, DEC_GRID)
    for j in range(3):
        _same([s[j] for s in scalar], arrays[j])


def test_first_lost_and_fresh_after_on_scalars_and_arrays() -> None:
    scalar = [first_lost(*a) for a in LOST_GRID]
    assert scalar == [c == 2 and (a or k == 0) for c, a, k in LOST_GRID]
    _same(scalar, _on_arrays(first_lost, LOST_GRID))
    asynchronous = {3, 5, 7} | {6, 8}  # the encoder's cases 3, 5, 7; the decoder's 3, 6, 8
    scalar = [fresh_after(*a) for a in FRESH_GRID]
    assert scalar == [(not a) or c in asynchronous for a, c in FRESH_GRID]
    _same(scalar, _on_arrays(fresh_after, FRESH_GRID))


@pytest.mark.parametrize("name", ["synchronous", "encoder_case", "encoder_premise",
                                  "decoder_case", "first_lost", "fresh_after"])
def test_both_engines_call_the_one_function(name: str) -> None:
    """The batched engine holds the origin module's function itself, not a copy."""
    assert getattr(batch, name) is getattr(origin, name)


def test_s2_run_length_premise_is_one_function() -> None:
    """Assumption "Maximum DoS attack interval": the scalar encoder and the batched engine use
    the same two functions, on Python values and on arrays alike."""
    import numpy as np

    from swq_gym.engines import batch
    from swq_gym.strategies import s2

    assert batch.lost_run is s2.lost_run and batch.run_premise is s2.run_premise
    runs = np.array([0, 3, 17, 18])
    for d in (True, False):
        arr = s2.lost_run(runs, np.full(4, d))
        assert arr.tolist() == [s2.lost_run(int(r), d) for r in runs]
        assert arr.tolist() == ([0] * 4 if d else [1, 4, 18, 19])
    assert s2.run_premise(np.array([18, 19]), 18).tolist() == [True, False]
    assert s2.run_premise(18, 18) and not s2.run_premise(19, 18)


def test_decoder_acks_is_one_function() -> None:
    import numpy as np

    from swq_gym.engines import batch
    from swq_gym.strategies import origin

    assert batch.decoder_acks is origin.decoder_acks
    k = np.array([0, 0, 3, 3])
    now = np.array([False, True, False, True])
    d = np.array([True, False, False, True])
    prev, new = origin.decoder_acks(k, now, d)
    assert prev.tolist() == [True, True, False, True] and new.tolist() == d.tolist()
    for i in range(4):
        assert origin.decoder_acks(int(k[i]), bool(now[i]), bool(d[i])) == (prev[i], d[i])


@pytest.mark.parametrize("corollary", [False, True])
def test_s1_encoder_case_scalars_equal_arrays(corollary: bool) -> None:
    """Lemma 1's encoder case (and Corollary 1's): one function for S1Encoder and BatchLoop."""
    import itertools

    import numpy as np

    from swq_gym.strategies import s1

    assert batch.s1_encoder_case is s1.s1_encoder_case
    grid = list(itertools.product([False, True], repeat=3))
    arrs = [np.array(c) for c in zip(*grid)]
    got = s1.s1_encoder_case(*arrs, corollary)
    for row, g in zip(grid, got.tolist()):
        sync_next, ack, sync_prev = row
        want = (1 if ack else 2) if sync_next else \
            7 if corollary or not (ack or sync_prev) else (3 if ack else 5)
        assert s1.s1_encoder_case(*row, corollary) == want == g, (row, corollary)
