"""DoS attackers the defender env faces: a small registry of scripted policies, each wanting
to jam some rows this period (the budget then cuts what it does not allow). Seeded ones draw from
the row's generator (the env's ``np_random``). Trained SB3 models: see
:class:`swq_gym.envs.defender.ModelAttacker`."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.random import PCG64

from ..attackers import ALIASES, SCRIPTED, Periodic, Random, SwitchAware

if TYPE_CHECKING:
    from .rows import DefenderRows


def uniform_draws(rngs: list[np.random.Generator]) -> np.ndarray:
    """``[g.random() for g in rngs]`` as an array: the same values, and every generator left in
    the same state. PCG64 generators (what ``reset(seed)`` makes) go through their raw 64-bit
    outputs, since PCG64's ``random()`` is ``(next_uint64 >> 11) * 2**-53`` (numpy's
    ``pcg64_next_double``): one call per generator either way, but ``random_raw`` costs about
    half of ``random()`` (tests/test_batched_defender.py checks values and states)."""
    bgs = [g.bit_generator for g in rngs]
    if set(map(type, bgs)) <= {PCG64}:
        raw = np.fromiter([b.random_raw() for b in bgs], dtype=np.uint64, count=len(bgs))
        return (raw >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)
    return np.array([g.random() for g in rngs], dtype=np.float64)


class Opponent(Protocol):
    """A DoS attacker facing the defender: which rows it wants to jam this period.

    An opponent with the class attribute ``batchable = True`` reads only fields that both the
    rows engine (:class:`~swq_gym.envs.rows.DefenderRows`: per-row lists) and the batched engine
    (:class:`~swq_gym.envs.batched_defender.BatchedDefenderRows`: (B,) arrays) have: ``B``,
    ``k``, ``plant``, ``demand``, ``ctrl``, ``last_switch_t``, ``delivered``, ``jamming``,
    ``rngs``, ``tau_s``, ``cfg``, ``opts``, ``allowed_jam()``, ``switch_allowed()``; the
    defender vector env then runs it on the batched engine. Others run on the rows engine.
    """

    def act(self, core: DefenderRows, rows: np.ndarray) -> np.ndarray: ...


class NoAttack:
    """``none`` (:class:`swq_gym.attackers.NoJam`): never jams."""

    batchable = True
    rule = SCRIPTED["none"]

    def act(self, core: DefenderRows, rows: np.ndarray) -> np.ndarray:
        return np.zeros(core.B, dtype=bool)


class GreedyAttack:
    """``max-duration-first`` (alias ``greedy``; :class:`swq_gym.attackers.JamAlways`): jams
    whenever the budget allows (the most aggressive attacker within the budget)."""

    batchable = True
    rule = SCRIPTED["max-duration-first"]

    def act(self, core: DefenderRows, rows: np.ndarray) -> np.ndarray:
        return core.allowed_jam().copy()


class PeriodicAttack:
    """``periodic`` (:class:`swq_gym.attackers.Periodic`; ``period``, ``duration``,
    ``offset`` in periods, by default the cycle of the env's budget): wants to jam periods
    ``k >= offset`` with ``(k - offset) mod period < duration``; the budget cuts what it does
    not allow."""

    batchable = True

    def __init__(self, **params: Any) -> None:
        self.rule = Periodic.make(**params)
        self._cycle: tuple[Any, tuple[int, int, int]] | None = None

    def cycle(self, cfg: Any) -> tuple[int, int, int]:
        """``(period, duration, offset)`` against the env's budget (``cfg.budget``)."""
        if self._cycle is None or self._cycle[0] is not cfg:
            self._cycle = (cfg, self.rule.cycle(cfg.budget, cfg.tau_s))
        return self._cycle[1]

    def act(self, core: DefenderRows, rows: np.ndarray) -> np.ndarray:
        return self.rule.wants(core.k, self.cycle(core.cfg))


class RandomAttack:
    """``random`` (:class:`swq_gym.attackers.Random`; ``p_start``, ``p_continue``): wants to
    start an attack with probability ``p_start`` and to go on with ``p_continue`` each period,
    drawn from the row's generator (the env's ``np_random``); the budget cuts what it does not
    allow."""

    batchable = True

    def __init__(self, **params: Any) -> None:
        self.rule = Random.make(**params)

    def act(self, core: DefenderRows, rows: np.ndarray) -> np.ndarray:
        want = np.zeros(core.B, dtype=bool)
        r = np.asarray(rows, dtype=np.int64)
        rngs = core.rngs
        # one draw per row, from the row's own generator (so each generator stays where the
        # scalar env leaves it): the call per row is most of this opponent's cost
        draws = uniform_draws([rngs[i] for i in r.tolist()])  # type: ignore[misc]
        want[r] = self.rule.wants(draws, np.asarray(core.jamming, dtype=bool)[r])
        return want


class SwitchAwareAttack:
    """``switch-aware`` (:class:`swq_gym.attackers.SwitchAware`; ``lead``), read from the
    core: jam while the controller mode differs from the plant's (asynchrony), and in the
    ``lead`` periods before the earliest next switch (the last switch plus the dwell time
    ``tau_d``)."""

    batchable = True

    def __init__(self, **params: Any) -> None:
        self.rule = SwitchAware.make(**params)

    def act(self, core: DefenderRows, rows: np.ndarray) -> np.ndarray:
        want = np.zeros(core.B, dtype=bool)
        tau = core.tau_s
        r = np.asarray(rows, dtype=np.int64)
        asynchronous = np.asarray(core.ctrl)[r] != np.asarray(core.plant)[r]
        since = np.asarray(core.k)[r] * tau - np.asarray(core.last_switch_t, dtype=float)[r]
        want[r] = self.rule.wants(asynchronous, since, core.cfg.tau_d, tau)
        return want


class SearchAttack:
    """The omniscient receding-horizon search (:class:`swq_gym.adversary.search.SearchPolicy`)
    against the defender: at each instant where the budget allows a jam it clones the row's
    closed loop (state, ranges, centres, budget) and searches every admissible mask over the
    next ``horizon`` periods (``beam``: prefixes kept a period), assuming the plant holds its
    current mode (the defender's future switches are unknown to it), and jams if the best mask
    that jams now beats the best that does not. Runs the reference loop per row (about
    ``2**horizon`` loop steps per decision at most): keep ``horizon`` small."""

    def __init__(self, horizon: int | None = None, objective: str = "growth",
                 beam: int | None = None) -> None:
        from ..adversary.search import RECEDING_HORIZON, SearchPolicy

        self.policy = SearchPolicy(RECEDING_HORIZON if horizon is None else horizon, objective,
                                   beam)

    def act(self, core: DefenderRows, rows: np.ndarray) -> np.ndarray:
        from ..adversary.rollout import clone_loop, periods_of
        from ..adversary.search import Shadow
        from ..engines import ReferenceRows
        from ..timing import SwitchingSignal

        want = np.zeros(core.B, dtype=bool)
        allowed = core.allowed_jam()
        H = self.policy.horizon
        for i in np.asarray(rows).tolist():
            loop = core.loops[i]
            if not allowed[i] or loop is None or loop.stop_reason:
                continue
            sh = Shadow(ReferenceRows.from_loops([clone_loop(loop)]), core.budget, core.tau_s)
            sh.state = {k: v[i:i + 1].copy() for k, v in core.bstate.items()}
            sh.jamming = core.jamming[i:i + 1].copy()
            sh.k = loop.k
            hold = SwitchingSignal(int(core.plant[i]), np.empty(0), np.empty(0, dtype=np.int64))
            want[i] = bool(self.policy.act(sh, periods_of(hold, core.tau_s, loop.k, H)))
        return want


#: Scripted attacker policies for the defender env, by name (kwargs go to the constructor): every
#: name of :data:`swq_gym.attackers.ATTACKER_NAMES` and the alias ``greedy``; the scripted ones
#: are the rules (and defaults) of :data:`swq_gym.attackers.SCRIPTED`.
SCRIPTED_ATTACKERS: dict[str, Callable[..., Any]] = {
    "none": NoAttack, "periodic": PeriodicAttack, "random": RandomAttack,
    "switch-aware": SwitchAwareAttack, "max-duration-first": GreedyAttack, "search": SearchAttack,
    **{alias: GreedyAttack for alias, name in ALIASES.items() if name == "max-duration-first"},
}
