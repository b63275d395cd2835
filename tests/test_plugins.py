"""Strategy plug-ins (swq_gym.strategies.register, .plugins; docs/plugins.md): the two examples
of examples/plugins through the CLI, gym.make, the vector envs, the game and the worst-case
search, and the three discovery routes."""

from __future__ import annotations

import importlib.metadata
import json
import os
import subprocess
import sys
import textwrap
import uuid
import warnings
from fractions import Fraction
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from swq_gym import simulate, strategies
from swq_gym.cli import main
from swq_gym.elementwise import law, select
from swq_gym.errors import EngineFallback, OptionError, PluginError
from swq_gym.strategies import StateVar, StrategySpec, Theorem, plugins
from swq_gym.strategies.s1 import s1_decoder_range, s1_encoder_range
from swq_gym.strategies.s3 import S3Decoder, s3_encoder_ranges
from swq_gym.strategies.s4 import et_encoder_range, et_zoom_range, tt_range

ROOT = Path(__file__).resolve().parents[1]
STATIC = str(ROOT / "examples" / "plugins" / "static_range.py")
ZOOM = str(ROOT / "examples" / "plugins" / "s3_zoom.py")
FREE = str(ROOT / "examples" / "plugins" / "s3_mode_free.py")
#: (plug-in file, strategy name, declares a theorem)
EXAMPLES = [(STATIC, "Static", False), (ZOOM, "S3-zoom", True),
            (FREE, "S3-mode-free", False)]
#: the engine each example's searches run on: Static has laws of its own off any template
#: (reference); S3-zoom is Lemma 5's laws on its own constants and S3-mode-free its own laws on
#: the origin template (laws_of="S3": batched)
SEARCH_ENGINE = {"Static": "reference", "S3-zoom": "batched", "S3-mode-free": "batched"}


@pytest.fixture(scope="module", autouse=True)
def _examples() -> None:
    warnings.simplefilter("ignore", EngineFallback)
    plugins.load_all([STATIC, ZOOM, FREE])


def _json(capsys: pytest.CaptureFixture[str]) -> dict:
    out = capsys.readouterr().out
    return json.loads(out[out.index("{"):])


# ------------------------------------------------------------------------------ the CLI
@pytest.mark.parametrize("path,name,_", EXAMPLES)
@pytest.mark.parametrize("where", ["before", "after"])
def test_simulate_takes_the_plugin_before_or_after_the_subcommand(capsys, path, name, _, where):
    args = ["simulate", "--strategy", name, "--t-end", "2", "--summary"]
    argv = ["--plugin", path, *args] if where == "before" else [*args, f"--plugin={path}"]
    assert main(argv) == 0
    d = _json(capsys)
    assert d["strategy"] == name and d["steps"] == 40
    assert "paper setting A/S3" in d["defaults_used"]["N"]  # settings_of="S3"


