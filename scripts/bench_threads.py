"""The BLAS/OpenMP thread limit on a busy machine (issue 27): three user commands beside a CPU
hog, with the library's default limit, with the limit disabled, and with the threads pinned by
the environment (the Makefile's way, the reference).

Each command runs in a fresh subprocess whose environment has no ``OMP_NUM_THREADS``,
``OPENBLAS_NUM_THREADS`` or ``MKL_NUM_THREADS`` (as a user's shell outside ``make``):

* ``default``: nothing else set (the library limits the threads itself, :mod:`swq_gym._blas`);
* ``disabled``: ``SWQ_GYM_BLAS_THREADS=none`` (the libraries start their own thread counts);
* ``pinned``: ``OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1``.

The hog is a separate process spinning on the last usable CPU for the whole benchmark. The
commands: ``swq-gym check`` (its default setting), ``swq-gym reproduce --all`` (``--quick``: one
panel, ``reproduce``'s default) and the README's Gymnasium snippet (MaskablePPO on
SwqDoS-Strategy1-v0) at 5000 steps (``--steps``). The numba kernels are compiled (or loaded)
once before the timings (``python -m swq_gym.warm``, untimed). The three modes of a command run one after
the other, so a drift of the machine's load touches them alike. Writes ``--out`` (JSON: wall
seconds of every run, and each mode's median over ``--repeats`` as a ratio to the pinned run)
and prints a table.

    python scripts/bench_threads.py [--quick] [--repeats 1] [--out results/bench_threads.json]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

ROOT = Path(__file__).resolve().parents[1]
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
               "SWQ_GYM_BLAS_THREADS")
MODES: dict[str, dict[str, str]] = {
    "default": {},
    "disabled": {"SWQ_GYM_BLAS_THREADS": "none"},
    "pinned": {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"},
}
SNIPPET = """
import gymnasium as gym, swq_gym
from sb3_contrib import MaskablePPO
env = gym.make("SwqDoS-Strategy1-v0")
model = MaskablePPO("MlpPolicy", env, verbose=0, seed=0).learn({steps})
"""


def _hog(cpu: int, parent: int) -> None:  # pragma: no cover - runs in the hog process
    from swq_gym._procs import die_with_parent

    die_with_parent(parent)  # no hog left spinning if the benchmark is killed
    try:
        os.sched_setaffinity(0, {cpu})
    except (AttributeError, OSError):
        pass
    while True:
        pass


def commands(quick: bool, steps: int, out: Path) -> dict[str, list[str]]:
    cli = [sys.executable, "-m", "swq_gym.cli"]
    return {
        "swq-gym check": cli + ["check"],
        ("swq-gym reproduce" if quick else "swq-gym reproduce --all"):
            cli + ["reproduce", "--out", str(out)] + ([] if quick else ["--all"]),
        f"README Gymnasium snippet ({steps} steps)": [sys.executable, "-c",
                                                       SNIPPET.format(steps=steps)],
    }


def run(cmd: list[str], mode: str) -> float:
    env = {k: v for k, v in os.environ.items() if k not in THREAD_VARS}
    env.update(MODES[mode])
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env.setdefault("MPLBACKEND", "Agg")
    t = time.perf_counter()
    r = subprocess.run(cmd, env=env, cwd=ROOT, stdout=subprocess.DEVNULL,
                       stderr=subprocess.PIPE, text=True)
    dt = time.perf_counter() - t
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} ({mode}) failed with {r.returncode}:\n{r.stderr}")
    return dt


def table(res: dict[str, Any]) -> str:
    head = f"{'command':<42} {'default':>9} {'disabled':>9} {'pinned':>9} {'def/pin':>8} " \
           f"{'dis/pin':>8}"
    lines = [head, "-" * len(head)]
    def cell(v: float | None, fmt: str) -> str:
        return f"{'-':>9}" if v is None else format(v, fmt)

    for name, r in res["commands"].items():
        m = r["median_seconds"]
        lines.append(f"{name:<42}" + "".join(cell(m.get(k), ">8.1f") + ("s" if k in m else "")
                                             for k in ("default", "disabled", "pinned"))
                     + " " + cell(r.get("ratio_default_to_pinned"), ">8.2f")
                     + " " + cell(r.get("ratio_disabled_to_pinned"), ">8.2f"))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true",
                    help="one reproduce panel instead of reproduce --all")
    ap.add_argument("--steps", type=int, default=5000, help="training steps of the snippet")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--no-hog", dest="hog", action="store_false",
                    help="without the CPU hog (a quiet machine)")
    ap.add_argument("--only", default=None, metavar="TEXT",
                    help="run only the commands whose name contains TEXT (e.g. snippet)")
    ap.add_argument("--modes", nargs="+", choices=list(MODES), default=list(MODES),
                    help="the modes to run (default: all three)")
    ap.add_argument("--out", default=str(ROOT / "results" / "bench_threads.json"))
    args = ap.parse_args(argv)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # run the clean-up below
    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else [0]
    hog = None
    if args.hog:
        hog = mp.get_context("spawn").Process(target=_hog, args=(cpus[-1], os.getpid()), daemon=True)
        hog.start()
    res: dict[str, Any] = {"cpus": len(cpus), "hog": bool(args.hog), "quick": args.quick,
                           "steps": args.steps, "repeats": args.repeats, "commands": {}}
    try:
        # compile (or load) the numba kernels first, untimed: a fresh checkout's first run
        # would otherwise count minutes of compiling against whichever mode runs first
        print(f"  warm-up (python -m swq_gym.warm): {run([sys.executable, '-m', 'swq_gym.warm'], 'pinned'):.1f} s", flush=True)
        with tempfile.TemporaryDirectory() as tmp:
            for name, cmd in commands(args.quick, args.steps, Path(tmp)).items():
                if args.only is not None and args.only not in name:
                    continue
                runs: dict[str, list[float]] = {m: [] for m in args.modes}
                for _ in range(args.repeats):
                    for mode in args.modes:
                        runs[mode].append(run(cmd, mode))
                        print(f"  {name} [{mode}]: {runs[mode][-1]:.1f} s", flush=True)
                med = {m: statistics.median(v) for m, v in runs.items()}
                res["commands"][name] = {"argv": cmd[1:], "seconds": runs,
                                         "median_seconds": med}
                for m in ("default", "disabled"):
                    if m in med and "pinned" in med:
                        res["commands"][name][f"ratio_{m}_to_pinned"] = med[m] / med["pinned"]
    finally:
        if hog is not None:
            hog.terminate()
            hog.join()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2) + "\n")
    print(table(res))
    print(f"raw numbers in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
