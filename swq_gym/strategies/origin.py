"""Shared machinery of the origin-centred quantizer (Quantizer ii; Strategies 2, 3, 4).

The encoder quantizes ``x(t_k)`` itself (``x^{e*} = 0``) and keeps ``||x(t_k)|| <= E^e_k``.
With ACK (Strategies 2-3) the case of period ``k`` follows Table ``Table:case``; the encoder
knows ``ACK_{t_k}`` but not yet ``ACK_{t_{k+1}}`` when it must fix ``E^e_{k+1}``. Where a law
distinguishes Cases 3/4 (S2, S3) or 5/6 (S3) by ``ACK_{t_{k+1}}``, the encoder quantizes
``x(t_{k+1})`` with the value of the delivered case and, when the ACK then reports the packet
lost, sets the range to the lost case's value (the packet's content no longer matters). This
is our causal reading (docs/paper-mapping.md, "post-ACK correction").

The decoder is lazy, as in Strategy 1: at ``t_{k+1}`` it learns from packet ``k+1`` (mode, last
switch period) which case period ``k`` was, and applies that case's law, rebuilding from its
history in Case 8.

Which case period ``k`` was is decided by the pure functions below, functions of numbers
written with :mod:`.elementwise` (docs/architecture.md, "Laws once, engines many"): :func:`synchronous`,
:func:`encoder_case` and :func:`encoder_premise` (the encoder's view), :func:`decoder_case`
(the decoder's view, with the run length ``n`` of Case 8), :func:`first_lost` (Case 2-a) and
:func:`fresh_after` (Case 1-a). :class:`OriginEncoder` and :class:`OriginDecoder` call them on
one row's Python values, :meth:`swq_gym.engines.batch.BatchLoop._step_origin` on numpy arrays over
rows; they are the only place the S2/S3 case selection is written.

``range_floor`` (robustness, not in the paper; :mod:`swq_gym.robustness`) floors every range
a law gives, on both sides and at each step of a Case 8 rebuild (the subclasses' laws call
:func:`~swq_gym.strategies.base.floored` there), so encoder and decoder stay in sync.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from .._types import FloatArray
from ..elementwise import Elementwise, law, most, negate, select
from ..model import SwitchedSystem
from ..quantizer import decode, encode
from .base import Decoded, Packet, PeriodFacts, floored

# ------------------------------------------------------------------ case selection (Table:case)
# Truth values are combined with ``&`` and ``|`` (Python bools or boolean arrays, never ints),
# so each function below runs on one row's Python values and elementwise on arrays over rows.


@law
def synchronous(n_inside: Elementwise, mode_start: Elementwise, q: Elementwise) -> Elementwise:
    """``SY_{t_{k+1}}`` of Table ``Table:case`` as the encoder sees it: period ``k`` ran in the
    controller's mode ``q`` throughout (no switch strictly inside it, ``sigma(t_k) = q``)."""
    return (n_inside == 0) & (mode_start == q)


@law
def encoder_case(sync_next: Elementwise, ack: Elementwise, sync_prev: Elementwise) -> Elementwise:
    """The encoder's case of period ``k`` in Table ``Table:case`` (Lemma ``lemma4``,
    (equ_Eke_origin); Lemma ``lemma5``, (equ_Eke_zero)), from ``SY_{t_{k+1}}`` (``sync_next``),
    ``ACK_{t_k}`` (``ack``) and ``SY_{t_k}`` (``sync_prev``), the table read row by row
    (docs/paper-mapping.md): 1 (period ``k`` synchronous, ``ACK_{t_k} = 1``), 2 (synchronous,
    ``ACK_{t_k} = 0``), 3 for 3/4 (asynchronous, ``ACK_{t_k} = 1``), 5 for 5/6 (asynchronous,
    ``ACK_{t_k} = 0``, ``SY_{t_k} = 1``), 7 for 7/8 (asynchronous, ``ACK_{t_k} = 0``,
    ``SY_{t_k} = 0``). The cases of a pair differ by ``ACK_{t_{k+1}}``, not yet known when the
    encoder fixes ``E^e_{k+1}`` (the post-ACK correction of :class:`OriginEncoder`)."""
    return select(sync_next, select(ack, 1, 2),
                  select(ack | sync_prev, select(ack, 3, 5), 7))


