"""swq_gym.systems: the paper's Examples A, B, C as printed, and the notes on their loops."""

from __future__ import annotations

import numpy as np
import pytest

from swq_gym import systems
from swq_gym.errors import OptionError


def test_preset_names():
    assert systems.names() == ["A", "B", "C"]


def test_unknown_preset_rejected():
    with pytest.raises(OptionError, match=r"unknown system preset 'D'.*\['A', 'B', 'C'\]"):
        systems.get("D")
    with pytest.raises(OptionError, match="nope"):
        systems.resolve("nope")


def test_resolve_passes_objects_through():
    a = systems.get("A")
    assert systems.resolve(a) is a
    assert systems.resolve("C").name == "C"


# Spot checks against the printed text (Sec. "simulations"; paper modes 1, 2 = index 0, 1).
# (preset, matrix, mode, row, column, printed value)
_PRINTED = [
    # Example A: A_sigma with a_32, a_34 and b_21 from the airspeed table (135 / 170 knots)
    ("A", "A", 0, 2, 1, 0.3681), ("A", "A", 1, 2, 1, 0.5047),
    ("A", "A", 0, 2, 3, 1.4200), ("A", "A", 1, 2, 3, 2.5460),
    ("A", "B", 0, 1, 0, 3.5446), ("A", "B", 1, 1, 0, 5.1120),
    ("A", "A", 0, 1, 3, -4.0208), ("A", "A", 1, 0, 3, -0.4555), ("A", "A", 1, 3, 2, 1.0),
    ("A", "B", 1, 2, 0, -5.5200), ("A", "B", 0, 1, 1, -7.5922),
    ("A", "K", 0, 0, 3, 0.2516), ("A", "K", 0, 1, 0, -0.0123),
    ("A", "K", 1, 0, 2, 0.2631), ("A", "K", 1, 1, 3, -0.3283),
    # Example B
    ("B", "A", 0, 0, 0, 3.3968), ("B", "A", 0, 1, 1, -3.2308),
    ("B", "A", 1, 0, 1, -3.4221), ("B", "A", 1, 1, 0, -0.2891),
    ("B", "B", 0, 1, 0, 1.7131), ("B", "B", 1, 0, 1, -1.2808),
    ("B", "K", 0, 1, 0, 4.1549), ("B", "K", 1, 1, 1, -2.4542),
    # Example C
    ("C", "A", 0, 0, 0, 0.56), ("C", "A", 0, 3, 2, -0.58),
    ("C", "A", 1, 1, 3, -1.26), ("C", "A", 1, 3, 3, -1.57),
    ("C", "B", 0, 0, 1, 1.58), ("C", "B", 1, 3, 0, -1.85),
    ("C", "K", 0, 0, 0, -1.4037), ("C", "K", 0, 1, 3, -0.3401),
    ("C", "K", 1, 0, 3, 0.4401), ("C", "K", 1, 1, 1, -0.8859),
]  # fmt: skip


@pytest.mark.parametrize(("preset", "mat", "p", "i", "j", "value"), _PRINTED)
def test_printed_entries(preset, mat, p, i, j, value):
    s = systems.get(preset)
    assert getattr(s.modes[p], mat)[i, j] == value


@pytest.mark.parametrize(("preset", "shape"), [("A", (2, 4, 2)), ("B", (2, 2, 2)),
                                               ("C", (2, 4, 2))])
def test_dimensions(preset, shape):
    s = systems.get(preset)
    assert (s.n_modes, s.n_x, s.n_u) == shape


def test_example_a_rows_shared_by_both_modes():
    """Only a_32, a_34 and b_21 change with the airspeed (Example A's table)."""
    s = systems.get("A")
    A0, A1 = s.modes[0].A, s.modes[1].A
    mask = np.ones((4, 4), dtype=bool)
    mask[2, 1] = mask[2, 3] = False
    assert np.array_equal(A0[mask], A1[mask])
    B0, B1 = s.modes[0].B, s.modes[1].B
    bmask = np.ones((4, 2), dtype=bool)
    bmask[1, 0] = False
    assert np.array_equal(B0[bmask], B1[bmask])


def test_example_b_has_equal_input_matrices():
    s = systems.get("B")
    assert np.array_equal(s.modes[0].B, s.modes[1].B)


@pytest.mark.parametrize(("preset", "tau_s", "x0"), [
    ("A", 0.05, [-0.5, -1.0, 1.0, -0.5]),  # Example A: tau_s = 0.05, x_0 printed
    ("B", 0.1, None),  # not printed; 0.1 reproduces N >= 2.1153 (NOTES.md)
    ("C", 0.1, [-2.0, 2.0, 1.0, -1.0]),  # Example C: tau_s = 0.1, x_0 printed
])
def test_sampling_period_and_initial_state(preset, tau_s, x0):
    s = systems.get(preset)
    assert s.tau_s == tau_s
    if x0 is not None:
        assert np.array_equal(s.x0, x0)


def test_paper_constants_kept_with_printed_values():
    a, c = systems.get("A"), systems.get("C")
    assert a.paper_constants["lambda_1"] == 0.9602 and a.paper_constants["xi_21"] == 0.5751
    assert a.paper_constants["b"] == 0.2951 and c.paper_constants["b"] == 0.3309
    assert c.paper_constants["rho_hat_2"] == 1.9391
    assert systems.get("B").paper_constants["xi_hat_2"] == 0.1


def test_presets_are_shared_and_immutable():
    """Presets are built once (derived constants are cached per system object), so nothing in
    them may be mutable."""
    a = systems.get("A")
    assert a is systems.get("A")
    with pytest.raises(TypeError):
        a.paper_constants["lambda_1"] = 0.5  # type: ignore[index]
    with pytest.raises(ValueError):
        a.modes[0].A[0, 0] = 1.0


# ------------------------------------------------------------------- closed loops (NOTES.md)
def _abscissa(s, p, q):
    mp, mq = s.modes[p], s.modes[q]
    return max(np.linalg.eigvals(mp.A + mp.B @ mq.K).real)


@pytest.mark.parametrize("preset", ["A", "B", "C"])
def test_spectral_abscissa_matrix_layout(preset):
    s = systems.get(preset)
    sa = systems.closed_loop_spectral_abscissa(s)
    assert sa.shape == (2, 2)
    for p in range(2):
        for q in range(2):
            assert sa[p, q] == pytest.approx(_abscissa(s, p, q), abs=1e-12)


@pytest.mark.parametrize("preset", ["A", "B", "C"])
def test_every_mode_loop_is_hurwitz(preset):
    """A_p + B_p K_p is Hurwitz in every mode (NOTES.md, "Closed loops")."""
    sa = systems.closed_loop_spectral_abscissa(systems.get(preset))
    assert np.all(np.diag(sa) < 0)


def test_example_a_is_barely_stable():
    """NOTES.md: in A the max real part is about -0.09."""
    diag = np.diag(systems.closed_loop_spectral_abscissa(systems.get("A")))
    assert -0.1 < diag.max() < -0.09


def test_cross_mode_loops_unstable():
    """A_p + B_p K_q (p != q) is unstable for one pair in A and both pairs in C (NOTES.md)."""
    sa_a = systems.closed_loop_spectral_abscissa(systems.get("A"))
    sa_c = systems.closed_loop_spectral_abscissa(systems.get("C"))
    off_a = [sa_a[0, 1], sa_a[1, 0]]
    assert sum(v > 0 for v in off_a) == 1
    assert sa_c[0, 1] > 0 and sa_c[1, 0] > 0
