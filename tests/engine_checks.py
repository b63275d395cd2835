"""What the engine tests share (tests/test_engine.py, tests/test_compiled_engine.py): per-row
inputs stepped in each row's own local time, and the bit-for-bit comparison of two engines'
observed state."""

from __future__ import annotations

from typing import Any

import numpy as np

from swq_gym.engines import ENGINE_STATE, Engine


class RowInputs:
    """Per-row inputs over ``K`` periods, each row in its own local time (restarted by
    :meth:`redraw`). A subclass draws a row's ``(mode, inside, grid, lost, initial_mode)`` in
    :meth:`_draw`, from ``self.rng``."""

    K: int
    rng: np.random.Generator

    def _start(self, B: int) -> None:
        self.rows = [self._draw(i) for i in range(B)]
        self.t = [0] * B

    def _draw(self, i: int) -> tuple[Any, ...]:
        raise NotImplementedError

    @property
    def modes0(self) -> np.ndarray:
        return np.array([r[4] for r in self.rows], dtype=np.int64)

    def period(self, rows: list[int] | None = None) -> tuple[Any, ...]:
        """(lost, mode, switch_at, inside) of the next period of ``rows`` (default all)."""
        rows = list(range(len(self.rows))) if rows is None else rows
        ks = [min(self.t[i], self.K - 1) for i in rows]
        R = [self.rows[i] for i in rows]
        lost = np.array([r[3][k] for r, k in zip(R, ks)])
        mode = np.array([r[0][k] for r, k in zip(R, ks)])
        at = np.array([r[2][k] for r, k in zip(R, ks)])
        inside = {j: list(r[1][k]) for j, (r, k) in enumerate(zip(R, ks)) if r[1][k]}
        return lost, mode, at, inside

    def advance(self) -> None:
        self.t = [t + 1 for t in self.t]

    def redraw(self, rows: list[int]) -> None:
        for i in rows:
            self.rows[i] = self._draw(i)
            self.t[i] = 0


def differences(a: Engine, b: Engine, rows_a: Any = None) -> list[str]:
    """Names of the observed arrays in which ``a``'s rows (``rows_a``, default all) and
    ``b``'s rows differ in a bit."""
    ia = np.arange(a.B) if rows_a is None else np.asarray(rows_a)
    bad = []
    for name in ENGINE_STATE:
        if name in ("B", "system", "strategy", "N"):
            continue
        va, vb = getattr(a, name), getattr(b, name)
        if name == "stop_reason":
            same = [va[i] for i in ia.tolist()] == list(vb)
        else:
            va, vb = np.asarray(va)[..., ia], np.asarray(vb)
            same = va.dtype == vb.dtype and va.shape == vb.shape and \
                np.ascontiguousarray(va).tobytes() == np.ascontiguousarray(vb).tobytes()
        if not same:
            bad.append(name)
    return bad
