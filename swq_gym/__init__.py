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
from .errors import PluginError as _PluginError  # noqa: E402
from .strategies import plugins as _plugins  # noqa: E402

try:
    _plugins.discover()  # entry points and SWQ_GYM_PLUGINS (docs/plugins.md); their ids too
except _PluginError as _exc:
    import os as _os
    import sys as _sys

    if _os.path.basename(_sys.argv[0]) == "swq-gym":  # the CLI's form: a message, status 2
        print(f"swq-gym: error: {_exc}", file=_sys.stderr)
        raise SystemExit(2) from None
    raise
