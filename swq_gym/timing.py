"""Time: switching signals, DoS schedules and DoS budgets, all in real seconds.

* A :class:`SwitchingSignal` is a list of real switch instants ``t_s`` and the mode entered at each
  (right-continuous: the plant is in the new mode at ``t_s``).
* A :class:`DoSSchedule` is a list of real intervals ``H_n = {h_n} U [h_n, h_n + tau_n)``
  (Sec. "DoS Attack via a Network"). The packet sent at ``t_k`` is lost iff ``t_k`` lies in some
  ``H_n``.
* Budgets: Assumptions (DoSF) and (DoSD) over **every** window ``t > t0 >= 0`` as token buckets,
  the intermittent budget of Strategy 4 (Assumption ``ass_attacknum``) and the maximum-length
  budget of Strategy 2 (Assumption "Maximum DoS attack interval").
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from . import budget_laws as bl
from ._types import FloatArray, IntArray
from .errors import BudgetViolation, ScheduleError

#: Relative tolerance used to decide that an instant lies on the sampling grid.
GRID_TOL = 1e-9
#: The longest horizon of a run, in periods (``simulate`` streams a summary up to it).
MAX_PERIODS = 10_000_000


def sample_index(t: float, tau_s: float) -> int:
    """Index k of the sampling instant ``t_k = k tau_s`` with ``t_k <= t < t_{k+1}``.

    A ``t`` within ``GRID_TOL * tau_s`` below a grid point counts as on it.
    """
    return int(math.floor(t / tau_s + GRID_TOL))


# ---------------------------------------------------------------------------------------------
# Switching signals
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SwitchingSignal:
    """sigma(t): ``initial_mode`` on ``[0, times[0])``, then ``modes[i]`` on ``[times[i], ...)``.

    Modes are 0-based. ``times`` must be strictly increasing and positive; each mode must differ
    from the one before it.
    """

    initial_mode: int
    times: FloatArray
    modes: IntArray

    def __post_init__(self) -> None:
        times = np.asarray(self.times, dtype=np.float64).reshape(-1)
        modes = np.asarray(self.modes, dtype=np.int64).reshape(-1)
        if times.shape != modes.shape:
            raise ScheduleError(
                f"switching signal: {times.size} switch times but {modes.size} modes"
            )
        # checked on Python lists: signals are short, and one is drawn per episode reset
        tl, ml = times.tolist(), modes.tolist()
        if tl and (not all(math.isfinite(t) for t in tl) or tl[0] <= 0.0):
            raise ScheduleError("switching signal: switch times must be finite and > 0")
        for i in range(len(tl) - 1):
            if not tl[i + 1] > tl[i]:
                raise ScheduleError(
                    f"switching signal: times must increase strictly; times[{i}] = {times[i]} "
                    f">= times[{i + 1}] = {times[i + 1]}"
                )
        prev = self.initial_mode
        for i, mode in enumerate(ml):
            if mode == prev:
                raise ScheduleError(f"switching signal: switch {i} at t = {times[i]} keeps "
                                    f"mode {int(modes[i])}")
            prev = mode
        if self.initial_mode < 0 or any(mode < 0 for mode in ml):
            raise ScheduleError("switching signal: modes must be >= 0")
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "modes", modes)
        times.setflags(write=False)
        modes.setflags(write=False)

    @classmethod
    def _made(cls, initial_mode: int, times: list[float] | FloatArray,
              modes: list[int] | IntArray) -> SwitchingSignal:
        """A signal that this module's generators made, valid by construction (increasing
        positive times, each mode differs from the one before): built without
        ``__post_init__``'s checks, which cost more than drawing it (one per episode reset)."""
        sig = object.__new__(cls)
        t = np.asarray(times, dtype=np.float64).reshape(-1)
        m = np.asarray(modes, dtype=np.int64).reshape(-1)
        t.setflags(write=False)
        m.setflags(write=False)
        object.__setattr__(sig, "initial_mode", initial_mode)
        object.__setattr__(sig, "times", t)
        object.__setattr__(sig, "modes", m)
        return sig

    @property
    def n_switches(self) -> int:
        return int(self.times.size)

    def max_mode(self) -> int:
        return int(max([self.initial_mode, *self.modes.tolist()]))

    def mode_at(self, t: float) -> int:
        """sigma(t), right-continuous."""
        i = int(np.searchsorted(self.times, t, side="right"))
        return self.initial_mode if i == 0 else int(self.modes[i - 1])

    def min_dwell(self) -> float:
        """Smallest gap between consecutive switches (inf with fewer than two switches)."""
        return float(np.diff(self.times).min()) if self.times.size > 1 else math.inf

    def check_dwell(self, tau_d: float) -> None:
        """Raise :class:`ScheduleError` naming the first pair of switches closer than tau_d."""
        if self.times.size > 1:
            gaps = np.diff(self.times)
            bad = np.nonzero(gaps < tau_d * (1 - 1e-12))[0]
            if bad.size:
                i = int(bad[0])
                raise ScheduleError(
                    f"dwell time broken: switches at t = {self.times[i]:.6g} and "
                    f"{self.times[i + 1]:.6g} are {gaps[i]:.6g} s apart < tau_d = {tau_d}"
                )

    def on_grid(self, tau_s: float, n_periods: int, start: int = 0,
                stop: int | None = None) -> np.ndarray:
        """(stop + 1 - start,) bool: a switch falls exactly on instant t_k (within GRID_TOL),
        the ``switch_at_tk`` flag of :meth:`swq_gym.loop.ClosedLoop.step`, for ``k = start ..
        stop`` (``stop`` defaults to ``n_periods``)."""
        last = n_periods if stop is None else min(int(stop), n_periods)
        flags = np.zeros(last + 1 - start, dtype=bool)
        lo = int(np.searchsorted(self.times, (start - 1) * tau_s, side="left"))
        hi = int(np.searchsorted(self.times, (last + 1) * tau_s, side="right"))
        for ts in self.times[lo:hi].tolist():
            ks = sample_index(ts, tau_s)
            if start <= ks <= last and abs(ts - ks * tau_s) <= GRID_TOL * tau_s:
                flags[ks - start] = True
        return flags

    def periods(self, tau_s: float, n_periods: int, start: int = 0,
                stop: int | None = None) -> tuple[IntArray, list[list[tuple[float, int]]]]:
        """Per sampling period k: the mode at ``t_k`` and the switches strictly inside it.

        Returns ``(mode_at_tk, inside)`` where ``inside[k]`` lists ``(offset, new_mode)`` with
        ``0 < offset < tau_s`` measured from ``t_k``. A switch on the grid belongs to the period
        it starts (it is the mode at ``t_k``). With ``start`` (and ``stop``) the arrays hold
        periods ``start .. stop`` (entry ``k - start``; ``stop`` defaults to ``n_periods``),
        with the same arithmetic as from 0 (a long horizon is walked in blocks).
        """
        last = n_periods if stop is None else min(int(stop), n_periods)
        mode_at = np.empty(last + 1 - start, dtype=np.int64)
        inside: list[list[tuple[float, int]]] = [[] for _ in range(start, min(last, n_periods))]
        cur = self.initial_mode
        j = 0
        if start > 0:  # the switches before t_start only set the mode
            j = int(np.searchsorted(self.times, (start - 1) * tau_s, side="left"))
            while j > 0 and sample_index(self.times[j - 1], tau_s) >= start - 1:
                j -= 1
            cur = int(self.modes[j - 1]) if j > 0 else self.initial_mode
            while j < self.times.size and sample_index(self.times[j], tau_s) < start - 1:
                cur = int(self.modes[j])
                j += 1
        for k in range(max(start - 1, 0), last + 1):
            tk = k * tau_s
            while j < self.times.size and sample_index(self.times[j], tau_s) < k:
                kk = sample_index(self.times[j], tau_s)
                off = self.times[j] - kk * tau_s
                if off > GRID_TOL * tau_s and start <= kk < min(last, n_periods):
                    inside[kk - start].append((float(off), int(self.modes[j])))
                cur = int(self.modes[j])
                j += 1
            # switches exactly on t_k
            while j < self.times.size and sample_index(self.times[j], tau_s) == k and \
                    abs(self.times[j] - tk) <= GRID_TOL * tau_s:
                cur = int(self.modes[j])
                j += 1
            if k >= start:
                mode_at[k - start] = cur
        return mode_at, inside


