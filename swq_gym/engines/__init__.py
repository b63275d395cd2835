"""The engines, one module each in this package, and their one interface: ``B`` closed loops
(rows) of one system, strategy and ``N``. A new engine goes here.

:class:`Engine` names what the layers above an engine (the searches of
:mod:`swq_gym.adversary`, the sweeps of :mod:`swq_gym.experiments`) use: put rows back to
``t_0`` (``reset``), run one sampling period in every row with given per-row actions (``step``),
copy rows into a new engine (``clone``) and read the state as arrays over rows (rows on the last
axis, as :class:`~swq_gym.engines.batch.BatchLoop` keeps them). Three engines implement it:

* :class:`~swq_gym.engines.batch.BatchLoop`, the numpy engine (the strategies of
  :data:`~swq_gym.engines.batch.BATCHED`, no robustness option): numpy over rows; with ``exact=True``
  every row is bit for bit the reference given the same inputs (tests/test_batch.py,
  tests/test_batch_s4.py, tests/test_engine.py);
* :class:`~swq_gym.engines.compiled.CompiledRows`, the compiled engine (the strategies of
  :data:`~swq_gym.engines.compiled.COMPILED_STRATEGIES`, S4-ET with its default replay decoder, no
  robustness option): one numba call per step running the fused kernels' period code
  (:func:`swq_gym.engines.kernels.engine_step`); equal to the reference to rounding (about 1e-14 of
  the state over 60 periods of Example A), every discrete record the same
  (tests/test_compiled_engine.py);
* :class:`ReferenceRows`, the readable reference: a list of :class:`~swq_gym.loop.ClosedLoop`,
  one per row, for every strategy and the robustness options (:mod:`swq_gym.robustness`); the
  env shells of :mod:`swq_gym.envs.rows` step their loops on it too (rows built elsewhere and
  put in: :meth:`ReferenceRows.unfilled`, :meth:`ReferenceRows.put`).

``step(..., rows=)`` steps only some rows (a mask or indices); the others keep their state and
records, as stopped rows do.

:func:`make_engine` picks one (``engine="auto"``: the numpy engine where it applies, else the
reference; ``auto`` never picks the compiled engine, whose rows equal the reference only to
rounding, where auto's choices are bit for bit) or builds the one named, and refuses an
impossible combination by name. A new engine is a module of this package that implements
:class:`Engine`, and is added to :data:`ENGINES` and :func:`make_engine`; tests then hold it to the reference
(tests/test_engine.py bit for bit, tests/test_compiled_engine.py to rounding)."""

from __future__ import annotations

import copy
import warnings
from collections.abc import Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .._types import FloatArray
from ..errors import EngineFallback, EngineMismatch, OptionError, ScheduleError, check_batch
from ..loop import ClosedLoop
from ..model import SwitchedSystem
from ..strategies import law_family, reference_only
from ..systems import resolve
from .batch import BATCHED, BatchLoop, Inside, clone_indices, initial_modes, row_mask
from .compiled import CompiledRows, compiled_unsupported
from .period_step import Period, PeriodStep, StepRecord, periods_of  # noqa: F401 (the API)

#: Engine names of :func:`make_engine` (``"auto"`` picks one of the others); the same names in
#: every API (the envs, the searches' ``fresh_rows``, the sweep).
ENGINES = ("auto", "batched", "compiled", "reference")
#: Former engine names (the envs' ``rows``/``fused``, ``fresh_rows``' ``loop``/``batch``), refused
#: with the new name (issue 28: one vocabulary).
FORMER_ENGINE_NAMES = {"rows": "reference", "loop": "reference", "fused": "compiled",
                       "batch": "batched"}


