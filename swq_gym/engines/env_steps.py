"""The compiled env steps: the fused attacker step (:func:`attacker_step`: DoS budget, the
strategy's period (:mod:`.periods`), observation features, reward terms; the engine of
:mod:`swq_gym.envs.fused`) and the fused defender step (:func:`defender_step`: the defender's
switch, the scripted opponent's jam, the period of each row and of its attack-free twin, the
defender's reward and observation; :mod:`swq_gym.envs.fused_defender`). Their observation
features are :mod:`swq_gym.features`' and their budget :mod:`swq_gym.budget_laws`', compiled
in; the rows' columns are :mod:`.layout`'s."""


from __future__ import annotations

import math

import numpy as np

from .._numba_cache import kernel, register_laws
from .._types import FloatArray
from ..budget_laws import LAWS as BUDGET_LAWS  # the DoS budget's laws, compiled in below
from ..budget_laws import (
    duration_allows,
    duration_left,
    duration_tokens_after,
    frequency_allows,
    frequency_left,
    frequency_tokens_after,
    length_allows,
    run_after,
    run_left,
    sleep_after,
    sleep_allows,
    sleep_left,
)
from ..features import (  # compiled features, inlined into the kernels below
    clip01,
    dwell_kept,
    log_norm,
    log_scaled,
    range_feature,
    since_feature,
    since_switch,
    time_feature,
)
from ..rules import periodic_wants, random_wants, switch_allowed, switch_aware_wants
from .layout import (
    ALLOWED,
    AT,
    BLOCKED,
    C_DEC_RANGE,
    C_ENC_RANGE,
    C_X,
    CTRL_MODE,
    D_BLOCKED,
    D_DELIVERED,
    D_DEMAND,
    D_DEMAND_NOW,
    D_INFORMED,
    D_LAST_ACK,
    D_LAST_LOSS,
    D_LAST_SW,
    D_MODE,
    D_SWITCHED,
    D_TWIN_RAN,
    D_UPTR,
    DESYNC,
    DI_ACK,
    DI_DURATION,
    DI_H,
    DI_LEAD,
    DI_OBS,
    DI_OFFSET,
    DI_OPP,
    DI_PERIOD,
    DI_REWARD,
    DI_TWINNED,
    DP_CLIP,
    DP_DIV_PEN,
    DP_DWELL,
    DP_LAG_W,
    DP_P_CONT,
    DP_P_START,
    DP_Q,
    DP_SAT_PEN,
    DP_SCALE,
    DP_STATE_W,
    DP_SWITCH_COST,
    DP_TAU_D,
    DR_EXCESS,
    DR_QUADRATIC,
    E_HIST,
    E_LAST_T,
    E_LOGN,
    E_NEXT,
    E_NORM,
    E_TOKD,
    E_TOKF,
    EVP,
    F_DES,
    F_DIV,
    F_DWELL,
    F_HORIZON,
    F_JAM,
    F_KAPPA,
    F_LOGH,
    F_N0,
    F_Q,
    F_QCLIP,
    F_SAT,
    F_SCALE,
    F_T,
    F_TAU,
    F_TAU_D,
    F_TOL,
    I_BUDGET,
    I_HISTORY,
    I_OBS,
    I_REWARD,
    I_RUN_MAX,
    I_SLEEP_MIN,
    IP_COROLLARY,
    IP_M,
    IP_N,
    JAM,
    JAM_RUN,
    JAM_SLEEP,
    JAMMING,
    LAST_ATT,
    NO_EVENT,
    OPP_GREEDY,
    OPP_PERIODIC,
    OPP_RANDOM,
    OPP_SWITCH_AWARE,
    PERIOD,
    PLANT,
    SAT,
    STOP,
    STOP_DIVERGED,
    STOP_NONE,
    STOP_OVERFLOW,
    TERM,
    UNIFORM,
    WIDTH,
    column,
    env_base,
)
from .periods import period_row

register_laws(BUDGET_LAWS)  # the budget's laws (plain numpy functions of numbers)

@kernel(inline=True)
def _onehot(obs: np.ndarray, i: int, j: int, value: int,
            m: int) -> int:  # pragma: no cover - compiled
    """Write ``value`` one-hot over ``m`` entries of ``obs[i, j:]``; returns the next column."""
    for p in range(m):
        obs[i, j + p] = 1.0 if value == p else 0.0
    return j + m