def _next_mode(cur: int, n_modes: int, rng: np.random.Generator | None) -> int:
    if n_modes < 2:
        raise ScheduleError("switching needs at least two modes")
    if rng is None:
        return (cur + 1) % n_modes
    if n_modes == 2:  # integers(0, 1) is 0 and draws nothing from rng: skip the call
        return 0 if cur > 0 else 1
    choice = int(rng.integers(0, n_modes - 1))
    return choice if choice < cur else choice + 1


def periodic_switching(
    tau_d: float, t_end: float, n_modes: int = 2, initial_mode: int = 0, phase: float | None = None
) -> SwitchingSignal:
    """Switch every ``tau_d`` seconds (first at ``phase``, default ``tau_d``), cycling modes."""
    if tau_d <= 0:
        raise ScheduleError(f"tau_d must be > 0, got {tau_d}")
    first = tau_d if phase is None else phase
    times = np.arange(first, t_end, tau_d) if first < t_end else np.empty(0)
    modes, cur = [], initial_mode
    for _ in times:
        cur = _next_mode(cur, n_modes, None)
        modes.append(cur)
    return SwitchingSignal(initial_mode, times, np.array(modes, dtype=np.int64))


def check_random_switching(tau_d: float, t_end: float, spread: float) -> None:
    """The arguments of :func:`random_switching` (NaN or inf would never end its loop)."""
    if not (tau_d > 0 and math.isfinite(tau_d)):
        raise ScheduleError(f"tau_d must be finite and > 0, got {tau_d}")
    if not (spread >= 0 and math.isfinite(spread)):
        raise ScheduleError(f"spread must be finite and >= 0, got {spread}")
    if not math.isfinite(t_end):
        raise ScheduleError(f"t_end must be finite, got {t_end}")


