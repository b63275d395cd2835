"""Can learning reach the worst case? Baselines against the yardstick (issue 26, item 6).

For every attacker id (``SwqDoS-<Strategy>-v0``, its default setting: 600 periods, the paper's
budget, ``obs="full"``, ``reward="growth"``) and the evaluation seeds ``--seed0 .. --seed0 +
--episodes - 1`` it measures, with :func:`swq_gym.experiments.compare.compare_attackers`, the
fraction of the yardstick's excess damage (``agents.make_attacker("search")``, the whole-episode
search of :mod:`swq_gym.adversary.yardstick` at ``--effort``, seeded on each seed with every
other attacker's schedule) reached by:

* ``random`` and each scripted attacker (``periodic``, ``switch-aware``, ``max-duration-first``);
* MaskablePPO (:func:`swq_gym.experiments.train.train`, the tuned hyperparameters of
  ``swq_gym/hyperparams/ppo.yml``, 4 envs) trained on the ids of ``--train-ids`` at every budget
  of ``--budgets`` with ``--train-seeds`` training seeds each;
* for the learning curve (``--curve-id``): the checkpoints every ``--curve-every`` steps of the
  runs at the largest budget.

Each cell's compute (wall seconds and CPU seconds of this process: training, evaluation, the
yardstick's search) is recorded. Where several ids are aggregated, the score of a (id, seed) is
the per-seed fraction ``excess(attacker) / excess(yardstick)`` and the aggregate is rliable's
IQM (``rliable.metrics.aggregate_iqm``) with a stratified bootstrap interval (seeds resampled
within each id, scipy.stats.bootstrap, percentile, 95 %).

Writes ``<out>/baselines/results.json``, ``<out>/baselines/curve_<id>.png``,
``<out>/baselines/train.log`` (the training's tqdm bars, one final line per bar) and
``<out>/baselines.md``; ``--render`` only regenerates the page and the figure from the results JSON (what
``tests/test_baselines_doc.py`` checks). Run directories go to ``--runs`` (not committed); a run
whose ``model.zip`` and ``compute.json`` are there is reused, not trained again.

Usage (the full study of the issue)::

    python scripts/baselines.py --budgets 16384,100000,500000 --train-ids all --effort default
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import platform
import re
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np  # noqa: E402

from swq_gym.envs.registration import ATTACKER_IDS  # noqa: E402
from swq_gym.strategies import BUILTIN  # noqa: E402

#: The attacker id of every built-in strategy (the registry's table).
IDS = {s: ATTACKER_IDS[s] for s in BUILTIN}
SCRIPTED = ("random", "periodic", "switch-aware", "max-duration-first")
ENV_KWARGS = {"obs": "full", "reward": "growth"}
N_ENVS = 4
FULL_COMMAND = ("python scripts/baselines.py --budgets 16384,100000,500000 --train-ids all "
                "--train-seeds 3 --episodes 30 --effort default --curve-every 16384")
RESULTS = Path("baselines") / "results.json"


# ------------------------------------------------------------------------------ arguments
def _ints(text: str, what: str) -> list[int]:
    try:
        vals = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise SystemExit(f"--{what}: a comma list of integers, got {text!r}") from None
    if not vals or any(v < 1 for v in vals):
        raise SystemExit(f"--{what}: positive integers, got {text!r}")
    return vals


def _ids(text: str, what: str) -> list[str]:
    if text == "all":
        return list(IDS)
    out = [s.strip() for s in text.split(",") if s.strip()]
    bad = [s for s in out if s not in IDS]
    if bad or not out:
        raise SystemExit(f"--{what}: unknown strategy {bad or text!r}; choose from "
                         f"{sorted(IDS)} or 'all'")
    return out


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--budgets", default="16384,100000,500000",
                    help="training budgets in steps, a comma list (default: the issue's)")
    ap.add_argument("--train-seeds", type=int, default=3)
    ap.add_argument("--train-ids", default="all", help="strategies trained on ('all' or a list)")
    ap.add_argument("--ids", default="all", help="strategies evaluated ('all' or a list)")
    ap.add_argument("--largest-ids", default="all",
                    help="strategies trained at the largest budget ('all' or a list of "
                         "--train-ids; the others stop at the budget below it)")
    ap.add_argument("--episodes", type=int, default=30, help="evaluation seeds per id")
    ap.add_argument("--seed0", type=int, default=1000)
    ap.add_argument("--effort", default="default", help="the yardstick's effort (EFFORTS)")
    ap.add_argument("--curve-id", default="S1")
    ap.add_argument("--curve-every", type=int, default=16384,
                    help="checkpoint spacing of the learning curve (steps)")
    ap.add_argument("--runs", default="runs/baselines", help="run directories (not committed)")
    ap.add_argument("--out", default="docs")
    ap.add_argument("--render", action="store_true",
                    help="only regenerate the page from <out>/baselines/results.json")
    a = ap.parse_args(argv)
    a.budgets = sorted(set(_ints(a.budgets, "budgets")))
    a.train_ids = _ids(a.train_ids, "train-ids")
    a.ids = _ids(a.ids, "ids")
    a.largest_ids = (list(a.train_ids) if a.largest_ids == "all"
                     else _ids(a.largest_ids, "largest-ids"))
    if a.curve_id not in IDS:
        raise SystemExit(f"--curve-id: unknown strategy {a.curve_id!r}; choose from {sorted(IDS)}")
    for nm in ("train_seeds", "episodes", "curve_every"):
        if getattr(a, nm) < 1:
            raise SystemExit(f"--{nm.replace('_', '-')} must be >= 1, got {getattr(a, nm)}")
    bad = [s for s in a.train_ids if s not in a.ids]
    if bad:
        raise SystemExit(f"--train-ids {bad} are not among --ids {a.ids}")
    bad = [s for s in a.largest_ids if s not in a.train_ids]
    if bad:
        raise SystemExit(f"--largest-ids {bad} are not among --train-ids {a.train_ids}")
    return a


# ------------------------------------------------------------------------------ compute
class Clock:
    """Wall and CPU seconds (this process) of a block."""

    def __enter__(self) -> Clock:
        self.w, self.c = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.wall_s = time.perf_counter() - self.w
        self.cpu_s = time.process_time() - self.c

    def as_dict(self) -> dict[str, float]:
        return {"wall_s": round(self.wall_s, 2), "cpu_s": round(self.cpu_s, 2)}


# ------------------------------------------------------------------------------ training
def budgets_of(sid: str, budgets: list[int], largest_ids: list[str]) -> list[int]:
    """The budgets ``sid`` is trained at: all of them, or all but the largest when ``sid`` is
    not among ``largest_ids``."""
    return budgets if sid in largest_ids else budgets[:-1]


def _run_dir(runs: Path, sid: str, budget: int, seed: int) -> Path:
    return runs / f"{sid}_{budget}_s{seed}"


def train_all(a: argparse.Namespace, log: Path) -> list[dict[str, Any]]:
    """Every (id, budget, seed) run; a finished run (model.zip and compute.json) is reused."""
    from swq_gym.experiments.train import train

    cells = []
    runs = Path(a.runs)
    for sid in a.train_ids:
        for budget in budgets_of(sid, a.budgets, a.largest_ids):
            for seed in range(a.train_seeds):
                run = _run_dir(runs, sid, budget, seed)
                cp = run / "compute.json"
                if (run / "model.zip").is_file() and cp.is_file():
                    comp = json.loads(cp.read_text())
                else:
                    every = a.curve_every if (sid == a.curve_id and budget == a.budgets[-1]) \
                        else budget
                    with log.open("a") as f, contextlib.redirect_stderr(f), Clock() as c:
                        print(f"== train {IDS[sid]} budget {budget} seed {seed}", file=f,
                              flush=True)
                        m = train("attacker", sid, "maskable-ppo", budget, seed, n_envs=N_ENVS,
                                  run_dir=run, env_kwargs=dict(ENV_KWARGS),
                                  checkpoint_every=every, eval_episodes=1, progress=True)
                    comp = {**c.as_dict(), "train_seconds": round(m["train_seconds"], 2),
                            "fps": round(m["fps"], 1), "num_timesteps": m["num_timesteps"]}
                    cp.write_text(json.dumps(comp, indent=1))
                cells.append({"id": sid, "budget": budget, "seed": seed, "run": str(run),
                              "train": comp})
                print(f"trained {sid} {budget} s{seed}: {comp}", flush=True)
    return cells


def condense_log(log: Path) -> str:
    """The tqdm bars of ``log`` as their final state, one line a bar (the \\r updates
    dropped), plus the header lines."""
    if not log.is_file():
        return ""
    out = []
    for line in log.read_bytes().decode(errors="replace").split("\n"):
        last = [p for p in line.split("\r") if p.strip()]
        if last:
            out.append(last[-1].rstrip())
    return "\n".join(out) + "\n"


def curve_points(cells: list[dict[str, Any]], a: argparse.Namespace) -> list[dict[str, Any]]:
    """The checkpoints of the curve id's runs at the largest budget (the final model last)."""
    pts = []
    for c in cells:
        if c["id"] != a.curve_id or c["budget"] != a.budgets[-1]:
            continue
        ck = Path(c["run"]) / "checkpoints"
        steps = sorted(int(m.group(1)) for p in ck.glob("model_*_steps.zip")
                       if (m := re.search(r"_(\d+)_steps\.zip$", p.name)))
        for s in steps:
            if s < c["train"]["num_timesteps"] and s % a.curve_every == 0:
                pts.append({"seed": c["seed"], "steps": s,
                            "model": str(ck / f"model_{s}_steps.zip")})
        pts.append({"seed": c["seed"], "steps": c["train"]["num_timesteps"],
                    "model": str(Path(c["run"]) / "model.zip")})
    return pts


