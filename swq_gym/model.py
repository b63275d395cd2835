"""The plant: a sampled switched linear system, frozen and validated.

Paper: (equ_state) ``dx/dt = A_sigma x + B_sigma u``, modes ``1..m`` (0-based here), sampled every
``tau_s`` seconds, with one state-feedback gain ``K_p`` per mode (``u = K_sigmahat xhat`` for the
active controller, ``u = K_sigmahat c_k`` held for the passive one).
"""

from __future__ import annotations

import json
import sys
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from ._types import FloatArray, JSONDict
from .errors import ModelError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def _matrix(value: Any, name: str, shape: tuple[int, int] | None = None) -> FloatArray:
    """Convert to a 2-D float array; name the culprit on a wrong shape or a non-finite entry."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"{name} is not a numeric matrix: {exc}") from None
    if arr.ndim != 2:
        raise ModelError(f"{name} has {arr.ndim} dimension(s), expected a 2-D matrix")
    if shape is not None and arr.shape != shape:
        raise ModelError(f"{name} has shape {arr.shape}, expected {shape}")
    if not np.all(np.isfinite(arr)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise ModelError(f"{name} has a non-finite entry at index {bad}")
    arr.setflags(write=False)
    return arr


def _rebuild(modes: tuple[Mode, ...], tau_s: float, x0: FloatArray, name: str,
             paper_constants: dict[str, Any], notes: str) -> SwitchedSystem:
    """An unpickled :class:`SwitchedSystem`: the same fields, arrays read-only."""
    for a in (x0, *(m for mode in modes for m in (mode.A, mode.B, mode.K))):
        a.setflags(write=False)
    return SwitchedSystem(modes, tau_s, x0, name, MappingProxyType(paper_constants), notes)


class UnstableModeWarning(UserWarning):
    """A mode's closed loop ``A_p + B_p K_p`` (``u = K x``) is not Hurwitz."""


@dataclass(frozen=True)
class Mode:
    """One subsystem p: ``A_p`` (n x n), ``B_p`` (n x m_u) and its gain ``K_p`` (m_u x n)."""

    A: FloatArray
    B: FloatArray
    K: FloatArray


