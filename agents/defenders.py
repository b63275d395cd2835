"""Scripted switching policies for the defender env (``SwqDefenderEnv``; action 1 = switch the
plant to the demanded mode at ``t_k``, masked unless the dwell time has passed and the demand
differs from the plant's mode)."""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from .base import ScriptedPolicy


class FixedDwell(ScriptedPolicy):
    """Switches to the demanded mode once ``dwell`` seconds have passed since the last switch
    (default ``dwell_factor * tau_d`` with ``dwell_factor = 1.25``: a fixed dwell with margin
    over the least one). Reads ``since_switch``."""

    side = "defender"
    name = "fixed-dwell"

    def __init__(self, dwell: float | None = None, dwell_factor: float = 1.25) -> None:
        super().__init__()
        if dwell is not None and not dwell > 0:
            raise ValueError(f"fixed-dwell defender: dwell must be > 0 s, got {dwell}")
        if not dwell_factor >= 1.0:
            raise ValueError(f"fixed-dwell defender: dwell_factor must be >= 1, got "
                             f"{dwell_factor}")
        self.dwell, self.dwell_factor = dwell, dwell_factor
        self._since = -1

    def bind(self, env: Any) -> FixedDwell:
        super().bind(env)
        self._since = self.index("since_switch")
        return self

    def act_row(self, obs: np.ndarray, mask: np.ndarray, st: dict[str, Any]) -> int:
        if self._since < 0:
            raise RuntimeError("call bind(env) before predict")
        dwell = self.dwell if self.dwell is not None else self.dwell_factor * self.tau_d
        return int(float(obs[self._since]) * self.tau_d >= dwell - 1e-9)


class Corollary1Aligned(ScriptedPolicy):
    """Corollary 1's sampling-aligned switching: switch at the first sampling instant after
    ``t_s + tau_d`` at which a different mode is demanded, i.e. whenever the mask allows."""

    side = "defender"
    name = "corollary1"

    def act_row(self, obs: np.ndarray, mask: np.ndarray, st: dict[str, Any]) -> int:
        return 1


class AttackAwareDeferral(ScriptedPolicy):
    """Postpones a demanded switch while recent packets are lost: it switches (when the mask
    allows) only if the last ``window`` packets all arrived (the last ACK of the defender
    observation: ``ack_t-1``, or ``ack`` with ``obs="full"``; strategies with ACK: S1-S3), but
    never defers more than
    ``max_defer`` periods in a row (the lag cost grows). Without an ``ack`` feature (S4, no
    ACK) it behaves like :class:`Corollary1Aligned`."""

    side = "defender"
    name = "attack-aware"

    def __init__(self, window: int = 3, max_defer: int = 40) -> None:
        super().__init__()
        if int(window) != window or window < 1:
            raise ValueError(f"attack-aware defender: window must be an integer >= 1, got "
                             f"{window}")
        if int(max_defer) != max_defer or max_defer < 0:
            raise ValueError(f"attack-aware defender: max_defer must be >= 0, got {max_defer}")
        self.window, self.max_defer = int(window), int(max_defer)
        self._ack = -1

    def bind(self, env: Any) -> AttackAwareDeferral:
        super().bind(env)
        self._ack = last_ack_index(self)
        return self

    def new_row(self, i: int) -> dict[str, Any]:
        return {"k": 0, "acks": deque([1.0] * self.window, maxlen=self.window), "deferred": 0}

    def act_row(self, obs: np.ndarray, mask: np.ndarray, st: dict[str, Any]) -> int:
        if self._ack >= 0:
            st["acks"].append(float(obs[self._ack]))
        if not mask[1]:
            st["deferred"] = 0
            return 0
        if self._ack < 0 or min(st["acks"]) > 0.5 or st["deferred"] >= self.max_defer:
            st["deferred"] = 0
            return 1
        st["deferred"] += 1
        return 0


def last_ack_index(policy: ScriptedPolicy) -> int:
    """Where the last packet's ACK is in the bound env's observation (``ack_t-1`` of the
    realistic preset, ``ack`` of the full one), or -1 without ACK (S4)."""
    for name in ("ack_t-1", "ack"):
        if policy.has(name):
            return policy.feature_names.index(name)
    return -1


class HoldWhileJammed(ScriptedPolicy):
    """Holds a demanded switch while the channel is jammed: when the mask allows a switch it
    switches only if the last ``window`` packets (default 1: the last one) were acknowledged,
    and waits as long as it takes otherwise (no cap, unlike :class:`AttackAwareDeferral`). It
    reads nothing but its own channel's ACKs (``ack_t-1 .. ack_t-window`` of the realistic
    observation; with ``obs="full"`` it keeps the ACKs of ``ack`` itself). Without ACK (S4) it
    cannot see the channel and switches as soon as allowed."""

    side = "defender"
    name = "hold-while-jammed"

    def __init__(self, window: int = 1) -> None:
        super().__init__()
        if isinstance(window, bool) or int(window) != window or window < 1:
            raise ValueError(f"hold-while-jammed defender: window must be an integer >= 1, got "
                             f"{window}")
        self.window = int(window)
        self._acks: list[int] = []
        self._last = -1

    def bind(self, env: Any) -> HoldWhileJammed:
        super().bind(env)
        self._last = last_ack_index(self)
        names = [f"ack_t-{j}" for j in range(1, self.window + 1)]
        self._acks = [self.feature_names.index(n) for n in names] if all(
            self.has(n) for n in names) else []
        return self

    def new_row(self, i: int) -> dict[str, Any]:
        return {"k": 0, "acks": deque([1.0] * self.window, maxlen=self.window)}

    def act_row(self, obs: np.ndarray, mask: np.ndarray, st: dict[str, Any]) -> int:
        if self._last < 0:
            return 1
        if self._acks:
            clear = all(float(obs[j]) > 0.5 for j in self._acks)
        else:
            st["acks"].append(float(obs[self._last]))
            clear = min(st["acks"]) > 0.5
        return int(bool(mask[1]) and clear)


class NeverSwitch(ScriptedPolicy):
    """Holds the plant's mode forever (the baseline that never tracks the demand)."""

    side = "defender"
    name = "never"

    def act_row(self, obs: np.ndarray, mask: np.ndarray, st: dict[str, Any]) -> int:
        return 0
