"""Evaluate an attacker (scripted or a trained SB3 model) against a strategy, episode by episode.

Metrics (per episode, then aggregated; ``||.||`` is the infinity norm, ``x0`` the initial state):

* ``stabilised``: ``||x(t_K)|| <= stable_fraction * ||x0||`` at the horizon ``t_K`` (default
  ``stable_fraction = 0.1``), no quantizer saturation at any instant, and the loop did not stop
  (divergence or range overflow). ``stabilised_fraction`` is the share of such episodes.
* ``final_norm`` = ``||x(t_K)||`` and ``peak_norm`` = ``max_k ||x(t_k)||``: median and IQR.
* ``convergence_rate``: slope of ``log ||x(t_k)||`` against time (1/s), least squares over the
  second half of the episode (``Trace.convergence_rate``); negative = converging.
* ``log_growth`` = ``log(||x(t_K)|| / ||x0||)``: the attacker's damage (the env's ``growth``
  return); ``damage_median`` is its median, ``damage_mean`` its mean with a 95 % bootstrap
  interval over episodes (:mod:`swq_gym.experiments.stats`).
* ``saturations`` and ``desyncs`` (uniformity violations at delivered instants), ``jams``,
  ``packets_lost``, ``bits_sent``, ``budget_ok`` (the applied schedule passes ``Budget.check``).

Everything comes from the env's :class:`~swq_gym.loop.Trace` (``env.unwrapped.trace()``) and the
core's ``norm`` (``x(t_K)``, which the trace records only at its next instant). Episode ``e``
resets the env and the attacker with ``seed + e``: the same seed gives the same result.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from .._io import atomic_savefig
from ..errors import OptionError
from ._common import (
    agents_module,
    env_id,
    latest_checkpoint,
    pickle_warning,
    progress_default,
    strategy_name,
    write_json,
)
from .stats import mean_ci, share_ci

STABLE_FRACTION = 0.1
ALGOS = ("MaskablePPO", "PPO", "DQN")
METRIC_KEYS = (
    "episodes", "stabilised_fraction", "final_norm", "peak_norm", "convergence_rate",
    "log_growth", "damage_median", "damage_mean", "saturations", "desyncs", "jams", "packets_lost", "bits_sent",
    "budget_ok_fraction", "stopped", "mean_return",
)  # fmt: skip


# ------------------------------------------------------------------------------ models
def resolve_model_path(path: str | Path) -> tuple[Path, dict[str, Any]]:
    """A run directory (its ``model.zip``, else the latest checkpoint) or a ``.zip`` file, and
    the run's ``config.json`` (empty if none)."""
    p = Path(path)
    cfg: dict[str, Any] = {}
    run = p if p.is_dir() else p.parent
    if (run / "config.json").is_file():
        cfg = json.loads((run / "config.json").read_text())
    if p.is_dir():
        if (p / "model.zip").is_file():
            return p / "model.zip", cfg
        ck = latest_checkpoint(p)
        if ck is None:
            raise OptionError(f"run directory {str(p)!r} has no model.zip and no checkpoint")
        return ck, cfg
    if p.is_file():
        return p, cfg
    raise OptionError(f"attacker {str(path)!r} is neither a scripted attacker name nor an "
                      "existing run directory or model file")


def algo_class(algo: str) -> Any:
    if algo == "MaskablePPO":
        from sb3_contrib import MaskablePPO

        return MaskablePPO
    import stable_baselines3

    if algo not in ALGOS:
        raise OptionError(f"algo must be one of {ALGOS}, got {algo!r}")
    return getattr(stable_baselines3, algo)


def load_model(path: str | Path, algo: str | None = None) -> tuple[Any, str, dict[str, Any]]:
    """Load the model the user named (prints that SB3 zips are pickles)."""
    zpath, cfg = resolve_model_path(path)
    algo = algo or cfg.get("algo_class") or "MaskablePPO"
    pickle_warning(zpath)
    import zipfile

    try:
        model = algo_class(algo).load(str(zpath), device="cpu")
    except (ValueError, KeyError, OSError, EOFError, zipfile.BadZipFile) as e:
        raise OptionError(f"cannot load the {algo} model {str(zpath)!r}: {e}") from None
    return model, algo, cfg