@kernel(inline=True)
def _budget_left(i: int, F: FloatArray, I: np.ndarray, fpar: FloatArray,  # noqa: E741
                 ipar: np.ndarray) -> tuple[bool, float, float, float,
                                            float]:  # pragma: no cover - compiled
    """Whether jamming row ``i``'s next period keeps the budget
    (``FrequencyDurationBudget.allowed_with`` and/or ``MaxLengthBudget.allowed_with``, both for
    a ``CombinedBudget`` of the two, in that order; ``IntermittentBudget``'s sleep), and the
    remaining budget as features in [0, 1]: frequency and duration tokens, run and sleep left
    (0 where the budget has no such part)."""
    tau = fpar[F_TAU]
    base = env_base(ipar[IP_N])
    jamming = I[i, JAMMING] == 1
    if ipar[I_BUDGET] == 1:
        tok_f, tok_d = F[i, base + E_TOKF], F[i, base + E_TOKD]
        allowed = frequency_allows(tok_f, jamming, fpar[F_TOL]) and \
            duration_allows(tok_d, tau, fpar[F_T], fpar[F_TOL])
        b1 = clip01(frequency_left(tok_f, fpar[F_N0]))
        b2 = clip01(duration_left(tok_d, fpar[F_KAPPA]))
    else:
        allowed = True
        b1 = b2 = 0.0
    run_max, sleep_min = ipar[I_RUN_MAX], ipar[I_SLEEP_MIN]
    b3 = b4 = 0.0
    if run_max > 0:  # a maximum DoS length (MaxLengthBudget, IntermittentBudget): run_left
        run = I[i, JAM_RUN]
        allowed = allowed and length_allows(run, jamming, run_max)
        b3 = clip01(run_left(run, run_max))
    if sleep_min >= 0:  # IntermittentBudget: an attack starts after n_min delivered instants
        sleep = I[i, JAM_SLEEP]
        allowed = allowed and sleep_allows(sleep, jamming, sleep_min)
        b4 = clip01(sleep_left(sleep, sleep_min))
    return allowed, b1, b2, b3, b4


@kernel(inline=True)
def _budget_features(obs: np.ndarray, i: int, j: int, fd: bool, run_max: int, sleep_min: int,
                     b1: float, b2: float, b3: float, b4: float) -> int:  # pragma: no cover
    """The budget features of :func:`_budget_left` that the budget has into ``obs[i, j:]``:
    frequency and duration tokens (``fd``), run left (``run_max > 0``), sleep left
    (``sleep_min >= 0``), in that order; returns the next column."""
    if fd:
        obs[i, j] = b1
        obs[i, j + 1] = b2
        j += 2
    if run_max > 0:
        obs[i, j] = b3
        j += 1
    if sleep_min >= 0:
        obs[i, j] = b4
        j += 1
    return j


@kernel(inline=True)
def _observe_row(i: int, F: FloatArray, I: np.ndarray, fpar: FloatArray,  # noqa: E741
                 ipar: np.ndarray, obs: np.ndarray) -> None:  # pragma: no cover - compiled
    """Row ``i``'s observation (``AttackerFullObs`` / ``AttackerChannelObs``) and whether
    jamming the next period keeps the budget (``FrequencyDurationBudget.allowed_with`` and/or
    ``MaxLengthBudget.allowed_with``, both for a ``CombinedBudget`` of the two, in that
    order: the order of the budget features too)."""
    n, m = ipar[IP_N], ipar[IP_M]
    base = env_base(n)
    tau = fpar[F_TAU]
    k = I[i, PERIOD]
    fd = ipar[I_BUDGET] == 1
    run_max, sleep_min = ipar[I_RUN_MAX], ipar[I_SLEEP_MIN]
    allowed, b1, b2, b3, b4 = _budget_left(i, F, I, fpar, ipar)
    I[i, ALLOWED] = 1 if allowed else 0
    time = time_feature(k, fpar[F_HORIZON])
    j = 0
    if ipar[I_OBS] == 0:  # full
        scale = fpar[F_SCALE]
        for a in range(n):
            obs[i, j] = log_scaled(F[i, column(n, C_X) + a], scale)
            j += 1
        j = _onehot(obs, i, j, I[i, PLANT], m)
        j = _onehot(obs, i, j, I[i, CTRL_MODE], m)
        obs[i, j] = range_feature(F[i, column(n, C_ENC_RANGE)])
        obs[i, j + 1] = range_feature(F[i, column(n, C_DEC_RANGE)])
        j += 2
        j = _budget_features(obs, i, j, fd, run_max, sleep_min, b1, b2, b3, b4)
        obs[i, j] = since_switch(k, tau, F[i, base + E_LAST_T], fpar[F_DWELL])
        obs[i, j + 1] = float(I[i, JAMMING])
        obs[i, j + 2] = float(I[i, SAT])
        obs[i, j + 3] = float(I[i, DESYNC])
        obs[i, j + 4] = time
        j += 5
    else:  # channel
        hist = ipar[I_HISTORY]
        for a in range(hist):
            obs[i, j] = F[i, base + E_HIST + a]
            j += 1
        la = I[i, LAST_ATT]
        if la < 0:
            obs[i, j] = 1.0
        else:
            obs[i, j] = since_feature(float(k - la), fpar[F_LOGH])
        j += 1
        j = _budget_features(obs, i, j, fd, run_max, sleep_min, b1, b2, b3, b4)
        obs[i, j] = time
        j += 1


