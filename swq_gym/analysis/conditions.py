"""The paper's stability theorems as code: one function per theorem, every intermediate constant
by its paper name, the margin of every inequality, and a verdict.

=============  ==========  ==========================================================
strategy       function    paper
=============  ==========  ==========================================================
``S1``         :func:`thm1`       Theorem ``thm1`` (equ_con1, equ_con2), Lemma ``lemme3`` (a, b)
``S1-cor``     :func:`coro1`      Corollary ``coro1`` (equ_con1_1, equ_con2_1)
``S2``         :func:`thm1_ori`   Theorem ``thm1_ori`` (equ_con1_origin, equ_con2_origin)
``S3``         :func:`thm1_zero`  Theorem ``thm1_zero`` (equ_con1_zero)
``S4-TT``      :func:`thm_time`   Theorem ``thm_time`` (equ_DoS)
``S4-ET``      :func:`thm1_ET`    Theorem ``thm1_ET`` (equ_DoS2, n_max < n_min)
=============  ==========  ==========================================================

:func:`check` dispatches on the strategy name and fills unset parameters from the paper's settings
(:mod:`swq_gym.paper`).

**Sign convention.** Every inequality is written ``lhs <= rhs`` (or ``lhs < rhs`` when the paper
has a strict one) and its ``margin`` is ``lhs - rhs``: the inequality holds iff ``margin <= 0``
(``< 0`` if strict), up to a relative tolerance :data:`TOL` for the ``<=`` ones (an equality
that holds by construction, such as equ_con1 with ``b`` from Lemma ``lemme3``, must not fail by
rounding). ``N > Gamma`` is written ``Gamma < N``, ``tau_d >= bound`` as ``bound <= tau_d``.

**Constants.** ``constants="computed"`` (default) uses decay constants certified for every ``k``
(:mod:`swq_gym.analysis.bounds`); ``"paper"`` the values printed in the example (which may be
invalid: the check report says which); a :class:`~swq_gym.strategies.decay.Decay` or a mapping
of printed-style values (``{"rho_1": ..., "lambda_1": ..., "xi_12": ..., "eta_1": ...}``) is
used as given (``source="custom"``).

**Readings.** Where the paper is ambiguous the choice is an option (:data:`OPTIONS`), with a
documented default (docs/paper-mapping.md, section "Theorem conditions"). Unknown option names
or values are errors that name the option.

Modes are 0-based in arrays and 1-based in the names of :attr:`ConditionResult.constants`
(``nu_1`` is mode 1 of the paper, index 0); ``mu1_12`` is plant mode 1 after the switch,
controller mode 2 (``p`` = plant mode after the switch, ``q`` = controller mode, as in the
strategies).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.linalg import expm

from .._cache import per_system
from .._types import FloatArray, JSONDict
from ..errors import OptionError, check_positive
from ..model import SwitchedSystem
from ..quantizer import check_levels
from ..strategies.decay import Decay, decay_constants
from ..strategies.s1 import GRID_POINTS, S1Constants, _max_over_tbar, s1_constants
from ..strategies.s2 import psi
from ..strategies.s4 import _phi
from . import matrices as mx
from .matrices import inf_norm

__all__ = [
    "TOL",
    "THEOREMS",
    "OPTIONS",
    "Inequality",
    "ConditionResult",
    "thm1",
    "coro1",
    "thm1_ori",
    "thm1_zero",
    "thm_time",
    "thm1_ET",
    "check",
    "default_params",
    "resolve_decay",
    "decay_from_values",
    "option_defaults",
]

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
def decay_from_values(
    system: SwitchedSystem, values: Mapping[str, float], eta_pq: str = "p", source: str = "custom"
) -> Decay:
    """A :class:`Decay` from printed-style values (1-based keys ``rho_1``, ``lambda_1``,
    ``xi_12``, ``eta_1`` or ``eta_12``, ``rho_hat_1``, ``lambda_hat_1``, ``xi_hat_1``,
    ``eta_hat_1``). ``eta_pq`` reads ``eta_pq`` from ``eta_p`` (``"p"``) or ``eta_q`` (``"q"``)
    when no ``eta_12``-style key is given. Missing values are NaN (never invented)."""
    m = system.n_modes
    if eta_pq not in ("p", "q"):
        raise OptionError(f"unknown value {eta_pq!r} for option 'eta_pq'; choose one of ['p', 'q']")

    def mode(name: str) -> FloatArray:
        return np.array([float(values.get(f"{name}_{p + 1}", np.nan)) for p in range(m)])

    xi = np.full((m, m), np.nan)
    eta = np.full((m, m), np.nan)
    for p in range(m):
        for q in range(m):
            if p == q:
                continue
            xi[p, q] = float(values.get(f"xi_{p + 1}{q + 1}", np.nan))
            key = f"eta_{p + 1}{q + 1}"
            r = p if eta_pq == "p" else q
            eta[p, q] = float(values.get(key, values.get(f"eta_{r + 1}", np.nan)))
    return Decay(
        source,
        mode("rho"),
        mode("lambda"),
        xi,
        eta,
        mode("rho_hat"),
        mode("lambda_hat"),
        mode("xi_hat"),
        mode("eta_hat"),
        (),
    )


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


def _open_norms(system: SwitchedSystem) -> FloatArray:
    """``||e^{A_p tau_s}||`` per mode (Gamma_p of Lemma 1, and the growth in Psi_p)."""
    return per_system(
        system,
        ("cond-Gamma",),
        lambda: np.array([inf_norm(expm(mode.A * system.tau_s)) for mode in system.modes]),
    )


def _lambda4(system: SwitchedSystem, which: str) -> FloatArray:
    """Lambda^4_pq of Lemma lemma4 (as :func:`swq_gym.strategies.s2.s2_constants` computes it)."""

    def build() -> FloatArray:
        from ..flows import cal_A

        m, tau = system.n_modes, system.tau_s
        cal = [[cal_A(system, p, q) for q in range(m)] for p in range(m)]
        out = np.zeros((m, m))
        for p in range(m):
            for q in range(m):
                pre = cal[q][q] if which == "physical" else cal[p][p]

                def f(t: float, p: int = p, q: int = q, pre: FloatArray = pre) -> float:
                    return inf_norm(expm(cal[p][q] * t) @ expm(pre * (tau - t)))

                out[p, q] = _max_over_tbar(f, tau, np.array([f(float(t)) for t in _grid(system)]))[
                    0
                ]
        return out

    return per_system(system, ("cond-L4", which), build)


def _lambda6(system: SwitchedSystem, reading: str) -> FloatArray:
    m, tau = system.n_modes, system.tau_s

    def build() -> FloatArray:
        out = np.full((m, m), np.nan)
        for p in range(m):
            for q in range(m):
                if p != q:
                    out[p, q] = inf_norm(expm(mx.cal_A_tilde(system, p, q, reading) * tau))
        return out

    return per_system(system, ("cond-L6", reading), build)


def _hat_BK(system: SwitchedSystem) -> FloatArray:
    return per_system(
        system,
        ("cond-hatBK",),
        lambda: np.array(
            [inf_norm(mx.hat_B_d(system, p) @ system.modes[p].K) for p in range(system.n_modes)]
        ),
    )


def _upsilon34(
    system: SwitchedSystem, N: int, hat_A_pq: str, upsilon3: str, upsilon4: str
) -> tuple[FloatArray, FloatArray]:
    """Upsilon^3_pq and Upsilon^4_pq of Lemma lemma5 (as
    :func:`swq_gym.strategies.s3.s3_constants`; the grid matrices are computed once per reading
    and shared across N)."""

    def build() -> tuple[FloatArray, FloatArray]:
        m, tau = system.n_modes, system.tau_s
        frac = (N - 1) / N

        def grid_ab() -> dict[tuple[int, int], tuple[list[FloatArray], list[FloatArray]]]:
            out = {}
            for p in range(m):
                for q in range(m):
                    Kq = system.modes[q].K
                    ts = [float(t) for t in _grid(system)]
                    out[p, q] = (
                        [mx.hat_A_pq_d(system, p, q, t, hat_A_pq) for t in ts],
                        [mx.hat_B_pq_d(system, p, q, t) @ Kq for t in ts],
                    )
            return out

        g = per_system(system, ("cond-hat-grid", hat_A_pq), grid_ab)
        U3 = np.zeros((m, m))
        U4 = np.zeros((m, m))
        for p in range(m):
            for q in range(m):
                As, Bs = g[p, q]
                Kq = system.modes[q].K

                def a(t: float, p: int = p, q: int = q) -> FloatArray:
                    return mx.hat_A_pq_d(system, p, q, t, hat_A_pq)

                def b(t: float, p: int = p, q: int = q, Kq: FloatArray = Kq) -> FloatArray:
                    return mx.hat_B_pq_d(system, p, q, t) @ Kq

                if upsilon3 == "proof":
                    v = np.array([inf_norm(A) + inf_norm(B) * frac for A, B in zip(As, Bs)])
                    U3[p, q] = _max_over_tbar(
                        lambda t: inf_norm(a(t)) + inf_norm(b(t)) * frac, tau, v
                    )[0]
                else:
                    v = np.array([inf_norm(A + B * frac) for A, B in zip(As, Bs)])
                    U3[p, q] = _max_over_tbar(lambda t: inf_norm(a(t) + b(t) * frac), tau, v)[0]
                if upsilon4 == "proof":
                    v = np.array([inf_norm(A) for A in As])
                    U4[p, q] = _max_over_tbar(lambda t: inf_norm(a(t)), tau, v)[0]
                else:
                    v = np.array(
                        [inf_norm(mx.tilde_A_pq_d(system, p, q, float(t))) for t in _grid(system)]
                    )
                    U4[p, q] = _max_over_tbar(
                        lambda t, p=p, q=q: inf_norm(mx.tilde_A_pq_d(system, p, q, t)), tau, v
                    )[0]
        return U3, U4

    return per_system(system, ("cond-U34", N, hat_A_pq, upsilon3, upsilon4), build)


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
def thm1(
    system: SwitchedSystem,
    N: int,
    tau_d: float,
    tau_D: float,
    T: float,
    kappa: float = 0.5,
    n0: float = 1.0,
    N_max: int = 2,
    constants: Any = "computed",
    **options: Any,
) -> ConditionResult:
    """Theorem ``thm1`` (Strategy 1), with Lemma ``lemme3``'s ``a`` and ``b``.

    Conditions, in the paper's order: ``N > Gamma``; ``rho_p ||B_p^d|| + b < 1`` for every p;
    (equ_con1) ``(tau_s/tau_d) log(Gamma-bar / Gamma^N_max) + (1/T + tau_s/tau_D - 1) log N +
    log Gamma <= log b``; (equ_con2) ``tau_d >= max_pq [(N_max - 1) log(nu_p / mu^3_pq) -
    log(nu-hat_p mu^2_pq mu^1_pq / mu^3_pq)] / log nu_p * tau_s`` (the bound is ``inf`` when
    ``nu_p >= 1``, which no dwell time can compensate). Also ``T > 1`` (Assumption DoSD).

    Constants (table5): ``Gamma_p = ||e^{A_p tau_s}||``, ``Gamma = max Gamma_p``, Gamma^1..3
    (Lemma 1, :func:`~swq_gym.strategies.s1.s1_constants`), ``Gamma-bar = max_{p != q, m in
    [m_min, N_max - 1]} (Gamma^3_pq)^{m-1} Gamma^1_pq``, ``Gamma-bar_2 = max_pq Gamma^2_pq``,
    ``kappa-bar = kappa + tau_s (n0 + 1)``, ``1/T-bar = 1/T + tau_s/tau_D``,
    ``a = N^{kappa-bar / tau_s}``, ``b = (Gamma-bar/Gamma^N_max)^{tau_s/tau_d} N^{1/T-bar}
    Gamma/N`` (option ``b``), ``nu_p = max(lambda_p, rho_p ||B_p^d|| + b)``, ``nu-hat_p =
    max(rho_p lambda_p, rho_p ||B_p^d|| + b)``, ``mu^1_pq = max(mathbb A_pq^d + a Gamma-bar_2,
    mathbb B_pq^d + b + a Gamma-bar_2)``, ``mu^2_pq = max(xi_pq eta_pq, xi_pq ||tilde
    B_pq^d(tau_s)|| + b)``, ``mu^3_pq = max(eta_pq, xi_pq ||tilde B_pq^d(tau_s)|| + b)``.

    Options: see ``OPTIONS["thm1"]``.
    """
    opts = _options("thm1", options)
    N, tau_d, tau_D, T = _common(system, N, tau_d, tau_D, T)
    kappa = _nonneg("kappa", kappa, " of seconds")
    n0 = _nonneg("n0", n0)
    N_max = _int1("N_max", N_max)
    d = resolve_decay(system, constants, opts["eta_pq"])
    d.require("rho", "lam", "xi", "eta")
    return _thm1_eval(system, N, tau_d, tau_D, T, kappa, n0, N_max, d, _source(constants), opts)


def _thm1_eval(
    system: SwitchedSystem,
    N: int,
    tau_d: float,
    tau_D: float,
    T: float,
    kappa: float,
    n0: float,
    N_max: int,
    d: Decay,
    source: str,
    opts: dict[str, Any],
) -> ConditionResult:
    m, tau = system.n_modes, system.tau_s
    base = _s1_base(system)
    G1 = _gamma1(base, N, opts["gamma1_factor"])
    G3 = base.Gamma3
    Gp = base.Gamma
    Gamma = float(Gp.max())
    ms = range(int(opts["gamma_bar_m_min"]), N_max)
    if len(ms) == 0:
        ms = range(0, 1)
    Gbar = max(G3[p, q] ** (mm - 1) * G1[p, q] for p, q in _pairs(m) for mm in ms)
    Gbar2 = float(base.Gamma2.max())
    kbar = kappa + tau * (n0 + 1)
    inv_Tbar = 1.0 / T + tau / tau_D
    a = float(N) ** (kbar / tau)
    b_lemma = (Gbar / Gamma**N_max) ** (tau / tau_d) * float(N) ** inv_Tbar * Gamma / N
    notes: list[str] = []
    if opts["b"] == "lemma":
        b = b_lemma
        notes.append(
            "b from Lemma lemme3's formula: equ_con1 then holds with equality by "
            "construction; the binding DoS condition is rho_p ||B_p^d|| + b < 1"
        )
    elif opts["b"] == "printed":
        if "b" not in system.paper_constants:
            raise OptionError(
                f"option b='printed': the paper prints no b for system "
                f"{system.name!r}; use b='lemma' or a number"
            )
        b = float(system.paper_constants["b"])
    else:
        b = float(opts["b"])
    Bd = _B_d_norms(system)
    rBd = d.rho * Bd
    nu = np.maximum(d.lam, rBd + b)
    nu_hat = np.maximum(d.rho * d.lam, rBd + b)
    AA, _ = _active_max(system, opts["reading"], opts["tilde_A_columns"])
    BB, Bt = _active_max(system, opts["reading"], opts["tilde_B_columns"])
    mu1 = np.maximum(AA + a * Gbar2, BB + b + a * Gbar2)
    mu2 = np.maximum(d.xi * d.eta, d.xi * Bt + b)
    mu3 = np.maximum(d.eta, d.xi * Bt + b)
    dwell = np.full((m, m), np.nan)
    for p, q in _pairs(m):
        num = (N_max - 1) * _log(nu[p] / mu3[p, q]) - _log(
            nu_hat[p] * mu2[p, q] * mu1[p, q] / mu3[p, q]
        )
        dwell[p, q] = _dwell(-num, -_log(nu[p]), tau)  # num / log(nu) = (-num) / (-log nu)
    tau_d_min = float(np.nanmax(dwell))
    lhs1 = (
        (tau / tau_d) * _log(Gbar / Gamma**N_max) + (inv_Tbar - 1.0) * math.log(N) + math.log(Gamma)
    )
    consts: dict[str, float] = {}
    consts.update(_names_p("Gamma", Gp))
    consts["Gamma"] = Gamma
    consts.update(_names_pq("Gamma1_hat", base.Gamma1_hat, diag=True))
    consts.update(_names_pq("Gamma2", base.Gamma2, diag=True))
    consts.update(_names_pq("Gamma1", G1, diag=True))
    consts.update(_names_pq("Gamma3", G3, diag=True))
    consts.update(
        {
            "Gamma_bar": float(Gbar),
            "Gamma_bar_2": Gbar2,
            "kappa_bar": kbar,
            "1/T_bar": inv_Tbar,
            "a": a,
            "b": b,
            "b_lemma": b_lemma,
        }
    )
    consts.update(_names_p("rho", d.rho))
    consts.update(_names_p("lambda", d.lam))
    consts.update(_names_pq("xi", d.xi))
    consts.update(_names_pq("eta", d.eta))
    consts.update(_names_p("||B^d||", Bd))
    consts.update(_names_p("rho||B^d||", rBd))
    consts.update(_names_p("nu", nu))
    consts.update(_names_p("nu_hat", nu_hat))
    consts.update(_names_pq("AA^d", AA))
    consts.update(_names_pq("BB^d", BB))
    consts.update(_names_pq("||tilde B^d(tau_s)||", Bt))
    consts.update(_names_pq("mu1", mu1))
    consts.update(_names_pq("mu2", mu2))
    consts.update(_names_pq("mu3", mu3))
    ineq = (
        Inequality("N > Gamma", "Gamma < N (N odd)", Gamma, float(N), strict=True),
        Inequality(
            "rho||B^d||+b<1",
            "max_p rho_p ||B_p^d|| + b < 1",
            float(np.max(rBd + b)),
            1.0,
            strict=True,
        ),
        Inequality(
            "equ_con1",
            "(tau_s/tau_d) log(Gamma_bar/Gamma^N_max) + (1/T + tau_s/tau_D"
            " - 1) log N + log Gamma <= log b",
            lhs1,
            _log(b),
        ),
        Inequality(
            "equ_con2",
            "max_pq [(N_max-1) log(nu_p/mu3_pq) - log(nu_hat_p mu2_pq "
            "mu1_pq/mu3_pq)] / log(nu_p) * tau_s <= tau_d",
            tau_d_min,
            tau_d,
            note=""
            if math.isfinite(tau_d_min)
            else "some nu_p >= 1: the Lyapunov function does not decrease in synchronous "
            "stages, no dwell time satisfies equ_con2",
        ),
        _doSD(T),
    )
    derived: dict[str, Any] = {"tau_d_min_equ_con2": tau_d_min}
    derived.update(_names_pq("tau_d_min_equ_con2", dwell))
    derived["b_max"] = float(1.0 - np.max(rBd))
    return ConditionResult(
        "thm1",
        "S1",
        system.name,
        source,
        {
            "N": N,
            "tau_d": tau_d,
            "tau_D": tau_D,
            "T": T,
            "kappa": kappa,
            "n0": n0,
            "N_max": N_max,
            "tau_s": tau,
        },
        dict(opts),
        consts,
        ineq,
        derived,
        tuple(notes),
    )


# --------------------------------------------------------------------------- Corollary coro1
def coro1(
    system: SwitchedSystem,
    N: int,
    tau_d: float,
    tau_D: float,
    T: float,
    N_max: int = 2,
    constants: Any = "computed",
    **options: Any,
) -> ConditionResult:
    """Corollary ``coro1`` (Strategy 1, switches only at sampling instants).

    Conditions: ``N > Gamma``; (equ_con1_1) ``(N_max tau_s / tau_d) log(Gamma-hat / Gamma) +
    (1/T + tau_s/tau_D - 1) log N + log Gamma <= 0``; (equ_con2_1) ``tau_d >= max_pq
    [log(rho_p xi_pq) + N_max log(eta_pq / lambda_p)] / (-log lambda_p) * tau_s``; ``T > 1``.
    ``Gamma-hat = max Gamma^3_pq`` (option ``gamma_hat_pairs``).

    ``derived``: the printed form ``c0 + (1/T + tau_s/tau_D - 1) log N <= 0`` (``c0 =
    equ_con1_1_constant``, ``log N = equ_con1_1_log_N``) and the least ``tau_D`` it allows at
    this ``T`` (``tau_D_min``, ``inf`` when no ``tau_D`` does).
    """
    opts = _options("coro1", options)
    N, tau_d, tau_D, T = _common(system, N, tau_d, tau_D, T)
    N_max = _int1("N_max", N_max)
    d = resolve_decay(system, constants, opts["eta_pq"])
    d.require("rho", "lam", "xi", "eta")
    return _coro1_eval(system, N, tau_d, tau_D, T, N_max, d, _source(constants), opts)


def _coro1_eval(
    system: SwitchedSystem,
    N: int,
    tau_d: float,
    tau_D: float,
    T: float,
    N_max: int,
    d: Decay,
    source: str,
    opts: dict[str, Any],
) -> ConditionResult:
    m, tau = system.n_modes, system.tau_s
    base = _s1_base(system)
    Gp, G3 = base.Gamma, base.Gamma3
    Gamma = float(Gp.max())
    if opts["gamma_hat_pairs"] == "all":
        Ghat = float(G3.max())
    else:
        Ghat = max(float(G3[p, q]) for p, q in _pairs(m))
    logN = math.log(N)
    c0 = (N_max * tau / tau_d) * _log(Ghat / Gamma) + math.log(Gamma)
    lhs1 = c0 + (1.0 / T + tau / tau_D - 1.0) * logN
    dwell = np.full((m, m), np.nan)
    for p, q in _pairs(m):
        num = _log(d.rho[p] * d.xi[p, q]) + N_max * _log(d.eta[p, q] / d.lam[p])
        dwell[p, q] = _dwell(num, -_log(d.lam[p]), tau)
    tau_d_min = float(np.nanmax(dwell))
    den = 1.0 - 1.0 / T - c0 / logN  # tau_s/tau_D <= den
    tau_D_min = tau / den if den > 0 else math.inf
    consts: dict[str, float] = {}
    consts.update(_names_p("Gamma", Gp))
    consts["Gamma"] = Gamma
    consts.update(_names_pq("Gamma3", G3, diag=True))
    consts["Gamma_hat"] = Ghat
    consts.update(_names_p("rho", d.rho))
    consts.update(_names_p("lambda", d.lam))
    consts.update(_names_pq("xi", d.xi))
    consts.update(_names_pq("eta", d.eta))
    ineq = (
        Inequality("N > Gamma", "Gamma < N (N odd)", Gamma, float(N), strict=True),
        Inequality(
            "equ_con1_1",
            "(N_max tau_s/tau_d) log(Gamma_hat/Gamma) + (1/T + "
            "tau_s/tau_D - 1) log N + log Gamma <= 0",
            lhs1,
            0.0,
        ),
        Inequality(
            "equ_con2_1",
            "max_pq [log(rho_p xi_pq) + N_max log(eta_pq/lambda_p)] / "
            "(-log lambda_p) * tau_s <= tau_d",
            tau_d_min,
            tau_d,
            note="" if math.isfinite(tau_d_min) else "some lambda_p >= 1",
        ),
        _doSD(T),
    )
    derived: dict[str, Any] = {
        "equ_con1_1_constant": c0,
        "equ_con1_1_log_N": logN,
        "equ_con1_1_form": f"{c0:.4f} + (1/T + tau_s/tau_D - 1) {logN:.4f} <= 0",
        "tau_D_min": tau_D_min,
        "tau_d_min_equ_con2_1": tau_d_min,
    }
    derived.update(_names_pq("tau_d_min_equ_con2_1", dwell))
    return ConditionResult(
        "coro1",
        "S1-cor",
        system.name,
        source,
        {"N": N, "tau_d": tau_d, "tau_D": tau_D, "T": T, "N_max": N_max, "tau_s": tau},
        dict(opts),
        consts,
        ineq,
        derived,
    )


# --------------------------------------------------------------------------- Theorem thm1_ori
def thm1_ori(
    system: SwitchedSystem,
    N: int,
    tau_d: float,
    tau_D: float,
    T: float,
    N_max: int = 2,
    n_max: int = 18,
    constants: Any = "computed",
    **options: Any,
) -> ConditionResult:
    """Theorem ``thm1_ori`` (Strategy 2), constants of Lemma ``lemma4`` / Table ``tab6``.

    Conditions: ``N >= max_p rho_p ||B_p^d|| / (1 - lambda_p)``; (equ_con1_origin)
    ``(1/tau_d) (log(L5/L6) + N_max log(L6/L3)) + (1/tau_D) log(L1/L2) + (1/(T tau_s) +
    1/tau_D) log(L3/L2) + (1/tau_s) log L2 <= 0`` with ``L_i = Lambda-bar^i`` (max over p for
    1-3, over p != q for 5-6); (equ_con2_origin) ``tau_d >= max_pq [log(rho_p xi_pq mathbb
    A_pq^d) + N_max (log eta_pq - log lambda_p)] / (-log lambda_p) * tau_s``; ``T > 1``.

    ``derived``: the printed form ``c_D / tau_D + c_T / T <= r`` of equ_con1_origin at this
    ``tau_d`` (``equ_con1_origin_coef_tau_D``, ``..._coef_T``, ``..._rhs``), so Example C's
    ``0.1071/tau_D + 0.3208/T <= 0.0627`` can be read off, and the least ``tau_d`` equ_con1_origin
    allows at this ``(tau_D, T)``.
    """
    opts = _options("thm1_ori", options)
    N, tau_d, tau_D, T = _common(system, N, tau_d, tau_D, T)
    N_max = _int1("N_max", N_max)
    n_max = _int1("n_max", n_max)
    d = resolve_decay(system, constants, opts["eta_pq"])
    d.require("rho", "lam", "xi", "eta")
    return _thm1_ori_eval(system, N, tau_d, tau_D, T, N_max, n_max, d, _source(constants), opts)


def s2_values(
    system: SwitchedSystem, N: int, n_max: int, d: Decay, opts: Mapping[str, Any]
) -> dict[str, FloatArray]:
    """Lambda^1..6, Psi-bar, Psi-underbar of Lemma lemma4 for the decay constants ``d`` (the same
    numbers as :func:`swq_gym.strategies.s2.s2_constants`; here the decay constants may be any
    :class:`Decay`)."""
    m = system.n_modes
    Bd = _B_d_norms(system)
    G = _open_norms(system)
    L1 = d.rho * d.lam + d.rho * Bd / N
    L2 = d.lam + d.rho * Bd / N
    ells = range(int(opts["psi_l_min"]), n_max + 1)
    Psi = np.array(
        [[psi(d.rho[p], d.lam[p], Bd[p], G[p], N, ell) for ell in ells] for p in range(m)]
    )
    Psi_bar, Psi_under = Psi.max(axis=1), Psi.min(axis=1)
    L3 = Psi_bar ** (1.0 / n_max)
    L4 = _lambda4(system, opts["lambda4"])
    L5 = np.zeros((m, m))
    for p in range(m):
        for q in range(m):
            r = q if opts["lambda5_mode"] == "pre-switch" else p
            fac = max((1.0 - d.lam[r] * Psi_under[r] / Psi_bar[r]) / (d.rho[r] * Bd[r]), 1.0)
            L5[p, q] = fac * L4[p, q]
    L6 = _lambda6(system, opts["lambda6_reading"])
    return {
        "Bd": Bd,
        "L1": L1,
        "L2": L2,
        "L3": L3,
        "L4": L4,
        "L5": L5,
        "L6": L6,
        "Psi_bar": Psi_bar,
        "Psi_under": Psi_under,
    }


def _thm1_ori_eval(
    system: SwitchedSystem,
    N: int,
    tau_d: float,
    tau_D: float,
    T: float,
    N_max: int,
    n_max: int,
    d: Decay,
    source: str,
    opts: dict[str, Any],
) -> ConditionResult:
    m, tau = system.n_modes, system.tau_s
    v = s2_values(system, N, n_max, d, opts)
    Bd = v["Bd"]
    off = ~np.eye(m, dtype=bool)
    L1b, L2b, L3b = float(v["L1"].max()), float(v["L2"].max()), float(v["L3"].max())
    L5b, L6b = float(v["L5"][off].max()), float(v["L6"][off].max())
    with np.errstate(divide="ignore"):
        nb = np.where(d.lam < 1, d.rho * Bd / (1.0 - d.lam), np.inf)
    N_bound = float(nb.max())
    c_d = _log(L5b / L6b) + N_max * _log(L6b / L3b)
    c_D = _log(L1b / L2b) + _log(L3b / L2b)
    c_T = _log(L3b / L2b) / tau
    c_0 = _log(L2b) / tau
    lhs1 = c_d / tau_d + c_D / tau_D + c_T / T + c_0
    rhs_form = -c_0 - c_d / tau_d
    AA, _ = _active_max(system, opts["reading"], opts["tilde_A_columns"])
    dwell = np.full((m, m), np.nan)
    for p, q in _pairs(m):
        num = _log(d.rho[p] * d.xi[p, q] * AA[p, q]) + N_max * (_log(d.eta[p, q]) - _log(d.lam[p]))
        dwell[p, q] = _dwell(num, -_log(d.lam[p]), tau)
    tau_d_min = float(np.nanmax(dwell))
    rest = c_D / tau_D + c_T / T + c_0
    if c_d <= 0:
        tau_d_con1 = 0.0 if rest <= 0 else math.inf
    else:
        tau_d_con1 = c_d / -rest if rest < 0 else math.inf
    consts: dict[str, float] = {}
    consts.update(_names_p("rho", d.rho))
    consts.update(_names_p("lambda", d.lam))
    consts.update(_names_pq("xi", d.xi))
    consts.update(_names_pq("eta", d.eta))
    consts.update(_names_p("||B^d||", Bd))
    consts.update(_names_p("Lambda1", v["L1"]))
    consts.update(_names_p("Lambda2", v["L2"]))
    consts.update(_names_p("Psi_bar", v["Psi_bar"]))
    consts.update(_names_p("Psi_under", v["Psi_under"]))
    consts.update(_names_p("Lambda3", v["L3"]))
    consts.update(_names_pq("Lambda4", v["L4"], diag=True))
    consts.update(_names_pq("Lambda5", v["L5"], diag=True))
    consts.update(_names_pq("Lambda6", v["L6"]))
    consts.update(
        {
            "Lambda_bar1": L1b,
            "Lambda_bar2": L2b,
            "Lambda_bar3": L3b,
            "Lambda_bar5": L5b,
            "Lambda_bar6": L6b,
            "N_bound": N_bound,
        }
    )
    consts.update(_names_pq("AA^d", AA))
    ineq = (
        Inequality(
            "N >= N_bound", "max_p rho_p ||B_p^d|| / (1 - lambda_p) <= N (N odd)", N_bound, float(N)
        ),
        Inequality(
            "equ_con1_origin",
            "(1/tau_d)(log L5/L6 + N_max log L6/L3) + (1/tau_D) log "
            "L1/L2 + (1/(T tau_s) + 1/tau_D) log L3/L2 + (1/tau_s) log L2 <= 0",
            lhs1,
            0.0,
        ),
        Inequality(
            "equ_con2_origin",
            "max_pq [log(rho_p xi_pq AA_pq) + N_max (log eta_pq - "
            "log lambda_p)] / (-log lambda_p) * tau_s <= tau_d",
            tau_d_min,
            tau_d,
            note="" if math.isfinite(tau_d_min) else "some lambda_p >= 1",
        ),
        _doSD(T),
    )
    derived: dict[str, Any] = {
        "equ_con1_origin_coef_tau_d": c_d,
        "equ_con1_origin_coef_tau_D": c_D,
        "equ_con1_origin_coef_T": c_T,
        "equ_con1_origin_const": c_0,
        "equ_con1_origin_rhs": rhs_form,
        "equ_con1_origin_form": f"{c_D:.4f}/tau_D + {c_T:.4f}/T <= {rhs_form:.4f}",
        "tau_d_min_equ_con1_origin": tau_d_con1,
        "tau_d_min_equ_con2_origin": tau_d_min,
    }
    derived.update(_names_pq("tau_d_min_equ_con2_origin", dwell))
    return ConditionResult(
        "thm1_ori",
        "S2",
        system.name,
        source,
        {
            "N": N,
            "tau_d": tau_d,
            "tau_D": tau_D,
            "T": T,
            "N_max": N_max,
            "n_max": n_max,
            "tau_s": tau,
        },
        dict(opts),
        consts,
        ineq,
        derived,
    )


# --------------------------------------------------------------------------- Theorem thm1_zero
def thm1_zero(
    system: SwitchedSystem,
    N: int,
    tau_d: float,
    tau_D: float,
    T: float,
    constants: Any = "computed",
    **options: Any,
) -> ConditionResult:
    """Theorem ``thm1_zero`` (Strategy 3), constants of Lemma ``lemma5`` / Table ``table122``.

    Conditions: ``N >= max_p rho-hat_p ||hat B_p^d K_p|| / (1 - lambda-hat_p)``;
    (equ_con1_zero) ``(1/tau_d) log(U~/U~2) + (1/tau_D) log(U~1 xi-bar/U~2) + (1/(T tau_s) +
    1/tau_D) log(eta-bar/U~2) + log(U~2)/tau_s <= 0`` with ``U~ = max_pq max(Upsilon-hat_pq
    xi-tilde_p, Upsilon^3_pq Upsilon^1_p / Upsilon^2_p)``, ``U~i = max_p Upsilon^i_p``,
    ``xi-bar = max_p max(xi-hat_p, 1)``, ``eta-bar = max_p eta-hat_p``; ``T > 1``.

    ``derived``: the coefficients of ``1/tau_d``, ``1/tau_D``, ``1/T`` and the constant term,
    and the least ``tau_d`` equ_con1_zero allows at this ``(tau_D, T)``.
    """
    opts = _options("thm1_zero", options)
    N, tau_d, tau_D, T = _common(system, N, tau_d, tau_D, T)
    d = resolve_decay(system, constants)
    d.require("rho_hat", "lam_hat", "xi_hat", "eta_hat")
    return _thm1_zero_eval(system, N, tau_d, tau_D, T, d, _source(constants), opts)


def s3_values(system: SwitchedSystem, N: int, d: Decay, opts: Mapping[str, Any]) -> dict[str, Any]:
    """Upsilon^1..4, Upsilon-hat, xi-tilde and the maxima of Theorem thm1_zero for ``d``."""
    m = system.n_modes
    BK = _hat_BK(system)
    U1 = d.rho_hat * d.lam_hat + d.rho_hat * BK / N
    U2 = d.lam_hat + d.rho_hat * BK / N
    U3, U4 = _upsilon34(system, N, opts["hat_A_pq"], opts["upsilon3"], opts["upsilon4"])
    U_hat = np.maximum(U3, U4)
    xi_t = np.maximum(d.xi_hat, 1.0)
    pairs = (
        [(p, q) for p in range(m) for q in range(m)]
        if opts["upsilon_tilde_pairs"] == "all"
        else _pairs(m)
    )
    Ut = max(max(U_hat[p, q] * xi_t[p], U3[p, q] * U1[p] / U2[p]) for p, q in pairs)
    with np.errstate(divide="ignore"):
        nb = np.where(d.lam_hat < 1, d.rho_hat * BK / (1.0 - d.lam_hat), np.inf)
    return {
        "BK": BK,
        "U1": U1,
        "U2": U2,
        "U3": U3,
        "U4": U4,
        "U_hat": U_hat,
        "xi_tilde": xi_t,
        "U_tilde": float(Ut),
        "U1_tilde": float(U1.max()),
        "U2_tilde": float(U2.max()),
        "xi_bar": float(xi_t.max()),
        "eta_bar": float(d.eta_hat.max()),
        "N_bound": float(nb.max()),
    }


def _thm1_zero_eval(
    system: SwitchedSystem,
    N: int,
    tau_d: float,
    tau_D: float,
    T: float,
    d: Decay,
    source: str,
    opts: dict[str, Any],
) -> ConditionResult:
    tau = system.tau_s
    v = s3_values(system, N, d, opts)
    Ut, U1t, U2t = v["U_tilde"], v["U1_tilde"], v["U2_tilde"]
    c_d = _log(Ut / U2t)
    c_D = _log(U1t * v["xi_bar"] / U2t) + _log(v["eta_bar"] / U2t)
    c_T = _log(v["eta_bar"] / U2t) / tau
    c_0 = _log(U2t) / tau
    lhs = c_d / tau_d + c_D / tau_D + c_T / T + c_0
    rest = c_D / tau_D + c_T / T + c_0
    if c_d <= 0:
        tau_d_min = 0.0 if rest <= 0 else math.inf
    else:
        tau_d_min = c_d / -rest if rest < 0 else math.inf
    consts: dict[str, float] = {}
    consts.update(_names_p("rho_hat", d.rho_hat))
    consts.update(_names_p("lambda_hat", d.lam_hat))
    consts.update(_names_p("xi_hat", d.xi_hat))
    consts.update(_names_p("eta_hat", d.eta_hat))
    consts.update(_names_p("||hat B^d K||", v["BK"]))
    consts.update(_names_p("xi_tilde", v["xi_tilde"]))
    consts.update(_names_p("Upsilon1", v["U1"]))
    consts.update(_names_p("Upsilon2", v["U2"]))
    consts.update(_names_pq("Upsilon3", v["U3"], diag=True))
    consts.update(_names_pq("Upsilon4", v["U4"], diag=True))
    consts.update(_names_pq("Upsilon_hat", v["U_hat"], diag=True))
    consts.update(
        {
            "Upsilon_tilde": Ut,
            "Upsilon_tilde1": U1t,
            "Upsilon_tilde2": U2t,
            "xi_bar": v["xi_bar"],
            "eta_bar": v["eta_bar"],
            "N_bound": v["N_bound"],
        }
    )
    ineq = (
        Inequality(
            "N >= N_bound",
            "max_p rho_hat_p ||hat B_p^d K_p|| / (1 - lambda_hat_p) <= N (N odd)",
            v["N_bound"],
            float(N),
        ),
        Inequality(
            "equ_con1_zero",
            "(1/tau_d) log(U~/U~2) + (1/tau_D) log(U~1 xi_bar/U~2) + "
            "(1/(T tau_s) + 1/tau_D) log(eta_bar/U~2) + log(U~2)/tau_s <= 0",
            lhs,
            0.0,
        ),
        _doSD(T),
    )
    derived = {
        "equ_con1_zero_coef_tau_d": c_d,
        "equ_con1_zero_coef_tau_D": c_D,
        "equ_con1_zero_coef_T": c_T,
        "equ_con1_zero_const": c_0,
        "tau_d_min_equ_con1_zero": tau_d_min,
    }
    return ConditionResult(
        "thm1_zero",
        "S3",
        system.name,
        source,
        {"N": N, "tau_d": tau_d, "tau_D": tau_D, "T": T, "tau_s": tau},
        dict(opts),
        consts,
        ineq,
        derived,
    )


# --------------------------------------------------------------------------- Strategy 4
def s4_values(system: SwitchedSystem, N: int, d: Decay) -> dict[str, float]:
    """varphi_1..varphi_5 of Table ``table124`` (= varphi^1, varphi^2 of thm1_ET for the first
    two), as :func:`swq_gym.strategies.s4.s4_constants` (``rho-tilde_p = max(rho-hat_p, 1)`` per
    mode)."""
    m = system.n_modes
    BK = _hat_BK(system)
    rho_t = np.maximum(d.rho_hat, 1.0)
    xi_t = np.maximum(d.xi_hat, 1.0)
    first = rho_t * d.lam_hat + d.rho_hat * BK / N
    later = d.lam_hat + d.rho_hat * BK / N
    with np.errstate(divide="ignore"):
        nb = np.where(d.lam_hat < 1, d.rho_hat * BK / (1.0 - d.lam_hat), np.inf)
    return {
        "varphi_1": float(first.max()),
        "varphi_2": float(later.max()),
        "varphi_3": float((xi_t * d.eta_hat).max()),
        "varphi_4": float(d.eta_hat.max()),
        "varphi_5": float(max(max(d.xi_hat[p], first[p] / later[p], 1.0) for p in range(m))),
        "N_bound": float(nb.max()),
    }


def _s4_common(
    system: SwitchedSystem, N: Any, tau_d: Any, n_min: Any, n_max: Any, constants: Any
) -> tuple[int, float, int, int, Decay]:
    N = _levels(N)
    tau_d = check_positive("tau_d", _need("tau_d", tau_d), " of seconds")
    n_min = _int1("n_min", _need("n_min", n_min))
    n_max = _int1("n_max", _need("n_max", n_max))
    d = resolve_decay(system, constants)
    d.require("rho_hat", "lam_hat", "xi_hat", "eta_hat")
    return N, tau_d, n_min, n_max, d


def _s4_consts(d: Decay, BK: FloatArray, v: dict[str, float]) -> dict[str, float]:
    consts: dict[str, float] = {}
    consts.update(_names_p("rho_hat", d.rho_hat))
    consts.update(_names_p("lambda_hat", d.lam_hat))
    consts.update(_names_p("xi_hat", d.xi_hat))
    consts.update(_names_p("eta_hat", d.eta_hat))
    consts.update(_names_p("||hat B^d K||", BK))
    consts.update(v)
    return consts


def thm_time(
    system: SwitchedSystem,
    N: int,
    tau_d: float,
    n_min: int,
    n_max: int,
    constants: Any = "computed",
    **options: Any,
) -> ConditionResult:
    """Theorem ``thm_time`` (Strategy 4, time-triggered).

    Condition (equ_DoS, strict): ``log(varphi_1 varphi_3) + (n_min - 1) log varphi_2 + (n_max -
    1) log varphi_4 + s log varphi_5 < 0`` with ``s = 1/tau_d`` as printed or ``(n_min + n_max)
    tau_s / tau_d`` (option ``switch_term``). The theorem states no bound on N;
    ``N_bound`` (that of thm1_zero / thm1_ET) is reported for information only.
    ``derived``: the least ``tau_d`` equ_DoS allows.
    """
    opts = _options("thm_time", options)
    N, tau_d, n_min, n_max, d = _s4_common(system, N, tau_d, n_min, n_max, constants)
    return _thm_time_eval(system, N, tau_d, n_min, n_max, d, _source(constants), opts)


def _thm_time_eval(
    system: SwitchedSystem,
    N: int,
    tau_d: float,
    n_min: int,
    n_max: int,
    d: Decay,
    source: str,
    opts: dict[str, Any],
) -> ConditionResult:
    tau = system.tau_s
    v = s4_values(system, N, d)
    calT = (n_min + n_max) * tau
    per = 1.0 if opts["switch_term"] == "as-printed" else calT
    base = (
        _log(v["varphi_1"] * v["varphi_3"])
        + (n_min - 1) * _log(v["varphi_2"])
        + (n_max - 1) * _log(v["varphi_4"])
    )
    sw = _log(v["varphi_5"]) * per
    lhs = base + sw / tau_d
    if sw <= 0:
        tau_d_min = 0.0 if base < 0 else math.inf
    else:
        tau_d_min = sw / -base if base < 0 else math.inf
    consts = _s4_consts(d, _hat_BK(system), v)
    consts["calT"] = calT
    ineq = (
        Inequality(
            "equ_DoS",
            "log(varphi_1 varphi_3) + (n_min-1) log varphi_2 + (n_max-1) "
            "log varphi_4 + "
            + ("(1/tau_d)" if per == 1.0 else "(calT/tau_d)")
            + " log varphi_5 < 0",
            lhs,
            0.0,
            strict=True,
        ),
    )
    return ConditionResult(
        "thm_time",
        "S4-TT",
        system.name,
        source,
        {"N": N, "tau_d": tau_d, "n_min": n_min, "n_max": n_max, "tau_s": tau},
        dict(opts),
        consts,
        ineq,
        {"tau_d_min_equ_DoS": tau_d_min, "equ_DoS_without_switching": base},
        ("thm_time states no bound on N; N_bound is thm1_ET's, for information",),
    )


def thm1_ET(
    system: SwitchedSystem,
    N: int,
    tau_d: float,
    n_min: int,
    n_max: int,
    constants: Any = "computed",
    **options: Any,
) -> ConditionResult:
    """Theorem ``thm1_ET`` (Strategy 4, event-triggered).

    Conditions: ``N >= max_p rho-hat_p ||hat B_p^d K_p|| / (1 - lambda-hat_p)``; ``n_max <
    n_min``; (equ_DoS2) ``(varphi^1)^{calT/tau_d} ((varphi^2)^{calT (1/tau_s - 1/tau_d) - 1}
    varphi^1 + (varphi^2)^{n_min - 1 - calT/tau_d} phi) <= 1`` with ``calT = (n_min + n_max)
    tau_s``; ``phi`` as :func:`swq_gym.strategies.s4._phi` with ``l`` up to ``n_max`` or ``n_max
    - 1`` (option ``phi_l_max``).
    """
    opts = _options("thm1_ET", options)
    N, tau_d, n_min, n_max, d = _s4_common(system, N, tau_d, n_min, n_max, constants)
    return _thm1_ET_eval(system, N, tau_d, n_min, n_max, d, _source(constants), opts)


def _thm1_ET_eval(
    system: SwitchedSystem,
    N: int,
    tau_d: float,
    n_min: int,
    n_max: int,
    d: Decay,
    source: str,
    opts: dict[str, Any],
) -> ConditionResult:
    tau = system.tau_s
    v = s4_values(system, N, d)
    l_max = n_max if opts["phi_l_max"] == "n_max" else n_max - 1
    phi = _phi_cached(system, N, l_max)
    calT = (n_min + n_max) * tau
    v1, v2 = v["varphi_1"], v["varphi_2"]
    lhs = v1 ** (calT / tau_d) * (
        v2 ** (calT * (1.0 / tau - 1.0 / tau_d) - 1.0) * v1 + v2 ** (n_min - 1 - calT / tau_d) * phi
    )
    consts = _s4_consts(d, _hat_BK(system), v)
    consts.update({"varphi^1": v1, "varphi^2": v2, "phi": phi, "calT": calT})
    ineq = (
        Inequality(
            "N >= N_bound",
            "max_p rho_hat_p ||hat B_p^d K_p|| / (1 - lambda_hat_p) <= N (N odd)",
            v["N_bound"],
            float(N),
        ),
        Inequality("n_max < n_min", "n_max < n_min", float(n_max), float(n_min), strict=True),
        Inequality(
            "equ_DoS2",
            "(varphi^1)^(calT/tau_d) ((varphi^2)^(calT(1/tau_s - 1/tau_d)"
            " - 1) varphi^1 + (varphi^2)^(n_min - 1 - calT/tau_d) phi) <= 1",
            lhs,
            1.0,
        ),
    )
    return ConditionResult(
        "thm1_ET",
        "S4-ET",
        system.name,
        source,
        {"N": N, "tau_d": tau_d, "n_min": n_min, "n_max": n_max, "tau_s": tau},
        dict(opts),
        consts,
        ineq,
        {"phi_l_max": l_max},
    )


# --------------------------------------------------------------------------- dispatch
_PARAMS: dict[str, tuple[str, ...]] = {
    "thm1": ("N", "tau_d", "tau_D", "T", "kappa", "n0", "N_max"),
    "coro1": ("N", "tau_d", "tau_D", "T", "N_max"),
    "thm1_ori": ("N", "tau_d", "tau_D", "T", "N_max", "n_max"),
    "thm1_zero": ("N", "tau_d", "tau_D", "T"),
    "thm_time": ("N", "tau_d", "n_min", "n_max"),
    "thm1_ET": ("N", "tau_d", "n_min", "n_max"),
}
ALL_PARAMS = ("N", "tau_d", "tau_D", "T", "kappa", "n0", "N_max", "n_max", "n_min")

_FUNCS: dict[str, Callable[..., ConditionResult]] = {
    "thm1": thm1,
    "coro1": coro1,
    "thm1_ori": thm1_ori,
    "thm1_zero": thm1_zero,
    "thm_time": thm_time,
    "thm1_ET": thm1_ET,
}


def theorem_of(strategy: str) -> str:
    """The theorem label of a strategy name (``"S1"`` -> ``"thm1"``)."""
    try:
        return THEOREMS[strategy]
    except KeyError:
        raise OptionError(
            f"unknown strategy {strategy!r}; choose one of {list(THEOREMS)}"
        ) from None


def default_params(system: SwitchedSystem, strategy: str) -> dict[str, Any]:
    """The parameters the paper uses for this example and strategy (:data:`swq_gym.paper.
    SETTINGS`), with ``kappa``, ``n0`` from :data:`~swq_gym.paper.KAPPA_DEFAULT`,
    :data:`~swq_gym.paper.N0_DEFAULT` and ``N_max`` from the example (2 if not printed).

    Example B's Strategy 3 has no printed ``tau_D``, ``T``: they are derived from the
    intermittent budget, as the paper does for Strategy 4 (Sec. "Strategy 4": ``n0 = kappa = 0``
    gives ``n(t, t0) <= (t - t0)/((n_min + n_max) tau_s)`` and ``|Xi| <= (t - t0) n_max / (n_min
    + n_max)``): ``tau_D = (n_min + n_max) tau_s``, ``T = (n_min + n_max) / n_max``.
    """
    from .. import paper

    theorem = theorem_of(strategy)
    st = dict(paper.SETTINGS.get((system.name, strategy), {}))
    out: dict[str, Any] = {
        "kappa": paper.KAPPA_DEFAULT,
        "n0": paper.N0_DEFAULT,
        "N_max": int(system.paper_constants.get("N_max", 2)),
    }
    out.update(st)
    if theorem == "thm1_zero" and "tau_D" not in out and "n_min" in out and "n_max" in out:
        P = int(out["n_min"]) + int(out["n_max"])
        out["tau_D"] = P * system.tau_s
        out["T"] = P / int(out["n_max"])
    if theorem == "thm1_ori" and "n_max" not in out:
        out["n_max"] = 18
    return {k: out[k] for k in _PARAMS[theorem] if k in out}


def check(
    system: SwitchedSystem | str,
    strategy: str,
    constants: Any = "computed",
    options: Mapping[str, Any] | None = None,
    fill_defaults: bool = True,
    **params: Any,
) -> ConditionResult:
    """The conditions of the theorem of ``strategy`` (:data:`THEOREMS`) for ``system``.

    ``params`` (``N``, ``tau_d``, ``tau_D``, ``T``, ``kappa``, ``n0``, ``N_max``, ``n_max``,
    ``n_min``; ``None`` = unset) override the paper's settings for the example
    (:func:`default_params`, when ``fill_defaults``). Parameters the theorem does not use are
    ignored; unknown ones are errors. ``options`` are the interpretation choices of
    :data:`OPTIONS` for that theorem.
    """
    from .. import systems

    sys_ = systems.resolve(system) if isinstance(system, str) else system
    theorem = theorem_of(strategy)
    unknown = sorted(set(params) - set(ALL_PARAMS))
    if unknown:
        raise OptionError(f"check: unknown parameter(s) {unknown}; allowed: {list(ALL_PARAMS)}")
    given = {k: v for k, v in params.items() if v is not None}
    merged = default_params(sys_, strategy) if fill_defaults else {}
    merged.update(given)
    use = {k: merged.get(k) for k in _PARAMS[theorem] if k in merged}
    required = (
        ("N", "tau_d", "n_min", "n_max")
        if theorem in ("thm_time", "thm1_ET")
        else ("N", "tau_d", "tau_D", "T")
    )
    missing = [k for k in required if k not in use]
    if missing:
        raise OptionError(
            f"{theorem} ({strategy}) on system {sys_.name!r}: parameter(s) "
            f"{', '.join(missing)} required (the paper has no setting for them here)"
        )
    return _FUNCS[theorem](sys_, constants=constants, **use, **dict(options or {}))
