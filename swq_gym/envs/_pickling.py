"""Pickling envs whose core objects hold unpicklable helpers.

:class:`~swq_gym.loop.ClosedLoop` keeps its :class:`~swq_gym.strategies.StrategySpec` (whose
``build`` is a lambda) and the per-system :class:`~swq_gym.flows.Flows` cache (whose
``lru_cache`` wraps bound methods); neither pickles. Both are derived data: a spec is looked up
again by name and the flows are rebuilt from the system. A preset system goes back to the
process's shared preset object (:func:`~swq_gym.envs.config.preset`), whose strategy constants
are cached. The env's whole ``__dict__`` goes
through one private pickler so that shared objects (the env's ``np_random`` and the rows'
generators) stay shared after a round trip.
"""

from __future__ import annotations

import io
import pickle
from typing import Any

from .. import strategies
from ..flows import Flows
from ..loop import flows_for
from ..model import SwitchedSystem
from ..strategies import StrategySpec
from .config import is_preset, preset


class _Pickler(pickle.Pickler):
    def reducer_override(self, obj: Any) -> Any:
        if isinstance(obj, Flows):
            return flows_for, (obj.system,)
        if isinstance(obj, StrategySpec):
            return strategies.spec, (obj.name,)
        if isinstance(obj, SwitchedSystem) and is_preset(obj):
            return preset, (obj.name,)  # keeps the per-system constant caches warm
        return NotImplemented


def dumps(obj: Any) -> bytes:
    buf = io.BytesIO()
    _Pickler(buf, protocol=pickle.HIGHEST_PROTOCOL).dump(obj)
    return buf.getvalue()


def loads(data: bytes) -> Any:
    return pickle.loads(data)  # noqa: S301 - our own payload, produced by dumps() above


class PicklableEnvMixin:
    """``__getstate__`` / ``__setstate__`` through :func:`dumps` (pickle and deepcopy work)."""

    def __getstate__(self) -> dict[str, Any]:
        return {"swq_payload": dumps(self.__dict__)}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(loads(state["swq_payload"]))
