"""swq_gym.model: validation at the boundary (errors name the culprit) and save/load."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from swq_gym import systems
from swq_gym.errors import ModelError
from swq_gym.model import SwitchedSystem


def _lists(name: str = "A") -> dict:
    """A preset as plain nested lists (what a user would type or a file holds)."""
    return systems.get(name).to_dict()


def _assert_same_system(a: SwitchedSystem, b: SwitchedSystem) -> None:
    assert a.n_modes == b.n_modes
    for ma, mb in zip(a.modes, b.modes):
        assert np.array_equal(ma.A, mb.A)
        assert np.array_equal(ma.B, mb.B)
        assert np.array_equal(ma.K, mb.K)
    assert a.tau_s == b.tau_s
    assert np.array_equal(a.x0, b.x0)
    assert a.name == b.name
    assert a.notes == b.notes
    assert a.paper_constants == b.paper_constants


# ------------------------------------------------------------------------------ round trips
@pytest.mark.parametrize("preset", ["A", "B", "C"])
@pytest.mark.parametrize("suffix", [".json", ".toml"])
def test_save_load_round_trip_presets(tmp_path, preset, suffix):
    sys0 = systems.get(preset)
    path = tmp_path / f"system{suffix}"
    sys0.save(path)
    sys1 = SwitchedSystem.load(path)
    _assert_same_system(sys0, sys1)
    # resolve() accepts the path as well
    _assert_same_system(sys0, systems.resolve(str(path)))


_finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@st.composite
def random_systems(draw):
    n = draw(st.integers(1, 3))
    nu = draw(st.integers(1, 2))
    m = draw(st.integers(1, 3))

    def mat(r, c):
        return [[draw(_finite) for _ in range(c)] for _ in range(r)]

    A = [mat(n, n) for _ in range(m)]
    B = [mat(n, nu) for _ in range(m)]
    K = [mat(nu, n) for _ in range(m)]
    tau = draw(st.floats(min_value=1e-300, max_value=1e300, allow_nan=False))
    x0 = [draw(_finite) for _ in range(n)]
    notes = draw(st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=0x2FFF,
                                                blacklist_categories=("Cs",)), max_size=20))
    return SwitchedSystem.from_matrices(A, B, K, tau, x0=x0, name="rand", notes=notes,
                                        paper_constants={"lambda_1": draw(_finite)})


@given(sys0=random_systems(), suffix=st.sampled_from([".json", ".toml"]))
def test_save_load_round_trip_random_is_bit_exact(tmp_path_factory, sys0, suffix):
    """Any finite float (subnormals, 1e308, -0.0) survives JSON and TOML bit for bit."""
    path = tmp_path_factory.mktemp("rt") / f"s{suffix}"
    sys0.save(path)
    sys1 = SwitchedSystem.load(path)
    _assert_same_system(sys0, sys1)
    for ma, mb in zip(sys0.modes, sys1.modes):  # -0.0 vs 0.0 too
        assert np.array_equal(np.signbit(ma.A), np.signbit(mb.A))


def test_save_rejects_unknown_suffix(tmp_path):
    with pytest.raises(ModelError, match=r"\.json or \.toml"):
        systems.get("A").save(tmp_path / "system.yaml")
    (tmp_path / "system.yaml").write_text("{}")
    with pytest.raises(ModelError, match=r"\.json or \.toml"):
        SwitchedSystem.load(tmp_path / "system.yaml")


# ------------------------------------------------------------------------------ errors
def _with(edit):
    d = copy.deepcopy(_lists("A"))
    edit(d)
    return d


def _set(path, value):
    def edit(d):
        obj = d
        for key in path[:-1]:
            obj = obj[key]
        obj[path[-1]] = value
    return edit


_BAD = [
    # (description dict, message substrings)
    (_with(_set(("K", 1), [[0.0] * 3, [0.0] * 3])), ["K[1]", "(2, 3)", "(2, 4)"]),
    (_with(_set(("B", 1), [[0.0] * 2] * 3)), ["B[1]", "(3, 2)", "(4, 2)"]),
    (_with(_set(("A", 1), [[0.0] * 3] * 4)), ["A[1]", "(4, 3)", "(4, 4)"]),
    (_with(_set(("A", 0), [[0.0] * 3] * 4)), ["A[0]", "(4, 3)", "square"]),
    (_with(_set(("A", 1, 2, 1), float("nan"))), ["A[1]", "non-finite", "(2, 1)"]),
    (_with(_set(("B", 0, 0, 0), float("inf"))), ["B[0]", "non-finite", "(0, 0)"]),
    (_with(_set(("K", 0, 1, 3), float("-inf"))), ["K[0]", "non-finite", "(1, 3)"]),
    (_with(_set(("tau_s",), 0.0)), ["tau_s"]),
    (_with(_set(("tau_s",), -0.05)), ["tau_s"]),
    (_with(_set(("tau_s",), float("nan"))), ["tau_s"]),
    (_with(_set(("tau_s",), "fast")), ["tau_s"]),
    (_with(_set(("A", 0), [1.0, 2.0])), ["A[0]", "dimension"]),
    (_with(_set(("K", 1), [["a", "b"]])), ["K[1]", "numeric"]),
    (_with(_set(("x0",), [1.0, 2.0])), ["x0", "(2,)", "(4,)"]),
    (_with(_set(("x0",), [1.0, float("nan"), 0.0, 0.0])), ["x0", "non-finite"]),
    (_with(lambda d: d["K"].pop()), ["one matrix per mode", "2, 2, 1"]),
    (_with(lambda d: d.update(colour="red")), ["unknown field", "colour"]),
    (_with(lambda d: d.pop("K")), ["lacks", "'K'"]),
]


@pytest.mark.parametrize(("description", "fragments"), _BAD,
                         ids=[f"bad{i}" for i in range(len(_BAD))])
def test_from_dict_errors_name_the_culprit(description, fragments):
    with pytest.raises(ModelError) as info:
        SwitchedSystem.from_dict(description)
    for fragment in fragments:
        assert fragment in str(info.value)


def test_error_table_entries_are_valid_apart_from_the_edit():
    """The unedited description loads: each error above comes from its one edit."""
    SwitchedSystem.from_dict(_lists("A"))
    SwitchedSystem.from_dict(json.loads(json.dumps(_lists("C"))))


def test_no_modes_rejected():
    with pytest.raises(ModelError, match="at least one mode"):
        SwitchedSystem.from_matrices([], [], [], 0.1)


def test_replace_validates_and_rejects_unknown_fields():
    a = systems.get("A")
    b = a.replace(tau_s=0.1, x0=np.zeros(4))
    assert b.tau_s == 0.1 and np.array_equal(b.x0, np.zeros(4))
    assert np.array_equal(b.modes[1].K, a.modes[1].K)
    with pytest.raises(ModelError, match="tau_s"):
        a.replace(tau_s=-1.0)
    with pytest.raises(ModelError, match="modes"):
        a.replace(modes=())


def test_matrices_are_frozen():
    a = systems.get("A")
    with pytest.raises(ValueError):
        a.modes[0].A[0, 0] = 1.0
    with pytest.raises(ValueError):
        a.x0[0] = 1.0


def test_default_x0_and_dimensions():
    s = SwitchedSystem.from_matrices([[[0.0, 1.0], [-1.0, 0.0]]], [[[0.0], [1.0]]],
                                     [[[-1.0, -1.0]]], 0.2)
    assert (s.n_modes, s.n_x, s.n_u) == (1, 2, 1)
    assert np.array_equal(s.x0, np.ones(2))


def test_huge_entries_do_not_break_the_hurwitz_warning():
    """A + B K overflows: no LinAlgError from the warning's eigenvalue check."""
    big = 1e300
    s = SwitchedSystem.from_matrices([[[1.0, 0.0], [0.0, 1.0]]] * 2, [[[big], [0.0]]] * 2,
                                     [[[big, 0.0]]] * 2, 0.1)
    assert s.n_modes == 2


def test_a_non_hurwitz_mode_warns():
    from swq_gym.model import UnstableModeWarning

    with pytest.warns(UnstableModeWarning, match=r"A\[0\] \+ B\[0\] K\[0\] is not Hurwitz"):
        SwitchedSystem.from_matrices([[[1.0]], [[-1.0]]], [[[1.0]], [[1.0]]], [[[0.0]], [[0.0]]],
                                     0.1)