@kernel
def attacker_observe(F: FloatArray, I: np.ndarray, fpar: FloatArray,  # noqa: E741
                     ipar: np.ndarray, obs: np.ndarray,
                     rows: np.ndarray) -> None:  # pragma: no cover - compiled
    """Observations (and budget masks) of ``rows``."""
    for i in rows:
        _observe_row(i, F, I, fpar, ipar, obs)


@kernel(inline=True)
def _inside(EV_KEY: np.ndarray, i: int, p: int, k: int) -> int:  # pragma: no cover - compiled
    """How many switches fall strictly inside period ``k`` of row ``i``: the events from ``p``
    (the next not applied) with key ``2 k + 1``."""
    n, key = 0, 2 * k + 1
    while p + n < EV_KEY.shape[1] and EV_KEY[i, p + n] == key:
        n += 1
    return n


@kernel(inline=True)
def _next_key(EV_KEY: np.ndarray, i: int, p: int) -> float:  # pragma: no cover - compiled
    """The key of row ``i``'s event ``p`` as a float (:data:`NO_EVENT` past the last)."""
    return float(EV_KEY[i, p]) if p < EV_KEY.shape[1] else float(NO_EVENT)


@kernel(inline=True)
def _quadratic_cost(i: int, F: FloatArray, n: int, par: FloatArray, q0: int,
                    clip: float) -> float:  # pragma: no cover - compiled
    """``min(x' Q x, clip)`` of row ``i``'s state (``Q`` row-major in ``par[q0:]``), NaN or huge
    entries as ``-1e100`` (:func:`swq_gym.envs.rows.quadratic`; the quadratic reward terms)."""
    qf = 0.0
    cx = column(n, C_X)
    for a in range(n):
        va = F[i, cx + a]
        xa = min(max(va, -1e100), 1e100) if va == va else -1e100
        for b in range(n):
            vb = F[i, cx + b]
            xb = min(max(vb, -1e100), 1e100) if vb == vb else -1e100
            qf += xa * par[q0 + a * n + b] * xb
    return qf if qf <= clip else clip


