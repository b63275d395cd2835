"""swq-gym: DoS attacks on networked switched systems with quantized feedback.

``swq_gym.systems.get("A")`` gives the paper's Example A; ``swq_gym.simulate(...)`` runs a closed
loop and returns a :class:`~swq_gym.loop.Trace`.
``swq_gym.set_blas_threads(n)`` sets the BLAS/OpenMP thread limit of the entry points (one
thread by default; ``None``: leave the threads alone; :mod:`swq_gym._blas`).

Importing the package is cheap (``swq-gym --help`` must be quick): the names above load their
modules on first use, and the Gymnasium ids are registered as soon as gymnasium is imported
(now, if it already is; else by :class:`_RegisterWithGymnasium`, right after gymnasium's own
import), so ``gym.make("SwqDoS-Strategy1-v0")`` works after ``import swq_gym`` whichever of the
two was imported first.
"""

from __future__ import annotations

import importlib
import sys
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from . import systems
    from ._blas import set_blas_threads
    from .loop import ClosedLoop, Trace, simulate
    from .model import SwitchedSystem

__all__ = ["ClosedLoop", "SwitchedSystem", "Trace", "set_blas_threads", "simulate", "systems"]
__version__ = "0.1.0"

#: Where each public name lives (loaded on first use).
_LAZY = {"ClosedLoop": "loop", "Trace": "loop", "simulate": "loop", "SwitchedSystem": "model",
         "set_blas_threads": "_blas"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    if name in ("systems", "envs", "strategies"):
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


class _RegisterWithGymnasium:
    """A meta-path finder (importlib's protocol; not importing ``importlib.abc``, which costs
    a tenth of a second) that registers the ids (imports :mod:`swq_gym.envs`) right after
    gymnasium's import runs: it finds gymnasium's module spec with the other finders and wraps
    its loader."""

    def find_spec(self, name: str, path: Any = None, target: Any = None) -> Any:
        if name != "gymnasium":
            return None
        if self in sys.meta_path:
            sys.meta_path.remove(self)  # once
        for finder in sys.meta_path:
            spec = finder.find_spec(name, path, target) if hasattr(finder, "find_spec") \
                else None
            if spec is not None:
                if spec.loader is not None:
                    spec.loader = _ThenRegister(spec.loader)  # type: ignore[assignment]
                return spec
        return None


class _ThenRegister:
    """gymnasium's own loader, then the registration."""

    def __init__(self, loader: Any) -> None:
        self.loader = loader

    def __getattr__(self, name: str) -> Any:  # resource readers and the like
        return getattr(self.loader, name)

    def create_module(self, spec: Any) -> Any:
        return self.loader.create_module(spec)

    def exec_module(self, module: Any) -> None:
        self.loader.exec_module(module)
        importlib.import_module(".envs", __name__)


if "gymnasium" in sys.modules:
    from . import envs  # noqa: F401  (registers the Gymnasium ids)
elif not any(isinstance(f, _RegisterWithGymnasium) for f in sys.meta_path):
    sys.meta_path.insert(0, _RegisterWithGymnasium())