@dataclass(frozen=True)
class SwitchedSystem:
    """A validated switched system (equ_state) with sampling period ``tau_s`` (seconds).

    Build it with :meth:`from_matrices` (validates every matrix and names the culprit) or load it
    with :meth:`load`. ``x0`` is the initial state used by examples and envs, ``paper_constants``
    holds the decay constants printed in the paper for the example (used only with
    ``constants="paper"``), ``notes`` says where each number comes from.
    """

    modes: tuple[Mode, ...]
    tau_s: float
    x0: FloatArray
    name: str = "custom"
    paper_constants: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))
    notes: str = ""

    def __deepcopy__(self, memo: dict[int, Any]) -> SwitchedSystem:
        """The system itself: it is frozen and its arrays are read-only (so ``gym.make``'s
        copy of an env spec holding a system works, issue 27)."""
        return self

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        """Pickle through :func:`_rebuild` (``paper_constants`` is a read-only mapping, which
        pickle does not take; the rebuilt arrays are read-only again)."""
        return _rebuild, (self.modes, self.tau_s, self.x0, self.name,
                          dict(self.paper_constants), self.notes)

    @property
    def n_modes(self) -> int:
        return len(self.modes)

    @property
    def n_x(self) -> int:
        return int(self.modes[0].A.shape[0])

    @property
    def n_u(self) -> int:
        return int(self.modes[0].B.shape[1])

    @classmethod
    def from_matrices(
        cls,
        A: Any,
        B: Any,
        K: Any,
        tau_s: float,
        x0: Any | None = None,
        name: str = "custom",
        paper_constants: JSONDict | None = None,
        notes: str = "",
    ) -> SwitchedSystem:
        """Validate lists ``A[p]``, ``B[p]``, ``K[p]`` (one entry per mode) and build the system.

        Errors name the matrix, the mode and the shape, e.g. ``K[1] has shape (2, 3), expected
        (2, 4)``.
        """
        try:
            tau = float(tau_s)
        except (TypeError, ValueError):
            raise ModelError(f"tau_s must be a positive number, got {tau_s!r}") from None
        if not np.isfinite(tau) or tau <= 0.0:
            raise ModelError(f"tau_s must be a positive finite number of seconds, got {tau_s!r}")
        for label, v in (("A", A), ("B", B), ("K", K)):
            if isinstance(v, (str, bytes, dict)) or not hasattr(v, "__len__"):
                raise ModelError(f"{label} must list one matrix per mode, got "
                                 f"{type(v).__name__} {str(v)[:40]!r}")
        if not (len(A) == len(B) == len(K)):
            raise ModelError(
                f"A, B and K must list one matrix per mode; got {len(A)}, {len(B)}, {len(K)}"
            )
        if len(A) < 1:
            raise ModelError("a switched system needs at least one mode")
        A0 = _matrix(A[0], "A[0]")
        n = A0.shape[0]
        if A0.shape != (n, n):
            raise ModelError(f"A[0] has shape {A0.shape}, expected a square matrix")
        B0 = _matrix(B[0], "B[0]")
        if B0.shape[0] != n:
            raise ModelError(f"B[0] has shape {B0.shape}, expected ({n}, m_u)")
        nu = B0.shape[1]
        modes = []
        for p in range(len(A)):
            Ap = _matrix(A[p], f"A[{p}]", (n, n))
            Bp = _matrix(B[p], f"B[{p}]", (n, nu))
            Kp = _matrix(K[p], f"K[{p}]", (nu, n))
            modes.append(Mode(Ap, Bp, Kp))
        if x0 is None:
            x0_arr = np.ones(n)
        else:
            x0_arr = np.array(x0, dtype=np.float64).reshape(-1)
            if x0_arr.shape != (n,):
                raise ModelError(f"x0 has shape {x0_arr.shape}, expected ({n},)")
            if not np.all(np.isfinite(x0_arr)):
                raise ModelError("x0 has a non-finite entry")
        x0_arr.setflags(write=False)
        for p, mode in enumerate(modes):  # u = K x: the closed loop is A + B K
            with np.errstate(all="ignore"):
                cl = mode.A + mode.B @ mode.K
            if not np.all(np.isfinite(cl)):
                continue  # entries too large to form A + B K: the flows' own check names it
            try:
                a = float(np.linalg.eigvals(cl).real.max())
            except np.linalg.LinAlgError:  # no convergence: nothing to say about stability
                continue
            if not a < 0:
                warnings.warn(
                    f"system {name!r}: A[{p}] + B[{p}] K[{p}] is not Hurwitz (largest real part "
                    f"of its eigenvalues {a:.4g} >= 0; the sign convention is u = K x): the "
                    "strategies' theorems assume a stabilising gain in every mode",
                    UnstableModeWarning, stacklevel=2)
        return cls(
            modes=tuple(modes),
            tau_s=tau,
            x0=x0_arr,
            name=name,
            paper_constants=MappingProxyType(dict(paper_constants or {})),
            notes=notes,
        )

    def replace(self, **changes: Any) -> SwitchedSystem:
        """A copy with ``tau_s``, ``x0``, ``name`` or ``notes`` changed (validated again)."""
        allowed = {"tau_s", "x0", "name", "notes", "paper_constants"}
        unknown = sorted(set(changes) - allowed)
        if unknown:
            raise ModelError(f"SwitchedSystem.replace: unknown field(s) {unknown}")
        d = self.to_dict()
        d.update({k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in changes.items()})
        return SwitchedSystem.from_dict(d)

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> JSONDict:
        return {
            "name": self.name,
            "tau_s": self.tau_s,
            "x0": self.x0.tolist(),
            "A": [m.A.tolist() for m in self.modes],
            "B": [m.B.tolist() for m in self.modes],
            "K": [m.K.tolist() for m in self.modes],
            "paper_constants": dict(self.paper_constants),
            "notes": self.notes,
        }

    @classmethod
    def from_dict(cls, d: JSONDict) -> SwitchedSystem:
        allowed = {"name", "tau_s", "x0", "A", "B", "K", "paper_constants", "notes"}
        unknown = sorted(set(d) - allowed)
        if unknown:
            raise ModelError(f"unknown field(s) in system description: {unknown}")
        for key in ("A", "B", "K", "tau_s"):
            if key not in d:
                raise ModelError(f"system description lacks the field {key!r}")
        return cls.from_matrices(
            d["A"],
            d["B"],
            d["K"],
            d["tau_s"],
            x0=d.get("x0"),
            name=d.get("name", "custom"),
            paper_constants=d.get("paper_constants"),
            notes=d.get("notes", ""),
        )

    def save(self, path: str | Path) -> None:
        """Write JSON (``.json``) or TOML (``.toml``), atomically."""
        from ._io import atomic_write_text

        path = Path(path)
        if path.suffix == ".json":
            atomic_write_text(path, json.dumps(self.to_dict(), indent=2))
        elif path.suffix == ".toml":
            atomic_write_text(path, _to_toml(self.to_dict()))
        else:
            raise ModelError(f"cannot save {path}: use a .json or .toml file name")

    @classmethod
    def load(cls, path: str | Path) -> SwitchedSystem:
        """Read a system saved by :meth:`save` (JSON or TOML)."""
        path = Path(path)
        if path.suffix not in (".json", ".toml"):
            raise ModelError(f"cannot load {path}: use a .json or .toml file")
        if not path.is_file():
            raise ModelError(f"system file {str(path)!r} does not exist")
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as e:
            raise ModelError(f"cannot read system file {str(path)!r}: {e}") from None
        try:
            d = json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
        except (json.JSONDecodeError, tomllib.TOMLDecodeError) as e:
            raise ModelError(f"system file {str(path)!r} is not valid "
                             f"{path.suffix[1:].upper()}: {e}") from None
        if not isinstance(d, dict):
            raise ModelError(f"system file {str(path)!r} must hold an object (a table) with "
                             f"A, B, K, tau_s; it holds a {type(d).__name__}")
        try:
            return cls.from_dict(d)
        except ModelError as e:
            raise ModelError(f"system file {str(path)!r}: {e}") from None


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(float(v)) if isinstance(v, float) else str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise ModelError(f"cannot write {type(v).__name__} to TOML")


def _to_toml(d: JSONDict) -> str:
    lines = []
    tables = []
    for k, v in d.items():
        if isinstance(v, dict):
            tables.append((k, v))
        else:
            lines.append(f"{k} = {_toml_value(v)}")
    for k, v in tables:
        lines.append(f"\n[{k}]")
        for kk, vv in v.items():
            if isinstance(vv, dict):
                raise ModelError("nested tables deeper than one level are not supported")
            lines.append(f"{json.dumps(kk)} = {_toml_value(vv)}")
    return "\n".join(lines) + "\n"