@kernel  # not inlined: compiled once, called by the attacker and the defender steps
def _step_row(i: int, F: FloatArray, AUX: FloatArray, I: np.ndarray,  # noqa: E741
              HIST: FloatArray,
              EV_KEY: np.ndarray, EV_MODE: np.ndarray, EV_OFFSET: FloatArray, LOST: np.ndarray, mats: FloatArray,
              gam: FloatArray, fpar: FloatArray, ipar: np.ndarray, GT: FloatArray,
              FT: FloatArray, act: np.ndarray, outf: FloatArray, outb: np.ndarray,
              S: FloatArray, laws: np.ndarray) -> None:  # pragma: no cover
    """One active row: budget, period, what it reports (the observation follows in
    :func:`_attacker_step`'s second loop); ``law_*``: the range-law slots
    (their addresses, :func:`~.periods.period_row`)."""
    n = ipar[IP_N]
    base = env_base(n)
    tau = fpar[F_TAU]
    fd = ipar[I_BUDGET] == 1
    hist = ipar[I_HISTORY]
    growth = ipar[I_REWARD] == 0
    # --- the budget (FrequencyDurationBudget.allowed_with / advance_with)
    want = act[i] == 1
    jamming = I[i, JAMMING] == 1
    allowed = I[i, ALLOWED] == 1
    jam = want and allowed
    blocked = want and not allowed
    I[i, BLOCKED] = 1 if blocked else 0
    I[i, JAM] = 1 if jam else 0
    outb[1, i], outb[2, i] = blocked, jam
    if fd:
        F[i, base + E_TOKF] = frequency_tokens_after(F[i, base + E_TOKF], jam, jamming, tau,
                                                     fpar[F_TAU_D], fpar[F_N0])
        F[i, base + E_TOKD] = duration_tokens_after(F[i, base + E_TOKD], jam, tau, fpar[F_T],
                                                    fpar[F_KAPPA])
    if ipar[I_RUN_MAX] > 0:  # MaxLengthBudget / IntermittentBudget.advance_with
        I[i, JAM_RUN] = run_after(I[i, JAM_RUN], jam)
    if ipar[I_SLEEP_MIN] >= 0:
        I[i, JAM_SLEEP] = sleep_after(I[i, JAM_SLEEP], jam)
    I[i, JAMMING] = 1 if jam else 0
    # --- the period
    k = I[i, PERIOD]
    p = I[i, EVP]
    nxt = F[i, base + E_NEXT]
    nins = _inside(EV_KEY, i, p, k) if nxt == 2 * k + 1 else 0
    mode = I[i, PLANT]
    mode_end = EV_MODE[i, p + nins - 1] if nins > 0 else mode
    xn = period_row(i, F, AUX, I, HIST, jam, np.int64(mode), I[i, AT] == 1, np.int64(nins),
                    np.int64(mode_end), EV_OFFSET, EV_MODE, np.int64(p), mats, gam, fpar, ipar,
                    GT, FT, S, laws)
    # --- the plan moves to t_{k+1} (ModePlan.advance): the switches inside, then one exactly
    # at t_{k+1}
    if nins > 0:
        I[i, PLANT] = mode_end
        F[i, base + E_LAST_T] = k * tau + EV_OFFSET[i, p + nins - 1]
        p += nins
        nxt = _next_key(EV_KEY, i, p)
    if nxt == 2 * (k + 1):
        I[i, PLANT] = EV_MODE[i, p]
        F[i, base + E_LAST_T] = (k + 1) * tau
        I[i, AT] = 1
        p += 1
        nxt = _next_key(EV_KEY, i, p)
    else:
        I[i, AT] = 0
    I[i, EVP] = p
    F[i, base + E_NEXT] = nxt
    # --- what the row reports (BatchedAttackerRows.step)
    prev = F[i, base + E_LOGN]
    F[i, base + E_NORM] = xn
    F[i, base + E_LOGN] = log_norm(xn)
    desync = (not jam) and I[i, UNIFORM] == 0
    I[i, DESYNC] = 1 if desync else 0
    for a in range(hist - 1):
        F[i, base + E_HIST + a] = F[i, base + E_HIST + 1 + a]
    if hist > 0:
        F[i, base + E_HIST - 1 + hist] = 0.0 if jam else 1.0
    if jam and not jamming:
        I[i, LAST_ATT] = k
    if jam:
        LOST[k, i] = True
    if growth:
        t_base = F[i, base + E_LOGN] - prev
    else:
        t_base = tau * _quadratic_cost(i, F, n, fpar, F_Q, fpar[F_QCLIP])
    t_sat = fpar[F_SAT] if I[i, SAT] == 1 else 0.0
    t_des = fpar[F_DES] if desync else 0.0
    t_jam = -fpar[F_JAM] if jam else 0.0
    stop = I[i, STOP]
    term = stop != STOP_NONE
    I[i, TERM] = 1 if term else 0
    outb[0, i] = term
    t_div = fpar[F_DIV] if stop == STOP_DIVERGED or stop == STOP_OVERFLOW else 0.0
    outf[0, i] = t_base + t_sat + t_des + t_jam + t_div
    outf[1, i], outf[2, i], outf[3, i] = t_base, t_sat, t_des
    outf[4, i], outf[5, i] = t_jam, t_div
    outf[6, i] = xn