@law
def encoder_premise(case: Elementwise, n_inside: Elementwise,
                    switched_at_start: Elementwise) -> Elementwise:
    """Whether period ``k`` is inside the premises of Lemmas ``lemma4`` / ``lemma5`` as the
    encoder sees it: at most one switch inside the period, and in Cases 7/8 (an asynchronous
    interval that started earlier) no further switch, inside the period or at ``t_k``."""
    return (n_inside <= 1) & negate((case == 7) & ((n_inside > 0) | switched_at_start))


@law
def decoder_case(ack: Elementwise, delivered: Elementwise, mode: Elementwise, q: Elementwise,
                 last_switch_period: Elementwise, k_prev: Elementwise
                 ) -> tuple[Elementwise, Elementwise, Elementwise]:
    """The lazy decoder's case of period ``k_prev`` in Table ``Table:case`` (Lemma ``lemma4``,
    (equ_Ekd_origin); Lemma ``lemma5``, (equ_Ekd_zero)), learnt at ``t_{k_prev+1}`` from packet
    ``k_prev+1`` (``delivered``; its ``mode`` and ``last_switch_period``), whether packet
    ``k_prev`` arrived (``ack``, ``ACK_{t_{k_prev}}`` as the decoder saw it) and the controller
    mode ``q``. Returns ``(case, p, n)``: Case 3 (the packet reveals a switch in period
    ``k_prev``, ``ack``), 6 (the same, not ``ack``), 8 (the switch was in period
    ``last_switch_period``, ``n = k_prev - last_switch_period`` periods earlier), else 1 or 2 by
    ``ack`` (the decoder cannot tell Cases 4, 5, 7 in real time); ``p`` is the plant mode after
    the switch (``q`` without one). For a lost packet any ``mode`` and ``last_switch_period``
    may be passed (they are not read)."""
    switched = delivered & (mode != q) & (0 <= last_switch_period) & (last_switch_period <= k_prev)
    at_k = switched & (last_switch_period == k_prev)
    case = select(at_k, select(ack, 3, 6), select(switched, 8, select(ack, 1, 2)))
    n = select(switched, select(at_k, 0, k_prev - last_switch_period), 0)
    return case, select(switched, mode, q), n


@law
def first_lost(case: Elementwise, ack_prev: Elementwise, k: Elementwise) -> Elementwise:
    """Case 2-a of Table ``Table:case`` (Lemma ``lemma5``; Strategy 2 does not split Case 2):
    period ``k`` is Case 2 and the first lost step after a delivery (``ACK_{t_{k-1}} = 1``), or
    ``k = 0``. The same on the encoder's and the decoder's side."""
    return (case == 2) & (ack_prev | (k == 0))


@law
def fresh_after(ack: Elementwise, case: Elementwise) -> Elementwise:
    """Case 1-a (Strategy 2's definition, Lemma ``lemma4``, reused by Lemma ``lemma5``): after
    period ``k``, the next synchronous delivered step opens a stretch when packet ``k`` was lost
    (``ACK_{t_k} = 0``) or period ``k`` was asynchronous (Cases 3-8: the encoder's 3, 5, 7, the
    decoder's 3, 6, 8)."""
    return negate(ack) | (case >= 3)


@law
def decoder_acks(k: Elementwise, ack_now: Elementwise,
                 delivered: Elementwise) -> tuple[Elementwise, Elementwise]:
    """The decoder's view of the ACKs after receiving at ``t_k``: ``(ACK_{t_{k-1}}, ACK_{t_k})``
    with ``ACK_{t_k}`` = packet ``k`` arrived; at ``k = 0`` the previous one is taken as 1 (no
    loss before the start). Written once for the scalar decoder and the batched engine."""
    return select(k > 0, ack_now, True), delivered


