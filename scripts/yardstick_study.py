"""The yardstick against everything else the project has, on the same seeds (issue 26).

For every attacker id (``SwqDoS-<Strategy>-v0``, its default setting: 600 periods, the paper's
budget) and seeds ``--seed0 .. --seed0 + --seeds - 1`` it measures, in the env itself, the damage
log(||x(t_K)|| / ||x(t_0)||) of:

* ``search``: the yardstick (``agents.make_attacker("search")``: the whole-episode search of
  :mod:`swq_gym.adversary.yardstick` at the default effort, seeded with the scripted attackers);
* ``old``: the former yardstick (``plan="portfolio"``: the best of the receding search with
  horizon 4 and the scripted attackers);
* ``beam=256``: ``worst_case(setting, K, beam=256)`` over the whole episode, as the issue ran it
  (the batched engine, bit for bit the reference);
* the receding search alone and each scripted attacker;

and checks per seed that nothing beats ``search``. Then, on Strategy 1, how the search's damage
converges with effort (single beams of width 16 .. 1024, and the default search with 0 .. 60
refinement rounds). Writes ``docs/yardstick/results.json`` and ``docs/yardstick.md``;
``--quick`` runs 2 seeds, two ids and a short convergence table (for the tests).

Usage: ``python scripts/yardstick_study.py [--seeds 12] [--seed0 1000] [--quick] [--out docs]``
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import agents  # noqa: E402
import swq_gym  # noqa: E402,F401
from agents.attackers import ScheduleAttacker, _rollout, episode_setting  # noqa: E402
from swq_gym._io import atomic_write_text  # noqa: E402
from swq_gym.adversary.attack import worst_case  # noqa: E402
from swq_gym.adversary.yardstick import EFFORTS, Effort, strongest  # noqa: E402
from swq_gym.attackers import SEARCH_CANDIDATES  # noqa: E402
from swq_gym.envs.registration import ATTACKER_IDS  # noqa: E402
from swq_gym.strategies import BUILTIN  # noqa: E402

#: The attacker id of every built-in strategy (the registry's table).
IDS = {s: ATTACKER_IDS[s] for s in BUILTIN}
SCRIPTED = SEARCH_CANDIDATES
OLD_HORIZON = 4


def one_seed(env: Any, seed: int) -> dict[str, Any]:
    row: dict[str, Any] = {"seed": seed}
    new = agents.make_attacker("search").bind(env)
    t0 = time.perf_counter()
    row["search"], jam = _rollout(env, new, seed)
    row["search_seconds"] = time.perf_counter() - t0
    row["search_played"] = new.last_plan["played"]
    row["search_inner_seconds"] = new.last_plan.get("search_seconds")
    for n in SCRIPTED:
        row[n] = new.last_plan["damage"][n]
    row["search_jams"] = int(sum(jam))
    old = agents.make_attacker("search", plan="portfolio", horizon=OLD_HORIZON).bind(env)
    t0 = time.perf_counter()
    row["old"], _ = _rollout(env, old, seed)
    row["old_seconds"] = time.perf_counter() - t0
    row["receding"] = old.last_plan["damage"]["receding"]
    row["none"] = _rollout(env, agents.make_attacker("none").bind(env), seed)[0]
    s = episode_setting(env)
    K = int(env.spec.max_episode_steps)
    t0 = time.perf_counter()
    res, _ = worst_case(s, K, beam=256)
    row["beam256_seconds"] = time.perf_counter() - t0
    row["beam=256"] = _rollout(env, ScheduleAttacker(res.jam).bind(env), seed)[0]
    others = [k for k in ("old", "receding", "beam=256", "none", *SCRIPTED)]
    row["beaten_by"] = [k for k in others if row[k] > row["search"] + 1e-12]
    return row


def convergence(env: Any, seeds: list[int], widths: list[int],
                rounds: list[int]) -> dict[str, Any]:
    """Strategy 1: damage of single whole-episode beams by width, and of the default search by
    refinement rounds (the search's own engine), per seed."""
    out: dict[str, Any] = {"widths": widths, "rounds": rounds, "beam": {}, "refine": {}}
    for seed in seeds:
        _rollout(env, agents.make_attacker("none").bind(env), seed)
        s = episode_setting(env)
        K = int(env.spec.max_episode_steps)
        out["beam"][seed] = {}
        for w in widths:
            y = strongest(s, K, effort=Effort(beams=(w,), refine_rounds=0), builtin=False)
            out["beam"][seed][w] = y.value
        out["refine"][seed] = {}
        for r in rounds:
            base = EFFORTS["default"]
            eff = Effort(beams=base.beams, refine_rounds=r, moves=base.moves,
                         patience=max(base.patience, 10 if r > base.refine_rounds else 0))
            t0 = time.perf_counter()
            y = strongest(s, K, effort=eff)
            out["refine"][seed][r] = {"value": y.value, "seconds": time.perf_counter() - t0,
                                      "rounds_improving": len(y.refinement) - 1}
    return out


def _f(v: float) -> str:
    return "inf" if v == math.inf else ("-inf" if v == -math.inf else f"{v:+.3f}")


def render(res: dict[str, Any]) -> str:
    L = ["# The yardstick against everything else, on the same seeds", "",
         "Generated by `python scripts/yardstick_study.py` (data: `docs/yardstick/results.json`;"
         " `tests/test_yardstick_study.py` checks that this page matches it).", "",
         f"Searched: {res['searched']}.", "",
         "Damage = log(||x(t_K)|| / ||x(t_0)||) of one 600-period episode, measured in the "
         "env. `search` is the yardstick; `old` the former one (the best of the receding "
         f"search with horizon {OLD_HORIZON} and the scripted attackers); `beam=256` the "
         "whole-episode beam of width 256 (`worst_case(setting, 600, beam=256)`); `receding` "
         "the receding search alone. Seeds "
         f"{res['seeds'][0]}..{res['seeds'][-1]}.", ""]
    L += ["## Per strategy (means over seeds)", "",
          "| strategy | search | old | beam=256 | receding | best scripted | none | seeds "
          "where something beat search | search s/episode (median) |",
          "|---|---|---|---|---|---|---|---|---|"]
    for strat, rows in res["ids"].items():
        def m(k: str, rows: list[dict[str, Any]] = rows) -> float:
            v = np.array([r[k] for r in rows], dtype=float)
            return float(np.mean(v)) if np.all(np.isfinite(v)) else math.inf
        best_scripted = max(SCRIPTED, key=lambda n: m(n))
        beaten = sum(bool(r["beaten_by"]) for r in rows)
        secs = float(np.median([r["search_inner_seconds"] or math.nan for r in rows]))
        L.append(f"| {strat} | {_f(m('search'))} | {_f(m('old'))} | {_f(m('beam=256'))} | "
                 f"{_f(m('receding'))} | {_f(m(best_scripted))} ({best_scripted}) | "
                 f"{_f(m('none'))} | {beaten} of {len(rows)} | {secs:.1f} |")
    L += ["", "## Old and new yardstick, seed by seed", ""]
    for strat, rows in res["ids"].items():
        L += [f"### {strat}", "", "| seed | search | old | beam=256 | played | "
              "new - old |", "|---|---|---|---|---|---|"]
        for r in rows:
            L.append(f"| {r['seed']} | {_f(r['search'])} | {_f(r['old'])} | "
                     f"{_f(r['beam=256'])} | {r['search_played']} | "
                     f"{_f(r['search'] - r['old'])} |")
        L.append("")
    c = res.get("convergence")
    if c:
        L += ["## Convergence with effort (Strategy 1)", "",
              "Single whole-episode beams by width (no refinement, no seeds), then the default "
              "search with a growing number of refinement rounds; the search's own engine "
              "(compiled).", "",
              "| seed | " + " | ".join(f"beam {w}" for w in c["widths"]) + " | "
              + " | ".join(f"{r} rounds" for r in c["rounds"]) + " |",
              "|---|" + "---|" * (len(c["widths"]) + len(c["rounds"]))]
        for seed in c["beam"]:
            # JSON keys: seeds, widths and rounds are strings here
            L.append(f"| {seed} | " + " | ".join(_f(c["beam"][seed][str(w)])
                                                for w in c["widths"]) + " | "
                     + " | ".join(_f(c["refine"][seed][str(r)]["value"]) for r in c["rounds"])
                     + " |")
        L += ["", "A beam's damage is not monotone in its width (it keeps the prefixes with the "
              "largest norm so far, a myopic score), which is why the yardstick runs every "
              "width of its effort and keeps the best; the refinement's further gains are "
              "small where the table's last columns agree.", ""]
    return "\n".join(L) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=12)
    ap.add_argument("--seed0", type=int, default=1000)
    ap.add_argument("--strategies", nargs="+", default=list(IDS), choices=list(IDS))
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default="docs")
    ap.add_argument("--render-only", action="store_true",
                    help="rewrite the page from the results file")
    ap.add_argument("--no-convergence", action="store_true",
                    help="skip the convergence table (e.g. to split the ids over processes)")
    ap.add_argument("--merge", nargs="+", default=None, metavar="RESULTS_JSON",
                    help="combine results files of split runs into one (ids, convergence)")
    a = ap.parse_args(argv)
    out = Path(a.out)
    data = out / "yardstick" / "results.json"
    if a.merge:
        parts = [json.loads(Path(f).read_text()) for f in a.merge]
        res = {**parts[0], "ids": {}}
        for p in parts:
            res["ids"].update(p["ids"])
            if p.get("convergence"):
                res["convergence"] = p["convergence"]
        res["ids"] = {k: res["ids"][k] for k in IDS if k in res["ids"]}
        data.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(data, json.dumps(res, indent=1, default=float))
        a.render_only = True
    if a.render_only:
        atomic_write_text(out / "yardstick.md", render(json.loads(data.read_text())))
        return 0
    seeds = list(range(a.seed0, a.seed0 + (2 if a.quick else a.seeds)))
    strategies = ["S1", "S4-ET"] if a.quick else a.strategies
    res: dict[str, Any] = {"seeds": seeds, "searched": EFFORTS["default"].describe(),
                           "ids": {}}
    from swq_gym._io import progress_bar

    partial = data.with_suffix(".partial.json")  # a crash or kill resumes per strategy
    if partial.is_file():
        old = json.loads(partial.read_text())
        if old.get("seeds") == seeds and old.get("searched") == res["searched"]:
            res["ids"] = {k: v for k, v in old["ids"].items() if k in strategies}
    for strat in strategies:
        if strat in res["ids"]:
            continue
        env = gym.make(IDS[strat])
        res["ids"][strat] = [one_seed(env, s) for s in progress_bar(
            seeds, desc=f"yardstick {strat}")]
        env.close()
        partial.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(partial, json.dumps(res, indent=1, default=float))
        print(f"{strat} done", flush=True)
    if a.no_convergence:
        data.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(data, json.dumps(res, indent=1, default=float))
        partial.unlink(missing_ok=True)
        return 0
    env = gym.make(IDS["S1"])
    res["convergence"] = convergence(
        env, seeds[:2] if a.quick else seeds[:4], [16, 64] if a.quick else [16, 64, 256, 1024],
        [0, 5] if a.quick else [0, 5, 20, 60])
    env.close()
    data.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(data, json.dumps(res, indent=1, default=float))
    partial.unlink(missing_ok=True)
    atomic_write_text(out / "yardstick.md", render(json.loads(data.read_text())))
    print((out / "yardstick.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
