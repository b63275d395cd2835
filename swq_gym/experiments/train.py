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

from ..errors import OptionError
from ._common import (
    env_id,
    latest_checkpoint,
    pickle_warning,
    strategy_name,
    write_json,
)
from .evaluate import ModelPolicy, algo_class, evaluate

ALGO_NAMES = {"ppo": "PPO", "maskable-ppo": "MaskablePPO", "dqn": "DQN"}
SIDES = ("attacker", "defender")
DEFAULT_TIMESTEPS = 10_000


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
            from .._io import progress_bar

            self.bar = progress_bar(total=total, progress=progress, desc="train", unit="step")
            self.start = self.num_timesteps

        def _on_step(self) -> bool:
            # update() honours tqdm's mininterval; a refresh() every step would redraw the bar
            # thousands of times a second (and flood a redirected log)
            self.bar.update(self.num_timesteps - self.start - self.bar.n)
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


def quiet_logger(model: Any) -> Any:
    """Give ``model`` SB3's logger with no output. Without tensorboard SB3's own logger writes
    nothing either, but makes an empty ``SB3-<date>`` folder in the temp directory at every
    ``learn`` (``stable_baselines3.common.logger.configure`` with ``folder=None``)."""
    from stable_baselines3.common.logger import Logger

    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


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
    if tb is None:
        quiet_logger(model)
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
def duel(*args: Any, **kwargs: Any) -> dict[str, Any]:
    """:func:`swq_gym.experiments.duel.duel` (the duel lives on the two-player game)."""
    from .duel import duel as _duel

    return _duel(*args, **kwargs)
