"""The defender task of issue 17 on Strategy 1, Example A: which attacker is strongest against
each scripted defender, and a trained defender against every scripted one on held-out seeds.

    python scripts/defender_study.py             # evaluate the stored model, write docs/defender.md
    python scripts/defender_study.py --train     # train the model first (MaskablePPO)
    python scripts/defender_study.py --quick --out /tmp/d   # a smoke run (small, not the doc)

The stored model is ``docs/defender/S1_max-duration-first/model.zip`` (with its run's
``config.json``). **SB3 zip files contain pickles: loading one runs code from it; load only
files you trust.** Every number of the doc comes from this script: the tables, with 95 % BCa
bootstrap intervals over episodes (:mod:`swq_gym.experiments.stats`), and the claims, made only
where an interval excludes the other (unpaired) or a paired (same seed) difference excludes 0.
Seeds: training uses the SB3 vector env's seeds ``seed .. seed + n_envs - 1`` (then its own
streams); the strength table uses seeds from ``STRENGTH_SEED``, the main table seeds from
``TEST_SEED`` (held out: never seen in training or when choosing the training settings).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import swq_gym  # noqa: F401
from swq_gym._io import atomic_write_text
from swq_gym.experiments._common import agents_module, write_json
from swq_gym.experiments.compare import compare_defenders, defender_table
from swq_gym.experiments.evaluate import evaluate, make_policy
from swq_gym.experiments.stats import fmt_ci, mean_ci, point, separated

ROOT = Path(__file__).resolve().parents[1]
MODEL_DIR = ROOT / "docs" / "defender" / "S1_max-duration-first"
STRATEGY = "S1"
OPPONENT = "max-duration-first"
SCRIPTED = ["never", "corollary1", "hold-while-jammed", "attack-aware", "fixed-dwell"]
#: the strength table's columns: the defender env's attackers ("receding": its ``attacker="search"``,
#: the online receding search) and "search", the yardstick against a frozen defender
#: (swq_gym.experiments.best_response), per seed
ATTACKERS = ["none", "periodic", "random", "switch-aware", "max-duration-first", "receding",
             "search"]
#: the yardstick's effort in the strength table
YARDSTICK_EFFORT = "default"
STRENGTH_SEED = 3_000
TEST_SEED = 1_000_000
TRAIN_SEED = 4
TIMESTEPS = 30_000
#: PPO settings of the stored model (8 envs; steps are decisions, see :func:`train_model`).
#: gamma = 1: the episode return, undiscounted, is what the tables compare.
HYPER = {"gamma": 1.0, "gae_lambda": 0.95, "n_steps": 64, "batch_size": 128, "n_epochs": 10,
         "learning_rate": 1e-3, "ent_coef": 0.01}
#: The env as swq-gym 0.1 had it: the reward under which "switch as soon as allowed" won.
OLD_REWARD = {"reward": "quadratic", "state_weight": 1.0, "saturation_penalty": 0.0}


def log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


# ------------------------------------------------------------------------------ the read-off rule
def read_off_rule() -> Any:
    """The two-feature rule read off the trained defender's play (the doc's first behaviour
    table): when a switch is allowed, hold it if it is to mode 1 and the last packet was lost,
    switch otherwise. Not a baseline: it was written after training, from the trained policy,
    to see how much of what PPO learned this rule explains."""
    base = agents_module().base.ScriptedPolicy

    class ReadOffRule(base):  # type: ignore[misc, valid-type]
        side = "defender"
        name = "read-off rule"

        def bind(self, env: Any) -> Any:
            super().bind(env)
            self._ack, self._dem = self.index("ack_t-1"), self.index("demanded_mode1")
            return self

        def act_row(self, obs: np.ndarray, mask: np.ndarray, st: dict[str, Any]) -> int:
            hold = float(obs[self._dem]) > 0.5 and float(obs[self._ack]) < 0.5
            return int(bool(mask[1]) and not hold)

    return ReadOffRule()


# ------------------------------------------------------------------------------ training
def train_model(out: Path, timesteps: int, seed: int, env_kwargs: dict[str, Any],
                n_envs: int = 8, subproc: bool = True, progress: bool = True) -> Path:
    """Train PPO on the defender env seen at its decisions (:class:`DecisionPoints`: one step
    per instant where a switch is allowed, the periods between summed), against
    ``OPPONENT``; write ``out/model.zip`` and ``out/config.json`` (the run config that
    ``swq-gym evaluate`` reads). ``timesteps`` counts decisions. ``subproc`` steps each
    env in its own process (SB3's ``SubprocVecEnv``); the trajectory does not depend on it."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    from swq_gym.envs import DecisionPoints

    torch.set_num_threads(1)
    set_random_seed(seed)
    kw = {"attacker": OPPONENT, **env_kwargs}

    def make() -> Any:
        import swq_gym as _registers  # noqa: F401  (the ids, in a worker process)

        return DecisionPoints(gym.make("SwqDoSDefender-Strategy1-v0", **kw))

    if subproc:
        inner: Any = SubprocVecEnv([make] * n_envs)
    else:
        inner = DummyVecEnv([make] * n_envs)
    venv = VecMonitor(inner)
    venv.seed(100 * seed)  # row i starts from seed 100 seed + i
    model = PPO("MlpPolicy", venv, seed=seed, device="cpu", verbose=0,
                tensorboard_log=str(out / "tensorboard"), **HYPER)  # learning curves
    t0 = time.perf_counter()
    model.learn(timesteps, progress_bar=progress)
    seconds = time.perf_counter() - t0
    out.mkdir(parents=True, exist_ok=True)
    model.save(str(out / "model.zip"))
    write_json(out / "config.json", {
        "side": "defender", "strategy": STRATEGY, "env_id": "SwqDoSDefender-Strategy1-v0",
        "algo": "ppo", "algo_class": "PPO", "timesteps": timesteps, "timesteps_count":
        "decisions (DecisionPoints wrapper)", "seed": seed, "n_envs": n_envs,
        "env_kwargs": kw, "hyperparameters": HYPER, "policy": "MlpPolicy",
        "wrapper": "swq_gym.envs.DecisionPoints", "train_seconds": seconds})
    venv.close()
    return out


# ------------------------------------------------------------------------------ tables
def yardstick_returns(defender: Any, episodes: int, seed: int) -> dict[str, Any]:
    """The yardstick against a frozen defender (the best response of
    :mod:`swq_gym.experiments.best_response`) on each seed: the defender's return, excess damage
    and lag against it, and what it played."""
    from swq_gym.experiments.best_response import best_response

    pol, _ = make_policy(defender, side="defender")
    rets, exc, lag, played, secs = [], [], [], [], []
    for e in range(episodes):
        br = best_response(STRATEGY, pol, seed + e, effort=YARDSTICK_EFFORT)
        b = br.best
        rets.append(b.defender_return)
        exc.append(b.excess_damage)
        lag.append(b.lag_s)
        played.append(b.attacker)
        secs.append(br.seconds)
    return {"return": mean_ci(rets), "per_episode": rets, "excess_damage": mean_ci(exc),
            "lag_s": mean_ci(lag), "played": played, "seconds": secs}


def returns(defender: Any, attacker: str, episodes: int, seed: int,
            env_kwargs: dict[str, Any] | None = None) -> dict[str, Any]:
    if attacker == "search" and not env_kwargs:
        return yardstick_returns(defender, episodes, seed)
    if attacker == "receding":
        attacker = "search"  # the defender env's own name of its online search
    ev = evaluate(STRATEGY, defender, episodes=episodes, seed=seed, side="defender",
                  env_kwargs={**(env_kwargs or {}), "attacker": attacker})
    eps = ev["per_episode"]
    return {"return": ev["return_mean"], "per_episode": [e["return"] for e in eps],
            "excess_damage": mean_ci([e.get("excess_damage", np.nan) for e in eps]),
            "lag_s": mean_ci([e["lag_fraction"] * e["steps"] * ev["tau_s"] for e in eps])}


def strength(defenders: dict[str, Any], episodes: int, attackers: list[str]) -> dict[str, Any]:
    """Return of each defender against each attacker on the same seeds; the strongest attacker
    against a defender is the one with the lowest mean return."""
    table: dict[str, dict[str, Any]] = {}
    for name, d in defenders.items():
        table[name] = {}
        for att in attackers:
            log(f"strength: {name} vs {att}")
            table[name][att] = returns(d, att, episodes, STRENGTH_SEED)
    strongest = {n: min(row, key=lambda a: row[a]["return"]["mean"]) for n, row in table.items()}
    best_reply = {a: max(SCRIPTED, key=lambda n: table[n][a]["return"]["mean"])
                  for a in attackers if all(n in table for n in SCRIPTED)}
    return {"episodes": episodes, "seeds": [STRENGTH_SEED, STRENGTH_SEED + episodes - 1],
            "table": table, "strongest": strongest, "best_scripted_reply": best_reply}


def strength_table(st: dict[str, Any], attackers: list[str]) -> str:
    L = ["| defender | " + " | ".join(attackers) + " |", "|---" * (len(attackers) + 1) + "|"]
    for name, row in st["table"].items():
        cells = []
        for a in attackers:
            c = fmt_ci(row[a]["return"], digits=2)
            cells.append(f"**{c}**" if a == st["strongest"][name] else c)
        L.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(L)


def search_timing(episodes: int) -> dict[str, Any]:
    """When the search attacker jams (against corollary1): its last jammed period and the first
    instant a switch is allowed (t = tau_d, the dwell from t = 0)."""
    ag = agents_module()
    env = gym.make("SwqDoSDefender-Strategy1-v0", attacker="search")
    pol = ag.make_defender("corollary1").bind(env)
    last, first_switch = [], []
    for e in range(episodes):
        obs, _ = env.reset(seed=STRENGTH_SEED + e)
        pol.reset(e)
        jam_k, sw_k, k = -1, -1, 0
        while True:
            a, _ = pol.predict(obs, action_masks=env.unwrapped.action_masks())
            obs, _, term, trunc, info = env.step(int(a))
            if info["jammed"]:
                jam_k = k
            if info["switched"] and sw_k < 0:
                sw_k = k
            k += 1
            if term or trunc:
                break
        last.append(jam_k)
        first_switch.append(sw_k)
    tau_s = env.unwrapped.cfg.tau_s
    return {"last_jam_period": last, "first_switch_period": first_switch, "tau_s": tau_s,
            "tau_d": env.unwrapped.cfg.tau_d}


def behaviour(defender: Any, episodes: int, seed: int) -> dict[str, Any]:
    """How a defender plays against ``OPPONENT``: at instants where a switch is allowed, how
    often it switches, by the demanded mode and the last ACK (its decision rule, read off its
    behaviour); and per switch, by the mode switched to, whether that instant's packet was
    lost and the excess damage of the 60 periods that follow (the asynchrony it opened, and
    any jams after it)."""
    env = gym.make("SwqDoSDefender-Strategy1-v0", attacker=OPPONENT)
    pol, _ = make_policy(defender, "defender")
    pol.bind(env)
    u = env.unwrapped
    names = u.feature_names
    i_ack, i_dem = names.index("ack_t-1"), names.index("demanded_mode1")
    w = float(u.opts.state_weight)
    rates: dict[str, list[int]] = {}
    after: dict[str, list[float]] = {}
    lost: dict[str, int] = {}
    for e in range(episodes):
        obs, _ = env.reset(seed=seed + e)
        pol.reset(seed + e)
        excess: list[float] = []
        switches: list[tuple[int, str]] = []
        while True:
            m = u.action_masks()
            a, _ = pol.predict(obs, action_masks=m, deterministic=True)
            a = int(np.asarray(a).reshape(-1)[0])
            to = f"to mode {1 if obs[i_dem] > 0.5 else 2}"
            if m[1]:
                key = f"{to}, last packet " + ("acknowledged" if obs[i_ack] > 0.5 else "lost")
                c = rates.setdefault(key, [0, 0])
                c[0] += 1
                c[1] += a
            obs, _, term, trunc, info = env.step(a)
            excess.append(-info["reward_terms"]["state"] / w)
            if info["switched"]:
                switches.append((len(excess) - 1, to))
                lost[to] = lost.get(to, 0) + bool(info["jammed"])
            if term or trunc:
                break
        for k, to in switches:
            after.setdefault(to, []).append(float(np.sum(excess[k:k + 60])))
    return {"rates": dict(sorted(rates.items())),
            "switches": {to: {"n": len(v), "lost": lost.get(to, 0), "excess_next_60": mean_ci(v)}
                         for to, v in sorted(after.items())}}


def jam_cycle() -> dict[str, Any]:
    """The jam pattern of ``OPPONENT`` (it does not depend on the defender): its period in
    steady state and the runs of one period."""
    env = gym.make("SwqDoSDefender-Strategy1-v0", attacker=OPPONENT)
    env.reset(seed=0)
    mask = []
    while True:
        *_, term, trunc, info = env.step(0)
        mask.append(bool(info["jammed"]))
        if term or trunc:
            break
    m = np.array(mask)
    start = len(m) // 5
    period = next((p for p in range(1, len(m) // 3)
                   if np.array_equal(m[start:len(m) - p], m[start + p:])), 0)
    runs: list[str] = []
    if period:
        cyc = m[start:start + period]
        if cyc.any() and not cyc.all():  # begin with the longest jammed run
            starts = np.flatnonzero(cyc & ~np.roll(cyc, 1))
            length = [int(np.argmin(np.roll(cyc, -k))) for k in starts]
            cyc = np.roll(cyc, -int(starts[int(np.argmax(length))]))
        k = 0
        while k < period:
            j = k
            while j < period and cyc[j] == cyc[k]:
                j += 1
            runs.append(f"{j - k} {'jammed' if cyc[k] else 'free'}")
            k = j
    return {"period": period, "runs": runs, "jammed_share": float(m[start:].mean())}


# ------------------------------------------------------------------------------ the doc
def negate(d: dict[str, Any]) -> dict[str, Any]:
    """The mean and interval of ``-x`` from those of ``x``."""
    return {**d, "mean": -d["mean"], "low": -d["high"], "high": -d["low"]}


def claims(main: dict[str, Any], trained: str) -> list[str]:
    """One line per scripted defender: does the trained one beat it (paired, same seeds), and
    do the unpaired return intervals separate too?"""
    rows = main["rows"]
    out = []
    for n in SCRIPTED:
        d = negate(rows[n]["return_vs_first"])  # trained - n, per seed
        paired = separated(d, point(0.0))
        unpaired = separated(rows[trained]["return"], rows[n]["return"])
        verdict = {1: "beats", -1: "loses to", 0: "does not separate from"}[paired]
        out.append(f"- {trained} {verdict} **{n}**: paired return difference {trained} - {n} "
                   f"= {fmt_ci(d)}; the unpaired return intervals "
                   f"{'separate' if unpaired else 'overlap'}.")
    beaten = [n for n in SCRIPTED
              if separated(negate(rows[n]["return_vs_first"]), point(0.0)) == 1]
    out.append("")
    out.append(f"So the trained defender beats {len(beaten)} of the {len(SCRIPTED)} scripted "
               "defenders on paired intervals" + (f" (all but {', '.join(sorted(set(SCRIPTED) - set(beaten)))})"
                                                  if len(beaten) < len(SCRIPTED) else "") + ".")
    return out


def rule_claim(main: dict[str, Any], trained: str, rule: str) -> str:
    """The trained defender against the rule read off its own play (paired)."""
    d = negate(main["rows"][rule]["return_vs_first"])
    v = {1: "beats", -1: "loses to", 0: "does not separate from"}[
        separated(d, point(0.0))]
    return (f"Against the rule read off its play (last row; written after training, not a "
            f"baseline) the trained defender {v} it: paired difference {trained} - rule = "
            f"{fmt_ci(d)}.")


def behaviour_tables(res: dict[str, Any]) -> list[str]:
    beh = res["behaviour"]
    names = list(beh)
    keys = sorted({k for b in beh.values() for k in b["rates"]})
    L = ["| allowed to switch ... | " + " | ".join(names) + " |",
         "|---" * (len(names) + 1) + "|"]
    for k in keys:
        L.append(f"| {k} | " + " | ".join(
            f"{b['rates'][k][1]}/{b['rates'][k][0]}" if k in b["rates"] else "-"
            for b in beh.values()) + " |")
    L += ["", "| switches ... | " + " | ".join(names) + " |",
          "|---" * (len(names) + 1) + "|"]
    for to in sorted({t for b in beh.values() for t in b["switches"]}):
        cells = []
        for b in beh.values():
            c = b["switches"].get(to)
            cells.append("-" if c is None else
                         f"{c['n']} ({c['lost']} lost); {fmt_ci(c['excess_next_60'], digits=3)}")
        L.append(f"| {to} | " + " | ".join(cells) + " |")
    return L


def describe(res: dict[str, Any]) -> list[str]:
    """The trained defender's rule in words, read off the behaviour table (nothing here is
    written in advance: each sentence is chosen by the numbers it states)."""
    beh = res["behaviour"]
    tr = beh[res["trained_label"]]
    out = []
    parts = []
    for key, (n, sw) in tr["rates"].items():
        share = sw / n if n else float("nan")
        word = "always" if share == 1 else "never" if share == 0 else \
            "mostly" if share >= 0.9 else "rarely" if share <= 0.1 else "sometimes"
        parts.append(f"{word} switches {key.replace(', last packet', ' when the last packet was')}"
                     f" ({sw}/{n})")
    if parts:
        out.append("Read off the first table, the trained defender " + "; ".join(parts) + ".")
    cor = beh.get("corollary1", {}).get("switches", {})
    for to, c in sorted(tr["switches"].items()):
        ref = cor.get(to)
        if ref is None:
            continue
        sep = separated(c["excess_next_60"], ref["excess_next_60"])
        verdict = {1: "higher than", -1: "lower than", 0: "not separated from"}[sep]
        out.append(f"The mean excess damage in the 60 periods after a switch {to} is "
                   f"{fmt_ci(c['excess_next_60'], digits=3)} for the trained defender, "
                   f"{verdict} corollary1's {fmt_ci(ref['excess_next_60'], digits=3)}.")
    return [" ".join(out)] if out else []


def trivial_verdict(res: dict[str, Any]) -> str:
    """Is a trivial policy (never switch, switch as soon as allowed) the best scripted one
    against ``OPPONENT`` on the held-out seeds? Said only as far as the paired intervals go."""
    rows = res["main"]["rows"]
    best = max(SCRIPTED, key=lambda n: rows[n]["return"]["mean"])
    if best not in ("never", "corollary1"):
        return (f"On the held-out seeds the best scripted defender by mean return is `{best}`, "
                "not a trivial one.")
    return (f"On the held-out seeds the best scripted defender by mean return is the trivial "
            f"`{best}`.")


def yardstick_paragraph(res: dict[str, Any], att: list[str]) -> str:
    """What the yardstick column is, and how far it is from the strongest other attacker
    (paired, same seeds)."""
    st = res["strength"]
    others = [a for a in att if a not in ("search", "none")]
    parts = []
    for n, row in st["table"].items():
        y = row["search"]["per_episode"]
        best = min(others, key=lambda a: row[a]["return"]["mean"])
        d = mean_ci([b - a for a, b in zip(y, row[best]["per_episode"])])
        parts.append(f"{n}: {fmt_ci(d, digits=3)} over `{best}`")
    played: dict[str, int] = {}
    for row in st["table"].values():
        for p in row["search"].get("played", []):
            k = "a yardstick round" if p.startswith("yardstick") else p
            played[k] = played.get(k, 0) + 1
    secs = [x for row in st["table"].values() for x in row["search"].get("seconds", [])]
    return (
        "`search` is the yardstick against each frozen defender "
        "(`swq_gym.experiments.best_response`, effort `" + YARDSTICK_EFFORT + "`): on each seed "
        "it plays every other attacker of the table against the defender, then searches the "
        "whole episode on the switching the defender produced in the best of them "
        "(`adversary.yardstick.strongest`) and replays that schedule against the defender, "
        "round after round while the replayed return improves. Every figure is a replayed "
        "episode, and on each seed it is at least as strong as every other column by "
        "construction. How much stronger, as the paired (same seed) return difference from "
        "the strongest other attacker of each row: " + "; ".join(parts) + ". What it played: "
        + ", ".join(f"{k} ({v})" for k, v in sorted(played.items())) + " (seed-defender "
        f"pairs); {float(np.mean(secs)):.1f} s a seed on average." if secs else
        "`search` is the yardstick against each frozen defender.")


def strongest_caveat(st: dict[str, Any], attackers: list[str]) -> str:
    """Whether each defender's strongest attacker (lowest mean) is separated from the runner-up:
    by the paired (same seed) difference of returns where both columns kept their episodes,
    else by their unpaired intervals (with few seeds those often overlap)."""
    loose, paired = [], []
    for n, row in st["table"].items():
        order = sorted(attackers, key=lambda a: row[a]["return"]["mean"])
        if len(order) < 2:
            continue
        a, b = row[order[0]], row[order[1]]
        if a.get("per_episode") and b.get("per_episode"):
            d = mean_ci([y - x for x, y in zip(a["per_episode"], b["per_episode"])])
            if separated(d, point(0.0)) > 0:
                paired.append(n)
                continue
        elif separated(b["return"], a["return"]) > 0:
            continue
        loose.append(f"{n} ({order[0]} vs {order[1]})")
    out = []
    if paired:
        out.append("The strongest attacker's paired (same seed) return difference from the "
                   "runner-up excludes 0 for " + ", ".join(paired) + ".")
    if loose:
        out.append("It does not separate from the runner-up for " + ", ".join(loose)
                   + ": there the ranking is by mean only.")
    return " ".join(out) or "Every strongest attacker is separated from the runner-up."


def render(res: dict[str, Any]) -> str:
    st, main, old = res["strength"], res["main"], res["old_reward"]
    trained = res["trained_label"]
    sm = res["search_timing"]
    last_jam_s = (max(sm["last_jam_period"]) + 1) * sm["tau_s"]
    first_sw_s = min(k for k in sm["first_switch_period"] if k >= 0) * sm["tau_s"]
    att = res["attackers"]
    cyc = res["jam_cycle"]
    cfg = res["model_config"]
    old_best = max(old["rows"], key=lambda n: old["rows"][n]["return"]["mean"])
    lines = [
        "# The defender task (issue 17): Strategy 1, Example A",
        "",
        "Generated by `python scripts/defender_study.py` (every table and claim below is its "
        "output; `--train` retrains the model first). Every interval is a 95 % BCa bootstrap "
        "interval of the mean over episodes. A defender is said to beat another only where the "
        "interval of their paired (same seed) return difference excludes 0; whether the two "
        "unpaired return intervals also separate is said beside it.",
        "",
        "## The task",
        "",
        "`SwqDoSDefender-Strategy1-v0` (Example A, N = 3, tau_d = 5.9 s, t_end = 30 s, the "
        "paper's DoS budget tau_D = 1.2 s, T = 1.5 s): a mission demands a plant mode, changing "
        "after gaps uniform in (0.5 tau_d, 2 tau_d); at each sampling instant the operator "
        "switches the plant to the demanded mode (when the dwell time allows) or holds. It sees "
        "only what a real operator sees (`obs=\"realistic\"`, the default): the ACKs of its own "
        "channel over the last 8 periods, the periods since the last lost and since the last "
        "acknowledged packet, whether a packet got through since its last switch, the mode it "
        "set, the demanded mode, its dwell clock and the time. No plant state, no controller "
        "internals, no attacker state (`obs=\"full\"` keeps the old observation with the state).",
        "",
        "Reward per period (the env card of `SwqDefenderEnv`; defaults in brackets):",
        "",
        "    r_k = -state_weight [2] * (g_k - g'_k) - lag_weight [1] * tau_s * lag_k",
        "          - switch_cost [0] * switched_k - saturation_penalty [1] * saturated_k",
        "          - divergence_penalty [100] * stopped_k",
        "",
        "with `g_k = log||x(t_{k+1})|| - log||x(t_k)||` and `g'_k` the same growth of an "
        "attack-free twin of the loop, switched at the same instants (`reward=\"excess\"`). Over "
        "an episode the state terms sum to -2 times the damage (log growth) the attack caused "
        "beyond what the same switches do without it, and the lag terms to minus the seconds "
        "spent out of the demanded mode: one e-fold of attack damage costs as much as 2 s of "
        "lag. `reward=\"growth\"` (plain log growth) and `\"quadratic\"` (the old `x'Qx` cost) "
        "remain options.",
        "",
        "## Why \"switch as soon as allowed\" won before",
        "",
        "Under the old reward (`reward=\"quadratic\", state_weight=1`: `-tau_s (x'x + lag)` per "
        f"period), against {OPPONENT}, on seeds {old['seeds'][0]}..{old['seeds'][1]}:",
        "",
        "| defender | return, old quadratic reward [95% CI] |",
        "|---|---|",
        *[f"| {n} | {fmt_ci(r['return'])} |" for n, r in old["rows"].items()],
        "",
        f"The best is {old_best}."
        + ("" if old_best == "corollary1" else " (The explanation below was written for "
           "corollary1 and does not apply.)")
        + " A quadratic cost is dominated by the first seconds, while the "
        "state is large, and no switch can come before tau_d = 5.9 s (the dwell counts from "
        "t = 0); the harm of switching into a jam (the controller and decoder keep the old mode "
        "until a packet arrives, the encoder widens its range) is a factor on the state, small "
        "in `x'x` once the state has decayed, while a period of lag costs `tau_s` at any time. "
        "The excess log growth charges that factor at its size whatever the state's scale. The "
        "twin removes what the operator is not asked to optimise: how the timing of a switch "
        "shapes the attack-free transient. Without attack every defender's return is minus its "
        "lag, and switching as soon as allowed is optimal.",
        "",
        "## Which attacker is strongest",
        "",
        f"Return of each defender against each attacker, all on the same {st['episodes']} seeds "
        f"({st['seeds'][0]}..{st['seeds'][1]}); bold: the strongest attacker against that "
        "defender (lowest mean return).",
        "",
        strength_table(st, att),
        "",
        "Strongest attacker against each defender: "
        + ", ".join(f"{n}: {a}" for n, a in st["strongest"].items()) + ". "
        + strongest_caveat(st, att) + " "
        "Best scripted reply to each attacker: "
        + ", ".join(f"{a}: {n}" for a, n in st["best_scripted_reply"].items()) + ".",
        "",
    ]
    if "receding" in att:
        lines += [
            "`receding` is the defender env's `attacker=\"search\"`: the omniscient "
            "receding-horizon search (horizon 6, objective growth) that plays online, assuming "
            "the plant holds its mode (the defender's future switches are unknown to it). It "
            "spends its budget on the initial transient: on the seeds checked its last "
            f"jam ends by t = {last_jam_s:.2f} s, before the first switch the dwell time "
            f"allows (t >= {first_sw_s:.2f} s). Its damage therefore does not depend on when "
            "the operator switches"
            + (" (corollary1, hold-while-jammed and attack-aware have equal returns against "
               "it on every seed)" if res["search_identical"] else "")
            + ".",
            "",
        ]
    if "search" in att:
        lines += [yardstick_paragraph(res, att), ""]
    lines += [
        f"{OPPONENT} (jam whenever the budget allows) repeats a {cyc['period']}-period cycle "
        f"({', '.join(cyc['runs'])}; {cyc['jammed_share']:.0%} of periods jammed) whatever "
        "the operator does"
        + (", so most switches land in a burst" if cyc["jammed_share"] > 0.5 else "")
        + ". `never` pays lag all episode, `corollary1` pays the asynchrony of every switch "
        "that lands in a burst, `hold-while-jammed` pays lag for every switch it holds, cheap "
        "or not. " + trivial_verdict(res),
        "",
        f"## A trained defender against {OPPONENT}",
        "",
        f"PPO (`{json.dumps(cfg.get('hyperparameters', HYPER))}`, {cfg.get('n_envs', 8)} envs, "
        f"{cfg.get('timesteps')} decisions, seed {cfg.get('seed')}) on "
        "`SwqDoSDefender-Strategy1-v0` with "
        f"`attacker=\"{OPPONENT}\"` and the default observation and reward, seen through "
        "`swq_gym.envs.DecisionPoints`: one step per instant where a switch is allowed, the "
        "periods between held and their rewards summed (elsewhere the mask forces \"hold\" "
        "anyway, so the policy is played on the env itself). gamma = 1 because the cost of a "
        "switch can show up long after it. The model is "
        f"`{MODEL_DIR.relative_to(ROOT)}/model.zip`. Evaluated on {main['episodes']} held-out "
        f"seeds ({main['seeds'][0]}..{main['seeds'][1]}, never used in training or in choosing "
        "the training settings), every defender on the same seeds:",
        "",
        defender_table(main),
        "",
        "(`damage`: log(||x(t_K)|| / ||x(t_0)||); `excess damage`: beyond the attack-free twin; "
        "`lag fraction`: share of periods out of the demanded mode.)",
        "",
        *claims(main, trained),
        "",
        rule_claim(main, trained, res["rule_label"]) + " The rule: when a switch is allowed, "
        "hold it if it is to mode 1 and the last packet was lost; switch otherwise.",
        "",
        "What it does, read off its play on "
        f"{res['behaviour_episodes']} held-out episodes: switches / instants where a switch "
        "was allowed, by situation; then per switch, by the mode switched to, how many there "
        "were (how many of those instants' packets were lost) and the mean excess damage of "
        "the 60 periods after it [95% CI]:",
        "",
        *behaviour_tables(res),
        "",
        *describe(res),
        "",
        "## Reproduce",
        "",
        "```bash",
        ".venv/bin/python scripts/defender_study.py            # this doc, from the stored model",
        ".venv/bin/python scripts/defender_study.py --train    # retrain it first",
        f"swq-gym evaluate --side defender --defender {MODEL_DIR.relative_to(ROOT)} never "
        f"corollary1 hold-while-jammed attack-aware fixed-dwell --opponent {OPPONENT} "
        f"--episodes {main['episodes']} --seed {main['seeds'][0]}",
        "```",
        "",
        "SB3 zip files contain pickles: loading the model runs code from it. Load only files you "
        "trust.",
        "",
    ]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--train", action="store_true", help="train the model first")
    ap.add_argument("--train-only", action="store_true", help="train the model, write no doc")
    ap.add_argument("--timesteps", type=int, default=TIMESTEPS)
    ap.add_argument("--episodes", type=int, default=400, help="held-out episodes per defender")
    ap.add_argument("--old-episodes", type=int, default=100,
                    help="episodes per defender under the old reward")
    ap.add_argument("--strength-episodes", type=int, default=10,
                    help="episodes per (defender, attacker) in the strength table (the receding "
                         "search takes about 8 s an episode, the yardstick about 15 s a seed)")
    ap.add_argument("--model", default=str(MODEL_DIR), help="run directory or model .zip")
    ap.add_argument("--out", default=str(ROOT / "docs"), help="where defender.md goes")
    ap.add_argument("--render", action="store_true",
                    help="write defender.md again from the stored results.json (no runs)")
    ap.add_argument("--quick", action="store_true",
                    help="tiny episode counts, no search attackers, no training")
    args = ap.parse_args()
    out = Path(args.out)
    model = Path(args.model)
    if args.render:
        stored = json.loads((out / "defender" / "results.json").read_text())
        atomic_write_text(out / "defender.md", render(stored))
        print(f"written: {out / 'defender.md'} (from {out / 'defender' / 'results.json'})")
        return
    if args.train or args.train_only:
        log(f"training {args.timesteps} steps into {model}")
        train_model(model, args.timesteps, TRAIN_SEED, {})
        if args.train_only:
            return
    episodes, strength_eps, old_eps = args.episodes, args.strength_episodes, args.old_episodes
    attackers = ATTACKERS
    if args.quick:
        episodes, strength_eps, old_eps = 4, 3, 4
        attackers = [a for a in ATTACKERS if a not in ("receding", "search")]
    trained = "trained"
    defenders: dict[str, Any] = {trained: str(model), **{n: n for n in SCRIPTED}}
    rule = "read-off rule"
    res: dict[str, Any] = {"attackers": attackers, "trained_label": trained,
                           "model": str(model)}
    cfgp = (model if model.is_dir() else model.parent) / "config.json"
    res["model_config"] = json.loads(cfgp.read_text()) if cfgp.is_file() else {}
    log("old reward")
    old = {n: returns(n, OPPONENT, old_eps, TEST_SEED, OLD_REWARD) for n in SCRIPTED}
    res["old_reward"] = {"seeds": [TEST_SEED, TEST_SEED + old_eps - 1],
                         "rows": {n: {"return": r["return"]} for n, r in old.items()}}
    res["strength"] = strength(defenders, strength_eps, attackers)
    tab = res["strength"]["table"]
    res["search_identical"] = "receding" in attackers and all(
        tab[n]["receding"]["per_episode"] == tab["corollary1"]["receding"]["per_episode"]
        for n in ("hold-while-jammed", "attack-aware"))
    res["search_timing"] = search_timing(2 if args.quick else 5) if "receding" in attackers \
        else {"last_jam_period": [0], "first_switch_period": [0], "tau_s": 0.05, "tau_d": 5.9}
    log(f"main table: {episodes} held-out episodes per defender")
    res["main"] = compare_defenders(STRATEGY, [*defenders.values(), read_off_rule()], OPPONENT,
                                    episodes=episodes, seed=TEST_SEED,
                                    labels=[*defenders, rule])
    res["rule_label"] = rule
    res["behaviour_episodes"] = 3 if args.quick else 100
    res["behaviour"] = {n: behaviour(defenders[n], res["behaviour_episodes"], TEST_SEED)
                        for n in (trained, "corollary1", "hold-while-jammed")}
    res["jam_cycle"] = jam_cycle()
    out.mkdir(parents=True, exist_ok=True)
    # the per-episode returns stay in the JSON: --render needs them (the yardstick's paired
    # differences) and they are a few hundred numbers
    body = dict(res)
    (out / "defender").mkdir(parents=True, exist_ok=True)
    write_json(out / "defender" / "results.json", body)
    atomic_write_text(out / "defender.md", render(res))
    print(f"written: {out / 'defender.md'}, {out / 'defender' / 'results.json'}")


if __name__ == "__main__":
    main()
