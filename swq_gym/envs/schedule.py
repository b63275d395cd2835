"""Per-period mode plans for one episode, drawn from the episode's one generator.

A :class:`ModePlan` turns a switching law of :mod:`swq_gym.timing` (random with dwell, Corollary
1's grid rule, periodic, none, or a given :class:`~swq_gym.timing.SwitchingSignal`) into what
:meth:`swq_gym.loop.ClosedLoop.step` needs per period: the mode at ``t_k``, the switches strictly
inside ``[t_k, t_{k+1})`` as ``(offset, new mode)``, and whether a switch falls exactly on
``t_k`` - the same reading as :meth:`SwitchingSignal.periods` (tests pin the two together), but
walked with a cursor, one period at a time, instead of materialised for the whole horizon.

The signal is drawn chunk by chunk, each chunk ``max(horizon, 4 tau_d (1 + spread) / tau_s)``
periods long. On ``[0, t_end)`` the first chunk is exactly what the timing function gives for
``[0, t_end)`` (its draws are sequential, so a longer run agrees on the shorter one). Only an env
stepped past its first chunk (no TimeLimit) draws more; each further chunk starts with one fresh
dwell from the chunk start, so the dwell time holds across chunks (the gap that straddles a
boundary is between ``tau_d`` and about ``2 tau_d (1 + spread)``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .._types import FloatArray, IntArray
from ..engines.kernels import NO_EVENT  # the key after a row's last event (the kernel's)
from ..timing import (
    GRID_TOL,
    SwitchingSignal,
    check_random_switching,
    corollary1_switching,
    periodic_switching,
    random_switching,
    sample_index,
)

_NO_SWITCH: list[tuple[float, int]] = []  # shared, never mutated


class ModePlan:
    """sigma(t) of one episode, walked period by period (see the module docstring).

    ``current()`` gives period ``k``'s ``(mode at t_k, switches inside, switch exactly at t_k)``;
    ``advance()`` moves to ``t_{k+1}``. ``mode`` is sigma(t_k) and ``last_switch_t`` the time of
    the last switch at or before ``t_k`` (0.0 before the first).
    """

    def __init__(self, kind: str | SwitchingSignal, tau_d: float, tau_s: float, chunk: int,
                 n_modes: int, initial_mode: int, rng: np.random.Generator,
                 spread: float = 0.5, first: SwitchingSignal | None = None) -> None:
        """``first``: the first chunk's signal, already drawn from ``rng`` (as
        :meth:`_chunk_signal` would have drawn it; :func:`draw_random_chunks` does so for many
        plans at once); later chunks are drawn here."""
        self.kind = kind
        self.tau_d, self.tau_s = tau_d, tau_s
        self.chunk = self.chunk_periods(chunk, tau_d, tau_s, spread)
        self._first = first
        self.n_modes, self.initial_mode, self.spread = n_modes, initial_mode, spread
        self.rng = rng
        self.times: list[float] = []
        self.modes: list[int] = []
        self._inside: dict[int, list[tuple[float, int]]] = {}
        self._grid: dict[int, int] = {}
        self._end = 0  # periods [0, _end) are drawn
        self._mode_at_end = initial_mode  # sigma at instant _end
        self.k = 0
        self.mode = initial_mode
        self.on_grid = False
        self.last_switch_t = 0.0
        self._extend()

    @staticmethod
    def chunk_periods(chunk: int, tau_d: float, tau_s: float, spread: float) -> int:
        """Periods per drawn chunk: ``max(chunk, 4 tau_d (1 + spread) / tau_s)``."""
        return max(int(chunk), math.ceil(4 * tau_d * (1 + spread) / tau_s - 1e-9))

    @property
    def drawn_periods(self) -> int:
        """Periods of the signal drawn so far (a multiple of ``chunk``)."""
        return self._end

    def current(self) -> tuple[int, list[tuple[float, int]], bool]:
        """Period ``k``: ``(sigma(t_k), [(offset, new mode), ...] inside it, switch at t_k)``."""
        if self.k >= self._end:
            self._extend()
        return self.mode, self._inside.get(self.k, _NO_SWITCH), self.on_grid

    def advance(self) -> None:
        """Move from ``t_k`` to ``t_{k+1}``."""
        k = self.k
        if k >= self._end:
            self._extend()
        inside = self._inside.pop(k, None)
        if inside:
            self.mode = inside[-1][1]
            self.last_switch_t = k * self.tau_s + inside[-1][0]
        self.k = k = k + 1
        g = self._grid.pop(k, None)
        self.on_grid = g is not None
        if g is not None:
            self.mode = g
            self.last_switch_t = k * self.tau_s

    def _chunk_signal(self, first: bool, cur: int) -> SwitchingSignal:
        if first and self._first is not None:
            return self._first
        length = self.chunk * self.tau_s
        kind = self.kind
        if isinstance(kind, SwitchingSignal):
            if first:
                return kind
            kind = "none"
        if kind == "random":
            return random_switching(self.tau_d, length, self.rng, n_modes=self.n_modes,
                                    initial_mode=cur, spread=self.spread)
        if kind == "corollary":
            return corollary1_switching(self.tau_d, length, self.tau_s, n_modes=self.n_modes,
                                        initial_mode=cur, rng=self.rng)
        if kind == "periodic":
            return periodic_switching(self.tau_d, length, n_modes=self.n_modes,
                                      initial_mode=cur)
        return SwitchingSignal(cur, np.empty(0), np.empty(0, dtype=np.int64))

    def _extend(self) -> None:
        k0 = self._end
        first = k0 == 0
        # the mode at instant k0 (the grid switch at k0, if any, is already in self.mode)
        cur = self._mode_at_end
        sig = self._chunk_signal(first, cur)
        K, tau = self.chunk, self.tau_s
        mode = cur
        for ts, m in zip(sig.times.tolist(), sig.modes.tolist()):
            ks = sample_index(ts, tau)
            on = abs(ts - ks * tau) <= GRID_TOL * tau
            if ks > K or (ks == K and not on):
                break  # a given signal may run past its chunk: later chunks hold the mode
            if on:
                self._grid[k0 + ks] = int(m)
            else:
                self._inside.setdefault(k0 + ks, []).append((ts - ks * tau, int(m)))
            self.times.append(k0 * tau + ts)
            self.modes.append(int(m))
            mode = int(m)
        self._mode_at_end = mode
        self._end = k0 + K

    def switch_events(self) -> list[tuple[int, int, float, bool]]:
        """The drawn switches as ``(first instant in the new mode, new mode, switch time, at a
        sampling instant)``, in the order :meth:`advance` applies them (at one instant: a switch
        inside the period before it first, then one exactly on the grid)."""
        tau = self.tau_s
        events = [(k + 1, ins[-1][1], k * tau + ins[-1][0], False)
                  for k, ins in self._inside.items() if ins]
        events += [(k, m, k * tau, True) for k, m in self._grid.items() if k >= 1]
        events.sort(key=lambda e: (e[0], e[3]))
        return events

    def signal(self, k: int) -> SwitchingSignal:
        """The switches up to instant ``t_k`` (for traces and rendering)."""
        t = k * self.tau_s * (1 + GRID_TOL) + GRID_TOL * self.tau_s
        n = int(np.searchsorted(np.asarray(self.times), t, side="right")) if self.times else 0
        return SwitchingSignal(self.initial_mode, np.asarray(self.times[:n], dtype=np.float64),
                               np.asarray(self.modes[:n], dtype=np.int64))


def draw_random_chunks(rngs: list[np.random.Generator], tau_d: float, t_end: float,
                       initial_mode: int, spread: float) -> tuple[list[list[float]], FloatArray,
                                                                  IntArray, IntArray]:
    """The first chunk of ``random`` switching between two modes for every generator of
    ``rngs``, exactly as :func:`~swq_gym.timing.random_switching` draws it (the same calls
    ``rng.random()`` in the same order, so each generator ends in the same state), without
    building a signal per row. Returns the switch times per row, and all of them flat:
    ``(times per row, times, row of each, new mode of each)``; the modes alternate from
    ``initial_mode``, as :func:`~swq_gym.timing._next_mode` makes them for two modes."""
    check_random_switching(tau_d, t_end, spread)
    per_row: list[list[float]] = []
    for rng in rngs:
        rand = rng.random
        times: list[float] = []
        t = 0.0
        while True:
            t += tau_d * (1.0 + spread * rand())
            if t >= t_end:
                break
            times.append(t)
        per_row.append(times)
    counts = np.fromiter((len(v) for v in per_row), dtype=np.int64, count=len(per_row))
    flat = np.fromiter((t for v in per_row for t in v), dtype=np.float64,
                       count=int(counts.sum()))
    row = np.repeat(np.arange(len(per_row)), counts)
    j = np.arange(flat.size) - np.repeat(np.cumsum(counts) - counts, counts)
    return per_row, flat, row, alternating_modes(initial_mode, j)


def alternating_modes(initial_mode: int, j: IntArray) -> IntArray:
    """The new mode of switch ``j`` (0, 1, ...) of two-mode switching from ``initial_mode``:
    :func:`~swq_gym.timing._next_mode` for two modes goes to ``0 if cur > 0 else 1``, so the
    even switches go there and the odd ones back."""
    first_mode = 0 if initial_mode > 0 else 1
    return np.where(np.asarray(j) % 2 == 0, first_mode, 1 - first_mode).astype(np.int64)


# ---------------------------------------------------------------------------------------------
# Switch events of many rows, walked over rows
# ---------------------------------------------------------------------------------------------
def plan_events(plan: ModePlan) -> list[tuple[int, float, int]]:
    """A ModePlan's drawn switches as ``(key, offset, new mode)`` in the order
    :meth:`ModePlan.advance` applies them: key ``2 k`` for a switch exactly at ``t_k`` (offset
    0), ``2 k + 1`` for one inside period ``k``. A switch at ``t_0`` is never applied, so it is
    left out. The plan must not have been walked (``advance`` pops what it applied)."""
    ev = [(2 * k, 0.0, m) for k, m in plan._grid.items() if k >= 1]
    ev += [(2 * k + 1, off, m) for k, ins in plan._inside.items() for off, m in ins]
    ev.sort(key=lambda e: e[0])  # stable: the switches inside a period stay in order
    return ev


def lean_events(times: FloatArray, tau_s: float, chunk: int) -> tuple[np.ndarray, IntArray,
                                                                     FloatArray]:
    """:meth:`ModePlan._extend`'s reading of the switch times ``times`` of a first chunk of
    ``chunk`` periods, for all of them at once: ``(kept, key, offset)``, ``kept`` the switches
    that the plan applies (inside the chunk, or exactly at its end; not at ``t_0``), ``key`` and
    ``offset`` as in :func:`plan_events` (for every switch; read them at ``kept``)."""
    ks = np.floor(times / tau_s + GRID_TOL).astype(np.int64)  # sample_index, elementwise
    off = times - ks * tau_s
    on = np.abs(off) <= GRID_TOL * tau_s
    kept = ((ks < chunk) | ((ks == chunk) & on)) & ~(on & (ks == 0))
    return kept, 2 * ks + (~on), np.where(on, 0.0, off)


def draws_nothing(kind: str | SwitchingSignal, n_modes: int) -> bool:
    """Whether a :class:`ModePlan` of this switching law never draws from its generator, so
    every row's plan is the same: a given signal, ``periodic``, ``none``, and Corollary 1's
    rule between two modes (its next mode is the other one, drawn without a call)."""
    return isinstance(kind, SwitchingSignal) or kind in ("periodic", "none") or \
        (kind == "corollary" and n_modes == 2)


def drawn_in_one_pass(kind: str | SwitchingSignal, n_modes: int, initial_mode: int,
                      tau_d: float, tau_s: float, rngs: list[np.random.Generator]) -> bool:
    """Whether the first chunks of these plans can be drawn by :func:`draw_random_chunks`
    (two-mode ``random`` switching with a dwell of at least a period, so no two switches share
    an instant; the same draws as ModePlan)."""
    return (kind == "random" and n_modes == 2 and initial_mode in (0, 1) and tau_d >= tau_s
            and all(isinstance(g, np.random.Generator) for g in rngs))


def plan_from_first_chunk(times: list[float], kind: str | SwitchingSignal, tau_d: float,
                          tau_s: float, chunk: int, n_modes: int, initial_mode: int,
                          rng: np.random.Generator, spread: float) -> ModePlan:
    """The :class:`ModePlan` whose first chunk :func:`draw_random_chunks` drew as ``times``
    from ``rng`` (later chunks are drawn from ``rng`` as the plan's own)."""
    modes = alternating_modes(initial_mode, np.arange(len(times))).tolist()
    first = SwitchingSignal._made(initial_mode, times, modes)
    return ModePlan(kind, tau_d, tau_s, chunk, n_modes, initial_mode, rng, spread=spread,
                    first=first)


class RowEvents:
    """The switch events of ``B`` rows and where each row's walk stands: what
    :meth:`ModePlan.current` / :meth:`ModePlan.advance` give, for every row at once.

    Events, padded per row (``key`` :data:`NO_EVENT` after a row's last): ``key[i, e]``
    (:func:`plan_events`' keys), ``mode[i, e]`` the new mode, ``offset[i, e]`` the offset from
    ``t_k``. The walk: ``ptr`` the row's next event, ``next_key`` its key, ``plant`` sigma(t_k),
    ``at`` a switch exactly at ``t_k``, ``last_t`` the time of the last switch at or before
    ``t_k`` (0.0 before the first), each (B,). :meth:`inside` lists the switches inside period
    ``k`` of the rows due, :meth:`advance` moves rows to ``t_{k+1}`` (tests pin both to
    ModePlan's walk)."""

    def __init__(self, B: int, tau_s: float, initial_mode: int, width: int = 8) -> None:
        self.B, self.tau_s, self.initial_mode = B, tau_s, initial_mode
        self.key = np.full((B, width), NO_EVENT, dtype=np.int64)
        self.mode = np.zeros((B, width), dtype=np.int64)
        self.offset = np.zeros((B, width))
        self.ptr = np.zeros(B, dtype=np.int64)
        self.next_key = np.full(B, NO_EVENT, dtype=np.int64)
        self.plant = np.full(B, initial_mode, dtype=np.int64)
        self.at = np.zeros(B, dtype=bool)
        self.last_t = np.zeros(B)

    def _widen(self, E: int) -> None:
        if E > self.key.shape[1]:
            grow = E - self.key.shape[1]
            self.key = np.pad(self.key, ((0, 0), (0, grow)), constant_values=NO_EVENT)
            self.mode = np.pad(self.mode, ((0, 0), (0, grow)))
            self.offset = np.pad(self.offset, ((0, 0), (0, grow)))

    def set_rows(self, r: IntArray, c: IntArray, key: IntArray, offset: FloatArray,
                 mode: IntArray) -> None:
        """Rows ``r`` get the events ``key, offset, mode`` (entry ``e`` is of row ``r[c[e]]``,
        in order); :meth:`start` or :meth:`seek` places their walks."""
        R = r.size
        counts = np.bincount(c, minlength=R)
        self._widen(int(counts.max()) if R else 0)
        self.key[r] = NO_EVENT
        pos = np.arange(c.size) - np.repeat(np.cumsum(counts) - counts, counts)
        rr = r[c]
        self.key[rr, pos] = key
        self.mode[rr, pos] = mode
        self.offset[rr, pos] = offset

    def set_same(self, r: IntArray, key: IntArray, offset: FloatArray, mode: IntArray) -> None:
        """Rows ``r`` all get the same events (a plan that draws nothing)."""
        E = len(key)
        self._widen(E)
        self.key[r] = NO_EVENT
        self.key[r, :E] = key
        self.mode[r, :E] = mode
        self.offset[r, :E] = offset

    def start(self, r: IntArray) -> None:
        """Rows ``r`` at ``t_0``: the initial mode, no switch applied (ModePlan's start)."""
        self.ptr[r] = 0
        self.plant[r] = self.initial_mode
        self.at[r] = False
        self.last_t[r] = 0.0
        self.next_key[r] = self.key[r, 0]

    def seek(self, i: int, pointer: int) -> None:
        """Row ``i``'s walk continues at event ``pointer`` (its state at ``t_k`` is kept)."""
        self.ptr[i] = pointer
        self.next_key[i] = self.key[i, pointer] if pointer < self.key.shape[1] else NO_EVENT

    def inside(self, k: IntArray, rows: np.ndarray) -> dict[int, list[tuple[float, int]]]:
        """``{i: [(offset, new mode), ...]}``: the switches strictly inside period ``k_i`` of
        the rows of the mask ``rows`` that have any (ModePlan.current's second entry)."""
        due = np.flatnonzero(rows & (self.next_key == 2 * k + 1))
        if not due.size:
            return {}
        E = self.key.shape[1]
        out: dict[int, list[tuple[float, int]]] = {}
        for i, p, kk in zip(due.tolist(), self.ptr[due].tolist(), k[due].tolist()):
            key, offs, modes = self.key[i], self.offset[i], self.mode[i]
            got = []
            while p < E and key[p] == 2 * kk + 1:
                got.append((float(offs[p]), int(modes[p])))
                p += 1
            out[i] = got
        return out

    def advance(self, k: IntArray, rows: np.ndarray) -> None:
        """Move the rows of the mask ``rows`` from ``t_{k_i}`` to ``t_{k_i + 1}``
        (ModePlan.advance): the switches inside period ``k_i``, then one exactly at
        ``t_{k_i + 1}``."""
        E, tau = self.key.shape[1], self.tau_s
        key = self.key
        for target, grid in ((2 * k + 1, False), (2 * k + 2, True)):
            hit = rows & (self.next_key == target)
            if grid:
                self.at = np.where(rows, hit, self.at)
            while hit.any():
                h = np.flatnonzero(hit)
                p = self.ptr[h]
                self.plant[h] = self.mode[h, p]
                kh = k[h] + 1 if grid else k[h]
                self.last_t[h] = kh * tau if grid else kh * tau + self.offset[h, p]
                p = p + 1
                self.ptr[h] = p
                nk = np.where(p < E, key[h, np.minimum(p, E - 1)], NO_EVENT)
                self.next_key[h] = nk
                if grid:
                    break  # one switch at an instant
                hit = np.zeros(self.B, dtype=bool)
                hit[h] = nk == target[h]


#: A row's plan that draws nothing from its generator (:func:`draws_nothing`): every such row
#: shares the shell's one event list, and its ModePlan is made when asked for.
SAME_PLAN = "same"


class LazyPlans:
    """The switching plans of the batched and the fused attacker shells, made lazily: each
    row's entry of ``_plans`` is its :class:`ModePlan`, the switch times of its first chunk as
    :func:`draw_random_chunks` drew them, or :data:`SAME_PLAN`; the shell sets ``cfg``,
    ``opts``, ``_plans``, ``_rngs`` and ``_same`` (None)."""

    cfg: Any
    opts: Any
    _plans: list[Any]
    _rngs: list[np.random.Generator | None]
    _same: tuple[IntArray, FloatArray, IntArray] | None

    def _lean(self, rngs: list[np.random.Generator]) -> bool:
        """Whether the plans are drawn by :func:`draw_random_chunks` (:func:`drawn_in_one_pass`)."""
        cfg = self.cfg
        return drawn_in_one_pass(self.opts.switching, cfg.n_modes, cfg.initial_mode,
                                 cfg.tau_d, cfg.tau_s, rngs)

    def _new_plan(self, rng: np.random.Generator) -> ModePlan:
        cfg, o = self.cfg, self.opts
        return ModePlan(o.switching, cfg.tau_d, cfg.tau_s, cfg.horizon, cfg.n_modes,
                        cfg.initial_mode, rng, spread=o.switching_spread)

    def _same_events(self) -> tuple[IntArray, FloatArray, IntArray] | None:
        """The one event list of every row when the switching law draws nothing
        (:func:`draws_nothing`: a given signal, ``periodic``, ``none``, Corollary 1's between two
        modes - the S1-cor and S4 default), made once, checked on a probe generator; None
        otherwise."""
        if self._same is None and draws_nothing(self.opts.switching, self.cfg.n_modes):
            probe = np.random.default_rng(0)
            before = probe.bit_generator.state
            ev = plan_events(self._new_plan(probe))
            if probe.bit_generator.state == before:  # it drew nothing indeed
                self._same = (np.array([e[0] for e in ev], dtype=np.int64),
                              np.array([e[1] for e in ev], dtype=np.float64),
                              np.array([e[2] for e in ev], dtype=np.int64))
        return self._same

    def modeplan(self, i: int) -> ModePlan:
        """Row ``i``'s :class:`ModePlan` (made from its drawn first chunk if need be)."""
        plan = self._plans[i]
        if plan is None:
            raise RuntimeError("call reset() first")
        if isinstance(plan, ModePlan):
            return plan
        rng = self._rngs[i]
        assert rng is not None
        if isinstance(plan, str):  # SAME_PLAN: the plan draws nothing from rng
            made = self._new_plan(rng)
        else:
            cfg, o = self.cfg, self.opts
            made = plan_from_first_chunk(plan, o.switching, cfg.tau_d, cfg.tau_s, cfg.horizon,
                                         cfg.n_modes, cfg.initial_mode, rng, o.switching_spread)
        self._plans[i] = made
        return made

    @property
    def plans(self) -> list[ModePlan | None]:
        """Every row's :class:`ModePlan` (None before its first reset)."""
        return [None if p is None else self.modeplan(i) for i, p in enumerate(self._plans)]
