"""The reproduction report: every number printed in the paper's simulation section, recomputed.

:func:`generate_report` writes ``docs/reproduction.md`` (never edit it by hand; the test
``tests/test_analysis_report.py`` regenerates it and compares). :func:`build_rows` gives the rows
as data, :func:`render_report` the Markdown text.

How a row is decided
--------------------
* A printed **number** reproduces when the computed value rounds to it (``|computed - printed|
  <= half a unit of its last printed digit``), or, for a value computed from the paper's printed
  decay constants (and printed ``b``), when the difference is within that half unit plus the
  first-order effect of rounding those inputs to their printed digits (each input moved by half a
  unit of its last digit, one at a time, the absolute changes summed). The row says which.
* A printed **claim** ("the conditions are fulfilled", "infeasible") is confirmed when the
  theorem's conditions, evaluated in code, give the same verdict. Claims are evaluated with the
  printed constants and with certified (computed) ones.
* A printed **decay pair** (``rho_1, lambda_1`` ...) is valid when ``||M^k|| <= c r^k`` holds for
  every ``k`` (:func:`swq_gym.bounds.check`).

Each row is first evaluated with the default readings (:data:`~swq_gym.analysis.conditions.
OPTIONS`); then every relevant option is switched, one at a time, to each other value, and a row
is added wherever that changes the number (or the verdict of a claim). A few named combinations
(e.g. the smallest possible ``a``) are added the same way. A number counts as reproduced when some
documented reading reproduces it; the summary also gives the count with the default readings.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .. import bounds, paper, systems
from ..model import SwitchedSystem
from ..strategies.decay import decay_constants
from .conditions import OPTIONS, THEOREMS, ConditionResult, check, default_params

__all__ = ["Row", "ReportSummary", "build_rows", "render_report", "generate_report",
           "PRINTED_DECIMALS"]

DEFAULT_PATH = "docs/reproduction.md"

PRINTED_DECIMALS: dict[str, dict[str, int]] = {
    "B": {"lambda_hat_1": 3, "lambda_hat_2": 2, "xi_hat_2": 1},
}
"""Digits after the point of the printed decay constants where they are not 4 (Example B prints
``0.375``, ``0.35``, ``0.1``); every other printed constant has 4."""


def _decimals_of(example: str, key: str) -> int:
    return PRINTED_DECIMALS.get(example, {}).get(key, 4)


def _decimals(s: str) -> int:
    s = s.strip()
    return len(s.split(".", 1)[1]) if "." in s else 0


# --------------------------------------------------------------------------- specs
Getter = Callable[[ConditionResult], float]


@dataclass(frozen=True)
class _Spec:
    example: str
    section: str
    quantity: str
    label: str
    printed: str
    kind: str  # "value" | "claim"
    strategy: str | None  # None: arithmetic on the settings
    get: Getter
    uses_decay: bool = True
    options: tuple[str, ...] = ()
    params: tuple[tuple[str, Any], ...] = ()
    variants: tuple[tuple[str, tuple[tuple[str, Any], ...], tuple[tuple[str, Any], ...]],
                    ...] = ()
    note: str = ""
    note_fn: Callable[[_Ctx], str] | None = None
    claim: bool = True  # what the paper claims (claims only)


@dataclass(frozen=True)
class Row:
    """One line of the report (see the module docstring)."""

    example: str
    section: str
    quantity: str
    label: str
    printed: str
    computed: str
    verdict: str
    reading: str
    note: str
    kind: str  # "value", "claim" or "decay"
    ok: bool
    primary: bool  # the default-reading row of its printed item
    key: str  # identifies the printed item (several rows may share it)


class _Ctx:
    """Evaluates theorems with memoisation (one report run)."""

    def __init__(self) -> None:
        self.cache: dict[Any, ConditionResult] = {}

    def run(self, example: str, strategy: str, constants: Any,
            options: Mapping[str, Any], params: Mapping[str, Any]) -> ConditionResult:
        key = None
        if isinstance(constants, str):
            key = (example, strategy, constants, tuple(sorted(options.items())),
                   tuple(sorted(params.items())))
            hit = self.cache.get(key)
            if hit is not None:
                return hit
        s = systems.get(example)
        r = check(s, strategy, constants, dict(options), **dict(params))
        if key is not None:
            self.cache[key] = r
        return r


def _c(name: str) -> Getter:
    return lambda r: float(r.constants[name])


def _d(name: str) -> Getter:
    return lambda r: float(r.derived[name])


def _holds(*labels: str) -> Getter:
    return lambda r: float(all(r.inequality(lb).holds for lb in labels))


def _passed(r: ConditionResult) -> float:
    return float(r.passed)


_THM1_ALL = ("gamma1_factor", "gamma_bar_m_min", "b", "reading", "tilde_A_columns",
             "tilde_B_columns", "eta_pq")
_SMALL_A = ("b = printed, kappa = n0 = 0 (a = N, the least a can be)", (("b", "printed"),),
            (("kappa", 0.0), ("n0", 0.0)))
_PRINTED_B_SMALL_A = (_SMALL_A,)
_MU1_VARIANTS = (
    _SMALL_A,
    ("b = printed, kappa = n0 = 0, tilde_A_columns = x", (("b", "printed"),
                                                          ("tilde_A_columns", "x")),
     (("kappa", 0.0), ("n0", 0.0))),
    ("b = printed, kappa = n0 = 0, tilde_B_columns = all", (("b", "printed"),
                                                            ("tilde_B_columns", "all")),
     (("kappa", 0.0), ("n0", 0.0))),
)


def _printed_con2(example: str) -> str:
    """equ_con2 evaluated on the paper's own printed nu, nu-hat, mu (Example A only prints the
    dwell bound)."""
    P = _PRINTED_S1[example]
    tau = systems.get(example).tau_s
    N_max = int(systems.get(example).paper_constants.get("N_max", 2))
    vals = []
    for p, q in ((0, 1), (1, 0)):
        pq = f"{p + 1}{q + 1}"
        nu, nuh = float(P[f"nu_{p + 1}"]), float(P[f"nu_hat_{p + 1}"])
        m1, m2, m3 = (float(P[f"mu{i}_{pq}"]) for i in (1, 2, 3))
        num = (N_max - 1) * math.log(nu / m3) - math.log(nuh * m2 * m1 / m3)
        vals.append(num / math.log(nu) * tau)
    return (f"equ_con2 on the paper's own printed nu, nu-hat, mu gives {max(vals):.4f} "
            f"(pairs 12, 21: {vals[0]:.4f}, {vals[1]:.4f})")


_PRINTED_S1: dict[str, dict[str, str]] = {
    "A": {"b": "0.2951", "nu_1": "0.9602", "nu_2": "0.9609", "nu_hat_1": "3.7377",
          "nu_hat_2": "2.8416", "mu1_12": "2.9589", "mu1_21": "2.7118", "mu2_12": "1.1940",
          "mu2_21": "0.6281", "mu3_12": "1.0216", "mu3_21": "1.0922"},
    "C": {"b": "0.3309", "nu_1": "0.9482", "nu_2": "0.9684", "nu_hat_1": "0.9703",
          "nu_hat_2": "1.0440", "mu1_12": "2.9589", "mu1_21": "2.1687", "mu2_12": "1.7930",
          "mu2_21": "1.7930", "mu3_12": "1.1879", "mu3_21": "1.2069"},
}


def _b_note(ctx: _Ctx, example: str) -> str:
    r = ctx.run(example, "S1", "paper", {}, {})
    G, N = r.constants["Gamma"], r.params["N"]
    return (f"b = (Gamma_bar/Gamma^N_max)^(tau_s/tau_d) N^(1/T_bar) Gamma/N >= Gamma/N = "
            f"{G / N:.4f} (Gamma_bar = {r.constants['Gamma_bar']:.4f} >= Gamma^N_max = "
            f"{G ** r.params['N_max']:.4f}, N^(1/T_bar) >= 1): the formula cannot give the "
            f"printed value. rho_p ||B_p^d|| + b < 1 needs b < {r.derived['b_max']:.4f} with "
            "the printed constants" + (" (no b > 0)" if r.derived["b_max"] <= 0 else ""))


def _cor_note(ctx: _Ctx, example: str, printed_c0: str) -> str:
    r = ctx.run(example, "S1-cor", "paper", {}, {})
    G, Gh = r.constants["Gamma"], r.constants["Gamma_hat"]
    logN = r.derived["equ_con1_1_log_N"]
    dw = r.derived["tau_d_min_equ_con2_1"]
    r2 = ctx.run(example, "S1-cor", "paper", {}, {"tau_d": dw})
    return (f"c0 = (N_max tau_s/tau_d) log(Gamma_hat/Gamma) + log Gamma with Gamma = {G:.4f}, "
            f"Gamma_hat = {Gh:.4f}: both terms are >= 0, so c0 > 0 for every tau_d (at the least "
            f"dwell time {dw:.4f} s: {r2.derived['equ_con1_1_constant']:.4f}); c0 - log N = "
            f"{r.derived['equ_con1_1_constant'] - logN:.4f} is not {printed_c0} either")


def _tauD_note(ctx: _Ctx, example: str, printed_c0: str) -> str:
    r = ctx.run(example, "S1-cor", "paper", {}, {})
    tau, T, logN = r.params["tau_s"], r.params["T"], r.derived["equ_con1_1_log_N"]
    den = 1.0 - 1.0 / T - float(printed_c0) / logN
    v = tau / den if den > 0 else math.inf
    return (f"from the printed form {printed_c0} + (1/T + tau_s/tau_D - 1) {logN:.4f} <= 0 at "
            f"T = {T:g}: tau_D >= {v:.4f} (a lower bound: more frequent attacks are harder); with "
            f"the computed c0 no tau_D satisfies equ_con1_1 at T = {T:g}")


def _note(fn: Callable[..., str], *args: Any) -> Callable[[_Ctx], str]:
    """A note computed at report time: ``fn(ctx, *args)``."""
    return lambda ctx: fn(ctx, *args)


def _specs() -> list[_Spec]:
    S: list[_Spec] = []
    for ex in ("A", "C"):
        P = _PRINTED_S1[ex]
        sec = "Strategy 1 (Theorem thm1, Lemma lemme3)"
        gam = {"A": "1.1541", "C": "1.2393"}[ex]
        S.append(_Spec(ex, sec, "Gamma = max_p ||e^{A_p tau_s}|| (the bound N > Gamma)",
                       "thm1, table5", gam, "value", "S1", _c("Gamma"), uses_decay=False))
        S.append(_Spec(ex, sec, "b", "lemme3, equ_con1", P["b"], "value", "S1", _c("b"),
                       uses_decay=False, options=("gamma1_factor", "gamma_bar_m_min"),
                       note_fn=_note(_b_note, ex)))
        for name, sym in (("nu", "nu_{p}"), ("nu_hat", "nu-hat_{p}")):
            for p in (1, 2):
                key = f"{name}_{p}"
                S.append(_Spec(ex, sec, sym.format(p=p), "thm1", P[key], "value", "S1",
                               _c(key), options=("b",)))
        for i in (1, 2, 3):
            for pq in ("12", "21"):
                key = f"mu{i}_{pq}"
                opts: tuple[str, ...] = ("b", "tilde_B_columns", "reading", "eta_pq")
                variants: tuple[Any, ...] = ()
                note = ""
                if i == 1:
                    opts = ("b",)
                    variants = _MU1_VARIANTS
                    note = ("mu^1 depends on a = N^(kappa_bar/tau_s), kappa_bar = kappa + tau_s "
                            f"(n0 + 1); the paper prints neither kappa nor n0 (defaults: kappa = "
                            f"{paper.KAPPA_DEFAULT} s, n0 = {paper.N0_DEFAULT})")
                S.append(_Spec(ex, sec, f"mu^{i}_{pq}", "thm1", P[key], "value", "S1", _c(key),
                               options=opts, variants=variants, note=note))
        if ex == "A":
            S.append(_Spec(ex, sec, "least dwell time of equ_con2", "equ_con2", "2.5948",
                           "value", "S1", _d("tau_d_min_equ_con2"), options=_THM1_ALL,
                           variants=_PRINTED_B_SMALL_A,
                           note_fn=_note(lambda _ctx, ex: _printed_con2(ex), "A")))
        S.append(_Spec(ex, sec, "N = 3, tau_d = 5.9, tau_D = 1.2, T = 1.5 fulfil equ_con1 and "
                       "equ_con2", "thm1", "fulfilled", "claim", "S1",
                       _holds("equ_con1", "equ_con2"), options=_THM1_ALL,
                       variants=_PRINTED_B_SMALL_A))
        S.append(_Spec(ex, sec, "the same setting satisfies Theorem thm1 (all its conditions)",
                       "thm1", "satisfied", "claim", "S1", _passed, options=_THM1_ALL,
                       variants=_PRINTED_B_SMALL_A))
        # Corollary 1
        sec = "Corollary 1 (coro1), switches at sampling instants"
        dw, c0, tD = {"A": ("2.0429", "-0.8910", "0.0420"), "C": ("2.8382", "-0.7849",
                                                                  "0.1242")}[ex]
        S.append(_Spec(ex, sec, "least dwell time of equ_con2_1", "equ_con2_1", dw, "value",
                       "S1-cor", _d("tau_d_min_equ_con2_1"), options=("eta_pq",)))
        S.append(_Spec(ex, sec, "constant c0 of equ_con1_1 at N = 3 (printed form c0 + (1/T + "
                       "tau_s/tau_D - 1) log N <= 0)", "equ_con1_1", c0, "value", "S1-cor",
                       _d("equ_con1_1_constant"), uses_decay=False,
                       options=("gamma_hat_pairs",),
                       note_fn=_note(_cor_note, ex, c0)))
        S.append(_Spec(ex, sec, "log N at N = 3 in equ_con1_1", "equ_con1_1", "1.0986", "value",
                       "S1-cor", _d("equ_con1_1_log_N"), uses_decay=False))
        direction = (f"printed: tau_D >= {tD}" if ex == "A" else
                     f"printed as tau_D <= {tD}; the condition bounds tau_D from below")
        S.append(_Spec(ex, sec, f"least tau_D at T = 1.1 ({direction})",
                       "equ_con1_1", tD, "value", "S1-cor", _d("tau_D_min"), uses_decay=False,
                       options=("gamma_hat_pairs",),
                       note_fn=_note(_tauD_note, ex, c0)))
        S.append(_Spec(ex, sec, f"T = 1.1 with tau_D = {tD} (and tau_d = 5.9) is feasible",
                       "coro1", "feasible", "claim", "S1-cor", _passed,
                       options=("gamma_hat_pairs", "eta_pq"), params=(("tau_D", float(tD)),)))
        # Strategy 2
        sec = "Strategy 2 (Theorem thm1_ori)"
        S2_OPTS = ("psi_l_min", "lambda4", "lambda5_mode", "lambda6_reading")
        nb, dwo = {"A": ("119.4795", "4.4913"), "C": ("39.5517", "4.5123")}[ex]
        S.append(_Spec(ex, sec, "N bound max_p rho_p ||B_p^d|| / (1 - lambda_p)", "thm1_ori",
                       nb, "value", "S2", _c("N_bound")))
        S.append(_Spec(ex, sec, "least dwell time of equ_con2_origin", "equ_con2_origin", dwo,
                       "value", "S2", _d("tau_d_min_equ_con2_origin"),
                       options=("tilde_A_columns", "reading", "eta_pq")))
        if ex == "C":
            for what, key, pr in (("coefficient of 1/tau_D", "equ_con1_origin_coef_tau_D",
                                   "0.1071"),
                                  ("coefficient of 1/T", "equ_con1_origin_coef_T", "0.3208")):
                S.append(_Spec(ex, sec, f"equ_con1_origin {what} (printed for tau_d = 4.6 and "
                               "again for 9)", "equ_con1_origin", pr, "value", "S2", _d(key),
                               options=S2_OPTS))
            S.append(_Spec(ex, sec, "equ_con1_origin right-hand side at tau_d = 4.6",
                           "equ_con1_origin", "-0.1600", "value", "S2",
                           _d("equ_con1_origin_rhs"), options=S2_OPTS,
                           params=(("tau_d", 4.6),)))
            S.append(_Spec(ex, sec, "equ_con1_origin is infeasible at tau_d = 4.6 (right-hand "
                           "side < 0)", "equ_con1_origin", "infeasible", "claim", "S2",
                           lambda r: float(r.derived["equ_con1_origin_rhs"] < 0),
                           options=S2_OPTS, params=(("tau_d", 4.6),)))
            S.append(_Spec(ex, sec, "equ_con1_origin right-hand side at tau_d = 9",
                           "equ_con1_origin", "0.0627", "value", "S2",
                           _d("equ_con1_origin_rhs"), options=S2_OPTS))
        pt = paper.SETTINGS[(ex, "S2")]
        S.append(_Spec(ex, sec, f"tau_d = {pt['tau_d']:g}, tau_D = {pt['tau_D']:g}, T = "
                       f"{pt['T']:g} satisfy equ_con1_origin", "equ_con1_origin", "satisfied",
                       "claim", "S2", _holds("equ_con1_origin"), options=S2_OPTS))
        S.append(_Spec(ex, sec, f"N = {pt['N']} with that setting satisfies Theorem thm1_ori "
                       "(all its conditions)", "thm1_ori", "satisfied", "claim", "S2", _passed,
                       options=S2_OPTS + ("tilde_A_columns", "reading", "eta_pq")))
        S.append(_Spec(ex, sec, "total duration of n_max = 18 attacked periods (s)",
                       "Assumption max. DoS interval", {"A": "0.9", "C": "1.8"}[ex], "value",
                       "S2", lambda r: r.params["n_max"] * r.params["tau_s"], uses_decay=False))
        S.append(_Spec(ex, sec, "average attack length tau_D / T (s)", "DoSF, DoSD", "0.5",
                       "value", "S2", lambda r: r.params["tau_D"] / r.params["T"],
                       uses_decay=False))
        if ex == "A":
            S.append(_Spec(ex, sec, "tau_D / T in sampling periods", "DoSF, DoSD", "10",
                           "value", "S2",
                           lambda r: r.params["tau_D"] / r.params["T"] / r.params["tau_s"],
                           uses_decay=False))
        # Strategy 3
        sec = "Strategy 3 (Theorem thm1_zero)"
        S3_OPTS = ("hat_A_pq", "upsilon3", "upsilon4", "upsilon_tilde_pairs")
        S.append(_Spec(ex, sec, "N bound max_p rho-hat_p ||hat B_p^d K_p|| / (1 - lambda-hat_p)",
                       "thm1_zero", {"A": "29.2091", "C": "20.6266"}[ex], "value", "S3",
                       _c("N_bound")))
        pt = paper.SETTINGS[(ex, "S3")]
        S.append(_Spec(ex, sec, f"N = {pt['N']}, tau_d = {pt['tau_d']:g}, tau_D = "
                       f"{pt['tau_D']:g}, T = {pt['T']:g} satisfy Theorem thm1_zero",
                       "thm1_zero", "satisfied", "claim", "S3", _passed, options=S3_OPTS))
    # Example B
    sec = "Strategy 3 (Theorem thm1_zero)"
    S.append(_Spec("B", sec, "N bound max_p rho-hat_p ||hat B_p^d K_p|| / (1 - lambda-hat_p)",
                   "thm1_zero", "2.1153", "value", "S3", _c("N_bound"),
                   note="tau_s = 0.1 (not printed; the value that reproduces this bound)"))
    S.append(_Spec("B", sec, "N = 3, tau_d = 2, n_min = 10, n_max = 4 satisfy Theorem thm1_zero",
                   "thm1_zero", "satisfied", "claim", "S3", _passed,
                   options=("hat_A_pq", "upsilon3", "upsilon4", "upsilon_tilde_pairs"),
                   note="tau_D, T are not printed for Example B: tau_D = (n_min + n_max) tau_s "
                        "= 1.4 s, T = (n_min + n_max)/n_max = 3.5, as the paper maps the "
                        "intermittent budget for Strategy 4"))
    S.append(_Spec("B", "Strategy 4, time-triggered (Theorem thm_time)", "the same setting "
                   "satisfies Theorem thm_time (equ_DoS)", "thm_time", "satisfied", "claim",
                   "S4-TT", _passed, options=("switch_term",)))
    S.append(_Spec("B", "Strategy 4, event-triggered (Theorem thm1_ET)", "the same setting "
                   "satisfies Theorem thm1_ET (equ_DoS2, n_max < n_min)", "thm1_ET",
                   "satisfied", "claim", "S4-ET", _passed, options=("phi_l_max",)))
    return S


# --------------------------------------------------------------------------- evaluation
def _fmt_value(v: float, dec: int) -> str:
    if not math.isfinite(v):
        return "inf (none)" if v > 0 else str(v)
    if abs(v) >= 1e5:
        return f"{v:.4g}"
    return f"{v:.{max(dec, 4)}f}"


def _compare(printed: str, v: float, tol_in: float) -> tuple[bool, str]:
    if not math.isfinite(v):
        return False, "no"
    p = float(printed)
    half = 0.5 * 10.0 ** (-_decimals(printed))
    diff = abs(v - p)
    if diff <= half * (1 + 1e-9) + 1e-12:
        return True, "yes"
    if math.isfinite(tol_in) and diff <= half + tol_in:
        return True, f"yes, within the rounding of the printed inputs (+-{tol_in:.2g})"
    return False, f"no (off by {v - p:+.4g})"


def _input_tolerance(ctx: _Ctx, sp: _Spec, opts: Mapping[str, Any],
                     params: Mapping[str, Any], v0: float) -> float:
    """First-order effect on the value of rounding the printed inputs to their digits."""
    if not math.isfinite(v0) or sp.strategy is None:
        return 0.0
    s = systems.get(sp.example)
    keys = [k for k in s.paper_constants if k not in ("b", "N_max")]
    base = {k: float(s.paper_constants[k]) for k in keys}
    tol = 0.0
    for k in keys:
        h = 0.5 * 10.0 ** (-_decimals_of(sp.example, k))
        worst = 0.0
        for sign in (1.0, -1.0):
            vals = dict(base)
            vals[k] = base[k] + sign * h
            try:
                r = check(s, sp.strategy, vals, dict(opts), **dict(params))
                worst = max(worst, abs(sp.get(r) - v0))
            except ValueError:
                return math.inf
        tol += worst
    if opts.get("b") == "printed":
        b = float(s.paper_constants["b"])
        worst = 0.0
        for sign in (1.0, -1.0):
            o2 = dict(opts)
            o2["b"] = b + sign * 0.5e-4
            r = check(s, sp.strategy, base, o2, **dict(params))
            worst = max(worst, abs(sp.get(r) - v0))
        tol += worst
    return tol if math.isfinite(tol) else math.inf


def _reading_text(constants: str | None, opts: Mapping[str, Any], params: Mapping[str, Any],
                  name: str | None = None) -> str:
    parts = [f"constants={constants}"] if constants else []
    if name:
        parts.append(name)
    else:
        parts += [f"{k}={v}" for k, v in opts.items()]
        parts += [f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
                  for k, v in params.items()]
    if not opts and not params and not name:
        parts.append("default readings")
    return "; ".join(parts)


def _m(x: float) -> str:
    """A margin for the text: tiny ones (an equality up to rounding) as 0."""
    return "0 (equality)" if abs(x) < 1e-12 else f"{x:+.4g}"


def _claim_computed(r: ConditionResult, sp: _Spec, v: float) -> str:
    if sp.get is _passed:
        if r.passed:
            return "all conditions hold"
        return "fails: " + "; ".join(
            f"{i.label} (margin {_m(i.margin)})" for i in r.inequalities if not i.holds)
    if "infeasible" in sp.quantity:
        rhs = r.derived["equ_con1_origin_rhs"]
        return f"{'infeasible' if v else 'feasible'} (right-hand side {rhs:+.4f})"
    labels = [lb for lb in ("equ_con1", "equ_con2", "equ_con1_origin")
              if re.search(rf"\b{lb}\b", sp.quantity)]
    bits = [f"{lb} margin {_m(r.inequality(lb).margin)}" for lb in labels]
    return ("holds" if v else "does not hold") + (" (" + ", ".join(bits) + ")" if bits else "")


def build_rows(ctx: _Ctx | None = None) -> list[Row]:
    """Every row of the report, in order (examples A, B, C; printed constants first)."""
    ctx = ctx or _Ctx()
    rows: list[Row] = []
    specs = _specs()
    for ex in ("A", "B", "C"):
        rows += _decay_rows(ex)
        for sp in (x for x in specs if x.example == ex):
            rows += _rows_of(ctx, sp)
    return rows


def _rows_of(ctx: _Ctx, sp: _Spec) -> list[Row]:
    assert sp.strategy is not None
    theorem = THEOREMS[sp.strategy]
    params = dict(sp.params)
    out: list[Row] = []
    key = f"{sp.example}|{sp.section}|{sp.quantity}"
    note = sp.note
    if sp.note_fn is not None:
        extra = sp.note_fn(ctx)
        note = f"{note}; {extra}" if note else extra
    alts: list[tuple[str | None, dict[str, Any], dict[str, Any]]] = []
    for opt in sp.options:
        spec = OPTIONS[theorem][opt]
        for val in spec.allowed or ():
            if val != spec.default:
                alts.append((None, {opt: val}, {}))
    for vname, vo, vp in sp.variants:
        alts.append((vname, dict(vo), dict(vp)))
    if sp.kind == "value":
        src = "paper" if sp.uses_decay else None
        cst = "paper"
        r0 = ctx.run(sp.example, sp.strategy, cst, {}, params)
        v0 = sp.get(r0)
        dec = _decimals(sp.printed)
        tol = _input_tolerance(ctx, sp, {}, params, v0) if sp.uses_decay else 0.0
        ok, verdict = _compare(sp.printed, v0, tol)
        n = note
        if sp.uses_decay:
            rc = ctx.run(sp.example, sp.strategy, "computed", {}, params)
            cv = sp.get(rc)
            n = (f"with certified constants: {_fmt_value(cv, dec)}" + (f"; {note}" if note
                                                                        else ""))
        shown = {_fmt_value(v0, dec)}
        out.append(Row(sp.example, sp.section, sp.quantity, sp.label, sp.printed,
                       _fmt_value(v0, dec), verdict, _reading_text(src, {}, {}), n, "value", ok,
                       True, key))
        for name, o, pr in alts:
            try:
                r = ctx.run(sp.example, sp.strategy, cst, o, {**params, **pr})
            except ValueError as exc:
                out.append(Row(sp.example, sp.section, sp.quantity, sp.label, sp.printed,
                               "n/a", "no", _reading_text(src, o, pr, name), str(exc),
                               "value", False, False, key))
                continue
            v = sp.get(r)
            txt = _fmt_value(v, dec)
            if txt in shown:
                continue
            shown.add(txt)
            t = _input_tolerance(ctx, sp, o, {**params, **pr}, v) if sp.uses_decay else 0.0
            ok2, verdict2 = _compare(sp.printed, v, t)
            out.append(Row(sp.example, sp.section, sp.quantity, sp.label, sp.printed, txt,
                           verdict2, _reading_text(src, o, pr, name), "", "value", ok2, False,
                           key))
        return out
    # claims: printed and certified constants
    for cst in ("paper", "computed"):
        try:
            r0 = ctx.run(sp.example, sp.strategy, cst, {}, params)
        except ValueError as exc:
            out.append(Row(sp.example, sp.section, sp.quantity, sp.label, sp.printed, "n/a",
                           "cannot be evaluated", _reading_text(cst, {}, {}), str(exc),
                           "claim", False, cst == "paper", key + "|" + cst))
            continue
        v0 = sp.get(r0)
        ok0 = bool(v0) == sp.claim
        out.append(Row(sp.example, sp.section, sp.quantity, sp.label, sp.printed,
                       _claim_computed(r0, sp, v0), "yes" if ok0 else "no",
                       _reading_text(cst, {}, {}), note if cst == "paper" else "", "claim", ok0,
                       True, key + "|" + cst))
        for name, o, pr in alts:
            try:
                r = ctx.run(sp.example, sp.strategy, cst, o, {**params, **pr})
            except ValueError:
                continue
            v = sp.get(r)
            if bool(v) == bool(v0):
                continue
            ok = bool(v) == sp.claim
            out.append(Row(sp.example, sp.section, sp.quantity, sp.label, sp.printed,
                           _claim_computed(r, sp, v), "yes" if ok else "no",
                           _reading_text(cst, o, pr, name), "", "claim", ok, False,
                           key + "|" + cst))
    return out


def _decay_values(s: SwitchedSystem) -> dict[str, float]:
    """The certified decay constants by paper name (``rho_1``, ``xi_12``, ``eta_hat_2`` ...)."""
    d = decay_constants(s, "computed")
    attr = {"rho": d.rho, "lambda": d.lam, "xi": d.xi, "eta": d.eta, "rho_hat": d.rho_hat,
            "lambda_hat": d.lam_hat, "xi_hat": d.xi_hat, "eta_hat": d.eta_hat}
    out: dict[str, float] = {}
    m = s.n_modes
    for name, arr in attr.items():
        if arr.ndim == 1:
            out.update({f"{name}_{p + 1}": float(arr[p]) for p in range(m)})
        else:
            out.update({f"{name}_{p + 1}{q + 1}": float(arr[p, q]) for p in range(m)
                        for q in range(m) if p != q})
    return out


def _decay_rows(example: str) -> list[Row]:
    s: SwitchedSystem = systems.get(example)
    sb = bounds.system_bounds(s, constants="paper")
    comp = _decay_values(s)
    out = []
    sec = "Printed decay constants (Sec. Closed-loop System; bounds.check)"
    for e in sb.entries:
        if e.source != "paper" or e.check is None:
            continue
        k1, k2 = e.paper_keys
        printed = (f"{e.c_name} = {e.c:.{_decimals_of(example, k1)}f}, "
                   f"{e.r_name} = {e.r:.{_decimals_of(example, k2)}f}")
        ch = e.check
        if ch.holds:
            computed = "holds for all k" if ch.certified_all_k else \
                f"holds for k <= {ch.k_checked}"
        else:
            computed = (f"fails first at k = {ch.first_failing_k}: ||M^k|| = "
                        f"{ch.norm_at_failure:.4g} > {ch.bound_at_failure:.4g}")
            if ch.below_spectral_radius:
                computed += (f"; {e.r_name} is below the spectral radius "
                             f"{ch.spectral_radius:.4f}: no {e.c_name} can rescue it")
            elif ch.least_c is not None:
                computed += f"; the least valid {e.c_name} at this rate is {ch.least_c:.4f}"
        note = (f"certified by swq-gym: {e.c_name} = {comp[e.c_name]:.4f}, {e.r_name} = "
                f"{comp[e.r_name]:.4f}")
        if e.note:
            note += f"; {e.note}"
        out.append(Row(example, sec, f"||({e.matrix})^k|| <= {e.c_name} {e.r_name}^k",
                       "Sec. Closed-loop, Appendix", printed, computed,
                       "valid" if ch.holds else "INVALID", "as printed (matrices as-printed)",
                       note, "decay", ch.holds, True, f"{example}|decay|{e.c_name}"))
    return out


# --------------------------------------------------------------------------- summary, render
@dataclass(frozen=True)
class ReportSummary:
    """Counts of the report (computed from its rows)."""

    numbers: int
    reproduced: int
    reproduced_default: int
    claims: int
    confirmed_paper: int
    confirmed_computed: int
    decay_pairs: int
    decay_valid: int
    not_reproduced: tuple[tuple[str, str, str, str], ...]  # (example, quantity, paper, computed)
    path: str = ""

    def statement(self) -> str:
        return (f"{self.reproduced} of {self.numbers} printed numbers reproduce "
                f"({self.reproduced_default} with the default readings)")


def summarize(rows: list[Row]) -> ReportSummary:
    by_key: dict[str, list[Row]] = {}
    for r in rows:
        by_key.setdefault(r.key, []).append(r)
    vals = [v for v in by_key.values() if v[0].kind == "value"]
    claims = [v for v in by_key.values() if v[0].kind == "claim"]
    decay = [v for v in by_key.values() if v[0].kind == "decay"]
    reproduced = sum(any(r.ok for r in v) for v in vals)
    default = sum(v[0].ok for v in vals)
    nr = tuple((v[0].example, v[0].quantity, v[0].printed, v[0].computed) for v in vals
               if not any(r.ok for r in v))
    cp = sum(v[0].ok for v in claims if v[0].key.endswith("|paper"))
    cc = sum(v[0].ok for v in claims if v[0].key.endswith("|computed"))
    n_claims = sum(1 for v in claims if v[0].key.endswith("|paper"))
    return ReportSummary(len(vals), reproduced, default, n_claims, cp, cc, len(decay),
                         sum(v[0].ok for v in decay), nr)


def _cell(s: str) -> str:
    return s.replace("|", "\\|").replace("\n", " ")


def _table(rows: list[Row]) -> list[str]:
    out = ["| quantity | label | paper's value | computed | reproduces? | reading used | note |",
           "|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append("| " + " | ".join(_cell(x) for x in (
            r.quantity, r.label, r.printed, r.computed, r.verdict, r.reading, r.note)) + " |")
    return out


def _readings_section() -> list[str]:
    out = ["## Readings", "",
           "Defaults first; every row above was also evaluated with each other value of the "
           "options relevant to it, one at a time, and a row was added where that changes the "
           "result. docs/paper-mapping.md (section \"Theorem conditions\") gives the reasons.",
           ""]
    for theorem, specs in OPTIONS.items():
        strat = [s for s, t in THEOREMS.items() if t == theorem][0]
        out.append(f"* **{theorem}** ({strat}):")
        for name, o in specs.items():
            allowed = ", ".join(str(a) for a in (o.allowed or ()))
            extra = " or a number" if o.number else ""
            out.append(f"  * `{name}` = `{o.default}` (allowed: {allowed}{extra}): {o.doc}")
    return out


def _settings_section() -> list[str]:
    out = ["## Settings evaluated", "",
           "The paper's settings (swq_gym/paper.py). kappa and n0 of Assumptions DoSF/DoSD are "
           f"never printed: kappa = {paper.KAPPA_DEFAULT} s and n0 = {paper.N0_DEFAULT} are "
           "used where a condition needs them (only Theorem thm1's a = N^(kappa_bar/tau_s)).", "",
           "| example | strategy | theorem | parameters |", "|---|---|---|---|"]
    for (ex, st) in paper.SETTINGS:
        pr = default_params(systems.get(ex), st)
        txt = ", ".join(f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}"
                        for k, v in pr.items())
        out.append(f"| {ex} | {st} | {THEOREMS[st]} | {txt} |")
    return out


def _allowable_section() -> list[str]:
    from .feasibility import allowable_table

    out = ["## Allowable DoS attack and switching signal parameters, regenerated", "",
           "The paper's table (Example A) and the Example C text, one column per strategy. Each "
           "cell: the paper's value / the least value for which every condition of the "
           "strategy's theorem holds, the three other parameters at the paper's values "
           "(\"none\": no value in the searched range; the last row names the conditions that "
           "fail at the paper's point). Default readings.", ""]
    for ex in ("A", "C"):
        for cst in ("paper", "computed"):
            tab = allowable_table(ex, cst)
            out.append(f"**Example {ex}, {'printed' if cst == 'paper' else 'certified'} "
                       f"constants (constants={cst})**")
            out.append("")
            out += tab.to_markdown().splitlines()
            out.append("")
    return out


def render_report(ctx: _Ctx | None = None) -> str:
    """The report as Markdown text (deterministic: no dates, no timings)."""
    return _render(ctx or _Ctx())[0]


def _render(ctx: _Ctx) -> tuple[str, ReportSummary]:
    rows = build_rows(ctx)
    summ = summarize(rows)
    L: list[str] = []
    L.append("# Reproduction report")
    L.append("")
    L.append("<!-- Generated by swq_gym.analysis.report.generate_report (`swq-gym reproduce "
             "--report`). Do not edit by hand: tests/test_analysis_report.py regenerates it "
             "and compares. -->")
    L.append("")
    L.append("Every number printed in the simulation section of the paper (R. Zhao et al., "
             "\"Resilient Control for Networked Switched Systems With/Without ACK: An Active "
             "Quantized Framework\"), recomputed from the example matrices by the code in "
             "swq_gym/analysis (conditions/, feasibility.py, bounds.py, design.py).")
    L.append("")
    L.append("How to read a row. *paper's value*: as printed. *computed*: from the paper's "
             "formulas; a quantity that depends on the decay constants is computed with the "
             "printed ones (constants=paper), and its note gives the value with constants "
             "certified by swq-gym. *reproduces?*: a number reproduces when the computed value "
             "rounds to the printed digits, or differs by no more than half a unit of the last "
             "digit plus the first-order effect of rounding the printed inputs (decay constants, "
             "b) to their printed digits; a claim is confirmed when the conditions evaluated in "
             "code give the paper's verdict; a printed decay pair is valid when ||M^k|| <= c r^k "
             "holds for every k. *reading used*: the interpretation of an ambiguous formula "
             "(section Readings); rows after the first of a quantity are the other readings that "
             "change its value or verdict. Margins are lhs - rhs (a <= condition holds iff its "
             "margin <= 1e-12 max(1, |lhs|, |rhs|), a strict one iff its margin < 0).")
    L.append("")
    L.append("## Summary")
    L.append("")
    L.append(f"* **{summ.statement()}**; the others do not reproduce under any documented "
             "reading (listed at the end).")
    L.append(f"* Printed claims (a setting satisfies its theorem, a condition is infeasible): "
             f"{summ.confirmed_paper} of {summ.claims} confirmed with the printed constants, "
             f"{summ.confirmed_computed} of {summ.claims} with certified constants (default "
             "readings).")
    L.append(f"* Printed decay-constant pairs: {summ.decay_valid} of {summ.decay_pairs} are "
             "valid bounds for every k.")
    L.append("")
    L += _verdict_table(ctx)
    L.append("")
    for ex in ("A", "B", "C"):
        L.append(f"## Example {ex}")
        L.append("")
        secs: list[str] = []
        for r in rows:
            if r.example == ex and r.section not in secs:
                secs.append(r.section)
        for sec in secs:
            L.append(f"### {sec}")
            L.append("")
            L += _table([r for r in rows if r.example == ex and r.section == sec])
            L.append("")
    L += _allowable_section()
    L += _conclusions(rows, summ)
    L += _settings_section()
    L.append("")
    L += _readings_section()
    L.append("")
    return "\n".join(L), summ


def _verdict_table(ctx: _Ctx) -> list[str]:
    out = ["Verdict of each theorem on the paper's printed settings (default readings; the "
           "failing conditions in brackets):", "",
           "| example | strategy | theorem | printed constants | certified constants |",
           "|---|---|---|---|---|"]
    for (ex, st) in paper.SETTINGS:
        cells = []
        for cst in ("paper", "computed"):
            try:
                r = ctx.run(ex, st, cst, {}, {})
                cells.append("PASS" if r.passed else "FAIL (" + ", ".join(r.failed) + ")")
            except ValueError as exc:
                cells.append(f"n/a ({exc})")
        out.append(f"| {ex} | {st} | {THEOREMS[st]} | " + " | ".join(_cell(c) for c in cells)
                   + " |")
    return out


def _conclusions(rows: list[Row], summ: ReportSummary) -> list[str]:
    out = ["## What the software confirms and what it cannot", ""]
    claims = [r for r in rows if r.kind == "claim" and r.primary]
    by_item: dict[str, dict[str, Row]] = {}
    for r in claims:
        item, cst = r.key.rsplit("|", 1)
        by_item.setdefault(item, {})[cst] = r
    alt_ok = {r.key for r in rows if r.kind == "claim" and not r.primary and r.ok}
    conf, partial, no = [], [], []
    for item, d in by_item.items():
        p, c = d.get("paper"), d.get("computed")
        first = next(iter(d.values()))
        text = f"Example {first.example}, {first.section}: {first.quantity}"
        p_ok, c_ok = p is not None and p.ok, c is not None and c.ok
        if p_ok and c_ok:
            conf.append(f"* {text} (printed and certified constants).")
        elif p_ok or c_ok:
            which = "printed" if p_ok else "certified"
            partial.append(f"* {text}: only with the {which} constants.")
        else:
            alts = [{"paper": "printed", "computed": "certified"}[k.rsplit("|", 1)[1]]
                    for k in alt_ok if k.rsplit("|", 1)[0] == item]
            extra = (" (confirmed only under another reading, with the " + " and ".join(
                sorted(set(alts))) + " constants: see its rows)") if alts else ""
            no.append(f"* {text}{extra}.")
    out.append("Confirmed (default readings):")
    out.append("")
    out += conf or ["* none"]
    out.append("")
    out.append("Confirmed with one source of constants only:")
    out.append("")
    out += partial or ["* none"]
    out.append("")
    out.append("Not confirmed with the default readings:")
    out.append("")
    out += no or ["* none"]
    out.append("")
    out.append(f"Printed numbers that do not reproduce ({len(summ.not_reproduced)} of "
               f"{summ.numbers}; paper vs computed, default reading):")
    out.append("")
    for ex, q, pv, cv in summ.not_reproduced:
        out.append(f"* Example {ex}, {q}: paper {pv}, computed {cv}")
    out.append("")
    bad = [r for r in rows if r.kind == "decay" and not r.ok]
    out.append(f"Printed decay constants that are not valid bounds ({len(bad)} of "
               f"{summ.decay_pairs}): " + "; ".join(f"Example {r.example} {r.printed}"
                                                    for r in bad) + ".")
    out.append("")
    out.append("What this means. The printed constants that fail their bound cannot carry the "
               "proofs' inequalities at every k, so a claim confirmed only with them is not "
               "established; with certified constants every bound holds and the verdicts in the "
               "rows marked constants=computed are the ones the theory supports for these "
               "matrices. Claims that fail with both are not supported by the theorems as "
               "stated, whatever the simulations show.")
    out.append("")
    return out


def generate_report(path: str | Path = DEFAULT_PATH) -> ReportSummary:
    """Write the report to ``path`` (default ``docs/reproduction.md``, relative to the current
    directory) and return its summary (with ``path`` set)."""
    text, summ = _render(_Ctx())
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    from .._io import atomic_write_text

    atomic_write_text(p, text)
    return ReportSummary(summ.numbers, summ.reproduced, summ.reproduced_default, summ.claims,
                         summ.confirmed_paper, summ.confirmed_computed, summ.decay_pairs,
                         summ.decay_valid, summ.not_reproduced, str(p))
