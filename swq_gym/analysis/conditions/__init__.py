"""The paper's stability theorems as code: one function per theorem, every intermediate constant
by its paper name, the margin of every inequality, and a verdict.

=============  ==========  ==========================================================
strategy       function    paper
=============  ==========  ==========================================================
``S1``         :func:`thm1`       Theorem ``thm1`` (equ_con1, equ_con2), Lemma ``lemme3`` (a, b)
``S1-cor``     :func:`coro1`      Corollary ``coro1`` (equ_con1_1, equ_con2_1)
``S2``         :func:`thm1_ori`   Theorem ``thm1_ori`` (equ_con1_origin, equ_con2_origin)
``S3``         :func:`thm1_zero`  Theorem ``thm1_zero`` (equ_con1_zero)
``S4-TT``      :func:`thm_time`   Theorem ``thm_time`` (equ_DoS)
``S4-ET``      :func:`thm1_ET`    Theorem ``thm1_ET`` (equ_DoS2, n_max < n_min)
=============  ==========  ==========================================================

:func:`check` dispatches on the strategy name and fills unset parameters from the paper's settings
(:mod:`swq_gym.paper`).

**Sign convention.** Every inequality is written ``lhs <= rhs`` (or ``lhs < rhs`` when the paper
has a strict one) and its ``margin`` is ``lhs - rhs``: the inequality holds iff ``margin <= 0``
(``< 0`` if strict), up to a relative tolerance :data:`TOL` for the ``<=`` ones (an equality
that holds by construction, such as equ_con1 with ``b`` from Lemma ``lemme3``, must not fail by
rounding). ``N > Gamma`` is written ``Gamma < N``, ``tau_d >= bound`` as ``bound <= tau_d``.

**Constants.** ``constants="computed"`` (default) uses decay constants certified for every ``k``
(:mod:`swq_gym.bounds`); ``"paper"`` the values printed in the example (which may be
invalid: the check report says which); a :class:`~swq_gym.strategies.decay.Decay` or a mapping
of printed-style values (``{"rho_1": ..., "lambda_1": ..., "xi_12": ..., "eta_1": ...}``) is
used as given (``source="custom"``).

**Readings.** Where the paper is ambiguous the choice is an option (:data:`OPTIONS`), with a
documented default (docs/paper-mapping.md, section "Theorem conditions"). Unknown option names
or values are errors that name the option.

Modes are 0-based in arrays and 1-based in the names of :attr:`ConditionResult.constants`
(``nu_1`` is mode 1 of the paper, index 0); ``mu1_12`` is plant mode 1 after the switch,
controller mode 2 (``p`` = plant mode after the switch, ``q`` = controller mode, as in the
strategies).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from ... import strategies
from ...errors import OptionError
from ...model import SwitchedSystem
from .base import (
    OPTIONS,
    THEOREMS,
    TOL,
    ConditionResult,
    Inequality,
    decay_from_values,
    option_defaults,
    resolve_decay,
)
from .thm1 import coro1, thm1
from .thm1_ori import s2_values, thm1_ori
from .thm1_zero import s3_values, thm1_zero
from .thm_s4 import s4_values, thm1_ET, thm_time

__all__ = [
    "s2_values",
    "s3_values",
    "s4_values",
    "theorem_of",
    "conditions_of",
    "ALL_PARAMS",
    "TOL",
    "THEOREMS",
    "OPTIONS",
    "Inequality",
    "ConditionResult",
    "thm1",
    "coro1",
    "thm1_ori",
    "thm1_zero",
    "thm_time",
    "thm1_ET",
    "check",
    "default_params",
    "resolve_decay",
    "decay_from_values",
    "option_defaults",
]

_PARAMS: dict[str, tuple[str, ...]] = {
    "thm1": ("N", "tau_d", "tau_D", "T", "kappa", "n0", "N_max"),
    "coro1": ("N", "tau_d", "tau_D", "T", "N_max"),
    "thm1_ori": ("N", "tau_d", "tau_D", "T", "N_max", "n_max"),
    "thm1_zero": ("N", "tau_d", "tau_D", "T"),
    "thm_time": ("N", "tau_d", "n_min", "n_max"),
    "thm1_ET": ("N", "tau_d", "n_min", "n_max"),
}
ALL_PARAMS = ("N", "tau_d", "tau_D", "T", "kappa", "n0", "N_max", "n_max", "n_min")

_FUNCS: dict[str, Callable[..., ConditionResult]] = {
    "thm1": thm1,
    "coro1": coro1,
    "thm1_ori": thm1_ori,
    "thm1_zero": thm1_zero,
    "thm_time": thm_time,
    "thm1_ET": thm1_ET,
}


def theorem_of(strategy: str) -> str:
    """The theorem label of a strategy name (``"S1"`` -> ``"thm1"``); a plug-in's is the
    ``like`` of its declared :class:`~swq_gym.strategies.Theorem` (whose parameters and premises
    it shares); a plug-in that declares none is an ``OptionError`` saying so."""
    if strategy in THEOREMS:
        return THEOREMS[strategy]
    sp = strategies.spec(strategy)  # an unknown name: its own error
    if sp.theorem is None:
        raise OptionError(f"strategy {strategy!r} (from {sp.source}) declares no theorem, so "
                          "check, design and falsify have no conditions to test; a plug-in "
                          "declares one with StrategySpec(theorem=Theorem(like, conditions)) "
                          "(docs/plugins.md)")
    return sp.theorem.like


def conditions_of(strategy: str) -> Callable[..., ConditionResult]:
    """The function computing ``strategy``'s theorem's conditions (:func:`theorem_of`)."""
    theorem = theorem_of(strategy)
    if strategy in THEOREMS:
        return _FUNCS[theorem]
    return strategies.spec(strategy).theorem.conditions  # type: ignore[union-attr]


def default_params(system: SwitchedSystem, strategy: str) -> dict[str, Any]:
    """The parameters the paper uses for this example and strategy (:data:`swq_gym.paper.
    SETTINGS`), with ``kappa``, ``n0`` from :data:`~swq_gym.paper.KAPPA_DEFAULT`,
    :data:`~swq_gym.paper.N0_DEFAULT` and ``N_max`` from the example (2 if not printed).

    Example B's Strategy 3 has no printed ``tau_D``, ``T``: they are derived from the
    intermittent budget, as the paper does for Strategy 4 (Sec. "Strategy 4": ``n0 = kappa = 0``
    gives ``n(t, t0) <= (t - t0)/((n_min + n_max) tau_s)`` and ``|Xi| <= (t - t0) n_max / (n_min
    + n_max)``): ``tau_D = (n_min + n_max) tau_s``, ``T = (n_min + n_max) / n_max``.
    """
    from ... import paper

    theorem = theorem_of(strategy)
    st = dict(paper.SETTINGS.get((system.name, strategies.settings_name(strategy)), {}))
    out: dict[str, Any] = {
        "kappa": paper.KAPPA_DEFAULT,
        "n0": paper.N0_DEFAULT,
        "N_max": int(system.paper_constants.get("N_max", 2)),
    }
    out.update(st)
    if theorem == "thm1_zero" and "tau_D" not in out and "n_min" in out and "n_max" in out:
        P = int(out["n_min"]) + int(out["n_max"])
        out["tau_D"] = P * system.tau_s
        out["T"] = P / int(out["n_max"])
    if theorem == "thm1_ori" and "n_max" not in out:
        out["n_max"] = 18
    return {k: out[k] for k in _PARAMS[theorem] if k in out}


def check(
    system: SwitchedSystem | str,
    strategy: str,
    constants: Any = "computed",
    options: Mapping[str, Any] | None = None,
    fill_defaults: bool = True,
    **params: Any,
) -> ConditionResult:
    """The conditions of the theorem of ``strategy`` (:data:`THEOREMS`) for ``system``.

    ``params`` (``N``, ``tau_d``, ``tau_D``, ``T``, ``kappa``, ``n0``, ``N_max``, ``n_max``,
    ``n_min``; ``None`` = unset) override the paper's settings for the example
    (:func:`default_params`, when ``fill_defaults``). Parameters the theorem does not use are
    ignored; unknown ones are errors. ``options`` are the interpretation choices of
    :data:`OPTIONS` for that theorem.
    """
    from ... import systems

    sys_ = systems.resolve(system) if isinstance(system, str) else system
    theorem = theorem_of(strategy)
    unknown = sorted(set(params) - set(ALL_PARAMS))
    if unknown:
        raise OptionError(f"check: unknown parameter(s) {unknown}; allowed: {list(ALL_PARAMS)}")
    given = {k: v for k, v in params.items() if v is not None}
    merged = default_params(sys_, strategy) if fill_defaults else {}
    merged.update(given)
    use = {k: merged.get(k) for k in _PARAMS[theorem] if k in merged}
    required = (
        ("N", "tau_d", "n_min", "n_max")
        if theorem in ("thm_time", "thm1_ET")
        else ("N", "tau_d", "tau_D", "T")
    )
    missing = [k for k in required if k not in use]
    if missing:
        raise OptionError(
            f"{theorem} ({strategy}) on system {sys_.name!r}: parameter(s) "
            f"{', '.join(missing)} required (the paper has no setting for them here)"
        )
    return conditions_of(strategy)(sys_, constants=constants, **use, **dict(options or {}))