class ModelPolicy:
    """An SB3 model behind the scripted policies' interface (masks passed to MaskablePPO, and
    enforced for the others: a masked action becomes 0)."""

    name = "model"

    def __init__(self, model: Any, algo: str) -> None:
        self.model, self.algo = model, algo

    def bind(self, env: Any) -> ModelPolicy:
        shape = getattr(self.model.observation_space, "shape", None)
        if shape != env.observation_space.shape:
            raise OptionError(f"the model expects observations of shape {shape}, the env gives "
                              f"{env.observation_space.shape} (train and evaluate with the same "
                              "obs preset and budget)")
        return self

    def reset(self, seed: int | None = None) -> None:
        pass

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True, action_masks: Any = None) -> tuple[Any, Any]:
        if self.algo == "MaskablePPO":
            a, s = self.model.predict(observation, state, episode_start, deterministic,
                                      action_masks=action_masks)
        else:
            a, s = self.model.predict(observation, state, episode_start, deterministic)
        if action_masks is not None:
            m = np.asarray(action_masks, dtype=bool)
            a = np.where(np.take_along_axis(m.reshape(-1, m.shape[-1]),
                                            np.asarray(a).reshape(-1, 1), 1).reshape(-1),
                         np.asarray(a).reshape(-1), 0).reshape(np.shape(a))
        return a, s


