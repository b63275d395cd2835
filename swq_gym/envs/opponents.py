"""DoS attackers the defender env faces: a small registry of scripted policies, each wanting
to jam some rows this period (the budget then cuts what it does not allow). Seeded ones draw from
the row's generator (the env's ``np_random``). Trained SB3 models: see
:class:`swq_gym.envs.defender.ModelAttacker`."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from ..errors import OptionError

if TYPE_CHECKING:
    from .core import DefenderCore


class Opponent(Protocol):
    """A DoS attacker facing the defender: which rows it wants to jam this period."""

    def act(self, core: DefenderCore, rows: np.ndarray) -> np.ndarray: ...


class NoAttack:
    """Never jams."""

    def act(self, core: DefenderCore, rows: np.ndarray) -> np.ndarray:
        return np.zeros(core.B, dtype=bool)


class GreedyAttack:
    """Jams whenever the budget allows (the most aggressive attacker within the budget)."""

    def act(self, core: DefenderCore, rows: np.ndarray) -> np.ndarray:
        return core.allowed_jam().copy()


@dataclass(frozen=True)
class PeriodicAttack:
    """Wants to jam periods ``k`` with ``(k - offset) mod period < duration`` (in periods); the
    budget cuts what it does not allow."""

    period: int = 40
    duration: int = 10
    offset: int = 0

    def __post_init__(self) -> None:
        if not (int(self.period) == self.period and int(self.duration) == self.duration and
                0 < self.duration <= self.period):
            raise OptionError(f"periodic attacker needs integers 0 < duration <= period, got "
                              f"period={self.period}, duration={self.duration}")

    def act(self, core: DefenderCore, rows: np.ndarray) -> np.ndarray:
        return ((np.asarray(core.k) - self.offset) % self.period) < self.duration


@dataclass(frozen=True)
class RandomAttack:
    """Wants to start an attack with probability ``p_start`` and to go on with ``p_continue``
    each period, drawn from the row's generator (the env's ``np_random``); the budget cuts what
    it does not allow."""

    p_start: float = 0.1
    p_continue: float = 0.8

    def __post_init__(self) -> None:
        for name in ("p_start", "p_continue"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise OptionError(f"random attacker: {name} must be in [0, 1], got {v}")

    def act(self, core: DefenderCore, rows: np.ndarray) -> np.ndarray:
        want = np.zeros(core.B, dtype=bool)
        for i in rows:
            rng = core.rngs[i]
            assert rng is not None
            p = self.p_continue if core.jamming[i] else self.p_start
            want[i] = rng.random() < p
        return want


#: Scripted attacker policies for the defender env, by name (kwargs go to the constructor).
SCRIPTED_ATTACKERS: dict[str, Callable[..., Any]] = {
    "none": NoAttack, "greedy": GreedyAttack, "periodic": PeriodicAttack, "random": RandomAttack,
}
