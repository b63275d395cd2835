"""The compiled (numba) code of the fused envs: one Strategy 1 period row by row
(:func:`s1_period`), one Strategy 2 or 3 period (:func:`origin_period`, below), one Strategy
4-TT or 4-ET period (:func:`s4_period`, below), and the fused
attacker step around them (:func:`attacker_step`: DoS budget, period, observation features,
reward terms; used by :mod:`swq_gym.envs.fused`). Compiled code
may live in several files: numba's on-disk cache is stamped with a digest of every file of
:data:`swq_gym._numba_cache.KERNEL_SOURCES` (numba alone checks only the file of the function
it compiles, so a kernel calling into another file would keep a stale copy of it), and
:func:`kernel` refuses a function from a file outside that set.

:func:`s1_period` is :meth:`swq_gym.engines.batch.BatchLoop._step_s1` for one row, written as scalar
loops that numba compiles (``cache=True``: compiled once per machine, then loaded from
``__pycache__``). It calls the same laws in the same order - the functions of
``strategies/s1.py`` themselves, compiled (:func:`~swq_gym.strategies.elementwise.compiled_forms`;
the kernel keeps only the linear algebra and the row layout) - and cites them:

* the encoder's quantization (equ_bound) of ``x - x^{e*}`` (or of the predictor error ``e`` when
  the centre is the predictor, or of the open-loop auxiliary offset of Cases 7-8);
* the decoder's lazy update to ``t_k`` (Lemma 2, (equ_Ekd)): Cases 1-2 ``Gamma E`` or
  ``Gamma E / N``, Case 3 ``Gamma^1 E + Gamma^2 ||x^{d*}||``, Case 8 rebuilt from the decoder's
  ring history (``Gamma^3``-powers and ``Phi-tilde`` steps; Corollary 1's variant for S1-cor);
* the controller reset ``e = x - c_k`` at delivered instants, the ACK (Network i);
* the plant and predictor over the period: the tabulated period map, or, for a period with
  switches inside, the product of the segments' exponentials applied to ``[x; e]``
  (:meth:`swq_gym.flows.Flows.active`) by :func:`_flow_segment`: a table of ``expm`` at the
  grid ``j h`` (made by scipy, :func:`flow_tables`) times a short Taylor series for the rest;
* the encoder's update (Lemma 1, (equ_Eke), (equ_xke)): Cases 1-2, Cases 3-6
  (equ_Eke3_asy), Cases 7-8 (``Gamma^3 E``, centre ``[I 0] z-tilde``).

The constants are the scalar core's (``strategies.build``), handed over as tables by
:func:`s1_tables`. Numerics: the products are plain loops and the split flows a table times a
Taylor series (relative error below 1e-14 against scipy's ``expm``, tests/test_kernels.py), so
a row equals :class:`~swq_gym.loop.ClosedLoop` (BLAS products, scipy's ``expm``) to rounding,
not bit for bit; every row of a batch runs the same code, so a row's result never depends on the
batch around it (tests/test_fused.py).

:func:`origin_period` is :meth:`swq_gym.engines.batch.BatchLoop._step_origin` for one row, the same way:
the case functions of ``strategies/origin.py`` (and S2's lost run, ``strategies/s2.py``)
compiled, the multipliers of the scalar laws read off with ``E = 1`` (BatchLoop's tables, handed
over by :func:`origin_tables`), the Case 8 rebuild from the ring of the decoder's ranges, and
the flows of :func:`_flow_period` shared with S1 (S3's passive ``[x; u]`` zero-padded to the
active layout). Tested against the exact batched engine in tests/test_fused_origin.py.

:func:`s4_period` is :meth:`swq_gym.engines.batch.BatchLoop._step_s4` (with ``_et_receive`` and
``_et_rebuild``) for one row: the range laws of ``strategies/s4.py`` compiled (their constants
as an :data:`S4Law`, :func:`s4_tables`), S3's passive flows, S4-ET's rings in ``HIST``
(:data:`H_DEC_RANGE`, :data:`H_ENC_RANGE`, :data:`H_SWITCH`). Tested in tests/test_fused_s4.py.

Row state is 2-D arrays with one row per loop (``F`` float64 and ``I`` int32, columns below;
``AUX`` float64, the auxiliary state of Cases 7-8, apart because it is rarely used and every
step streams ``F`` and ``I`` through the cache) and the decoder's ring history ``HIST`` (H, B, 2n + 1): ``[E^d, x^{d*}, xhat^d]`` of instant
``k`` in slot ``k % H`` (slot-major: one instant of every row is one contiguous write).
"""

from __future__ import annotations

import math
from collections import namedtuple
from typing import Any

import numpy as np
from numba import njit
from scipy.linalg import expm

from .._numba_cache import kernel, register_laws
from .._types import FloatArray
from ..budget_laws import LAWS as BUDGET_LAWS  # the DoS budget's laws, compiled in below
from ..budget_laws import (
    duration_allows,
    duration_left,
    duration_tokens_after,
    frequency_allows,
    frequency_left,
    frequency_tokens_after,
    length_allows,
    run_after,
    run_left,
    sleep_after,
    sleep_allows,
    sleep_left,
)
from ..features import (  # compiled features, inlined into the kernels below
    clip01,
    dwell_kept,
    log_norm,
    log_scaled,
    range_feature,
    since_feature,
    since_switch,
    time_feature,
)
from ..quantizer import FLOOR_STOP
from ..rules import periodic_wants, random_wants, switch_allowed, switch_aware_wants
from ..strategies.elementwise import compiled_forms
from ..strategies.origin import (  # the S2/S3 case laws, written once; compiled into origin_period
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
    case8_start_range,
    centre_is_predictor,
    centre_modes,
    continued_range,
    s1_decoder_case,
    s1_decoder_range,
    s1_encoder_case,
    s1_encoder_premise,
    s1_encoder_range,
)
from ..strategies.s2 import lost_run, run_premise
from ..strategies.s4 import (  # the S4 range laws, written once; compiled into s4_period
    et_encoder_range,
    et_quiet_range,
    et_replay,
    tt_range,
)

compiled_forms()  # the laws above become callable from the kernels (before any compile)
register_laws(BUDGET_LAWS)  # and the budget's (plain numpy functions of numbers)

# ---- int columns of I (flags are 0/1): the controller mode sigma-hat, the period index k, the
# period of the last switch, the encoder's and decoder's modes, the stop code, whether the
# encoder's centre is the predictor, the encoder's "synchronised at the previous instant", "has
# a Case 7 auxiliary", the ACK, the decoder's "previous packet delivered", the records of the
# instant (saturated, uniform, delivered, premise kept, encoder case), the instant of the stop
# and the Case 8 rebuild length that exhausted the history
(CTRL_MODE, PERIOD, LAST_SWITCH_PERIOD, ENC_Q, DEC_Q, STOP, CENTRE_IS_PRED, SYNC_PREV, HAS_AUX,
 ACK, DEC_ACK_PREV, SAT, UNIFORM, DELIVERED, PREMISE, CASE, STOP_K, EXHAUST) = range(18)
# ---- int columns of the origin strategies (S2, S3; :func:`origin_period`), as BatchLoop's
# arrays of the same meaning: the encoder's ACK_{t_k} and ACK_{t_{k-1}}, its "next synchronous
# delivered step is Case 1-a" (fresh), whether a lost-case range is pending (the post-ACK
# correction), S2's run of lost packets; the decoder's ACK_{t_k} and ACK_{t_{k-1}} as it sees
# them, its fresh flag. (SY_{t_k}, the encoder's "synchronous at the previous instant", is
# SYNC_PREV, the same for S1.)
(ENC_ACK_NOW, ENC_ACK_PREV, ENC_FRESH, ENC_PENDING_SET, ENC_LOST_RUN, DEC_ACK_NOW,
 DEC_ACK_BEFORE, DEC_FRESH) = range(18, 26)
# ---- int columns of S4-ET (:func:`s4_period`), as BatchLoop's arrays of the same meaning: the
# encoder's last zoom-out instant (-1: none; the packet's Flag and n_z = k - it), the decoder's
# last switching instant and last delivered instant (-1: none)
ENC_ZOOM_AT, DEC_LAST_SWITCH, DEC_LAST_DELIVERY = range(26, 29)
#: int columns used by the period
N_INT = 29
#: stop codes in ``I[:, STOP]``
STOP_NONE, STOP_DIVERGED, STOP_OVERFLOW, STOP_UNDERFLOW, STOP_HISTORY = range(5)


def float_columns(n: int) -> dict[str, slice]:
    """The float columns of ``F`` used by the period, for a state of dimension ``n`` (the
    auxiliary state of Cases 7-8, ``z-tilde`` and ``Ad_open x``-offset, is in ``AUX``: rarely
    used, it stays out of the rows that every step streams through). S2 and S3 use ``x``, the
    ranges, ``sent_range``, ``stop_value`` and ``enc_pending`` (the lost-case range of the
    post-ACK correction); S2 keeps ``e`` (the predictor error), S3 the held input ``u`` in the
    first ``n_u`` columns of ``e`` (the passive loop has no predictor; the rest stay zero). Their
    centres are the origin, so ``enc_centre`` and ``dec_centre`` stay zero."""
    names = [("x", n), ("e", n), ("enc_range", 1), ("enc_centre", n), ("dec_range", 1),
             ("dec_centre", n), ("enc_pred", n), ("dec_pred", n), ("sent_range", 1),
             ("stop_value", 1), ("enc_pending", 1)]
    out, j = {}, 0
    for name, w in names:
        out[name] = slice(j, j + w)
        j += w
    out["end"] = slice(j, j)
    return out


@kernel(inline=True)
def env_base(n: int) -> int:  # pragma: no cover - compiled
    """The first env float column of ``F``: ``float_columns(n)["end"].start``."""
    return 6 * n + 5


@kernel(inline=True)
def _inf2(A: FloatArray, i: int, start: int, n: int) -> float:  # pragma: no cover
    """``max_j |A[i, start + j]|`` over ``j < n``, NaN-propagating (as the cores' inf_norm):
    once ``m`` is NaN no comparison replaces it. A select per element, no early exit (the
    branches cost 9% of the step)."""
    m = abs(A[i, start])
    for j in range(1, n):
        a = abs(A[i, start + j])
        m = a if (a > m or a != a) else m
    return m


