"""The robustness report (beyond the paper): how each strategy's invariants and convergence
degrade as the plant drifts from the model, as the measurement gets noisy, as a disturbance
pushes the state, and what a quantizer range floor buys.

``swq-gym robustness --out docs/robustness.md --figures docs/figures`` (or
:func:`generate_report`) sweeps, for every (example, strategy) panel of the paper
(``swq_gym.paper.SETTINGS``, with the paper's N and budget), each option of
:mod:`swq_gym.robustness` over a grid of levels, a few seeds each, attack-free and under the
panel's random DoS (``swq_gym.scenarios.paper_scenario``), with and without a range floor, and
writes a short Markdown report (a tolerance table and a figure per swept option, the findings)
and, beside it, the per-scenario and per-level tables (:func:`details_path`). Never edit them by
hand; rerun the command.

A run *keeps its invariants* when the quantizer never saturates, encoder and decoder never
disagree at a delivered instant and the run does not stop (divergence or range overflow); it
*converges* when it does not stop and the state is still decaying over the second half of the
horizon (a negative convergence rate, :meth:`swq_gym.loop.Trace.convergence_rate`) or ends
within ``0.1 ||x0||`` (the stabilised threshold of ``swq-gym evaluate``; this admits the
ultimate bound that noise, a disturbance or a range floor leave). A level is *tolerated* when
every run at that level keeps its invariants and, where the nominal runs (level 0, no floor)
all converge, converges too; the tolerance of a strategy is the largest grid level up to which
every level is tolerated.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import paper
from .._types import JSONDict

#: The (example, strategy) panels of the paper, by example.
CASES: tuple[tuple[str, str], ...] = tuple(sorted(paper.SETTINGS, key=lambda c: (
    c[0], ("S1", "S1-cor", "S2", "S3", "S4-TT", "S4-ET").index(c[1]))))
#: The two scenarios of every panel: the same switching signal, with and without its DoS.
SCENARIOS = ("attack-free", "DoS")
#: A run that ends within ``STABLE_FRACTION ||x0||`` converges (as ``swq-gym evaluate``'s
#: stabilised threshold), whatever its rate.
STABLE_FRACTION = 0.1
DEFAULT_PATH = "docs/robustness.md"
DEFAULT_FIGURES = "docs/figures"


@dataclass(frozen=True)
class Sweep:
    """One swept option: its name (a :data:`swq_gym.robustness.OPTIONS` entry), its levels
    (the first is 0, the nominal loop) and the range floors tried, each relative to
    ``||x0||`` (``range_floor = floor * ||x0||``; 0: no floor)."""

    option: str
    levels: tuple[float, ...]
    floors: tuple[float, ...] = (0.0,)


@dataclass(frozen=True)
class Grid:
    """What :func:`run_grid` runs: the panels, the seeds, the sweeps and the horizon (None: the
    paper's horizon for each example, ``paper.T_END_DEFAULT``)."""

    cases: tuple[tuple[str, str], ...] = CASES
    seeds: tuple[int, ...] = (0, 1, 2)
    sweeps: tuple[Sweep, ...] = (
        Sweep("mismatch", (0.0, 1e-12, 1e-6, 1e-4, 1e-3, 1e-2, 5e-2, 0.1, 0.2, 0.5),
              (0.0, 1e-3, 1e-2)),
        Sweep("noise", (0.0, 1e-9, 1e-6, 1e-4, 1e-3, 1e-2, 5e-2), (0.0, 1e-2)),
        Sweep("disturbance", (0.0, 1e-6, 1e-4, 1e-2), (0.0, 1e-2)),
    )
    t_end: float | None = None

    def horizon(self, example: str) -> float:
        """The horizon (s) of the runs on ``example``."""
        return float(self.t_end if self.t_end is not None else paper.T_END_DEFAULT[example])

    def describe(self) -> JSONDict:
        """The grid as data (the report prints it)."""
        return {"cases": [f"{e}/{s}" for e, s in self.cases], "seeds": list(self.seeds),
                "sweeps": {s.option: {"levels": list(s.levels), "floors": list(s.floors)}
                           for s in self.sweeps},
                "t_end": self.t_end}


def quick_grid() -> Grid:
    """A tiny grid (tests, a smoke run): one panel per example family, one seed, 2 s."""
    return Grid(cases=(("B", "S3"), ("C", "S1")), seeds=(0,),
                sweeps=(Sweep("mismatch", (0.0, 1e-4, 1e-2), (0.0, 1e-2)),
                        Sweep("noise", (0.0, 1e-3), (0.0, 1e-2))), t_end=2.0)


@dataclass(frozen=True)
class Record:
    """One run: its panel, scenario, seed, swept option and level, floor (relative to
    ``||x0||``), and what it measured."""

    example: str
    strategy: str
    scenario: str
    seed: int
    option: str
    level: float
    floor: float
    saturations: int
    first_saturation: float  # seconds (NaN: none)
    desyncs: int
    stop_reason: str
    initial_norm: float
    final_norm: float
    max_norm: float
    rate: float  # the trace's convergence rate (1/s): slope of log ||x|| over the second half

    @property
    def invariants_ok(self) -> bool:
        """No saturation, no desync at a delivered instant, no stop."""
        return self.saturations == 0 and self.desyncs == 0 and not self.stop_reason

    @property
    def converging(self) -> bool:
        """Not stopped, and a negative convergence rate or ``||x(t_K)|| <= STABLE_FRACTION
        ||x0||`` (saturations and desyncs allowed)."""
        return not self.stop_reason and (self.rate < 0 or
                                         self.final_norm <= STABLE_FRACTION * self.initial_norm)


def _run_one(example: str, strategy: str, scenario: str, seed: int, t_end: float,
             option: str, level: float, floor: float, setting: Any = None) -> Record:
    """Simulate one run of the grid: the panel's scenario drawn from ``seed`` (or the
    ``(system, settings, scenario)`` of :func:`swq_gym.scenarios.paper_scenario` given as
    ``setting``), and the robustness draws from the same seed."""
    from ..loop import simulate
    from ..robustness import Robustness
    from ..scenarios import paper_scenario
    from ..strategies.base import inf_norm

    system, st, sc = setting if setting is not None else paper_scenario(
        example, strategy, seed, t_end, dos="random" if scenario == "DoS" else "none")
    x0n = inf_norm(system.x0)
    levels: dict[str, Any] = {option: level} if level else {}
    rob = Robustness(**levels, range_floor=floor * x0n)
    # Assumption "initial" for what the encoder reads: ||y_0|| <= ||x_0|| + v
    E0 = x0n + (level if option == "noise" else 0.0)
    tr = simulate(system, strategy, st["N"], t_end, sc.switching, sc.dos, E0=E0,
                  robustness=rob, seed=seed, **paper.strategy_options(strategy, st))
    sat = np.flatnonzero(tr.saturated)
    nrm = tr.norms
    delivered = tr.delivered[: tr.n_steps]
    return Record(example, strategy, scenario, seed, option, float(level), float(floor),
                  int(sat.size), float(tr.t[sat[0]]) if sat.size else math.nan,
                  int(np.sum(delivered & ~tr.uniform[: tr.n_steps])), tr.stop_reason,
                  float(nrm[0]), float(nrm[-1]), float(np.nanmax(nrm)),
                  tr.convergence_rate())


def _task(job: tuple[str, str, str, int, float, tuple[Sweep, ...]]) -> list[Record]:
    """Every run of one (panel, scenario, seed): each sweep's levels times its floors (the
    scenario drawn once; the nominal run, level 0 without a floor, once)."""
    from ..scenarios import paper_scenario

    example, strategy, scenario, seed, t_end, sweeps = job
    setting = paper_scenario(example, strategy, seed, t_end,
                             dos="random" if scenario == "DoS" else "none")
    out: list[Record] = []
    done: dict[tuple[float, float], Record] = {}
    for sw in sweeps:
        for floor in sw.floors:
            for level in sw.levels:
                key = (floor, level)
                if level == 0 and key in done:  # the nominal loop is the same for every sweep
                    out.append(dataclasses.replace(done[key], option=sw.option))
                    continue
                r = _run_one(example, strategy, scenario, seed, t_end, sw.option, level, floor,
                             setting)
                if level == 0:
                    done[key] = r
                out.append(r)
    return out


def run_grid(grid: Grid, workers: int = 2, progress: bool | None = None) -> list[Record]:
    """Run every job of ``grid`` (one per panel, scenario and seed), on ``workers``
    processes (1: in this process); the records come in job order whatever the workers."""
    from .._io import progress_bar

    jobs = [(e, s, sc, seed, grid.horizon(e), grid.sweeps)
            for e, s in grid.cases for sc in SCENARIOS for seed in grid.seeds]
    bar = progress_bar(total=len(jobs), progress=progress, desc="robustness", unit="job")
    results: list[list[Record]] = [[] for _ in jobs]
    if workers <= 1:
        for i, job in enumerate(jobs):
            results[i] = _task(job)
            bar.update(1)
    else:
        from concurrent.futures import as_completed

        from .._procs import process_pool

        with process_pool(workers) as ex:  # the workers die with this process
            futs = {ex.submit(_task, job): i for i, job in enumerate(jobs)}
            for fut in as_completed(futs):
                results[futs[fut]] = fut.result()
                bar.update(1)
    bar.close()
    return [r for rs in results for r in rs]


# ------------------------------------------------------------------------------ analysis
def _select(records: Iterable[Record], **by: Any) -> list[Record]:
    """The records whose fields equal ``by``."""
    return [r for r in records if all(getattr(r, k) == v for k, v in by.items())]


#: The two tolerance criteria: ``"invariants"`` (no saturation, no desync, no stop, and
#: converging where the nominal runs converge) and ``"converging"`` (the state still converges,
#: saturations and desyncs allowed).
CRITERIA = ("invariants", "converging")


@dataclass(frozen=True)
class Tolerance:
    """The largest tolerated level of one (panel, option, scenarios, floor, criterion):
    ``level`` (None: not even level 0), ``top`` (the whole grid is tolerated),
    ``nominal_converging`` (whether the nominal runs all converge) and what broke at the
    next level (``first_failure``)."""

    level: float | None
    top: bool
    nominal_converging: bool
    first_failure: str = ""

    def text(self, note: bool = True) -> str:
        """``≥ 0.5``, ``1e-3``, ``0 only`` or ``none``; a dagger when the nominal runs were
        do not all converge (so only the invariants were required), and with ``note`` what
        broke next in brackets."""
        mark = "" if self.nominal_converging else " †"
        if self.level is None:
            core = "none"
        elif self.top:
            core = f"≥ {_g(self.level)}"
        elif self.level == 0:
            core = "0 only"
        else:
            core = _g(self.level)
        why = ""
        if note and self.first_failure:
            why = f" ({self.first_failure}{' at 0' if self.level is None else ''})"
        return core + mark + why


def _g(x: float) -> str:
    """A level as printed: ``0``, ``1e-6``, ``0.05``."""
    if x == 0:
        return "0"
    return f"{x:.0e}".replace("e-0", "e-") if x < 1e-2 else f"{x:g}"


def _why(runs: Sequence[Record], criterion: str, need_stable: bool) -> str:
    """What broke first among ``runs`` (for the report's notes)."""
    if any(r.stop_reason for r in runs):
        return "stopped"
    if criterion == "invariants" and any(r.saturations for r in runs):
        return "saturation"
    if criterion == "invariants" and any(r.desyncs for r in runs):
        return "desync"
    if need_stable:
        return "not converging"
    return ""


def _ok(r: Record, criterion: str, need_stable: bool) -> bool:
    """Whether one run passes ``criterion`` (``need_stable``: the nominal runs converge, so
    the invariants criterion also asks this run to)."""
    if criterion == "converging":
        return r.converging
    return r.invariants_ok and (r.converging or not need_stable)


def tolerance(records: Sequence[Record], example: str, strategy: str, option: str,
              scenario: str | Sequence[str], floor: float, levels: Sequence[float],
              criterion: str = "invariants") -> Tolerance:
    """The :class:`Tolerance` of one (panel, option, scenario(s), floor) by ``criterion``
    (:data:`CRITERIA`; the module docstring's rule for ``"invariants"``). Several scenarios:
    every run of each must pass."""
    if criterion not in CRITERIA:
        raise ValueError(f"criterion must be one of {CRITERIA}, got {criterion!r}")
    scen = (scenario,) if isinstance(scenario, str) else tuple(scenario)
    mine = [r for r in _select(records, example=example, strategy=strategy, option=option)
            if r.scenario in scen]
    nominal = [r for r in mine if r.level == 0 and r.floor == 0]
    nominal_ok = bool(nominal) and all(r.converging for r in nominal)
    if criterion == "converging" and not nominal_ok:
        return Tolerance(None, False, False, "not converging")
    best: float | None = None
    why = ""
    for level in sorted(levels):
        runs = [r for r in mine if r.level == level and r.floor == floor]
        if not runs:
            continue
        if not all(_ok(r, criterion, nominal_ok) for r in runs):
            why = _why(runs, criterion, nominal_ok)
            break
        best = level
    top = best is not None and best == max(levels) and not why
    return Tolerance(best, top, nominal_ok, why)


# ------------------------------------------------------------------------------ figure
def plot_sweep(records: Sequence[Record], grid: Grid, option: str, path: Path) -> Path:
    """One figure per option: for each example (column) the share of runs with a saturation
    or a stop (top) and the median ``||x(t_K)|| / ||x0||`` (bottom) against the level (one
    evenly spaced tick per level of the grid), per strategy (colour), without a floor (solid)
    and with the sweep's largest floor (dashed); the DoS scenario."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    sw = next(s for s in grid.sweeps if s.option == option)
    examples = sorted({e for e, _ in grid.cases})
    xs = list(range(len(sw.levels)))
    floors = [0.0] + ([max(sw.floors)] if max(sw.floors) > 0 else [])
    fig, axes = plt.subplots(2, len(examples), figsize=(4.6 * len(examples), 7.0),
                             squeeze=False)
    colours = dict(zip(("S1", "S1-cor", "S2", "S3", "S4-TT", "S4-ET"),
                       ("tab:blue", "tab:cyan", "tab:green", "tab:orange", "tab:red",
                        "tab:purple")))
    for j, ex in enumerate(examples):
        top, bottom = axes[0, j], axes[1, j]
        for e, st in grid.cases:
            if e != ex:
                continue
            for fl in floors:
                sat, fin = [], []
                for lv in sw.levels:
                    runs = _select(records, example=e, strategy=st, option=option,
                                   scenario="DoS", level=lv, floor=fl)
                    sat.append(100.0 * np.mean([r.saturations > 0 or bool(r.stop_reason)
                                                for r in runs]) if runs else np.nan)
                    fin.append(float(np.median([r.final_norm / r.initial_norm for r in runs]))
                               if runs else np.nan)
                style = "-" if fl == 0 else "--"
                label = st if fl == 0 else f"{st}, floor {fl:g}·||x0||"
                top.plot(xs, sat, style, marker="o", ms=3, color=colours.get(st), label=label)
                bottom.semilogy(xs, np.maximum(fin, 1e-300), style, marker="o", ms=3,
                                color=colours.get(st), label=label)
        top.set_title(f"Example {ex}")
        top.set_ylim(-5, 105)
        top.set_ylabel("runs saturated or stopped (%)")
        bottom.set_ylabel(r"median $\|x(t_K)\| / \|x_0\|$")
        bottom.axhline(STABLE_FRACTION, color="grey", lw=0.8, ls=":")
        for ax in (top, bottom):
            ax.set_xticks(xs)
            ax.set_xticklabels([_g(v) for v in sw.levels], rotation=45, fontsize=7)
            ax.set_xlabel(f"{option} (grid levels)")
            ax.grid(alpha=0.3)
        bottom.legend(fontsize=6, loc="best")
    fig.suptitle(f"Robustness to {option} (DoS scenario, {len(grid.seeds)} seeds; dashed: "
                 f"range floor {max(sw.floors):g}·||x0||)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ------------------------------------------------------------------------------ report
OPTION_TEXT = {
    "mismatch": "plant model mismatch `delta`: the plant's `A_i`, `B_i` are perturbed by "
                "`delta ||A_i||` and `delta ||B_i||` in seeded random directions; the "
                "strategies keep the nominal matrices",
    "noise": "measurement noise `v`: the encoder reads `x(t_k) + v eta_k`, `eta_k` "
             "uniform in `[-1, 1]^n` (and starts with `E_0 = ||x_0|| + v`)",
    "disturbance": "process disturbance `w`: the state jumps by `w xi_k`, `xi_k` uniform "
                   "in `[-1, 1]^n`, after every period",
}


def _cell_runs(runs: Sequence[Record]) -> str:
    """One scenario's cells of the every-level table."""
    n = len(runs)
    sat = sum(r.saturations > 0 for r in runs)
    des = sum(r.desyncs > 0 for r in runs)
    stop = sum(bool(r.stop_reason) for r in runs)
    fin = float(np.median([r.final_norm for r in runs]))
    rates = [r.rate for r in runs if not math.isnan(r.rate)]
    rate = f"{float(np.median(rates)):+.2f}" if rates else "-"
    firsts = [r.first_saturation for r in runs if not math.isnan(r.first_saturation)]
    first = f"{min(firsts):.3g}" if firsts else "-"
    return f"{sat}/{n} | {des}/{n} | {stop}/{n} | {first} | {fin:.2g} | {rate}"


def _floor_name(fl: float, short: bool = False) -> str:
    """``no floor`` or ``floor 0.01·‖x0‖`` (``short``: ``floor 0.01``)."""
    if fl == 0:
        return "no floor"
    return f"floor {fl:g}" if short else f"floor {fl:g}·‖x0‖"


def details_path(path: str | Path) -> Path:
    """Where the per-scenario and per-level tables of the report at ``path`` go: beside it,
    ``<stem>-levels.md``."""
    p = Path(path)
    return p.with_name(f"{p.stem}-levels.md")


def _header(command: str) -> list[str]:
    return [f"<!-- Generated by swq_gym.experiments.robustness (`{command}`). Do not edit by "
            "hand; rerun the command. -->", ""]


def render_report(records: Sequence[Record], grid: Grid, figures: dict[str, str],
                  seconds: float, command: str, details: str | None = None) -> str:
    """The Markdown text of the report: the setting, one tolerance table per swept option
    (both scenarios) with its figure, the findings, and a link to ``details`` (the page of
    :func:`render_details`)."""
    examples = sorted({e for e, _ in grid.cases})
    L: list[str] = [
        "# Robustness: model mismatch, measurement noise, disturbance (beyond the paper)",
        "",
        *_header(command),
        "**Not in the paper.** The paper's strategies assume that encoder, decoder, predictor "
        "and controller know the plant exactly, and that the encoder measures `x(t_k)` "
        "exactly. This report measures what happens when they do not, with the options of "
        "`swq_gym.robustness` (`swq-gym simulate --mismatch/--noise/--disturbance/"
        "--range-floor`; docs/paper-mapping.md, \"Beyond the paper: robustness options\"):",
        "",
    ]
    for sw in grid.sweeps:
        L.append(f"* {OPTION_TEXT.get(sw.option, sw.option)};")
    L += [
        "* range floor `E_min`: no range of either side's laws below `E_min` (the same "
        "operation on both sides, so they stay in sync). Here `E_min = floor * ||x0||`.",
        "",
        "**Setting.** Every panel of the paper (`swq_gym.paper.SETTINGS`: its N, dwell time "
        "and DoS budget, certified constants), over the paper's horizon per example ("
        + ", ".join(f"{e}: {grid.horizon(e):g} s" for e in examples) + "), seeds "
        + ", ".join(map(str, grid.seeds)) + ". Each seed draws the switching signal, the DoS "
        "schedule and the robustness draws. Two scenarios per seed: **attack-free** (the same "
        "switching, no DoS) and **DoS** (the panel's random DoS within its budget).",
        "",
        "**Criteria.** A run **keeps its invariants** when the quantizer never saturates, "
        "encoder and decoder never disagree at a delivered instant, and the run does not stop "
        "(divergence past 1e8 or a range overflow). It **converges** when it does not stop "
        "and its state is still decaying over the second half of the horizon, or ends within "
        f"`{STABLE_FRACTION:g} ||x0||` (the ultimate bound that noise, a disturbance or a "
        "floor leave).",
        "",
        "**Tolerance.** A level is tolerated when every run at it keeps its invariants and, "
        "where the nominal runs (level 0, no floor) all converge, converges too (†: they do "
        "not, so only the invariants count). A strategy's tolerance is the largest level of "
        "the grid up to which every level is tolerated. `≥` is the top level, `0 only` means "
        "the smallest positive level already fails, and `none` that level 0 fails (for S4-TT: "
        "the counterexample of docs/falsification.md). In brackets: what broke at the next "
        "level.",
        "",
        "## How much each strategy tolerates (both scenarios)",
        "",
        "Every run of both scenarios must pass.",
        "",
    ]
    for sw in grid.sweeps:
        L += _headline_table(records, grid, sw)
        if sw.option in figures:
            L += [f"![robustness to {sw.option}]({figures[sw.option]})", "",
                  f"*Figure: {sw.option}, DoS scenario: runs that saturated or stopped (top), "
                  "median final norm relative to `||x0||` (bottom; dotted: "
                  f"{STABLE_FRACTION:g}); solid without a floor, dashed with the "
                  f"floor {max(sw.floors):g}·‖x0‖; the levels evenly spaced.*", ""]
    L += _findings(records, grid)
    if details:
        L += [f"The tolerances per scenario and every level's counts, first saturation, final "
              f"norm and rate are in [the per-level tables]({details}).", ""]
    L += [f"{len(records)} runs in {seconds:.0f} s.", ""]
    return "\n".join(L)


def render_details(records: Sequence[Record], grid: Grid, command: str,
                   report: str = "robustness.md") -> str:
    """The Markdown text of the report's detail page (``report``: the main page's file name,
    linked): the tolerances per scenario and every level of every sweep and floor."""
    L = ["# Robustness: per scenario and per level", "", *_header(command),
         f"The detail tables of [the robustness report]({report}): the same runs.", ""]
    for sw in grid.sweeps:
        L += _tolerance_table(records, grid, sw)
    L += ["## Every level", "",
          "Per panel, scenario and level: runs with a saturation, with a desync, stopped; the "
          "earliest first saturation (s); the median final `||x(t_K)||`; the median convergence "
          "rate (slope of `log ||x||` over the second half, 1/s).", ""]
    for sw in grid.sweeps:
        for fl in sw.floors:
            L += _level_table(records, grid, sw, fl)
    return "\n".join(L)


def _headline_table(records: Sequence[Record], grid: Grid, sw: Sweep) -> list[str]:
    """The tolerances of one sweep over both scenarios: the invariants criterion per floor,
    the converging criterion without a floor."""
    cols = [(fl, "invariants") for fl in sw.floors] + [(0.0, "converging")]
    head = " | ".join(f"{'keeps invariants' if c == 'invariants' else 'still converges'}, "
                      f"{_floor_name(fl)}" for fl, c in cols)
    L = [f"**{sw.option}** (levels {', '.join(_g(v) for v in sw.levels)})", "",
         f"| example | strategy | N | {head} |", "|---|---|---|" + "---|" * len(cols)]
    for e, st in grid.cases:
        cells = [tolerance(records, e, st, sw.option, SCENARIOS, fl, sw.levels, c).text()
                 for fl, c in cols]
        L.append(f"| {e} | {st} | {paper.SETTINGS[(e, st)]['N']} | " + " | ".join(cells) + " |")
    L.append("")
    return L


def _tolerance_table(records: Sequence[Record], grid: Grid, sw: Sweep) -> list[str]:
    """The invariants criterion of one sweep per scenario and floor."""
    head = " | ".join(f"{_floor_name(fl)}: attack-free | DoS" for fl in sw.floors)
    L = [f"## {sw.option}: per scenario", "",
         "The *invariants* criterion, per scenario.", "",
         f"| example | strategy | N | {head} |",
         "|---|---|---|" + "---|---|" * len(sw.floors)]
    for e, st in grid.cases:
        cells = [tolerance(records, e, st, sw.option, sc, fl, sw.levels).text()
                 for fl in sw.floors for sc in SCENARIOS]
        L.append(f"| {e} | {st} | {paper.SETTINGS[(e, st)]['N']} | " + " | ".join(cells) + " |")
    L.append("")
    return L


def _level_table(records: Sequence[Record], grid: Grid, sw: Sweep, fl: float) -> list[str]:
    """Every level of one sweep and floor: the counts, first saturation, final norm, rate."""
    L = [f"### {sw.option}, {_floor_name(fl)}", "",
         "| example | strategy | level | " + " | ".join(
             f"{sc}: saturated | desync | stopped | first sat. (s) | final ‖x‖ | rate"
             for sc in SCENARIOS) + " |",
         "|---|---|---|" + "---|---|---|---|---|---|" * len(SCENARIOS)]
    for e, st in grid.cases:
        for lv in sw.levels:
            cells = []
            for sc in SCENARIOS:
                runs = _select(records, example=e, strategy=st, option=sw.option, scenario=sc,
                               level=lv, floor=fl)
                cells.append(_cell_runs(runs) if runs else "- | - | - | - | - | -")
            L.append(f"| {e} | {st} | {_g(lv)} | " + " | ".join(cells) + " |")
    L.append("")
    return L


def _span(values: Sequence[float | None]) -> str:
    """``1e-3`` or ``1e-3 to 0.05`` (None: ``none``) over the given tolerances."""
    if any(v is None for v in values):
        return "none"
    vs = sorted({float(v) for v in values if v is not None})
    return _g(vs[0]) if len(vs) == 1 else f"{_g(vs[0])} to {_g(vs[-1])}"


def _findings(records: Sequence[Record], grid: Grid) -> list[str]:
    """The report's findings, every number computed from the records."""
    L = ["## Findings", ""]
    both = SCENARIOS
    s1 = [(e, st) for e, st in grid.cases if st in ("S1", "S1-cor")]
    origin = [(e, st) for e, st in grid.cases if st not in ("S1", "S1-cor")]
    sweeps = {sw.option: sw for sw in grid.sweeps}
    mm = sweeps.get("mismatch")
    if mm is not None and s1:
        pos = [lv for lv in mm.levels if lv > 0]
        low = min(pos) if pos else 0.0
        firsts = [r.first_saturation for e, st in s1
                  for r in _select(records, example=e, strategy=st, option="mismatch",
                                   level=low, floor=0.0)]
        inv = [tolerance(records, e, st, "mismatch", both, 0.0, mm.levels).level
               for e, st in s1]
        stab = [tolerance(records, e, st, "mismatch", both, 0.0, mm.levels, "converging").level
                for e, st in s1]
        hit = [f for f in firsts if not math.isnan(f)]
        L.append(
            f"* **Strategy 1 (S1, S1-cor) and model mismatch.** Without a floor its tolerance is "
            f"{_span(inv)} by the invariants criterion"
            + (f": even a mismatch of {_g(low)} saturates the quantizer in {len(hit)} of "
               f"{len(firsts)} runs, after {min(hit):.2g} to {max(hit):.2g} s" if hit else "")
            + (f". The state still converges while the quantizer saturates, up to a "
               f"mismatch of {_span(stab)}." if _span(stab) != "none" else
               ". (Its nominal runs do not all converge within this horizon.)"))
        for fl in mm.floors:
            if fl == 0:
                continue
            with_floor = [tolerance(records, e, st, "mismatch", both, fl, mm.levels).level
                          for e, st in s1]
            L.append(f"  With the range floor {fl:g}·‖x0‖ it keeps its invariants up to "
                     f"{_span(with_floor)}.")
    if mm is not None and origin:
        per = []
        for e, st in origin:
            tol = tolerance(records, e, st, "mismatch", both, 0.0, mm.levels)
            per.append(f"{e}/{st} {tol.text(note=False)}")
        changed = [f"{e}/{st} (floor {fl:g}·‖x0‖: {tf.text(note=False)})"
                   for e, st in origin for fl in mm.floors if fl > 0
                   for tf in [tolerance(records, e, st, "mismatch", both, fl, mm.levels)]
                   if tf.level != tolerance(records, e, st, "mismatch", both, 0.0,
                                            mm.levels).level]
        L.append("* **Origin-centred strategies (S2, S3, S4) and model mismatch**, without a "
                 "floor (invariants criterion): " + ", ".join(per) + "; "
                 + ("a floor changes " + ", ".join(changed) if changed else
                    "no floor of the grid changes these") + ".")
    for opt in ("noise", "disturbance"):
        sw = sweeps.get(opt)
        if sw is None:
            continue
        whole = [f"{e}/{st}{'' if t.nominal_converging else ' †'}" for e, st in grid.cases
                 for t in [tolerance(records, e, st, opt, both, 0.0, sw.levels)] if t.top]
        zero = [(e, st) for e, st in grid.cases
                if tolerance(records, e, st, opt, both, 0.0, sw.levels).level == 0]
        floors = [fl for fl in sw.floors if fl > 0]
        txt = (f"* **{opt}**, without a floor: the whole grid (up to {_g(max(sw.levels))}) "
               f"is tolerated by {', '.join(whole) or 'none'}; the smallest positive level "
               f"({_g(min(v for v in sw.levels if v > 0))}) already breaks "
               f"{', '.join(f'{e}/{st}' for e, st in zero) or 'none'}.")
        for fl in floors:
            named = [(f"{e}/{st}", tolerance(records, e, st, opt, both, fl, sw.levels))
                     for e, st in zero]
            if named:
                txt += (f" With the floor {fl:g}·‖x0‖ these tolerate "
                        + ", ".join(f"{n} {tt.text(note=False)}" for n, tt in named) + ".")
        L.append(txt)
    L += ["", "Why (our reading of the laws, not a measurement): Strategy 1's quantizer is "
          "centred on the prediction and zooms in by `Gamma/N` per delivered period, much "
          "faster than the state converges; its input `x - xhat` is then a prediction error "
          "that the nominal model says is zero, so anything the model does not predict "
          "(mismatch, noise, disturbance) soon exceeds the range. A floor keeps the range above "
          "that error, at the price of an ultimate bound instead of convergence to 0 (the final "
          "norms of the every-level tables). The origin-centred quantizers follow certified "
          "decay bounds of the closed loop, which have slack, so they absorb a mismatch until "
          "the perturbed "
          "loop itself misbehaves; but noise or a disturbance of any size eventually exceeds a "
          "range that shrinks to 0, unless the range does not shrink within the horizon, a "
          "floor holds it up, or (S4-ET) the event-triggered zoom-out reacts to the measured "
          "state.", ""]
    return L


@dataclass
class ReportSummary:
    """What :func:`generate_report` wrote, and the tolerances it found."""

    path: Path
    figures: dict[str, Path] = field(default_factory=dict)
    runs: int = 0
    seconds: float = 0.0
    tolerances: dict[str, dict[str, dict[str, str]]] = field(default_factory=dict)
    details: Path | None = None


def tolerances(records: Sequence[Record], grid: Grid) -> dict[str, dict[str, dict[str, str]]]:
    """``{option: {"A/S1": {"invariants, no floor, attack-free": "0 only", ...}}}``: every
    tolerance of the report as printed (both scenarios under ``"both"``)."""
    out: dict[str, dict[str, dict[str, str]]] = {}
    for sw in grid.sweeps:
        per: dict[str, dict[str, str]] = {}
        for e, st in grid.cases:
            d: dict[str, str] = {}
            for crit in CRITERIA:
                for fl in (sw.floors if crit == "invariants" else (0.0,)):
                    for sc in (*SCENARIOS, "both"):
                        scen = SCENARIOS if sc == "both" else sc
                        d[f"{crit}, {_floor_name(fl, short=True)}, {sc}"] = tolerance(
                            records, e, st, sw.option, scen, fl, sw.levels, crit).text(False)
            per[f"{e}/{st}"] = d
        out[sw.option] = per
    return out


def generate_report(path: str | Path = DEFAULT_PATH, figures: str | Path | None = DEFAULT_FIGURES,
                    grid: Grid | None = None, workers: int = 2, progress: bool | None = None,
                    command: str = "swq-gym robustness") -> ReportSummary:
    """Run the grid, write the report to ``path``, its per-scenario and per-level tables to
    :func:`details_path` and one figure per option to ``figures`` (``robustness_<option>.png``;
    None: no figure), and return what was written."""
    import os

    from .._io import atomic_write_text

    grid = grid or Grid()
    t0 = time.perf_counter()
    records = run_grid(grid, workers=workers, progress=progress)
    seconds = time.perf_counter() - t0
    out = Path(path)
    figs: dict[str, Path] = {}
    links: dict[str, str] = {}
    if figures is not None:
        for sw in grid.sweeps:
            p = plot_sweep(records, grid, sw.option, Path(figures) / f"robustness_{sw.option}.png")
            figs[sw.option] = p
            links[sw.option] = os.path.relpath(p, out.parent if str(out.parent) else ".")
    det = details_path(out)
    text = render_report(records, grid, links, seconds, command, details=det.name)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, text)
    atomic_write_text(det, render_details(records, grid, command, out.name))
    return ReportSummary(out, figs, len(records), seconds, tolerances(records, grid), det)