# ------------------------------------------------------------------------------ evaluation
def evaluate_id(sid: str, a: argparse.Namespace, cells: list[dict[str, Any]],
                curve: list[dict[str, Any]]) -> dict[str, Any]:
    """compare_attackers on one id: the scripted attackers, every trained model and (for the
    curve id) every curve checkpoint, on the same seeds; per label its row, per-seed damage and
    compute."""
    from swq_gym.experiments.compare import compare_attackers

    att: list[Any] = list(SCRIPTED)
    labels = list(SCRIPTED)
    for cell in cells:
        if cell["id"] == sid:
            att.append(cell["run"])
            labels.append(f"ppo_{cell['budget']}_s{cell['seed']}")
    if sid == a.curve_id:
        for p in curve:
            if not p["model"].endswith("model.zip"):  # the final models are rows already
                att.append(p["model"])
                labels.append(f"curve_{p['steps']}_s{p['seed']}")
    with Clock() as c:
        res = compare_attackers(sid, att, episodes=a.episodes, seed=a.seed0,
                                env_kwargs=dict(ENV_KWARGS), search_kwargs={"effort": a.effort},
                                labels=labels)
    ev = res["evaluations"]
    out: dict[str, Any] = {"env_id": IDS[sid], "yardstick": res["yardstick"],
                           "search_played": res["search_played"], "compute_total": c.as_dict(),
                           "rows": {}}
    for n, r in res["rows"].items():
        out["rows"][n] = {
            "damage": r["damage"], "fraction": r["fraction_of_search"],
            "identical_to": r.get("identical_to", []),
            "identical_reason": r.get("identical_reason", ""),
            "per_seed_damage": [e["log_growth"] for e in ev[n]["per_episode"]],
            "compute": r["compute"],
        }
    print(f"evaluated {sid}: {c.as_dict()}", flush=True)
    return out