@kernel(inline=True)
def _same(a: float, b: float) -> bool:  # pragma: no cover
    return a == b or (a != a and b != b)


@kernel(inline=True)
def _matvec(MT: FloatArray, t: int, size: int, X: FloatArray, xr: int, xo: int, Y: FloatArray,
            yr: int, yo: int) -> None:  # pragma: no cover - compiled
    """``Y[yr, yo:yo + size] = M X[xr, xo:xo + size]`` with ``MT[t] = M^T`` (``X`` and ``Y``
    must not overlap). Column by column, so the loop over outputs vectorizes, and each output
    is still summed ``v = 0, 1, ...`` in order: bit for bit the row-by-row dot products. Sizes 4
    and 8 (Examples A and C: the predictors and the period map) keep the sums in registers (the
    generic loop must go through memory, as ``X`` and ``Y`` may alias for all numba knows)."""
    if size == 8:
        y0 = y1 = y2 = y3 = y4 = y5 = y6 = y7 = 0.0
        for v in range(8):
            xv = X[xr, xo + v]
            y0 += MT[t, v, 0] * xv
            y1 += MT[t, v, 1] * xv
            y2 += MT[t, v, 2] * xv
            y3 += MT[t, v, 3] * xv
            y4 += MT[t, v, 4] * xv
            y5 += MT[t, v, 5] * xv
            y6 += MT[t, v, 6] * xv
            y7 += MT[t, v, 7] * xv
        Y[yr, yo], Y[yr, yo + 1], Y[yr, yo + 2], Y[yr, yo + 3] = y0, y1, y2, y3
        Y[yr, yo + 4], Y[yr, yo + 5], Y[yr, yo + 6], Y[yr, yo + 7] = y4, y5, y6, y7
        return
    if size == 4:
        y0 = y1 = y2 = y3 = 0.0
        for v in range(4):
            xv = X[xr, xo + v]
            y0 += MT[t, v, 0] * xv
            y1 += MT[t, v, 1] * xv
            y2 += MT[t, v, 2] * xv
            y3 += MT[t, v, 3] * xv
        Y[yr, yo], Y[yr, yo + 1], Y[yr, yo + 2], Y[yr, yo + 3] = y0, y1, y2, y3
        return
    for u in range(size):
        Y[yr, yo + u] = 0.0
    for v in range(size):
        xv = X[xr, xo + v]
        for u in range(size):
            Y[yr, yo + u] += MT[t, v, u] * xv


@kernel
def _matvec_call(MT: FloatArray, t: int, size: int, X: FloatArray, xr: int, xo: int,
                 Y: FloatArray, yr: int, yo: int) -> None:  # pragma: no cover - compiled
    """:func:`_matvec` as a call, for the rare Cases 7-8: one inlined copy fewer per site to
    compile (inlining every product site doubled numba's cold compile time)."""
    _matvec(MT, t, size, X, xr, xo, Y, yr, yo)


#: the Taylor remainder allowed per segment, relative to the state: a quarter of an ulp
FLOW_TOL = 2.0 ** -55
#: the largest Taylor degree before the grid of :func:`flow_tables` is refined
FLOW_MAX_DEGREE = 12


def flow_tables(G: FloatArray, tau: float,
                decoupled: str = "diagonal") -> tuple[FloatArray, float, int]:
    """Tables for the split flows of :func:`_flow_segment`: ``T[p, q, j] = expm(G[p, q] j h)``
    for ``j = 0..L`` (scipy's ``expm``; the ``e <- x`` block set to its exact zero when ``p =
    q``, as :meth:`swq_gym.flows.Flows.active` does), ``h = tau / L``, and the Taylor degree
    ``d`` with ``r^(d+1) / (d+1)! e^r <= FLOW_TOL`` for ``r = max ||G[p, q]||_1 h`` (with a
    margin for rounding in ``dt - j h``): the truncation bound of ``exp(G delta)`` for
    ``delta <= h``. ``L`` starts at 64 and doubles until ``d <= FLOW_MAX_DEGREE``.
    ``G`` is (m, m, 2n, 2n): the generators of ``[x; e]``, plant mode first. ``decoupled=
    "all"``: the lower-left block is set to zero for every ``(p, q)`` (the passive loop's
    ``[x; u]``, whose ``u`` is held: that block of its maps is exactly zero)."""
    m, size = G.shape[0], G.shape[-1]
    n = size // 2
    norm = float(np.abs(G).sum(axis=-2).max()) if G.size else 0.0
    if not (math.isfinite(norm) and math.isfinite(tau) and tau > 0):
        raise ValueError(f"flow_tables needs finite generators and tau_s > 0, got "
                         f"max ||G||_1 = {norm}, tau_s = {tau}")
    L = 64
    while True:
        r = 1.01 * norm * tau / L
        d, term = 0, r  # term = r^(d+1) / (d+1)!
        while term * math.exp(r) > FLOW_TOL and d < FLOW_MAX_DEGREE + 1:
            d += 1
            term *= r / (d + 1)
        if d <= FLOW_MAX_DEGREE:
            break
        L *= 2  # ends: r halves with each doubling, and r <= 0.25 needs d <= 12
    h = tau / L
    T = np.empty((m, m, L + 1, size, size))
    for p in range(m):
        for q in range(m):
            for j in range(L + 1):
                M = expm(G[p, q] * (j * h))
                if p == q or decoupled == "all":
                    M[n:, :n] = 0.0
                T[p, q, j] = M
    return T, h, max(d, 1)


@kernel
def _flow_segment(S: FloatArray, z: int, w: int, t: int, p: int, q: int, dt: float,
                  GT: FloatArray, FT: FloatArray, h: float, L: int,
                  deg: int) -> None:  # pragma: no cover - compiled
    """``S[z] <- expm(G[p, q] dt) S[z]`` (one segment of :meth:`swq_gym.flows.Flows.active`):
    ``dt = j h + delta`` with ``0 <= delta < h``, ``expm(G dt) = T[j] expm(G delta)``, and
    ``expm(G delta) S[z]`` by its Taylor series to degree ``deg`` (:func:`flow_tables`). Rows
    ``w`` and ``t`` of ``S`` are scratch. With ``p = q`` the ``e <- x`` block of ``G`` and ``T``
    is exactly zero, so ``e`` stays decoupled exactly."""
    size = S.shape[1]
    j = int(dt / h)
    if j > L:
        j = L
    delta = dt - j * h
    if delta < 0.0:
        j -= 1
        delta = dt - j * h
    for u in range(size):
        S[w, u] = S[z, u]
        S[t, u] = S[z, u]
    for kk in range(1, deg + 1):
        c = delta / kk
        for u in range(size):
            acc = 0.0
            for v in range(size):
                acc += GT[p, q, u, v] * S[t, v]
            S[z, u] = acc * c  # S[z] is free until the last product
        for u in range(size):
            S[t, u] = S[z, u]
            S[w, u] += S[z, u]
    for u in range(size):
        acc = 0.0
        for v in range(size):
            acc += FT[p, q, j, u, v] * S[w, v]
        S[z, u] = acc


@njit(cache=True, error_model="numpy")
def flow_split(z: FloatArray, mode: int, q: int, offsets: FloatArray, modes: np.ndarray,
               tau: float, GT: FloatArray, FT: FloatArray, h: float, L: int,
               deg: int) -> FloatArray:  # pragma: no cover - compiled
    """The split flow of one period (what :func:`s1_period` applies), for tests:
    ``[x; e](t_{k+1})`` from ``z = [x; e](t_k)``, plant ``mode`` at ``t_k``, controller ``q``,
    switches ``offsets`` to ``modes`` inside the period."""
    S = np.zeros((3, z.size))
    for u in range(z.size):
        S[0, u] = z[u]
    cur, t0 = mode, 0.0
    for s in range(offsets.size):
        if offsets[s] - t0 > 0.0:
            _flow_segment(S, 0, 1, 2, cur, q, offsets[s] - t0, GT, FT, h, L, deg)
        t0, cur = offsets[s], modes[s]
    if tau - t0 > 0.0:
        _flow_segment(S, 0, 1, 2, cur, q, tau - t0, GT, FT, h, L, deg)
    return S[0].copy()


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
    fpar = np.array([float(loop.N), loop.tau, float(loop.divergence_threshold), h])
    ipar = np.array([n, m, loop.H, int(loop.corollary),
                     int(loop.dec_centre_mode == "consistent"), int(loop.cor_n == "consistent"),
                     FT.shape[2] - 1, deg], dtype=np.int64)
    return mats, gam, fpar, ipar, GT, FT


@kernel(inline=True)
def _quantize(i: int, F: FloatArray, I: np.ndarray, S: FloatArray,  # noqa: E741
              eE: float, N: float, n: int, cSent: int) -> None:  # pragma: no cover - compiled
    """The encoder's packet at ``t_k``: (equ_bound) of the offset ``S[0]`` with range ``eE``,
    digits ``floor((clip(d) + E) N / 2E)`` capped at ``N - 1`` into ``S[2]`` (the operations of
    :func:`swq_gym.quantizer.encode`), the saturation flag and the range sent."""
    F[i, cSent] = eE
    scale = N / (2.0 * eE)
    I[i, SAT] = 1 if _inf2(S, 0, 0, n) > eE else 0
    for j in range(n):
        cj = min(max(S[0, j], -eE), eE)
        S[2, j] = min(np.floor((cj + eE) * scale), N - 1)


