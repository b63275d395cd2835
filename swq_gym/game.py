"""The two-player game: a DoS attacker against the plant operator, with PettingZoo's APIs.

>>> from swq_gym import game
>>> env = game.parallel_env(strategy="S1", t_end=2.0)
>>> obs, infos = env.reset(seed=0)
>>> actions = {a: 0 for a in env.agents}
>>> obs, rewards, terms, truncs, infos = env.step(actions)

:func:`parallel_env` (Parallel API) and :func:`env` (AEC API, the attacker moves first each
period) wrap the defender env (:class:`~swq_gym.envs.defender.SwqDefenderEnv`) with the game's
attacker in place of its scripted opponent. Each sampling period both players act at ``t_k``:

| agent | action ``Discrete(2)`` | observation ``Dict`` |
|---|---|---|
| ``"attacker"`` | 1: jam the packet of ``t_k`` (period ``[t_k, t_{k+1})``) | ``observation``: the attacker env's ``full`` features (state, plant and controller modes, ranges, budget left); ``action_mask`` ``[1, budget allows a jam]`` |
| ``"defender"`` | 1: switch the plant to the demanded mode at ``t_k`` | ``observation``: the defender env's features; ``action_mask`` ``[1, dwell time kept and another mode demanded]`` |

A masked action is replaced by 0 and flagged in ``infos[agent]["blocked"]`` (PettingZoo's
convention: masks in the observation dict, as in its classic games). **Rewards are zero-sum**:
the defender gets the defender env's reward (by default minus the attack's excess log growth
and the lag of the period, ``-state_weight (g_k - g'_k) - lag_weight tau_s lag_k - ...``; see
:class:`~swq_gym.envs.defender.SwqDefenderEnv`), the attacker its negative.
Both players see the episode end together: terminated when the loop stops (divergence or a
range over/underflow), truncated at ``t_end / tau_s`` periods. Keywords are the defender env's
(``t_end``, budget, mission, weights, ...) except ``attacker``, which is a player here.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from .envs.defender import SwqDefenderEnv
from .envs.rows import attacker_obs
from .errors import OptionError

try:
    from pettingzoo import ParallelEnv
    from pettingzoo.utils.conversions import parallel_to_aec
except ImportError as _e:  # pragma: no cover - pettingzoo is a dependency
    raise ImportError("swq_gym.game needs PettingZoo: pip install pettingzoo") from _e

AGENTS = ("attacker", "defender")


class _Player:
    """The defender env's opponent slot, filled by the game's attacker each period."""

    def __init__(self) -> None:
        self.want = np.zeros(1, dtype=bool)

    def act(self, core: Any, rows: np.ndarray) -> np.ndarray:
        return self.want.copy()


class SwqDoSGame(ParallelEnv):  # type: ignore[misc]
    """The attacker-defender game (see the module docstring)."""

    metadata = {"name": "swq_dos_game_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(self, strategy: str = "S1", **env_kwargs: Any) -> None:
        if "attacker" in env_kwargs:
            raise OptionError("the game's attacker is a player: drop the 'attacker' keyword "
                              "(it sets the defender env's scripted opponent)")
        self._player = _Player()
        self._env = SwqDefenderEnv(strategy, attacker=self._player, **env_kwargs)
        core = self._env.rows
        self._attacker_obs = attacker_obs(core, "full", float(
            env_kwargs.get("state_scale", 1e-3)))
        fa = self._attacker_obs.features
        mask = spaces.Box(0, 1, (2,), dtype=np.int8)
        self._obs_spaces = {
            "attacker": spaces.Dict({"observation": spaces.Box(fa.low, fa.high,
                                                               dtype=np.float32),
                                     "action_mask": mask}),
            "defender": spaces.Dict({"observation": self._env.observation_space,
                                     "action_mask": mask}),
        }
        self._act_spaces = {a: spaces.Discrete(2) for a in AGENTS}
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        self.horizon = int(core.cfg.horizon)
        self.strategy = core.cfg.strategy
        self._k = 0
        self._dobs: np.ndarray | None = None

    def observation_space(self, agent: str) -> spaces.Space[Any]:
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space[Any]:
        return self._act_spaces[agent]

    # ------------------------------------------------------------------ observations
    def _observe(self) -> dict[str, dict[str, np.ndarray]]:
        core = self._env.rows
        att = np.asarray(self._attacker_obs(0), dtype=np.float32)
        assert self._dobs is not None
        return {
            "attacker": {"observation": att,
                         "action_mask": np.array([1, int(core.allowed_jam()[0])], np.int8)},
            "defender": {"observation": self._dobs,
                         "action_mask": self._env.action_masks().astype(np.int8)},
        }

    def reset(self, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
        # ``options``: PettingZoo's reset signature; the game has none, so it has no effect
        self._dobs, info = self._env.reset(seed=seed)
        self._k = 0
        self.agents = list(AGENTS)
        return self._observe(), {a: dict(info) for a in AGENTS}

    def step(self, actions: dict[str, Any]) -> tuple[dict[str, Any], dict[str, float],
                                                     dict[str, bool], dict[str, bool],
                                                     dict[str, Any]]:
        if not self.agents:
            raise RuntimeError("the episode has ended: call reset()")
        missing = [a for a in AGENTS if a not in actions]
        if missing:
            raise OptionError(f"step needs an action for every agent; missing {missing}")
        obs = self._observe()
        a_att = int(actions["attacker"])
        a_def = int(actions["defender"])
        for name, a in (("attacker", a_att), ("defender", a_def)):
            if a not in (0, 1):
                raise OptionError(f"{name}'s action must be 0 or 1, got {actions[name]!r}")
        blocked_att = a_att == 1 and not obs["attacker"]["action_mask"][1]
        self._player.want[0] = a_att == 1 and not blocked_att
        self._dobs, r, term, _, info = self._env.step(a_def)
        self._k += 1
        trunc = self._k >= self.horizon
        reward = float(r)
        infos = {a: dict(info) for a in AGENTS}
        infos["attacker"]["blocked"] = bool(blocked_att)
        infos["defender"]["blocked"] = bool(info.get("switch_blocked", False))
        rewards = {"attacker": -reward, "defender": reward}
        terms = {a: bool(term) for a in AGENTS}
        truncs = {a: bool(trunc and not term) for a in AGENTS}
        out = self._observe()
        if term or trunc:
            self.agents = []
        return out, rewards, terms, truncs, infos

    def state(self) -> np.ndarray:
        """The global view: both players' observations side by side."""
        o = self._observe()
        return np.concatenate([o["attacker"]["observation"], o["defender"]["observation"]])

    def close(self) -> None:
        self._env.close()


def parallel_env(strategy: str = "S1", **env_kwargs: Any) -> SwqDoSGame:
    """The game with PettingZoo's Parallel API (both players act each period)."""
    return SwqDoSGame(strategy, **env_kwargs)


def env(strategy: str = "S1", **env_kwargs: Any) -> Any:
    """The game with PettingZoo's AEC API (``parallel_to_aec``: the attacker, then the
    defender, each period; the period runs when both have acted)."""
    return parallel_to_aec(parallel_env(strategy, **env_kwargs))
