"""Beyond the paper: plant model mismatch, process disturbance, measurement noise, range floor.

None of this is in the paper (docs/paper-mapping.md, "Beyond the paper: robustness options").
The paper's strategies assume the encoder, decoder, predictor and controller know the plant
exactly and measure ``x(t_k)`` without error. A :class:`Robustness` relaxes that:

* ``mismatch = delta`` (relative): the *plant* is ``A_i' = A_i + delta ||A_i|| D^A_i`` and
  ``B_i' = B_i + delta ||B_i|| D^B_i`` (``||.||`` the induced infinity norm, the paper's), each
  ``D`` a seeded standard-normal matrix scaled to ``||D|| = 1``, so ``||A_i' - A_i|| = delta
  ||A_i||`` exactly. The strategies (encoder, decoder, predictor, gains ``K_i``, every constant)
  keep the nominal matrices. ``plant=`` gives an explicit perturbed system instead.
* ``disturbance = w``: at every sampling instant ``t_{k+1}`` the state jumps by ``w xi_k``,
  ``xi_k`` uniform in ``[-1, 1]^n`` (so ``||w xi_k|| <= w``): the discrete-time additive
  disturbance ``x_{k+1} = (period map) + w_k``, drawn after the period's flow.
* ``noise = v``: the encoder measures ``y_k = x(t_k) + v eta_k``, ``eta_k`` uniform in
  ``[-1, 1]^n``; everything the encoder reads of the state (the quantizer input, Strategy 4-ET's
  trigger on ``x(t_{k+1})``) is ``y``. The trace keeps the true ``x``.
* ``range_floor = E_min``: every range a strategy's law produces, on the encoder and on the
  decoder alike (also inside the decoders' history rebuilds), is ``max(law, E_min)``; ``E_0`` is
  kept. The same operation on both sides keeps them in sync bit for bit.

All options default to off, and off means the loop runs exactly as without them (bit for bit).
The random parts draw from three independent children of one seed
(``numpy.random.SeedSequence(seed).spawn(3)``: mismatch, disturbance, noise), so turning one on
does not change the draws of another, and the same seed gives the same trajectory.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._types import FloatArray, JSONDict
from .errors import OptionError
from .model import SwitchedSystem

#: The option names, as keyword arguments of the envs and flags of ``swq-gym simulate``.
OPTIONS = ("mismatch", "disturbance", "noise", "range_floor")

Seed = int | np.random.SeedSequence | np.random.Generator | None


def check_level(name: str, value: Any) -> float:
    """``value`` as a finite float ``>= 0``, or an :class:`OptionError` naming ``name``."""
    if isinstance(value, bool):
        raise OptionError(f"{name} must be a finite number >= 0, got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise OptionError(f"{name} must be a finite number >= 0, got {value!r}") from None
    if not (math.isfinite(x) and x >= 0.0):
        raise OptionError(f"{name} must be a finite number >= 0, got {value!r}")
    return x


def _inf_norm(M: FloatArray) -> float:
    """Induced infinity norm (max absolute row sum), the paper's ``||.||``."""
    return float(np.abs(M).sum(axis=1).max()) if M.size else 0.0


@dataclass(frozen=True)
class Robustness:
    """The robustness options of one closed loop (all off by default; see the module docstring).

    ``mismatch``, ``disturbance``, ``noise`` and ``range_floor`` are finite numbers ``>= 0``
    (an :class:`OptionError` names a bad one); ``plant`` is an explicit true plant (same shapes
    and ``tau_s`` as the nominal system; checked by :meth:`true_plant`), exclusive with
    ``mismatch``.
    """

    mismatch: float = 0.0
    disturbance: float = 0.0
    noise: float = 0.0
    range_floor: float = 0.0
    plant: SwitchedSystem | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        """Validate (and convert to float) every level; check ``plant``."""
        for name in OPTIONS:
            object.__setattr__(self, name, check_level(name, getattr(self, name)))
        if self.plant is not None:
            if not isinstance(self.plant, SwitchedSystem):
                raise OptionError(f"plant must be a SwitchedSystem, got "
                                  f"{type(self.plant).__name__}")
            if self.mismatch:
                raise OptionError("give either mismatch (a seeded perturbation) or plant (an "
                                  "explicit perturbed system), not both")

    @property
    def on(self) -> bool:
        """Whether any option is on (off: the loop is the paper's, bit for bit)."""
        return bool(self.mismatch or self.disturbance or self.noise or self.range_floor
                    or self.plant is not None)

    @property
    def inexact(self) -> bool:
        """Whether the encoder's measurement can differ from the nominal model's prediction
        (mismatch, an explicit plant, disturbance or noise; the floor alone keeps it exact)."""
        return bool(self.mismatch or self.disturbance or self.noise or self.plant is not None)

    def as_dict(self) -> JSONDict:
        """The options that are on, for summaries (``{}`` when all are off)."""
        d: JSONDict = {k: getattr(self, k) for k in OPTIONS if getattr(self, k)}
        if self.plant is not None:
            d["plant"] = self.plant.name
        return d

    def describe(self) -> str:
        """One line, e.g. ``mismatch=0.01, range_floor=0.001`` (``off`` when all are off)."""
        d = self.as_dict()
        return ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
                         for k, v in d.items()) or "off"

    def true_plant(self, system: SwitchedSystem, rng: np.random.Generator) -> SwitchedSystem:
        """The plant the loop flows: ``plant``, the seeded perturbation of ``system``
        (``mismatch``) or ``system`` itself."""
        if self.plant is not None:
            check_plant(self.plant, system)
            return self.plant
        if self.mismatch:
            return perturbed(system, self.mismatch, rng)
        return system


