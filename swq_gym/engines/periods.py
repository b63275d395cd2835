"""The compiled strategy periods: one Strategy 1 period row by row (:func:`s1_period`), one
Strategy 2 or 3 period (:func:`origin_period`), one Strategy 4-TT or 4-ET period
(:func:`s4_period`), the one dispatch to them by strategy (:func:`period_row`, which the env
steps and the compiled engine call: the period code is compiled once, not inlined into each),
the kernel tables each reads (:func:`s1_tables`, :func:`origin_tables`, :func:`s4_tables`) and
the compiled engine's step over them (:func:`engine_step`). The laws are
the strategy modules' and the quantizer's, compiled (``@law``,
:func:`~swq_gym.elementwise.compiled_forms`); a period keeps only the row layout
(:mod:`.layout`), the flows (:mod:`.kernel_flows`) and the order of the operations, which is
:class:`~swq_gym.engines.batch.BatchLoop`'s, line by line.

:func:`s1_period` is :meth:`swq_gym.engines.batch.BatchLoop._step_s1` for one row, written as
scalar loops that numba compiles (``cache=True``: compiled once per machine, then loaded from
``__pycache__``), calling the functions of ``strategies/s1.py`` and ``quantizer.py`` and citing
them:

* the encoder's quantization (equ_bound, ``quantizer.quantize``) of ``x - x^{e*}`` (or of the
  predictor error ``e`` when the centre is the predictor, or of the open-loop auxiliary offset of
  Cases 7-8);
* the decoder's lazy update to ``t_k`` (Lemma 2, (equ_Ekd)): Cases 1-2 ``Gamma E`` or
  ``Gamma E / N``, Case 3 ``Gamma^1 E + Gamma^2 ||x^{d*}||``, Case 8 rebuilt from the decoder's
  ring history (``s1.case8_rebuild``: ``Gamma^3``-powers and ``Phi-tilde`` steps; Corollary 1's
  variant for S1-cor);
* the controller reset ``e = x - c_k`` at delivered instants (``s1.reset_predictor``), the ACK
  (Network i);
* the plant and predictor over the period (:func:`~.kernel_flows._flow_period`);
* the encoder's update (Lemma 1, (equ_Eke), (equ_xke)): Cases 1-2, Cases 3-6 (equ_Eke3_asy),
  Cases 7-8 (``Gamma^3 E``, centre ``[I 0] z-tilde``: ``s1.encoder_z_tilde``).

The two range laws (the encoder's ``s1_encoder_range``, the decoder's ``s1_decoder_range``, or
a plug-in's on the S1 template) are called through their slots (:mod:`.law_slots`), as the
origin family's are.

The constants are the scalar core's (``strategies.build``), handed over as tables. Numerics: the
products are plain loops and the split flows a table times a Taylor series, so a row equals
:class:`~swq_gym.loop.ClosedLoop` (BLAS products, scipy's ``expm``) to rounding, not bit for
bit; every row of a batch runs the same code, so a row's result never depends on the batch
around it (tests/test_fused.py).

:func:`origin_period` is :meth:`~swq_gym.engines.batch.BatchLoop._step_origin` for one row: the
case functions of ``strategies/origin.py`` (and S2's lost run, ``strategies/s2.py``) compiled,
the strategy's own range laws called through their slots (:mod:`.law_slots`: S2's, S3's or a
plug-in's ``range_law``, compiled by numba), the Case 8
rebuild ``origin.case8_range`` from the ring of the decoder's ranges (tests/test_fused_origin.py).
:func:`s4_period` is :meth:`~swq_gym.engines.batch.BatchLoop._step_s4` for one row: the range laws
of ``strategies/s4.py`` through their slots (:mod:`.law_slots`, as the origin family's; the
ET replay compiled, calling the decoder's slots), S3's passive flows,
S4-ET's rings in ``HIST`` (tests/test_fused_s4.py)."""


from __future__ import annotations

from typing import Any

import numpy as np
from numba.extending import overload

from .._numba_cache import kernel
from .._types import FloatArray
from ..elementwise import apply_map, compiled_forms, stack_twice
from ..quantizer import FLOOR_STOP, box_centre, quantize, saturated
from ..strategies.origin import (  # the S2/S3 case laws, written once; compiled into origin_period
    case8_range,
    decoder_acks,
    decoder_case,
    encoder_case,
    encoder_premise,
    first_lost,
    fresh_after,
    synchronous,
)
from ..strategies.s1 import (  # the S1 laws, written once; compiled into s1_period
    case8_periods,
    case8_rebuild,
    case8_start_range,
    centre_is_predictor,
    centre_modes,
    controller_error,
    encoder_z_tilde,
    reset_predictor,
    s1_decoder_case,
    s1_encoder_case,
    s1_encoder_premise,
)
from ..strategies.s2 import lost_run, run_premise
from ..strategies.s4 import (  # the ET replay, written once; compiled into s4_period
    et_replay,
    s4_law_call,
)
from .kernel_flows import (
    _flow_period,
    _inf2,
    _matvec,
    _same,
    flow_tables,
)
from .layout import (
    A_OPEN_OFFSET,
    A_Z_TILDE,
    ACK,
    C_DEC_CENTRE,
    C_DEC_PRED,
    C_DEC_RANGE,
    C_E,
    C_ENC_CENTRE,
    C_ENC_PENDING,
    C_ENC_PRED,
    C_ENC_RANGE,
    C_SENT_RANGE,
    C_STOP_VALUE,
    C_X,
    CASE,
    CENTRE_IS_PRED,
    CTRL_MODE,
    DEC_ACK_BEFORE,
    DEC_ACK_NOW,
    DEC_ACK_PREV,
    DEC_FRESH,
    DEC_LAST_DELIVERY,
    DEC_LAST_SWITCH,
    DEC_Q,
    DELIVERED,
    ENC_ACK_NOW,
    ENC_ACK_PREV,
    ENC_FRESH,
    ENC_LOST_RUN,
    ENC_PENDING_SET,
    ENC_Q,
    ENC_ZOOM_AT,
    EXHAUST,
    FP_H,
    FP_N,
    FP_TAU,
    FP_THRESHOLD,
    G_CASE8_FIRST,
    G_CASE8_STEP,
    G_DEC,
    G_ENC,
    G_S4_E0,
    G_S4_FLOOR,
    G_S4_N_MAX,
    G_S4_N_MIN,
    G_S4_PHI,
    G_S4_TAU_D,
    G_S4_VARPHI,
    H_DEC_RANGE,
    H_ENC_RANGE,
    H_SWITCH,
    HAS_AUX,
    HIST_CENTRE,
    HIST_PRED,
    HIST_RANGE,
    I_KIND,
    I_N_MAX,
    IP_COR_CONSISTENT,
    IP_COROLLARY,
    IP_DEC_CONSISTENT,
    IP_DEGREE,
    IP_H,
    IP_L,
    IP_M,
    IP_N,
    KIND_S1,
    KIND_S2,
    KIND_S4_ET,
    KIND_S4_TT,
    LAST_SWITCH_PERIOD,
    N_FP_PERIOD,
    N_IP_PERIOD,
    N_ORIGIN_ROWS,
    N_S4_CONSTANTS,
    PERIOD,
    PREMISE,
    SAT,
    SLOT_DEC,
    SLOT_DELIVERED,
    SLOT_ET_CASE,
    SLOT_ET_QUIET,
    SLOT_ET_RANGE,
    SLOT_ET_ZOOM,
    SLOT_ET_ZOOMED,
    SLOT_LOST,
    SLOT_S1_ENC,
    SLOT_TT_CASE,
    SLOT_TT_RANGE,
    STOP,
    STOP_DIVERGED,
    STOP_HISTORY,
    STOP_K,
    STOP_NONE,
    STOP_OVERFLOW,
    STOP_UNDERFLOW,
    SYNC_PREV,
    UNIFORM,
    S4Law,
    S4Row,
    column,
)
from .slot_call import call_slot

