"""``swq-gym train duel``: attacker and defender best responses in turn, on the two-player game.

:class:`GameSide` is one player's single-agent view of :mod:`swq_gym.game` with the other player
frozen (a scripted policy, a trained model, or the receding search attacker). :func:`duel`
alternates (RARL): round r trains a best-response attacker BR_r against the defender D_{r-1}
(D_0: the scripted ``corollary1``), then a defender D_r against BR_r.

What each round reports, on the same evaluation seeds:

* ``attacker_return_*``: the attacker's return in the game (= minus the defender's, zero-sum);
* ``damage_*``: the damage, one meaning everywhere in swq-gym: ``log(||x(t_K)|| / ||x(t_0)||)``
  (mean over episodes);
* ``exploitability``: ``attacker_return(BR_r vs D_{r-1}) - attacker_return(A_{r-1} vs D_{r-1})``
  with a 95 % paired bootstrap interval (A_0: the ``baseline`` attacker);
* ``damage_search`` / ``attacker_return_search``: the yardstick against the frozen D_{r-1}
  (:func:`swq_gym.experiments.best_response.best_response`: every scripted attacker, the receding
  search and BR_r's own schedule on each seed as candidates, then whole-episode searches on the
  defender's switching, each replayed), so it is at least as strong as BR_r on every seed;
* ``yardstick_gap``: ``attacker_return(yardstick) - attacker_return(BR_r)`` against D_{r-1},
  paired, with its interval: what the trained best response left on the table;
* ``yardstick``: what it searched, at what effort (``--effort``, ``yardstick_effort``).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from ..errors import OptionError
from ._common import agents_module, progress_default, strategy_name, write_json
from .stats import mean_ci

SIDES = ("attacker", "defender")
ALGOS = {"maskable-ppo": "MaskablePPO", "ppo": "PPO"}


class SearchOpponent:
    """The receding search attacker (:class:`swq_gym.envs.opponents.SearchAttack`) as a
    frozen attacker of a :class:`GameSide`: it reads the game's closed loop."""

    name = "search"

    def __init__(self, horizon: int | None = None) -> None:
        from ..envs.opponents import SearchAttack

        self.opponent = SearchAttack(horizon=horizon)
        self.side: GameSide | None = None

    def bind(self, env: Any) -> SearchOpponent:
        self.side = env
        return self

    def reset(self, seed: int | None = None) -> None:
        pass

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True, action_masks: Any = None) -> tuple[Any, Any]:
        assert self.side is not None, "bind(env) first"
        core = self.side.game._env.rows
        a = int(bool(self.opponent.act(core, np.array([0]))[0]))
        if action_masks is not None and not np.asarray(action_masks).reshape(-1)[a]:
            a = 0
        return np.array(a), state


class GameSide(gym.Env[np.ndarray, np.int64]):
    """One player of the game (``side``), the other (``other``: an object with SB3's
    ``predict``) frozen. Observation: the player's own; ``action_masks()``: its mask; reward:
    its game reward. ``feature_names`` and ``cfg`` let scripted policies bind to it."""

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, strategy: str, side: str, other: Any,
                 env_kwargs: dict[str, Any] | None = None) -> None:
        from .. import game

        if side not in SIDES:
            raise OptionError(f"side must be one of {SIDES}, got {side!r}")
        self.side, self.other_side = side, SIDES[1 - SIDES.index(side)]
        self.game = game.parallel_env(strategy=strategy, **(env_kwargs or {}))
        self.cfg = self.game._env.rows.cfg
        space: Any = self.game.observation_space(side)
        self.observation_space = space["observation"]
        self.action_space = gym.spaces.Discrete(2)
        self.feature_names = (self.game._attacker_obs.features.names if side == "attacker"
                              else self.game._env.feature_names)
        self.other = other
        if hasattr(other, "bind"):
            other.bind(self._view(self.other_side))
        self._obs: dict[str, Any] = {}

    def _view(self, side: str) -> Any:
        """What a frozen player binds to: the defender env for the defender, this game side's
        attacker view (its feature names and config) for the attacker."""
        if side == "defender":
            return self.game._env
        view = GameSide.__new__(GameSide)
        view.game, view.cfg = self.game, self.cfg
        view.feature_names = self.game._attacker_obs.features.names
        space: Any = self.game.observation_space("attacker")
        view.observation_space = space["observation"]
        view.action_space = gym.spaces.Discrete(2)
        return view

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._obs, infos = self.game.reset(seed=seed, options=options)
        if hasattr(self.other, "reset"):
            self.other.reset(seed)
        return self._obs[self.side]["observation"], infos[self.side]

    def action_masks(self) -> np.ndarray:
        return self._obs[self.side]["action_mask"].astype(bool)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        o = self._obs[self.other_side]
        b, _ = self.other.predict(o["observation"], action_masks=o["action_mask"].astype(bool),
                                  deterministic=True)
        acts = {self.side: int(action), self.other_side: int(np.asarray(b).reshape(-1)[0])}
        self._obs, rew, term, trunc, info = self.game.step(acts)
        return (self._obs[self.side]["observation"], float(rew[self.side]),
                bool(term[self.side]), bool(trunc[self.side]), info[self.side])


