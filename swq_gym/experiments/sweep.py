"""Resilience sweeps: measured stability over a (tau_D, T) or an (N, tau_d) grid.

Each task runs an engine directly (no gym; :func:`swq_gym.engines.make_engine`: the reference
engine for :func:`run_task`, the batched engine for :func:`run_batch`'s groups): one
strategy, one scripted attacker, one seed, one grid point, over the paper's horizon
(``paper.T_END_DEFAULT``: 30 s = 600 periods for Example A). The attacker wants to jam by its
rule and the budget's batched API (``allowed_with`` / ``advance_with``) cuts what it does not
allow, exactly as in the envs; the applied schedule is checked with ``Budget.check``.

Scripted attackers on the core: the rules and defaults of :data:`swq_gym.attackers.SCRIPTED`
(the same as :mod:`agents` and the defender env's, read from the loop and the switching signal
instead of an observation): ``none``; ``periodic`` (the budget's cycle,
:func:`~swq_gym.attackers.budget_cycle`); ``random`` (one draw a period from
``default_rng([seed, 1])``); ``switch-aware`` (the controller mode from the loop, the time since
the last switch from the switching signal); ``max-duration-first`` (jams whenever allowed).

Seeds: seed ``s`` draws the switching signal from ``default_rng([s, 0])`` (the same signal at
every grid point: common random numbers) and the random attacker from ``default_rng([s, 1])``;
tasks share nothing, so results are identical for any worker count and backend.

Stability of a run: ``||x(t_K)|| <= 0.1 ||x0||``, no saturation and no early stop (as in
:mod:`~swq_gym.experiments.evaluate`).
"""

from __future__ import annotations

import csv
import json
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import paper
from ..attackers import (
    ATTACKER_NAMES,
    SCRIPTED,
    SEARCH_CANDIDATES,
    Periodic,
    Random,
    SwitchAware,
)
from ..engines import engine_name, make_engine
from ..engines.batch import BATCHED
from ..envs.config import default_system, derived_strategy_options
from ..errors import OptionError
from ..loop import FLOOR_STOP
from ..model import SwitchedSystem
from ..scenarios import make_budget
from ..strategies import law_family, settings_name, spec
from ..systems import get as get_system
from ..timing import (
    DoSSchedule,
    corollary1_switching,
    random_switching,
    stack_budgets,
)
from ._common import jsonable, strategy_name, write_json
from .evaluate import STABLE_FRACTION

GRIDS = ("tauD-T", "N-taud")
#: Rows per batched chunk of a sweep (a chunk is one task of the pool or of Ray).
BATCH_ROWS = 2048
#: The scripted attackers, run on the core (:data:`swq_gym.attackers.SCRIPTED`).
CORE_ATTACKERS = tuple(SCRIPTED)
#: Every attacker a sweep takes: the core's scripted rules and the search attacker.
SWEEP_ATTACKERS = ATTACKER_NAMES


# ------------------------------------------------------------------------------ one task
def _budget_params(strategy: str, st: dict[str, Any], tau_D: float | None,
                   T: float | None) -> dict[str, Any]:
    bp: dict[str, Any] = {}
    # an intermittent budget (n_min, n_max) is S4's, or the paper's budget of B/S3 when the
    # grid gives no (tau_D, T); a (tau_D, T) grid point always wins for S1-S3
    if "n_min" in st and (settings_name(strategy) in ("S4-TT", "S4-ET") or (tau_D is None and T is None)):
        bp.update(n_min=st["n_min"], n_max=st["n_max"])
    else:
        bp.update(tau_D=tau_D if tau_D is not None else st.get("tau_D"),
                  T=T if T is not None else st.get("T"))
        if "n_max" in st and "n_min" not in st:  # S2's longest DoS (alone: not S4's budget)
            bp["max_length"] = st["n_max"]
    return bp


_LOADED: dict[str, SwitchedSystem] = {}
#: What a custom system's sweep must be given (a preset takes the paper's setting).
CUSTOM_KEYS = ("N", "tau_d", "t_end")
PRESETS = ("A", "B", "C")


def base_setting(strategy: str, system: str | None = None,
                 base: dict[str, Any] | None = None) -> tuple[SwitchedSystem, dict[str, Any],
                                                               float]:
    """``(system, setting, t_end)`` of a sweep: the paper's setting and horizon for the
    strategy's example (or the preset ``system``: ``"A"``, ``"B"``, ``"C"``), with ``base``
    overriding any of it (N, tau_d, t_end, and ``constants``: a constants file of ``swq-gym
    design`` that the strategy's laws and the certified region then share), or, for a custom
    ``system`` (a .json/.toml path), ``base``: N, tau_d, t_end and the budget (tau_D and T, or
    n_min and n_max; S2 also n_max as its maximum DoS length) that the grid does not set."""
    if system is None or system in PRESETS:
        sysname = system or default_system(strategy)
        st = {**paper.settings(sysname, settings_name(strategy)),
              **{k: v for k, v in (base or {}).items() if v is not None}}
        return get_system(sysname), st, float(st.get("t_end", paper.T_END_DEFAULT[sysname]))
    if system not in _LOADED:
        from ..systems import resolve

        _LOADED[system] = resolve(system)
    st = dict(base or {})
    return _LOADED[system], st, float(st["t_end"])