compiled_forms()  # the laws above become callable from the kernels (before any compile)

def s1_tables(loop: Any) -> tuple[FloatArray, FloatArray, FloatArray, np.ndarray, FloatArray,
                                  FloatArray]:
    """The constants of an S1 / S1-cor :class:`~swq_gym.engines.batch.BatchLoop` as kernel tables:
    ``mats`` (P, 2n, 2n) zero-padded transposed matrices (``Phi_cl[q]``, ``Phi-tilde[p, q]``,
    ``Ad_open[p]``, the period maps ``[p, q]``), ``gam`` (4, m, m)
    (``Gamma`` in ``[0, p, 0]``, ``Gamma^1``, ``Gamma^2``, ``Gamma^3``), ``fpar`` (N, tau_s,
    divergence threshold, h), ``ipar`` (n, m, H, corollary, decoder centre consistent, Corollary
    1 count consistent, L, Taylor degree), and the split-flow tables ``GT`` (the generators
    ``G[p, q]`` of ``[x; e]``) and ``FT`` (:func:`flow_tables`)."""
    n, m = loop.n, loop.m
    S = 2 * n
    blocks = [loop.T_cl.T, loop.T_cal.T, loop.T_open.T, loop.T_flow.T]
    P = sum(len(b) for b in blocks)
    mats = np.zeros((P, S, S))
    j = 0
    for blk in blocks:
        for M in blk:
            mats[j, : M.shape[1], : M.shape[0]] = M.T  # transposed: see _matvec
            j += 1
    c = loop.c
    gam = np.zeros((4, m, m))
    gam[0, :, 0] = c.Gamma
    gam[1], gam[2], gam[3] = c.Gamma1, c.Gamma2, c.Gamma3
    GT = np.ascontiguousarray(loop.G_active, dtype=np.float64)
    FT, h, deg = flow_tables(GT, loop.tau)
    fpar, ipar = _period_parameters(loop, FT, h, deg)
    ipar[IP_COROLLARY] = int(loop.corollary)
    ipar[IP_DEC_CONSISTENT] = int(loop.dec_centre_mode == "consistent")
    ipar[IP_COR_CONSISTENT] = int(loop.cor_n == "consistent")
    return mats, gam, fpar, ipar, GT, FT


def _period_parameters(loop: Any, FT: FloatArray, h: float,
                       deg: int) -> tuple[FloatArray, np.ndarray]:
    """The period's ``fpar`` (:data:`FP_N`, ...) and ``ipar`` (:data:`IP_N`, ...) of a
    :class:`~swq_gym.engines.batch.BatchLoop` (S1's three flags zero)."""
    fpar = np.zeros(N_FP_PERIOD)
    fpar[FP_N], fpar[FP_TAU], fpar[FP_THRESHOLD], fpar[FP_H] = \
        float(loop.N), loop.tau, float(loop.divergence_threshold), h
    ipar = np.zeros(N_IP_PERIOD, dtype=np.int64)
    ipar[IP_N], ipar[IP_M], ipar[IP_H] = loop.n, loop.m, loop.H
    ipar[IP_L], ipar[IP_DEGREE] = FT.shape[2] - 1, deg
    return fpar, ipar


@kernel(inline=True)
def _quantize(i: int, F: FloatArray, I: np.ndarray, S: FloatArray,  # noqa: E741
              eE: float, N: float, n: int, cSent: int) -> None:  # pragma: no cover - compiled
    """The encoder's packet at ``t_k``: the digits of the offset ``S[0]`` with range ``eE``
    into ``S[2]`` by the law :func:`swq_gym.quantizer.quantize` (equ_bound), compiled, the
    saturation flag (:func:`~swq_gym.quantizer.saturated`) and the range sent."""
    F[i, cSent] = eE
    I[i, SAT] = 1 if saturated(_inf2(S, 0, 0, n), eE) else 0
    for j in range(n):
        S[2, j] = quantize(S[0, j], eE, N)


@kernel(inline=True)
def _encode_state(i: int, F: FloatArray, I: np.ndarray, S: FloatArray,  # noqa: E741
                  eE: float, N: float, n: int, lost: bool) -> bool:  # pragma: no cover
    """The origin-centred encoder at ``t_k`` (S2-S4, ``x^{e*} = 0``): the offset is ``x(t_k)``
    itself, into ``S[0]``, quantized (:func:`_quantize`); records whether packet ``k`` is
    delivered and returns it."""
    cx = column(n, C_X)
    for j in range(n):
        S[0, j] = F[i, cx + j]
    _quantize(i, F, I, S, eE, N, n, column(n, C_SENT_RANGE))
    delivered = not lost
    I[i, DELIVERED] = 1 if delivered else 0
    return delivered


@kernel(inline=True)
def _stop_rules(i: int, F: FloatArray, I: np.ndarray, n: int,  # noqa: E741
                new_E: float, thr: float, k: int,
                cStopv: int) -> float:  # pragma: no cover - compiled
    """The stop rules of :meth:`swq_gym.loop.ClosedLoop.step` at ``t_{k+1}`` (divergence,
    range overflow, range underflow of the encoder's new range), unless the row has stopped
    already; returns ``||x(t_{k+1})||_inf``."""
    xn = _inf2(F, i, column(n, C_X), n)
    if I[i, STOP] == STOP_NONE:
        if not xn <= thr:
            I[i, STOP] = STOP_DIVERGED
            F[i, cStopv] = xn
        elif not new_E <= 1e300:
            I[i, STOP] = STOP_OVERFLOW
            F[i, cStopv] = new_E
        elif new_E < 1e-290:
            I[i, STOP] = STOP_UNDERFLOW
            F[i, cStopv] = new_E
        if I[i, STOP] != STOP_NONE:
            I[i, STOP_K] = k + 1
    return xn