def engine_name(engine: Any, choices: Sequence[str] = ENGINES, what: str = "engine") -> str:
    """``engine`` if it is one of ``choices``; otherwise an :class:`OptionError` naming it, and
    for a former name (:data:`FORMER_ENGINE_NAMES`) the name it now has."""
    if isinstance(engine, str) and engine in choices:
        return engine
    if isinstance(engine, str) and engine in FORMER_ENGINE_NAMES:
        raise OptionError(f"{what}={engine!r} is now {what}={FORMER_ENGINE_NAMES[engine]!r} "
                          f"(engines: {', '.join(choices)})")
    raise OptionError(f"{what} must be one of {tuple(choices)}, got {engine!r}")



@runtime_checkable
class Engine(Protocol):
    """``B`` closed loops stepped together (the module docstring). Arrays have the row on
    their last axis.

    State (``x`` is x(t_k) before :meth:`step` and x(t_{k+1}) after it): ``x`` (n, B);
    ``q`` (B,) controller mode (the decoder's sigma-hat); ``k`` (B,) periods run;
    ``enc_range``, ``dec_range`` (B,) the ranges E^e, E^d at the next instant; ``enc_centre``,
    ``dec_centre`` (n, B); ``norm`` (B,) ``||x||_inf``; ``stopped`` (B,) bool and
    ``stop_reason`` (B strings, "" while running): a stopped row keeps its state and its records
    through later steps; ``premise_ok`` (B,) False once the strategy's premise broke.

    Records of the last instant ``t_k`` stepped (after :meth:`reset`: no jam, uniform, no
    saturation, case 0, ``sent_range`` E0, ``enc_offset`` 0): ``saturated``, ``uniform``,
    ``delivered`` (B,) bool; ``case`` (B,) the encoder's case; ``sent_range`` (B,) the range
    E^e_k the packet was quantized with and ``enc_offset`` (n, B) the offset it quantized
    (``x - x^{e*}``, the measurement's under noise): ``max |enc_offset| / sent_range`` is the
    quantizer margin (above 1 the quantizer clipped).
    """

    @property
    def B(self) -> int: ...

    @property
    def system(self) -> SwitchedSystem: ...

    @property
    def strategy(self) -> str: ...

    @property
    def N(self) -> int: ...

    @property
    def x(self) -> FloatArray: ...

    @property
    def q(self) -> np.ndarray: ...

    @property
    def k(self) -> np.ndarray: ...

    @property
    def enc_range(self) -> FloatArray: ...

    @property
    def dec_range(self) -> FloatArray: ...

    @property
    def enc_centre(self) -> FloatArray: ...

    @property
    def dec_centre(self) -> FloatArray: ...

    @property
    def norm(self) -> FloatArray: ...

    @property
    def stopped(self) -> np.ndarray: ...

    @property
    def stop_reason(self) -> Sequence[str]: ...

    @property
    def premise_ok(self) -> np.ndarray: ...

    @property
    def saturated(self) -> np.ndarray: ...

    @property
    def uniform(self) -> np.ndarray: ...

    @property
    def delivered(self) -> np.ndarray: ...

    @property
    def case(self) -> np.ndarray: ...

    @property
    def sent_range(self) -> FloatArray: ...

    @property
    def enc_offset(self) -> FloatArray: ...

    def reset(self, rows: Any = None, initial_mode: Any = None) -> None:
        """Put ``rows`` (a (B,) bool mask or indices; default all) back to ``t_0``, optionally
        with new initial modes (an int or a (B,) array; only ``rows`` are read)."""

    def step(self, lost: Any, mode: Any, switch_at: Any = None,
             inside: Inside | None = None, rows: Any = None) -> None:
        """Run period ``[t_k, t_{k+1})`` in every row that has not stopped: ``lost`` (B,) bool
        (packet ``k`` jammed), ``mode`` (B,) int (sigma(t_k)), ``switch_at`` (B,) bool (a switch
        exactly at ``t_k``), ``inside`` ``{row: [(offset s, new mode), ...]}`` for the rows
        with plant switches strictly inside the period. ``rows`` (a (B,) bool mask or indices;
        default all): only these rows step; the others keep their state and records as a
        stopped row does (their entries of ``lost``, ``mode``, ``switch_at`` and ``inside`` are
        not read)."""

    def clone(self, idx: Any) -> Engine:
        """A new engine whose row ``j`` is a copy of row ``idx[j]``; the two never share
        mutable state."""

    @property
    def name(self) -> str:
        """The engine's name in :data:`ENGINES` (reference, batched, compiled)."""

    def step_period(self, lost: np.ndarray, period: Period) -> StepRecord:
        """Every row over one shared :class:`~swq_gym.engines.period_step.Period` with the
        jams ``lost``, and what the searches read after it
        (:class:`~swq_gym.engines.period_step.PeriodStep`, written once for every engine)."""


