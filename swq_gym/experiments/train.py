"""Train attackers and defenders with SB3 on the batched envs, into a run directory.

A run directory holds ``config.json`` (the resolved settings), ``checkpoints/model_<N>_steps
.zip`` (``CheckpointCallback``), ``model.zip`` (the final model), ``metrics.json`` (training fps
and an evaluation of the final model, :func:`swq_gym.experiments.evaluate.evaluate`) and
``tb/`` (TensorBoard logs, if ``tensorboard`` is installed). ``resume(run_dir)`` continues from
the latest checkpoint or final model. :func:`duel` alternates attacker and defender (RARL).
"""

from __future__ import annotations

import json
import re
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from ..errors import OptionError
from ._common import env_id, pickle_warning, progress_default, strategy_name, write_json
from .evaluate import ModelPolicy, algo_class, evaluate

ALGO_NAMES = {"ppo": "PPO", "maskable-ppo": "MaskablePPO", "dqn": "DQN"}
SIDES = ("attacker", "defender")
DEFAULT_TIMESTEPS = 10_000


def latest_checkpoint(run_dir: Path) -> Path | None:
    """The checkpoint with the most steps in ``run_dir/checkpoints`` (None if none)."""
    best: tuple[int, Path] | None = None
    for p in (Path(run_dir) / "checkpoints").glob("*_steps.zip"):
        m = re.search(r"_(\d+)_steps\.zip$", p.name)
        if m and (best is None or int(m.group(1)) > best[0]):
            best = (int(m.group(1)), p)
    return None if best is None else best[1]


def _steps_of(p: Path) -> int:
    m = re.search(r"_(\d+)_steps\.zip$", p.name)
    return int(m.group(1)) if m else -1


def tensorboard_available() -> bool:
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        return False
    return True