@kernel(inline=True)
def _call_s1_law(laws: np.ndarray, j: int, case: int, ack: bool, E: float, N: float, gamma: float,
                 gamma1: float, gamma2: float, centre_norm: float,
                 last: float) -> float:  # pragma: no cover - compiled
    """S1's law slot ``j`` (:func:`~.law_slots.s1_slots`: ``SLOT_S1_ENC`` the encoder's range
    law, ``SLOT_DEC`` the decoder's), ``law(case, ack, E, N, gamma, gamma1, gamma2,
    centre_norm, last)``."""
    return call_slot(laws[j], case, 1 if ack else 0, 0, E, N, gamma, gamma1,  # type: ignore[call-arg]
                     gamma2, centre_norm, last, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@kernel(inline=True)
def s1_period(i: int, F: FloatArray, AUX: FloatArray, I: np.ndarray,  # noqa: E741
              HIST: FloatArray, lost: bool,
              mode: int, at: bool, nins: int, mode_end: int, EV_OFFSET: FloatArray,
              EV_MODE: np.ndarray, p: int, mats: FloatArray, gam: FloatArray, fpar: FloatArray,
              ipar: np.ndarray, GT: FloatArray, FT: FloatArray,
              S: FloatArray, laws: np.ndarray) -> float:  # pragma: no cover - compiled
    """Row ``i``: period ``[t_k, t_{k+1})`` with packet ``k`` jammed if ``lost``, plant mode
    ``mode`` = sigma(t_k), a switch exactly at ``t_k`` if ``at``, and ``nins`` switches strictly
    inside, at the offsets ``EV_OFFSET[i, p + s]`` to the modes ``EV_MODE[i, p + s]`` (the switch events
    of the fused engine), the last to ``mode_end``. ``S`` is scratch space, (N_SCRATCH, 2n). The order of
    the operations is ``BatchLoop._step_s1``'s, line by line; nothing is allocated. The range
    laws are the strategy's own, called through their slots (``laws``, :func:`_call_s1_law`:
    ``s1_encoder_range``, ``s1_decoder_range`` or a plug-in's). Returns
    ``||x(t_{k+1})||_inf``, which the stop rules use."""
    n, m, H = ipar[IP_N], ipar[IP_M], ipar[IP_H]
    n2 = 2 * n
    corollary = ipar[IP_COROLLARY] == 1
    dec_consistent, cor_consistent = ipar[IP_DEC_CONSISTENT] == 1, ipar[IP_COR_CONSISTENT] == 1
    N, thr = fpar[FP_N], fpar[FP_THRESHOLD]
    # table offsets in mats
    o_cl, o_cal, o_open = 0, m, m + m * m
    o_flow = 2 * m + m * m
    # the columns (FLOAT_LAYOUT, AUX_LAYOUT, HIST_LAYOUT)
    cx, ce = column(n, C_X), column(n, C_E)
    cEe, cCe = column(n, C_ENC_RANGE), column(n, C_ENC_CENTRE)
    cEd, cCd = column(n, C_DEC_RANGE), column(n, C_DEC_CENTRE)
    cPe, cPd = column(n, C_ENC_PRED), column(n, C_DEC_PRED)
    cSent, cStopv = column(n, C_SENT_RANGE), column(n, C_STOP_VALUE)
    cAux, cAoff = column(n, A_Z_TILDE), column(n, A_OPEN_OFFSET)
    hR, hC, hP = column(n, HIST_RANGE), column(n, HIST_CENTRE), column(n, HIST_PRED)
    k = I[i, PERIOD]
    if at:
        I[i, LAST_SWITCH_PERIOD] = k
    eE = F[i, cEe]
    for j in range(n):
        S[1, j] = F[i, cCe + j]
    # --- encoder at t_k (S1Encoder.encode): the offset to quantize
    if I[i, CENTRE_IS_PRED] == 1:
        for j in range(n):
            S[0, j] = F[i, ce + j]
    elif I[i, HAS_AUX] == 1:
        for j in range(n):
            S[0, j] = AUX[i, cAoff + j]
    else:
        for j in range(n):
            S[0, j] = F[i, cx + j] - S[1, j]
    _quantize(i, F, I, S, eE, N, n, cSent)
    delivered = not lost
    I[i, DELIVERED] = 1 if delivered else 0
    # --- decoder (S1Decoder.receive): lazy advance to t_k (Lemma 2, (equ_Ekd)), then decode
    E = F[i, cEd]
    dE = E
    dq = I[i, DEC_Q]
    if k > 0:
        # predictor step xhat^d = Phi_cl[q] xhat^d (kept in xh)
        _matvec(mats, o_cl + dq, n, F, i, cPd, S, 5, 0)
        for j in range(n):
            S[8, j] = S[5, j]  # the new decoder centre
        k_prev = k - 1
        ks = I[i, LAST_SWITCH_PERIOD]
        ack_prev = I[i, DEC_ACK_PREV] == 1
        case, pd = s1_decoder_case(ack_prev, delivered, mode, dq, ks, k_prev, corollary)
        rebuilt = 0.0
        if not centre_is_predictor(case):  # Case 8 (Corollary 1's for S1-cor), from HIST
            nn, start_slot = case8_periods(k_prev, ks, corollary, cor_consistent)
            if k_prev - ks >= H - 1:
                if I[i, STOP] == STOP_NONE:
                    I[i, STOP] = STOP_HISTORY
                    I[i, STOP_K] = k
                    I[i, EXHAUST] = k_prev - ks
            hs = ks % H
            Ev = case8_start_range(HIST[hs, i, hR], _inf2(HIST[hs], i, hC, n), gam[1, pd, dq],
                                   gam[2, pd, dq], corollary)
            stack_twice(HIST[start_slot % H, i, hP: hP + n], S[6, :n2])
            a, b = centre_modes(pd, dq, dec_consistent)
            rebuilt = case8_rebuild(Ev, gam[3, pd, dq], nn, 0.0, mats, o_cal + a * m + b,
                                    S[6, :n2], S[7, :n2])
            for j in range(n):
                S[8, j] = S[6, j]
        dE = _call_s1_law(laws, SLOT_DEC, case, ack_prev, E, N, gam[0, dq, 0], gam[1, pd, dq],
                          gam[2, pd, dq], _inf2(F, i, cCd, n), rebuilt)
        slot = k % H
        HIST[slot, i, hR] = dE
        for j in range(n):
            F[i, cCd + j] = S[8, j]  # x^{d*}_k
            HIST[slot, i, hC + j] = S[8, j]
            F[i, cPd + j] = S[5, j]  # the advanced predictor xhat^d
            HIST[slot, i, hP + j] = S[5, j]
    for j in range(n):  # the decoded offsets (equ_error_bound), decoder's and encoder's
        S[3, j] = box_centre(S[2, j], dE, N)
        S[4, j] = box_centre(S[2, j], eE, N)
    F[i, cEd] = dE
    # --- uniformity (equal ranges, centres bit for bit with NaN equal to NaN)
    uni = eE == dE
    for j in range(n):
        uni = uni and _same(S[1, j], F[i, cCd + j])
    I[i, UNIFORM] = 1 if uni else 0
    if delivered:
        for j in range(n):
            F[i, cPd + j] = reset_predictor(F[i, cCd + j], S[3, j])
        I[i, DEC_Q] = mode
    I[i, DEC_ACK_PREV] = 1 if delivered else 0
    # --- controller reset; ACK (S1Encoder.acknowledge)
    if delivered:
        I[i, CTRL_MODE] = mode
        for j in range(n):
            F[i, ce + j] = controller_error(S[0, j], S[1, j], F[i, cCd + j], S[3, j])
    ack = delivered
    I[i, ACK] = 1 if ack else 0
    if delivered:
        for j in range(n):
            F[i, cPe + j] = reset_predictor(S[1, j], S[4, j])
        I[i, ENC_Q] = mode
    # --- plant and predictor over the period (flows.py)
    _flow_period(i, F, S, I[i, CTRL_MODE], mode, nins, EV_OFFSET, EV_MODE, p, mats, o_flow,
                 fpar, ipar, GT, FT, True)
    # --- encoder update (S1Encoder.advance): (equ_Eke), (equ_xke)
    q = I[i, ENC_Q]
    sync_next = synchronous(nins, mode, q)
    case = s1_encoder_case(sync_next, ack, I[i, SYNC_PREV] == 1, corollary)
    if not s1_encoder_premise(case, ack, nins, at, I[i, HAS_AUX] == 1, corollary):
        I[i, PREMISE] = 0
    _matvec(mats, o_cl + q, n, F, i, cPe, S, 5, 0)  # xhat^e
    new_E = _call_s1_law(laws, SLOT_S1_ENC, case, ack, eE, N, gam[0, mode, 0],
                         gam[1, mode_end, q], gam[2, mode_end, q], _inf2(S, 1, 0, n),
                         gam[3, mode, q])
    has_aux = not centre_is_predictor(case)
    if has_aux:  # Cases 7-8: centre [I 0] z-tilde; x - x-tilde evolves by e^{A_p tau_s}
        encoder_z_tilde(mats, o_cal + mode * m + q, I[i, HAS_AUX] == 1,
                        AUX[i, cAux: cAux + n2], F[i, cPe: cPe + n], S[6, :n2])
        apply_map(mats, o_open + mode, S[0, :n], AUX[i, cAoff: cAoff + n], True)
    I[i, CASE] = case
    F[i, cEe] = new_E
    if has_aux:
        for j in range(n):
            F[i, cCe + j] = AUX[i, cAux + j]
    else:
        for j in range(n):
            F[i, cCe + j] = S[5, j]
    for j in range(n):
        F[i, cPe + j] = S[5, j]
    I[i, CENTRE_IS_PRED] = 0 if has_aux else 1
    I[i, HAS_AUX] = 1 if has_aux else 0
    I[i, SYNC_PREV] = 1 if sync_next else 0
    if nins > 0:
        I[i, LAST_SWITCH_PERIOD] = k
    I[i, PERIOD] = k + 1
    return _stop_rules(i, F, I, n, new_E, thr, k, cStopv)


def origin_tables(loop: Any) -> tuple[FloatArray, FloatArray, FloatArray, np.ndarray,
                                      FloatArray, FloatArray]:
    """The constants of an S2 / S3 :class:`~swq_gym.engines.batch.BatchLoop` as kernel tables, in the
    layout of :func:`s1_tables`: ``mats`` (m m + m, 2n, 2n) zero-padded transposed matrices
    (the period maps ``[p, q]``: active ``[x; e]``; passive ``[x; u]`` of mode ``p``, the same
    for every ``q``; then, S3, the gains ``K_q`` padded to (n, n)); ``gam`` (:data:`N_ORIGIN_ROWS`,
    m, m): the constants of the encoder's and the decoder's range laws for each mode pair
    (BatchLoop's ``enc_const``, ``dec_const``: ``law_constants(p, q)`` of the scalar
    objects; the laws themselves are compiled into slots, :mod:`.law_slots`) and the Case 8
    rebuild's factors (S2: ``Lambda^5_pq``, ``Lambda^6_pq`` of (equ_Ekd_origin); S3:
    ``Upsilon-hat_pq xi-tilde_p``, ``etahat_p`` of (equ_Ekd_zero), as ``BatchLoop._dec_law``);
    ``fpar`` (N, tau_s, divergence threshold, h); ``ipar`` (n, m, H, 0, 0, 0, L, Taylor
    degree); the split-flow tables ``GT`` (the generators, passive ones zero-padded to 2n) and
    ``FT``."""
    mats, GT, FT, fpar, ipar = _origin_flows(loop)
    m = loop.m
    gam = np.zeros((N_ORIGIN_ROWS, m, m))
    ke, kd = loop.enc_const.shape[2], loop.dec_const.shape[2]
    gam[G_ENC:G_ENC + ke] = np.moveaxis(loop.enc_const, 2, 0)
    gam[G_DEC:G_DEC + kd] = np.moveaxis(loop.dec_const, 2, 0)
    gam[G_CASE8_FIRST], gam[G_CASE8_STEP] = loop.case8_factors  # origin.case8_range's
    return mats, gam, fpar, ipar, GT, FT


def _origin_flows(loop: Any) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray,
                                      np.ndarray]:
    """The flow tables of an origin-centred :class:`~swq_gym.engines.batch.BatchLoop` (S2, S3, S4):
    ``mats`` (the period maps, then, passive, the gains ``K_q``), ``GT``, ``FT``, ``fpar``,
    ``ipar`` as :func:`origin_tables` describes them."""
    n, m, nu = loop.n, loop.m, loop.nu
    size = 2 * n
    if nu > n:
        raise ValueError(f"the fused passive loop keeps u in the e columns: n_u = {nu} > "
                         f"n = {n}")
    maps = loop.T_flow.T
    mats = np.zeros((m * m + m, size, size))
    G = np.zeros((m, m, size, size))
    for p in range(m):
        for q in range(m):
            M = maps[p * m + q] if loop.active else maps[p]
            mats[p * m + q, : M.shape[1], : M.shape[0]] = M.T  # transposed: see _matvec
            g = loop.G_active[p, q] if loop.active else loop.G_passive[p]
            G[p, q, : g.shape[0], : g.shape[1]] = g
    if not loop.active:
        for q in range(m):
            K = loop.T_K.T[q]  # (n_u, n)
            mats[m * m + q, :n, :nu] = K.T
    GT = np.ascontiguousarray(G)
    FT, h, deg = flow_tables(GT, loop.tau, "diagonal" if loop.active else "all")
    fpar, ipar = _period_parameters(loop, FT, h, deg)
    return mats, GT, FT, fpar, ipar