@kernel(inline=True)
def _flow_period(i: int, F: FloatArray, S: FloatArray, q: int, mode: int, nins: int,
                 EV_OFFSET: FloatArray, EV_MODE: np.ndarray, p: int, mats: FloatArray,
                 o_flow: int, fpar: FloatArray, ipar: np.ndarray, GT: FloatArray,
                 FT: FloatArray, write_e: bool) -> None:  # pragma: no cover - compiled
    """The plant over the period with controller mode ``q``: ``[x; e]`` (active, S1-S2:
    :meth:`swq_gym.flows.Flows.active`) or ``[x; u]`` with ``u`` held (passive, S3:
    :meth:`~swq_gym.flows.Flows.passive`, ``u`` in the ``e`` columns, zero-padded) by the
    tabulated period map ``mats[o_flow + mode m + q]``, or, with ``nins`` switches inside, by
    the segments' flows in order (zero-length ones skipped; :func:`_flow_segment`). Writes
    ``x(t_{k+1})`` and, if ``write_e``, the predictor error (the held input is not written
    back: it is held). Scratch rows 6, 7, 9, 10 of ``S``."""
    n, m = ipar[0], ipar[1]
    n2 = 2 * n
    for j in range(n):
        S[6, j] = F[i, j]
        S[6, n + j] = F[i, n + j]
    if nins == 0:  # the tabulated period map
        _matvec(mats, o_flow + mode * m + q, n2, S, 6, 0, S, 7, 0)
    else:  # a switch inside: the segments (zero-length ones skipped), in order
        h, L, deg = fpar[3], ipar[6], ipar[7]
        tau = fpar[1]
        cur, t0 = mode, 0.0
        for s in range(nins):
            off = EV_OFFSET[i, p + s]
            if off - t0 > 0.0:
                _flow_segment(S, 6, 9, 10, cur, q, off - t0, GT, FT, h, L, deg)
            t0, cur = off, EV_MODE[i, p + s]
        if tau - t0 > 0.0:
            _flow_segment(S, 6, 9, 10, cur, q, tau - t0, GT, FT, h, L, deg)
        for u in range(n2):
            S[7, u] = S[6, u]
    for j in range(n):
        F[i, j] = S[7, j]
    if write_e:
        for j in range(n):
            F[i, n + j] = S[7, n + j]


@kernel(inline=True)
def _stop_rules(i: int, F: FloatArray, I: np.ndarray, n: int,  # noqa: E741
                new_E: float, thr: float, k: int,
                cStopv: int) -> float:  # pragma: no cover - compiled
    """The stop rules of :meth:`swq_gym.loop.ClosedLoop.step` at ``t_{k+1}`` (divergence,
    range overflow, range underflow of the encoder's new range), unless the row has stopped
    already; returns ``||x(t_{k+1})||_inf``."""
    xn = _inf2(F, i, 0, n)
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
def s1_period(i: int, F: FloatArray, AUX: FloatArray, I: np.ndarray,  # noqa: E741
              HIST: FloatArray, lost: bool,
              mode: int, at: bool, nins: int, mode_end: int, EV_OFFSET: FloatArray,
              EV_MODE: np.ndarray, p: int, mats: FloatArray, gam: FloatArray, fpar: FloatArray,
              ipar: np.ndarray, GT: FloatArray, FT: FloatArray,
              S: FloatArray) -> float:  # pragma: no cover - compiled
    """Row ``i``: period ``[t_k, t_{k+1})`` with packet ``k`` jammed if ``lost``, plant mode
    ``mode`` = sigma(t_k), a switch exactly at ``t_k`` if ``at``, and ``nins`` switches strictly
    inside, at the offsets ``EV_OFFSET[i, p + s]`` to the modes ``EV_MODE[i, p + s]`` (the switch events
    of the fused engine), the last to ``mode_end``. ``S`` is scratch space, (N_SCRATCH, 2n). The order of
    the operations is ``BatchLoop._step_s1``'s, line by line; nothing is allocated. Returns
    ``||x(t_{k+1})||_inf``, which the stop rules use."""
    n, m, H = ipar[0], ipar[1], ipar[2]
    n2 = 2 * n
    corollary, dec_consistent, cor_consistent = ipar[3] == 1, ipar[4] == 1, ipar[5] == 1
    N, thr = fpar[0], fpar[2]
    # table offsets in mats
    o_cl, o_cal, o_open = 0, m, m + m * m
    o_flow = 2 * m + m * m
    # float columns (float_columns)
    cx, ce = 0, n
    cEe, cCe = 2 * n, 2 * n + 1
    cEd, cCd = 3 * n + 1, 3 * n + 2
    cPe, cPd = 4 * n + 2, 5 * n + 2
    cSent, cStopv = 6 * n + 2, 6 * n + 3
    cAux, cAoff = 0, 2 * n  # in AUX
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
            Ev = case8_start_range(HIST[hs, i, 0], _inf2(HIST[hs], i, 1, n), gam[1, pd, dq],
                                   gam[2, pd, dq], corollary)
            for j in range(n):
                S[6, j] = HIST[start_slot % H, i, 1 + n + j]
                S[6, n + j] = S[6, j]
            a, b = centre_modes(pd, dq, dec_consistent)
            G3 = gam[3, pd, dq]
            ic = o_cal + a * m + b
            for _ in range(nn):
                Ev = continued_range(Ev, G3)
                _matvec_call(mats, ic, n2, S, 6, 0, S, 7, 0)
                for u in range(n2):
                    S[6, u] = S[7, u]
            rebuilt = Ev
            for j in range(n):
                S[8, j] = S[6, j]
        dE = s1_decoder_range(case, ack_prev, E, N, gam[0, dq, 0], gam[1, pd, dq], gam[2, pd, dq],
                              _inf2(F, i, cCd, n), rebuilt)
        slot = k % H
        HIST[slot, i, 0] = dE
        for j in range(n):
            F[i, cCd + j] = S[8, j]  # x^{d*}_k
            HIST[slot, i, 1 + j] = S[8, j]
            F[i, cPd + j] = S[5, j]  # the advanced predictor xhat^d
            HIST[slot, i, 1 + n + j] = S[5, j]
    for j in range(n):
        S[3, j] = dE * (2.0 * S[2, j] + 1.0 - N) / N
        S[4, j] = eE * (2.0 * S[2, j] + 1.0 - N) / N
    F[i, cEd] = dE
    # --- uniformity (equal ranges, centres bit for bit with NaN equal to NaN)
    uni = eE == dE
    for j in range(n):
        uni = uni and _same(S[1, j], F[i, cCd + j])
    I[i, UNIFORM] = 1 if uni else 0
    if delivered:
        for j in range(n):
            F[i, cPd + j] = F[i, cCd + j] + S[3, j]
        I[i, DEC_Q] = mode
    I[i, DEC_ACK_PREV] = 1 if delivered else 0
    # --- controller reset; ACK (S1Encoder.acknowledge)
    if delivered:
        I[i, CTRL_MODE] = mode
        for j in range(n):
            F[i, ce + j] = S[0, j] + (S[1, j] - F[i, cCd + j]) - S[3, j]
    ack = delivered
    I[i, ACK] = 1 if ack else 0
    if delivered:
        for j in range(n):
            F[i, cPe + j] = S[1, j] + S[4, j]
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
    new_E = s1_encoder_range(case, ack, eE, N, gam[0, mode, 0], gam[1, mode_end, q],
                             gam[2, mode_end, q], _inf2(S, 1, 0, n), gam[3, mode, q])
    has_aux = not centre_is_predictor(case)
    if has_aux:  # Cases 7-8: centre [I 0] z-tilde
        if I[i, HAS_AUX] == 1:
            for u in range(n2):
                S[6, u] = AUX[i, cAux + u]
        else:
            for j in range(n):
                S[6, j] = F[i, cPe + j]
                S[6, n + j] = F[i, cPe + j]
        _matvec_call(mats, o_cal + mode * m + q, n2, S, 6, 0, AUX, i, cAux)
        _matvec_call(mats, o_open + mode, n, S, 0, 0, AUX, i, cAoff)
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


#: rows of the scratch space of :func:`s1_period` and :func:`origin_period`
N_SCRATCH = 11

# ---------------------------------------------------------------------------------------------
# Strategies 2 and 3 (origin-centred quantizer, Network i): origin_period
# ---------------------------------------------------------------------------------------------

#: ``ipar`` entries after the fused env's (:data:`I_HISTORY`): the strategy of the rows, S2's
#: ``n_max`` (Assumption "Maximum DoS attack interval", the premise the encoder checks), and
#: the attacker's longest attack ``n_max`` (:class:`~swq_gym.timing.MaxLengthBudget` or
#: :class:`~swq_gym.timing.IntermittentBudget`; 0: none) and shortest sleep ``n_min``
#: (``IntermittentBudget``; -1: none)
I_KIND, I_N_MAX, I_RUN_MAX, I_SLEEP_MIN = 12, 13, 14, 15
#: strategy codes in ``ipar[I_KIND]``
KIND_S1, KIND_S2, KIND_S3, KIND_S4_TT, KIND_S4_ET = 0, 1, 2, 3, 4
#: rows of the origin strategies' ``gam`` table (:func:`origin_tables`), each (m, m) over
#: ``[p, q]``, for the law row ``r = (case * 2 + first_sync) * 2 + first_lost`` of
#: :func:`_law_row`: the encoder's multiplier if packet k+1 is delivered / lost (36 rows each),
#: the decoder's (36 rows), and the Case 8 rebuild's first factor and repeated factor
G_ENC_DELIVERED, G_ENC_LOST, G_DEC, G_CASE8_FIRST, G_CASE8_STEP = 0, 36, 72, 108, 109
#: rows of the origin strategies' ``gam``
N_ORIGIN_ROWS = 110