@kernel(inline=True)
def _ready(F: FloatArray, I: np.ndarray, ipar: np.ndarray, active: np.ndarray,  # noqa: E741
           lo: int, hi: int) -> int:  # pragma: no cover - compiled
    """Whether the active rows of ``[lo, hi)`` can step (see :func:`_attacker_step`): 0, or the
    code of the first that cannot."""
    B = F.shape[0]
    corollary = ipar[IP_COROLLARY] == 1
    base = env_base(ipar[IP_N])
    for i in range(lo, hi):
        if active[i] == 0:
            continue
        k = I[i, PERIOD]
        if k + 2 > I[i, WIDTH]:
            return i + 1
        if I[i, STOP] != STOP_NONE:
            return -(i + 1)
        if corollary and F[i, base + E_NEXT] == 2 * k + 1:
            return -(B + 1 + i)
    return 0


@kernel
def attacker_ready(F: FloatArray, I: np.ndarray, ipar: np.ndarray,  # noqa: E741
                   active: np.ndarray) -> int:  # pragma: no cover - compiled
    """The check :func:`attacker_step` makes before touching a row, over every row (the fused
    core makes it once before it steps row ranges from several threads)."""
    return _ready(F, I, ipar, active, 0, F.shape[0])


def _attacker_step(F: FloatArray, AUX: FloatArray, I: np.ndarray,  # noqa: E741
                   HIST: FloatArray, EV_KEY: np.ndarray, EV_MODE: np.ndarray, EV_OFFSET: FloatArray,
                   LOST: np.ndarray, mats: FloatArray, gam: FloatArray, fpar: FloatArray,
                   ipar: np.ndarray, GT: FloatArray, FT: FloatArray, act: np.ndarray,
                   active: np.ndarray, outf: FloatArray, outb: np.ndarray,
                   obs: np.ndarray, S: FloatArray, lo: int, hi: int,
                   check: bool, laws: np.ndarray) -> int:  # pragma: no cover - compiled
    """One env step of the rows ``[lo, hi)`` (see the module docstring), reported term-major
    (one contiguous row per quantity): ``outf`` (7, B) the reward, its five terms and
    ``||x(t_{k+1})||``; ``outb`` (3, B) bool: terminated, jam blocked, jam applied (rows not
    active: zeros, their norm unchanged). ``S`` is the scratch space of this call (calls on
    disjoint row ranges may run at once, each with its own ``S``; every row's result depends
    on that row alone). Returns 0, or, with ``check``, before touching any row: ``i + 1`` if
    row ``i``'s plan needs instant ``k + 1`` drawn, ``-(i + 1)`` if an active row has
    terminated, ``-(B + 1 + i)`` if S1-cor meets a switch inside a period (without ``check``
    the caller has made that check, :func:`attacker_ready`)."""
    base = env_base(ipar[IP_N])
    if check:
        code = _ready(F, I, ipar, active, lo, hi)
        if code != 0:
            return code
    for i in range(lo, hi):
        if active[i] == 0:
            I[i, JAM] = 0
            I[i, BLOCKED] = 0
            I[i, TERM] = 0
            for a in range(6):
                outf[a, i] = 0.0
            outf[6, i] = F[i, base + E_NORM]
            outb[0, i] = outb[1, i] = outb[2, i] = False
        else:
            _step_row(i, F, AUX, I, HIST, EV_KEY, EV_MODE, EV_OFFSET, LOST, mats, gam, fpar, ipar, GT, FT, act,
                      outf, outb, S, laws)
    for i in range(lo, hi):  # the observations, in a loop of their own (smaller code, faster)
        _observe_row(i, F, I, fpar, ipar, obs)
        for a in range(obs.shape[1]):  # a safety net: features are clipped to finite bounds
            if not math.isfinite(obs[i, a]):
                raise FloatingPointError("non-finite observation")
    return 0


#: one row after the other over ``[lo, hi)``. Several threads step disjoint ranges at once
#: (the GIL is released; :class:`swq_gym.envs.fused.FusedAttackerRows` with ``threads > 1``).
#: numba's own ``parallel=True`` with ``prange`` was slower on this 2-core machine at
#: B = 4096 (it needs the reference counting that the kernels go without).
attacker_step = kernel(_attacker_step)