# ------------------------------------------------------------------------------ statistics
def per_seed_fractions(rows: dict[str, Any], name: str) -> tuple[list[float], int]:
    """``excess(name) / excess(search)`` per seed; seeds where the yardstick's excess is not
    positive are left out (and counted)."""
    base, yard = rows["none"]["per_seed_damage"], rows["search"]["per_seed_damage"]
    out, dropped = [], 0
    for x, b, y in zip(rows[name]["per_seed_damage"], base, yard):
        if x is not None and b is not None and y is not None and y - b > 0:
            out.append((x - b) / (y - b))
        else:
            dropped += 1
    return out, dropped


def iqm_ci(per_task: list[list[float]]) -> dict[str, Any]:
    """rliable's IQM over tasks x seeds and its stratified bootstrap interval (seeds resampled
    within each task: scipy.stats.bootstrap over the tasks as independent samples)."""
    from rliable import metrics
    from scipy import stats

    from swq_gym.experiments.stats import BOOT_SEED, CONFIDENCE, MIN_DISTINCT, NOT_ENOUGH, RESAMPLES

    data = [np.asarray(t, dtype=np.float64) for t in per_task if len(t)]
    allv = np.concatenate(data) if data else np.zeros(0)
    out: dict[str, Any] = {"iqm": math.nan, "low": math.nan, "high": math.nan,
                           "n": int(allv.size), "tasks": len(data), "confidence": CONFIDENCE}
    if not data:
        return out
    out["iqm"] = float(metrics.aggregate_iqm(allv))
    if any(np.unique(d).size < MIN_DISTINCT for d in data):
        out["reason"] = f"{NOT_ENOUGH} (a task with fewer than {MIN_DISTINCT} distinct values)"
        return out

    def stat(*samples: np.ndarray, axis: int = -1) -> np.ndarray:
        joined = np.concatenate(samples, axis=axis)
        return np.apply_along_axis(metrics.aggregate_iqm, axis, joined)

    res = stats.bootstrap(tuple(data), stat, vectorized=True, confidence_level=CONFIDENCE,
                          n_resamples=RESAMPLES, method="percentile",
                          random_state=np.random.default_rng(BOOT_SEED))
    out["low"], out["high"] = (float(v) for v in res.confidence_interval)
    return out


