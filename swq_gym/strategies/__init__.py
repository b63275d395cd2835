"""Strategy registry: names, loop kinds and factories (docs/architecture.md, "Stable names": S1, S1-cor, S2, S3,
S4-TT, S4-ET), and the public door for new ones: :func:`register` a :class:`StrategySpec`.

A strategy is one module (docs/plugins.md has a worked example). It declares its state
(:class:`StateVar`: the encoder's and the decoder's variables, with shapes), its laws as
functions of numbers marked :func:`.elementwise.law`, its constants (computed in ``build``, once,
from the paper's definitions or the user's), and optionally its theorem (:class:`Theorem`, for
``check``, ``design`` and ``falsify``). ``build(system, N, E0, **options)`` returns the encoder
and decoder objects that call those laws, and the constants as a dict. The built-in strategies
below go through the same :class:`StrategySpec`. A module outside the package is found by
:mod:`.plugins` (the entry-point group ``swq_gym.strategies``, ``swq-gym --plugin``,
``SWQ_GYM_PLUGINS``). The reference engine (:class:`swq_gym.loop.ClosedLoop`) runs every
registered strategy; the batched and compiled engines run the built-in ones and the plug-ins
whose ``laws_of`` names the period code they fit (on its family's template, laws of their
own: :func:`family_mismatch`; :func:`reference_only` says why a plug-in without it falls
back). A built-in's theorem's conditions are
in :mod:`swq_gym.analysis.conditions`, and a trace of it in the fidelity archive
(``scripts/save_traces.py``)."""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._cache import per_system
from ..errors import OptionError, PluginError, check_kwargs
from ..model import SwitchedSystem

#: The symbolic sizes a :class:`StateVar` shape may use (besides ints).
SIZES = ("n_x", "n_u", "n_modes")


@dataclass(frozen=True)
class StateVar:
    """One variable of an encoder's or a decoder's state: the attribute ``name`` of the object
    ``build`` returns, and its ``shape`` (``()`` a number; ints and the sizes of :data:`SIZES`,
    e.g. ``("n_x",)`` a state-sized vector). :func:`build` checks the objects against it."""

    name: str
    shape: tuple[int | str, ...] = ()
    doc: str = ""


@dataclass(frozen=True)
class Theorem:
    """A plug-in's stability theorem, for ``check``, ``design`` and ``falsify``.

    ``like``: the label of the built-in theorem (:data:`swq_gym.analysis.conditions.THEOREMS`'s
    values: ``thm1``, ``coro1``, ``thm1_ori``, ``thm1_zero``, ``thm_time``, ``thm1_ET``) whose
    design parameters and premises (the DoS budget, the switching signal) this one shares: the
    falsifier draws attacks inside those premises. ``conditions(system, *, constants, **params)``
    returns a :class:`~swq_gym.analysis.conditions.ConditionResult` (the inequalities and the
    verdict) for the design parameters of ``like``; ``doc`` cites where it comes from."""

    like: str
    conditions: Callable[..., Any]
    doc: str = ""


@dataclass(frozen=True)
class StrategySpec:
    """A strategy, as :func:`register` takes it.

    ``name`` (letters, digits, ``.``, ``_``, ``-``; it names the Gym ids
    ``SwqDoS-<name>-v0``), ``loop`` (``"active"``: a predictor, z = [x; e]; ``"passive"``:
    ZOH, z = [x; u]), ``ack`` (Network i with an ACK, or ii), ``options`` (the keyword options
    ``build`` takes), ``build(system, N, E0, **options) -> (encoder, decoder, constants dict)``,
    ``description`` (one line), ``extra_bits`` (payload bits beyond the label and the mode).
    Declarations: ``encoder_state``, ``decoder_state`` (:class:`StateVar`), ``laws`` (the
    functions marked :func:`.elementwise.law` the encoder and decoder call), ``theorem``
    (:class:`Theorem` or None), ``settings_of`` (a built-in strategy whose paper settings,
    :data:`swq_gym.paper.SETTINGS`, fill unset parameters: N, dwell time, DoS budget,
    default switching), ``laws_of`` (the built-in strategy whose period code the batched and
    compiled engines run this strategy with, :func:`law_family`: ``build`` may return its own
    subclasses of that family's template classes with laws of its own, or those classes on
    constants of its own; checked on the built objects, :func:`family_mismatch`), ``source`` (set by :mod:`.plugins`: the plug-in it came from)."""

    name: str
    loop: str
    ack: bool
    options: frozenset[str]
    build: Callable[..., tuple[Any, Any, dict[str, Any]]]
    description: str
    extra_bits: int
    encoder_state: tuple[StateVar, ...] = ()
    decoder_state: tuple[StateVar, ...] = ()
    laws: tuple[Callable[..., Any], ...] = ()
    theorem: Theorem | None = None
    settings_of: str | None = None
    laws_of: str | None = None
    source: str = field(default="swq_gym", compare=False)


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