def origin_tables(loop: Any) -> tuple[FloatArray, FloatArray, FloatArray, np.ndarray,
                                      FloatArray, FloatArray]:
    """The constants of an S2 / S3 :class:`~swq_gym.engines.batch.BatchLoop` as kernel tables, in the
    layout of :func:`s1_tables`: ``mats`` (m m + m, 2n, 2n) zero-padded transposed matrices
    (the period maps ``[p, q]``: active ``[x; e]``; passive ``[x; u]`` of mode ``p``, the same
    for every ``q``; then, S3, the gains ``K_q`` padded to (n, n)); ``gam`` (:data:`N_ORIGIN_ROWS`,
    m, m): the multipliers of BatchLoop's law tables (``enc_tab``, ``dec_tab``: read off the
    scalar laws ``S2Encoder.law`` / ``S3Encoder.law`` and the decoders' with ``E = 1``, so a
    multiplier times ``E`` is the scalar law's value bit for bit) and the Case 8 rebuild's
    factors (S2: ``Lambda^5_pq``, ``Lambda^6_pq`` of (equ_Ekd_origin); S3: ``Upsilon-hat_pq
    xi-tilde_p``, ``etahat_p`` of (equ_Ekd_zero), as ``BatchLoop._dec_law``); ``fpar`` (N,
    tau_s, divergence threshold, h); ``ipar`` (n, m, H, 0, 0, 0, L, Taylor degree); the
    split-flow tables ``GT`` (the generators, passive ones zero-padded to 2n) and ``FT``."""
    mats, GT, FT, fpar, ipar = _origin_flows(loop)
    m = loop.m
    gam = np.ones((N_ORIGIN_ROWS, m, m))
    for case in range(9):
        for fs in (0, 1):
            for fl in (0, 1):
                r = (case * 2 + fs) * 2 + fl
                gam[G_ENC_DELIVERED + r] = loop.enc_tab[0, case, fs, fl]
                gam[G_ENC_LOST + r] = loop.enc_tab[1, case, fs, fl]
                gam[G_DEC + r] = loop.dec_tab[case, fs, fl]
    c = loop.c
    if loop.kind == "s2":  # Lambda^5 (Lambda^6)^n E_{k-n}
        gam[G_CASE8_FIRST], gam[G_CASE8_STEP] = c.L5, c.L6
    else:  # Upsilon-hat xi-tilde etahat^n E_{k-n}
        gam[G_CASE8_FIRST] = c.switch_lost
        gam[G_CASE8_STEP] = np.asarray(c.decay.eta_hat, dtype=np.float64)[:, None]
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
    fpar = np.array([float(loop.N), loop.tau, float(loop.divergence_threshold), h])
    ipar = np.array([n, m, loop.H, 0, 0, 0, FT.shape[2] - 1, deg], dtype=np.int64)
    return mats, GT, FT, fpar, ipar


@kernel(inline=True)
def _law_row(case: int, first_sync: bool, first_lost: bool) -> int:  # pragma: no cover
    """The row of a law in the origin ``gam`` table (BatchLoop's ``[case, fs, fl]`` index)."""
    return (case * 2 + (1 if first_sync else 0)) * 2 + (1 if first_lost else 0)


@kernel(inline=True)
def origin_period(i: int, F: FloatArray, I: np.ndarray,  # noqa: E741
                  HIST: FloatArray, lost: bool, mode: int, at: bool, nins: int, mode_end: int,
                  EV_OFFSET: FloatArray, EV_MODE: np.ndarray, p: int, mats: FloatArray,
                  gam: FloatArray, fpar: FloatArray, ipar: np.ndarray, GT: FloatArray,
                  FT: FloatArray, S: FloatArray) -> float:  # pragma: no cover - compiled
    """Row ``i``: one period of Strategy 2 (Lemma ``lemma4``: active, (equ_Eke_origin),
    (equ_Ekd_origin)) or Strategy 3 (Lemma ``lemma5``: passive ZOH, (equ_Eke_zero),
    (equ_Ekd_zero)), ``ipar[I_KIND]``; the arguments as :func:`s1_period`'s. The order of the
    operations is ``BatchLoop._step_origin``'s, line by line, and which case of Table
    ``Table:case`` the period was comes from the functions of ``strategies/origin.py``
    (:func:`~swq_gym.strategies.origin.decoder_case`, ``encoder_case``, ``first_lost``,
    ``fresh_after``, ...; S2's run of lost packets from ``strategies/s2.py``), compiled:

    * the encoder quantizes ``x(t_k)`` itself (``x^{e*} = 0``, (equ_bound));
    * the lazy decoder learns from packet ``k`` which case period ``k - 1`` was and applies its
      law: Cases 1, 2, 3, 6 by the multipliers of the scalar laws (:func:`origin_tables`), Case 8
      rebuilt from the ring of its ranges (S2: ``Lambda^5 (Lambda^6)^n E_{k-n}``; S3:
      ``Upsilon-hat xi-tilde etahat^n E_{k-n}``); a rebuild reaching back ``H - 1`` periods
      stops the row, as BatchLoop's ring does;
    * the controller: S2 resets the predictor error ``e = x - c_k`` at a delivery; S3 holds
      ``u = K_q c_k`` (ZOH), ``u = 0`` when the packet is lost;
    * the ACK (Network i): a lost packet applies the pending lost-case range (the post-ACK
      correction of ``OriginEncoder.acknowledge``); S2 counts the lost run (``n_max``);
    * the plant over the period (:func:`_flow_period`);
    * the encoder's case and range for ``t_{k+1}`` (the value if packet ``k + 1`` is delivered,
      and the pending one if it is lost).
    Returns ``||x(t_{k+1})||_inf``."""
    n, m, H = ipar[0], ipar[1], ipar[2]
    kind = ipar[I_KIND]
    N, thr = fpar[0], fpar[2]
    # float columns (float_columns): x, e (S3: u), the ranges, sent, stop value, pending
    cx, ce = 0, n
    cEe, cEd = 2 * n, 3 * n + 1
    cSent, cStopv, cPend = 6 * n + 2, 6 * n + 3, 6 * n + 4
    k = I[i, PERIOD]
    if at:
        I[i, LAST_SWITCH_PERIOD] = k
    eE = F[i, cEe]
    # --- encoder at t_k: quantize x itself (OriginEncoder.encode)
    for j in range(n):
        S[0, j] = F[i, cx + j]
    _quantize(i, F, I, S, eE, N, n, cSent)
    delivered = not lost
    I[i, DELIVERED] = 1 if delivered else 0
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
        v = gam[G_CASE8_FIRST, pd, q] * HIST[ks % H, i, 0]
        mult = gam[G_CASE8_STEP, pd, q]
        for _ in range(nn):
            v = mult * v
        new_E = v
    else:  # Cases 1, 2, 3, 6 (equ_Ekd_origin, equ_Ekd_zero)
        new_E = gam[G_DEC + _law_row(case, I[i, DEC_FRESH] == 1, fl), pd, q] * E
    dE = new_E if adv else E
    if adv:
        I[i, DEC_FRESH] = 1 if fresh_after(ack, case) else 0
        HIST[k % H, i, 0] = dE
    before, now = decoder_acks(k, ack, delivered)
    I[i, DEC_ACK_BEFORE] = 1 if before else 0
    I[i, DEC_ACK_NOW] = 1 if now else 0
    F[i, cEd] = dE
    for j in range(n):  # the decoded offset c_k (the centre is the origin)
        S[3, j] = dE * (2.0 * S[2, j] + 1.0 - N) / N
    if delivered:
        I[i, DEC_Q] = mode
    # --- uniformity (both centres are the origin); controller
    I[i, UNIFORM] = 1 if eE == dE else 0
    if delivered:
        I[i, CTRL_MODE] = mode
    if kind == KIND_S2:  # the predictor error e = x - c_k at a delivery
        if delivered:
            for j in range(n):
                F[i, ce + j] = S[0, j] - S[3, j]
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
    r = _law_row(case, I[i, ENC_FRESH] == 1, fl)
    if_del = gam[G_ENC_DELIVERED + r, mode_end, q] * eE
    if_lost = gam[G_ENC_LOST + r, mode_end, q] * eE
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


# ---------------------------------------------------------------------------------------------
# Strategy 4 (passive ZOH, origin-centred quantizer, Network ii: no ACK): s4_period
# ---------------------------------------------------------------------------------------------

#: entries of ``gam[0, 0]`` of an S4 loop (:func:`s4_tables`): varphi_1..varphi_5 (thm_time),
#: phi (thm1_ET), tau_d, n_min, n_max (exact as floats), E_0 (``E_j`` with ``j < 0``) and the
#: range floor (``range_floor``, 0: the paper's laws)
G_S4_VARPHI, G_S4_PHI, G_S4_TAU_D, G_S4_N_MIN, G_S4_N_MAX, G_S4_E0, G_S4_FLOOR = \
    0, 5, 6, 7, 8, 9, 10
#: entries of ``gam[0, 0]`` of an S4 loop
N_S4_CONSTANTS = 11
#: columns of the S4-ET rings in ``HIST`` (slot ``k % H`` holds instant ``k``): the decoder's
#: ranges (BatchLoop's ``hist_range``), the encoder's (``enc_hist``) and whether ``t_k`` is
#: ``k = 0`` or a switching instant (``dec_switch_hist``, 1.0 / 0.0)
H_DEC_RANGE, H_ENC_RANGE, H_SWITCH = 0, 1, 2

#: the constants of the S4 laws as the compiled code hands them over: the fields of
#: :class:`~swq_gym.strategies.s4.S4Constants` that the laws read (a named tuple is what numba
#: compiles attribute access on; the laws are the same functions)
S4Law = namedtuple("S4Law", ["n_min", "n_max", "tau_d", "varphi", "phi"])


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


