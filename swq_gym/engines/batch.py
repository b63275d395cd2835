"""The batched engine: ``B`` closed loops of one system, strategy and ``N``, stepped together.

:class:`BatchLoop` runs the same period as :meth:`swq_gym.loop.ClosedLoop.step` (docs/architecture.md; the
order of the operations is the scalar core's, law by law) on numpy arrays whose *last* axis is
the row (``x`` has shape ``(n, B)``: long contiguous inner loops, which is what makes numpy fast
here), for every strategy (:data:`BATCHED`): S1 and S1-cor (Lemmas 1-2, Corollary 1), S2
(Lemma 4), S3 (Lemma 5), S4-TT (Theorem thm_time) and S4-ET (Theorem thm1_ET). The laws are the
strategy modules' (``strategies/s1.py``, ``s2.py``, ``s3.py``, ``origin.py``, ``s4.py``); their
constants come from the scalar encoder that :func:`swq_gym.strategies.build` makes.

* S1 (with ACK): the case selection and premise checks are the functions of
  ``strategies/s1.py`` (``s1_encoder_case``, ``s1_decoder_case``, ``case8_periods``, ...) that
  the scalar encoder and decoder call and the fused kernel compiles, applied to arrays over
  rows; the range laws are the scalar encoder's and decoder's own (``range_law``:
  ``s1_encoder_range``, ``s1_decoder_range``, or a plug-in's on the S1 template); Case 7 auxiliaries and Case 8 rebuilds loop
  over their (few) rows' outage lengths with masks.
* S2-S3 (with ACK): the range laws are the scalar encoder's and decoder's own (``range_law``,
  on each row's constants, :meth:`BatchLoop._range_laws`); the case of each row is chosen by
  the very functions
  the scalar encoder and decoder call (``strategies/origin.py``: ``encoder_case``,
  ``decoder_case``, ``first_lost``, ...).
* S4 (no ACK): the range laws are pure functions of numbers (``strategies/s4.py``: ``tt_range``,
  ``et_encoder_range``, ``et_quiet_range``, ``et_replay``, ``et_as_printed``) written with
  :mod:`swq_gym.elementwise`, so :meth:`BatchLoop._step_s4` calls the very functions
  the scalar encoder and decoder call (each side's ``range_law``: ``tt_range``,
  ``et_encoder_range``, ``et_quiet_range``, the ET decoder's ``zoom_law``, or a plug-in's), on
  arrays over rows (the TT clock's Scenario and varphi_5
  jumps per row from ``k``; the ET trigger, zoom-out and replay elementwise); the as-printed ET
  decoder (``et_decoder="as-printed"``, C library powers) runs per row on Python numbers. S4-ET
  keeps the encoder's ranges, the decoder's ranges and its switching instants in rings of
  ``history`` instants.

Encoder and decoder keep separate arrays (``enc_*`` and ``dec_*``) and meet only through what
the packet carries (digits, mode, last switch period) and the ACK, as in the scalar core, so
uniformity (``enc_range == dec_range`` and bit-equal centres) is measured, not assumed.

Matrix-vector products (per row, ``M_i @ z_i`` with ``M_i`` picked by the row's modes):

* ``exact=True`` (the default) calls the same BLAS routine as the scalar core's ``M @ z``, so row
  ``i`` is bit for bit the :class:`ClosedLoop` given the same inputs (tests/test_batch.py checks
  it for every batched strategy and option).
* ``exact=False`` makes one BLAS matrix product per group of rows that share a map (a plant
  and a controller mode): faster at large ``B``, equal to the exact mode up to rounding, and
  deterministic for given inputs and ``B``; a row's last bits may depend on how many rows share
  its map. Encoder and decoder still agree bit for bit: the decoder's predictor step reuses the
  encoder's whenever their inputs agree bit for bit (as they must under uniformity). The few
  rows of Cases 7-8 use BLAS per row. The split maps of periods with a switch inside come from
  a batched Padé-13 exponential (``_expm_stack``; scipy's stacked ``expm`` loops in Python).

Rows that have stopped (``stop_reason``: divergence past the threshold, range overflow or
underflow, or a decoder rebuild - S1-S3's Case 8, S4-ET's zoom-out replay - reading further back
than the ``history`` ring) are frozen: later steps leave their state unchanged. A stop for the
ring is the batch's own (the reference loop keeps every instant): the row is never silently
wrong. The robustness options (:mod:`swq_gym.robustness`: ``range_floor``, plant mismatch,
disturbance, noise) run on :class:`ClosedLoop` only; BatchLoop refuses them by name.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from typing import Any, cast

import numpy as np
from scipy.linalg import expm

from .._types import FloatArray
from ..elementwise import apply_map, stack_twice
from ..errors import OptionError, ScheduleError, check_batch
from ..flows import segments_of
from ..loop import ClosedLoop
from ..model import SwitchedSystem
from ..quantizer import FLOOR_STOP, box_centre, quantize, saturated
from ..strategies import law_family, reference_only
from ..strategies.origin import (
    case8_range,
    constant_tables,
    decoder_acks,
    decoder_case,
    encoder_case,
    encoder_premise,
    first_lost,
    fresh_after,
    range_law_of,
    synchronous,
)
from ..strategies.s1 import (
    case8_periods,
    case8_rebuild,
    case8_start_range,
    centre_is_predictor,
    centre_modes,
    controller_error,
    encoder_z_tilde,
    reset_predictor,
    s1_decoder_case,
    s1_encoder_case,
    s1_encoder_premise,
)
from ..strategies.s2 import lost_run, run_premise
from ..strategies.s4 import et_as_printed, et_replay
from ..systems import resolve
from .law_slots import check_family
from .period_step import PeriodStep

#: Strategies with a batched form.
BATCHED = ("S1", "S1-cor", "S2", "S3", "S4-TT", "S4-ET")

Inside = Mapping[int, Sequence[tuple[float, int]]]
_EMPTY: dict[int, Sequence[tuple[float, int]]] = {}


def initial_modes(initial_mode: Any, B: int, n_modes: int) -> np.ndarray:
    """``initial_mode`` (an int or one per row) as a (B,) int64 array of modes in
    ``0..n_modes - 1``, or an :class:`~swq_gym.errors.OptionError` naming it (every engine's
    constructor and ``reset``)."""
    modes = np.broadcast_to(np.asarray(initial_mode, dtype=np.int64), (B,))
    if modes.min() < 0 or modes.max() >= n_modes:
        raise OptionError(f"initial_mode outside 0..{n_modes - 1}: {modes}")
    return modes


def clone_indices(idx: Any, B: int) -> np.ndarray:
    """``idx`` (the rows a clone copies, in order) as a non-empty int64 array of rows in
    ``0..B - 1``, or an :class:`~swq_gym.errors.OptionError` naming them (every engine's
    ``clone``)."""
    idx = np.asarray(idx, dtype=np.int64).reshape(-1)
    if idx.size == 0 or idx.min() < 0 or idx.max() >= B:
        raise OptionError(f"clone needs row indices in 0..{B - 1}, got {idx.tolist()[:8]}")
    return idx


def _inf_norm(v: FloatArray) -> FloatArray:
    """(B,) ``max_j |v_j|`` of an ``(n, B)`` array, NaN-propagating (as the scalar inf_norm)."""
    a = np.abs(v)
    out = a[0].copy()
    for j in range(1, a.shape[0]):
        np.maximum(out, a[j], out=out)
    return out


#: Padé (13, 13) coefficients of exp (Higham 2005, "The scaling and squaring method for the
#: matrix exponential revisited", Table 10.4; the same as scipy.linalg.expm's degree 13).
_PADE13 = (64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
           129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0,
           40840800.0, 960960.0, 16380.0, 182.0, 1.0)
_THETA13 = 5.371920351148152  # largest ||A||_1 for degree 13 without scaling (Higham 2005)


def _expm_stack(A: FloatArray) -> FloatArray:
    """``exp(A[i])`` for a stack of small matrices in a few batched numpy calls: Higham's
    scaling and squaring with the Padé (13, 13) approximant, always degree 13 (so accurate to
    rounding for every norm; tests compare it with scipy.linalg.expm). For the fast mode only:
    scipy's stacked ``expm`` loops over the stack in Python, and the exact mode must match the
    scalar core's scipy calls bit for bit."""
    b = _PADE13
    norm1 = np.abs(A).sum(axis=1).max(axis=1)  # induced 1-norms, one per matrix
    s = np.maximum(0, np.ceil(np.log2(np.maximum(norm1, 1e-300) / _THETA13))).astype(np.int64)
    X = A / np.ldexp(1.0, s)[:, None, None]
    eye = np.eye(A.shape[-1])
    X2 = X @ X
    X4 = X2 @ X2
    X6 = X4 @ X2
    U = X @ (X6 @ (b[13] * X6 + b[11] * X4 + b[9] * X2)
             + b[7] * X6 + b[5] * X4 + b[3] * X2 + b[1] * eye)
    V = X6 @ (b[12] * X6 + b[10] * X4 + b[8] * X2) + b[6] * X6 + b[4] * X4 + b[2] * X2 \
        + b[0] * eye
    R = np.linalg.solve(V - U, V + U)
    for j in range(int(s.max()) if s.size else 0):
        R = np.where((j < s)[:, None, None], R @ R, R)
    return R


