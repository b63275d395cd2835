"""The DoS budget's per-period laws, written once (issue 16): the token buckets of Assumptions
(DoSF) (equ_dosF) and (DoSD) (equ_dosD), the run counter of the maximum DoS length (Strategy
2's Assumption "Maximum DoS attack interval", and ``n_max`` of (ass_attacknum)), the sleep counter
of (ass_attacknum)'s ``n_min``, and the remaining budget as observation features.

Each is a function of numbers written with numpy operations only, so the one function runs
elementwise on numpy arrays over rows (:mod:`swq_gym.timing`'s budgets: ``allowed_with``,
``advance_with``, ``observe``, used by the rows and batched engines and the searches) and,
registered with numba by :mod:`swq_gym.engines.kernels`, compiled for one row inside the fused
kernels (``_budget_left``, ``_step_row``). No numba import here (``import swq_gym`` stays light).
tests/test_budget_laws.py holds the two forms to each other bit for bit; tests/test_timing.py
holds the buckets to the exact whole-schedule checks of the assumptions.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def frequency_allows(tokens: Any, jamming: Any, tol: float) -> Any:
    """(equ_dosF) as a token bucket: jamming the next period keeps the frequency budget if it
    continues an attack (no new start) or a whole token is left for a start."""
    return jamming | (tokens >= 1.0 - tol)


def duration_allows(tokens: Any, tau_s: float, T: Any, tol: float) -> Any:
    """(equ_dosD) as a token bucket: one more jammed period (the bucket, at most ``kappa``,
    refills by ``tau_s / T`` and drains ``tau_s``) leaves it non-negative."""
    return tokens >= tau_s - tau_s / T - tol


def frequency_tokens_after(tokens: Any, jam: Any, jamming: Any, tau_s: float, tau_D: Any,
                           n0: Any) -> Any:
    """(equ_dosF)'s bucket after a period: refilled by ``tau_s / tau_D`` up to ``n0``; an attack
    that starts at ``t_k`` (jammed now, not in the period before: ``jam > jamming``) spends one
    token."""
    return np.minimum(n0, tokens + (tau_s / tau_D - (jam > jamming)))


def duration_tokens_after(tokens: Any, jam: Any, tau_s: float, T: Any, kappa: Any) -> Any:
    """(equ_dosD)'s bucket after a period: refilled by ``tau_s / T`` up to ``kappa``, drained by
    ``tau_s`` if the period was jammed."""
    return np.minimum(kappa, tokens + (tau_s / T - tau_s * jam))


def length_allows(run: Any, jamming: Any, n_max: Any) -> Any:
    """The maximum DoS length: jamming the next period keeps an attack of ``run`` jammed periods
    at most ``n_max`` long (a new attack is always allowed by this part)."""
    return np.logical_not(jamming) | (run < n_max)


def sleep_allows(sleep: Any, jamming: Any, n_min: Any) -> Any:
    """(ass_attacknum)'s ``n_min``: an attack starts only after ``n_min`` delivered instants."""
    return jamming | (sleep >= n_min)


def run_after(run: Any, jam: Any) -> Any:
    """The attack's length in periods after a period (0 once a packet is delivered)."""
    return (run + 1) * jam


def sleep_after(sleep: Any, jam: Any) -> Any:
    """The delivered instants since the last attack after a period (0 while jamming)."""
    return (sleep + 1) * np.logical_not(jam)


def frequency_left(tokens: Any, n0: Any) -> Any:
    """The frequency budget left, as a feature: ``tokens / max(n0, 1)``."""
    return tokens / np.maximum(n0, 1.0)


def duration_left(tokens: Any, kappa: Any) -> Any:
    """The duration budget left, as a feature: ``tokens / max(kappa, 1e-12)``."""
    return tokens / np.maximum(kappa, 1e-12)


def run_left(run: Any, n_max: Any) -> Any:
    """The attack length left, as a feature: ``(n_max - run) / n_max``."""
    return (n_max - run) / n_max


def sleep_left(sleep: Any, n_min: Any) -> Any:
    """The sleep still owed before an attack may start, as a feature: ``max(n_min - sleep, 0) /
    max(n_min, 1)``."""
    return np.maximum(n_min - sleep, 0) / np.maximum(n_min, 1)


#: every law above (engines/kernels.py registers them for compiled code)
LAWS = (frequency_allows, duration_allows, frequency_tokens_after, duration_tokens_after,
        length_allows, sleep_allows, run_after, sleep_after, frequency_left, duration_left,
        run_left, sleep_left)

__all__ = ["LAWS", "duration_allows", "duration_left", "duration_tokens_after", "frequency_allows",
           "frequency_left", "frequency_tokens_after", "length_allows", "run_after", "run_left",
           "sleep_after", "sleep_allows", "sleep_left"]