def robustness_from(mismatch: Any = 0.0, disturbance: Any = 0.0, noise: Any = 0.0,
                    range_floor: Any = 0.0, plant: SwitchedSystem | None = None
                    ) -> Robustness | None:
    """A :class:`Robustness` from the flat options (the env and CLI names), or None when all
    are off (so a default config holds no robustness object at all)."""
    r = Robustness(mismatch, disturbance, noise, range_floor, plant)
    return r if r.on else None


def check_plant(plant: SwitchedSystem, system: SwitchedSystem) -> None:
    """An explicit true plant must have the nominal system's shapes and sampling period."""
    if (plant.n_modes, plant.n_x, plant.n_u) != (system.n_modes, system.n_x, system.n_u):
        raise OptionError(
            f"plant {plant.name!r} has {plant.n_modes} modes, n_x = {plant.n_x}, n_u = "
            f"{plant.n_u}; the nominal system {system.name!r} has {system.n_modes}, "
            f"{system.n_x}, {system.n_u}")
    if plant.tau_s != system.tau_s:
        raise OptionError(f"plant {plant.name!r} has tau_s = {plant.tau_s}, the nominal system "
                          f"{system.name!r} tau_s = {system.tau_s}")


def _unit(rng: np.random.Generator, shape: tuple[int, int]) -> FloatArray:
    """A standard-normal matrix scaled to unit induced infinity norm."""
    D = rng.standard_normal(shape)
    nrm = _inf_norm(D)
    return D / nrm if nrm > 0 else D


def perturbed(system: SwitchedSystem, delta: float, rng: np.random.Generator) -> SwitchedSystem:
    """``A_i + delta ||A_i|| D^A_i``, ``B_i + delta ||B_i|| D^B_i`` per mode (the module
    docstring's rule; draws in the order A_0, B_0, A_1, B_1, ...); ``K_i``, ``tau_s``, ``x0``
    are the nominal ones (the plant's ``K`` is never used: the controller's gain is nominal)."""
    delta = check_level("mismatch", delta)
    A, B = [], []
    for mode in system.modes:
        A.append(mode.A + delta * _inf_norm(mode.A) * _unit(rng, mode.A.shape))
        B.append(mode.B + delta * _inf_norm(mode.B) * _unit(rng, mode.B.shape))
    import warnings

    from .model import UnstableModeWarning

    with warnings.catch_warnings():  # the true plant's A + B K is the user's experiment
        warnings.simplefilter("ignore", UnstableModeWarning)
        return SwitchedSystem.from_matrices(
            A, B, [m.K for m in system.modes], system.tau_s, x0=system.x0,
            name=f"{system.name}~mismatch={delta:g}",
            notes=f"{system.name} with a seeded relative perturbation {delta:g} (robustness)")


def streams(seed: Seed) -> tuple[np.random.Generator, np.random.Generator,
                                 np.random.Generator]:
    """Three independent generators (mismatch, disturbance, noise) from one seed: an int, a
    ``SeedSequence``, a ``Generator`` (its children: ``Generator.spawn``, which leaves its own
    draws untouched) or None (fresh OS entropy)."""
    if isinstance(seed, np.random.Generator):
        spawn = getattr(seed, "spawn", None)
        if spawn is not None:
            a, b, c = spawn(3)
            return a, b, c
        seed = seed.bit_generator._seed_seq  # type: ignore[attr-defined]  # numpy < 1.25
    if isinstance(seed, bool) or (seed is not None and not isinstance(
            seed, (int, np.integer, np.random.SeedSequence))):
        raise OptionError(f"seed must be an integer, a SeedSequence, a Generator or None, got "
                          f"{seed!r}")
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(
        None if seed is None else int(seed))
    a, b, c = (np.random.default_rng(s) for s in ss.spawn(3))
    return a, b, c


class Perturbations:
    """The random parts of one loop's robustness (what :class:`~swq_gym.loop.ClosedLoop`
    draws): the disturbance jump after each period and the measurement noise at each instant."""

    def __init__(self, options: Robustness, n_x: int, disturbance_rng: np.random.Generator,
                 noise_rng: np.random.Generator) -> None:
        """Bind the options to a loop's state size and its two generators."""
        self.options = options
        self.n = n_x
        self.w, self.v = options.disturbance, options.noise
        self._d_rng, self._n_rng = disturbance_rng, noise_rng

    def disturbance(self) -> FloatArray | None:
        """``w xi_k`` with ``xi_k`` uniform in ``[-1, 1]^n``, or None when off."""
        if not self.w:
            return None
        return self.w * self._d_rng.uniform(-1.0, 1.0, self.n)

    def noise(self) -> FloatArray | None:
        """``v eta_k`` with ``eta_k`` uniform in ``[-1, 1]^n``, or None when off."""
        if not self.v:
            return None
        return self.v * self._n_rng.uniform(-1.0, 1.0, self.n)
