"""The closed-loop simulator: plant + encoder + channel + decoder + controller over a horizon.

One period ``[t_k, t_{k+1})`` (DESIGN.md): the encoder quantizes ``x(t_k)``; the channel drops
the packet if ``t_k`` lies in a DoS interval; the decoder updates (lazily) and decodes; the
controller resets its predictor (active) or holds ``u = K c_k`` / ``u = 0`` (passive); the plant
flows exactly, split at every switch inside the period; the encoder then updates its range and
centre by the case law. Saturation (``||x(t_k) - x^{e*}_k|| > E^e_k``) and uniformity
(``E^e = E^d`` and equal centres at delivered instants) are measured at every step.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import strategies
from ._types import FloatArray, JSONDict
from .errors import OptionError, ScheduleError, check_kwargs
from .flows import Flows, segments_of
from .model import SwitchedSystem
from .quantizer import check_levels
from .strategies.base import PeriodFacts, inf_norm, packet_bits
from .systems import resolve
from .timing import DoSSchedule, SwitchingSignal, sample_index

#: Keys of a saved trace (``Trace.save``); documented in the README.
TRACE_KEYS = (
    "t", "x", "sigma", "sigma_hat", "delivered", "decoded", "u", "switch_times",
    "switch_modes", "dos_start", "dos_end", "enc_range", "dec_range", "enc_centre",
    "dec_centre", "saturated", "uniform", "case", "tau_s", "strategy", "N", "system_json",
    "initial_mode", "E0",
)  # fmt: skip


@dataclass
class Trace:
    """Everything one run produced, per sampling instant ``t_k`` (k = 0..K).

    Arrays have ``K + 1`` rows for instants (the last is ``t_K``, after the last period) and
    per-period values have ``K`` rows, padded with NaN/False at the end.
    """

    system: SwitchedSystem
    strategy: str
    N: int
    E0: float
    t: FloatArray
    x: FloatArray
    sigma: np.ndarray
    sigma_hat: np.ndarray
    delivered: np.ndarray
    decoded: FloatArray
    u: FloatArray
    enc_range: FloatArray
    dec_range: FloatArray
    enc_centre: FloatArray
    dec_centre: FloatArray
    saturated: np.ndarray
    uniform: np.ndarray
    case: np.ndarray
    switching: SwitchingSignal
    dos: DoSSchedule
    bits_per_packet: int
    premise_ok: bool = True
    stop_reason: str = ""
    constants: JSONDict = field(default_factory=dict)

    @property
    def n_steps(self) -> int:
        return int(self.t.size - 1)

    @property
    def norms(self) -> FloatArray:
        return np.max(np.abs(self.x), axis=1)

    def convergence_rate(self) -> float:
        """Slope of ``log ||x(t_k)||`` against time (1/s), least squares over the second half."""
        nrm = self.norms
        ok = np.isfinite(nrm) & (nrm > 0)
        t, y = self.t[ok], np.log(nrm[ok])
        if t.size < 4:
            return math.nan
        half = t.size // 2
        return float(np.polyfit(t[half:], y[half:], 1)[0])

    def summary(self) -> JSONDict:
        nrm = self.norms
        delivered = self.delivered[: self.n_steps]
        sent = int(delivered.size)
        lost = int(np.sum(~delivered))
        return {
            "system": self.system.name,
            "strategy": self.strategy,
            "N": self.N,
            "tau_s": self.system.tau_s,
            "t_end": float(self.t[-1]),
            "steps": self.n_steps,
            "initial_norm": float(nrm[0]),
            "final_norm": float(nrm[-1]),
            "max_norm": float(np.nanmax(nrm)),
            "convergence_rate": self.convergence_rate(),
            "saturations": int(np.sum(self.saturated)),
            "uniformity_violations": int(np.sum(delivered & ~self.uniform[: self.n_steps])),
            "packets_sent": sent,
            "packets_lost": lost,
            "bits_sent": sent * self.bits_per_packet,
            "n_switches": self.switching.n_switches,
            "n_attacks": self.dos.n_attacks,
            "premise_ok": self.premise_ok,
            "stop_reason": self.stop_reason,
        }

    def save(self, path: str | Path) -> None:
        """Write the trace as ``.npz`` with the keys in :data:`TRACE_KEYS`."""
        np.savez_compressed(
            Path(path),
            t=self.t, x=self.x, sigma=self.sigma, sigma_hat=self.sigma_hat,
            delivered=self.delivered, decoded=self.decoded, u=self.u,
            switch_times=self.switching.times, switch_modes=self.switching.modes,
            initial_mode=self.switching.initial_mode,
            dos_start=self.dos.starts, dos_end=self.dos.ends,
            enc_range=self.enc_range, dec_range=self.dec_range,
            enc_centre=self.enc_centre, dec_centre=self.dec_centre,
            saturated=self.saturated, uniform=self.uniform, case=self.case,
            tau_s=self.system.tau_s, strategy=self.strategy, N=self.N, E0=self.E0,
            system_json=json.dumps(self.system.to_dict()),
        )  # fmt: skip


def _lost_mask(dos: DoSSchedule | np.ndarray | None, tau_s: float, n: int) -> np.ndarray:
    if dos is None:
        return np.zeros(n, dtype=bool)
    if isinstance(dos, DoSSchedule):
        return dos.lost_mask(tau_s, n)
    mask = np.asarray(dos, dtype=bool).reshape(-1)
    if mask.size < n:
        raise ScheduleError(f"DoS mask has {mask.size} entries, the horizon needs {n}")
    return mask[:n]


def simulate(
    system: str | SwitchedSystem,
    strategy: str = "S1",
    N: int = 3,
    t_end: float = 30.0,
    switching: SwitchingSignal | None = None,
    dos: DoSSchedule | None = None,
    x0: Any = None,
    E0: float | None = None,
    divergence_threshold: float = 1e8,
    **options: Any,
) -> Trace:
    """Run one closed loop and return its :class:`Trace`.

    ``switching`` defaults to no switching, ``dos`` to no attack. ``E0`` (Assumption
    ``initial``: ``||x(0)|| <= E_0``) defaults to ``||x0||``. Strategy ``options`` are checked:
    an unknown one is an error. The run stops early (``stop_reason``) if ``||x||`` exceeds
    ``divergence_threshold`` or a quantity overflows or underflows.
    """
    system = resolve(system)
    N = check_levels(N)
    spec = strategies.spec(strategy)
    check_kwargs(f"simulate(strategy={strategy!r})", options, set(spec.options))
    if not (np.isfinite(t_end) and t_end > 0):
        raise OptionError(f"t_end must be a positive number of seconds, got {t_end}")
    tau = system.tau_s
    K = int(math.floor(t_end / tau + 1e-9))
    x0_arr = system.x0 if x0 is None else np.asarray(x0, dtype=np.float64).reshape(-1)
    if x0_arr.shape != (system.n_x,):
        raise OptionError(f"x0 has shape {x0_arr.shape}, expected ({system.n_x},)")
    E0 = float(inf_norm(x0_arr)) if E0 is None else float(E0)
    if not (np.isfinite(E0) and E0 > 0):
        raise OptionError(f"E0 must be positive, got {E0}")
    if E0 < inf_norm(x0_arr):
        raise OptionError(f"E0 = {E0} < ||x0|| = {inf_norm(x0_arr)} breaks Assumption initial")
    switching = switching or SwitchingSignal(0, np.empty(0), np.empty(0, dtype=np.int64))
    if switching.max_mode() >= system.n_modes:
        raise ScheduleError(
            f"switching signal uses mode {switching.max_mode()}, system {system.name} has "
            f"{system.n_modes} modes (0-based)"
        )
    dos = dos or DoSSchedule()
    enc, dec, consts = strategies.build(strategy, system, N, E0, **options)
    return run_loop(system, spec, enc, dec, consts, N, E0, K, switching, dos, x0_arr,
                    divergence_threshold)


def run_loop(system: SwitchedSystem, spec: strategies.StrategySpec, enc: Any, dec: Any,
             consts: JSONDict, N: int, E0: float, K: int, switching: SwitchingSignal,
             dos: DoSSchedule, x0: FloatArray, divergence_threshold: float) -> Trace:
    """The period loop shared by :func:`simulate`, the envs and the benchmarks."""
    tau, n, nu = system.tau_s, system.n_x, system.n_u
    flows = Flows(system)
    mode_at, inside = switching.periods(tau, K)
    lost = _lost_mask(dos, tau, K + 1)
    last_sw = _last_switch_period(switching, tau, K + 1)
    on_grid = np.zeros(K + 2, dtype=bool)  # a switch exactly at t_k
    for ts in switching.times:
        ks = sample_index(float(ts), tau)
        if ks <= K and abs(ts - ks * tau) <= 1e-9 * tau:
            on_grid[ks] = True
    active = spec.loop == "active"

    T = K + 1
    xs = np.full((T, n), np.nan)
    dec_c = np.full((T, n), np.nan)
    us = np.full((T, nu), np.nan)
    encE = np.full(T, np.nan)
    decE = np.full(T, np.nan)
    encC = np.full((T, n), np.nan)
    decC = np.full((T, n), np.nan)
    sat = np.zeros(T, dtype=bool)
    uni = np.zeros(T, dtype=bool)
    case = np.zeros(T, dtype=np.int64)
    sig_hat = np.full(T, -1, dtype=np.int64)
    delivered = ~lost

    x = x0.astype(np.float64).copy()
    e = x.copy()  # e = x - xhat with xhat(0^-) = 0
    q = int(mode_at[0])  # the controller starts in the plant's initial mode
    enc.controller_mode = q
    dec.controller_mode = q
    u = np.zeros(nu)
    stop = ""
    k_done = K
    for k in range(K + 1):
        xs[k] = x
        p = int(mode_at[k])
        encE[k], encC[k] = enc.range, enc.centre
        pkt, saturated = enc.encode(k, x, e, p, int(last_sw[k]))
        sat[k] = saturated
        out = dec.receive(k, pkt if delivered[k] else None)
        decE[k], decC[k] = dec.range, dec.centre
        uni[k] = bool(enc.range == dec.range and np.array_equal(enc.centre, dec.centre))
        if out is not None:
            dec_c[k] = out.c
            q = out.mode
            if active:
                # xhat(t_k^+) = c_k, so e(t_k^+) = x - c_k = (x - x^{e*}) + (x^{e*} - x^{d*}) -
                # delta: exact when the centres agree bit for bit (the uniform case).
                e = enc.last_offset + (encC[k] - decC[k]) - out.delta
            else:
                u = system.modes[q].K @ out.c
        elif not active:
            u = np.zeros(nu)
        if spec.ack:
            enc.acknowledge(bool(delivered[k]), p)
        sig_hat[k] = q
        us[k] = u if not active else system.modes[q].K @ (x - e)
        if k == K:
            break
        segs = segments_of(p, inside[k], tau)
        if active:
            z = flows.active(segs, q) @ np.concatenate([x, e])
            x, e = z[:n], z[n:]
        else:
            z = flows.passive(segs) @ np.concatenate([x, u])
            x = z[:n]
        facts = PeriodFacts(k, p, int(mode_at[k + 1]), tuple(o for o, _ in inside[k]),
                            bool(on_grid[k]), x)
        enc.advance(facts)
        case[k] = enc.last_case
        xn = inf_norm(x)
        if not np.isfinite(xn) or xn > divergence_threshold:
            stop = f"diverged: ||x(t_{k + 1})|| = {xn:.3g} > {divergence_threshold:g}"
        elif not np.isfinite(enc.range) or enc.range > 1e300:
            stop = f"quantizer range overflow at t_{k + 1}: E = {enc.range:.3g}"
        elif enc.range < 1e-290:
            stop = f"quantizer range underflow at t_{k + 1} (numerical floor): E = {enc.range:.3g}"
        if stop:
            k_done = k + 1
            xs[k + 1] = x
            encE[k + 1], encC[k + 1] = enc.range, enc.centre
            break
    # Table Table:case: the encoder's case (1, 2, 3, 5, 7) split by ACK_{t_{k+1}} (4, 6, 8).
    nxt = np.append(delivered[1:], False)
    case = np.where((case == 3) & ~nxt, 4, case)
    case = np.where((case == 5) & nxt, 6, case)
    case = np.where((case == 7) & nxt, 8, case)
    sl = slice(0, k_done + 1)
    return Trace(
        system=system, strategy=spec.name, N=N, E0=E0, t=np.arange(k_done + 1) * tau,
        x=xs[sl], sigma=mode_at[sl].copy(), sigma_hat=sig_hat[sl], delivered=delivered[sl],
        decoded=dec_c[sl], u=us[sl], enc_range=encE[sl], dec_range=decE[sl],
        enc_centre=encC[sl], dec_centre=decC[sl], saturated=sat[sl], uniform=uni[sl],
        case=case[sl], switching=switching, dos=dos,
        bits_per_packet=packet_bits(N, n, system.n_modes, spec.extra_bits),
        premise_ok=bool(getattr(enc, "premise_ok", True)), stop_reason=stop, constants=consts,
    )  # fmt: skip


def _last_switch_period(switching: SwitchingSignal, tau: float, T: int) -> np.ndarray:
    """Per instant k: the period index of the latest switch at or before ``t_k`` (-1: none)."""
    out = np.full(T, -1, dtype=np.int64)
    for ts in switching.times:
        ks = sample_index(float(ts), tau)
        if ks < T:
            out[ks:] = ks
    return out


def load_trace(path: str | Path) -> dict[str, Any]:
    """Load a saved trace as a dict of arrays (and the system as ``SwitchedSystem``)."""
    with np.load(Path(path), allow_pickle=False) as f:
        d = {k: f[k] for k in f.files}
    d["system"] = SwitchedSystem.from_dict(json.loads(str(d["system_json"])))
    return d