#: the state every built-in side keeps (the range law's range, the quantizer's centre), and
#: Strategy 1's predictor replica (encoder) / controller predictor (decoder): declared as a
#: plug-in declares its own (:class:`StateVar`), checked by :func:`build`
_RANGE_CENTRE = (StateVar("range", (), "E_k"), StateVar("centre", ("n_x",), "x*_k"))
_S1_STATE = _RANGE_CENTRE + (StateVar("predictor", ("n_x",), "xhat(t_k^-)"),)

_BUILTINS: dict[str, StrategySpec] = {
    "S1": StrategySpec(
        "S1", "active", True, frozenset({"gamma1_factor", "decoder_centre"}),
        lambda s, N, E0, **o: _build_s1(s, N, E0, False, **o),
        "active controller + quantizer centred on the prediction + ACK (Lemmas 1-2, Thm 1)", 16,
        encoder_state=_S1_STATE, decoder_state=_S1_STATE,
    ),
    "S1-cor": StrategySpec(
        "S1-cor", "active", True, frozenset({"gamma1_factor", "decoder_centre", "cor_n"}),
        lambda s, N, E0, **o: _build_s1(s, N, E0, True, **o),
        "Strategy 1 with switches only at sampling instants (Corollary 1)", 16,
        encoder_state=_S1_STATE, decoder_state=_S1_STATE,
    ),
    "S2": StrategySpec(
        "S2", "active", True,
        frozenset({"constants", "n_max", "psi_l_min", "lambda4", "lambda5_mode",
                   "lambda6_reading"}),
        _build_s2, "active controller + origin-centred quantizer + ACK (Lemma 4, Thm 3)", 16,
        encoder_state=_RANGE_CENTRE, decoder_state=_RANGE_CENTRE,
    ),
    "S3": StrategySpec(
        "S3", "passive", True, frozenset({"constants", "hat_A_pq", "upsilon3", "upsilon4"}),
        _build_s3, "passive ZOH controller + origin-centred quantizer + ACK (Lemma 5, Thm 4)", 16,
        encoder_state=_RANGE_CENTRE, decoder_state=_RANGE_CENTRE,
    ),
    "S4-TT": StrategySpec(
        "S4-TT", "passive", False, frozenset({"constants", "n_min", "n_max", "tau_d"}),
        lambda s, N, E0, **o: _build_s4(s, N, E0, False, **o),
        "passive, origin-centred, no ACK, time-triggered zoom-out (Thm thm_time)", 0,
        encoder_state=_RANGE_CENTRE, decoder_state=_RANGE_CENTRE,
    ),
    "S4-ET": StrategySpec(
        "S4-ET", "passive", False,
        frozenset({"constants", "n_min", "n_max", "tau_d", "et_decoder"}),
        lambda s, N, E0, **o: _build_s4(s, N, E0, True, **o),
        "passive, origin-centred, no ACK, event-triggered zoom-out (Thm thm1_ET)", 16,
        encoder_state=_RANGE_CENTRE, decoder_state=_RANGE_CENTRE,
    ),
}