@kernel(inline=True)
def _call_law(laws: np.ndarray, j: int, case: int, first_sync: bool, first_lost: bool,
              E: float, gam: FloatArray, r: int, p: int,
              q: int) -> float:  # pragma: no cover - compiled
    """Law slot ``j`` (:mod:`.law_slots`; ``laws`` holds the slots' addresses) of period
    ``case`` at range ``E``, with the constants of the mode pair ``(p, q)`` from rows ``r,
    r + 1, ...`` of ``gam`` (:func:`origin_tables`)."""
    return call_slot(laws[j], case, 1 if first_sync else 0, 1 if first_lost else 0, E,  # type: ignore[call-arg]
                     gam[r, p, q], gam[r + 1, p, q], gam[r + 2, p, q], gam[r + 3, p, q],
                     gam[r + 4, p, q], gam[r + 5, p, q], gam[r + 6, p, q], gam[r + 7, p, q],
                     gam[r + 8, p, q], gam[r + 9, p, q], gam[r + 10, p, q], gam[r + 11, p, q])


@kernel(inline=True)
def origin_period(i: int, F: FloatArray, I: np.ndarray,  # noqa: E741
                  HIST: FloatArray, lost: bool, mode: int, at: bool, nins: int, mode_end: int,
                  EV_OFFSET: FloatArray, EV_MODE: np.ndarray, p: int, mats: FloatArray,
                  gam: FloatArray, fpar: FloatArray, ipar: np.ndarray, GT: FloatArray,
                  FT: FloatArray, S: FloatArray,
                  laws: np.ndarray) -> float:  # pragma: no cover - compiled
    """Row ``i``: one period of Strategy 2 (Lemma ``lemma4``: active, (equ_Eke_origin),
    (equ_Ekd_origin)) or Strategy 3 (Lemma ``lemma5``: passive ZOH, (equ_Eke_zero),
    (equ_Ekd_zero)), ``ipar[I_KIND]``; the arguments as :func:`s1_period`'s. The order of the
    operations is ``BatchLoop._step_origin``'s, line by line, and which case of Table
    ``Table:case`` the period was comes from the functions of ``strategies/origin.py``
    (:func:`~swq_gym.strategies.origin.decoder_case`, ``encoder_case``, ``first_lost``,
    ``fresh_after``, ...; S2's run of lost packets from ``strategies/s2.py``), compiled:

    * the encoder quantizes ``x(t_k)`` itself (``x^{e*} = 0``, (equ_bound));
    * the lazy decoder learns from packet ``k`` which case period ``k - 1`` was and applies its
      law: Cases 1, 2, 3, 6 by the decoder's range law (slot ``SLOT_DEC`` of ``laws``, :mod:`.law_slots`,
      on its constants of :func:`origin_tables`), Case 8
      rebuilt from the ring of its ranges (S2: ``Lambda^5 (Lambda^6)^n E_{k-n}``; S3:
      ``Upsilon-hat xi-tilde etahat^n E_{k-n}``); a rebuild reaching back ``H - 1`` periods
      stops the row, as BatchLoop's ring does;
    * the controller: S2 resets the predictor error ``e = x - c_k`` at a delivery; S3 holds
      ``u = K_q c_k`` (ZOH), ``u = 0`` when the packet is lost;
    * the ACK (Network i): a lost packet applies the pending lost-case range (the post-ACK
      correction of ``OriginEncoder.acknowledge``); S2 counts the lost run (``n_max``);
    * the plant over the period (:func:`_flow_period`);
    * the encoder's case and range for ``t_{k+1}`` (the value if packet ``k + 1`` is delivered,
      and the pending one if it is lost: slots ``SLOT_DELIVERED`` and ``SLOT_LOST``, the
      encoder's range law).
    Returns ``||x(t_{k+1})||_inf``."""
    n, m, H = ipar[IP_N], ipar[IP_M], ipar[IP_H]
    kind = ipar[I_KIND]
    N, thr = fpar[FP_N], fpar[FP_THRESHOLD]
    # the columns (FLOAT_LAYOUT): x, e (S3: u), the ranges, sent, stop value, pending
    ce = column(n, C_E)
    cEe, cEd = column(n, C_ENC_RANGE), column(n, C_DEC_RANGE)
    cStopv, cPend = column(n, C_STOP_VALUE), column(n, C_ENC_PENDING)
    k = I[i, PERIOD]
    if at:
        I[i, LAST_SWITCH_PERIOD] = k
    eE = F[i, cEe]
    # --- encoder at t_k: quantize x itself (OriginEncoder.encode)
    delivered = _encode_state(i, F, I, S, eE, N, n, lost)
    # --- decoder (OriginDecoder.receive / _advance)
    adv = k > 0
    q = I[i, DEC_Q]
    ack = I[i, DEC_ACK_NOW] == 1
    ks = I[i, LAST_SWITCH_PERIOD]
    k_prev = k - 1
    case, pd, nn = decoder_case(ack, delivered, mode, q, ks, k_prev)
    fl = first_lost(case, I[i, DEC_ACK_BEFORE] == 1, k_prev)
    E = F[i, cEd]
    if case == 8:  # rebuilt from the ring of the decoder's ranges (BatchLoop._dec_law)
        if nn >= H - 1:
            if I[i, STOP] == STOP_NONE:
                I[i, STOP] = STOP_HISTORY
                I[i, STOP_K] = k
                I[i, EXHAUST] = nn
        new_E = case8_range(HIST[ks % H, i, column(n, HIST_RANGE)], gam[G_CASE8_FIRST, pd, q],
                            gam[G_CASE8_STEP, pd, q], nn, 0.0)
    else:  # Cases 1, 2, 3, 6 (equ_Ekd_origin, equ_Ekd_zero)
        new_E = _call_law(laws, SLOT_DEC, case, I[i, DEC_FRESH] == 1, fl, E, gam, G_DEC, pd, q)
    dE = new_E if adv else E
    if adv:
        I[i, DEC_FRESH] = 1 if fresh_after(ack, case) else 0
        HIST[k % H, i, column(n, HIST_RANGE)] = dE
    before, now = decoder_acks(k, ack, delivered)
    I[i, DEC_ACK_BEFORE] = 1 if before else 0
    I[i, DEC_ACK_NOW] = 1 if now else 0
    F[i, cEd] = dE
    for j in range(n):  # the decoded offset c_k (the centre is the origin)
        S[3, j] = box_centre(S[2, j], dE, N)
    if delivered:
        I[i, DEC_Q] = mode
    # --- uniformity (both centres are the origin); controller
    I[i, UNIFORM] = 1 if eE == dE else 0
    if delivered:
        I[i, CTRL_MODE] = mode
    if kind == KIND_S2:  # the predictor error e = x - c_k at a delivery (centres: the origin)
        if delivered:
            for j in range(n):
                F[i, ce + j] = controller_error(S[0, j], 0.0, 0.0, S[3, j])
    elif delivered:  # S3: u = K_q c_k held (ZOH)
        _matvec(mats, m * m + I[i, CTRL_MODE], n, S, 3, 0, S, 4, 0)
        for j in range(n):
            F[i, ce + j] = S[4, j]
    else:  # S3: u = 0 while the packet is lost
        for j in range(n):
            F[i, ce + j] = 0.0
    # --- ACK (OriginEncoder.acknowledge, S2's run counter)
    if not delivered and I[i, ENC_PENDING_SET] == 1:
        eE = F[i, cPend]
    if delivered:
        I[i, ENC_Q] = mode
    I[i, ENC_ACK_PREV] = I[i, ENC_ACK_NOW]
    I[i, ENC_ACK_NOW] = 1 if delivered else 0
    if kind == KIND_S2:
        run = lost_run(I[i, ENC_LOST_RUN], delivered)
        I[i, ENC_LOST_RUN] = run
        if not run_premise(run, ipar[I_N_MAX]):
            I[i, PREMISE] = 0
    # --- plant over the period
    _flow_period(i, F, S, I[i, CTRL_MODE], mode, nins, EV_OFFSET, EV_MODE, p, mats, 0, fpar,
                 ipar, GT, FT, kind == KIND_S2)
    # --- encoder update (OriginEncoder.classify / advance)
    q = I[i, ENC_Q]
    sync_next = synchronous(nins, mode, q)
    case = encoder_case(sync_next, delivered, I[i, SYNC_PREV] == 1)
    if not encoder_premise(case, nins, at):
        I[i, PREMISE] = 0
    fl = first_lost(case, I[i, ENC_ACK_PREV] == 1, k)
    fs = I[i, ENC_FRESH] == 1
    if_del = _call_law(laws, SLOT_DELIVERED, case, fs, fl, eE, gam, G_ENC, mode_end, q)
    if_lost = _call_law(laws, SLOT_LOST, case, fs, fl, eE, gam, G_ENC, mode_end, q)
    I[i, SYNC_PREV] = 1 if sync_next else 0
    I[i, ENC_FRESH] = 1 if fresh_after(delivered, case) else 0
    I[i, CASE] = case
    F[i, cEe] = if_del
    F[i, cPend] = if_lost
    I[i, ENC_PENDING_SET] = 1 if if_lost != if_del else 0
    if nins > 0:
        I[i, LAST_SWITCH_PERIOD] = k
    I[i, PERIOD] = k + 1
    return _stop_rules(i, F, I, n, if_del, thr, k, cStopv)


