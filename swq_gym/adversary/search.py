"""The search attacker: at every sampling instant it searches the next ``H`` periods exactly (or
by a beam) from the current state and jams the first period if the best mask does.

What it knows (it is **omniscient**): the plant state ``x(t_k)``, both quantizer ranges and
centres and every other part of the encoder's and decoder's state (it clones the closed loop),
the budget's state, and the switching signal over its look-ahead (the scenario's; in an env,
the part of the episode's plan already drawn, the plant holding its mode beyond). It never
breaks the budget: it searches only admissible masks.

:class:`Shadow` keeps one closed loop in step with an episode run elsewhere (an env on any
core): it replays the jams the env applied, period by period, on the reference engine (bit
for bit the reference :class:`~swq_gym.loop.ClosedLoop`; the fused env core equals it to
rounding), so the searches start from the env's state.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import OptionError
from ..timing import Budget, SwitchingSignal
from .exhaustive import check_objective, exhaustive
from .rollout import Period, Rows, fresh_rows, periods_of

#: The receding search's look-ahead (periods), one default for every user of it: the defender
#: env's and the duel's ``search`` opponent, ``agents``' ``plan="receding"``/``"portfolio"``.
RECEDING_HORIZON = 6


class Shadow:
    """One closed loop, its budget state and its period counter, stepped with given jams."""

    def __init__(self, row: Rows, budget: Budget | None, tau_s: float) -> None:
        self.row, self.budget, self.tau_s = row, budget, tau_s
        self.state = budget.init_state(1) if budget is not None else {}
        self.jamming = np.zeros(1, dtype=bool)
        self.k = 0

    def allowed(self) -> bool:
        """Whether the budget lets the attacker jam the next period."""
        if self.budget is None:
            return True
        return bool(self.budget.allowed_with(self.state, self.jamming, self.tau_s)[0])

    def step(self, jam: bool, period: Period) -> None:
        if period.k != self.k:
            raise RuntimeError(f"shadow at period {self.k} asked to step period {period.k}")
        j = np.array([bool(jam)])
        if self.budget is not None:
            self.budget.advance_with(self.state, j, self.jamming, self.tau_s)
        self.row.step_period(j, period)
        self.jamming = j
        self.k += 1


class SearchPolicy:
    """Receding-horizon search: :meth:`act` returns the first period of the best admissible
    mask over the next ``horizon`` periods (``objective`` of
    :data:`~swq_gym.adversary.exhaustive.OBJECTIVES`; ``beam``: prefixes kept a level).

    It jams now only if the best mask that jams now beats the best one that does not by more
    than ``tol`` (in the objective's units); where the objective ties within ``tol`` (a margin
    or desync count the jam does not move), the growth of the two best masks decides, with
    the same ``tol``: an attacker indifferent over its look-ahead keeps its budget for later,
    instead of spending it on differences of rounding size."""

    def __init__(self, horizon: int = RECEDING_HORIZON, objective: str = "growth",
                 beam: int | None = None,
                 max_leaves: int | None = None, tol: float = 1e-3) -> None:
        if isinstance(horizon, bool) or int(horizon) != horizon or horizon < 1:
            raise OptionError(f"search attacker: horizon must be a positive integer, got "
                              f"{horizon!r}")
        self.horizon = int(horizon)
        self.objective = check_objective(objective)
        self.beam = beam
        self.max_leaves = max_leaves
        self.searches = 0
        if not (tol >= 0):
            raise OptionError(f"search attacker: tol must be >= 0, got {tol!r}")
        self.tol = float(tol)

    def act(self, shadow: Shadow, periods: list[Period]) -> int:
        """``periods``: the next ``len(periods) - 1`` periods and one more (periods_of)."""
        if not shadow.allowed() or bool(shadow.row.stopped[0]):
            return 0  # no choice: the budget forbids a jam (or the loop has stopped)
        self.searches += 1
        kw: dict[str, Any] = {} if self.max_leaves is None else {"max_leaves": self.max_leaves}
        res = exhaustive(shadow.row, periods, shadow.budget, shadow.tau_s, self.objective,
                         {k: v.copy() for k, v in shadow.state.items()},
                         bool(shadow.jamming[0]), beam=self.beam, **kw)
        v0, v1 = res.extras["best_by_first_action"]
        if abs(v1 - v0) > self.tol or self.objective == "growth":
            return int(v1 > v0 + self.tol)
        g0, g1 = res.extras["growth_by_first_action"]
        return int(g1 > g0 + self.tol)


def search_episode(setting: Any, periods: int, policy: SearchPolicy,
                   engine: str = "auto") -> np.ndarray:
    """The jam mask the search attacker applies over ``periods`` periods of ``setting`` (an
    :class:`~swq_gym.adversary.attack.AttackSetting`): it sees the whole switching signal."""
    sw: SwitchingSignal = setting.switching
    tau = setting.tau_s
    shadow = Shadow(setting.root(engine), setting.budget, tau)
    allp = periods_of(sw, tau, 0, periods + policy.horizon)
    jam = np.zeros(periods, dtype=bool)
    for k in range(periods):
        H = min(policy.horizon, periods - k)
        a = policy.act(shadow, allp[k: k + H + 1])
        jam[k] = bool(a)
        shadow.step(bool(a), allp[k])
        if bool(shadow.row.stopped[0]):
            break
    return jam


def fresh_shadow(system: Any, strategy: str, N: int, budget: Budget | None,
                 initial_mode: int = 0, engine: str = "auto", **kw: Any) -> Shadow:
    """A :class:`Shadow` at ``t_0`` of a fresh loop (``kw``: x0, E0, strategy options); a
    whole episode's Case 8 rebuilds fit its 256-instant ring."""
    from ..systems import resolve

    row = fresh_rows(system, strategy, N, initial_mode, engine=engine, history=256, **kw)
    return Shadow(row, budget, resolve(system).tau_s)
