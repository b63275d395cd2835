"""Strategy 1: active controller, quantizer centred on the prediction, Network i (ACK).

Encoder: Lemma 1 (lemma1), (equ_Eke) and (equ_xke). Decoder: Lemma 2 (lemma2), (equ_Ekd) and
(equ_xkd). Corollary 1 (coro1): switches only at sampling instants, Cases 3-6 vanish.
Cases follow Table ``Table:case`` read row by row (NOTES.md): with ``SY_{t_k}`` the sync flag of
``[t_{k-1}, t_k)`` and ``ACK_{t_k}`` whether packet ``k`` arrived,

    Case 1: ACK_k = 1, period k synchronous        Case 2: ACK_k = 0, period k synchronous
    Case 3/4: ACK_k = 1, a switch inside period k  (4: packet k+1 lost)
    Case 5/6: ACK_k = 0, SY_k = 1, a switch inside period k  (6: packet k+1 delivered)
    Case 7/8: ACK_k = 0, SY_k = 0 (asynchrony goes on)       (8: packet k+1 delivered)

Interpretation choices (docs/paper-mapping.md):
* ``gamma1_factor``: Gamma^1_pq = Gamma-hat^1 + Gamma^2 * N/(N-1) as the lemma states
  (``"lemma"``, default) or * (N-1)/N as its proof derives (``"proof"``).
* Subscripts of Gamma^1,2,3 in Cases 3-8: ``p`` = plant mode after the switch, ``q`` = controller
  mode, as in the proof ("sigma(t_{k+1}) = p, sigma-hat(t_{k+1}) = q"); the lemma's
  ``sigma(t_k)`` would name the pre-switch mode in Cases 3-6.
* ``decoder_centre``: (equ_xkd) Cases 6/8 print ``calA_{sigma-hat sigma}``; ``"consistent"``
  (default) uses the encoder's ``calA_{sigma sigma-hat}`` (plant p, controller q) so Lemma 2
  holds; ``"as-printed"`` uses the swapped subscripts.
* ``cor_n``: Corollary 1's decoder Case 8 ``(Gamma^3)^n E^d_{k-n}`` with ``n = (t_k - t_s)/tau_s``
  is one factor short of the encoder; ``"consistent"`` (default) uses ``n = (t_{k+1}-t_s)/tau_s``
  and ``E^d`` at ``t_s``; ``"as-printed"`` uses the printed index.
* Cases 7/8 centre ``[I 0] e^{calA_pq n tau_s} [I; I] xhat(ceil-corner t_s)`` is computed by
  applying ``e^{calA_pq tau_s}`` n times on both sides (the same operations in the same order, so
  encoder and decoder agree bit for bit); ranges ``(Gamma^3)^n (...)`` likewise.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.linalg import expm
from scipy.optimize import minimize_scalar

from .._types import FloatArray
from ..elementwise import (
    Elementwise,
    apply_map,
    copy_where,
    law,
    most,
    negate,
    select,
    stack_twice,
)
from ..errors import OptionError, ScheduleError, check_choice
from ..flows import abar, cal_A, cal_A_hat
from ..model import SwitchedSystem
from ..quantizer import check_levels, decode, decode_digits, encode
from .base import Decoded, Packet, PeriodFacts, floored, inf_norm
from .origin import decoder_case, encoder_case, range_law_of, synchronous

GRID_POINTS = 401  # t-bar grid on the closed interval [0, tau_s]; refined by bounded Brent


def _max_over_tbar(fun, tau: float, grid_values: np.ndarray | None = None,
                   points: int = GRID_POINTS) -> tuple[float, float]:
    """max of ``fun(t)`` over ``[0, tau]``: a grid of ``points``, then bounded Brent
    (``xatol = 1e-12 tau``) in the two grid cells around each of the 3 best grid points."""
    grid = np.linspace(0.0, tau, points)
    vals = np.array([fun(t) for t in grid]) if grid_values is None else grid_values
    best_t, best = float(grid[int(np.argmax(vals))]), float(vals.max())
    h = tau / (points - 1)
    for i in np.argsort(vals)[-3:]:
        lo, hi = max(0.0, grid[i] - h), min(tau, grid[i] + h)
        res = minimize_scalar(lambda t: -fun(t), bounds=(lo, hi), method="bounded",
                              options={"xatol": 1e-12 * tau})
        if -res.fun > best:
            best, best_t = float(-res.fun), float(res.x)
    return best, best_t


def _norm(M: FloatArray) -> float:
    """Induced infinity norm: max absolute row sum (the paper's ||.||)."""
    return float(np.abs(M).sum(axis=1).max())


@dataclass(frozen=True)
class S1Constants:
    """Lemma 1's constants. Modes 0-based; ``[p][q]`` = (plant p, controller q).

    * ``Gamma[p] = ||e^{A_p tau_s}||``
    * ``Gamma1_hat[p][q] = max_tbar ||e^{calA_pq tbar} e^{calA_qq (tau_s - tbar)}||``
    * ``Gamma2[p][q] = max_tbar ||e^{calA_pq tbar} e^{calA_qq (tau_s - tbar)} - e^{calA-hat_q tau_s}||``
    * ``Gamma1 = Gamma1_hat + Gamma2 * factor`` (factor N/(N-1) or (N-1)/N)
    * ``Gamma3[p][q] = ||e^{calA_pq tau_s}||``
    """

    N: int
    gamma1_factor: str
    Gamma: FloatArray
    Gamma1_hat: FloatArray
    Gamma2: FloatArray
    Gamma1: FloatArray
    Gamma3: FloatArray
    tbar_argmax: FloatArray  # where Gamma1_hat's max is attained
    Phi_cal: tuple[tuple[FloatArray, ...], ...] = field(repr=False)  # e^{calA_pq tau_s}
    Phi_cl: tuple[FloatArray, ...] = field(repr=False)  # e^{Abar_qq tau_s}

    def as_dict(self) -> dict[str, object]:
        return {
            "N": self.N, "gamma1_factor": self.gamma1_factor,
            "Gamma_p": self.Gamma.tolist(), "Gamma1_hat_pq": self.Gamma1_hat.tolist(),
            "Gamma2_pq": self.Gamma2.tolist(), "Gamma1_pq": self.Gamma1.tolist(),
            "Gamma3_pq": self.Gamma3.tolist(), "grid_points": GRID_POINTS,
        }  # fmt: skip


def s1_constants(system: SwitchedSystem, N: int, gamma1_factor: str = "lemma") -> S1Constants:
    """Compute Lemma 1's Gamma constants from the matrices (lemma1, table5).

    Every ``max over tbar in [0, tau_s)`` is taken on the closed interval ``[0, tau_s]`` (which
    also covers a switch exactly at a sampling instant) on a grid of ``GRID_POINTS`` points,
    refined by bounded Brent search (``xatol = 1e-12 tau_s``) around the three best points.
    """
    N = check_levels(N)
    if gamma1_factor not in ("lemma", "proof"):
        raise OptionError(f"gamma1_factor must be 'lemma' or 'proof', got {gamma1_factor!r}")
    if N == 1 and gamma1_factor == "lemma":
        raise OptionError("N = 1 makes Lemma 1's factor N/(N-1) infinite; use N >= 3")
    tau = system.tau_s
    m = system.n_modes
    Gamma = np.array([_norm(expm(mode.A * tau)) for mode in system.modes])
    G1h = np.zeros((m, m))
    G2 = np.zeros((m, m))
    G3 = np.zeros((m, m))
    targ = np.zeros((m, m))
    calA = [[cal_A(system, p, q) for q in range(m)] for p in range(m)]
    for p in range(m):
        for q in range(m):
            Aqq, Apq = calA[q][q], calA[p][q]
            hatq = expm(cal_A_hat(system, q) * tau)

            def M(t: float, Apq: FloatArray = Apq, Aqq: FloatArray = Aqq) -> FloatArray:
                return expm(Apq * t) @ expm(Aqq * (tau - t))

            Ms = [M(t) for t in np.linspace(0.0, tau, GRID_POINTS)]
            G1h[p, q], targ[p, q] = _max_over_tbar(
                lambda t: _norm(M(t)), tau, np.array([_norm(Mt) for Mt in Ms]))
            G2[p, q], _ = _max_over_tbar(
                lambda t, h=hatq: _norm(M(t) - h), tau, np.array([_norm(Mt - hatq) for Mt in Ms]))
            G3[p, q] = _norm(expm(Apq * tau))
    factor = N / (N - 1) if gamma1_factor == "lemma" else (N - 1) / N
    G1 = G1h + G2 * factor
    Phi_cal = tuple(tuple(expm(calA[p][q] * tau) for q in range(m)) for p in range(m))
    Phi_cl = tuple(expm(abar(system, q, q) * tau) for q in range(m))
    for arr in (*[a for row in Phi_cal for a in row], *Phi_cl):
        arr.setflags(write=False)
    return S1Constants(N, gamma1_factor, Gamma, G1h, G2, G1, G3, targ, Phi_cal, Phi_cl)


# ------------------------------------------------------------------ the laws, each written once
# Functions of numbers (docs/architecture.md, "Laws once, engines many"). Each runs on one row's Python
# numbers (S1Encoder / S1Decoder), elementwise on numpy arrays over rows (BatchLoop._step_s1) and
# compiled into the fused kernel (engines.periods.s1_period, through swq_gym.elementwise's numba
# forms). The centre updates (reset_predictor, encoder_z_tilde, case8_rebuild) apply their maps
# through elementwise.apply_map, whose three forms are each engine's product (BLAS per row; the
# kernels' in-order loop); the engines keep the predictor step, the period map and the choice
# of which rows to evaluate. tests/test_s1_laws.py and tests/test_laws_once.py run each law all
# three ways.


@law
def synchronous_range(ack: Elementwise, E: Elementwise, N: Elementwise,
                      gamma: Elementwise) -> Elementwise:
    """Lemma 1 Cases 1-2 (equ_Eke1, equ_Eke2) and Lemma 2 Cases 1-2 (equ_Ekd):
    ``Gamma_p E / N`` if the packet was delivered (``ACK``), else ``Gamma_p E``; ``gamma`` is
    ``Gamma_p = ||e^{A_p tau_s}||`` of the mode the side knows."""
    return select(ack, gamma / N * E, gamma * E)


@law
def asynchronous_range(E: Elementwise, gamma1: Elementwise, gamma2: Elementwise,
                       centre_norm: Elementwise) -> Elementwise:
    """Lemma 1 Cases 3-6 (equ_Eke3_asy) and Lemma 2 Cases 3 and 6 (equ_Ekd), the first
    asynchronous period: ``Gamma^1_pq E + Gamma^2_pq ||x^*||`` with ``x^*`` the side's centre
    at ``t_k`` (also the first step of Lemma 2's Case 8 rebuild)."""
    return gamma1 * E + gamma2 * centre_norm


@law
def continued_range(E: Elementwise, gamma3: Elementwise) -> Elementwise:
    """Cases 7-8 of (equ_Eke) and each later step of Lemma 2's Case 8 rebuild (and of
    Corollary 1's): ``Gamma^3_pq E``, asynchrony going on."""
    return gamma3 * E


@law
def centre_is_predictor(case: Elementwise) -> Elementwise:
    """(equ_xke) / (equ_xkd): in Cases 1-6 the next centre is the predictor ``xhat(t_{k+1}^-)``;
    in Cases 7-8 it is ``[I 0] z-tilde(t_{k+1})`` (encoder cases 1, 2, 3, 5, 7; decoder cases 1,
    2, 3, 6, 8)."""
    return case < 7


@law
def s1_encoder_case(sync_next: Elementwise, ack: Elementwise, sync_prev: Elementwise,
                    corollary: bool) -> Elementwise:
    """Lemma 1's encoder case of period ``k`` ((equ_Eke), Table ``Table:case``): 1 / 2
    (synchronous, ``ACK_{t_k}`` = 1 / 0), 3 / 5 (Cases 3-6: the first asynchronous period, by
    ``ACK_{t_k}``), 7 (Cases 7-8), as :func:`~swq_gym.strategies.origin.encoder_case` reads the
    table. Under Corollary 1 (switches only at sampling instants) every asynchronous period is
    Cases 7-8, the first one after a switch at ``t_k`` with the packet lost too."""
    if corollary:
        return select(sync_next, select(ack, 1, 2), 7)
    return encoder_case(sync_next, ack, sync_prev)


@law
def s1_encoder_range(case: Elementwise, ack: Elementwise, E: Elementwise, N: Elementwise,
                     gamma: Elementwise, gamma1: Elementwise, gamma2: Elementwise,
                     centre_norm: Elementwise, gamma3: Elementwise) -> Elementwise:
    """``E^e_{k+1}`` of Lemma 1 (equ_Eke) by the encoder's case: :func:`synchronous_range`
    (Cases 1-2, ``gamma = Gamma_{sigma(t_k)}``), :func:`asynchronous_range` (Cases 3-6,
    ``Gamma^{1,2}_pq`` with ``p`` the plant mode after the switch, ``q`` the controller's,
    ``centre_norm = ||x^{e*}_k||``) or :func:`continued_range` (Cases 7-8, ``Gamma^3`` of
    ``(sigma(t_k), q)``). All three are evaluated; the case picks one."""
    return select(case <= 2, synchronous_range(ack, E, N, gamma),
                  select(case <= 5, asynchronous_range(E, gamma1, gamma2, centre_norm),
                         continued_range(E, gamma3)))


@law
def s1_encoder_premise(case: Elementwise, ack: Elementwise, n_inside: Elementwise,
                       at: Elementwise, had_aux: Elementwise, corollary: bool) -> Elementwise:
    """Whether period ``k`` is inside Lemma 1's premises (Corollary 1's): at most one switch
    inside the period; in Cases 7-8 (asynchrony going on) no delivered packet and no further
    switch, inside the period or at ``t_k`` (under Corollary 1, a switch at ``t_k`` breaks the
    premise only when an asynchronous interval was already open, ``had_aux``)."""
    late = select(corollary, at & had_aux, (n_inside > 0) | at)
    return (n_inside <= 1) & negate((case == 7) & (ack | late))


@law
def s1_decoder_case(ack: Elementwise, delivered: Elementwise, mode: Elementwise,
                    q: Elementwise, last_switch_period: Elementwise, k_prev: Elementwise,
                    corollary: bool) -> tuple[Elementwise, Elementwise]:
    """Lemma 2's lazy decoder case of period ``k_prev`` ((equ_Ekd), Table ``Table:case``) and
    the plant mode ``p`` after the switch: :func:`~swq_gym.strategies.origin.decoder_case`'s
    1, 2, 3, 6 or 8; under Corollary 1 a revealed switch is always its decoder Case 8."""
    case, p, _ = decoder_case(ack, delivered, mode, q, last_switch_period, k_prev)
    return select(corollary & (case >= 3), 8, case), p


@law
def s1_decoder_range(case: Elementwise, ack: Elementwise, E: Elementwise, N: Elementwise,
                     gamma: Elementwise, gamma1: Elementwise, gamma2: Elementwise,
                     centre_norm: Elementwise, rebuilt: Elementwise) -> Elementwise:
    """``E^d_{k+1}`` of Lemma 2 (equ_Ekd) by the decoder's case: :func:`synchronous_range`
    (Cases 1-2, ``gamma = Gamma_q``, ``ack`` = packet ``k`` arrived), :func:`asynchronous_range`
    (Cases 3 and 6, ``centre_norm = ||x^{d*}_k||``) or the Case 8 range ``rebuilt`` from the
    history (:func:`case8_start_range`, then :func:`continued_range` ``n`` times; only read in
    Case 8)."""
    return select(case <= 2, synchronous_range(ack, E, N, gamma),
                  select(case <= 6, asynchronous_range(E, gamma1, gamma2, centre_norm), rebuilt))


@law
def case8_periods(k_prev: Elementwise, last_switch_period: Elementwise, corollary: bool,
                  cor_consistent: bool) -> tuple[Elementwise, Elementwise]:
    """``(n, j)`` of the decoder's Case 8 rebuild of period ``k_prev``: ``n`` steps of
    ``Gamma^3`` and ``e^{calA tau_s}`` from the predictor of instant ``j``. Lemma 2 Case 8:
    ``n = k - k_s`` from ``t_{k_s+1}`` (after the first asynchronous period's
    :func:`asynchronous_range`). Corollary 1's decoder Case 8: from ``t_s = t_{k_s}``, with
    ``n = (t_{k+1} - t_s)/tau_s`` (``cor_n="consistent"``) or the printed ``(t_k - t_s)/tau_s``
    (docs/paper-mapping.md)."""
    ks = last_switch_period
    n = select(corollary & cor_consistent, k_prev + 1 - ks, k_prev - ks)
    return n, select(corollary, ks, ks + 1)


@law
def case8_start_range(E_switch: Elementwise, centre_norm_switch: Elementwise,
                      gamma1: Elementwise, gamma2: Elementwise, corollary: bool) -> Elementwise:
    """The range the Case 8 rebuild starts from: ``Gamma^1_pq E^d_{k_s} + Gamma^2_pq
    ||x^{d*}_{k_s}||`` (Lemma 2, :func:`asynchronous_range` at the switch's period) or, under
    Corollary 1, ``E^d_{k_s}`` itself."""
    return select(corollary, E_switch,
                  asynchronous_range(E_switch, gamma1, gamma2, centre_norm_switch))


@law
def centre_modes(p: Elementwise, q: Elementwise,
                 consistent: bool) -> tuple[Elementwise, Elementwise]:
    """The subscripts ``(a, b)`` of ``calA_ab`` in the decoder's Case 6/8 centre (equ_xkd):
    the encoder's ``(p, q)`` (``decoder_centre="consistent"``) or the printed ``(q, p)``."""
    return select(consistent, p, q), select(consistent, q, p)


@law
def controller_error(offset: Elementwise, enc_centre: Elementwise, dec_centre: Elementwise,
                     delta: Elementwise) -> Elementwise:
    """The controller's predictor error at a delivered instant, ``e(t_k^+) = x(t_k) - c_k``
    ((equ_pre_state): the predictor jumps to ``c_k = x^{d*}_k + delta``), as
    ``(x - x^{e*}_k) + (x^{e*}_k - x^{d*}_k) - delta``: the encoder's quantized offset, the
    centres' difference and the decoded box-centre offset, so no cancellation of ``x`` against
    ``c_k`` (exact when the centres agree bit for bit, Lemma 2's uniformity). Every active
    strategy's controller (S1, S1-cor; S2 with both centres the origin) on every engine."""
    return offset + (enc_centre - dec_centre) - delta


@law
def reset_predictor(centre: Elementwise, offset: Elementwise) -> Elementwise:
    """(equ_pre_state) with (equ_xkd): at a delivered instant the controller's predictor is reset
    to ``c_k = x^*_k + delta``, the side's centre plus the decoded box-centre offset (per axis;
    the encoder's replica with its own centre and range, the decoder's with its own)."""
    return centre + offset


@law
def encoder_z_tilde(maps: Any, index: Elementwise, had_aux: Elementwise, aux: Any,
                    predictor: Any, scratch: Any) -> None:
    """Lemma 1 (equ_xke), Cases 7-8, the auxiliary state of the proof: ``z-tilde(t_{k+1}) =
    e^{calA_pq tau_s} z-tilde(t_k)``, from ``z-tilde = [I; I] xhat`` at the first asynchronous
    instant (``had_aux`` false); the centre is ``[I 0] z-tilde(t_{k+1})``. Writes the new
    ``z-tilde`` into ``aux`` (``scratch``: as wide, scratch space); ``maps[index]`` is
    ``e^{calA_pq tau_s}`` (:func:`~swq_gym.elementwise.apply_map`'s table)."""
    stack_twice(predictor, scratch)
    copy_where(aux, scratch, had_aux)
    apply_map(maps, index, scratch, aux, True)


@law
def case8_rebuild(E: Elementwise, gamma3: Elementwise, n: Elementwise, floor: Elementwise,
                  maps: Any, index: Elementwise, z: Any, scratch: Any) -> Elementwise:
    """Lemma 2 (equ_Ekd), (equ_xkd), Case 8 (Corollary 1's decoder Case 8 for S1-cor): from
    the start range ``E`` (:func:`case8_start_range`) and ``z = [I; I] xhat(t_j)`` (the
    predictor of :func:`case8_periods`' instant ``j``), ``n`` steps of :func:`continued_range`
    (each floored: ``range_floor``, 0 for the paper's laws) and of ``z <- e^{calA_ab tau_s} z``
    (:func:`centre_modes`, ``maps[index]``), in the encoder's order. Returns the range; the
    centre is ``[I 0] z``, left in ``z``. Over rows, a row with a shorter ``n`` keeps its
    values."""
    for j in range(most(n)):
        more = j < n
        E = select(more, floored(continued_range(E, gamma3), floor), E)
        apply_map(maps, index, z, scratch, more)
        copy_where(scratch, z, True)
    return E


class S1Encoder:
    """Lemma 1's encoder: range ``E^e`` (``range``) and centre ``x^{e*}`` (``centre``).

    It knows the plant state and mode at every sampling instant, its own history, and the ACK. It
    keeps a replica of the controller's predictor (possible because with ACK it knows every
    ``c_k`` the controller used). ``corollary=True`` applies Corollary 1's laws instead.

    Robustness (not in the paper; :mod:`swq_gym.robustness`): ``range_floor`` bounds every
    range the laws give from below; ``measured_offsets`` makes Cases 7/8 quantize the measured
    ``x(t_k) - x^{e*}_k`` instead of the model-propagated offset (which is exact only when the
    plant is the model and the measurement is exact).

    Its range law is the class attribute ``range_law`` (:func:`s1_encoder_range`), an
    ``@law`` function ``(case, ack, E, N, gamma, gamma1, gamma2, centre_norm, gamma3)``: a
    subclass on the S1 template (docs/plugins.md) may declare its own, which every engine calls
    (the compiled one compiled, :mod:`swq_gym.engines.law_slots`).
    """

    range_floor = 0.0
    measured_offsets = False
    #: Lemma 1 (equ_Eke): the range law every engine calls
    range_law: Any = staticmethod(s1_encoder_range)

    def __init__(self, system: SwitchedSystem, consts: S1Constants, E0: float,
                 corollary: bool = False) -> None:
        self.system, self.c, self.N, self.corollary = system, consts, consts.N, corollary
        n = system.n_x
        self.range = float(E0)
        self.centre = np.zeros(n)  # x^{e*}_0 = 0: Assumption (initial): ||x(0)|| <= E_0
        self.centre_is_predictor = False  # at k = 0 the centre is the origin, not a prediction
        self.predictor = np.zeros(n)  # replica of xhat(t_k^-) (controller starts at xhat = 0)
        self.controller_mode = 0  # what the encoder knows of sigma-hat (ACK-based)
        self.sync_prev = True  # SY_{t_k}
        self.aux: FloatArray | None = None  # z-tilde of Cases 7/8 (Lemma 1 proof, equ_pre_error2)
        self.last_digits: np.ndarray | None = None
        # x(t_k) - x^{e*}_k. With the centre at the predictor it is e(t_k^-) (equ_lem1_1); in
        # Cases 7/8 it follows z - z-tilde: x - x-tilde evolves by e^{A_p tau_s} (Lemma 1 proof,
        # Cases 7-8), which keeps it exact however small E^e is next to ||x||.
        self.last_offset: FloatArray = np.zeros(system.n_x)
        self.offset: FloatArray | None = None
        self.Ad_open = tuple(expm(mode.A * system.tau_s) for mode in system.modes)
        #: the tables apply_map reads: e^{calA_pq tau_s} at p m + q, e^{A_p tau_s} at p
        self.cal_maps = cal_maps(consts)
        self.open_maps = np.array(self.Ad_open)
        self.last_delivered = False
        self.last_case = 0
        self.premise_ok = True
        self.last_switch_period = -1

    # --- at t_k ---------------------------------------------------------------------------
    def encode(self, k: int, x: FloatArray, e: FloatArray, mode: int,
               last_switch_period: int) -> tuple[Packet, bool]:
        """Quantize ``x(t_k) - x^{e*}_k`` (equ_bound). With the centre at the predictor the
        offset is the predictor error ``e(t_k^-)`` (equ_lem1_1), read without cancellation."""
        if self.centre_is_predictor:
            offset = e
        elif self.aux is not None and not self.measured_offsets:
            assert self.offset is not None
            offset = self.offset
        else:
            offset = x - self.centre
        self.last_offset = offset
        enc = encode(offset, self.range, self.N)
        self.last_digits = enc.digits
        self.last_switch_period = last_switch_period
        return Packet(k, enc.label, mode, {"last_switch_period": last_switch_period}), \
            enc.saturated

    def acknowledge(self, delivered: bool, mode: int) -> None:
        """Network i: the ACK tells the encoder whether the packet arrived; it then knows the
        controller's reset ``xhat(t_k^+) = c_k`` and mode ``sigma-hat = sigma(t_k)``."""
        self.last_delivered = delivered
        if delivered:
            assert self.last_digits is not None
            self.predictor = reset_predictor(
                self.centre, decode_offset(self.last_digits, self.range, self.N))
            self.controller_mode = mode

    # --- after the period -----------------------------------------------------------------
    def advance(self, facts: PeriodFacts) -> None:
        """Compute ``E^e_{k+1}`` (equ_Eke) and ``x^{e*}_{k+1}`` (equ_xke) by the period's case."""
        q = self.controller_mode
        p_start, p_end = facts.mode_start, facts.mode_end
        n_inside = len(facts.switch_offsets)
        if self.corollary and n_inside:
            raise ScheduleError(
                f"S1-cor (Corollary 1) needs switches at sampling instants; period {facts.k} "
                f"has a switch {facts.switch_offsets[0]:.6g} s after t_k"
            )
        sync_next = synchronous(n_inside, p_start, q)
        ack = self.last_delivered
        case = s1_encoder_case(sync_next, ack, self.sync_prev, self.corollary)
        self.premise_ok = self.premise_ok and bool(s1_encoder_premise(
            case, ack, n_inside, facts.switched_at_start, self.aux is not None, self.corollary))
        xhat_next = self.c.Phi_cl[q] @ self.predictor  # predictor at t_{k+1}^-, mode q
        c = self.c
        new_E = range_law_of(self)(case, ack, self.range, self.N, c.Gamma[p_start],
                                   c.Gamma1[p_end, q], c.Gamma2[p_end, q],
                                   inf_norm(self.centre), c.Gamma3[p_start, q])
        if centre_is_predictor(case):  # Cases 1-6: the centre is the predictor
            new_centre, on_pred, self.aux = xhat_next, True, None
        else:
            # Cases 7-8 (Corollary 1: also the first period after a switch at t_k with the
            # packet lost): centre = [I 0] z-tilde(t_{k+1}).
            n, m = self.system.n_x, self.system.n_modes
            had = self.aux is not None
            aux = self.aux.copy() if self.aux is not None else np.empty(2 * n)
            encoder_z_tilde(self.cal_maps, p_start * m + q, had, aux, self.predictor,
                            np.empty(2 * n))
            self.aux = aux
            self.offset = np.empty(n)  # x - x-tilde evolves by e^{A_p tau_s}
            apply_map(self.open_maps, p_start, self.last_offset, self.offset, True)
            new_centre, on_pred = self.aux[:n].copy(), False
        self.last_case = case
        self.range = floored(float(new_E), self.range_floor)
        self.centre = new_centre
        self.centre_is_predictor = on_pred
        self.predictor = xhat_next
        self.sync_prev = sync_next


def cal_maps(consts: S1Constants) -> FloatArray:
    """``e^{calA_pq tau_s}`` stacked at ``p m + q`` (the table of :func:`encoder_z_tilde` and
    :func:`case8_rebuild`)."""
    return np.array([M for row in consts.Phi_cal for M in row])


def decode_offset(digits: np.ndarray, E: float, N: int) -> FloatArray:
    """The box-centre offset the decoder will produce for these digits (the encoder's copy)."""
    return decode_digits(digits, E, N)


class S1Decoder:
    """Lemma 2's decoder: range ``E^d`` (``range``) and centre ``x^{d*}`` (``centre``).

    It knows whether a packet arrived, its content, and its own history. It updates lazily: at
    ``t_{k+1}`` it learns from packet ``k+1`` (mode and last switch period) which case period
    ``k`` was, and only then applies the law of that case. When packet ``k+1`` is lost it cannot
    know whether a switch happened, so it applies the law of the synchronous case it can observe
    (Case 1 or 2); its range during an attack is not used for decoding, and the Case 6/8 laws
    rebuild it from history at the next delivery (docs/paper-mapping.md, Cases 4, 5, 7).
    ``range_floor`` (robustness, not in the paper) floors every range as the encoder does, also
    at each step of a Case 8 rebuild, so the two sides stay in sync.

    Its range law is ``range_law`` (:func:`s1_decoder_range`, ``(case, ack, E, N, gamma,
    gamma1, gamma2, centre_norm, rebuilt)``), as the encoder's.
    """

    HISTORY = 4096
    range_floor = 0.0
    #: Lemma 2 (equ_Ekd): the range law every engine calls
    range_law: Any = staticmethod(s1_decoder_range)

    def __init__(self, system: SwitchedSystem, consts: S1Constants, E0: float,
                 corollary: bool = False, decoder_centre: str = "consistent",
                 cor_n: str = "consistent") -> None:
        self.system, self.c, self.N, self.corollary = system, consts, consts.N, corollary
        self.decoder_centre = check_choice("decoder_centre", decoder_centre,
                                            ("consistent", "as-printed"))
        self.cor_n = check_choice("cor_n", cor_n, ("consistent", "as-printed"))
        n = system.n_x
        self.range = float(E0)
        self.centre = np.zeros(n)
        self.centre_is_predictor = False
        self.predictor = np.zeros(n)  # xhat(t_k^-): the controller's predictor at t_k
        self.controller_mode = 0
        self.k = 0
        self.last_delivery = -1  # index of the last delivered packet
        self.delivered_prev = False  # ACK_{t_{k-1}} as the decoder sees it
        # history at each t_j: (E^d_j, x^{d*}_j, xhat(t_j^-))
        self.hist_range: dict[int, float] = {0: self.range}
        self.hist_centre: dict[int, FloatArray] = {0: self.centre.copy()}
        self.hist_pred: dict[int, FloatArray] = {0: self.predictor.copy()}
        self.last_case = 0
        self.cal_maps = cal_maps(consts)  # e^{calA_ab tau_s} at a m + b

    def _remember(self) -> None:
        k = self.k
        self.hist_range[k] = self.range
        self.hist_centre[k] = self.centre
        self.hist_pred[k] = self.predictor
        old = k - self.HISTORY
        for h in (self.hist_range, self.hist_centre, self.hist_pred):
            h.pop(old, None)

    def receive(self, k: int, packet: Packet | None) -> Decoded | None:
        """Advance from ``t_{k-1}`` to ``t_k`` (lazily, knowing whether packet ``k`` arrived),
        then decode packet ``k`` if it did."""
        if k != self.k + 1 and not (k == 0 and self.k == 0):
            raise RuntimeError(f"decoder got packet {k} after {self.k}")
        if k > 0:
            self._advance(packet)
        if packet is None:
            self.delivered_prev = False
            return None
        offset = decode(packet.label, self.range, self.N, self.system.n_x)
        c = reset_predictor(self.centre, offset)
        out = Decoded(c, packet.mode, offset)
        self.predictor = c  # xhat(t_k^+) = c_k (equ_pre_state)
        self.controller_mode = packet.mode
        self.last_delivery = k
        self.delivered_prev = True
        return out

    def _advance(self, packet: Packet | None) -> None:
        k_prev = self.k  # we go from t_{k_prev} to t_{k_prev+1}
        k = k_prev + 1
        q = self.controller_mode
        c = self.c
        xhat_next = c.Phi_cl[q] @ self.predictor
        ack = self.delivered_prev
        # A switch the decoder has not heard of, in some period ks <= k-1 (a switch exactly
        # at t_k with packet k delivered leaves period k-1 synchronous), is revealed by packet k
        if packet is None:
            mode, ks = q, -1
        else:
            mode, ks = packet.mode, int(packet.extras.get("last_switch_period", -1))
        case, p = s1_decoder_case(ack, packet is not None, mode, q, ks, k_prev, self.corollary)
        rebuilt, centre8 = 0.0, xhat_next
        if case == 8:
            rebuilt, centre8 = self._case8(k_prev, p, q, ks)
        new_E = range_law_of(self)(case, ack, self.range, self.N, c.Gamma[q], c.Gamma1[p, q],
                                   c.Gamma2[p, q], inf_norm(self.centre), rebuilt)
        on_pred = bool(centre_is_predictor(case))
        new_centre = xhat_next if on_pred else centre8
        self.last_case = case
        self.k = k
        self.range = floored(float(new_E), self.range_floor)
        self.centre = new_centre
        self.centre_is_predictor = on_pred
        self.predictor = xhat_next
        self._remember()

    def _case8(self, k_prev: int, p: int, q: int, ks: int) -> tuple[float, FloatArray]:
        """The range and centre of Lemma 2's Case 8 (Corollary 1's decoder Case 8 for S1-cor),
        rebuilt from the history: :func:`case8_start_range` at the switch's period, then
        :func:`case8_rebuild` (``n`` of :func:`case8_periods`; floored at each step like the
        encoder), the centre ``[I 0] e^{calA_ab tau_s}^n [I; I] xhat(t_j)`` (equ_xkd,
        :func:`centre_modes`)."""
        corollary, fl = self.corollary, self.range_floor
        n, j = case8_periods(k_prev, ks, corollary, self.cor_n == "consistent")
        c = self.c
        nx = self.system.n_x
        E = floored(case8_start_range(self.hist_range[ks], inf_norm(self.hist_centre[ks]),
                                      c.Gamma1[p, q], c.Gamma2[p, q], corollary), fl)
        a, b = centre_modes(p, q, self.decoder_centre == "consistent")
        z = np.empty(2 * nx)
        stack_twice(self.hist_pred[j], z)
        E = case8_rebuild(E, c.Gamma3[p, q], n, fl, self.cal_maps, a * self.system.n_modes + b,
                          z, np.empty(2 * nx))
        return float(E), z[:nx].copy()