def s4_tables(loop: Any) -> tuple[FloatArray, FloatArray, FloatArray, np.ndarray,
                                  FloatArray, FloatArray]:
    """The constants of an S4-TT / S4-ET :class:`~swq_gym.engines.batch.BatchLoop` as kernel tables, in
    the layout of :func:`origin_tables` (the passive flows of S3: ``[x; u]`` zero-padded, the
    gains ``K_q``); ``gam`` is (1, 1, :data:`N_S4_CONSTANTS`): the scalar encoder's constants
    (``strategies.s4.s4_constants``, Table table124), read by :func:`s4_period` into an
    :data:`S4Law`."""
    mats, GT, FT, fpar, ipar = _origin_flows(loop)
    c = loop.c
    gam = np.zeros((1, 1, N_S4_CONSTANTS))
    g = gam[0, 0]
    g[G_S4_VARPHI: G_S4_VARPHI + 5] = c.varphi
    g[G_S4_PHI], g[G_S4_TAU_D] = c.phi, c.tau_d
    g[G_S4_N_MIN], g[G_S4_N_MAX] = c.n_min, c.n_max
    g[G_S4_E0], g[G_S4_FLOOR] = loop.E0, loop.range_floor
    return mats, gam, fpar, ipar, GT, FT


@kernel(inline=True)
def _s4_law(gam: FloatArray) -> Any:  # pragma: no cover - compiled
    """The :data:`S4Law` of the tables of :func:`s4_tables`."""
    g = gam[0, 0]
    v = (g[G_S4_VARPHI], g[G_S4_VARPHI + 1], g[G_S4_VARPHI + 2], g[G_S4_VARPHI + 3],
         g[G_S4_VARPHI + 4])
    return S4Law(int(g[G_S4_N_MIN]), int(g[G_S4_N_MAX]), g[G_S4_TAU_D], v, g[G_S4_PHI])