@kernel(inline=True)
def _opponent_wants(i: int, F: FloatArray, I: np.ndarray, fpar: FloatArray,  # noqa: E741
                    DF: FloatArray, DI: np.ndarray, U: FloatArray, dpar: FloatArray,
                    dipar: np.ndarray) -> bool:  # pragma: no cover - compiled
    """Whether row ``i``'s scripted opponent wants to jam period ``k`` (before the budget),
    from the state at ``t_k`` before the defender's switch: ``act`` of
    :class:`~swq_gym.envs.opponents.NoAttack`, ``GreedyAttack``, ``PeriodicAttack``,
    ``RandomAttack`` (the row's next uniform draw ``U[i, D_UPTR]``) or ``SwitchAwareAttack``."""
    code = dipar[DI_OPP]
    k = I[i, PERIOD]
    if code == OPP_GREEDY:
        return I[i, ALLOWED] == 1
    if code == OPP_PERIODIC:
        return periodic_wants(k, dipar[DI_OFFSET], dipar[DI_PERIOD], dipar[DI_DURATION])
    if code == OPP_RANDOM:
        u = U[i, DI[i, D_UPTR]]
        DI[i, D_UPTR] += 1
        return random_wants(u, I[i, JAMMING] == 1, dpar[DP_P_START], dpar[DP_P_CONT])
    if code == OPP_SWITCH_AWARE:
        tau = fpar[F_TAU]
        return switch_aware_wants(I[i, CTRL_MODE] != I[i, PLANT], k * tau - DF[i, D_LAST_SW],
                                  dpar[DP_TAU_D], dipar[DI_LEAD], tau)
    return False


@kernel(inline=True)
def _defender_observe_row(i: int, F: FloatArray, I: np.ndarray, fpar: FloatArray,  # noqa: E741
                          ipar: np.ndarray, DF: FloatArray, DI: np.ndarray, dpar: FloatArray,
                          dipar: np.ndarray, dobs: np.ndarray) -> None:  # pragma: no cover
    """Row ``i``'s defender observation (the layouts of ``DefenderRealisticObs`` and
    ``DefenderObs``, :mod:`swq_gym.envs.rows`) and its budget mask ``I[i, ALLOWED]``."""
    n, m = ipar[IP_N], ipar[IP_M]
    base = env_base(n)
    tau = fpar[F_TAU]
    k = I[i, PERIOD]
    allowed, _b1, _b2, _b3, _b4 = _budget_left(i, F, I, fpar, ipar)
    I[i, ALLOWED] = 1 if allowed else 0
    ack = dipar[DI_ACK] == 1
    plant, demand = I[i, PLANT], DI[i, D_DEMAND]
    last = DF[i, D_LAST_SW]
    j = 0
    if dipar[DI_OBS] == 0:  # realistic
        if ack:
            for a in range(dipar[DI_H]):
                dobs[i, j] = F[i, base + E_HIST + a]
                j += 1
            for col in (D_LAST_LOSS, D_LAST_ACK):
                lk = DI[i, col]
                dobs[i, j] = 1.0 if lk < 0 else since_feature(float(k - 1 - lk), fpar[F_LOGH])
                j += 1
            dobs[i, j] = float(DI[i, D_INFORMED])
            j += 1
    else:  # full
        scale = dpar[DP_SCALE]
        for a in range(n):
            dobs[i, j] = log_scaled(F[i, column(n, C_X) + a], scale)
            j += 1
    j = _onehot(dobs, i, j, plant, m)
    j = _onehot(dobs, i, j, demand, m)
    if dipar[DI_OBS] == 1 and ack:
        j = _onehot(dobs, i, j, I[i, CTRL_MODE], m)
    dobs[i, j] = since_switch(k, tau, last, dpar[DP_TAU_D])
    dobs[i, j + 1] = 1.0 if dwell_kept(k, tau, last, dpar[DP_DWELL]) else 0.0
    j += 2
    if dipar[DI_OBS] == 1:
        if ack:
            dobs[i, j] = float(DI[i, D_DELIVERED])
            j += 1
        dobs[i, j] = range_feature(F[i, column(n, C_ENC_RANGE)])
        j += 1
    dobs[i, j] = time_feature(k, fpar[F_HORIZON])
    for a in range(dobs.shape[1]):  # a safety net: features are clipped to finite bounds
        if not math.isfinite(dobs[i, a]):
            raise FloatingPointError("non-finite observation")