def check_custom_base(strategy: str, grid: str, base: dict[str, Any]) -> None:
    """Name every parameter a custom system's sweep lacks, in one message."""
    missing = [k for k in CUSTOM_KEYS if base.get(k) is None]
    intermittent = settings_name(strategy) in ("S4-TT", "S4-ET")
    if intermittent:
        missing += [k for k in ("n_min", "n_max") if base.get(k) is None]
    elif grid == "N-taud":
        missing += [k for k in ("tau_D", "T") if base.get(k) is None]
    if missing:
        raise OptionError(f"sweep of {strategy} on a custom system: give "
                          + ", ".join(f"--{k.replace('_', '-')}" for k in missing)
                          + " (a custom system has no paper setting)")


def run_task(task: dict[str, Any]) -> dict[str, Any]:
    """One closed-loop run; ``task``: strategy, attacker, seed, and any of N, tau_d, tau_D, T.

    ``attacker="search"`` (the yardstick, :func:`swq_gym.adversary.yardstick.strongest`,
    knowing the switching signal): each attacker of :data:`SEARCH_CANDIDATES` plays the run,
    their schedules seed the whole-episode search, and the row is the one with the largest
    ``log10_final_over_x0`` among the search's schedule and the candidates' (``search_played``
    names it; ties go to the search), so no scripted attacker beats it on the same seed."""
    if task["attacker"] == "search":
        return _run_search(task)
    return _run_task(task)[0]


def _run_search(task: dict[str, Any]) -> dict[str, Any]:
    from ..adversary.attack import AttackSetting
    from ..adversary.yardstick import strongest

    sc = _task_setup(task)
    rows: dict[str, dict[str, Any]] = {}
    seeds: dict[str, np.ndarray] = {}
    for cand in SEARCH_CANDIDATES:
        rows[cand], seeds[cand] = _run_task({**task, "attacker": cand})
    setting = AttackSetting.make(sc["system"], task["strategy"], sc["N"], sc["sw"],
                                 sc["budget"], options=sc["opts"])
    y = strongest(setting, sc["K"], seeds={n: m[: sc["K"]] for n, m in seeds.items()},
                  effort=task.get("search_effort", "default"))
    rows = {"yardstick": _run_task(task, y.jam)[0], **rows}
    best = max(rows, key=lambda n: rows[n]["log10_final_over_x0"])  # ties: the first
    return {**rows[best], "attacker": "search", "search_played": best}


def _strategy_options(strategy: str, st: dict[str, Any], tau_d: float,
                      bp: dict[str, Any]) -> dict[str, Any]:
    """The strategy options of a task: those its budget and dwell time imply, and the
    setting's ``constants`` for the strategies whose laws read them."""
    opts = derived_strategy_options(strategy, tau_d, bp)
    if st.get("constants") is not None and "constants" in spec(strategy).options:
        opts["constants"] = st["constants"]  # the design's constants: laws and region share them
    return opts


def _task_setup(task: dict[str, Any]) -> dict[str, Any]:
    """System, N, dwell, budget, strategy options, horizon and switching signal of a task."""
    strategy, seed = task["strategy"], int(task["seed"])
    system, st, t_end = base_setting(strategy, task.get("system"), task.get("base"))
    N = int(task.get("N") or st["N"])
    tau_d = float(task.get("tau_d") or st["tau_d"])
    bp = _budget_params(strategy, st, task.get("tau_D"), task.get("T"))
    budget = make_budget(**bp)
    opts = _strategy_options(strategy, st, tau_d, bp)
    tau = system.tau_s
    K = int(math.floor(t_end / tau + 1e-9))
    rng_sw = np.random.default_rng([seed, 0])
    if settings_name(strategy) in ("S1-cor", "S4-TT", "S4-ET"):
        sw = corollary1_switching(tau_d, t_end, tau, n_modes=system.n_modes)
    else:
        sw = random_switching(tau_d, t_end, rng_sw, n_modes=system.n_modes)
    return {"system": system, "N": N, "tau_d": tau_d, "bp": bp, "budget": budget,
            "opts": opts, "K": K, "sw": sw}


