"""Strategy registry: names, loop kinds and factories (DESIGN.md contract: S1, S1-cor, S2, S3,
S4-TT, S4-ET)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from .._cache import per_system
from ..errors import OptionError, check_kwargs
from ..model import SwitchedSystem


@dataclass(frozen=True)
class StrategySpec:
    name: str
    loop: str  # "active" (predictor, z = [x; e]) or "passive" (ZOH, z = [x; u])
    ack: bool  # Network i (True) or ii (False)
    options: frozenset[str]
    build: Callable[..., tuple[Any, Any, dict[str, Any]]]
    description: str
    extra_bits: int


def _build_s1(system: SwitchedSystem, N: int, E0: float, corollary: bool, **opts: Any):
    from .s1 import S1Decoder, S1Encoder, s1_constants

    factor = opts.get("gamma1_factor", "lemma")
    consts = per_system(system, ("s1", N, factor), lambda: s1_constants(system, N, factor))
    enc = S1Encoder(system, consts, E0, corollary=corollary)
    dec = S1Decoder(system, consts, E0, corollary=corollary,
                    decoder_centre=opts.get("decoder_centre", "consistent"),
                    cor_n=opts.get("cor_n", "consistent"))
    return enc, dec, consts.as_dict()


_REGISTRY: dict[str, StrategySpec] = {
    "S1": StrategySpec(
        "S1", "active", True, frozenset({"gamma1_factor", "decoder_centre"}),
        lambda s, N, E0, **o: _build_s1(s, N, E0, False, **o),
        "active controller + quantizer centred on the prediction + ACK (Lemmas 1-2, Thm 1)", 16,
    ),
    "S1-cor": StrategySpec(
        "S1-cor", "active", True, frozenset({"gamma1_factor", "decoder_centre", "cor_n"}),
        lambda s, N, E0, **o: _build_s1(s, N, E0, True, **o),
        "Strategy 1 with switches only at sampling instants (Corollary 1)", 16,
    ),
}


def names() -> list[str]:
    return list(_REGISTRY)


def register(spec: StrategySpec) -> None:
    _REGISTRY[spec.name] = spec


def spec(name: str) -> StrategySpec:
    try:
        return _REGISTRY[name]
    except KeyError:
        raise OptionError(f"unknown strategy {name!r}; choose one of {names()}") from None


def build(name: str, system: SwitchedSystem, N: int, E0: float, **options: Any):
    """``(encoder, decoder, constants_dict)`` for a strategy; unknown options are errors."""
    sp = spec(name)
    check_kwargs(f"strategy {name}", options, set(sp.options))
    return sp.build(system, N, E0, **options)