#: The attributes :class:`Engine` names (tests/test_engine.py checks each engine has them).
ENGINE_STATE = ("B", "system", "strategy", "N", "x", "q", "k", "enc_range", "dec_range",
                "enc_centre", "dec_centre", "norm", "stopped", "stop_reason", "premise_ok",
                "saturated", "uniform", "delivered", "case", "sent_range", "enc_offset")
ENGINE_METHODS = ("reset", "step", "clone", "step_period")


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
    """A copy of ``loop`` that shares its immutable parts (system, flows, constants). The
    random parts of the robustness options (disturbance and noise generators) are copied with
    their state: the copy draws what the original would, and neither advances the other."""
    new = _copy_state(loop)
    new.enc = _copy_state(loop.enc)
    new.dec = _copy_state(loop.dec)
    if loop._pert is not None:
        new._pert = copy.deepcopy(loop._pert)
    return new


# ---------------------------------------------------------------------------------------------
class ReferenceRows(PeriodStep):
    """The reference engine: one :class:`~swq_gym.loop.ClosedLoop` per row behind the
    :class:`Engine` interface (every strategy and the robustness options).

    ``options``: ClosedLoop's keywords (``x0``, ``E0``, ``divergence_threshold``,
    ``robustness``, ``seed``, ``capacity``, ``ring`` and the strategy's options), the same for
    every row (one ``seed``: every row draws the same robustness streams). ``initial_mode``: an
    int or one per row. A row stops as its loop stops (``stop_reason``) and then keeps its state
    and records; :meth:`reset` gives a row a fresh loop (a copy of one built once per initial
    mode). The state arrays are read off the loops at each access (copies: writing into them
    changes nothing); the records of the last instant are kept here as each row steps.

    Rows whose loops are built elsewhere (the env shells of :mod:`swq_gym.envs.rows` build each
    row's loop from that row's generator): :meth:`unfilled` makes ``B`` rows without loops,
    :meth:`put` makes row ``i`` a given loop (kept, not copied; at any instant), and
    :meth:`step` takes ``rows=`` so that only some rows step. :meth:`from_loops` wraps a list of
    loops at once. Such rows cannot be :meth:`reset` (the loops' construction arguments are
    unknown here): their owner puts a new loop instead.
    """

    #: the engine's name (:data:`ENGINES`)
    name = "reference"

    def __init__(self, system: str | SwitchedSystem, strategy: str = "S1", N: int = 3,
                 batch: int = 1, initial_mode: Any = 0, **options: Any) -> None:
        batch = check_batch(batch)
        system = resolve(system)
        modes0 = initial_modes(initial_mode, batch, system.n_modes)
        options.setdefault("capacity", 64)
        self._build: tuple[SwitchedSystem, str, int, dict[str, Any]] | None = (
            system, strategy, N, dict(options))
        self._fresh: dict[int, ClosedLoop] = {}
        loops = [self._fresh_loop(int(m)) for m in modes0.tolist()]
        first = loops[0]
        self._init(loops, modes0, first.system, first.spec.name, first.N)

    @classmethod
    def from_loops(cls, loops: Sequence[ClosedLoop]) -> ReferenceRows:
        """Rows over the given loops (kept, not copied; at any instant). Such rows cannot be
        :meth:`reset` (their construction arguments are unknown)."""
        loops = list(loops)
        if not loops:
            raise OptionError("ReferenceRows needs at least one loop")
        first = loops[0]
        new = cls.unfilled(first.system, first.spec.name, first.N, len(loops))
        for i, lp in enumerate(loops):
            new.put(i, lp)
        return new

    @classmethod
    def unfilled(cls, system: str | SwitchedSystem, strategy: str, N: int,
                 batch: int) -> ReferenceRows:
        """``batch`` rows of (``system``, ``strategy``, ``N``) that have no loop yet: fill each
        with :meth:`put` before it steps or its state is read (until then :meth:`filled` is
        False, :attr:`loops` holds ``None`` there and a state access or :meth:`step` of the row
        raises, naming it). Such rows cannot be :meth:`reset`."""
        batch = check_batch(batch)
        new = cls.__new__(cls)
        new._build = None
        new._fresh = {}
        empty: list[Any] = [None] * batch
        new._init(empty, np.zeros(batch, dtype=np.int64), resolve(system), str(strategy),
                  int(N))
        new._unfilled = set(range(batch))
        return new

    def _init(self, loops: list[ClosedLoop], modes0: np.ndarray, system: SwitchedSystem,
              strategy: str, N: int) -> None:
        self.loops = loops
        self.B = len(loops)
        self.system: SwitchedSystem = system
        self._n_modes = system.n_modes
        self.strategy: str = strategy
        self.N: int = N
        self.modes0 = np.array(modes0, dtype=np.int64)
        #: rows without a loop yet (:meth:`unfilled`, until :meth:`put`)
        self._unfilled: set[int] = set()
        n, B = self.system.n_x, self.B
        self.saturated = np.zeros(B, dtype=bool)
        self.uniform = np.ones(B, dtype=bool)
        self.delivered = np.ones(B, dtype=bool)
        self.case = np.zeros(B, dtype=np.int64)
        self.sent_range = np.zeros(B)
        self.enc_offset = np.zeros((n, B))
        for i in range(B):
            if loops[i] is not None:
                self._record(i)

    def _fresh_loop(self, mode: int) -> ClosedLoop:
        if self._build is None:
            raise OptionError("rows made by ReferenceRows.from_loops or .unfilled cannot be "
                              "reset (the loops' construction arguments are unknown); put(i, "
                              "loop) a fresh loop instead, or build them with "
                              "ReferenceRows(system, strategy, N, ...) or make_engine")
        if mode not in self._fresh:
            system, strategy, N, options = self._build
            self._fresh[mode] = ClosedLoop(system, strategy, N, initial_mode=mode, **options)
        return clone_loop(self._fresh[mode])

    def _record(self, i: int) -> None:
        """Row ``i``'s records of its last instant (reset values at ``t_0``)."""
        lp = self.loops[i]
        k = lp.k
        if k == 0:
            self.saturated[i], self.uniform[i], self.delivered[i] = False, True, True
            self.case[i] = 0
            self.sent_range[i] = lp.E0
            self.enc_offset[:, i] = 0.0
            return
        j = (k - 1) % lp._cap if lp.ring else k - 1
        self.saturated[i] = lp.h_sat[j]
        self.uniform[i] = lp.h_uni[j]
        self.delivered[i] = lp.h_deliv[j]
        self.case[i] = lp.h_case[j]
        self.sent_range[i] = lp.h_encE[j]
        self.enc_offset[:, i] = lp.enc.last_offset

    # ------------------------------------------------------------------ rows filled later
    def filled(self, i: int) -> bool:
        """Row ``i`` has a loop (always, except rows of :meth:`unfilled` not yet :meth:`put`)."""
        return i not in self._unfilled

    def put(self, i: int, loop: ClosedLoop) -> None:
        """Row ``i`` is now ``loop`` (kept, not copied; at any instant): its state is the
        loop's and its records are read off the loop's history. Its initial mode (kept by
        :meth:`clone`) is the controller's at ``t_0``, else the plant's recorded at ``t_0``.
        ``loop`` must be a :class:`~swq_gym.loop.ClosedLoop` of these rows' system, strategy
        and ``N``; an error names the row and what differs."""
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= i < self.B:
            raise OptionError(f"put needs a row index in 0..{self.B - 1}, got {i!r}")
        i = int(i)
        if not isinstance(loop, ClosedLoop):
            raise OptionError(f"put(row {i}): a ClosedLoop is needed, got "
                              f"{type(loop).__name__}")
        for what, have, want in (("strategy", loop.spec.name, self.strategy),
                                 ("N", loop.N, self.N)):
            if have != want:
                raise OptionError(f"put(row {i}): the loop's {what} is {have!r}, these rows' "
                                  f"is {want!r}")
        if loop.system is not self.system and loop.system.name != self.system.name:
            raise OptionError(f"put(row {i}): the loop's system is {loop.system.name!r}, these "
                              f"rows' is {self.system.name!r}")
        self.loops[i] = loop
        self._unfilled.discard(i)
        # the controller's mode at t_0, else the plant's recorded at t_0 (-1 where a ring has
        # overwritten it)
        self.modes0[i] = loop.q if loop.k == 0 else -1 if loop.ring else loop.h_sigma[0]
        self._record(i)

    def _need_filled(self, idx: Any) -> None:
        missing = sorted(self._unfilled.intersection(idx))
        if missing:
            raise RuntimeError(f"rows {missing[:8]} have no loop yet (ReferenceRows.unfilled): "
                               "put(i, loop) them first")

    def _all(self) -> list[ClosedLoop]:
        """The loops of every row (an error names the rows without one)."""
        if self._unfilled:
            self._need_filled(self._unfilled)
        return self.loops

    def _indices(self, rows: Any) -> list[int]:
        """``rows`` (a (B,) bool mask or indices) as a list of row indices, checked
        (:func:`~swq_gym.engines.batch.row_mask`; a list of in-range ints, what the env
        shells pass, as it is: no numpy on their one-row path)."""
        if type(rows) is list and all(type(i) is int for i in rows) and \
                (not rows or (min(rows) >= 0 and max(rows) < self.B)):
            return rows
        return np.flatnonzero(row_mask(rows, self.B)).tolist()  # type: ignore[no-any-return]

    # ------------------------------------------------------------------ state, over rows
    @property
    def x(self) -> FloatArray:
        return np.stack([lp.x for lp in self._all()], axis=-1)

    @property
    def e(self) -> FloatArray:
        """(n, B) the predictor error of active strategies (x(t_0) - 0 for passive ones)."""
        return np.stack([lp.e for lp in self._all()], axis=-1)

    @property
    def u(self) -> FloatArray:
        """(n_u, B) the held input of passive strategies."""
        return np.stack([lp.u for lp in self._all()], axis=-1)

    @property
    def q(self) -> np.ndarray:
        return np.array([lp.q for lp in self._all()], dtype=np.int64)

    @property
    def k(self) -> np.ndarray:
        return np.array([lp.k for lp in self._all()], dtype=np.int64)

    @property
    def enc_range(self) -> FloatArray:
        return np.array([lp.enc.range for lp in self._all()], dtype=np.float64)

    @property
    def dec_range(self) -> FloatArray:
        return np.array([lp.dec.range for lp in self._all()], dtype=np.float64)

    @property
    def enc_centre(self) -> FloatArray:
        return np.stack([lp.enc.centre for lp in self._all()], axis=-1)

    @property
    def dec_centre(self) -> FloatArray:
        return np.stack([lp.dec.centre for lp in self._all()], axis=-1)

    @property
    def norm(self) -> FloatArray:
        return np.array([lp.norm for lp in self._all()], dtype=np.float64)

    @property
    def stopped(self) -> np.ndarray:
        return np.array([bool(lp.stop_reason) for lp in self._all()])

    @property
    def stop_reason(self) -> list[str]:
        return [lp.stop_reason for lp in self._all()]

    @property
    def premise_ok(self) -> np.ndarray:
        return np.array([bool(lp.enc.premise_ok) for lp in self._all()])

    # ------------------------------------------------------------------ the interface
    def reset(self, rows: Any = None, initial_mode: Any = None) -> None:
        """Put ``rows`` (a (B,) bool mask or indices; default all) back to ``t_0``, optionally
        with new initial modes (an int or a (B,) array; only ``rows`` are read)."""
        r = slice(None) if rows is None else rows
        if initial_mode is not None:
            self.modes0[r] = initial_modes(initial_mode, self.B, self.system.n_modes)[r]
        for i in np.arange(self.B)[r].tolist():
            self.loops[i] = self._fresh_loop(int(self.modes0[i]))
            self._record(i)

    def step(self, lost: Any, mode: Any, switch_at: Any = None,
             inside: Inside | None = None, rows: Any = None) -> None:
        """Run period ``[t_k, t_{k+1})`` in every row that has not stopped (arguments as
        :meth:`swq_gym.engines.batch.BatchLoop.step`). ``rows`` (a (B,) bool mask or indices;
        default all): only these rows step, the others keep their state and records (their
        entries of the arguments are not read; they may be rows of :meth:`unfilled` not yet
        filled)."""
        B = self.B
        # per row as Python scalars (a list or a (B,) array as it is; other shapes through
        # numpy): no tiny-array numpy calls on the one-row path of the scalar envs
        ll, ml = _per_row(lost, B, bool), _per_row(mode, B, np.int64)
        if ll is None or ml is None:
            raise OptionError(f"lost and mode must have shape ({B},), got {_shape(lost)} and "
                              f"{_shape(mode)}")
        al = [False] * B if switch_at is None else _per_row(switch_at, B, bool)
        if al is None:
            raise OptionError(f"switch_at must have shape ({B},), got {_shape(switch_at)}")
        idx: Sequence[int] = range(B) if rows is None else self._indices(rows)
        if self._unfilled:
            self._need_filled(idx)
        m = self._n_modes
        bad = [ml[i] for i in idx if not 0 <= ml[i] < m]
        if bad:
            raise ScheduleError(f"mode outside 0..{m - 1}: {bad[:5]}")
        inside = {} if inside is None else inside
        loops = self.loops
        for i in idx:
            lp = loops[i]
            if lp.stop_reason:
                continue
            lp.step(bool(ll[i]), int(ml[i]), list(inside.get(i, ())), bool(al[i]))
            self._record(i)

    def clone(self, idx: Any) -> ReferenceRows:
        """Row ``j`` of the result is a copy of row ``idx[j]`` (:func:`clone_loop`)."""
        idx = clone_indices(idx, self.B)
        if self._unfilled:
            self._need_filled(idx.tolist())
        new = copy.copy(self)
        new.loops = [clone_loop(self.loops[i]) for i in idx.tolist()]
        new.B = int(idx.size)
        new.modes0 = self.modes0[idx].copy()
        new._unfilled = set()
        for name in ("saturated", "uniform", "delivered", "case", "sent_range", "enc_offset"):
            setattr(new, name, np.ascontiguousarray(getattr(self, name)[..., idx]))
        return new


