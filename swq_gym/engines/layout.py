"""The column layout of the compiled rows, declared once (issue 28): every kernel
(:mod:`.periods`, :mod:`.env_steps`) and every Python shell over them (:mod:`.compiled`, the
fused envs) reads a column by its name here, never by a number typed again.

Row state is 2-D arrays with one row per loop: ``F`` float64 (:data:`FLOAT_LAYOUT`, whose
widths depend on the state dimension ``n``: a column starts at ``column(n, C_...)``, then the
env's columns from :func:`env_base`), ``I`` int32 (the period's int columns, then the env's),
``AUX`` float64 (:data:`AUX_LAYOUT`, the auxiliary state of S1's Cases 7-8, apart because it is
rarely used and every step streams ``F`` and ``I`` through the cache) and the decoder's ring
history ``HIST`` (H, B, columns; :data:`HIST_LAYOUT` for S1, ``E^d`` alone for S2-S3, the S4-ET
rings :data:`H_DEC_RANGE`, ...), instant ``k`` in slot ``k % H`` (slot-major: one instant of
every row is one contiguous write). ``fpar`` / ``ipar`` hold the period's parameters
(:data:`FP_N`, :data:`IP_N`, ...), then the env's (:data:`F_TAU`, :data:`I_BUDGET`, ...)."""

from __future__ import annotations

from collections import namedtuple

from .._numba_cache import kernel
from ..strategies.origin import MAX_LAW_CONSTANTS

# ---- int columns of I (flags are 0/1): the controller mode sigma-hat, the period index k, the
# period of the last switch, the encoder's and decoder's modes, the stop code, whether the
# encoder's centre is the predictor, the encoder's "synchronised at the previous instant", "has
# a Case 7 auxiliary", the ACK, the decoder's "previous packet delivered", the records of the
# instant (saturated, uniform, delivered, premise kept, encoder case), the instant of the stop
# and the Case 8 rebuild length that exhausted the history
(CTRL_MODE, PERIOD, LAST_SWITCH_PERIOD, ENC_Q, DEC_Q, STOP, CENTRE_IS_PRED, SYNC_PREV, HAS_AUX,
 ACK, DEC_ACK_PREV, SAT, UNIFORM, DELIVERED, PREMISE, CASE, STOP_K, EXHAUST) = range(18)
# ---- int columns of the origin strategies (S2, S3; :func:`~swq_gym.engines.periods.origin_period`), as BatchLoop's
# arrays of the same meaning: the encoder's ACK_{t_k} and ACK_{t_{k-1}}, its "next synchronous
# delivered step is Case 1-a" (fresh), whether a lost-case range is pending (the post-ACK
# correction), S2's run of lost packets; the decoder's ACK_{t_k} and ACK_{t_{k-1}} as it sees
# them, its fresh flag. (SY_{t_k}, the encoder's "synchronous at the previous instant", is
# SYNC_PREV, the same for S1.)
(ENC_ACK_NOW, ENC_ACK_PREV, ENC_FRESH, ENC_PENDING_SET, ENC_LOST_RUN, DEC_ACK_NOW,
 DEC_ACK_BEFORE, DEC_FRESH) = range(18, 26)
# ---- int columns of S4-ET (:func:`~swq_gym.engines.periods.s4_period`), as BatchLoop's arrays of the same meaning: the
# encoder's last zoom-out instant (-1: none; the packet's Flag and n_z = k - it), the decoder's
# last switching instant and last delivered instant (-1: none)
ENC_ZOOM_AT, DEC_LAST_SWITCH, DEC_LAST_DELIVERY = range(26, 29)
#: int columns used by the period
N_INT = 29
#: stop codes in ``I[:, STOP]``
STOP_NONE, STOP_DIVERGED, STOP_OVERFLOW, STOP_UNDERFLOW, STOP_HISTORY = range(5)
#: ``fpar`` entries of the period (:func:`s1_tables`, :func:`origin_tables`,
#: :func:`s4_tables`): N, tau_s, the divergence threshold, the split flows' grid step h
FP_N, FP_TAU, FP_THRESHOLD, FP_H = range(4)
N_FP_PERIOD = 4
#: ``ipar`` entries of the period: n, m, the history H, Corollary 1, the decoder centre
#: "consistent", Corollary 1's count "consistent", the split flows' L and Taylor degree
(IP_N, IP_M, IP_H, IP_COROLLARY, IP_DEC_CONSISTENT, IP_COR_CONSISTENT, IP_L,
 IP_DEGREE) = range(8)
