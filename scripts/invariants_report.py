"""Run every strategy on its example with computed and with printed decay constants over seeded
admissible schedules, and tabulate saturations, desyncs and final norms.

    python scripts/invariants_report.py --seeds 20 --out results/invariants.md

The schedules are those of the property tests (tests/test_loop.py, tests/test_origin_strategies.py):
switches inside multi-period attacks for S1-S3, intermittent DoS for S4. A saturation with the
printed constants is a finding about the paper's numbers, reported as such.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from swq_gym import systems  # noqa: E402
from swq_gym.errors import OptionError  # noqa: E402
from swq_gym.loop import simulate  # noqa: E402
from swq_gym.scenarios import attacks_around_switches  # noqa: E402
from swq_gym.timing import (  # noqa: E402
    IntermittentBudget,
    corollary1_switching,
    periodic_switching,
    random_dos,
    random_switching,
)

CASES = [
    ("A", "S1", 3), ("A", "S1-cor", 3), ("A", "S2", 125), ("A", "S3", 175),
    ("C", "S1", 3), ("C", "S1-cor", 3), ("C", "S2", 105), ("C", "S3", 155),
    ("B", "S3", 3), ("B", "S4-TT", 3), ("B", "S4-ET", 3),
]  # fmt: skip


def one(example: str, strategy: str, N: int, seed: int, constants: str, t_end: float):
    system = systems.get(example)
    tau = system.tau_s
    rng = np.random.default_rng(seed)
    opts: dict = {}
    if strategy.startswith("S4"):
        sw = periodic_switching(2.0, t_end)
        dos = random_dos(IntermittentBudget(10, 4), t_end, tau, rng, mean_gap=1.1, mean_length=0.4)
        opts = {"n_min": 10, "n_max": 4, "tau_d": 2.0}
    else:
        sw = corollary1_switching(3.0, t_end, tau) if strategy == "S1-cor" else \
            random_switching(3.0, t_end, rng)
        dos = attacks_around_switches(sw, tau, rng)
        if strategy == "S2":
            opts = {"n_max": 18}
    if not strategy.startswith("S1"):
        opts["constants"] = constants
    elif constants == "paper":
        return None  # S1 uses no decay constant in its update laws
    return simulate(system, strategy, N, t_end, sw, dos, **opts).summary()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--t-end", type=float, default=15.0)
    ap.add_argument("--out", default="results/invariants.md")
    args = ap.parse_args()
    rows = []
    jobs = [(e, s, N, c) for e, s, N in CASES for c in ("computed", "paper")]
    for e, s, N, c in tqdm(jobs, desc="strategies x constants", unit="case"):
        res = []
        try:
            for seed in range(args.seeds):
                r = one(e, s, N, seed, c, args.t_end)
                if r is None:
                    break
                res.append(r)
        except OptionError as exc:
            rows.append(f"| {e} | {s} | {N} | {c} | - | - | - | - | {exc} |")
            continue
        if not res:
            continue
        sat = sum(r["saturations"] > 0 for r in res)
        des = sum(r["uniformity_violations"] > 0 for r in res)
        prem = sum(not r["premise_ok"] for r in res)
        fin = np.median([r["final_norm"] for r in res])
        rows.append(f"| {e} | {s} | {N} | {c} | {sat}/{len(res)} | {des}/{len(res)} | "
                    f"{prem}/{len(res)} | {fin:.3g} | |")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    text = ("# Invariants with computed and printed constants\n\n"
            f"{args.seeds} seeds per row, horizon {args.t_end} s (scripts/invariants_report.py).\n\n"
            "| example | strategy | N | constants | runs with a saturation | runs with a desync "
            "| premise broken | median final norm | note |\n|---|---|---|---|---|---|---|---|---|\n"
            + "\n".join(rows) + "\n")
    out.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
