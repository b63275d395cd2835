"""swq_gym.quantizer: the box quantizer (equ_bound, equ_error_bound)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from swq_gym.errors import OptionError
from swq_gym.quantizer import (
    check_levels,
    decode,
    decode_digits,
    encode,
    label_bits,
    label_to_digits,
)

LEVELS = st.sampled_from([1, 3, 5, 7, 9])


@pytest.mark.parametrize(("N", "fragment"), [
    (2, "N = 2"), (4, "N = 4"), (0, "N = 0"), (-1, "N = -1"), (-3, "N = -3"),
    (2.5, "odd integer, got 2.5"), (True, "odd integer, got True"), ("3", "odd integer"),
])
def test_bad_levels_rejected(N, fragment):
    with pytest.raises(OptionError) as info:
        check_levels(N)
    assert fragment in str(info.value)


@pytest.mark.parametrize("N", [1, 3, 5, 101, 3.0])
def test_good_levels(N):
    assert check_levels(N) == int(N)


@st.composite
def inside_box(draw):
    n = draw(st.integers(1, 4))
    N = draw(LEVELS)
    E = draw(st.floats(1e-6, 1e6))
    frac = draw(st.lists(st.floats(-1.0, 1.0), min_size=n, max_size=n))
    return np.array(frac) * E, E, N


@given(case=inside_box())
def test_error_bound_inside_the_box(case):
    d, E, N = case
    enc = encode(d, E, N)
    assert not enc.saturated
    n = d.size
    assert 1 <= enc.label <= N**n
    assert np.array_equal(label_to_digits(enc.label, N, n), enc.digits)
    delta = decode(enc.label, E, N, n)
    assert np.array_equal(delta, decode_digits(enc.digits, E, N))
    assert np.max(np.abs(d - delta)) <= E / N * (1 + 1e-12)
    assert np.max(np.abs(delta)) <= E * (N - 1) / N * (1 + 1e-12)  # a box centre


@given(N=LEVELS, n=st.integers(1, 4), data=st.data())
def test_label_to_digits_inverts_every_label(N, n, data):
    label = data.draw(st.integers(1, N**n))
    digits = label_to_digits(label, N, n)
    assert np.all((0 <= digits) & (digits < N))
    assert 1 + sum(int(i) * N**j for j, i in enumerate(digits)) == label


def test_label_layout_axis0_least_significant():
    # N = 3, E = 3: boxes of width 2 per axis, [-3,-1) -> 0, [-1,1) -> 1, [1,3] -> 2
    enc = encode(np.array([2.0, -2.0]), 3.0, 3)
    assert enc.digits.tolist() == [2, 0] and enc.label == 1 + 2 + 0 * 3
    assert encode(np.array([-2.0, 2.0]), 3.0, 3).label == 1 + 0 + 2 * 3
    assert np.allclose(decode(enc.label, 3.0, 3, 2), [2.0, -2.0])


def test_labels_out_of_range_rejected():
    with pytest.raises(OptionError, match="outside 1..N"):
        label_to_digits(0, 3, 2)
    with pytest.raises(OptionError, match="outside 1..N"):
        label_to_digits(10, 3, 2)


@given(N=LEVELS, E=st.floats(1e-3, 1e3), factor=st.floats(1.0001, 1e6), sign=st.sampled_from([-1, 1]),
       n=st.integers(1, 4), axis=st.integers(0, 3))
def test_outside_the_box_clips_and_flags(N, E, factor, sign, n, axis):
    axis %= n
    d = np.zeros(n)
    d[axis] = sign * factor * E
    enc = encode(d, E, N)
    assert enc.saturated
    assert enc.digits[axis] == (N - 1 if sign > 0 else 0)
    assert 1 <= enc.label <= N**n


@pytest.mark.parametrize("N", [1, 3, 5, 7, 9])
@pytest.mark.parametrize("E", [1.0, 0.3, 1e-200])
def test_boundary_is_not_a_saturation(N, E):
    for sign in (1.0, -1.0):
        d = np.array([sign * E, 0.0, -sign * E])
        enc = encode(d, E, N)
        assert not enc.saturated
        assert enc.digits.tolist() == ([N - 1, (N - 1) // 2, 0] if sign > 0 else
                                       [0, (N - 1) // 2, N - 1])
        delta = decode(enc.label, E, N, 3)
        assert np.max(np.abs(d - delta)) <= E / N * (1 + 1e-12)
    assert encode(np.array([np.nextafter(E, 2 * E)]), E, N).saturated


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
def test_far_outside_does_not_overflow():
    """Clipping in floating point keeps the index finite (numpy may warn about the inf)."""
    enc = encode(np.array([1e300, -1e300]), 1e-300, 3)
    assert enc.saturated and enc.digits.tolist() == [2, 0]


@pytest.mark.parametrize("E", [0.0, -1.0, float("inf"), float("nan")])
def test_bad_range_rejected(E):
    with pytest.raises(OptionError, match="range E"):
        encode(np.zeros(2), E, 3)


def test_non_finite_offset_rejected():
    with pytest.raises(OptionError, match="non-finite"):
        encode(np.array([0.0, np.nan]), 1.0, 3)


def test_label_bits():
    assert label_bits(3, 4) == 7  # ceil(4 log2 3) = ceil(6.34)
    assert label_bits(1, 4) == 0
    assert label_bits(9, 1) == 4
