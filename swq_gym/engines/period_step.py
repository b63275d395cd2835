"""One sampling period shared by every row, and what a search reads after it: the part of the
engine interface the searches use (:meth:`PeriodStep.step_period`).

A search (the exhaustive attacker, the yardstick, the receding search, the falsifier) starts
from one closed loop at some instant ``t_k``, copies it into ``B`` rows (the engine's
``clone``) and steps all of them over the same sampling period with a per-row jam flag. Every
engine (:class:`~swq_gym.engines.ReferenceRows`, :class:`~swq_gym.engines.batch.BatchLoop`,
:class:`~swq_gym.engines.compiled.CompiledRows`) has :meth:`PeriodStep.step_period`: it turns
the shared :class:`Period` into the engine's per-row arrays and reads the :class:`StepRecord`
off the engine's state, per stepped period ``k`` and row: the quantizer's margin
``||x(t_k) - x^{e*}_k|| / E^e_k`` (above 1: the quantizer clips), whether the packet was
delivered and whether encoder and decoder agreed then (uniformity), and the norm
``||x(t_{k+1})||`` after the period. A row that had stopped before the period records no margin
(NaN), no delivery and uniformity. All rows share the period (its plant mode, switches inside
it, a switch at ``t_k``): the switching signal is the scenario's, the jams are the search's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .._types import FloatArray
from ..timing import SwitchingSignal


@dataclass(frozen=True)
class Period:
    """Period ``[t_k, t_{k+1})`` of the plant: ``mode`` = sigma(t_k), ``inside`` the switches
    strictly inside it as ``(offset s, new mode)``, ``at_start`` a switch exactly at ``t_k``."""

    k: int
    mode: int
    inside: tuple[tuple[float, int], ...]
    at_start: bool


def periods_of(switching: SwitchingSignal, tau_s: float, k0: int, H: int) -> list[Period]:
    """Periods ``k0 .. k0 + H`` of a switching signal (one more than the horizon: the search
    encodes ``x(t_{k0+H})`` too, for the margin at the horizon's last instant)."""
    K = k0 + H + 1
    mode_at, inside = switching.periods(tau_s, K)
    grid = switching.on_grid(tau_s, K)
    return [Period(k, int(mode_at[k]), tuple(inside[k]), bool(grid[k]))
            for k in range(k0, K)]


@dataclass
class StepRecord:
    """What one period left in each row: instant ``t_k``'s quantizer margin, delivery and
    uniformity, and ``||x(t_{k+1})||``."""

    margin: FloatArray
    delivered: np.ndarray
    uniform: np.ndarray
    norm: FloatArray


class PeriodStep:
    """:meth:`step_period`, written once for every engine (a mixin of the engine classes: it
    uses only the :class:`~swq_gym.engines.Engine` interface)."""

    B: int
    #: the engine's name in the one vocabulary (reference / batched / compiled)
    name: str = ""

    def step_period(self, lost: np.ndarray, period: Period) -> StepRecord:
        """Step every row over ``period`` with the jams ``lost`` (B,); the record of it."""
        eng: Any = self
        B = self.B
        ran = ~np.asarray(eng.stopped, dtype=bool)
        inside = {i: list(period.inside) for i in range(B)} if period.inside else None
        eng.step(np.asarray(lost, dtype=bool), np.full(B, period.mode, dtype=np.int64),
                 np.full(B, period.at_start, dtype=bool), inside)
        with np.errstate(all="ignore"):  # rows that had stopped may hold inf/NaN
            margin = np.max(np.abs(eng.enc_offset), axis=0) / eng.sent_range
        return StepRecord(np.where(ran, margin, np.nan), eng.delivered & ran,
                          eng.uniform | ~ran, eng.norm)
