"""The law slots: a strategy's range laws, compiled by numba, called by the compiled period code
through a function pointer (docs/architecture.md, "Laws once, engines many"; docs/plugins.md).

Every strategy family declares its range laws as ``@law`` functions of numbers on its encoder
and decoder classes (``range_law``; S4-ET's decoder also ``zoom_law``): the origin-centred one
(Strategies 2, 3 and a plug-in on their template,
:class:`~swq_gym.strategies.origin.OriginEncoder`, with their constants per mode pair,
``law_constants(p, q)``), Strategy 1's (S1, S1-cor, :class:`~swq_gym.strategies.s1.S1Encoder`,
on Lemma 1's constants) and Strategy 4's (S4-TT, :class:`~swq_gym.strategies.s4.TTClock`;
S4-ET, :class:`~swq_gym.strategies.s4.S4ETEncoder`, ``S4ETDecoder``; on Table table124's
constants). :func:`origin_slots`, :func:`s1_slots`, :func:`tt_slots` and :func:`et_slots`
compile each law once per process into a C callback of one signature,
``(case, flag_a, flag_b, E, c_0, ..., c_{K-1}) -> float64`` (three int64, then float64s) with
:data:`~swq_gym.strategies.origin.MAX_LAW_CONSTANTS` constants (the unused ones 0); a family's
form (:data:`FORMS`) says how the slot hands them to the law:

* ``"origin"``: ``law(case, first_sync, first_lost, E, c_0, ..., c_{K-1})``; the encoder's law
  gives two slots (the range if packet ``k + 1`` is delivered, and if it is lost), the
  decoder's one;
* ``"s1"``: ``law(case, ack, E, N, gamma, gamma1, gamma2, centre_norm, last)`` from ``flag_a
  = ack`` and ``c_0 .. c_5`` (``last``: the encoder's ``Gamma^3``, the decoder's Case 8 range
  rebuilt); one slot per side;
* ``"s4tt"``, ``"s4et_*"``: the S4 laws with ``c`` rebuilt from the constants' row
  (:data:`~.layout.S4Law`) and the law's own arguments in ``case`` (S4-TT's ``k``),
  ``flag_a`` (S4-ET's ``at_switch``), ``x`` and ``y`` (:data:`FORMS`):
  ``tt_range(E, k, c, tau_s = y, floor)`` gives two slots (the range and the
  Scenario); ``et_encoder_range(E, E_back = x, x_next_norm = y, at_switch, c, floor)``
  three (the range, the case, the zoom-out flag); the ET decoder's quiet law ``(E,
  at_switch, c, floor)`` and zoom law ``(E, E_back = x, c, floor)`` one each.

:func:`~swq_gym.engines.periods.origin_period`, :func:`~swq_gym.engines.periods.s1_period`
and :func:`~swq_gym.engines.periods.s4_period` (and the ET replay,
:func:`~swq_gym.strategies.s4.et_replay` compiled) call the slots they are handed, by their C
addresses (:class:`Slots`, an int64 array; the call is :func:`~.slot_call.call_slot`): so the
period code and the steps around it are compiled once, cached on disk, for the built-in
strategies and any plug-in alike, and a new strategy costs only its own laws' compile (about
0.2 s each). The built-in laws go through the same door (no private path).

A law numba cannot compile is an :class:`~swq_gym.errors.EngineMismatch` naming it and numba's
reason, so ``engine="auto"`` runs the reference engine and says why."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from .. import strategies
from ..errors import EngineMismatch
from ..strategies.origin import MAX_LAW_CONSTANTS, constant_tables, range_law_of
from .layout import (
    G_S4_E0,
    G_S4_FLOOR,
    G_S4_N_MAX,
    G_S4_N_MIN,
    G_S4_PHI,
    G_S4_TAU_D,
    G_S4_VARPHI,
    N_S4_CONSTANTS,
    S4Law,
)

_CACHE: dict[tuple[Any, int, int, str], Any] = {}
#: each law compiled once for its slots (an encoder's law feeds two)
_JITTED: dict[Any, Any] = {}


def _signature() -> Any:
    from numba import types

    return types.float64(types.int64, types.int64, types.int64, types.float64,
                         *([types.float64] * MAX_LAW_CONSTANTS))


#: how a slot of each family's form calls its law (:func:`compiled_law`; ``{used}``: the
#: constants it passes, ``{pick}``: the entry of a pair it returns). The S4 forms rebuild the
#: constants (:data:`~.layout.S4Law`) from the row of :func:`~.periods.s4_tables` (entries
#: :data:`~.layout.G_S4_VARPHI`, ...); the law's own arguments come in the entry of
#: :data:`~.layout.G_S4_E0` (``x``, which no law reads as ``E_0``) and the one after the row
#: (``y``), as :func:`~.periods._call_s4_slot` passes them
_S4 = (f"S4Law(int(c{G_S4_N_MIN}), int(c{G_S4_N_MAX}), c{G_S4_TAU_D}, "
       f"({', '.join(f'c{G_S4_VARPHI + j}' for j in range(5))}), c{G_S4_PHI})")
_FL, _X, _Y = f"c{G_S4_FLOOR}", f"c{G_S4_E0}", f"c{N_S4_CONSTANTS}"
FORMS = {
    "origin": "law(case, flag_a != 0, flag_b != 0, E{used}){pick}",
    "s1": "law(case, flag_a != 0, E, c0, c1, c2, c3, c4, c5){pick}",
    "s4tt": f"as_float(law(E, case, {_S4}, {_Y}, {_FL}){{pick}})",
    "s4et_enc": f"as_float(law(E, {_X}, {_Y}, flag_a != 0, {_S4}, {_FL}){{pick}})",
    "s4et_quiet": f"as_float(law(E, flag_a != 0, {_S4}, {_FL}){{pick}})",
    "s4et_zoom": f"as_float(law(E, {_X}, {_S4}, {_FL}){{pick}})",
}


def as_float(v: Any) -> float:
    """``v`` as a float64, a bool as 1.0 or 0.0: how an S4 slot returns its law's value
    (numba's ``float()`` refuses bools; S4-ET's zoom-out flag is one). Its compiled form is
    registered by :func:`_compiled_as_float`."""
    return float(v)


_AS_FLOAT: list[bool] = []


def _compiled_as_float() -> None:
    """Give :func:`as_float` its numba form (once per process)."""
    if _AS_FLOAT:
        return
    from numba import types
    from numba.extending import overload

    @overload(as_float)
    def _impl(v: Any) -> Any:
        if isinstance(v, types.Boolean):
            def flag(v: Any) -> Any:  # pragma: no cover - compiled
                return 1.0 if v else 0.0
            return flag

        def number(v: Any) -> Any:  # pragma: no cover - compiled
            return float(v)
        return number
    _AS_FLOAT.append(True)


def _jitted(fn: Callable[..., Any]) -> Any:
    """The law ``fn`` compiled for its slots: a law from a file of the kernels' sources with
    their options, cached on disk like them (:func:`swq_gym._numba_cache.kernel`: its stamp is
    the digest of every kernel source, so a change to any recompiles it; ``python -m
    swq_gym.warm`` fills the cache); any other law (a plug-in's) in this process only (its
    dependencies have no such stamp)."""
    import numba

    from .._numba_cache import KERNEL_SOURCES, kernel

    code = getattr(fn, "__code__", None)
    if code is not None and code.co_filename in KERNEL_SOURCES:
        return kernel(fn)
    return numba.njit(error_model="numpy")(fn)


def compiled_law(fn: Callable[..., Any], n_constants: int, index: int,
                 form: str = "origin") -> Any:
    """``fn`` (an ``@law`` function called as :data:`FORMS` ``[form]`` says: for the origin
    family ``(case, first_sync, first_lost, E, *constants)``) as a C callback of the slots'
    signature that passes its first ``n_constants`` constants (the origin form's; S1's passes
    six); ``index`` 0 or 1 takes that entry of the pair ``fn`` returns (an origin encoder's),
    -1 its one value. Compiled once per process and law; an :class:`EngineMismatch` names
    ``fn`` and numba's reason when it does not compile."""
    key = (fn, n_constants, index, form)
    if key in _CACHE:
        return _CACHE[key]
    from numba import cfunc

    from ..elementwise import compiled_forms

    compiled_forms()  # select, negate, ... have their compiled forms
    name = f"{getattr(fn, '__module__', '?')}.{getattr(fn, '__qualname__', repr(fn))}"
    if n_constants > MAX_LAW_CONSTANTS:
        raise EngineMismatch(f"range law {name} takes {n_constants} constants; the compiled "
                             f"engine passes at most {MAX_LAW_CONSTANTS} "
                             "(strategies.origin.MAX_LAW_CONSTANTS)")
    every = ", ".join(f"c{j}" for j in range(MAX_LAW_CONSTANTS))
    used = "".join(f", c{j}" for j in range(n_constants))
    pick = "" if index < 0 else f"[{index}]"
    src = (f"def slot(case, flag_a, flag_b, E, {every}):\n"
           f"    return {FORMS[form].format(used=used, pick=pick)}\n")
    _compiled_as_float()
    scope: dict[str, Any] = {"S4Law": S4Law, "as_float": as_float}
    try:
        if fn not in _JITTED:
            _JITTED[fn] = _jitted(fn)
        scope["law"] = _JITTED[fn]
        exec(src, scope)  # noqa: S102 - a fixed wrapper around the law
        slot = cfunc(_signature(), error_model="numpy")(scope["slot"])
    except Exception as err:  # numba's typing and lowering errors
        first = str(err).strip().splitlines()
        why = next((ln for ln in first if ln.strip() and "ANSI" not in ln), type(err).__name__)
        raise EngineMismatch(f"range law {name} does not compile with numba "
                             f"({type(err).__name__}: {why.strip()})") from err
    _CACHE[key] = slot
    return slot


class Slots:
    """The three range-law slots the period code calls (the encoder's law if packet k+1 is
    delivered, if it is lost, the decoder's), and :attr:`addresses`, the int64 array of their
    C addresses that the kernels take (typing an array is fast, a callback object is not:
    :mod:`.slot_call`). Pickles as its laws, compiled again where it is loaded (an address
    is only valid in its own process)."""

    def __init__(self, keys: tuple[tuple[Any, int, int, str], ...]) -> None:
        import numpy as np

        self.keys = keys
        self.slots = tuple(compiled_law(*k) for k in keys)
        self.addresses = np.array([sl.address for sl in self.slots], dtype=np.int64)

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        return Slots, (self.keys,)


def origin_slots(enc_law: Callable[..., Any], dec_law: Callable[..., Any], n_enc: int,
                 n_dec: int) -> Slots:
    """The slots of an origin-centred strategy: its encoder's range law (if delivered, if
    lost) and its decoder's (``range_law`` of each side's class,
    :func:`~swq_gym.strategies.origin.range_law_of`), taking ``n_enc`` and ``n_dec``
    constants."""
    return Slots(((enc_law, n_enc, 0, "origin"), (enc_law, n_enc, 1, "origin"),
                  (dec_law, n_dec, -1, "origin")))


#: the constants an S1 slot passes (:data:`FORMS`)
N_S1_CONSTANTS = 6


def s1_slots(enc_law: Callable[..., Any], dec_law: Callable[..., Any]) -> Slots:
    """The slots of Strategy 1's family: its encoder's range law (Lemma 1, (equ_Eke):
    ``s1_encoder_range`` or a plug-in's) at :data:`~.layout.SLOT_S1_ENC` and its decoder's
    (Lemma 2, (equ_Ekd): ``s1_decoder_range``) at :data:`~.layout.SLOT_DEC`; the middle slot
    repeats the encoder's."""
    enc = (enc_law, N_S1_CONSTANTS, -1, "s1")
    return Slots((enc, enc, (dec_law, N_S1_CONSTANTS, -1, "s1")))


def tt_slots(enc_law: Callable[..., Any], dec_law: Callable[..., Any]) -> Slots:
    """The slots of Strategy 4-TT: its encoder's range law (Theorem thm_time, (equ_Eke_ack):
    ``tt_range`` or a plug-in's) giving the range (:data:`~.layout.SLOT_TT_RANGE`) and the
    Scenario (:data:`~.layout.SLOT_TT_CASE`), and its decoder's range
    (:data:`~.layout.SLOT_DEC`)."""
    return Slots(((enc_law, 0, 0, "s4tt"), (enc_law, 0, 1, "s4tt"), (dec_law, 0, 0, "s4tt")))


def et_slots(enc_law: Callable[..., Any], dec_law: Callable[..., Any],
             zoom_law: Callable[..., Any]) -> Slots:
    """The slots of Strategy 4-ET: its encoder's range law (Theorem thm1_ET,
    (equ_Eke_ack_et): ``et_encoder_range`` or a plug-in's) giving the range, the case and the
    zoom-out flag (:data:`~.layout.SLOT_ET_RANGE`, ...), its decoder's quiet law
    (``et_quiet_range``, :data:`~.layout.SLOT_ET_QUIET`) and zoom law (``et_zoom_range``,
    :data:`~.layout.SLOT_ET_ZOOM`; (equ_Ekd_ack_et))."""
    return Slots(tuple((enc_law, 0, j, "s4et_enc") for j in range(3))
                 + ((dec_law, 0, -1, "s4et_quiet"), (zoom_law, 0, -1, "s4et_zoom")))


def slots_for(family: str, enc: Any, dec: Any) -> Slots:
    """The slots of ``family``'s period code for the built encoder and decoder (their
    ``range_law``; S4-ET's decoder's ``zoom_law`` too): what the compiled engines run
    (:func:`~.compiled.strategy_slots`), what :func:`family_mismatch` checks compiles, and what
    ``python -m swq_gym.warm`` compiles for every built-in strategy."""
    if family in ("S2", "S3"):
        m = enc.system.n_modes
        return origin_slots(range_law_of(enc), range_law_of(dec),
                            constant_tables(enc, m).shape[2], constant_tables(dec, m).shape[2])
    if family in ("S1", "S1-cor"):
        return s1_slots(range_law_of(enc), range_law_of(dec))
    if family == "S4-TT":
        return tt_slots(range_law_of(enc), range_law_of(dec))
    if family == "S4-ET":
        return et_slots(range_law_of(enc), range_law_of(dec), range_law_of(dec, "zoom_law"))
    raise ValueError(f"slots_for: no law family {family!r}")


def family_mismatch(name: str, enc: Any, dec: Any) -> str:
    """Why the batched and compiled engines cannot run ``name``'s encoder and decoder ("" if
    they can): :func:`swq_gym.strategies.family_mismatch`, and for a plug-in on a template
    (origin, S1, S4-TT), that numba compiles its range laws (the built-in ones do)."""
    why = strategies.family_mismatch(name, enc, dec)
    if why or not strategies.is_plugin(name):
        return why
    try:
        slots_for(strategies.law_family(name), enc, dec)
    except EngineMismatch as err:
        return f"strategy {name!r}: {err}"
    return ""


def check_family(name: str, enc: Any, dec: Any) -> None:
    """That the batched and compiled engines can run the encoder and decoder ``name``'s build
    made (:func:`family_mismatch`), or an :class:`EngineMismatch` naming why (and
    ``engine='reference'``). The engines call it on their prototype loop."""
    why = family_mismatch(name, enc, dec)
    if why:
        raise EngineMismatch(f"{why}; use engine='reference'")
