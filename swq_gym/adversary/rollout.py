"""What the searches need of an engine, and no more: clone rows, step rows with given jams.

The searches (the exhaustive attacker, the yardstick, the receding search, the falsifier) run
on the engines themselves (:mod:`swq_gym.engines`): every engine has ``clone`` and
:meth:`~swq_gym.engines.period_step.PeriodStep.step_period`, which steps all rows over one
shared :class:`Period` with a per-row jam flag and returns a :class:`StepRecord` (the
quantizer margin, delivery and uniformity at ``t_k``, ``||x(t_{k+1})||``). :class:`Rows` is
that part of the engine interface; :func:`fresh_rows` makes one row on an engine by name:

* ``"batched"`` (:class:`swq_gym.engines.batch.BatchLoop`, every built-in law family):
  numpy over rows, ``exact=True``, so row ``i`` is bit for bit the reference
  :class:`~swq_gym.loop.ClosedLoop` given the same inputs (tests/test_batch.py,
  tests/test_batch_s4.py, tests/test_engine.py);
* ``"reference"`` (:class:`swq_gym.engines.ReferenceRows`, a list of
  :class:`~swq_gym.loop.ClosedLoop`: every strategy, and the robustness options). A clone is
  a copy of a loop that shares its immutable parts (:func:`~swq_gym.engines.clone_loop`);
* ``"compiled"`` (:class:`swq_gym.engines.compiled.CompiledRows`, no robustness option; never
  picked by ``"auto"``): one numba call per period, equal to the reference to rounding only,
  so a search on it may rank two masks whose objectives tie to rounding differently from the
  reference.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from .._types import FloatArray
from ..engines import clone_loop, engine_name, make_engine
from ..engines.period_step import Period, StepRecord, periods_of

__all__ = ["Period", "Rows", "StepRecord", "clone_loop", "fresh_rows", "periods_of"]


class Rows(Protocol):
    """The part of the engine interface the searches use (every engine has it)."""

    B: int
    name: str

    @property
    def norm(self) -> FloatArray: ...

    @property
    def stopped(self) -> np.ndarray: ...

    def clone(self, idx: Any) -> Any: ...

    def step_period(self, lost: np.ndarray, period: Period) -> StepRecord: ...


def fresh_rows(system: Any, strategy: str, N: int, initial_mode: int = 0,
               engine: str = "auto", history: int = 64, **kw: Any) -> Rows:
    """One row at ``t_0`` on the fastest engine bit for bit the reference that the strategy has
    (``engine="auto"``), or on the one named (:func:`~swq_gym.engines.make_engine`'s names):
    ``"batched"`` (the built-in law families), ``"reference"`` (every strategy) or
    ``"compiled"`` (equal to the reference to rounding); a former name (``"batch"``,
    ``"loop"``) is an error naming the new one. ``history``: the batched and compiled decoders'
    ring of past instants (Case 8 rebuilds, S4-ET's zoom-out rebuilds; the reference keeps its
    whole history). A ``robustness`` keyword with an option on (:mod:`swq_gym.robustness`) runs
    on the reference only: ``"auto"`` picks it, ``"batched"`` and ``"compiled"`` are errors."""
    engine = engine_name(engine)
    kw.setdefault("capacity", 64)  # the reference loop's first history buffers (they grow)
    eng: Any = make_engine(system, strategy, N, 1, engine, initial_mode=initial_mode,
                           history=history, **kw)
    return eng  # type: ignore[no-any-return]