@kernel
def defender_observe(F: FloatArray, I: np.ndarray, fpar: FloatArray,  # noqa: E741
                     ipar: np.ndarray, DF: FloatArray, DI: np.ndarray, dpar: FloatArray,
                     dipar: np.ndarray, dobs: np.ndarray,
                     rows: np.ndarray) -> None:  # pragma: no cover - compiled
    """Defender observations (and budget masks) of ``rows``."""
    for i in rows:
        _defender_observe_row(i, F, I, fpar, ipar, DF, DI, dpar, dipar, dobs)


@kernel(inline=True)
def _defender_ready(I: np.ndarray, DI: np.ndarray, U: FloatArray,  # noqa: E741
                    dipar: np.ndarray, active: np.ndarray, lo: int,
                    hi: int) -> int:  # pragma: no cover - compiled
    """Whether the active rows of ``[lo, hi)`` can step: 0, ``i + 1`` if row ``i`` needs instant
    ``k + 1`` drawn (the mission, the traces) or new uniform draws, ``-(i + 1)`` if it has
    terminated."""
    random_opp = dipar[DI_OPP] == OPP_RANDOM
    M = U.shape[1]
    for i in range(lo, hi):
        if active[i] == 0:
            continue
        if I[i, PERIOD] + 2 > I[i, WIDTH] or (random_opp and DI[i, D_UPTR] >= M):
            return i + 1
        if I[i, STOP] != STOP_NONE:
            return -(i + 1)
    return 0


@kernel
def defender_ready(I: np.ndarray, DI: np.ndarray, U: FloatArray,  # noqa: E741
                   dipar: np.ndarray, active: np.ndarray) -> int:  # pragma: no cover - compiled
    """The check :func:`defender_step` makes before touching a row, over every row (made once
    before row ranges step on several threads)."""
    return _defender_ready(I, DI, U, dipar, active, 0, DI.shape[0])


