"""``swq-gym attack`` and ``swq-gym falsify`` (registered by :func:`add_adversary_commands`).

``swq-gym attack --system A --strategy S1 --search exhaustive --horizon 16 --json`` prints the
admissible jam mask with the largest damage over 16 periods (``jam``, ``damage``,
``schedules_evaluated``, ``seconds``, ...), found by the exact search of
:mod:`swq_gym.adversary.exhaustive` and replayed on the reference simulator. It takes
``simulate``'s scenario flags: the seed draws the switching signal, the budget flags (or the
paper's settings) bound the attacker; ``--start K`` opens the window at period ``K`` (no attack
before it), for instance just before a switch.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import OptionError
from .attack import AttackSetting, worst_case, write_counterexample
from .exhaustive import OBJECTIVES
from .falsify import EFFORTS, EXTRA_PREMISES, falsify, replay


def setting_from_args(args: argparse.Namespace, t_end: float) -> AttackSetting:
    """The :class:`AttackSetting` of ``simulate``'s scenario flags (switching drawn from the
    seed over ``t_end`` seconds; the budget the flags or the paper's settings give)."""
    from ..cli import resolve_setting

    args.t_end = t_end
    args.dos = "none"
    system, N, sc, opts, _ = resolve_setting(args)
    if sc.budget is None:
        print("note: no DoS budget given (no --tau-D/--T or --n-min/--n-max, and no paper "
              "setting for this example): every mask is admissible")
    desc = (f"{args.strategy} on {system.name}, N = {N}, seed {args.seed}, "
            f"{sc.switching.n_switches} switches; budget {sc.budget}")
    return AttackSetting.make(system, args.strategy, N, sc.switching, sc.budget, options=opts,
                              E0=args.E0, description=desc)


