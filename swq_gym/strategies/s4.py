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
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import matrices as mx
from .._types import FloatArray
from ..errors import OptionError, check_choice
from ..model import SwitchedSystem
from ..quantizer import check_levels, decode, encode
from .base import Decoded, Packet, PeriodFacts, floored, inf_norm
from .decay import Decay, decay_constants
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
    """Theorem thm_time: the range law both sides run (Scenarios 1-4 and the varphi_5 jump)."""

    def next_range(self, k: int) -> float:
        c = self.c
        P = c.n_min + c.n_max
        j = k % P
        v = c.varphi
        if j == 0:
            f, case = v[0], 1  # Scenario 1: first instant of the virtual sleeping interval
        elif j < c.n_min:
            f, case = v[1], 2  # Scenario 2
        elif j == c.n_min:
            f, case = v[2], 3  # Scenario 3: first instant of the virtual attack
        else:
            f, case = v[3], 4  # Scenario 4
        E = f * self.range
        tau = self.system.tau_s
        # virtual switching instants j*tau_d in (t_k, t_{k+1}]: E^+ = varphi_5 E^-
        lo = math.floor(k * tau / c.tau_d + 1e-9)
        hi = math.floor((k + 1) * tau / c.tau_d + 1e-9)
        for _ in range(max(0, hi - lo)):
            E = v[4] * E
        self.last_case = case
        return floored(E, self.range_floor)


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
    """equ_Eke_ack_et."""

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
        c, k, E = self.c, facts.k, self.range
        v1, v2 = c.varphi[0], c.varphi[1]
        if facts.switch_offsets:
            self.premise_ok = False
        if inf_norm(facts.x_next) > v2 * E:  # zoom-out
            new = v1 * E + c.phi * self._E(k - c.n_max)
            self.zoom_at = k + 1
            self.last_case = 2
        elif k == 0 or facts.switched_at_start:
            new, self.last_case = v1 * E, 1
        else:
            new, self.last_case = v2 * E, 3
        self.range = floored(float(new), self.range_floor)
        self.history.append(self.range)


class S4ETDecoder(_S4Side):
    """equ_Ekd_ack_et. Knows the switching signal (``observe_mode``)."""

    def __init__(self, system: SwitchedSystem, consts: S4Constants, E0: float,
                 et_decoder: str = "replay") -> None:
        super().__init__(system, consts, E0)
        self.mode_ = check_choice("et_decoder", et_decoder, ("replay", "as-printed"))
        self.switch_steps: set[int] = {0}
        self.last_switch = 0
        self.last_delivery = -1
        self.k = 0

    def observe_mode(self, k: int, mode: int, switch_at_tk: bool) -> None:
        if switch_at_tk:
            self.switch_steps.add(k)
            self.last_switch = k

    def _plain(self, i: int, E: float) -> float:
        v1, v2 = self.c.varphi[0], self.c.varphi[1]
        return floored(v1 * E if i in self.switch_steps else v2 * E, self.range_floor)

    def receive(self, k: int, packet: Packet | None) -> Decoded | None:
        c = self.c
        if k > 0:
            self.history.append(self._plain(k - 1, self.history[k - 1]))
            self.k = k
        if packet is not None and packet.extras.get("Flag"):
            z = k - int(packet.extras["n_z"])
            if z > self.last_delivery:  # a zoom-out the decoder has not heard of
                v1, fl = c.varphi[0], self.range_floor
                if self.mode_ == "replay":
                    self.history[z] = floored(v1 * self._E(z - 1) +
                                              c.phi * self._E(z - 1 - c.n_max), fl)
                    for i in range(z, k):
                        self.history[i + 1] = self._plain(i, self.history[i])
                else:
                    n_z = k - z
                    n_s = k - self.last_switch
                    v2 = c.varphi[1]
                    kk = k - 1  # the paper's k: E^d_{k+1} is the range at t_k here
                    if n_s <= n_z and n_z >= 1:
                        self.history[k] = floored(v2 ** (n_z - 1) * v1**2 * self._E(kk - n_z)
                                                  + v1 * v2 ** (n_z - 1) * c.phi
                                                  * self._E(kk - n_z - c.n_max), fl)
                    else:
                        self.history[k] = floored(v1 * self._E(kk) +
                                                  c.phi * self._E(kk - c.n_max), fl)
        self.range = float(self.history[k])
        if packet is None:
            return None
        self.last_delivery = k
        delta = decode(packet.label, self.range, self.N, self.system.n_x)
        return Decoded(delta.copy(), packet.mode, delta)
