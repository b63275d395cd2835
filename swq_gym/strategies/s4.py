"""Strategy 4: passive ZOH controller, origin-centred quantizer, Network ii (no ACK).

Switches happen only at sampling instants (Assumption "Switching instants constraint"); DoS is
intermittent (Assumption ``ass_attacknum``). Constants of Table ``table124``.

* ``S4-TT`` (Theorem ``thm_time``, equ_Eke_ack): the range follows a *virtual* periodic DoS of
  period ``(n_min + n_max) tau_s`` (sleeping first) and a virtual periodic switching of period
  ``tau_d``, whatever the real attack does. Encoder and decoder run the same clock-driven law.
* ``S4-ET`` (Theorem ``thm1_ET``, equ_Eke_ack_et, equ_Ekd_ack_et): zoom-out when
  ``||x(t_{k+1})|| > varphi^2 E_k``; the packet carries ``n_z`` and ``Flag``; the decoder knows the
  switching signal (the paper's setting).

Interpretation choices (docs/paper-mapping.md):
* ``tilde rho_p = max(hat rho_p, 1)`` per mode (printed with a max over p inside a per-mode symbol).
* TT: ``E^+ = varphi_5 E^-`` is applied at the first sampling instant at or after each virtual
  switching instant ``j tau_d`` (j >= 1).
* ET precedence: the zoom-out (second line) is checked first, then "k = 0 or switching instant";
  the printed order would let a switching step skip a needed zoom-out.
* ET decoder ``et_decoder``: ``"replay"`` (default) rebuilds the encoder's range from its history:
  ``E_z = varphi^1 E_{z-1} + phi E_{z-1-n_max}`` at the transmitted zoom-out instant, then the
  no-trigger law up to now. ``"as-printed"`` applies Phi(n_z, k) when ``n_s <= n_z`` and
  ``varphi^1 E_k + phi E_{k-n_max}`` otherwise, as printed (it covers only some orders of events).
* ``E_j`` with ``j < 0`` (history before the start) is ``E_0``.

The range laws are the pure functions below (:func:`tt_range`; :func:`et_encoder_range`,
:func:`et_quiet_range`, :func:`et_zoom_range`, :func:`et_replay`, :func:`et_as_printed`),
functions of numbers written with :mod:`.elementwise`: the encoder and decoder classes call
them on one row's Python numbers, :class:`swq_gym.engines.batch.BatchLoop` on numpy arrays over
rows (the as-printed decoder per row), the compiled kernels through their slots
(:mod:`swq_gym.engines.law_slots`). They are the only place each law is written; the classes
declare theirs as ``range_law`` (and the ET decoder's ``zoom_law``), so a plug-in on a
template may declare its own (docs/plugins.md).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import matrices as mx
from .._types import FloatArray
from ..elementwise import (
    Elementwise,
    at_least,
    at_most,
    floor_int,
    law,
    lookup,
    most,
    ring_read,
    ring_write,
    select,
)
from ..errors import OptionError, check_choice
from ..model import SwitchedSystem
from ..quantizer import check_levels, decode, encode
from .base import Decoded, Packet, PeriodFacts, floored, inf_norm
from .decay import Decay, decay_constants
from .origin import range_law_of
from .s1 import _norm


@dataclass(frozen=True)
class S4Constants:
    N: int
    n_min: int
    n_max: int
    tau_d: float
    decay: Decay
    varphi: tuple[float, float, float, float, float]  # varphi_1..varphi_5 (thm_time)
    phi: float  # phi of thm1_ET
    options: dict[str, Any]

    def as_dict(self) -> dict[str, Any]:
        d = self.decay
        return {
            "N": self.N, "n_min": self.n_min, "n_max": self.n_max, "tau_d": self.tau_d,
            "constants": d.source, "options": self.options,
            "varphi_1": self.varphi[0], "varphi_2": self.varphi[1], "varphi_3": self.varphi[2],
            "varphi_4": self.varphi[3], "varphi_5": self.varphi[4], "phi": self.phi,
            "failing_paper_bounds": list(d.failing),
        }  # fmt: skip


def s4_constants(system: SwitchedSystem, N: int, n_min: int = 10, n_max: int = 4,
                 tau_d: float = 2.0, constants: str = "computed") -> S4Constants:
    N = check_levels(N)
    for name, v in (("n_min", n_min), ("n_max", n_max)):
        if int(v) != v or v < 1:
            raise OptionError(f"{name} must be an integer >= 1, got {v}")
    if not (np.isfinite(tau_d) and tau_d > 0):
        raise OptionError(f"tau_d must be a positive number of seconds, got {tau_d}")
    d = decay_constants(system, constants)
    d.require("rho_hat", "lam_hat", "xi_hat", "eta_hat")
    m = system.n_modes
    BK = np.array([_norm(mx.hat_B_d(system, p) @ system.modes[p].K) for p in range(m)])
    rho_t = np.maximum(d.rho_hat, 1.0)
    xi_t = np.maximum(d.xi_hat, 1.0)
    first = rho_t * d.lam_hat + d.rho_hat * BK / N
    later = d.lam_hat + d.rho_hat * BK / N
    v1, v2 = float(first.max()), float(later.max())
    v3 = float((xi_t * d.eta_hat).max())
    v4 = float(d.eta_hat.max())
    v5 = float(max(max(d.xi_hat[p], first[p] / later[p], 1.0) for p in range(m)))
    phi = _phi(system, N, int(n_max))
    return S4Constants(N, int(n_min), int(n_max), float(tau_d), d, (v1, v2, v3, v4, v5), phi,
                       {})


def _phi(system: SwitchedSystem, N: int, n_max: int) -> float:
    """phi = max over p, q, l in [1, n_max], kbar in [0, l-1] of ||varpi^x|| + varpi-bar^e / N
    (thm1_ET). ``A^cl`` is the passive closed loop hat A^cl, ``B^d K`` is hat B^d K."""
    m = system.n_modes
    Acl = [mx.hat_A_cl(system, p) for p in range(m)]
    Ad = [mx.hat_A_d(system, p) for p in range(m)]
    BK = [mx.hat_B_d(system, p) @ system.modes[p].K for p in range(m)]
    mp = np.linalg.matrix_power
    best = 0.0
    for p in range(m):
        for q in range(m):
            for ell in range(1, n_max + 1):
                for kb in range(ell):
                    wx = mp(Acl[p], ell - kb) @ mp(Acl[q], kb) - mp(Ad[p], ell - kb) @ mp(Ad[q], kb)
                    we = _norm(BK[p])
                    we += sum(_norm(mp(Acl[p], ell - kb) @ mp(Acl[q], kb - i) @ BK[q])
                              for i in range(kb + 1))
                    we += sum(_norm(mp(Acl[p], ell - i) @ BK[p]) for i in range(kb + 1, ell))
                    best = max(best, _norm(wx) + we / N)
    return best


# --------------------------------------------------------------------- the laws (pure functions)
@law
def tt_scenario(k: Elementwise, n_min: int, n_max: int) -> Elementwise:
    """Theorem ``thm_time``, (equ_Eke_ack): the Scenario (1-4) of instant ``t_k`` in the virtual
    periodic DoS of period ``(n_min + n_max) tau_s``, sleeping first. With ``j = k mod (n_min +
    n_max)``: Scenario 1 at ``j = 0`` (first instant of the virtual sleeping interval), 2 for
    ``0 < j < n_min``, 3 at ``j = n_min`` (first instant of the virtual attack), 4 after."""
    j = k % (n_min + n_max)
    return select(j == 0, 1, select(j < n_min, 2, select(j == n_min, 3, 4)))


@law
def tt_jumps(k: Elementwise, tau_s: float, tau_d: float) -> Elementwise:
    """Theorem ``thm_time``'s virtual switching of period ``tau_d``: how many of its instants
    ``j tau_d`` (``j >= 1``) lie in ``(t_k, t_{k+1}]``; each applies ``E^+ = varphi_5 E^-`` at
    the first sampling instant at or after it."""
    lo = floor_int(k * tau_s / tau_d + 1e-9)
    hi = floor_int((k + 1) * tau_s / tau_d + 1e-9)
    return at_least(hi - lo, 0)


@law
def tt_range(E: Elementwise, k: Elementwise, c: S4Constants, tau_s: float,
             floor: float = 0.0) -> tuple[Elementwise, Elementwise]:
    """Theorem ``thm_time``, (equ_Eke_ack), Scenarios 1-4 and the varphi_5 jump: ``(E_{k+1},
    scenario)`` from ``E_k``, the same law on both sides (encoder and decoder run one clock):
    ``E_{k+1} = varphi_s E_k`` for the instant's Scenario ``s`` (:func:`tt_scenario`), times
    ``varphi_5`` per virtual switching instant in the period (:func:`tt_jumps`), floored at
    ``floor`` (``range_floor``; 0: the paper's law)."""
    scenario = tt_scenario(k, c.n_min, c.n_max)
    E = lookup(c.varphi, scenario - 1) * E
    jumps = tt_jumps(k, tau_s, c.tau_d)
    for i in range(most(jumps)):
        E = select(i < jumps, c.varphi[4] * E, E)
    return floored(E, floor), scenario


@law
def et_triggered(x_next_norm: Elementwise, E: Elementwise,
                 varphi: tuple[float, ...]) -> Elementwise:
    """(equ_Eke_ack_et), second line's condition: the zoom-out fires when ``||x(t_{k+1})|| >
    varphi^2 E_k``."""
    return x_next_norm > varphi[1] * E


@law
def et_zoom_out(E: Elementwise, E_back: Elementwise, varphi: tuple[float, ...],
                phi: float) -> Elementwise:
    """(equ_Eke_ack_et), second line (and the zoom-out the decoder replays, equ_Ekd_ack_et):
    ``varphi^1 E_k + phi E_{k-n_max}`` (``E_back`` = ``E_{k-n_max}``)."""
    return varphi[0] * E + phi * E_back


@law
def et_quiet(E: Elementwise, at_switch: Elementwise, varphi: tuple[float, ...]) -> Elementwise:
    """(equ_Eke_ack_et) and (equ_Ekd_ack_et), first and third lines (no zoom-out):
    ``varphi^1 E_k`` when ``t_k`` is ``k = 0`` or a switching instant, else ``varphi^2 E_k``."""
    return select(at_switch, varphi[0], varphi[1]) * E


@law
def et_quiet_range(E: Elementwise, at_switch: Elementwise, c: S4Constants,
                   floor: float = 0.0) -> Elementwise:
    """The decoder's range at ``t_{k+1}`` without news of a zoom-out (equ_Ekd_ack_et, first
    and third lines; :func:`et_quiet`), floored at ``floor``."""
    return floored(et_quiet(E, at_switch, c.varphi), floor)


@law
def et_zoom_range(E: Elementwise, E_back: Elementwise, c: S4Constants,
                  floor: float = 0.0) -> Elementwise:
    """The decoder's replayed zoom-out (equ_Ekd_ack_et, second line: the encoder's
    :func:`et_zoom_out` at the instant the packet reports), floored at ``floor``."""
    return floored(et_zoom_out(E, E_back, c.varphi, c.phi), floor)


def s4_law_call(fn: Callable[..., Any], E: Elementwise, x: Elementwise, c: Any,
                floor: float) -> Elementwise:
    """``fn(E, x, c, floor)``: how :func:`et_replay` calls the decoder's laws it is handed (its
    quiet law ``(E, at_switch, c, floor)`` and its zoom law ``(E, E_back, c, floor)``). The
    reference and batched engines hand the functions; the compiled kernel hands their slots'
    addresses, and this call's compiled form (``engines/periods.py``) calls the slot."""
    return fn(E, x, c, floor)


@law
def et_encoder_range(E: Elementwise, E_back: Elementwise, x_next_norm: Elementwise,
                     at_switch: Elementwise, c: S4Constants,
                     floor: float = 0.0) -> tuple[Elementwise, Elementwise, Elementwise]:
    """(equ_Eke_ack_et): ``(E_{k+1}, case, zoomed)`` from ``E_k``, ``E_back = E_{k-n_max}``,
    ``||x(t_{k+1})||`` and whether ``t_k`` is ``k = 0`` or a switching instant. The zoom-out
    (case 2, :func:`et_triggered`, :func:`et_zoom_out`) is checked first (our reading), then
    case 1 (``k = 0`` or switching instant) and case 3 (:func:`et_quiet`); floored at
    ``floor``."""
    zoomed = et_triggered(x_next_norm, E, c.varphi)
    new = select(zoomed, et_zoom_out(E, E_back, c.varphi, c.phi), et_quiet(E, at_switch, c.varphi))
    return floored(new, floor), select(zoomed, 2, select(at_switch, 1, 3)), zoomed


@law
def et_replay(ring: Any, switches: Any, col: Elementwise, z: Elementwise, k: Elementwise,
              c: S4Constants, E0: float, floor: float, zoom: Any, quiet: Any) -> Elementwise:
    """(equ_Ekd_ack_et), reading ``et_decoder="replay"``: a packet at ``t_k`` reports a zoom-out
    at ``t_z`` the decoder has not heard of; rebuild the encoder's ranges from the decoder's
    history: ``E_z = varphi^1 E_{z-1} + phi E_{z-1-n_max}`` (the decoder's ``zoom`` law,
    :func:`et_zoom_range`), then the no-trigger law (its ``quiet`` law, :func:`et_quiet_range`)
    for ``i = z .. k-1``, each floored at ``floor``. The laws are the decoder's own
    (``zoom_law``, ``range_law``), called by :func:`s4_law_call`.

    The history is a ring (:func:`~.elementwise.ring_read`, :func:`~.elementwise.ring_write`):
    ``ring[j % H, col]`` holds the range at ``t_j`` (``j < 0``: ``E0``) and ``switches[j % H,
    col]`` is 1 where ``t_j`` is ``k = 0`` or a switching instant; ``E_z .. E_k`` are written
    into ``ring``. Per row when ``col``, ``z`` and ``k`` are integer arrays (the batched engine;
    rows with a shorter rebuild write nothing past their ``k``). Returns the oldest instant
    read (``k`` for reads before the start): a caller whose ring holds ``H`` instants stops a
    row whose rebuild reached back more than ``H - 1`` periods. The one loop of the rebuild:
    the reference decoder, the batched engine and the compiled kernel all call it."""
    a, b = z - 1, z - 1 - c.n_max
    oldest = at_most(k, select(a >= 0, a, k))
    E_a = ring_read(ring, a, col, E0)
    oldest = at_most(oldest, select(b >= 0, b, k))
    E_b = ring_read(ring, b, col, E0)
    ring_write(ring, z, col, s4_law_call(zoom, E_a, E_b, c, floor), True)
    for j in range(most(k - z)):
        i = z + j
        oldest = at_most(oldest, select(i >= 0, i, k))
        E_i = ring_read(ring, i, col, E0)
        oldest = at_most(oldest, i)
        at_switch = ring_read(switches, i, col, 0.0) == 1.0
        ring_write(ring, i + 1, col, s4_law_call(quiet, E_i, at_switch, c, floor), i < k)
    return oldest


def et_as_printed(E_at: Callable[[int], float], z: int, k: int, last_switch: int,
                  c: S4Constants, floor: float = 0.0) -> float:
    """(equ_Ekd_ack_et) as printed (``et_decoder="as-printed"``): the decoder's range at ``t_k``
    after a packet reporting a zoom-out at ``t_z``, with ``n_z = k - z`` and ``n_s = k -`` the
    last switching instant: ``Phi(n_z, k) = varphi_2^{n_z-1} varphi_1^2 E_{k-n_z} + varphi_1
    varphi_2^{n_z-1} phi E_{k-n_z-n_max}`` when ``n_s <= n_z`` (and ``n_z >= 1``), else
    ``varphi^1 E_k + phi E_{k-n_max}`` (:func:`et_zoom_out`); the paper's ``k`` is ``t_{k-1}``
    here. ``E_at(j)``: the decoder's range at ``t_j`` (``j < 0``: ``E_0``). One row, Python numbers (the powers are the C
    library's ``pow``)."""
    v1, v2 = c.varphi[0], c.varphi[1]
    n_z, n_s, kk = k - z, k - last_switch, k - 1
    if n_s <= n_z and n_z >= 1:
        return floored(v2 ** (n_z - 1) * v1**2 * E_at(kk - n_z)
                       + v1 * v2 ** (n_z - 1) * c.phi * E_at(kk - n_z - c.n_max), floor)
    return floored(et_zoom_out(E_at(kk), E_at(kk - c.n_max), c.varphi, c.phi), floor)


# --------------------------------------------------------------------- encoders and decoders
class _S4Side:
    """What encoder and decoder of Strategy 4 share in structure (not in state).

    ``range_floor`` (robustness, not in the paper; :mod:`swq_gym.robustness`) floors every
    range a law gives, on both sides and in the ET decoder's replay."""

    range_floor = 0.0

    def __init__(self, system: SwitchedSystem, consts: S4Constants, E0: float) -> None:
        self.system, self.c, self.N = system, consts, consts.N
        self.range = float(E0)
        self.centre = np.zeros(system.n_x)
        self.history: list[float] = [self.range]
        self.controller_mode = 0
        self.last_case = 0
        self.premise_ok = True

    def _E(self, j: int) -> float:
        return self.history[j] if j >= 0 else self.history[0]


class TTClock(_S4Side):
    """Theorem thm_time: the range law both sides run, the class attribute ``range_law``
    (:func:`tt_range`, an ``@law`` ``(E, k, c, tau_s, floor) -> (E_{k+1}, scenario)`` with
    ``c`` the constants: ``n_min``, ``n_max``, ``tau_d``, ``varphi`` (five), ``phi``). A
    subclass on the S4-TT template (docs/plugins.md) may declare its own, which every engine
    calls (the compiled one compiled, :mod:`swq_gym.engines.law_slots`)."""

    #: Theorem thm_time (equ_Eke_ack): the range law every engine calls
    range_law: Any = staticmethod(tt_range)

    def next_range(self, k: int) -> float:
        E, case = range_law_of(self)(self.range, k, self.c, self.system.tau_s, self.range_floor)
        self.last_case = int(case)
        return float(E)


class S4TTEncoder(TTClock):
    def encode(self, k: int, x: FloatArray, e: FloatArray, mode: int,
               last_switch_period: int) -> tuple[Packet, bool]:
        self.last_offset = x
        enc = encode(x, self.range, self.N)
        return Packet(k, enc.label, mode, {}), enc.saturated

    def advance(self, facts: PeriodFacts) -> None:
        if facts.switch_offsets:
            self.premise_ok = False  # switches must happen at sampling instants
        self.range = float(self.next_range(facts.k))
        self.history.append(self.range)


class S4TTDecoder(TTClock):
    def __init__(self, system: SwitchedSystem, consts: S4Constants, E0: float) -> None:
        super().__init__(system, consts, E0)
        self.k = 0

    def receive(self, k: int, packet: Packet | None) -> Decoded | None:
        if k > 0:
            self.range = float(self.next_range(k - 1))
            self.history.append(self.range)
            self.k = k
        if packet is None:
            return None
        delta = decode(packet.label, self.range, self.N, self.system.n_x)
        return Decoded(delta.copy(), packet.mode, delta)


class S4ETEncoder(_S4Side):
    """equ_Eke_ack_et: its ``range_law`` (:func:`et_encoder_range`, an ``@law`` ``(E, E_back,
    x_next_norm, at_switch, c, floor) -> (E_{k+1}, case, zoomed)``), which a subclass on the
    S4-ET template may replace; every engine calls it."""

    #: Theorem thm1_ET (equ_Eke_ack_et): the range law every engine calls
    range_law: Any = staticmethod(et_encoder_range)

    def __init__(self, system: SwitchedSystem, consts: S4Constants, E0: float) -> None:
        super().__init__(system, consts, E0)
        self.zoom_at: int | None = None

    def encode(self, k: int, x: FloatArray, e: FloatArray, mode: int,
               last_switch_period: int) -> tuple[Packet, bool]:
        self.last_offset = x
        enc = encode(x, self.range, self.N)
        n_z = -1 if self.zoom_at is None else k - self.zoom_at
        return Packet(k, enc.label, mode, {"Flag": self.zoom_at is not None, "n_z": n_z}), \
            enc.saturated

    def advance(self, facts: PeriodFacts) -> None:
        c, k = self.c, facts.k
        if facts.switch_offsets:
            self.premise_ok = False
        new, self.last_case, zoomed = range_law_of(self)(
            self.range, self._E(k - c.n_max), inf_norm(facts.x_next),
            k == 0 or facts.switched_at_start, c, self.range_floor)
        if zoomed:
            self.zoom_at = k + 1
        self.range = float(new)
        self.history.append(self.range)


class S4ETDecoder(_S4Side):
    """equ_Ekd_ack_et (:func:`et_quiet_range`, :func:`et_replay`, :func:`et_as_printed`).
    Knows the switching signal (``observe_mode``). Its laws are ``range_law`` (the no-trigger
    law, :func:`et_quiet_range`, ``(E, at_switch, c, floor)``) and ``zoom_law`` (the replayed
    zoom-out, :func:`et_zoom_range`, ``(E, E_back, c, floor)``), which a subclass on the S4-ET
    template may replace; every engine calls them (the replay through :func:`et_replay`). The
    as-printed reading (:func:`et_as_printed`) is the paper's formula for these laws, so a
    subclass with laws of its own refuses it."""

    #: Theorem thm1_ET (equ_Ekd_ack_et), first and third lines
    range_law: Any = staticmethod(et_quiet_range)
    #: Theorem thm1_ET (equ_Ekd_ack_et), second line (the replay's first step)
    zoom_law: Any = staticmethod(et_zoom_range)

    def __init__(self, system: SwitchedSystem, consts: S4Constants, E0: float,
                 et_decoder: str = "replay") -> None:
        super().__init__(system, consts, E0)
        self.mode_ = check_choice("et_decoder", et_decoder, ("replay", "as-printed"))
        if self.mode_ == "as-printed" and (range_law_of(self) is not et_quiet_range or
                                           range_law_of(self, "zoom_law") is not et_zoom_range):
            raise OptionError(f"et_decoder='as-printed' is the paper's formula Phi(n_z, k) for "
                              f"Theorem thm1_ET's own laws; {type(self).__name__} declares "
                              "laws of its own, which only et_decoder='replay' runs")
        self.switch_steps: set[int] = {0}
        self.last_switch = 0
        self.last_delivery = -1
        self.k = 0

    def observe_mode(self, k: int, mode: int, switch_at_tk: bool) -> None:
        if switch_at_tk:
            self.switch_steps.add(k)
            self.last_switch = k

    def _replay(self, z: int, k: int) -> None:
        """:func:`et_replay` on the whole history (a ring of ``k + 1`` instants, so no slot is
        reused): ``E_z .. E_k`` rewritten."""
        ring = np.array(self.history[: k + 1], dtype=np.float64)[:, None]
        switches = np.zeros((k + 1, 1))
        switches[[j for j in self.switch_steps if j <= k], 0] = 1.0
        et_replay(ring, switches, 0, z, k, self.c, self.history[0], self.range_floor,
                  range_law_of(self, "zoom_law"), range_law_of(self))
        self.history[z: k + 1] = ring[z: k + 1, 0].tolist()

    def receive(self, k: int, packet: Packet | None) -> Decoded | None:
        c, fl = self.c, self.range_floor
        if k > 0:
            self.history.append(range_law_of(self)(self.history[k - 1],
                                                   (k - 1) in self.switch_steps, c, fl))
            self.k = k
        if packet is not None and packet.extras.get("Flag"):
            z = k - int(packet.extras["n_z"])
            if z > self.last_delivery:  # a zoom-out the decoder has not heard of
                if self.mode_ == "replay":
                    self._replay(z, k)
                else:
                    self.history[k] = et_as_printed(self._E, z, k, self.last_switch, c, fl)
        self.range = float(self.history[k])
        if packet is None:
            return None
        self.last_delivery = k
        delta = decode(packet.label, self.range, self.N, self.system.n_x)
        return Decoded(delta.copy(), packet.mode, delta)
