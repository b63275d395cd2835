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

from swq_gym.attackers import SCRIPTED, Periodic, Random, budget_cycle
from swq_gym.attackers import SwitchAware as SwitchAware_

from .base import ScriptedPolicy

__all__ = ["MaxDurationFirst", "NoAttack", "PeriodicAtLimit", "RandomWithinBudget",
           "SearchAttacker", "SwitchAware", "budget_cycle", "drawn_switching"]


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
    """The omniscient search attacker, in two modes (``plan``):

    * ``"receding"``: at each instant it searches every admissible jam mask over the next
      ``horizon`` periods (exactly; ``beam`` keeps that many prefixes a period instead) from
      the env's current closed-loop state, with ``objective`` (``growth``, default: log
      ||x(t_{k+H})|| / ||x(t_k)||; ``margin``; ``desync``), and jams the first period if the
      best mask that does beats the best one that does not
      (:class:`swq_gym.adversary.search.SearchPolicy`).
    * ``"episode"`` (default, for a scalar env reset with a seed): before the first step it
      plays the whole episode in a private copy of the env (same id, keywords and seed, so the
      same switching plan) once with the receding search and once with each scripted attacker
      of ``candidates``, and then plays the schedule that did the most damage, log(||x(t_K)||
      / ||x(t_0)||). On the same seed it therefore does at least as much damage as each of
      them, by construction. Without a seed, or in a vector env, it plays ``"receding"``.

    What it knows: the plant state, both quantizer ranges and centres, the budget state and
    the switching plan the env has drawn (beyond it, it assumes the plant holds its mode); in
    ``"episode"`` mode also the outcome of whole episodes. It reads them from the bound env,
    not from the observation: each row runs a shadow loop on the fastest reference engine, fed
    with the jams the env applied (bit for bit the reference loop; the env's fused engine equals
    it to rounding). It never breaks the budget (the env enforces it too).
    """

    name = "search"
    CANDIDATES = ("periodic", "random", "switch-aware", "max-duration-first")

    def __init__(self, horizon: int = 8, objective: str = "growth", beam: int | None = None,
                 plan: str = "episode", candidates: tuple[str, ...] | None = None) -> None:
        super().__init__()
        from swq_gym.adversary.search import SearchPolicy

        if plan not in ("episode", "receding"):
            raise ValueError(f"search attacker: plan must be 'episode' or 'receding', got "
                             f"{plan!r}")
        cands = self.CANDIDATES if candidates is None else tuple(candidates)
        for c in cands:
            if c not in self.CANDIDATES:
                raise ValueError(f"search attacker: unknown candidate {c!r}; choose from "
                                 f"{self.CANDIDATES}")
        self.policy = SearchPolicy(horizon, objective, beam)
        self.plan, self.candidates = plan, cands
        self._env: Any = None
        self._spec: Any = None
        self._shadows: dict[int, Any] = {}
        self._plan: list[int] | None = None
        #: per episode: the damage of every candidate and the one played
        self.last_plan: dict[str, Any] = {}

    def bind(self, env: Any) -> SearchAttacker:
        super().bind(env)
        u = getattr(env, "unwrapped", env)
        if not hasattr(u, "core") or not hasattr(u, "cfg"):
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
        if self.plan == "episode" and self._seed is not None and u.rows.B == 1:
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

    def _plan_episode(self, u: Any, seed: int) -> list[int]:
        """Play the episode of ``seed`` in a private env with every candidate; keep the best."""
        import gymnasium as gym

        spec = self._spec
        if spec is None:
            raise ValueError("the search attacker's episode plan needs an env made by "
                             "gym.make (its spec); use plan='receding'")
        env = gym.make(spec.id, max_episode_steps=spec.max_episode_steps, **dict(spec.kwargs))
        try:
            results: dict[str, tuple[float, list[int]]] = {}
            names: list[str] = ["receding", *self.candidates]
            for name in names:
                pol: Any
                if name == "receding":
                    pol = SearchAttacker(self.policy.horizon, self.policy.objective,
                                         self.policy.beam, plan="receding")
                else:
                    from . import make_attacker

                    pol = make_attacker(name)
                pol.bind(env)
                results[name] = _rollout(env, pol, seed)
        finally:
            env.close()
        best = max(names, key=lambda n: results[n][0])  # ties: the first in `names`
        self.last_plan = {"seed": seed, "played": best,
                          "damage": {n: results[n][0] for n in names}}
        return results[best][1]

    def __repr__(self) -> str:
        p = self.policy
        return (f"SearchAttacker(horizon={p.horizon}, objective={p.objective!r}, beam={p.beam}, "
                f"plan={self.plan!r})")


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
