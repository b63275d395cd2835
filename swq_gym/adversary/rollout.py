"""What the searches need of an engine, and no more: clone rows, step rows with given jams.

A search (the exhaustive attacker, the search attacker, the falsifier) starts from one closed
loop at some instant ``t_k``, copies it into ``B`` rows and steps all of them over the same
sampling period with a per-row jam flag. :class:`EngineRows` puts any
:class:`swq_gym.engines.Engine` behind that interface (:class:`Rows`): it turns the shared
:class:`Period` into the engine's per-row arrays and reads the :class:`StepRecord` off the
engine's state. Its adapters keep the names the searches and the tests use:

* :class:`BatchRows` over :class:`swq_gym.engines.batch.BatchLoop` (every strategy: S1, S1-cor, S2, S3,
  S4-TT, S4-ET): numpy over rows, ``exact=True``, so row ``i`` is bit for bit the reference
  :class:`~swq_gym.loop.ClosedLoop` given the same inputs (tests/test_batch.py,
  tests/test_batch_s4.py, tests/test_engine.py);
* :class:`LoopRows` over :class:`swq_gym.engines.ReferenceRows`, a list of
  :class:`~swq_gym.loop.ClosedLoop` (every strategy, and the robustness options). A clone is a
  copy of a loop that shares its immutable parts (:func:`~swq_gym.engines.clone_loop`);
* :class:`CompiledSearchRows` over :class:`swq_gym.engines.compiled.CompiledRows` (the fused kernels'
  strategies, no robustness option; ``engine="compiled"``, never picked by ``"auto"``): one
  numba call per period, equal to the reference to rounding only, so a search on it may rank
  two masks whose objectives tie to rounding differently from the reference.

All record, per stepped period ``k`` and row, what an invariant needs: the quantizer's margin
``||x(t_k) - x^{e*}_k|| / E^e_k`` (above 1: the quantizer clips), whether the packet was
delivered and whether encoder and decoder agreed then (uniformity), and the norm
``||x(t_{k+1})||`` after the period; a row that had stopped before the period records no
margin (NaN), no delivery and uniformity. All rows share the period (its plant mode, switches
inside it, a switch at ``t_k``): the switching signal is the scenario's, the jams are the
search's.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from .._types import FloatArray
from ..engines import Engine, ReferenceRows, clone_loop, engine_name, make_engine
from ..engines.batch import BatchLoop
from ..engines.compiled import CompiledRows
from ..loop import ClosedLoop
from ..timing import SwitchingSignal

__all__ = ["BatchRows", "CompiledSearchRows", "EngineRows", "LoopRows", "Period", "Rows", "StepRecord", "clone_loop",
           "fresh_rows", "periods_of"]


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
class EngineRows:
    """An :class:`~swq_gym.engines.Engine` behind the :class:`Rows` interface."""

    def __init__(self, engine: Engine) -> None:
        self.engine = engine
        self.B = engine.B

    @property
    def norm(self) -> FloatArray:
        return self.engine.norm

    @property
    def stopped(self) -> np.ndarray:
        return np.array(self.engine.stopped, dtype=bool)

    def clone(self, idx: np.ndarray) -> EngineRows:
        """Row ``j`` of the result is a copy of row ``idx[j]`` (the engine's clone)."""
        return type(self)(self.engine.clone(idx))

    def step(self, lost: np.ndarray, period: Period) -> StepRecord:
        eng = self.engine
        B = self.B
        ran = ~np.asarray(eng.stopped, dtype=bool)
        inside = {i: list(period.inside) for i in range(B)} if period.inside else None
        eng.step(np.asarray(lost, dtype=bool), np.full(B, period.mode, dtype=np.int64),
                 np.full(B, period.at_start, dtype=bool), inside)
        with np.errstate(all="ignore"):  # rows that had stopped may hold inf/NaN
            margin = np.max(np.abs(eng.enc_offset), axis=0) / eng.sent_range
        return StepRecord(np.where(ran, margin, np.nan), eng.delivered & ran,
                          eng.uniform | ~ran, eng.norm)


class BatchRows(EngineRows):
    """:class:`~swq_gym.engines.batch.BatchLoop` behind the :class:`Rows` interface (the strategies in
    :data:`~swq_gym.engines.batch.BATCHED`); ``loop`` is the batch."""

    def __init__(self, loop: BatchLoop) -> None:
        if not loop.exact:
            raise ValueError("BatchRows needs BatchLoop(exact=True): the searches must equal "
                             "the reference loop bit for bit")
        super().__init__(loop)
        self.loop = loop

    @classmethod
    def fresh(cls, system: Any, strategy: str, N: int, initial_mode: int = 0,
              history: int = 64, **kw: Any) -> BatchRows:
        return cls(BatchLoop(system, strategy, N, batch=1, initial_mode=initial_mode,
                             exact=True, history=history, **kw))


class LoopRows(EngineRows):
    """A list of :class:`~swq_gym.loop.ClosedLoop` behind the :class:`Rows` interface (every
    strategy), as a :class:`~swq_gym.engines.ReferenceRows` (given, or made over the loops,
    which it then steps). Stopped rows (divergence, range overflow) keep their state."""

    def __init__(self, loops: Sequence[ClosedLoop] | ReferenceRows) -> None:
        eng = loops if isinstance(loops, ReferenceRows) else ReferenceRows.from_loops(loops)
        super().__init__(eng)
        self.rows = eng

    @property
    def loops(self) -> list[ClosedLoop]:
        return self.rows.loops

    @classmethod
    def fresh(cls, system: Any, strategy: str, N: int, initial_mode: int = 0,
              **kw: Any) -> LoopRows:
        kw.setdefault("capacity", 64)
        return cls(ReferenceRows(system, strategy, N, initial_mode=initial_mode, **kw))


class CompiledSearchRows(EngineRows):
    """:class:`~swq_gym.engines.compiled.CompiledRows` behind the :class:`Rows` interface (the
    strategies of :data:`~swq_gym.engines.compiled.COMPILED_STRATEGIES`); ``rows`` is the engine."""

    def __init__(self, rows: CompiledRows) -> None:
        super().__init__(rows)
        self.rows = rows

    @classmethod
    def fresh(cls, system: Any, strategy: str, N: int, initial_mode: int = 0,
              history: int = 64, **kw: Any) -> CompiledSearchRows:
        return cls(CompiledRows(system, strategy, N, batch=1, initial_mode=initial_mode,
                                history=history, **kw))


def fresh_rows(system: Any, strategy: str, N: int, initial_mode: int = 0,
               engine: str = "auto", history: int = 64, **kw: Any) -> Rows:
    """One row at ``t_0`` on the fastest engine bit for bit the reference that the strategy has
    (``engine="auto"``), or on the one named (:func:`~swq_gym.engines.make_engine`'s names):
    ``"batched"`` (the strategies in :data:`~swq_gym.engines.batch.BATCHED`), ``"reference"``
    (every strategy) or ``"compiled"`` (the fused kernels' strategies, equal to the reference
    to rounding); a former name (``"batch"``, ``"loop"``) is an error naming the new one.
    ``history``: the batched and compiled decoders' ring of past instants (Case 8 rebuilds,
    S4-ET's zoom-out rebuilds; the reference keeps its whole history). A ``robustness`` keyword
    with an option on (:mod:`swq_gym.robustness`) runs on the reference only: ``"auto"`` picks
    it, ``"batched"`` and ``"compiled"`` are errors."""
    engine = engine_name(engine)
    kw.setdefault("capacity", 64)  # the reference loop's first history buffers (they grow)
    eng = make_engine(system, strategy, N, 1, engine, initial_mode=initial_mode,
                      history=history, **kw)
    if isinstance(eng, BatchLoop):
        return BatchRows(eng)
    if isinstance(eng, CompiledRows):
        return CompiledSearchRows(eng)
    assert isinstance(eng, ReferenceRows)
    return LoopRows(eng)
