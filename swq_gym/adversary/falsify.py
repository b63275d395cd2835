"""The falsifier: search, inside a theorem's own premises, for a run that breaks what it implies.

``swq-gym falsify --system X --strategy S [design and budget flags] [--constants
computed|paper|FILE.json]`` (a constants file of ``swq-gym design --out``: the designed decay
constants, used by the conditions and by the strategy's laws alike)

1. **The theorem's conditions** (``swq-gym check``) for the setting, with every margin. Where
   they fail the theorem promises nothing; the search still runs and says so.
2. **The premises** every searched run keeps, checked on each run:
   * the DoS assumption the theorem uses: DoSF/DoSD (``tau_D``, ``T``, ``n0``, ``kappa``; every
     window) for S1, S1-cor, S3 (Example A, C); plus the maximum DoS length ``n_max`` for S2
     (thm1_ori); the intermittent DoS (ass_attacknum: ``n_min``, ``n_max``) for S4 and for S3 on
     Example B (the paper frames Example B that way);
   * the dwell time ``tau_d`` (every gap between switches), switches at sampling instants for
     S1-cor and S4 (Corollary 1, "Switching instants constraint");
   * the maximal asynchronous interval ``N_max`` where the theorem has one (thm1, coro1,
     thm1_ori): after a switch at ``t_s`` the controller learns the new mode at the first
     delivered instant ``t_d``, and the proof of Theorem thm1 needs ``t_d - t_s < N_max tau_s``
     ("less than N_max periods"; docs/paper-mapping.md). :class:`AsynchronyBudget` enforces it
     period by period, so every generator and the searches keep it;
   * the strategy's own premise flags (``Trace.premise_ok``).
3. **The invariants** a guarantee implies, measured on the reference simulator: no saturation
   (``||x(t_k) - x^{e*}_k|| <= E^e_k``, equ_bound), no encoder/decoder desync at a delivered
   instant (Lemma 2's uniformity), and no growth (``||x(t_K)|| <= ||x(t_0)||`` at the horizon,
   and no divergence stop).
4. **Search methods**: structured schedules (the periodic attack at the budget's limit at every
   phase, attacks opening 0..4 periods before each switch and lasting as long as allowed, the
   greedy attack), randomised schedules (per-period random within the budget, seeded), the
   yardstick (:func:`swq_gym.adversary.yardstick.strongest`: the whole-episode search, seeded
   with the structured schedules) with each objective (growth, margin, desync) at every
   switching signal, and the receding search attacker (exact search with the margin and
   growth objectives) on the first signals; the signals are periodic at the dwell time at
   several phases, and random ones with the dwell time: the theorems quantify over every such
   signal.
5. **How close it came**: over every run inside the premises, the largest quantizer margin
   ``max_k ||x(t_k) - x^{e*}_k|| / E^e_k`` (above 1: saturation) and the largest growth
   ``log(||x(t_K)|| / ||x(t_0)||)`` any run reached, and the run that reached each
   (:attr:`FalsifyResult.closest`; written as a replayable ``schedule.json`` with ``out``).
6. A violation is **minimised** (cut at the first violating instant, then jams removed while the
   violation and the premises persist) and written as ``schedule.json``, ``trace.npz``,
   ``trace.png`` and ``conditions.json``; ``swq-gym falsify --replay DIR/schedule.json``
   replays it.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import paper, strategies
from ..analysis.conditions import check, theorem_of
from ..errors import OptionError
from ..loop import FLOOR_STOP, Trace
from ..model import SwitchedSystem
from ..scenarios import make_budget
from ..strategies.base import inf_norm
from ..systems import resolve
from ..timing import (
    GRID_TOL,
    Budget,
    BudgetReport,
    DoSSchedule,
    SwitchingSignal,
    Violation,
    corollary1_switching,
    periodic_switching,
    random_switching,
    sample_index,
)
from .attack import AttackSetting, write_counterexample, write_schedule
from .search import SearchPolicy, search_episode
from .yardstick import Effort, automaton_mask, strongest

INVARIANTS = ("saturation", "desync", "growth")
GRID_STRATEGIES = ("S1-cor", "S4-TT", "S4-ET")
#: Theorems whose premises include the maximal asynchronous interval N_max.
ASYNC_THEOREMS = ("thm1", "coro1", "thm1_ori")
EFFORTS: dict[str, dict[str, Any]] = {
    # switching signals (periodic phases, random), random masks per signal, receding-search
    # signals and horizon, the yardstick's effort at every signal (adversary.yardstick.Effort:
    # on the batched engine, bit for bit the reference, so the report regenerates exactly)
    "quick": {"phases": 3, "random_signals": 2, "random_masks": 8, "search_signals": 1,
              "search_horizon": 6,
              "yardstick": {"beams": (4, 16), "refine_rounds": 2, "moves": 96, "patience": 1,
                            "engine": "batched"}},
    "full": {"phases": 6, "random_signals": 6, "random_masks": 30, "search_signals": 3,
             "search_horizon": 8,
             "yardstick": {"beams": (1, 4, 16, 64, 256), "refine_rounds": 10, "moves": 256,
                           "engine": "batched"}},
}
#: The objectives the yardstick searches with at every signal.
YARDSTICK_OBJECTIVES = ("growth", "margin", "desync")


# ------------------------------------------------------------------------------ premises
class _PremiseBudget(Budget):
    """A budget ``inner`` (or none) plus a premise with per-period state of its own (keys
    :attr:`OWN`): the batched methods run the inner budget on its keys and the premise on
    these."""

    OWN: tuple[str, ...] = ()
    inner: Budget | None

    def _sub(self, state: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {k: v for k, v in state.items() if k not in self.OWN}

    def _inner_init(self, batch: int) -> dict[str, np.ndarray]:
        return dict(self.inner.init_state(batch)) if self.inner is not None else {}

    def _inner_allowed(self, state: dict[str, np.ndarray], jamming: np.ndarray,
                       tau_s: float) -> np.ndarray:
        return np.ones(jamming.shape, dtype=bool) if self.inner is None else \
            self.inner.allowed_with(self._sub(state), jamming, tau_s)

    def _inner_advance(self, state: dict[str, np.ndarray], jam: np.ndarray,
                       jamming: np.ndarray, tau_s: float) -> None:
        if self.inner is not None:
            sub = self._sub(state)
            self.inner.advance_with(sub, jam, jamming, tau_s)
            state.update(sub)

    def _inner_violations(self, schedule: DoSSchedule, t_end: float,
                          tau_s: float) -> list[Violation]:
        return list(self.inner.check(schedule, t_end, tau_s).violations) \
            if self.inner is not None else []


class AsynchronyBudget(_PremiseBudget):
    """A budget plus the premise "every asynchronous interval is shorter than ``N_max``
    periods": jamming the packet at ``t_k`` is forbidden when a switch at ``t_s <= t_k`` has
    not yet been followed by a delivered packet and ``t_{k+1} - t_s >= N_max tau_s`` (the new
    mode could then reach the controller only too late). The state adds ``k`` and ``pending``
    (the earliest switch time not yet delivered, NaN if none) to the inner budget's."""

    OWN = ("k", "pending")

    def __init__(self, inner: Budget | None, switching: SwitchingSignal, tau_s: float,
                 N_max: int) -> None:
        self.inner, self.switching, self.tau_s, self.N_max = inner, switching, tau_s, int(N_max)
        self._times = np.asarray(switching.times, dtype=np.float64)

    def __repr__(self) -> str:
        return f"AsynchronyBudget({self.inner!r}, N_max={self.N_max})"

    def init_state(self, batch: int) -> dict[str, np.ndarray]:
        st = self._inner_init(batch)
        st["k"] = np.zeros(batch, dtype=np.int64)
        st["pending"] = np.full(batch, np.nan)
        return st

    def allowed_with(self, state: dict[str, np.ndarray], jamming: np.ndarray,
                     tau_s: float) -> np.ndarray:
        ok = self._inner_allowed(state, jamming, tau_s)
        late = (state["k"] + 1) * tau_s - state["pending"] >= self.N_max * tau_s * (1 - 1e-9)
        return ok & ~(np.isfinite(state["pending"]) & late)

    def advance_with(self, state: dict[str, np.ndarray], jam: np.ndarray, jamming: np.ndarray,
                     tau_s: float) -> None:
        self._inner_advance(state, jam, jamming, tau_s)
        pending = np.where(jam, state["pending"], np.nan)  # a delivery tells the new mode
        k1 = state["k"] + 1
        # switches in (t_k, t_{k+1}] become pending (a grid switch at t_{k+1} too)
        lo = np.searchsorted(self._times, state["k"] * tau_s * (1 + GRID_TOL) + GRID_TOL * tau_s,
                             side="right")
        hi = np.searchsorted(self._times, k1 * tau_s * (1 + GRID_TOL) + GRID_TOL * tau_s,
                             side="right")
        has = hi > lo
        first = self._times[np.minimum(lo, max(self._times.size - 1, 0))] if self._times.size \
            else np.full(lo.shape, np.nan)
        state["pending"] = np.where(np.isnan(pending) & has, first, pending)
        state["k"] = k1

    def check(self, schedule: DoSSchedule, t_end: float, tau_s: float) -> BudgetReport:
        out = self._inner_violations(schedule, t_end, tau_s)
        n = int(math.ceil(t_end / tau_s - GRID_TOL))
        lost = schedule.lost_mask(tau_s, n + 1)
        for ts, dur in asynchrony(lost, self.switching, tau_s):
            if dur >= self.N_max * tau_s * (1 - 1e-9):
                out.append(Violation("N_max", ts, ts + dur, dur, self.N_max * tau_s,
                                     f"asynchronous interval after the switch at t = {ts:.6g} s "
                                     f"lasts {dur:.6g} s >= N_max tau_s = "
                                     f"{self.N_max * tau_s:.6g} s"))
                break
        return BudgetReport(not out, tuple(out))