def random_switching(
    tau_d: float,
    t_end: float,
    rng: np.random.Generator,
    n_modes: int = 2,
    initial_mode: int = 0,
    spread: float = 0.5,
) -> SwitchingSignal:
    """Random switching with dwell ``>= tau_d``: gaps ``tau_d * (1 + U[0, spread])``.

    The first switch comes after one gap too. Real instants, not snapped to any grid.
    """
    check_random_switching(tau_d, t_end, spread)
    times, modes, t, cur = [], [], 0.0, initial_mode
    while True:
        t += tau_d * (1.0 + spread * float(rng.random()))
        if t >= t_end:
            break
        cur = _next_mode(cur, n_modes, rng)
        times.append(t)
        modes.append(cur)
    if not 0 <= initial_mode < n_modes:  # let the checks name an odd initial mode
        return SwitchingSignal(initial_mode, np.array(times), np.array(modes, dtype=np.int64))
    return SwitchingSignal._made(initial_mode, times, modes)


def corollary1_switching(
    tau_d: float,
    t_end: float,
    tau_s: float,
    n_modes: int = 2,
    initial_mode: int = 0,
    rng: np.random.Generator | None = None,
) -> SwitchingSignal:
    """Corollary 1's rule: ``t_{s+1} = first k tau_s > t_s + tau_d`` (switches on the grid).

    The first switch follows the same rule from ``t_0 = 0``. Mode order cycles, or is random if
    ``rng`` is given.
    """
    if tau_d <= 0 or tau_s <= 0:
        raise ScheduleError(f"tau_d and tau_s must be > 0, got {tau_d}, {tau_s}")
    times, modes, k_s, cur = [], [], 0, initial_mode
    while True:
        k_s = int(math.floor((k_s * tau_s + tau_d) / tau_s + GRID_TOL)) + 1
        t = k_s * tau_s
        if t >= t_end:
            break
        cur = _next_mode(cur, n_modes, rng)
        times.append(t)
        modes.append(cur)
    return SwitchingSignal(initial_mode, np.array(times), np.array(modes, dtype=np.int64))