def _run_task(task: dict[str, Any], mask: np.ndarray | None = None
              ) -> tuple[dict[str, Any], np.ndarray]:
    """:func:`run_task` of a scripted attacker, or of the given jam ``mask`` (the budget still
    cuts it); also returns the applied jams."""
    strategy, attacker, seed = task["strategy"], task["attacker"], int(task["seed"])
    sc = _task_setup(task)
    system, N, tau_d, bp, budget, opts, K, sw = (sc[k] for k in (
        "system", "N", "tau_d", "bp", "budget", "opts", "K", "sw"))
    tau = system.tau_s
    mode_at, inside = sw.periods(tau, K)
    on_grid = sw.on_grid(tau, K)
    # the reference engine, one row (swq_gym.engines.ReferenceRows: a ClosedLoop)
    loop = make_engine(system, strategy, N, 1, "reference", initial_mode=sw.initial_mode,
                       capacity=K + 1, **opts)
    x0 = float(loop.norm[0])
    bstate = budget.init_state(1) if budget is not None else {}
    jamming = np.zeros(1, dtype=bool)
    rng_att = np.random.default_rng([seed, 1])
    if mask is None and attacker not in CORE_ATTACKERS:
        raise OptionError(f"attacker must be one of {CORE_ATTACKERS}, got {attacker!r}")
    rule = SCRIPTED.get(attacker)
    cycle = rule.cycle(budget, tau) if isinstance(rule, Periodic) else (1, 0, 0)
    lost = np.zeros(K + 1, dtype=bool)
    switch_t = np.asarray(sw.times, dtype=float)
    k_done = 0
    sat = 0
    for k in range(K):
        mode = int(mode_at[k])
        if mask is not None:
            want = bool(mask[k])
        elif attacker == "none":
            want = False
        elif isinstance(rule, Periodic):
            want = bool(rule.wants(k, cycle))
        elif isinstance(rule, Random):
            want = bool(rule.wants(rng_att.random(), jamming[0]))
        elif isinstance(rule, SwitchAware):
            tk = k * tau
            j = int(np.searchsorted(switch_t, tk + 1e-9 * tau, side="right"))
            last = float(switch_t[j - 1]) if j > 0 else 0.0
            want = bool(rule.wants(int(loop.q[0]) != mode, tk - last, tau_d, tau))
        else:  # max-duration-first
            want = True
        if budget is not None:
            allowed = bool(budget.allowed_with(bstate, jamming, tau)[0])
            jam = bool(want and allowed)
            ja = np.array([jam])
            budget.advance_with(bstate, ja, jamming, tau)
            jamming = ja
        else:
            jam = bool(want)
        lost[k] = jam
        loop.step(np.array([jam]), np.array([mode]), np.array([bool(on_grid[k])]),
                  {0: inside[k]} if inside[k] else None)
        sat += bool(loop.saturated[0])
        k_done = k + 1
        if loop.stopped[0]:
            break
    final = float(loop.norm[0])
    reason = loop.stop_reason[0]
    # a stop at the numerical floor of the range is judged at the stop (loop.FLOOR_STOP)
    floor = reason.startswith(FLOOR_STOP)
    stopped = bool(reason) and not floor
    sched = DoSSchedule.from_mask(lost[:k_done], tau)
    budget_ok = True if budget is None else bool(budget.check(sched, k_done * tau, tau).ok)
    stable = bool(final <= STABLE_FRACTION * x0 and sat == 0 and not stopped)
    return {**task, "N": N, "tau_d": tau_d, "tau_D": bp.get("tau_D"), "T": bp.get("T"),
            "final_norm": float(final) if math.isfinite(final) else math.inf,
            "log10_final_over_x0": math.log10(final / x0) if final > 0 and math.isfinite(final)
            else math.inf,
            "saturations": sat, "stopped": stopped, "stopped_at_floor": floor,
            "stabilised": stable,
            "budget_ok": budget_ok, "jams": int(lost.sum()), "periods": k_done}, lost


def _group_key(task: dict[str, Any]) -> tuple[Any, ...]:
    """Tasks that can share one BatchLoop: the same strategy, attacker, N, system and strategy
    options (S4's ``tau_d`` is the task's dwell time, so S4 tasks group per dwell time)."""
    strategy = task["strategy"]
    _, st, _ = base_setting(strategy, task.get("system"), task.get("base"))
    bp = _budget_params(strategy, st, task.get("tau_D"), task.get("T"))
    opts = _strategy_options(strategy, st, float(task.get("tau_d") or st["tau_d"]), bp)
    return (strategy, task["attacker"], int(task.get("N") or st["N"]), task.get("system"),
            tuple(sorted(opts.items())))


def run_batch(tasks: list[dict[str, Any]], engine: str = "auto") -> list[dict[str, Any]]:
    """The tasks on ``engine``, one batch per (strategy, attacker, N).

    ``"auto"`` and ``"batched"``: the batched engine (:class:`~swq_gym.engines.batch.BatchLoop`,
    ``exact=True``); every row is bit for bit :func:`run_task` of its task
    (tests/test_experiments.py), only faster. ``"compiled"``: the compiled engine
    (:class:`~swq_gym.engines.compiled.CompiledRows`; equal to the reference to rounding).
    ``"reference"``: :func:`run_task` one by one (the reference engine). Strategies without a
    batched form (:data:`~swq_gym.engines.batch.BATCHED`: all six have one) under ``"auto"``, and
    the search attacker under every engine, run :func:`run_task` one by one (its candidates and
    its receding search step the reference engine)."""
    engine = engine_name(engine)
    out: list[dict[str, Any] | None] = [None] * len(tasks)
    groups: dict[tuple[Any, ...], list[int]] = {}
    for i, t in enumerate(tasks):
        if t["attacker"] not in SWEEP_ATTACKERS:
            raise OptionError(f"attacker must be one of {SWEEP_ATTACKERS}, got "
                              f"{t['attacker']!r}")
        groups.setdefault(_group_key(t), []).append(i)
    for (strategy, attacker, *_), idx in groups.items():
        sub = [tasks[i] for i in idx]
        grouped = attacker in CORE_ATTACKERS and (
            engine in ("batched", "compiled") or (engine == "auto" and law_family(strategy) in BATCHED))
        rows = _run_group(sub, "compiled" if engine == "compiled" else "batched") if grouped \
            else [run_task(t) for t in sub]
        for i, r in zip(idx, rows):
            out[i] = r
    return out  # type: ignore[return-value]