class WindowBudget(_PremiseBudget):
    """The extra premise under which Theorem thm_time's guarantee holds (docs/falsification.md):
    every attacked instant lies in a *virtual* attack window, ``k mod (n_min + n_max) >=
    n_min`` (the virtual DoS of the proof sleeps first), on top of the inner budget."""

    OWN = ("window_k",)

    def __init__(self, inner: Budget | None, n_min: int, n_max: int) -> None:
        self.inner, self.n_min, self.P = inner, int(n_min), int(n_min) + int(n_max)

    def __repr__(self) -> str:
        return f"WindowBudget({self.inner!r}, n_min={self.n_min}, period={self.P})"

    def init_state(self, batch: int) -> dict[str, np.ndarray]:
        st = self._inner_init(batch)
        st["window_k"] = np.zeros(batch, dtype=np.int64)
        return st

    def allowed_with(self, state: dict[str, np.ndarray], jamming: np.ndarray,
                     tau_s: float) -> np.ndarray:
        ok = self._inner_allowed(state, jamming, tau_s)
        return ok & (state["window_k"] % self.P >= self.n_min)

    def advance_with(self, state: dict[str, np.ndarray], jam: np.ndarray, jamming: np.ndarray,
                     tau_s: float) -> None:
        self._inner_advance(state, jam, jamming, tau_s)
        state["window_k"] = state["window_k"] + 1

    def check(self, schedule: DoSSchedule, t_end: float, tau_s: float) -> BudgetReport:
        out = self._inner_violations(schedule, t_end, tau_s)
        n = int(math.ceil(t_end / tau_s - GRID_TOL))
        lost = schedule.lost_mask(tau_s, n)
        bad = np.flatnonzero(lost & (np.arange(n) % self.P < self.n_min))
        if bad.size:
            k = int(bad[0])
            out.append(Violation("window", k * tau_s, (k + 1) * tau_s, 1, 0,
                                 f"packet t_{k} jammed outside the virtual attack windows "
                                 f"(k mod {self.P} < n_min = {self.n_min})"))
        return BudgetReport(not out, tuple(out))


