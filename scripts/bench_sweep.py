"""Time the issue's sweep benchmark: a 20x20 (tau_D, T) grid x 3 strategies (S1, S2, S3) x 3
scripted attackers (periodic, switch-aware, max-duration-first) x 10 seeds at the paper's
horizons (600 periods each), on the batched engine, and a reference (CartPole-v1 steps through
``gym.make``) in the same process.

Usage: ``python scripts/bench_sweep.py [--size 20] [--seeds 10] [--workers 2]``; writes
``results/bench_sweep.json``. A smaller grid is measured and extrapolated to the full one.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from swq_gym.experiments.sweep import sweep  # noqa: E402

STRATEGIES = ["S1", "S2", "S3"]
ATTACKERS = ["periodic", "switch-aware", "max-duration-first"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--size", type=int, default=20)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="results/bench_sweep.json")
    a = ap.parse_args()
    res = sweep("tauD-T", STRATEGIES, ATTACKERS, seeds=a.seeds, size=a.size,
                workers=a.workers, overlay=False)
    pps = res["periods_per_second"]
    full_runs = 20 * 20 * 3 * 3 * 10
    full_periods = full_runs * 600
    measured = a.size == 20 and a.seeds == 10
    from swq_gym.bench_envs import _scalar_rate

    ref = _scalar_rate("CartPole-v1", 3.0)
    out = {
        "machine": f"{platform.machine()} python {platform.python_version()}, "
                   f"{os.cpu_count()} cpus",
        "run": {"size": a.size, "seeds": a.seeds, "workers": a.workers,
                    "runs": res["runs"], "periods": res["periods"],
                    "seconds": res["seconds"]},
        "periods_per_second": pps,
        "runs_per_second": res["runs"] / res["seconds"],
        "reference_cartpole_gym_make_steps_per_second": ref,
        "periods_per_second_over_cartpole_steps_per_second": pps / ref,
        "full_grid": {"runs": full_runs, "periods": full_periods,
                      "seconds": res["seconds"] if measured else None,
                      "extrapolated_seconds": None if measured else full_periods / pps,
                      "target_seconds": 300.0,
                      "meets_target": (res["seconds"] if measured else full_periods / pps)
                      <= 300.0},
        "note": "measured on the full grid" if measured else
                "extrapolated: early-stopped (diverged) runs count only the periods they ran",
    }
    p = Path(a.out)
    p.parent.mkdir(parents=True, exist_ok=True)
    from swq_gym._io import atomic_write_text

    atomic_write_text(p, json.dumps(out, indent=2))
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