N_IP_PERIOD = 8


#: A column layout whose widths depend on the state dimension ``n``: ``(name, a, b)`` per
#: column, in order, the column ``a n + b`` entries wide.
Layout = tuple[tuple[str, int, int], ...]


def starts(layout: Layout) -> dict[str, tuple[int, int]]:
    """The start of every column of ``layout`` as ``(a, b)``: it begins at entry ``a n + b``
    (:func:`column`); ``"end"`` is the first entry after the last column."""
    out, a, b = {}, 0, 0
    for name, wa, wb in layout:
        out[name] = (a, b)
        a, b = a + wa, b + wb
    out["end"] = (a, b)
    return out


#: The float columns of a row of ``F`` (the period's; the env's follow from ``C_END``):
#: ``x``, the predictor error ``e`` (S3 / S4: the held input ``u`` in its first ``n_u``
#: entries, the rest zero), the encoder's range and centre, the decoder's range and centre,
#: the encoder's and the decoder's predictor, the range sent, the value a stop reports and
#: the pending lost-case range (S2, S3: the post-ACK correction). The centres of S2-S4 are the
#: origin (they stay zero). The auxiliary state of Cases 7-8 is in ``AUX`` (rarely used, it
#: stays out of the rows every step streams through).
FLOAT_LAYOUT: Layout = (
    ("x", 1, 0), ("e", 1, 0), ("enc_range", 0, 1), ("enc_centre", 1, 0), ("dec_range", 0, 1),
    ("dec_centre", 1, 0), ("enc_pred", 1, 0), ("dec_pred", 1, 0), ("sent_range", 0, 1),
    ("stop_value", 0, 1), ("enc_pending", 0, 1))
#: the starts of :data:`FLOAT_LAYOUT`'s columns, in its order: ``C_`` and the column's name
#: (``column(n, C_X)``; tests/test_kernels.py checks every name against its layout)
(C_X, C_E, C_ENC_RANGE, C_ENC_CENTRE, C_DEC_RANGE, C_DEC_CENTRE, C_ENC_PRED, C_DEC_PRED,
 C_SENT_RANGE, C_STOP_VALUE, C_ENC_PENDING, C_END) = starts(FLOAT_LAYOUT).values()
#: The columns of a row of ``AUX`` (S1's Cases 7-8): ``z-tilde`` (2n) and the open-loop
#: offset ``x - x-tilde`` (n)
AUX_LAYOUT: Layout = (("z_tilde", 2, 0), ("open_offset", 1, 0))
A_Z_TILDE, A_OPEN_OFFSET, A_END = starts(AUX_LAYOUT).values()
#: The columns of S1's decoder ring ``HIST`` (slot ``k % H`` holds instant ``k``): ``E^d``,
#: ``x^{d*}``, ``xhat^d`` (S2, S3: ``E^d`` alone; S4-ET: :data:`H_DEC_RANGE`, ...)
HIST_LAYOUT: Layout = (("range", 0, 1), ("centre", 1, 0), ("pred", 1, 0))
HIST_RANGE, HIST_CENTRE, HIST_PRED, HIST_END = starts(HIST_LAYOUT).values()


def float_columns(n: int) -> dict[str, slice]:
    """The float columns of ``F`` (:data:`FLOAT_LAYOUT`) as slices, for a state of dimension
    ``n``; ``"end"`` is the empty slice at the first env column."""
    return columns(FLOAT_LAYOUT, n)


def columns(layout: Layout, n: int) -> dict[str, slice]:
    """The columns of ``layout`` as slices for a state of dimension ``n``."""
    st = starts(layout)
    out = {name: slice(a * n + b, a * n + b + wa * n + wb) for name, wa, wb in layout
           for a, b in (st[name],)}
    a, b = st["end"]
    out["end"] = slice(a * n + b, a * n + b)
    return out


@kernel(inline=True)
def column(n: int, start: tuple[int, int]) -> int:  # pragma: no cover - compiled
    """The first entry of a column whose start is ``start`` (a ``C_*``, ``A_*`` or ``HIST_*``
    constant), for a state of dimension ``n``: ``a n + b``."""
    return start[0] * n + start[1]


@kernel(inline=True)
def env_base(n: int) -> int:  # pragma: no cover - compiled
    """The first env float column of ``F``: ``float_columns(n)["end"].start``."""
    return column(n, C_END)


#: rows of the scratch space of :func:`s1_period` and :func:`~swq_gym.engines.periods.origin_period`
N_SCRATCH = 11

# ---- the origin strategies' law constants (periods.origin_period)
#: rows of the origin strategies' ``gam`` table (:func:`origin_tables`), each (m, m) over
#: ``[p, q]``: the encoder's law constants (``law_constants(p, q)``, :data:`MAX_LAW_CONSTANTS`
#: rows, the unused ones 0), the decoder's, and the Case 8 rebuild's first factor and repeated
#: factor (``case8_factors``)
G_ENC, G_DEC = 0, MAX_LAW_CONSTANTS
G_CASE8_FIRST, G_CASE8_STEP = 2 * MAX_LAW_CONSTANTS, 2 * MAX_LAW_CONSTANTS + 1
#: rows of the origin strategies' ``gam``
N_ORIGIN_ROWS = 2 * MAX_LAW_CONSTANTS + 2
#: entries of the kernels' ``laws`` array (the addresses of the range-law slots,
#: :class:`~swq_gym.engines.law_slots.Slots`): the origin family's encoder law if packet k+1 is
#: delivered, if it is lost, the decoder's; S1's encoder law (one, whatever packet k+1's fate)
#: is the first, its decoder's the third
SLOT_DELIVERED, SLOT_LOST, SLOT_DEC = 0, 1, 2
SLOT_S1_ENC = SLOT_DELIVERED
#: S4-TT's: the encoder's law's range, its Scenario, the decoder's law's range
SLOT_TT_RANGE, SLOT_TT_CASE = SLOT_DELIVERED, SLOT_LOST
#: S4-ET's: the encoder's law's range, case and zoom-out flag; the decoder's quiet law and
#: its zoom law
SLOT_ET_RANGE, SLOT_ET_CASE, SLOT_ET_ZOOMED, SLOT_ET_QUIET, SLOT_ET_ZOOM = 0, 1, 2, 3, 4


# ---- S4's constants (periods.s4_period) and rings
#: entries of ``gam[0, 0]`` of an S4 loop (:func:`s4_tables`): varphi_1..varphi_5 (thm_time),
#: phi (thm1_ET), tau_d, n_min, n_max (exact as floats), E_0 (``E_j`` with ``j < 0``) and the
#: range floor (``range_floor``, 0: the paper's laws)
G_S4_VARPHI, G_S4_PHI, G_S4_TAU_D, G_S4_N_MIN, G_S4_N_MAX, G_S4_E0, G_S4_FLOOR = \
    0, 5, 6, 7, 8, 9, 10
#: entries of ``gam[0, 0]`` of an S4 loop
N_S4_CONSTANTS = 11
#: the constants of the S4 laws as the compiled code hands them over: the fields of
#: :class:`~swq_gym.strategies.s4.S4Constants` that the laws read (a named tuple is what numba
#: compiles attribute access on; the laws are the same functions)
S4Law = namedtuple("S4Law", ["n_min", "n_max", "tau_d", "varphi", "phi"])
#: what the compiled ET replay hands its laws as ``c`` (``strategies.s4.et_replay``): ``n_max``
#: and the row ``gam[0, 0]`` of :func:`~.periods.s4_tables`, which the slots' call
#: (``s4_law_call``'s compiled form) passes on whole
S4Row = namedtuple("S4Row", ["n_max", "table"])
#: columns of the S4-ET rings in ``HIST`` (slot ``k % H`` holds instant ``k``): the decoder's
#: ranges (BatchLoop's ``hist_range``), the encoder's (``enc_hist``) and whether ``t_k`` is
#: ``k = 0`` or a switching instant (``dec_switch_hist``, 1.0 / 0.0)
H_DEC_RANGE, H_ENC_RANGE, H_SWITCH = 0, 1, 2

# ---- the fused attacker rows (env_steps.attacker_step): the env's columns after the period's
# env int columns of I, after the period's (N_INT); the plan's: sigma(t_k), a switch exactly
# at t_k, the next switch event not yet applied, and the instants drawn + 1; the jammed
# periods in a row (the run of MaxLengthBudget and IntermittentBudget) and the delivered
# periods in a row (IntermittentBudget's sleep)
(LAST_ATT, JAMMING, DESYNC, ALLOWED, TERM, BLOCKED, JAM, WIDTH, PLANT, AT, EVP, JAM_RUN,
 JAM_SLEEP) = range(N_INT, N_INT + 13)