#: The built-in strategies (the paper's); every other registered name is a plug-in.
BUILTIN: tuple[str, ...] = tuple(_BUILTINS)
_REGISTRY: dict[str, StrategySpec] = {}
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9._-]*\Z")
_THEOREM_LABELS = ("thm1", "coro1", "thm1_ori", "thm1_zero", "thm_time", "thm1_ET")
_LISTENERS: list[Callable[[StrategySpec], None]] = []
#: The plug-in being loaded (:mod:`.plugins` sets it), recorded as the ``source`` of what it
#: registers.
_LOADING: list[str] = []


def names() -> list[str]:
    """Every registered strategy, built-in ones first."""
    return list(_REGISTRY)


def _check_spec(sp: Any) -> None:
    """Every field of a spec :func:`register` is given, or a :class:`PluginError` naming it."""
    if not isinstance(sp, StrategySpec):
        raise PluginError(f"register takes a StrategySpec, got {type(sp).__name__}")
    where = f"strategy {sp.name!r}"
    if not isinstance(sp.name, str) or not _NAME.match(sp.name):
        raise PluginError(f"strategy name {sp.name!r}: letters, digits, '.', '_' and '-', "
                          "starting with a letter (it names the Gym ids SwqDoS-<name>-v0)")
    if sp.loop not in ("active", "passive"):
        raise PluginError(f"{where}: loop must be 'active' or 'passive', got {sp.loop!r}")
    if not isinstance(sp.ack, bool):
        raise PluginError(f"{where}: ack must be True (Network i) or False, got {sp.ack!r}")
    if not isinstance(sp.options, frozenset) or not all(isinstance(o, str) for o in sp.options):
        raise PluginError(f"{where}: options must be a frozenset of names, got {sp.options!r}")
    if not callable(sp.build):
        raise PluginError(f"{where}: build must be callable, got {sp.build!r}")
    if isinstance(sp.extra_bits, bool) or not isinstance(sp.extra_bits, int) \
            or sp.extra_bits < 0:
        raise PluginError(f"{where}: extra_bits must be an int >= 0, got {sp.extra_bits!r}")
    for side in ("encoder_state", "decoder_state"):
        for v in getattr(sp, side):
            if not isinstance(v, StateVar) or not all(
                    (isinstance(d, int) and d >= 0) or d in SIZES for d in v.shape):
                raise PluginError(f"{where}: {side} holds StateVar(name, shape) with shape "
                                  f"entries ints or {SIZES}, got {v!r}")
    if sp.laws_of is not None:
        if sp.laws_of not in BUILTIN:
            raise PluginError(f"{where}: laws_of must be a built-in strategy {BUILTIN}, got "
                              f"{sp.laws_of!r}")
        fam = _REGISTRY.get(sp.laws_of)
        if fam is not None and (fam.loop, fam.ack) != (sp.loop, sp.ack):
            raise PluginError(f"{where}: laws_of={sp.laws_of!r} is a {fam.loop} loop with "
                              f"ack={fam.ack}, this spec says {sp.loop} with ack={sp.ack}")
    for fn in sp.laws:
        if not callable(fn):
            raise PluginError(f"{where}: laws must be functions (marked @law), got {fn!r}")
    if sp.theorem is not None:
        if not isinstance(sp.theorem, Theorem) or not callable(sp.theorem.conditions):
            raise PluginError(f"{where}: theorem must be a Theorem(like, conditions), got "
                              f"{sp.theorem!r}")
        if sp.theorem.like not in _THEOREM_LABELS:
            raise PluginError(f"{where}: Theorem.like must be one of {_THEOREM_LABELS}, got "
                              f"{sp.theorem.like!r}")
    if sp.settings_of is not None and sp.settings_of not in BUILTIN:
        raise PluginError(f"{where}: settings_of must be a built-in strategy {BUILTIN}, got "
                          f"{sp.settings_of!r}")


def register(spec: StrategySpec) -> StrategySpec:
    """Add a strategy (the public door; docs/plugins.md). Registering the same spec again is a
    no-op (a plug-in loaded twice); another spec under a registered name is a
    :class:`PluginError` naming both sources. Returns the spec as registered (its ``source``
    the plug-in being loaded, if any); the Gym ids of a new strategy are registered at once
    once :mod:`swq_gym.envs` is imported."""
    _check_spec(spec)
    if _LOADING and spec.source == "swq_gym":
        from dataclasses import replace

        spec = replace(spec, source=_LOADING[-1])
    have = _REGISTRY.get(spec.name)
    if have is not None:
        if have == spec:
            return have
        raise PluginError(f"strategy {spec.name!r} from {spec.source} is already registered "
                          f"(from {have.source}); choose another name")
    _REGISTRY[spec.name] = spec
    for fn in _LISTENERS:
        fn(spec)
    return spec


