"""Env parameters: the paper's defaults per (system, strategy), resolved and validated once.

Plain numpy (docs/architecture.md style 1: no gymnasium import below the env shells). Every env keyword that
is not given falls back to the paper's setting for the env's system and strategy
(``swq_gym.paper.SETTINGS``: Example A with Table "Allowable DoS" for S1-S3, Example B for S4);
an unknown keyword is an :class:`~swq_gym.errors.OptionError` naming it.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .. import paper, strategies, systems
from .._blas import limit_blas_threads
from .._types import FloatArray
from ..engines.law_slots import family_mismatch
from ..errors import EngineFallback, OptionError, check_positive
from ..loop import ClosedLoop
from ..model import SwitchedSystem
from ..quantizer import check_levels
from ..robustness import Robustness, robustness_from
from ..scenarios import make_budget
from ..systems import resolve
from ..timing import GRID_TOL, Budget, SwitchingSignal

#: The example each strategy's env defaults to (issue 5: Example A for S1-S3, B for S4).
DEFAULT_SYSTEM: dict[str, str] = {"S1": "A", "S1-cor": "A", "S2": "A", "S3": "A",
                                  "S4-TT": "B", "S4-ET": "B"}
#: Strategies whose switches must lie on the sampling grid (Corollary 1; Strategy 4's virtual
#: switching), so their envs default to Corollary 1's switching rule.
GRID_SWITCHING: frozenset[str] = frozenset({"S1-cor", "S4-TT", "S4-ET"})
SWITCHING_KINDS = ("random", "corollary", "periodic", "none")
BUDGET_MODES = ("paper", "given", "none")
BUDGET_KEYS = ("tau_D", "T", "n0", "kappa", "n_min", "n_max", "max_length")
#: Default divergence threshold on ||x(t_k)||_inf (the episode terminates past it).
DIVERGENCE_THRESHOLD = 1e8


_PRESETS: dict[str, SwitchedSystem] = {}


def preset(name: str) -> SwitchedSystem:
    """The preset system object shared by every env of this process.

    The core caches the strategies' constants per system *object* (``swq_gym._cache``), and
    computing them takes seconds, so all envs on a preset must share one object.
    """
    sysm = _PRESETS.get(name)
    if sysm is None:
        sysm = resolve(name)  # a preset name or a .json/.toml path
        if name in systems.names():
            _PRESETS[name] = sysm
    return sysm


def is_preset(system: SwitchedSystem) -> bool:
    return _PRESETS.get(system.name) is system


def default_system(strategy: str) -> str:
    return DEFAULT_SYSTEM.get(strategies.settings_name(strategy), "A")


def derived_strategy_options(strategy: str, tau_d: float,
                             budget_params: dict[str, Any]) -> dict[str, Any]:
    """Design parameters a strategy takes from the attack model (``paper.strategy_options``):
    Strategy 2's maximum DoS length ``n_max`` and Strategy 4's ``n_min``, ``n_max``, ``tau_d``,
    taken from the env's budget and dwell time so the design matches the attacker's budget."""
    st: dict[str, Any] = {"tau_d": tau_d}
    if strategy == "S2" and "max_length" in budget_params:
        st["n_max"] = budget_params["max_length"]
    elif "n_min" in budget_params:
        st["n_min"], st["n_max"] = budget_params["n_min"], budget_params["n_max"]
    allowed = strategies.spec(strategy).options
    return {k: v for k, v in paper.strategy_options(strategy, st).items() if k in allowed}


def paper_defaults(system_name: str, strategy: str) -> dict[str, Any] | None:
    """``{"N", "tau_d", "budget": {...}}`` from the paper's settings, or None if it has none.

    In ``SETTINGS`` an ``n_max`` next to ``n_min`` is the intermittent budget of Strategy 4
    (Assumption ass_attacknum); alone (Strategy 2) it is the maximum DoS length.
    """
    st = paper.SETTINGS.get((system_name, strategies.settings_name(strategy)))
    if st is None:
        return None
    budget: dict[str, Any] = {}
    if "tau_D" in st:
        budget["tau_D"], budget["T"] = st["tau_D"], st["T"]
    if "n_min" in st:
        budget["n_min"], budget["n_max"] = st["n_min"], st["n_max"]
    elif "n_max" in st:
        budget["max_length"] = st["n_max"]
    return {"N": st["N"], "tau_d": st["tau_d"], "budget": budget}


@dataclass(frozen=True)
class LoopConfig:
    """Everything one closed-loop episode needs (shared by the attacker and defender envs)."""

    system: SwitchedSystem
    strategy: str
    N: int
    tau_d: float
    t_end: float
    horizon: int  # K = t_end / tau_s periods: the registered TimeLimit
    budget: Budget | None
    budget_params: dict[str, Any]
    x0: FloatArray | None
    E0: float | None
    divergence_threshold: float
    initial_mode: int
    strategy_options: dict[str, Any] = field(default_factory=dict)
    #: robustness options (not in the paper; :mod:`swq_gym.robustness`), None when all are off
    robustness: Robustness | None = None
    #: why the batched and compiled engines cannot run this strategy's encoder and decoder
    #: ("" if they can; :func:`swq_gym.engines.law_slots.family_mismatch`): the envs' ``engine="auto"``
    #: falls back to the reference engine for it, and says so
    engine_fallback: str = ""

    @property
    def tau_s(self) -> float:
        return self.system.tau_s

    @property
    def n_modes(self) -> int:
        return self.system.n_modes

    @property
    def ack(self) -> bool:
        return strategies.spec(self.strategy).ack

    def new_loop(self, rng: np.random.Generator | None = None) -> ClosedLoop:
        """A fresh closed loop at ``t_0``; with robustness on, its random parts (the perturbed
        plant, disturbance, noise) draw from children of the row's ``rng``
        (``Generator.spawn``, which leaves ``rng``'s own draws as they were)."""
        return ClosedLoop(self.system, self.strategy, self.N, x0=self.x0, E0=self.E0,
                          divergence_threshold=self.divergence_threshold,
                          initial_mode=self.initial_mode, robustness=self.robustness,
                          seed=rng if self.robustness is not None else None,
                          **self.strategy_options)


def finite(name: str, v: Any) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise OptionError(f"{name} must be a finite number, got {v!r}") from None
    if not math.isfinite(f):
        raise OptionError(f"{name} must be a finite number, got {v!r}")
    return f


def resolve_loop_config(
    strategy: str,
    system: str | SwitchedSystem | None,
    N: int | None,
    tau_d: float | None,
    t_end: float | None,
    budget: str | Budget | None,
    budget_overrides: dict[str, Any],
    x0: Any,
    E0: float | None,
    divergence_threshold: float,
    initial_mode: int,
    strategy_options: dict[str, Any] | None,
    *,
    mismatch: float = 0.0,
    disturbance: float = 0.0,
    noise: float = 0.0,
    range_floor: float = 0.0,
) -> LoopConfig:
    """Fill what is not given from the paper's setting and validate, naming any culprit.

    ``mismatch``, ``disturbance``, ``noise``, ``range_floor``: the robustness options (not in
    the paper; :mod:`swq_gym.robustness`), all off by default. Every env is built through
    here, so this is where an env limits the BLAS/OpenMP threads (:mod:`swq_gym._blas`)."""
    limit_blas_threads()
    robust = robustness_from(mismatch, disturbance, noise, range_floor)
    spec = strategies.spec(strategy)  # unknown strategy: OptionError listing the known ones
    if system is None:
        system = default_system(strategy)
    sysm = preset(system) if isinstance(system, str) else resolve(system)
    defaults = paper_defaults(sysm.name, spec.name)
    if defaults is None and (N is None or tau_d is None):
        missing = [k for k, v in (("N", N), ("tau_d", tau_d)) if v is None]
        raise OptionError(
            f"the paper has no setting for system {sysm.name!r} with strategy {spec.name!r}; "
            f"pass {missing} (and a budget: tau_D and T, n_min and n_max, max_length, or "
            f"budget='none') explicitly"
        )
    d = defaults or {"N": N, "tau_d": tau_d, "budget": {}}
    N_ = check_levels(d["N"] if N is None else N)
    tau_d_ = check_positive("tau_d", d["tau_d"] if tau_d is None else tau_d)
    if t_end is None:
        t_end = paper.T_END_DEFAULT.get(sysm.name, 600 * sysm.tau_s)
    t_end_ = check_positive("t_end", t_end)
    horizon = int(math.floor(t_end_ / sysm.tau_s + 1e-9))
    if horizon < 1:
        raise OptionError(f"t_end = {t_end_} s is shorter than one sampling period "
                          f"tau_s = {sysm.tau_s} s")
    # budget ------------------------------------------------------------------------------
    given = {k: v for k, v in budget_overrides.items() if v is not None}
    if isinstance(budget, Budget):
        if given:
            raise OptionError(f"give either budget=<Budget> or the budget parameters "
                              f"{sorted(given)}, not both")
        budget_obj: Budget | None = budget
        params: dict[str, Any] = {"budget": repr(budget)}
    else:
        mode = "none" if budget is None else budget
        if mode not in BUDGET_MODES:
            raise OptionError(f"budget must be one of {BUDGET_MODES} or a Budget, got {budget!r}")
        if mode == "none":
            if given:
                raise OptionError(f"budget='none' contradicts the budget parameters "
                                  f"{sorted(given)}")
            budget_obj, params = None, {}
        else:
            params = dict(d["budget"]) if mode == "paper" else {}
            params.update(given)
            n0 = params.pop("n0", paper.N0_DEFAULT)
            kappa = params.pop("kappa", paper.KAPPA_DEFAULT)
            budget_obj = make_budget(tau_D=params.get("tau_D"), T=params.get("T"), n0=n0,
                                     kappa=kappa, n_min=params.get("n_min"),
                                     n_max=params.get("n_max"),
                                     max_length=params.get("max_length"))
            if "tau_D" in params:
                params["n0"], params["kappa"] = n0, kappa
            if budget_obj is None:
                raise OptionError(
                    f"budget={mode!r} names no budget for system {sysm.name!r} with strategy "
                    f"{spec.name!r}: pass tau_D and T, n_min and n_max, or max_length, or "
                    f"budget='none' for an unconstrained attacker"
                )
    # loop --------------------------------------------------------------------------------
    if isinstance(initial_mode, bool) or int(initial_mode) != initial_mode:
        raise OptionError(f"initial_mode must be an integer, got {initial_mode!r}")
    x0_arr = None if x0 is None else np.asarray(x0, dtype=np.float64).reshape(-1).copy()
    cfg = LoopConfig(
        system=sysm, strategy=spec.name, N=N_, tau_d=tau_d_, t_end=t_end_, horizon=horizon,
        budget=budget_obj, budget_params=params, x0=x0_arr,
        E0=None if E0 is None else float(E0),
        divergence_threshold=check_positive("divergence_threshold", divergence_threshold),
        initial_mode=int(initial_mode),
        strategy_options={**derived_strategy_options(spec.name, tau_d_, params),
                          **dict(strategy_options or {})},
        robustness=robust,
    )
    loop = cfg.new_loop()  # validates x0, E0, initial_mode and the strategy options
    fallback = family_mismatch(spec.name, loop.enc, loop.dec) \
        if strategies.is_plugin(spec.name) else ""
    if fallback:
        cfg = replace(cfg, engine_fallback=fallback)
    if fallback and spec.name not in _WARNED:  # once per strategy and process
        _WARNED.add(spec.name)
        warnings.warn(f"{fallback} (docs/plugins.md, 'What runs where')", EngineFallback,
                      stacklevel=3)
    return cfg


#: The plug-ins whose reference-engine fallback has been announced (:class:`EngineFallback`).
_WARNED: set[str] = set()


def robustness_unsupported(cfg: LoopConfig) -> str:
    """Why an engine without the robustness options (the batched and fused engines) cannot run
    ``cfg`` ("" if none is on): they run on the reference rows engine only."""
    if cfg.robustness is None:
        return ""
    return (f"robustness options ({cfg.robustness.describe()}; only the reference rows engine, "
            "swq_gym.loop.ClosedLoop, runs them)")


def check_switching(kind: str | SwitchingSignal, cfg: LoopConfig, what: str = "switching") -> None:
    """Validate a switching choice against the strategy (grid-only strategies need grid switches)."""
    if isinstance(kind, SwitchingSignal):
        if kind.max_mode() >= cfg.n_modes or kind.initial_mode != cfg.initial_mode:
            raise OptionError(
                f"{what}: the given signal uses modes up to {kind.max_mode()} from initial mode "
                f"{kind.initial_mode}; system {cfg.system.name} has {cfg.n_modes} modes and the "
                f"loop starts in initial_mode = {cfg.initial_mode}"
            )
        if strategies.settings_name(cfg.strategy) in GRID_SWITCHING:
            off = np.abs(kind.times / cfg.tau_s - np.round(kind.times / cfg.tau_s))
            if np.any(off > GRID_TOL):
                i = int(np.argmax(off > GRID_TOL))
                raise OptionError(
                    f"{what}: strategy {cfg.strategy} needs switches at sampling instants; "
                    f"switch {i} at t = {kind.times[i]:.6g} s is off the grid"
                )
        return
    if kind not in SWITCHING_KINDS:
        raise OptionError(f"{what} must be one of {SWITCHING_KINDS} or a SwitchingSignal, got "
                          f"{kind!r}")
    ratio = cfg.tau_d / cfg.tau_s
    on_grid = abs(ratio - round(ratio)) <= GRID_TOL * max(1.0, ratio)
    if strategies.settings_name(cfg.strategy) in GRID_SWITCHING and (kind == "random" or (kind == "periodic" and
                                                                not on_grid)):
        raise OptionError(
            f"{what}={kind!r} puts switches between sampling instants, which strategy "
            f"{cfg.strategy} does not allow; use 'corollary' (Corollary 1's rule) or 'none'"
        )
    if kind != "none" and cfg.n_modes < 2:
        raise OptionError(f"{what}={kind!r} needs at least two modes; system "
                          f"{cfg.system.name} has {cfg.n_modes}")
