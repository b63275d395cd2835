"""What encoders and decoders share: the packet, and the per-period facts the loop hands them.

Encoder and decoder are separate objects with separate state. They share nothing but the packet
(and, in Network i, the ACK). Uniformity of their ranges and centres is measured by the loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from .._types import FloatArray
from ..elementwise import law, select
from ..quantizer import label_bits


@dataclass(frozen=True)
class Packet:
    """What crosses the network at ``t_k``: the quantizer label ``q_k``, the plant mode
    ``sigma(t_k)`` and strategy extras (S1: the period of the last switch, from which the decoder
    gets the paper's asynchrony count ``n``; S4-ET: ``n_z`` and ``Flag``)."""

    k: int
    label: int
    mode: int
    extras: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Decoded:
    """What the decoder hands the controller: ``c_k``, the controller mode ``sigma-hat`` and
    ``delta = c_k - x^{d*}_k`` (the decoded box-centre offset from the decoder's centre)."""

    c: FloatArray
    mode: int
    delta: FloatArray


class PeriodFacts:
    """The plant over ``[t_k, t_{k+1})`` as the (mode-aware) encoder sees it.

    ``mode_start`` = sigma(t_k), ``mode_end`` = sigma(t_{k+1}), ``switch_offsets`` the switches
    strictly inside the period (seconds after t_k), ``switched_at_start`` a switch exactly at
    t_k, ``x_next`` = x(t_{k+1}) (the sensor samples it; S4-ET's trigger uses it). A slotted
    plain class: one is built every period.
    """

    __slots__ = ("k", "mode_start", "mode_end", "switch_offsets", "switched_at_start", "x_next")

    def __init__(self, k: int, mode_start: int, mode_end: int,
                 switch_offsets: tuple[float, ...], switched_at_start: bool,
                 x_next: FloatArray) -> None:
        self.k = k
        self.mode_start = mode_start
        self.mode_end = mode_end
        self.switch_offsets = switch_offsets
        self.switched_at_start = switched_at_start
        self.x_next = x_next


def packet_bits(N: int, n_x: int, n_modes: int, extra_bits: int) -> int:
    """Payload bits: the label in 1..N^n, the mode, and the strategy's extras."""
    mode_bits = max(1, math.ceil(math.log2(n_modes))) if n_modes > 1 else 0
    return label_bits(N, n_x) + mode_bits + extra_bits


@law
def floored(E: Any, floor: float) -> Any:
    """``max(E, floor)``: the robustness option ``range_floor`` (not in the paper) applied to a
    range a law produced. With ``floor = 0`` (the default) it is ``E`` itself, untouched.
    Elementwise on an array of ranges (``BatchLoop``; :mod:`.elementwise`), NaN kept; a law, so
    the fused kernels call it compiled (``np.where`` on arrays, the conditional on numbers: the
    operations it always did)."""
    return select(E < floor, floor, E)


def inf_norm(v: FloatArray) -> float:
    """max_i |v_i| (the paper's infinity norm); NaN-propagating like numpy."""
    if not v.size:
        return 0.0
    vals = [abs(a) for a in v.tolist()]
    m = max(vals)
    return math.nan if any(a != a for a in vals) else m
