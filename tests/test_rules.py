"""swq_gym.rules: the DoS budget's per-period laws, written once (issue 16). The Python form
(one row) and the compiled ufunc over rows (timing's budgets; the same compiled code the fused
kernels inline) give the same numbers bit for bit; every engine calls them; and the buckets they make are the
assumptions' (tests/test_timing.py holds ``allowed_with`` to the exact whole-schedule check)."""

from __future__ import annotations

import inspect

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from swq_gym import rules, timing
from swq_gym.engines import kernels

TOKENS = st.floats(min_value=-2.0, max_value=5.0, allow_nan=False)
FLAGS = st.booleans()


class _Py:
    """The laws' Python functions (``py_func``: Python numbers, as a debugger steps them); the
    ufuncs over rows are the compiled code the kernels inline."""

    def __getattr__(self, name: str) -> object:
        return getattr(rules, name).py_func


_py = _Py()


def _bits(a: object, b: object) -> bool:
    return np.asarray(a).tobytes() == np.asarray(b).tobytes()


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(TOKENS, TOKENS, FLAGS, FLAGS, st.integers(0, 9), st.integers(0, 9)),
                min_size=1, max_size=12),
       st.sampled_from([0.05, 0.1, 0.3]), st.floats(0.2, 4.0), st.floats(1.01, 8.0),
       st.floats(0.0, 3.0), st.floats(0.0, 2.0), st.integers(1, 6), st.integers(0, 6))
def test_one_row_equals_rows(cases: list[tuple], tau_s: float, tau_D: float, T: float,
                             n0: float, kappa: float, n_max: int, n_min: int) -> None:
    f = np.array([c[0] for c in cases])
    d = np.array([c[1] for c in cases])
    jam = np.array([c[2] for c in cases])
    jamming = np.array([c[3] for c in cases])
    run = np.array([c[4] for c in cases], dtype=np.int64)
    sleep = np.array([c[5] for c in cases], dtype=np.int64)
    tol = 1e-9
    rows_out = {
        "frequency_allows": rules.frequency_allows_rows(f, jamming, tol),
        "duration_allows": rules.duration_allows_rows(d, tau_s, T, tol),
        "frequency_tokens_after": rules.frequency_tokens_after_rows(f, jam, jamming, tau_s,
                                                                    tau_D, n0),
        "duration_tokens_after": rules.duration_tokens_after_rows(d, jam, tau_s, T, kappa),
        "length_allows": rules.length_allows_rows(run, jamming, n_max),
        "sleep_allows": rules.sleep_allows_rows(sleep, jamming, n_min),
        "run_after": rules.run_after_rows(run, jam),
        "sleep_after": rules.sleep_after_rows(sleep, jam),
        "frequency_left": rules.frequency_left_rows(f, n0),
        "duration_left": rules.duration_left_rows(d, kappa),
        "run_left": rules.run_left_rows(run, n_max),
        "sleep_left": rules.sleep_left_rows(sleep, n_min),
    }
    for i, (fi, di, ji, gi, ri, si) in enumerate(cases):
        one = {
            "frequency_allows": _py.frequency_allows(fi, gi, tol),
            "duration_allows": _py.duration_allows(di, tau_s, T, tol),
            "frequency_tokens_after": _py.frequency_tokens_after(fi, ji, gi, tau_s, tau_D, n0),
            "duration_tokens_after": _py.duration_tokens_after(di, ji, tau_s, T, kappa),
            "length_allows": _py.length_allows(ri, gi, n_max),
            "sleep_allows": _py.sleep_allows(si, gi, n_min),
            "run_after": _py.run_after(ri, ji),
            "sleep_after": _py.sleep_after(si, ji),
            "frequency_left": _py.frequency_left(fi, n0),
            "duration_left": _py.duration_left(di, kappa),
            "run_left": _py.run_left(ri, n_max),
            "sleep_left": _py.sleep_left(si, n_min),
        }
        for name, v in one.items():
            got = rows_out[name][i]
            assert _bits(np.asarray(v, dtype=got.dtype), got), (name, i, v, got)


def test_the_buckets_are_the_paper_s() -> None:
    """(equ_dosF) / (equ_dosD) as written: refill by ``tau_s / tau_D`` (``tau_s / T``) up to
    ``n0`` (``kappa``), a start spends a token, a jammed period drains ``tau_s``."""
    tau_s, tau_D, T = 0.1, 2.0, 4.0
    assert _py.frequency_tokens_after(0.5, True, False, tau_s, tau_D, 3.0) == 0.5 + 0.05 - 1.0
    assert _py.frequency_tokens_after(0.5, True, True, tau_s, tau_D, 3.0) == 0.5 + 0.05
    assert _py.frequency_tokens_after(2.99, False, False, tau_s, tau_D, 3.0) == 3.0
    assert _py.duration_tokens_after(0.3, True, tau_s, T, 1.0) == 0.3 + (0.025 - 0.1)
    assert _py.duration_tokens_after(0.99, False, tau_s, T, 1.0) == 1.0
    assert not _py.frequency_allows(0.5, False, 1e-9) and _py.frequency_allows(0.5, True, 1e-9)
    assert _py.duration_allows(0.0751, tau_s, T, 0.0)  # one more period: 0.1 - 0.1 / 4
    assert not _py.duration_allows(0.0749, tau_s, T, 0.0)
    assert _py.length_allows(3, True, 4) and not _py.length_allows(4, True, 4)
    assert _py.length_allows(9, False, 4)
    assert _py.sleep_allows(0, True, 5) and not _py.sleep_allows(4, False, 5)


def test_every_engine_calls_the_laws() -> None:
    """timing's budgets (the rows and batched engines) and the fused kernels call the laws of
    rules.py; none writes a bucket's arithmetic again."""
    fd = inspect.getsource(timing.FrequencyDurationBudget.allowed_with) + \
        inspect.getsource(timing.FrequencyDurationBudget.advance_with)
    assert "frequency_allows_rows" in fd and "frequency_tokens_after_rows" in fd
    assert "tau_D" not in fd.split("frequency_tokens_after_rows(")[0]
    for cls in (timing.IntermittentBudget, timing.MaxLengthBudget):
        src = inspect.getsource(cls.allowed_with) + inspect.getsource(cls.advance_with)
        assert "length_allows_rows" in src and "run_after_rows" in src
        assert "np.where" not in src
    step = inspect.getsource(kernels._step_row.py_func)
    left = inspect.getsource(kernels._budget_left.py_func)
    for name in ("frequency_tokens_after(", "duration_tokens_after(", "run_after(",
                 "sleep_after("):
        assert name in step
    for name in ("frequency_allows(", "duration_allows(", "length_allows(", "sleep_allows(",
                 "frequency_left(", "duration_left(", "run_left(", "sleep_left("):
        assert name in left
    assert "tau / fpar[F_TAU_D]" not in step