def _callbacks(run: Path, checkpoint_every: int, n_envs: int, total: int,
               progress: bool | None) -> list[Any]:
    from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback

    class Tqdm(BaseCallback):
        """A tqdm progress bar (SB3's own needs ``rich``)."""

        def _on_training_start(self) -> None:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc="train", unit="step",
                            disable=progress_default(progress))
            self.start = self.num_timesteps

        def _on_step(self) -> bool:
            self.bar.n = self.num_timesteps - self.start
            self.bar.refresh()
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    class AtomicCheckpoint(BaseCallback):
        """Every ``checkpoint_every`` steps: ``checkpoints/model_<N>_steps.zip``, saved to a
        partial file and renamed (a kill during the save leaves no broken checkpoint)."""

        def __init__(self, every: int) -> None:
            super().__init__()
            self.every = every

        def _on_step(self) -> bool:
            if self.n_calls % self.every == 0:
                import os

                d = run / "checkpoints"
                d.mkdir(parents=True, exist_ok=True)
                final = d / f"model_{self.num_timesteps}_steps.zip"
                part = d / f"model_{self.num_timesteps}_steps.partial.zip"
                self.model.save(str(part))
                os.replace(part, final)
            return True

    del CheckpointCallback
    return [AtomicCheckpoint(max(checkpoint_every // n_envs, 1)), Tqdm()]


def tuned_ppo(env_id: str) -> dict[str, Any]:
    """The PPO hyperparameters of ``swq_gym/hyperparams/ppo.yml`` for ``env_id`` (tuned by
    scripts/tune_hyperparams.py; RL Zoo's format), or {} if it has none."""
    from importlib import resources

    import yaml

    text = resources.files("swq_gym").joinpath("hyperparams/ppo.yml").read_text()
    entry = dict((yaml.safe_load(text) or {}).get(env_id, {}))
    keep = ("n_steps", "batch_size", "gamma", "gae_lambda", "n_epochs", "ent_coef",
            "learning_rate")
    return {k: entry[k] for k in keep if k in entry}


def _hyper(algo: str, timesteps: int, n_envs: int, env: str | None = None) -> dict[str, Any]:
    if algo in ("PPO", "MaskablePPO"):
        tuned = tuned_ppo(env) if env else {}
        # a rollout no longer than the run (a short run still updates)
        n_steps = int(max(16, min(int(tuned.get("n_steps", 256)), timesteps // max(n_envs, 1))))
        hp = {"n_epochs": 4, "learning_rate": 3e-4, "gamma": 0.99, **tuned}
        hp["n_steps"] = n_steps
        hp["batch_size"] = int(min(int(tuned.get("batch_size", 64)), n_steps * n_envs))
        return hp
    return {"learning_starts": int(min(1000, timesteps // 4)), "buffer_size": 50_000,
            "train_freq": 4, "target_update_interval": 500, "exploration_fraction": 0.3}


def train(side: str = "attacker", strategy: str = "S1", algo: str = "maskable-ppo",
          timesteps: int | None = None, seed: int = 0, n_envs: int = 4,
          run_dir: str | Path | None = None, resume: str | Path | None = None,
          env_kwargs: dict[str, Any] | None = None, checkpoint_every: int = 2048,
          eval_episodes: int = 5, progress: bool | None = None,
          algo_kwargs: dict[str, Any] | None = None) -> dict[str, Any]:
    """Train (or, with ``resume``, continue) and write the run directory; returns the metrics.

    ``resume``: the run directory to continue from its latest checkpoint (or its final model)
    up to a total of ``timesteps`` steps (None: the total the run was started with), with the
    run's own settings; a run already at that total is not trained further."""
    import torch
    from stable_baselines3.common.utils import set_random_seed

    from ..envs.sb3 import make_sb3_vec_env

    torch.set_num_threads(1)
    if resume is not None:
        run = Path(resume)
        cfgp = run / "config.json"
        if not cfgp.is_file():
            raise OptionError(f"--resume {str(run)!r}: no config.json there")
        cfg = json.loads(cfgp.read_text())
        side, strategy, algo_cls = cfg["side"], cfg["strategy"], cfg["algo_class"]
        n_envs, env_kwargs = cfg["n_envs"], cfg["env_kwargs"]
        seed = int(cfg["seed"]) + 1000 * (len(cfg.get("resumed", [])) + 1)
        total = int(cfg["timesteps"] if timesteps is None else timesteps)
        cfg["timesteps"] = total
    else:
        timesteps = DEFAULT_TIMESTEPS if timesteps is None else int(timesteps)
        if timesteps < 1:
            raise OptionError(f"timesteps must be >= 1, got {timesteps}")
        total = timesteps
        if side not in SIDES:
            raise OptionError(f"side must be one of {SIDES}, got {side!r}")
        if algo not in ALGO_NAMES:
            raise OptionError(f"algo must be one of {sorted(ALGO_NAMES)}, got {algo!r}")
        algo_cls = ALGO_NAMES[algo]
        strategy = strategy_name(strategy)
        env_kwargs = dict(env_kwargs or {})
        stamp = time.strftime("%Y%m%d-%H%M%S")
        run = Path(run_dir) if run_dir else Path("runs") / f"{side}_{strategy}_{algo}_s{seed}_{stamp}"
        hyper = {**_hyper(algo_cls, timesteps, n_envs, env_id(strategy, side)),
                 **(algo_kwargs or {})}
        cfg = {"side": side, "strategy": strategy, "env_id": env_id(strategy, side),
               "algo": algo, "algo_class": algo_cls, "timesteps": int(timesteps),
               "seed": int(seed), "n_envs": int(n_envs), "env_kwargs": env_kwargs,
               "hyperparameters": hyper, "checkpoint_every": int(checkpoint_every),
               "policy": "MlpPolicy", "resumed": []}
    run.mkdir(parents=True, exist_ok=True)
    eid = env_id(strategy, side)
    set_random_seed(seed)
    from stable_baselines3.common.vec_env import VecMonitor

    # VecMonitor: episode returns and lengths reach SB3's logger (rollout/ep_rew_mean in
    # TensorBoard)
    venv = VecMonitor(make_sb3_vec_env(eid, num_envs=n_envs, seed=seed, **env_kwargs))
    tb = str(run / "tb") if tensorboard_available() else None
    if tb is None:
        print("note: tensorboard is not installed; no TensorBoard logs (pip install tensorboard)",
              file=sys.stderr)
    cls = algo_class(algo_cls)
    if resume is not None:
        ck = latest_checkpoint(run)
        final = run / "model.zip"
        done = json.loads((run / "metrics.json").read_text()).get("num_timesteps", -1) \
            if (run / "metrics.json").is_file() else -1
        src = final if final.is_file() and (ck is None or done >= _steps_of(ck)) else ck
        if src is None:
            raise OptionError(f"--resume {str(run)!r}: no checkpoint and no model.zip")
        pickle_warning(src)
        model = cls.load(str(src), env=venv, device="cpu", tensorboard_log=tb)
        cfg["resumed"].append({"from": str(src), "total": total,
                               "at": int(model.num_timesteps)})
    else:
        model = cls("MlpPolicy", venv, seed=seed, device="cpu", verbose=0, tensorboard_log=tb,
                    **cfg["hyperparameters"])
    cfg["tensorboard"] = tb
    write_json(run / "config.json", cfg)
    t0 = time.perf_counter()
    start = int(model.num_timesteps)
    todo = max(total - start, 0)
    if todo > 0:
        model.learn(todo, callback=_callbacks(run, cfg["checkpoint_every"], n_envs, todo,
                                              progress),
                    reset_num_timesteps=resume is None, tb_log_name="run")
    dt = time.perf_counter() - t0
    _atomic_save(model, run / "model.zip")
    venv.close()
    ev = evaluate(strategy, ModelPolicy(model, algo_cls), episodes=eval_episodes,
                  seed=10_000 + seed, env_kwargs=env_kwargs, side=side)
    metrics = {
        "num_timesteps": int(model.num_timesteps), "timesteps_this_run": int(model.num_timesteps
                                                                              - start),
        "train_seconds": dt, "fps": (model.num_timesteps - start) / max(dt, 1e-9),
        "eval": {k: v for k, v in ev.items() if k != "per_episode"},
    }
    write_json(run / "metrics.json", metrics)
    return {"run_dir": str(run), **metrics}


def _atomic_save(model: Any, path: Path) -> None:
    import os

    part = path.with_name(path.stem + ".partial.zip")
    model.save(str(part))
    os.replace(part, path)


# ------------------------------------------------------------------------------ duel (RARL)
class _Puppet:
    """The defender env's opponent, driven from outside: jams the rows in ``want``."""

    def __init__(self) -> None:
        self.want = np.zeros(1, dtype=bool)

    def act(self, core: Any, rows: np.ndarray) -> np.ndarray:
        return self.want.copy()


class DuelAttackerEnv(gym.Env[np.ndarray, np.int64]):
    """The attacker's side of the defender env: a frozen defender policy switches the plant,
    this env's agent jams; reward = minus the defender's reward (zero-sum). Observation: the
    attacker's ``full`` observation computed on the defender core; masks = the budget."""

    def __init__(self, strategy: str, defender: Any, env_kwargs: dict[str, Any] | None = None,
                 max_steps: int | None = None) -> None:
        from ..envs.core import attacker_obs

        self.puppet = _Puppet()
        self.denv: Any = gym.make(env_id(strategy, "defender"), attacker=self.puppet,
                             **(env_kwargs or {}))
        self.defender = defender
        if hasattr(defender, "bind"):
            defender.bind(self.denv)
        core: Any = self.denv.unwrapped.core  # type: ignore[attr-defined]
        self._obs = attacker_obs(core, "full", 1e-3)
        f = self._obs.features
        self.observation_space = gym.spaces.Box(f.low, f.high, dtype=np.float32)
        self.action_space = gym.spaces.Discrete(2)
        self._dobs: Any = None

    def _ao(self) -> np.ndarray:
        return np.asarray(self._obs(0), dtype=np.float32)

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._dobs, info = self.denv.reset(seed=seed)
        if hasattr(self.defender, "reset"):
            self.defender.reset(seed)
        return self._ao(), info

    def action_masks(self) -> np.ndarray:
        return np.array([True, bool(self.denv.unwrapped.core.allowed_jam()[0])])

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self.puppet.want = np.array([int(action) == 1])
        d, _ = self.defender.predict(self._dobs, action_masks=self.denv.unwrapped.action_masks(),
                                     deterministic=True)
        self._dobs, r, term, trunc, info = self.denv.step(int(np.asarray(d).reshape(-1)[0]))
        return self._ao(), -float(r), bool(term), bool(trunc), info


class OpponentPolicy:
    """A defender-env opponent (:mod:`swq_gym.envs.opponents`, e.g. the search attacker)
    behind the ``predict`` interface, acting on a :class:`DuelAttackerEnv`'s defender core."""

    def __init__(self, opponent: Any) -> None:
        self.opponent = opponent
        self.env: DuelAttackerEnv | None = None

    def reset(self, seed: int | None = None) -> None:
        pass

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True, action_masks: Any = None) -> tuple[Any, Any]:
        if self.env is None:
            raise RuntimeError("OpponentPolicy acts on a DuelAttackerEnv: set .env first")
        core = self.env.denv.unwrapped.core
        a = int(bool(self.opponent.act(core, np.array([0]))[0]))
        if action_masks is not None and not np.asarray(action_masks).reshape(-1)[a]:
            a = 0
        return np.array(a), state

    def __repr__(self) -> str:
        return f"OpponentPolicy({type(self.opponent).__name__})"


def duel_baseline(name: str) -> Any:
    """The duel's first attacker A_0 by name: a scripted attacker, or ``search`` (the
    receding search opponent of the defender env, horizon 4)."""
    if name == "search":
        from ..envs.opponents import SearchAttack

        return OpponentPolicy(SearchAttack(horizon=4))
    from ._common import agents_module

    return agents_module().make_attacker(name)


def _attacker_damage(strategy: str, attacker: Any, defender: Any, episodes: int, seed: int,
                     env_kwargs: dict[str, Any]) -> float:
    """Mean attacker return (= minus the defender's cost) of ``attacker`` vs ``defender``."""
    env = DuelAttackerEnv(strategy, defender, env_kwargs)
    if isinstance(attacker, OpponentPolicy):
        attacker.env = env
    tot = 0.0
    for e in range(episodes):
        obs, _ = env.reset(seed=seed + e)
        if hasattr(attacker, "reset"):
            attacker.reset(seed + e)
        while True:
            a, _ = attacker.predict(obs, action_masks=env.action_masks(), deterministic=True)
            obs, r, te, tr, _ = env.step(int(np.asarray(a).reshape(-1)[0]))
            tot += r
            if te or tr:
                break
    return tot / episodes


def duel(strategy: str = "S1", rounds: int = 2, timesteps: int = 2048, seed: int = 0,
         run_dir: str | Path | None = None, eval_episodes: int = 3,
         env_kwargs: dict[str, Any] | None = None, progress: bool | None = None,
         baseline: str = "max-duration-first") -> dict[str, Any]:
    """RARL-style alternation for ``rounds`` rounds. Round r: (1) train a best-response
    attacker (MaskablePPO) against the current defender D_{r-1} (the first defender is the
    scripted ``corollary1``); exploitability_r = damage(BR_r vs D_{r-1}) - damage(A_{r-1} vs
    D_{r-1}) (A_0: ``baseline``, a scripted attacker or ``search``); every round also
    reports ``damage_search``, the receding search attacker's damage against D_{r-1} (the
    yardstick: a best response that does less is no best response); (2) train the defender
    (MaskablePPO) against BR_r (the defender env loads it as ``attacker=<zip>``,
    ``attacker_obs="full"``). Damage = mean attacker return over ``eval_episodes``."""
    from sb3_contrib import MaskablePPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

    from ._common import agents_module

    ag = agents_module()
    strategy = strategy_name(strategy)
    kw = dict(env_kwargs or {})
    run = Path(run_dir) if run_dir else Path("runs") / f"duel_{strategy}_s{seed}"
    run.mkdir(parents=True, exist_ok=True)
    defender: Any = ag.make_defender("corollary1")
    prev_att: Any = duel_baseline(baseline)
    del ag
    log: list[dict[str, Any]] = []
    for r in range(1, rounds + 1):
        t0 = time.perf_counter()
        d_now = defender
        def _make(d: Any = d_now) -> gym.Env[Any, Any]:
            return DuelAttackerEnv(strategy, d, kw)

        venv = VecMonitor(DummyVecEnv([_make]))
        att = MaskablePPO("MlpPolicy", venv, n_steps=256, batch_size=64, n_epochs=4,
                          seed=seed + r, device="cpu", verbose=0)
        att.learn(timesteps, progress_bar=False)
        apath = run / f"attacker_round{r}.zip"
        att.save(str(apath))
        br = ModelPolicy(att, "MaskablePPO")
        if isinstance(prev_att, ModelPolicy):
            prev_att.model.set_env(venv)
        d_br = _attacker_damage(strategy, br, defender, eval_episodes, 500 + seed, kw)
        d_prev = _attacker_damage(strategy, prev_att, defender, eval_episodes, 500 + seed, kw)
        d_search = _attacker_damage(strategy, duel_baseline("search"), defender, eval_episodes,
                                    500 + seed, kw)
        dres = train("defender", strategy, "maskable-ppo", timesteps, seed + r, n_envs=1,
                     run_dir=run / f"defender_round{r}", eval_episodes=eval_episodes,
                     env_kwargs={**kw, "attacker": str(apath), "attacker_algo": "MaskablePPO",
                                 "attacker_obs": "full"}, progress=progress)
        dzip = Path(dres["run_dir"]) / "model.zip"
        pickle_warning(dzip)
        defender = ModelPolicy(MaskablePPO.load(str(dzip), device="cpu"), "MaskablePPO")
        entry = {"round": r, "damage_best_response": d_br, "damage_previous_attacker": d_prev,
                 "damage_search": d_search,
                 "exploitability": d_br - d_prev, "attacker": str(apath),
                 "defender": str(dzip), "seconds": time.perf_counter() - t0}
        log.append(entry)
        print(json.dumps(entry))
        prev_att = br
    out = {"strategy": strategy, "rounds": rounds, "timesteps": timesteps,
           "baseline": baseline, "log": log}
    write_json(run / "duel.json", out)
    return out
