"""The shared part of the theorem conditions: interpretation options, the verdict types
(:class:`Inequality`, :class:`ConditionResult`), decay-constant resolution and the cached
matrix quantities the theorems share. See :mod:`swq_gym.analysis.conditions`."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ... import matrices as mx
from ..._cache import per_system
from ..._types import FloatArray, JSONDict
from ...errors import OptionError, check_positive
from ...matrices import inf_norm
from ...model import SwitchedSystem
from ...quantizer import check_levels
from ...strategies.decay import Decay, decay_constants, decay_from_values
from ...strategies.s1 import GRID_POINTS, S1Constants, _max_over_tbar, s1_constants
from ...strategies.s3 import hat_BK_norms
from ...strategies.s4 import _phi

TOL = 1e-12
"""Relative tolerance of a ``<=`` inequality: it holds iff ``lhs - rhs <= TOL * max(1, |lhs|,
|rhs|)``."""

THEOREMS: dict[str, str] = {
    "S1": "thm1",
    "S1-cor": "coro1",
    "S2": "thm1_ori",
    "S3": "thm1_zero",
    "S4-TT": "thm_time",
    "S4-ET": "thm1_ET",
}
"""Strategy name -> the theorem that certifies it (LaTeX label)."""


# --------------------------------------------------------------------------- options
@dataclass(frozen=True)
class _Opt:
    default: Any
    allowed: tuple[Any, ...] | None  # None: free (validated by `number`)
    doc: str
    number: bool = False  # a positive float is also accepted


_ETA = _Opt(
    "p",
    ("p", "q"),
    "printed eta is per mode only: eta_pq = eta_p (default; reproduces mu^2) or eta_q. "
    "Only used with constants='paper'.",
)
_READING = _Opt(
    "as-printed",
    mx.READINGS,
    "active-loop block matrices tilde calA_pq, overline calA_p, A_pq^d(tbar): as "
    "printed (default, the reading the xi/eta constants are fitted on) or derived",
)
_COLS_A = _Opt(
    "all",
    mx.COLUMNS,
    "columns of tilde A_pq^d(tbar) = [A_pq^d(tbar); 0] in mathbb A_pq^d: all (as "
    "printed, default), x (those acting on tilde x) or e",
)

OPTIONS: dict[str, dict[str, _Opt]] = {
    "thm1": {
        "gamma1_factor": _Opt(
            "lemma",
            ("lemma", "proof"),
            "Gamma^1 = Gamma-hat^1 + Gamma^2 N/(N-1) (lemma, default) or (N-1)/N (proof)",
        ),
        "gamma_bar_m_min": _Opt(
            0,
            (0, 1),
            "m in Gamma-bar = max (Gamma^3)^{m-1} Gamma^1 starts at 0 (as "
            "printed, default: includes (Gamma^3)^{-1} Gamma^1) or 1",
        ),
        "b": _Opt(
            "lemma",
            ("lemma", "printed"),
            "b of equ_con1: Lemma lemme3's formula (default; the least b satisfying "
            "equ_con1, so equ_con1 holds with equality), the printed value, or a number",
            number=True,
        ),
        "reading": _READING,
        "tilde_A_columns": _COLS_A,
        "tilde_B_columns": _Opt(
            "e",
            mx.COLUMNS,
            "columns of tilde B_pq^d = [B_pq^d; 0] (B_pq^d = A_pq^d as "
            "printed): e (those acting on tilde e, default; reproduces "
            "mu^2, mu^3), x or all",
        ),
        "eta_pq": _ETA,
    },
    "coro1": {
        "gamma_hat_pairs": _Opt(
            "all",
            ("all", "p!=q"),
            "Gamma-hat = max Gamma^3_pq over all p, q (as printed, default) or p != q only",
        ),
        "eta_pq": _ETA,
    },
    "thm1_ori": {
        "psi_l_min": _Opt(
            0,
            (0, 1),
            "l in Psi-bar, Psi-underbar starts at 0 (lemma4, default, as the "
            "strategy) or 1 (reproduces Example C's 0.1071 and 0.3208)",
        ),
        "lambda4": _Opt(
            "physical",
            ("physical", "calA_pp"),
            "the undefined calA_p of Lambda^4: calA_qq (default, as the strategy) or calA_pp",
        ),
        "lambda5_mode": _Opt(
            "pre-switch",
            ("pre-switch", "post-switch"),
            "mode of rho, lambda, B^d, Psi in Lambda^5: pre-switch q "
            "(default, as the strategy) or post-switch p",
        ),
        "lambda6_reading": _Opt(
            "derived",
            mx.READINGS,
            "tilde calA_pq of Lambda^6: derived (default, as the strategy runs) or as printed",
        ),
        "reading": _READING,
        "tilde_A_columns": _COLS_A,
        "eta_pq": _ETA,
    },
    "thm1_zero": {
        "hat_A_pq": _Opt(
            "derived",
            mx.READINGS,
            "hat A_pq^d(tbar): product of exponentials (derived, default, as the "
            "strategy) or exponential of the sum (as printed)",
        ),
        "upsilon3": _Opt(
            "proof",
            ("proof", "table"),
            "Upsilon^3: max(||hat A|| + ||hat B K|| (N-1)/N) (proof, default) or "
            "max ||hat A + hat B K (N-1)/N|| (table)",
        ),
        "upsilon4": _Opt(
            "proof",
            ("proof", "table"),
            "Upsilon^4: max ||hat A_pq^d|| (proof, default) or max ||tilde "
            "A_pq^d|| (table, the active-loop matrix)",
        ),
        "upsilon_tilde_pairs": _Opt(
            "all",
            ("all", "p!=q"),
            "Upsilon-tilde = max over all p, q (as printed, default) or over switches p != q only",
        ),
    },
    "thm_time": {
        "switch_term": _Opt(
            "as-printed",
            ("as-printed", "per-period"),
            "switching term of equ_DoS: (1/tau_d) log varphi_5 (as printed, "
            "default) or (calT/tau_d) log varphi_5 (switches per virtual DoS "
            "period calT = (n_min + n_max) tau_s)",
        ),
    },
    "thm1_ET": {
        "phi_l_max": _Opt(
            "n_max",
            ("n_max", "n_max-1"),
            "l in phi runs to n_max (as printed, default) or n_max - 1 (the "
            "assumption says fewer than n_max attacked periods)",
        ),
    },
}
"""Interpretation options per theorem: name -> default, allowed values, what it means."""


def option_defaults(theorem: str) -> dict[str, Any]:
    """The default reading of every option of ``theorem`` (a label of :data:`THEOREMS`)."""
    if theorem not in OPTIONS:
        raise OptionError(f"unknown theorem {theorem!r}; choose one of {sorted(OPTIONS)}")
    return {k: o.default for k, o in OPTIONS[theorem].items()}


def _coerce(name: str, spec: _Opt, value: Any) -> Any:
    if spec.allowed is not None:
        for a in spec.allowed:
            if value == a or (isinstance(value, str) and str(a) == value.strip()):
                return a
    if spec.number:
        try:
            v = float(value)
        except (TypeError, ValueError):
            v = math.nan
        if math.isfinite(v) and v > 0:
            return v
    allowed = list(spec.allowed or ())
    extra = " or a positive number" if spec.number else ""
    raise OptionError(
        f"unknown value {value!r} for option {name!r}; choose one of {allowed}{extra}"
    )


def _options(theorem: str, given: Mapping[str, Any] | None) -> dict[str, Any]:
    specs = OPTIONS[theorem]
    given = dict(given or {})
    unknown = sorted(set(given) - set(specs))
    if unknown:
        raise OptionError(f"{theorem}: unknown option(s) {unknown}; allowed: {sorted(specs)}")
    return {k: _coerce(k, s, given.get(k, s.default)) for k, s in specs.items()}


# --------------------------------------------------------------------------- validation
def _nonneg(name: str, v: Any, unit: str = "") -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise OptionError(f"{name} must be a non-negative number{unit}, got {v!r}") from None
    if not (math.isfinite(x) and x >= 0):
        raise OptionError(f"{name} must be a non-negative number{unit}, got {v!r}")
    return x


def _int1(name: str, v: Any) -> int:
    if isinstance(v, bool):
        raise OptionError(f"{name} must be an integer >= 1, got {v!r}")
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise OptionError(f"{name} must be an integer >= 1, got {v!r}") from None
    if not math.isfinite(x) or x != int(x) or x < 1:
        raise OptionError(f"{name} must be an integer >= 1, got {v!r}")
    return int(x)


def _levels(N: Any) -> int:
    if N is None:
        raise OptionError("N (quantization levels) is required")
    try:
        return check_levels(N)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, OptionError):
            raise
        raise OptionError(f"N must be an odd integer, got {N!r}") from None


def _need(name: str, v: Any) -> Any:
    if v is None:
        raise OptionError(f"{name} is required (no paper setting fills it)")
    return v


# --------------------------------------------------------------------------- results
@dataclass(frozen=True)
class Inequality:
    """``lhs <= rhs`` (``lhs < rhs`` if ``strict``); ``margin = lhs - rhs``."""

    label: str
    text: str
    lhs: float
    rhs: float
    strict: bool = False
    note: str = ""

    @property
    def margin(self) -> float:
        return float(self.lhs - self.rhs)

    @property
    def holds(self) -> bool:
        lhs, rhs = self.lhs, self.rhs
        if math.isnan(lhs) or math.isnan(rhs):
            return False
        if self.strict:
            return bool(lhs < rhs)
        if math.isinf(lhs) or math.isinf(rhs):
            return bool(lhs <= rhs)
        return bool(lhs - rhs <= TOL * max(1.0, abs(lhs), abs(rhs)))

    def as_dict(self) -> JSONDict:
        return {
            "label": self.label,
            "text": self.text,
            "lhs": _js(self.lhs),
            "rhs": _js(self.rhs),
            "margin": _js(self.margin),
            "strict": self.strict,
            "holds": self.holds,
            "note": self.note,
        }


def _js(v: float) -> float | str:
    """JSON-safe float (``inf``/``nan`` as strings)."""
    return v if math.isfinite(v) else str(v)


@dataclass(frozen=True)
class ConditionResult:
    """The verdict of one theorem for one design.

    ``constants``: every intermediate constant by its paper name (1-based subscripts);
    ``inequalities``: the theorem's conditions in the order of the paper; ``derived``: what the
    conditions imply (least dwell time, the printed-form coefficients of the DoS condition ...);
    ``passed``: all inequalities hold.
    """

    theorem: str
    strategy: str
    system: str
    constants_source: str
    params: dict[str, float]
    options: dict[str, Any]
    constants: dict[str, float]
    inequalities: tuple[Inequality, ...]
    derived: dict[str, Any] = field(default_factory=dict)
    notes: tuple[str, ...] = ()

    @property
    def passed(self) -> bool:
        return all(i.holds for i in self.inequalities)

    @property
    def failed(self) -> tuple[str, ...]:
        """Labels of the inequalities that fail."""
        return tuple(i.label for i in self.inequalities if not i.holds)

    @property
    def worst_margin(self) -> float:
        """``max`` of the margins, each divided by ``max(1, |rhs|)`` (``<= 0`` iff all hold,
        strict ones aside)."""
        return max(
            i.margin / max(1.0, abs(i.rhs)) if math.isfinite(i.rhs) else i.margin
            for i in self.inequalities
        )

    def inequality(self, label: str) -> Inequality:
        for i in self.inequalities:
            if i.label == label:
                return i
        raise OptionError(
            f"{self.theorem} has no inequality {label!r}; it has "
            f"{[i.label for i in self.inequalities]}"
        )

    def as_dict(self) -> JSONDict:
        return {
            "theorem": self.theorem, "strategy": self.strategy, "system": self.system,
            "constants_source": self.constants_source, "params": dict(self.params),
            "options": dict(self.options),
            "constants": {k: _js(v) for k, v in self.constants.items()},
            "inequalities": [i.as_dict() for i in self.inequalities],
            "derived": {k: (_js(v) if isinstance(v, float) else v)
                        for k, v in self.derived.items()},
            "passed": self.passed, "failed": list(self.failed), "notes": list(self.notes),
            "margin_convention": "margin = lhs - rhs; a <= inequality holds iff margin <= "
                                 "1e-12 max(1, |lhs|, |rhs|) (relative tolerance TOL); a "
                                 "strict one iff margin < 0",
        }  # fmt: skip

    def table(self) -> str:
        """A readable table: parameters, options, constants, each inequality with lhs, rhs,
        margin and PASS/FAIL, and the verdict."""
        out = [
            f"Theorem {self.theorem} (strategy {self.strategy}) on system {self.system}, "
            f"constants = {self.constants_source}"
        ]
        out.append("parameters: " + ", ".join(f"{k} = {_fmt(v)}" for k, v in self.params.items()))
        out.append("options:    " + ", ".join(f"{k} = {v}" for k, v in self.options.items()))
        out.append("")
        out.append("constants")
        w = max((len(k) for k in self.constants), default=8)
        for k, v in self.constants.items():
            out.append(f"  {k:<{w}}  {_fmt(v)}")
        if self.derived:
            out.append("")
            out.append("implied")
            w2 = max(len(k) for k in self.derived)
            for k, v in self.derived.items():
                out.append(f"  {k:<{w2}}  {_fmt(v) if isinstance(v, float) else v}")
        out.append("")
        out.append("conditions (margin = lhs - rhs; <= holds iff margin <= 1e-12 max(1, "
                   "|lhs|, |rhs|); < iff margin < 0)")
        lw = max(len(i.label) for i in self.inequalities)
        out.append(f"  {'label':<{lw}}  {'lhs':>12}  {'rhs':>12}  {'margin':>12}  verdict")
        for i in self.inequalities:
            out.append(
                f"  {i.label:<{lw}}  {_fmt(i.lhs):>12}  {_fmt(i.rhs):>12}  "
                f"{_fmt(i.margin):>12}  {'PASS' if i.holds else 'FAIL'}   {i.text}"
            )
            if i.note:
                out.append(f"  {'':<{lw}}  {i.note}")
        out.append("")
        if self.passed:
            out.append("verdict: PASS (every condition holds)")
        else:
            out.append("verdict: FAIL (" + ", ".join(self.failed) + ")")
            out.append("meaning: the theorem does not certify this setting; its conditions are "
                       "sufficient, not necessary, so the loop may still converge. `swq-gym "
                       "design --free N` (or `--free tau_d`) with the same flags searches for a "
                       "setting it certifies (docs/guide/design.md).")
        for n in self.notes:
            out.append(f"note: {n}")
        return "\n".join(out)


def _fmt(v: Any) -> str:
    if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
        return str(int(v))
    try:
        x = float(v)
    except (TypeError, ValueError):
        return str(v)
    if not math.isfinite(x):
        return str(x)
    if x == int(x) and abs(x) < 1e6:
        return f"{x:.0f}" if abs(x) >= 1 or x == 0 else f"{x:.6g}"
    return f"{x:.6g}"


# --------------------------------------------------------------------------- decay constants
def resolve_decay(system: SwitchedSystem, constants: Any = "computed", eta_pq: str = "p") -> Decay:
    """The decay constants from ``constants``: ``"computed"``, ``"paper"``, a :class:`Decay`, or
    a mapping of printed-style values (see :func:`decay_from_values`)."""
    if isinstance(constants, Decay):
        return constants
    if isinstance(constants, Mapping):
        return decay_from_values(system, constants, eta_pq)
    if constants == "paper" and eta_pq == "q":
        d = decay_constants(system, "paper")
        alt = decay_from_values(system, system.paper_constants, "q", "paper")
        return Decay(
            "paper",
            d.rho,
            d.lam,
            d.xi,
            alt.eta,
            d.rho_hat,
            d.lam_hat,
            d.xi_hat,
            d.eta_hat,
            d.failing,
        )
    return decay_constants(system, constants)


def _source(constants: Any) -> str:
    if isinstance(constants, Decay):
        return constants.source
    if isinstance(constants, Mapping):
        return "custom"
    return str(constants)


# --------------------------------------------------------------------------- cached parts
def _s1_base(system: SwitchedSystem) -> S1Constants:
    """Lemma 1's N-independent constants (Gamma_p, Gamma-hat^1, Gamma^2, Gamma^3), shared with
    the strategy registry's cache; Gamma^1 for any N is rebuilt from them."""
    return per_system(system, ("s1", 3, "lemma"), lambda: s1_constants(system, 3, "lemma"))


