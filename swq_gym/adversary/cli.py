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
import math
from pathlib import Path
from typing import Any

from ..errors import OptionError
from .attack import AttackSetting, worst_case, write_counterexample
from .exhaustive import OBJECTIVES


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

    p = sub.add_parser("attack", help="the worst-case DoS over a short horizon (exact search)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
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
    try:
        from .falsify import add_falsify_parser
    except ImportError:  # pragma: no cover
        return
    add_falsify_parser(sub)
