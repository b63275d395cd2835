"""swq-gym: DoS attacks on networked switched systems with quantized feedback.

``swq_gym.systems.get("A")`` gives the paper's Example A; ``swq_gym.simulate(...)`` runs a closed
loop and returns a :class:`~swq_gym.loop.Trace`.
``swq_gym.set_blas_threads(n)`` sets the BLAS/OpenMP thread limit of the entry points (one
thread by default; ``None``: leave the threads alone; :mod:`swq_gym._blas`).
"""

from __future__ import annotations

from . import systems
from ._blas import set_blas_threads
from .loop import ClosedLoop, Trace, simulate
from .model import SwitchedSystem

__all__ = ["ClosedLoop", "SwitchedSystem", "Trace", "set_blas_threads", "simulate", "systems"]
__version__ = "0.1.0"
from . import envs  # noqa: E402, F401  (registers the Gymnasium ids)
