"""Exceptions raised by swq-gym. Every message names the culprit."""

from __future__ import annotations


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


def check_kwargs(where: str, given: dict[str, object], allowed: set[str]) -> None:
    """Raise :class:`OptionError` naming every keyword in ``given`` not in ``allowed``."""
    unknown = sorted(set(given) - allowed)
    if unknown:
        raise OptionError(
            f"{where}: unknown keyword argument(s) {unknown}; allowed: {sorted(allowed)}"
        )