#: segment maps kept by :func:`split_maps`' ``cache`` (as many as the scalar core's Flows keeps)
SEGMENT_CACHE = 4096


def split_maps(G: FloatArray, active: bool, n: int, tau: float, q: np.ndarray,
               mode: np.ndarray, inside: Sequence[Sequence[tuple[float, int]]],
               exact: bool, cache: dict[tuple[int, int, float], FloatArray] | None = None
               ) -> FloatArray:
    """The period maps of ``R`` rows with switches inside their period, at once: the products
    of :meth:`Flows.active` / :meth:`Flows.passive` (``expm`` of each segment's generator
    ``G[p, q]`` (active, ``G`` is (m, m, 2n, 2n)) or ``G[p]`` (passive), with the exact zero
    block when plant and controller modes agree, segments of zero length skipped), with batched
    ``expm`` and ``matmul``. ``exact``: scipy's ``expm``, equal to the per-matrix calls bit for
    bit (tests/test_batch.py); otherwise the batched Padé-13 :func:`_expm_stack`.

    The segments are :func:`~swq_gym.flows.segments_of`'s; each distinct ``(p, q, dt)`` is
    exponentiated once, all of them in one ``expm`` call over a stack (scipy's ``expm`` treats
    each matrix of a stack alone, so equal inputs give equal maps, bit for bit), and looked up
    first in ``cache`` (``{(p, q or -1, dt): map}``, kept across calls by the caller, at most
    :data:`SEGMENT_CACHE` maps) when given: periodic or given switching repeats its offsets."""
    R = len(inside)
    S = max(len(ins) for ins in inside) + 1
    size = G.shape[-1]
    p = np.zeros((S, R), dtype=np.int64)
    dt = np.zeros((S, R))
    for r, (p0, ins) in enumerate(zip(mode.tolist(), inside)):
        for j, (pj, dtj) in enumerate(segments_of(p0, list(ins), tau)):
            p[j, r] = pj
            dt[j, r] = dtj
    has = dt > 0
    qq = np.broadcast_to(np.asarray(q, dtype=np.int64) if active else np.int64(-1), (R,))
    # the distinct segments, in first-seen order
    keys = list(zip(p[has].tolist(), np.broadcast_to(qq, (S, R))[has].tolist(),
                    dt[has].tolist()))
    slot: dict[tuple[int, int, float], int] = {}
    maps: list[FloatArray | None] = []
    for key in keys:
        if key not in slot:
            slot[key] = len(maps)
            maps.append(cache.get(key) if cache is not None else None)
    todo = [j for j, M in enumerate(maps) if M is None]
    if todo:
        uniq = list(slot)
        tp = np.array([uniq[j][0] for j in todo], dtype=np.int64)
        tq = np.array([uniq[j][1] for j in todo], dtype=np.int64)
        tdt = np.array([uniq[j][2] for j in todo])
        Gj = G[tp, tq] if active else G[tp]
        Gdt = Gj * tdt[:, None, None]
        E = expm(Gdt) if exact else _expm_stack(Gdt)
        if active:
            E[:, n:, :n] = np.where((tp == tq)[:, None, None], 0.0, E[:, n:, :n])
        if cache is not None and len(cache) + len(todo) > SEGMENT_CACHE:
            cache.clear()
        for j, Ej in zip(todo, E):
            maps[j] = Ej
            if cache is not None:
                Ej.setflags(write=False)
                cache[uniq[j]] = Ej
    stack = np.stack(maps) if maps else np.empty((0, size, size))  # type: ignore[arg-type]
    idx = np.full((S, R), -1, dtype=np.int64)
    idx[has] = [slot[key] for key in keys]
    M = np.empty((R, size, size))
    M[:] = np.eye(size)
    for j in range(S):  # M = E_j @ M in the rows that have segment j (Flows' product)
        rows = np.flatnonzero(has[j])
        if rows.size == R:
            M = np.matmul(stack[idx[j]], M)
        elif rows.size:
            M[rows] = np.matmul(stack[idx[j, rows]], M[rows])
    return M


class _Table:
    """A table of matrices ``T[j]`` (shape (P, r, c)) applied per row: ``out[:, i] = T[idx_i] @
    z[:, i]``, exactly (BLAS per row) or fast (one BLAS product per group of rows that share a
    matrix)."""

    def __init__(self, T: FloatArray, exact: bool) -> None:
        self.T = np.ascontiguousarray(T, dtype=np.float64)  # (P, r, c)
        self.exact = exact

    def __call__(self, idx: np.ndarray, z: FloatArray) -> FloatArray:
        """``(r, B)``: every row's ``T[idx_i] @ z_i`` (``z`` is (c, B))."""
        if self.exact:
            return self.exact_rows(idx, z)
        T = self.T
        first = int(idx[0])
        if (idx == first).all():
            return T[first] @ z
        B = z.shape[1]
        out = np.empty((T.shape[1], B))
        for j in range(T.shape[0]):  # a handful of maps: one mask each beats np.unique
            mask = idx == j
            count = int(np.count_nonzero(mask))
            if count * 8 > B:  # a large group: the product over all rows, then select
                np.copyto(out, T[j] @ z, where=mask)
            elif count:
                rows = np.flatnonzero(mask)
                out[:, rows] = T[j] @ z[:, rows]
        return out

    def exact_rows(self, idx: np.ndarray, z: FloatArray, contiguous: bool = True) -> FloatArray:
        """``T[idx_i] @ z_i`` with the scalar core's BLAS call per row (bit for bit ``M @ z``);
        the fast mode uses it too for the few rows of Cases 7-8. ``contiguous=False``: the
        (r, B) result as a transposed view (the same values, one pass less), for a caller that
        copies its rows out anyway."""
        zt = np.ascontiguousarray(z.T)
        out = np.matmul(self.T[idx], zt[:, :, None])[:, :, 0].T
        return np.ascontiguousarray(out) if contiguous else out