def _episodes(env: GameSide, player: Any, episodes: int, seed: int) -> dict[str, list[Any]]:
    """``player`` (on ``env.side``) over ``episodes`` episodes: its returns, the damages and
    the jams applied (one 0/1 list an episode)."""
    if hasattr(player, "bind") and not hasattr(player, "model"):
        player.bind(env)
    rets, dmg, jams = [], [], []
    for e in range(episodes):
        obs, _ = env.reset(seed=seed + e)
        if hasattr(player, "reset"):
            player.reset(seed + e)
        core = env.game._env.rows
        x0 = float(core.norm[0])
        total = 0.0
        while True:
            a, _ = player.predict(obs, action_masks=env.action_masks(), deterministic=True)
            obs, r, te, tr, _ = env.step(int(np.asarray(a).reshape(-1)[0]))
            total += r
            if te or tr:
                break
        final = float(core.norm[0])
        rets.append(total)
        dmg.append(math.log(final / x0) if final > 0 and math.isfinite(final) else math.inf)
        k = int(core.k[0])
        jams.append([int(b) for b in core.dos_schedule(0).lost_mask(core.tau_s, k)])
    return {"returns": rets, "damage": dmg, "jams": jams}


def _yardstick(strategy: str, defender: Any, kw: dict[str, Any], episodes: int, seed: int,
               effort: str, br_jams: list[list[int]]) -> dict[str, list[Any]]:
    """The yardstick against the frozen ``defender`` on the seeds of :func:`_episodes`, seeded
    on each with the trained best response's schedule: the attacker's returns (minus the
    defender's), the damages and what it played."""
    from .best_response import best_response

    rets, dmg, played = [], [], []
    for e in range(episodes):
        r = best_response(strategy, defender, seed + e, env_kwargs=kw, effort=effort,
                          seeds={"best-response": br_jams[e]})
        rets.append(-r.best.defender_return)
        dmg.append(r.best.damage)
        played.append(r.best.attacker)
    return {"returns": rets, "damage": dmg, "played": played}


def _paired(a: list[float], b: list[float]) -> dict[str, Any]:
    return mean_ci([x - y for x, y in zip(a, b)])


