"""Exact period maps of the sampled loops (matrix exponentials of block matrices).

Active loop (Strategies 1-2). The controller's predictor (equ_pre_state) runs in the controller
mode ``q = sigma-hat``; the plant in ``p = sigma(t)``. With ``z = [x; xhat]`` this is the paper's
``calA_pq = [[A_p, B_p K_q], [0, A_q + B_q K_q]]`` (equ_asy_error_asy). We integrate the
equivalent coordinates ``[x; e]`` with ``e = x - xhat`` (equ_error):

    x' = (A_p + B_p K_q) x - B_p K_q e
    e' = (Abar_pq - Abar_qq) x + (Abar_qq - B_p K_q) e,      Abar_pq = A_p + B_p K_q.

For ``p == q`` the ``x -> e`` block is exactly zero and ``e' = A_p e`` (equ_edot); the map keeps
that zero exactly, so ``e`` keeps its *relative* precision however small the quantizer range gets
(a predictor-centred quantizer needs ``x - xhat`` far below ``eps * ||x||``).

Passive loop (Strategies 3-4): ``z = [x; u]`` with ``u`` held (ZOH), generator
``[[A_p, B_p], [0, 0]]``; ``u = K_q c_k`` when the packet arrives and ``u = 0`` when it is lost.

A period ``[t_k, t_{k+1})`` is split at every plant switch inside it (real offsets, no grid).
Maps are cached per (plant-mode segments, controller mode): a period without a switch is a
table look-up, no ``expm`` in the hot path.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.linalg import expm

from ._types import FloatArray
from .errors import ModelError
from .model import SwitchedSystem

Segments = tuple[tuple[int, float], ...]  # ((plant mode, duration), ...) covering one period


def abar(system: SwitchedSystem, p: int, q: int) -> FloatArray:
    """``Abar_pq = A_p + B_p K_q`` (equ_x_dot)."""
    mp, mq = system.modes[p], system.modes[q]
    return mp.A + mp.B @ mq.K


def cal_A(system: SwitchedSystem, p: int, q: int) -> FloatArray:
    """``calA_pq`` of (equ_asy_error_asy) for ``z = [x; xhat]``."""
    mp, mq = system.modes[p], system.modes[q]
    n = system.n_x
    out = np.zeros((2 * n, 2 * n))
    out[:n, :n] = mp.A
    out[:n, n:] = mp.B @ mq.K
    out[n:, n:] = mq.A + mq.B @ mq.K
    return out


def cal_A_hat(system: SwitchedSystem, q: int) -> FloatArray:
    """``calA-hat_q = blockdiag(Abar_qq, Abar_qq)`` (Lemma 1, Case 3 proof)."""
    n = system.n_x
    a = abar(system, q, q)
    out = np.zeros((2 * n, 2 * n))
    out[:n, :n] = a
    out[n:, n:] = a
    return out


def active_generator_xe(system: SwitchedSystem, p: int, q: int) -> FloatArray:
    """Generator of ``[x; e]`` for plant ``p`` and controller ``q`` (derived from calA_pq)."""
    mp, mq = system.modes[p], system.modes[q]
    n = system.n_x
    BK = mp.B @ mq.K
    a_pq = mp.A + BK
    out = np.zeros((2 * n, 2 * n))
    out[:n, :n] = a_pq
    out[:n, n:] = -BK
    if p == q:
        out[n:, n:] = mp.A  # e' = A_p e exactly (equ_edot)
    else:
        a_qq = mq.A + mq.B @ mq.K
        out[n:, :n] = a_pq - a_qq
        out[n:, n:] = a_qq - BK
    return out


def active_generator_mismatch(plant: SwitchedSystem, model: SwitchedSystem, p: int,
                              q: int) -> FloatArray:
    """Generator of ``[x; e]`` when the true plant differs from the controller's model (the
    robustness option ``mismatch``, not in the paper): the plant flows ``x' = A'_p x + B'_p K_q
    xhat`` with its own ``(A'_p, B'_p)``, the predictor ``xhat' = (A_q + B_q K_q) xhat`` with the
    nominal model, so with ``e = x - xhat``

        x' = (A'_p + B'_p K_q) x - B'_p K_q e
        e' = (A'_p + B'_p K_q - Abar_qq) x + (Abar_qq - B'_p K_q) e.

    (The nominal :func:`active_generator_xe` is this with ``plant = model``.)"""
    mp, mq = plant.modes[p], model.modes[q]
    n = plant.n_x
    BK = mp.B @ mq.K
    a_pq = mp.A + BK
    a_qq = abar(model, q, q)
    out = np.zeros((2 * n, 2 * n))
    out[:n, :n] = a_pq
    out[:n, n:] = -BK
    out[n:, :n] = a_pq - a_qq
    out[n:, n:] = a_qq - BK
    return out


def passive_generator(system: SwitchedSystem, p: int) -> FloatArray:
    """Generator of ``[x; u]`` with ``u`` held: ``[[A_p, B_p], [0, 0]]``."""
    mp = system.modes[p]
    n, m = system.n_x, system.n_u
    out = np.zeros((n + m, n + m))
    out[:n, :n] = mp.A
    out[:n, n:] = mp.B
    return out


class Flows:
    """Cached exact maps for one system. ``active(segments, q)`` maps ``[x; e]`` over a period,
    ``passive(segments)`` maps ``[x; u]``. ``segments`` lists ``(plant mode, duration)``.

    ``model`` (robustness, not in the paper): the controller's and predictor's nominal system
    when ``system`` is a perturbed true plant (:func:`active_generator_mismatch`; the passive
    map needs only the plant). None (default): the plant is the model."""

    def __init__(self, system: SwitchedSystem, cache_size: int = 4096,
                 model: SwitchedSystem | None = None) -> None:
        self.system = system
        self.model = model
        self.n = system.n_x
        m = system.n_modes
        tau = system.tau_s
        if model is None:
            self._gen_active = [[active_generator_xe(system, p, q) for q in range(m)]
                                for p in range(m)]
        else:
            self._gen_active = [[active_generator_mismatch(system, model, p, q)
                                 for q in range(m)] for p in range(m)]
        self._gen_passive = [passive_generator(system, p) for p in range(m)]
        self._active_seg = lru_cache(maxsize=cache_size)(self._active_seg_uncached)
        self._passive_seg = lru_cache(maxsize=cache_size)(self._passive_seg_uncached)
        with np.errstate(over="ignore", invalid="ignore"):
            self.active_period = [[self._active_seg(p, q, tau) for q in range(m)]
                                  for p in range(m)]
            self.passive_period = [self._passive_seg(p, tau) for p in range(m)]
        for p in range(m):
            if not np.all(np.isfinite(self.passive_period[p])) or \
                    not all(np.all(np.isfinite(M)) for M in self.active_period[p]):
                raise ModelError(
                    f"system {system.name!r}: the period map of mode {p} (e^(A tau_s) with "
                    f"tau_s = {tau}) overflows; ||A[{p}]|| = "
                    f"{float(np.abs(system.modes[p].A).sum(axis=1).max()):.3g} is too large "
                    "for this sampling period")
        self._active_cache: dict[tuple[Segments, int], FloatArray] = {}
        self._passive_cache: dict[Segments, FloatArray] = {}
        self.cache_size = cache_size

    def _active_seg_uncached(self, p: int, q: int, dt: float) -> FloatArray:
        M = expm(self._gen_active[p][q] * dt)
        if p == q and self.model is None:
            M[self.n:, : self.n] = 0.0  # keep the exact decoupling e' = A_p e
        M.setflags(write=False)
        return M

    def _passive_seg_uncached(self, p: int, dt: float) -> FloatArray:
        M = expm(self._gen_passive[p] * dt)
        M.setflags(write=False)
        return M

    def active(self, segments: Segments, q: int) -> FloatArray:
        if len(segments) == 1:
            return self.active_period[segments[0][0]][q]
        key = (segments, q)
        M = self._active_cache.get(key)
        if M is None:
            M = np.eye(2 * self.n)
            for p, dt in segments:
                if dt > 0:
                    M = self._active_seg(p, q, dt) @ M
            if len(self._active_cache) < self.cache_size:
                self._active_cache[key] = M
        return M

    def passive(self, segments: Segments) -> FloatArray:
        if len(segments) == 1:
            return self.passive_period[segments[0][0]]
        M = self._passive_cache.get(segments)
        if M is None:
            M = np.eye(self.n + self.system.n_u)
            for p, dt in segments:
                if dt > 0:
                    M = self._passive_seg(p, dt) @ M
            if len(self._passive_cache) < self.cache_size:
                self._passive_cache[segments] = M
        return M


def segments_of(mode_at_start: int, inside: list[tuple[float, int]], tau_s: float) -> Segments:
    """Split ``[0, tau_s)`` at the switch offsets ``inside`` (``(offset, new mode)``)."""
    segs = []
    t, cur = 0.0, mode_at_start
    for off, mode in inside:
        segs.append((cur, off - t))
        t, cur = off, mode
    segs.append((cur, tau_s - t))
    return tuple(segs)


def zoh_matrices(system: SwitchedSystem, p: int, dt: float | None = None) -> tuple[FloatArray,
                                                                                 FloatArray]:
    """``(hat A_p^d, hat B_p^d) = (e^{A_p dt}, int_0^dt e^{A_p s} B_p ds)`` (table121)."""
    dt = system.tau_s if dt is None else dt
    M = expm(passive_generator(system, p) * dt)
    n = system.n_x
    return M[:n, :n].copy(), M[:n, n:].copy()
