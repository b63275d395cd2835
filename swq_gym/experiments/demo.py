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
#: Two disjoint sets of evaluation seeds: a claim is made only where it holds on both.
EVAL_SEEDS = (1000, 2000)
#: The yardstick's effort in the demo (swq_gym.adversary.yardstick.EFFORTS; `make study` and
#: `evaluate --vs-search` use "default").
SEARCH_EFFORT = "quick"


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


#: Attackers of the certified sweeps: the attack-free run and the strongest scripted ones.
CERTIFIED_ATTACKERS = ("none", "switch-aware", "max-duration-first")


def certified_sweeps(out: Path, size: int = 5, seeds: int = 2,
                     examples: tuple[str, ...] = ("A", "B", "C")) -> dict[str, Any]:
    """Per example, a (tau_D, T) sweep of the strategy and setting of
    :func:`swq_gym.analysis.design.study_design` (its constants file shared by the strategy's
    laws and the certified region), under :data:`CERTIFIED_ATTACKERS`."""
    from ..analysis.design import study_design
    from .sweep import sweep

    res: dict[str, Any] = {}
    for ex in examples:
        sd = study_design(ex, out / "demo_design" / ex)
        if sd["strategy"] is None:
            res[ex] = {"design": sd}
            continue
        base = {"N": sd["N"], "tau_d": sd["tau_d"], "t_end": round(sd["t_end"], 6),
                "constants": sd["constants"]}
        sw = sweep("tauD-T", [sd["strategy"]], list(CERTIFIED_ATTACKERS), seeds=seeds,
                   size=size, workers=2, system=ex, base=base,
                   out=out / "demo_certified" / ex)
        res[ex] = {"design": {k: v for k, v in sd.items() if k != "design"},
                   "summary": sw["summary"]["strategies"][sd["strategy"]],
                   "runs": sw["runs"], "heatmaps": sw.get("heatmaps")}
    return res


def _certified_finding(certified: dict[str, Any] | None) -> list[str]:
    """Finding 3's lines: per example, the certified share and the runs that broke it."""
    from .stats import fmt_share

    if not certified:
        return []
    L = ["   Inside certified regions (one strategy per example at a setting the design tool "
         "certifies, `swq-gym design`; its constants file drives both the strategy's laws and "
         "the region; attackers " + ", ".join(CERTIFIED_ATTACKERS) + "):"]
    for ex, r in certified.items():
        sd = r["design"]
        if sd.get("strategy") is None:
            L.append(f"   - Example {ex}: no strategy certifies anywhere on the grid: "
                     f"{sd.get('why')}.")
            continue
        sm = r["summary"]
        share = sm["certified_share"]
        broken = sm["n_certified_but_unstable"]
        L.append(f"   - Example {ex}, {sd['strategy']} at N = {sd['N']}, tau_d = {sd['tau_d']} s"
                 f" ({sd['t_end']:.0f} s runs): certified share of the grid "
                 f"{share:.0%}; certified runs that did not stabilise: **{broken}** of "
                 f"{r['runs']} runs in all"
                 + (f", e.g. {sm['certified_but_unstable'][0]}" if broken else "")
                 + "; stable share of runs by attacker (95% Wilson interval) "
                 + ("; ".join(f"{a} {fmt_share(v)}" for a, v in
                              (sm.get("stable_share_ci_by_attacker") or {}).items())
                    or json.dumps(sm["stable_share_by_attacker"])) + ".")
    return L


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


DEMO_TIMESTEPS, DEMO_EPISODES = 16384, 20


