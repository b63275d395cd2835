"""Strategy 2: active controller, origin-centred quantizer, Network i (ACK).

Encoder (equ_Eke_origin) and decoder (equ_Ekd_origin) of Lemma ``lemma4``, constants of Table
``tab6``. Case 1-a: ACK_{t_{k-1}} = 0 or the previous period held the switch; 1-b otherwise.

Interpretation choices (docs/paper-mapping.md):
* ``psi_l_min``: Psi-bar_p and Psi-underbar_p are max / min over ``l in [psi_l_min, n_max]``;
  the lemma prints ``[0, n_max]`` (default 0).
* ``lambda4``: Lambda^4 uses the undefined ``calA_p``. ``"physical"`` (default) reads
  ``max ||e^{calA_pq tbar} e^{calA_qq (tau_s - tbar)}||`` (before the switch plant and controller
  are both in the old mode q; = Strategy 1's Gamma-hat^1); ``"calA_pp"`` reads ``calA_pp``.
* ``lambda5_mode``: the rho, lambda, B^d, Psi in Lambda^5 are those of the pre-switch mode q
  (``"pre-switch"``, default) or of the new mode p (``"post-switch"``).
* ``lambda6_reading``: Lambda^6 = ||e^{tilde calA_pq tau_s}|| with the derived (default,
  physically correct e-dynamics) or the as-printed ``tilde calA_pq`` (see swq_gym/matrices.py);
  the same option name as Theorem ``thm1_ori``'s (it was ``reading`` before 2026-12-17).
* The decoder table lists Case 3 twice (Lambda^4, and with Cases 6, 8 under Lambda^5 (Lambda^6)^n);
  Case 3 uses Lambda^4, which agrees with the encoder.
* Cases 3/4 differ by ACK_{t_{k+1}}: post-ACK correction (origin.py).
* ``n_max``: the longest DoS in periods (Assumption "Maximum DoS attack interval"); an attack
  longer than that is reported as a premise violation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import expm

from .. import matrices as mx
from .._cache import per_system
from .._types import FloatArray
from ..elementwise import Elementwise, law, select
from ..errors import OptionError, check_choice
from ..flows import cal_A
from ..model import SwitchedSystem
from ..quantizer import check_levels
from .decay import Decay, decay_constants
from .origin import OriginDecoder, OriginEncoder
from .s1 import _max_over_tbar, _norm


@dataclass(frozen=True)
class S2Constants:
    N: int
    n_max: int
    decay: Decay
    L1: FloatArray
    L2: FloatArray
    L3: FloatArray
    L4: FloatArray
    L5: FloatArray
    L6: FloatArray
    Psi_bar: FloatArray
    Psi_under: FloatArray
    options: dict[str, Any]

    def as_dict(self) -> dict[str, Any]:
        d = self.decay
        return {
            "N": self.N, "n_max": self.n_max, "constants": d.source, "options": self.options,
            "rho": d.rho.tolist(), "lambda": d.lam.tolist(),
            "Lambda1_p": self.L1.tolist(), "Lambda2_p": self.L2.tolist(),
            "Lambda3_p": self.L3.tolist(), "Lambda4_pq": self.L4.tolist(),
            "Lambda5_pq": self.L5.tolist(), "Lambda6_pq": self.L6.tolist(),
            "Psi_bar_p": self.Psi_bar.tolist(), "Psi_under_p": self.Psi_under.tolist(),
            "failing_paper_bounds": list(d.failing),
        }  # fmt: skip


def psi(rho: float, lam: float, Bd: float, Gamma: float, N: int, ell: int) -> float:
    """Psi_p(l) = rho lam^l + sum_{j<l} rho lam^{l-j-1} ||B^d|| ||e^{A tau}||^j / N (lemma4)."""
    return rho * lam**ell + sum(rho * lam ** (ell - j - 1) * Bd * Gamma**j / N
                                for j in range(ell))


@dataclass(frozen=True)
class S2MatrixTerms:
    """The parts of Table ``tab6`` that depend on the matrices only (not on N or on the decay
    constants), computed once per system and reading (:func:`s2_matrix_terms`)."""

    Bd: FloatArray  # ||B_p^d||
    G: FloatArray  # ||e^{A_p tau_s}|| (the growth in Psi_p)
    L4: FloatArray  # Lambda^4_pq
    L6_switch: FloatArray  # Lambda^6_pq = ||e^{tilde calA_pq tau_s}||, p != q (NaN on p = q)


def s2_matrix_terms(system: SwitchedSystem, lambda4: str = "physical",
                    lambda6_reading: str = "derived") -> S2MatrixTerms:
    """||B_p^d||, ||e^{A_p tau_s}||, Lambda^4_pq and Lambda^6_pq (p != q) of Lemma ``lemma4``
    (Table ``tab6``), cached per system: the strategy and Theorem ``thm1_ori``
    (:func:`swq_gym.analysis.conditions.s2_values`) read these same numbers."""
    check_choice("lambda4", lambda4, ("physical", "calA_pp"))
    check_choice("lambda6_reading", lambda6_reading, ("derived", "as-printed"))

    def build() -> S2MatrixTerms:
        m, tau = system.n_modes, system.tau_s
        Bd = np.array([_norm(mx.B_d(system, p)) for p in range(m)])
        G = np.array([_norm(expm(mode.A * tau)) for mode in system.modes])
        L4 = np.zeros((m, m))
        L6 = np.full((m, m), np.nan)
        cal = [[cal_A(system, p, q) for q in range(m)] for p in range(m)]
        for p in range(m):
            for q in range(m):
                pre = cal[q][q] if lambda4 == "physical" else cal[p][p]
                L4[p, q] = _max_over_tbar(
                    lambda t, p=p, q=q, pre=pre: _norm(expm(cal[p][q] * t) @ expm(pre * (tau - t))),
                    tau)[0]
                if p != q:
                    L6[p, q] = _norm(expm(mx.cal_A_tilde(system, p, q, lambda6_reading) * tau))
        return S2MatrixTerms(Bd, G, L4, L6)

    return per_system(system, ("s2-matrix-terms", lambda4, lambda6_reading), build)


def s2_constants(system: SwitchedSystem, N: int, n_max: int = 18,
                 constants: str | Decay = "computed", psi_l_min: int = 0,
                 lambda4: str = "physical", lambda5_mode: str = "pre-switch",
                 lambda6_reading: str = "derived") -> S2Constants:
    """Table ``tab6`` (Lemma ``lemma4``): Lambda^1..6, Psi-bar, Psi-underbar, from the matrices
    (:func:`s2_matrix_terms`) and the decay constants (``constants``: a source name, a constants
    file, or a :class:`~swq_gym.strategies.decay.Decay`). The one place these constants are
    computed: Theorem ``thm1_ori``'s conditions call it too."""
    N = check_levels(N)
    if int(n_max) != n_max or n_max < 1:
        raise OptionError(f"n_max must be an integer >= 1, got {n_max}")
    if psi_l_min not in (0, 1):
        raise OptionError(f"psi_l_min must be 0 or 1, got {psi_l_min}")
    check_choice("lambda5_mode", lambda5_mode, ("pre-switch", "post-switch"))
    mt = s2_matrix_terms(system, lambda4, lambda6_reading)
    d = constants if isinstance(constants, Decay) else decay_constants(system, constants)
    d.require("rho", "lam")
    m = system.n_modes
    Bd, G = mt.Bd, mt.G
    L1 = d.rho * d.lam + d.rho * Bd / N
    L2 = d.lam + d.rho * Bd / N
    ells = range(psi_l_min, int(n_max) + 1)
    Psi = np.array([[psi(d.rho[p], d.lam[p], Bd[p], G[p], N, ell) for ell in ells]
                    for p in range(m)])
    Psi_bar, Psi_under = Psi.max(axis=1), Psi.min(axis=1)
    L3 = Psi_bar ** (1.0 / n_max)
    L4 = mt.L4.copy()
    L5 = np.zeros((m, m))
    L6 = mt.L6_switch.copy()
    for p in range(m):
        for q in range(m):
            r = q if lambda5_mode == "pre-switch" else p
            factor = max((1.0 - d.lam[r] * Psi_under[r] / Psi_bar[r]) / (d.rho[r] * Bd[r]), 1.0)
            L5[p, q] = factor * L4[p, q]
        L6[p, p] = L2[p]
    opts = {"psi_l_min": psi_l_min, "lambda4": lambda4, "lambda5_mode": lambda5_mode,
            "lambda6_reading": lambda6_reading}
    return S2Constants(N, int(n_max), d, L1, L2, L3, L4, L5, L6, Psi_bar, Psi_under, opts)


