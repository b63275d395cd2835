"""Presets: the paper's Examples A, B and C, exactly as printed (Sec. "simulations").

Modes are 0-based in code (paper mode 1 is index 0). ``paper_constants`` keeps the printed decay
constants with the paper's 1-based symbols as keys (``lambda_1``, ``xi_12``, ``rho_hat_2`` ...);
they are used only when a caller asks for ``constants="paper"``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .errors import OptionError
from .model import SwitchedSystem


def _example_a() -> SwitchedSystem:
    """Example A: VTOL helicopter, 4 states, 2 modes (airspeeds 135 and 170 knots)."""
    a32, a34, b21 = (0.3681, 0.5047), (1.4200, 2.5460), (3.5446, 5.1120)
    A, B = [], []
    for p in range(2):
        A.append(
            [
                [-0.0366, 0.0271, 0.0188, -0.4555],
                [0.0482, -1.0100, 0.0024, -4.0208],
                [0.1002, a32[p], -0.7070, a34[p]],
                [0.0, 0.0, 1.0, 0.0],
            ]
        )
        B.append([[0.4422, 0.1761], [b21[p], -7.5922], [-5.5200, 4.4900], [0.0, 0.0]])
    K = [
        [[0.0077, 0.0742, 0.2070, 0.2516], [-0.0123, 0.0620, 0.1266, 0.1317]],
        [[-0.0030, -0.0055, 0.2631, 0.4130], [-0.0471, 0.1000, 0.2202, -0.3283]],
    ]
    consts = {
        "lambda_1": 0.9602, "lambda_2": 0.9609, "eta_1": 1.0216, "eta_2": 1.0922,
        "rho_1": 3.8927, "rho_2": 3.8620, "xi_12": 1.1687, "xi_21": 0.5751,
        "lambda_hat_1": 0.9822, "lambda_hat_2": 0.9607, "eta_hat_1": 1.1004,
        "eta_hat_2": 1.1029, "rho_hat_1": 3.1096, "rho_hat_2": 3.8799,
        "xi_hat_1": 1.0930, "xi_hat_2": 1.0599, "N_max": 2.0, "b": 0.2951,
    }  # fmt: skip
    return SwitchedSystem.from_matrices(
        A, B, K, tau_s=0.05, x0=[-0.5, -1.0, 1.0, -0.5], name="A", paper_constants=consts,
        notes="Example A (VTOL helicopter): matrices, gains, tau_s = 0.05 and x0 as printed.",
    )


def _example_b() -> SwitchedSystem:
    """Example B: 2 states, 2 modes, B_1 = B_2. tau_s and x0 are not printed (see notes)."""
    A = [[[3.3968, 1.4663], [3.0711, -3.2308]], [[-0.2915, -3.4221], [-0.2891, -3.6517]]]
    Bm = [[0.9207, -1.2808], [1.7131, 0.9749]]
    K = [[[-3.6011, -2.5837], [4.1549, -1.1392]], [[-2.0251, -0.9775], [3.7468, -2.4542]]]
    consts = {
        "lambda_hat_1": 0.375, "lambda_hat_2": 0.35, "eta_hat_1": 1.0314, "eta_hat_2": 1.4979,
        "rho_hat_1": 1.0986, "rho_hat_2": 1.1158, "xi_hat_1": 1.4421, "xi_hat_2": 0.1,
    }  # fmt: skip
    return SwitchedSystem.from_matrices(
        A, [Bm, Bm], K, tau_s=0.1, x0=[1.0, -1.0], name="B", paper_constants=consts,
        notes=(
            "Example B: matrices and gains as printed. The paper prints no tau_s; 0.1 reproduces "
            "its Strategy 3 bound N >= 2.1153. It prints no x0 either; x0 = [1, -1] is our choice."
        ),
    )


def _example_c() -> SwitchedSystem:
    """Example C: 4 states, 2 modes, tau_s = 0.1, x0 = [-2, 2, 1, -1]."""
    A = [
        [[0.56, 0.35, -0.30, -0.60], [-0.10, -0.64, -0.64, -0.73],
         [0.04, -0.25, -0.42, 0.57], [0.30, 0.57, -0.58, -0.50]],
        [[-0.50, -0.64, -0.74, 0.30], [0.560, 0.35, -0.30, -1.26],
         [-0.60, 0.57, -0.80, -0.60], [0.40, -0.25, 0.42, -1.57]],
    ]  # fmt: skip
    B = [
        [[1.91, 1.58], [0.69, -0.62], [-1.05, -1.82], [-0.20, 0.39]],
        [[1.27, -1.28], [1.32, 0.50], [-1.13, 1.21], [-1.85, 1.17]],
    ]
    K = [
        [[-1.4037, -0.2758, -0.1832, 0.0781], [-0.8063, 0.1959, 0.3296, -0.3401]],
        [[-0.2191, -0.3600, 0.2030, 0.4401], [0.2208, -0.8859, 0.1664, 0.8850]],
    ]
    consts = {
        "lambda_1": 0.9482, "lambda_2": 0.9684, "eta_1": 1.1879, "eta_2": 1.2069,
        "rho_1": 1.0233, "rho_2": 1.0781, "xi_12": 1.8257, "xi_21": 1.4856,
        "lambda_hat_1": 0.9533, "lambda_hat_2": 0.9543, "eta_hat_1": 1.0991,
        "eta_hat_2": 1.1041, "rho_hat_1": 1.9587, "rho_hat_2": 1.9391,
        "xi_hat_1": 1.1490, "xi_hat_2": 1.2481, "N_max": 2.0, "b": 0.3309,
    }  # fmt: skip
    return SwitchedSystem.from_matrices(
        A, B, K, tau_s=0.1, x0=[-2.0, 2.0, 1.0, -1.0], name="C", paper_constants=consts,
        notes="Example C: matrices, gains, tau_s = 0.1 and x0 as printed.",
    )


_PRESETS: dict[str, Callable[[], SwitchedSystem]] = {
    "A": _example_a,
    "B": _example_b,
    "C": _example_c,
}


def names() -> list[str]:
    """The preset names: ``["A", "B", "C"]``."""
    return sorted(_PRESETS)


_BUILT: dict[str, SwitchedSystem] = {}


def get(name: str) -> SwitchedSystem:
    """The paper's example ``"A"``, ``"B"`` or ``"C"`` as a validated :class:`SwitchedSystem`.

    The object is frozen and shared (built once), so derived constants are cached per preset.
    """
    if name not in _PRESETS:
        raise OptionError(f"unknown system preset {name!r}; choose one of {names()}")
    if name not in _BUILT:
        _BUILT[name] = _PRESETS[name]()
    return _BUILT[name]


def resolve(system: str | SwitchedSystem) -> SwitchedSystem:
    """Accept a preset name, a path to a .json/.toml file, or a system object."""
    if isinstance(system, SwitchedSystem):
        return system
    if system in _PRESETS:
        return get(system)
    if system.endswith((".json", ".toml")):
        return SwitchedSystem.load(system)
    raise OptionError(f"unknown system {system!r}: give a preset {names()} or a .json/.toml path")


def closed_loop_spectral_abscissa(system: SwitchedSystem) -> np.ndarray:
    """max Re eig(A_p + B_p K_q) for every (p, q): rows p (plant), columns q (controller)."""
    m = system.n_modes
    out = np.empty((m, m))
    for p, mp in enumerate(system.modes):
        for q, mq in enumerate(system.modes):
            out[p, q] = np.linalg.eigvals(mp.A + mp.B @ mq.K).real.max()
    return out
