"""The headline experiment (``make demo``): paper figures, trained vs scripted attackers, a
(tau_D, T) sweep, and ``results/report.md`` with the measured findings."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from .. import paper, systems

SCRIPTED = ("none", "periodic", "random", "switch-aware", "max-duration-first")


def _zoom_in_factors() -> str:
    """The attack-free zoom-in factors of S2 (Lambda^2_p) and S3 (Upsilon^2_p) on Example A at
    the paper's N, with certified and with printed constants (computed, not quoted)."""
    from ..strategies.s2 import s2_constants
    from ..strategies.s3 import s3_constants

    sysA = systems.get("A")
    parts = []
    for src in ("computed", "paper"):
        l2 = s2_constants(sysA, 125, 18, src).L2
        u2 = s3_constants(sysA, 175, src).U2
        parts.append(f"{src} constants: Lambda^2 = {np.round(l2, 4).tolist()} (S2, N = 125), "
                     f"Upsilon^2 = {np.round(u2, 4).tolist()} (S3, N = 175)")
    return ("the quantizer range shrinks between attacks only if these factors are < 1; "
            + "; ".join(parts) + ". With certified decay constants the paper's N is too small "
            "for Example A (the range grows even without attack, and the coarse quantization "
            "lets the state drift); the printed constants give factors < 1 but are invalid "
            "bounds (docs/reproduction.md), so the range then misses the state "
            "(results/invariants.md).")


def _paper_point_certified(strategy: str) -> bool | None:
    try:
        from ..analysis.feasibility import certified_region
    except ImportError:
        return None
    st = paper.settings("A", strategy)
    try:
        r = certified_region("A", strategy, N=st["N"], tau_d=st["tau_d"],
                             tau_D_grid=[st["tau_D"]], T_grid=[st["T"]])
    except Exception:
        return None
    return bool(r.mask[0, 0])


def run_demo(out: str | Path = "results", budget_minutes: float = 8.0,
             timesteps: int = 4096, episodes: int = 20, seed: int = 0) -> dict[str, Any]:
    """Run every step and write ``out/report.md``; returns the measured figures."""
    from ..cli import reproduce_example_b, reproduce_panel
    from .evaluate import evaluate, write_eval
    from .sweep import sweep
    from .train import train

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    timing: dict[str, float] = {}
    # (a) the paper's figures
    figs: list[str] = []
    for example, strats in paper.FIGURES:
        if example == "B":
            figs.append(reproduce_example_b(out, seed=seed)["figure"])
        else:
            figs.append(reproduce_panel(example, strats[0], out, seed=seed)["figure"])
    timing["figures"] = time.perf_counter() - t0
    # (b) trained attackers, (c) against the scripted ones under the same (paper) budget
    evals: dict[str, dict[str, Any]] = {}
    trained: dict[str, Any] = {}
    for s in ("S1", "S3"):
        t1 = time.perf_counter()
        run = out / "demo_runs" / f"attacker_{s}"
        trained[s] = train("attacker", s, "maskable-ppo", timesteps, seed, n_envs=4,
                           run_dir=run, checkpoint_every=timesteps // 2, eval_episodes=3,
                           progress=False)
        timing[f"train_{s}"] = time.perf_counter() - t1
        t1 = time.perf_counter()
        evals[s] = {}
        for a in (*SCRIPTED, str(run)):
            res = evaluate(s, a, episodes=episodes, seed=1000 + seed, keep_norms=True)
            key = "trained" if a == str(run) else a
            write_eval(res, out / "demo_eval" / f"{s}_{key}")
            evals[s][key] = {k: res[k] for k in ("stabilised_fraction", "damage", "final_norm",
                                                  "saturations", "desyncs", "jams",
                                                  "budget_ok_fraction", "per_episode")}
        timing[f"evaluate_{s}"] = time.perf_counter() - t1
    # (d) a sweep on the batched core (8x8 grid, the attack-free baseline and four attackers)
    t1 = time.perf_counter()
    sw = sweep("tauD-T", ["S1", "S2", "S3"],
               ["none", "periodic", "random", "switch-aware", "max-duration-first"],
               seeds=3, size=8, workers=2, out=out / "demo_sweep")
    timing["sweep"] = time.perf_counter() - t1
    total = time.perf_counter() - t0
    timing["total"] = total
    report = _report(out, figs, trained, evals, sw, timing, budget_minutes, episodes, timesteps)
    (out / "report.md").write_text(report)
    summary = {"timing_seconds": timing, "report": str(out / "report.md"),
               "sweep_periods_per_second": sw["periods_per_second"]}
    (out / "demo.json").write_text(json.dumps(summary, indent=2))
    return summary


def _fmt(v: float) -> str:
    return "inf" if not math.isfinite(v) else f"{v:+.2f}"