def on_register(fn: Callable[[StrategySpec], None]) -> None:
    """Call ``fn(spec)`` for every strategy registered from now on (the Gym ids use this)."""
    _LISTENERS.append(fn)


def spec(name: str) -> StrategySpec:
    try:
        return _REGISTRY[name]
    except KeyError:
        raise OptionError(f"unknown strategy {name!r}; choose one of {names()} (a plug-in "
                          "is registered by --plugin, SWQ_GYM_PLUGINS or an entry point: "
                          "docs/plugins.md)") from None


def is_plugin(name: str) -> bool:
    """Whether ``name`` is registered and not one of the :data:`BUILTIN` strategies."""
    return name in _REGISTRY and name not in BUILTIN


def law_family(name: str) -> str:
    """The built-in strategy whose engine forms (batched, compiled) run ``name``'s laws: a
    built-in strategy is its own; a plug-in has its ``laws_of`` (its build returns that
    strategy's encoder and decoder on its own constants), or "" (its laws are new: the
    reference engine runs it)."""
    if name in BUILTIN:
        return name
    sp = _REGISTRY.get(name)
    return (sp.laws_of or "") if sp is not None else ""


#: What a plug-in's encoder and decoder on the origin template may define: its constants
#: (``__init__``, ``law_constants``; the decoder's ``case8_factors``) and its laws
#: (``range_law``).
TEMPLATE_METHODS = frozenset({"__init__", "law_constants", "range_law"})


@dataclass(frozen=True)
class _Template:
    """A law family's template: its encoder's and decoder's classes (module, class), the
    methods a plug-in's subclasses may define (on Strategy 1's and Strategy 4's: its constants,
    ``__init__``, keeping the :class:`~.s1.S1Constants` / :class:`~.s4.S4Constants` as ``c``,
    and its laws, called on those constants), the name the errors give it, and the calls of its
    laws of a fixed form (encoder's, decoder's; none on the origin template, whose laws take
    ``law_constants``)."""

    encoder: tuple[str, str]
    decoder: tuple[str, str]
    methods: frozenset[str] = TEMPLATE_METHODS
    where: str = "origin"
    calls: tuple[str, ...] = ()
    decoder_laws: tuple[str, ...] = ("range_law",)


_S1_METHODS = frozenset({"__init__", "range_law"})
_S1_CALL = "range_law(case, ack, E, N, gamma, gamma1, gamma2, centre_norm, last)"
_TT_CALL = "range_law(E, k, c, tau_s, floor) -> (E, scenario)"
#: The templates, one per law family: a plug-in with ``laws_of`` one of these may return its
#: own subclasses of the template's classes, defining only its methods; the engines call its
#: range laws (the batched engine on arrays, the compiled one compiled:
#: :mod:`swq_gym.engines.law_slots`). The built-in strategies are these classes themselves.
_TEMPLATES = {
    "S2": _Template(("s2", "S2Encoder"), ("origin", "OriginDecoder")),
    "S3": _Template(("origin", "OriginEncoder"), ("origin", "OriginDecoder")),
    "S1": _Template(("s1", "S1Encoder"), ("s1", "S1Decoder"), _S1_METHODS, "S1",
                    (_S1_CALL, _S1_CALL)),
    "S1-cor": _Template(("s1", "S1Encoder"), ("s1", "S1Decoder"), _S1_METHODS, "S1",
                        (_S1_CALL, _S1_CALL)),
    "S4-TT": _Template(("s4", "S4TTEncoder"), ("s4", "S4TTDecoder"), _S1_METHODS, "S4-TT",
                       (_TT_CALL, _TT_CALL)),
    "S4-ET": _Template(("s4", "S4ETEncoder"), ("s4", "S4ETDecoder"), _S1_METHODS | {"zoom_law"},
                       "S4-ET", ("range_law(E, E_back, x_next_norm, at_switch, c, floor) -> "
                                 "(E, case, zoomed)", "range_law(E, at_switch, c, floor) and "
                                 "zoom_law(E, E_back, c, floor)"), ("range_law", "zoom_law")),
}