def make_policy(attacker: Any, side: str = "attacker",
                kwargs: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
    """A policy object (scripted by name, or loaded from a run dir / zip) and the run config."""
    ag = agents_module()
    table = ag.ATTACKERS if side == "attacker" else ag.DEFENDERS
    if isinstance(attacker, str) and attacker in table:
        return table[attacker](**(kwargs or {})), {}
    if hasattr(attacker, "predict"):
        return attacker, {}
    if kwargs:
        raise OptionError("policy keyword arguments apply to scripted policies only")
    model, algo, cfg = load_model(attacker)
    return ModelPolicy(model, algo), cfg


# ------------------------------------------------------------------------------ episodes
def episode_metrics(env: Any, stable_fraction: float,
                    jams: int) -> tuple[dict[str, Any], np.ndarray]:
    u = env.unwrapped
    tr = u.trace()
    norms = tr.norms.astype(float).copy()
    norms[-1] = float(u.rows.norm[0])  # x(t_K): the trace records it at its next instant
    s = tr.summary()
    x0 = float(norms[0])
    final = float(norms[-1])
    stopped = bool(tr.stop_reason)
    sat = int(s["saturations"])
    t_end = float(tr.t[-1])
    budget = u.cfg.budget
    budget_ok = True if budget is None else bool(budget.check(tr.dos, t_end, tr.system.tau_s).ok)
    ok = np.isfinite(norms) & (norms > 0)
    t, y = tr.t[ok], np.log(norms[ok])
    half = t.size // 2
    rate = float(np.polyfit(t[half:], y[half:], 1)[0]) if t.size >= 4 else math.nan
    return {
        "initial_norm": x0, "final_norm": final, "peak_norm": float(np.nanmax(norms)),
        "convergence_rate": rate,
        "log_growth": float(math.log(final / x0)) if final > 0 and math.isfinite(final)
        else math.inf,
        "stabilised": bool(final <= stable_fraction * x0 and sat == 0 and not stopped),
        "saturations": sat, "desyncs": int(s["uniformity_violations"]), "jams": int(jams),
        "packets_lost": int(s["packets_lost"]), "packets_sent": int(s["packets_sent"]),
        "bits_sent": int(s["bits_sent"]), "budget_ok": budget_ok,
        "stop_reason": tr.stop_reason, "steps": int(tr.n_steps),
    }, norms


def _stat(v: list[float]) -> dict[str, float]:
    a = np.asarray(v, dtype=float)
    a = a[~np.isnan(a)]
    if a.size == 0:
        return {"median": math.nan, "q25": math.nan, "q75": math.nan, "iqr": math.nan,
                "mean": math.nan}
    q25, med, q75 = np.percentile(a, [25, 50, 75])
    fin = a[np.isfinite(a)]
    return {"median": float(med), "q25": float(q25), "q75": float(q75),
            "iqr": float(q75 - q25), "mean": float(fin.mean()) if fin.size else math.inf}


def aggregate(eps: list[dict[str, Any]]) -> dict[str, Any]:
    n = len(eps)
    col = lambda k: [e[k] for e in eps]  # noqa: E731
    return {
        "episodes": n,
        "stabilised_fraction": sum(col("stabilised")) / n,
        "final_norm": _stat(col("final_norm")), "peak_norm": _stat(col("peak_norm")),
        "convergence_rate": _stat(col("convergence_rate")),
        "log_growth": _stat(col("log_growth")),
        "damage_median": float(np.median(col("log_growth"))),
        "damage_mean": mean_ci(col("log_growth")),
        "saturations": {"total": int(sum(col("saturations"))),
                        "episodes_with": int(sum(e["saturations"] > 0 for e in eps))},
        "desyncs": {"total": int(sum(col("desyncs"))),
                    "episodes_with": int(sum(e["desyncs"] > 0 for e in eps))},
        "jams": _stat(col("jams")),
        "packets_lost": _stat(col("packets_lost")), "bits_sent": _stat(col("bits_sent")),
        "budget_ok_fraction": sum(col("budget_ok")) / n,
        "stabilised_share": share_ci(int(sum(col("stabilised"))), n),
        "saturated_share": share_ci(int(sum(e["saturations"] > 0 for e in eps)), n),
        "stopped": int(sum(bool(e["stop_reason"]) for e in eps)),
    }


def evaluate(strategy: str, attacker: Any = "periodic", episodes: int = 100, seed: int = 0,
             env_kwargs: dict[str, Any] | None = None,
             attacker_kwargs: dict[str, Any] | None = None,
             stable_fraction: float = STABLE_FRACTION, progress: bool | None = False,
             keep_norms: bool = False, side: str = "attacker",
             keep_jams: bool = False) -> dict[str, Any]:
    """Run ``episodes`` episodes of the attacker env of ``strategy`` and return the metrics
    (keys :data:`METRIC_KEYS`, plus ``per_episode`` and the resolved settings). ``attacker``:
    a scripted name (``agents.ATTACKERS``; with ``side="defender"`` a defender
    policy, ``agents.DEFENDERS``, on the defender env), a policy object with ``predict``, or a run
    directory / ``.zip`` of a trained model (whose run ``env_kwargs`` are used, overridden by
    the given ones). ``keep_norms`` / ``keep_jams``: also return every episode's norms
    (``norms``) and applied jam masks (``jams``, lists of 0/1)."""
    if episodes < 1:
        raise OptionError(f"episodes must be >= 1, got {episodes}")
    policy, run_cfg = make_policy(attacker, side, attacker_kwargs)
    kw = {**run_cfg.get("env_kwargs", {}), **(env_kwargs or {})}
    if run_cfg.get("strategy") and strategy_name(run_cfg["strategy"]) != strategy_name(strategy):
        print(f"note: the model was trained on {run_cfg['strategy']}, evaluated on {strategy}")
    eid = env_id(strategy, side)
    env: Any = gym.make(eid, **kw)
    if hasattr(policy, "bind"):
        policy.bind(env)
    from tqdm import tqdm

    eps: list[dict[str, Any]] = []
    norms: list[list[float]] = []
    all_jams: list[list[int]] = []
    it = tqdm(range(episodes), desc=f"evaluate {strategy} vs {getattr(policy, 'name', '?')}",
              unit="ep", disable=progress_default(progress))
    for e in it:
        obs, _ = env.reset(seed=seed + e)
        policy.reset(seed + e)
        jams, ret, switches, lag_periods = 0, 0.0, 0, 0
        jam_mask: list[int] = []
        terms: dict[str, float] = {}
        while True:
            masks = env.unwrapped.action_masks()
            a, _ = policy.predict(obs, action_masks=masks, deterministic=True)
            obs, r, term, trunc, info = env.step(int(np.asarray(a).reshape(-1)[0]))
            ret += float(r)
            jams += bool(info.get("jammed"))
            jam_mask.append(int(bool(info.get("jammed"))))
            switches += bool(info.get("switched"))
            lag_periods += bool(info.get("reward_terms", {}).get("lag", 0.0) != 0.0)
            for name, v in info.get("reward_terms", {}).items():
                terms[name] = terms.get(name, 0.0) + float(v)
            if term or trunc:
                break
        m, nrm = episode_metrics(env, stable_fraction, jams)
        m["seed"], m["return"] = seed + e, ret
        if side == "defender":  # the defender's metrics, beside damage and saturations
            m["switches"] = switches
            m["lag_fraction"] = lag_periods / max(m["steps"], 1)
            m["reward_terms"] = terms  # each term of the return, summed over the episode
            w = float(env.unwrapped.opts.state_weight)
            if env.unwrapped.opts.reward == "excess" and w > 0:
                # damage beyond the attack-free twin under the same switches
                m["excess_damage"] = -terms.get("state", 0.0) / w
        plan = getattr(policy, "last_plan", None)
        if plan:  # the search attacker: which candidate schedule it played
            m["search_played"] = plan["played"]
        eps.append(m)
        norms.append(nrm.tolist())
        all_jams.append(jam_mask)
    env.close()
    out = aggregate(eps)
    out["mean_return"] = float(np.mean([e["return"] for e in eps]))
    if side == "defender":
        out["switches"] = mean_ci([e["switches"] for e in eps])
        out["lag_fraction"] = mean_ci([e["lag_fraction"] for e in eps])
        out["return_mean"] = mean_ci([e["return"] for e in eps])
    out.update({
        "strategy": strategy_name(strategy), "env_id": eid,
        side: _label(attacker, policy),
        f"{side}_policy": repr(policy) if not isinstance(policy, ModelPolicy) else
        f"{policy.algo} model", "side": side,
        **({"attacker_description": policy.describe()} if hasattr(policy, "describe") else {}), "seed": seed, "env_kwargs": kw,
        **({"opponent": str(kw.get("attacker", "random"))} if side == "defender" else {}),
        "stable_fraction": stable_fraction, "tau_s": float(env.unwrapped.cfg.tau_s),
        "per_episode": eps,
    })
    if keep_norms:
        out["norms"] = norms
    if keep_jams:
        out["jams"] = all_jams
    return out


def _label(given: Any, policy: Any) -> str:
    """A name for the evaluated policy: a scripted name or path as given, else its name."""
    if isinstance(given, (str, Path)):
        return str(given)
    if isinstance(policy, ModelPolicy):
        return f"{policy.algo} model"
    return str(getattr(policy, "name", type(policy).__name__))


# ------------------------------------------------------------------------------ output
def plot_eval(res: dict[str, Any], path: Path) -> Path:
    """Median and IQR of ``||x(t_k)||`` over episodes, and the histogram of final norms."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.6))
    norms = res.get("norms") or []
    if norms:
        L = max(len(n) for n in norms)
        arr = np.full((len(norms), L), np.nan)
        for i, n in enumerate(norms):
            arr[i, :len(n)] = n
        t = np.arange(L) * res["tau_s"]
        with np.errstate(all="ignore"):
            lo, med, hi = np.nanpercentile(arr, [25, 50, 75], axis=0)
        a1.fill_between(t, lo, hi, alpha=0.3, label="IQR")
        a1.plot(t, med, label="median")
        a1.set_yscale("log")
        a1.set_xlabel("t (s)")
        a1.set_ylabel("||x(t_k)||")
        a1.legend()
    fin = np.array([e["final_norm"] for e in res["per_episode"]], dtype=float)
    fin = fin[np.isfinite(fin) & (fin > 0)]
    if fin.size:
        a2.hist(np.log10(fin), bins=20)
    a2.axvline(math.log10(res["stable_fraction"] * res["per_episode"][0]["initial_norm"]),
               color="k", ls="--", label="stability threshold")
    a2.set_xlabel("log10 ||x(t_K)||")
    a2.legend()
    def short(v: Any) -> str:  # a run directory or model file by its name, not its path
        t = str(v)
        return Path(t).name.replace(".zip", "") if ("/" in t or t.endswith(".zip")) else t

    who = short(res["attacker"]) if res.get("attacker") else \
        f"defender {short(res.get('defender'))} vs {res.get('opponent')}"
    fig.suptitle(f"{res['strategy']}: {who}: stabilised "
                 f"{res['stabilised_fraction']:.0%} of {res['episodes']} episodes")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_savefig(fig, path, dpi=100)
    plt.close(fig)
    return path


def write_eval(res: dict[str, Any], out: Path) -> dict[str, Path]:
    """``out/metrics.json`` and ``out/eval.png``."""
    out.mkdir(parents=True, exist_ok=True)
    png = plot_eval(res, out / "eval.png")
    body = {k: v for k, v in res.items() if k not in ("norms", "jams")}
    return {"json": write_json(out / "metrics.json", body), "plot": png}