@law
def case8_range(E_switch: Elementwise, first: Elementwise, step: Elementwise, n: Elementwise,
                floor: Elementwise) -> Elementwise:
    """The lazy decoder's Case 8 range, rebuilt from its history: ``first * E^d_{k-n}`` (the
    range at the switch's period), then ``n`` times ``step * v``, each floored (``range_floor``;
    0: the paper's laws), in the encoder's order. Strategy 2: Lemma ``lemma4``, (equ_Ekd_origin)
    Case 8, ``Lambda^5_pq (Lambda^6_pq)^n E^d_{k-n}``; Strategy 3: Lemma ``lemma5``,
    (equ_Ekd_zero) Case 8, ``Upsilon-hat_pq xi-tilde_p etahat_p^n E^d_{k-n}`` (the factors:
    ``S2Decoder.case8_factors``, ``S3Decoder.case8_factors``). Over rows, a row with a
    shorter ``n`` keeps its value."""
    v = floored(first * E_switch, floor)
    for j in range(most(n)):
        v = select(j < n, floored(step * v, floor), v)
    return v


@dataclass(frozen=True)
class StepInfo:
    """What an ACK-based encoder or decoder knows about period k when it applies a law."""

    k: int
    case: int  # 1, 2, 3, 5, 6, 7 or 8 (encoder: 3 stands for 3/4, 5 for 5/6, 7 for 7/8)
    p: int  # plant mode after the period's switch (= q when synchronous)
    q: int  # controller mode over the period
    first_sync: bool  # Case 1-a: the first synchronous attack-free step of a stretch
    first_lost: bool  # Case 2-a: the first lost step after a delivery (ACK_{t_{k-1}} = 1)
    n: int = 0  # Case 8: periods since the switch's period


_MISSING = object()
#: the ``range_law`` of each class :func:`range_law_of` has looked at
_RANGE_LAWS: dict[tuple[type, str], Any] = {}


def range_law_of(obj: Any, name: str = "range_law") -> Any:
    """The ``range_law`` (or the law ``name``: S4-ET's decoder's ``zoom_law``) an encoder's or
    decoder's class declares (a plain function, unwrapped from a ``staticmethod``), or
    ``None``."""
    cls = type(obj)
    fn = _RANGE_LAWS.get((cls, name), _MISSING)
    if fn is _MISSING:
        fn = None
        for c in cls.__mro__:
            if name in vars(c):
                v = vars(c)[name]
                fn = v.__func__ if isinstance(v, staticmethod) else v
                break
        _RANGE_LAWS[(cls, name)] = fn
    return fn