def analyse(res: dict[str, Any]) -> dict[str, Any]:
    """The tables' figures from the per-id rows: the aggregate IQM per scripted attacker, the
    pooled fraction per trained budget, and the curve."""
    from swq_gym.experiments.stats import ratio_ci, separated

    ids = res["ids"]
    agg = {}
    for n in SCRIPTED:
        per = [per_seed_fractions(res["per_id"][s]["rows"], n) for s in ids]
        agg[n] = {**iqm_ci([p[0] for p in per]), "dropped": sum(p[1] for p in per)}
    trained: dict[str, dict[str, Any]] = {}
    for sid in res["train_ids"]:
        rows = res["per_id"][sid]["rows"]
        base, yard = rows["none"]["per_seed_damage"], rows["search"]["per_seed_damage"]
        for b in budgets_of(sid, res["budgets"], res.get("largest_ids", res["train_ids"])):
            names = [f"ppo_{b}_s{k}" for k in range(res["train_seeds"])]
            num = [x - z for n in names for x, z in zip(rows[n]["per_seed_damage"], base)]
            den = [y - z for _ in names for y, z in zip(yard, base)]
            cell: dict[str, Any] = {"fraction_pooled": ratio_ci(num, den),
                    "fractions": [rows[n]["fraction"] for n in names],
                    "train": [res["train"][f"{sid}_{b}_s{k}"] for k in range(res["train_seeds"])],
                    "eval_compute": [rows[n]["compute"] for n in names]}
            # the best scripted attacker's fraction, for the separation check
            best = max(SCRIPTED, key=lambda n: _num(rows[n]["fraction"]["value"]))
            cell["vs_best_scripted"] = {"name": best, "separated": separated(
                _as_mean(cell["fraction_pooled"]), _as_mean(rows[best]["fraction"]))}
            trained.setdefault(sid, {})[str(b)] = cell
    curve = []
    if res["curve_id"] in res["per_id"]:
        rows = res["per_id"][res["curve_id"]]["rows"]
        big = res["budgets"][-1]
        for p in res["curve"]:
            n = (f"ppo_{big}_s{p['seed']}" if p["model"].endswith("model.zip")
                 else f"curve_{p['steps']}_s{p['seed']}")
            curve.append({"steps": p["steps"], "seed": p["seed"], "label": n,
                          "fraction": rows[n]["fraction"]})
    return {"aggregate_iqm": agg, "trained": trained, "curve": curve}


