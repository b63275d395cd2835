"""The origin family's law slots: a strategy's range laws, compiled by numba, called by the
compiled period code through a function pointer (docs/architecture.md, "Laws once, engines
many"; docs/plugins.md).

An origin-centred strategy (Strategies 2, 3 and a plug-in on their template) declares its range
laws as ``@law`` functions of numbers on its encoder and decoder classes (``range_law``,
:class:`~swq_gym.strategies.origin.OriginEncoder`) and their constants per mode pair
(``law_constants(p, q)``). :func:`origin_slots` compiles each law once per process into a C
callback of one signature, ``(case, first_sync, first_lost, E, c_0, ..., c_{K-1}) ->
float64`` (three int64, then float64s) with
:data:`~swq_gym.strategies.origin.MAX_LAW_CONSTANTS` constants (the unused ones 0). The encoder's law gives two slots (the range if packet ``k + 1`` is delivered,
and if it is lost), the decoder's one. :func:`~swq_gym.engines.periods.origin_period` calls the
slots it is handed, by their C addresses (:class:`Slots`, an int64 array; the call is
:func:`~.slot_call.call_slot`): so the period code and the steps around it are compiled once,
cached on disk, for the built-in strategies and any plug-in alike, and a new strategy costs only
its own laws' compile (about 0.2 s each). The built-in S2 and S3 laws go through the same door
(no private path).

A law numba cannot compile is an :class:`~swq_gym.errors.EngineMismatch` naming it and numba's
reason, so ``engine="auto"`` runs the reference engine and says why."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from .. import strategies
from ..errors import EngineMismatch
from ..strategies.origin import MAX_LAW_CONSTANTS, constant_tables, range_law_of

_CACHE: dict[tuple[Any, int, int], Any] = {}
#: each law compiled once for its slots (an encoder's law feeds two)
_JITTED: dict[Any, Any] = {}


def _signature() -> Any:
    from numba import types

    return types.float64(types.int64, types.int64, types.int64, types.float64,
                         *([types.float64] * MAX_LAW_CONSTANTS))


def compiled_law(fn: Callable[..., Any], n_constants: int, index: int) -> Any:
    """``fn`` (an ``@law`` function ``(case, first_sync, first_lost, E, *constants)``) as a
    C callback of the slots' signature that passes its first ``n_constants`` constants;
    ``index`` 0 or 1 takes that entry of the pair ``fn`` returns (an encoder's), -1 its one value (a
    decoder's). Compiled once per process and law; an :class:`EngineMismatch` names ``fn``
    and numba's reason when it does not compile."""
    key = (fn, n_constants, index)
    if key in _CACHE:
        return _CACHE[key]
    import numba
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
    src = (f"def slot(case, first_sync, first_lost, E, {every}):\n"
           f"    return law(case, first_sync != 0, first_lost != 0, E{used}){pick}\n")
    scope: dict[str, Any] = {}
    try:
        if fn not in _JITTED:
            _JITTED[fn] = numba.njit(error_model="numpy")(fn)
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

    def __init__(self, keys: tuple[tuple[Any, int, int], ...]) -> None:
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
    return Slots(((enc_law, n_enc, 0), (enc_law, n_enc, 1), (dec_law, n_dec, -1)))


def family_mismatch(name: str, enc: Any, dec: Any) -> str:
    """Why the batched and compiled engines cannot run ``name``'s encoder and decoder ("" if
    they can): :func:`swq_gym.strategies.family_mismatch`, and for a plug-in on the origin
    template, that numba compiles its range laws (the built-in ones do)."""
    why = strategies.family_mismatch(name, enc, dec)
    if why or not strategies.is_plugin(name) or strategies.law_family(name) not in ("S2", "S3"):
        return why
    m = enc.system.n_modes
    try:
        origin_slots(range_law_of(enc), range_law_of(dec), constant_tables(enc, m).shape[2],
                     constant_tables(dec, m).shape[2])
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


def _zero(case: Any, first_sync: Any, first_lost: Any, E: Any) -> float:
    return 0.0


def null_slots() -> Slots:
    """Slots for the strategies whose period code calls none (S1, S4): one law giving 0."""
    return Slots(((_zero, 0, -1),) * 3)
