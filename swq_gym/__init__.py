"""swq-gym: DoS attacks on networked switched systems with quantized feedback.

``swq_gym.systems.get("A")`` gives the paper's Example A; ``swq_gym.simulate(...)`` runs a closed
loop and returns a :class:`~swq_gym.loop.Trace`.
"""

from __future__ import annotations

from . import systems
from .loop import ClosedLoop, Trace, simulate
from .model import SwitchedSystem

__all__ = ["ClosedLoop", "SwitchedSystem", "Trace", "simulate", "systems"]
__version__ = "0.1.0"
from . import envs  # noqa: E402, F401  (registers the Gymnasium ids)
from .strategies import plugins as _plugins  # noqa: E402

_plugins.discover()  # entry points and SWQ_GYM_PLUGINS (docs/plugins.md); their ids too