def _overrides(obj: Any, base: type, allowed: frozenset[str] = TEMPLATE_METHODS) -> list[str]:
    """The methods of ``base`` that ``obj``'s class redefines, other than ``allowed``."""
    out: list[str] = []
    mro = type(obj).__mro__
    for cls in mro[: mro.index(base)]:  # the classes (mixins too) that come before the base
        out += [k for k, v in vars(cls).items() if k not in allowed
                and callable(getattr(base, k, None)) and callable(v) and k not in out]
    return out


def family_mismatch(name: str, enc: Any, dec: Any) -> str:
    """Why the batched and compiled engines cannot run ``name``'s encoder and decoder as its
    law family's (:func:`law_family`), "" if they can. A built-in strategy runs; a plug-in
    without ``laws_of`` does not (:func:`reference_only`); with ``laws_of`` S2 or S3 (the
    origin template) its objects are subclasses of the template's bases defining only
    :data:`TEMPLATE_METHODS`, with range laws numba compiles (:func:`_template_laws`); with
    ``laws_of`` S1 or S1-cor (Strategy 1's template), S4-TT or S4-ET, subclasses of that
    strategy's classes (``S1Encoder``, ``S1Decoder``, ...) defining only its template's
    methods (:data:`_TEMPLATES`, :func:`_fixed_template`)."""
    fam = law_family(name)
    if name in BUILTIN:
        return ""
    if not fam:
        return reference_only(name)
    import importlib

    t = _TEMPLATES[fam]
    eb, db = (getattr(importlib.import_module(f"{__name__}.{mod}"), cls)
              for mod, cls in (t.encoder, t.decoder))
    where, allowed = t.where, t.methods
    for what, obj, base in (("encoder", enc, eb), ("decoder", dec, db)):
        if not isinstance(obj, base):
            return (f"strategy {name!r} declares laws_of={fam!r}, but its build made a "
                    f"{type(obj).__name__} {what}, not a subclass of {base.__name__} (the "
                    f"{where} template the engines run)")
        extra = _overrides(obj, base, allowed)
        if extra:
            return (f"strategy {name!r} declares laws_of={fam!r}, but its {what} "
                    f"{type(obj).__name__} redefines {', '.join(extra)}: on the {where} "
                    f"template only {', '.join(sorted(allowed))} (its constants "
                    "and laws) are its own, the rest is the engines' period code")
    if t.calls:
        return _fixed_template(name, fam, enc, dec)
    return _template_laws(name, enc, dec)


def _fixed_template(name: str, fam: str, enc: Any, dec: Any) -> str:
    """Why the engines cannot run a plug-in on Strategy 1's or 4's template ("" if they
    can): S1's encoder's Corollary 1 flag is its family's, and each side has its laws as
    functions (numba compiling them the engines check:
    :func:`swq_gym.engines.law_slots.family_mismatch`)."""
    from .origin import range_law_of

    if fam.startswith("S1") and bool(getattr(enc, "corollary", False)) != (fam == "S1-cor"):
        return (f"strategy {name!r}: laws_of={fam!r} but its encoder has "
                f"corollary={getattr(enc, 'corollary', None)!r}")
    t = _TEMPLATES[fam]
    sides = [("encoder", enc, "range_law", 0)]
    sides += [("decoder", dec, attr, 1) for attr in t.decoder_laws]
    for what, obj, attr, j in sides:
        if not callable(range_law_of(obj, attr)):
            return (f"strategy {name!r}: its {what} {type(obj).__name__}'s {attr} is not a "
                    f"function (the {fam} template calls {t.calls[j]})")
    return ""


