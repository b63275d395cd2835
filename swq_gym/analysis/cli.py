"""Command-line pieces of the analysis: ``swq-gym check`` and ``swq-gym reproduce --report``.

``swq_gym/cli.py`` registers them (``add_check_parser``, ``add_report_arguments``,
``run_report``).

``swq-gym check --system A --strategy S1 --N 3 --tau-d 5.9 --tau-D 1.2 --T 1.5`` prints the
theorem's constants and every inequality with lhs, rhs, margin (``lhs - rhs``) and PASS/FAIL;
``--json`` prints one JSON object (:meth:`ConditionResult.as_dict`). Unset parameters come from
the paper's settings for the example and strategy (``swq_gym/paper.py``), kappa and n0 from
``paper.KAPPA_DEFAULT`` / ``paper.N0_DEFAULT``. ``--option KEY=VALUE`` (repeatable) sets an
interpretation choice of :data:`swq_gym.analysis.conditions.OPTIONS`.
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

from .. import strategies
from ..errors import SwqError
from .conditions import OPTIONS, THEOREMS, check, theorem_of

__all__ = ["add_check_parser", "cmd_check", "add_design_parser", "cmd_design",
           "add_report_arguments", "run_report", "parse_options", "constants_arg"]


def parse_options(items: list[str] | None) -> dict[str, str]:
    """``["KEY=VALUE", ...]`` -> ``{KEY: VALUE}`` (values stay strings; the theorem function
    validates and converts them and names any unknown key or value)."""
    out: dict[str, str] = {}
    for item in items or []:
        if "=" not in item:
            raise SwqError(f"--option takes KEY=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        out[k.strip()] = v.strip()
    return out


def _options_help() -> str:
    lines = []
    for theorem, specs in OPTIONS.items():
        strat = [s for s, t in THEOREMS.items() if t == theorem][0]
        lines.append(f"{strat} ({theorem}): " + ", ".join(
            f"{k}={o.default}" for k, o in specs.items()))
    return "; ".join(lines)


def add_design_flags(p: argparse.ArgumentParser) -> None:
    """The system, strategy, design and budget flags of ``check`` (also taken by
    ``falsify``); unset values take the paper's settings for the example."""
    p.add_argument("--system", default="A", help="preset A|B|C or a .json/.toml file")
    p.add_argument("--strategy", default="S1", choices=strategies.names(),
                   help="a strategy with a theorem (a plug-in's: docs/plugins.md)")
    p.add_argument("--N", type=int, default=None, help="quantization levels (odd)")
    p.add_argument("--tau-d", dest="tau_d", type=float, default=None, help="dwell time (s)")
    p.add_argument("--tau-D", dest="tau_D", type=float, default=None,
                   help="DoS frequency parameter tau_D (s), Assumption DoSF")
    p.add_argument("--T", type=float, default=None, help="DoS duration parameter T (> 1), DoSD")
    p.add_argument("--kappa", type=float, default=None, help="DoSD kappa (s); default: "
                   "paper.KAPPA_DEFAULT")
    p.add_argument("--n0", type=float, default=None, help="DoSF n0; default: paper.N0_DEFAULT")
    p.add_argument("--N-max", dest="N_max", type=int, default=None,
                   help="largest asynchronous interval in periods (the examples use 2)")
    p.add_argument("--n-max", dest="n_max", type=int, default=None,
                   help="longest DoS in periods (S2: Lambda^3; S4: intermittent budget)")
    p.add_argument("--n-min", dest="n_min", type=int, default=None,
                   help="shortest DoS sleep in periods (S4)")
    p.add_argument("--constants", type=constants_arg, default="computed",
                   metavar="computed|paper|FILE.json",
                   help="decay constants: certified by the appendix rule (computed, default), "
                        "printed (paper), or a constants file of `swq-gym design --out`")


def constants_arg(value: str) -> str:
    """``--constants``: ``computed``, ``paper`` or an existing ``.json`` constants file."""
    if value in ("computed", "paper"):
        return value
    if value.endswith(".json"):
        from pathlib import Path

        if not Path(value).is_file():
            raise argparse.ArgumentTypeError(f"constants file {value!r} does not exist")
        return value
    raise argparse.ArgumentTypeError(f"expected computed, paper or a .json constants file "
                                     f"(swq-gym design --out), got {value!r}")


#: The parameters the design flags set (``check``'s keyword arguments).
DESIGN_PARAMS = ("N", "tau_d", "tau_D", "T", "kappa", "n0", "N_max", "n_max", "n_min")


