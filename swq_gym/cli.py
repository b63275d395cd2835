"""Command line: ``swq-gym simulate | reproduce | check | train | evaluate | sweep | bench``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from . import paper
from .errors import OptionError, SwqError, check_positive

# The command modules (numpy, numba, gymnasium, torch behind them) are imported inside the
# functions that need them: `swq-gym --help` imports none of them (issue 27).


def _opt_value(s: str) -> Any:
    for cast in (int, float):
        try:
            return cast(s)
        except ValueError:
            pass
    return s


def _parse_options(items: list[str] | None) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items or []:
        if "=" not in item:
            raise SwqError(f"--option takes KEY=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        out[k.strip()] = _opt_value(v.strip())
    return out


def _add_design_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--N", type=int, default=None, help="quantization levels (odd)")
    p.add_argument("--tau-d", type=float, default=None, help="dwell time (s)")
    p.add_argument("--tau-D", dest="tau_D", type=float, default=None,
                   help="DoS frequency parameter tau_D (Assumption DoSF)")
    p.add_argument("--T", type=float, default=None, help="DoS duration parameter T (DoSD)")
    p.add_argument("--n0", type=float, default=None,
                   help=f"DoSF n0 (default {paper.N0_DEFAULT}: the paper prints none)")
    p.add_argument("--kappa", type=float, default=None,
                   help=f"DoSD kappa in s (default {paper.KAPPA_DEFAULT}: the paper prints none)")
    p.add_argument("--n-min", dest="n_min", type=int, default=None,
                   help="shortest DoS sleep in periods (intermittent budget)")
    p.add_argument("--n-max", dest="n_max", type=int, default=None,
                   help="longest DoS in periods (intermittent / maximum-length budget)")


def _scenario_from_args(args: argparse.Namespace, system: Any, defaults: dict[str, Any]):
    """The scenario of the flags. A parameter left out takes the paper's setting for the
    example and strategy (``defaults``); where there is none, every missing one is named in one
    error. The summary's ``scenario`` field prints what was used."""
    def get(name: str) -> Any:
        v = getattr(args, name, None)
        return defaults.get(name) if v is None else v

    from .scenarios import make_budget, make_scenario

    switching = args.switching or default_switching(args.strategy)
    n_min, n_max = get("n_min"), get("n_max")
    n0 = paper.N0_DEFAULT if args.n0 is None else args.n0
    kappa = paper.KAPPA_DEFAULT if args.kappa is None else args.kappa
    budget = make_budget(tau_D=get("tau_D"), T=get("T"), n0=n0, kappa=kappa,
                         n_min=n_min, n_max=n_max if n_min is not None else None,
                         max_length=n_max if n_min is None else None)
    tau_d = get("tau_d")
    missing = []
    if tau_d is None and switching != "none":
        missing.append("--tau-d (the dwell time of the switching signal; or --switching none)")
    if budget is None and args.dos == "random":
        missing.append("a DoS budget: --tau-D and --T (DoSF/DoSD) or --n-min and --n-max "
                       "(intermittent), or --dos none / --dos periodic")
    if missing:
        why = ("--no-paper-defaults was given" if not args.paper_defaults else
               f"the paper has no setting for system {system.name!r} with strategy "
               f"{args.strategy}")
        raise OptionError(f"{why}; give: " + "; ".join(missing))
    if tau_d is not None:
        check_positive("--tau-d", tau_d, " (seconds)")
    t_end = check_positive("t_end (--t-end)", args.t_end, " (seconds)")
    periods = t_end / system.tau_s
    if args.dos == "random" and periods > RANDOM_DOS_PERIODS:
        raise OptionError(f"--dos random draws each attack with a whole-schedule budget check "
                          f"(quadratic in the attacks): at most {RANDOM_DOS_PERIODS} periods, "
                          f"--t-end {t_end:g} s is {periods:.0f}; use --dos periodic "
                          "(--dos-period, --dos-duration) or --dos none for longer horizons")
    return make_scenario(system, args.t_end, args.seed,
                         tau_d=float(tau_d) if tau_d is not None else 1.0,
                         switching=switching, dos=args.dos, budget=budget,
                         dos_period=args.dos_period, dos_duration=args.dos_duration)