class BatchLoop(PeriodStep):
    """``B`` closed loops (see the module docstring). State arrays, rows on the last axis:

    ``x`` (n, B) = x(t_k); ``e`` (n, B) predictor error (active) or ``u`` (n_u, B) held input
    (passive); ``q`` (B,) controller mode; ``k`` (B,); ``enc_range``, ``enc_centre``,
    ``dec_range``, ``dec_centre``. After :meth:`step` the records of instant ``t_k`` are in
    ``saturated``, ``uniform``, ``delivered``, ``case`` (the encoder's case: 1, 2, 3, 5 or 7 for
    S1-S3; the Scenario 1-4 of thm_time for S4-TT; 1, 2 (zoom-out) or 3 for S4-ET, as
    ``ClosedLoop``'s ``h_case``) and ``sent_range`` (E^e_k), and ``x`` is x(t_{k+1});
    ``premise_ok`` turns False where the strategy's premise broke (S4: a switch inside a
    period). S4-ET also keeps ``enc_zoom_at`` (the last zoom-out instant, -1: none; the packet
    carries ``Flag`` and ``n_z = k - enc_zoom_at``) and its rings (``enc_hist``,
    ``hist_range``, ``dec_switch_hist``).
    """

    #: the engine's name (:data:`ENGINES`)
    name = "batched"

    def __init__(self, system: str | SwitchedSystem, strategy: str = "S1", N: int = 3,
                 batch: int = 1, x0: Any = None, E0: float | None = None,
                 divergence_threshold: float = 1e8, initial_mode: Any = 0, exact: bool = True,
                 history: int = 256, **options: Any) -> None:
        fam = law_family(strategy)  # the built-in laws it is made of
        if fam not in BATCHED:
            why = reference_only(strategy) or f"strategy {strategy!r} has no batched engine"
            raise OptionError(f"{why}; batched: {BATCHED} (use swq_gym.loop.ClosedLoop rows)")
        check_batch(batch)
        if isinstance(history, bool) or int(history) != history or history < 2:
            raise OptionError(f"history must be an integer >= 2, got {history!r}")
        rob = options.pop("robustness", None)
        options.pop("seed", None)  # the seed of the robustness options' random parts
        if rob is not None and getattr(rob, "on", True):
            what = rob.describe() if hasattr(rob, "describe") else repr(rob)
            raise OptionError(f"BatchLoop does not run robustness options ({what}; "
                              "range_floor, mismatch, plant, disturbance and noise run on the "
                              "reference swq_gym.loop.ClosedLoop only)")
        self.system = system = resolve(system)
        B = self.B = int(batch)
        modes0 = np.broadcast_to(np.asarray(initial_mode, dtype=np.int64), (B,))
        # one scalar loop validates everything (N, options, x0, E0, modes) and builds the laws'
        # constants exactly as the scalar core does
        proto = ClosedLoop(system, strategy, N, x0=x0, E0=E0,
                           divergence_threshold=divergence_threshold,
                           initial_mode=int(modes0[0]), capacity=2, **options)
        initial_modes(modes0, B, system.n_modes)
        check_family(strategy, proto.enc, proto.dec)
        #: the scalar encoder and decoder the laws and constants come from (the compiled
        #: engine's law slots are made from them: law_slots.slots_for)
        self.sides = (proto.enc, proto.dec)
        self.strategy, self.spec, self.N = strategy, proto.spec, proto.N
        self.family = fam
        self.E0, self.options = proto.E0, dict(options)
        self.constants = proto.constants
        self.bits_per_packet = proto.bits_per_packet
        self.divergence_threshold = proto.divergence_threshold
        self.active = proto.active
        self.exact = bool(exact)
        #: split_maps' segment maps {(p, q, dt): map}, kept across steps
        self._segment_maps: dict[tuple[int, int, float], FloatArray] = {}
        self.H = int(history)
        self.kind = "s1" if fam.startswith("S1") else \
            "s4" if fam.startswith("S4") else fam.lower()
        self.et = fam == "S4-ET"
        self.corollary = fam == "S1-cor"
        n, nu, m = system.n_x, system.n_u, system.n_modes
        self.n, self.nu, self.m, self.tau = n, nu, m, system.tau_s
        self.x0 = proto.x.copy()
        self.flows = flows = proto.flows
        self.G_active = np.array(flows._gen_active)  # (m, m, 2n, 2n) generators of [x; e]
        self.G_passive = np.array(flows._gen_passive)  # (m, n + n_u, n + n_u) of [x; u]
        if self.active:  # index p * m + q
            self.T_flow = _Table(np.array([flows.active_period[p][q] for p in range(m)
                                           for q in range(m)]), self.exact)
        else:
            self.T_flow = _Table(np.array([flows.passive_period[p] for p in range(m)]),
                                 self.exact)
            self.T_K = _Table(np.array([mode.K for mode in system.modes]), self.exact)
        # the scalar encoder's constants (an origin-template plug-in may keep its own elsewhere)
        c = self.c = cast(Any, getattr(proto.enc, "c", None))
        if self.kind == "s1":
            self.T_cl = _Table(np.array(c.Phi_cl), self.exact)
            self.T_cal = _Table(np.array([c.Phi_cal[p][q] for p in range(m) for q in range(m)]),
                                self.exact)
            self.T_open = _Table(np.array(proto.enc.Ad_open), self.exact)
            self.dec_centre_mode = proto.dec.decoder_centre
            self.cor_n = proto.dec.cor_n
            # the range laws, the scalar objects' own (s1_encoder_range, s1_decoder_range, or
            # a plug-in's on the S1 template), called on arrays over rows
            self.enc_law, self.dec_law = range_law_of(proto.enc), range_law_of(proto.dec)
        elif self.kind == "s4":
            # the laws are strategies/s4.py's functions, called on arrays over rows; the
            # constants (varphi_1..5, phi, n_min, n_max, tau_d) are the scalar encoder's
            self.range_floor = float(proto.enc.range_floor)
            self.et_decoder = proto.dec.mode_ if self.et else ""
            # the range laws: each side's own (tt_range; et_encoder_range, et_quiet_range and
            # et_zoom_range; or a plug-in's on the template), on arrays over rows
            self.enc_law, self.dec_law = range_law_of(proto.enc), range_law_of(proto.dec)
            self.dec_zoom_law = range_law_of(proto.dec, "zoom_law")
            if self.et and self.H <= c.n_max:
                raise OptionError(f"history = {self.H} must exceed n_max = {c.n_max}: the S4-ET "
                                  "encoder reads E_{k-n_max} from its ring (equ_Eke_ack_et)")
        else:
            self._range_laws(proto)
            #: the Case 8 rebuild's factors (the scalar decoder's; origin.case8_range)
            self.case8_factors = proto.dec.case8_factors
        self.modes0 = modes0.copy()
        self._alloc()
        self.reset()

    # ------------------------------------------------------------------ state
    def _alloc(self) -> None:
        before = set(vars(self))
        self._alloc_arrays()
        self._state_names = sorted(a for a in set(vars(self)) - before
                                   if isinstance(getattr(self, a), np.ndarray))

    def _alloc_arrays(self) -> None:
        B, n, H = self.B, self.n, self.H
        z = np.zeros
        self.x = z((n, B))
        self.e = z((n, B))
        self.u = z((self.nu, B))
        self.q = z(B, dtype=np.int64)
        self.k = z(B, dtype=np.int64)
        self.lsp = z(B, dtype=np.int64)  # period of the last switch (loop's last_switch_period)
        self.stopped = z(B, dtype=bool)
        self.stop_reason = [""] * B
        self.premise_ok = z(B, dtype=bool)
        # encoder
        self.enc_range = z(B)
        self.enc_centre = z((n, B))
        self.enc_q = z(B, dtype=np.int64)
        self.enc_offset = z((n, B))  # last quantized offset x - x^{e*}
        # decoder
        self.dec_range = z(B)
        self.dec_centre = z((n, B))
        self.dec_q = z(B, dtype=np.int64)
        self.hist_range = z((H, B))  # ring: slot k % H holds instant k (Case 8 rebuilds)
        # records of the last instant
        self.saturated = z(B, dtype=bool)
        self.uniform = z(B, dtype=bool)
        self.delivered = z(B, dtype=bool)
        self.case = z(B, dtype=np.int64)
        self.sent_range = z(B)
        if self.kind == "s1":
            self.enc_cip = z(B, dtype=bool)  # centre is the predictor
            self.enc_pred = z((n, B))
            self.enc_sync_prev = z(B, dtype=bool)
            self.enc_has_aux = z(B, dtype=bool)
            self.enc_aux = z((2 * n, B))
            self.enc_aux_off = z((n, B))
            self.enc_ack = z(B, dtype=bool)
            self.dec_pred = z((n, B))
            self.dec_ack_prev = z(B, dtype=bool)  # delivered_prev
            self.memo_q = np.full(B, -1, dtype=np.int64)  # the encoder's last predictor step
            self.memo_in = z((n, B))
            self.memo_out = z((n, B))
            self.hist_centre = z((H, n, B))
            self.hist_pred = z((H, n, B))
        elif self.kind == "s4":
            if self.et:  # hist_range is the decoder's ring of ranges (zoom-out replays)
                self.enc_hist = z((H, B))  # ring of E^e: slot k % H holds instant k
                self.enc_zoom_at = z(B, dtype=np.int64)  # the last zoom-out instant, -1: none
                self.dec_switch_hist = z((H, B), dtype=bool)  # t_k is k = 0 or a switch
                self.dec_last_switch = z(B, dtype=np.int64)
                self.dec_last_delivery = z(B, dtype=np.int64)
        else:
            self.enc_ack_now = z(B, dtype=bool)
            self.enc_ack_prev = z(B, dtype=bool)
            self.enc_sync_prev = z(B, dtype=bool)
            self.enc_fresh = z(B, dtype=bool)
            self.enc_pending = z(B)
            self.enc_has_pending = z(B, dtype=bool)
            self.enc_run = z(B, dtype=np.int64)
            self.dec_ack_now = z(B, dtype=bool)
            self.dec_ack_prev = z(B, dtype=bool)
            self.dec_fresh = z(B, dtype=bool)

    def reset(self, rows: Any = None, initial_mode: Any = None) -> None:
        """Put ``rows`` (a (B,) bool mask or indices; default all) back to ``t_0``, optionally
        with new initial modes (an int or a (B,) array; only ``rows`` are read)."""
        r = slice(None) if rows is None else rows
        seen: set[int] = set()
        for a in self._state_names:  # steps share arrays between names (e.g. the ACK flags)
            v = getattr(self, a)
            if id(v) in seen:
                setattr(self, a, v.copy())
            seen.add(id(getattr(self, a)))
        if initial_mode is not None:
            self.modes0[r] = initial_modes(initial_mode, self.B, self.m)[r]
        x0 = self.x0[:, None]
        self.x[:, r] = x0
        self.e[:, r] = x0
        self.u[:, r] = 0.0
        self.q[r] = self.modes0[r]
        self.k[r] = 0
        self.lsp[r] = -1
        self.stopped[r] = False
        for i in (range(self.B) if rows is None else np.arange(self.B)[rows].tolist()):
            self.stop_reason[i] = ""
        self.premise_ok[r] = True
        E0 = self.E0
        self.enc_range[r] = E0
        self.enc_centre[:, r] = 0.0
        self.enc_q[r] = self.modes0[r]
        self.enc_offset[:, r] = 0.0
        self.dec_range[r] = E0
        self.dec_centre[:, r] = 0.0
        self.dec_q[r] = self.modes0[r]
        self.hist_range[:, r] = np.nan
        self.hist_range[0, r] = E0
        self.saturated[r] = False
        self.uniform[r] = True
        self.delivered[r] = True
        self.case[r] = 0
        self.sent_range[r] = E0
        if self.kind == "s1":
            self.enc_cip[r] = False
            self.enc_pred[:, r] = 0.0
            self.enc_sync_prev[r] = True
            self.enc_has_aux[r] = False
            self.enc_aux[:, r] = 0.0
            self.enc_aux_off[:, r] = 0.0
            self.enc_ack[r] = False
            self.dec_pred[:, r] = 0.0
            self.dec_ack_prev[r] = False
            self.memo_q[r] = -1
            self.memo_in[:, r] = 0.0
            self.memo_out[:, r] = 0.0
            self.hist_centre[:, :, r] = np.nan
            self.hist_pred[:, :, r] = np.nan
            self.hist_centre[0, :, r] = 0.0
            self.hist_pred[0, :, r] = 0.0
        elif self.kind == "s4":
            if self.et:
                self.enc_hist[:, r] = np.nan
                self.enc_hist[0, r] = E0
                self.enc_zoom_at[r] = -1
                self.dec_switch_hist[:, r] = False
                self.dec_last_switch[r] = 0
                self.dec_last_delivery[r] = -1
        else:
            self.enc_ack_now[r] = True
            self.enc_ack_prev[r] = True
            self.enc_sync_prev[r] = True
            self.enc_fresh[r] = True
            self.enc_pending[r] = 0.0
            self.enc_has_pending[r] = False
            self.enc_run[r] = 0
            self.dec_ack_now[r] = True
            self.dec_ack_prev[r] = True
            self.dec_fresh[r] = True

    @property
    def norm(self) -> FloatArray:
        """(B,) ``||x(t_k)||_inf``."""
        return _inf_norm(self.x)

    def clone(self, idx: Any) -> BatchLoop:
        """A batch whose row ``j`` is a copy of row ``idx[j]`` (:class:`swq_gym.engines.Engine`):
        every state array indexed, the stop reasons and initial modes too; the constants, the
        matrix tables and the segment-map cache are shared (never written per row)."""
        idx = clone_indices(idx, self.B)
        new = copy.copy(self)
        for name in self._state_names:
            # np.take along the row axis: the same copy as fancy indexing, several times faster
            # on the history rings (the searches clone every period)
            setattr(new, name, np.ascontiguousarray(np.take(getattr(self, name), idx, axis=-1)))
        new.stop_reason = [self.stop_reason[i] for i in idx.tolist()]
        new.modes0 = self.modes0[idx].copy()
        new.B = int(idx.size)
        return new


    # ------------------------------------------------------------------ quantizer
    def _quantize(self, off: FloatArray, E: FloatArray) -> tuple[FloatArray, np.ndarray]:
        """(equ_bound): the digits and the saturation flags, by the quantizer's laws
        (:func:`~swq_gym.quantizer.quantize`, :func:`~swq_gym.quantizer.saturated`) on arrays
        over rows."""
        return quantize(off, E, self.N), saturated(_inf_norm(off), E)

    def _transmit(self, off: FloatArray, lost: np.ndarray) -> tuple[FloatArray, np.ndarray]:
        """Quantize ``off`` with E^e_k and send it: records ``sent_range``, ``enc_offset``,
        ``saturated`` and ``delivered``; returns the digits and the delivered flags."""
        self.sent_range = self.enc_range.copy()
        self.enc_offset = off
        digits, self.saturated = self._quantize(off, self.enc_range)
        self.delivered = ~lost
        return digits, self.delivered

    def _decode(self, digits: FloatArray, E: FloatArray) -> FloatArray:
        """Box-centre offset ``E (2 i + 1 - N) / N``: the law
        :func:`~swq_gym.quantizer.box_centre` (equ_error_bound) on arrays over rows."""
        return box_centre(digits, E, self.N)

    # ------------------------------------------------------------------ one period
    def step(self, lost: Any, mode: Any, switch_at: Any = None,
             inside: Inside | None = None, rows: Any = None) -> None:
        """Run period ``[t_k, t_{k+1})`` in every row that has not stopped.

        ``lost`` (B,) bool: packet ``k`` jammed; ``mode`` (B,) int: sigma(t_k); ``switch_at``
        (B,) bool: a switch exactly at ``t_k``; ``inside``: ``{row: [(offset, new mode), ...]}``
        for the rows with plant switches strictly inside the period (as in
        :meth:`ClosedLoop.step`). ``rows`` (a (B,) bool mask or indices; default all): only
        these rows step; the others keep their state as a stopped row does (their entries of
        the arguments are not read; the step costs what a step of every row costs).
        """
        B = self.B
        lost = np.asarray(lost, dtype=bool).reshape(-1)
        mode = np.asarray(mode, dtype=np.int64).reshape(-1)
        if lost.shape != (B,) or mode.shape != (B,):
            raise OptionError(f"lost and mode must have shape ({B},), got {lost.shape} and "
                              f"{mode.shape}")
        held = None  # rows not stepped (rows=): state and stop_reason restored after the step
        if rows is not None:
            on = self._row_mask(rows)
            if not on.all():
                held = np.flatnonzero(~on)
                mode = np.where(on, mode, 0)
                if inside:
                    inside = {i: v for i, v in inside.items() if on[i]}
        if mode.min() < 0 or mode.max() >= self.m:
            raise ScheduleError(f"mode outside 0..{self.m - 1}: "
                                f"{mode[(mode < 0) | (mode >= self.m)][:5]}")
        at = np.zeros(B, dtype=bool) if switch_at is None else \
            np.asarray(switch_at, dtype=bool).reshape(-1)
        inside = _EMPTY if inside is None else inside
        if self.corollary and inside:
            i = next(iter(inside))
            raise ScheduleError(
                f"S1-cor (Corollary 1) needs switches at sampling instants; row {i}, period "
                f"{int(self.k[i])} has a switch {inside[i][0][0]:.6g} s after t_k")
        frozen = np.flatnonzero(self.stopped) if self.stopped.any() else None
        if held is not None:
            frozen = held if frozen is None else np.union1d(frozen, held)
            held_reasons = [self.stop_reason[i] for i in held.tolist()]
        saved = None
        if frozen is not None:
            saved = {a: getattr(self, a)[..., frozen].copy() for a in self._state_names}
        with np.errstate(all="ignore"):  # frozen rows may hold inf/NaN; they are restored
            if self.kind == "s1":
                self._step_s1(lost, mode, at, inside)
            elif self.kind == "s4":
                self._step_s4(lost, mode, at, inside)
            else:
                self._step_origin(lost, mode, at, inside)
            self._check_stop(frozen)
        if saved is not None:
            seen: set[int] = set()
            for a, v in saved.items():
                arr = getattr(self, a)
                if id(arr) in seen:  # the step shares arrays between names (the ACK flags):
                    arr = arr.copy()  # restore each name's own rows into its own array
                    setattr(self, a, arr)
                seen.add(id(arr))
                arr[..., frozen] = v
        if held is not None:
            for i, r in zip(held.tolist(), held_reasons):
                self.stop_reason[i] = r

    def _row_mask(self, rows: Any) -> np.ndarray:
        return row_mask(rows, self.B)

    @staticmethod
    def _remember(adv: np.ndarray, slot: np.ndarray, *pairs: tuple[np.ndarray, np.ndarray]) -> None:
        """Write each value into its ring ``hist[slot_i, ..., i]`` for the rows ``adv``."""
        if adv.all() and (slot == slot[0]).all():  # the common case: one slot for every row
            s0 = int(slot[0])
            for hist, val in pairs:
                hist[s0] = val
            return
        a = np.flatnonzero(adv)
        for hist, val in pairs:
            if hist.ndim == 2:
                hist[slot[a], a] = val[a]
            else:
                hist[slot[a], :, a] = val[:, a].T

    def _split_maps(self, mode: np.ndarray, inside: Inside) -> tuple[list[int], FloatArray]:
        """The maps of the periods with switches inside (:func:`split_maps`), for those rows."""
        rows = list(inside)
        G = self.G_active if self.active else self.G_passive
        return rows, split_maps(G, self.active, self.n, self.tau, self.q[rows], mode[rows],
                                [inside[i] for i in rows], self.exact, self._segment_maps)

    def _flow(self, mode: np.ndarray, inside: Inside) -> None:
        """The plant (and predictor or held input) over the period: the tabulated period map,
        or the split map (:meth:`_split_maps`) in rows with a switch inside."""
        n = self.n
        zin = np.concatenate([self.x, self.e if self.active else self.u])
        idx = mode * self.m + self.q if self.active else mode
        # exact: a transposed view, whose rows are copied out below (x, e are contiguous)
        z = self.T_flow.exact_rows(idx, zin, contiguous=False) if self.exact else \
            self.T_flow(idx, zin)
        if inside:
            rows, M = self._split_maps(mode, inside)
            zr = np.ascontiguousarray(zin[:, rows].T)
            z[:, rows] = np.matmul(M, zr[:, :, None])[:, :, 0].T
        if self.active:
            self.x, self.e = z[:n].copy(), z[n:].copy()
        else:
            self.x = z[:n].copy()

    def _inside_arrays(self, mode: np.ndarray, inside: Inside) -> tuple[np.ndarray, np.ndarray]:
        n_inside = np.zeros(self.B, dtype=np.int64)
        mode_end = mode
        if inside:
            mode_end = mode.copy()
            for i, ins in inside.items():
                n_inside[i] = len(ins)
                if ins:
                    mode_end[i] = ins[-1][1]
        return n_inside, mode_end

    # ---------------------------------------------------------------- Strategy 1
    def _step_s1(self, lost: np.ndarray, mode: np.ndarray, at: np.ndarray,
                 inside: Inside) -> None:
        c, N, n, H, m = self.c, self.N, self.n, self.H, self.m
        k = self.k
        self.lsp = np.where(at, k, self.lsp)
        eE, eC = self.enc_range, self.enc_centre
        # --- encoder at t_k (S1Encoder.encode)
        off = np.where(self.enc_cip, self.e,
                       np.where(self.enc_has_aux, self.enc_aux_off, self.x - eC))
        digits, delivered = self._transmit(off, lost)
        # --- decoder (S1Decoder.receive): lazy advance to t_k, then decode
        adv = k > 0
        dq = self.dec_q
        # the decoder's predictor step is the encoder's of the period before whenever their
        # inputs (mode, predictor) agree bit for bit (uniformity): reuse it, compute the rest
        same = (dq == self.memo_q) & \
            (self.dec_pred.view(np.int64) == self.memo_in.view(np.int64)).all(axis=0)
        if same.all():
            xhat_d = self.memo_out
        else:
            xhat_d = self.memo_out.copy()
            rows = np.flatnonzero(~same)
            xhat_d[:, rows] = self.T_cl(dq[rows], self.dec_pred[:, rows])
        E = self.dec_range
        k_prev = k - 1
        ks = self.lsp
        case, p = s1_decoder_case(self.dec_ack_prev, delivered & adv, mode, dq, ks, k_prev,
                                  self.corollary)
        new_C = xhat_d
        rebuilt = np.zeros(self.B)
        r8 = np.flatnonzero(~centre_is_predictor(case))  # Case 8, rebuilt from the history
        if r8.size:
            new_C = new_C.copy()
            self._case8(r8, p, dq, ks, k_prev, rebuilt, new_C)
        with np.errstate(all="ignore"):  # every case's value is computed, the case picks one
            new_E = self.dec_law(case, self.dec_ack_prev, E, N, c.Gamma[dq], c.Gamma1[p, dq],
                                 c.Gamma2[p, dq], _inf_norm(self.dec_centre), rebuilt)
        dE = np.where(adv, new_E, E)
        dC = np.where(adv, new_C, self.dec_centre)
        dpred = np.where(adv, xhat_d, self.dec_pred)
        self._remember(adv, k % H, (self.hist_range, dE), (self.hist_centre, dC),
                       (self.hist_pred, dpred))
        d_off = self._decode(digits, dE)
        self.dec_range, self.dec_centre = dE, dC
        self.dec_pred = np.where(delivered, reset_predictor(dC, d_off), dpred)
        self.dec_q = np.where(delivered, mode, dq)
        self.dec_ack_prev = delivered
        # --- uniformity (bit-for-bit ranges and centres), controller reset
        self.uniform = (eE == dE) & (eC.view(np.int64) == dC.view(np.int64)).all(axis=0)
        self.q = np.where(delivered, mode, self.q)
        self.e = np.where(delivered, controller_error(off, eC, dC, d_off), self.e)
        # --- ACK (S1Encoder.acknowledge)
        self.enc_ack = delivered
        self.enc_pred = np.where(delivered, reset_predictor(eC, self._decode(digits, eE)),
                                 self.enc_pred)
        self.enc_q = np.where(delivered, mode, self.enc_q)
        # --- plant and predictor over the period
        n_inside, mode_end = self._inside_arrays(mode, inside)
        self._flow(mode, inside)
        # --- encoder update (S1Encoder.advance): (equ_Eke), (equ_xke)
        q = self.enc_q
        sync_next = synchronous(n_inside, mode, q)
        ack = self.enc_ack
        case = s1_encoder_case(sync_next, ack, self.enc_sync_prev, self.corollary)
        self.premise_ok &= s1_encoder_premise(case, ack, n_inside, at, self.enc_has_aux,
                                              self.corollary)
        xhat_e = self.T_cl(q, self.enc_pred)
        self.memo_q, self.memo_in, self.memo_out = q.copy(), self.enc_pred, xhat_e
        with np.errstate(all="ignore"):  # every case's value is computed, the case picks one
            new_E = self.enc_law(case, ack, eE, N, c.Gamma[mode], c.Gamma1[mode_end, q],
                                 c.Gamma2[mode_end, q], _inf_norm(eC), c.Gamma3[mode, q])
        new_C = xhat_e
        has_aux = np.zeros(self.B, dtype=bool)
        r7 = np.flatnonzero(~centre_is_predictor(case))
        if r7.size:  # Cases 7-8: centre [I 0] z-tilde (the law encoder_z_tilde over the rows)
            p7, q7 = mode[r7], q[r7]
            aux = self.enc_aux[:, r7]
            encoder_z_tilde(self.T_cal.T, p7 * m + q7, self.enc_has_aux[r7], aux,
                            self.enc_pred[:, r7], np.empty_like(aux))
            self.enc_aux[:, r7] = aux
            aux_off = np.empty((n, r7.size))  # x - x-tilde evolves by e^{A_p tau_s}
            apply_map(self.T_open.T, p7, off[:, r7], aux_off, True)
            self.enc_aux_off[:, r7] = aux_off
            new_C = new_C.copy()
            new_C[:, r7] = aux[:n]
            has_aux[r7] = True
        self.case = case
        self.enc_range = new_E
        self.enc_centre = new_C
        self.enc_cip = ~has_aux
        self.enc_has_aux = has_aux
        self.enc_pred = xhat_e
        self.enc_sync_prev = sync_next
        if inside:
            sw = list(inside)
            self.lsp[sw] = k[sw]
        self.k = k + 1

    def _case8(self, r8: np.ndarray, p_all: np.ndarray, dq: np.ndarray, ks: np.ndarray,
               k_prev: np.ndarray, rebuilt: FloatArray, new_C: FloatArray) -> None:
        """Lemma 2 Case 8 (or Corollary 1's decoder Case 8) for rows ``r8`` from the ring
        history, as :meth:`S1Decoder._case8`: the laws :func:`~.strategies.s1.case8_periods`,
        :func:`~.strategies.s1.case8_start_range`, :func:`~.strategies.s1.centre_modes`,
        :func:`~.strategies.s1.case8_rebuild` over the rows."""
        c, H = self.c, self.H
        p, q, s, kp = p_all[r8], dq[r8], ks[r8], k_prev[r8]
        nn, start_slot = case8_periods(kp, s, self.corollary, self.cor_n == "consistent")
        for j in np.flatnonzero(kp - s >= H - 1).tolist():
            self._exhausted(int(r8[j]), int(kp[j] - s[j]))
        hs = s % H
        with np.errstate(all="ignore"):  # Corollary 1 computes and drops the Lemma 2 value
            Ev = case8_start_range(self.hist_range[hs, r8],
                                   _inf_norm(self.hist_centre[hs, :, r8].T),
                                   c.Gamma1[p, q], c.Gamma2[p, q], self.corollary)
        z = np.empty((2 * self.n, r8.size))
        stack_twice(self.hist_pred[start_slot % H, :, r8].T, z)
        a, b = centre_modes(p, q, self.dec_centre_mode == "consistent")
        Ev = case8_rebuild(Ev, c.Gamma3[p, q], nn, 0.0, self.T_cal.T, a * self.m + b, z,
                           np.empty_like(z))
        rebuilt[r8] = Ev
        new_C[:, r8] = z[: self.n]

    # ---------------------------------------------------------------- Strategies 2 and 3
    def _range_laws(self, proto: ClosedLoop) -> None:
        """The origin strategies' range laws, the scalar objects' own (``range_law`` of
        ``S2Encoder`` / ``S3Encoder``, ``S2Decoder`` / ``S3Decoder``, or a plug-in's on the
        origin template), and their constants per mode pair (``law_constants(p, q)``,
        :func:`swq_gym.strategies.origin.constant_tables`): the laws run on arrays over rows,
        each row's constants gathered by its ``(p, q)``, so a row is the scalar law's value
        bit for bit. The compiled engine calls the same laws, compiled (:mod:`.law_slots`)."""
        self.enc_law, self.dec_law = range_law_of(proto.enc), range_law_of(proto.dec)
        self.enc_const = constant_tables(proto.enc, self.m)
        self.dec_const = constant_tables(proto.dec, self.m)

    def _enc_law(self, case: np.ndarray, fs: np.ndarray, fl: np.ndarray, p: np.ndarray,
                 q: np.ndarray, E: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``(E if packet k+1 is delivered, E if it is lost)``: the encoder's range law
        ((equ_Eke_origin) / (equ_Eke_zero)) on the rows' constants."""
        d, lo = self.enc_law(case, fs, fl, E, *np.moveaxis(self.enc_const[p, q], -1, 0))
        return (np.broadcast_to(np.asarray(d, dtype=np.float64), E.shape).copy(),
                np.broadcast_to(np.asarray(lo, dtype=np.float64), E.shape).copy())

    def _dec_law(self, case: np.ndarray, fs: np.ndarray, fl: np.ndarray, p: np.ndarray,
                 q: np.ndarray, E: FloatArray, nn: np.ndarray, ks: np.ndarray) -> FloatArray:
        """The decoder's range law ((equ_Ekd_origin) / (equ_Ekd_zero)) on the rows' constants
        (Cases 1, 2, 3, 6); Case 8 from the ring history."""
        out = np.broadcast_to(np.asarray(
            self.dec_law(case, fs, fl, E, *np.moveaxis(self.dec_const[p, q], -1, 0)),
            dtype=np.float64), E.shape).copy()
        r8 = np.flatnonzero(case == 8)
        if r8.size:  # the law case8_range (S2: Lambda^5 (Lambda^6)^n E_{k-n}; S3: Upsilon-hat
            # xi-tilde etahat^n E_{k-n}) over the rows, from the ring of ranges
            p8, q8, n8 = p[r8], q[r8], nn[r8]
            for j in np.flatnonzero(n8 >= self.H - 1).tolist():
                self._exhausted(int(r8[j]), int(n8[j]))
            first, step = self.case8_factors
            out[r8] = case8_range(self.hist_range[ks[r8] % self.H, r8], first[p8, q8],
                                  step[p8, q8], n8, 0.0)
        return out

    def _step_origin(self, lost: np.ndarray, mode: np.ndarray, at: np.ndarray,
                     inside: Inside) -> None:
        """Strategies 2 and 3 in the order of OriginEncoder / OriginDecoder; which case of
        Table ``Table:case`` each row's period was comes from the case functions of
        strategies/origin.py (:func:`~swq_gym.strategies.origin.encoder_case`,
        :func:`~swq_gym.strategies.origin.decoder_case`, ...) on arrays over rows."""
        k, H = self.k, self.H
        self.lsp = np.where(at, k, self.lsp)
        eE = self.enc_range
        # --- encoder at t_k: quantize x itself (OriginEncoder.encode)
        off = self.x
        digits, delivered = self._transmit(off, lost)
        # --- decoder (OriginDecoder.receive / _advance)
        adv = k > 0
        q = self.dec_q
        ack = self.dec_ack_now
        ks = self.lsp
        k_prev = k - 1
        case, p, nn = decoder_case(ack, delivered, mode, q, ks, k_prev)
        fl = first_lost(case, self.dec_ack_prev, k_prev)
        E = self.dec_range
        new_E = self._dec_law(case, self.dec_fresh, fl, p, q, E, nn, ks)
        dE = np.where(adv, new_E, E)
        self.dec_fresh = np.where(adv, fresh_after(ack, case), self.dec_fresh)
        self._remember(adv, k % H, (self.hist_range, dE))
        self.dec_ack_prev, self.dec_ack_now = decoder_acks(k, self.dec_ack_now, delivered)
        self.dec_range = dE
        delta = self._decode(digits, dE)
        self.dec_q = np.where(delivered, mode, q)
        # --- uniformity; controller
        self.uniform = eE == dE  # both centres are the origin (x^{e*} = x^{d*} = 0)
        self.q = np.where(delivered, mode, self.q)
        if self.active:
            self.e = np.where(delivered, controller_error(off, self.enc_centre,
                                                          self.dec_centre, delta), self.e)
        else:
            self.u = np.where(delivered, self.T_K(self.q, delta), 0.0)
        # --- ACK (OriginEncoder.acknowledge, S2's run counter)
        eE = np.where(~delivered & self.enc_has_pending, self.enc_pending, eE)
        self.enc_q = np.where(delivered, mode, self.enc_q)
        self.enc_ack_prev = self.enc_ack_now
        self.enc_ack_now = delivered
        if self.kind == "s2":
            self.enc_run = lost_run(self.enc_run, delivered)
            self.premise_ok &= run_premise(self.enc_run, self.c.n_max)
        # --- plant over the period
        n_inside, mode_end = self._inside_arrays(mode, inside)
        self._flow(mode, inside)
        # --- encoder update (OriginEncoder.classify / advance)
        q = self.enc_q
        ack = self.enc_ack_now
        sync_next = synchronous(n_inside, mode, q)
        case = encoder_case(sync_next, ack, self.enc_sync_prev)
        self.premise_ok &= encoder_premise(case, n_inside, at)
        fl = first_lost(case, self.enc_ack_prev, k)
        if_del, if_lost = self._enc_law(case, self.enc_fresh, fl, mode_end, q, eE)
        self.enc_sync_prev = sync_next
        self.enc_fresh = fresh_after(ack, case)
        self.case = case
        self.enc_range = if_del
        self.enc_pending = if_lost
        self.enc_has_pending = if_lost != if_del
        if inside:
            sw = list(inside)
            self.lsp[sw] = k[sw]
        self.k = k + 1

    # ---------------------------------------------------------------- Strategy 4
    @staticmethod
    def _ring_at(ring: np.ndarray, slot: np.ndarray) -> np.ndarray:
        """Row ``i``'s ``ring[slot_i, i]`` (one row read when every row is at the same slot)."""
        s0 = int(slot[0])
        if (slot == s0).all():
            return ring[s0]
        return ring[slot, np.arange(slot.size)]

    def _step_s4(self, lost: np.ndarray, mode: np.ndarray, at: np.ndarray,
                 inside: Inside) -> None:
        """Strategy 4 (no ACK): the laws of strategies/s4.py on arrays over rows, in the order
        of S4TTEncoder / S4ETEncoder and S4TTDecoder / S4ETDecoder."""
        c, k, H, fl, tau = self.c, self.k, self.H, self.range_floor, self.tau
        eE = self.enc_range
        # --- encoder at t_k: quantize x itself (S4*Encoder.encode); S4-ET's packet carries
        # Flag (a zoom-out happened) and n_z = k - (its instant)
        digits, delivered = self._transmit(self.x, lost)
        if self.et:
            dE = self._et_receive(k, at, delivered, self.enc_zoom_at >= 0, k - self.enc_zoom_at)
        else:  # S4TTDecoder.receive: the clock's law of period k - 1 (thm_time, tt_range)
            dE = np.where(k > 0, self.dec_law(self.dec_range, k - 1, c, tau, fl)[0],
                          self.dec_range)
        self.dec_range = dE
        delta = self._decode(digits, dE)
        # --- uniformity (both centres are the origin); passive controller u = K c_k or 0
        self.uniform = eE == dE
        self.q = np.where(delivered, mode, self.q)
        self.u = np.where(delivered, self.T_K(self.q, delta), 0.0)
        # --- plant over the period
        n_inside, _ = self._inside_arrays(mode, inside)
        self._flow(mode, inside)
        self.premise_ok &= n_inside == 0  # Assumption "Switching instants constraint"
        # --- encoder update at t_{k+1} (S4TTEncoder.advance / S4ETEncoder.advance)
        if self.et:
            back = k - c.n_max  # E_{k-n_max}; before the start: E_0
            E_back = np.where(back >= 0, self._ring_at(self.enc_hist, back % H), self.E0)
            new, case, zoomed = self.enc_law(eE, E_back, _inf_norm(self.x), (k == 0) | at, c,
                                             fl)
            self.enc_zoom_at = np.where(zoomed, k + 1, self.enc_zoom_at)
            self._remember(np.ones(self.B, dtype=bool), (k + 1) % H, (self.enc_hist, new))
        else:  # the encoder's range_law (tt_range or a plug-in's on the S4-TT template)
            new, case = self.enc_law(eE, k, c, tau, fl)
        self.enc_range = new
        self.case = case
        self.k = k + 1

    def _et_receive(self, k: np.ndarray, at: np.ndarray, delivered: np.ndarray,
                    flag: np.ndarray, n_z: np.ndarray) -> FloatArray:
        """S4ETDecoder.observe_mode and .receive (equ_Ekd_ack_et): the no-trigger law of
        period k - 1 (:func:`et_quiet_range`), then the rebuild of the rows whose packet
        reports a zoom-out the decoder has not heard of; returns E^d_k."""
        c, H, fl = self.c, self.H, self.range_floor
        slot = k % H
        everyone = np.ones(self.B, dtype=bool)
        self._remember(everyone, slot, (self.dec_switch_hist, at | (k == 0)))
        self.dec_last_switch = np.where(at, k, self.dec_last_switch)
        adv = k > 0
        quiet = self.dec_law(self.dec_range, self._ring_at(self.dec_switch_hist, (k - 1) % H),
                             c, fl)
        dE = np.where(adv, quiet, self.dec_range)
        self._remember(adv, slot, (self.hist_range, dE))
        z = k - n_z
        news = delivered & flag & (z > self.dec_last_delivery)
        if news.any():
            self._et_rebuild(np.flatnonzero(news), z, dE)
        self.dec_last_delivery = np.where(delivered, k, self.dec_last_delivery)
        return dE

    def _et_rebuild(self, R: np.ndarray, z: np.ndarray, dE: FloatArray) -> None:
        """Rows ``R``: the decoder's rebuild from its ring of ranges, by :func:`et_replay`
        (elementwise over the rows) or :func:`et_as_printed` (per row); writes E^d_k into
        ``dE``. The ring accessors note the oldest instant each row's law reads: a row that
        read further back than the ring holds stops (its rebuilt range is not trusted)."""
        c, H, E0, fl = self.c, self.H, self.E0, self.range_floor
        k, zR = self.k[R], z[R]
        ring, sw = self.hist_range, self.dec_switch_hist
        oldest = k.copy()  # per row, the oldest instant read from the ring (E_j, j < 0: E_0)
        if self.et_decoder == "replay":
            oldest = et_replay(ring, sw, R, zR, k, c, E0, fl, self.dec_zoom_law, self.dec_law)
        else:
            for idx, (r, zz, kk) in enumerate(zip(R.tolist(), zR.tolist(), k.tolist())):
                def E_row(j: int, r: int = r, idx: int = idx) -> float:
                    if j < 0:
                        return E0
                    oldest[idx] = min(int(oldest[idx]), j)
                    return float(ring[j % H, r])

                ring[kk % H, r] = et_as_printed(E_row, zz, kk, int(self.dec_last_switch[r]), c,
                                                fl)
        dE[R] = ring[k % H, R]
        depth = k - oldest
        for j in np.flatnonzero(depth > H - 1).tolist():
            self._exhausted(int(R[j]), int(depth[j]), "an S4-ET zoom-out rebuild "
                            f"(equ_Ekd_ack_et, et_decoder={self.et_decoder!r})")

    # ---------------------------------------------------------------- stop rules
    def _exhausted(self, i: int, periods: int, what: str = "a Case 8 rebuild") -> None:
        if self.stop_reason[i]:  # a row that has stopped keeps its first reason (the step
            return  # computes frozen rows too, then restores their state)
        self.stopped[i] = True
        self.stop_reason[i] = (f"decoder history exhausted at t_{int(self.k[i])}: {what} "
                               f"reaches back {periods} periods, the ring holds "
                               f"{self.H} (BatchLoop(history=...))")

    def _check_stop(self, frozen: np.ndarray | None) -> None:
        """ClosedLoop.step's rules: divergence, range overflow, range underflow."""
        xn = _inf_norm(self.x)
        E = self.enc_range
        thr = self.divergence_threshold
        bad = ~(xn <= thr) | ~(E <= 1e300) | (E < 1e-290)
        if frozen is not None:
            bad[frozen] = False
        if not bad.any():
            return
        for i in np.flatnonzero(bad).tolist():
            if self.stop_reason[i]:
                continue
            k1 = int(self.k[i])
            if not xn[i] <= thr:
                r = f"diverged: ||x(t_{k1})|| = {xn[i]:.3g} > {thr:g}"
            elif not E[i] <= 1e300:
                r = f"quantizer range overflow at t_{k1}: E = {E[i]:.3g}"
            else:
                r = f"{FLOOR_STOP} at t_{k1} (numerical floor): E = {E[i]:.3g}"
            self.stop_reason[i] = r
            self.stopped[i] = True


def row_mask(rows: Any, B: int) -> np.ndarray:
    """``rows`` (a (B,) bool mask or indices) as a (B,) bool mask, checked (the ``rows=`` of
    the engines' ``step``)."""
    r = np.asarray(rows)
    if r.dtype == np.bool_:
        if r.shape != (B,):
            raise OptionError(f"step: a rows mask must have shape ({B},), got {r.shape}")
        return r
    if r.size and not np.issubdtype(r.dtype, np.integer):
        raise OptionError(f"step: rows must be a bool mask or integer indices, got {r.dtype}")
    r = r.reshape(-1)
    if r.size and (r.min() < 0 or r.max() >= B):
        raise OptionError(f"step needs row indices in 0..{B - 1}, got {r.tolist()[:8]}")
    on = np.zeros(B, dtype=bool)
    on[r] = True
    return on