#: Extra premises the falsifier can add (``extra_premise``), by the theorem they repair.
EXTRA_PREMISES = {"aligned": "thm_time"}


def asynchrony(lost: np.ndarray, switching: SwitchingSignal,
               tau_s: float) -> list[tuple[float, float]]:
    """``(t_s, t_d - t_s)`` per switch: ``t_d`` is the first delivered instant at or after the
    switch (the end of the mask if none; the tail is then only a lower bound)."""
    out = []
    n = lost.size
    for ts in switching.times.tolist():
        ks = sample_index(ts, tau_s)
        on = abs(ts - ks * tau_s) <= GRID_TOL * tau_s
        k1 = ks if on else ks + 1
        d = k1
        while d < n and lost[d]:
            d += 1
        if k1 < n:
            out.append((ts, d * tau_s - ts))
    return out


@dataclass
class Premises:
    """What every searched run keeps (see the module docstring)."""

    theorem: str
    budget: Budget | None
    tau_d: float
    N_max: int | None
    grid: bool
    description: str

    def budget_for(self, switching: SwitchingSignal, tau_s: float) -> Budget | None:
        if self.N_max is None:
            return self.budget
        return AsynchronyBudget(self.budget, switching, tau_s, self.N_max)

    def with_windows(self, n_min: int, n_max: int) -> Premises:
        """These premises plus attacks inside the virtual attack windows (WindowBudget)."""
        return Premises(self.theorem, WindowBudget(self.budget, n_min, n_max), self.tau_d,
                        self.N_max, self.grid, self.description + "; extra premise: attacks "
                        "only inside the virtual attack windows (k mod (n_min + n_max) >= "
                        "n_min)")

    def broken(self, lost: np.ndarray, switching: SwitchingSignal, tau_s: float,
               tr: Trace) -> str:
        """Why a run is outside the premises ("" if it is inside)."""
        gaps = np.diff(np.concatenate(([0.0], switching.times)))
        if gaps.size and gaps.min() < self.tau_d * (1 - 1e-9):
            return f"dwell {gaps.min():.6g} s < tau_d = {self.tau_d}"
        b = self.budget_for(switching, tau_s)
        if b is not None:
            rep = b.check(DoSSchedule.from_mask(lost, tau_s), lost.size * tau_s, tau_s)
            if not rep.ok:
                return rep.violations[0].message
        if not tr.premise_ok:
            return "the strategy's own premise flag (premise_ok) is false"
        return ""


