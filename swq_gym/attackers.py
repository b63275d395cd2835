"""The scripted DoS attackers, each defined once (issue 28, item 4). Not in the paper.

One table, :data:`SCRIPTED`, holds every scripted attacker by name with its one set of default
parameters (the table's objects *are* the defaults: every consumer that is given no parameters
uses them, not a copy). What an attacker wants is a rule of :mod:`swq_gym.rules` (compiled by
numba, so the fused defender kernel inlines the very same function); the budget then cuts what
it does not allow. The consumers only read their inputs from where they live:

* the defender env's opponents (:mod:`swq_gym.envs.opponents`, and the fused defender kernel
  through :func:`swq_gym.envs.fused_defender.opponent_code`), from the env's rows;
* the SB3-style baselines of :mod:`agents` (``agents.make_attacker``), from the attacker env's
  observation and the bound env's budget;
* the sweeps (:mod:`swq_gym.experiments.sweep`), from the closed loop and the switching signal.

=======================  ==========================================================  ===========
name                     wants to jam period ``k``                                   defaults
=======================  ==========================================================  ===========
``none``                 never                                                        -
``periodic``             ``k >= offset`` and ``(k - offset) mod period < duration``   the budget's
                         (:func:`budget_cycle`: the attack at the budget's limit)     cycle
``random``               with probability ``p_continue`` while jamming, else          0.1, 0.8
                         ``p_start`` (one uniform draw per period)
``switch-aware``         while the controller's mode differs from the plant's, and    lead 2
                         in the ``lead`` periods before the earliest next switch
``max-duration-first``   always (so it jams whenever the budget allows)               -
=======================  ==========================================================  ===========

``search`` (the omniscient search attacker, :mod:`swq_gym.adversary.search`) is the sixth
name (:data:`ATTACKER_NAMES`); it is not scripted and is defined by the adversary layer.
``greedy`` is an older name of ``max-duration-first`` (:data:`ALIASES`), kept for the defender
env and the game.

The random attacker's defaults are the defender env's (p_start 0.1, p_continue 0.8): the
fidelity archive's defender entries and docs/defender.md were recorded with them; ``agents``
and the sweep used 0.15 / 0.85 before (the same name was two attackers).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, ClassVar, TypeVar

import numpy as np

from .errors import OptionError
from .rules import periodic_wants_rows, random_wants_rows, switch_aware_wants_rows
from .timing import CombinedBudget, FrequencyDurationBudget, IntermittentBudget, MaxLengthBudget


def budget_cycle(budget: Any, tau_s: float) -> tuple[int, int, int]:
    """``(period, duration, offset)`` in sampling periods of the attack "at the budget's limit".

    * DoSF/DoSD (``tau_D``, ``T``): one attack every ``tau_D`` seconds lasting ``tau_D / T``
      seconds (the budget's average rates: ``1/tau_D`` starts and a ``1/T`` share of the time).
    * intermittent (``n_min``, ``n_max``): ``n_max`` jammed periods then ``n_min`` sleeping
      ones, starting after the initial sleep of ``n_min`` periods.
    * maximum length ``n_max`` alone: ``n_max`` on, ``n_max`` off; with DoSF/DoSD it caps the
      duration.
    * no budget: 20 periods, 10 jammed.
    """
    parts = budget.parts if isinstance(budget, CombinedBudget) else (budget,)
    period, duration, offset = 0, 0, 0
    cap = math.inf
    for b in parts:
        if isinstance(b, FrequencyDurationBudget):
            period = max(period, max(1, round(b.tau_D / tau_s)))
            duration = max(duration, max(1, math.floor(b.tau_D / b.T / tau_s + 1e-9)))
        elif isinstance(b, IntermittentBudget):
            period = max(period, b.n_max + b.n_min)
            duration = max(duration, b.n_max)
            cap = min(cap, b.n_max)
            offset = b.n_min if b.initial_sleep else 0
        elif isinstance(b, MaxLengthBudget):
            cap = min(cap, b.n_max)
    if period == 0:
        if cap < math.inf:
            return 2 * int(cap), int(cap), 0
        return 20, 10, 0
    duration = int(min(duration, cap, period))
    return period, duration, offset


def _check_int(who: str, name: str, v: Any, low: int) -> None:
    if v is not None and (isinstance(v, bool) or not isinstance(v, (int, np.integer, float))
                          or int(v) != v or v < low):
        raise OptionError(f"{who} attacker: {name} must be an integer >= {low}, got {v!r}")


R = TypeVar("R", bound="_Rule")


class _Rule:
    """What every scripted attacker has: its ``name`` in :data:`SCRIPTED`."""

    name: ClassVar[str]

    @classmethod
    def make(cls: type[R], **params: Any) -> R:
        """This attacker with ``params`` over its defaults (:func:`scripted`)."""
        rule = scripted(cls.name, **params)
        assert isinstance(rule, cls)
        return rule


@dataclass(frozen=True)
class NoJam(_Rule):
    """``none``: never wants to jam (the attack-free reference)."""

    name = "none"


@dataclass(frozen=True)
class JamAlways(_Rule):
    """``max-duration-first``: always wants to jam, so it jams whenever the budget allows:
    every attack lasts as long as the budget lets it and a new one starts as soon as a token
    is back (greedy; the strongest attack in duration)."""

    name = "max-duration-first"


@dataclass(frozen=True)
class Periodic(_Rule):
    """``periodic``: wants to jam periods ``k >= offset`` with ``(k - offset) mod period <
    duration`` (:func:`swq_gym.rules.periodic_wants`). Each of ``period``, ``duration``,
    ``offset`` (in sampling periods) left None comes from the budget's cycle
    (:func:`budget_cycle`: the attack at the budget's limit)."""

    name = "periodic"
    period: int | None = None
    duration: int | None = None
    offset: int | None = None

    def __post_init__(self) -> None:
        _check_int("periodic", "period", self.period, 1)
        _check_int("periodic", "duration", self.duration, 1)
        _check_int("periodic", "offset", self.offset, 0)

    def cycle(self, budget: Any, tau_s: float) -> tuple[int, int, int]:
        """``(period, duration, offset)`` against ``budget`` (given ones win over its cycle)."""
        p, d, o = budget_cycle(budget, tau_s)
        period = int(self.period) if self.period is not None else p
        duration = int(self.duration) if self.duration is not None else d
        offset = int(self.offset) if self.offset is not None else o
        if not 0 < duration <= period:
            raise OptionError(f"periodic attacker needs 0 < duration <= period, got "
                              f"period={period}, duration={duration}")
        return period, duration, offset

    @staticmethod
    def wants(k: Any, cycle: tuple[Any, Any, Any]) -> np.ndarray:
        """The wish at periods ``k`` (int arrays or scalars, as the cycle's entries)."""
        period, duration, offset = cycle
        return periodic_wants_rows(np.asarray(k, dtype=np.int64), offset, period, duration)  # type: ignore[no-any-return]


@dataclass(frozen=True)
class Random(_Rule):
    """``random``: with the period's uniform draw ``u``, wants to go on jamming with
    probability ``p_continue`` and to start with ``p_start`` (:func:`swq_gym.rules.random_wants`;
    ``jamming``: whether the previous period was jammed). One draw per period, whether or not
    the budget allows a jam."""

    name = "random"
    p_start: float = 0.1
    p_continue: float = 0.8

    def __post_init__(self) -> None:
        for nm in ("p_start", "p_continue"):
            v = getattr(self, nm)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) \
                    or not 0.0 <= v <= 1.0:
                raise OptionError(f"random attacker: {nm} must be in [0, 1], got {v!r}")

    def wants(self, u: Any, jamming: Any) -> np.ndarray:
        return random_wants_rows(np.asarray(u, dtype=np.float64),  # type: ignore[no-any-return]
                                 np.asarray(jamming, dtype=bool), float(self.p_start),
                                 float(self.p_continue))


@dataclass(frozen=True)
class SwitchAware(_Rule):
    """``switch-aware``: the worst case the theorems fear, keeping plant and controller modes
    apart: wants to jam while the controller's mode differs from the plant's (asynchrony), and
    in the ``lead`` periods before the earliest next switch (the last switch plus the dwell time
    ``tau_d``; :func:`swq_gym.rules.switch_aware_wants`)."""

    name = "switch-aware"
    lead: int = 2

    def __post_init__(self) -> None:
        _check_int("switch-aware", "lead", self.lead, 0)

    def wants(self, asynchronous: Any, since: Any, tau_d: Any, tau_s: float) -> np.ndarray:
        """``since``: ``t_k`` minus the last switch instant (seconds)."""
        return switch_aware_wants_rows(np.asarray(asynchronous, dtype=bool),  # type: ignore[no-any-return]
                                       np.asarray(since, dtype=np.float64),
                                       np.asarray(tau_d, dtype=np.float64), int(self.lead),
                                       float(tau_s))


ScriptedRule = NoJam | JamAlways | Periodic | Random | SwitchAware

#: Every scripted attacker by name, with its default parameters (these objects are the defaults).
SCRIPTED: dict[str, ScriptedRule] = {
    "none": NoJam(), "periodic": Periodic(), "random": Random(), "switch-aware": SwitchAware(),
    "max-duration-first": JamAlways(),
}
#: Older names of the same attackers.
ALIASES: dict[str, str] = {"greedy": "max-duration-first"}
#: Every attacker name accepted wherever an attacker is (evaluate, sweep, defender env, duel).
ATTACKER_NAMES: tuple[str, ...] = (*SCRIPTED, "search")
#: The scripted attackers the search attacker weighs against its receding search, in order.
SEARCH_CANDIDATES: tuple[str, ...] = tuple(n for n in SCRIPTED if n != "none")


def scripted(name: str, **params: Any) -> ScriptedRule:
    """The scripted attacker ``name`` (or an alias) with ``params`` over its defaults; without
    ``params`` the table's object itself."""
    key = ALIASES.get(name, name)
    if key not in SCRIPTED:
        raise OptionError(f"unknown scripted attacker {name!r}; choose from "
                          f"{sorted([*SCRIPTED, *ALIASES])}")
    rule = SCRIPTED[key]
    if not params:
        return rule
    fields = {f.name for f in dataclasses.fields(rule)}
    bad = sorted(set(params) - fields)
    if bad:
        raise OptionError(f"attacker {name!r} has no parameter {', '.join(map(repr, bad))}; "
                          f"its parameters: {sorted(fields) or 'none'}")
    return dataclasses.replace(rule, **params)
