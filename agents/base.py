"""The common shell of every scripted policy: SB3's ``predict`` interface, masks, per-row state.

A scripted policy is driven exactly like an SB3 model::

    action, state = policy.predict(obs, action_masks=env.action_masks())

``obs`` may be one observation ``(d,)`` or a batch ``(B, d)``; ``action_masks`` (optional) is
``(2,)`` or ``(B, 2)`` booleans (sb3-contrib's convention). A masked action is never returned:
a policy that wants a forbidden action 1 returns 0 instead (0 is always allowed in our envs).
Policies that need the layout of the observation (feature names), the sampling period or the
budget read them from the env in :meth:`ScriptedPolicy.bind`; the evaluator calls ``bind(env)``
before the first episode. ``reset(seed)`` starts a new episode (and reseeds a stochastic
policy); ``episode_start`` (SB3 convention) resets the rows where it is true.
"""

from __future__ import annotations

from typing import Any

import numpy as np


class ScriptedPolicy:
    """Base class: subclasses implement :meth:`act_row` (one row, its mutable state dict)."""

    #: "attacker" or "defender": which env the policy drives.
    side = "attacker"
    name = "scripted"

    def __init__(self) -> None:
        self._rows: list[dict[str, Any]] = []
        self._seed: int | None = None
        self.feature_names: tuple[str, ...] = ()
        self.tau_s = 0.05
        self.tau_d = 1.0
        self.horizon = 600
        self.budget: Any = None

    # ------------------------------------------------------------------ env binding
    def bind(self, env: Any) -> ScriptedPolicy:
        """Read the observation layout, ``tau_s``, ``tau_d``, the horizon and the budget."""
        u = getattr(env, "unwrapped", env)
        self.feature_names = tuple(getattr(u, "feature_names", ()))
        cfg = getattr(u, "cfg", None)
        if cfg is not None:
            self.tau_s, self.tau_d = float(cfg.tau_s), float(cfg.tau_d)
            self.horizon, self.budget = int(cfg.horizon), cfg.budget
        self._rows = []
        return self

    def index(self, name: str) -> int:
        """Position of a named feature (``env.unwrapped.feature_names``), or a clear error."""
        try:
            return self.feature_names.index(name)
        except ValueError:
            raise ValueError(
                f"{type(self).__name__} needs the observation feature {name!r}; the bound env "
                f"has {list(self.feature_names) or 'none (call bind(env) first)'}") from None

    def has(self, name: str) -> bool:
        return name in self.feature_names

    # ------------------------------------------------------------------ episodes
    def reset(self, seed: int | None = None) -> None:
        """Start a new episode in every row (``seed`` reseeds stochastic policies)."""
        self._seed = seed
        self._rows = []

    def new_row(self, i: int) -> dict[str, Any]:
        """Fresh per-row state (subclasses add their own keys)."""
        return {"k": 0}

    def _row(self, i: int) -> dict[str, Any]:
        while len(self._rows) <= i:
            self._rows.append(self.new_row(len(self._rows)))
        return self._rows[i]

    def act_row(self, obs: np.ndarray, mask: np.ndarray, st: dict[str, Any]) -> int:
        raise NotImplementedError

    # ------------------------------------------------------------------ SB3 interface
    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True,
                action_masks: Any = None) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation, dtype=np.float32)
        single = obs.ndim == 1
        obs2 = obs.reshape(1, -1) if single else obs
        B = obs2.shape[0]
        if action_masks is None:
            masks = np.ones((B, 2), dtype=bool)
        else:
            masks = np.asarray(action_masks, dtype=bool).reshape(B, -1)
        if episode_start is not None:
            starts = np.asarray(episode_start, dtype=bool).reshape(-1)
            for j in np.flatnonzero(starts).tolist():
                if j < len(self._rows):
                    self._rows[j] = self.new_row(j)
        out = np.zeros(B, dtype=np.int64)
        for i in range(B):
            st = self._row(i)
            a = int(self.act_row(obs2[i], masks[i], st))
            if not masks[i, a]:
                a = 0
            out[i] = a
            st["k"] += 1
        return (out[:1].reshape(()) if single else out), state

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"