@kernel
def _et_rebuild(i: int, HIST: FloatArray, I: np.ndarray, z: int, k: int,  # noqa: E741
                c: Any, H: int, E0: float, fl: float) -> float:  # pragma: no cover - compiled
    """``BatchLoop._et_rebuild`` for one row, ``et_decoder="replay"``: the law
    :func:`~swq_gym.strategies.s4.et_replay` itself (equ_Ekd_ack_et), compiled, on row ``i``
    of the decoder's ring of ranges (:data:`H_DEC_RANGE`) and switching instants
    (:data:`H_SWITCH`). A rebuild reaching back more than ``H - 1`` periods stops the row, as
    BatchLoop's does. Returns ``E^d_k``. A call (not inlined): rare."""
    oldest = et_replay(HIST[:, :, H_DEC_RANGE], HIST[:, :, H_SWITCH], i, z, k, c, E0, fl)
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
              FT: FloatArray, S: FloatArray) -> float:  # pragma: no cover - compiled
    """Row ``i``: one period of Strategy 4-TT (Theorem ``thm_time``, (equ_Eke_ack)) or 4-ET
    (Theorem ``thm1_ET``, (equ_Eke_ack_et), (equ_Ekd_ack_et)), ``ipar[I_KIND]``; the arguments
    as :func:`origin_period`'s. The order of the operations is ``BatchLoop._step_s4``'s (and
    ``_et_receive``'s, ``_et_rebuild``'s), line by line, calling the range laws of
    ``strategies/s4.py`` compiled (the constants as an :data:`S4Law`):

    * the encoder quantizes ``x(t_k)`` itself (``x^{e*} = 0``, (equ_bound)); S4-ET's packet
      carries ``Flag`` (a zoom-out happened: ``ENC_ZOOM_AT >= 0``) and ``n_z``;
    * the decoder: S4-TT runs the clock's law of period ``k - 1``
      (:func:`~swq_gym.strategies.s4.tt_range`: the virtual DoS's Scenarios 1-4 and the virtual
      switching's ``varphi_5`` jumps); S4-ET notes ``t_k``'s switch in its ring, applies the
      no-trigger law of period ``k - 1`` (:func:`~swq_gym.strategies.s4.et_quiet_range`) and,
      for a packet reporting a zoom-out it has not heard of, the replay (:func:`_et_rebuild`);
    * the passive controller holds ``u = K_q c_k`` (ZOH), ``u = 0`` when the packet is lost;
    * the plant over the period (:func:`_flow_period`, S3's passive flows); a switch inside
      the period breaks the premise (Assumption "Switching instants constraint");
    * the encoder's range for ``t_{k+1}``: :func:`~swq_gym.strategies.s4.tt_range` (TT) or
      :func:`~swq_gym.strategies.s4.et_encoder_range` with ``E_{k-n_max}`` from its ring (ET:
      the zoom-out when ``||x(t_{k+1})|| > varphi^2 E_k``).
    Returns ``||x(t_{k+1})||_inf``."""
    n, m, H = ipar[0], ipar[1], ipar[2]
    et = ipar[I_KIND] == KIND_S4_ET
    N, tau, thr = fpar[0], fpar[1], fpar[2]
    c = _s4_law(gam)
    E0, fl = gam[0, 0, G_S4_E0], gam[0, 0, G_S4_FLOOR]
    cx, ce = 0, n
    cEe, cEd = 2 * n, 3 * n + 1
    cSent, cStopv = 6 * n + 2, 6 * n + 3
    k = I[i, PERIOD]
    eE = F[i, cEe]
    # --- encoder at t_k: quantize x itself (S4*Encoder.encode)
    for j in range(n):
        S[0, j] = F[i, cx + j]
    _quantize(i, F, I, S, eE, N, n, cSent)
    delivered = not lost
    I[i, DELIVERED] = 1 if delivered else 0
    # --- decoder (S4TTDecoder.receive / S4ETDecoder.observe_mode, .receive)
    E = F[i, cEd]
    if et:  # BatchLoop._et_receive
        slot = k % H
        HIST[slot, i, H_SWITCH] = 1.0 if (at or k == 0) else 0.0
        if at:
            I[i, DEC_LAST_SWITCH] = k
        dE = E
        if k > 0:
            dE = et_quiet_range(E, HIST[(k - 1) % H, i, H_SWITCH] == 1.0, c, fl)
            HIST[slot, i, H_DEC_RANGE] = dE
        z = I[i, ENC_ZOOM_AT]  # k - n_z
        if delivered and z >= 0 and z > I[i, DEC_LAST_DELIVERY]:
            dE = _et_rebuild(i, HIST, I, z, k, c, H, E0, fl)
        if delivered:
            I[i, DEC_LAST_DELIVERY] = k
    elif k > 0:  # the clock's law of period k - 1 (thm_time)
        dE = tt_range(E, k - 1, c, tau, fl)[0]
    else:
        dE = E
    F[i, cEd] = dE
    for j in range(n):  # the decoded offset c_k (the centre is the origin)
        S[3, j] = dE * (2.0 * S[2, j] + 1.0 - N) / N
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
        new, case, zoomed = et_encoder_range(eE, E_back, _inf2(F, i, cx, n), k == 0 or at, c,
                                             fl)
        if zoomed:
            I[i, ENC_ZOOM_AT] = k + 1
        HIST[(k + 1) % H, i, H_ENC_RANGE] = new
    else:
        new, case = tt_range(eE, k, c, tau, fl)
    F[i, cEe] = new
    I[i, CASE] = case
    I[i, PERIOD] = k + 1
    return _stop_rules(i, F, I, n, new, thr, k, cStopv)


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
# The fused attacker step: budget, period, observation and reward of every row in one call
# (the engine of swq_gym.envs.fused.FusedAttackerRows). Its observation features are those of
# swq_gym.features (inlined; the cache is stamped by both files, swq_gym._numba_cache).
# ---------------------------------------------------------------------------------------------

# env int columns of I, after the period's (N_INT); the plan's: sigma(t_k), a switch exactly
# at t_k, the next switch event not yet applied, and the instants drawn + 1; the jammed
# periods in a row (the run of MaxLengthBudget and IntermittentBudget) and the delivered
# periods in a row (IntermittentBudget's sleep)
(LAST_ATT, JAMMING, DESYNC, ALLOWED, TERM, BLOCKED, JAM, WIDTH, PLANT, AT, EVP, JAM_RUN,
 JAM_SLEEP) = range(N_INT, N_INT + 13)
#: int columns of the fused attacker rows (the period's, then the env's)
N_INT_ENV = N_INT + 13
# env float columns of F, from the end of the period's (float_columns(n)["end"]): ||x(t_k)||,
# its log, the frequency and duration tokens, the time of the last switch at or before t_k,
# the key of the next switch event (a copy of EV_KEY[i, EVP] as a float, exact below 2^53: the
# kernel reads a row's events only when one is due), then the channel history
E_NORM, E_LOGN, E_TOKF, E_TOKD, E_LAST_T, E_NEXT, E_HIST = range(7)
#: the key of the unused entries of a row's switch events (larger than any instant's)
NO_EVENT = 2 ** 62

# fpar / ipar entries after the period's (s1_tables: 4 floats, 8 ints)
(F_TAU, F_TAU_D, F_T, F_N0, F_KAPPA, F_TOL, F_SCALE, F_SAT, F_DES, F_JAM, F_DIV, F_QCLIP,
 F_HORIZON, F_DWELL, F_LOGH, F_Q) = range(4, 20)
I_BUDGET, I_OBS, I_REWARD, I_HISTORY = range(8, 12)


@kernel(inline=True)
def _onehot(obs: np.ndarray, i: int, j: int, value: int,
            m: int) -> int:  # pragma: no cover - compiled
    """Write ``value`` one-hot over ``m`` entries of ``obs[i, j:]``; returns the next column."""
    for p in range(m):
        obs[i, j + p] = 1.0 if value == p else 0.0
    return j + m


@kernel(inline=True)
def _budget_left(i: int, F: FloatArray, I: np.ndarray, fpar: FloatArray,  # noqa: E741
                 ipar: np.ndarray) -> tuple[bool, float, float, float,
                                            float]:  # pragma: no cover - compiled
    """Whether jamming row ``i``'s next period keeps the budget
    (``FrequencyDurationBudget.allowed_with`` and/or ``MaxLengthBudget.allowed_with``, both for
    a ``CombinedBudget`` of the two, in that order; ``IntermittentBudget``'s sleep), and the
    remaining budget as features in [0, 1]: frequency and duration tokens, run and sleep left
    (0 where the budget has no such part)."""
    tau = fpar[F_TAU]
    base = env_base(ipar[0])
    jamming = I[i, JAMMING] == 1
    if ipar[I_BUDGET] == 1:
        tok_f, tok_d = F[i, base + E_TOKF], F[i, base + E_TOKD]
        allowed = frequency_allows(tok_f, jamming, fpar[F_TOL]) and \
            duration_allows(tok_d, tau, fpar[F_T], fpar[F_TOL])
        b1 = clip01(frequency_left(tok_f, fpar[F_N0]))
        b2 = clip01(duration_left(tok_d, fpar[F_KAPPA]))
    else:
        allowed = True
        b1 = b2 = 0.0
    run_max, sleep_min = ipar[I_RUN_MAX], ipar[I_SLEEP_MIN]
    b3 = b4 = 0.0
    if run_max > 0:  # a maximum DoS length (MaxLengthBudget, IntermittentBudget): run_left
        run = I[i, JAM_RUN]
        allowed = allowed and length_allows(run, jamming, run_max)
        b3 = clip01(run_left(run, run_max))
    if sleep_min >= 0:  # IntermittentBudget: an attack starts after n_min delivered instants
        sleep = I[i, JAM_SLEEP]
        allowed = allowed and sleep_allows(sleep, jamming, sleep_min)
        b4 = clip01(sleep_left(sleep, sleep_min))
    return allowed, b1, b2, b3, b4


@kernel(inline=True)
def _observe_row(i: int, F: FloatArray, I: np.ndarray, fpar: FloatArray,  # noqa: E741
                 ipar: np.ndarray, obs: np.ndarray) -> None:  # pragma: no cover - compiled
    """Row ``i``'s observation (``AttackerFullObs`` / ``AttackerChannelObs``) and whether
    jamming the next period keeps the budget (``FrequencyDurationBudget.allowed_with`` and/or
    ``MaxLengthBudget.allowed_with``, both for a ``CombinedBudget`` of the two, in that
    order: the order of the budget features too)."""
    n, m = ipar[0], ipar[1]
    base = env_base(n)
    tau = fpar[F_TAU]
    k = I[i, PERIOD]
    fd = ipar[I_BUDGET] == 1
    run_max, sleep_min = ipar[I_RUN_MAX], ipar[I_SLEEP_MIN]
    allowed, b1, b2, b3, b4 = _budget_left(i, F, I, fpar, ipar)
    I[i, ALLOWED] = 1 if allowed else 0
    time = time_feature(k, fpar[F_HORIZON])
    j = 0
    if ipar[I_OBS] == 0:  # full
        scale = fpar[F_SCALE]
        for a in range(n):
            obs[i, j] = log_scaled(F[i, a], scale)
            j += 1
        j = _onehot(obs, i, j, I[i, PLANT], m)
        j = _onehot(obs, i, j, I[i, CTRL_MODE], m)
        obs[i, j] = range_feature(F[i, 2 * n])
        obs[i, j + 1] = range_feature(F[i, 3 * n + 1])
        j += 2
        if fd:
            obs[i, j] = b1
            obs[i, j + 1] = b2
            j += 2
        if run_max > 0:
            obs[i, j] = b3
            j += 1
        if sleep_min >= 0:
            obs[i, j] = b4
            j += 1
        obs[i, j] = since_switch(k, tau, F[i, base + E_LAST_T], fpar[F_DWELL])
        obs[i, j + 1] = float(I[i, JAMMING])
        obs[i, j + 2] = float(I[i, SAT])
        obs[i, j + 3] = float(I[i, DESYNC])
        obs[i, j + 4] = time
        j += 5
    else:  # channel
        hist = ipar[I_HISTORY]
        for a in range(hist):
            obs[i, j] = F[i, base + E_HIST + a]
            j += 1
        la = I[i, LAST_ATT]
        if la < 0:
            obs[i, j] = 1.0
        else:
            obs[i, j] = since_feature(float(k - la), fpar[F_LOGH])
        j += 1
        if fd:
            obs[i, j] = b1
            obs[i, j + 1] = b2
            j += 2
        if run_max > 0:
            obs[i, j] = b3
            j += 1
        if sleep_min >= 0:
            obs[i, j] = b4
            j += 1
        obs[i, j] = time
        j += 1