@kernel(inline=True)
def _call_s4_slot(address: int, k: int, flag: bool, E: float, x: float, y: float,
                  g: FloatArray, floor: float) -> float:  # pragma: no cover - compiled
    """An S4 law slot (:mod:`.law_slots`, the ``"s4tt"`` and ``"s4et_*"`` forms): ``case =
    k``, ``flag_a = flag``, the range ``E`` and the row ``g`` of :func:`s4_tables` as the
    constants, with the law's own arguments ``x`` in entry 9 (the laws do not read
    :data:`G_S4_E0`) and ``y`` in entry 11, and ``floor`` in entry :data:`G_S4_FLOOR`."""
    return call_slot(address, k, 1 if flag else 0, 0, E, g[0], g[1], g[2], g[3],  # type: ignore[call-arg]
                     g[4], g[5], g[6], g[7], g[8], x, floor, y)


# _call_s4_slot hands the row of s4_tables on in order, x in place of E_0, the floor, then y
if (G_S4_E0, G_S4_FLOOR, N_S4_CONSTANTS) != (9, 10, 11):
    raise ImportError("periods._call_s4_slot: the S4 row (layout.G_S4_*) has moved; update it")


@overload(s4_law_call)
def _s4_law_call(fn: Any, E: Any, x: Any, c: Any, floor: Any) -> Any:
    """The compiled form of :func:`~swq_gym.strategies.s4.s4_law_call`, which
    :func:`~swq_gym.strategies.s4.et_replay` calls its laws by: ``fn`` is a slot's address and
    ``c`` an :data:`S4Row`, so the call is :func:`_call_s4_slot` (the quiet law reads ``x`` as
    its flag, the zoom law as ``E_back``)."""
    from numba import types

    if isinstance(x, types.Boolean):  # the quiet law's at_switch
        def flag(fn: Any, E: Any, x: Any, c: Any, floor: Any) -> Any:  # pragma: no cover - compiled
            return _call_s4_slot(fn, 0, x, E, 1.0 if x else 0.0, 0.0, c.table, floor)
        return flag

    def number(fn: Any, E: Any, x: Any, c: Any, floor: Any) -> Any:  # pragma: no cover - compiled
        return _call_s4_slot(fn, 0, x != 0, E, float(x), 0.0, c.table, floor)
    return number