#: The longest horizon (periods) for which ``--dos random`` draws a schedule.
RANDOM_DOS_PERIODS = 50_000


def default_switching(strategy: str) -> str:
    """Corollary 1 and Strategy 4 assume switches at sampling instants."""
    from . import strategies

    name = strategies.settings_name(strategy)  # a plug-in's settings_of
    return "corollary" if name in ("S1-cor", "S4-TT", "S4-ET") else "random"


def resolve_setting(args: argparse.Namespace) -> tuple[Any, int, Any, dict[str, Any],
                                                      dict[str, Any]]:
    """``(system, N, scenario, strategy options, defaults used)`` from the scenario flags
    (:func:`add_scenario_args`); unset parameters take the paper's settings for the example
    and strategy unless ``--no-paper-defaults``; ``defaults used`` names each value the user
    did not give and where it came from (``simulate --summary`` prints it)."""
    from . import strategies, systems

    system = systems.resolve(args.system)
    key = (system.name, strategies.settings_name(args.strategy))
    defaults = paper.SETTINGS.get(key, {}) if args.paper_defaults else {}
    N = args.N if args.N is not None else defaults.get("N", 3)
    sc = _scenario_from_args(args, system, defaults)
    opts = paper.strategy_options(args.strategy, {**defaults, **{
        k: getattr(args, k) for k in ("n_min", "n_max", "tau_d") if getattr(args, k) is not None}})
    opts.update(_parse_options(args.option))
    used: dict[str, Any] = {}
    src = f"paper setting {system.name}/{key[1]}"
    if args.N is None:
        used["N"] = f"{N} ({src})" if "N" in defaults else f"{N} (default)"
    for k in ("tau_d", "tau_D", "T", "n_min", "n_max"):
        if getattr(args, k, None) is None and k in defaults:
            used[k] = f"{defaults[k]} ({src})"
    from .timing import CombinedBudget, FrequencyDurationBudget

    parts = sc.budget.parts if isinstance(sc.budget, CombinedBudget) else (sc.budget,)
    if any(isinstance(b, FrequencyDurationBudget) for b in parts):
        if args.n0 is None:
            used["n0"] = f"{paper.N0_DEFAULT} (default: the paper prints none)"
        if args.kappa is None:
            used["kappa"] = f"{paper.KAPPA_DEFAULT} (default: the paper prints none)"
    return system, N, sc, opts, used


def robustness_from_args(args: argparse.Namespace) -> Any:
    """The :class:`~swq_gym.robustness.Robustness` of ``simulate``'s ``--mismatch``,
    ``--disturbance``, ``--noise``, ``--range-floor`` (None when all are off); a bad value is an
    ``OptionError`` naming its flag."""
    from .robustness import OPTIONS, check_level, robustness_from

    vals: dict[str, Any] = {k: check_level("--" + k.replace("_", "-"), getattr(args, k))
                            for k in OPTIONS}
    return robustness_from(**vals)


def cmd_simulate(args: argparse.Namespace) -> int:
    """``swq-gym simulate``: one run of the flags' scenario (a summary, a trace, a plot)."""
    from .loop import simulate

    system, N, sc, opts, used = resolve_setting(args)
    rob = robustness_from_args(args)  # beyond the paper; the scenario's seed seeds its draws
    if args.summary and not args.out and not args.plot:  # stream: O(1) memory in the loop
        summary = simulate(system, args.strategy, N, args.t_end, sc.switching, sc.dos,
                           E0=args.E0, summary_only=True, robustness=rob, seed=args.seed,
                           **opts)
        tr = None
    else:
        tr = simulate(system, args.strategy, N, args.t_end, sc.switching, sc.dos, E0=args.E0,
                      robustness=rob, seed=args.seed, **opts)
        summary = tr.summary()
    summary["scenario"] = sc.description
    summary["defaults_used"] = used
    if args.out and tr is not None:
        tr.save(args.out)
    if args.plot and tr is not None:
        from .plotting import save_panels

        save_panels(tr, args.plot, title=f"{args.strategy} on system {system.name}",
                    note=sc.description)
    print_record(summary, as_json=args.summary)
    return 0


