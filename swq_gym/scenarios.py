"""Seeded scenarios: a switching signal and a DoS schedule from design parameters.

One generator, injected (docs/architecture.md style 4): every stochastic part draws from the
``numpy.random.Generator`` built from the seed; the same seed gives the same scenario.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import OptionError
from .model import SwitchedSystem
from .paper import KAPPA_DEFAULT, N0_DEFAULT
from .timing import (
    MAX_PERIODS,
    Budget,
    CombinedBudget,
    DoSSchedule,
    FrequencyDurationBudget,
    IntermittentBudget,
    MaxLengthBudget,
    SwitchingSignal,
    corollary1_switching,
    periodic_dos,
    periodic_switching,
    random_dos,
    random_switching,
)

SWITCHING_KINDS = ("random", "periodic", "corollary", "none")
DOS_KINDS = ("random", "periodic", "none")


@dataclass(frozen=True)
class Scenario:
    switching: SwitchingSignal
    dos: DoSSchedule
    budget: Budget | None
    description: str


def make_budget(tau_D: float | None = None, T: float | None = None, n0: float = N0_DEFAULT,
                kappa: float = KAPPA_DEFAULT, n_min: int | None = None,
                n_max: int | None = None, max_length: int | None = None) -> Budget | None:
    """The budget named by the given parameters (None if no parameter is given)."""
    parts: list[Budget] = []
    if (tau_D is None) != (T is None):
        raise OptionError("give both tau_D and T (Assumptions DoSF and DoSD), or neither")
    if tau_D is not None and T is not None:
        parts.append(FrequencyDurationBudget(tau_D=tau_D, T=T, n0=n0, kappa=kappa))
    if (n_min is None) != (n_max is None):
        raise OptionError("give both n_min and n_max (intermittent DoS), or neither")
    if n_min is not None and n_max is not None:
        parts.append(IntermittentBudget(n_min=n_min, n_max=n_max))
    if max_length is not None:
        parts.append(MaxLengthBudget(n_max=max_length))
    if not parts:
        return None
    return parts[0] if len(parts) == 1 else CombinedBudget(tuple(parts))


def make_scenario(
    system: SwitchedSystem,
    t_end: float,
    seed: int,
    tau_d: float = 5.9,
    switching: str = "random",
    dos: str = "random",
    budget: Budget | None = None,
    dos_period: float | None = None,
    dos_duration: float | None = None,
) -> Scenario:
    """Seeded switching (dwell ``tau_d``) and DoS (random within ``budget``, or periodic)."""
    if switching not in SWITCHING_KINDS:
        raise OptionError(f"switching must be one of {SWITCHING_KINDS}, got {switching!r}")
    if dos not in DOS_KINDS:
        raise OptionError(f"dos must be one of {DOS_KINDS}, got {dos!r}")
    if not (np.isfinite(t_end) and t_end > 0):
        raise OptionError(f"t_end must be a positive number of seconds, got {t_end}")
    if t_end / system.tau_s > MAX_PERIODS:
        raise OptionError(f"t_end = {t_end:g} s is {t_end / system.tau_s:.3g} periods, beyond the "
                          f"limit of {MAX_PERIODS} periods of a run")
    rng = np.random.default_rng(seed)
    m = system.n_modes
    if switching == "random":
        sw = random_switching(tau_d, t_end, rng, n_modes=m)
    elif switching == "periodic":
        sw = periodic_switching(tau_d, t_end, n_modes=m)
    elif switching == "corollary":
        sw = corollary1_switching(tau_d, t_end, system.tau_s, n_modes=m)
    else:
        sw = SwitchingSignal(0, np.empty(0), np.empty(0, dtype=np.int64))
    tau = system.tau_s
    if dos == "none":
        sched = DoSSchedule()
    elif dos == "periodic":
        if dos_period is None or dos_duration is None:
            raise OptionError("periodic DoS needs dos_period and dos_duration (seconds)")
        sched = periodic_dos(dos_period, dos_duration, t_end)
        if budget is not None:
            budget.validate(sched, t_end, tau)
    else:
        if budget is None:
            raise OptionError("random DoS needs a budget (tau_D and T, or n_min and n_max)")
        mean_gap, mean_len = _means(budget, tau)
        sched = random_dos(budget, t_end, tau, rng, mean_gap=mean_gap, mean_length=mean_len)
    desc = (f"seed {seed}: {switching} switching (dwell {tau_d} s, {sw.n_switches} switches), "
            f"{dos} DoS ({sched.n_attacks} attacks, {sched.total_duration(0, t_end):.3g} s)")
    return Scenario(sw, sched, budget, desc)


def paper_scenario(example: str, strategy: str, seed: int, t_end: float,
                   dos: str = "random") -> tuple[SwitchedSystem, dict[str, Any], Scenario]:
    """``(system, settings, scenario)`` of one of the paper's panels (``swq_gym.paper``): its
    budget; Example B switches periodically (on the sampling grid, tau_d = 20 periods), S1-cor
    by Corollary 1's rule, the others at random instants; DoS drawn at random within the
    budget (``dos="none"``: the same switching signal, no attack)."""
    from . import paper, systems

    system = systems.get(example)
    st = paper.settings(example, strategy)
    budget = make_budget(tau_D=st.get("tau_D"), T=st.get("T"), n_min=st.get("n_min"),
                         n_max=st.get("n_max") if "n_min" in st else None,
                         max_length=st.get("n_max") if "n_min" not in st else None)
    if example == "B":
        switching = "periodic"  # on the sampling grid (tau_d = 2 s = 20 periods)
    elif strategy == "S1-cor":
        switching = "corollary"
    else:
        switching = "random"
    sc = make_scenario(system, t_end, seed, tau_d=st["tau_d"], switching=switching,
                       dos=dos, budget=budget)
    return system, st, sc


def _means(budget: Budget, tau: float) -> tuple[float, float]:
    """Mean gap and length for random DoS: the budget's average rates (tau_D, tau_D/T)."""
    if isinstance(budget, CombinedBudget):
        for b in budget.parts:
            if isinstance(b, FrequencyDurationBudget):
                return _means(b, tau)
        return _means(budget.parts[0], tau)
    if isinstance(budget, FrequencyDurationBudget):
        return 0.5 * budget.tau_D, budget.tau_D / budget.T
    if isinstance(budget, IntermittentBudget):
        return (budget.n_min + 1) * tau, budget.n_max * tau
    if isinstance(budget, MaxLengthBudget):
        return 4 * tau, budget.n_max * tau / 2
    return 4 * tau, 4 * tau


def attacks_around_switches(sw: SwitchingSignal, tau_s: float, rng: np.random.Generator,
                            max_len: int = 18) -> DoSSchedule:
    """One DoS interval around each switch, the case the theorems fear: it starts up to 4
    periods before the switch, lasts at least until just after it and at most ``max_len``
    periods, so the switch falls inside an attack and the asynchrony lasts several periods."""
    starts, lens = [], []
    for ts in sw.times:
        h = ts - rng.uniform(0.0, 4 * tau_s)
        L = min(max(ts - h + rng.uniform(0.1, 5) * tau_s, rng.uniform(0.5, 6) * tau_s),
                max_len * tau_s)
        starts.append(h)
        lens.append(L)
    return DoSSchedule(np.array(starts), np.array(lens))