@kernel
def _et_rebuild(i: int, HIST: FloatArray, I: np.ndarray, z: int, k: int,  # noqa: E741
                c: Any, H: int, E0: float, fl: float,
                laws: np.ndarray) -> float:  # pragma: no cover - compiled
    """``BatchLoop._et_rebuild`` for one row, ``et_decoder="replay"``: the law
    :func:`~swq_gym.strategies.s4.et_replay` itself (equ_Ekd_ack_et), compiled, on row ``i``
    of the decoder's ring of ranges (:data:`H_DEC_RANGE`) and switching instants
    (:data:`H_SWITCH`). A rebuild reaching back more than ``H - 1`` periods stops the row, as
    BatchLoop's does. Returns ``E^d_k``. A call (not inlined): rare. The decoder's laws are
    its slots (``SLOT_ET_ZOOM``, ``SLOT_ET_QUIET`` of ``laws``), the replay's ``c`` an
    :data:`S4Row` of ``c``'s ``n_max`` and the constants' row."""
    oldest = et_replay(HIST[:, :, H_DEC_RANGE], HIST[:, :, H_SWITCH], i, z, k, c, E0, fl,
                       laws[SLOT_ET_ZOOM], laws[SLOT_ET_QUIET])
    depth = k - oldest
    if depth > H - 1 and I[i, STOP] == STOP_NONE:
        I[i, STOP] = STOP_HISTORY
        I[i, STOP_K] = k
        I[i, EXHAUST] = depth
    return HIST[k % H, i, H_DEC_RANGE]


@kernel(inline=True)
def s4_period(i: int, F: FloatArray, I: np.ndarray,  # noqa: E741
              HIST: FloatArray, lost: bool, mode: int, at: bool, nins: int,
              EV_OFFSET: FloatArray, EV_MODE: np.ndarray, p: int, mats: FloatArray,
              gam: FloatArray, fpar: FloatArray, ipar: np.ndarray, GT: FloatArray,
              FT: FloatArray, S: FloatArray,
              laws: np.ndarray) -> float:  # pragma: no cover - compiled
    """Row ``i``: one period of Strategy 4-TT (Theorem ``thm_time``, (equ_Eke_ack)) or 4-ET
    (Theorem ``thm1_ET``, (equ_Eke_ack_et), (equ_Ekd_ack_et)), ``ipar[I_KIND]``; the arguments
    as :func:`origin_period`'s. The order of the operations is ``BatchLoop._step_s4``'s (and
    ``_et_receive``'s, ``_et_rebuild``'s), line by line, calling the range laws
    through their slots (:mod:`.law_slots`; the constants the row of :func:`s4_tables`):

    * the encoder quantizes ``x(t_k)`` itself (``x^{e*} = 0``, (equ_bound)); S4-ET's packet
      carries ``Flag`` (a zoom-out happened: ``ENC_ZOOM_AT >= 0``) and ``n_z``;
    * the decoder: S4-TT runs the clock's law of period ``k - 1`` (its ``range_law``,
      :func:`~swq_gym.strategies.s4.tt_range` or a plug-in's, through its slot,
      :func:`_call_s4_slot`: the virtual DoS's Scenarios 1-4 and the virtual
      switching's ``varphi_5`` jumps); S4-ET notes ``t_k``'s switch in its ring, applies the
      no-trigger law of period ``k - 1`` (its ``range_law``,
      :func:`~swq_gym.strategies.s4.et_quiet_range`, through its slot) and, for a packet
      reporting a zoom-out it has not heard of, the replay (:func:`_et_rebuild`, with its
      ``zoom_law`` and ``range_law``);
    * the passive controller holds ``u = K_q c_k`` (ZOH), ``u = 0`` when the packet is lost;
    * the plant over the period (:func:`_flow_period`, S3's passive flows); a switch inside
      the period breaks the premise (Assumption "Switching instants constraint");
    * the encoder's range for ``t_{k+1}``: its ``range_law`` through its slots
      (:func:`~swq_gym.strategies.s4.tt_range`, or
      :func:`~swq_gym.strategies.s4.et_encoder_range` with ``E_{k-n_max}`` from its ring, the
      zoom-out when ``||x(t_{k+1})|| > varphi^2 E_k``).
    Returns ``||x(t_{k+1})||_inf``."""
    n, m, H = ipar[IP_N], ipar[IP_M], ipar[IP_H]
    et = ipar[I_KIND] == KIND_S4_ET
    N, tau, thr = fpar[FP_N], fpar[FP_TAU], fpar[FP_THRESHOLD]
    c = _s4_law(gam)
    E0, fl = gam[0, 0, G_S4_E0], gam[0, 0, G_S4_FLOOR]
    cx, ce = column(n, C_X), column(n, C_E)
    cEe, cEd = column(n, C_ENC_RANGE), column(n, C_DEC_RANGE)
    cStopv = column(n, C_STOP_VALUE)
    k = I[i, PERIOD]
    eE = F[i, cEe]
    # --- encoder at t_k: quantize x itself (S4*Encoder.encode)
    delivered = _encode_state(i, F, I, S, eE, N, n, lost)
    # --- decoder (S4TTDecoder.receive / S4ETDecoder.observe_mode, .receive)
    E = F[i, cEd]
    if et:  # BatchLoop._et_receive
        slot = k % H
        HIST[slot, i, H_SWITCH] = 1.0 if (at or k == 0) else 0.0
        if at:
            I[i, DEC_LAST_SWITCH] = k
        dE = E
        if k > 0:
            dE = _call_s4_slot(laws[SLOT_ET_QUIET], 0, HIST[(k - 1) % H, i, H_SWITCH] == 1.0, E,
                               0.0, 0.0, gam[0, 0], fl)
            HIST[slot, i, H_DEC_RANGE] = dE
        z = I[i, ENC_ZOOM_AT]  # k - n_z
        if delivered and z >= 0 and z > I[i, DEC_LAST_DELIVERY]:
            dE = _et_rebuild(i, HIST, I, z, k, S4Row(c.n_max, gam[0, 0]), H, E0, fl, laws)
        if delivered:
            I[i, DEC_LAST_DELIVERY] = k
    elif k > 0:  # the clock's law of period k - 1 (thm_time): the decoder's range_law
        dE = _call_s4_slot(laws[SLOT_DEC], k - 1, False, E, 0.0, tau, gam[0, 0], fl)
    else:
        dE = E
    F[i, cEd] = dE
    for j in range(n):  # the decoded offset c_k (the centre is the origin)
        S[3, j] = box_centre(S[2, j], dE, N)
    # --- uniformity (both centres are the origin); passive controller u = K c_k or 0
    I[i, UNIFORM] = 1 if eE == dE else 0
    if delivered:
        I[i, CTRL_MODE] = mode
        _matvec(mats, m * m + mode, n, S, 3, 0, S, 4, 0)
        for j in range(n):
            F[i, ce + j] = S[4, j]
    else:
        for j in range(n):
            F[i, ce + j] = 0.0
    # --- plant over the period (the held input is not written back)
    _flow_period(i, F, S, I[i, CTRL_MODE], mode, nins, EV_OFFSET, EV_MODE, p, mats, 0, fpar,
                 ipar, GT, FT, False)
    if nins > 0:  # Assumption "Switching instants constraint"
        I[i, PREMISE] = 0
    # --- encoder update at t_{k+1} (S4TTEncoder.advance / S4ETEncoder.advance)
    if et:
        back = k - c.n_max  # E_{k-n_max}; before the start: E_0
        E_back = HIST[back % H, i, H_ENC_RANGE] if back >= 0 else E0
        xn, first = _inf2(F, i, cx, n), k == 0 or at  # the encoder's range_law, 3 slots
        g = gam[0, 0]
        new = _call_s4_slot(laws[SLOT_ET_RANGE], 0, first, eE, E_back, xn, g, fl)
        case = int(_call_s4_slot(laws[SLOT_ET_CASE], 0, first, eE, E_back, xn, g, fl))
        zoomed = _call_s4_slot(laws[SLOT_ET_ZOOMED], 0, first, eE, E_back, xn, g, fl) != 0.0
        if zoomed:
            I[i, ENC_ZOOM_AT] = k + 1
        HIST[(k + 1) % H, i, H_ENC_RANGE] = new
    else:  # the encoder's range_law: the range and the Scenario
        new = _call_s4_slot(laws[SLOT_TT_RANGE], k, False, eE, 0.0, tau, gam[0, 0], fl)
        case = int(_call_s4_slot(laws[SLOT_TT_CASE], k, False, eE, 0.0, tau, gam[0, 0], fl))
    F[i, cEe] = new
    I[i, CASE] = case
    I[i, PERIOD] = k + 1
    return _stop_rules(i, F, I, n, new, thr, k, cStopv)


