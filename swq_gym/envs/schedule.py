"""Per-period mode plans for one episode, drawn from the episode's one generator.

A :class:`ModePlan` turns a switching law of :mod:`swq_gym.timing` (random with dwell, Corollary
1's grid rule, periodic, none, or a given :class:`~swq_gym.timing.SwitchingSignal`) into what
:meth:`swq_gym.loop.ClosedLoop.step` needs per period: the mode at ``t_k``, the switches strictly
inside ``[t_k, t_{k+1})`` as ``(offset, new mode)``, and whether a switch falls exactly on
``t_k``. The signal is drawn chunk by chunk (``chunk`` periods each, the episode horizon): the
first chunk is exactly what the timing function gives for ``[0, t_end)``; only an env stepped past
its horizon (no TimeLimit) draws more, each chunk starting after one fresh dwell from the chunk
start, so the dwell time holds across chunks too.
"""

from __future__ import annotations

import numpy as np

from ..timing import (
    GRID_TOL,
    SwitchingSignal,
    corollary1_switching,
    periodic_switching,
    random_switching,
    sample_index,
)


class ModePlan:
    """sigma(t) of one episode, per sampling period (see the module docstring)."""

    def __init__(self, kind: str | SwitchingSignal, tau_d: float, tau_s: float, chunk: int,
                 n_modes: int, initial_mode: int, rng: np.random.Generator,
                 spread: float = 0.5) -> None:
        self.kind = kind
        self.tau_d, self.tau_s, self.chunk = tau_d, tau_s, chunk
        self.n_modes, self.initial_mode, self.spread = n_modes, initial_mode, spread
        self.rng = rng
        self.mode_at: list[int] = []  # per instant k (one more than periods)
        self.inside: list[list[tuple[float, int]]] = []  # per period k
        self.on_grid: list[bool] = []  # per instant k: a switch exactly at t_k
        self.times: list[float] = []
        self.modes: list[int] = []
        self._extend()

    def ensure(self, k: int) -> None:
        """Make period ``k`` and instant ``k + 1`` available."""
        while k >= len(self.inside):
            self._extend()

    def _chunk_signal(self, first: bool, cur: int) -> SwitchingSignal:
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
        k0 = len(self.inside)
        first = k0 == 0
        cur = self.initial_mode if first else self.mode_at[-1]
        sig = self._chunk_signal(first, cur)
        K = self.chunk
        mode_at, inside = sig.periods(self.tau_s, K)
        grid = [False] * (K + 1)
        keep_t: list[float] = []
        keep_m: list[int] = []
        for ts, m in zip(sig.times.tolist(), sig.modes.tolist()):
            ks = sample_index(ts, self.tau_s)
            on = abs(ts - ks * self.tau_s) <= GRID_TOL * self.tau_s
            if ks > K or (ks == K and not on):
                break  # a given signal may run past the horizon: later chunks hold the mode
            if on:
                grid[ks] = True
            keep_t.append(k0 * self.tau_s + ts)
            keep_m.append(int(m))
        if not first:
            self.mode_at.pop()
            grid[0] = self.on_grid.pop()  # instant k0 is shared by both chunks
        self.mode_at.extend(int(m) for m in mode_at)
        self.inside.extend(inside)
        self.on_grid.extend(grid)
        self.times.extend(keep_t)
        self.modes.extend(keep_m)

    def signal(self, k: int) -> SwitchingSignal:
        """The switches up to instant ``t_k`` (for traces and rendering)."""
        t = k * self.tau_s * (1 + GRID_TOL) + GRID_TOL * self.tau_s
        n = int(np.searchsorted(np.asarray(self.times), t, side="right")) if self.times else 0
        return SwitchingSignal(self.initial_mode, np.asarray(self.times[:n]),
                               np.asarray(self.modes[:n], dtype=np.int64))
