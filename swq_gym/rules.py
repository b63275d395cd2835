"""The envs' scripted rules, each written once (issue 16): the defender's switch mask and the
scripted attackers' wishes (the attackers and their defaults: :mod:`swq_gym.attackers`). Not in
the paper.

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
    """:class:`~swq_gym.attackers.Periodic`: jam periods ``k >= offset`` with ``(k - offset)
    mod period < duration``."""
    return k >= offset and (k - offset) % period < duration


@kernel(inline=True)
def random_wants(u: float, jamming: bool, p_start: float,
                 p_continue: float) -> bool:  # pragma: no cover - compiled
    """:class:`~swq_gym.attackers.Random`: with the row's uniform draw ``u``, go on
    jamming with probability ``p_continue``, start with ``p_start``."""
    return u < (p_continue if jamming else p_start)


@kernel(inline=True)
def switch_aware_wants(asynchronous: bool, since: float, tau_d: float, lead: int,
                       tau_s: float) -> bool:  # pragma: no cover - compiled
    """:class:`~swq_gym.attackers.SwitchAware`: jam while the controller's mode
    differs from the plant's, and in the ``lead`` periods before the earliest next switch
    (``since`` = ``t_k - t_s``, the last switch plus ``tau_d``)."""
    return asynchronous or (tau_d - lead * tau_s - 1e-9 <= since and since < tau_d + 1e-9)


#: The numpy forms over rows (compiled from the same functions, at import).
with compile_notice("scripted rule"):
    switch_allowed_rows = rows(
        "boolean(int64, float64, float64, float64, int64, int64)")(switch_allowed)
    periodic_wants_rows = rows("boolean(int64, int64, int64, int64)")(periodic_wants)
    random_wants_rows = rows("boolean(float64, boolean, float64, float64)")(random_wants)
    switch_aware_wants_rows = rows(
        "boolean(boolean, float64, float64, int64, float64)")(switch_aware_wants)