# ------------------------------------------------------------------------------ runs
def violations(tr: Trace, final_norm: float) -> dict[str, int]:
    """First violating instant per invariant (absent: none). ``final_norm`` = ||x(t_K)||."""
    out: dict[str, int] = {}
    K = tr.n_steps
    sat = np.flatnonzero(tr.saturated[: K + 1])
    if sat.size:
        out["saturation"] = int(sat[0])
    des = np.flatnonzero(tr.delivered[:K] & ~tr.uniform[:K])
    if des.size:
        out["desync"] = int(des[0])
    x0 = inf_norm(tr.x[0])
    # a stop at the numerical floor of the range (underflow) is no growth: the run is judged
    # at the instant it stopped, like a run that ended there
    floor = tr.stop_reason.startswith(FLOOR_STOP)
    if (tr.stop_reason and not floor) or not final_norm <= x0:
        out["growth"] = K
    return out


def max_margin(tr: Trace) -> float:
    """The largest quantizer margin ``||x(t_k) - x^{e*}_k|| / E^e_k`` at ``t_1 .. t_K`` (the
    instants an attack can change; above 1 the quantizer saturates, equ_bound)."""
    K = tr.n_steps
    x, c, E = tr.x[1: K + 1], tr.enc_centre[1: K + 1], tr.enc_range[1: K + 1]
    off = np.max(np.abs(x - c), axis=1)
    # where the range is below the rounding of the state (a range shrinking to the numerical
    # floor), the trace's x - centre is rounding noise: the encoder's own offset decides
    # saturation there (Trace.saturated), and the ratio says nothing
    scale = np.maximum(np.max(np.abs(x), axis=1), np.max(np.abs(c), axis=1))
    resolved = E > 64 * np.finfo(float).eps * np.maximum(scale, 1.0)
    with np.errstate(all="ignore"):
        m = np.where(resolved, off / E, np.nan)
    m = m[~np.isnan(m)]
    return float(m.max()) if m.size else math.nan


def run_growth(tr: Trace, final_norm: float) -> float:
    """``log(||x(t_K)|| / ||x(t_0)||)`` of a run (``inf`` for a run that blew up)."""
    x0 = inf_norm(tr.x[0])
    if not (final_norm > 0 and math.isfinite(final_norm)):
        return math.inf if not final_norm == 0 else -math.inf
    return math.log(final_norm / x0)


@dataclass
class Run:
    method: str
    switching_name: str
    switching: SwitchingSignal
    lost: np.ndarray
    found: dict[str, int]
    final_norm: float


def _simulate(setting: AttackSetting, lost: np.ndarray) -> tuple[Trace, float]:
    """The reference run of a mask over ``lost.size`` periods, and ``||x(t_K)||``."""
    tr = setting.replay(lost)
    final = inf_norm(tr.x[-1]) if not tr.stop_reason else inf_norm(tr.x[tr.n_steps])
    return tr, float(final)


def _cycle(premises: Premises, tau_s: float) -> tuple[int, int]:
    from ..attackers import budget_cycle  # the scripted periodic attacker's rule

    period, duration, _ = budget_cycle(premises.budget, tau_s)
    return max(period, 1), max(duration, 1)


