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
  one per row, for every strategy and the robustness options (:mod:`swq_gym.robustness`).

:func:`make_engine` picks one (``engine="auto"``: the numpy engine where it applies, else the
reference; ``auto`` never picks the compiled engine, whose rows equal the reference only to
rounding, where auto's choices are bit for bit) or builds the one named, and refuses an
impossible combination by name. A new engine is a module of this package that implements
:class:`Engine`, and is added to :data:`ENGINES` and :func:`make_engine`; tests then hold it to the reference
(tests/test_engine.py bit for bit, tests/test_compiled_engine.py to rounding)."""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .._types import FloatArray
from ..errors import OptionError, ScheduleError
from ..loop import ClosedLoop
from ..model import SwitchedSystem
from ..systems import resolve
from .batch import BATCHED, BatchLoop
from .compiled import CompiledRows, compiled_unsupported

#: Engine names of :func:`make_engine` (``"auto"`` picks one of the others).
ENGINES = ("auto", "batched", "compiled", "reference")

Inside = Mapping[int, Sequence[tuple[float, int]]]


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
             inside: Inside | None = None) -> None:
        """Run period ``[t_k, t_{k+1})`` in every row that has not stopped: ``lost`` (B,) bool
        (packet ``k`` jammed), ``mode`` (B,) int (sigma(t_k)), ``switch_at`` (B,) bool (a switch
        exactly at ``t_k``), ``inside`` ``{row: [(offset s, new mode), ...]}`` for the rows
        with plant switches strictly inside the period."""

    def clone(self, idx: Any) -> Engine:
        """A new engine whose row ``j`` is a copy of row ``idx[j]``; the two never share
        mutable state."""


#: The attributes :class:`Engine` names (tests/test_engine.py checks each engine has them).
ENGINE_STATE = ("B", "system", "strategy", "N", "x", "q", "k", "enc_range", "dec_range",
                "enc_centre", "dec_centre", "norm", "stopped", "stop_reason", "premise_ok",
                "saturated", "uniform", "delivered", "case", "sent_range", "enc_offset")
ENGINE_METHODS = ("reset", "step", "clone")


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
class ReferenceRows:
    """The reference engine: one :class:`~swq_gym.loop.ClosedLoop` per row behind the
    :class:`Engine` interface (every strategy and the robustness options).

    ``options``: ClosedLoop's keywords (``x0``, ``E0``, ``divergence_threshold``,
    ``robustness``, ``seed``, ``capacity``, ``ring`` and the strategy's options), the same for
    every row (one ``seed``: every row draws the same robustness streams). ``initial_mode``: an
    int or one per row. A row stops as its loop stops (``stop_reason``) and then keeps its state
    and records; :meth:`reset` gives a row a fresh loop (a copy of one built once per initial
    mode). The state arrays are read off the loops at each access (copies: writing into them
    changes nothing); the records of the last instant are kept here as each row steps.
    """

    def __init__(self, system: str | SwitchedSystem, strategy: str = "S1", N: int = 3,
                 batch: int = 1, initial_mode: Any = 0, **options: Any) -> None:
        if isinstance(batch, bool) or int(batch) != batch or batch < 1:
            raise OptionError(f"batch must be a positive integer, got {batch!r}")
        system = resolve(system)
        modes0 = np.broadcast_to(np.asarray(initial_mode, dtype=np.int64), (int(batch),))
        if modes0.min() < 0 or modes0.max() >= system.n_modes:
            raise OptionError(f"initial_mode outside 0..{system.n_modes - 1}: {modes0}")
        options.setdefault("capacity", 64)
        self._build: tuple[SwitchedSystem, str, int, dict[str, Any]] | None = (
            system, strategy, N, dict(options))
        self._fresh: dict[int, ClosedLoop] = {}
        self._init([self._fresh_loop(int(m)) for m in modes0.tolist()], modes0)

    @classmethod
    def from_loops(cls, loops: Sequence[ClosedLoop]) -> ReferenceRows:
        """Rows over the given loops (kept, not copied; at any instant). Such rows cannot be
        :meth:`reset` (their construction arguments are unknown)."""
        loops = list(loops)
        if not loops:
            raise OptionError("ReferenceRows needs at least one loop")
        new = cls.__new__(cls)
        new._build = None
        new._fresh = {}
        # the initial modes (clone and reset keep them): the controller's at t_0, else the
        # plant's mode recorded at t_0 (-1 where a ring has overwritten it)
        new._init(loops, np.array([lp.q if lp.k == 0 else -1 if lp.ring else lp.h_sigma[0]
                                   for lp in loops], dtype=np.int64))
        return new

    def _init(self, loops: list[ClosedLoop], modes0: np.ndarray) -> None:
        first = loops[0]
        self.loops = loops
        self.B = len(loops)
        self.system: SwitchedSystem = first.system
        self.strategy: str = first.spec.name
        self.N: int = first.N
        self.modes0 = np.array(modes0, dtype=np.int64)
        n, B = self.system.n_x, self.B
        self.saturated = np.zeros(B, dtype=bool)
        self.uniform = np.ones(B, dtype=bool)
        self.delivered = np.ones(B, dtype=bool)
        self.case = np.zeros(B, dtype=np.int64)
        self.sent_range = np.zeros(B)
        self.enc_offset = np.zeros((n, B))
        for i in range(B):
            self._record(i)

    def _fresh_loop(self, mode: int) -> ClosedLoop:
        if self._build is None:
            raise OptionError("rows made by ReferenceRows.from_loops cannot be reset (the "
                              "loops' construction arguments are unknown); build them with "
                              "ReferenceRows(system, strategy, N, ...) or make_engine")
        if mode not in self._fresh:
            system, strategy, N, options = self._build
            self._fresh[mode] = ClosedLoop(system, strategy, N, initial_mode=mode, **options)
        return clone_loop(self._fresh[mode])

    def _record(self, i: int) -> None:
        """Row ``i``'s records of its last instant (reset values at ``t_0``)."""
        lp = self.loops[i]
        if lp.k == 0:
            self.saturated[i], self.uniform[i], self.delivered[i] = False, True, True
            self.case[i] = 0
            self.sent_range[i] = lp.E0
            self.enc_offset[:, i] = 0.0
            return
        j = (lp.k - 1) % lp._cap if lp.ring else lp.k - 1
        self.saturated[i] = lp.h_sat[j]
        self.uniform[i] = lp.h_uni[j]
        self.delivered[i] = lp.h_deliv[j]
        self.case[i] = lp.h_case[j]
        self.sent_range[i] = lp.h_encE[j]
        self.enc_offset[:, i] = lp.enc.last_offset

    # ------------------------------------------------------------------ state, over rows
    @property
    def x(self) -> FloatArray:
        return np.stack([lp.x for lp in self.loops], axis=-1)

    @property
    def e(self) -> FloatArray:
        """(n, B) the predictor error of active strategies (x(t_0) - 0 for passive ones)."""
        return np.stack([lp.e for lp in self.loops], axis=-1)

    @property
    def u(self) -> FloatArray:
        """(n_u, B) the held input of passive strategies."""
        return np.stack([lp.u for lp in self.loops], axis=-1)

    @property
    def q(self) -> np.ndarray:
        return np.array([lp.q for lp in self.loops], dtype=np.int64)

    @property
    def k(self) -> np.ndarray:
        return np.array([lp.k for lp in self.loops], dtype=np.int64)

    @property
    def enc_range(self) -> FloatArray:
        return np.array([lp.enc.range for lp in self.loops], dtype=np.float64)

    @property
    def dec_range(self) -> FloatArray:
        return np.array([lp.dec.range for lp in self.loops], dtype=np.float64)

    @property
    def enc_centre(self) -> FloatArray:
        return np.stack([lp.enc.centre for lp in self.loops], axis=-1)

    @property
    def dec_centre(self) -> FloatArray:
        return np.stack([lp.dec.centre for lp in self.loops], axis=-1)

    @property
    def norm(self) -> FloatArray:
        return np.array([lp.norm for lp in self.loops], dtype=np.float64)

    @property
    def stopped(self) -> np.ndarray:
        return np.array([bool(lp.stop_reason) for lp in self.loops])

    @property
    def stop_reason(self) -> list[str]:
        return [lp.stop_reason for lp in self.loops]

    @property
    def premise_ok(self) -> np.ndarray:
        return np.array([bool(lp.enc.premise_ok) for lp in self.loops])

    # ------------------------------------------------------------------ the interface
    def reset(self, rows: Any = None, initial_mode: Any = None) -> None:
        """Put ``rows`` (a (B,) bool mask or indices; default all) back to ``t_0``, optionally
        with new initial modes (an int or a (B,) array; only ``rows`` are read)."""
        r = slice(None) if rows is None else rows
        if initial_mode is not None:
            modes = np.broadcast_to(np.asarray(initial_mode, dtype=np.int64), (self.B,))
            if modes.min() < 0 or modes.max() >= self.system.n_modes:
                raise OptionError(f"initial_mode outside 0..{self.system.n_modes - 1}")
            self.modes0[r] = modes[r]
        for i in np.arange(self.B)[r].tolist():
            self.loops[i] = self._fresh_loop(int(self.modes0[i]))
            self._record(i)

    def step(self, lost: Any, mode: Any, switch_at: Any = None,
             inside: Inside | None = None) -> None:
        """Run period ``[t_k, t_{k+1})`` in every row that has not stopped (arguments as
        :meth:`swq_gym.engines.batch.BatchLoop.step`)."""
        B = self.B
        lost = np.asarray(lost, dtype=bool).reshape(-1)
        mode = np.asarray(mode, dtype=np.int64).reshape(-1)
        if lost.shape != (B,) or mode.shape != (B,):
            raise OptionError(f"lost and mode must have shape ({B},), got {lost.shape} and "
                              f"{mode.shape}")
        m = self.system.n_modes
        if mode.min() < 0 or mode.max() >= m:
            raise ScheduleError(f"mode outside 0..{m - 1}: {mode[(mode < 0) | (mode >= m)][:5]}")
        at = np.zeros(B, dtype=bool) if switch_at is None else \
            np.asarray(switch_at, dtype=bool).reshape(-1)
        if at.shape != (B,):
            raise OptionError(f"switch_at must have shape ({B},), got {at.shape}")
        inside = {} if inside is None else inside
        for i, lp in enumerate(self.loops):
            if lp.stop_reason:
                continue
            lp.step(bool(lost[i]), int(mode[i]), list(inside.get(i, ())), bool(at[i]))
            self._record(i)

    def clone(self, idx: Any) -> ReferenceRows:
        """Row ``j`` of the result is a copy of row ``idx[j]`` (:func:`clone_loop`)."""
        idx = np.asarray(idx, dtype=np.int64).reshape(-1)
        if idx.size == 0 or idx.min() < 0 or idx.max() >= self.B:
            raise OptionError(f"clone needs row indices in 0..{self.B - 1}, got "
                              f"{idx.tolist()[:8]}")
        new = copy.copy(self)
        new.loops = [clone_loop(self.loops[i]) for i in idx.tolist()]
        new.B = int(idx.size)
        new.modes0 = self.modes0[idx].copy()
        for name in ("saturated", "uniform", "delivered", "case", "sent_range", "enc_offset"):
            setattr(new, name, np.ascontiguousarray(getattr(self, name)[..., idx]))
        return new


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
    if engine not in ENGINES:
        raise OptionError(f"engine must be one of {ENGINES}, got {engine!r}")
    rob = options.get("robustness")
    robust = rob is not None and bool(getattr(rob, "on", True))
    fast = options.get("exact", True) is False
    if engine == "auto":
        if robust and fast:
            raise OptionError(f"exact=False is the batched engine's fast mode, and the "
                              f"robustness options ({_describe(rob)}) run on the reference "
                              "engine only")
        engine = "batched" if strategy in BATCHED and not robust else "reference"
    if engine == "batched":
        if strategy not in BATCHED:
            raise OptionError(f"engine='batched': strategy {strategy!r} has no batched form "
                              f"(batched: {BATCHED}); use engine='reference' or 'auto'")
        if robust:
            raise OptionError(f"engine='batched' cannot run robustness options "
                              f"({_describe(rob)}); use engine='reference' or 'auto'")
        for name in ("capacity", "ring"):
            options.pop(name, None)
        return BatchLoop(system, strategy, N, batch=batch, **options)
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