def _run_group(tasks: list[dict[str, Any]], engine: str = "batched") -> list[dict[str, Any]]:
    """One strategy, attacker and N; per-row seeds, budgets (tau_D, T) and dwell times; on the
    batched or the compiled engine."""
    strategy, attacker = tasks[0]["strategy"], tasks[0]["attacker"]
    system, st, t_end = base_setting(strategy, tasks[0].get("system"), tasks[0].get("base"))
    N = int(tasks[0].get("N") or st["N"])
    tau = system.tau_s
    K = int(math.floor(t_end / tau + 1e-9))
    B = len(tasks)
    tau_ds = np.array([float(t.get("tau_d") or st["tau_d"]) for t in tasks])
    bps = [_budget_params(strategy, st, t.get("tau_D"), t.get("T")) for t in tasks]
    budgets = [make_budget(**bp) for bp in bps]
    opts = _strategy_options(strategy, st, float(tau_ds[0]), bps[0])
    for bp, td in zip(bps, tau_ds):
        if _strategy_options(strategy, st, float(td), bp) != opts:  # pragma: no cover
            raise OptionError("tasks of one batch need the same strategy options")
    # per-row switching signals, drawn as run_task draws them
    MODE = np.zeros((B, K + 1), dtype=np.int64)
    GRID = np.zeros((B, K + 1), dtype=bool)
    SINCE = np.zeros((B, K))
    inside_at: list[dict[int, list[tuple[float, int]]]] = [{} for _ in range(K)]
    tk = np.arange(K) * tau
    modes0 = np.zeros(B, dtype=np.int64)
    for i, t in enumerate(tasks):
        rng_sw = np.random.default_rng([int(t["seed"]), 0])
        if settings_name(strategy) in ("S1-cor", "S4-TT", "S4-ET"):
            sw = corollary1_switching(tau_ds[i], t_end, tau, n_modes=system.n_modes)
        else:
            sw = random_switching(tau_ds[i], t_end, rng_sw, n_modes=system.n_modes)
        modes0[i] = sw.initial_mode
        mode_at, inside = sw.periods(tau, K)
        MODE[i] = mode_at
        GRID[i] = sw.on_grid(tau, K)
        for k, ins in enumerate(inside):
            if ins:
                inside_at[k][i] = ins
        if attacker == "switch-aware":
            switch_t = np.asarray(sw.times, dtype=float)
            j = np.searchsorted(switch_t, tk + 1e-9 * tau, side="right")
            last = np.where(j > 0, switch_t[np.maximum(j - 1, 0)] if switch_t.size else 0.0, 0.0)
            SINCE[i] = tk - last
    # the whole horizon in the history ring: a Case 8 rebuild may reach back to the last
    # synchronised period, as far as the reference loop (which keeps every period) allows
    loop = make_engine(system, strategy, N, B, engine, initial_mode=modes0, exact=True,
                       history=max(256, K + 1), **opts)
    x0 = float(loop.norm[0])
    budget = stack_budgets(budgets)
    bstate = budget.init_state(B) if budget is not None else {}
    jamming = np.zeros(B, dtype=bool)
    rule = SCRIPTED[attacker]
    if isinstance(rule, Periodic):
        cyc = np.array([rule.cycle(b, tau) for b in budgets], dtype=np.int64)
        cycle = (cyc[:, 0], cyc[:, 1], cyc[:, 2])
    if isinstance(rule, Random):
        U = np.stack([np.random.default_rng([int(t["seed"]), 1]).random(K) for t in tasks])
    lost = np.zeros((B, K + 1), dtype=bool)
    sat = np.zeros(B, dtype=np.int64)
    k_done = np.full(B, K, dtype=np.int64)
    for k in range(K):
        mode = MODE[:, k]
        if attacker == "none":
            want = np.zeros(B, dtype=bool)
        elif isinstance(rule, Periodic):
            want = rule.wants(np.full(B, k), cycle)
        elif isinstance(rule, Random):
            want = rule.wants(U[:, k], jamming)
        elif isinstance(rule, SwitchAware):
            want = rule.wants(loop.q != mode, SINCE[:, k], tau_ds, tau)
        else:  # max-duration-first
            want = np.ones(B, dtype=bool)
        if budget is not None:
            allowed = budget.allowed_with(bstate, jamming, tau)
            jam = want & allowed
            budget.advance_with(bstate, jam, jamming, tau)
            jamming = jam
        else:
            jam = want
        running = ~loop.stopped
        lost[:, k] = jam & running
        loop.step(jam, mode, GRID[:, k], inside_at[k])
        sat += loop.saturated & running
        k_done[running & loop.stopped] = k + 1
        if loop.stopped.all():
            break
    finals = loop.norm
    out = []
    for i, t in enumerate(tasks):
        final = float(finals[i])
        kd = int(k_done[i])
        floor = loop.stop_reason[i].startswith(FLOOR_STOP)  # judged at the stop
        stopped = bool(loop.stop_reason[i]) and not floor
        sched = DoSSchedule.from_mask(lost[i, :kd], tau)
        b = budgets[i]
        budget_ok = True if b is None else bool(b.check(sched, kd * tau, tau).ok)
        stable = bool(final <= STABLE_FRACTION * x0 and sat[i] == 0 and not stopped)
        bp = bps[i]
        out.append({**t, "N": N, "tau_d": float(tau_ds[i]), "tau_D": bp.get("tau_D"),
                    "T": bp.get("T"),
                    "final_norm": final if math.isfinite(final) else math.inf,
                    "log10_final_over_x0": math.log10(final / x0)
                    if final > 0 and math.isfinite(final) else math.inf,
                    "saturations": int(sat[i]), "stopped": stopped, "stopped_at_floor": floor,
                    "stabilised": stable,
                    "budget_ok": budget_ok, "jams": int(lost[i].sum()), "periods": kd})
    return out