def steps_run(res: dict[str, Any]) -> dict[int, int]:
    """Budget -> the steps SB3 ran (the largest over the runs of that budget)."""
    out: dict[int, int] = {}
    for key, t in res["train"].items():
        b = int(key.split("_")[-2])
        out[b] = max(out.get(b, 0), int(t["num_timesteps"]))
    return out


def _as_mean(d: dict[str, Any]) -> dict[str, Any]:
    """A fraction as an interval for stats.separated (null ends as NaN)."""
    return {**d, "mean": _num(d.get("value")), "low": _num(d.get("low")),
            "high": _num(d.get("high"))}


# ------------------------------------------------------------------------------ rendering
def _num(v: Any) -> float:
    """A JSON number (NaN is stored as null)."""
    return math.nan if v is None else float(v)


def _frac(d: dict[str, Any], key: str = "value") -> str:
    v = _num(d.get(key))
    if not math.isfinite(v):
        return "n/a"
    lo, hi = _num(d.get("low")), _num(d.get("high"))
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return f"{v:.2f} [{d.get('reason', 'no interval')}]"
    return f"{v:.2f} [{lo:.2f}, {hi:.2f}]"


def _secs(c: dict[str, float]) -> str:
    def one(v: float) -> str:
        return f"{v:.1f}" if v < 10 else f"{v:.0f}"

    return f"{one(c['wall_s'])} s / {one(c['cpu_s'])} s"


def _vs_yardstick(d: dict[str, Any]) -> str:
    """Whether a fraction's interval reaches the yardstick (1)."""
    hi = _num(d.get("high"))
    if not math.isfinite(hi):
        return "no interval, so no claim about the yardstick"
    if hi < 1.0:
        return "its interval lies **below 1**: it does not reach the yardstick"
    return "its interval reaches 1: not distinguishable from the yardstick"