def _per_row(v: Any, B: int, dtype: Any) -> list[Any] | None:
    """``v`` as a list of ``B`` per-row values (None if it does not hold ``B``): a list of
    ``B`` as it is, a (B,) array by ``tolist``, anything else through numpy (``dtype``)."""
    if type(v) is list:
        if len(v) == B and not isinstance(v[0], (list, tuple, np.ndarray)):
            return v
    elif isinstance(v, np.ndarray) and v.shape == (B,):
        return v.tolist()  # type: ignore[no-any-return]
    a = np.asarray(v, dtype=dtype).reshape(-1)
    return a.tolist() if a.shape == (B,) else None  # type: ignore[no-any-return]


def _shape(v: Any) -> tuple[int, ...]:
    return np.asarray(v).reshape(-1).shape


# ---------------------------------------------------------------------------------------------
def make_engine(system: str | SwitchedSystem, strategy: str = "S1", N: int = 3,
                batch: int = 1, engine: str = "auto", **options: Any) -> Engine:
    """``batch`` rows of (``system``, ``strategy``, ``N``) on an engine at ``t_0``.

    ``engine``: ``"batched"`` (:class:`~swq_gym.engines.batch.BatchLoop`: the strategies of
    :data:`~swq_gym.engines.batch.BATCHED`, no robustness option), ``"compiled"``
    (:class:`~swq_gym.engines.compiled.CompiledRows`: the strategies of
    :data:`~swq_gym.engines.compiled.COMPILED_STRATEGIES`, no robustness option, S4-ET's replay
    decoder; equal to the reference to rounding), ``"reference"`` (:class:`ReferenceRows`:
    every strategy and option) or ``"auto"`` (batched where it applies, else the reference;
    never the compiled engine: auto's engines are bit for bit the reference).
    ``options``: ``initial_mode``, ``x0``, ``E0``, ``divergence_threshold``, the strategy's
    options, ``robustness`` and ``seed`` (reference only when an option is on), ``exact``
    (the batched engine's; the reference and the compiled engine refuse ``exact=False``) and
    ``history`` (the decoder's ring of the batched and compiled engines; the reference keeps
    every instant and ignores it), ``capacity`` and ``ring`` (the reference's history buffers;
    the other engines ignore them). An impossible combination is an
    :class:`~swq_gym.errors.OptionError` naming it.
    """
    engine = engine_name(engine)
    rob = options.get("robustness")
    robust = rob is not None and bool(getattr(rob, "on", True))
    fast = options.get("exact", True) is False
    auto = engine == "auto"
    if engine == "auto":
        if robust and fast:
            raise OptionError(f"exact=False is the batched engine's fast mode, and the "
                              f"robustness options ({_describe(rob)}) run on the reference "
                              "engine only")
        engine = "batched" if law_family(strategy) in BATCHED and not robust else "reference"
    if engine == "batched":
        if law_family(strategy) not in BATCHED:
            why = reference_only(strategy) or f"strategy {strategy!r} has no batched form"
            raise OptionError(f"engine='batched': {why} (batched: {BATCHED}); use "
                              "engine='reference' or 'auto'")
        if robust:
            raise OptionError(f"engine='batched' cannot run robustness options "
                              f"({_describe(rob)}); use engine='reference' or 'auto'")
        kept: dict[str, Any] = {k: options.pop(k) for k in ("capacity", "ring") if k in options}
        try:
            return BatchLoop(system, strategy, N, batch=batch, **options)
        except EngineMismatch as err:  # a plug-in's laws off the template: say so, run it
            if not auto:
                raise
            warnings.warn(f"{err} (engine='auto': the reference engine runs it)",
                          EngineFallback, stacklevel=2)
        options.update(kept)
        engine = "reference"
    if engine == "compiled":
        why = compiled_unsupported(strategy, options)
        if why:
            raise OptionError(f"engine='compiled' cannot run {why}; use engine='batched', "
                              "'reference' or 'auto'")
        for name in ("capacity", "ring"):
            options.pop(name, None)
        return CompiledRows(system, strategy, N, batch=batch, **options)
    if fast:
        raise OptionError("engine='reference' is exact: exact=False is the batched engine's "
                          "fast mode (engine='batched')")
    options.pop("exact", None)
    options.pop("history", None)
    if not robust:
        options.pop("robustness", None)
    return ReferenceRows(system, strategy, N, batch=batch, **options)


def _describe(rob: Any) -> str:
    return rob.describe() if hasattr(rob, "describe") else repr(rob)