def _run_chunk(tasks: list[dict[str, Any]], engine: str = "auto") -> list[dict[str, Any]]:
    return run_batch(tasks, engine)


# ------------------------------------------------------------------------------ grids
def grid_axes(grid: str, strategy: str, size: int, system: str | None = None,
              base: dict[str, Any] | None = None) -> tuple[str, list[float], str, list[float]]:
    """``(x_name, xs, y_name, ys)``: tau_D (columns) x T (rows), or tau_d x N (around the
    paper's setting, or a custom system's ``base``)."""
    if grid == "tauD-T":
        xs = np.geomspace(0.5, 40.0, size)
        ys = np.geomspace(1.2, 40.0, size)
        return "tau_D", [float(v) for v in xs], "T", [float(v) for v in ys]
    if grid == "N-taud":
        _, st, _ = base_setting(strategy, system, base)
        Ns = st["N"] * np.geomspace(0.5, 2.0, size)
        odd = sorted({max(3, int(2 * round((n - 1) / 2) + 1)) for n in Ns})
        tds = st["tau_d"] * np.geomspace(0.5, 2.0, size)
        return "tau_d", [float(v) for v in tds], "N", [float(v) for v in odd]
    raise OptionError(f"grid must be one of {GRIDS}, got {grid!r}")


