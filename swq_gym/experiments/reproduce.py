"""The paper's panels, drawn with the paper's settings and seeded schedules (``swq-gym
reproduce`` and the demo). One run per panel through :func:`swq_gym.loop.simulate`; the trace,
its summary and the figure are written beside each other."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from .. import paper
from .._io import atomic_write_text
from ..loop import simulate
from ..scenarios import paper_scenario


def _panel_scenario(example: str, strategy: str, seed: int, t_end: float):
    """The seeded scenario of a paper panel (:func:`swq_gym.scenarios.paper_scenario`)."""
    return paper_scenario(example, strategy, seed, t_end)


def reproduce_panel(example: str, strategy: str, out: Path, seed: int = 0,
                    t_end: float | None = None) -> dict[str, Any]:
    """Draw one of the paper's panels with the paper's settings and seeded schedules."""
    from ..plotting import save_panels

    t_end = paper.T_END_DEFAULT[example] if t_end is None else t_end
    system, st, sc = _panel_scenario(example, strategy, seed, t_end)
    tr = simulate(system, strategy, st["N"], t_end, sc.switching, sc.dos,
                  **paper.strategy_options(strategy, st))
    stem = f"example{example}_{strategy}"
    out.mkdir(parents=True, exist_ok=True)
    settings_txt = ", ".join(f"{k}={v}" for k, v in st.items())
    note = (f"Paper settings ({settings_txt}; n0={paper.N0_DEFAULT}, kappa={paper.KAPPA_DEFAULT}"
            f" s, not printed). The paper gives no exact schedules: {sc.description}.")
    fig = save_panels(tr, out / f"{stem}.png", title=f"Strategy {strategy} in Example {example}",
                      note=note)
    tr.save(out / f"{stem}.npz")
    summary = tr.summary() | {"scenario": sc.description, "settings": st, "figure": str(fig)}
    atomic_write_text(out / f"{stem}.json", json.dumps(summary, indent=2))
    return summary


def reproduce_example_b(out: Path, seed: int = 0, t_end: float | None = None) -> dict[str, Any]:
    """Example B: one switching/DoS pattern, Strategy 3 and both Strategy 4 variants."""
    from ..plotting import save_example_b

    t_end = paper.T_END_DEFAULT["B"] if t_end is None else t_end
    traces = {}
    for strategy in ("S3", "S4-TT", "S4-ET"):
        system, st, sc = _panel_scenario("B", strategy, seed, t_end)
        traces[strategy] = simulate(system, strategy, st["N"], t_end, sc.switching, sc.dos,
                                    **paper.strategy_options(strategy, st))
    out.mkdir(parents=True, exist_ok=True)
    note = (f"Example B settings (N=3, tau_d=2, n_min=10, n_max=4; tau_s = 0.1 and x0 = [1, -1] "
            f"are not printed). Seeded schedule: {sc.description}.")
    fig = save_example_b(traces, out / "exampleB.png", note=note)
    summary: dict[str, Any] = {"figure": str(fig), "scenario": sc.description}
    for k, tr in traces.items():
        tr.save(out / f"exampleB_{k}.npz")
        summary[k] = tr.summary()
    atomic_write_text(out / "exampleB.json", json.dumps(summary, indent=2))
    return summary