@kernel
def attacker_observe(F: FloatArray, I: np.ndarray, fpar: FloatArray,  # noqa: E741
                     ipar: np.ndarray, obs: np.ndarray,
                     rows: np.ndarray) -> None:  # pragma: no cover - compiled
    """Observations (and budget masks) of ``rows``."""
    for i in rows:
        _observe_row(i, F, I, fpar, ipar, obs)


@kernel(inline=True)
def _inside(EV_KEY: np.ndarray, i: int, p: int, k: int) -> int:  # pragma: no cover - compiled
    """How many switches fall strictly inside period ``k`` of row ``i``: the events from ``p``
    (the next not applied) with key ``2 k + 1``."""
    n, key = 0, 2 * k + 1
    while p + n < EV_KEY.shape[1] and EV_KEY[i, p + n] == key:
        n += 1
    return n


@kernel(inline=True)
def _next_key(EV_KEY: np.ndarray, i: int, p: int) -> float:  # pragma: no cover - compiled
    """The key of row ``i``'s event ``p`` as a float (:data:`NO_EVENT` past the last)."""
    return float(EV_KEY[i, p]) if p < EV_KEY.shape[1] else float(NO_EVENT)


@kernel(inline=True)
def _quadratic_cost(i: int, F: FloatArray, n: int, par: FloatArray, q0: int,
                    clip: float) -> float:  # pragma: no cover - compiled
    """``min(x' Q x, clip)`` of row ``i``'s state (``Q`` row-major in ``par[q0:]``), NaN or huge
    entries as ``-1e100`` (:func:`swq_gym.envs.rows.quadratic`; the quadratic reward terms)."""
    qf = 0.0
    for a in range(n):
        xa = min(max(F[i, a], -1e100), 1e100) if F[i, a] == F[i, a] else -1e100
        for b in range(n):
            xb = min(max(F[i, b], -1e100), 1e100) if F[i, b] == F[i, b] else -1e100
            qf += xa * par[q0 + a * n + b] * xb
    return qf if qf <= clip else clip


@kernel  # not inlined: compiled once, called by the attacker and the defender steps
def _step_row(i: int, F: FloatArray, AUX: FloatArray, I: np.ndarray,  # noqa: E741
              HIST: FloatArray,
              EV_KEY: np.ndarray, EV_MODE: np.ndarray, EV_OFFSET: FloatArray, LOST: np.ndarray, mats: FloatArray,
              gam: FloatArray, fpar: FloatArray, ipar: np.ndarray, GT: FloatArray,
              FT: FloatArray, act: np.ndarray, outf: FloatArray, outb: np.ndarray,
              S: FloatArray) -> None:  # pragma: no cover
    """One active row: budget, period, what it reports (the observation follows in
    :func:`_attacker_step`'s second loop)."""
    n = ipar[0]
    base = env_base(n)
    tau = fpar[F_TAU]
    fd = ipar[I_BUDGET] == 1
    hist = ipar[I_HISTORY]
    growth = ipar[I_REWARD] == 0
    # --- the budget (FrequencyDurationBudget.allowed_with / advance_with)
    want = act[i] == 1
    jamming = I[i, JAMMING] == 1
    allowed = I[i, ALLOWED] == 1
    jam = want and allowed
    blocked = want and not allowed
    I[i, BLOCKED] = 1 if blocked else 0
    I[i, JAM] = 1 if jam else 0
    outb[1, i], outb[2, i] = blocked, jam
    if fd:
        F[i, base + E_TOKF] = frequency_tokens_after(F[i, base + E_TOKF], jam, jamming, tau,
                                                     fpar[F_TAU_D], fpar[F_N0])
        F[i, base + E_TOKD] = duration_tokens_after(F[i, base + E_TOKD], jam, tau, fpar[F_T],
                                                    fpar[F_KAPPA])
    if ipar[I_RUN_MAX] > 0:  # MaxLengthBudget / IntermittentBudget.advance_with
        I[i, JAM_RUN] = run_after(I[i, JAM_RUN], jam)
    if ipar[I_SLEEP_MIN] >= 0:
        I[i, JAM_SLEEP] = sleep_after(I[i, JAM_SLEEP], jam)
    I[i, JAMMING] = 1 if jam else 0
    # --- the period
    k = I[i, PERIOD]
    p = I[i, EVP]
    nxt = F[i, base + E_NEXT]
    nins = _inside(EV_KEY, i, p, k) if nxt == 2 * k + 1 else 0
    mode = I[i, PLANT]
    mode_end = EV_MODE[i, p + nins - 1] if nins > 0 else mode
    if ipar[I_KIND] == KIND_S1:
        xn = s1_period(i, F, AUX, I, HIST, jam, mode, I[i, AT] == 1, nins, mode_end, EV_OFFSET,
                       EV_MODE, p, mats, gam, fpar, ipar, GT, FT, S)
    elif ipar[I_KIND] >= KIND_S4_TT:
        xn = s4_period(i, F, I, HIST, jam, mode, I[i, AT] == 1, nins, EV_OFFSET, EV_MODE, p,
                       mats, gam, fpar, ipar, GT, FT, S)
    else:
        xn = origin_period(i, F, I, HIST, jam, mode, I[i, AT] == 1, nins, mode_end, EV_OFFSET,
                           EV_MODE, p, mats, gam, fpar, ipar, GT, FT, S)
    # --- the plan moves to t_{k+1} (ModePlan.advance): the switches inside, then one exactly
    # at t_{k+1}
    if nins > 0:
        I[i, PLANT] = mode_end
        F[i, base + E_LAST_T] = k * tau + EV_OFFSET[i, p + nins - 1]
        p += nins
        nxt = _next_key(EV_KEY, i, p)
    if nxt == 2 * (k + 1):
        I[i, PLANT] = EV_MODE[i, p]
        F[i, base + E_LAST_T] = (k + 1) * tau
        I[i, AT] = 1
        p += 1
        nxt = _next_key(EV_KEY, i, p)
    else:
        I[i, AT] = 0
    I[i, EVP] = p
    F[i, base + E_NEXT] = nxt
    # --- what the row reports (BatchedAttackerRows.step)
    prev = F[i, base + E_LOGN]
    F[i, base + E_NORM] = xn
    F[i, base + E_LOGN] = log_norm(xn)
    desync = (not jam) and I[i, UNIFORM] == 0
    I[i, DESYNC] = 1 if desync else 0
    for a in range(hist - 1):
        F[i, base + E_HIST + a] = F[i, base + E_HIST + 1 + a]
    if hist > 0:
        F[i, base + E_HIST - 1 + hist] = 0.0 if jam else 1.0
    if jam and not jamming:
        I[i, LAST_ATT] = k
    if jam:
        LOST[k, i] = True
    if growth:
        t_base = F[i, base + E_LOGN] - prev
    else:
        t_base = tau * _quadratic_cost(i, F, n, fpar, F_Q, fpar[F_QCLIP])
    t_sat = fpar[F_SAT] if I[i, SAT] == 1 else 0.0
    t_des = fpar[F_DES] if desync else 0.0
    t_jam = -fpar[F_JAM] if jam else 0.0
    stop = I[i, STOP]
    term = stop != STOP_NONE
    I[i, TERM] = 1 if term else 0
    outb[0, i] = term
    t_div = fpar[F_DIV] if stop == STOP_DIVERGED or stop == STOP_OVERFLOW else 0.0
    outf[0, i] = t_base + t_sat + t_des + t_jam + t_div
    outf[1, i], outf[2, i], outf[3, i] = t_base, t_sat, t_des
    outf[4, i], outf[5, i] = t_jam, t_div
    outf[6, i] = xn


@kernel(inline=True)
def _ready(F: FloatArray, I: np.ndarray, ipar: np.ndarray, active: np.ndarray,  # noqa: E741
           lo: int, hi: int) -> int:  # pragma: no cover - compiled
    """Whether the active rows of ``[lo, hi)`` can step (see :func:`_attacker_step`): 0, or the
    code of the first that cannot."""
    B = F.shape[0]
    corollary = ipar[3] == 1
    base = env_base(ipar[0])
    for i in range(lo, hi):
        if active[i] == 0:
            continue
        k = I[i, PERIOD]
        if k + 2 > I[i, WIDTH]:
            return i + 1
        if I[i, STOP] != STOP_NONE:
            return -(i + 1)
        if corollary and F[i, base + E_NEXT] == 2 * k + 1:
            return -(B + 1 + i)
    return 0


@kernel
def attacker_ready(F: FloatArray, I: np.ndarray, ipar: np.ndarray,  # noqa: E741
                   active: np.ndarray) -> int:  # pragma: no cover - compiled
    """The check :func:`attacker_step` makes before touching a row, over every row (the fused
    core makes it once before it steps row ranges from several threads)."""
    return _ready(F, I, ipar, active, 0, F.shape[0])


