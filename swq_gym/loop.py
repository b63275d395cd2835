"""The closed-loop simulator: plant + encoder + channel + decoder + controller over a horizon.

One period ``[t_k, t_{k+1})`` (docs/architecture.md): the encoder quantizes ``x(t_k)``; the channel drops
the packet if ``t_k`` lies in a DoS interval; the decoder updates (lazily) and decodes; the
controller resets its predictor (active) or holds ``u = K c_k`` / ``u = 0`` (passive); the plant
flows exactly, split at every switch inside the period; the encoder then updates its range and
centre by the case law. Saturation (``||x(t_k) - x^{e*}_k|| > E^e_k``) and uniformity
(``E^e = E^d`` and equal centres at delivered instants) are measured at every step.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import strategies
from ._blas import limit_blas_threads
from ._cache import per_system
from ._types import FloatArray, JSONDict
from .errors import OptionError, ScheduleError, check_kwargs
from .flows import Flows, segments_of
from .model import SwitchedSystem
from .quantizer import FLOOR_STOP, check_levels
from .robustness import Perturbations, Robustness, Seed, streams
from .strategies.base import PeriodFacts, inf_norm, packet_bits
from .strategies.s1 import controller_error
from .systems import resolve
from .timing import MAX_PERIODS, DoSSchedule, SwitchingSignal

#: Keys of a saved trace (``Trace.save``); documented in docs/guide/trace.md.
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
    #: the robustness options that were on (:mod:`swq_gym.robustness`; ``{}``: the paper's loop)
    robustness: JSONDict = field(default_factory=dict)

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
        """The run in one JSON-able dict (``simulate --summary``); a ``robustness`` entry only
        when a robustness option was on."""
        nrm = self.norms
        delivered = self.delivered[: self.n_steps]
        sent = int(delivered.size)
        lost = int(np.sum(~delivered))
        out = {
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
        if self.robustness:
            out["robustness"] = dict(self.robustness)
        return out

    def save(self, path: str | Path) -> None:
        """Write the trace as ``.npz`` with the keys in :data:`TRACE_KEYS`."""
        from ._io import atomic_path

        p = Path(path)
        if p.suffix != ".npz":  # as numpy's savez names it
            p = p.with_name(p.name + ".npz")
        with atomic_path(p) as tmp, open(tmp, "wb") as fh:
            self._savez(fh)

    def _savez(self, fh: Any) -> None:
        extra: dict[str, Any] = {"robustness_json": json.dumps(self.robustness)} \
            if self.robustness else {}
        np.savez_compressed(
            fh, **extra,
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
    dos: DoSSchedule | np.ndarray | None = None,
    x0: Any = None,
    E0: float | None = None,
    divergence_threshold: float = 1e8,
    summary_only: bool = False,
    robustness: Robustness | None = None,
    seed: Seed = None,
    **options: Any,
) -> Any:
    """Run one closed loop and return its :class:`Trace`.

    ``switching`` defaults to no switching, ``dos`` to no attack (a :class:`DoSSchedule` or a
    boolean mask of lost packets per sampling instant). ``E0`` (Assumption ``initial``:
    ``||x(0)|| <= E_0``) defaults to ``||x0||``. Strategy ``options`` are checked: an unknown one
    is an error. The run stops early (``stop_reason``) if ``||x||`` exceeds
    ``divergence_threshold`` or the quantizer range overflows or underflows.

    ``summary_only=True`` streams: the loop keeps a ring of its last instants (O(1) memory in
    the loop; the strategies' own range histories still grow by one float a period for S2-S4)
    and the result is :meth:`Trace.summary`'s dict, computed on the fly (the convergence rate
    over the second half of the planned horizon). Horizons beyond :data:`MAX_PERIODS`
    periods (:data:`MAX_TRACE_PERIODS` for a full trace) are refused up front.

    ``robustness`` (not in the paper; :mod:`swq_gym.robustness`): plant mismatch, disturbance,
    measurement noise, range floor, their random parts drawn from children of ``seed`` (pass
    the scenario's seed). None or all options off: the paper's loop, bit for bit.

    An entry point: it limits the BLAS/OpenMP threads first (:mod:`swq_gym._blas`).
    """
    limit_blas_threads()
    system = resolve(system)
    if switching is not None and not isinstance(switching, SwitchingSignal):
        raise OptionError(f"switching must be a SwitchingSignal or None (no switching), got "
                          f"{switching!r}; swq_gym.scenarios.make_scenario and swq_gym.timing "
                          "build one")
    if isinstance(dos, (str, bytes)):
        raise OptionError(f"dos must be a DoSSchedule, a boolean mask of lost packets per "
                          f"sampling instant or None (no attack), got {dos!r}")
    if not (np.isfinite(t_end) and t_end > 0):
        raise OptionError(f"t_end must be a positive number of seconds, got {t_end}")
    K = int(math.floor(t_end / system.tau_s + 1e-9))
    limit = MAX_PERIODS if summary_only else MAX_TRACE_PERIODS
    if K > limit:
        raise OptionError(
            f"t_end = {t_end:g} s is {K} periods of tau_s = {system.tau_s:g} s, beyond the "
            f"limit of {limit} periods for {'a summary' if summary_only else 'a full trace'}"
            + ("" if summary_only else f" (a summary streams up to {MAX_PERIODS}: "
               "simulate --summary without --out/--plot, or summary_only=True)"))
    switching = switching or SwitchingSignal(0, np.empty(0), np.empty(0, dtype=np.int64))
    if switching.max_mode() >= system.n_modes:
        raise ScheduleError(
            f"switching signal uses mode {switching.max_mode()}, system {system.name} has "
            f"{system.n_modes} modes (0-based)"
        )
    if summary_only:
        return _simulate_streaming(system, strategy, N, K, switching, dos, x0, E0,
                                   divergence_threshold, options, robustness, seed)
    schedule = dos if isinstance(dos, DoSSchedule) else None
    lost = _lost_mask(dos, system.tau_s, K + 1)
    if schedule is None:
        schedule = DoSSchedule.from_mask(lost, system.tau_s)
    loop = ClosedLoop(system, strategy, N, x0=x0, E0=E0,
                      divergence_threshold=divergence_threshold,
                      initial_mode=switching.initial_mode, robustness=robustness, seed=seed,
                      **options)
    mode_at, inside = switching.periods(system.tau_s, K)
    on_grid = switching.on_grid(system.tau_s, K)
    for k in range(K):
        loop.step(bool(lost[k]), int(mode_at[k]), inside[k], bool(on_grid[k]))
        if loop.stop_reason:
            break
    else:
        loop.finish(bool(lost[K]), int(mode_at[K]), bool(on_grid[K]))
    return loop.trace(switching, schedule)


#: Periods per block of a streamed run (its schedules are read block by block).
STREAM_BLOCK = 8192


def _simulate_streaming(system: SwitchedSystem, strategy: str, N: int, K: int,
                        switching: SwitchingSignal, dos: Any, x0: Any, E0: float | None,
                        divergence_threshold: float, options: dict[str, Any],
                        robustness: Robustness | None = None, seed: Seed = None) -> JSONDict:
    """:func:`simulate` with ``summary_only=True``: the same steps, the schedules read in
    blocks of :data:`STREAM_BLOCK` periods and the loop's history kept in a ring."""
    tau = system.tau_s
    if isinstance(dos, DoSSchedule) or dos is None:
        schedule = dos if isinstance(dos, DoSSchedule) else DoSSchedule()

        def lost_block(a: int, b: int) -> np.ndarray:
            return schedule.lost_mask(tau, b, start=a)
    else:
        mask = _lost_mask(dos, tau, K + 1)
        schedule = DoSSchedule.from_mask(mask, tau)

        def lost_block(a: int, b: int) -> np.ndarray:
            return mask[a:b]
    loop = ClosedLoop(system, strategy, N, x0=x0, E0=E0,
                      divergence_threshold=divergence_threshold,
                      initial_mode=switching.initial_mode, ring=True, capacity=8,
                      robustness=robustness, seed=seed, **options)
    acc = _Streaming(K, tau)
    k0 = 0
    while k0 < K and not loop.stop_reason:
        k1 = min(k0 + STREAM_BLOCK, K)
        lost = lost_block(k0, k1 + 1)
        mode_at, inside = switching.periods(tau, K, start=k0, stop=k1)
        on_grid = switching.on_grid(tau, K, start=k0, stop=k1)
        for j in range(k1 - k0):
            loop.step(bool(lost[j]), int(mode_at[j]), inside[j], bool(on_grid[j]))
            acc.instant(loop, k0 + j, period=True)
            if loop.stop_reason:
                break
        else:
            if k1 == K:
                loop.finish(bool(lost[k1 - k0]), int(mode_at[k1 - k0]),
                            bool(on_grid[k1 - k0]))
        k0 = k1
    return acc.summary(loop, switching, schedule)


#: The longest full trace ``simulate`` records (a summary streams up to
#: :data:`swq_gym.timing.MAX_PERIODS`).
MAX_TRACE_PERIODS = 2_000_000


class _Streaming:
    """:meth:`Trace.summary` accumulated instant by instant (``simulate(summary_only=True)``)."""

    def __init__(self, K: int, tau_s: float) -> None:
        self.K, self.tau = K, tau_s
        self.half = (K + 1) // 2  # the regression uses instants half .. K (planned)
        self.first = math.nan
        self.last = math.nan
        self.max = -math.inf
        self.sat = 0
        self.desync = 0
        self.lost = 0
        self.sums = [0.0, 0.0, 0.0, 0.0, 0]  # sum t, sum y, sum t^2, sum t y, n

    def _norm(self, loop: ClosedLoop, k: int) -> None:
        n = inf_norm(loop.h_x[k % loop._cap])
        if k == 0:
            self.first = n
        self.last = n
        if n > self.max:
            self.max = n
        if k >= self.half and n > 0 and math.isfinite(n):
            t, y = k * self.tau, math.log(n)
            S = self.sums
            S[0] += t
            S[1] += y
            S[2] += t * t
            S[3] += t * y
            S[4] += 1

    def instant(self, loop: ClosedLoop, k: int, period: bool) -> None:
        i = k % loop._cap
        self._norm(loop, k)
        self.sat += bool(loop.h_sat[i])
        if period:
            d = bool(loop.h_deliv[i])
            self.lost += not d
            self.desync += d and not bool(loop.h_uni[i])

    def summary(self, loop: ClosedLoop, switching: SwitchingSignal,
                schedule: DoSSchedule) -> JSONDict:
        kk = loop.k
        if loop.stop_reason:
            self._norm(loop, kk)  # the state at the stop (recorded by the stop branch)
        else:
            self.instant(loop, kk, period=False)  # t_K, encoded by finish()
        S = self.sums
        n = S[4]
        den = n * S[2] - S[0] ** 2
        rate = (n * S[3] - S[0] * S[1]) / den if n >= 2 and den > 0 else math.nan
        out: JSONDict = {
            "system": loop.system.name, "strategy": loop.spec.name, "N": loop.N,
            "tau_s": loop.system.tau_s, "t_end": kk * loop.system.tau_s, "steps": kk,
            "initial_norm": self.first, "final_norm": self.last, "max_norm": self.max,
            "convergence_rate": rate, "saturations": self.sat,
            "uniformity_violations": self.desync, "packets_sent": kk,
            "packets_lost": self.lost, "bits_sent": kk * loop.bits_per_packet,
            "n_switches": switching.n_switches, "n_attacks": schedule.n_attacks,
            "premise_ok": bool(getattr(loop.enc, "premise_ok", True)),
            "stop_reason": loop.stop_reason,
        }
        if loop.robustness_info:
            out["robustness"] = dict(loop.robustness_info)
        return out


class ClosedLoop:
    """Plant + encoder + channel + decoder + controller, one sampling period per :meth:`step`.

    The same object serves :func:`simulate`, the envs and the benchmarks. ``step(lost, mode,
    inside, switch_at_tk)`` runs period ``[t_k, t_{k+1})``: ``lost`` says whether the packet sent
    at ``t_k`` is jammed, ``mode`` is ``sigma(t_k)``, ``inside`` lists the plant switches inside
    the period as ``(offset seconds, new mode)`` and ``switch_at_tk`` flags a switch exactly at
    ``t_k``. After the step, ``x`` is ``x(t_{k+1})`` and the per-instant records of ``t_k`` are
    in the history arrays.

    ``robustness`` (not in the paper; :mod:`swq_gym.robustness`): ``plant`` is then the true
    plant the flows use (``system`` stays the strategies' and the controller's model), the
    disturbance jumps the state after each period's flow, the encoder quantizes the noisy
    measurement ``y_k = x(t_k) + v_k`` (the history keeps the true state) and the strategies'
    ranges are floored; the random parts draw from children of ``seed``. None or all options
    off: the paper's loop, bit for bit.
    """

    def __init__(self, system: str | SwitchedSystem, strategy: str = "S1", N: int = 3,
                 x0: Any = None, E0: float | None = None, divergence_threshold: float = 1e8,
                 initial_mode: int = 0, capacity: int = 1024, ring: bool = False,
                 robustness: Robustness | None = None, seed: Seed = None,
                 **options: Any) -> None:
        self.system = system = resolve(system)
        self.N = check_levels(N)
        self.spec = strategies.spec(strategy)
        check_kwargs(f"strategy {strategy!r}", options, set(self.spec.options))
        x0_arr = system.x0 if x0 is None else np.asarray(x0, dtype=np.float64).reshape(-1)
        if x0_arr.shape != (system.n_x,):
            raise OptionError(f"x0 has shape {x0_arr.shape}, expected ({system.n_x},)")
        if not np.all(np.isfinite(x0_arr)):
            raise OptionError("x0 has a non-finite entry")
        E0 = float(inf_norm(x0_arr)) if E0 is None else float(E0)
        if not (np.isfinite(E0) and E0 > 0):
            raise OptionError(f"E0 must be a positive number, got {E0}")
        if E0 < inf_norm(x0_arr):
            raise OptionError(f"E0 = {E0} < ||x0|| = {inf_norm(x0_arr)} breaks Assumption "
                              "initial (||x(0)|| <= E_0)")
        if not 0 <= initial_mode < system.n_modes:
            raise OptionError(f"initial_mode {initial_mode} outside 0..{system.n_modes - 1}")
        if not divergence_threshold > 0:
            raise OptionError(f"divergence_threshold must be > 0, got {divergence_threshold}")
        if robustness is not None and not isinstance(robustness, Robustness):
            raise OptionError(f"robustness must be a swq_gym.robustness.Robustness or None, got "
                              f"{type(robustness).__name__}")
        self.E0 = E0
        self.divergence_threshold = float(divergence_threshold)
        self.options = dict(options)
        #: the robustness options when any is on, else None (the paper's loop)
        self.robustness = rob = robustness if robustness is not None and robustness.on else None
        #: the true plant the flows use (the nominal ``system`` unless ``robustness`` says not)
        self.plant = system
        self._pert: Perturbations | None = None
        self._v: FloatArray | None = None  # the measurement noise of instant k (None: exact)
        self.robustness_info: JSONDict = {}
        if rob is None:
            self.flows = flows_for(system)
        else:
            mismatch_rng, disturbance_rng, noise_rng = streams(seed)
            self.plant = rob.true_plant(system, mismatch_rng)
            if self.plant is system:
                self.flows = flows_for(system)
            elif rob.plant is not None:  # an explicit plant: its flows are cached
                self.flows = plant_flows(self.plant, system)
            else:  # a seeded perturbation, new per loop: not cached (it would evict constants)
                self.flows = Flows(self.plant, model=system)
            if rob.disturbance or rob.noise:
                self._pert = Perturbations(rob, system.n_x, disturbance_rng, noise_rng)
            self.robustness_info = rob.as_dict()
            if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
                self.robustness_info["seed"] = int(seed)
        self.active = self.spec.loop == "active"
        self._observes_modes = False
        self.enc, self.dec, self.constants = strategies.build(
            strategy, system, self.N, E0, range_floor=rob.range_floor if rob else 0.0,
            **options)
        if rob is not None and rob.inexact and hasattr(self.enc, "measured_offsets"):
            self.enc.measured_offsets = True  # S1 Cases 7/8: quantize what the sensor reads
        self._observes_modes = hasattr(self.dec, "observe_mode")
        self._n, self._tau = system.n_x, system.tau_s
        self._z = np.empty(2 * system.n_x if self.active else system.n_x + system.n_u)
        n, nu = system.n_x, system.n_u
        self.bits_per_packet = packet_bits(self.N, n, system.n_modes, self.spec.extra_bits)
        self.x = x0_arr.astype(np.float64).copy()
        self.e = self.x.copy()  # e = x - xhat with xhat(0^-) = 0
        self.u = np.zeros(nu)
        self.q = int(initial_mode)  # the controller starts in the plant's initial mode
        self.enc.controller_mode = self.q
        self.dec.controller_mode = self.q
        self.k = 0
        #: history buffers as a ring of ``capacity`` instants (O(1) memory: no trace; the
        #: records of instant k are at slot k % capacity until it is overwritten)
        self.ring = bool(ring)
        self._mode_now = self.q
        self.last_switch_period = -1
        self.stop_reason = ""
        self._cap = 0
        self._grow(max(capacity, 2))
        if self._pert is not None:
            self._v = self._pert.noise()  # v_0, for y_0 = x(0) + v_0

    # ---------------------------------------------------------------- history buffers
    def _grow(self, cap: int) -> None:
        n, nu = self.system.n_x, self.system.n_u
        def ext(a: np.ndarray | None, shape: tuple[int, ...], fill: Any, dtype: Any) -> np.ndarray:
            new = np.full((cap, *shape), fill, dtype=dtype)
            if a is not None:
                new[: a.shape[0]] = a
            return new
        g = getattr
        self.h_x = ext(g(self, "h_x", None), (n,), np.nan, np.float64)
        self.h_dec = ext(g(self, "h_dec", None), (n,), np.nan, np.float64)
        self.h_u = ext(g(self, "h_u", None), (max(nu, n),), np.nan, np.float64)
        self.h_encE = ext(g(self, "h_encE", None), (), np.nan, np.float64)
        self.h_decE = ext(g(self, "h_decE", None), (), np.nan, np.float64)
        self.h_encC = ext(g(self, "h_encC", None), (n,), np.nan, np.float64)
        self.h_decC = ext(g(self, "h_decC", None), (n,), np.nan, np.float64)
        self.h_sat = ext(g(self, "h_sat", None), (), False, bool)
        self.h_uni = ext(g(self, "h_uni", None), (), False, bool)
        self.h_case = ext(g(self, "h_case", None), (), 0, np.int64)
        self.h_sigma = ext(g(self, "h_sigma", None), (), -1, np.int64)
        self.h_sighat = ext(g(self, "h_sighat", None), (), -1, np.int64)
        self.h_deliv = ext(g(self, "h_deliv", None), (), False, bool)
        self._cap = cap

    # ---------------------------------------------------------------- one sampling instant
    def _instant(self, lost: bool, mode: int, switch_at_tk: bool) -> None:
        """Encode, transmit, decode and update the controller at ``t_k``."""
        k = self.k
        if self.ring:
            i = k % self._cap
            self.h_dec[i] = np.nan
        else:
            i = k
            if k >= self._cap:
                self._grow(2 * self._cap)
        if switch_at_tk:
            self.last_switch_period = k
        enc, dec = self.enc, self.dec
        self.h_x[i] = self.x
        self.h_sigma[i] = mode
        self.h_encE[i] = enc.range
        encC = enc.centre
        self.h_encC[i] = encC
        v = self._v
        if v is None:
            pkt, saturated = enc.encode(k, self.x, self.e, mode, self.last_switch_period)
        else:  # robustness: the encoder reads y_k = x(t_k) + v_k (and e(t_k^-) + v_k)
            pkt, saturated = enc.encode(k, self.x + v, self.e + v, mode,
                                        self.last_switch_period)
        if self._observes_modes:  # S4-ET: the decoder knows the switching signal
            dec.observe_mode(k, mode, switch_at_tk)
        self.h_sat[i] = saturated
        delivered = not lost
        self.h_deliv[i] = delivered
        out = dec.receive(k, pkt if delivered else None)
        decC = dec.centre
        self.h_decE[i] = dec.range
        self.h_decC[i] = decC
        # bit-for-bit equality of ranges and centres (Lemma 2's uniformity, measured)
        self.h_uni[i] = enc.range == dec.range and encC.tobytes() == decC.tobytes()
        if out is not None:
            self.h_dec[i] = out.c
            self.q = out.mode
            if self.active:
                # xhat(t_k^+) = c_k, so e(t_k^+) = x - c_k = (x - x^{e*}) + (x^{e*} - x^{d*}) -
                # delta: exact when the centres agree bit for bit (the uniform case).
                off = enc.last_offset if v is None else enc.last_offset - v
                self.e = controller_error(off, encC, decC, out.delta)
            else:
                self.u = self.system.modes[self.q].K @ out.c
        elif not self.active:
            self.u = np.zeros(self.system.n_u)
        if self.spec.ack:
            enc.acknowledge(delivered, mode)
        self.h_sighat[i] = self.q
        if self.active:  # u(t_k^+) = K_q xhat(t_k^+) is formed in trace(); keep xhat here
            self.h_u[i, : self._n] = self.x - self.e
        else:
            self.h_u[i, : self.system.n_u] = self.u

    def step(self, lost: bool, mode: int, inside: Sequence[tuple[float, int]] = (),
             switch_at_tk: bool = False) -> None:
        """Run the period ``[t_k, t_{k+1})``; afterwards ``self.k`` is ``k + 1``."""
        if self.stop_reason:
            raise RuntimeError(f"the loop has stopped: {self.stop_reason}")
        self._instant(lost, mode, switch_at_tk)
        k, n, tau = self.k, self._n, self._tau
        zin = self._z
        zin[:n] = self.x
        flows = self.flows
        if self.active:
            zin[n:] = self.e
            M = flows.active(segments_of(mode, list(inside), tau), self.q) if inside else \
                flows.active_period[mode][self.q]  # no switch inside: a table look-up
            z = M @ zin
            self.x, self.e = z[:n], z[n:]
        else:
            zin[n:] = self.u
            M = flows.passive(segments_of(mode, list(inside), tau)) if inside else \
                flows.passive_period[mode]
            z = M @ zin
            self.x = z[:n]
        if self._pert is not None:  # robustness: w_k after the flow, then v_{k+1}
            d = self._pert.disturbance()
            if d is not None:
                self.x = self.x + d
                if self.active:
                    self.e = self.e + d  # xhat does not jump
            self._v = self._pert.noise()
        if inside:
            mode_end = inside[-1][1]
            offsets = tuple(o for o, _ in inside)
        else:
            mode_end, offsets = mode, ()
        x_seen = self.x if self._v is None else self.x + self._v  # what the sensor reads
        facts = PeriodFacts(k, mode, mode_end, offsets, switch_at_tk, x_seen)
        self._mode_now = mode_end
        self.enc.advance(facts)
        self.h_case[k % self._cap if self.ring else k] = self.enc.last_case
        if inside:
            self.last_switch_period = k
        self.k = k + 1
        xn = inf_norm(self.x)
        E = self.enc.range
        if not xn <= self.divergence_threshold:  # also NaN
            self.stop_reason = (f"diverged: ||x(t_{k + 1})|| = {xn:.3g} > "
                                f"{self.divergence_threshold:g}")
        elif not E <= 1e300:
            self.stop_reason = f"quantizer range overflow at t_{k + 1}: E = {E:.3g}"
        elif E < 1e-290:
            self.stop_reason = (f"{FLOOR_STOP} at t_{k + 1} (numerical floor): "
                                f"E = {E:.3g}")
        if self.stop_reason:
            kk = self.k
            if self.ring:
                kk %= self._cap
            elif kk >= self._cap:
                self._grow(2 * self._cap)
            self.h_x[kk] = self.x
            self.h_sigma[kk] = mode_end
            self.h_encE[kk] = E
            self.h_encC[kk] = self.enc.centre

    def finish(self, lost: bool, mode: int, switch_at_tk: bool = False) -> None:
        """Record the last instant ``t_K`` (encode and decode, no flow after it)."""
        if not self.stop_reason:
            self._instant(lost, mode, switch_at_tk)

    def _inputs(self, sl: slice) -> FloatArray:
        """Per instant: the held ZOH input (passive) or K_q xhat(t_k^+) (active)."""
        nu = self.system.n_u
        if not self.active:
            return self.h_u[sl, :nu].copy()
        out = np.full((self.h_u[sl].shape[0], nu), np.nan)
        for i, (q, xhat) in enumerate(zip(self.h_sighat[sl], self.h_u[sl, : self._n])):
            if q >= 0 and np.all(np.isfinite(xhat)):
                out[i] = self.system.modes[int(q)].K @ xhat
        return out

    @property
    def norm(self) -> float:
        return inf_norm(self.x)

    def trace(self, switching: SwitchingSignal, dos: DoSSchedule) -> Trace:
        """The :class:`Trace` of instants ``t_0 .. t_k`` so far."""
        if self.ring:
            raise RuntimeError("a ClosedLoop(ring=True) keeps only its last instants: no trace "
                               "(simulate(..., summary_only=True) gives the summary)")
        kk = self.k
        if kk >= self._cap:
            self._grow(2 * self._cap)
        if not np.all(np.isfinite(self.h_x[kk])):
            # t_k has not been encoded yet (a loop stepped by an env): its state, plant mode
            # and encoder range and centre are known; what crosses the channel is not
            self.h_x[kk] = self.x
            self.h_sigma[kk] = self._mode_now
            self.h_encE[kk] = self.enc.range
            self.h_encC[kk] = self.enc.centre
        sl = slice(0, kk + 1)
        delivered = self.h_deliv[sl].copy()
        case = self.h_case[sl].copy()
        # Table Table:case: the encoder's case (1, 2, 3, 5, 7) split by ACK_{t_{k+1}} (4, 6, 8).
        nxt = np.append(delivered[1:], False)
        case = np.where((case == 3) & ~nxt, 4, case)
        case = np.where((case == 5) & nxt, 6, case)
        case = np.where((case == 7) & nxt, 8, case)
        return Trace(
            system=self.system, strategy=self.spec.name, N=self.N, E0=self.E0,
            t=np.arange(kk + 1, dtype=np.float64) * self.system.tau_s, x=self.h_x[sl].copy(),
            sigma=self.h_sigma[sl].copy(), sigma_hat=self.h_sighat[sl].copy(),
            delivered=delivered, decoded=self.h_dec[sl].copy(), u=self._inputs(sl),
            enc_range=self.h_encE[sl].copy(), dec_range=self.h_decE[sl].copy(),
            enc_centre=self.h_encC[sl].copy(), dec_centre=self.h_decC[sl].copy(),
            saturated=self.h_sat[sl].copy(), uniform=self.h_uni[sl].copy(), case=case,
            switching=switching, dos=dos, bits_per_packet=self.bits_per_packet,
            premise_ok=bool(getattr(self.enc, "premise_ok", True)),
            stop_reason=self.stop_reason, constants=self.constants,
            robustness=dict(self.robustness_info),
        )  # fmt: skip


def flows_for(system: SwitchedSystem) -> Flows:
    """One :class:`Flows` cache per system object (shared by every loop on that system)."""
    return per_system(system, "flows", lambda: Flows(system))


def plant_flows(plant: SwitchedSystem, model: SwitchedSystem) -> Flows:
    """The flows of a true ``plant`` under the controller and predictor of ``model``
    (robustness; cached per plant object and model, which the cached flows keep alive)."""
    return per_system(plant, ("flows-under", id(model)), lambda: Flows(plant, model=model))


def load_trace(path: str | Path) -> dict[str, Any]:
    """Load a saved trace as a dict of arrays (and the system as ``SwitchedSystem``)."""
    with np.load(Path(path), allow_pickle=False) as f:
        d = {k: f[k] for k in f.files}
    d["system"] = SwitchedSystem.from_dict(json.loads(str(d["system_json"])))
    return d
