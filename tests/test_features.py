"""swq_gym.features: each observation feature is written once and its three forms (the
compiled scalar the reference shell calls, the ufunc over rows the batched shell calls, and the
copy inlined into the fused kernels, covered by tests/test_fidelity.py) agree bit for bit; and
each equals its textbook formula to rounding, finite for every input."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from swq_gym import features as ft

ANY = st.floats(allow_nan=True, allow_infinity=True, width=64)
POS = st.floats(min_value=0.0, max_value=1e300, allow_nan=False)


def _same(a: float, b: float) -> bool:
    return (a == b and math.copysign(1, a) == math.copysign(1, b)) or (a != a and b != b)


@settings(max_examples=300, deadline=None)
@given(st.lists(ANY, min_size=1, max_size=20), st.sampled_from([1e-3, 1.0, 7.5]))
def test_log_scaled_one_row_equals_rows(xs: list[float], scale: float) -> None:
    rows = ft.log_scaled_rows(np.array(xs), scale)
    for x, r in zip(xs, rows):
        one = ft.log_scaled(x, scale)
        assert _same(one, float(r)), (x, one, r)
        assert math.isfinite(one) and abs(one) <= ft.STATE_LOG_CLIP
        if math.isfinite(x) and abs(x) <= 1e300 * scale:
            ref = math.copysign(min(math.log1p(abs(x) / scale), ft.STATE_LOG_CLIP), x)
            assert math.isclose(one, ref, rel_tol=1e-14, abs_tol=1e-300)


@settings(max_examples=300, deadline=None)
@given(st.lists(ANY, min_size=1, max_size=20))
def test_range_and_norm_features(xs: list[float]) -> None:
    arr = np.array(xs)
    rf, ln = ft.range_feature_rows(arr), ft.log_norm_rows(arr)
    for x, r, n in zip(xs, rf, ln):
        assert _same(ft.range_feature(x), float(r))
        assert _same(ft.log_norm(x), float(n))
        assert abs(ft.range_feature(x)) <= ft.RANGE_FEATURE_CLIP and math.isfinite(ft.log_norm(x))
        if x == x and x >= ft.NORM_FLOOR:
            c = min(x, ft.NORM_CEIL)
            ref = max(-ft.RANGE_FEATURE_CLIP, min(math.log10(c) / ft.RANGE_LOG10_SCALE,
                                                 ft.RANGE_FEATURE_CLIP))
            assert math.isclose(ft.range_feature(x), ref, rel_tol=1e-14, abs_tol=1e-15)
            assert ft.log_norm(x) == math.log(c)  # the C library's log, bit for bit


@settings(max_examples=200, deadline=None)
@given(st.lists(POS, min_size=1, max_size=20), st.integers(1, 10**6))
def test_since_feature(ps: list[float], horizon: int) -> None:
    lh = ft.log_horizon(horizon)
    rows = ft.since_feature_rows(np.array(ps), lh)
    for p, r in zip(ps, rows):
        one = ft.since_feature(p, lh)
        assert _same(one, float(r))
        assert 0.0 <= one <= 1.0
        assert math.isclose(one, min(max(math.log1p(p) / lh, 0.0), 1.0), rel_tol=1e-14)


def test_no_floating_point_warnings() -> None:
    """NaN and inf inputs raise no numpy "invalid value" warnings in the ufuncs."""
    import warnings

    x = np.array([np.nan, np.inf, -np.inf, 0.0, -0.0, 1e-320, 1e308])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ft.log_scaled_rows(x, 1.0)
        ft.range_feature_rows(x)
        ft.log_norm_rows(x)


def test_special_values() -> None:
    assert ft.log_scaled(math.nan, 1.0) == ft.STATE_LOG_CLIP
    assert ft.log_scaled(-math.inf, 1.0) == -ft.STATE_LOG_CLIP
    assert ft.range_feature(math.nan) == ft.range_feature(ft.NORM_CEIL)
    assert ft.range_feature(0.0) == ft.range_feature(ft.NORM_FLOOR) < 0
    assert ft.log_norm(math.nan) == math.log(ft.NORM_CEIL)
    assert ft.log_norm(-1.0) == math.log(ft.NORM_FLOOR)