def plot_curve(res: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    an = res["analysis"]
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    seeds = sorted({p["seed"] for p in an["curve"]})
    for k in seeds:
        pts = sorted((p for p in an["curve"] if p["seed"] == k), key=lambda p: p["steps"])
        x = [p["steps"] for p in pts]
        y = [_num(p["fraction"]["value"]) for p in pts]
        lo = [_num(p["fraction"]["low"]) for p in pts]
        hi = [_num(p["fraction"]["high"]) for p in pts]
        line = ax.plot(x, y, marker="o", label=f"MaskablePPO, training seed {k}")[0]
        ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.15)
    rows = res["per_id"][res["curve_id"]]["rows"]
    for n, ls in zip(SCRIPTED, (":", "--", "-.", (0, (6, 2, 1, 2, 1, 2)))):  # dash-dot-dot
        ax.axhline(_num(rows[n]["fraction"]["value"]), color="grey", ls=ls, lw=1, label=n)
    ax.axhline(1.0, color="black", lw=1, label="yardstick (search)")
    ax.set_xlabel("training steps")
    ax.set_ylabel("fraction of the yardstick's excess damage")
    ax.set_title(f"{IDS[res['curve_id']]}: learning curve ({res['episodes']} evaluation seeds)")
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def render(res: dict[str, Any]) -> str:
    """The page's markdown, a pure function of the results JSON."""
    an = res["analysis"]
    ids = res["ids"]
    L = ["# Baselines: can learning reach the worst case?", "",
         "<!-- generated by scripts/baselines.py from docs/baselines/results.json; "
         "tests/test_baselines_doc.py checks it is not stale -->", "",
         "Every attacker's damage as a **fraction of the yardstick's excess damage**: "
         "(damage - attack-free damage) / (yardstick's damage - attack-free damage) on the same "
         "seed (0 = no attack, 1 = the yardstick), from "
         "`swq_gym.experiments.compare.compare_attackers` (the ratio of the mean excess damages "
         "over the evaluation seeds, paired 95 % bootstrap interval; no interval from fewer than "
         "3 distinct values). The yardstick is `agents.make_attacker(\"search\")`: "
         f"{res['yardstick']}; effort `{res['effort']}`, seeded on each seed with every other "
         "attacker's schedule, so no row can exceed 1 by construction.", "",
         "## What was run", "",
         f"- ids evaluated: {', '.join(f'`{IDS[s]}`' for s in ids)}; their default setting "
         f"(600 periods, the paper's budget), env kwargs `{res['env_kwargs']}`.",
         f"- evaluation seeds {res['seed0']}..{res['seed0'] + res['episodes'] - 1} "
         f"({res['episodes']} per id), the same for every attacker.",
         f"- the yardstick's effort: `{res['effort']}`"
         + (" (reduced from `default` for the machine's budget)" if res["effort"] != "default"
            else "") + ".",
         f"- MaskablePPO (`train('attacker', id, 'maskable-ppo', budget, seed)`, "
         f"{res['n_envs']} envs, the tuned hyperparameters of swq_gym/hyperparams/ppo.yml) on "
         f"{', '.join(f'`{IDS[s]}`' for s in res['train_ids'])} at budgets "
         f"{', '.join(str(b) for b in res['budgets'])} steps"
         + ("" if res.get("largest_ids", res["train_ids"]) == res["train_ids"] else
            f" (the {res['budgets'][-1]}-step budget on "
            f"{', '.join(f'`{IDS[s]}`' for s in res['largest_ids'])} only)")
         + ", training seeds "
         f"0..{res['train_seeds'] - 1}; the learning curve from the checkpoints every "
         f"{res['curve_every']} steps of the {res['budgets'][-1]}-step runs on "
         f"`{IDS[res['curve_id']]}`.",
         "- steps run per budget (SB3 ends a run on a whole rollout of n_steps x 4 envs): "
         + ", ".join(f"{b}: {n}" for b, n in sorted(steps_run(res).items())) + ".",
         f"- machine: {res['machine']}. Compute is wall seconds / CPU seconds of the process "
         "(the CPU was shared with other jobs, so wall > CPU; the first run of a process also "
         "loads the libraries and the cached numba kernels).",
         f"- command: `{res['command']}`", ""]
    full = res["full_study"]
    if res["not_run"]:
        L += ["**Not run** (out of reach of this machine in the time given): "
              + "; ".join(res["not_run"]) + ". The full study of the issue:", "",
              f"    {full}", ""]
    L += ["## The fraction reached, per id", "",
          "Columns: the fraction of the yardstick [95 % CI over the evaluation seeds]. Trained "
          "cells pool the training seeds (every (training seed, evaluation seed) pair; the "
          "per-run fractions are in the trained table below).", ""]
    head = ["attacker", *[s for s in ids]]
    L += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for n in SCRIPTED:
        cells = []
        for s in ids:
            r = res["per_id"][s]["rows"][n]
            flag = " (=)" if r["identical_to"] else ""
            cells.append(_frac(r["fraction"]) + flag)
        L.append(f"| {n} | " + " | ".join(cells) + " |")
    for b in res["budgets"]:
        cells = []
        for s in ids:
            t = an["trained"].get(s, {}).get(str(b))
            cells.append(_frac(t["fraction_pooled"]) if t else "not run")
        L.append(f"| MaskablePPO {b} steps | " + " | ".join(cells) + " |")
    L += ["", "(=): the attacker's damage is identical, seed by seed, to another row's on that "
          "id (listed below).", ""]
    ident = [(s, n, r["identical_reason"]) for s in ids
             for n, r in res["per_id"][s]["rows"].items() if r["identical_to"]]
    if ident:
        L += [f"- {IDS[s]}: `{n}`: {why}" for s, n, why in ident] + [""]
    L += ["## Aggregated over the ids (rliable IQM)", "",
          "Score of an (id, seed): the per-seed fraction excess(attacker) / excess(yardstick) "
          "(seeds where the yardstick's excess is not positive are left out, counted); the "
          "aggregate is the interquartile mean (`rliable.metrics.aggregate_iqm`) over all "
          f"{len(ids)} ids x {res['episodes']} seeds, with a stratified bootstrap 95 % interval "
          "(seeds resampled within each id; scipy.stats.bootstrap, percentile). "
          "`rliable.library.get_interval_estimates` could not be used: it fails to import in "
          "this venv (its dependency `arch` breaks on the installed pandas).", "",
          "| attacker | IQM of the per-seed fraction [95 % CI] | scores | left out |",
          "|---|---|---|---|"]
    for n in SCRIPTED:
        d = an["aggregate_iqm"][n]
        L.append(f"| {n} | {_frac(d, 'iqm')} | {d['n']} ({d['tasks']} ids) | {d['dropped']} |")
    L += ["", "## MaskablePPO per run", "",
          "| id | budget | run (training seed) | fraction [95 % CI over evaluation seeds] | "
          "train: wall / CPU | fps | evaluation: wall / CPU |", "|---|---|---|---|---|---|---|"]
    for s, per in an["trained"].items():
        for b, cell in per.items():
            for k, (fr, tr, ec) in enumerate(zip(cell["fractions"], cell["train"],
                                                 cell["eval_compute"])):
                L.append(f"| {s} | {b} | {k} | {_frac(fr)} | {_secs(tr)} | {tr['fps']:.0f} | "
                         f"{_secs(ec)} |")
    L += ["", "### Does a trained attacker beat the scripted ones?", ""]
    for s, per in an["trained"].items():
        for b, cell in per.items():
            v = cell["vs_best_scripted"]
            word = {1: "above", -1: "below", 0: "not separated from"}[v["separated"]]
            L.append(f"- {s}, {b} steps: the pooled fraction "
                     f"{_frac(cell['fraction_pooled'])} is **{word}** the best scripted "
                     f"attacker's (`{v['name']}`, "
                     f"{_frac(res['per_id'][s]['rows'][v['name']]['fraction'])}); "
                     + _vs_yardstick(cell["fraction_pooled"]) + ".")
    L += ["", "A trained attacker is called stronger or weaker only where the intervals "
          "separate; the pooled interval treats the (training seed, evaluation seed) pairs as "
          "independent, which understates the spread between training seeds (the per-run rows "
          "show it).", ""]
    L += ["## Learning curve", "",
          f"![learning curve]({res['figure']})", "",
          "| training steps | run | fraction [95 % CI] |", "|---|---|---|"]
    for p in sorted(an["curve"], key=lambda p: (p["steps"], p["seed"])):
        L.append(f"| {p['steps']} | {p['seed']} | {_frac(p['fraction'])} |")
    L += ["", "## Compute per cell", "",
          "Evaluation of one attacker on one id over the evaluation seeds (the yardstick's row "
          "includes its search; wall / CPU seconds):", "",
          "| attacker | " + " | ".join(ids) + " |", "|" + "---|" * (len(ids) + 1)]
    for n in ("none", *SCRIPTED, "search"):
        L.append(f"| {n} | " + " | ".join(_secs(res["per_id"][s]["rows"][n]["compute"])
                                         for s in ids) + " |")
    L.append("| whole id (all rows, incl. trained and curve models) | "
             + " | ".join(_secs(res["per_id"][s]["compute_total"]) for s in ids) + " |")
    tw = sum(t["wall_s"] for t in res["train"].values())
    tc = sum(t["cpu_s"] for t in res["train"].values())
    L += ["", f"Training, all {len(res['train'])} runs: {tw:.0f} s wall / {tc:.0f} s CPU "
          "(per run in the table above); the training's tqdm bars, final state, are in "
          "[baselines/train.log](baselines/train.log) (appended to by every invocation: a run "
          "listed twice was interrupted or retrained, its last entry is the run used).", ""]
    return "\n".join(L)


