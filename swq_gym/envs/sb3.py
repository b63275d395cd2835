"""Train SB3 directly on the batched envs: :class:`SB3VecEnv` is a
``stable_baselines3.common.vec_env.VecEnv`` over a :class:`~swq_gym.envs.vector._SwqVectorEnv`.

SB3 expects SAME_STEP autoreset (a row that ends returns the next episode's first observation at
once, its last one in ``infos[i]["terminal_observation"]``, and ``infos[i]
["TimeLimit.truncated"]``); the adapter uses the vector env's :meth:`step_same_step`.
``env_method("action_masks")`` gives the per-row masks, so sb3-contrib's ``MaskablePPO`` works:

>>> from sb3_contrib import MaskablePPO
>>> from swq_gym.envs.sb3 import make_sb3_vec_env
>>> venv = make_sb3_vec_env("SwqDoS-Strategy1-v0", num_envs=8, seed=0)
>>> model = MaskablePPO("MlpPolicy", venv, n_steps=64, batch_size=64, verbose=0)
>>> _ = model.learn(512)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn

from ..errors import OptionError


class SB3VecEnv(VecEnv):
    """SB3 ``VecEnv`` over one of our vector envs (the rows step in one batch, in-process)."""

    def __init__(self, venv: Any) -> None:
        self.venv = venv
        super().__init__(venv.num_envs, venv.single_observation_space,
                         venv.single_action_space)
        self._actions: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        seeds: list[int | None] = list(self._seeds)
        obs, _ = self.venv.reset(seed=seeds if any(s is not None for s in seeds) else None)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs  # type: ignore[no-any-return]

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_async() must come before step_wait()")
        obs, rew, term, trunc, final, vinfo = self.venv.step_same_step(self._actions)
        self._actions = None
        dones = term | trunc
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        blocked = vinfo.get(self.venv._blocked_key)
        if blocked is not None and blocked.any():
            for i in np.flatnonzero(blocked):
                infos[i][self.venv._blocked_key] = True
        reasons = vinfo.get("termination_reason")
        for i in np.flatnonzero(dones):
            infos[i]["terminal_observation"] = final[i].copy()
            infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
            if reasons is not None and term[i]:
                infos[i]["termination_reason"] = reasons[i]
        return obs, rew.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def _indices(self, indices: VecEnvIndices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int):
            return [indices]
        return list(indices)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = getattr(self.venv, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        if indices is not None and len(self._indices(indices)) != self.num_envs:
            raise OptionError("set_attr applies to the whole batch (all rows share one env)")
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        idx = self._indices(indices)
        if method_name == "action_masks":
            masks = self.venv.action_masks()
            return [masks[i] for i in idx]
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in idx]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        frames = self.venv.render()
        return list(frames) if frames is not None else [None] * self.num_envs


def make_sb3_vec_env(env_id: str, num_envs: int = 8, seed: int | None = None,
                     **kwargs: Any) -> SB3VecEnv:
    """``gym.make_vec(env_id, num_envs, vectorization_mode="vector_entry_point", **kwargs)``
    wrapped for SB3 (seeded: row ``i`` gets ``seed + i`` at the first reset)."""
    import gymnasium as gym

    venv = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point",
                        **kwargs)
    out = SB3VecEnv(venv.unwrapped if hasattr(venv, "unwrapped") else venv)
    if seed is not None:
        out.seed(seed)
    return out