def _gamma1(base: S1Constants, N: int, factor: str) -> FloatArray:
    if factor == "lemma" and N == 1:
        raise OptionError("N = 1 makes Lemma 1's factor N/(N-1) infinite; use N >= 3")
    f = N / (N - 1) if factor == "lemma" else (N - 1) / N
    return base.Gamma1_hat + base.Gamma2 * f


def _grid(system: SwitchedSystem) -> FloatArray:
    return np.linspace(0.0, system.tau_s, GRID_POINTS)


def _col_norm(M: FloatArray, n: int, cols: str) -> float:
    if cols == "x":
        return inf_norm(M[:, :n])
    if cols == "e":
        return inf_norm(M[:, n:])
    return inf_norm(M)


def _active_max(system: SwitchedSystem, reading: str, cols: str) -> tuple[FloatArray, FloatArray]:
    """``max_{tbar in [0, tau_s]} ||tilde A_pq^d(tbar)||`` restricted to ``cols`` (= the same
    for tilde B, since ``B_pq^d = A_pq^d`` as printed) and its value at ``tbar = tau_s``, for
    every ``p != q`` (grid of :data:`GRID_POINTS` then bounded Brent, as Lemma 1's constants)."""

    def build() -> tuple[FloatArray, FloatArray]:
        m, n, tau = system.n_modes, system.n_x, system.tau_s
        grids = per_system(
            system,
            ("cond-active-grid", reading),
            lambda: {
                (p, q): [mx.A_pq_d(system, p, q, float(t), reading) for t in _grid(system)]
                for p in range(m)
                for q in range(m)
                if p != q
            },
        )
        mx_ = np.full((m, m), np.nan)
        at_tau = np.full((m, m), np.nan)
        for (p, q), Ms in grids.items():
            vals = np.array([_col_norm(M, n, cols) for M in Ms])
            mx_[p, q] = _max_over_tbar(
                lambda t, p=p, q=q: inf_norm(mx.tilde_A_pq_d(system, p, q, t, reading, cols)),
                tau,
                vals,
            )[0]
            at_tau[p, q] = _col_norm(Ms[-1], n, cols)
        return mx_, at_tau

    return per_system(system, ("cond-active-max", reading, cols), build)


