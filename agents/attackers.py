"""Scripted DoS attackers for the attacker env (``SwqAttackerEnv``; action 1 = jam period k).

The scripted ones are adapters of the one table :data:`swq_gym.attackers.SCRIPTED` (the rules
and their defaults, shared with the defender env's opponents and the sweeps): they read the
rules' inputs from the observation and the bound env. Every attacker returns 0 where
``action_masks`` forbids a jam, so what it applies always keeps the budget (the env also
enforces it). The cycle of :class:`PeriodicAtLimit` is derived from the bound env's budget by
:func:`~swq_gym.attackers.budget_cycle`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from swq_gym.attackers import SCRIPTED, SEARCH_CANDIDATES, Periodic, Random, budget_cycle
from swq_gym.attackers import SwitchAware as SwitchAware_

from .base import ScriptedPolicy

__all__ = ["MaxDurationFirst", "NoAttack", "PeriodicAtLimit", "RandomWithinBudget",
           "SearchAttacker", "SwitchAware", "budget_cycle", "drawn_switching", "episode_setting"]


class NoAttack(ScriptedPolicy):
    """``none`` (:class:`swq_gym.attackers.NoJam`): never jams (the attack-free reference)."""

    name = "none"
    rule = SCRIPTED["none"]

    def act_row(self, obs: np.ndarray, mask: np.ndarray, st: dict[str, Any]) -> int:
        return 0


class MaxDurationFirst(ScriptedPolicy):
    """``max-duration-first`` (:class:`swq_gym.attackers.JamAlways`): jams whenever the mask
    allows: every attack lasts as long as the budget lets it and a new one starts as soon as a
    token is back (greedy; the strongest attack in duration)."""

    name = "max-duration-first"
    rule = SCRIPTED["max-duration-first"]

    def act_row(self, obs: np.ndarray, mask: np.ndarray, st: dict[str, Any]) -> int:
        return 1


class PeriodicAtLimit(ScriptedPolicy):
    """``periodic`` (:class:`swq_gym.attackers.Periodic`): jams periods ``k >= offset`` with
    ``(k - offset) mod period < duration``; by default the cycle of the bound env's budget
    (:func:`budget_cycle`). Explicit ``period``, ``duration`` and ``offset`` (in sampling
    periods) override it. Counts periods itself (``reset`` restarts)."""

    name = "periodic"

    def __init__(self, **params: Any) -> None:
        super().__init__()
        self.rule = Periodic.make(**params)
        self.period, self.duration, self.offset = self.rule.cycle(None, self.tau_s)

    def bind(self, env: Any) -> PeriodicAtLimit:
        super().bind(env)
        self.period, self.duration, self.offset = self.rule.cycle(self.budget, self.tau_s)
        return self

    def act_row(self, obs: np.ndarray, mask: np.ndarray, st: dict[str, Any]) -> int:
        return int(self.rule.wants(st["k"], (self.period, self.duration, self.offset)))

    def __repr__(self) -> str:
        return f"PeriodicAtLimit(period={self.period}, duration={self.duration}, " \
               f"offset={self.offset})"


class RandomWithinBudget(ScriptedPolicy):
    """``random`` (:class:`swq_gym.attackers.Random`; ``p_start``, ``p_continue``): starts an
    attack with probability ``p_start`` and goes on with ``p_continue`` each period, within the
    mask. Row ``i`` draws one uniform a period (allowed or not) from ``default_rng([seed, i])``
    (``seed`` from :meth:`reset`, else the constructor's), so the same seed gives the same
    attack."""

    name = "random"

    def __init__(self, seed: int | None = None, **params: Any) -> None:
        super().__init__()
        self.rule = Random.make(**params)
        self._seed = seed

    def reset(self, seed: int | None = None) -> None:
        super().reset(self._seed if seed is None else seed)

    def new_row(self, i: int) -> dict[str, Any]:
        seq = [self._seed, i] if self._seed is not None else None
        return {"k": 0, "rng": np.random.default_rng(seq), "jamming": False}

    def act_row(self, obs: np.ndarray, mask: np.ndarray, st: dict[str, Any]) -> int:
        want = bool(self.rule.wants(st["rng"].random(), st["jamming"]))
        a = int(want and bool(mask[1]))
        st["jamming"] = a == 1
        return a


class SwitchAware(ScriptedPolicy):
    """``switch-aware`` (:class:`swq_gym.attackers.SwitchAware`; ``lead``): the worst case the
    theorems fear, keeping plant and controller modes apart.

    Reads from the **full** observation (``obs="full"``, by feature name):

    * ``plant_mode*`` and ``controller_mode*`` one-hots: when they differ (asynchrony: the plant
      switched and the controller has not yet received a packet carrying the new mode), jam, so
      the controller keeps applying the wrong mode's gain (in Example A one cross-mode loop is
      unstable);
    * ``since_switch`` (time since the last switch / ``tau_d``): the dwell time makes the next
      switch impossible before ``tau_d``; jam the ``lead`` periods before that earliest switch
      time (the encoder range grows over the attack, so the switch meets a coarse quantizer);
    * otherwise it does not jam, saving the budget (DoSF/DoSD tokens refill meanwhile).

    It never reads the future switching signal; with random switching (gaps ``tau_d (1 +
    U[0, spread])``) the exact switch instant is unknown, so the reactive rule does most work.
    """

    name = "switch-aware"

    def __init__(self, **params: Any) -> None:
        super().__init__()
        self.rule = SwitchAware_.make(**params)
        self.lead = int(self.rule.lead)
        self._plant: list[int] = []
        self._ctrl: list[int] = []
        self._since = -1

    def bind(self, env: Any) -> SwitchAware:
        super().bind(env)
        plant = [i for i, n in enumerate(self.feature_names) if n.startswith("plant_mode")]
        ctrl = [i for i, n in enumerate(self.feature_names) if n.startswith("controller_mode")]
        if not plant or len(plant) != len(ctrl):
            raise ValueError("the switch-aware attacker needs the full observation (obs='full'): "
                             f"plant and controller modes; got {list(self.feature_names)}")
        self._plant, self._ctrl = plant, ctrl
        self._since = self.index("since_switch")
        return self

    def act_row(self, obs: np.ndarray, mask: np.ndarray, st: dict[str, Any]) -> int:
        if not self._plant:
            raise RuntimeError("call bind(env) before predict (the switch-aware attacker reads "
                               "the observation by feature name)")
        asynchronous = int(np.argmax(obs[self._plant])) != int(np.argmax(obs[self._ctrl]))
        since = float(obs[self._since]) * self.tau_d  # seconds since the last switch
        return int(self.rule.wants(asynchronous, since, self.tau_d, self.tau_s))


class SearchAttacker(ScriptedPolicy):
    """The yardstick: the strongest attack the project computes (``search``), in three plans:

    * ``"episode"`` (default, for a scalar env reset with a seed): before the first step it
      plays the episode of that seed in a private copy of the env (same id, keywords and
      seed, so the same switching plan) once with each scripted attacker of ``candidates``,
      then runs :func:`swq_gym.adversary.yardstick.strongest` over the whole episode (beams
      of every width of the ``effort``, seeded with the scripted attackers' schedules, then
      local refinement), plays its schedule in the private env too, and keeps whichever of
      all these did the most damage, log(||x(t_K)|| / ||x(t_0)||), measured in the env
      itself. On the same seed it therefore does at least as much damage as each scripted
      attacker and as every beam of the effort, by construction. ``seeds`` (a dict of name ->
      jam mask, or a callable ``seed -> dict``) adds schedules of the caller's, e.g. a trained
      attacker's on the same seed: where one beats the search, it becomes a seed of it.
      :attr:`last_plan` says what was searched, the damage of every candidate and which was
      played.
    * ``"portfolio"``: the former yardstick, kept for comparison: the best of the receding
      search and the scripted candidates (no whole-episode search).
    * ``"receding"``: at each instant it searches every admissible jam mask over the next
      ``horizon`` periods (exactly; ``beam`` keeps that many prefixes a period instead) from
      the env's current closed-loop state, with ``objective``, and jams the first period if
      the best mask that does beats the best one that does not
      (:class:`swq_gym.adversary.search.SearchPolicy`). Without a seed, or in a vector env,
      ``"episode"`` and ``"portfolio"`` play this.

    What it knows: the plant state, both quantizer ranges and centres, the budget state and
    the switching plan the env has drawn (in ``"episode"`` mode the whole episode's); it
    reads them from the bound env, not from the observation. It never breaks the budget (the
    env enforces it too).
    """

    name = "search"
    CANDIDATES = SEARCH_CANDIDATES
    PLANS = ("episode", "portfolio", "receding")

    def __init__(self, horizon: int | None = None, objective: str = "growth",
                 beam: int | None = None,
                 plan: str = "episode", candidates: tuple[str, ...] | None = None,
                 effort: Any = "default", seeds: Any = None) -> None:
        super().__init__()
        from swq_gym.adversary.search import RECEDING_HORIZON, SearchPolicy
        from swq_gym.adversary.yardstick import resolve_effort

        horizon = RECEDING_HORIZON if horizon is None else horizon
        if plan not in self.PLANS:
            raise ValueError(f"search attacker: plan must be one of {self.PLANS}, got "
                             f"{plan!r}")
        cands = self.CANDIDATES if candidates is None else tuple(candidates)
        for c in cands:
            if c not in self.CANDIDATES:
                raise ValueError(f"search attacker: unknown candidate {c!r}; choose from "
                                 f"{self.CANDIDATES}")
        self.policy = SearchPolicy(horizon, objective, beam)
        self.plan, self.candidates = plan, cands
        self.effort = resolve_effort(effort)
        self.seeds = seeds
        self._env: Any = None
        self._spec: Any = None
        self._shadows: dict[int, Any] = {}
        self._plan: list[int] | None = None
        #: per episode: what was searched, the damage of every candidate and the one played
        self.last_plan: dict[str, Any] = {}

    def describe(self) -> str:
        """What this attacker searches, for reports."""
        if self.plan == "episode":
            return ("the yardstick: " + self.effort.describe() + ", and the best of it and "
                    f"the scripted attackers ({', '.join(self.candidates)}) in the env")
        if self.plan == "portfolio":
            return (f"the best of the receding search (horizon {self.policy.horizon}) and "
                    f"the scripted attackers ({', '.join(self.candidates)})")
        return f"receding search, horizon {self.policy.horizon}, {self.policy.objective}"

    def bind(self, env: Any) -> SearchAttacker:
        super().bind(env)
        u = getattr(env, "unwrapped", env)
        if not hasattr(u, "rows") or not hasattr(u, "cfg"):
            raise ValueError("the search attacker needs a swq-gym attacker env (it reads the "
                             f"closed loop's state from env.unwrapped.rows); got {type(u)}")
        self._env = u
        # the outer env's spec: it holds the TimeLimit (max_episode_steps) of this episode
        self._spec = getattr(env, "spec", None) or getattr(u, "spec", None)
        self._shadows = {}
        self._plan = None
        return self

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self._shadows = {}
        self._plan = None

    def new_row(self, i: int) -> dict[str, Any]:
        self._shadows.pop(i, None)
        return {"k": 0, "row": i}

    def act_row(self, obs: np.ndarray, mask: np.ndarray, st: dict[str, Any]) -> int:
        if self._env is None:
            raise RuntimeError("call bind(env) before predict: the search attacker reads the "
                               "closed loop from the env")
        u, i = self._env, int(st["row"])
        k = int(np.asarray(u.rows.k)[i])
        if self.plan != "receding" and self._seed is not None and u.rows.B == 1:
            if self._plan is None or k == 0:
                self._plan = self._plan_episode(u, self._seed)
            return int(self._plan[k]) if k < len(self._plan) and mask[1] else 0
        if not mask[1]:
            return 0
        return self._receding(u, i, k)

    def _receding(self, u: Any, i: int, k: int) -> int:
        from swq_gym.adversary.rollout import periods_of
        from swq_gym.adversary.search import fresh_shadow

        core, cfg = u.rows, u.cfg
        sh = self._shadows.get(i)
        if sh is None or sh.k > k:
            sh = fresh_shadow(cfg.system, cfg.strategy, cfg.N, cfg.budget, cfg.initial_mode,
                              x0=cfg.x0, E0=cfg.E0,
                              divergence_threshold=cfg.divergence_threshold,
                              **cfg.strategy_options)
            self._shadows[i] = sh
        H = self.policy.horizon
        sig = drawn_switching(core, i, cfg.initial_mode)
        pers = periods_of(sig, cfg.tau_s, sh.k, (k - sh.k) + H)
        if sh.k < k:
            lost = core.dos_schedule(i).lost_mask(cfg.tau_s, k)
            for p in pers[: k - sh.k]:
                sh.step(bool(lost[p.k]), p)
        return self.policy.act(sh, pers[k - sh.k:])

    def _private_env(self) -> Any:
        import gymnasium as gym

        spec = self._spec
        if spec is None:
            raise ValueError("the search attacker's episode plan needs an env made by "
                             "gym.make (its spec); use plan='receding'")
        return gym.make(spec.id, max_episode_steps=spec.max_episode_steps, **dict(spec.kwargs))

    def _plan_episode(self, u: Any, seed: int) -> list[int]:
        """Play the episode of ``seed`` in a private env with every candidate (and, in the
        ``episode`` plan, the whole-episode search seeded with them); keep the best."""
        from . import make_attacker

        env = self._private_env()
        try:
            results: dict[str, tuple[float, list[int]]] = {}
            names: list[str] = list(self.candidates)
            if self.plan == "portfolio":
                names.insert(0, "receding")
            for name in names:
                pol: Any
                if name == "receding":
                    pol = SearchAttacker(self.policy.horizon, self.policy.objective,
                                         self.policy.beam, plan="receding")
                else:
                    pol = make_attacker(name)
                pol.bind(env)
                results[name] = _rollout(env, pol, seed)
            extra = self.seeds(seed) if callable(self.seeds) else (self.seeds or {})
            for name, jam in dict(extra).items():
                results[f"seed:{name}"] = _rollout(env, ScheduleAttacker(jam).bind(env), seed)
            info: dict[str, Any] = {}
            if self.plan == "episode":
                y = self._yardstick(env, seed, {n: r[1] for n, r in results.items()})
                results["yardstick"] = _rollout(env, ScheduleAttacker(y.jam).bind(env), seed)
                names.insert(0, "yardstick")
                info = {"searched": y.effort.describe(), "search_seconds": y.seconds,
                        "search_value": y.value, "search_start": y.start,
                        "refinement_rounds": len(y.refinement) - 1}
            names += [n for n in results if n.startswith("seed:")]
        finally:
            env.close()
        best = max(names, key=lambda n: results[n][0])  # ties: the first in `names`
        self.last_plan = {"seed": seed, "played": best, "plan": self.plan,
                          "damage": {n: results[n][0] for n in names}, **info}
        return results[best][1]

    def _yardstick(self, env: Any, seed: int, seeds: dict[str, list[int]]) -> Any:
        """:func:`~swq_gym.adversary.yardstick.strongest` on the episode of ``seed`` (the
        private env has played it: its switching plan is drawn for the whole episode)."""
        from swq_gym.adversary.yardstick import strongest

        K = max(len(j) for j in seeds.values()) if seeds else int(self._spec.max_episode_steps)
        return strongest(episode_setting(env), K, seeds=seeds, effort=self.effort,
                         objective=self.policy.objective)

    def __repr__(self) -> str:
        p = self.policy
        return (f"SearchAttacker(plan={self.plan!r}, effort={self.effort!r}, "
                f"horizon={p.horizon}, objective={p.objective!r}, beam={p.beam})")


class ScheduleAttacker(ScriptedPolicy):
    """Plays a given jam mask (period ``k`` jammed where ``jam[k]``; beyond it, no jam), within
    the env's mask: what the yardstick's schedule and a replayed counterexample are."""

    name = "schedule"

    def __init__(self, jam: Any) -> None:
        super().__init__()
        self.jam = np.asarray(jam, dtype=bool).reshape(-1)

    def new_row(self, i: int) -> dict[str, Any]:
        return {"k": 0}

    def act_row(self, obs: np.ndarray, mask: np.ndarray, st: dict[str, Any]) -> int:
        k = st["k"]
        return int(k < self.jam.size and bool(self.jam[k]) and bool(mask[1]))


def _rollout(env: Any, policy: Any, seed: int) -> tuple[float, list[int]]:
    """One episode of ``policy`` on ``env`` from ``reset(seed)``: its damage log(||x(t_K)|| /
    ||x(t_0)||) and the jams applied."""
    obs, _ = env.reset(seed=seed)
    policy.reset(seed)
    x0 = float(np.asarray(env.unwrapped.rows.norm)[0])
    jams: list[int] = []
    while True:
        a, _ = policy.predict(obs, action_masks=env.unwrapped.action_masks())
        obs, _, term, trunc, info = env.step(int(np.asarray(a).reshape(-1)[0]))
        jams.append(int(bool(info.get("jammed"))))
        if term or trunc:
            break
    final = float(np.asarray(env.unwrapped.rows.norm)[0])
    damage = math.log(final / x0) if final > 0 and math.isfinite(final) else math.inf
    return damage, jams


def episode_setting(env: Any) -> Any:
    """The episode a scalar attacker env has played, as an
    :class:`~swq_gym.adversary.attack.AttackSetting`: its plant, strategy, options, budget and
    the switching plan drawn so far (after a whole episode, the episode's), for the searches."""
    from swq_gym.adversary.attack import AttackSetting

    u = getattr(env, "unwrapped", env)
    cfg = u.cfg
    opts = dict(cfg.strategy_options)
    opts["divergence_threshold"] = cfg.divergence_threshold
    return AttackSetting.make(cfg.system, cfg.strategy, cfg.N,
                              drawn_switching(u.rows, 0, cfg.initial_mode), cfg.budget,
                              options=opts, x0=cfg.x0, E0=cfg.E0)


def drawn_switching(core: Any, i: int, initial_mode: int) -> Any:
    """Row ``i``'s switching signal as far as the env has drawn it (its ModePlan), else the
    switches so far."""
    from swq_gym.timing import SwitchingSignal

    plan: Any = None
    if hasattr(core, "modeplan"):
        plan = core.modeplan(i)
    elif hasattr(core, "plans"):
        plan = core.plans[i]
        plan = getattr(plan, "plan", plan)
    if plan is None or not hasattr(plan, "times"):
        return core.switching_signal(i)
    return SwitchingSignal(initial_mode, np.asarray(plan.times, dtype=np.float64),
                           np.asarray(plan.modes, dtype=np.int64))