def duel(strategy: str = "S1", rounds: int = 2, timesteps: int = 2048, seed: int = 0,
         run_dir: str | Path | None = None, eval_episodes: int = 5,
         env_kwargs: dict[str, Any] | None = None, progress: bool | None = None,
         baseline: str = "max-duration-first", algo: str = "maskable-ppo", n_envs: int = 1,
         checkpoint_every: int | None = None, resume: bool = False,
         effort: str = "default") -> dict[str, Any]:
    """The RARL alternation of the module docstring; ``duel.json`` in ``run_dir`` after every
    round (atomically), the round's models beside it. ``resume=True`` continues the duel in
    ``run_dir`` after its last finished round (the settings are the run's own)."""
    from sb3_contrib import MaskablePPO
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor
    from tqdm import tqdm

    from .evaluate import ModelPolicy
    from .train import _atomic_save, _callbacks, _hyper, env_id, quiet_logger

    ag = agents_module()
    strategy = strategy_name(strategy)
    if algo not in ALGOS:
        raise OptionError(f"duel: algo must be one of {sorted(ALGOS)}, got {algo!r}")
    from ..adversary.yardstick import resolve_effort

    resolve_effort(effort)  # a bad effort fails before any training
    for name, v in (("rounds", rounds), ("timesteps", timesteps), ("n_envs", n_envs),
                    ("eval_episodes", eval_episodes)):
        if isinstance(v, bool) or int(v) != v or v < 1:
            raise OptionError(f"duel: {name} must be a positive integer, got {v!r}")
    run = Path(run_dir) if run_dir else Path("runs") / f"duel_{strategy}_s{seed}"
    kw = dict(env_kwargs or {})
    log: list[dict[str, Any]] = []
    if resume:
        p = run / "duel.json"
        if not p.is_file():
            raise OptionError(f"--resume {str(run)!r}: no duel.json there")
        old = json.loads(p.read_text())
        strategy, kw, seed = old["strategy"], old["env_kwargs"], int(old["seed"])
        baseline, algo, n_envs = old["baseline"], old["algo"], int(old["n_envs"])
        timesteps, eval_episodes = int(old["timesteps"]), int(old["eval_episodes"])
        log = list(old["log"])
    run.mkdir(parents=True, exist_ok=True)
    cls = MaskablePPO if algo == "maskable-ppo" else PPO

    def load(path: str) -> ModelPolicy:
        return ModelPolicy(cls.load(path, device="cpu"), ALGOS[algo])

    def scripted_attacker(name: str) -> Any:
        return SearchOpponent() if name == "search" else ag.make_attacker(name)

    defender: Any = ag.make_defender("corollary1")
    prev_att: Any = scripted_attacker(baseline)
    if log:
        defender = load(log[-1]["defender"])
        prev_att = load(log[-1]["attacker"])
    every = checkpoint_every or timesteps
    out: dict[str, Any] = {}
    bar = tqdm(range(len(log) + 1, rounds + 1), desc="duel", unit="round",
               disable=progress_default(progress))
    for r in bar:
        t0 = time.perf_counter()

        def make(side: str, other: Any) -> Any:
            return VecMonitor(DummyVecEnv([lambda: GameSide(strategy, side, other, kw)
                                           for _ in range(n_envs)]))

        hp = _hyper(ALGOS[algo], timesteps, n_envs, env_id(strategy, "attacker"))
        venv = make("attacker", defender)
        att = quiet_logger(cls("MlpPolicy", venv, seed=seed + r, device="cpu", verbose=0, **hp))
        att.learn(timesteps, callback=_callbacks(run / f"attacker_round{r}", every, n_envs,
                                                 timesteps, False), progress_bar=False)
        apath = run / f"attacker_round{r}.zip"
        _atomic_save(att, apath)
        br = ModelPolicy(att, ALGOS[algo])
        eval_env = GameSide(strategy, "attacker", defender, kw)
        s0 = 500 + seed
        e_br = _episodes(eval_env, br, eval_episodes, s0)
        e_prev = _episodes(eval_env, prev_att, eval_episodes, s0)
        e_search = _yardstick(strategy, defender, kw, eval_episodes, s0, effort, e_br["jams"])
        hp_d = _hyper(ALGOS[algo], timesteps, n_envs, env_id(strategy, "defender"))
        dvenv = make("defender", br)
        dmodel = quiet_logger(cls("MlpPolicy", dvenv, seed=seed + 100 + r, device="cpu",
                                  verbose=0, **hp_d))
        dmodel.learn(timesteps, callback=_callbacks(run / f"defender_round{r}", every, n_envs,
                                                    timesteps, False), progress_bar=False)
        dpath = run / f"defender_round{r}.zip"
        _atomic_save(dmodel, dpath)
        entry = {
            "round": r,
            "attacker_return_best_response": mean_ci(e_br["returns"]),
            "attacker_return_previous_attacker": mean_ci(e_prev["returns"]),
            "exploitability": _paired(e_br["returns"], e_prev["returns"]),
            "damage_best_response": mean_ci(e_br["damage"]),
            "damage_previous_attacker": mean_ci(e_prev["damage"]),
            "damage_search": mean_ci(e_search["damage"]),
            "attacker_return_search": mean_ci(e_search["returns"]),
            "yardstick_gap": _paired(e_search["returns"], e_br["returns"]),
            "yardstick_played": e_search["played"], "yardstick_effort": effort,
            "attacker": str(apath), "defender": str(dpath),
            "seconds": time.perf_counter() - t0,
        }
        log.append(entry)
        defender = ModelPolicy(dmodel, ALGOS[algo])
        prev_att = br
        out = {"strategy": strategy, "rounds": rounds, "timesteps": timesteps, "seed": seed,
               "baseline": baseline, "algo": algo, "n_envs": n_envs,
               "eval_episodes": eval_episodes, "env_kwargs": kw, "log": log}
        write_json(run / "duel.json", out)
    bar.close()
    if not out:
        out = json.loads((run / "duel.json").read_text())
    return out
