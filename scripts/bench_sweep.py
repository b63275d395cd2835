"""Time a reduced resilience sweep and extrapolate to the issue's full benchmark:
a 20x20 (tau_D, T) grid x 3 strategies (S1, S2, S3) x 3 scripted attackers (periodic,
switch-aware, max-duration-first) x 10 seeds at the paper's horizons (600 periods each).

Usage: ``python scripts/bench_sweep.py [--size 3] [--seeds 2] [--workers 2]``; writes
``results/bench_sweep.json``.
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
    ap.add_argument("--size", type=int, default=3)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="results/bench_sweep.json")
    a = ap.parse_args()
    res = sweep("tauD-T", STRATEGIES, ATTACKERS, seeds=a.seeds, size=a.size,
                workers=a.workers, overlay=False)
    pps = res["periods_per_second"]
    full_runs = 20 * 20 * 3 * 3 * 10
    full_periods = full_runs * 600
    out = {
        "machine": f"{platform.machine()} python {platform.python_version()}, "
                   f"{os.cpu_count()} cpus",
        "reduced": {"size": a.size, "seeds": a.seeds, "workers": a.workers,
                    "runs": res["runs"], "periods": res["periods"],
                    "seconds": res["seconds"]},
        "periods_per_second": pps,
        "runs_per_second": res["runs"] / res["seconds"],
        "full_grid": {"runs": full_runs, "periods": full_periods,
                      "extrapolated_seconds": full_periods / pps,
                      "target_seconds": 300.0,
                      "meets_target": full_periods / pps <= 300.0},
        "note": "early-stopped (diverged) runs count only the periods they ran; the full grid "
                "may stop more often or less, so the extrapolation is approximate",
    }
    p = Path(a.out)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(out, indent=2))
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