def print_record(d: dict[str, Any], as_json: bool) -> None:
    """One JSON object on one line, or a ``key: value`` line per entry."""
    if as_json:
        print(json.dumps(d))
        return
    w = max((len(k) for k in d), default=0)
    for k, v in d.items():
        print(f"{k:>{w}}: {v}")


def _line(name: str, s: dict[str, Any]) -> str:
    return (f"{name}: final ||x|| = {s['final_norm']:.3g} (from {s['initial_norm']:.3g}), "
            f"saturations = {s['saturations']}, uniformity violations = "
            f"{s['uniformity_violations']}, packets lost = {s['packets_lost']}/{s['packets_sent']}"
            + (f", stopped: {s['stop_reason']}" if s["stop_reason"] else ""))


def cmd_reproduce(args: argparse.Namespace) -> int:
    from .experiments.reproduce import reproduce_example_b, reproduce_panel

    if args.report:
        from .analysis.cli import run_report

        return int(run_report(args))
    out = Path(args.out)
    if args.all:
        from ._io import progress_bar

        figures = []
        for example, strats in progress_bar(paper.FIGURES, desc="paper figures", unit="figure"):
            if example == "B":
                s = reproduce_example_b(out, seed=args.seed)
                for k in strats:
                    print(_line(f"Example B, {k}", s[k]))
            else:
                s = reproduce_panel(example, strats[0], out, seed=args.seed)
                print(_line(f"Example {example}, {strats[0]}", s))
            figures.append(s["figure"])
        print("figures:\n  " + "\n  ".join(figures))
        return 0
    if args.example == "B" and args.strategy in ("S3", "S4-TT", "S4-ET"):
        s = reproduce_example_b(out, seed=args.seed, t_end=args.t_end)
        for k in ("S3", "S4-TT", "S4-ET"):
            print(_line(f"Example B, {k}", s[k]))
        print(f"figure: {s['figure']}")
        return 0
    s = reproduce_panel(args.example, args.strategy, out, seed=args.seed, t_end=args.t_end)
    print(_line(f"Example {args.example}, {args.strategy}", s))
    print(f"figure: {s['figure']}")
    stem = Path(s["figure"]).stem
    print(f"trace:  {out / stem}.npz, summary: {out / stem}.json")
    return 0


def bench_table(res: dict[str, Any]) -> str:
    """The ratios of a bench result (every leaf named ``ratio*``), one line each; a ratio with
    siblings ``<name>_min`` and ``<name>_max`` (the per-id PPO pairs) is one line, its value and
    ``[min, max]``."""
    rows: list[tuple[str, str]] = []

    def num(v: Any) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    def walk(d: Any, path: str) -> None:
        for k, v in d.items():
            at = f"{path}.{k}" if path else str(k)
            if isinstance(v, dict):
                walk(v, at)
            elif not (k.startswith("ratio") and num(v)):
                continue
            elif k.endswith(("_min", "_max")) and num(d.get(k[:-4])):
                continue  # shown with its ratio
            elif num(d.get(f"{k}_min")) and num(d.get(f"{k}_max")):
                rows.append((at, f"{v:.3f} [{d[f'{k}_min']:.3f}, {d[f'{k}_max']:.3f}]"))
            else:
                rows.append((at, f"{v:.3f}"))

    if isinstance(res, dict):
        walk(res, "")
    head = "measure (ratio to CartPole-v1, same process)"
    w = max([len(head), *(len(p) for p, _ in rows)])
    lines = [f"{head:<{w}}  value [min, max of pairs]", "-" * (w + 28)]
    lines += [f"{p:<{w}}  {v}" for p, v in rows]
    return "\n".join(lines)


def _positive_int(s: str) -> int:
    try:
        n = int(s)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {s!r}")
    return n