# ---------------------------------------------------------------------------------------------
# DoS schedules
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DoSSchedule:
    """DoS intervals ``[h_n, h_n + tau_n)`` (``starts`` h_n, ``lengths`` tau_n >= 0).

    ``H_n`` includes ``h_n`` itself, so a zero-length attack still blocks a packet sent exactly at
    ``h_n``. Intervals must be disjoint and ordered: ``h_{n+1} > h_n + tau_n``.
    """

    starts: FloatArray = field(default_factory=lambda: np.empty(0))
    lengths: FloatArray = field(default_factory=lambda: np.empty(0))

    def __post_init__(self) -> None:
        h = np.asarray(self.starts, dtype=np.float64).reshape(-1)
        L = np.asarray(self.lengths, dtype=np.float64).reshape(-1)
        if h.shape != L.shape:
            raise ScheduleError(f"DoS schedule: {h.size} starts but {L.size} lengths")
        if h.size:
            if not (np.all(np.isfinite(h)) and np.all(np.isfinite(L))):
                raise ScheduleError("DoS schedule: starts and lengths must be finite")
            if h[0] < 0:
                raise ScheduleError(f"DoS schedule: first attack starts at {h[0]} < 0")
            if np.any(L < 0):
                i = int(np.argmax(L < 0))
                raise ScheduleError(f"DoS schedule: attack {i} has negative length {L[i]}")
            ends = h + L
            if np.any(h[1:] <= ends[:-1]):
                i = int(np.argmax(h[1:] <= ends[:-1]))
                raise ScheduleError(
                    f"DoS schedule: attack {i + 1} starts at {h[i + 1]} before attack {i} ends "
                    f"at {ends[i]} (merge them into one interval)"
                )
        object.__setattr__(self, "starts", h)
        object.__setattr__(self, "lengths", L)
        h.setflags(write=False)
        L.setflags(write=False)

    @property
    def ends(self) -> FloatArray:
        return self.starts + self.lengths

    @property
    def n_attacks(self) -> int:
        return int(self.starts.size)

    def jammed(self, t: float, tol: float = 1e-12) -> bool:
        """Whether an instant lies in some ``H_n`` (``tol`` absorbs rounding of ``k tau_s``)."""
        i = int(np.searchsorted(self.starts, t + tol, side="right")) - 1
        if i < 0:
            return False
        return bool(abs(t - self.starts[i]) <= tol or t < self.ends[i] - tol)

    def lost_mask(self, tau_s: float, n_instants: int, start: int = 0) -> np.ndarray:
        """Boolean per sampling instant ``t_k = k tau_s``, k = start..n_instants-1: packet lost.

        Instants are compared with a tolerance of ``GRID_TOL * tau_s``, so an interval built as
        ``[k tau_s, j tau_s)`` blocks exactly ``t_k .. t_{j-1}`` despite rounding.
        """
        if self.starts.size == 0:
            return np.zeros(n_instants - start, dtype=bool)
        tol = GRID_TOL * tau_s
        tk = np.arange(start, n_instants) * tau_s
        i = np.searchsorted(self.starts, tk + tol, side="right") - 1
        ok = i >= 0
        ii = np.clip(i, 0, None)
        return ok & ((np.abs(tk - self.starts[ii]) <= tol) | (tk < self.ends[ii] - tol))

    @classmethod
    def from_mask(cls, jam: Sequence[bool] | np.ndarray, tau_s: float) -> DoSSchedule:
        """Per-period jamming flags (period k = ``[t_k, t_{k+1})``) as merged intervals."""
        jam = np.asarray(jam, dtype=bool)
        starts, lengths = [], []
        k = 0
        while k < jam.size:
            if jam[k]:
                j = k
                while j < jam.size and jam[j]:
                    j += 1
                starts.append(k * tau_s)
                lengths.append((j - k) * tau_s)
                k = j
            else:
                k += 1
        return cls(np.array(starts), np.array(lengths))

    def total_duration(self, t0: float, t1: float) -> float:
        """|Xi(t1, t0)|: the measure of attack time in ``[t0, t1)``."""
        a = np.clip(self.starts, t0, t1)
        b = np.clip(self.ends, t0, t1)
        return float(np.sum(b - a))

    def count_starts(self, t0: float, t1: float) -> int:
        """n(t1, t0): attacks starting in ``[t0, t1)``."""
        return int(np.sum((self.starts >= t0) & (self.starts < t1)))


def periodic_dos(period: float, duration: float, t_end: float, offset: float = 0.0) -> DoSSchedule:
    """Attacks ``[offset + j period, offset + j period + duration)`` up to ``t_end``."""
    if period <= 0 or duration < 0 or duration >= period:
        raise ScheduleError(
            f"periodic DoS needs period > duration >= 0, got period={period}, duration={duration}"
        )
    starts = np.arange(offset, t_end, period)
    return DoSSchedule(starts, np.minimum(duration, t_end - starts))


# ---------------------------------------------------------------------------------------------
# Budgets
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Violation:
    """Where and why a schedule breaks a budget."""

    assumption: str
    t0: float
    t: float
    observed: float
    allowed: float
    message: str


@dataclass(frozen=True)
class BudgetReport:
    ok: bool
    violations: tuple[Violation, ...]

    def raise_if_broken(self) -> None:
        if not self.ok:
            raise BudgetViolation(self.violations[0].message)


