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

``range_floor`` (robustness, not in the paper; :mod:`swq_gym.robustness`) floors every range
a law gives, on both sides and at each step of a Case 8 rebuild (the subclasses' laws call
:func:`~swq_gym.strategies.base.floored` there), so encoder and decoder stay in sync.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .._types import FloatArray
from ..model import SwitchedSystem
from ..quantizer import decode, encode
from .base import Decoded, Packet, PeriodFacts, floored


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


class OriginEncoder:
    """Base encoder with the origin as its centre. Subclasses give ``law(info) -> (E if packet
    k+1 is delivered, E if it is lost)``."""

    range_floor = 0.0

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
        q = self.controller_mode
        n_inside = len(facts.switch_offsets)
        if n_inside > 1:
            self.premise_ok = False
        ack = self.ack_now
        sync_next = n_inside == 0 and facts.mode_start == q
        if sync_next:
            case = 1 if ack else 2
        elif ack or self.sync_prev:
            case = 3 if ack else 5
        else:
            case = 7
            if n_inside or facts.switched_at_start:
                self.premise_ok = False  # a second switch inside one asynchronous interval
        first_lost = case == 2 and (self.ack_prev or facts.k == 0)
        info = StepInfo(facts.k, case, facts.mode_end, q, self.fresh, first_lost)
        self.sync_prev = sync_next
        # Case 1-a (S2's definition): after a lost packet or a switching period
        self.fresh = (not ack) or case in (3, 5, 7)
        return info

    def law(self, info: StepInfo) -> tuple[float, float]:
        raise NotImplementedError

    def advance(self, facts: PeriodFacts) -> None:
        info = self.classify(facts)
        if_delivered, if_lost = self.law(info)
        self.last_case = info.case
        fl = self.range_floor
        self.range = floored(float(if_delivered), fl)
        self.pending_lost = floored(float(if_lost), fl) if if_lost != if_delivered else None
        self.history.append(self.range)


class OriginDecoder:
    """Base lazy decoder with the origin as its centre. Subclasses give ``law(info, hist)``."""

    range_floor = 0.0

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
        self.ack_prev, self.ack_now = (self.ack_now, delivered) if k > 0 else (True, delivered)
        if packet is None:
            return None
        delta = decode(packet.label, self.range, self.N, self.system.n_x)
        self.controller_mode = packet.mode
        self.last_delivery = k
        return Decoded(delta.copy(), packet.mode, delta)

    def _advance(self, packet: Packet | None) -> None:
        k_prev = self.k
        q = self.controller_mode
        ack = self.ack_now
        case = 1 if ack else 2
        p, n = q, 0
        if packet is not None:
            pm = packet.mode
            ks = int(packet.extras.get("last_switch_period", -1))
            if pm != q and 0 <= ks <= k_prev:
                p = pm
                if ks == k_prev:
                    case = 3 if ack else 6
                else:
                    case, n = 8, k_prev - ks
        first_lost = case == 2 and (self.ack_prev or k_prev == 0)
        info = StepInfo(k_prev, case, p, q, self.fresh, first_lost, n)
        self.fresh = (not ack) or case in (3, 6, 8)
        self.range = floored(float(self.law(info)), self.range_floor)
        self.last_case = case
        self.k = k_prev + 1
        self.history.append(self.range)

    def law(self, info: StepInfo) -> float:
        raise NotImplementedError
