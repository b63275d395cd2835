"""Strategy registry: names, loop kinds and factories (docs/architecture.md, "Stable names": S1, S1-cor, S2, S3,
S4-TT, S4-ET).

Adding a strategy: its module here holds its constants table (computed once, from the paper's
definitions, decay constants from :mod:`.decay`) and its update laws as functions of numbers
(written with :mod:`.elementwise` so that one function serves one row and rows, as
:mod:`.s1`, :mod:`.origin`, :mod:`.s2` and :mod:`.s4` do), with encoder and decoder classes that
call them; register it below (a :class:`StrategySpec`). The reference engine
(:class:`swq_gym.loop.ClosedLoop`) then runs it; the batched engine
(:class:`swq_gym.engines.batch.BatchLoop`) runs it once its ``step`` calls the same law functions on
arrays; a compiled kernel (:mod:`swq_gym.engines.kernels`) calls them too once they are marked
:func:`.elementwise.law` and their file is in :data:`swq_gym._numba_cache.KERNEL_SOURCES`
(as :mod:`.s1`'s are). Its theorem's conditions go in
:mod:`swq_gym.analysis.conditions`, and a trace of it in the fidelity archive
(``scripts/save_traces.py``)."""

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


def _build_s2(system: SwitchedSystem, N: int, E0: float, **opts: Any):
    from .s2 import S2Decoder, S2Encoder, s2_constants

    key = ("s2", N, tuple(sorted(opts.items())))
    consts = per_system(system, key, lambda: s2_constants(system, N, **opts))
    return S2Encoder(system, consts, E0), S2Decoder(system, consts, E0), consts.as_dict()


def _build_s3(system: SwitchedSystem, N: int, E0: float, **opts: Any):
    from .s3 import S3Decoder, S3Encoder, s3_constants

    key = ("s3", N, tuple(sorted(opts.items())))
    consts = per_system(system, key, lambda: s3_constants(system, N, **opts))
    return S3Encoder(system, consts, E0), S3Decoder(system, consts, E0), consts.as_dict()


def _build_s4(system: SwitchedSystem, N: int, E0: float, et: bool, **opts: Any):
    from .s4 import S4ETDecoder, S4ETEncoder, S4TTDecoder, S4TTEncoder, s4_constants

    dec_opt = opts.pop("et_decoder", "replay")
    key = ("s4", N, tuple(sorted(opts.items())))
    consts = per_system(system, key, lambda: s4_constants(system, N, **opts))
    if et:
        return (S4ETEncoder(system, consts, E0),
                S4ETDecoder(system, consts, E0, et_decoder=dec_opt), consts.as_dict())
    return S4TTEncoder(system, consts, E0), S4TTDecoder(system, consts, E0), consts.as_dict()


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
    "S2": StrategySpec(
        "S2", "active", True,
        frozenset({"constants", "n_max", "psi_l_min", "lambda4", "lambda5_mode",
                   "lambda6_reading"}),
        _build_s2, "active controller + origin-centred quantizer + ACK (Lemma 4, Thm 3)", 16,
    ),
    "S3": StrategySpec(
        "S3", "passive", True, frozenset({"constants", "hat_A_pq", "upsilon3", "upsilon4"}),
        _build_s3, "passive ZOH controller + origin-centred quantizer + ACK (Lemma 5, Thm 4)", 16,
    ),
    "S4-TT": StrategySpec(
        "S4-TT", "passive", False, frozenset({"constants", "n_min", "n_max", "tau_d"}),
        lambda s, N, E0, **o: _build_s4(s, N, E0, False, **o),
        "passive, origin-centred, no ACK, time-triggered zoom-out (Thm thm_time)", 0,
    ),
    "S4-ET": StrategySpec(
        "S4-ET", "passive", False,
        frozenset({"constants", "n_min", "n_max", "tau_d", "et_decoder"}),
        lambda s, N, E0, **o: _build_s4(s, N, E0, True, **o),
        "passive, origin-centred, no ACK, event-triggered zoom-out (Thm thm1_ET)", 16,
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


def build(name: str, system: SwitchedSystem, N: int, E0: float, range_floor: float = 0.0,
          **options: Any):
    """``(encoder, decoder, constants_dict)`` for a strategy; unknown options are errors.

    ``range_floor`` (robustness, not in the paper; :mod:`swq_gym.robustness`): the smallest
    range either side's laws may give (0: none, the paper's laws)."""
    sp = spec(name)
    check_kwargs(f"strategy {name}", options, set(sp.options))
    enc, dec, consts = sp.build(system, N, E0, **options)
    if range_floor:
        enc.range_floor = dec.range_floor = float(range_floor)
    return enc, dec, consts