def structured_masks(premises: Premises, budget: Budget | None, sw: SwitchingSignal,
                     tau_s: float, K: int, phases: int) -> list[tuple[str, np.ndarray]]:
    out: list[tuple[str, np.ndarray]] = []
    out.append(("greedy", automaton_mask(budget, tau_s, K, lambda k, j: True)))
    period, duration = _cycle(premises, tau_s)
    step = max(1, period // max(phases * 4, 1))
    for ph in range(0, period, step):
        out.append((f"periodic(period={period}, duration={duration}, phase={ph})",
                    automaton_mask(budget, tau_s, K,
                                    lambda k, j, ph=ph: (k - ph) % period < duration)))
    ks = [sample_index(t, tau_s) for t in sw.times.tolist()]
    for lead in range(5):
        starts = {max(k - lead, 0) for k in ks}

        def want(k: int, jamming: bool, starts: set[int] = starts) -> bool:
            return k in starts or jamming
        out.append((f"around-switches(lead={lead})", automaton_mask(budget, tau_s, K, want)))
    return out


def random_masks(budget: Budget | None, tau_s: float, K: int, n: int,
                 seed: int) -> list[tuple[str, np.ndarray]]:
    out = []
    for i in range(n):
        rng = np.random.default_rng([seed, 7, i])
        p_start, p_cont = float(rng.uniform(0.02, 0.4)), float(rng.uniform(0.5, 1.0))
        draws = rng.random(K)
        out.append((f"random(seed={seed}, i={i}, p_start={p_start:.2f}, "
                    f"p_continue={p_cont:.2f})",
                    automaton_mask(budget, tau_s, K, lambda k, j, d=draws, a=p_start,
                                    b=p_cont: d[k] < (b if j else a))))
    return out


def switching_signals(system: SwitchedSystem, strategy: str, tau_d: float, t_end: float,
                      phases: int, randoms: int, seed: int) -> list[tuple[str, SwitchingSignal]]:
    """Signals with dwell ``tau_d``: periodic at several phases and random ones (on the grid
    for S1-cor and S4)."""
    tau, m = system.tau_s, system.n_modes
    grid = strategies.settings_name(strategy) in GRID_STRATEGIES
    out: list[tuple[str, SwitchingSignal]] = []
    for i in range(phases):
        # the first switch after at least tau_d, then every tau_d; on the grid, or at offsets
        # inside a period
        if grid:
            ph = math.ceil(tau_d / tau - 1e-9) * tau + i * tau
        else:
            ph = tau_d + (0.3 + 0.61 * i) * tau
        out.append((f"periodic(dwell={tau_d}, phase={ph:.4g})",
                    periodic_switching(tau_d, t_end, n_modes=m, phase=ph)))
    for i in range(randoms):
        rng = np.random.default_rng([seed, 3, i])
        if grid:
            sig = corollary1_switching(tau_d, t_end, tau, n_modes=m, rng=rng)
        else:
            sig = random_switching(tau_d, t_end, rng, n_modes=m)
        out.append((f"random(dwell>={tau_d}, seed={seed}, i={i})", sig))
    return out


# ------------------------------------------------------------------------------ the search
@dataclass
class FalsifyResult:
    system: str
    strategy: str
    theorem: str
    constants: str
    params: dict[str, Any]
    conditions_hold: bool
    conditions: dict[str, Any]
    premises: str
    searched: dict[str, int]
    rejected: int
    runs: int
    violations: dict[str, int]
    counterexample: dict[str, Any] | None
    seconds: float
    notes: list[str] = field(default_factory=list)
    #: printed decay pairs the strategy's laws use that are not valid bounds (constants=paper)
    invalid_constants: list[str] = field(default_factory=list)
    #: how close the search came: the largest margin and growth any run inside the premises
    #: reached, and the run (``{"margin": {"value", "method", "switching", "replay"?}, ...}``)
    closest: dict[str, Any] = field(default_factory=dict)

    @property
    def verdict(self) -> str:
        if self.counterexample is None:
            return "no violation found"
        kind = self.counterexample["invariant"]
        if not self.conditions_hold:
            return f"violation ({kind}), but the theorem's conditions fail here"
        if self.invalid_constants:
            return (f"violation ({kind}) explained: the printed constants "
                    f"{', '.join(self.invalid_constants)} are not valid bounds")
        return f"counterexample ({kind})"

    def as_dict(self) -> dict[str, Any]:
        return {
            "system": self.system, "strategy": self.strategy, "theorem": self.theorem,
            "constants": self.constants, "params": self.params,
            "conditions_hold": self.conditions_hold, "verdict": self.verdict,
            "premises": self.premises, "searched": self.searched, "runs": self.runs,
            "rejected_outside_premises": self.rejected, "runs_violating": self.violations,
            "counterexample": self.counterexample, "seconds": self.seconds,
            "notes": self.notes, "invalid_constants": self.invalid_constants,
            "closest": self.closest,
            "conditions": self.conditions,
        }


def premises_of(system: SwitchedSystem, strategy: str, params: dict[str, Any]) -> Premises:
    theorem = theorem_of(strategy)
    st = paper.SETTINGS.get((system.name, strategies.settings_name(strategy)), {})
    if theorem in ("thm_time", "thm1_ET") or (theorem == "thm1_zero" and "n_min" in st and
                                              "tau_D" not in st and params.get("n_min")):
        budget = make_budget(n_min=params["n_min"], n_max=params["n_max"])
        desc = (f"intermittent DoS (ass_attacknum): sleeps >= n_min = {params['n_min']}, "
                f"attacks <= n_max = {params['n_max']} periods")
    else:
        n0 = params.get("n0", paper.N0_DEFAULT)
        kappa = params.get("kappa", paper.KAPPA_DEFAULT)
        budget = make_budget(tau_D=params["tau_D"], T=params["T"], n0=n0, kappa=kappa,
                             max_length=params.get("n_max") if theorem == "thm1_ori" else None)
        desc = (f"DoSF/DoSD (tau_D = {params['tau_D']}, T = {params['T']}, n0 = {n0}, "
                f"kappa = {kappa}, every window)"
                + (f" and DoS length <= n_max = {params['n_max']} periods"
                   if theorem == "thm1_ori" else ""))
    N_max = int(params["N_max"]) if theorem in ASYNC_THEOREMS and params.get("N_max") else None
    grid = strategies.settings_name(strategy) in GRID_STRATEGIES
    desc += f"; dwell >= tau_d = {params['tau_d']} s"
    if grid:
        desc += ", switches at sampling instants"
    if N_max is not None:
        desc += f"; asynchronous interval < N_max tau_s = {N_max} periods"
    return Premises(theorem, budget, float(params["tau_d"]), N_max, grid, desc)


def falsify(system: Any, strategy: str, constants: str = "computed", effort: str = "quick",
            t_end: float | None = None, seed: int = 0, out: str | Path | None = None,
            options: dict[str, Any] | None = None, progress: bool | None = False,
            extra_premise: str | None = None, **params: Any) -> FalsifyResult:
    """Search for a violation inside the premises (module docstring); ``params``: ``N``,
    ``tau_d``, ``tau_D``, ``T``, ``kappa``, ``n0``, ``N_max``, ``n_max``, ``n_min`` (unset:
    the paper's settings, as ``check`` fills them). ``out``: where a counterexample goes.
    ``extra_premise="aligned"`` (Theorem thm_time only) adds the premise under which its
    guarantee holds: attacks only inside the virtual attack windows (:class:`WindowBudget`)."""
    if effort not in EFFORTS:
        raise OptionError(f"effort must be one of {sorted(EFFORTS)}, got {effort!r}")
    if constants not in ("computed", "paper") and not str(constants).endswith(".json"):
        raise OptionError(f"constants must be 'computed', 'paper' or a .json constants file "
                          f"(swq-gym design --out), got {constants!r}")
    t0 = time.perf_counter()
    sysm = resolve(system)
    res = check(sysm, strategy, constants=constants, **params)
    p = dict(res.params)
    for k in ("n0", "kappa"):
        if k in params and params[k] is not None:
            p[k] = params[k]
    prem = premises_of(sysm, strategy, p)
    if extra_premise is not None:
        if extra_premise not in EXTRA_PREMISES:
            raise OptionError(f"extra_premise must be one of {sorted(EXTRA_PREMISES)}, got "
                              f"{extra_premise!r}")
        if EXTRA_PREMISES[extra_premise] != res.theorem:
            raise OptionError(f"extra premise {extra_premise!r} repairs "
                              f"{EXTRA_PREMISES[extra_premise]}, not {res.theorem}")
        prem = prem.with_windows(int(p["n_min"]), int(p["n_max"]))
    eff = EFFORTS[effort]
    tau = sysm.tau_s
    t_end = float(t_end if t_end is not None else paper.T_END_DEFAULT.get(sysm.name, 20.0))
    K = int(math.floor(t_end / tau + 1e-9))
    opts = paper.strategy_options(strategy, p)
    if "constants" in strategies.spec(strategy).options:  # the laws read the same constants
        opts["constants"] = constants
    opts.update(options or {})
    signals = switching_signals(sysm, strategy, prem.tau_d, t_end, eff["phases"],
                                eff["random_signals"], seed)
    searched: dict[str, int] = {}
    counts = {k: 0 for k in INVARIANTS}
    floor_stops = 0
    rejected, runs = 0, 0
    first: Run | None = None
    closest: dict[str, tuple[float, Run] | None] = {"margin": None, "growth": None}
    from .._io import progress_bar

    for si, (sname, sw) in enumerate(progress_bar(signals, progress=progress,
                                                  desc=f"falsify {strategy} on {sysm.name}",
                                                  unit="signal")):
        setting = AttackSetting.make(sysm, strategy, int(p["N"]), sw, None, options=opts)
        budget = prem.budget_for(sw, tau)
        cands = structured_masks(prem, budget, sw, tau, K, eff["phases"])
        cands += random_masks(budget, tau, K, eff["random_masks"], seed + si)
        srch = AttackSetting.make(sysm, strategy, int(p["N"]), sw, budget, options=opts)
        if si < eff["search_signals"]:
            for obj in ("margin", "growth"):
                pol = SearchPolicy(eff["search_horizon"], obj)
                cands.append((f"search(objective={obj}, horizon={pol.horizon})",
                              search_episode(srch, K, pol)))
        # the yardstick with each objective, seeded with every schedule above
        yeff = Effort(**eff["yardstick"], seed=seed + si)
        seeds = dict(cands)
        for obj in YARDSTICK_OBJECTIVES:
            y = strongest(srch, K, seeds=seeds, effort=yeff, objective=obj, builtin=False)
            cands.append((f"yardstick(objective={obj})", y.jam))
        for method, lost in cands:
            kind = method.split("(")[0]
            searched[kind] = searched.get(kind, 0) + 1
            tr, final = _simulate(setting, lost)
            why = prem.broken(lost, sw, tau, tr)
            if why:
                rejected += 1
                continue
            runs += 1
            floor_stops += bool(tr.stop_reason.startswith(FLOOR_STOP))
            found = violations(tr, final)
            for k in found:
                counts[k] += 1
            if found and first is None:
                first = Run(method, sname, sw, lost, found, final)
            for what, v in (("margin", max_margin(tr)), ("growth", run_growth(tr, final))):
                cur = closest[what]
                if not math.isnan(v) and (cur is None or v > cur[0]):
                    closest[what] = (v, Run(method, sname, sw, lost, found, final))
    cex = None
    if first is not None:
        cex = _minimise(first, sysm, strategy, int(p["N"]), opts, prem, tau)
        if out is not None:
            cex["files"] = _write(Path(out), cex, sysm, strategy, int(p["N"]), opts, res,
                                  constants)
    approach: dict[str, Any] = {}
    for what, got in closest.items():
        if got is None:
            continue
        v, run = got[0], got[1]
        approach[what] = {"value": v, "method": run.method, "switching": run.switching_name,
                          "jams": int(run.lost.sum()), "periods": int(run.lost.size)}
        if out is not None:
            d = Path(out) / f"closest-{what}"
            approach[what]["replay"] = f"swq-gym falsify --replay {d / 'schedule.json'}"
            setting = AttackSetting.make(sysm, strategy, int(p["N"]), run.switching, None,
                                         options=opts)
            write_schedule(d, setting, run.lost, {"closest": what, "value": v,
                                                  "method": run.method, "constants": constants,
                                                  "theorem": res.theorem})
    invalid = invalid_printed(sysm, strategy) if constants == "paper" else []
    notes = []
    if invalid:
        notes.append("the printed pairs " + ", ".join(invalid) + " fail ||M^k|| <= c r^k for "
                     "some k (docs/reproduction.md): the lemmas behind the update laws assume "
                     "valid bounds, so a violation with them is no counterexample to the "
                     "theorem")
    if floor_stops:
        notes.append(f"{floor_stops} of {runs} runs stopped early at the numerical floor of the "
                     "quantizer range (underflow below the smallest double): the range shrank "
                     "faster than floating point can follow; growth was judged at the stop, "
                     "saturation and desync up to it")
    if not res.passed:
        notes.append(f"the conditions of {res.theorem} fail ({', '.join(res.failed)}): the "
                     "theorem promises nothing for this setting; the search ran for "
                     "information")
    return FalsifyResult(sysm.name, strategy, res.theorem, constants,
                         {k: v for k, v in p.items()}, res.passed, res.as_dict(),
                         prem.description, searched, rejected, runs, counts, cex,
                         time.perf_counter() - t0, notes, invalid, approach)


#: The decay-bound families each strategy's update laws use (bounds.FAMILIES).
LAW_FAMILIES = {"S2": ("rho_lambda", "xi_eta"), "S3": ("rho_hat_lambda_hat", "xi_hat_eta_hat"),
                "S4-TT": ("rho_hat_lambda_hat", "xi_hat_eta_hat"),
                "S4-ET": ("rho_hat_lambda_hat", "xi_hat_eta_hat")}


def invalid_printed(system: SwitchedSystem, strategy: str) -> list[str]:
    """The printed (rho, lambda)-type pairs used by the strategy's laws that are not valid."""
    fams = LAW_FAMILIES.get(strategy, ())
    if not fams:
        return []
    from ..bounds import system_bounds

    try:
        sb = system_bounds(system, constants="paper")
    except Exception:  # a custom system without printed constants
        return []
    return [f"({e.c_name}, {e.r_name})" for e in sb.failing() if e.family in fams]


def _minimise(run: Run, system: SwitchedSystem, strategy: str, N: int, opts: dict[str, Any],
              prem: Premises, tau: float) -> dict[str, Any]:
    """Cut at the first violating instant, then drop jams (latest first) while the same
    invariant still breaks inside the premises."""
    kind = min(run.found, key=lambda k: run.found[k])  # the earliest violation
    k_at = run.found[kind]
    setting = AttackSetting.make(system, strategy, N, run.switching, None, options=opts)
    K = run.lost.size if kind == "growth" else max(k_at, 1)
    lost = run.lost[:K].copy()

    def still(mask: np.ndarray) -> bool:
        tr, final = _simulate(setting, mask)
        if prem.broken(mask, run.switching, tau, tr):
            return False
        return kind in violations(tr, final)

    if not still(lost):  # the cut changed nothing for saturation/desync; keep the full run
        lost = run.lost.copy()
    for k in np.flatnonzero(lost)[::-1].tolist():
        trial = lost.copy()
        trial[k] = False
        if still(trial):
            lost = trial
    tr, final = _simulate(setting, lost)
    found = violations(tr, final)
    k_v = found[kind]
    detail: dict[str, Any] = {"invariant": kind, "instant": k_v, "t": k_v * tau,
                              "method": run.method, "switching": run.switching_name,
                              "periods": int(lost.size), "jams": int(lost.sum()),
                              "final_norm": final, "initial_norm": inf_norm(tr.x[0])}
    if kind == "saturation":
        x, c, E = tr.x[k_v], tr.enc_centre[k_v], tr.enc_range[k_v]
        detail.update({"offset_norm": inf_norm(x - c), "range": float(E),
                       "x": x.tolist(), "centre": c.tolist(), "case": int(tr.case[k_v])})
    elif kind == "desync":
        detail.update({"enc_range": float(tr.enc_range[k_v]),
                       "dec_range": float(tr.dec_range[k_v])})
    detail["_lost"] = lost
    detail["_trace"] = tr
    return detail


def _write(out: Path, cex: dict[str, Any], system: SwitchedSystem, strategy: str, N: int,
           opts: dict[str, Any], res: Any, constants: str) -> dict[str, str]:
    lost, tr = cex.pop("_lost"), cex.pop("_trace")
    sw = tr.switching
    setting = AttackSetting.make(system, strategy, N, sw, None, options=opts,
                                 description=f"falsifier counterexample ({cex['invariant']})")
    meta = {"invariant": cex["invariant"], "instant": cex["instant"], "constants": constants,
            "theorem": res.theorem, "conditions_hold": res.passed}
    files = write_counterexample(out, setting, lost, tr, meta,
                                 title=f"{strategy} on {system.name}: {cex['invariant']} at "
                                       f"t_{cex['instant']}")
    from .._io import atomic_write_text

    atomic_write_text(out / "conditions.json", json.dumps(res.as_dict(), indent=2))
    files["conditions"] = str(out / "conditions.json")
    files["replay"] = f"swq-gym falsify --replay {out / 'schedule.json'}"
    return files


def replay(path: str | Path) -> dict[str, Any]:
    """Re-run a written counterexample (``schedule.json``) on the reference simulator."""
    p = Path(path)
    if not p.is_file():
        raise OptionError(f"no counterexample file {str(p)!r}")
    try:
        d = json.loads(p.read_text())
    except json.JSONDecodeError as e:
        raise OptionError(f"{str(p)!r} is not a JSON file: {e}") from None
    for k in ("system", "strategy", "N", "jam", "switch_times", "switch_modes"):
        if k not in d:
            raise OptionError(f"{str(p)!r} lacks the key {k!r}")
    sysm = resolve(d["system"]) if d["system"] in ("A", "B", "C") else None
    if sysm is None:
        raise OptionError(f"replay knows the preset systems A, B, C; got {d['system']!r}")
    sw = SwitchingSignal(int(d.get("initial_mode", 0)), np.asarray(d["switch_times"], float),
                         np.asarray(d["switch_modes"], dtype=np.int64))
    lost = np.asarray(d["jam"], dtype=bool)
    setting = AttackSetting.make(sysm, d["strategy"], int(d["N"]), sw, None,
                                 options=dict(d.get("options", {})))
    tr, final = _simulate(setting, lost)
    found = violations(tr, final)
    out = {"file": str(p), "system": d["system"], "strategy": d["strategy"],
           "violations": found, "expected": d.get("invariant"),
           "reproduced": d.get("invariant") in found, "final_norm": final,
           "max_margin": max_margin(tr), "growth": run_growth(tr, final)}
    if "closest" in d:  # a closest approach (no violation): its value is what replays
        got = out["max_margin" if d["closest"] == "margin" else "growth"]
        out["expected"] = f"closest {d['closest']} {d['value']}"
        out["reproduced"] = bool(abs(got - float(d["value"])) <= 1e-9 * max(1.0, abs(got)))
    return out