def _attacker_step(F: FloatArray, AUX: FloatArray, I: np.ndarray,  # noqa: E741
                   HIST: FloatArray, EV_KEY: np.ndarray, EV_MODE: np.ndarray, EV_OFFSET: FloatArray,
                   LOST: np.ndarray, mats: FloatArray, gam: FloatArray, fpar: FloatArray,
                   ipar: np.ndarray, GT: FloatArray, FT: FloatArray, act: np.ndarray,
                   active: np.ndarray, outf: FloatArray, outb: np.ndarray,
                   obs: np.ndarray, S: FloatArray, lo: int, hi: int,
                   check: bool) -> int:  # pragma: no cover - compiled
    """One env step of the rows ``[lo, hi)`` (see the module docstring), reported term-major
    (one contiguous row per quantity): ``outf`` (7, B) the reward, its five terms and
    ``||x(t_{k+1})||``; ``outb`` (3, B) bool: terminated, jam blocked, jam applied (rows not
    active: zeros, their norm unchanged). ``S`` is the scratch space of this call (calls on
    disjoint row ranges may run at once, each with its own ``S``; every row's result depends
    on that row alone). Returns 0, or, with ``check``, before touching any row: ``i + 1`` if
    row ``i``'s plan needs instant ``k + 1`` drawn, ``-(i + 1)`` if an active row has
    terminated, ``-(B + 1 + i)`` if S1-cor meets a switch inside a period (without ``check``
    the caller has made that check, :func:`attacker_ready`)."""
    base = env_base(ipar[0])
    if check:
        code = _ready(F, I, ipar, active, lo, hi)
        if code != 0:
            return code
    for i in range(lo, hi):
        if active[i] == 0:
            I[i, JAM] = 0
            I[i, BLOCKED] = 0
            I[i, TERM] = 0
            for a in range(6):
                outf[a, i] = 0.0
            outf[6, i] = F[i, base + E_NORM]
            outb[0, i] = outb[1, i] = outb[2, i] = False
        else:
            _step_row(i, F, AUX, I, HIST, EV_KEY, EV_MODE, EV_OFFSET, LOST, mats, gam, fpar, ipar, GT, FT, act,
                      outf, outb, S)
    for i in range(lo, hi):  # the observations, in a loop of their own (smaller code, faster)
        _observe_row(i, F, I, fpar, ipar, obs)
        for a in range(obs.shape[1]):  # a safety net: features are clipped to finite bounds
            if not math.isfinite(obs[i, a]):
                raise FloatingPointError("non-finite observation")
    return 0


#: one row after the other over ``[lo, hi)``. Several threads step disjoint ranges at once
#: (the GIL is released; :class:`swq_gym.envs.fused.FusedAttackerRows` with ``threads > 1``).
#: numba's own ``parallel=True`` with ``prange`` was slower on this 2-core machine at
#: B = 4096 (it needs the reference counting that the kernels go without).
attacker_step = kernel(_attacker_step)


# ---------------------------------------------------------------------------------------------
# The fused defender step: the defender's switch, the opponent's jam, budget, the period of
# each row and of its attack-free twin, the defender's reward and observation, in one call
# (the engine of swq_gym.envs.fused_defender.FusedDefenderRows). The rows are those of the fused
# attacker step (F, I, ... above; rows 0..B-1, their twins B..2B-1) stepped by _step_row; the
# defender's own per-row state is DF / DI, its parameters dpar / dipar.
# ---------------------------------------------------------------------------------------------

#: int columns of ``DI``: the demanded mode at t_k, the last lost and the last acknowledged
#: period (-1: none), a packet arrived since the last switch, the last packet arrived, the next
#: unused entry of the row's uniform draws ``U``, the plant mode over the last period, the mode
#: demanded at its start, whether the row switched / had its switch blocked / the twin stepped
D_DEMAND, D_LAST_LOSS, D_LAST_ACK, D_INFORMED, D_DELIVERED, D_UPTR, D_MODE, D_DEMAND_NOW, \
    D_SWITCHED, D_BLOCKED, D_TWIN_RAN = range(11)
N_DEF_INT = 11
#: float columns of ``DF``: the time of the last switch (-inf: the first switch need not wait)
D_LAST_SW = 0
N_DEF_FLOAT = 1
#: ``dpar``: the dwell threshold (features.dwell_threshold), tau_d, the reward weights, the
#: random opponent's probabilities, the full observation's state scale, the quadratic reward's
#: clip, then Q row-major
(DP_DWELL, DP_TAU_D, DP_STATE_W, DP_LAG_W, DP_SWITCH_COST, DP_SAT_PEN, DP_DIV_PEN, DP_P_START,
 DP_P_CONT, DP_SCALE, DP_CLIP, DP_Q) = range(12)
#: ``dipar``: the opponent's code and its integer parameters, the reward's state term, the
#: observation preset, the ACK (Network i), the ACKs observed, twinned (reward="excess")
(DI_OPP, DI_PERIOD, DI_DURATION, DI_OFFSET, DI_LEAD, DI_REWARD, DI_OBS, DI_ACK, DI_H,
 DI_TWINNED) = range(10)
#: opponent codes (swq_gym.envs.opponents): none, greedy (and max-duration-first), periodic,
#: random, switch-aware
OPP_NONE, OPP_GREEDY, OPP_PERIODIC, OPP_RANDOM, OPP_SWITCH_AWARE = range(5)
#: state terms of the defender's reward (DI_REWARD)
DR_GROWTH, DR_EXCESS, DR_QUADRATIC = range(3)


@kernel(inline=True)
def _opponent_wants(i: int, F: FloatArray, I: np.ndarray, fpar: FloatArray,  # noqa: E741
                    DF: FloatArray, DI: np.ndarray, U: FloatArray, dpar: FloatArray,
                    dipar: np.ndarray) -> bool:  # pragma: no cover - compiled
    """Whether row ``i``'s scripted opponent wants to jam period ``k`` (before the budget),
    from the state at ``t_k`` before the defender's switch: ``act`` of
    :class:`~swq_gym.envs.opponents.NoAttack`, ``GreedyAttack``, ``PeriodicAttack``,
    ``RandomAttack`` (the row's next uniform draw ``U[i, D_UPTR]``) or ``SwitchAwareAttack``."""
    code = dipar[DI_OPP]
    k = I[i, PERIOD]
    if code == OPP_GREEDY:
        return I[i, ALLOWED] == 1
    if code == OPP_PERIODIC:
        return periodic_wants(k, dipar[DI_OFFSET], dipar[DI_PERIOD], dipar[DI_DURATION])
    if code == OPP_RANDOM:
        u = U[i, DI[i, D_UPTR]]
        DI[i, D_UPTR] += 1
        return random_wants(u, I[i, JAMMING] == 1, dpar[DP_P_START], dpar[DP_P_CONT])
    if code == OPP_SWITCH_AWARE:
        tau = fpar[F_TAU]
        return switch_aware_wants(I[i, CTRL_MODE] != I[i, PLANT], k * tau - DF[i, D_LAST_SW],
                                  dpar[DP_TAU_D], dipar[DI_LEAD], tau)
    return False


@kernel(inline=True)
def _defender_observe_row(i: int, F: FloatArray, I: np.ndarray, fpar: FloatArray,  # noqa: E741
                          ipar: np.ndarray, DF: FloatArray, DI: np.ndarray, dpar: FloatArray,
                          dipar: np.ndarray, dobs: np.ndarray) -> None:  # pragma: no cover
    """Row ``i``'s defender observation (the layouts of ``DefenderRealisticObs`` and
    ``DefenderObs``, :mod:`swq_gym.envs.rows`) and its budget mask ``I[i, ALLOWED]``."""
    n, m = ipar[0], ipar[1]
    base = env_base(n)
    tau = fpar[F_TAU]
    k = I[i, PERIOD]
    allowed, _b1, _b2, _b3, _b4 = _budget_left(i, F, I, fpar, ipar)
    I[i, ALLOWED] = 1 if allowed else 0
    ack = dipar[DI_ACK] == 1
    plant, demand = I[i, PLANT], DI[i, D_DEMAND]
    last = DF[i, D_LAST_SW]
    j = 0
    if dipar[DI_OBS] == 0:  # realistic
        if ack:
            for a in range(dipar[DI_H]):
                dobs[i, j] = F[i, base + E_HIST + a]
                j += 1
            for col in (D_LAST_LOSS, D_LAST_ACK):
                lk = DI[i, col]
                dobs[i, j] = 1.0 if lk < 0 else since_feature(float(k - 1 - lk), fpar[F_LOGH])
                j += 1
            dobs[i, j] = float(DI[i, D_INFORMED])
            j += 1
    else:  # full
        scale = dpar[DP_SCALE]
        for a in range(n):
            dobs[i, j] = log_scaled(F[i, a], scale)
            j += 1
    j = _onehot(dobs, i, j, plant, m)
    j = _onehot(dobs, i, j, demand, m)
    if dipar[DI_OBS] == 1 and ack:
        j = _onehot(dobs, i, j, I[i, CTRL_MODE], m)
    dobs[i, j] = since_switch(k, tau, last, dpar[DP_TAU_D])
    dobs[i, j + 1] = 1.0 if dwell_kept(k, tau, last, dpar[DP_DWELL]) else 0.0
    j += 2
    if dipar[DI_OBS] == 1:
        if ack:
            dobs[i, j] = float(DI[i, D_DELIVERED])
            j += 1
        dobs[i, j] = range_feature(F[i, 2 * n])
        j += 1
    dobs[i, j] = time_feature(k, fpar[F_HORIZON])
    for a in range(dobs.shape[1]):  # a safety net: features are clipped to finite bounds
        if not math.isfinite(dobs[i, a]):
            raise FloatingPointError("non-finite observation")


@kernel
def defender_observe(F: FloatArray, I: np.ndarray, fpar: FloatArray,  # noqa: E741
                     ipar: np.ndarray, DF: FloatArray, DI: np.ndarray, dpar: FloatArray,
                     dipar: np.ndarray, dobs: np.ndarray,
                     rows: np.ndarray) -> None:  # pragma: no cover - compiled
    """Defender observations (and budget masks) of ``rows``."""
    for i in rows:
        _defender_observe_row(i, F, I, fpar, ipar, DF, DI, dpar, dipar, dobs)