# ------------------------------------------------------------------------------ CLI
def add_robustness_parser(sub: Any) -> argparse.ArgumentParser:
    """Register ``swq-gym robustness`` on an argparse sub-parsers object."""
    p = sub.add_parser("robustness", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default=DEFAULT_PATH, help=f"report path (default {DEFAULT_PATH})")
    p.add_argument("--figures", default=DEFAULT_FIGURES,
                   help=f"figure directory (default {DEFAULT_FIGURES})")
    p.add_argument("--seeds", type=int, default=3, help="seeds per level and scenario")
    p.add_argument("--workers", type=int, default=2, help="processes (1: in this process)")
    p.add_argument("--quick", action="store_true",
                   help="a tiny grid (two panels, one seed, 2 s): a smoke run")
    p.add_argument("--no-progress", dest="no_progress", action="store_true")
    p.set_defaults(func=cmd_robustness)
    return p


def cmd_robustness(args: argparse.Namespace) -> int:
    """``swq-gym robustness``: generate the report and print the tolerances."""
    import json

    from ..errors import OptionError

    if args.seeds < 1:
        raise OptionError(f"--seeds must be >= 1, got {args.seeds}")
    if args.workers < 1:
        raise OptionError(f"--workers must be >= 1, got {args.workers}")
    grid = quick_grid() if args.quick else Grid(seeds=tuple(range(args.seeds)))
    cmd = "swq-gym robustness" + (" --quick" if args.quick else "") + \
        (f" --seeds {args.seeds}" if args.seeds != 3 and not args.quick else "")
    summ = generate_report(args.out, args.figures, grid, workers=args.workers,
                           progress=False if args.no_progress else None, command=cmd)
    print(json.dumps(summ.tolerances, indent=1, ensure_ascii=False))
    print(f"report: {summ.path} ({summ.runs} runs, {summ.seconds:.0f} s); per level: "
          f"{summ.details}")
    for p in summ.figures.values():
        print(f"figure: {p}")
    return 0