class OriginEncoder:
    """Base encoder with the origin as its centre. A subclass declares its range law: the
    class attribute ``range_law``, an :func:`~swq_gym.elementwise.law`
    ``range_law(case, first_sync, first_lost, E, *constants) -> (E if packet k+1 is delivered,
    E if it is lost)`` for the encoder's case of period ``k`` (1, 2, 3 for 3/4, 5 for 5/6, 7 for
    7/8), and ``law_constants(p, q)``, the constants it takes for the plant mode ``p`` after the
    period and the controller mode ``q``. :meth:`law` calls the one on the other; the batched
    engine calls the same law on arrays over rows and the compiled engine compiles it
    (:mod:`swq_gym.engines.law_slots`)."""

    range_floor = 0.0
    #: the encoder's range law (an ``@law`` function; set by the subclass)
    range_law: Any = None

    def __init__(self, system: SwitchedSystem, N: int, E0: float) -> None:
        self.system, self.N = system, N
        self.range = float(E0)
        self.centre = np.zeros(system.n_x)
        self.last_offset: FloatArray = np.zeros(system.n_x)
        self.controller_mode = 0
        self.ack_now = True  # ACK_{t_k} (the last acknowledged packet)
        self.ack_prev = True  # ACK_{t_{k-1}}
        self.sync_prev = True  # SY_{t_k}
        self.fresh = True  # the next synchronous delivered step opens a stretch (Case 1-a)
        self.pending_lost: float | None = None
        self.premise_ok = True
        self.last_case = 0
        self.history: list[float] = [self.range]

    def encode(self, k: int, x: FloatArray, e: FloatArray, mode: int,
               last_switch_period: int) -> tuple[Packet, bool]:
        self.last_offset = x
        enc = encode(x, self.range, self.N)
        return Packet(k, enc.label, mode, self.extras(k, last_switch_period)), enc.saturated

    def extras(self, k: int, last_switch_period: int) -> dict[str, Any]:
        return {"last_switch_period": last_switch_period}

    def acknowledge(self, delivered: bool, mode: int) -> None:
        """Network i: the ACK of packet k. A lost packet applies the pending lost-case range."""
        if delivered:
            self.controller_mode = mode
        elif self.pending_lost is not None:
            self.range = self.pending_lost
            self.history[-1] = self.range
        self.pending_lost = None
        self.ack_prev, self.ack_now = self.ack_now, delivered

    def classify(self, facts: PeriodFacts) -> StepInfo:
        """Table ``Table:case`` for period ``k`` (:func:`encoder_case` and its companions)."""
        q = self.controller_mode
        n_inside = len(facts.switch_offsets)
        ack = self.ack_now
        sync_next = synchronous(n_inside, facts.mode_start, q)
        case = encoder_case(sync_next, ack, self.sync_prev)
        if not encoder_premise(case, n_inside, facts.switched_at_start):
            self.premise_ok = False
        info = StepInfo(facts.k, case, facts.mode_end, q, self.fresh,
                        first_lost(case, self.ack_prev, facts.k))
        self.sync_prev = sync_next
        self.fresh = fresh_after(ack, case)
        return info

    def law_constants(self, p: int, q: int) -> tuple[float, ...]:
        """The constants :attr:`range_law` takes after a period ending in plant mode ``p``
        with controller mode ``q``."""
        raise NotImplementedError(f"{type(self).__name__} declares no law_constants")

    def law(self, info: StepInfo) -> tuple[float, float]:
        """``(E if packet k+1 is delivered, E if it is lost)``: :attr:`range_law` on
        :meth:`law_constants` of ``(info.p, info.q)``."""
        return cast(tuple[float, float], range_law_of(self)(
            info.case, info.first_sync, info.first_lost, self.range,
            *self.law_constants(info.p, info.q)))

    def advance(self, facts: PeriodFacts) -> None:
        info = self.classify(facts)
        if_delivered, if_lost = self.law(info)
        self.last_case = info.case
        fl = self.range_floor
        self.range = floored(float(if_delivered), fl)
        self.pending_lost = floored(float(if_lost), fl) if if_lost != if_delivered else None
        self.history.append(self.range)


