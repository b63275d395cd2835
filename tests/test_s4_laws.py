"""Strategy 4-ET's decoder rebuild (equ_Ekd_ack_et, ``et_decoder="replay"``), written once
(strategies/s4.py ``et_replay``, issue 16): the reference decoder, the batched engine and the
compiled kernel call that one law on their ring of ranges, and it is the paper's recurrence."""

from __future__ import annotations

import inspect

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from swq_gym import elementwise
from swq_gym.engines import batch, kernels
from swq_gym.strategies import s4
from swq_gym.systems import resolve

C = s4.s4_constants(resolve("A"), 5)
E0 = 1.5
#: the decoder's laws the replay calls (its zoom_law, its range_law)
LAWS = (s4.et_zoom_range, s4.et_quiet_range)


def _history(H: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    ring = rng.uniform(0.5, 4.0, size=(H, 3))
    switches = (rng.random((H, 3)) < 0.3).astype(np.float64)
    return ring, switches


def _recurrence(E: list[float], sw: list[bool], z: int, k: int, floor: float) -> list[float]:
    """The paper's rebuild written out independently: E_z = varphi_1 E_{z-1} + phi
    E_{z-1-n_max} (E_j = E_0 before the start), then E_{i+1} = varphi_1 E_i at a switching
    instant, varphi_2 E_i otherwise, each floored."""
    v1, v2 = C.varphi[0], C.varphi[1]
    out = list(E)
    back = z - 1 - C.n_max
    out[z] = max(v1 * (out[z - 1] if z >= 1 else E0) + C.phi * (out[back] if back >= 0 else E0),
                 floor)
    for i in range(z, k):
        out[i + 1] = max((v1 if sw[i] else v2) * out[i], floor)
    return out


@settings(max_examples=60, deadline=None)
@given(z=st.integers(0, 12), extra=st.integers(0, 12), seed=st.integers(0, 2**16),
       floor=st.sampled_from([0.0, 2.0]))
def test_replay_is_the_recurrence(z: int, extra: int, seed: int, floor: float) -> None:
    k = z + extra
    H = k + 1  # a ring that reuses no slot: instant j in slot j
    ring, switches = _history(H, seed)
    expect = _recurrence(ring[:, 1].tolist(), (switches[:, 1] == 1.0).tolist(), z, k, floor)
    oldest = s4.et_replay(ring, switches, 1, z, k, C, E0, floor, *LAWS)
    assert ring[:, 1].tolist() == pytest.approx(expect, rel=1e-15)
    back = z - 1 - C.n_max
    assert oldest == (back if back >= 0 else max(z - 1, 0))


def test_rows_of_the_batched_call_are_the_one_row_calls_bit_for_bit() -> None:
    """Elementwise over rows with different ``z`` and ``k`` (rows whose rebuild is shorter
    write nothing past their ``k``) on a ring that wraps, against one call per row."""
    H = 9
    ring, switches = _history(H, 3)
    z = np.array([5, 12, 2])
    k = np.array([7, 14, 2])
    rows = ring.copy()
    oldest = s4.et_replay(rows, switches, np.arange(3), z, k, C, E0, 0.0, *LAWS)
    for r in range(3):
        one = ring.copy()
        o = s4.et_replay(one, switches, r, int(z[r]), int(k[r]), C, E0, 0.0, *LAWS)
        assert rows[:, r].tobytes() == one[:, r].tobytes()
        assert int(oldest[r]) == o


def test_compiled_law_is_the_python_law_bit_for_bit() -> None:
    """The replay compiled as the kernel runs it (its laws the decoder's slots, its constants
    an S4Row of the kernel's table) against the Python replay with the Python laws."""
    from swq_gym.engines.law_slots import et_slots
    from swq_gym.engines.layout import G_S4_N_MAX, N_S4_CONSTANTS, S4Row
    from swq_gym.engines.periods import s4_tables

    elementwise.compiled_forms()

    @njit
    def call(ring, switches, col, z, k, c, e0, floor, zoom, quiet):  # type: ignore[no-untyped-def]
        return s4.et_replay(ring, switches, col, z, k, c, e0, floor, zoom, quiet)

    H = 8
    ring, switches = _history(H, 11)
    hist = np.stack([ring, switches], axis=-1)  # the kernel's layout: (H, B, columns)
    loop = batch.BatchLoop("A", "S4-ET", 5, batch=1)
    table = s4_tables(loop)[1][0, 0]
    assert table.shape == (N_S4_CONSTANTS,) and table[G_S4_N_MAX] == C.n_max
    addresses = et_slots(s4.et_encoder_range, s4.et_quiet_range, s4.et_zoom_range).addresses
    c = S4Row(C.n_max, table)
    for col, z, k in [(0, 3, 9), (2, 0, 4), (1, 6, 6)]:
        py = ring.copy()
        o_py = s4.et_replay(py, switches, col, z, k, C, E0, 0.5, *LAWS)
        compiled = hist.copy()
        o_c = call(compiled[:, :, 0], compiled[:, :, 1], col, z, k, c, E0, 0.5,
                   addresses[4], addresses[3])
        assert compiled[:, :, 0].tobytes() == py.tobytes()
        assert o_c == o_py


def test_the_engines_call_the_law_and_write_no_loop_of_their_own() -> None:
    """The batched engine and the kernel call ``et_replay``; neither spells out the zoom-out
    nor the no-trigger loop again (the one copy lives in strategies/s4.py)."""
    for fn in (batch.BatchLoop._et_rebuild, kernels._et_rebuild.py_func):
        src = inspect.getsource(fn)
        assert "et_replay(" in src
        assert "et_zoom_out" not in src and "et_quiet_range" not in src
    assert "et_replay(" in inspect.getsource(s4.S4ETDecoder._replay)


def test_ring_helpers() -> None:
    ring = np.arange(12.0).reshape(4, 3)
    assert elementwise.ring_read(ring, 5, 2, -1.0) == ring[1, 2]
    assert elementwise.ring_read(ring, -1, 2, -1.0) == -1.0
    got = elementwise.ring_read(ring, np.array([-2, 6]), np.array([0, 1]), -1.0)
    assert got.tolist() == [-1.0, ring[2, 1]]
    elementwise.ring_write(ring, np.array([4, 5]), np.array([0, 1]), np.array([7.0, 8.0]),
                           np.array([True, False]))
    assert ring[0, 0] == 7.0 and ring[1, 1] == 4.0
    elementwise.ring_write(ring, 3, 2, 9.0, False)
    assert ring[3, 2] == 11.0
    assert elementwise.at_most(np.array([3, 9]), 4).tolist() == [3, 4]