def _B_d_norms(system: SwitchedSystem) -> FloatArray:
    return per_system(
        system,
        ("cond-Bd",),
        lambda: np.array([inf_norm(mx.B_d(system, p)) for p in range(system.n_modes)]),
    )


def _hat_BK(system: SwitchedSystem) -> FloatArray:
    """||hat B_p^d K_p|| (Upsilon^1, Upsilon^2; the S4 constants)."""
    return hat_BK_norms(system)


def _phi_cached(system: SwitchedSystem, N: int, l_max: int) -> float:
    if l_max < 1:
        return 0.0
    return per_system(system, ("cond-phi", N, l_max), lambda: float(_phi(system, N, l_max)))


# --------------------------------------------------------------------------- helpers
def _names_p(prefix: str, arr: FloatArray) -> dict[str, float]:
    return {f"{prefix}_{p + 1}": float(v) for p, v in enumerate(arr)}


def _names_pq(prefix: str, arr: FloatArray, diag: bool = False) -> dict[str, float]:
    m = arr.shape[0]
    return {
        f"{prefix}_{p + 1}{q + 1}": float(arr[p, q])
        for p in range(m)
        for q in range(m)
        if diag or p != q
    }


def _log(x: float) -> float:
    return math.log(x) if x > 0 else -math.inf


def _pairs(m: int) -> list[tuple[int, int]]:
    return [(p, q) for p in range(m) for q in range(m) if p != q]


def _dwell(num: float, den: float, tau: float) -> float:
    """``num / den * tau_s`` with ``den > 0`` required (else the bound does not exist: inf)."""
    if not den > 0 or not math.isfinite(num):
        return math.inf
    return num / den * tau


def _common(
    system: SwitchedSystem, N: Any, tau_d: Any, tau_D: Any, T: Any
) -> tuple[int, float, float, float]:
    return (
        _levels(N),
        check_positive("tau_d", _need("tau_d", tau_d), " of seconds"),
        check_positive("tau_D", _need("tau_D", tau_D), " of seconds"),
        check_positive("T", _need("T", T)),
    )


def _doSD(T: float) -> Inequality:
    return Inequality("T > 1", "1 < T (Assumption DoSD: T in R_{>1})", 1.0, T, strict=True)


# --------------------------------------------------------------------------- Theorem thm1
