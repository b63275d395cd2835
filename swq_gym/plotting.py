"""Paper-style panels: modes with DoS intervals, state trajectories, encoder/decoder ranges."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .loop import Trace


def _figure(n_panels: int, width: float = 15.0, height: float = 4.0) -> tuple[Any, Any]:
    import matplotlib

    if matplotlib.get_backend().lower() not in ("agg", "module://matplotlib_inline.backend_inline"):
        try:
            matplotlib.use("Agg")
        except Exception:  # pragma: no cover - interactive sessions
            pass
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, n_panels, figsize=(width, height))
    return fig, np.atleast_1d(axes)


def shade_dos(ax: Any, trace: Trace, label: bool = True) -> None:
    t_end = trace.t[-1]
    first = label
    for h, e in zip(trace.dos.starts, trace.dos.ends):
        if h > t_end:
            break
        ax.axvspan(h, min(e, t_end) if e > h else h + 0.1 * trace.system.tau_s,
                   color="tab:red", alpha=0.18, lw=0, label="DoS" if first else None)
        first = False


def pick_zoom(trace: Trace) -> tuple[float, float] | None:
    """An attack interval worth magnifying: one containing a switch, else the longest."""
    if trace.dos.n_attacks == 0:
        return None
    tau = trace.system.tau_s
    best = None
    for h, e in zip(trace.dos.starts, trace.dos.ends):
        if h >= trace.t[-1]:
            break
        if np.any((trace.switching.times >= h) & (trace.switching.times < e)):
            best = (h, e)
            break
    if best is None:
        i = int(np.argmax(trace.dos.lengths))
        best = (float(trace.dos.starts[i]), float(trace.dos.ends[i]))
    return (max(0.0, best[0] - 4 * tau), min(float(trace.t[-1]), best[1] + 6 * tau))


def range_panel(ax: Any, trace: Trace) -> None:
    """E^e and E^d on a log scale (a single E_k for S4-TT, whose two sides run one clock)."""
    t = trace.t
    if trace.strategy == "S4-TT":
        ax.semilogy(t, trace.enc_range, lw=1.6, label=r"$E_k$")
        ax.set_title(r"quantization parameter $E_k$")
    else:
        ax.semilogy(t, trace.enc_range, lw=1.6, label=r"$E_k^e$")
        ax.semilogy(t, trace.dec_range, lw=1.0, ls="--", label=r"$E_k^d$")
        ax.set_title(r"quantizer ranges $E_k^e$, $E_k^d$")
    ax.semilogy(t, trace.norms, lw=0.8, color="0.4", alpha=0.7, label=r"$\|x(t_k)\|$")
    sat = trace.saturated
    if np.any(sat):
        ax.scatter(t[sat], trace.norms[sat], s=10, color="k", marker="x", zorder=5,
                   label=f"saturation ({int(sat.sum())})")
    shade_dos(ax, trace, label=False)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("range, state norm (log)")
    ax.legend(loc="upper right", fontsize=8)


def save_example_b(traces: dict[str, Trace], path: str | Path, note: str = "") -> Path:
    """Example B as the paper draws it: the switching signal and DoS once, then state and
    quantization parameters for each strategy."""
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    names = list(traces)
    fig, axes = _figure(1 + len(names), width=4.2 * (1 + len(names)), height=6.5)
    plt.close(fig)
    fig = plt.figure(figsize=(4.2 * (1 + len(names)), 6.5))
    gs = fig.add_gridspec(2, 1 + len(names))
    first = traces[names[0]]
    ax = fig.add_subplot(gs[:, 0])
    ax.step(first.t, first.sigma + 1, where="post", lw=1.6, label=r"$\sigma$")
    shade_dos(ax, first)
    ax.set_yticks(range(1, first.system.n_modes + 1))
    ax.set_title("switching signal and DoS (Example B)")
    ax.set_xlabel("t (s)")
    ax.legend(fontsize=8)
    for j, name in enumerate(names):
        tr = traces[name]
        ax = fig.add_subplot(gs[0, j + 1])
        for i in range(tr.x.shape[1]):
            ax.plot(tr.t, tr.x[:, i], lw=1.2, label=f"$x_{i + 1}$")
        shade_dos(ax, tr, label=False)
        ax.set_title(f"{name}: state trajectories")
        ax.set_xlabel("t (s)")
        ax.set_ylabel(r"state $x_i(t)$")
        ax.legend(fontsize=8)
        range_panel(fig.add_subplot(gs[1, j + 1]), tr)
    if note:
        fig.text(0.5, 0.005, note, ha="center", va="bottom", fontsize=8, style="italic")
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    from ._io import atomic_savefig

    atomic_savefig(fig, path, dpi=100)
    plt.close(fig)
    return path


def panels(trace: Trace, title: str = "", note: str = "", zoom: tuple[float, float] | None =
           None, axes: Any = None) -> Any:
    """Draw the three panels of the paper's figures; returns the figure."""
    if axes is None:
        fig, axes = _figure(3)
    else:
        fig = axes[0].figure
    t = trace.t
    ax = axes[0]
    ax.step(t, trace.sigma + 1, where="post", label=r"plant $\sigma$", lw=1.6)
    ax.step(t, trace.sigma_hat + 1, where="post", label=r"controller $\hat\sigma$", lw=1.2,
            ls="--")
    shade_dos(ax, trace)
    ax.set_yticks(range(1, trace.system.n_modes + 1))
    ax.set_xlabel("t (s)")
    ax.set_ylabel("mode")
    ax.set_title("switching signal and DoS attack")
    ax.legend(loc="upper right", fontsize=8)
    ax = axes[1]
    for j in range(trace.x.shape[1]):
        ax.plot(t, trace.x[:, j], lw=1.2, label=f"$x_{j + 1}$")
    shade_dos(ax, trace, label=False)
    ax.set_xlabel("t (s)")
    ax.set_ylabel(r"state $x_i(t)$")
    ax.set_title("state trajectories")
    ax.legend(loc="upper right", fontsize=8, ncol=2)
    ax = axes[2]
    range_panel(ax, trace)
    zoom = zoom if zoom is not None else pick_zoom(trace)
    if zoom is not None:
        ins = ax.inset_axes([0.08, 0.08, 0.42, 0.4])
        sel = (t >= zoom[0]) & (t <= zoom[1])
        ins.semilogy(t[sel], trace.enc_range[sel], lw=1.6)
        ins.semilogy(t[sel], trace.dec_range[sel], lw=1.0, ls="--")
        for h, e in zip(trace.dos.starts, trace.dos.ends):
            if e >= zoom[0] and h <= zoom[1]:
                ins.axvspan(max(h, zoom[0]), min(e, zoom[1]), color="tab:red", alpha=0.18, lw=0)
        ins.set_title(f"zoom [{zoom[0]:.2f}, {zoom[1]:.2f}] s", fontsize=7)
        ins.tick_params(labelsize=6)
    if title:
        fig.suptitle(title)
    if note:
        fig.text(0.5, 0.005, note, ha="center", va="bottom", fontsize=8, style="italic")
    fig.tight_layout(rect=(0, 0.04, 1, 0.95))
    return fig


def save_panels(trace: Trace, path: str | Path, **kw: Any) -> Path:
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = panels(trace, **kw)
    from ._io import atomic_savefig

    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)
    return path