@law
def lost_run(run: Elementwise, delivered: Elementwise) -> Elementwise:
    """The consecutive lost packets after the ACK of packet ``k`` (0 if it arrived): what the
    encoder knows of the DoS length through the ACK (Network i)."""
    return select(delivered, 0, run + 1)


@law
def run_premise(run: Elementwise, n_max: int) -> Elementwise:
    """Assumption "Maximum DoS attack interval" (Lemma lemma4's premise): no more than
    ``n_max`` consecutive lost packets."""
    return run <= n_max


@law
def s2_encoder_ranges(case: Elementwise, first_sync: Elementwise, first_lost: Elementwise,
                      E: Elementwise, L1: Elementwise, L2: Elementwise, L3: Elementwise,
                      L4: Elementwise, L5: Elementwise, L6: Elementwise
                      ) -> tuple[Elementwise, Elementwise]:
    """Lemma ``lemma4``, (equ_Eke_origin): ``(E^e_{k+1} if packet k+1 is delivered, if it is
    lost)`` after period ``k`` of the encoder's ``case``: Case 1-a ``Lambda^1_p E`` / 1-b
    ``Lambda^2_p E``, Case 2 ``Lambda^3_p E``, Cases 3 / 4 ``Lambda^4_pq E`` / ``Lambda^5_pq
    E``, Cases 5, 6 ``Lambda^5_pq E``, Cases 7, 8 ``Lambda^6_pq E``. Strategy 2 does not split
    Case 2 (``first_lost`` is not read)."""
    g1 = select(first_sync, L1, L2)
    if_delivered = select(case == 1, g1, select(case == 2, L3, select(
        case == 3, L4, select(case == 5, L5, L6))))
    if_lost = select(case == 1, g1, select(case == 2, L3, select(
        (case == 3) | (case == 5), L5, L6)))
    return if_delivered * E, if_lost * E