def cmd_bench(args: argparse.Namespace) -> int:
    from ._io import atomic_write_text
    from .bench import run_core_bench

    if args.envs and args.ids:
        from .bench_envs import select_ids

        select_ids(args.ids)  # a pattern matching no id fails before the timings

    res = run_core_bench(seconds=args.seconds)
    if args.envs:
        from .bench_envs import run_env_bench

        res = {"core": res, "envs": run_env_bench(args.seconds, ppo_timesteps=args.ppo_timesteps,
                                                  ppo_pairs=args.ppo_pairs, ids=args.ids)}
    out = Path(args.out)
    atomic_write_text(out, json.dumps(res, indent=2))
    print(bench_table(res))
    print(f"raw numbers in {out}")
    return 0


def add_scenario_args(p: argparse.ArgumentParser, t_end: float | None = 30.0) -> None:
    """The scenario flags of ``simulate`` (also taken by ``attack`` and ``falsify``)."""
    from . import strategies
    from .scenarios import DOS_KINDS, SWITCHING_KINDS

    p.add_argument("--system", default="A", help="preset A|B|C or a .json/.toml file")
    p.add_argument("--strategy", default="S1", choices=strategies.names())
    _add_design_args(p)
    p.add_argument("--t-end", dest="t_end", type=float, default=t_end)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--E0", type=float, default=None, help="initial range (default ||x0||)")
    p.add_argument("--switching", choices=SWITCHING_KINDS, default=None,
                   help="default: corollary (on the sampling grid) for S1-cor and S4-*, "
                        "random otherwise")
    p.add_argument("--dos", choices=DOS_KINDS, default="random")
    p.add_argument("--dos-period", type=float, default=None)
    p.add_argument("--dos-duration", type=float, default=None)
    p.add_argument("--no-paper-defaults", dest="paper_defaults", action="store_false",
                   help="do not fill unset parameters from the paper's settings")
    p.add_argument("--option", action="append", metavar="KEY=VALUE",
                   help="strategy option (interpretation choice), e.g. gamma1_factor=proof")


def _add_simulate(sub: Any) -> None:
    p = sub.add_parser("simulate")
    add_scenario_args(p)
    p.add_argument("--summary", action="store_true", help="print one JSON object")
    p.add_argument("--out", help="write the trace to FILE.npz")
    p.add_argument("--plot", help="draw the paper-style panels to FILE.png")
    g = p.add_argument_group("robustness (beyond the paper; swq_gym.robustness, seeded by "
                             "--seed; the summary records the ones on)")
    g.add_argument("--mismatch", type=float, default=0.0, metavar="DELTA",
                   help="relative perturbation of the plant's A_i, B_i the strategies do not "
                        "know (default 0: off)")
    g.add_argument("--disturbance", type=float, default=0.0, metavar="W",
                   help="state jump w*xi_k, xi_k uniform in [-1,1]^n, after each period")
    g.add_argument("--noise", type=float, default=0.0, metavar="V",
                   help="measurement noise v*eta_k, eta_k uniform in [-1,1]^n, on what the "
                        "encoder reads")
    g.add_argument("--range-floor", dest="range_floor", type=float, default=0.0,
                   metavar="EMIN", help="no quantizer range (encoder or decoder) below EMIN")
    p.set_defaults(func=cmd_simulate)


def _add_reproduce(sub: Any) -> None:
    from . import strategies, systems
    from .analysis.cli import add_report_arguments

    p = sub.add_parser("reproduce")
    p.add_argument("--example", default="A", choices=systems.names())
    p.add_argument("--strategy", default="S1", choices=strategies.names())
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--t-end", dest="t_end", type=float, default=None)
    p.add_argument("--out", default="results")
    p.add_argument("--all", action="store_true", help="every figure of the paper, into --out")
    add_report_arguments(p)
    p.set_defaults(func=cmd_reproduce)


def _add_bench(sub: Any) -> None:
    p = sub.add_parser("bench")
    p.add_argument("--seconds", type=float, default=3.0, help="time budget per measurement")
    p.add_argument("--out", default="results/bench.json")
    p.add_argument("--envs", action="store_true",
                   help="also time the envs: gym.make step, vector env, SB3 PPO fps")
    p.add_argument("--ppo-pairs", type=_positive_int, default=3,
                   help="with --envs: alternating (CartPole-v1, id) PPO runs per id; the table "
                        "shows the median pair ratio and its [min, max]")
    p.add_argument("--ppo-timesteps", type=_positive_int, default=4096,
                   help="with --envs: timesteps of each PPO run")
    p.add_argument("--ids", default=None,
                   help="with --envs: time only the ids matching this comma list of env ids "
                        "or globs (e.g. 'SwqDoS-Strategy*' for the attacker ids)")
    p.set_defaults(func=cmd_bench)


