"""Measure attackers against the search attacker on the same seeds, with intervals.

:func:`compare_attackers` evaluates every attacker (scripted names, run directories or model
files) and also ``none`` (the attack-free baseline) and ``search`` (the yardstick,
:class:`agents.SearchAttacker`: the whole-episode search of :mod:`swq_gym.adversary.yardstick`,
seeded on each seed with every other attacker's schedule, so that none of them beats it) on
the seeds ``seed .. seed + episodes - 1``, and reports per attacker the mean damage with its
95 % bootstrap interval and the fraction of the search attacker's excess damage
(:mod:`swq_gym.experiments.stats`), and the compute each attacker's evaluation cost
(``compute``: wall and CPU seconds of this process, the yardstick's including its search).
:func:`claims` lists the pairs whose intervals separate:
only those may be called stronger or weaker; ``strongest`` names the strongest attacker only
where it separates from the runner-up, and attackers with identical episodes are flagged.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

from .evaluate import evaluate
from .stats import fmt_ci, identical_groups, mean_ci, point, ratio_ci, separated, strongest

BASELINE, YARDSTICK = "none", "search"


def label(attacker: Any) -> str:
    """A short name: scripted names as they are, a run directory or zip by its file name."""
    if isinstance(attacker, str) and "/" not in attacker and not attacker.endswith(".zip"):
        return attacker
    return Path(str(attacker)).name.replace(".zip", "")


def compare_attackers(strategy: str, attackers: list[Any], episodes: int = 30, seed: int = 0,
                      env_kwargs: dict[str, Any] | None = None, progress: bool | None = False,
                      search_kwargs: dict[str, Any] | None = None,
                      labels: list[str] | None = None) -> dict[str, Any]:
    """Evaluate ``attackers`` plus ``none`` and ``search`` on the same seeds; see the module
    docstring. Returns ``{"rows": {label: {...}}, "evaluations": {label: evaluate(...)}}``."""
    names = list(labels) if labels else [label(a) for a in attackers]
    todo: list[tuple[str, Any, dict[str, Any] | None]] = [(BASELINE, BASELINE, None)]
    todo += [(n, a, None) for n, a in zip(names, attackers) if n not in (BASELINE, YARDSTICK)]
    todo.append((YARDSTICK, YARDSTICK, search_kwargs))
    evals: dict[str, dict[str, Any]] = {}
    for name, att, kw in todo:
        if name == YARDSTICK:
            # every other attacker's schedule on the same seed seeds the yardstick's search:
            # where one would beat the search, the search starts from it (issue 26)
            jams = {n: ev["jams"] for n, ev in evals.items()}
            kw = {"seeds": lambda s, jams=jams: {n: j[s - seed] for n, j in jams.items()},
                  **(kw or {})}
        wall, cpu = time.perf_counter(), time.process_time()
        evals[name] = evaluate(strategy, att, episodes=episodes, seed=seed,
                               env_kwargs=env_kwargs, attacker_kwargs=kw, progress=progress,
                               keep_norms=True, keep_jams=True)
        evals[name]["compute"] = {"wall_s": time.perf_counter() - wall,
                                  "cpu_s": time.process_time() - cpu}
    growth = {n: [e["log_growth"] for e in ev["per_episode"]] for n, ev in evals.items()}
    base, yard = growth[BASELINE], growth[YARDSTICK]
    excess_yard = [s - b for s, b in zip(yard, base)]
    rows: dict[str, dict[str, Any]] = {}
    for n, g in growth.items():
        rows[n] = {
            "damage": mean_ci(g),
            "damage_median": evals[n]["damage_median"],
            "fraction_of_search": ratio_ci([x - b for x, b in zip(g, base)], excess_yard),
            "stabilised_fraction": evals[n]["stabilised_fraction"],
            "saturations": evals[n]["saturations"]["total"],
            "budget_ok_fraction": evals[n]["budget_ok_fraction"],
            "compute": evals[n]["compute"],
        }
    search_played: dict[str, int] = {}
    for e in evals[YARDSTICK]["per_episode"]:
        p = e.get("search_played")
        if p:
            search_played[p] = search_played.get(p, 0) + 1
    identical = identical_groups(growth)
    for grp in identical:
        for n in grp:
            others = [m for m in grp if m != n]
            rows[n]["identical_to"] = others
            rows[n]["identical_reason"] = _identical_reason(n, others, search_played,
                                                            episodes)
    scored = {n: r["damage"] for n, r in rows.items() if n not in (BASELINE, YARDSTICK)}
    return {"strategy": strategy, "episodes": episodes, "seeds": [seed, seed + episodes - 1],
            "rows": rows, "evaluations": evals, "search_played": search_played,
            "yardstick": evals[YARDSTICK].get("attacker_description", ""),
            "identical": identical, "strongest": strongest(scored) if scored else None,
            "claims": claims(rows)}


def _identical_reason(name: str, others: list[str], search_played: dict[str, int],
                      episodes: int) -> str:
    """Why ``name``'s episodes equal ``others``' (as far as the project knows)."""
    if name == YARDSTICK:
        played = [p for p, c in search_played.items() if c == episodes]
        if played and played[0] in others:
            return f"the yardstick played {played[0]}'s schedule on every seed"
        return "the same damage on every seed"
    return f"the same damage as {', '.join(others)} on every seed (the same schedule, or " \
           "schedules the loop cannot tell apart)"


def claims(rows: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """Every ordered pair (a, b) whose damage intervals separate with a above b."""
    out = []
    names = list(rows)
    for a in names:
        for b in names:
            if a != b and separated(rows[a]["damage"], rows[b]["damage"]) > 0:
                out.append({"stronger": a, "weaker": b,
                            "stronger_ci": [rows[a]["damage"]["low"], rows[a]["damage"]["high"]],
                            "weaker_ci": [rows[b]["damage"]["low"], rows[b]["damage"]["high"]]})
    return out


def table(res: dict[str, Any]) -> str:
    """Markdown table of :func:`compare_attackers` (identical rows flagged)."""
    L = ["| attacker | mean damage [95% CI] | fraction of search [95% CI] | stabilised | "
         "saturations | budget ok | note |", "|---|---|---|---|---|---|---|"]
    for n, r in res["rows"].items():
        note = r.get("identical_reason", "")
        L.append(f"| {n} | {fmt_ci(r['damage'])} | {fmt_ci(r['fraction_of_search'], 'value')} "
                 f"| {r['stabilised_fraction']:.0%} | {r['saturations']} | "
                 f"{r['budget_ok_fraction']:.0%} | {note} |")
    return "\n".join(L)


def compare_defenders(strategy: str, defenders: list[Any], opponent: str = "random",
                      episodes: int = 30, seed: int = 0,
                      env_kwargs: dict[str, Any] | None = None,
                      labels: list[str] | None = None,
                      progress: bool | None = False) -> dict[str, Any]:
    """The defenders side by side against one opponent on the same seeds: return, damage,
    excess damage (beyond the attack-free twin, with the env's ``excess`` reward), share of
    periods lagging behind the demanded mode, switches and saturations, each mean with a 95 %
    bootstrap interval, and ``return_vs_first``: the paired (same seed) difference of returns
    from the first defender listed, with its interval. ``claims`` lists the pairs whose return
    intervals separate; ``paired_claims`` the defenders whose paired difference from the first
    excludes 0."""
    names = list(labels) if labels else [label(d) for d in defenders]
    kw = {**(env_kwargs or {}), "attacker": opponent}
    rows: dict[str, dict[str, Any]] = {}
    returns: dict[str, list[float]] = {}
    for name, d in zip(names, defenders):
        ev = evaluate(strategy, d, episodes=episodes, seed=seed, env_kwargs=kw,
                      side="defender", progress=progress)
        eps = ev["per_episode"]
        returns[name] = [e["return"] for e in eps]
        rows[name] = {
            "damage": mean_ci([e["log_growth"] for e in eps]),
            "excess_damage": mean_ci([e.get("excess_damage", math.nan) for e in eps]),
            "return": ev["return_mean"], "lag_fraction": ev["lag_fraction"],
            "switches": ev["switches"],
            "saturations": mean_ci([float(e["saturations"]) for e in eps]),
        }
    first = names[0]
    paired = []
    for n in names:
        rows[n]["return_vs_first"] = mean_ci([a - b for a, b in zip(returns[n], returns[first])])
        s = separated(rows[n]["return_vs_first"], point(0.0))
        if n != first and s != 0:
            paired.append({"better": first if s < 0 else n, "worse": n if s < 0 else first})
    out = []
    for a in names:
        for b in names:
            if a != b and separated(rows[a]["return"], rows[b]["return"]) > 0:
                out.append({"better": a, "worse": b})
    return {"strategy": strategy, "opponent": opponent, "episodes": episodes,
            "seeds": [seed, seed + episodes - 1], "rows": rows, "claims": out,
            "paired_claims": paired, "first": first}


def defender_table(res: dict[str, Any]) -> str:
    """Markdown table of :func:`compare_defenders`."""
    first = res.get("first") or next(iter(res["rows"]))
    L = ["| defender | return [95% CI] | return - " + first + " (paired) | damage | excess "
         "damage | lag fraction | switches | saturations |",
         "|---|---|---|---|---|---|---|---|"]
    for n, r in res["rows"].items():
        vs = "(reference)" if n == first else fmt_ci(r["return_vs_first"])
        L.append(f"| {n} | {fmt_ci(r['return'])} | {vs} | {fmt_ci(r['damage'])} | "
                 f"{fmt_ci(r['excess_damage'])} | {fmt_ci(r['lag_fraction'])} | "
                 f"{fmt_ci(r['switches'], digits=1)} | {fmt_ci(r['saturations'], digits=1)} |")
    return "\n".join(L)
