"""The bracket where a theorem certifies (issue 26, item 4): docs/bracket.md.

Per certified setting of ``docs/design.md`` (:func:`swq_gym.analysis.design.study_design`: one
strategy per example, its constants file) and over several switching signals with the theorem's
dwell time (the falsifier's: periodic at two phases, random ones;
:func:`swq_gym.adversary.falsify.switching_signals`), inside the theorem's premises
(:func:`swq_gym.adversary.falsify.premises_of`: its DoS budget, the dwell time, ``N_max`` where
the theorem has one), it computes

* the yardstick's best damage ``log(||x(t_K)|| / ||x(t_0)||)``
  (:func:`swq_gym.adversary.yardstick.strongest`, effort ``default`` on the ``batched`` engine);
* the upper bound on the damage of every admissible attack
  (:func:`swq_gym.analysis.bracket.damage_bound`), or "no bound" and why;
* the gap (bound minus best found: what remains unknown), the attack-free run's damage and its
  bound, and the theorem's own closed-form estimate.

Example B is run at two budgets: the DoSF/DoSD budget the design certified (tau_D, T, with
n0 = 1 and kappa = 0.5, the project's defaults, as the falsifier uses) and the paper's
intermittent budget of Example B (n_min = 10, n_max = 4; its translation n0 = kappa = 0,
tau_D = (n_min + n_max) tau_s, T = (n_min + n_max) / n_max gives the design's tau_D and T).

Usage: ``python scripts/bracket_report.py [--signals 3] [--a-signals 1] [--out docs/bracket.md]
[--designs DIR] [--effort default]``
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from swq_gym import paper  # noqa: E402
from swq_gym._io import atomic_write_text  # noqa: E402
from swq_gym.adversary.attack import AttackSetting  # noqa: E402
from swq_gym.adversary.falsify import premises_of, switching_signals  # noqa: E402
from swq_gym.adversary.yardstick import EFFORTS, strongest  # noqa: E402
from swq_gym.analysis.bracket import damage_bound  # noqa: E402
from swq_gym.analysis.conditions import check  # noqa: E402
from swq_gym.analysis.design import study_design  # noqa: E402
from swq_gym.loop import simulate  # noqa: E402
from swq_gym.scenarios import make_budget  # noqa: E402
from swq_gym.strategies.base import inf_norm  # noqa: E402
from swq_gym.systems import get  # noqa: E402


def _fmt(v: float | None) -> str:
    return "" if v is None else f"{v:.3f}"


def settings(example: str, designs: Path) -> list[dict[str, Any]]:
    """The certified setting of ``example`` and the budgets to bracket it at."""
    sd = study_design(example, designs / example)
    if sd["strategy"] is None:
        return [{"example": example, "why": sd["why"]}]
    strategy, d = sd["strategy"], sd["design"]
    sysm = get(example)
    budget = {k: d[k] for k in ("tau_D", "T", "n_min", "n_max") if k in d}
    res = check(sysm, strategy, constants=sd["constants"], N=sd["N"], tau_d=sd["tau_d"],
                **budget)
    p = dict(res.params)
    prem = premises_of(sysm, strategy, p)
    opts = paper.strategy_options(strategy, p)
    if strategy in ("S2", "S3", "S4-TT", "S4-ET"):
        opts["constants"] = sd["constants"]
    base = {"example": example, "strategy": strategy, "theorem": res.theorem,
            "certified": res.passed, "N": int(p["N"]), "tau_d": float(p["tau_d"]),
            "t_end": float(sd["t_end"]), "options": opts, "constants": sd["constants"]}
    out = [{**base, "premises": prem, "budget_name": prem.description.split(";")[0]}]
    st = paper.SETTINGS.get((example, strategy), {})
    if "n_min" in st and prem.description.startswith("DoSF/DoSD"):
        ib = make_budget(n_min=int(st["n_min"]), n_max=int(st["n_max"]))
        out.append({**base, "premises": dataclasses.replace(
            prem, budget=ib, description=f"intermittent DoS (ass_attacknum): sleeps >= n_min "
                                         f"= {st['n_min']}, attacks <= n_max = {st['n_max']} "
                                         f"periods; dwell >= tau_d = {p['tau_d']} s"),
            "budget_name": f"intermittent (n_min = {st['n_min']}, n_max = {st['n_max']}: the "
                           "paper's Example B budget)"})
    return out


def bracket_rows(cfg: dict[str, Any], n_signals: int, effort: str) -> list[dict[str, Any]]:
    sysm = get(cfg["example"])
    tau = sysm.tau_s
    K = int(math.floor(cfg["t_end"] / tau + 1e-9))
    prem = cfg["premises"]
    eff = dataclasses.replace(EFFORTS[effort], engine="batched")
    phases = min(2, n_signals)
    sigs = switching_signals(sysm, cfg["strategy"], prem.tau_d, cfg["t_end"], phases,
                             n_signals - phases, 0)
    rows = []
    for name, sw in sigs:
        budget = prem.budget_for(sw, tau)
        setting = AttackSetting.make(sysm, cfg["strategy"], cfg["N"], sw, budget,
                                     options=cfg["options"])
        t0 = time.perf_counter()
        y = strongest(setting, K, effort=eff)
        ty = time.perf_counter() - t0
        t0 = time.perf_counter()
        b = damage_bound(sysm, cfg["strategy"], K, sw, budget, N=cfg["N"], tau_d=prem.tau_d,
                         options=cfg["options"])
        tb = time.perf_counter() - t0

        def run(mask: np.ndarray | None, sw: Any = sw) -> Any:
            dos = None if mask is None else np.concatenate([mask, [False]])
            return simulate(sysm, cfg["strategy"], cfg["N"], t_end=K * tau, switching=sw,
                            dos=dos, **cfg["options"])

        def damage(tr: Any) -> float:
            # a run stopped early (the range underflowed) is judged where it stopped, as the
            # falsifier does
            k_end = tr.n_steps if tr.stop_reason else K
            return math.log(inf_norm(tr.x[k_end]) / inf_norm(tr.x[0]))

        free = run(None)
        best_tr = run(y.jam)
        best_range = math.log(best_tr.enc_range[K] / inf_norm(best_tr.x[0])) \
            if not best_tr.stop_reason else None
        arg_damage = None
        if b.value is not None:
            arg_damage = damage(run(np.asarray(b.extras["range_maximiser"], dtype=bool)))
        found = max(y.value, arg_damage) if arg_damage is not None else y.value
        rows.append({"signal": name, "K": K, "best": y.value, "best_start": y.start,
                     "best_jams": y.jams, "yardstick_seconds": ty, "bound": b.value,
                     "maximiser_damage": arg_damage, "best_log_range": best_range,
                     "gap": None if b.value is None else b.value - found,
                     "attack_free_damage": damage(free), "attack_free_stop": free.stop_reason,
                     "attack_free_bound": b.attack_free,
                     "closed_form": b.closed_form, "bound_seconds": tb, "states": b.states,
                     "why": b.derivation if b.value is None else "", "notes": b.notes,
                     "derivation": b.derivation,
                     "best_schedule": [int(v) for v in y.jam]})
        print(f"{cfg['example']} {cfg['strategy']} {cfg['budget_name']} {name}: best "
              f"{y.value:.4f} bound {b.value} ({ty:.0f} s + {tb:.0f} s)", flush=True)
    return rows


def render(results: list[dict[str, Any]], effort: str, seconds: float) -> str:
    L = ["<!-- Generated by scripts/bracket_report.py. Do not edit by hand. -->", "",
         "# The bracket: the best attack found and what no attack can exceed", "",
         "Damage = log(||x(t_K)|| / ||x(t_0)||) over the whole horizon (the yardstick's "
         "growth objective). *Best found*: the yardstick "
         f"(`swq_gym.adversary.yardstick.strongest`, effort `{effort}`, batched engine). "
         "*Bound*: `swq_gym.analysis.bracket.damage_bound`, an upper bound on the damage of "
         "every attack the theorem's premises admit (its DoS budget period by period, the "
         "dwell time, the switching signal of the row). *Range maximiser*: the admissible schedule "
         "the bound's DP finds to maximise the range E^e_K, played on the plant: another attack "
         "found. *Gap* = bound - the larger damage found: what remains unknown (the true worst "
         "case lies in [largest damage found, bound]). *Best found's log(E^e_K/||x0||)*: the "
         "range the lemma allows after the yardstick's schedule; the bound minus it is the "
         "range some other schedule reaches, it minus the damage is the lemma's slack "
         "(||x(t_K)|| against E^e_K) on that schedule.", "",
         "How the bound is derived (Strategy 3): Lemma lemma5 gives ||x(t_k)|| <= E^e_k (the "
         "quantizer is centred at the origin and does not saturate), so damage <= "
         "log(E_0/||x0||) + log(E^e_K/E_0); the range evolves by (equ_Eke_zero), one factor a "
         "period by the case of Table Table:case, never by the state; its largest value over "
         "every admissible schedule is computed exactly by dynamic programming over the case "
         "automaton (ACKs, SY, the Case 1-a/2-a flags, the controller mode) and the budget's "
         "own state, with the strategy's case functions, its law and the budget's laws. "
         "*Closed form*: the estimate E_k <= c d^(t_k - t_0) E_0 of the proof of Theorem "
         "thm1_zero with the counts at their budget maxima (the signal's own number of "
         "switches), for comparison. The bound is on the range, not on the state, so the gap has "
         "two parts the table shows: the lemma's slack on the best schedule (its log range "
         "minus its damage; the attack-free run has such a slack too: its damage against its "
         "bound), and range that another schedule reaches (the bound minus the best "
         "schedule's log range).", ""]
    for res in results:
        cfg = res["setting"]
        if "why" in cfg:
            L += [f"## Example {cfg['example']}", "", f"No certified setting: {cfg['why']}", ""]
            continue
        L += [f"## Example {cfg['example']}: {cfg['strategy']} ({cfg['theorem']}), "
              f"{cfg['budget_name']}", "",
              f"N = {cfg['N']}, tau_d = {cfg['tau_d']} s, horizon {cfg['t_end']} s; constants "
              f"`{cfg['constants']}`; conditions hold: {'yes' if cfg['certified'] else 'NO'}. "
              f"Premises: {cfg['premises_text']}.", "",
              "| switching signal | K | best found (yardstick) | range maximiser's damage | "
              "bound | gap | best found's log(E^e_K/||x0||) | attack-free damage | "
              "attack-free bound | closed form | yardstick s | bound s | DP states |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        whys = set()
        for r in res["rows"]:
            bound = _fmt(r["bound"]) if r["bound"] is not None else "no bound"
            if r["bound"] is None:
                whys.add(r["why"])
            L.append(f"| {r['signal']} | {r['K']} | {r['best']:.3f} | "
                     f"{_fmt(r['maximiser_damage'])} | {bound} | "
                     f"{_fmt(r['gap'])} | {_fmt(r['best_log_range'])} | "
                     f"{r['attack_free_damage']:.3f} | "
                     f"{_fmt(r['attack_free_bound'])} | {_fmt(r['closed_form'])} | "
                     f"{r['yardstick_seconds']:.0f} | {r['bound_seconds']:.1f} | "
                     f"{r['states'] or ''} |")
        L.append("")
        for w in sorted(whys):
            L += [f"No bound: {w}.", ""]
        notes = sorted({n for r in res["rows"] for n in r["notes"]}
                       | {f"the attack-free run stopped early ({r['attack_free_stop']}); its "
                          "damage is taken where it stopped" for r in res["rows"]
                          if r["attack_free_stop"]})
        for n in notes:
            L += [f"- {n}"]
        if notes:
            L.append("")
        ok = [r for r in res["rows"] if r["bound"] is not None]
        if ok:
            bad = [r for r in ok if max(r["best"], r["maximiser_damage"]) > r["bound"] + 1e-9]
            L += [("Every damage found is below its bound." if not bad else
                   f"**{len(bad)} damages found exceed the bound: a bug or a broken "
                   "premise (investigate).**"), ""]
            beat = [r for r in ok if r["maximiser_damage"] > r["best"] + 1e-9]
            if beat:
                L += [f"On {len(beat)} of {len(ok)} signals the DP's range maximiser does more "
                      "damage than the yardstick: the yardstick is not the strongest attack "
                      "there (its schedule should seed the yardstick's search).", ""]
    L += [f"Generated in {seconds:.0f} s.", ""]
    return "\n".join(L)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--signals", type=int, default=3, help="switching signals per setting")
    ap.add_argument("--a-signals", type=int, default=1,
                    help="signals for Example A (2080 periods: the search is slow)")
    ap.add_argument("--effort", default="default", choices=sorted(EFFORTS))
    ap.add_argument("--designs", default="docs/designs")
    ap.add_argument("--out", default="docs/bracket.md")
    ap.add_argument("--examples", default="BCA")
    a = ap.parse_args()
    t0 = time.perf_counter()
    results: list[dict[str, Any]] = []
    for ex in a.examples:
        for cfg in settings(ex, Path(a.designs)):
            if "why" in cfg:
                results.append({"setting": cfg, "rows": []})
                continue
            n = a.a_signals if ex == "A" else a.signals
            rows = bracket_rows(cfg, n, a.effort)
            cfg_out = {k: v for k, v in cfg.items() if k != "premises"}
            cfg_out["premises_text"] = cfg["premises"].description
            results.append({"setting": cfg_out, "rows": rows})
    out = Path(a.out)
    text = render(results, a.effort, time.perf_counter() - t0)
    atomic_write_text(out, text)
    atomic_write_text(out.with_suffix(".json"), json.dumps(results, indent=1, default=str))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