class OriginDecoder:
    """Base lazy decoder with the origin as its centre. A subclass declares, as
    :class:`OriginEncoder` does, ``range_law(case, first_sync, first_lost, E, *constants) ->
    E`` for the decoder's Cases 1, 2, 3 and 6 and ``law_constants(p, q)``, and
    ``case8_factors``: the ``(first, step)`` factors of :func:`case8_range` (Case 8, rebuilt
    from the history), each (m, m) over ``[p, q]``."""

    case8_factors: tuple[FloatArray, FloatArray]

    range_floor = 0.0
    #: the decoder's range law (an ``@law`` function; set by the subclass)
    range_law: Any = None

    def __init__(self, system: SwitchedSystem, N: int, E0: float) -> None:
        self.system, self.N = system, N
        self.range = float(E0)
        self.centre = np.zeros(system.n_x)
        self.controller_mode = 0
        self.k = 0
        self.last_delivery = -1
        self.ack_now = True  # as the decoder sees ACK_{t_k}
        self.ack_prev = True
        self.fresh = True
        self.history: list[float] = [self.range]
        self.last_case = 0

    def receive(self, k: int, packet: Packet | None) -> Decoded | None:
        if k > 0:
            self._advance(packet)
        delivered = packet is not None
        self.ack_prev, self.ack_now = decoder_acks(k, self.ack_now, delivered)
        if packet is None:
            return None
        delta = decode(packet.label, self.range, self.N, self.system.n_x)
        self.controller_mode = packet.mode
        self.last_delivery = k
        return Decoded(delta.copy(), packet.mode, delta)

    def _advance(self, packet: Packet | None) -> None:
        """Table ``Table:case`` for period ``k - 1``, learnt from packet ``k``
        (:func:`decoder_case`), then that case's law."""
        k_prev = self.k
        q = self.controller_mode
        ack = self.ack_now
        if packet is None:
            delivered, mode, ks = False, q, -1
        else:
            delivered, mode = True, packet.mode
            ks = int(packet.extras.get("last_switch_period", -1))
        case, p, n = decoder_case(ack, delivered, mode, q, ks, k_prev)
        info = StepInfo(k_prev, case, p, q, self.fresh, first_lost(case, self.ack_prev, k_prev), n)
        self.fresh = fresh_after(ack, case)
        self.range = floored(float(self.law(info)), self.range_floor)
        self.last_case = case
        self.k = k_prev + 1
        self.history.append(self.range)

    def law_constants(self, p: int, q: int) -> tuple[float, ...]:
        """The constants :attr:`range_law` takes for the plant mode ``p`` after the period and
        the controller mode ``q``."""
        raise NotImplementedError(f"{type(self).__name__} declares no law_constants")

    def law(self, info: StepInfo) -> float:
        """The range after period ``info.k``: Case 8 :func:`case8_range` of
        ``case8_factors[p, q]`` from the history (each step floored as the encoder's ranges),
        the other cases :attr:`range_law` on :meth:`law_constants` of ``(info.p, info.q)``."""
        if info.case == 8:
            first, step = self.case8_factors
            return float(case8_range(self.history[info.k - info.n], first[info.p, info.q],
                                     step[info.p, info.q], info.n, self.range_floor))
        return float(range_law_of(self)(info.case, info.first_sync, info.first_lost,
                                        self.range, *self.law_constants(info.p, info.q)))


# ------------------------------------------------------------ the constants the engines hand over
#: The most constants a range law may take per mode pair on the compiled engine (its law slots
#: pass them as scalars: :mod:`swq_gym.engines.law_slots`).
MAX_LAW_CONSTANTS = 12


def constant_tables(side: Any, m: int) -> FloatArray:
    """``side.law_constants(p, q)`` for every mode pair, as an (m, m, K) table (what the batched
    engine gathers per row and the compiled engine passes to the compiled law), or a
    ``ValueError`` naming the class and the pair (not the same count of finite numbers
    everywhere)."""
    rows: list[list[tuple[float, ...]]] = []
    for p in range(m):
        rows.append([])
        for q in range(m):
            try:
                c = tuple(float(v) for v in side.law_constants(p, q))
            except Exception as err:
                raise ValueError(f"{type(side).__name__}.law_constants({p}, {q}) raised "
                                 f"{type(err).__name__}: {err}") from err
            if rows[0] and len(c) != len(rows[0][0]):
                raise ValueError(f"{type(side).__name__}.law_constants({p}, {q}) gives "
                                 f"{len(c)} constants, law_constants(0, 0) {len(rows[0][0])}")
            if not all(np.isfinite(c)):
                raise ValueError(f"{type(side).__name__}.law_constants({p}, {q}) is not "
                                 f"finite: {c}")
            rows[-1].append(c)
    return np.array(rows, dtype=np.float64).reshape(m, m, len(rows[0][0]))