#: Every sub-command: its line in ``swq-gym --help`` and the function that adds its parser
#: (``module:function``, given the sub-parsers object; one function may add several). The help
#: line is given here only, so ``swq-gym --help`` lists the commands without importing them.
COMMANDS: dict[str, tuple[str, str]] = {
    "simulate": ("run one closed loop", "swq_gym.cli:_add_simulate"),
    "reproduce": ("draw the paper's panels with its settings", "swq_gym.cli:_add_reproduce"),
    "check": ("evaluate the theorem conditions of a strategy for a design",
              "swq_gym.analysis.cli:add_check_parser"),
    "design": ("find settings (and decay constants) the strategy's theorem certifies",
               "swq_gym.analysis.cli:add_design_parser"),
    "attack": ("the worst-case DoS over a short horizon (exact search)",
               "swq_gym.adversary.cli:add_adversary_commands"),
    "falsify": ("search for a run that breaks a theorem inside its premises",
                "swq_gym.adversary.cli:add_adversary_commands"),
    "train": ("train an attacker or defender (or a duel) with SB3",
              "swq_gym.experiments.cli:add_subcommands"),
    "evaluate": ("evaluate an attacker against a strategy",
                 "swq_gym.experiments.cli:add_subcommands"),
    "sweep": ("measured stability over a (tau_D, T) or (N, tau_d) grid",
              "swq_gym.experiments.cli:add_subcommands"),
    "robustness": ("the robustness report: model mismatch, noise, disturbance, range floor "
                   "(beyond the paper)", "swq_gym.experiments.robustness:add_robustness_parser"),
    "bench": ("time the closed loop against Gymnasium's CartPole", "swq_gym.cli:_add_bench"),
}


class _Commands:
    """The sub-parsers object the command modules add their parsers to: each gets its help
    line from :data:`COMMANDS`; only the commands asked for are kept (the others' parsers are
    built and dropped, so the caller can leave them as stubs)."""

    def __init__(self, sub: Any, wanted: set[str]) -> None:
        self.sub, self.wanted = sub, wanted

    def add_parser(self, name: str, **kwargs: Any) -> argparse.ArgumentParser:
        if name not in COMMANDS:
            raise AssertionError(f"sub-command {name!r} is not in swq_gym.cli.COMMANDS")
        if name not in self.wanted:
            return argparse.ArgumentParser(prog=name, add_help=False)
        p: argparse.ArgumentParser = self.sub.add_parser(name, help=COMMANDS[name][0], **kwargs)
        return p


def build_parser(commands: Any = None) -> argparse.ArgumentParser:
    """The ``swq-gym`` parser with the full parsers of ``commands`` (default: every command);
    the others are stubs that only list them (:data:`COMMANDS`)."""
    import importlib

    wanted = set(COMMANDS if commands is None else commands)
    ap = argparse.ArgumentParser(prog="swq-gym", description=__doc__)
    sub = ap.add_subparsers(dest="cmd", required=True)
    done: set[str] = set()
    for name, (help_line, where) in COMMANDS.items():
        if name in wanted and where not in done:
            module, func = where.split(":")
            getattr(importlib.import_module(module), func)(_Commands(sub, wanted))
            done.add(where)
        if name not in sub.choices:
            sub.add_parser(name, help=help_line, add_help=False)  # a stub: never parsed
    for parser in (ap, *(sub.choices[c] for c in wanted if c in sub.choices)):
        add_plugin_arg(parser)  # --plugin before or after the subcommand
    return ap


def _command_of(argv: list[str]) -> str | None:
    """The sub-command named in ``argv`` (its first word that is one), if any."""
    return next((a for a in argv if a in COMMANDS), None)


