"""Time the exact worst-case search (``swq-gym attack --search exhaustive``) per strategy and
horizon, with a reference (CartPole-v1 steps through ``gym.make``) measured in the same process.

For every (example, strategy) of the paper it searches the window of ``H`` periods that opens
4 periods before the scenario's first switch (seed 0), with the paper's budget, and with a
richer one (n0 = 3 attack starts for DoSF/DoSD; n_min = 2 for the intermittent budget), which
admits many more masks. Target (issue 14): H = 16 in at most 2 s for every strategy.

Usage: ``python scripts/bench_search.py [--horizons 8 12 16] [--repeat 3] [--engine auto]``
(``--engine``: the engine the search steps, ``auto``, ``batched``, ``compiled`` or
``reference``); writes ``results/bench_search.json`` and prints a table.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from swq_gym import paper, systems  # noqa: E402
from swq_gym._io import atomic_write_text  # noqa: E402
from swq_gym.adversary.attack import AttackSetting, worst_case  # noqa: E402
from swq_gym.scenarios import make_budget, make_scenario  # noqa: E402
from swq_gym.timing import sample_index  # noqa: E402

PANELS = [("A", "S1"), ("A", "S1-cor"), ("A", "S2"), ("A", "S3"), ("B", "S3"), ("B", "S4-TT"),
          ("B", "S4-ET"), ("C", "S1"), ("C", "S2"), ("C", "S3")]
TARGET_SECONDS = 2.0


def setting(example: str, strategy: str, rich: bool) -> tuple[AttackSetting, int]:
    st = paper.settings(example, strategy)
    sysm = systems.get(example)
    if "tau_D" in st:
        budget = make_budget(tau_D=st["tau_D"], T=st["T"], n0=3.0 if rich else 1.0,
                             max_length=st.get("n_max") if strategy == "S2" else None)
    else:
        budget = make_budget(n_min=2 if rich else st["n_min"], n_max=st["n_max"])
    grid = strategy in ("S1-cor", "S4-TT", "S4-ET")
    sc = make_scenario(sysm, 60.0, 0, tau_d=st["tau_d"], dos="none",
                       switching="corollary" if grid else "random")
    opts = paper.strategy_options(strategy, st)
    if rich and "n_min" in opts:
        opts["n_min"] = 2
    first = sample_index(float(sc.switching.times[0]), sysm.tau_s) if sc.switching.n_switches \
        else 0
    return AttackSetting.make(sysm, strategy, st["N"], sc.switching, budget,
                              options=opts), max(first - 4, 0)


def cartpole_rate(seconds: float = 2.0) -> float:
    from swq_gym.bench import cartpole_steps_per_s

    return cartpole_steps_per_s(seconds)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--horizons", type=int, nargs="+", default=[8, 12, 16])
    ap.add_argument("--repeat", type=int, default=3, help="runs per measurement (best kept)")
    ap.add_argument("--engine", default="auto",
                    choices=["auto", "batched", "compiled", "reference"],
                    help="the engine the search steps (fresh_rows' names)")
    ap.add_argument("--out", default="results/bench_search.json")
    a = ap.parse_args()
    ref_before = cartpole_rate()
    rows = []
    for rich in (False, True):
        for ex, strat in PANELS:
            s, start = setting(ex, strat, rich)
            for H in a.horizons:
                times, res = [], None
                for _ in range(a.repeat):
                    t0 = time.perf_counter()
                    res, _ = worst_case(s, H, start=start, engine=a.engine)
                    times.append(time.perf_counter() - t0)
                assert res is not None
                rows.append({"example": ex, "strategy": strat, "budget": "rich" if rich else
                             "paper", "horizon": H, "start": start,
                             "schedules": res.schedules_evaluated,
                             "engine": res.extras["engine"], "seconds": min(times),
                             "search_seconds": res.seconds, "damage": res.value})
                print(f"{ex} {strat:7s} {'rich' if rich else 'paper':5s} H={H:2d} "
                      f"{res.schedules_evaluated:7d} masks {min(times):7.3f} s "
                      f"({res.extras['engine']})", flush=True)
    ref_after = cartpole_rate()
    ref = 0.5 * (ref_before + ref_after)
    worst16 = max((r["seconds"] for r in rows if r["horizon"] == 16), default=None)
    out = {
        "machine": f"{platform.machine()} python {platform.python_version()}, "
                   f"{os.cpu_count()} cpus",
        "reference_cartpole_gym_make_steps_per_second": {"before": ref_before,
                                                         "after": ref_after},
        "target_seconds_H16": TARGET_SECONDS,
        "worst_seconds_H16": worst16,
        "worst_seconds_H16_in_cartpole_steps": None if worst16 is None else worst16 * ref,
        "meets_target": worst16 is not None and worst16 <= TARGET_SECONDS,
        "rows": rows,
    }
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(Path(a.out), json.dumps(out, indent=2))
    print(f"worst H=16: {worst16:.3f} s (target {TARGET_SECONDS} s); CartPole {ref:.0f} "
          f"steps/s; written to {a.out}")


if __name__ == "__main__":
    main()
