"""swq_gym.budget_laws: the DoS budget's per-period laws, written once (issue 16). The numpy
form over rows (timing's budgets), the same function on one row's Python numbers and its
compiled form (what the fused kernels inline) give the same numbers bit for bit; every engine
calls them; and the buckets are the paper's (tests/test_timing.py holds ``allowed_with`` to the
exact whole-schedule checks of the assumptions)."""

from __future__ import annotations

import inspect
from typing import Any

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from law_checks import compiled

from swq_gym import budget_laws as bl
from swq_gym import timing
from swq_gym.engines import kernels

TOKENS = st.floats(min_value=-2.0, max_value=5.0, allow_nan=False)
def _compiled(name: str) -> Any:
    """The law called from compiled code, as the kernels do (importing
    :mod:`swq_gym.engines.kernels` registered the laws; tests/law_checks.py)."""
    assert getattr(bl, name) in bl.LAWS and kernels.BUDGET_LAWS is bl.LAWS
    return compiled(getattr(bl, name))


def _calls(f: Any, d: Any, jam: Any, jamming: Any, run: Any, sleep: Any,
           p: tuple) -> dict[str, tuple]:
    tau_s, tau_D, T, n0, kappa, n_max, n_min = p
    tol = 1e-9
    return {
        "frequency_allows": (f, jamming, tol),
        "duration_allows": (d, tau_s, T, tol),
        "frequency_tokens_after": (f, jam, jamming, tau_s, tau_D, n0),
        "duration_tokens_after": (d, jam, tau_s, T, kappa),
        "length_allows": (run, jamming, n_max),
        "sleep_allows": (sleep, jamming, n_min),
        "run_after": (run, jam),
        "sleep_after": (sleep, jam),
        "frequency_left": (f, n0),
        "duration_left": (d, kappa),
        "run_left": (run, n_max),
        "sleep_left": (sleep, n_min),
    }


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(TOKENS, TOKENS, st.booleans(), st.booleans(), st.integers(0, 9),
                          st.integers(0, 9)), min_size=1, max_size=12),
       st.tuples(st.sampled_from([0.05, 0.1, 0.3]), st.floats(0.2, 4.0), st.floats(1.01, 8.0),
                 st.floats(0.0, 3.0), st.floats(0.0, 2.0), st.integers(1, 6),
                 st.integers(0, 6)))
def test_rows_one_row_and_compiled_agree_bit_for_bit(cases: list[tuple], p: tuple) -> None:
    cols = list(zip(*cases))
    arrays = [np.array(cols[0]), np.array(cols[1]), np.array(cols[2]), np.array(cols[3]),
              np.array(cols[4], dtype=np.int64), np.array(cols[5], dtype=np.int64)]
    rows_out = {name: getattr(bl, name)(*args) for name, args in _calls(*arrays, p).items()}
    assert set(rows_out) == {f.__name__ for f in bl.LAWS}
    for i, case in enumerate(cases):
        for name, args in _calls(*case, p).items():
            got = np.asarray(rows_out[name])[i]
            one = np.asarray(getattr(bl, name)(*args), dtype=got.dtype)
            compiled = np.asarray(_compiled(name)(*args), dtype=got.dtype)
            assert one.tobytes() == got.tobytes(), (name, case, one, got)
            assert compiled.tobytes() == got.tobytes(), (name, case, compiled, got)


def test_the_buckets_are_the_paper_s() -> None:
    """(equ_dosF) / (equ_dosD) as written: refill by ``tau_s / tau_D`` (``tau_s / T``) up to
    ``n0`` (``kappa``), a start spends a token, a jammed period drains ``tau_s``; the run and
    sleep counters of the maximum length and (ass_attacknum)."""
    tau_s, tau_D, T = 0.1, 2.0, 4.0
    assert bl.frequency_tokens_after(0.5, True, False, tau_s, tau_D, 3.0) == 0.5 + 0.05 - 1.0
    assert bl.frequency_tokens_after(0.5, True, True, tau_s, tau_D, 3.0) == 0.5 + 0.05
    assert bl.frequency_tokens_after(2.99, False, False, tau_s, tau_D, 3.0) == 3.0
    assert bl.duration_tokens_after(0.3, True, tau_s, T, 1.0) == 0.3 + (0.025 - 0.1)
    assert bl.duration_tokens_after(0.99, False, tau_s, T, 1.0) == 1.0
    assert not bl.frequency_allows(0.5, False, 1e-9) and bl.frequency_allows(0.5, True, 1e-9)
    assert bl.duration_allows(0.0751, tau_s, T, 0.0)  # one more period: 0.1 - 0.1 / 4
    assert not bl.duration_allows(0.0749, tau_s, T, 0.0)
    assert bl.length_allows(3, True, 4) and not bl.length_allows(4, True, 4)
    assert bl.length_allows(9, False, 4)
    assert bl.sleep_allows(0, True, 5) and not bl.sleep_allows(4, False, 5)
    assert bl.run_after(3, True) == 4 and bl.run_after(3, False) == 0
    assert bl.sleep_after(3, True) == 0 and bl.sleep_after(3, False) == 4


def test_every_engine_calls_the_laws() -> None:
    """timing's budgets (the rows and batched engines, the searches) and the fused kernels call
    the laws of budget_laws.py; none writes a bucket's arithmetic again."""
    for cls, names in ((timing.FrequencyDurationBudget,
                        ("frequency_allows", "duration_allows", "frequency_tokens_after",
                         "duration_tokens_after", "frequency_left", "duration_left")),
                       (timing.IntermittentBudget,
                        ("length_allows", "sleep_allows", "run_after", "sleep_after",
                         "run_left", "sleep_left")),
                       (timing.MaxLengthBudget, ("length_allows", "run_after", "run_left"))):
        src = "".join(inspect.getsource(getattr(cls, m))
                      for m in ("allowed_with", "advance_with", "observe"))
        for name in names:
            assert f"bl.{name}(" in src, (cls.__name__, name)
        assert "np.where" not in src and "np.minimum" not in src
    step = inspect.getsource(kernels._step_row.py_func)
    left = inspect.getsource(kernels._budget_left.py_func)
    for name in ("frequency_tokens_after(", "duration_tokens_after(", "run_after(",
                 "sleep_after("):
        assert name in step
    for name in ("frequency_allows(", "duration_allows(", "length_allows(", "sleep_allows(",
                 "frequency_left(", "duration_left(", "run_left(", "sleep_left("):
        assert name in left
    assert "fpar[F_TAU_D] - start" not in step and "min(fpar[F_N0]" not in step
