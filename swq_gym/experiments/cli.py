"""``swq-gym train | evaluate | sweep``: register with :func:`add_subcommands(subparsers)`."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from ..engines import ENGINES


def _kv(items: list[str] | None) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items or []:
        if "=" not in item:
            raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        try:
            out[k.strip()] = json.loads(v)
        except json.JSONDecodeError:
            out[k.strip()] = v
    return out


def _progress(args: argparse.Namespace) -> bool | None:
    """``--no-progress``: no bars; otherwise bars only on a terminal (None)."""
    return False if args.no_progress else None


def cmd_train(args: argparse.Namespace) -> int:
    from .train import duel, train

    if args.side == "duel":
        res = duel(args.strategy, rounds=args.rounds, timesteps=args.timesteps or 2048,
                   seed=args.seed, run_dir=args.resume or args.run_dir,
                   eval_episodes=args.eval_episodes, env_kwargs=_kv(args.env),
                   progress=_progress(args), baseline=args.baseline, algo=args.algo,
                   n_envs=args.n_envs, checkpoint_every=args.checkpoint_every,
                   resume=args.resume is not None, effort=args.effort)
        print(json.dumps(res["log"], indent=2))
        return 0
    res = train(args.side, args.strategy, args.algo, args.timesteps, args.seed, args.n_envs,
                run_dir=args.run_dir, resume=args.resume, env_kwargs=_kv(args.env),
                checkpoint_every=args.checkpoint_every, eval_episodes=args.eval_episodes,
                progress=_progress(args))
    print(json.dumps({k: v for k, v in res.items() if k != "eval"}, indent=2))
    print(f"run directory: {res['run_dir']}")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from .evaluate import evaluate, write_eval

    env_kwargs = _kv(args.env)
    if args.side == "defender":
        if args.attacker is not None:
            from ..errors import OptionError

            raise OptionError("--side defender evaluates --defender against --opponent; "
                              "--attacker names the policy of the attacker side")
        defenders = args.defender or ["fixed-dwell"]
        if len(defenders) > 1:
            return _cmd_compare_defenders(args, defenders, env_kwargs)
        policy = defenders[0]
        if args.opponent is not None:
            env_kwargs["attacker"] = args.opponent
    else:
        if args.defender is not None or args.opponent is not None:
            from ..errors import OptionError

            raise OptionError("--defender and --opponent go with --side defender")
        attackers = args.attacker or ["periodic"]
        if len(attackers) > 1 or args.vs_search:
            args.attacker = attackers
            return _cmd_compare(args)
        policy = attackers[0]
    res = evaluate(args.strategy, policy, episodes=args.episodes, seed=args.seed,
                   env_kwargs=env_kwargs, stable_fraction=args.stable_fraction,
                   progress=_progress(args), keep_norms=True, side=args.side)
    name = Path(str(policy)).name.replace(".zip", "")
    out = Path(args.out or f"results/eval_{res['strategy']}_{name}_s{args.seed}")
    paths = write_eval(res, out)
    keys: tuple[str, ...] = ("stabilised_fraction", "stabilised_share", "damage_median",
                             "damage_mean", "final_norm",
                             "peak_norm",
            "convergence_rate",
            "saturations", "desyncs", "packets_lost", "bits_sent", "budget_ok_fraction")
    if args.side == "defender":  # who played whom, and the defender's own metrics first
        keys = ("defender", "opponent", "return_mean", "lag_fraction", "switches", *keys)
    print(json.dumps({k: res[k] for k in keys}, indent=2))
    print(f"written: {paths['json']}, {paths['plot']}")
    return 0


def _cmd_compare_defenders(args: argparse.Namespace, defenders: list[str],
                           env_kwargs: dict[str, Any]) -> int:
    """``evaluate --side defender --defender A B ...``: side by side against one opponent."""
    from .._io import atomic_write_text
    from ._common import strategy_name, write_json
    from .compare import compare_defenders, defender_table

    opponent = args.opponent or str(env_kwargs.pop("attacker", "random"))
    res = compare_defenders(args.strategy, list(defenders), opponent, episodes=args.episodes,
                            seed=args.seed, env_kwargs=env_kwargs, progress=_progress(args))
    out = Path(args.out or f"results/defenders_{strategy_name(args.strategy)}_{opponent}"
                           f"_s{args.seed}")
    write_json(out / "defenders.json", res)
    md = defender_table(res)
    claims = [f"- {c['better']} > {c['worse']} (return)" for c in res["claims"]] or \
        ["- none: every pair of return intervals overlaps"]
    atomic_write_text(out / "defenders.md", f"# {res['strategy']}: defenders against "
                      f"{opponent}\n\n" + md + "\n\n" + "\n".join(claims) + "\n")
    print(md)
    print("\n".join(claims))
    print(f"written: {out / 'defenders.json'}, {out / 'defenders.md'}")
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    """``evaluate --attacker A B ... [--vs-search]``: every attacker, the attack-free baseline
    and the search attacker on the same seeds, with intervals (experiments.compare)."""
    from ._common import strategy_name, write_json
    from .compare import compare_attackers, table

    if args.side != "attacker":
        from ..errors import OptionError

        raise OptionError("--vs-search and several --attacker values compare attackers "
                          "(--side attacker)")
    res = compare_attackers(args.strategy, list(args.attacker), episodes=args.episodes,
                            seed=args.seed, env_kwargs=_kv(args.env),
                            progress=_progress(args))
    out = Path(args.out or f"results/compare_{strategy_name(args.strategy)}_s{args.seed}")
    out.mkdir(parents=True, exist_ok=True)
    body = {k: v for k, v in res.items() if k != "evaluations"}
    write_json(out / "compare.json", body)
    md = table(res)
    claims = [f"- {c['stronger']} > {c['weaker']}" for c in res["claims"]] or \
        ["- none: no pair of intervals separates (overlapping, or not enough episodes)"]
    if res.get("strongest"):
        claims.append(f"- strongest attacker (search and none aside): "
                      f"{res['strongest']['text']}")
    from .._io import atomic_write_text

    atomic_write_text(out / "compare.md",
        f"# {res['strategy']}: attackers on seeds {res['seeds'][0]}..{res['seeds'][1]}\n\n"
        + f"The yardstick `search`: {res.get('yardstick') or 'the search attacker'}.\n\n"
        + md + "\n\nClaims (95% intervals of the mean damage separate):\n\n"
        + "\n".join(claims) + "\n")
    print(md)
    print("\n".join(claims))
    print(f"written: {out / 'compare.json'}, {out / 'compare.md'}")
    return 0


def constants_file(value: str) -> str:
    """``--constants`` of ``sweep``: an existing ``.json`` constants file."""
    if not value.endswith(".json") or not Path(value).is_file():
        raise argparse.ArgumentTypeError(f"expected an existing .json constants file (swq-gym "
                                         f"design --out DIR writes DIR/constants.json), got "
                                         f"{value!r}")
    return value


def cmd_sweep(args: argparse.Namespace) -> int:
    from .sweep import sweep

    base = {k: v for k, v in (("N", args.N), ("tau_d", args.tau_d), ("tau_D", args.tau_D),
                              ("T", args.T), ("n_min", args.n_min), ("n_max", args.n_max),
                              ("t_end", args.t_end), ("constants", args.constants))
            if v is not None} or None
    res = sweep(args.grid, args.strategies, args.attackers, seeds=args.seeds, size=args.size,
                system=args.system, base=base,
                workers=args.workers, backend=args.backend, address=args.address,
                out=args.resume or args.out, progress=_progress(args),
                resume=args.resume is not None, engine=args.engine)
    print(json.dumps(res["summary"], indent=2))
    print(f"{res['runs']} runs, {res['periods']} periods in {res['seconds']:.1f} s "
          f"({res['periods_per_second']:.0f} periods/s); written to {args.out}")
    return 0


def add_subcommands(sub: Any) -> None:
    """Register ``train``, ``evaluate`` and ``sweep`` on an argparse sub-parsers object."""
    p = sub.add_parser("train")
    p.add_argument("side", choices=["attacker", "defender", "duel"])
    p.add_argument("--strategy", default="S1")
    p.add_argument("--algo", default="maskable-ppo", choices=["ppo", "maskable-ppo", "dqn"])
    p.add_argument("--timesteps", type=int, default=None,
                   help="total training steps (default 10000; with --resume: the run's own "
                        "total)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n-envs", dest="n_envs", type=int, default=4)
    p.add_argument("--run-dir", dest="run_dir", default=None)
    p.add_argument("--resume", default=None, metavar="RUN_DIR",
                   help="continue the run in RUN_DIR from its latest checkpoint or model")
    p.add_argument("--checkpoint-every", dest="checkpoint_every", type=int, default=2048)
    p.add_argument("--eval-episodes", dest="eval_episodes", type=int, default=5)
    p.add_argument("--rounds", type=int, default=2, help="duel: attacker/defender rounds")
    p.add_argument("--baseline", default="max-duration-first",
                   help="duel: the first attacker A_0 (a scripted name or search)")
    p.add_argument("--effort", default="default",
                   help="duel: the yardstick's effort against each round's defender "
                        "(quick|default|high)")
    p.add_argument("--env", action="append", metavar="KEY=VALUE",
                   help="env keyword (JSON value), e.g. --env obs=\"channel\"")
    p.add_argument("--no-progress", dest="no_progress", action="store_true")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("evaluate")
    p.add_argument("--strategy", default="S1")
    p.add_argument("--attacker", nargs="+", default=None,
                   help="none|periodic|random|switch-aware|max-duration-first|search or a "
                        "RUN_DIR / model .zip (SB3 zips contain pickles: only the path named is "
                        "loaded); several: compare them (with the baseline and the search "
                        "attacker) on the same seeds")
    p.add_argument("--vs-search", dest="vs_search", action="store_true",
                   help="also run the attack-free baseline and the search attacker on the same "
                        "seeds; report each attacker's fraction of the search attacker's "
                        "damage with 95%% bootstrap intervals")
    p.add_argument("--side", default="attacker", choices=["attacker", "defender"])
    p.add_argument("--defender", nargs="+", default=None,
                   help="with --side defender: fixed-dwell (default)|corollary1|never|"
                        "hold-while-jammed|attack-aware or a RUN_DIR / model .zip; several: "
                        "side by side on the same seeds, with intervals")
    p.add_argument("--opponent", default=None,
                   help="with --side defender: the defender env's attacker (none|greedy|"
                        "periodic|random|switch-aware|max-duration-first|search or a model "
                        ".zip; default: the env's, random)")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--stable-fraction", dest="stable_fraction", type=float, default=0.1,
                   help="stabilised: ||x(t_K)|| <= this * ||x0||, no saturation")
    p.add_argument("--env", action="append", metavar="KEY=VALUE")
    p.add_argument("--out", default=None)
    p.add_argument("--no-progress", dest="no_progress", action="store_true")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("sweep")
    p.add_argument("--grid", default="tauD-T", choices=["tauD-T", "N-taud"])
    p.add_argument("--strategies", nargs="+", default=["S1", "S3"])
    p.add_argument("--attackers", nargs="+", default=["periodic", "random"],
                   help="none|periodic|random|switch-aware|max-duration-first|search")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--size", type=int, default=5)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--backend", default="local", choices=["local", "ray"])
    p.add_argument("--engine", default="auto", choices=list(ENGINES),
                   help="the engine the runs step (auto: batched, bit for bit the reference)")
    p.add_argument("--address", default=None, help="Ray cluster address")
    p.add_argument("--out", default="results/sweep")
    p.add_argument("--resume", default=None, metavar="DIR",
                   help="finish the sweep in DIR: its finished chunks are kept, the rest run "
                        "(the grid, strategies, attackers, seeds and size are DIR's own)")
    p.add_argument("--system", default=None, metavar="A|B|C|FILE",
                   help="a preset (its paper setting, overridden by the flags below) or a "
                        "custom system (.json/.toml) instead of each strategy's example; a "
                        "custom one needs --N, --tau-d, --t-end and the budget the grid does "
                        "not set")
    for flag, typ in (("--N", int), ("--tau-d", float), ("--tau-D", float), ("--T", float),
                      ("--n-min", int), ("--n-max", int), ("--t-end", float)):
        p.add_argument(flag, dest=flag[2:].replace("-", "_"), type=typ, default=None,
                       help="the setting's value (default: the paper's, for a preset)")
    p.add_argument("--constants", default=None, metavar="FILE.json", type=constants_file,
                   help="decay constants of `swq-gym design --out` for the strategies whose "
                        "laws read them (S2-S4); the certified region uses the same file")
    p.add_argument("--no-progress", dest="no_progress", action="store_true")
    p.set_defaults(func=cmd_sweep)
