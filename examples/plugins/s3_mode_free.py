"""A strategy plug-in with laws of its own on the origin template: Strategy 3, mode-free.

Strategy 3 (Lemma ``lemma5``, (equ_Eke_zero), (equ_Ekd_zero)) scales its range by factors
that depend on the plant mode ``p`` and the controller mode ``q``: ``Upsilon^1_p``,
``Upsilon^2_p``, ``xi-hat_p eta-hat_p``, ``eta-hat_p``, ``Upsilon^3_pq``, ``Upsilon^4_pq`` and
``Upsilon-hat_pq xi-tilde_p`` (Table ``table122``). This variant uses one factor per case: the
largest of Lemma 5's over the modes (:func:`mode_free_factors`). Each is an upper bound of
Lemma 5's, so its ranges still bound the state wherever Lemma 5's do (no saturation under the
same premises); they zoom in more slowly and out faster. The case selection of Table
``Table:case`` stays Lemma 5's (:mod:`swq_gym.strategies.origin`).

Its laws are its own (:func:`encoder_ranges`, :func:`decoder_range`), on the origin template:
its encoder and decoder subclass :class:`~swq_gym.strategies.origin.OriginEncoder` and
:class:`~swq_gym.strategies.origin.OriginDecoder` and define only ``__init__``, ``range_law``
(the law) and ``law_constants`` (its constants for a mode pair); the decoder's Case 8 is
``origin.case8_range`` of its ``case8_factors``. So it declares ``laws_of="S3"``, and every
engine runs its laws: the reference engine on numbers, the batched engine on arrays over rows,
and the compiled engine compiled by numba and called from Strategy 3's period code
(``swq_gym.engines.law_slots``)::

    swq-gym --plugin examples/plugins/s3_mode_free.py attack --strategy S3-mode-free --horizon 8
    SWQ_GYM_PLUGINS=examples/plugins/s3_mode_free.py python -c \\
        "import gymnasium as gym, swq_gym; print(gym.make('SwqDoS-S3-mode-free-v0').unwrapped.engine_kind)"

It declares no theorem (``check``, ``design`` and ``falsify`` say so).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from swq_gym.elementwise import law, select
from swq_gym.strategies import StateVar, StrategySpec, register
from swq_gym.strategies.origin import OriginDecoder, OriginEncoder, case8_range
from swq_gym.strategies.s3 import s3_constants

NAME = "S3-mode-free"


class Factors(NamedTuple):
    """One factor per case: the largest of Lemma 5's over the modes (Table ``table122``)."""

    U1: float  # Case 1-a: max_p Upsilon^1_p
    U2: float  # Case 1-b: max_p Upsilon^2_p
    lost_first: float  # Case 2-a: max_p xi-hat_p eta-hat_p
    eta: float  # Case 2-b, Cases 7/8 and each step of the Case 8 rebuild: max_p eta-hat_p
    U3: float  # Case 3: max_pq Upsilon^3_pq
    U4: float  # Case 6: max_pq Upsilon^4_pq
    switch_lost: float  # Cases 4, 5, the Case 8 rebuild's first step: max_pq Upsilon-hat xi-tilde


def mode_free_factors(system: Any, N: int, **options: Any) -> Factors:
    """The :class:`Factors` from Lemma 5's constants (``swq_gym.strategies.s3.s3_constants``)."""
    c = s3_constants(system, N, **options)
    return Factors(float(np.max(c.U1)), float(np.max(c.U2)), float(np.max(c.lost_first)),
                   float(np.max(c.decay.eta_hat)), float(np.max(c.U3)), float(np.max(c.U4)),
                   float(np.max(c.switch_lost)))


# --------------------------------------------------------------------------- the laws
@law
def encoder_ranges(case: Any, first_sync: Any, first_lost: Any, E: Any, U1: Any, U2: Any,
                   lost_first: Any, eta: Any, U3: Any, U4: Any, switch_lost: Any) -> Any:
    """``(E if packet k+1 is delivered, E if it is lost)`` after period ``k`` of the encoder's
    ``case`` (1, 2, 3 for 3/4, 5 for 5/6, 7 for 7/8): Lemma 5's (equ_Eke_zero) with one factor
    per case."""
    if_delivered = select(case == 1, select(first_sync, U1, U2),
                          select(case == 2, select(first_lost, lost_first, eta),
                                 select(case == 3, U3, select(case == 5, U4, eta))))
    if_lost = select(case == 1, select(first_sync, U1, U2),
                     select(case == 2, select(first_lost, lost_first, eta),
                            select((case == 3) | (case == 5), switch_lost, eta)))
    return if_delivered * E, if_lost * E


@law
def decoder_range(case: Any, first_sync: Any, first_lost: Any, E: Any, U1: Any, U2: Any,
                  lost_first: Any, eta: Any, U3: Any, U4: Any, switch_lost: Any) -> Any:
    """The decoder's range after period ``k`` of its ``case`` (1, 2, 3, 6; Case 8 is
    ``origin.case8_range``): Lemma 5's (equ_Ekd_zero) with one factor per case."""
    g = select(case == 1, select(first_sync, U1, U2),
               select(case == 2, select(first_lost, lost_first, eta), select(case == 3, U3, U4)))
    return g * E


# --------------------------------------------------------------------------- the state
class ModeFreeEncoder(OriginEncoder):
    """Lemma 5's encoder with :func:`encoder_ranges` as its range law."""

    range_law = staticmethod(encoder_ranges)

    def __init__(self, system: Any, N: int, E0: float, f: Factors) -> None:
        super().__init__(system, N, E0)
        self.f = f

    def law_constants(self, p: int, q: int) -> tuple[float, ...]:
        return tuple(self.f)  # the same factors in every mode pair


class ModeFreeDecoder(OriginDecoder):
    """Lemma 5's lazy decoder with :func:`decoder_range` as its range law, Case 8 rebuilt by
    ``origin.case8_range`` from ``case8_factors``: ``switch_lost``, then ``eta`` per period."""

    range_law = staticmethod(decoder_range)

    def __init__(self, system: Any, N: int, E0: float, f: Factors) -> None:
        super().__init__(system, N, E0)
        self.f = f
        m = system.n_modes
        self.case8_factors = (np.full((m, m), f.switch_lost), np.full((m, m), f.eta))

    def law_constants(self, p: int, q: int) -> tuple[float, ...]:
        return tuple(self.f)


def build(system: Any, N: int, E0: float, **options: Any
          ) -> tuple[ModeFreeEncoder, ModeFreeDecoder, dict[str, Any]]:
    """The mode-free encoder and decoder on :func:`mode_free_factors`."""
    f = mode_free_factors(system, N, **options)
    return (ModeFreeEncoder(system, N, E0, f), ModeFreeDecoder(system, N, E0, f),
            {"N": N, **f._asdict()})


_STATE = (StateVar("range", (), "E_k"), StateVar("centre", ("n_x",), "the origin"))
SPEC = register(StrategySpec(
    name=NAME, loop="passive", ack=True,
    options=frozenset({"constants", "hat_A_pq", "upsilon3", "upsilon4"}), build=build,
    description="Strategy 3 (Lemma 5) with one zoom factor per case, the largest over the modes",
    extra_bits=16, encoder_state=_STATE, decoder_state=_STATE,
    laws=(encoder_ranges, decoder_range, case8_range),
    settings_of="S3",
    # its own range laws on the origin template: every engine calls them (compiled by numba)
    laws_of="S3",
))