class Budget:
    """Base class. ``check(schedule, t_end, tau_s)`` for whole schedules; ``init_state`` /
    ``allowed_with`` / ``advance_with`` step it one sampling period at a time on batched numpy
    arrays (period ``k`` jammed means the attack covers ``[t_k, t_{k+1})``)."""

    def check(self, schedule: DoSSchedule, t_end: float, tau_s: float) -> BudgetReport:
        raise NotImplementedError

    def validate(self, schedule: DoSSchedule, t_end: float, tau_s: float) -> None:
        self.check(schedule, t_end, tau_s).raise_if_broken()

    # per-period, batched -----------------------------------------------------------------
    def init_state(self, batch: int) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def allowed_with(self, state: dict[str, np.ndarray], jamming: np.ndarray,
                     tau_s: float) -> np.ndarray:
        """Whether jamming the next period keeps the budget, given whether the last was jammed."""
        raise NotImplementedError

    def advance_with(self, state: dict[str, np.ndarray], jam: np.ndarray, jamming: np.ndarray,
                     tau_s: float) -> None:
        """Update ``state`` in place after a period (jammed where ``jam``)."""
        raise NotImplementedError

    def observe(self, state: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Remaining budget, for observations (normalised to [0, 1] where possible)."""
        return {}


@dataclass(frozen=True)
class FrequencyDurationBudget(Budget):
    """Assumptions (DoSF) and (DoSD) for every window ``t > t0 >= 0``, as two token buckets.

    * frequency (equ_dosF): ``n(t, t0) <= n0 + (t - t0)/tau_D``. Bucket of depth ``n0``, refilled
      at ``1/tau_D``, starting full; an attack may start only with >= 1 token and spends one.
      With the literal assumption a window ``[h_n, h_n + eps)`` holds one start, so **n0 < 1
      admits no attack at all**; we keep that literal reading (docs/paper-mapping.md).
    * duration (equ_dosD): ``|Xi(t, t0)| <= kappa + (t - t0)/T``. Bucket of depth ``kappa``,
      refilled at ``1/T``, drained at rate 1 while jamming; it must never go negative.
    """

    tau_D: float
    T: float
    n0: float = 1.0
    kappa: float = 0.5
    tol: float = 1e-9

    def __post_init__(self) -> None:
        for name in ("tau_D", "T"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise BudgetViolation(f"{name} must be a positive number, got {v}")
        if self.T <= 1.0:
            raise BudgetViolation(f"T must be > 1 (Assumption DoSD: T in R_>1), got {self.T}")
        for name in ("n0", "kappa"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise BudgetViolation(f"{name} must be >= 0, got {v}")

    # whole-schedule check: event-driven exact bucket simulation
    def check(self, schedule: DoSSchedule, t_end: float, tau_s: float = 0.0) -> BudgetReport:
        out: list[Violation] = []
        # frequency bucket
        level, t_prev, full_since = self.n0, 0.0, 0.0
        for i, h in enumerate(schedule.starts):
            if h >= t_end:
                break
            refill = (h - t_prev) / self.tau_D
            if level + refill >= self.n0 - self.tol:
                # the bucket is full at h: the worst window for later starts begins here
                full_since = h
            level = min(self.n0, level + refill)
            t_prev = h
            if level < 1.0 - self.tol:
                count = schedule.count_starts(full_since, h + 1e-12 * max(1.0, h))
                allowed = self.n0 + (h - full_since) / self.tau_D
                out.append(Violation(
                    "DoSF", full_since, h, count, allowed,
                    f"Assumption DoSF (equ_dosF) broken by attack {i} at h = {h:.6g}: the window "
                    f"[{full_since:.6g}, {h:.6g}+) holds {count} attack start(s) > n0 + (t-t0)/tau_D "
                    f"= {allowed:.6g} (n0 = {self.n0}, tau_D = {self.tau_D})"
                    + ("; note n0 < 1 admits no attack at all" if self.n0 < 1 else ""),
                ))
                break
            level -= 1.0
        # duration bucket
        level, t_prev, full_at = self.kappa, 0.0, 0.0
        for i, (h, L) in enumerate(zip(schedule.starts, schedule.lengths)):
            if h >= t_end:
                break
            idle = h - t_prev
            if level + idle / self.T >= self.kappa - self.tol:
                full_at = h  # full when this attack starts: the worst window begins here
            level = min(self.kappa, level + idle / self.T)
            L_eff = min(L, t_end - h)
            rate = 1.0 - 1.0 / self.T
            after = level - rate * L_eff
            if after < -self.tol:
                # first instant the bucket empties
                t_break = h + level / rate
                obs = schedule.total_duration(full_at, h + L_eff)
                allowed = self.kappa + (h + L_eff - full_at) / self.T
                out.append(Violation(
                    "DoSD", full_at, h + L_eff, obs, allowed,
                    f"Assumption DoSD (equ_dosD) broken by attack {i} [{h:.6g}, {h + L:.6g}): "
                    f"over [{full_at:.6g}, {h + L_eff:.6g}) the attack lasts {obs:.6g} s > kappa + "
                    f"(t-t0)/T = {allowed:.6g} s (kappa = {self.kappa}, T = {self.T}); the duration "
                    f"bucket empties at t = {t_break:.6g}",
                ))
                break
            level = after
            t_prev = h + L_eff
        return BudgetReport(not out, tuple(out))

    # per-period batched bucket
    def init_state(self, batch: int) -> dict[str, np.ndarray]:
        return {  # (parameters may be (batch,) arrays: see stack_budgets)
            "frequency_tokens": np.full(batch, self.n0, dtype=np.float64),
            "duration_tokens": np.full(batch, self.kappa, dtype=np.float64),
        }

    # the per-period laws are swq_gym.budget_laws' (written once; the fused kernels compile them)
    def allowed_with(self, state: dict[str, np.ndarray], jamming: np.ndarray,
                     tau_s: float) -> np.ndarray:
        return bl.frequency_allows(state["frequency_tokens"], jamming, self.tol) & \
            bl.duration_allows(state["duration_tokens"], tau_s, self.T, self.tol)

    def advance_with(self, state: dict[str, np.ndarray], jam: np.ndarray, jamming: np.ndarray,
                     tau_s: float) -> None:
        state["frequency_tokens"] = bl.frequency_tokens_after(
            state["frequency_tokens"], jam, jamming, tau_s, self.tau_D, self.n0)
        state["duration_tokens"] = bl.duration_tokens_after(
            state["duration_tokens"], jam, tau_s, self.T, self.kappa)

    def observe(self, state: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {
            "frequency_tokens": bl.frequency_left(state["frequency_tokens"], self.n0),
            "duration_tokens": bl.duration_left(state["duration_tokens"], self.kappa),
        }


@dataclass(frozen=True)
class IntermittentBudget(Budget):
    """Assumption (ass_attacknum), Strategy 4: every attack blocks at most ``n_max`` consecutive
    sampling instants and every sleep between attacks lasts at least ``n_min`` delivered
    instants. Read as ``<= n_max`` (Example B: "the maximum consecutive DoS attack period is
    n_max = 4"). With ``initial_sleep`` the first attack also waits ``n_min`` instants, as the
    virtual DoS of Theorem thm_time starts with a sleeping interval."""

    n_min: int
    n_max: int
    initial_sleep: bool = True

    def __post_init__(self) -> None:
        if int(self.n_min) != self.n_min or self.n_min < 0:
            raise BudgetViolation(f"n_min must be an integer >= 0, got {self.n_min}")
        if int(self.n_max) != self.n_max or self.n_max < 1:
            raise BudgetViolation(f"n_max must be an integer >= 1, got {self.n_max}")

    def check(self, schedule: DoSSchedule, t_end: float, tau_s: float) -> BudgetReport:
        n = int(math.ceil(t_end / tau_s - GRID_TOL))
        lost = schedule.lost_mask(tau_s, n)
        return _check_runs(lost, tau_s, self.n_min, self.n_max, self.initial_sleep)

    def init_state(self, batch: int) -> dict[str, np.ndarray]:
        start = 0 if self.initial_sleep else self.n_min
        return {"run": np.zeros(batch, dtype=np.int64),
                "sleep": np.full(batch, start, dtype=np.int64)}

    def allowed_with(self, state: dict[str, np.ndarray], jamming: np.ndarray,
                     tau_s: float) -> np.ndarray:
        return bl.length_allows(state["run"], jamming, self.n_max) & \
            bl.sleep_allows(state["sleep"], jamming, self.n_min)

    def advance_with(self, state: dict[str, np.ndarray], jam: np.ndarray, jamming: np.ndarray,
                     tau_s: float) -> None:
        state["run"] = bl.run_after(state["run"], jam)
        state["sleep"] = bl.sleep_after(state["sleep"], jam)

    def observe(self, state: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {
            "run_left": bl.run_left(state["run"], self.n_max),
            "sleep_left": bl.sleep_left(state["sleep"], self.n_min),
        }


@dataclass(frozen=True)
class MaxLengthBudget(Budget):
    """Assumption "Maximum DoS attack interval" (Strategy 2): ``tau_n <= n_max tau_s``."""

    n_max: int

    def __post_init__(self) -> None:
        if int(self.n_max) != self.n_max or self.n_max < 1:
            raise BudgetViolation(f"n_max must be an integer >= 1, got {self.n_max}")

    def check(self, schedule: DoSSchedule, t_end: float, tau_s: float) -> BudgetReport:
        out = []
        for i, (h, L) in enumerate(zip(schedule.starts, schedule.lengths)):
            if h < t_end and L > self.n_max * tau_s * (1 + GRID_TOL):
                out.append(Violation(
                    "max-length", h, h + L, L, self.n_max * tau_s,
                    f"maximum DoS length broken by attack {i} [{h:.6g}, {h + L:.6g}): "
                    f"tau_n = {L:.6g} s > n_max tau_s = {self.n_max * tau_s:.6g} s",
                ))
                break
        return BudgetReport(not out, tuple(out))

    def init_state(self, batch: int) -> dict[str, np.ndarray]:
        return {"run": np.zeros(batch, dtype=np.int64)}

    def allowed_with(self, state: dict[str, np.ndarray], jamming: np.ndarray,
                     tau_s: float) -> np.ndarray:
        return bl.length_allows(state["run"], jamming, self.n_max)  # type: ignore[no-any-return]

    def advance_with(self, state: dict[str, np.ndarray], jam: np.ndarray, jamming: np.ndarray,
                     tau_s: float) -> None:
        state["run"] = bl.run_after(state["run"], jam)

    def observe(self, state: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {"run_left": bl.run_left(state["run"], self.n_max)}


@dataclass(frozen=True)
class CombinedBudget(Budget):
    """All of several budgets at once (e.g. DoSF/DoSD plus a maximum length for Strategy 2)."""

    parts: tuple[Budget, ...]

    def check(self, schedule: DoSSchedule, t_end: float, tau_s: float) -> BudgetReport:
        vs: list[Violation] = []
        for b in self.parts:
            vs.extend(b.check(schedule, t_end, tau_s).violations)
        return BudgetReport(not vs, tuple(vs))

    def init_state(self, batch: int) -> dict[str, np.ndarray]:
        st: dict[str, np.ndarray] = {}
        for i, b in enumerate(self.parts):
            st.update({f"{i}.{k}": v for k, v in b.init_state(batch).items()})
        return st

    def _sub(self, state: dict[str, np.ndarray], i: int) -> dict[str, np.ndarray]:
        pre = f"{i}."
        return {k[len(pre):]: v for k, v in state.items() if k.startswith(pre)}

    def allowed_with(self, state: dict[str, np.ndarray], jamming: np.ndarray,
                     tau_s: float) -> np.ndarray:
        ok = np.ones(jamming.shape, dtype=bool)
        for i, b in enumerate(self.parts):
            ok &= b.allowed_with(self._sub(state, i), jamming, tau_s)
        return ok

    def advance_with(self, state: dict[str, np.ndarray], jam: np.ndarray, jamming: np.ndarray,
                     tau_s: float) -> None:
        for i, b in enumerate(self.parts):
            sub = self._sub(state, i)
            b.advance_with(sub, jam, jamming, tau_s)
            state.update({f"{i}.{k}": v for k, v in sub.items()})

    def observe(self, state: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {}
        for i, b in enumerate(self.parts):
            out.update(b.observe(self._sub(state, i)))
        return out


class _StackedBudget(Budget):
    """``B`` budgets of one class stepped as one: each parameter is a (B,) array and the class's
    own batched methods (``init_state``, ``allowed_with``, ``advance_with``, ``observe``) run
    on them unchanged (they broadcast). Made by :func:`stack_budgets`; whole-schedule checks
    stay with the row budgets."""

    def __init__(self, cls: type[Budget], params: dict[str, Any], size: int) -> None:
        self._cls = cls
        self._p = type("Params", (), params)()  # attribute access, as the methods expect
        self.size = size

    def check(self, schedule: DoSSchedule, t_end: float, tau_s: float) -> BudgetReport:
        raise TypeError("a stacked budget steps rows; check each row's own budget")

    def init_state(self, batch: int) -> dict[str, np.ndarray]:
        if batch != self.size:
            raise BudgetViolation(f"stacked budget of {self.size} rows asked for {batch}")
        return self._cls.init_state(self._p, batch)  # type: ignore[arg-type]

    def allowed_with(self, state: dict[str, np.ndarray], jamming: np.ndarray,
                     tau_s: float) -> np.ndarray:
        return self._cls.allowed_with(self._p, state, jamming, tau_s)  # type: ignore[arg-type]

    def advance_with(self, state: dict[str, np.ndarray], jam: np.ndarray, jamming: np.ndarray,
                     tau_s: float) -> None:
        self._cls.advance_with(self._p, state, jam, jamming, tau_s)  # type: ignore[arg-type]

    def observe(self, state: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return self._cls.observe(self._p, state)  # type: ignore[arg-type]


def stack_budgets(budgets: Sequence[Budget | None]) -> Budget | None:
    """One batched budget whose row ``i`` is ``budgets[i]`` (all of one kind; None if all are
    None). Row ``i`` of ``allowed_with`` / ``advance_with`` then equals what ``budgets[i]``
    alone gives, bit for bit (the same arithmetic, broadcast)."""
    if all(b is None for b in budgets):
        return None
    first = budgets[0]
    if first is None or any(type(b) is not type(first) for b in budgets):
        raise BudgetViolation("stack_budgets needs budgets of one kind in every row, got "
                              f"{sorted({type(b).__name__ for b in budgets})}")
    if isinstance(first, CombinedBudget):
        shapes = {tuple(type(p) for p in b.parts) for b in budgets}  # type: ignore[union-attr]
        if len(shapes) != 1:
            raise BudgetViolation("stack_budgets: combined budgets with different parts")
        return CombinedBudget(tuple(
            stack_budgets([b.parts[i] for b in budgets])  # type: ignore[union-attr, misc]
            for i in range(len(first.parts))))
    params: dict[str, Any] = {}
    for f in fields(first):  # type: ignore[arg-type]
        vals = [getattr(b, f.name) for b in budgets]
        # a parameter shared by every row stays a scalar (flags such as initial_sleep too)
        params[f.name] = vals[0] if all(v == vals[0] for v in vals) else np.array(vals)
    return _StackedBudget(type(first), params, len(budgets))


def _check_runs(lost: np.ndarray, tau_s: float, n_min: int, n_max: int,
                initial_sleep: bool) -> BudgetReport:
    k, n = 0, lost.size
    sleep = 0 if initial_sleep else n_min
    while k < n:
        if lost[k]:
            if sleep < n_min:
                msg = (f"intermittent DoS (ass_attacknum) broken: attack at t_{k} = {k * tau_s:.6g} "
                       f"after only {sleep} attack-free period(s) < n_min = {n_min}")
                return BudgetReport(False, (Violation("intermittent", (k - sleep) * tau_s,
                                                      k * tau_s, sleep, n_min, msg),))
            j = k
            while j < n and lost[j]:
                j += 1
            if j - k > n_max:
                msg = (f"intermittent DoS (ass_attacknum) broken: attack from t_{k} = "
                       f"{k * tau_s:.6g} blocks {j - k} consecutive packets > n_max = {n_max}")
                return BudgetReport(False, (Violation("intermittent", k * tau_s, j * tau_s,
                                                      j - k, n_max, msg),))
            sleep, k = 0, j
        else:
            sleep += 1
            k += 1
    return BudgetReport(True, ())


def random_dos(
    budget: Budget,
    t_end: float,
    tau_s: float,
    rng: np.random.Generator,
    mean_gap: float | None = None,
    mean_length: float | None = None,
) -> DoSSchedule:
    """A seeded random schedule that satisfies ``budget`` (real-valued starts and lengths).

    Gaps and lengths are exponential draws; each length is cut to what the budget admits at its
    start (that is the generator choosing within the budget, not a fix applied to a given
    schedule). The result is checked against the budget before it is returned.
    """
    mean_gap = 4 * tau_s if mean_gap is None else mean_gap
    mean_length = 4 * tau_s if mean_length is None else mean_length
    starts: list[float] = []
    lengths: list[float] = []
    t = 0.0
    for _ in range(100000):
        t += float(rng.exponential(mean_gap)) + 1e-6 * tau_s
        if t >= t_end:
            break
        L = float(rng.exponential(mean_length))
        cand_h = np.array([*starts, t])
        L_ok = _longest_admissible(budget, cand_h, np.array([*lengths, 0.0]), L, t_end, tau_s)
        if L_ok is None:
            continue
        starts.append(t)
        lengths.append(L_ok)
        t += L_ok
    sched = DoSSchedule(np.array(starts), np.array(lengths))
    budget.validate(sched, t_end, tau_s)
    return sched


def _longest_admissible(budget: Budget, h: np.ndarray, L: np.ndarray, want: float,
                        t_end: float, tau_s: float) -> float | None:
    """Largest length <= ``want`` for the last attack keeping the budget (bisection), or None."""
    def ok(length: float) -> bool:
        L2 = L.copy()
        L2[-1] = length
        return budget.check(DoSSchedule(h, L2), t_end, tau_s).ok
    if not ok(0.0):
        return None
    if ok(want):
        return want
    lo, hi = 0.0, want
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo
