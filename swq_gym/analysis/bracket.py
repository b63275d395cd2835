"""An upper bound on the damage any admissible attack can do, where a theorem certifies (issue 26).

The yardstick (:func:`swq_gym.adversary.yardstick.strongest`) is the strongest attack the project
*finds*; its damage is ``log(||x(t_K)|| / ||x(t_0)||)``. :func:`damage_bound` gives the other
side of the bracket: a number no admissible attack can exceed, so that the gap between the two is
what remains unknown.

**Strategy 3** (Lemma ``lemma5``, Theorem ``thm1_zero``). The quantizer is centred at the origin
and Lemma ``lemma5`` gives ``||x(t_k)|| <= E^e_k`` at every ``k`` (no saturation, equ_bound),
for every schedule inside its premises (at most one switch a period; no further switch in an
asynchronous stretch that started earlier: :func:`~swq_gym.strategies.origin.encoder_premise`).
Hence

    damage = log ||x(t_K)|| / ||x(t_0)|| <= log E^e_K / ||x(t_0)||
           = log(E_0 / ||x_0||) + sum_k log(factor of period k's case),

and the encoder's range evolves by (equ_Eke_zero) alone: a factor per period that depends only on
the case of Table ``Table:case`` (1-a, 1-b, 2-a, 2-b, 3/4, 5/6, 7/8), the plant mode after the
period and the controller mode, never on the state. The case is a function of a few bits (the
ACKs ``ACK_{t_k}``, ``ACK_{t_{k-1}}``, ``SY_{t_k}``, whether a stretch is fresh, the controller
mode), the switching signal (fixed) and the jams. So the largest ``E^e_K`` over every schedule
the budget admits is computed **exactly** by dynamic programming over (those bits, the budget's
own state): every admissible mask is one path, and states with the same future are merged by
keeping the largest ``log E``. The DP uses the strategy's own case functions
(:mod:`swq_gym.strategies.origin`: ``synchronous``, ``encoder_case``, ``encoder_premise``,
``first_lost``, ``fresh_after``), its own law (:meth:`S3Encoder.law` called once per case with
``E = 1``, so the factors are the law's) and the budget's own per-period laws
(:meth:`~swq_gym.timing.Budget.allowed_with`, :meth:`~swq_gym.timing.Budget.advance_with`):
nothing is re-derived here, and the admissible set is exactly the one the searches use.

Inequalities used: (1) Lemma ``lemma5``, ``||x(t_k)|| <= E^e_k`` (needs valid decay constants
``||(hat A_p^cl)^k|| <= rho-hat lambda-hat^k``, ``||(hat A_p^d)^k|| <= xi-hat eta-hat^k``, which
the project's computed and designed constants are, and the lemma's premises per period); (2) the
range at ``t_K`` is the delivered-case value of period ``K - 1`` (``x(t_K)`` does not depend on
packet ``K``; the lost-case value is larger: Case 4 ``Upsilon-hat xi-tilde >= Upsilon^3``, Case 5
``>= Upsilon^4``); (3) nothing else: the maximum over schedules is exact, not estimated.

The theorem's own closed form (the proof of ``thm1_zero``: ``E_k <= c d^{t_k - t_0} E_0``, with
``N_sigma``, ``n`` and ``|Xi-bar|`` at their maxima) is computed next to it
(:attr:`Bound.closed_form`): it is the paper's estimate, and where it falls *below* the exact
maximum of the range law it is not a bound (:attr:`Bound.notes` says so).

**Strategy 1 with Corollary 1** (``S1-cor``): no bound (``value=None``), because none follows from
the corollary's proof: the quantizer is centred at the prediction ``x^{e*}_k``, so no saturation
gives only ``||x(t_k)|| <= E^e_k + ||x^{e*}_k||``, and the range law bounds the first term alone.
The proof bounds ``||x(t_{s+1})||`` by ``rho_p lambda_p^{n~ - n^} xi_pq eta_pq^{n^}
||x(t_s)||`` plus two sums of ``E^e`` terms whose coefficients it only calls "bounded", and it
concludes ``E^e_k -> 0`` "by repeating the proof of Lemma lemme3" with no rate for the
corollary's laws; its per-instant steps (equ_clo_sy_2, equ_clo_asy_2) use ``lambda_p`` and
``eta_pq`` per period where only ``rho lambda^k`` over a whole stretch is a valid bound. A
number would need a new argument (e.g. a joint recursion on ``(||x||, E)`` in the norm
``sup_j ||(A_p^d)^j x|| / lambda_p^j``), which is not the theorem's and is not done here.

Other strategies: no bound from this module (their theorems are not certified in the studied
settings; :data:`NO_BOUND` says why for each).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import OptionError, check_kwargs
from ..model import SwitchedSystem
from ..strategies import build as build_strategy
from ..strategies import spec as strategy_spec
from ..strategies.base import inf_norm
from ..strategies.origin import (
    StepInfo,
    encoder_case,
    encoder_premise,
    first_lost,
    fresh_after,
    synchronous,
)
from ..systems import resolve
from ..timing import Budget, FrequencyDurationBudget, IntermittentBudget, SwitchingSignal
from .conditions import option_defaults, s3_values

__all__ = ["NO_BOUND", "Bound", "damage_bound"]

#: Why no bound is derived for a strategy (module docstring).
NO_BOUND = {
    "S1-cor": (
        "no bound follows from Corollary coro1: the quantizer is centred at the prediction "
        "x^{e*}_k, so no saturation gives only ||x(t_k)|| <= E^e_k + ||x^{e*}_k|| and the "
        "range law bounds the first term alone; the corollary's proof bounds ||x(t_{s+1})|| "
        "by rho_p lambda_p^(n~-n^) xi_pq eta_pq^n^ ||x(t_s)|| plus sums of E^e terms whose "
        "coefficients it calls 'bounded' without a value, and gives E^e_k -> 0 with no rate; "
        "its per-instant steps (equ_clo_sy_2, equ_clo_asy_2) apply lambda_p and eta_pq per "
        "period where only rho lambda^k over a whole stretch is valid"),
    "S1": ("no bound derived: Theorem thm1's quantizer is centred at the prediction (the "
           "same gap as Corollary coro1), and thm1 is certified in no studied setting"),
    "S2": ("no bound derived: Theorem thm1_ori is certified in no studied setting, and its "
           "Lemma lemma4 laws (Psi, n_max) are not covered by this module"),
    "S4-TT": ("no bound derived: Strategy 4 has no ACK, so its range law does not follow the "
              "attack; not covered by this module"),
    "S4-ET": ("no bound derived: Strategy 4 has no ACK, so its range law does not follow the "
              "attack; not covered by this module"),
}

#: The settings :func:`damage_bound` accepts (beyond the positional arguments).
SETTING_KEYS = {"N", "x0", "E0", "options", "tau_d", "max_states"}


@dataclass
class Bound:
    """An upper bound on ``log(||x(t_K)|| / ||x(t_0)||)`` over every admissible attack.

    ``value``: the bound (None: no bound, :attr:`derivation` says why); ``derivation``: how it
    was obtained, every inequality used; ``premises``: what an attack must keep for it to hold;
    ``method``: ``"dp"`` (exact maximum of the range law by dynamic programming) or ``None``;
    ``closed_form``: the theorem's own estimate (the proof of ``thm1_zero``), for comparison;
    ``attack_free``: the same bound for the schedule with no jam (its range law's value);
    ``states``: the largest number of DP states at one period; ``notes``: findings;
    ``extras["range_maximiser"]``: a schedule (per-period jams) whose range at ``t_K`` attains
    the bound (an attack in its own right: its damage is a lower bound on the worst case)."""

    value: float | None
    derivation: str
    premises: tuple[str, ...]
    method: str | None = None
    closed_form: float | None = None
    attack_free: float | None = None
    states: int = 0
    notes: list[str] = field(default_factory=list)
    extras: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        extras = {k: (v.astype(int).tolist() if isinstance(v, np.ndarray) else v)
                  for k, v in self.extras.items()}
        return {"value": self.value, "derivation": self.derivation,
                "premises": list(self.premises), "method": self.method,
                "closed_form": self.closed_form, "attack_free": self.attack_free,
                "states": self.states, "notes": list(self.notes), **extras}


def _factor_table(enc: Any, m: int) -> tuple[np.ndarray, np.ndarray]:
    """``log`` of (equ_Eke_zero)'s factors, ``[case, p, q, first_sync, first_lost]`` -> (if
    packet ``k+1`` is delivered, if it is lost), read from the strategy's own law
    (:meth:`S3Encoder.law` at ``E = 1``)."""
    fd = np.full((9, m, m, 2, 2), np.nan)
    fl = np.full((9, m, m, 2, 2), np.nan)
    for case in (1, 2, 3, 5, 7):
        for p in range(m):
            for q in range(m):
                for fs in (0, 1):
                    for fls in (0, 1):
                        enc.range = 1.0
                        d, lost = enc.law(StepInfo(0, case, p, q, bool(fs), bool(fls)))
                        with np.errstate(divide="ignore"):
                            fd[case, p, q, fs, fls] = np.log(float(d))
                            fl[case, p, q, fs, fls] = np.log(float(lost))
    return fd, fl


def _merge(rows: dict[str, np.ndarray], st: dict[str, np.ndarray]
           ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], np.ndarray]:
    """Rows with the same future (automaton bits, budget state to 1e-9, and the pending
    lost/delivered difference) merged: the largest ``log E`` kept (exact: such rows have the
    same set of admissible continuations and the same factors); a float budget state is taken
    at its largest member (they differ only by rounding; the larger is the more permissive).
    Also returns the row kept for each group (the best: its path attains the group's value)."""
    bits = ("q", "ack_now", "ack_prev", "sync_prev", "fresh")
    cols: list[np.ndarray] = [rows[b].astype(np.float64) for b in bits]
    gap = rows["v_l"] - rows["v_d"]
    cols.append(np.round(np.nan_to_num(gap, nan=-1e300, posinf=1e300, neginf=-1e300), 9))
    names = sorted(st)
    for nm in names:
        cols.append(np.round(np.nan_to_num(st[nm].astype(np.float64), nan=-1e300), 9))
    key = np.stack(cols, axis=1)
    uniq, inv = np.unique(key, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    n = uniq.shape[0]
    o = np.lexsort((-rows["v_d"], inv))  # by group, the best first
    first = o[np.concatenate(([0], np.flatnonzero(np.diff(inv[o])) + 1))]
    out = {b: rows[b][first] for b in bits}
    vd = np.full(n, -np.inf)
    np.maximum.at(vd, inv, rows["v_d"])
    out["v_d"] = vd
    out["v_l"] = vd + gap[first]
    st2 = {}
    for nm in names:
        a = st[nm]
        if np.issubdtype(a.dtype, np.floating):
            b = np.full(n, np.nan)
            np.fmax.at(b, inv, a)
            st2[nm] = b
        else:
            st2[nm] = a[first]
    return out, st2, first


def _s3_dp(system: SwitchedSystem, N: int, K: int, switching: SwitchingSignal,
           budget: Budget | None, options: dict[str, Any], max_states: int, attack: bool = True
           ) -> tuple[float, int, int, Any, np.ndarray]:
    """``(max log E_K / E_0, largest state count, branches dropped outside Lemma 5's
    premises, the encoder, a schedule attaining the maximum)``: the DP of the module
    docstring (``attack=False``: every packet delivered, the attack-free run through the same
    functions)."""
    enc, _, _ = build_strategy("S3", system, N, 1.0, **options)
    m, tau = system.n_modes, system.tau_s
    fd, fl = _factor_table(enc, m)
    mode_at, inside = switching.periods(tau, K)
    on_grid = switching.on_grid(tau, K)
    one = np.ones(1, dtype=bool)
    rows = {"q": np.array([enc.controller_mode], dtype=np.int64),
            "ack_now": one & bool(enc.ack_now), "ack_prev": one & bool(enc.ack_prev),
            "sync_prev": one & bool(enc.sync_prev), "fresh": one & bool(enc.fresh),
            "v_d": np.zeros(1), "v_l": np.zeros(1)}
    st = budget.init_state(1) if budget is not None else {}
    peak, dropped = 1, 0
    choices = (False, True) if attack else (False,)
    parents: list[np.ndarray] = []  # per period: each kept row's parent row and its jam
    jams: list[np.ndarray] = []
    for k in range(K):
        n_in = len(inside[k])
        mode_start = int(mode_at[k])
        mode_end = int(inside[k][-1][1]) if n_in else mode_start
        # branch: packet k delivered (jam False) or lost (jam True)
        R = rows["v_d"].size
        jam: np.ndarray = np.repeat(np.array(choices, dtype=bool), R)
        idx = np.tile(np.arange(R), len(choices))
        r = {k2: v[idx] for k2, v in rows.items()}
        s = {k2: v[idx] for k2, v in st.items()}
        parent = idx
        # period k-1 jammed (packet k-1 lost); nothing is jammed before t_0
        jamming = np.logical_not(r["ack_now"]) if k > 0 else np.zeros(idx.size, dtype=bool)
        if budget is not None:
            keep = np.flatnonzero(budget.allowed_with(s, jamming, tau) | ~jam)
            r = {k2: v[keep] for k2, v in r.items()}
            s = {k2: v[keep] for k2, v in s.items()}
            jam, jamming, parent = jam[keep], jamming[keep], parent[keep]
        B = jam.size
        full = np.ones(B, dtype=bool)
        value = np.where(jam, r["v_l"], r["v_d"])
        delivered = ~jam
        # acknowledge (Network i): the packet's mode reaches the controller if delivered
        q = np.where(delivered, mode_start, r["q"])
        ack_prev, ack_now = r["ack_now"], delivered
        # classify (Table Table:case) with the strategy's own functions, on arrays
        sync_next = full & synchronous(n_in, mode_start, q)
        case = np.asarray(encoder_case(sync_next, ack_now, r["sync_prev"]), dtype=np.int64)
        prem = full & encoder_premise(case, n_in, bool(on_grid[k]))
        fs = r["fresh"].astype(np.int64)
        fls = (full & first_lost(case, ack_prev, k)).astype(np.int64)
        fresh = full & fresh_after(ack_now, case)
        d = fd[case, mode_end, q, fs, fls]
        lo = fl[case, mode_end, q, fs, fls]
        if budget is not None:
            budget.advance_with(s, jam, jamming, tau)
        dropped += int(np.sum(~prem))
        sel = np.flatnonzero(prem)
        if sel.size == 0:
            raise OptionError(f"no schedule stays inside Lemma lemma5's premises at period {k}")
        rows = {"q": q[sel], "ack_now": ack_now[sel], "ack_prev": ack_prev[sel],
                "sync_prev": sync_next[sel], "fresh": fresh[sel],
                "v_d": value[sel] + d[sel], "v_l": value[sel] + lo[sel]}
        st = {k2: v[sel] for k2, v in s.items()}
        rows, st, first = _merge(rows, st)
        parents.append(parent[sel][first])
        jams.append(jam[sel][first])
        peak = max(peak, int(rows["v_d"].size))
        if peak > max_states:
            raise OptionError(f"the DP exceeds max_states = {max_states} states at period {k} "
                              f"({peak}); raise max_states")
    i = int(np.argmax(rows["v_d"]))
    mask = np.zeros(K, dtype=bool)
    for k in range(K - 1, -1, -1):  # back along the kept rows' parents
        mask[k] = bool(jams[k][i])
        i = int(parents[k][i])
    return float(np.max(rows["v_d"])), peak, dropped, enc, mask


def _s3_closed_form(system: SwitchedSystem, N: int, K: int, switching: SwitchingSignal,
                    budget: Budget | None, enc: Any) -> tuple[float | None, str]:
    """The proof of Theorem ``thm1_zero``: ``log E_K/E_0 <= N_sigma log(U~/U~2) + n log(U~1
    xi-bar/U~2) + (|Xi-bar|/tau_s) log(eta-bar/U~2) + K log U~2`` with ``N_sigma`` the
    switches in ``[t_0, t_K)`` (the signal's own count), ``n <= n0 + t_K/tau_D`` and
    ``|Xi-bar| <= kappa-bar + t_K/T-bar`` (``kappa-bar = kappa + tau_s (n0 + 1)``, ``1/T-bar =
    1/T + tau_s/tau_D``; a count with a negative coefficient taken at 0). ``None`` for a
    budget other than DoSF/DoSD (Example B's intermittent budget: read ``n_min``/``n_max`` as
    ``n0 = 0``, ``kappa = 0``, ``tau_D = (n_min + n_max) tau_s``, ``T = (n_min + n_max)/n_max``,
    as the paper does for Strategy 4)."""
    tau = system.tau_s
    if isinstance(budget, FrequencyDurationBudget):
        n0, kappa, tau_D, T = budget.n0, budget.kappa, budget.tau_D, budget.T
    elif isinstance(budget, IntermittentBudget):
        P = budget.n_min + budget.n_max
        n0, kappa, tau_D, T = 0.0, 0.0, P * tau, P / budget.n_max
    else:
        return None, "no closed form: the budget is neither DoSF/DoSD nor intermittent"
    opts = option_defaults("thm1_zero")
    opts.update(enc.c.options)
    v = s3_values(system, N, enc.c.decay, opts)
    Ut, U1t, U2t, xb, eb = (v["U_tilde"], v["U1_tilde"], v["U2_tilde"], v["xi_bar"],
                            v["eta_bar"])
    tK = K * tau
    n_sw = int(np.sum(np.asarray(switching.times) < tK - 1e-12))
    n_att = n0 + tK / tau_D
    kb = kappa + tau * (n0 + 1)
    xi_len = (kb + tK * (1.0 / T + tau / tau_D)) / tau
    terms = [(n_sw, math.log(Ut / U2t)), (n_att, math.log(U1t * xb / U2t)),
             (xi_len, math.log(eb / U2t))]
    val = sum(c * max(lg, 0.0) for c, lg in terms) + K * math.log(U2t)
    txt = (f"closed form of the proof of thm1_zero: N_sigma = {n_sw} switches, n <= n0 + "
           f"t_K/tau_D = {n_att:.4g} attacks, |Xi-bar|/tau_s <= {xi_len:.4g} periods; U~ = "
           f"{Ut:.6g}, U~1 = {U1t:.6g}, U~2 = {U2t:.6g}, xi-bar = {xb:.6g}, eta-bar = {eb:.6g}")
    return float(val), txt


def damage_bound(system: Any, strategy: str, K: int, switching: SwitchingSignal | None,
                 budget: Budget | None, **setting: Any) -> Bound:
    """An upper bound on the damage ``log(||x(t_K)|| / ||x(t_0)||)`` of every attack the
    ``budget`` admits over ``K`` periods on ``switching`` (module docstring).

    ``setting``: ``N`` (required), ``x0``, ``E0`` (as :func:`swq_gym.loop.simulate`),
    ``options`` (the strategy's, e.g. ``{"constants": "docs/designs/B/constants.json"}``),
    ``tau_d`` (the dwell time the theorem assumes: the signal must keep it), ``max_states``
    (the DP's limit, default 2,000,000). ``budget=None`` means no budget (every schedule is
    admissible), as in :class:`~swq_gym.adversary.attack.AttackSetting`; the attack-free run's
    bound is :attr:`Bound.attack_free`."""
    check_kwargs("damage_bound", setting, SETTING_KEYS)
    sysm = resolve(system)
    strategy_spec(strategy)  # an unknown name is an error that lists the known ones
    if isinstance(K, bool) or not isinstance(K, (int, np.integer)) or K < 1:
        raise OptionError(f"K must be a positive integer of periods, got {K!r}")
    K = int(K)
    if "N" not in setting:
        raise OptionError("damage_bound: the setting needs N (the quantization levels)")
    N = int(setting["N"])
    if budget is not None and not isinstance(budget, Budget):
        raise OptionError(f"budget must be a swq_gym.timing.Budget or None, got "
                          f"{type(budget).__name__}")
    sw = switching or SwitchingSignal(0, np.empty(0), np.empty(0, dtype=np.int64))
    if not isinstance(sw, SwitchingSignal):
        raise OptionError(f"switching must be a SwitchingSignal or None, got "
                          f"{type(sw).__name__}")
    tau_d = setting.get("tau_d")
    if tau_d is not None:
        sw.check_dwell(float(tau_d))
    options = dict(setting.get("options") or {})
    max_states = int(setting.get("max_states", 2_000_000))
    x0 = sysm.x0 if setting.get("x0") is None else \
        np.asarray(setting["x0"], dtype=np.float64).reshape(-1)
    if x0.shape != (sysm.n_x,):
        raise OptionError(f"x0 has shape {x0.shape}, expected ({sysm.n_x},)")
    x0n = float(inf_norm(x0))
    if not x0n > 0:
        raise OptionError("x0 = 0: the damage log(||x(t_K)|| / ||x0||) is undefined")
    E0 = x0n if setting.get("E0") is None else float(setting["E0"])
    if not (math.isfinite(E0) and E0 >= x0n):
        raise OptionError(f"E0 = {E0} must be finite and >= ||x0|| = {x0n} (Assumption "
                          f"initial)")
    premises = [f"{K} periods from t_0 on the given switching signal "
                f"({sw.n_switches} switches)"]
    if tau_d is not None:
        premises.append(f"dwell >= tau_d = {tau_d} s")
    premises.append("no budget: every schedule" if budget is None else f"the budget {budget!r}, checked "
                    "period by period as the searches do (Budget.allowed_with)")
    if strategy != "S3":
        why = NO_BOUND.get(strategy, f"no bound derived for strategy {strategy!r} (only "
                                     "Strategy 3 is covered)")
        return Bound(None, why, tuple(premises))
    premises.append("Lemma lemma5's premises per period (at most one switch inside a period; "
                    "none in an asynchronous stretch that started earlier); valid decay "
                    "constants")
    best, peak, dropped, enc, argmax = _s3_dp(sysm, N, K, sw, budget, options, max_states)
    free = _s3_dp(sysm, N, K, sw, None, options, max_states, attack=False)[0]
    off = math.log(E0 / x0n)
    value = off + best
    attack_free = off + free
    cf, cf_txt = _s3_closed_form(sysm, N, K, sw, budget, enc)
    closed = None if cf is None else off + cf
    notes = []
    if dropped:
        notes.append(f"{dropped} DP branches left Lemma lemma5's premises and were dropped: the "
                     "bound covers only the schedules inside them")
    if closed is not None and closed < value - 1e-9:
        notes.append(f"the theorem's closed form ({closed:.6g}) is below the exact maximum of "
                     f"the range law ({value:.6g}): the proof's estimate E_k <= c d^(t_k-t_0) "
                     "E_0 is not a bound here")
    derivation = (
        "Lemma lemma5: ||x(t_k)|| <= E^e_k (origin-centred, no saturation), so damage <= "
        "log(E_0/||x0||) + log(E^e_K/E_0); E^e evolves by (equ_Eke_zero), a factor per "
        "period by the case of Table Table:case; the largest E^e_K over every admissible "
        f"schedule is exact by DP over (ACKs, SY, Case 1-a/2-a flags, controller mode, budget "
        f"state): log(E_0/||x0||) = {off:.6g}, max log(E^e_K/E_0) = {best:.6g} "
        f"(attack-free {free:.6g}); up to {peak} DP states a period. " + cf_txt)
    return Bound(value, derivation, tuple(premises), "dp", closed, attack_free, peak, notes,
                 {"log_E0_over_x0": off, "max_log_range_growth": best,
                  "range_maximiser": argmax})