def run_demo(out: str | Path = "results", budget_minutes: float = 8.0,
             timesteps: int = DEMO_TIMESTEPS, episodes: int = DEMO_EPISODES,
             seed: int = 0) -> dict[str, Any]:
    """Run every step and write ``out/report.md``; returns the measured figures."""
    from .compare import compare_attackers
    from .evaluate import write_eval
    from .reproduce import reproduce_example_b, reproduce_panel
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
    # (b) trained attackers, (c) against the scripted ones and the search attacker under the
    # same (paper) budget, on two disjoint sets of evaluation seeds, with intervals
    evals: dict[str, dict[str, Any]] = {}
    compares: dict[str, list[dict[str, Any]]] = {}
    trained: dict[str, Any] = {}
    for s in ("S1", "S3"):
        t1 = time.perf_counter()
        run = out / "demo_runs" / f"attacker_{s}"
        trained[s] = train("attacker", s, "maskable-ppo", timesteps, seed, n_envs=4,
                           run_dir=run, checkpoint_every=timesteps // 2, eval_episodes=3,
                           progress=False)
        timing[f"train_{s}"] = time.perf_counter() - t1
        t1 = time.perf_counter()
        compares[s] = []
        for base in EVAL_SEEDS:
            res = compare_attackers(s, [*SCRIPTED[1:], str(run)], episodes=episodes,
                                    seed=base + seed, labels=[*SCRIPTED[1:], "trained"],
                                    search_kwargs={"effort": SEARCH_EFFORT})
            compares[s].append(res)
        evals[s] = {}
        for key, res in compares[s][0]["evaluations"].items():
            write_eval(res, out / "demo_eval" / f"{s}_{key}")
            evals[s][key] = {k: res[k] for k in ("stabilised_fraction", "damage_median",
                                                  "final_norm",
                                                  "saturations", "desyncs", "jams",
                                                  "budget_ok_fraction", "per_episode")}
        for res in compares[s]:
            # per-seed damage of every attacker (the yardstick is checked seed by seed)
            res["evaluations_damage"] = {k: [e["log_growth"] for e in ev["per_episode"]]
                                         for k, ev in res.pop("evaluations").items()}
        timing[f"evaluate_{s}"] = time.perf_counter() - t1
    # (d) a sweep on the batched engine (8x8 grid, the attack-free baseline and four attackers)
    t1 = time.perf_counter()
    sw = sweep("tauD-T", ["S1", "S2", "S3"],
               ["none", "periodic", "random", "switch-aware", "max-duration-first"],
               seeds=3, size=8, workers=2, out=out / "demo_sweep")
    timing["sweep"] = time.perf_counter() - t1
    # (e) inside certified regions: one strategy per example at a setting the design tool
    # certifies (swq_gym.analysis.design.study_design), swept with the strongest attackers
    t1 = time.perf_counter()
    certified = certified_sweeps(out)
    timing["certified_sweeps"] = time.perf_counter() - t1
    total = time.perf_counter() - t0
    timing["total"] = total
    report = _report(out, figs, trained, evals, compares, sw, timing, budget_minutes, episodes,
                     timesteps, certified)
    from .._io import atomic_write_text

    atomic_write_text(out / "report.md", report)
    summary = {"timing_seconds": timing, "report": str(out / "report.md"),
               "sweep_periods_per_second": sw["periods_per_second"],
               "comparisons": {s: [{k: v for k, v in r.items() if k != "rows"} for r in rs]
                               for s, rs in compares.items()}}
    atomic_write_text(out / "demo.json", json.dumps(summary, indent=2))
    return summary


def _fmt(v: float) -> str:
    return "inf" if not math.isfinite(v) else f"{v:+.2f}"


