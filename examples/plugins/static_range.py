"""A strategy plug-in from outside the paper: the static-range uniform quantizer.

The baseline the paper never compares against. The encoder quantizes ``x(t_k)`` with the
paper's box quantizer (:mod:`swq_gym.quantizer`, the labels of E(2i+1-N)/N) centred on the
origin, but over a FIXED range ``E_s = range_factor * E0``: no zoom-in after deliveries, no
zoom-out under DoS. The loop is passive (ZOH, ``u = K c_k``, ``u = 0`` when a packet is lost)
in Network ii (no ACK), so the decoder needs nothing but the label. A state outside
``[-E_s, E_s]^n`` saturates (the quantizer clips it; the trace counts it), and the resolution
``E_s / N`` never shrinks, so the state settles to a box around the origin at best: the price
of no zoom, which the zooming strategies S1-S4 avoid.

Run it (no theorem: ``check``, ``design`` and ``falsify`` say so)::

    swq-gym --plugin examples/plugins/static_range.py simulate --strategy Static --summary
    SWQ_GYM_PLUGINS=examples/plugins/static_range.py python -c \\
        "import gymnasium as gym, swq_gym; gym.make('SwqDoS-Static-v0')"
"""

from __future__ import annotations

from typing import Any

import numpy as np

from swq_gym.elementwise import law
from swq_gym.errors import OptionError
from swq_gym.quantizer import decode, encode
from swq_gym.strategies import StateVar, StrategySpec, register
from swq_gym.strategies.base import Decoded, Packet, PeriodFacts, floored

NAME = "Static"


# --------------------------------------------------------------------------- the laws
@law
def static_range(E: Any) -> Any:
    """The range after any period, delivered or lost: unchanged (no zoom). One case."""
    return E


@law
def static_range_of(E0: Any, range_factor: Any) -> Any:
    """The fixed range ``E_s = range_factor * E0`` (``E0`` covers ``x_0``: Assumption
    ``initial``)."""
    return range_factor * E0


# --------------------------------------------------------------------------- the state
class StaticEncoder:
    """The encoder: its range (fixed) and centre (the origin)."""

    range_floor = 0.0

    def __init__(self, n_x: int, N: int, E: float) -> None:
        self.N = N
        self.range = float(E)
        self.centre = np.zeros(n_x)
        self.last_offset = np.zeros(n_x)
        self.controller_mode = 0
        self.last_case = 1
        self.premise_ok = True  # the static quantizer has no premise

    def encode(self, k: int, x: np.ndarray, e: np.ndarray, mode: int,
               last_switch_period: int) -> tuple[Packet, bool]:
        self.last_offset = x
        q = encode(x, self.range, self.N)
        return Packet(k, q.label, mode, {}), q.saturated

    def advance(self, facts: PeriodFacts) -> None:
        self.range = floored(float(static_range(self.range)), self.range_floor)


class StaticDecoder:
    """The decoder: its range (fixed) and centre (the origin)."""

    range_floor = 0.0

    def __init__(self, n_x: int, N: int, E: float) -> None:
        self.N, self.n_x = N, n_x
        self.range = float(E)
        self.centre = np.zeros(n_x)
        self.controller_mode = 0

    def receive(self, k: int, packet: Packet | None) -> Decoded | None:
        if k > 0:
            self.range = floored(float(static_range(self.range)), self.range_floor)
        if packet is None:
            return None
        c = decode(packet.label, self.range, self.N, self.n_x)
        self.controller_mode = packet.mode
        return Decoded(c.copy(), packet.mode, c)


# --------------------------------------------------------------------------- the constants
def build(system: Any, N: int, E0: float, range_factor: float = 2.0,
          ) -> tuple[StaticEncoder, StaticDecoder, dict[str, Any]]:
    """The encoder, the decoder and the constants for ``system`` at ``N`` levels, from ``E0``."""
    factor = float(range_factor)
    if not (np.isfinite(factor) and factor >= 1.0):
        raise OptionError(f"range_factor must be a number >= 1 (E_s must cover x_0), got "
                         f"{range_factor!r}")
    E = float(static_range_of(E0, factor))
    consts = {"N": N, "range": E, "range_factor": factor}
    return StaticEncoder(system.n_x, N, E), StaticDecoder(system.n_x, N, E), consts


SPEC = register(StrategySpec(
    name=NAME, loop="passive", ack=False, options=frozenset({"range_factor"}), build=build,
    description="passive ZOH controller + origin-centred quantizer of fixed range "
                "range_factor * E0 (no zoom; a baseline outside the paper)",
    extra_bits=0,
    encoder_state=(StateVar("range", (), "E_s, fixed"), StateVar("centre", ("n_x",))),
    decoder_state=(StateVar("range", (), "E_s, fixed"), StateVar("centre", ("n_x",))),
    laws=(static_range, static_range_of),
    settings_of="S3",  # the paper's S3 panels: N, dwell time, DoS budget (same loop, same N)
))