@kernel(inline=True)
def _defender_ready(I: np.ndarray, DI: np.ndarray, U: FloatArray,  # noqa: E741
                    dipar: np.ndarray, active: np.ndarray, lo: int,
                    hi: int) -> int:  # pragma: no cover - compiled
    """Whether the active rows of ``[lo, hi)`` can step: 0, ``i + 1`` if row ``i`` needs instant
    ``k + 1`` drawn (the mission, the traces) or new uniform draws, ``-(i + 1)`` if it has
    terminated."""
    random_opp = dipar[DI_OPP] == OPP_RANDOM
    M = U.shape[1]
    for i in range(lo, hi):
        if active[i] == 0:
            continue
        if I[i, PERIOD] + 2 > I[i, WIDTH] or (random_opp and DI[i, D_UPTR] >= M):
            return i + 1
        if I[i, STOP] != STOP_NONE:
            return -(i + 1)
    return 0


@kernel
def defender_ready(I: np.ndarray, DI: np.ndarray, U: FloatArray,  # noqa: E741
                   dipar: np.ndarray, active: np.ndarray) -> int:  # pragma: no cover - compiled
    """The check :func:`defender_step` makes before touching a row, over every row (made once
    before row ranges step on several threads)."""
    return _defender_ready(I, DI, U, dipar, active, 0, DI.shape[0])


def _defender_step(F: FloatArray, AUX: FloatArray, I: np.ndarray,  # noqa: E741
                   HIST: FloatArray, EV_KEY: np.ndarray, EV_MODE: np.ndarray,
                   EV_OFFSET: FloatArray, LOST: np.ndarray, mats: FloatArray, gam: FloatArray,
                   fpar: FloatArray, ipar: np.ndarray, GT: FloatArray, FT: FloatArray,
                   act: np.ndarray, outf: FloatArray, outb: np.ndarray, S: FloatArray,
                   DF: FloatArray, DI: np.ndarray, MODE: np.ndarray, U: FloatArray,
                   dpar: FloatArray, dipar: np.ndarray, dact: np.ndarray, active: np.ndarray,
                   dout: FloatArray, doutb: np.ndarray, dobs: np.ndarray, lo: int, hi: int,
                   check: bool) -> int:  # pragma: no cover - compiled
    """One defender env step of rows ``[lo, hi)`` and their twins (``B + i``; ``B`` =
    ``DI.shape[0]``; twins only with ``dipar[DI_TWINNED]``), as
    :meth:`swq_gym.envs.rows.DefenderRows.step`:

    1. the switch: ``dact[i] == 1`` where the dwell time is kept (features.dwell_kept) and the
       demanded mode differs from the plant's; else held, and blocked if ``dact`` asked;
    2. the opponent's wish (:func:`_opponent_wants`, from the state before the switch); the
       budget and the period are :func:`_step_row`'s (the attacker step's: the switch is one
       exactly at ``t_k``), the row's twin steps the same period in the same mode with every
       packet delivered (a stopped twin no more);
    3. the ACK records, the demand at ``t_{k+1}`` (``MODE[k + 1, i]``), the reward's five
       terms (``dout`` (6, B): reward, state, lag, switch, saturation, divergence; ``doutb``
       (4, B): terminated, switch blocked, switched, jammed) and the observation.

    Returns 0, or (``check``) before touching any row: ``i + 1`` if row ``i`` needs instant
    ``k + 1`` drawn or new uniform draws, ``-(i + 1)`` if it has terminated."""
    B = DI.shape[0]
    n = ipar[0]
    tau = fpar[F_TAU]
    twinned = dipar[DI_TWINNED] == 1
    if check:
        code = _defender_ready(I, DI, U, dipar, active, lo, hi)
        if code != 0:
            return code
    for i in range(lo, hi):  # the switch and the opponent's wish, at t_k
        if active[i] == 0:
            continue
        k = I[i, PERIOD]
        demand = DI[i, D_DEMAND]
        ok = switch_allowed(k, tau, DF[i, D_LAST_SW], dpar[DP_DWELL], demand, I[i, PLANT])
        want = dact[i] == 1
        sw = want and ok
        DI[i, D_SWITCHED] = 1 if sw else 0
        DI[i, D_BLOCKED] = 1 if want and not sw else 0
        act[i] = 1 if _opponent_wants(i, F, I, fpar, DF, DI, U, dpar, dipar) else 0
        DI[i, D_DEMAND_NOW] = demand
        if sw:
            I[i, PLANT] = demand
            DF[i, D_LAST_SW] = k * tau
            F[i, env_base(n) + E_LAST_T] = k * tau
            DI[i, D_INFORMED] = 0
        I[i, AT] = 1 if sw else 0
        DI[i, D_MODE] = I[i, PLANT]
        if twinned:
            t = B + i
            I[t, PLANT] = I[i, PLANT]
            I[t, AT] = I[i, AT]
            act[t] = 0
            DI[i, D_TWIN_RAN] = 1 if I[t, STOP] == STOP_NONE else 0
    for i in range(lo, hi):  # the periods: the rows, then their running twins
        if active[i] == 1:
            _step_row(i, F, AUX, I, HIST, EV_KEY, EV_MODE, EV_OFFSET, LOST, mats, gam, fpar,
                      ipar, GT, FT, act, outf, outb, S)
    if twinned:
        for i in range(lo, hi):
            if active[i] == 1 and DI[i, D_TWIN_RAN] == 1:
                _step_row(B + i, F, AUX, I, HIST, EV_KEY, EV_MODE, EV_OFFSET, LOST, mats, gam,
                          fpar, ipar, GT, FT, act, outf, outb, S)
    rw = dipar[DI_REWARD]
    for i in range(lo, hi):  # the records, the reward, the observation
        if active[i] == 0:
            for a in range(6):
                dout[a, i] = 0.0
            for a in range(4):
                doutb[a, i] = False
            _defender_observe_row(i, F, I, fpar, ipar, DF, DI, dpar, dipar, dobs)
            continue
        k0 = I[i, PERIOD] - 1
        jam = I[i, JAM] == 1
        if jam:
            DI[i, D_LAST_LOSS] = k0
        else:
            DI[i, D_LAST_ACK] = k0
            DI[i, D_INFORMED] = 1
        DI[i, D_DELIVERED] = 0 if jam else 1
        DI[i, D_DEMAND] = MODE[k0 + 1, i]
        if rw == DR_QUADRATIC:
            t_state = -dpar[DP_STATE_W] * tau * _quadratic_cost(i, F, n, dpar, DP_Q,
                                                                 dpar[DP_CLIP])
        else:
            g = outf[1, i]  # the row's log growth (_step_row's growth term)
            if rw == DR_EXCESS and DI[i, D_TWIN_RAN] == 1:
                g -= outf[1, B + i]  # its twin's
            t_state = -dpar[DP_STATE_W] * g
        t_lag = -dpar[DP_LAG_W] * tau if DI[i, D_MODE] != DI[i, D_DEMAND_NOW] else 0.0
        t_sw = -dpar[DP_SWITCH_COST] if DI[i, D_SWITCHED] == 1 else 0.0
        t_sat = -dpar[DP_SAT_PEN] if I[i, SAT] == 1 else 0.0
        term = I[i, STOP] != STOP_NONE
        t_div = -dpar[DP_DIV_PEN] if term else 0.0
        dout[0, i] = t_state + t_lag + t_sw + t_sat + t_div
        dout[1, i], dout[2, i], dout[3, i] = t_state, t_lag, t_sw
        dout[4, i], dout[5, i] = t_sat, t_div
        doutb[0, i] = term
        doutb[1, i] = DI[i, D_BLOCKED] == 1
        doutb[2, i] = DI[i, D_SWITCHED] == 1
        doutb[3, i] = jam
        _defender_observe_row(i, F, I, fpar, ipar, DF, DI, dpar, dipar, dobs)
    return 0


#: the defender's rows ``[lo, hi)`` with their twins, one after the other (several threads may
#: step disjoint ranges at once, as :data:`attacker_step`'s)
defender_step = kernel(_defender_step)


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
                active: np.ndarray, lo: int, hi: int) -> int:  # pragma: no cover - compiled
    """Period ``[t_k, t_{k+1})`` of every row of ``[lo, hi)`` that has not stopped (the rows of
    :func:`attacker_step`'s layout, without its env columns): packet ``k`` jammed if
    ``lost[i]``, plant mode ``mode[i]`` = sigma(t_k), a switch exactly at ``t_k`` if ``at[i]``,
    and ``nins[i]`` switches strictly inside at the offsets ``INS_OFFSET[i, s]`` to the modes
    ``INS_MODE[i, s]`` (the caller has checked them: offsets in ``[0, tau_s]`` in order, modes
    in range). The period is :func:`s1_period`, :func:`origin_period` or :func:`s4_period`
    (``ipar[I_KIND]``), each row's inputs handed to it as its switch events from entry 0; the
    offset the encoder quantized at ``t_k`` (scratch row 0 of ``S``, which the period leaves as
    it quantized it) is written into column ``i`` of ``OFFSET`` (n, B). Stopped rows and rows
    not ``active`` are left alone. Returns the number of rows stepped."""
    n = ipar[0]
    kind = ipar[I_KIND]
    stepped = 0
    for i in range(lo, hi):
        if I[i, STOP] != STOP_NONE or not active[i]:
            continue
        ni = nins[i]
        md = mode[i]
        mode_end = INS_MODE[i, ni - 1] if ni > 0 else md
        if kind == KIND_S1:
            s1_period(i, F, AUX, I, HIST, lost[i], md, at[i], ni, mode_end, INS_OFFSET,
                      INS_MODE, 0, mats, gam, fpar, ipar, GT, FT, S)
        elif kind >= KIND_S4_TT:
            s4_period(i, F, I, HIST, lost[i], md, at[i], ni, INS_OFFSET, INS_MODE, 0, mats,
                      gam, fpar, ipar, GT, FT, S)
        else:
            origin_period(i, F, I, HIST, lost[i], md, at[i], ni, mode_end, INS_OFFSET,
                          INS_MODE, 0, mats, gam, fpar, ipar, GT, FT, S)
        for j in range(n):
            OFFSET[j, i] = S[0, j]
        stepped += 1
    return stepped