@pytest.mark.parametrize("path,name,_", EXAMPLES)
def test_attack_finds_and_replays_a_worst_case(capsys, path, name, _):
    assert main(["--plugin", path, "attack", "--strategy", name, "--horizon", "6",
                 "--json"]) == 0
    d = _json(capsys)
    assert d["strategy"] == name and len(d["jam"]) == 6 and d["exact"] is True
    assert d["engine"] == SEARCH_ENGINE[name]
    assert d["replayed"]["growth"] == pytest.approx(d["growth"], rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("path,name,_", EXAMPLES)
def test_evaluate_at_a_tiny_size(capsys, tmp_path, path, name, _):
    assert main(["--plugin", path, "evaluate", "--strategy", name, "--attacker", "random",
                 "--episodes", "2", "--no-progress", "--out", str(tmp_path)]) == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["strategy"] == name and m["episodes"] == 2


@pytest.mark.parametrize("path,name,_", EXAMPLES)
def test_sweep_at_a_tiny_size(capsys, tmp_path, path, name, _):
    assert main(["--plugin", path, "sweep", "--strategies", name, "--attackers", "random",
                 "--seeds", "1", "--size", "2", "--no-progress", "--out", str(tmp_path)]) == 0
    rows = (tmp_path / "sweep.csv").read_text().splitlines()
    assert len(rows) == 1 + 4 and all(name in r for r in rows[1:])


@pytest.mark.parametrize("side", ["attacker", "defender"])
def test_train_at_a_tiny_step_count(capsys, tmp_path, side):
    assert main(["--plugin", STATIC, "train", side, "--strategy", "Static", "--timesteps",
                 "128", "--n-envs", "1", "--eval-episodes", "1", "--no-progress",
                 "--run-dir", str(tmp_path)]) == 0
    assert (tmp_path / "model.zip").is_file()


def test_check_and_design_use_a_declared_theorem(capsys):
    assert main(["--plugin", ZOOM, "check", "--strategy", "S3-zoom", "--json"]) in (0, 1)
    zoom = _json(capsys)
    assert main(["check", "--strategy", "S3", "--json"]) in (0, 1)
    s3 = _json(capsys)
    assert zoom["theorem"] == s3["theorem"] == "thm1_zero"
    lhs = {r["label"]: r["lhs"] for r in zoom["inequalities"]}
    lhs3 = {r["label"]: r["lhs"] for r in s3["inequalities"]}
    # eta-hat x 1.5 enters equ_con1_zero's (1/(T tau_s) + 1/tau_D) log(eta_bar / U~2) term
    assert lhs["equ_con1_zero"] > lhs3["equ_con1_zero"]
    assert main(["--plugin", ZOOM, "design", "--strategy", "S3-zoom"]) in (0, 1)


@pytest.mark.parametrize("cmd", ["check", "design", "falsify"])
def test_a_plugin_without_a_theorem_says_so(capsys, cmd):
    assert main(["--plugin", STATIC, cmd, "--strategy", "Static"]) == 2
    err = capsys.readouterr().err
    assert "'Static'" in err and "declares no theorem" in err
    assert "unknown strategy" not in err


# ------------------------------------------------------------------------------ the envs
#: the engine each example's envs run on by default (as SEARCH_ENGINE: compiled for laws_of)
ENGINE_KIND = {"Static": "reference", "S3-zoom": "compiled", "S3-mode-free": "compiled"}


@pytest.mark.parametrize("name", list(ENGINE_KIND))
@pytest.mark.parametrize("side", ["SwqDoS", "SwqDoSDefender"])
def test_registered_ids_pass_check_env(side, name):
    env = gym.make(f"{side}-{name}-v0")
    assert env.spec.kwargs["strategy"] == name and env.spec.max_episode_steps == 600
    check_env(env.unwrapped, skip_render_check=True)
    assert env.unwrapped.engine_kind == ENGINE_KIND[name]
    env.close()


def _run(engine: str, B: int = 3, K: int = 120, name: str = "S3-zoom",
         system: str = "A", seed: int = 0, switching: bool = True) -> dict[str, np.ndarray]:
    """``K`` periods of ``B`` rows on ``engine``: 40% of the packets lost at random (``seed``),
    and (``switching``) the mode flipped every 40 periods."""
    from swq_gym.engines import make_engine

    e = make_engine(system, name, 3, B, engine)
    rng = np.random.default_rng(seed)
    lost = rng.random((K, B)) < 0.4
    mode = np.zeros(B, dtype=np.int64)
    out: dict[str, list[np.ndarray]] = {"x": [], "enc_range": [], "dec_range": []}
    for k in range(K):
        if switching:
            mode = np.where(k % 40 == 39, 1 - mode, mode)
        e.step(lost[k], mode)
        for f in out:
            out[f].append(np.array(getattr(e, f), dtype=float).copy())
    return {f: np.array(v) for f, v in out.items()}


def _agree(ref: dict, bat: dict, com: dict) -> None:
    """The batched run equals the reference bit for bit, the compiled one to rounding."""
    for f in ref:
        np.testing.assert_array_equal(bat[f], ref[f], err_msg=f)
        np.testing.assert_allclose(com[f], ref[f], rtol=1e-9, atol=1e-12, err_msg=f)


def _first_difference_ratio(ranges: np.ndarray, plain: np.ndarray) -> float:
    """The ratio of a plug-in's range to its family's where they first differ."""
    k, row = np.argwhere(ranges != plain)[0]
    return float(ranges[k, row] / plain[k, row])


def _steps_compiled(name: str) -> None:
    """The plug-in's attacker id runs on the compiled engine, and steps."""
    env = gym.make(f"SwqDoS-{name}-v0")
    assert env.unwrapped.engine_kind == "compiled"
    env.reset(seed=0)
    env.step(env.action_space.sample())
    env.close()


@pytest.mark.parametrize("name,system", [("S3-zoom", "A"), ("S3-mode-free", "A"),
                                         ("S3-mode-free", "C")])
def test_a_plugin_with_laws_of_runs_on_every_engine(name, system):
    """laws_of="S3" (Lemma 5's classes on other constants, or laws of its own on the origin
    template): the batched engine equals the reference bit for bit, the compiled engine to
    rounding; and the constants are the plug-in's, not S3's."""
    ref, bat, com = (_run(e, name=name, system=system)
                     for e in ("reference", "batched", "compiled"))
    _agree(ref, bat, com)
    # the run left the attack-free stretch: Case 8 and the zoom-outs were exercised
    assert np.ptp(np.log(ref["enc_range"])) > 1.0
    from swq_gym.engines import make_engine

    assert make_engine(system, name, 3, 1, "batched").constants != \
        make_engine(system, "S3", 3, 1, "batched").constants


def test_the_mode_free_ranges_bound_lemma_5s():
    """S3-mode-free's factors are the largest of Lemma 5's, so under one attack its encoder's
    range is never below S3's (the same packets are lost: the range does not steer the DoS)."""
    s3 = simulate("A", "S3", 175, 3.0, dos=_lost(60))
    mf = simulate("A", "S3-mode-free", 175, 3.0, dos=_lost(60))
    assert np.all(mf.enc_range >= s3.enc_range * (1 - 1e-12))
    assert np.any(mf.enc_range > s3.enc_range * 1.01)


def _registered(base: str, **changes) -> str:  # type: ignore[no-untyped-def]
    from dataclasses import replace

    sp = strategies.register(replace(strategies.spec(base), name=f"Sub{uuid.uuid4().hex[:6]}",
                                     source="swq_gym", **changes))
    return sp.name


@law
def _affine_ranges(case, first_sync, first_lost, E, *c):  # type: ignore[no-untyped-def]
    """Lemma 5's encoder law plus 1e-3: not multiplier * E (a law of a test plug-in)."""
    d, lo = s3_encoder_ranges(case, first_sync, first_lost, E, *c)
    return d + 1e-3, lo + 1e-3


def _opaque_range(case, first_sync, first_lost, E, *c):  # type: ignore[no-untyped-def]
    """A law numba cannot compile (a Fraction): the reference engine runs it."""
    return float(Fraction(E) * 2) if case == 1 else 2.0 * E


def _with_encoder(cls):  # type: ignore[no-untyped-def]
    zoom = strategies.spec("S3-zoom")

    def build(system, N, E0, **opts):  # type: ignore[no-untyped-def]
        enc, dec, c = zoom.build(system, N, E0, **opts)
        return cls(system, enc.c, E0), dec, c
    return _registered("S3-zoom", build=build)


def test_laws_of_is_checked_on_the_built_objects():
    """On the origin template a subclass defines its constants and range laws only; any law
    numba compiles runs on every engine (a law that is not multiplier * E too), one it cannot
    compile on the reference engine, with the reason."""
    from swq_gym.engines import make_engine
    from swq_gym.errors import EngineMismatch
    from swq_gym.strategies.s3 import S3Encoder

    class Same(S3Encoder):  # nothing of its own: Lemma 5's laws
        pass

    class Encodes(S3Encoder):  # its own encode: not the engines' period code
        def encode(self, *a):  # type: ignore[no-untyped-def]
            return super().encode(*a)

    class OwnLaw(S3Encoder):  # a law method, not a range law the engines can call
        def law(self, info):  # type: ignore[no-untyped-def]
            return super().law(info)

    class Mixin:
        def acknowledge(self, delivered, mode):  # type: ignore[no-untyped-def]
            pass

    class Mixed(Mixin, S3Encoder):  # a mixin before the base redefines acknowledge
        pass

    class Ragged(S3Encoder):  # constants of another count in one mode pair
        def law_constants(self, p, q):  # type: ignore[no-untyped-def]
            return super().law_constants(p, q)[: 7 - p - q]

    class Opaque(S3Encoder):
        range_law = staticmethod(_opaque_range)

    make_engine("A", _with_encoder(Same), 3, 1, "compiled")
    with pytest.raises(EngineMismatch, match="its encoder Encodes redefines encode"):
        make_engine("A", _with_encoder(Encodes), 3, 1, "batched")
    with pytest.raises(EngineMismatch, match="its encoder OwnLaw redefines law"):
        make_engine("A", _with_encoder(OwnLaw), 3, 1, "batched")
    with pytest.raises(EngineMismatch, match="its encoder Mixed redefines acknowledge"):
        make_engine("A", _with_encoder(Mixed), 3, 1, "batched")
    with pytest.raises(EngineMismatch, match=r"Ragged.law_constants\(0, 1\) gives 6 constants, "
                                             r"law_constants\(0, 0\) 7"):
        make_engine("A", _with_encoder(Ragged), 3, 1, "batched")
    opaque = _with_encoder(Opaque)
    with pytest.raises(EngineMismatch, match="range law .*_opaque_range does not compile with "
                                             "numba"):
        make_engine("A", opaque, 3, 1, "compiled")
    make_engine("A", opaque, 3, 1, "reference")  # the reference engine runs any laws
    with pytest.warns(EngineFallback, match="_opaque_range does not compile"):  # auto falls back
        assert make_engine("A", opaque, 3, 1).name == "reference"
    with pytest.warns(EngineFallback, match="_opaque_range does not compile"):
        assert gym.make(f"SwqDoS-{opaque}-v0").unwrapped.engine_kind == "reference"


def test_a_law_that_is_not_multiplier_times_e_runs_compiled():
    """The engines call the range law itself (no table read off it): a law with an offset runs
    batched bit for bit and compiled to rounding, and its ranges are the law's."""
    from swq_gym.strategies.s3 import S3Encoder

    class Affine(S3Encoder):
        range_law = staticmethod(_affine_ranges)

    name = _with_encoder(Affine)
    ref, bat, com = (_run(e, name=name) for e in ("reference", "batched", "compiled"))
    _agree(ref, bat, com)
    zoom = _run("reference", name="S3-zoom")
    assert not np.array_equal(ref["enc_range"], zoom["enc_range"])  # the offset is applied
    assert gym.make(f"SwqDoS-{name}-v0").unwrapped.engine_kind == "compiled"


# ------------------------------------------------------------------- Strategy 1's template
@law
def _s1_zoom_encoder(case, ack, E, N, gamma, gamma1, gamma2, centre_norm, gamma3):  # type: ignore[no-untyped-def]
    """Lemma 1's encoder law with a 1.5x zoom-out in Case 2 (a law of a test plug-in)."""
    base = s1_encoder_range(case, ack, E, N, gamma, gamma1, gamma2, centre_norm, gamma3)
    return select(case == 2, 1.5 * base, base)


@law
def _s1_zoom_decoder(case, ack, E, N, gamma, gamma1, gamma2, centre_norm, rebuilt):  # type: ignore[no-untyped-def]
    """Lemma 2's decoder law with the same 1.5x zoom-out in Case 2."""
    base = s1_decoder_range(case, ack, E, N, gamma, gamma1, gamma2, centre_norm, rebuilt)
    return select(case == 2, 1.5 * base, base)


def _s1_opaque(case, ack, E, N, gamma, gamma1, gamma2, centre_norm, last):  # type: ignore[no-untyped-def]
    """A law numba cannot compile (a Fraction)."""
    return float(Fraction(E) * 2) if case == 2 else float(E)


def _on_s1(enc_cls, dec_cls, family: str = "S1") -> str:  # type: ignore[no-untyped-def]
    """A plug-in on Strategy 1's template: Lemma 1-2's constants, these classes."""
    from swq_gym.strategies.s1 import S1Decoder, S1Encoder

    base = strategies.spec(family)

    def build(system, N, E0, **opts):  # type: ignore[no-untyped-def]
        enc, dec, c = base.build(system, N, E0, **opts)
        return ((enc_cls or S1Encoder)(system, enc.c, E0, corollary=enc.corollary),
                (dec_cls or S1Decoder)(system, dec.c, E0, corollary=dec.corollary,
                                       decoder_centre=dec.decoder_centre, cor_n=dec.cor_n), c)
    return _registered(family, build=build, laws_of=family, settings_of=family)


def _s1_run(engine: str, name: str) -> dict[str, np.ndarray]:
    """:func:`_run` of 160 periods (seed 1); S1-cor's without the mode flips."""
    return _run(engine, K=160, name=name, seed=1,
                switching=strategies.law_family(name) == "S1")


@pytest.mark.parametrize("family", ["S1", "S1-cor"])
def test_a_plugin_on_the_s1_template_runs_its_laws_on_every_engine(family):
    """On Strategy 1's template a subclass declares its own range laws: the batched engine runs
    them bit for bit, the compiled engine compiled (to rounding), its Gym id on the compiled
    engine; and its ranges are its laws' (a 1.5x Case 2 zoom-out), not Lemma 1's."""
    from swq_gym.strategies.s1 import S1Decoder, S1Encoder

    class ZoomEnc(S1Encoder):
        range_law = staticmethod(_s1_zoom_encoder)

    class ZoomDec(S1Decoder):
        range_law = staticmethod(_s1_zoom_decoder)

    name = _on_s1(ZoomEnc, ZoomDec, family)
    ref, bat, com = (_s1_run(e, name) for e in ("reference", "batched", "compiled"))
    _agree(ref, bat, com)
    plain = _s1_run("reference", family)["enc_range"]  # the first lost packet's zoom-out:
    assert _first_difference_ratio(ref["enc_range"], plain) == pytest.approx(1.5, rel=1e-12)
    _steps_compiled(name)


def test_the_s1_template_is_checked_on_the_built_objects():
    """Only ``__init__`` and ``range_law`` are a plug-in's own on Strategy 1's template; a law
    numba cannot compile runs on the reference engine, with the reason."""
    from swq_gym.engines import make_engine
    from swq_gym.errors import EngineMismatch
    from swq_gym.strategies.s1 import S1Decoder, S1Encoder

    class Advances(S1Encoder):  # its own advance: not the engines' period code
        def advance(self, facts):  # type: ignore[no-untyped-def]
            return super().advance(facts)

    class Opaque(S1Decoder):
        range_law = staticmethod(_s1_opaque)

    class Other(S3Decoder):
        pass

    with pytest.raises(EngineMismatch, match="its encoder Advances redefines advance: on the S1 "
                                             "template only __init__, range_law"):
        make_engine("A", _on_s1(Advances, None), 3, 1, "batched")
    opaque = _on_s1(None, Opaque)
    with pytest.raises(EngineMismatch, match="range law .*_s1_opaque does not compile"):
        make_engine("A", opaque, 3, 1, "compiled")
    make_engine("A", opaque, 3, 1, "reference")  # the reference engine runs any laws
    with pytest.warns(EngineFallback, match="_s1_opaque does not compile"):
        assert gym.make(f"SwqDoS-{opaque}-v0").unwrapped.engine_kind == "reference"
    s1 = strategies.spec("S1")

    def build(system, N, E0, **opts):  # type: ignore[no-untyped-def]
        enc, _, c = s1.build(system, N, E0, **opts)
        return enc, Other(system, strategies.spec("S3").build(system, N, E0)[1].c, E0), c
    with pytest.raises(EngineMismatch, match="made a Other decoder, not a subclass of "
                                             "S1Decoder"):
        make_engine("A", _registered("S1", build=build, laws_of="S1", decoder_state=()), 3, 1,
                    "batched")


# ------------------------------------------------------------------- Strategy 4-TT's template
@law
def _tt_faster(E, k, c, tau_s, floor):  # type: ignore[no-untyped-def]
    """Theorem thm_time's clock with a 1.5x zoom-out in Scenario 4 (a law of a test plug-in)."""
    E1, scenario = tt_range(E, k, c, tau_s, floor)
    return select(scenario == 4, 1.5 * E1, E1), scenario


def _tt_opaque(E, k, c, tau_s, floor):  # type: ignore[no-untyped-def]
    """A law numba cannot compile (a Fraction)."""
    return float(Fraction(E) * 2), 1


def _on_s4(enc_cls, dec_cls, family: str = "S4-TT",  # type: ignore[no-untyped-def]
           dec_of: str = "") -> str:
    """A plug-in on Strategy 4's template (``family``): Table table124's constants, these
    classes (``None``: the family's own; ``dec_of``: that strategy's decoder instead)."""
    base = strategies.spec(family)

    def build(system, N, E0, **opts):  # type: ignore[no-untyped-def]
        enc, dec, c = base.build(system, N, E0, **opts)
        if enc_cls is not None:
            enc = enc_cls(system, enc.c, E0)
        if dec_of:
            dec = strategies.spec(dec_of).build(system, N, E0)[1]
        elif dec_cls is not None:
            dec = dec_cls(system, dec.c, E0)
        return enc, dec, c
    return _registered(family, build=build, laws_of=family, settings_of=family)


def test_a_plugin_on_the_s4_tt_template_runs_its_laws_on_every_engine():
    """On Strategy 4-TT's template a subclass declares its own clock law: the batched engine
    runs it bit for bit, the compiled engine compiled (to rounding), its Gym id compiled; its
    ranges are its law's (1.5x in Scenario 4), not Theorem thm_time's."""
    from swq_gym.strategies.s4 import S4TTDecoder, S4TTEncoder

    class FastEnc(S4TTEncoder):
        range_law = staticmethod(_tt_faster)

    class FastDec(S4TTDecoder):
        range_law = staticmethod(_tt_faster)

    name = _on_s4(FastEnc, FastDec)
    ref, bat, com = (_run(e, name=name) for e in ("reference", "batched", "compiled"))
    _agree(ref, bat, com)
    plain = _run("reference", name="S4-TT")["enc_range"]  # the first Scenario 4 period:
    assert _first_difference_ratio(ref["enc_range"], plain) == pytest.approx(1.5, rel=1e-12)
    _steps_compiled(name)


def test_the_s4_templates_are_checked_on_the_built_objects():
    """S4-TT: only ``__init__`` and ``range_law`` are a plug-in's own, a law numba cannot
    compile runs on the reference engine; S4-ET's decoder needs its zoom law too, and the
    template's classes."""
    from swq_gym.engines import make_engine
    from swq_gym.errors import EngineMismatch
    from swq_gym.strategies.s4 import S4ETDecoder, S4ETEncoder, S4TTDecoder, S4TTEncoder

    class Advances(S4TTEncoder):
        def advance(self, facts):  # type: ignore[no-untyped-def]
            return super().advance(facts)

    class Opaque(S4TTDecoder):
        range_law = staticmethod(_tt_opaque)

    with pytest.raises(EngineMismatch, match="its encoder Advances redefines advance: on the "
                                             "S4-TT template only __init__, range_law"):
        make_engine("A", _on_s4(Advances, None), 3, 1, "batched")
    opaque = _on_s4(None, Opaque)
    with pytest.raises(EngineMismatch, match="range law .*_tt_opaque does not compile"):
        make_engine("A", opaque, 3, 1, "compiled")
    with pytest.warns(EngineFallback, match="_tt_opaque does not compile"):
        assert make_engine("A", opaque, 3, 1).name == "reference"

    class NoZoom(S4ETDecoder):
        zoom_law = None

    with pytest.raises(EngineMismatch, match="its decoder NoZoom's zoom_law is not a function "
                                             r"\(the S4-ET template calls range_law\(E, "
                                             r"at_switch, c, floor\) and zoom_law"):
        make_engine("A", _on_s4(None, NoZoom, "S4-ET"), 3, 1, "batched")
    with pytest.raises(EngineMismatch, match="made a S3Decoder decoder, not a subclass of "
                                             "S4ETDecoder"):
        make_engine("A", _on_s4(S4ETEncoder, None, "S4-ET", dec_of="S3"), 3, 1, "batched")


@law
def _et_wider_encoder(E, E_back, x_next_norm, at_switch, c, floor):  # type: ignore[no-untyped-def]
    """Theorem thm1_ET's encoder law with a 1.5x zoom-out (a law of a test plug-in)."""
    new, case, zoomed = et_encoder_range(E, E_back, x_next_norm, at_switch, c, floor)
    return select(zoomed, 1.5 * new, new), case, zoomed


@law
def _et_wider_zoom(E, E_back, c, floor):  # type: ignore[no-untyped-def]
    """The decoder's replayed zoom-out to match: 1.5x Theorem thm1_ET's."""
    return 1.5 * et_zoom_range(E, E_back, c, floor)


def test_a_plugin_on_the_s4_et_template_runs_its_laws_on_every_engine():
    """On Strategy 4-ET's template the encoder's law and the decoder's zoom law are the
    plug-in's (a 1.5x zoom-out): the batched engine runs them bit for bit, the compiled engine
    compiled (the replay calling the decoder's slots), to rounding; its Gym id compiled."""
    from swq_gym.strategies.s4 import S4ETDecoder, S4ETEncoder

    class WideEnc(S4ETEncoder):
        range_law = staticmethod(_et_wider_encoder)

    class WideDec(S4ETDecoder):
        zoom_law = staticmethod(_et_wider_zoom)

    from swq_gym.systems import resolve

    plain_dec = strategies.spec("S4-ET").build(resolve("B"), 3, 1.0)[1]
    with pytest.raises(OptionError, match="et_decoder='as-printed' is the paper's formula .* "
                                          "WideDec declares laws of its own"):
        WideDec(plain_dec.system, plain_dec.c, 1.0, et_decoder="as-printed")
    name = _on_s4(WideEnc, WideDec, "S4-ET")
    # on system B a 40% loss triggers zoom-outs (on A it does not). 20 periods: the engines
    # agree to rounding until a quantizer digit flips on a rounding-level difference, which on
    # this schedule happens after period 23 for the built-in S4-ET too
    ref, bat, com = (_run(e, name=name, system="B", K=20)
                     for e in ("reference", "batched", "compiled"))
    for f in ref:
        np.testing.assert_array_equal(bat[f], ref[f], err_msg=f)
    scale = np.abs(ref["x"]).max(axis=1, keepdims=True)  # the state against its row's scale
    assert np.max(np.abs(com["x"] - ref["x"]) / scale) < 1e-9
    for f in ("enc_range", "dec_range"):
        np.testing.assert_allclose(com[f], ref[f], rtol=1e-9, err_msg=f)
    # the decoder's zoom law is exercised (a replay happened): without it the ranges differ
    lone = _run("reference", name=_on_s4(WideEnc, None, "S4-ET"), system="B", K=20)
    assert not np.array_equal(lone["dec_range"], ref["dec_range"])
    plain = _run("reference", name="S4-ET", system="B", K=20)["enc_range"]  # the first zoom-out:
    assert _first_difference_ratio(ref["enc_range"], plain) == pytest.approx(1.5, rel=1e-12)
    _steps_compiled(name)


def test_static_names_why_it_has_no_compiled_engine():
    with pytest.raises(OptionError, match="laws of its own"):
        gym.make("SwqDoS-Static-v0", engine="compiled")


@pytest.mark.parametrize("name", list(ENGINE_KIND))
@pytest.mark.parametrize("side", ["SwqDoS", "SwqDoSDefender"])
def test_vector_envs_match_the_scalar_env_row_by_row(side, name):
    env_id = f"{side}-{name}-v0"
    venv = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point")
    env = gym.make(env_id)
    obs_v, _ = venv.reset(seed=[3, 4])
    obs, _ = env.reset(seed=3)
    np.testing.assert_array_equal(obs_v[0], obs)
    for _ in range(5):
        a = env.action_space.sample()
        obs_v, r_v, *_ = venv.step(np.array([a, a]))
        obs, r, *_ = env.step(a)
        np.testing.assert_array_equal(obs_v[0], obs)
        assert r_v[0] == pytest.approx(r, rel=1e-12)
    assert venv.unwrapped.engine_kind == ENGINE_KIND[name]


def test_the_fallback_is_announced_with_its_reason():
    from swq_gym.envs import config

    config._WARNED.discard("Static")
    with pytest.warns(EngineFallback, match="'Static' is a plug-in .*reference engine"):
        gym.make("SwqDoS-Static-v0")


def test_the_game_runs_a_plugin():
    from swq_gym import game

    g = game.parallel_env(strategy="S3-zoom")
    g.reset(seed=0)
    for _ in range(3):
        _, rewards, *_ = g.step({a: g.action_space(a).sample() for a in g.agents})
    assert set(rewards) == {"attacker", "defender"}


# ------------------------------------------------------------------------------ the laws
def _lost(K: int) -> np.ndarray:
    """Packets lost at instants 10-15 and 30-35 of ``K + 1``."""
    m = np.zeros(K + 1, dtype=bool)
    m[10:16] = m[30:36] = True
    return m


def test_the_static_quantizer_never_zooms():
    tr = simulate("A", "Static", 175, 3.0, dos=_lost(60))
    E0 = tr.E0
    assert np.all(tr.enc_range == 2.0 * E0) and np.all(tr.dec_range == 2.0 * E0)
    assert not tr.delivered.all()


def test_s3_zoom_zooms_out_by_one_and_a_half_times_s3():
    s3 = simulate("A", "S3", 175, 3.0, dos=_lost(60))
    zm = simulate("A", "S3-zoom", 175, 3.0, dos=_lost(60))
    lost = ~s3.delivered[:-1] & ~s3.delivered[1:]  # Case 2-b: a lost period after a loss
    assert lost.any()
    r3 = s3.enc_range[1:][lost] / s3.enc_range[:-1][lost]
    rz = zm.enc_range[1:][lost] / zm.enc_range[:-1][lost]
    np.testing.assert_allclose(rz, 1.5 * r3, rtol=1e-12)


@pytest.mark.parametrize("name", list(SEARCH_ENGINE))
def test_the_yardstick_runs_a_plugin(name):
    """The whole-episode yardstick (strongest) on each example: its effort's compiled engine
    where the plug-in runs there, else engine='auto' with the reason (Static: the reference)."""
    from swq_gym.adversary.attack import AttackSetting
    from swq_gym.adversary.yardstick import EFFORTS, score_masks, strongest
    from swq_gym.scenarios import make_budget, make_scenario
    from swq_gym.systems import get

    system = get("A")
    sc = make_scenario(system, 2.0, 0, tau_d=12.0, switching="random", dos="none",
                       budget=make_budget(tau_D=20.0, T=20.0, n0=1.0, kappa=0.5))
    setting = AttackSetting.make(system, name, 175, sc.switching, sc.budget)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        y = strongest(setting, 30, effort=EFFORTS["quick"])
    fell_back = [w for w in caught if issubclass(w.category, EngineFallback)
                 and "yardstick's compiled engine cannot run" in str(w.message)]
    assert y.extras["engine"] == {"Static": "reference"}.get(name, "compiled")
    assert bool(fell_back) == (name == "Static")
    # the schedule it reports replays to its value on the reference engine
    ref = score_masks(setting, y.jam[None, :], "reference")
    assert ref.growth[0] == pytest.approx(y.growth, rel=1e-9, abs=1e-12)
    # score_masks' default (the compiled engine) falls back the same way
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        again = score_masks(setting, y.jam[None, :])
    assert any(issubclass(w.category, EngineFallback) for w in caught) == (name == "Static")
    assert again.growth[0] == pytest.approx(y.growth, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("name", list(SEARCH_ENGINE))
def test_worst_case_with_a_beam(name):
    from swq_gym.adversary.attack import AttackSetting, worst_case
    from swq_gym.scenarios import make_budget, make_scenario
    from swq_gym.systems import get

    system = get("A")
    sc = make_scenario(system, 2.0, 0, tau_d=12.0, switching="none", dos="none",
                       budget=make_budget(tau_D=20.0, T=20.0, n0=1.0, kappa=0.5))
    setting = AttackSetting.make(system, name, 175, sc.switching, sc.budget)
    res, tr = worst_case(setting, 20, beam=8)
    assert res.extras["engine"] == SEARCH_ENGINE[name]
    assert tr.strategy == name
    assert res.extras["replayed"]["growth"] == pytest.approx(res.value, rel=1e-9, abs=1e-12)


# ------------------------------------------------------------------------------ discovery
def _plugin_file(tmp_path: Path, body: str = "") -> tuple[Path, str]:
    name = f"Tmp{uuid.uuid4().hex[:8]}"
    src = textwrap.dedent(f"""
        from dataclasses import replace
        from swq_gym import strategies
        strategies.register(replace(strategies.spec("Static"), name={name!r}, source="swq_gym"))
        {body}
    """)
    path = tmp_path / f"{name.lower()}.py"
    path.write_text(src)
    return path, name


def test_swq_gym_plugins_loads_files_and_modules_once(tmp_path, monkeypatch):
    a, name_a = _plugin_file(tmp_path)
    b, name_b = _plugin_file(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv(plugins.ENV_VAR, f"{a}{os.pathsep}{b.stem}")
    mods = plugins.load_env()
    assert len(mods) == 2 and {name_a, name_b} <= set(strategies.names())
    assert strategies.spec(name_a).source == str(a)
    assert f"SwqDoS-{name_a}-v0" in gym.registry and f"SwqDoSDefender-{name_b}-v0" in gym.registry
    assert plugins.load_env() == mods  # idempotent: the same modules, nothing re-run


def test_an_entry_point_is_discovered(tmp_path, monkeypatch):
    path, name = _plugin_file(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    ep = importlib.metadata.EntryPoint(name="tmp", value=path.stem, group=plugins.GROUP)

    def entry_points(**kw: str) -> list:
        assert kw == {"group": plugins.GROUP}
        return [ep]

    monkeypatch.setattr(importlib.metadata, "entry_points", entry_points)
    monkeypatch.setattr(plugins, "_SCANNED", False)
    assert [m.__name__ for m in plugins.load_entry_points()] == [path.stem]
    assert name in strategies.names() and f"SwqDoS-{name}-v0" in gym.registry
    assert plugins.load_entry_points() == []  # scanned once


def test_import_swq_gym_reads_swq_gym_plugins_for_rl_zoo():
    code = ("import gymnasium as gym, swq_gym; env = gym.make('SwqDoS-S3-zoom-v0'); "
            "print(env.spec.kwargs['strategy'], sorted(swq_gym.strategies.names())[-2:])")
    env = {**os.environ, plugins.ENV_VAR: f"{STATIC},{ZOOM}", "PYTHONWARNINGS": "ignore"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=600, check=True).stdout
    assert out.split()[0] == "S3-zoom" and "Static" in out


def test_cli_plugins_reach_child_processes(monkeypatch):
    monkeypatch.delenv(plugins.ENV_VAR, raising=False)
    plugins.load_exported([STATIC], "--plugin")
    assert plugins.split(os.environ[plugins.ENV_VAR]) == [str(Path(STATIC).resolve())]


# ------------------------------------------------------------------------------ errors
def _never_built(*args: object, **kw: object) -> None:
    raise AssertionError("register must refuse this spec before anything builds it")


def _spec(**kw: object) -> StrategySpec:
    base = dict(name="Bad", loop="passive", ack=False, options=frozenset(),
                build=_never_built, description="", extra_bits=0)
    return StrategySpec(**{**base, **kw})  # type: ignore[arg-type]


@pytest.mark.parametrize("spec,message", [
    (_spec(name="2bad"), "strategy name '2bad'"),
    (_spec(name="S 3"), "strategy name 'S 3'"),
    (_spec(loop="zoh"), "loop must be 'active' or 'passive'"),
    (_spec(ack=1), "ack must be True"),
    (_spec(options={"a"}), "options must be a frozenset"),
    (_spec(build=None), "build must be callable"),
    (_spec(extra_bits=-1), "extra_bits must be an int >= 0"),
    (_spec(encoder_state=(StateVar("range", ("n_y",)),)), "encoder_state holds StateVar"),
    (_spec(laws=(1,)), "laws must be functions"),
    (_spec(theorem=Theorem("thm9", lambda s, **k: None)), "Theorem.like must be one of"),
    (_spec(settings_of="S9"), "settings_of must be a built-in strategy"),
    (_spec(laws_of="S9"), "laws_of must be a built-in strategy"),
    (_spec(laws_of="S1"), "laws_of='S1' is a active loop with ack=True"),
    (_spec(name="Static"), "strategy 'Static' from swq_gym is already registered (from "),
    ("Static", "register takes a StrategySpec, got str"),
])
def test_register_names_the_bad_field(spec, message):
    with pytest.raises(PluginError, match=message.replace("(", r"\(")):
        strategies.register(spec)  # type: ignore[arg-type]
    assert "Bad" not in strategies.names()


def test_a_declared_state_is_checked_when_built():
    sp = strategies.register(_spec(name=f"Bad{uuid.uuid4().hex[:6]}",
                                   build=strategies.spec("Static").build,
                                   decoder_state=(StateVar("centre", (3,)),)))
    with pytest.raises(PluginError, match=r"decoder.centre has shape \(4,\), declared \(3,\)"):
        simulate("A", sp.name, 3, 1.0)


@pytest.mark.parametrize("name", strategies.BUILTIN)
def test_the_builtins_declare_their_state_as_a_plugin_does(name):
    """A built-in spec declares its encoder's and decoder's state (StateVar), and build checks
    it: a copy whose build loses the decoder's centre is refused by name."""
    sp = strategies.spec(name)
    for state in (sp.encoder_state, sp.decoder_state):
        assert {"range", "centre"} <= {v.name for v in state}

    def build(system, N, E0, **opts):  # type: ignore[no-untyped-def]
        enc, dec, c = sp.build(system, N, E0, **opts)
        del dec.centre
        return enc, dec, c
    with pytest.raises(PluginError, match="its decoder has no attribute 'centre' \\(declared in "
                                          "decoder_state\\)"):
        simulate("A", _registered(name, build=build, settings_of=name), 3, 1.0)


@pytest.mark.parametrize("body,ref,message", [
    (None, "no/such/plugin.py", "plug-in 'no/such/plugin.py': no such file"),
    (None, "no_such_plugin_module", "plug-in 'no_such_plugin_module' failed to load: "
                                    "ModuleNotFoundError"),
    ("1 / 0", "FILE", "failed to load: ZeroDivisionError: division by zero"),
    ("", " ", "expected a module name or a .py file"),
])
def test_a_plugin_that_fails_to_load_is_named(tmp_path, body, ref, message):
    if ref == "FILE":
        path, _ = _plugin_file(tmp_path, body)
        ref, message = str(path), f"plug-in '{path}' failed to load: ZeroDivisionError"
    with pytest.raises(PluginError, match=message):
        plugins.load(ref)


def test_the_cli_names_a_plugin_that_fails(capsys):
    assert main(["simulate", "--plugin", "no/such.py"]) == 2
    assert "plug-in 'no/such.py' (--plugin): no such file" in capsys.readouterr().err


@pytest.mark.parametrize("call,message", [
    (lambda: strategies.spec("Nope"), "unknown strategy 'Nope'.*docs/plugins.md"),
    (lambda: __import__("swq_gym.engines", fromlist=["x"]).make_engine(
        "A", "Static", 3, engine="batched"), "engine='batched': strategy 'Static' is a plug-in"),
    (lambda: __import__("swq_gym.engines", fromlist=["x"]).make_engine(
        "A", "Static", 3, engine="compiled"), "cannot run strategy 'Static' is a plug-in"),
    (lambda: gym.make("SwqDoS-Static-v0", engine="compiled"), "'Static' is a plug-in"),
])
def test_engine_errors_name_the_plugin_reason(call, message):
    with pytest.raises(OptionError, match=message):
        call()


def test_register_again_is_a_no_op():
    sp = strategies.spec("Static")
    assert strategies.register(sp) is sp
    assert strategies.names().count("Static") == 1


def test_the_cli_names_a_bad_swq_gym_plugins_entry_without_a_traceback():
    script = Path(sys.executable).parent / "swq-gym"
    if not script.is_file():
        pytest.skip("no swq-gym console script next to this Python")
    env = {**os.environ, plugins.ENV_VAR: "/no/such/plugin.py", "PYTHONPATH": str(ROOT)}
    r = subprocess.run([str(script), "simulate", "--summary"], env=env, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert ("swq-gym: error: plug-in '/no/such/plugin.py' (SWQ_GYM_PLUGINS): no such file"
            in r.stderr)