@law
def s2_decoder_range(case: Elementwise, first_sync: Elementwise, first_lost: Elementwise,
                     E: Elementwise, L1: Elementwise, L2: Elementwise, L3: Elementwise,
                     L4: Elementwise, L5: Elementwise) -> Elementwise:
    """Lemma ``lemma4``, (equ_Ekd_origin): the lazy decoder's range after period ``k`` of its
    ``case`` (1, 2, 3, 6; Case 8 is :func:`~swq_gym.strategies.origin.case8_range`): Case 1-a
    ``Lambda^1_q E`` / 1-b ``Lambda^2_q E``, Case 2 ``Lambda^3_q E``, Case 3 ``Lambda^4_pq E``,
    Case 6 ``Lambda^5_pq E``."""
    g = select(case == 1, select(first_sync, L1, L2), select(case == 2, L3, select(
        case == 3, L4, L5)))
    return g * E


class S2Encoder(OriginEncoder):
    """Lemma 4's encoder (equ_Eke_origin)."""

    def __init__(self, system: SwitchedSystem, consts: S2Constants, E0: float) -> None:
        super().__init__(system, consts.N, E0)
        self.c = consts
        self.run = 0  # consecutive lost packets (known through the ACK)

    def acknowledge(self, delivered: bool, mode: int) -> None:
        super().acknowledge(delivered, mode)
        self.run = lost_run(self.run, delivered)
        if not run_premise(self.run, self.c.n_max):
            self.premise_ok = False  # Assumption "Maximum DoS attack interval" broken

    range_law = staticmethod(s2_encoder_ranges)

    def law_constants(self, p: int, q: int) -> tuple[float, ...]:
        """Table ``table5``'s ``(Lambda^1_p, Lambda^2_p, Lambda^3_p, Lambda^4_pq, Lambda^5_pq,
        Lambda^6_pq)`` for :func:`s2_encoder_ranges`."""
        c = self.c
        return c.L1[p], c.L2[p], c.L3[p], c.L4[p, q], c.L5[p, q], c.L6[p, q]


class S2Decoder(OriginDecoder):
    """Lemma 4's decoder (equ_Ekd_origin)."""

    def __init__(self, system: SwitchedSystem, consts: S2Constants, E0: float) -> None:
        super().__init__(system, consts.N, E0)
        self.c = consts
        #: Case 8's factors (equ_Ekd_origin): Lambda^5_pq, then Lambda^6_pq per period
        self.case8_factors = (consts.L5, consts.L6)

    range_law = staticmethod(s2_decoder_range)

    def law_constants(self, p: int, q: int) -> tuple[float, ...]:
        """``(Lambda^1_q, Lambda^2_q, Lambda^3_q, Lambda^4_pq, Lambda^5_pq)`` for
        :func:`s2_decoder_range` (Cases 1 and 2 run in the controller's mode ``q``)."""
        c = self.c
        return c.L1[q], c.L2[q], c.L3[q], c.L4[p, q], c.L5[p, q]