def _report(out: Path, figs: list[str], trained: dict[str, Any], evals: dict[str, Any],
            sw: dict[str, Any], timing: dict[str, float], budget_minutes: float,
            episodes: int, timesteps: int) -> str:
    L: list[str] = ["# swq-gym demo report", ""]
    L.append(f"Total wall time {timing['total']:.0f} s (budget {budget_minutes:.0f} min); "
             + ", ".join(f"{k} {v:.0f} s" for k, v in timing.items() if k != "total") + ".")
    L += ["", "## Paper figures", ""]
    L += [f"- [{Path(f).name}]({Path(f).relative_to(out) if Path(f).is_relative_to(out) else f})"
          for f in figs]
    L += ["", "## Trained (MaskablePPO) vs scripted attackers, paper budget", "",
          f"Each attacker: {episodes} episodes, seeds 1000..{1000 + episodes - 1}; damage = "
          "median log(||x(t_K)|| / ||x0||) (higher = worse for the loop); stabilised = "
          "||x(t_K)|| <= 0.1 ||x0|| with no saturation. Trained attackers: "
          f"{timesteps} timesteps each (obs='full', reward='growth').", ""]
    finding1 = []
    for s, ev in evals.items():
        fps = trained[s]["fps"]
        L.append(f"### {s} (training {fps:.0f} steps/s)")
        L.append("")
        L.append("| attacker | damage | stabilised | median final norm | saturations | "
                 "budget ok |")
        L.append("|---|---|---|---|---|---|")
        for a, r in ev.items():
            L.append(f"| {a} | {_fmt(r['damage'])} | {r['stabilised_fraction']:.0%} | "
                     f"{r['final_norm']['median']:.3g} | {r['saturations']['total']} | "
                     f"{r['budget_ok_fraction']:.0%} |")
        L.append("")
        best_scripted = max((a for a in ev if a not in ("trained", "none")),
                            key=lambda a: ev[a]["damage"])
        beats = ev["trained"]["damage"] > ev[best_scripted]["damage"]

        def spread(r: dict[str, Any]) -> float:  # IQR of log(||x(t_K)||) across episodes
            q25, q75 = r["final_norm"]["q25"], r["final_norm"]["q75"]
            return math.log(q75 / q25) if q25 > 0 and q75 < math.inf else math.inf

        gap = abs(ev["trained"]["damage"] - ev[best_scripted]["damage"])
        noisy = gap < 0.5 * min(spread(ev["trained"]), spread(ev[best_scripted]))
        finding1.append((s, beats, ev["trained"]["damage"], best_scripted,
                         ev[best_scripted]["damage"], noisy))
        L.append(f"![{s}](demo_eval/{s}_trained/eval.png)")
        L.append("")
    L += ["## Sweep (tau_D, T)", "",
          f"{sw['runs']} runs, {sw['periods']} periods in {sw['seconds']:.1f} s "
          f"({sw['periods_per_second']:.0f} periods/s, 2 workers). "
          "![heatmaps](demo_sweep/heatmaps.png)", ""]
    summ = sw["summary"]
    for s, d in summ["strategies"].items():
        L.append(f"- {s}: stable share by attacker {json.dumps(d['stable_share_by_attacker'])}; "
                 f"strongest {d['strongest_attacker']}; grid share tolerated by every seed "
                 f"{d['tolerated_share_under_strongest']:.0%}; certified share "
                 f"{d['certified_share']}.")
    L += ["", "## Findings (measured)", ""]
    for s, beats, dt, bs, db, noisy in finding1:
        L.append(f"1. {s}: the trained attacker's damage {_fmt(dt)} "
                 f"{'exceeds' if beats else 'does not exceed'} the best scripted one "
                 f"({bs}, {_fmt(db)})"
                 + (f"; the gap is under half the episodes' interquartile spread, so {episodes} "
                    "episodes cannot tell them apart." if noisy else "."))
    any_beat = any(b for _, b, *_ in finding1)
    any_clear = any(b and not noisy for _, b, _, _, _, noisy in finding1)
    verdict = ("yes" if any_clear else
               "by the medians only, not beyond the episode spread" if any_beat else "no")
    L.append(f"   So a trained attacker beats every scripted one for at least one strategy: "
             f"**{verdict}** (at this short training budget).")
    L.append(f"2. Ordering of tolerated budgets under each strategy's strongest attacker "
             f"(share of the grid where every seed stabilised): **{summ['ordering_text']}**. "
             "The paper claims S1 > S2 > S3. Caveat: with the paper's N and tau_d, S2 and S3 do "
             "not reach 0.1 ||x0|| within 30 s even without attack (attacker `none` above), so "
             "the threshold, not only the DoS, decides their entries.")
    L.append("   Why: " + _zoom_in_factors())
    broken = [(s, d) for s, d in summ["strategies"].items() if d["n_certified_but_unstable"]]
    paper_cert = {s: _paper_point_certified(s) for s in ("S1", "S2", "S3")}
    L.append(f"3. Certified region on the sweep grid (computed constants): shares "
             f"{ {s: d['certified_share'] for s, d in summ['strategies'].items()} }; the paper's "
             f"own (tau_D, T) point certified: {paper_cert}.")
    if broken:
        for s, d in broken:
            ex = d["certified_but_unstable"][0]
            L.append(f"   **{s}: {d['n_certified_but_unstable']} certified runs did not "
                     f"stabilise**, e.g. attacker {ex['attacker']}, seed {ex['seed']}, "
                     f"tau_D={ex['tau_D']}, T={ex['T']} (`swq_gym.experiments.sweep.run_task`).")
    else:
        L.append("   No attacker broke stability inside a certified region "
                 "(the certified region being empty on this grid, the test is vacuous here).")
    for s, ev in evals.items():
        if paper_cert.get(s):
            bad = [e for r in ev.values() for e in r["per_episode"] if not e["stabilised"]]
            L.append(f"   {s} paper budget is certified; unstable episodes within it: "
                     f"{len(bad)}" + (f" (seed {bad[0]['seed']})" if bad else ""))
    L.append("")
    return "\n".join(L)


def main() -> None:  # pragma: no cover - `python -m swq_gym.experiments.demo`
    import argparse

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default="results")
    ap.add_argument("--timesteps", type=int, default=4096)
    ap.add_argument("--episodes", type=int, default=20)
    a = ap.parse_args()
    print(json.dumps(run_demo(a.out, timesteps=a.timesteps, episodes=a.episodes), indent=2))


if __name__ == "__main__":  # pragma: no cover
    main()