@kernel
def period_row(i: int, F: FloatArray, AUX: FloatArray, I: np.ndarray,  # noqa: E741
               HIST: FloatArray, lost: bool, mode: int, at: bool, nins: int, mode_end: int,
               EV_OFFSET: FloatArray, EV_MODE: np.ndarray, p: int, mats: FloatArray,
               gam: FloatArray, fpar: FloatArray, ipar: np.ndarray, GT: FloatArray,
               FT: FloatArray, S: FloatArray,
               laws: np.ndarray) -> float:  # pragma: no cover - compiled
    """Row ``i``'s period by its strategy's period code (``ipar[I_KIND]``): :func:`s1_period`,
    :func:`origin_period` or :func:`s4_period`. Written once for the env steps and the compiled
    engine, and compiled once (not inlined: each caller calls this one function)."""
    kind = ipar[I_KIND]
    if kind == KIND_S1:
        return s1_period(i, F, AUX, I, HIST, lost, mode, at, nins, mode_end, EV_OFFSET,
                         EV_MODE, p, mats, gam, fpar, ipar, GT, FT, S, laws)
    if kind >= KIND_S4_TT:
        return s4_period(i, F, I, HIST, lost, mode, at, nins, EV_OFFSET, EV_MODE, p, mats,
                         gam, fpar, ipar, GT, FT, S, laws)
    return origin_period(i, F, I, HIST, lost, mode, at, nins, mode_end, EV_OFFSET, EV_MODE, p,
                         mats, gam, fpar, ipar, GT, FT, S, laws)


def stop_message(code: int, k1: int, value: float, threshold: float, periods: int,
                 H: int, what: str = "a Case 8 rebuild") -> str:
    """The stop reason of a row, worded as :class:`~swq_gym.engines.batch.BatchLoop`'s."""
    if code == STOP_DIVERGED:
        return f"diverged: ||x(t_{k1})|| = {value:.3g} > {threshold:g}"
    if code == STOP_OVERFLOW:
        return f"quantizer range overflow at t_{k1}: E = {value:.3g}"
    if code == STOP_UNDERFLOW:
        return f"{FLOOR_STOP} at t_{k1} (numerical floor): E = {value:.3g}"
    if code == STOP_HISTORY:
        return (f"decoder history exhausted at t_{k1}: {what} reaches back "
                f"{periods} periods, the ring holds {H} (BatchLoop(history=...))")
    return ""


# ---------------------------------------------------------------------------------------------
# The compiled engine's step (swq_gym.engines.compiled.CompiledRows, behind swq_gym.engines.Engine): the
# period of every running row with the caller's per-row inputs; no budget, no plan, no env
# ---------------------------------------------------------------------------------------------

@kernel
def engine_step(F: FloatArray, AUX: FloatArray, I: np.ndarray,  # noqa: E741
                HIST: FloatArray, lost: np.ndarray, mode: np.ndarray, at: np.ndarray,
                nins: np.ndarray, INS_OFFSET: FloatArray, INS_MODE: np.ndarray,
                mats: FloatArray, gam: FloatArray, fpar: FloatArray, ipar: np.ndarray,
                GT: FloatArray, FT: FloatArray, OFFSET: FloatArray, S: FloatArray,
                active: np.ndarray, lo: int, hi: int,
                laws: np.ndarray) -> int:  # pragma: no cover - compiled
    """Period ``[t_k, t_{k+1})`` of every row of ``[lo, hi)`` that has not stopped (the rows of
    :func:`attacker_step`'s layout, without its env columns): packet ``k`` jammed if
    ``lost[i]``, plant mode ``mode[i]`` = sigma(t_k), a switch exactly at ``t_k`` if ``at[i]``,
    and ``nins[i]`` switches strictly inside at the offsets ``INS_OFFSET[i, s]`` to the modes
    ``INS_MODE[i, s]`` (the caller has checked them: offsets in ``[0, tau_s]`` in order, modes
    in range). The period is :func:`period_row` (:func:`s1_period`, :func:`origin_period` or
    :func:`s4_period` by ``ipar[I_KIND]``), each row's inputs handed to it as its switch events from entry 0; the
    offset the encoder quantized at ``t_k`` (scratch row 0 of ``S``, which the period leaves as
    it quantized it) is written into column ``i`` of ``OFFSET`` (n, B). Stopped rows and rows
    not ``active`` are left alone. ``laws``: the range-law slots (:func:`period_row`). Returns
    the number of rows stepped."""
    n = ipar[IP_N]
    stepped = 0
    for i in range(lo, hi):
        if I[i, STOP] != STOP_NONE or not active[i]:
            continue
        ni = nins[i]
        md = mode[i]
        mode_end = INS_MODE[i, ni - 1] if ni > 0 else md
        period_row(i, F, AUX, I, HIST, lost[i], np.int64(md), at[i], np.int64(ni),
                   np.int64(mode_end), INS_OFFSET, INS_MODE, np.int64(0), mats, gam, fpar,
                   ipar, GT, FT, S, laws)
        for j in range(n):
            OFFSET[j, i] = S[0, j]
        stepped += 1
    return stepped
