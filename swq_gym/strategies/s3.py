"""Strategy 3: passive ZOH controller, origin-centred quantizer, Network i (ACK).

Encoder (equ_Eke_zero) and decoder (equ_Ekd_zero) of Lemma ``lemma5``, constants of Table
``table122``. Case 1-a / 1-b as in Strategy 2 (1-a: the first synchronous attack-free step after a
loss or a switching period); Case 2-a: the first lost step after a delivery
(ACK_{t_{k-1}} = 1), 2-b the later ones.

Interpretation choices (docs/paper-mapping.md):
* ``hat_A_pq``: hat A_pq^d(tbar) is printed as ``e^{A_p tbar + A_q (tau_s - tbar)}``; the ZOH flow
  is the product ``e^{A_p tbar} e^{A_q (tau_s - tbar)}``. Default ``"derived"`` (product).
* ``upsilon3``: the table prints ``max ||hat A^d + hat B^d K_q (N-1)/N||``, the proof
  ``max (||hat A^d|| + ||hat B^d K_q|| (N-1)/N)``; only the latter bounds
  ``hat A x + hat B K c`` with ``||c|| <= (N-1)E/N``. Default ``"proof"``.
* ``upsilon4``: the table reuses the active-loop ``tilde A_pq^d``; the proof (equ_clo_asy_2_ori)
  uses the passive ``hat A_pq^d``. Default ``"proof"``.
* Cases 3/4 and 5/6 differ by ACK_{t_{k+1}}: post-ACK correction (origin.py).
* Subscripts ``pq``: p = plant mode after the switch, q = controller mode (as for Strategy 1).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import matrices as mx
from .._cache import per_system
from .._types import FloatArray
from ..elementwise import Elementwise, law, select
from ..errors import check_choice
from ..model import SwitchedSystem
from ..quantizer import check_levels
from .decay import Decay, decay_constants
from .origin import OriginDecoder, OriginEncoder
from .s1 import GRID_POINTS, _max_over_tbar, _norm


@dataclass(frozen=True)
class S3Constants:
    N: int
    decay: Decay
    U1: FloatArray  # Upsilon^1_p
    U2: FloatArray  # Upsilon^2_p
    U3: FloatArray  # Upsilon^3_pq
    U4: FloatArray  # Upsilon^4_pq
    U_hat: FloatArray  # max(Upsilon^3, Upsilon^4)
    xi_tilde: FloatArray  # max(xihat_p, 1)
    lost_first: FloatArray  # xihat_p etahat_p (Case 2-a)
    switch_lost: FloatArray  # Upsilon-hat_pq xi-tilde_p (Cases 4, 5; decoder Case 8)
    options: dict[str, Any]

    def as_dict(self) -> dict[str, Any]:
        d = self.decay
        return {
            "N": self.N, "constants": d.source, "options": self.options,
            "rho_hat": d.rho_hat.tolist(), "lambda_hat": d.lam_hat.tolist(),
            "xi_hat": d.xi_hat.tolist(), "eta_hat": d.eta_hat.tolist(),
            "Upsilon1_p": self.U1.tolist(), "Upsilon2_p": self.U2.tolist(),
            "Upsilon3_pq": self.U3.tolist(), "Upsilon4_pq": self.U4.tolist(),
            "Upsilon_hat_pq": self.U_hat.tolist(), "xi_tilde_p": self.xi_tilde.tolist(),
            "failing_paper_bounds": list(d.failing),
        }  # fmt: skip


def hat_BK_norms(system: SwitchedSystem) -> FloatArray:
    """``||hat B_p^d K_p||`` per mode (Upsilon^1, Upsilon^2; Strategy 4's constants), cached."""
    return per_system(system, ("hat-BK",), lambda: np.array(
        [_norm(mx.hat_B_d(system, p) @ system.modes[p].K) for p in range(system.n_modes)]))


def s3_matrix_terms(system: SwitchedSystem, N: int, hat_A_pq: str = "derived",
                    upsilon3: str = "proof", upsilon4: str = "proof",
                    ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(||hat B_p^d K_p||, Upsilon^3_pq, Upsilon^4_pq)`` of Lemma ``lemma5`` (Table
    ``table122``): the parts that depend on the matrices and N only, cached per system (the grid
    matrices once per reading, shared across N). The strategy and Theorem ``thm1_zero``
    (:func:`swq_gym.analysis.conditions.s3_values`) read these same numbers."""
    N = check_levels(N)
    check_choice("hat_A_pq", hat_A_pq, ("derived", "as-printed"))
    check_choice("upsilon3", upsilon3, ("proof", "table"))
    check_choice("upsilon4", upsilon4, ("proof", "table"))
    m, tau = system.n_modes, system.tau_s
    grid = np.linspace(0.0, tau, GRID_POINTS)

    def grid_mats() -> dict[tuple[int, int], tuple[list[FloatArray], list[FloatArray]]]:
        out = {}
        for p in range(m):
            for q in range(m):
                Kq = system.modes[q].K
                out[p, q] = ([mx.hat_A_pq_d(system, p, q, t, hat_A_pq) for t in grid],
                             [mx.hat_B_pq_d(system, p, q, t) @ Kq for t in grid])
        return out

    def build() -> tuple[FloatArray, FloatArray, FloatArray]:
        g = per_system(system, ("s3-grid", hat_A_pq), grid_mats)
        BK = hat_BK_norms(system)
        U3 = np.zeros((m, m))
        U4 = np.zeros((m, m))
        frac = (N - 1) / N
        for p in range(m):
            for q in range(m):
                Kq = system.modes[q].K

                def a(t: float, p: int = p, q: int = q) -> FloatArray:
                    return mx.hat_A_pq_d(system, p, q, t, hat_A_pq)

                def b(t: float, p: int = p, q: int = q, Kq: FloatArray = Kq) -> FloatArray:
                    return mx.hat_B_pq_d(system, p, q, t) @ Kq

                As, Bs = g[p, q]  # one evaluation per grid point, shared by U3 and U4
                if upsilon3 == "proof":
                    def f3(t: float) -> float:
                        return _norm(a(t)) + _norm(b(t)) * frac
                    g3 = np.array([_norm(A) + _norm(B) * frac for A, B in zip(As, Bs)])
                else:
                    def f3(t: float) -> float:
                        return _norm(a(t) + b(t) * frac)
                    g3 = np.array([_norm(A + B * frac) for A, B in zip(As, Bs)])
                U3[p, q] = _max_over_tbar(f3, tau, g3)[0]
                if upsilon4 == "proof":
                    U4[p, q] = _max_over_tbar(lambda t: _norm(a(t)), tau,
                                              np.array([_norm(A) for A in As]))[0]
                else:
                    U4[p, q] = _max_over_tbar(
                        lambda t, p=p, q=q: _norm(mx.tilde_A_pq_d(system, p, q, t)), tau)[0]
        return BK, U3, U4

    return per_system(system, ("s3-matrix-terms", N, hat_A_pq, upsilon3, upsilon4), build)


def s3_constants(system: SwitchedSystem, N: int, constants: str | Decay = "computed",
                 hat_A_pq: str = "derived", upsilon3: str = "proof",
                 upsilon4: str = "proof") -> S3Constants:
    """Table ``table122`` from the matrices (:func:`s3_matrix_terms`) and the decay constants
    (``constants``: a source name, a constants file, or a
    :class:`~swq_gym.strategies.decay.Decay`). The one place these constants are computed:
    Theorem ``thm1_zero``'s conditions call it too."""
    N = check_levels(N)
    BK, U3, U4 = s3_matrix_terms(system, N, hat_A_pq, upsilon3, upsilon4)
    d = constants if isinstance(constants, Decay) else decay_constants(system, constants)
    d.require("rho_hat", "lam_hat", "xi_hat", "eta_hat")
    U1 = d.rho_hat * d.lam_hat + d.rho_hat * BK / N
    U2 = d.lam_hat + d.rho_hat * BK / N
    U_hat = np.maximum(U3, U4)
    xi_t = np.maximum(d.xi_hat, 1.0)
    opts = {"hat_A_pq": hat_A_pq, "upsilon3": upsilon3, "upsilon4": upsilon4}
    return S3Constants(N, d, U1, U2, U3.copy(), U4.copy(), U_hat, xi_t, d.xi_hat * d.eta_hat,
                       U_hat * xi_t[:, None], opts)


@law
def s3_encoder_ranges(case: Elementwise, first_sync: Elementwise, first_lost: Elementwise,
                      E: Elementwise, U1: Elementwise, U2: Elementwise, lost_first: Elementwise,
                      eta: Elementwise, U3: Elementwise, U4: Elementwise,
                      switch_lost: Elementwise) -> tuple[Elementwise, Elementwise]:
    """Lemma ``lemma5``, (equ_Eke_zero): ``(E^e_{k+1} if packet k+1 is delivered, if it is
    lost)`` after period ``k`` of the encoder's ``case``: Case 1-a ``Upsilon^1_p E`` / 1-b
    ``Upsilon^2_p E``, Case 2-a ``xi-hat_p eta-hat_p E`` / 2-b ``eta-hat_p E``, Cases 3 / 4
    ``Upsilon^3_pq E`` / ``Upsilon-hat_pq xi-tilde_p E``, Cases 6 / 5 ``Upsilon^4_pq E`` /
    ``Upsilon-hat_pq xi-tilde_p E``, Cases 7, 8 ``eta-hat_p E``."""
    g12 = select(case == 1, select(first_sync, U1, U2), select(first_lost, lost_first, eta))
    if_delivered = select(case <= 2, g12, select(case == 3, U3, select(case == 5, U4, eta)))
    if_lost = select(case <= 2, g12, select((case == 3) | (case == 5), switch_lost, eta))
    return if_delivered * E, if_lost * E


@law
def s3_decoder_range(case: Elementwise, first_sync: Elementwise, first_lost: Elementwise,
                     E: Elementwise, U1: Elementwise, U2: Elementwise, lost_first: Elementwise,
                     eta: Elementwise, U3: Elementwise, U4: Elementwise) -> Elementwise:
    """Lemma ``lemma5``, (equ_Ekd_zero): the lazy decoder's range after period ``k`` of its
    ``case`` (1, 2, 3, 6; Case 8 is :func:`~swq_gym.strategies.origin.case8_range`): Case 1-a
    ``Upsilon^1_q E`` / 1-b ``Upsilon^2_q E``, Case 2-a ``xi-hat_q eta-hat_q E`` / 2-b
    ``eta-hat_q E``, Case 3 ``Upsilon^3_pq E``, Case 6 ``Upsilon^4_pq E``."""
    g = select(case == 1, select(first_sync, U1, U2), select(case == 2, select(
        first_lost, lost_first, eta), select(case == 3, U3, U4)))
    return g * E


class S3Encoder(OriginEncoder):
    """Lemma 5's encoder (equ_Eke_zero)."""

    def __init__(self, system: SwitchedSystem, consts: S3Constants, E0: float) -> None:
        super().__init__(system, consts.N, E0)
        self.c = consts

    range_law = staticmethod(s3_encoder_ranges)

    def law_constants(self, p: int, q: int) -> tuple[float, ...]:
        """Table ``table122``'s ``(Upsilon^1_p, Upsilon^2_p, xi-hat_p eta-hat_p, eta-hat_p,
        Upsilon^3_pq, Upsilon^4_pq, Upsilon-hat_pq xi-tilde_p)`` for
        :func:`s3_encoder_ranges`."""
        c = self.c
        return (c.U1[p], c.U2[p], c.lost_first[p], c.decay.eta_hat[p], c.U3[p, q], c.U4[p, q],
                c.switch_lost[p, q])


class S3Decoder(OriginDecoder):
    """Lemma 5's decoder (equ_Ekd_zero)."""

    def __init__(self, system: SwitchedSystem, consts: S3Constants, E0: float) -> None:
        super().__init__(system, consts.N, E0)
        self.c = consts
        m = system.n_modes
        #: Case 8's factors (equ_Ekd_zero): Upsilon-hat_pq xi-tilde_p, then etahat_p per period
        self.case8_factors = (consts.switch_lost, np.ascontiguousarray(np.broadcast_to(
            np.asarray(consts.decay.eta_hat, dtype=np.float64)[:, None], (m, m))))

    range_law = staticmethod(s3_decoder_range)

    def law_constants(self, p: int, q: int) -> tuple[float, ...]:
        """``(Upsilon^1_q, Upsilon^2_q, xi-hat_q eta-hat_q, eta-hat_q, Upsilon^3_pq,
        Upsilon^4_pq)`` for :func:`s3_decoder_range` (Cases 1 and 2 run in the controller's
        mode ``q``)."""
        c = self.c
        return (c.U1[q], c.U2[q], c.lost_first[q], c.decay.eta_hat[q], c.U3[p, q], c.U4[p, q])