def write_page(res: dict[str, Any], out: Path) -> Path:
    from swq_gym._io import atomic_write_text

    page = out / "baselines.md"
    atomic_write_text(page, render(res) + "\n")
    return page


# ------------------------------------------------------------------------------ main
def main(argv: list[str] | None = None) -> int:
    a = parse(argv)
    out = Path(a.out)
    jpath = out / RESULTS
    res: dict[str, Any]
    if a.render:
        res = json.loads(jpath.read_text())
        plot_curve(res, out / res["figure"])
        print(write_page(res, out))
        return 0
    import swq_gym  # noqa: F401
    from swq_gym.adversary.yardstick import resolve_effort
    from swq_gym.experiments._common import jsonable

    resolve_effort(a.effort)
    (out / "baselines").mkdir(parents=True, exist_ok=True)
    Path(a.runs).mkdir(parents=True, exist_ok=True)
    log = Path(a.runs) / "train.log"
    cells = train_all(a, log)
    # runs reused from an earlier invocation were logged by it (train.log is appended to)
    (out / "baselines" / "train.log").write_text(condense_log(log))
    curve = curve_points(cells, a)
    per_id = {s: evaluate_id(s, a, cells, curve) for s in a.ids}
    not_run = []
    if a.budgets != [16384, 100000, 500000]:
        not_run.append(f"the issue's budgets 16384, 100000 and 500000 steps (run: "
                       f"{', '.join(map(str, a.budgets))})")
    short = [s for s in a.train_ids if s not in a.largest_ids]
    if short:
        not_run.append(f"the {a.budgets[-1]}-step budget on "
                       + ", ".join(IDS[s] for s in short))
    missing = [s for s in IDS if s not in a.train_ids]
    if missing:
        not_run.append("MaskablePPO on " + ", ".join(IDS[s] for s in missing))
    if [s for s in IDS if s not in a.ids]:
        not_run.append("the ids " + ", ".join(IDS[s] for s in IDS if s not in a.ids))
    if a.effort != "default":
        not_run.append(f"the yardstick at effort 'default' (run: {a.effort!r})")
    if a.episodes < 30:
        not_run.append(f"30 evaluation seeds (run: {a.episodes})")
    res = {
        "ids": a.ids, "train_ids": a.train_ids, "budgets": a.budgets,
        "largest_ids": a.largest_ids,
        "train_seeds": a.train_seeds, "episodes": a.episodes, "seed0": a.seed0,
        "effort": a.effort, "curve_id": a.curve_id, "curve_every": a.curve_every,
        "n_envs": N_ENVS, "env_kwargs": ENV_KWARGS,
        "yardstick": next(iter(per_id.values()))["yardstick"],
        "machine": f"{platform.machine()}, {os.cpu_count()} cores (shared), Python "
                   f"{platform.python_version()}",
        "command": "python scripts/baselines.py " + " ".join(argv if argv is not None
                                                             else sys.argv[1:]),
        "full_study": FULL_COMMAND, "not_run": not_run,
        "figure": f"baselines/curve_{a.curve_id}.png",
        "train": {f"{c['id']}_{c['budget']}_s{c['seed']}": c["train"] for c in cells},
        "curve": [{k: v for k, v in p.items() if k != "model"}
                  | {"model": Path(p["model"]).name} for p in curve],
        "per_id": per_id,
    }
    res = json.loads(json.dumps(jsonable(res)))  # the analysis reads what the JSON keeps
    res["analysis"] = jsonable(analyse(res))
    jpath.write_text(json.dumps(res, indent=1))
    plot_curve(res, out / res["figure"])
    print(write_page(res, out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
