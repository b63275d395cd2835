"""The yardstick against a defender who switches online: a best response to a frozen defender.

The whole-episode yardstick (:func:`swq_gym.adversary.yardstick.strongest`) searches over a
fixed switching signal. A defender (a scripted rule or a trained model) chooses its switches
as the episode goes, from what it observes, so its switching signal depends on the attack.
Frozen and deterministic, though, it makes each episode a function of the attacker's jams, and
this module searches that function:

1. **Candidates.** Every scripted attacker and the receding search (the defender env's
   ``attacker=`` names, :data:`CANDIDATES`), plus the caller's named schedules, each played
   against the defender on the episode's seed.
2. **Proposal, then replay.** The best episode so far fixes a switching signal (the switches
   the defender made in it); :func:`~swq_gym.adversary.yardstick.strongest` finds the
   strongest attack on that signal, seeded with that episode's jams; the proposal is replayed
   against the defender (who may now switch elsewhere) and kept only if its replayed result
   is better. This repeats, on the latest best episode's signal, for ``rounds`` rounds or
   until a proposal does not improve.

Every figure is a replayed episode: the schedule, the defender's answers to it and the env's
budget enforcement, so the result is an attack that was played, never a model's estimate.
It is at least as strong as every candidate by construction. Strength is the defender's
return (lower: a stronger attack; the defender study ranks attackers by it) or the damage
``log(||x(t_K)|| / ||x(t_0)||)`` (``rank="damage"``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import OptionError
from ._common import agents_module

#: The defender env's attackers played as candidates (``attacker=`` names).
CANDIDATES = ("periodic", "random", "switch-aware", "max-duration-first", "search")
RANKS = ("return", "damage")


class ScheduleAttack:
    """A defender-env opponent that asks to jam the periods of a fixed mask (then never). The
    env enforces the budget on it as on every opponent."""

    batchable = False

    def __init__(self, jam: Any) -> None:
        self.jam = np.asarray(jam, dtype=bool).reshape(-1)

    def act(self, core: Any, rows: np.ndarray) -> np.ndarray:
        k = np.asarray(core.k, dtype=np.int64)
        out = np.zeros(core.B, dtype=bool)
        inside = k < self.jam.size
        out[inside] = self.jam[k[inside]]
        return out

    def __repr__(self) -> str:
        return f"ScheduleAttack({int(self.jam.sum())} jams in {self.jam.size} periods)"


@dataclass
class Episode:
    """One replayed episode against the defender."""

    attacker: str
    defender_return: float
    damage: float
    jam: list[int]
    #: each reward term summed over the episode (``info["reward_terms"]``)
    terms: dict[str, float]
    #: periods lagging behind the demanded mode
    lag_periods: int
    #: seconds lagging behind the demanded mode
    lag_s: float
    #: damage beyond the attack-free twin (``reward="excess"``: minus the state term over its
    #: weight), else NaN
    excess_damage: float
    switching: Any = field(repr=False)
    setting: Any = field(repr=False)


@dataclass
class BestResponse:
    """The best replayed episode (``best``), every candidate's (``candidates``) and each
    proposal round's replayed result (``rounds``: (round, return, damage, improved))."""

    seed: int
    best: Episode
    candidates: dict[str, Episode]
    rounds: list[tuple[int, float, float, bool]]
    effort: str
    seconds: float

    def describe(self) -> str:
        return (f"best response to the frozen defender: the candidates {', '.join(CANDIDATES)}, "
                f"then up to {len(self.rounds)} rounds of the whole-episode yardstick (effort "
                f"{self.effort!r}) on the defender's switching, each replayed")


def _strength(ep: Episode, rank: str) -> float:
    """Larger is a stronger attack."""
    v = -ep.defender_return if rank == "return" else ep.damage
    return v if math.isfinite(v) else math.inf


