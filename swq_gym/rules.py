"""The envs' rules, each written once (issue 16): the DoS budget's token buckets and run
counters (the per-period form of Assumptions (DoSF), (DoSD), "Maximum DoS attack interval" and
(ass_attacknum) that :mod:`swq_gym.timing`'s budgets enforce online), the defender's switch mask
and the scripted attackers' wishes (:mod:`swq_gym.envs.opponents`; these two are not in the
paper).

Like :mod:`swq_gym.features`, each rule is a function of numbers compiled by numba
(:func:`~swq_gym._numba_cache.kernel`) and used by every engine: inlined into the fused defender
kernel (:func:`swq_gym.engines.kernels.defender_step`), and as a numpy ufunc over rows (the ``*_rows``
forms) by the opponents and the rows and batched shells, so all engines make the same decisions
from the same numbers.
"""

from __future__ import annotations

from ._numba_cache import compile_notice, kernel, rows
from .features import dwell_kept


@kernel(inline=True)
def switch_allowed(k: int, tau_s: float, last_switch_t: float, dwell: float, demand: int,
                   plant: int) -> bool:  # pragma: no cover - compiled
    """The defender may switch at ``t_k``: the dwell time since the last switch is kept
    (:func:`~swq_gym.features.dwell_kept`) and the demanded mode differs from the plant's."""
    return dwell_kept(k, tau_s, last_switch_t, dwell) and demand != plant


@kernel(inline=True)
def periodic_wants(k: int, offset: int, period: int,
                   duration: int) -> bool:  # pragma: no cover - compiled
    """:class:`~swq_gym.envs.opponents.PeriodicAttack`: jam periods with ``(k - offset) mod
    period < duration`` (the modulo of Python's integers: never negative)."""
    return (k - offset) % period < duration


@kernel(inline=True)
def random_wants(u: float, jamming: bool, p_start: float,
                 p_continue: float) -> bool:  # pragma: no cover - compiled
    """:class:`~swq_gym.envs.opponents.RandomAttack`: with the row's uniform draw ``u``, go on
    jamming with probability ``p_continue``, start with ``p_start``."""
    return u < (p_continue if jamming else p_start)


@kernel(inline=True)
def switch_aware_wants(asynchronous: bool, since: float, tau_d: float, lead: int,
                       tau_s: float) -> bool:  # pragma: no cover - compiled
    """:class:`~swq_gym.envs.opponents.SwitchAwareAttack`: jam while the controller's mode
    differs from the plant's, and in the ``lead`` periods before the earliest next switch
    (``since`` = ``t_k - t_s``, the last switch plus ``tau_d``)."""
    return asynchronous or (tau_d - lead * tau_s - 1e-9 <= since and since < tau_d + 1e-9)


# ---- the DoS budget, per period (timing.FrequencyDurationBudget, MaxLengthBudget,
# IntermittentBudget: their allowed_with / advance_with / observe call these over rows; the fused
# kernels call them for one row)

@kernel(inline=True)
def frequency_allows(tokens: float, jamming: bool,
                     tol: float) -> bool:  # pragma: no cover - compiled
    """(equ_dosF) as a token bucket: jamming the next period keeps the frequency budget if it
    continues an attack (no new start) or a whole token is left for a start."""
    return jamming or tokens >= 1.0 - tol


@kernel(inline=True)
def duration_allows(tokens: float, tau_s: float, T: float,
                    tol: float) -> bool:  # pragma: no cover - compiled
    """(equ_dosD) as a token bucket: one more jammed period (the bucket refills by ``tau_s / T``
    and drains ``tau_s``) leaves it non-negative."""
    return tokens >= tau_s - tau_s / T - tol


@kernel(inline=True)
def frequency_tokens_after(tokens: float, jam: bool, jamming: bool, tau_s: float, tau_D: float,
                           n0: float) -> float:  # pragma: no cover - compiled
    """(equ_dosF)'s bucket after a period: refilled by ``tau_s / tau_D`` up to ``n0``, one token
    spent by an attack that starts at ``t_k`` (jammed now, not in the period before)."""
    start = 1.0 if (jam and not jamming) else 0.0
    return min(n0, tokens + (tau_s / tau_D - start))