def _template_laws(name: str, enc: Any, dec: Any) -> str:
    """Why the engines cannot run the range laws of a plug-in on the origin template ("" if
    they can): each side declares ``range_law`` and ``law_constants`` (the same count of
    finite constants for every mode pair). That numba compiles both laws the engines check
    (:func:`swq_gym.engines.law_slots.family_mismatch`)."""
    from .origin import constant_tables, range_law_of

    counts = []
    for what, obj in (("encoder", enc), ("decoder", dec)):
        if range_law_of(obj) is None:
            return (f"strategy {name!r}: its {what} {type(obj).__name__} declares no range_law "
                    "(the origin template's engines call range_law(case, first_sync, "
                    "first_lost, E, *law_constants(p, q)))")
        try:
            counts.append(constant_tables(obj, obj.system.n_modes).shape[2])
        except ValueError as err:
            return f"strategy {name!r}: {err}"
    return ""


def reference_only(name: str) -> str:
    """Why ``name`` runs on the reference engine only, from its name alone ("" for a built-in
    strategy or a plug-in with ``laws_of``, whose built objects :func:`family_mismatch` then
    checks). A plug-in without ``laws_of`` falls back to the reference engine: the engines'
    period code is written per law family, not generated from any plug-in's laws (issue 28)."""
    if not is_plugin(name) or law_family(name):
        return ""
    return (f"strategy {name!r} is a plug-in (from {_REGISTRY[name].source}) with laws of its "
            "own (no laws_of): the batched and compiled engines run a plug-in only on a built-in "
            "family's period code (laws_of), so "
            "it runs on the reference engine")


def settings_name(name: str) -> str:
    """The strategy whose paper settings (:data:`swq_gym.paper.SETTINGS`) ``name`` takes: its
    ``settings_of``, else itself."""
    sp = _REGISTRY.get(name)
    return sp.settings_of if sp is not None and sp.settings_of else name


def _size(system: SwitchedSystem, d: int | str) -> int:
    if isinstance(d, int):
        return d
    return {"n_x": system.n_x, "n_u": system.n_u, "n_modes": system.n_modes}[d]


def _check_state(name: str, side: str, obj: Any, state: tuple[StateVar, ...],
                 system: SwitchedSystem) -> None:
    """The declared state of ``obj`` is there, with its shape, or a :class:`PluginError`."""
    for v in state:
        if not hasattr(obj, v.name):
            raise PluginError(f"strategy {name!r}: its {side} has no attribute {v.name!r} "
                              f"(declared in {side}_state)")
        want = tuple(_size(system, d) for d in v.shape)
        got = np.shape(getattr(obj, v.name))
        if got != want:
            raise PluginError(f"strategy {name!r}: {side}.{v.name} has shape {got}, "
                              f"declared {v.shape} = {want}")


def build(name: str, system: SwitchedSystem, N: int, E0: float, range_floor: float = 0.0,
          **options: Any):
    """``(encoder, decoder, constants_dict)`` for a strategy; unknown options are errors.

    ``range_floor`` (robustness, not in the paper; :mod:`swq_gym.robustness`): the smallest
    range either side's laws may give (0: none, the paper's laws)."""
    sp = spec(name)
    check_kwargs(f"strategy {name}", options, set(sp.options))
    enc, dec, consts = sp.build(system, N, E0, **options)
    _check_state(name, "encoder", enc, sp.encoder_state, system)
    _check_state(name, "decoder", dec, sp.decoder_state, system)
    if range_floor:
        enc.range_floor = dec.range_floor = float(range_floor)
    return enc, dec, consts


for _sp in _BUILTINS.values():  # the built-in strategies go through the same door
    register(_sp)

__all__ = ["BUILTIN", "SIZES", "StateVar", "StrategySpec", "Theorem", "build", "family_mismatch",
           "is_plugin",
           "names", "on_register", "reference_only", "register", "settings_name", "spec"]


def _discover() -> None:
    """The installed plug-ins and those of ``SWQ_GYM_PLUGINS`` (:mod:`.plugins`), loaded when
    the registry is first imported: every user of a strategy name sees them (``import
    swq_gym`` itself imports nothing, so ``swq-gym --help`` stays fast)."""
    from . import plugins

    plugins.discover()


_discover()