def _defender_step(F: FloatArray, AUX: FloatArray, I: np.ndarray,  # noqa: E741
                   HIST: FloatArray, EV_KEY: np.ndarray, EV_MODE: np.ndarray,
                   EV_OFFSET: FloatArray, LOST: np.ndarray, mats: FloatArray, gam: FloatArray,
                   fpar: FloatArray, ipar: np.ndarray, GT: FloatArray, FT: FloatArray,
                   act: np.ndarray, outf: FloatArray, outb: np.ndarray, S: FloatArray,
                   DF: FloatArray, DI: np.ndarray, MODE: np.ndarray, U: FloatArray,
                   dpar: FloatArray, dipar: np.ndarray, dact: np.ndarray, active: np.ndarray,
                   dout: FloatArray, doutb: np.ndarray, dobs: np.ndarray, lo: int, hi: int,
                   check: bool, laws: np.ndarray) -> int:  # pragma: no cover - compiled
    """One defender env step of rows ``[lo, hi)`` and their twins (``B + i``; ``B`` =
    ``DI.shape[0]``; twins only with ``dipar[DI_TWINNED]``), as
    :meth:`swq_gym.envs.rows.DefenderRows.step`:

    1. the switch: ``dact[i] == 1`` where the dwell time is kept (features.dwell_kept) and the
       demanded mode differs from the plant's; else held, and blocked if ``dact`` asked;
    2. the opponent's wish (:func:`_opponent_wants`, from the state before the switch); the
       budget and the period are :func:`_step_row`'s (the attacker step's: the switch is one
       exactly at ``t_k``), the row's twin steps the same period in the same mode with every
       packet delivered (a stopped twin no more);
    3. the ACK records, the demand at ``t_{k+1}`` (``MODE[k + 1, i]``), the reward's five
       terms (``dout`` (6, B): reward, state, lag, switch, saturation, divergence; ``doutb``
       (4, B): terminated, switch blocked, switched, jammed) and the observation.

    Returns 0, or (``check``) before touching any row: ``i + 1`` if row ``i`` needs instant
    ``k + 1`` drawn or new uniform draws, ``-(i + 1)`` if it has terminated."""
    B = DI.shape[0]
    n = ipar[IP_N]
    tau = fpar[F_TAU]
    twinned = dipar[DI_TWINNED] == 1
    if check:
        code = _defender_ready(I, DI, U, dipar, active, lo, hi)
        if code != 0:
            return code
    for i in range(lo, hi):  # the switch and the opponent's wish, at t_k
        if active[i] == 0:
            continue
        k = I[i, PERIOD]
        demand = DI[i, D_DEMAND]
        ok = switch_allowed(k, tau, DF[i, D_LAST_SW], dpar[DP_DWELL], demand, I[i, PLANT])
        want = dact[i] == 1
        sw = want and ok
        DI[i, D_SWITCHED] = 1 if sw else 0
        DI[i, D_BLOCKED] = 1 if want and not sw else 0
        act[i] = 1 if _opponent_wants(i, F, I, fpar, DF, DI, U, dpar, dipar) else 0
        DI[i, D_DEMAND_NOW] = demand
        if sw:
            I[i, PLANT] = demand
            DF[i, D_LAST_SW] = k * tau
            F[i, env_base(n) + E_LAST_T] = k * tau
            DI[i, D_INFORMED] = 0
        I[i, AT] = 1 if sw else 0
        DI[i, D_MODE] = I[i, PLANT]
        if twinned:
            t = B + i
            I[t, PLANT] = I[i, PLANT]
            I[t, AT] = I[i, AT]
            act[t] = 0
            DI[i, D_TWIN_RAN] = 1 if I[t, STOP] == STOP_NONE else 0
    for i in range(lo, hi):  # the periods: the rows, then their running twins
        if active[i] == 1:
            _step_row(i, F, AUX, I, HIST, EV_KEY, EV_MODE, EV_OFFSET, LOST, mats, gam, fpar,
                      ipar, GT, FT, act, outf, outb, S, laws)
    if twinned:
        for i in range(lo, hi):
            if active[i] == 1 and DI[i, D_TWIN_RAN] == 1:
                _step_row(B + i, F, AUX, I, HIST, EV_KEY, EV_MODE, EV_OFFSET, LOST, mats, gam,
                          fpar, ipar, GT, FT, act, outf, outb, S, laws)
    rw = dipar[DI_REWARD]
    for i in range(lo, hi):  # the records, the reward, the observation
        if active[i] == 0:
            for a in range(6):
                dout[a, i] = 0.0
            for a in range(4):
                doutb[a, i] = False
            _defender_observe_row(i, F, I, fpar, ipar, DF, DI, dpar, dipar, dobs)
            continue
        k0 = I[i, PERIOD] - 1
        jam = I[i, JAM] == 1
        if jam:
            DI[i, D_LAST_LOSS] = k0
        else:
            DI[i, D_LAST_ACK] = k0
            DI[i, D_INFORMED] = 1
        DI[i, D_DELIVERED] = 0 if jam else 1
        DI[i, D_DEMAND] = MODE[k0 + 1, i]
        if rw == DR_QUADRATIC:
            t_state = -dpar[DP_STATE_W] * tau * _quadratic_cost(i, F, n, dpar, DP_Q,
                                                                 dpar[DP_CLIP])
        else:
            g = outf[1, i]  # the row's log growth (_step_row's growth term)
            if rw == DR_EXCESS and DI[i, D_TWIN_RAN] == 1:
                g -= outf[1, B + i]  # its twin's
            t_state = -dpar[DP_STATE_W] * g
        t_lag = -dpar[DP_LAG_W] * tau if DI[i, D_MODE] != DI[i, D_DEMAND_NOW] else 0.0
        t_sw = -dpar[DP_SWITCH_COST] if DI[i, D_SWITCHED] == 1 else 0.0
        t_sat = -dpar[DP_SAT_PEN] if I[i, SAT] == 1 else 0.0
        term = I[i, STOP] != STOP_NONE
        t_div = -dpar[DP_DIV_PEN] if term else 0.0
        dout[0, i] = t_state + t_lag + t_sw + t_sat + t_div
        dout[1, i], dout[2, i], dout[3, i] = t_state, t_lag, t_sw
        dout[4, i], dout[5, i] = t_sat, t_div
        doutb[0, i] = term
        doutb[1, i] = DI[i, D_BLOCKED] == 1
        doutb[2, i] = DI[i, D_SWITCHED] == 1
        doutb[3, i] = jam
        _defender_observe_row(i, F, I, fpar, ipar, DF, DI, dpar, dipar, dobs)
    return 0


#: the defender's rows ``[lo, hi)`` with their twins, one after the other (several threads may
#: step disjoint ranges at once, as :data:`attacker_step`'s)
defender_step = kernel(_defender_step)