def _report(out: Path, figs: list[str], trained: dict[str, Any], evals: dict[str, Any],
            compares: dict[str, list[dict[str, Any]]], sw: dict[str, Any],
            timing: dict[str, float], budget_minutes: float, episodes: int,
            timesteps: int, certified: dict[str, Any] | None = None) -> str:
    from .compare import table
    from .stats import fmt_share

    L: list[str] = ["# swq-gym demo report", ""]
    L.append(f"Total wall time {timing['total']:.0f} s (budget {budget_minutes:.0f} min); "
             + ", ".join(f"{k} {v:.0f} s" for k, v in timing.items() if k != "total") + ".")
    L += ["", "## Paper figures", ""]
    L += [f"- [{Path(f).name}]({Path(f).relative_to(out) if Path(f).is_relative_to(out) else f})"
          for f in figs]
    L += ["", "## Trained (MaskablePPO) vs scripted attackers vs the search attacker, paper "
          "budget", "",
          f"Each attacker: {episodes} episodes on each of two disjoint seed sets "
          f"({', '.join(f'{b}..{b + episodes - 1}' for b in EVAL_SEEDS)}). Damage = "
          "log(||x(t_K)|| / ||x0||) (higher = worse for the loop): mean with its 95% bootstrap "
          "interval (BCa, scipy.stats.bootstrap). Fraction of search = the attacker's mean "
          "excess damage over the attack-free run on the same seeds, divided by the search "
          "attacker's (none = 0, search = 1; paired bootstrap interval; no interval from "
          "fewer than three distinct values). The search attacker is the yardstick "
          "(agents.SearchAttacker, swq_gym.adversary.yardstick), omniscient: "
          + (next(iter(compares.values()))[0].get("yardstick") or "") + f" (effort "
          f"'{SEARCH_EFFORT}'), each other attacker's schedule on the seed being one of its "
          "seeds. Trained attackers: "
          f"{timesteps} timesteps each (obs='full', reward='growth').", ""]
    finding1 = []
    for s, rs in compares.items():
        fps = trained[s]["fps"]
        L.append(f"### {s} (training {fps:.0f} steps/s)")
        L.append("")
        for r in rs:
            L.append(f"Seeds {r['seeds'][0]}..{r['seeds'][1]}; the search attacker played "
                     f"{r['search_played']}:")
            L.append("")
            L.append(table(r))
            L.append("")
        sets = [{(c["stronger"], c["weaker"]) for c in r["claims"]} for r in rs]
        stable = set.intersection(*sets)
        unstable = set.union(*sets) - stable
        finding1.append((s, stable, unstable, rs))
        L.append(f"![{s}](demo_eval/{s}_trained/eval.png)")
        L.append("")
    L += ["## Sweep (tau_D, T)", "",
          f"{sw['runs']} runs, {sw['periods']} periods in {sw['seconds']:.1f} s "
          f"({sw['periods_per_second']:.0f} periods/s, 2 workers). "
          "![heatmaps](demo_sweep/heatmaps.png)", ""]
    summ = sw["summary"]
    for s, d in summ["strategies"].items():
        shares = d.get("stable_share_ci_by_attacker") or {}
        txt = "; ".join(f"{a} {fmt_share(v)}" for a, v in shares.items()) or \
            json.dumps(d["stable_share_by_attacker"])
        L.append(f"- {s}: stable share of runs by attacker (95% Wilson interval) {txt}; "
                 f"strongest: {d.get('strongest_text', d['strongest_attacker'])}; grid share "
                 f"tolerated by every seed {d['tolerated_share_under_strongest']:.0%}; "
                 f"certified share {d['certified_share']}.")
    L += ["", "## Findings (measured)", "",
          "1. Trained against scripted attackers and the yardstick, per strategy:"]
    for s, stable, unstable, rs in finding1:
        scripted = [a for a in SCRIPTED[1:]]
        beats = [b for b in scripted if ("trained", b) in stable]
        loses = [b for b in scripted if (b, "trained") in stable]
        ties = [b for b in scripted if b not in beats and b not in loses]
        def names(v: list[str]) -> str:
            return ", ".join(v) if v else "no scripted attacker"

        L.append(f"   - {s}: claims that hold on both seed sets (intervals separate on each): "
                 f"the trained attacker is stronger than {names(beats)}, weaker than "
                 f"{names(loses)}; no claim (the intervals overlap on at least one seed set) "
                 f"against {names(ties)}. Trained stronger than the attack-free run: "
                 f"{('trained', 'none') in stable}; search stronger than trained: "
                 f"{('search', 'trained') in stable}.")
        fr = [r["rows"]["trained"]["fraction_of_search"] for r in rs]
        L.append("   Trained attacker's fraction of the search attacker's damage: "
                 + "; ".join(f"{f['value']:.2f} [{f['low']:.2f}, {f['high']:.2f}]"
                             if math.isfinite(f["value"]) else "n/a" for f in fr) + ".")
        if unstable:
            L.append(f"   Claims that held on one seed set only (not made): "
                     f"{sorted(f'{a} > {b}' for a, b in unstable)}.")
        worse = sorted({n for r in rs for n, ev in r["evaluations_damage"].items()
                        if n != "search" and any(d > y for d, y in
                                                 zip(ev, r["evaluations_damage"]["search"]))}) \
            if all("evaluations_damage" in r for r in rs) else []
        L.append("   The yardstick's damage is at least every other attacker's on every seed of "
                 f"both seed sets: **{not worse}**" + (f" (exceeded by {worse})" if worse else "")
                 + ".")
        same = sorted({" = ".join(g) for r in rs for g in r.get("identical", [])})
        if same:
            L.append("   Identical on every seed (the same damage episode by episode): "
                     + "; ".join(same) + ".")
    beat_all = [s for s, stable, _, _ in finding1
                if all(("trained", b) in stable for b in SCRIPTED[1:])]
    L.append(f"   - So a trained attacker beats every scripted one, with separated intervals on "
             f"both seed sets, for: **{beat_all or 'no strategy'}** (at this training "
             "budget; `make study` runs longer training and more episodes).")
    L.append(f"2. Ordering of tolerated budgets under each strategy's strongest attacker "
             f"(share of the grid where every seed stabilised): **{summ['ordering_text']}**. "
             "The paper claims S1 > S2 > S3. Caveat: with the paper's N and tau_d, S2 and S3 do "
             "not reach 0.1 ||x0|| within 30 s even without attack (attacker `none` above), so "
             "the threshold, not only the DoS, decides their entries.")
    L.append("   Why: " + _zoom_in_factors())
    broken = [(s, d) for s, d in summ["strategies"].items() if d["n_certified_but_unstable"]]
    paper_cert = {s: _paper_point_certified(s) for s in ("S1", "S2", "S3")}
    L.append(f"3. Certified region on the sweep grid (the design tool's constants): shares "
             f"{ {s: d['certified_share'] for s, d in summ['strategies'].items()} }; the paper's "
             f"own (tau_D, T) point certified: {paper_cert}.")
    if broken:
        for s, d in broken:
            ex = d["certified_but_unstable"][0]
            L.append(f"   **{s}: {d['n_certified_but_unstable']} certified runs did not "
                     f"stabilise**, e.g. attacker {ex['attacker']}, seed {ex['seed']}, "
                     f"tau_D={ex['tau_D']}, T={ex['T']} (`swq_gym.experiments.sweep.run_task`).")
    elif not any(d["certified_share"] for d in summ["strategies"].values()):
        L.append("   On this grid (the paper's N and tau_d) the certified region is empty even "
                 "with the design tool's constants, so this sweep tests no guarantee; the "
                 "certified sweeps below do.")
    else:
        L.append("   No attacker broke stability inside the certified region of this grid.")
    L += _certified_finding(certified)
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
    ap.add_argument("--timesteps", type=int, default=DEMO_TIMESTEPS)
    ap.add_argument("--episodes", type=int, default=DEMO_EPISODES)
    a = ap.parse_args()
    print(json.dumps(run_demo(a.out, timesteps=a.timesteps, episodes=a.episodes), indent=2))


if __name__ == "__main__":  # pragma: no cover
    main()
