"""A strategy plug-in from outside the paper: Strategy 3 with a 1.5x zoom-out factor.

Strategy 3 (Lemma ``lemma5``, (equ_Eke_zero), (equ_Ekd_zero)) zooms out under DoS by the decay
constant ``eta-hat_p`` (Case 2-b, Cases 7/8; ``xi-hat_p eta-hat_p`` in Case 2-a, and the
Case 4/5/8 ranges through ``Upsilon-hat_pq xi-tilde_p``' rebuild steps). This variant zooms
out by :data:`FACTOR` ``* eta-hat_p`` instead: a more cautious quantizer that trades a faster
range growth under attack for a margin against saturation. Everything else is Lemma 5's:
the case selection of Table ``Table:case`` (:mod:`swq_gym.strategies.origin`), the constants of
Table ``table122`` (:func:`swq_gym.strategies.s3.s3_constants`), computed from the scaled
decay constants (:func:`zoom_out`).

Its theorem: ``eta-hat_p`` enters Lemma 5 and Theorem ``thm1_zero`` only as an upper bound of
the state's growth over a lost period, and ``FACTOR * eta-hat_p >= eta-hat_p`` is one too. So
Theorem ``thm1_zero``'s conditions (equ_con1_zero) on the scaled constants are a sufficient
condition for this variant: its laws are Lemma 5's on those constants. ``check``, ``design``
and ``falsify`` test them::

    swq-gym --plugin examples/plugins/s3_zoom.py check --strategy S3-zoom
    swq-gym --plugin examples/plugins/s3_zoom.py attack --strategy S3-zoom --horizon 8

Its laws are Lemma 5's classes (:class:`~swq_gym.strategies.s3.S3Encoder`,
:class:`~swq_gym.strategies.s3.S3Decoder`) on its own constants, so it declares
``laws_of="S3"``: the batched and compiled engines run it (``gym.make("SwqDoS-S3-zoom-v0")``
steps the compiled kernel).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from swq_gym.analysis.conditions import resolve_decay, thm1_zero
from swq_gym.elementwise import law
from swq_gym.strategies import StateVar, StrategySpec, Theorem, register
from swq_gym.strategies.decay import Decay, decay_constants
from swq_gym.strategies.origin import decoder_case, encoder_case, first_lost, fresh_after
from swq_gym.strategies.s3 import S3Decoder, S3Encoder, s3_constants

NAME = "S3-zoom"
#: The zoom-out factor relative to Lemma 5's ``eta-hat_p``.
FACTOR = 1.5


@law
def zoom_out(eta_hat: Any, factor: Any) -> Any:
    """The zoom-out factor of a lost period: ``factor * eta-hat_p`` (Lemma 5, Case 2-b, has
    ``eta-hat_p``: ``factor = 1``)."""
    return factor * eta_hat


def zoomed(d: Decay, factor: float = FACTOR) -> Decay:
    """The decay constants with ``eta-hat_p`` scaled by :func:`zoom_out`."""
    return replace(d, eta_hat=zoom_out(d.eta_hat, factor),
                   source=f"{d.source}, eta_hat x {factor:g}")


def build(system: Any, N: int, E0: float, constants: str = "computed",
          **options: Any) -> tuple[S3Encoder, S3Decoder, dict[str, Any]]:
    """Lemma 5's encoder and decoder on Table ``table122`` of the scaled decay constants."""
    d = constants if isinstance(constants, Decay) else decay_constants(system, constants)
    c = s3_constants(system, N, constants=zoomed(d), **options)
    return S3Encoder(system, c, E0), S3Decoder(system, c, E0), {**c.as_dict(),
                                                                 "zoom_factor": FACTOR}


def conditions(system: Any, *, constants: Any = "computed", **params: Any) -> Any:
    """Theorem ``thm1_zero`` (equ_con1_zero) on the scaled constants (module docstring)."""
    return thm1_zero(system, constants=zoomed(resolve_decay(system, constants)), **params)


_STATE = (StateVar("range", (), "E_k"), StateVar("centre", ("n_x",), "the origin"))
SPEC = register(StrategySpec(
    name=NAME, loop="passive", ack=True,
    options=frozenset({"constants", "hat_A_pq", "upsilon3", "upsilon4"}), build=build,
    description=f"Strategy 3 (Lemma 5) zooming out by {FACTOR:g} eta-hat_p under DoS",
    extra_bits=16, encoder_state=_STATE, decoder_state=_STATE,
    laws=(zoom_out, encoder_case, decoder_case, first_lost, fresh_after),
    theorem=Theorem("thm1_zero", conditions,
                    "Theorem thm1_zero (equ_con1_zero) on eta-hat scaled by 1.5"),
    settings_of="S3",
    # its encoder and decoder are Lemma 5's classes on its own constants: the batched and
    # compiled engines run it (the env's default engine is then the compiled one)
    laws_of="S3",
))
