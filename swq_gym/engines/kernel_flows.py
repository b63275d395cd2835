"""The compiled flows and linear algebra of the kernels: the plant over one period by its
tabulated map or, with switches inside, by :func:`_flow_segment` (a table of ``expm`` at the grid
``j h`` made by scipy, :func:`flow_tables`, times a short Taylor series for the rest; relative
error below 1e-14 against scipy's ``expm``, tests/test_kernels.py), the products
(:func:`_matvec`) and norms (:func:`_inf2`) the periods use (:mod:`.periods`)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy.linalg import expm

from .._numba_cache import kernel
from .._types import FloatArray
from .layout import (
    C_E,
    C_X,
    FP_H,
    FP_TAU,
    IP_DEGREE,
    IP_L,
    IP_M,
    IP_N,
    column,
)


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
    n, m = ipar[IP_N], ipar[IP_M]
    n2 = 2 * n
    cx, ce = column(n, C_X), column(n, C_E)
    for j in range(n):  # [x; e] (or [x; u])
        S[6, j] = F[i, cx + j]
        S[6, n + j] = F[i, ce + j]
    if nins == 0:  # the tabulated period map
        _matvec(mats, o_flow + mode * m + q, n2, S, 6, 0, S, 7, 0)
    else:  # a switch inside: the segments (zero-length ones skipped), in order
        h, L, deg = fpar[FP_H], ipar[IP_L], ipar[IP_DEGREE]
        tau = fpar[FP_TAU]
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
        F[i, cx + j] = S[7, j]
    if write_e:
        for j in range(n):
            F[i, ce + j] = S[7, n + j]