def _did_you_mean(parser: argparse.ArgumentParser, words: list[str]) -> str:
    """`` (did you mean --system?)`` for the unknown flags among ``words`` close to one of
    ``parser``'s flags (difflib), else ""."""
    import difflib

    flags = [o for o in parser._option_string_actions if o.startswith("--")]
    hints = []
    for w in words:
        if w.startswith("--"):
            best = difflib.get_close_matches(w.split("=", 1)[0], flags, n=1, cutoff=0.6)
            if best:
                hints.append(f"{w.split('=', 1)[0]}: did you mean {best[0]}?")
    return f" ({'; '.join(hints)})" if hints else ""


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Parse ``swq-gym``'s arguments, building only the named command's parser; an unknown
    flag is an error that suggests the closest one (``--sytem``: did you mean ``--system``?),
    an unknown command too."""
    import difflib

    argv = sys.argv[1:] if argv is None else list(argv)
    cmd = _command_of(argv)
    ap = build_parser([cmd] if cmd else [])
    if cmd is None:
        words = [a for a in argv if not a.startswith("-")]
        if words and not any(a in ("-h", "--help") for a in argv):
            best = difflib.get_close_matches(words[0], list(COMMANDS), n=1, cutoff=0.6)
            if best:
                ap.error(f"unknown command {words[0]!r} (did you mean {best[0]}?)")
        return ap.parse_args(argv)
    args, extra = ap.parse_known_args(argv)
    if extra:
        sub = next(a for a in ap._actions
                   if isinstance(a, argparse._SubParsersAction)).choices[cmd]
        sub.error(f"unrecognized arguments: {' '.join(extra)}{_did_you_mean(sub, extra)}")
    return args


def add_plugin_arg(p: argparse.ArgumentParser) -> None:
    """``--plugin MODULE_OR_FILE`` (repeatable): a strategy plug-in to load (docs/plugins.md);
    :func:`main` loads them before it builds the parser, so ``--strategy`` accepts theirs."""
    p.add_argument("--plugin", action="append", metavar="MODULE_OR_FILE",
                   help="load a strategy plug-in (a module or a .py file) first; repeatable")


def plugin_refs(argv: list[str]) -> list[str]:
    """The ``--plugin`` values of ``argv``, wherever they stand (``--plugin X``,
    ``--plugin=X``); a ``--plugin`` without a value is left to the parser's error."""
    out = []
    for i, a in enumerate(argv):
        if a == "--":
            break
        if a == "--plugin" and i + 1 < len(argv):
            out.append(argv[i + 1])
        elif a.startswith("--plugin="):
            out.append(a.split("=", 1)[1])
    return out


def main(argv: list[str] | None = None) -> int:
    """The ``swq-gym`` entry point: bad input exits with status 2 and a message naming the
    culprit; no traceback reaches the user unless ``SWQ_GYM_DEBUG=1`` (an unexpected error
    exits with status 1 and says so). It limits the BLAS/OpenMP threads
    (:mod:`swq_gym._blas`; ``SWQ_GYM_BLAS_THREADS`` overrides)."""
    import os

    argv = sys.argv[1:] if argv is None else list(argv)
    refs = plugin_refs(argv)
    try:
        if refs:  # before the parser is built, so --strategy accepts the plug-ins' names
            from .strategies import plugins

            plugins.load_exported(refs, "--plugin")
        args = parse_args(argv)  # a command's parser may load the registry (and plug-ins)
    except SwqError as exc:
        print(f"swq-gym: error: {exc}", file=sys.stderr)
        return 2
    try:
        from ._blas import limit_blas_threads

        limit_blas_threads()  # after the command's imports: its libraries are loaded
        return int(args.func(args))
    except SwqError as exc:
        print(f"swq-gym: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("swq-gym: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `swq-gym ... | head`: the reader left; exit quietly, as cat does
        # Python's recipe (docs: signal, "Note on SIGPIPE"): point stdout at devnull so the
        # interpreter's final flush does not raise again
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except Exception as exc:  # noqa: BLE001 - the last line of defence of the CLI
        if os.environ.get("SWQ_GYM_DEBUG"):
            raise
        print(f"swq-gym: internal error ({type(exc).__name__}: {exc}); this is a bug in "
              "swq-gym, please report it (SWQ_GYM_DEBUG=1 shows the traceback)",
              file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
