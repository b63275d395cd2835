"""Exceptions raised by swq-gym. Every message names the culprit."""

from __future__ import annotations

from typing import Any


class SwqError(ValueError):
    """Base class of swq-gym's validation errors (a ``ValueError``)."""


class ModelError(SwqError):
    """A switched system is malformed (shape, non-finite entry, tau_s <= 0, ...)."""


class ScheduleError(SwqError):
    """A switching signal or DoS schedule is malformed."""


class BudgetViolation(SwqError):
    """A DoS schedule breaks a budget (Assumptions DoSF / DoSD, intermittent, max length)."""


class OptionError(SwqError):
    """An unknown option, keyword argument or strategy name."""


#: Keywords that were renamed: an unknown one names its new name.
RENAMED_KEYWORDS = {"core": "engine"}


class EngineMismatch(OptionError):
    """A plug-in's encoder and decoder are not what its ``laws_of`` says the batched and
    compiled engines run (:func:`swq_gym.engines.law_slots.family_mismatch`): ``engine="auto"`` falls
    back to the reference engine on it, an engine asked for by name raises it."""


class EngineFallback(UserWarning):
    """A configuration runs on the reference engine because a faster one cannot run it (the
    message names why: a plug-in strategy, ...)."""


class PluginError(SwqError):
    """A strategy plug-in failed to load or to register (the message names the plug-in and
    why: :mod:`swq_gym.strategies.plugins`)."""


def check_kwargs(where: str, given: dict[str, object], allowed: set[str]) -> None:
    """Raise :class:`OptionError` naming every keyword in ``given`` not in ``allowed`` (a
    former name, :data:`RENAMED_KEYWORDS`, with the name it now has)."""
    unknown = sorted(set(given) - allowed)
    renamed = [k for k in unknown if RENAMED_KEYWORDS.get(k) in allowed]
    if renamed:
        raise OptionError(f"{where}: " + "; ".join(
            f"{k}= is gone, pass {RENAMED_KEYWORDS[k]}= ({k}={given[k]!r})" for k in renamed))
    if unknown:
        raise OptionError(
            f"{where}: unknown keyword argument(s) {unknown}; allowed: {sorted(allowed)}"
        )


def check_choice(name: str, value: object, allowed: tuple[object, ...]) -> object:
    """Return ``value`` if it is one of ``allowed``; otherwise an :class:`OptionError` naming it."""
    if value not in allowed:
        raise OptionError(f"{name} must be one of {allowed}, got {value!r}")
    return value


def check_batch(batch: Any) -> int:
    """``batch`` (a number of rows) as a positive int, or an :class:`OptionError` naming it
    (every engine and env shell checks its rows with this)."""
    if isinstance(batch, bool) or int(batch) != batch or batch < 1:
        raise OptionError(f"batch must be a positive integer, got {batch!r}")
    return int(batch)


def check_positive(name: str, value: object, unit: str = "") -> float:
    """``value`` as a positive finite float, or an :class:`OptionError` naming ``name``."""
    import math

    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise OptionError(f"{name} must be a positive number{unit}, got {value!r}") from None
    if not (math.isfinite(x) and x > 0):
        raise OptionError(f"{name} must be a positive number{unit}, got {value!r}")
    return x