def make_tasks(grid: str, strategies: Sequence[str], attackers: Sequence[str], seeds: int,
               size: int, system: str | None = None,
               base: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    tasks = []
    extra: dict[str, Any] = {}
    if system is not None or base:
        extra = {"system": None if system is None else str(system), "base": dict(base or {})}
    for s in strategies:
        s = strategy_name(s)
        if grid == "tauD-T" and settings_name(s) in ("S4-TT", "S4-ET"):
            raise OptionError(f"{s} has an intermittent budget (n_min, n_max), not (tau_D, T)")
        if system is not None and system not in PRESETS:
            check_custom_base(s, grid, extra["base"])
        xn, xs, yn, ys = grid_axes(grid, s, size, system, base)
        for a in attackers:
            if a not in SWEEP_ATTACKERS:
                raise OptionError(f"attacker must be one of {SWEEP_ATTACKERS}, got {a!r}")
            for i, y in enumerate(ys):
                for j, x in enumerate(xs):
                    for seed in range(seeds):
                        tasks.append({"strategy": s, "attacker": a, "seed": seed, "i": i,
                                      "j": j, xn: x, yn: int(y) if yn == "N" else y, **extra})
    return tasks


def chunk_plan(tasks: list[dict[str, Any]], workers: int) -> list[list[int]]:
    """Task indices per chunk: one batch group (strategy, attacker, N) each, at most
    :data:`BATCH_ROWS` rows, at least two per worker; a row's result does not depend on its
    chunk."""
    order: dict[tuple[Any, ...], list[int]] = {}
    for i, t in enumerate(tasks):
        order.setdefault(_group_key(t), []).append(i)
    size = max(1, min(BATCH_ROWS, -(-len(tasks) // max(2 * workers, 1))))
    return [idx[j:j + size] for idx in order.values() for j in range(0, len(idx), size)]


#: Fault injection for the crash tests (tests/test_sweep_resume.py, make test-ray): when this
#: environment variable names a file that does not exist yet, the first chunk to see it creates
#: it and kills its own process.
FAULT_ENV = "SWQ_GYM_SWEEP_FAULT_ONCE"


def _run_chunk_safe(tasks: list[dict[str, Any]], engine: str = "auto") -> list[dict[str, Any]]:
    import os

    marker = os.environ.get(FAULT_ENV)
    if marker and not Path(marker).exists():
        Path(marker).write_text("killed once\n")
        os._exit(17)
    return run_batch(tasks, engine)


def run_tasks(tasks: list[dict[str, Any]], workers: int = 2, backend: str = "local",
              address: str | None = None, progress: bool | None = False,
              chunk_dir: Path | None = None, engine: str = "auto") -> list[dict[str, Any]]:
    """Run the tasks (in order) on ``engine`` (:func:`run_batch`) locally
    (``ProcessPoolExecutor``; 1 worker = in-process) or on Ray; the result list is in task order
    whatever the backend.

    With ``chunk_dir`` every finished chunk is written there at once, atomically
    (``chunk_<i>.json``), and chunks already there are read instead of run: a sweep killed at
    any point resumes where it stopped. ``chunk_dir/plan.json`` fixes the chunks (and the
    tasks) of the sweep; a resume with other tasks is refused. On Ray a task whose worker dies
    is retried (``max_retries``)."""
    from .._io import progress_bar
    from ._common import write_json

    engine = engine_name(engine)
    idx_chunks = chunk_plan(tasks, workers)
    done: dict[int, list[dict[str, Any]]] = {}
    if chunk_dir is not None:
        chunk_dir.mkdir(parents=True, exist_ok=True)
        planp = chunk_dir / "plan.json"
        plan = {"tasks": jsonable(tasks), "chunks": idx_chunks}
        if planp.is_file():
            old = json.loads(planp.read_text())
            if old["tasks"] != plan["tasks"]:
                raise OptionError(f"{str(chunk_dir)!r} holds the chunks of another sweep (other "
                                  "tasks); resume it with its own settings or use a new --out")
            idx_chunks = old["chunks"]
        else:
            write_json(planp, plan)
        for c in range(len(idx_chunks)):
            f = chunk_dir / f"chunk_{c:05d}.json"
            if f.is_file():
                done[c] = json.loads(f.read_text())
    todo = [c for c in range(len(idx_chunks)) if c not in done]
    chunks = {c: [tasks[i] for i in idx_chunks[c]] for c in todo}
    bar = progress_bar(total=len(tasks), progress=progress, desc="sweep", unit="run")
    bar.update(sum(len(v) for v in done.values()))

    def finished(c: int, res: list[dict[str, Any]]) -> None:
        done[c] = res
        if chunk_dir is not None:
            write_json(chunk_dir / f"chunk_{c:05d}.json", res)
        bar.update(len(res))

    if backend == "ray":
        try:
            import ray
        except ImportError:
            raise OptionError("--backend ray needs Ray: pip install 'swq-gym[ray]' (or "
                              "pip install ray)") from None
        started = not ray.is_initialized()
        if started:
            local = {} if address else {"runtime_env": {  # local workers die with the raylet
                "worker_process_setup_hook": "swq_gym._procs.die_with_parent"}}
            ray.init(address=address, num_cpus=None if address else workers,
                     include_dashboard=False, log_to_driver=False, **local)
        remote = ray.remote(max_retries=3)(_run_chunk_safe)
        refs = {remote.remote(chunks[c], engine): c for c in todo}
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for r in ready:
                finished(refs[r], ray.get(r))
        if started:
            ray.shutdown()
    elif backend == "local":
        if workers <= 1:
            for c in todo:
                finished(c, _run_chunk(chunks[c], engine))
        else:
            from concurrent.futures import as_completed

            from .._procs import process_pool

            with process_pool(workers) as ex:  # the workers die with this process
                futs = {ex.submit(_run_chunk, chunks[c], engine): c for c in todo}
                for fut in as_completed(futs):
                    finished(futs[fut], fut.result())
    else:
        raise OptionError(f"backend must be 'local' or 'ray', got {backend!r}")
    bar.close()
    result: list[dict[str, Any]] = [{}] * len(tasks)
    for c, idx in enumerate(idx_chunks):
        for i, row in zip(idx, done[c]):
            result[i] = row
    return result


# ------------------------------------------------------------------------------ tables, plots
def stability_maps(rows: list[dict[str, Any]], grid: str,
                   size: int) -> dict[tuple[str, str], np.ndarray]:
    """``(strategy, attacker) -> (len(ys), len(xs))`` share of seeds stabilised."""
    acc: dict[tuple[str, str], list[Any]] = {}
    for r in rows:
        key = (r["strategy"], r["attacker"])
        if key not in acc:
            _, xs, _, ys = grid_axes(grid, r["strategy"], size, r.get("system"), r.get("base"))
            acc[key] = [np.zeros((len(ys), len(xs))), np.zeros((len(ys), len(xs)))]
        acc[key][0][r["i"], r["j"]] += r["stabilised"]
        acc[key][1][r["i"], r["j"]] += 1
    return {k: v[0] / np.maximum(v[1], 1) for k, v in acc.items()}


def certified_mask(strategy: str, grid: str, xs: list[float], ys: list[float],
                   system: str | None = None, base: dict[str, Any] | None = None) -> Any:
    """The certified region on the grid (:func:`swq_gym.analysis.design.certified_grid`: the
    design tool's constants, chosen per point for S1/S1-cor, the sweep's own ``constants`` for
    the strategies whose laws read them); None if the grid is not (tau_D, T)."""
    if grid != "tauD-T":
        return None
    from ..analysis.design import certified_grid

    sysm, st, _ = base_setting(strategy, system, base)
    params: dict[str, Any] = {k: st[k] for k in ("kappa", "n0", "N_max") if k in st}
    if strategy == "S2" and "n_max" in st:
        params["n_max"] = st["n_max"]
    try:
        mask = certified_grid(sysm, strategy, xs, ys, constants=st.get("constants"),
                              N=st["N"], tau_d=st["tau_d"], **params)
    except OptionError as e:  # e.g. a custom system without a setting the theorem needs
        print(f"note: certified region of {strategy} unavailable: {e}")
        return None
    return np.asarray(mask, dtype=bool)


def summarise(rows: list[dict[str, Any]], grid: str, size: int,
              certified: dict[str, Any]) -> dict[str, Any]:
    maps = stability_maps(rows, grid, size)
    strategies = sorted({k[0] for k in maps})
    out: dict[str, Any] = {"strategies": {}}
    from .stats import share_ci
    from .stats import strongest as strongest_of

    for s in strategies:
        per = {a: float(m.mean()) for (ss, a), m in maps.items() if ss == s}
        shares = {a: share_ci(sum(bool(r["stabilised"]) for r in rows
                                  if r["strategy"] == s and r["attacker"] == a),
                              sum(1 for r in rows if r["strategy"] == s and r["attacker"] == a))
                  for a in per}
        attacks = [a for a in per if a != "none"] or list(per)  # "none" is the baseline
        # the strongest: the lowest stable share, named only where its binomial interval
        # separates from the runner-up's; otherwise every tied attacker counts
        pick = strongest_of({a: shares[a] for a in attacks}, key="share", higher=False)
        tied = pick["tied"] or [pick["name"]]
        strongest = pick["name"]
        m = np.min(np.stack([maps[(s, a)] for a in tied]), axis=0)
        tolerated = float((m >= 1.0).mean())  # cells where every seed of each stabilised
        broken = []
        cm = certified.get(s)
        if cm is not None:
            for r in rows:
                if r["strategy"] == s and cm[r["i"], r["j"]] and not r["stabilised"]:
                    broken.append({k: r[k] for k in ("attacker", "seed", "tau_D", "T", "N",
                                                     "tau_d", "final_norm", "saturations")})
        out["strategies"][s] = {
            "stable_share_by_attacker": per, "stable_share_ci_by_attacker": shares,
            "strongest_attacker": strongest, "strongest_text": pick["text"],
            "strongest_tied": pick["tied"],
            "tolerated_share_under_strongest": tolerated,
            "certified_share": None if cm is None else float(cm.mean()),
            "certified_but_unstable": broken[:20], "n_certified_but_unstable": len(broken),
        }
    tol = {s: out["strategies"][s]["tolerated_share_under_strongest"] for s in strategies}
    order = sorted(strategies, key=lambda s: -tol[s])
    out["ordering_by_tolerated_budget"] = order
    txt = order[0] if order else ""
    for a, b in zip(order, order[1:]):
        txt += (" = " if tol[a] == tol[b] else " > ") + b
    out["ordering_text"] = txt
    return out


def certified_note(cm: np.ndarray | None) -> str:
    """What a heatmap panel says of its certified region: nothing when it is drawn (the
    hatching shows it), that it is empty or that there is none."""
    if cm is None:
        return "no certified region computed"
    return "" if cm.any() else "no cell certified"


def plot_heatmaps(rows: list[dict[str, Any]], grid: str, size: int,
                  certified: dict[str, Any], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    maps = stability_maps(rows, grid, size)
    strategies = sorted({k[0] for k in maps})
    attackers = sorted({k[1] for k in maps})
    drawn = False  # a certified region drawn in some panel
    fig, axes = plt.subplots(len(strategies), len(attackers),
                             figsize=(3.4 * len(attackers) + 1.0, 3.1 * len(strategies) + 0.6),
                             squeeze=False, layout="constrained")
    for i, s in enumerate(strategies):
        r0 = next(r for r in rows if r["strategy"] == s)
        xn, xs, yn, ys = grid_axes(grid, s, size, r0.get("system"), r0.get("base"))
        for j, a in enumerate(attackers):
            ax = axes[i][j]
            m = maps.get((s, a))
            if m is None:
                ax.axis("off")
                continue
            im = ax.imshow(m, origin="lower", vmin=0, vmax=1, cmap="RdYlGn", aspect="auto")
            sx, sy = max(1, len(xs) // 5), max(1, len(ys) // 5)  # about five labels an axis
            ax.set_xticks(range(0, len(xs), sx), [f"{v:.3g}" for v in xs[::sx]], fontsize=6)
            ax.set_yticks(range(0, len(ys), sy), [f"{v:.3g}" for v in ys[::sy]], fontsize=6)
            cm = certified.get(s)
            note = certified_note(cm)
            if cm is not None and cm.any():  # the boundary, and the certified side hatched
                ax.contour(cm.astype(float), levels=[0.5], colors="k", linewidths=1.5)
                ax.contourf(cm.astype(float), levels=[0.5, 1.5], colors="none", hatches=["//"])
                drawn = True
            ax.set_title(f"{s} vs {a}" + (f"\n({note})" if note else ""), fontsize=8)
            ax.set_xlabel(xn, fontsize=7)
            ax.set_ylabel(yn, fontsize=7)
    fig.colorbar(im, ax=axes, shrink=0.6, label="share of seeds stabilised")
    fig.suptitle("measured stability" + ("; hatched: certified by the theorem" if drawn else ""),
                 fontsize=9)
    path.parent.mkdir(parents=True, exist_ok=True)
    from .._io import atomic_savefig

    atomic_savefig(fig, path, dpi=100)
    plt.close(fig)
    return path


def sweep(grid: str = "tauD-T", strategies: Sequence[str] = ("S1", "S3"),
          attackers: Sequence[str] = ("periodic", "random"), seeds: int = 3, size: int = 5,
          workers: int = 2, backend: str = "local", address: str | None = None,
          out: str | Path | None = None, progress: bool | None = False,
          overlay: bool = True, resume: bool = False, system: str | None = None,
          base: dict[str, Any] | None = None, engine: str = "auto") -> dict[str, Any]:
    """Run a sweep; with ``out`` write ``sweep.csv``, ``sweep.json`` and ``heatmaps.png``
    (atomically) and every finished chunk as it finishes (``out/chunks``).

    ``resume=True`` finishes the sweep whose chunks are in ``out``: its settings
    (``out/chunks/settings.json``) replace the given ones, its finished chunks are kept and
    the result equals an uninterrupted run's (tests/test_crash_safety.py).

    ``system``: a custom system file (.json/.toml) instead of the strategy's example; ``base``
    then gives what the paper's setting would (:func:`base_setting`: N, tau_d, t_end and the
    budget the grid does not set). ``engine``: :func:`run_batch`'s (``"auto"``: the batched
    engine, bit for bit the reference)."""
    chunk_dir = Path(out) / "chunks" if out is not None else None
    if resume:
        if chunk_dir is None or not (chunk_dir / "settings.json").is_file():
            raise OptionError(f"--resume {str(out)!r}: no sweep to resume there (no "
                              "chunks/settings.json)")
        st = json.loads((chunk_dir / "settings.json").read_text())
        grid, strategies, attackers = st["grid"], st["strategies"], st["attackers"]
        seeds, size = int(st["seeds"]), int(st["size"])
        system, base = st.get("system"), st.get("base")
        engine = st.get("engine", "auto")  # a sweep saved before engine= was the batched one
    engine = engine_name(engine)
    if seeds < 1 or size < 1:
        raise OptionError(f"seeds and size must be >= 1, got {seeds}, {size}")
    tasks = make_tasks(grid, strategies, attackers, seeds, size, system, base)
    if chunk_dir is not None:
        from ._common import write_json as _wj

        settings = {"grid": grid, "strategies": [strategy_name(s) for s in strategies],
                    "attackers": list(attackers), "seeds": seeds, "size": size,
                    "system": None if system is None else str(system), "base": base,
                    "engine": engine}
        sp = chunk_dir / "settings.json"
        if sp.is_file() and not resume and json.loads(sp.read_text()) != settings:
            raise OptionError(f"{str(out)!r} holds another sweep ({sp}); use --resume "
                              f"{str(out)!r} to finish it, or another --out")
        _wj(sp, settings)
    t0 = time.perf_counter()
    rows = run_tasks(tasks, workers, backend, address, progress, chunk_dir=chunk_dir,
                     engine=engine)
    dt = time.perf_counter() - t0
    certified: dict[str, Any] = {}
    if overlay:
        for s in sorted({r["strategy"] for r in rows}):
            _, xs, _, ys = grid_axes(grid, s, size, system, base)
            certified[s] = certified_mask(s, grid, xs, ys, system, base)
    periods = int(sum(r["periods"] for r in rows))
    res = {"grid": grid, "strategies": [strategy_name(s) for s in strategies],
           "attackers": list(attackers), "seeds": seeds, "size": size, "workers": workers,
           "backend": backend, "engine": engine, "runs": len(rows), "periods": periods,
           "seconds": dt,
           "periods_per_second": periods / max(dt, 1e-9),
           "summary": summarise(rows, grid, size, certified), "rows": rows}
    if out is not None:
        import io

        from ._common import atomic_write_text

        o = Path(out)
        o.mkdir(parents=True, exist_ok=True)
        buf = io.StringIO(newline="")
        keys = list(rows[0].keys())
        for r in rows:
            keys += [k for k in r if k not in keys]
        w = csv.DictWriter(buf, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow(jsonable(r))
        atomic_write_text(o / "sweep.csv", buf.getvalue())
        write_json(o / "sweep.json", res)
        res["heatmaps"] = str(plot_heatmaps(rows, grid, size, certified, o / "heatmaps.png"))
    return res