def add_check_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register the ``check`` sub-command on an ``add_subparsers()`` object."""
    p = subparsers.add_parser(
        "check", description="Evaluate every condition of the strategy's theorem (S1: thm1, S1-cor: "
                    "coro1, S2: thm1_ori, S3: thm1_zero, S4-TT: thm_time, S4-ET: thm1_ET). "
                    "Unset parameters take the paper's settings for the example.")
    add_design_flags(p)
    p.add_argument("--option", action="append", metavar="KEY=VALUE",
                   help="interpretation choice; defaults: " + _options_help())
    p.add_argument("--no-paper-defaults", dest="paper_defaults", action="store_false",
                   help="do not fill unset parameters from the paper's settings")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--strict", action="store_true",
                   help="exit with status 1 when a condition fails")
    p.set_defaults(func=cmd_check)
    return p


def cmd_check(args: argparse.Namespace) -> int:
    """Run ``check`` from parsed arguments; print the table (or JSON)."""
    from .. import systems

    system = systems.resolve(args.system)
    theorem_of(args.strategy)
    params = {k: getattr(args, k) for k in DESIGN_PARAMS}
    res = check(system, args.strategy, constants=args.constants,
                options=parse_options(args.option), fill_defaults=args.paper_defaults,
                **params)
    if args.json:
        print(json.dumps(res.as_dict(), indent=2))
    else:
        print(res.table())
    return 1 if (args.strict and not res.passed) else 0


def add_report_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--report``, ``--report-path``, ``--figures`` to the ``reproduce`` parser."""
    parser.add_argument("--report", action="store_true",
                        help="regenerate the reproduction report (docs/reproduction.md) from "
                             "code and exit")
    parser.add_argument("--report-path", dest="report_path", default="docs/reproduction.md",
                        help="where --report writes (default docs/reproduction.md)")
    parser.add_argument("--figures", default=None, metavar="DIR",
                        help="with --report: also draw the certified DoS regions of Examples "
                             "A, B, C into DIR (regions_A.png ...)")


def run_report(args: argparse.Namespace) -> int:
    """``swq-gym reproduce --report``: write the report, optionally the region figures."""
    from pathlib import Path

    from .report import generate_report

    summ = generate_report(getattr(args, "report_path", "docs/reproduction.md"))
    print(f"report: {summ.path}")
    print(f"  {summ.statement()}")
    print(f"  claims confirmed: {summ.confirmed_paper} of {summ.claims} with printed constants, "
          f"{summ.confirmed_computed} of {summ.claims} with certified constants")
    print(f"  printed decay pairs valid: {summ.decay_valid} of {summ.decay_pairs}")
    fig_dir = getattr(args, "figures", None)
    if fig_dir:
        from .feasibility import plot_regions

        for ex in ("A", "B", "C"):
            print(f"figure: {plot_regions(ex, Path(fig_dir) / f'regions_{ex}.png')}")
    return 0