def play(env_id: str, env_kwargs: dict[str, Any], defender: Any, attacker: Any, seed: int,
         name: str) -> Episode:
    """One episode of ``defender`` (an object with SB3's ``predict``, bound to the env if it
    has ``bind``) against ``attacker`` (a defender-env opponent: a name or an object with
    ``act``) on ``seed``."""
    import gymnasium as gym

    env: Any = gym.make(env_id, **{**env_kwargs, "attacker": attacker})
    try:
        if hasattr(defender, "bind"):
            defender.bind(env)
        obs, _ = env.reset(seed=seed)
        if hasattr(defender, "reset"):
            defender.reset(seed)
        u = env.unwrapped
        x0 = float(u.rows.norm[0])
        ret, jam, lag = 0.0, [], 0
        terms: dict[str, float] = {}
        while True:
            a, _ = defender.predict(obs, action_masks=u.action_masks(), deterministic=True)
            obs, r, term, trunc, info = env.step(int(np.asarray(a).reshape(-1)[0]))
            ret += float(r)
            jam.append(int(bool(info.get("jammed"))))
            for n, v in info.get("reward_terms", {}).items():
                terms[n] = terms.get(n, 0.0) + float(v)
            lag += bool(info.get("reward_terms", {}).get("lag", 0.0) != 0.0)
            if term or trunc:
                break
        final = float(u.rows.norm[0])
        cfg = u.cfg
        w = float(u.opts.state_weight)
        excess = -terms.get("state", 0.0) / w if u.opts.reward == "excess" and w > 0 \
            else math.nan
        # the episode as the searches take it: the env's conversion, written once (its
        # switching here: the switches the defender made)
        setting = agents_module().attackers.episode_setting(env)
        sw = setting.switching
    finally:
        env.close()
    dmg = math.log(final / x0) if final > 0 and math.isfinite(final) else math.inf
    return Episode(name, ret, dmg, jam, terms, lag, lag * float(cfg.tau_s), excess, sw, setting)


def best_response(strategy: str, defender: Any, seed: int,
                  env_kwargs: dict[str, Any] | None = None, effort: Any = "default",
                  rounds: int = 3, rank: str = "return",
                  seeds: dict[str, Any] | None = None) -> BestResponse:
    """The strongest attack found on ``seed`` against the frozen ``defender`` on the defender
    env of ``strategy`` (module docstring). ``seeds``: named jam masks played as candidates
    too (e.g. a trained attacker's schedule)."""
    from ..adversary.yardstick import resolve_effort, strongest
    from ..envs.registration import DEFENDER_IDS
    from ._common import strategy_name

    if rank not in RANKS:
        raise OptionError(f"rank must be one of {RANKS}, got {rank!r}")
    if isinstance(rounds, bool) or int(rounds) != rounds or rounds < 0:
        raise OptionError(f"rounds must be a non-negative integer, got {rounds!r}")
    eff = resolve_effort(effort)
    sname = strategy_name(strategy)
    if sname not in DEFENDER_IDS:
        raise OptionError(f"no defender env for strategy {strategy!r}")
    env_id = DEFENDER_IDS[sname]
    kw = {k: v for k, v in (env_kwargs or {}).items() if k != "attacker"}
    t0 = time.perf_counter()
    cands: dict[str, Episode] = {}
    for name in CANDIDATES:
        cands[name] = play(env_id, kw, defender, name, seed, name)
    for name, jam in (seeds or {}).items():
        cands[f"seed:{name}"] = play(env_id, kw, defender, ScheduleAttack(jam), seed,
                                     f"seed:{name}")
    best = max(cands.values(), key=lambda e: _strength(e, rank))  # ties: the first listed
    log: list[tuple[int, float, float, bool]] = []
    for r in range(int(rounds)):
        if not math.isfinite(_strength(best, rank)):
            break  # the loop already diverged: nothing stronger to find
        K = len(best.jam)
        y = strongest(best.setting, K, seeds={best.attacker: best.jam}, effort=eff,
                      objective="growth")
        ep = play(env_id, kw, defender, ScheduleAttack(y.jam), seed, f"yardstick round {r + 1}")
        better = _strength(ep, rank) > _strength(best, rank)
        log.append((r + 1, ep.defender_return, ep.damage, better))
        if not better:
            break
        best = ep
    label = effort if isinstance(effort, str) else eff.describe()
    return BestResponse(seed, best, cands, log, label, time.perf_counter() - t0)
