"""The paper's discrete-time matrices (Sec. "Closed-loop System Using Active Controller",
Sec. "Closed-loop System with Passive Controller", Tables ``table12`` and ``table121``).

Modes are 0-based in code (paper mode 1 is index 0). ``p`` is the plant mode ``sigma(t)`` and
``q`` the controller mode ``sigma-hat(t)``; ``tbar = t_{k+1} - t_s`` is the part of the period
``[t_k, t_{k+1})`` that lies after the switching instant ``t_s``.

The norm everywhere is the induced infinity norm (max absolute row sum): :func:`inf_norm`.

Two readings of the active-loop block matrices (option ``reading``):

``"as-printed"`` (default)
    The matrices exactly as printed in (equ_ez), (equ_closed_asy) and Table ``table12``. Use it to
    reproduce the paper's numbers.

``"derived"``
    The matrices derived from (equ_state), (equ_pre_state) and ``e = x - xhat`` (equ_error).
    With ``u = K_q xhat = K_q (x - e)`` and the predictor running in the controller mode ``q``
    (``xhat' = Abar_qq xhat``)::

        x' = Abar_pq x - B_p K_q e
        e' = (Abar_pq - Abar_qq) x + (Abar_qq - B_p K_q) e        (asynchronous, p != q)
        x' = Abar_pp x - B_p K_p e,   e' = A_p e                  (synchronous, equ_edot)

    The printed (equ_ez) has ``+B_p K_q`` in the top right and ``Pi^2 = B_p K_q - Abar_qq`` in the
    bottom right (both signs flipped), and the printed ``overline calA_p`` has ``A_p`` where the
    derivation gives ``Abar_pp`` (and ``+B_p K_p`` where it gives ``-B_p K_p``). Moreover, before
    the switch (on ``[t_k, t_s)``) plant and controller are both in the *old* mode ``q``
    (Lemma ``lemme3`` proof: ``q = sigma(t_s^-)``, ``p = sigma(t_s^+)``), so the derived
    ``A_pq^d(tbar)`` uses ``overline calA_q`` for that segment where (equ_closed_asy) prints
    ``overline calA_p``. The derived 2n x 2n map equals the exact flow of
    :class:`swq_gym.flows.Flows` (tested). For ``tbar = tau_s`` (the matrix the (xi, eta) pair
    bounds) the pre-switch segment is empty and only the sign differences remain.

The passive ``hat A_pq^d(tbar)`` is printed (table121, equ_clo_asy_2_ori) as the exponential of a
*sum*, ``e^{A_p tbar + A_q (tau_s - tbar)}``; the flow gives the *product*
``e^{A_p tbar} e^{A_q (tau_s - tbar)}`` (they differ unless ``A_p`` and ``A_q`` commute). The same
option ``reading`` selects ``"as-printed"`` (sum) or ``"derived"`` (product).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.linalg import expm

from ._types import FloatArray
from .errors import OptionError, SwqError
from .flows import abar, zoh_matrices
from .model import SwitchedSystem

READINGS = ("as-printed", "derived")
COLUMNS = ("all", "x", "e")

__all__ = [
    "AnalysisError",
    "READINGS",
    "COLUMNS",
    "inf_norm",
    "spectral_radius",
    "A_d",
    "B_d",
    "cal_A_bar",
    "cal_A_tilde",
    "A_pq_d",
    "B_pq_d",
    "tilde_A_pq_d",
    "tilde_B_pq_d",
    "hat_A_d",
    "hat_B_d",
    "hat_A_cl",
    "hat_A_pq_d",
    "hat_B_pq_d",
    "hat_A_pq_cl",
]


class AnalysisError(SwqError):
    """A bad argument to an analysis function (mode index, offset ``tbar``, rate ``r`` ...)."""


# --------------------------------------------------------------------------- helpers
def inf_norm(M: Any) -> float:
    """Induced infinity norm ``||M|| = max_i sum_j |M_ij|`` (the paper's norm, Table ``tab1``).

    Works for rectangular matrices (e.g. the n x 2n ``A_pq^d``); a vector is treated as a column.
    """
    a = np.asarray(M, dtype=np.float64)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2:
        raise AnalysisError(f"inf_norm needs a matrix, got an array with {a.ndim} dimensions")
    if a.size == 0:
        return 0.0
    return float(np.abs(a).sum(axis=1).max())


def spectral_radius(M: Any) -> float:
    """``max |eig(M)|`` of a square matrix."""
    a = np.asarray(M, dtype=np.float64)
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise AnalysisError(f"spectral_radius needs a square matrix, got shape {a.shape}")
    if a.size == 0:
        return 0.0
    return float(np.abs(np.linalg.eigvals(a)).max())


def _reading(reading: str) -> str:
    if reading not in READINGS:
        raise OptionError(
            f"unknown value {reading!r} for option 'reading'; choose one of {list(READINGS)}"
        )
    return reading


def _columns(columns: str) -> str:
    if columns not in COLUMNS:
        raise OptionError(
            f"unknown value {columns!r} for option 'columns'; choose one of {list(COLUMNS)}"
        )
    return columns


def _mode(system: SwitchedSystem, p: Any, name: str) -> int:
    if isinstance(p, bool) or not isinstance(p, (int, np.integer)):
        raise AnalysisError(f"mode index {name} must be an int, got {p!r}")
    if not 0 <= int(p) < system.n_modes:
        raise AnalysisError(
            f"mode index {name} = {p} is out of range: the system has {system.n_modes} modes "
            f"(0-based indices 0..{system.n_modes - 1})"
        )
    return int(p)


def _tbar(system: SwitchedSystem, tbar: Any) -> float:
    try:
        t = float(tbar)
    except (TypeError, ValueError):
        raise AnalysisError(f"tbar must be a number of seconds, got {tbar!r}") from None
    tau = system.tau_s
    if not np.isfinite(t) or t < 0.0 or t > tau * (1.0 + 1e-12):
        raise AnalysisError(f"tbar = {tbar!r} is outside [0, tau_s] = [0, {tau}]")
    return min(t, tau)


def _van_loan(F: Any, G: Any, H: Any, t: float) -> FloatArray:
    """``int_0^t e^{F (t - s)} G e^{H s} ds`` exactly, from the Van Loan block exponential
    ``exp([[F, G], [0, H]] t) = [[e^{F t}, (the integral)], [0, e^{H t}]]``."""
    n, m = F.shape[0], H.shape[0]
    blk = np.zeros((n + m, n + m))
    blk[:n, :n] = F
    blk[:n, n:] = G
    blk[n:, n:] = H
    return expm(blk * t)[:n, n:].copy()


# --------------------------------------------------------------------------- active loop
def A_d(system: SwitchedSystem, p: int) -> FloatArray:
    """``A_p^d = e^{Abar_pp tau_s}`` (equ_xtk1_ds, Table ``table12``), ``Abar_pp = A_p + B_p K_p``.

    Bounded by ``||(A_p^d)^k|| <= rho_p lambda_p^k`` (Appendix "Parameters chosen").
    """
    p = _mode(system, p, "p")
    return expm(abar(system, p, p) * system.tau_s)


def B_d(system: SwitchedSystem, p: int, reading: str = "as-printed") -> FloatArray:
    """``B_p^d = int_0^tau_s e^{Abar_pp (tau_s - s)} B_p K_p e^{A_p s} ds`` (equ_xtk1_ds,
    Table ``table12``), computed exactly with a Van Loan block exponential (no quadrature).

    ``x(t_{k+1}) = A_p^d x(t_k) + B_p^d e(t_k)`` as printed. With ``reading="derived"``
    (``x' = Abar_pp x - B_p K_p e``) the same integral enters with a minus sign, so the derived
    matrix is ``-B_p^d`` (same norm).
    """
    p = _mode(system, p, "p")
    mp = system.modes[p]
    out = _van_loan(abar(system, p, p), mp.B @ mp.K, mp.A, system.tau_s)
    return -out if _reading(reading) == "derived" else out


def cal_A_bar(system: SwitchedSystem, p: int, reading: str = "as-printed") -> FloatArray:
    """``overline calA_p`` (Sec. "Closed-loop System Using Active Controller", Table ``table12``):
    the generator of ``e_z = [x; e]`` in the synchronous stage.

    ``"as-printed"``: ``[[A_p, B_p K_p], [0, A_p]]``.
    ``"derived"``: ``[[Abar_pp, -B_p K_p], [0, A_p]]`` (from equ_x_dot with ``u = K_p (x - e)``
    and equ_edot).
    """
    p = _mode(system, p, "p")
    mp = system.modes[p]
    n = system.n_x
    BK = mp.B @ mp.K
    out = np.zeros((2 * n, 2 * n))
    if _reading(reading) == "as-printed":
        out[:n, :n] = mp.A
        out[:n, n:] = BK
    else:
        out[:n, :n] = mp.A + BK
        out[:n, n:] = -BK
    out[n:, n:] = mp.A
    return out


def cal_A_tilde(system: SwitchedSystem, p: int, q: int, reading: str = "as-printed") -> FloatArray:
    """``tilde calA_pq`` (equ_ez, Table ``table12``): the generator of ``e_z = [x; e]`` on
    ``[t_s, t_{k+1})``, plant mode ``p``, controller mode ``q``.

    ``"as-printed"``: ``[[A_p + B_p K_q, B_p K_q], [Pi^1_pq, Pi^2_pq]]`` with
    ``Pi^1_pq = Abar_pq - Abar_qq`` and ``Pi^2_pq = B_p K_q - Abar_qq``.
    ``"derived"``: ``[[Abar_pq, -B_p K_q], [Abar_pq - Abar_qq, Abar_qq - B_p K_q]]``.
    """
    p = _mode(system, p, "p")
    q = _mode(system, q, "q")
    mp = system.modes[p]
    n = system.n_x
    BK = mp.B @ system.modes[q].K
    a_pq = abar(system, p, q)
    a_qq = abar(system, q, q)
    out = np.zeros((2 * n, 2 * n))
    out[:n, :n] = a_pq
    out[n:, :n] = a_pq - a_qq
    if _reading(reading) == "as-printed":
        out[:n, n:] = BK
        out[n:, n:] = BK - a_qq
    else:
        out[:n, n:] = -BK
        out[n:, n:] = a_qq - BK
    return out


def _ez_map(system: SwitchedSystem, p: int, q: int, tbar: float, reading: str) -> FloatArray:
    """The 2n x 2n map ``e_z(t_k) -> e_z(t_{k+1})`` of (equ_closed_asy)."""
    tau = system.tau_s
    pre = p if reading == "as-printed" else q  # see the module docstring
    after = expm(cal_A_tilde(system, p, q, reading) * tbar)
    if tau - tbar <= 0.0:
        return after
    return after @ expm(cal_A_bar(system, pre, reading) * (tau - tbar))


def A_pq_d(
    system: SwitchedSystem, p: int, q: int, tbar: float, reading: str = "as-printed"
) -> FloatArray:
    """``A_pq^d(tbar) = [I 0] e^{tilde calA_pq tbar} e^{overline calA_p (tau_s - tbar)}``
    (equ_closed_asy, Table ``table12``), an n x 2n matrix: ``x(t_{k+1}) = A_pq^d(tbar) e_z(t_k)``.

    ``tbar = tau_s`` is the "asynchronous stage without switching instant". With
    ``reading="derived"`` the pre-switch factor is ``e^{overline calA_q (tau_s - tbar)}`` (derived
    ``overline calA_q``; plant and controller are both in the old mode ``q`` before ``t_s``) and
    ``tilde calA_pq`` is the derived one: this is the first n rows of the exact flow.
    """
    p = _mode(system, p, "p")
    q = _mode(system, q, "q")
    t = _tbar(system, tbar)
    return _ez_map(system, p, q, t, _reading(reading))[: system.n_x, :].copy()


def B_pq_d(
    system: SwitchedSystem, p: int, q: int, tbar: float, reading: str = "as-printed"
) -> FloatArray:
    """``B_pq^d(tbar) = A_pq^d(tbar)`` (equ_closed_asy, Table ``table12``: "B_pq^d = A_pq^d").

    It acts on ``tilde e = [0; e]``, so only its last n columns matter in (equ_closed_asy); the
    full n x 2n matrix is returned as printed (see :func:`tilde_B_pq_d` ``columns``).
    """
    return A_pq_d(system, p, q, tbar, reading)


def _tilde(M: FloatArray, n: int, columns: str) -> FloatArray:
    out = np.zeros((2 * n, 2 * n))
    out[:n, :] = M
    if columns == "x":
        out[:, n:] = 0.0
    elif columns == "e":
        out[:, :n] = 0.0
    return out


def tilde_A_pq_d(
    system: SwitchedSystem,
    p: int,
    q: int,
    tbar: float,
    reading: str = "as-printed",
    columns: str = "all",
) -> FloatArray:
    """``tilde A_pq^d(tbar) = [A_pq^d(tbar); 0]`` (2n x 2n), proof of Theorem ``thm1``
    (equ_asy1); ``[A_pq^d(tau_s); 0]`` is the matrix bounded by ``xi_pq eta_pq^k``
    (Appendix "Parameters chosen").

    ``columns``: ``"all"`` (as printed), ``"x"`` keeps only the first n columns (those that act
    on ``tilde x = [x; 0]``), ``"e"`` only the last n (those that act on ``tilde e = [0; e]``);
    the other columns are set to zero. NOTES.md: the paper's ``mu^2``, ``mu^3`` come out with the
    ``"x"`` part for ``tilde A`` and the ``"e"`` part for ``tilde B``.
    """
    cols = _columns(columns)
    return _tilde(A_pq_d(system, p, q, tbar, reading), system.n_x, cols)


def tilde_B_pq_d(
    system: SwitchedSystem,
    p: int,
    q: int,
    tbar: float,
    reading: str = "as-printed",
    columns: str = "all",
) -> FloatArray:
    """``tilde B_pq^d(tbar) = [B_pq^d(tbar); 0]`` (2n x 2n), proof of Theorem ``thm1``
    (equ_asy1); as printed equal to :func:`tilde_A_pq_d` since ``B_pq^d = A_pq^d``.
    ``columns`` as in :func:`tilde_A_pq_d` (``"e"``: the columns acting on ``tilde e``).
    """
    cols = _columns(columns)
    return _tilde(B_pq_d(system, p, q, tbar, reading), system.n_x, cols)


# --------------------------------------------------------------------------- passive loop
def hat_A_d(system: SwitchedSystem, p: int) -> FloatArray:
    """``hat A_p^d = e^{A_p tau_s}`` (equ_close_1_zero, Table ``table121``); bounded by
    ``||(hat A_p^d)^k|| <= hat xi_p hat eta_p^k``."""
    p = _mode(system, p, "p")
    return zoh_matrices(system, p)[0]


def hat_B_d(system: SwitchedSystem, p: int) -> FloatArray:
    """``hat B_p^d = int_0^tau_s e^{A_p s} B_p ds`` (equ_close_1_zero, Table ``table121``)."""
    p = _mode(system, p, "p")
    return zoh_matrices(system, p)[1]


def hat_A_cl(system: SwitchedSystem, p: int) -> FloatArray:
    """``hat A_p^cl = hat A_p^d + hat B_p^d K_p`` (Table ``table121``); bounded by
    ``||(hat A_p^cl)^k|| <= hat rho_p hat lambda_p^k``."""
    p = _mode(system, p, "p")
    Ad, Bd = zoh_matrices(system, p)
    return Ad + Bd @ system.modes[p].K


def hat_A_pq_d(
    system: SwitchedSystem, p: int, q: int, tbar: float, reading: str = "as-printed"
) -> FloatArray:
    """``hat A_pq^d(tbar)`` (Table ``table121``, equ_clo_asy_2_ori).

    ``"as-printed"``: ``e^{A_p tbar + A_q (tau_s - tbar)}`` (exponential of the sum).
    ``"derived"``: ``e^{A_p tbar} e^{A_q (tau_s - tbar)}`` (the open-loop flow: mode ``q`` on
    ``[t_k, t_s)``, then mode ``p`` on ``[t_s, t_{k+1})``).
    """
    p = _mode(system, p, "p")
    q = _mode(system, q, "q")
    t = _tbar(system, tbar)
    Ap, Aq = system.modes[p].A, system.modes[q].A
    rest = system.tau_s - t
    if _reading(reading) == "as-printed":
        return expm(Ap * t + Aq * rest)
    return expm(Ap * t) @ expm(Aq * rest)


def hat_B_pq_d(system: SwitchedSystem, p: int, q: int, tbar: float) -> FloatArray:
    """``hat B_pq^d(tbar) = e^{A_p tbar} int_0^{tau_s - tbar} e^{A_q s} B_q ds
    + int_0^tbar e^{A_p s} B_p ds`` (Table ``table121``), exactly as printed (this one agrees
    with the ZOH flow, so it needs no ``reading``)."""
    p = _mode(system, p, "p")
    q = _mode(system, q, "q")
    t = _tbar(system, tbar)
    Ap_t, Bp_t = zoh_matrices(system, p, t)
    _, Bq_r = zoh_matrices(system, q, system.tau_s - t)
    return Ap_t @ Bq_r + Bp_t


def hat_A_pq_cl(
    system: SwitchedSystem, p: int, q: int, tbar: float, reading: str = "as-printed"
) -> FloatArray:
    """``hat A_pq^cl(tbar) = hat A_pq^d(tbar) + hat B_pq^d(tbar) K_q`` (equ_xtk_asy_zero_1,
    Table ``table121``); ``reading`` selects the ``hat A_pq^d`` reading."""
    q_ = _mode(system, q, "q")
    return hat_A_pq_d(system, p, q, tbar, reading) + hat_B_pq_d(system, p, q, tbar) @ (
        system.modes[q_].K
    )
