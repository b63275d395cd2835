"""Rendering: the paper-style panels (modes with DoS intervals, states, encoder/decoder ranges)
of the episode so far, drawn by :func:`swq_gym.plotting.panels`.

``rgb_array`` draws on a private Agg canvas (no pyplot state, no backend switch) and returns an
``H x W x 3`` uint8 array; ``human`` draws into a pyplot window when the backend is interactive
and saves to ``render_path`` when one is given (on a headless backend without a path it draws
nothing and says so once, as a Python warning).
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np

from ..loop import Trace

#: Figure size (inches) and resolution of rendered frames.
FIGSIZE = (12.0, 3.6)
DPI = 80


def trace_rgb(trace: Trace, title: str = "") -> np.ndarray:
    """The panels of ``trace`` as an ``H x W x 3`` uint8 array."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from ..plotting import panels

    fig = Figure(figsize=FIGSIZE, dpi=DPI)
    canvas = FigureCanvasAgg(fig)
    axes = np.atleast_1d(fig.subplots(1, 3))
    panels(trace, title=title, axes=axes)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def _interactive_backend() -> bool:
    import matplotlib

    try:
        from matplotlib.backends import BackendFilter, backend_registry

        headless = set(backend_registry.list_builtin(BackendFilter.NON_INTERACTIVE))
    except ImportError:  # pragma: no cover - matplotlib < 3.9
        headless = {"agg", "cairo", "pdf", "pgf", "ps", "svg", "template"}
    return matplotlib.get_backend().lower() not in {b.lower() for b in headless}


class HumanRenderer:
    """A pyplot window (interactive backends) and/or a PNG at ``path``, redrawn per call."""

    def __init__(self, path: str | Path | None) -> None:
        self.path = None if path is None else Path(path)
        self.fig: Any = None
        self._warned = False

    def __call__(self, trace: Trace, title: str = "") -> None:
        import matplotlib.pyplot as plt

        from ..plotting import panels

        interactive = _interactive_backend()
        if not interactive and self.path is None:
            if not self._warned:
                warnings.warn("render_mode='human' on a non-interactive matplotlib backend: pass "
                              "render_path=... to save the frames", stacklevel=3)
                self._warned = True
            return
        if self.fig is None:
            self.fig = plt.figure(figsize=FIGSIZE) if interactive else None
        fig = self.fig
        if fig is None:
            from matplotlib.figure import Figure

            fig = Figure(figsize=FIGSIZE, dpi=DPI)
        fig.clear()
        panels(trace, title=title, axes=np.atleast_1d(fig.subplots(1, 3)))
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            from .._io import atomic_savefig

            atomic_savefig(fig, self.path, dpi=DPI)
        if interactive:
            plt.pause(0.001)

    def close(self) -> None:
        if self.fig is not None:
            import matplotlib.pyplot as plt

            plt.close(self.fig)
            self.fig = None

    def __getstate__(self) -> dict[str, Any]:
        return {"path": self.path, "fig": None, "_warned": self._warned}


class RenderedEnvMixin:
    """``trace()``, ``render()`` and ``close()`` shared by the attacker and defender envs: both
    keep one row of an env core (``self._core``), a ``render_mode`` and, for ``"human"``, a
    :class:`HumanRenderer`. ``_role`` names the agent in the figure title."""

    _role = "agent"
    _core: Any
    cfg: Any
    render_mode: str | None
    _human: HumanRenderer | None

    def trace(self) -> Any:
        """The :class:`~swq_gym.loop.Trace` of the episode so far."""
        return self._core.trace(0)

    def render(self) -> np.ndarray | None:
        import gymnasium as gym

        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode (pass render_mode=... to "
                            "gym.make)")
            return None
        if self._core.loops[0] is None:
            raise RuntimeError("call reset() before render()")
        title = f"{self.cfg.strategy} {self._role} on system {self.cfg.system.name}"
        if self.render_mode == "rgb_array":
            return trace_rgb(self._core.trace(0), title)
        assert self._human is not None
        self._human(self._core.trace(0), title)
        return None

    def close(self) -> None:
        if self._human is not None:
            self._human.close()