def add_design_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register the ``design`` sub-command on an ``add_subparsers()`` object."""
    p = subparsers.add_parser(
        "design", description="The reverse of `check`: search N, the dwell time or the DoS budget for "
                    "settings that the strategy's theorem certifies, choosing the decay "
                    "constants that minimise the condition margins (swq_gym.analysis.design). "
                    "Unset parameters take the paper's settings for the example.")
    add_design_flags(p)
    for a in p._actions:  # design chooses its own constants
        if a.dest == "constants":
            p._remove_action(a)
            p._option_string_actions.pop("--constants", None)
            break
    p.add_argument("--free", choices=("none", "N", "tau_d", "budget"), default="none",
                   help="what to search: nothing (is the setting certified?), the least N, the "
                        "least dwell time, or the budget front at the given N and dwell")
    p.add_argument("--rule", choices=("optimised", "appendix"), default="optimised",
                   help="decay constants: minimise the margins (default) or the appendix rule")
    p.add_argument("--points", type=int, default=12,
                   help="budget grid points for --free budget (default 12)")
    p.add_argument("--N-limit", dest="N_limit", type=int, default=None,
                   help="largest N searched with --free N (odd; default 20001)")
    p.add_argument("--option", action="append", metavar="KEY=VALUE",
                   help="interpretation choice (as for check)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object: the setting under check's flag names, "
                        "certified, margins, constants")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="write DIR/design.json, DIR/constants.json (for check --constants) and "
                        "DIR/design.png")
    p.add_argument("--report", action="store_true",
                   help="regenerate docs/design.md (least N and dwell on every example, the "
                        "certified settings of the studies) and exit")
    p.add_argument("--report-path", dest="report_path", default="docs/design.md")
    p.set_defaults(func=cmd_design)
    return p


def _flag_line(d: Any) -> str:
    flags = {"N": "--N", "tau_d": "--tau-d", "tau_D": "--tau-D", "T": "--T", "n_min": "--n-min",
             "n_max": "--n-max", "kappa": "--kappa", "n0": "--n0", "N_max": "--N-max"}
    return " ".join(f"{flags[k]} {v:g}" if isinstance(v, float) else f"{flags[k]} {v}"
                    for k, v in d.setting.items() if k in flags)


def check_command(d: Any, system: str, constants: str) -> str | None:
    """The ``swq-gym check`` command that replays design result ``d`` with its constants file:
    with ``--strict`` (it exits 0) when ``d`` is certified, without it (it prints the failing
    conditions) when not; None when the setting has an infinite value (none found certified:
    ``check`` would reject it)."""
    if any(isinstance(v, float) and not math.isfinite(v) for v in d.setting.values()):
        return None
    return (f"swq-gym check --system {system} --strategy {d.strategy} {_flag_line(d)} "
            f"--constants {constants}" + (" --strict" if d.certified else ""))


def cmd_design(args: argparse.Namespace) -> int:
    """Run ``design`` from parsed arguments; print a summary (or JSON); write ``--out``."""
    from pathlib import Path

    from .. import systems
    from ..errors import OptionError
    from .design import N_LIMIT, design, plot, write_constants

    if args.report:
        from .design_report import generate

        path = Path(args.report_path)
        res = generate(path, figures=path.parent / "figures", progress=True)
        print(f"wrote {res['path']} in {res['seconds']:.0f} s")
        return 0
    system = systems.resolve(args.system)
    theorem_of(args.strategy)
    params = {k: getattr(args, k) for k in DESIGN_PARAMS}
    if args.free != "none" and params.get(args.free) is not None:
        raise OptionError(f"--free {args.free} searches {args.free}; do not also give "
                          f"--{args.free.replace('_', '-')}")
    if args.free == "budget":
        from .design import budget_names

        given = [b for b in budget_names(args.strategy) if params.get(b) is not None]
        if given:
            raise OptionError(f"--free budget searches {', '.join(budget_names(args.strategy))}"
                              f"; do not also give {', '.join('--' + g for g in given)}")
        params = {k: v for k, v in params.items() if k not in budget_names(args.strategy)}
    if args.free == "N":
        params.pop("N", None)
    if args.free == "tau_d":
        params.pop("tau_d", None)
    d = design(system, args.strategy, free=args.free, rule=args.rule,
               options=parse_options(args.option), points=args.points,
               N_limit=args.N_limit if args.N_limit is not None else N_LIMIT, **params)
    if args.out is not None:
        o = Path(args.out)
        from .._io import atomic_write_text

        atomic_write_text(o / "design.json", json.dumps(d.as_dict(), indent=2) + "\n")
        write_constants(d, o / "constants.json", system)
        plot(d, o / "design.png")
    if args.json:
        print(json.dumps(d.as_dict(), indent=2))
        return 0
    print(f"{d.strategy} ({d.theorem}) on system {d.system}, free: {d.free}, constants: "
          f"{d.rule}")
    print(f"certified: {str(d.certified).lower()}")
    print("setting: " + _flag_line(d))
    if d.free == "budget" and d.front:
        print("budget front (each point: the largest budget along one parameter):")
        for fp in d.front:
            print("  " + ", ".join(f"{k} = {v:.6g}" for k, v in fp.params.items()))
    if d.below is not None:
        print("just below: " + ", ".join(f"{k} = {v}" for k, v in d.below.items()))
    for b in d.blocking:
        print(f"blocking: {b['label']} (margin {b['margin']}): {b['why']}")
    print("margins: " + ", ".join(f"{k} {v:.4g}" for k, v in d.margins.items()))
    if args.out is not None:
        constants = Path(args.out) / "constants.json"
        cmd = check_command(d, args.system, str(constants))
        print(f"wrote {constants}: " + (f"check with `{cmd}`" if cmd else
              "no setting to check (the search found none certified: "
              + ", ".join(k for k, v in d.setting.items()
                          if isinstance(v, float) and not math.isfinite(v)) + " = inf)"))
    print(f"method: {d.method}; {d.evaluations} condition evaluations")
    return 0
