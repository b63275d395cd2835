"""What the searches need of an engine, and no more: clone rows, step rows with given jams.

A search (the exhaustive attacker, the search attacker, the falsifier) starts from one closed
loop at some instant ``t_k``, copies it into ``B`` rows and steps all of them over the same
sampling period with a per-row jam flag. Two engines provide that:

* :class:`BatchRows` over :class:`swq_gym.batch.BatchLoop` (every strategy: S1, S1-cor, S2, S3,
  S4-TT, S4-ET): numpy over rows, ``exact=True``, so row ``i`` is bit for bit the reference
  :class:`~swq_gym.loop.ClosedLoop` given the same inputs (tests/test_batch.py,
  tests/test_batch_s4.py);
* :class:`LoopRows` over a list of :class:`~swq_gym.loop.ClosedLoop` (every strategy, and the
  robustness options). A clone is a deep copy of a loop that shares its immutable parts
  (system, flows, constants).

Both record, per stepped period ``k`` and row, what an invariant needs: the quantizer's margin
``||x(t_k) - x^{e*}_k|| / E^e_k`` (above 1: the quantizer clips, equ_bound), whether the packet
was delivered and whether encoder and decoder agreed then (Lemma 2's uniformity), and the norm
``||x(t_{k+1})||`` after the period. All rows share the period (its plant mode, switches inside
it, a switch at ``t_k``): the switching signal is the scenario's, the jams are the search's.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from .._types import FloatArray
from ..batch import BATCHED, BatchLoop
from ..errors import OptionError
from ..loop import ClosedLoop
from ..strategies.base import inf_norm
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


class Rows(Protocol):
    """The engine interface of the searches (see the module docstring)."""

    B: int

    @property
    def norm(self) -> FloatArray: ...

    @property
    def stopped(self) -> np.ndarray: ...

    def clone(self, idx: np.ndarray) -> Rows: ...

    def step(self, lost: np.ndarray, period: Period) -> StepRecord: ...


# ---------------------------------------------------------------------------------------------
class BatchRows:
    """:class:`~swq_gym.batch.BatchLoop` behind the :class:`Rows` interface (the strategies in
    :data:`~swq_gym.batch.BATCHED`)."""

    def __init__(self, loop: BatchLoop) -> None:
        if not loop.exact:
            raise ValueError("BatchRows needs BatchLoop(exact=True): the searches must equal "
                             "the reference loop bit for bit")
        self.loop = loop
        self.B = loop.B

    @classmethod
    def fresh(cls, system: Any, strategy: str, N: int, initial_mode: int = 0,
              history: int = 64, **kw: Any) -> BatchRows:
        return cls(BatchLoop(system, strategy, N, batch=1, initial_mode=initial_mode,
                             exact=True, history=history, **kw))

    @property
    def norm(self) -> FloatArray:
        return self.loop.norm

    @property
    def stopped(self) -> np.ndarray:
        return self.loop.stopped.copy()

    def clone(self, idx: np.ndarray) -> BatchRows:
        """Row ``j`` of the result is a copy of row ``idx[j]`` (every state array indexed)."""
        src = self.loop
        idx = np.asarray(idx, dtype=np.int64)
        new = copy.copy(src)
        for name in src._state_names:
            setattr(new, name, np.ascontiguousarray(getattr(src, name)[..., idx]))
        new.stop_reason = [src.stop_reason[i] for i in idx.tolist()]
        new.modes0 = src.modes0[idx].copy()
        new.B = int(idx.size)
        return BatchRows(new)

    def step(self, lost: np.ndarray, period: Period) -> StepRecord:
        L = self.loop
        B = self.B
        inside = {i: list(period.inside) for i in range(B)} if period.inside else None
        L.step(np.asarray(lost, dtype=bool), np.full(B, period.mode, dtype=np.int64),
               np.full(B, period.at_start, dtype=bool), inside)
        off = np.max(np.abs(L.enc_offset), axis=0)
        return StepRecord(off / L.sent_range, L.delivered.copy(), L.uniform.copy(), L.norm)


# ---------------------------------------------------------------------------------------------
def _copy_state(obj: Any) -> Any:
    """A copy of an encoder, decoder or loop whose mutable containers are copied one level
    deep (arrays, lists, dicts, sets) and whose other attributes are shared. Their containers
    hold numbers, tuples and arrays that the laws replace rather than mutate (checked by the
    clone tests and by the exhaustive search against brute force, tests/test_adversary_*)."""
    new = copy.copy(obj)
    d = new.__dict__
    for k, v in d.items():
        if isinstance(v, np.ndarray):
            d[k] = v.copy()
        elif isinstance(v, (list, dict, set)) and k not in _SHARED:
            d[k] = copy.copy(v)
    return new


#: Attributes shared by clones (immutable after construction).
_SHARED = frozenset({"options", "constants"})


def clone_loop(loop: ClosedLoop) -> ClosedLoop:
    """A copy of ``loop`` that shares its immutable parts (system, flows, constants)."""
    new = _copy_state(loop)
    new.enc = _copy_state(loop.enc)
    new.dec = _copy_state(loop.dec)
    return new


class LoopRows:
    """A list of :class:`~swq_gym.loop.ClosedLoop` behind the :class:`Rows` interface (every
    strategy). Stopped rows (divergence, range overflow) keep their state."""

    def __init__(self, loops: Sequence[ClosedLoop]) -> None:
        self.loops = list(loops)
        self.B = len(self.loops)

    @classmethod
    def fresh(cls, system: Any, strategy: str, N: int, initial_mode: int = 0,
              **kw: Any) -> LoopRows:
        return cls([ClosedLoop(system, strategy, N, initial_mode=initial_mode, capacity=64,
                               **kw)])

    @property
    def norm(self) -> FloatArray:
        return np.array([lp.norm for lp in self.loops])

    @property
    def stopped(self) -> np.ndarray:
        return np.array([bool(lp.stop_reason) for lp in self.loops])

    def clone(self, idx: np.ndarray) -> LoopRows:
        src = self.loops
        return LoopRows([clone_loop(src[i]) for i in np.asarray(idx).tolist()])

    def step(self, lost: np.ndarray, period: Period) -> StepRecord:
        B = self.B
        margin = np.full(B, np.nan)
        delivered = np.zeros(B, dtype=bool)
        uniform = np.ones(B, dtype=bool)
        norm = np.empty(B)
        inside = list(period.inside)
        for i, lp in enumerate(self.loops):
            if not lp.stop_reason:
                k = lp.k
                lp.step(bool(lost[i]), period.mode, inside, period.at_start)
                margin[i] = inf_norm(lp.enc.last_offset) / lp.h_encE[k]
                delivered[i] = lp.h_deliv[k]
                uniform[i] = lp.h_uni[k]
            norm[i] = lp.norm
        return StepRecord(margin, delivered, uniform, norm)


def fresh_rows(system: Any, strategy: str, N: int, initial_mode: int = 0,
               engine: str = "auto", history: int = 64, **kw: Any) -> Rows:
    """One row at ``t_0`` on the fastest engine the strategy has (``engine="auto"``), or on the
    one named: ``"batch"`` (the strategies in :data:`~swq_gym.batch.BATCHED`) or ``"loop"``
    (every strategy). ``history``: the batched decoder's ring of past instants (Case 8
    rebuilds, S4-ET's zoom-out rebuilds; the loop keeps its whole history).
    A ``robustness`` keyword with an option on (:mod:`swq_gym.robustness`) runs on the loop
    only: ``"auto"`` picks it, ``"batch"`` is an error."""
    if engine not in ("auto", "batch", "loop"):
        raise ValueError(f"engine must be 'auto', 'batch' or 'loop', got {engine!r}")
    rob = kw.get("robustness")
    if rob is not None and rob.on:
        if engine == "batch":
            raise OptionError(f"engine='batch' cannot run robustness options "
                              f"({rob.describe()}); use engine='loop' or 'auto'")
        return LoopRows.fresh(system, strategy, N, initial_mode, **kw)
    kw.pop("robustness", None)
    kw.pop("seed", None)
    if engine == "batch" or (engine == "auto" and strategy in BATCHED):
        return BatchRows.fresh(system, strategy, N, initial_mode, history=history, **kw)
    return LoopRows.fresh(system, strategy, N, initial_mode, **kw)