@kernel(inline=True)
def duration_tokens_after(tokens: float, jam: bool, tau_s: float, T: float,
                          kappa: float) -> float:  # pragma: no cover - compiled
    """(equ_dosD)'s bucket after a period: refilled by ``tau_s / T`` up to ``kappa``, drained by
    ``tau_s`` if the period was jammed."""
    return min(kappa, tokens + (tau_s / T - tau_s * (1.0 if jam else 0.0)))


@kernel(inline=True)
def length_allows(run: int, jamming: bool, n_max: int) -> bool:  # pragma: no cover - compiled
    """"Maximum DoS attack interval" (Strategy 2) and (ass_attacknum)'s ``n_max``: jamming the
    next period keeps an attack of ``run`` jammed periods at most ``n_max`` long."""
    return (not jamming) or run < n_max


@kernel(inline=True)
def sleep_allows(sleep: int, jamming: bool, n_min: int) -> bool:  # pragma: no cover - compiled
    """(ass_attacknum)'s ``n_min``: an attack starts only after ``n_min`` delivered instants."""
    return jamming or sleep >= n_min


@kernel(inline=True)
def run_after(run: int, jam: bool) -> int:  # pragma: no cover - compiled
    """The attack's length in periods after a period (0 once a packet is delivered)."""
    return run + 1 if jam else 0


@kernel(inline=True)
def sleep_after(sleep: int, jam: bool) -> int:  # pragma: no cover - compiled
    """The delivered instants since the last attack after a period (0 while jamming)."""
    return 0 if jam else sleep + 1


@kernel(inline=True)
def frequency_left(tokens: float, n0: float) -> float:  # pragma: no cover - compiled
    """The frequency budget left as a feature: ``tokens / max(n0, 1)``."""
    return tokens / max(n0, 1.0)


@kernel(inline=True)
def duration_left(tokens: float, kappa: float) -> float:  # pragma: no cover - compiled
    """The duration budget left as a feature: ``tokens / max(kappa, 1e-12)``."""
    return tokens / max(kappa, 1e-12)


@kernel(inline=True)
def run_left(run: int, n_max: int) -> float:  # pragma: no cover - compiled
    """The attack length left as a feature: ``(n_max - run) / n_max``."""
    return (n_max - run) / n_max


@kernel(inline=True)
def sleep_left(sleep: int, n_min: int) -> float:  # pragma: no cover - compiled
    """The sleep still owed before an attack may start, as a feature: ``max(n_min - sleep, 0) /
    max(n_min, 1)``."""
    return max(n_min - sleep, 0) / max(n_min, 1)


#: The numpy forms over rows (compiled from the same functions, at import).
with compile_notice("scripted rule"):
    switch_allowed_rows = rows(
        "boolean(int64, float64, float64, float64, int64, int64)")(switch_allowed)
    periodic_wants_rows = rows("boolean(int64, int64, int64, int64)")(periodic_wants)
    random_wants_rows = rows("boolean(float64, boolean, float64, float64)")(random_wants)
    switch_aware_wants_rows = rows(
        "boolean(boolean, float64, float64, int64, float64)")(switch_aware_wants)
    frequency_allows_rows = rows("boolean(float64, boolean, float64)")(frequency_allows)
    duration_allows_rows = rows("boolean(float64, float64, float64, float64)")(duration_allows)
    frequency_tokens_after_rows = rows(
        "float64(float64, boolean, boolean, float64, float64, float64)")(frequency_tokens_after)
    duration_tokens_after_rows = rows(
        "float64(float64, boolean, float64, float64, float64)")(duration_tokens_after)
    length_allows_rows = rows("boolean(int64, boolean, int64)")(length_allows)
    sleep_allows_rows = rows("boolean(int64, boolean, int64)")(sleep_allows)
    run_after_rows = rows("int64(int64, boolean)")(run_after)
    sleep_after_rows = rows("int64(int64, boolean)")(sleep_after)
    frequency_left_rows = rows("float64(float64, float64)")(frequency_left)
    duration_left_rows = rows("float64(float64, float64)")(duration_left)
    run_left_rows = rows("float64(int64, int64)")(run_left)
    sleep_left_rows = rows("float64(int64, int64)")(sleep_left)