#: int columns of the fused attacker rows (the period's, then the env's)
N_INT_ENV = N_INT + 13
# env float columns of F, from the end of the period's (float_columns(n)["end"]): ||x(t_k)||,
# its log, the frequency and duration tokens, the time of the last switch at or before t_k,
# the key of the next switch event (a copy of EV_KEY[i, EVP] as a float, exact below 2^53: the
# kernel reads a row's events only when one is due), then the channel history
E_NORM, E_LOGN, E_TOKF, E_TOKD, E_LAST_T, E_NEXT, E_HIST = range(7)
#: the key of the unused entries of a row's switch events (larger than any instant's)
NO_EVENT = 2 ** 62

# fpar / ipar entries after the period's (s1_tables: 4 floats, 8 ints)
(F_TAU, F_TAU_D, F_T, F_N0, F_KAPPA, F_TOL, F_SCALE, F_SAT, F_DES, F_JAM, F_DIV, F_QCLIP,
 F_HORIZON, F_DWELL, F_LOGH, F_Q) = range(N_FP_PERIOD, N_FP_PERIOD + 16)
I_BUDGET, I_OBS, I_REWARD, I_HISTORY = range(N_IP_PERIOD, N_IP_PERIOD + 4)
#: ``ipar`` entries after the fused env's (:data:`I_HISTORY`): the strategy of the rows, S2's
#: ``n_max`` (Assumption "Maximum DoS attack interval", the premise the encoder checks), and
#: the attacker's longest attack ``n_max`` (:class:`~swq_gym.timing.MaxLengthBudget` or
#: :class:`~swq_gym.timing.IntermittentBudget`; 0: none) and shortest sleep ``n_min``
#: (``IntermittentBudget``; -1: none)
I_KIND, I_N_MAX, I_RUN_MAX, I_SLEEP_MIN = range(I_HISTORY + 1, I_HISTORY + 5)
#: strategy codes in ``ipar[I_KIND]``
KIND_S1, KIND_S2, KIND_S3, KIND_S4_TT, KIND_S4_ET = 0, 1, 2, 3, 4


# ---- the fused defender rows (env_steps.defender_step): the defender's own per-row state
# DF / DI and its parameters dpar / dipar (the rows and their twins are the attacker rows')
#: int columns of ``DI``: the demanded mode at t_k, the last lost and the last acknowledged
#: period (-1: none), a packet arrived since the last switch, the last packet arrived, the next
#: unused entry of the row's uniform draws ``U``, the plant mode over the last period, the mode
#: demanded at its start, whether the row switched / had its switch blocked / the twin stepped
D_DEMAND, D_LAST_LOSS, D_LAST_ACK, D_INFORMED, D_DELIVERED, D_UPTR, D_MODE, D_DEMAND_NOW, \
    D_SWITCHED, D_BLOCKED, D_TWIN_RAN = range(11)
N_DEF_INT = 11
#: float columns of ``DF``: the time of the last switch (-inf: the first switch need not wait)
D_LAST_SW = 0
N_DEF_FLOAT = 1
#: ``dpar``: the dwell threshold (features.dwell_threshold), tau_d, the reward weights, the
#: random opponent's probabilities, the full observation's state scale, the quadratic reward's
#: clip, then Q row-major
(DP_DWELL, DP_TAU_D, DP_STATE_W, DP_LAG_W, DP_SWITCH_COST, DP_SAT_PEN, DP_DIV_PEN, DP_P_START,
 DP_P_CONT, DP_SCALE, DP_CLIP, DP_Q) = range(12)
#: ``dipar``: the opponent's code and its integer parameters, the reward's state term, the
#: observation preset, the ACK (Network i), the ACKs observed, twinned (reward="excess")
(DI_OPP, DI_PERIOD, DI_DURATION, DI_OFFSET, DI_LEAD, DI_REWARD, DI_OBS, DI_ACK, DI_H,
 DI_TWINNED) = range(10)
#: opponent codes (swq_gym.envs.opponents): none, greedy (and max-duration-first), periodic,
#: random, switch-aware
OPP_NONE, OPP_GREEDY, OPP_PERIODIC, OPP_RANDOM, OPP_SWITCH_AWARE = range(5)
#: state terms of the defender's reward (DI_REWARD)
DR_GROWTH, DR_EXCESS, DR_QUADRATIC = range(3)