def _finite(d: dict[str, Any]) -> dict[str, Any]:
    """JSON has no inf/NaN: such values become strings ("inf", "nan")."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, float) and not math.isfinite(v):
            out[k] = str(v)
        elif isinstance(v, dict):
            out[k] = _finite(v)
        else:
            out[k] = v
    return out


def cmd_attack(args: argparse.Namespace) -> int:
    if args.horizon < 1:
        raise OptionError(f"--horizon must be a positive number of periods, got {args.horizon}")
    if args.start < 0:
        raise OptionError(f"--start must be >= 0, got {args.start}")
    if args.search == "beam" and args.beam is None:
        raise OptionError("--search beam needs --beam WIDTH (prefixes kept per period)")
    from .. import systems

    tau = systems.resolve(args.system).tau_s
    t_end = args.t_end if args.t_end is not None else (args.start + args.horizon + 1) * tau
    setting = setting_from_args(args, t_end)
    beam = args.beam if args.search == "beam" else None
    res, tr = worst_case(setting, args.horizon, args.start, args.objective, beam=beam)
    body = _finite({"system": setting.system.name, "strategy": setting.strategy,
                    "N": setting.N, "search": args.search, **res.as_dict(),
                    "budget": str(setting.budget), "scenario": setting.description})
    if args.out:
        body["files"] = write_counterexample(
            Path(args.out), setting, tr.delivered[: tr.n_steps] == 0, tr,
            {"damage": body["damage"], "objective": args.objective},
            title=f"worst case over {args.horizon} periods: {setting.strategy} on "
                  f"{setting.system.name}")
    from ..cli import print_record

    print_record(body, as_json=args.json)
    return 0


def add_adversary_commands(sub: Any) -> None:
    """Register ``attack`` (and ``falsify``) on an argparse sub-parsers object."""
    from ..cli import add_scenario_args

    p = sub.add_parser("attack", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    add_scenario_args(p, t_end=None)
    p.add_argument("--search", choices=("exhaustive", "beam"), default="exhaustive",
                   help="exhaustive: every admissible mask (exact); beam: keep --beam prefixes")
    p.add_argument("--beam", type=int, default=None, help="prefixes kept per period (beam)")
    p.add_argument("--horizon", type=int, default=16, help="periods searched (H)")
    p.add_argument("--start", type=int, default=0,
                   help="first period of the window (attack-free before it)")
    p.add_argument("--objective", choices=OBJECTIVES, default="growth",
                   help="growth: log(||x(t_H)||/||x(t_0)||); margin: max ||x - centre||/E; "
                        "desync: deliveries with E^e != E^d or different centres")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="write schedule.json, trace.npz and trace.png of the worst case")
    p.set_defaults(func=cmd_attack)
    add_falsify_parser(sub)


# ------------------------------------------------------------------------------ falsify
def _falsify_doc() -> str | None:
    from . import falsify as module

    return module.__doc__


def add_falsify_parser(sub: Any) -> None:
    """Register ``swq-gym falsify``."""
    import argparse

    from ..analysis.cli import add_design_flags

    p = sub.add_parser("falsify", description=_falsify_doc(),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    add_design_flags(p)
    p.add_argument("--effort", choices=sorted(EFFORTS), default="quick",
                   help="how many switching signals and schedules to try")
    p.add_argument("--t-end", dest="t_end", type=float, default=None,
                   help="horizon (s); default: the paper's for the example")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, metavar="DIR",
                   help="write the counterexample (schedule.json, trace.npz, trace.png, "
                        "conditions.json) here")
    p.add_argument("--replay", default=None, metavar="FILE",
                   help="replay a written counterexample (its schedule.json) and exit")
    p.add_argument("--extra-premise", dest="extra_premise", choices=sorted(EXTRA_PREMISES),
                   default=None, help="aligned (S4-TT): attacks only inside the virtual attack "
                                      "windows, the premise under which thm_time holds")
    p.add_argument("--report", action="store_true",
                   help="regenerate docs/falsification.md (every example and strategy of the "
                        "paper, both constants) and exit")
    p.add_argument("--report-path", dest="report_path", default="docs/falsification.md")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--no-progress", dest="no_progress", action="store_true")
    p.set_defaults(func=cmd_falsify)


def cmd_falsify(args: Any) -> int:
    if args.report:
        from .report import generate

        path = generate(args.report_path, progress=False if args.no_progress else None)
        print(f"report: {path}")
        return 0
    if args.replay:
        r = replay(args.replay)
        print(json.dumps(r) if args.json else
              f"{r['file']}: violations {r['violations']} (expected {r['expected']}): "
              f"{'reproduced' if r['reproduced'] else 'NOT reproduced'}")
        return 0 if r["reproduced"] else 1
    from ..analysis.cli import DESIGN_PARAMS

    params = {k: getattr(args, k) for k in DESIGN_PARAMS}
    res = falsify(args.system, args.strategy, constants=args.constants, effort=args.effort,
                  t_end=args.t_end, seed=args.seed, out=args.out,
                  progress=False if args.no_progress or args.json else None,
                  extra_premise=args.extra_premise, **params)
    d = res.as_dict()
    if args.json:
        print(json.dumps(d, default=_jsonable))
        return 0
    margins = [(i["label"], i["margin"], i["holds"]) for i in d["conditions"]["inequalities"]]
    print(f"{res.strategy} on {res.system} ({res.theorem}, constants {res.constants}): "
          f"{res.verdict}")
    print(f"  conditions hold: {res.conditions_hold}; margins (lhs - rhs; <= holds iff "
          "margin <= 1e-12 max(1, |lhs|, |rhs|), < iff margin < 0): "
          + ", ".join(f"{lab} {m:+.4g}{'' if h else ' FAIL'}" for lab, m, h in margins))
    print(f"  premises: {res.premises}")
    print(f"  searched: {res.searched}; runs inside the premises {res.runs}, rejected "
          f"{res.rejected}; runs violating: {res.violations}")
    for n in res.notes:
        print(f"  note: {n}")
    for what, c in res.closest.items():
        print(f"  closest approach, {what}: {c['value']:.6g} ({c['method']} under "
              f"{c['switching']}, {c['jams']} jams)"
              + (f"; replay: {c['replay']}" if "replay" in c else ""))
    if res.counterexample:
        c = res.counterexample
        print(f"  counterexample: {c['invariant']} at t_{c['instant']} ({c['t']:.3g} s), "
              f"{c['jams']} jammed periods of {c['periods']}, from {c['method']} under "
              f"{c['switching']}")
        if "files" in c:
            print(f"  written: {c['files']['schedule']}; replay: {c['files']['replay']}")
    print(f"  {res.seconds:.1f} s")
    return 0


def _jsonable(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    return str(v)
