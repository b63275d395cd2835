"""The compiled engine: ``B`` closed loops stepped by the fused kernels' period code (numba).

:class:`CompiledRows` implements :class:`swq_gym.engines.Engine` for the strategies the fused
kernels run (:data:`COMPILED_STRATEGIES`: S1, S1-cor, S2, S3, S4-TT, S4-ET with its default
``et_decoder="replay"``), no robustness option. Each :meth:`CompiledRows.step` is one call of
:func:`swq_gym.engines.kernels.engine_step`, which hands every running row's inputs (``lost``, ``mode``,
``switch_at`` and the switches ``inside`` the period) to the period function of its strategy -
:func:`~swq_gym.engines.kernels.s1_period`, :func:`~swq_gym.engines.kernels.origin_period` or
:func:`~swq_gym.engines.kernels.s4_period`, the code the fused envs run; no law is written here. The
rows are laid out as the fused envs lay them out (``F``, ``I``, ``AUX``, the decoder's ring
``HIST``; :mod:`swq_gym.engines.kernels`), without the env's columns (budget, plan, observation), and the
constants are the tables of a one-row :class:`~swq_gym.engines.batch.BatchLoop` prototype
(:func:`~swq_gym.engines.kernels.s1_tables`, :func:`~swq_gym.engines.kernels.origin_tables`,
:func:`~swq_gym.engines.kernels.s4_tables`), which also validates every option as the batched engine
does.

Numerics are the fused engine's: plain loops for the products and the split flows as a table of
``expm`` times a Taylor series, so a row equals the reference :class:`~swq_gym.loop.ClosedLoop`
(and the exact :class:`~swq_gym.engines.batch.BatchLoop`) to rounding, not bit for bit; every discrete
record (deliveries, saturation, uniformity, the encoder's case, the premise flag, the controller
mode, the period, the stops) is the same (tests/test_compiled_engine.py). Rows are independent:
a row's result never depends on the batch around it. Like BatchLoop, the decoder keeps a ring
of ``history`` instants (default 256): a Case 8 rebuild (S1-S3) or an S4-ET zoom-out replay
reaching back further stops the row with BatchLoop's reason, where the reference runs on.

The first step of a process compiles the kernel or loads it from numba's cache
(``swq_gym/__pycache__``; a compile takes about a minute, once per machine and source change).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any

import numpy as np

from .._numba_cache import compile_notice
from .._types import FloatArray
from ..errors import OptionError, ScheduleError, check_batch
from ..model import SwitchedSystem
from ..strategies import law_family, reference_only
from ..systems import resolve
from . import kernels as kn
from .batch import BatchLoop, Inside, _inf_norm, clone_indices, initial_modes, row_mask
from .period_step import PeriodStep
from .threads import row_ranges, run_ranges

#: Strategies of the compiled engine (those of the fused kernels), their code in the kernels'
#: int parameters and the function that makes their constants' tables (the fused envs use these
#: too)
COMPILED_STRATEGIES = ("S1", "S1-cor", "S2", "S3", "S4-TT", "S4-ET")
STRATEGY_KIND = {"S1": kn.KIND_S1, "S1-cor": kn.KIND_S1, "S2": kn.KIND_S2, "S3": kn.KIND_S3,
                 "S4-TT": kn.KIND_S4_TT, "S4-ET": kn.KIND_S4_ET}
STRATEGY_TABLES = {kn.KIND_S1: kn.s1_tables, kn.KIND_S2: kn.origin_tables,
                   kn.KIND_S3: kn.origin_tables, kn.KIND_S4_TT: kn.s4_tables,
                   kn.KIND_S4_ET: kn.s4_tables}


def strategy_slots(proto: BatchLoop) -> Any:
    """The range-law slots the period code calls (:mod:`.law_slots`): the laws of the
    prototype's encoder and decoder (a built-in strategy's or a plug-in's on its family's
    template), compiled (:func:`~.law_slots.slots_for`)."""
    from .law_slots import slots_for

    return slots_for(law_family(proto.strategy), *proto.sides)


def compiled_unsupported(strategy: str, options: Mapping[str, Any]) -> str:
    """Why the compiled engine cannot run ``strategy`` with these options ("" if it can):
    another strategy, a robustness option on, ``exact=False`` (the batched engine's fast mode)
    or S4-ET's as-printed decoder."""
    plugin = reference_only(strategy)
    if plugin:
        return plugin
    fam = law_family(strategy)
    if fam not in COMPILED_STRATEGIES:
        return f"strategy {strategy!r} (compiled: {COMPILED_STRATEGIES})"
    rob = options.get("robustness")
    if rob is not None and bool(getattr(rob, "on", True)):
        what = rob.describe() if hasattr(rob, "describe") else repr(rob)
        return f"robustness options ({what}; they run on the reference engine only)"
    if options.get("exact", True) is False:
        return ("exact=False (the batched engine's fast mode; the compiled engine has one "
                "numerics, equal to the reference to rounding)")
    if fam == "S4-ET" and options.get("et_decoder", "replay") != "replay":
        return (f"S4-ET's et_decoder={options['et_decoder']!r} (per row, the C library's "
                "powers; compiled: the default 'replay')")
    return ""


def initial_rows(proto: BatchLoop, kind: int, n_float: int,
                 n_int: int) -> tuple[FloatArray, np.ndarray, FloatArray]:
    """A row at ``t_0`` in the kernels' layout (``BatchLoop.reset`` of the one-row prototype
    ``proto``): ``F0`` (``n_float``), ``I0`` (``n_int``, int32) with the period's columns set
    (the rest zero, for a caller's own columns) and the ring ``H0`` (H, 2n + 1). The compiled
    engine's rows and the fused env's rows (:class:`~swq_gym.envs.fused.FusedAttackerRows`)
    start from it."""
    n = proto.system.n_x
    cols = kn.float_columns(n)
    F0 = np.zeros(n_float)
    F0[cols["x"]] = proto.x0
    F0[cols["e"]] = proto.x0 if proto.active else 0.0  # S3, S4: the held input u = 0
    F0[cols["enc_range"]] = proto.E0
    F0[cols["dec_range"]] = proto.E0
    F0[cols["sent_range"]] = proto.E0
    I0 = np.zeros(n_int, dtype=np.int32)
    I0[kn.LAST_SWITCH_PERIOD] = -1
    I0[kn.SYNC_PREV] = I0[kn.UNIFORM] = I0[kn.DELIVERED] = I0[kn.PREMISE] = 1
    for col in (kn.ENC_ACK_NOW, kn.ENC_ACK_PREV, kn.ENC_FRESH, kn.DEC_ACK_NOW,
                kn.DEC_ACK_BEFORE, kn.DEC_FRESH):  # S2, S3: no loss before the start, Case 1-a
        I0[col] = 1
    I0[kn.ENC_ZOOM_AT] = I0[kn.DEC_LAST_DELIVERY] = -1  # S4-ET: none yet
    I0[kn.CTRL_MODE] = I0[kn.ENC_Q] = I0[kn.DEC_Q] = int(proto.modes0[0])
    hist = kn.columns(kn.HIST_LAYOUT, n)
    H0 = np.full((proto.H, hist["end"].start), np.nan)
    H0[0, hist["range"]] = proto.E0
    H0[0, hist["centre"]] = H0[0, hist["pred"]] = 0.0
    if kind == kn.KIND_S4_ET:  # the encoder's ring of ranges: E^e_0
        H0[0, kn.H_ENC_RANGE] = proto.E0
    return F0, I0, H0


class CompiledRows(PeriodStep):
    """``B`` closed loops on the compiled kernels behind the :class:`~swq_gym.engines.Engine`
    interface (the module docstring).

    Arguments as :class:`~swq_gym.engines.batch.BatchLoop`'s: ``x0``, ``E0``, ``divergence_threshold``,
    ``initial_mode`` (an int or one per row), ``history`` (the decoder's ring; S4-ET needs more
    than its ``n_max``) and the strategy's options; ``exact`` is accepted if True (this engine has
    one numerics) and a robustness option only when it is off. ``threads`` (1, a positive
    integer or ``"auto"``, :func:`~swq_gym.engines.threads.resolve_threads`): the threads that
    step the rows; every row's result is the same on any number of them, bit for bit. An impossible combination is an
    :class:`~swq_gym.errors.OptionError` naming it (:func:`compiled_unsupported`).

    The state arrays are copies read off the row tables at each access (writing into them
    changes nothing). The row tables themselves are ``F`` (B, 6n + 5) float, ``I`` (B,
    :data:`~swq_gym.engines.kernels.N_INT`) int32, ``AUX`` (B, 3n), ``HIST`` (history, B, 2n + 1) in
    :mod:`swq_gym.engines.kernels`' layout, and ``OFFSET`` (n, B) the offset each row quantized at its
    last instant (``enc_offset``).
    """

    #: the engine's name (:data:`ENGINES`)
    name = "compiled"

    def __init__(self, system: str | SwitchedSystem, strategy: str = "S1", N: int = 3,
                 batch: int = 1, initial_mode: Any = 0, history: int = 256,
                 threads: int | str = 1, **options: Any) -> None:
        why = compiled_unsupported(strategy, options)
        if why:
            raise OptionError(f"engine='compiled' cannot run {why}; use engine='batched' or "
                              "'reference'")
        B = self.B = check_batch(batch)
        options.pop("exact", None)
        options.pop("robustness", None)  # off (compiled_unsupported)
        self.system: SwitchedSystem = resolve(system)
        modes0 = initial_modes(initial_mode, B, self.system.n_modes)
        # the prototype validates everything (N, options, x0, E0, history) as the batched
        # engine does, and its tables are the kernels' constants (FusedAttackerRows does the
        # same)
        proto = BatchLoop(self.system, strategy, N, batch=1, initial_mode=int(modes0[0]),
                          exact=True, history=history, **options)
        self.strategy: str = strategy
        self.N: int = proto.N
        self.E0 = proto.E0
        self.H = proto.H
        self.divergence_threshold = proto.divergence_threshold
        self.active = proto.active
        kind = self.kind = STRATEGY_KIND[law_family(strategy)]
        self.mats, self.gam, fp, ip, self.GT, self.FT = STRATEGY_TABLES[kind](proto)
        self.laws = strategy_slots(proto)
        self.fpar = np.ascontiguousarray(fp, dtype=np.float64)
        n_max = int(proto.c.n_max) if kind == kn.KIND_S2 else 0
        # ipar: the period's entries, the fused env's (unused here: zeros), then the strategy,
        # S2's n_max and the attacker's (none)
        self.ipar = np.concatenate([np.asarray(ip, dtype=np.int64),
                                    np.zeros(kn.I_KIND - ip.size, dtype=np.int64),
                                    np.array([kind, n_max, 0, -1], dtype=np.int64)])
        n = self.n = self.system.n_x
        self.nu = self.system.n_u
        cols = self._cols = kn.float_columns(n)
        # the initial row (BatchLoop.reset), as the fused env's rows start
        self._F0, self._I0, self._H0 = initial_rows(proto, kind, cols["end"].start, kn.N_INT)
        self._what = ("an S4-ET zoom-out rebuild (equ_Ekd_ack_et, et_decoder='replay')"
                      if kind == kn.KIND_S4_ET else "a Case 8 rebuild")
        self.modes0 = modes0.copy()
        self.F = np.zeros((B, self._F0.size))
        self.AUX = np.zeros((B, kn.columns(kn.AUX_LAYOUT, n)["end"].start))
        self.I = np.zeros((B, kn.N_INT), dtype=np.int32)
        self.HIST = np.zeros((self.H, B, self._H0.shape[1]))
        self.OFFSET = np.zeros((n, B))
        #: threads that step the rows (1, a positive int or "auto": :mod:`.threads`) and the
        #: row ranges they take; rows are independent, so results do not depend on them
        self._threads_option = threads
        self.threads, self._ranges = row_ranges(threads, B)
        self.S = np.zeros((self.threads, kn.N_SCRATCH, 2 * n))  # scratch, one per thread
        self.reset()

    # ------------------------------------------------------------------ the interface
    def reset(self, rows: Any = None, initial_mode: Any = None) -> None:
        """Put ``rows`` (a (B,) bool mask or indices; default all) back to ``t_0``, optionally
        with new initial modes (an int or a (B,) array; only ``rows`` are read)."""
        r = np.arange(self.B) if rows is None else np.arange(self.B)[rows]
        if initial_mode is not None:
            self.modes0[r] = initial_modes(initial_mode, self.B, self.system.n_modes)[r]
        self.F[r] = self._F0
        self.AUX[r] = 0.0
        self.I[r] = self._I0
        q0 = self.modes0[r].astype(np.int32)
        self.I[r, kn.CTRL_MODE] = q0
        self.I[r, kn.ENC_Q] = q0
        self.I[r, kn.DEC_Q] = q0
        self.HIST[:, r] = self._H0[:, None, :]
        self.OFFSET[:, r] = 0.0

    def step(self, lost: Any, mode: Any, switch_at: Any = None,
             inside: Inside | None = None, rows: Any = None) -> None:
        """Run period ``[t_k, t_{k+1})`` in every row that has not stopped (arguments and
        errors as :meth:`swq_gym.engines.batch.BatchLoop.step`; the switches ``inside`` are checked
        before any row steps: offsets in ``[0, tau_s]`` in order, modes in range, and none under
        S1-cor in a running row). ``rows`` (a (B,) bool mask or indices; default all): only
        these rows step, the others keep their state and records (their entries of the
        arguments are not read)."""
        B = self.B
        lost = np.ascontiguousarray(np.asarray(lost, dtype=bool).reshape(-1))
        mode = np.ascontiguousarray(np.asarray(mode, dtype=np.int64).reshape(-1))
        if lost.shape != (B,) or mode.shape != (B,):
            raise OptionError(f"lost and mode must have shape ({B},), got {lost.shape} and "
                              f"{mode.shape}")
        on = np.ones(B, dtype=bool) if rows is None else row_mask(rows, B)
        if rows is not None and not on.all():
            mode = np.where(on, mode, 0)
            if inside:
                inside = {i: v for i, v in inside.items()  # a bad row index still errs
                          if not (isinstance(i, (int, np.integer)) and 0 <= i < B and not on[i])}
        m = self.system.n_modes
        if mode.min() < 0 or mode.max() >= m:
            raise ScheduleError(f"mode outside 0..{m - 1}: {mode[(mode < 0) | (mode >= m)][:5]}")
        at = np.zeros(B, dtype=bool) if switch_at is None else \
            np.ascontiguousarray(np.asarray(switch_at, dtype=bool).reshape(-1))
        if at.shape != (B,):
            raise OptionError(f"switch_at must have shape ({B},), got {at.shape}")
        nins, offs, modes = self._inside(inside)
        def run(r: int, t: int) -> None:
            lo, hi = self._ranges[r]
            kn.engine_step(self.F, self.AUX, self.I, self.HIST, lost, mode, at, nins, offs,
                           modes, self.mats, self.gam, self.fpar, self.ipar, self.GT, self.FT,
                           self.OFFSET, self.S[t], on, lo, hi, self.laws.addresses)

        with compile_notice("CompiledRows"):
            if self.threads == 1:
                run(0, 0)
            else:
                run_ranges(len(self._ranges), self.threads, run)

    def _inside(self, inside: Inside | None) -> tuple[np.ndarray, FloatArray, np.ndarray]:
        """The switches inside the period as the kernel's per-row arrays (count, offsets,
        modes), checked (the kernel reads them unchecked)."""
        B = self.B
        nins = np.zeros(B, dtype=np.int64)
        rows = {} if not inside else {i: list(v) for i, v in inside.items() if len(v)}
        W = max((len(v) for v in rows.values()), default=0)
        offs = np.zeros((B, max(W, 1)))
        modes = np.zeros((B, max(W, 1)), dtype=np.int64)
        if not rows:
            return nins, offs, modes
        m, tau = self.system.n_modes, self.system.tau_s
        stopped = self.I[:, kn.STOP] != kn.STOP_NONE
        for i, ins in rows.items():
            if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= i < B:
                raise OptionError(f"inside: row {i!r} outside 0..{B - 1}")
            if law_family(self.strategy) == "S1-cor" and not stopped[i]:
                raise ScheduleError(
                    f"S1-cor (Corollary 1) needs switches at sampling instants; row {i}, "
                    f"period {int(self.I[i, kn.PERIOD])} has a switch {float(ins[0][0]):.6g} s "
                    "after t_k")
            t0 = 0.0
            for s, (off, md) in enumerate(ins):
                off, md = float(off), int(md)
                if not t0 <= off <= tau:  # also NaN
                    raise ScheduleError(f"inside: row {i}'s switch offsets must be in order in "
                                        f"[0, tau_s = {tau:g}], got {[o for o, _ in ins]}")
                if not 0 <= md < m:
                    raise ScheduleError(f"inside: row {i} switches to mode {md}, outside "
                                        f"0..{m - 1}")
                offs[i, s], modes[i, s] = off, md
                t0 = off
            nins[i] = len(ins)
        return nins, offs, modes

    def clone(self, idx: Any) -> CompiledRows:
        """Row ``j`` of the result is a copy of row ``idx[j]`` (every row table indexed; the
        constants' tables are shared: never written)."""
        idx = clone_indices(idx, self.B)
        new = copy.copy(self)
        new.B = int(idx.size)
        new.F = np.ascontiguousarray(self.F[idx])
        new.AUX = np.ascontiguousarray(self.AUX[idx])
        new.I = np.ascontiguousarray(self.I[idx])
        # np.take along the row axis: the same copy as fancy indexing, several times faster on
        # the history ring (the searches clone every period)
        new.HIST = np.ascontiguousarray(np.take(self.HIST, idx, axis=1))
        new.OFFSET = np.ascontiguousarray(np.take(self.OFFSET, idx, axis=1))
        new.modes0 = self.modes0[idx].copy()
        th = self._threads_option
        new.threads, new._ranges = row_ranges(th if isinstance(th, str) else min(th, new.B),
                                              new.B)
        new.S = np.zeros((new.threads,) + self.S.shape[1:])  # its own scratch, per thread
        return new

    # ------------------------------------------------------------------ state, over rows
    def _fcols(self, name: str) -> FloatArray:
        """(w, B) copy of the float columns ``name`` (kernels.float_columns)."""
        return np.ascontiguousarray(self.F[:, self._cols[name]].T)

    @property
    def x(self) -> FloatArray:
        """(n, B) x(t_k)."""
        return self._fcols("x")

    @property
    def e(self) -> FloatArray:
        """(n, B) the predictor error (active strategies: S1, S1-cor, S2)."""
        if not self.active:
            raise AttributeError(f"{self.strategy} is passive: it holds an input u, no "
                                 "predictor error e")
        return self._fcols("e")

    @property
    def u(self) -> FloatArray:
        """(n_u, B) the held input (passive strategies: S3, S4-TT, S4-ET)."""
        if self.active:
            raise AttributeError(f"{self.strategy} is active: it has a predictor error e, no "
                                 "held input u")
        return np.ascontiguousarray(self.F[:, self.n: self.n + self.nu].T)

    @property
    def q(self) -> np.ndarray:
        return self.I[:, kn.CTRL_MODE].astype(np.int64)

    @property
    def k(self) -> np.ndarray:
        return self.I[:, kn.PERIOD].astype(np.int64)

    @property
    def enc_range(self) -> FloatArray:
        return self._fcols("enc_range")[0]

    @property
    def dec_range(self) -> FloatArray:
        return self._fcols("dec_range")[0]

    @property
    def enc_centre(self) -> FloatArray:
        return self._fcols("enc_centre")

    @property
    def dec_centre(self) -> FloatArray:
        return self._fcols("dec_centre")

    @property
    def norm(self) -> FloatArray:
        """(B,) ``||x(t_k)||_inf`` (NaN-propagating, as BatchLoop's)."""
        return _inf_norm(self.x)

    @property
    def stopped(self) -> np.ndarray:
        return self.I[:, kn.STOP] != kn.STOP_NONE

    @property
    def stop_reason(self) -> list[str]:
        """B strings ("" while running), worded as BatchLoop's (:func:`kernels.stop_message`)."""
        out = [""] * self.B
        stopc = self._cols["stop_value"].start
        for i in np.flatnonzero(self.stopped).tolist():
            r = self.I[i]
            out[i] = kn.stop_message(int(r[kn.STOP]), int(r[kn.STOP_K]),
                                     float(self.F[i, stopc]), self.divergence_threshold,
                                     int(r[kn.EXHAUST]), self.H, self._what)
        return out

    @property
    def premise_ok(self) -> np.ndarray:
        return self.I[:, kn.PREMISE] == 1

    @property
    def saturated(self) -> np.ndarray:
        return self.I[:, kn.SAT] == 1

    @property
    def uniform(self) -> np.ndarray:
        return self.I[:, kn.UNIFORM] == 1

    @property
    def delivered(self) -> np.ndarray:
        return self.I[:, kn.DELIVERED] == 1

    @property
    def case(self) -> np.ndarray:
        return self.I[:, kn.CASE].astype(np.int64)

    @property
    def sent_range(self) -> FloatArray:
        return self._fcols("sent_range")[0]

    @property
    def enc_offset(self) -> FloatArray:
        """(n, B) the offset quantized at the last instant (``x - x^{e*}``: the predictor error
        or the Case 7-8 open-loop offset for S1, ``x`` itself for S2-S4; 0 after a reset)."""
        return self.OFFSET.copy()
