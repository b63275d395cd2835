"""Robustness options (beyond the paper, swq_gym.robustness): plant mismatch, disturbance,
measurement noise, range floor; their default-off contract, seeding, validation, the engines
that refuse them, and the report generator (swq_gym.experiments.robustness)."""

from __future__ import annotations

import hashlib
import json
import math

import gymnasium as gym
import numpy as np
import pytest
from scipy.linalg import expm

import swq_gym  # noqa: F401 - registers the envs
from swq_gym import paper, systems
from swq_gym.cli import main
from swq_gym.errors import OptionError
from swq_gym.flows import abar, active_generator_mismatch, active_generator_xe
from swq_gym.loop import ClosedLoop, simulate
from swq_gym.robustness import Robustness, perturbed, robustness_from, streams
from swq_gym.scenarios import paper_scenario
from swq_gym.timing import DoSSchedule, SwitchingSignal

ARRAYS = ("x", "enc_range", "dec_range", "enc_centre", "dec_centre", "saturated", "uniform",
          "u", "decoded")


def _digest(tr) -> str:
    """A digest of a trace's arrays."""
    m = hashlib.sha256()
    for name in ARRAYS:
        m.update(np.ascontiguousarray(getattr(tr, name)).tobytes())
    return m.hexdigest()[:16]


def _panel(example: str, strategy: str, scenario_seed: int = 3, t_end: float = 6.0, **kw):
    """A paper panel's run (``kw``: simulate's keywords, e.g. robustness and its seed)."""
    system, st, sc = paper_scenario(example, strategy, scenario_seed, t_end)
    return simulate(system, strategy, st["N"], t_end, sc.switching, sc.dos,
                    **paper.strategy_options(strategy, st), **kw)


def _same(a, b) -> bool:
    """Whether two traces agree bit for bit (NaN equal to NaN)."""
    return all(np.array_equal(getattr(a, n), getattr(b, n), equal_nan=True) for n in ARRAYS)


# --------------------------------------------------------------------------- default off
#: Digests of the traces before the robustness options existed (same scenarios, this
#: machine's BLAS/LAPACK); they apply only where the canary (an expm) has the same bits.
PINNED = {("B", "S3"): "15078db10164bb34", ("B", "S4-TT"): "da490a7f66e302e5",
          ("B", "S4-ET"): "b9c0a69ab5aebdc6"}
CANARY = "bfa511e9eb95459f"


@pytest.mark.parametrize("case", sorted(PINNED))
def test_defaults_are_the_old_trace_bit_for_bit(case):
    """Default runs are the traces of before the options, bit for bit."""
    canary = hashlib.sha256(expm(systems.get("A").modes[0].A * 0.05).tobytes()).hexdigest()
    if canary[:16] != CANARY:
        pytest.skip("another BLAS/LAPACK build: the pinned digests do not apply")
    assert _digest(_panel(*case)) == PINNED[case]


@pytest.mark.parametrize("case", [("B", "S3"), ("B", "S4-ET"), ("C", "S1")])
def test_all_options_off_is_no_option(case):
    """Robustness() with every option 0 is the paper's loop, whatever the seed."""
    ref = _panel(*case, t_end=3.0)
    off = _panel(*case, t_end=3.0, robustness=Robustness(), seed=11)
    assert _same(ref, off)
    assert "robustness" not in off.summary() and off.robustness == {}
    assert robustness_from() is None


def test_env_defaults_unchanged_and_on_the_fast_core():
    """Env keywords at 0 keep the fused engine and its trajectory."""
    a = gym.make("SwqDoS-Strategy1-v0")
    b = gym.make("SwqDoS-Strategy1-v0", mismatch=0.0, noise=0.0, disturbance=0.0,
                 range_floor=0.0)
    assert a.unwrapped.engine_kind == b.unwrapped.engine_kind == "compiled"
    oa, _ = a.reset(seed=4)
    ob, _ = b.reset(seed=4)
    for _ in range(30):
        oa = a.step(1)[0]
        ob = b.step(1)[0]
    assert np.array_equal(oa, ob)


# --------------------------------------------------------------------------- seeding
ALL_ON = Robustness(mismatch=1e-3, disturbance=1e-4, noise=1e-4, range_floor=1e-3)


def test_same_seed_same_trajectory_other_seed_other():
    """The seed fixes every robustness draw."""
    a = _panel("C", "S1", t_end=3.0, robustness=ALL_ON, seed=5)
    b = _panel("C", "S1", t_end=3.0, robustness=ALL_ON, seed=5)
    c = _panel("C", "S1", t_end=3.0, robustness=ALL_ON, seed=6)
    assert _same(a, b)
    assert not np.array_equal(a.x, c.x)
    assert a.summary()["robustness"] == {"mismatch": 1e-3, "disturbance": 1e-4, "noise": 1e-4,
                                         "range_floor": 1e-3, "seed": 5}


@pytest.mark.parametrize("opt", [{"mismatch": 1e-3}, {"disturbance": 1e-4}, {"noise": 1e-4},
                                 {"range_floor": 0.1}])
@pytest.mark.parametrize("case", [("C", "S1"), ("B", "S3"), ("B", "S4-ET")])
def test_each_option_changes_the_trajectory(opt, case):
    """Every option, alone, changes the run (the floor where it binds)."""
    ref = _panel(*case, t_end=3.0)
    tr = _panel(*case, t_end=3.0, robustness=Robustness(**opt), seed=1)
    if "range_floor" in opt:
        assert not np.array_equal(ref.enc_range, tr.enc_range)
        assert np.all(tr.enc_range[1:] >= 0.1) and np.all(tr.dec_range[1:] >= 0.1)
    else:
        assert not np.array_equal(ref.x, tr.x)


def test_streams_are_independent_children_of_the_seed():
    """Mismatch, disturbance and noise draw from independent children."""
    m1, d1, n1 = streams(3)
    m2, d2, n2 = streams(3)
    assert m1.random() == m2.random() and n1.random() == n2.random()
    # turning the noise on does not move the plant's perturbation
    a = ClosedLoop("C", "S1", robustness=Robustness(mismatch=1e-2), seed=2)
    b = ClosedLoop("C", "S1", robustness=Robustness(mismatch=1e-2, noise=1e-3), seed=2)
    assert all(np.array_equal(p.A, q.A) and np.array_equal(p.B, q.B)
               for p, q in zip(a.plant.modes, b.plant.modes))
    # a Generator seed: children, the generator's own draws untouched
    g1, g2 = np.random.default_rng(9), np.random.default_rng(9)
    ClosedLoop("C", "S1", robustness=Robustness(noise=1e-3), seed=g1)
    assert g1.random() == g2.random()


def test_env_noise_leaves_the_switching_plan_alone():
    """In an env the options spawn children: the episode's own draws are unchanged."""
    a = gym.make("SwqDoS-Strategy3-v0", system="B")
    b = gym.make("SwqDoS-Strategy3-v0", system="B", noise=1e-3, mismatch=1e-2)
    a.reset(seed=7)
    b.reset(seed=7)
    sa, sb = a.unwrapped.rows.plans[0], b.unwrapped.rows.plans[0]
    assert sa.signal(200).times.tolist() == sb.signal(200).times.tolist()
    c = gym.make("SwqDoS-Strategy3-v0", system="B", noise=1e-3, mismatch=1e-2)
    oc, _ = c.reset(seed=7)
    ob, _ = b.reset(seed=7)
    for _ in range(40):
        ob, oc = b.step(1)[0], c.step(1)[0]
    assert np.array_equal(ob, oc)


# --------------------------------------------------------------------------- the physics
def test_mismatch_rule_is_relative_in_the_papers_norm():
    """||A' - A|| = delta ||A|| in the induced infinity norm; K unchanged."""
    sysm = systems.get("A")
    p = perturbed(sysm, 0.05, np.random.default_rng(0))
    for m, mp in zip(sysm.modes, p.modes):
        def nrm(M):
            """Induced infinity norm."""
            return float(np.abs(M).sum(axis=1).max())
        assert nrm(mp.A - m.A) == pytest.approx(0.05 * nrm(m.A), rel=1e-12)
        assert nrm(mp.B - m.B) == pytest.approx(0.05 * nrm(m.B), rel=1e-12)
        assert np.array_equal(mp.K, m.K)


def test_mismatch_generator_is_the_x_xhat_system_in_e_coordinates():
    """The [x; e] generator is the similarity transform of the [x; xhat] system."""
    sysm = systems.get("C")
    plant = perturbed(sysm, 0.1, np.random.default_rng(1))
    n = sysm.n_x
    T = np.block([[np.eye(n), np.zeros((n, n))], [np.eye(n), -np.eye(n)]])  # [x; e] = T [x; xhat]
    for p in range(2):
        for q in range(2):
            G = np.zeros((2 * n, 2 * n))
            G[:n, :n] = plant.modes[p].A
            G[:n, n:] = plant.modes[p].B @ sysm.modes[q].K
            G[n:, n:] = abar(sysm, q, q)
            np.testing.assert_allclose(active_generator_mismatch(plant, sysm, p, q),
                                       T @ G @ np.linalg.inv(T), atol=1e-12)
            np.testing.assert_allclose(active_generator_mismatch(sysm, sysm, p, q),
                                       active_generator_xe(sysm, p, q), atol=1e-14)


def test_explicit_plant_equal_to_the_model_follows_the_nominal_loop():
    """The mismatch flows with plant = model give the nominal trajectory."""
    for name, strategy in (("C", "S1"), ("B", "S3")):
        sysm = systems.get(name)
        twin = type(sysm).from_dict(sysm.to_dict())  # another object: the mismatch flows run
        ref = simulate(sysm, strategy, 3, 2.0)
        tr = simulate(sysm, strategy, 3, 2.0, robustness=Robustness(plant=twin))
        np.testing.assert_allclose(tr.x, ref.x, rtol=1e-9, atol=1e-12)
        assert tr.summary()["robustness"] == {"plant": sysm.name}


def test_noise_is_seen_by_the_encoder_only():
    """The encoder quantizes y_k = x(t_k) + v_k with ||v_k|| <= v; the history keeps x."""
    loop = ClosedLoop("B", "S3", N=3, robustness=Robustness(noise=1e-2), seed=0)
    for k in range(20):
        v = loop._v.copy()
        assert np.max(np.abs(v)) <= 1e-2
        loop.step(False, 0)
        np.testing.assert_array_equal(loop.enc.last_offset, loop.h_x[k] + v)
    tr = loop.trace(SwitchingSignal(0, np.empty(0), np.empty(0, dtype=np.int64)),
                    DoSSchedule())
    assert np.all(np.isfinite(tr.x))


@pytest.mark.parametrize("case", [("C", "S1"), ("C", "S1-cor"), ("C", "S2"), ("B", "S3"),
                                  ("B", "S4-ET"), ("B", "S4-TT")])
def test_range_floor_keeps_encoder_and_decoder_in_sync_under_dos(case):
    """The floor, applied on both sides, keeps them in sync under DoS."""
    tr = _panel(*case, scenario_seed=1, t_end=8.0,
                robustness=Robustness(range_floor=1e-3))
    s = tr.summary()
    assert s["uniformity_violations"] == 0
    assert tr.dos.n_attacks > 0
    assert np.nanmin(tr.enc_range[1:]) >= 1e-3


# --------------------------------------------------------------------------- validation
BAD = [
    ({"mismatch": -0.1}, "mismatch"),
    ({"noise": math.nan}, "noise"),
    ({"disturbance": math.inf}, "disturbance"),
    ({"range_floor": "high"}, "range_floor"),
    ({"noise": True}, "noise"),
]


@pytest.mark.parametrize("kw, name", BAD)
def test_bad_values_name_the_option(kw, name):
    """Negative, non-finite or non-numeric values name the option."""
    with pytest.raises(OptionError, match=name):
        Robustness(**kw)
    with pytest.raises(OptionError, match=name):
        gym.make("SwqDoS-Strategy1-v0", **kw)
    with pytest.raises(OptionError, match=name):
        gym.make("SwqDoSDefender-Strategy4ET-v0", **kw)


def test_bad_plant_and_robustness_arguments():
    """Bad plants, robustness objects and seeds are refused with a reason."""
    with pytest.raises(OptionError, match="not both"):
        Robustness(mismatch=0.1, plant=systems.get("A"))
    with pytest.raises(OptionError, match="modes"):
        ClosedLoop("A", "S1", robustness=Robustness(plant=systems.get("B")))
    with pytest.raises(OptionError, match="tau_s"):
        ClosedLoop("A", "S1", robustness=Robustness(plant=systems.get("A").replace(tau_s=0.1)))
    with pytest.raises(OptionError, match="Robustness"):
        ClosedLoop("A", "S1", robustness={"mismatch": 0.1})  # type: ignore[arg-type]
    with pytest.raises(OptionError, match="seed"):
        ClosedLoop("A", "S1", robustness=Robustness(noise=0.1), seed="x")  # type: ignore[arg-type]
    with pytest.raises(OptionError, match="unknown"):
        ClosedLoop("A", "S1", range_floor=0.1)  # not a strategy option


def test_cli_flags(capsys):
    """simulate's flags: recorded in the summary when on, absent when off, checked."""
    assert main(["simulate", "--system", "C", "--strategy", "S1", "--t-end", "1",
                 "--mismatch", "0.01", "--noise", "1e-4", "--range-floor", "1e-3",
                 "--summary"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["robustness"] == {"mismatch": 0.01, "noise": 1e-4, "range_floor": 1e-3, "seed": 0}
    assert main(["simulate", "--system", "C", "--strategy", "S1", "--t-end", "1",
                 "--summary"]) == 0
    assert "robustness" not in json.loads(capsys.readouterr().out)
    assert main(["simulate", "--range-floor", "-1", "--summary"]) == 2
    assert "--range-floor" in capsys.readouterr().err


# --------------------------------------------------------------------------- fast paths
def test_fast_cores_refuse_or_fall_back():
    """Fused, batched and batch-row engines refuse the options; auto falls back."""
    from swq_gym.adversary.rollout import fresh_rows
    from swq_gym.engines import ReferenceRows
    from swq_gym.envs.attacker import attacker_setup
    from swq_gym.envs.fused import fused_unsupported

    cfg, _ = attacker_setup("S1", mismatch=1e-3)
    assert "robustness" in fused_unsupported(cfg)
    assert fused_unsupported(attacker_setup("S1")[0]) == ""
    assert gym.make("SwqDoS-Strategy1-v0", noise=1e-3).unwrapped.engine_kind == "reference"
    with pytest.raises(OptionError, match="robustness"):
        gym.make("SwqDoS-Strategy1-v0", noise=1e-3, engine="compiled")
    v = gym.make_vec("SwqDoS-Strategy3-v0", num_envs=2, vectorization_mode="vector_entry_point",
                     system="B", range_floor=1e-3)
    assert v.unwrapped.engine_kind == "reference"
    with pytest.raises(OptionError, match="robustness"):
        gym.make_vec("SwqDoS-Strategy3-v0", num_envs=2, system="B",
                     vectorization_mode="vector_entry_point", range_floor=1e-3, engine="batched")
    with pytest.raises(OptionError, match="robustness"):
        fresh_rows("A", "S1", 3, engine="batched", robustness=Robustness(noise=1e-3))
    rows = fresh_rows("A", "S1", 3, robustness=Robustness(noise=1e-3), seed=0)
    assert isinstance(rows, ReferenceRows)


def test_no_nan_or_inf_leaves_an_env():
    """Large options: observations and rewards stay finite to the end."""
    env = gym.make("SwqDoS-Strategy3-v0", system="B", mismatch=0.5, noise=0.05,
                   disturbance=0.05)
    obs, _ = env.reset(seed=0)
    for _ in range(env.spec.max_episode_steps):
        obs, r, term, trunc, _ = env.step(1)
        assert np.all(np.isfinite(obs)) and math.isfinite(r)
        if term or trunc:
            break


# --------------------------------------------------------------------------- the report
def test_report_generator_on_a_tiny_grid(tmp_path):
    """The report generator writes the report and figures on a tiny grid."""
    from swq_gym.experiments import robustness as rep

    grid = rep.Grid(cases=(("C", "S1"), ("B", "S4-ET")), seeds=(0,),
                    sweeps=(rep.Sweep("mismatch", (0.0, 1e-2), (0.0, 1e-2)),
                            rep.Sweep("noise", (0.0, 1e-3), (0.0,))), t_end=1.5)
    summ = rep.generate_report(tmp_path / "r.md", tmp_path / "fig", grid, workers=1,
                               progress=False)
    text = summ.path.read_text()
    assert "## How much each strategy tolerates" in text and "## noise: per scenario" not in text
    assert "(fig/robustness_mismatch.png)" in text and "(r-levels.md)" in text
    assert summ.details == tmp_path / "r-levels.md"
    details = summ.details.read_text()
    assert "## noise: per scenario" in details and "### mismatch, floor 0.01" in details
    assert "(r.md)" in details
    assert summ.figures["mismatch"].stat().st_size > 10_000
    # 2 panels x 2 scenarios x (mismatch 2 levels x 2 floors + noise 2 levels)
    assert summ.runs == 2 * 2 * (4 + 2)
    assert summ.tolerances["mismatch"]["C/S1"]["invariants, no floor, DoS"].startswith("0 only")
    assert summ.tolerances["mismatch"]["C/S1"]["invariants, floor 0.01, DoS"].startswith("≥ 0.01")


def test_tolerance_rule():
    """The tolerance rule on synthetic records."""
    from swq_gym.experiments.robustness import Record, tolerance

    def rec(level, sat=0, final=0.01, rate=-1.0, floor=0.0):
        """A synthetic record."""
        return Record("A", "S1", "DoS", 0, "mismatch", level, floor, sat, math.nan, 0, "",
                      1.0, final, 1.0, rate)

    levels = (0.0, 1e-3, 1e-2, 1e-1)
    rs = [rec(0.0), rec(1e-3), rec(1e-2, sat=1), rec(1e-1)]
    t = tolerance(rs, "A", "S1", "mismatch", "DoS", 0.0, levels)
    assert (t.level, t.top, t.first_failure, t.text()) == (1e-3, False, "saturation",
                                                              "1e-3 (saturation)")
    rs = [rec(0.0), rec(1e-3, final=0.5, rate=0.2), rec(1e-2), rec(1e-1)]  # not converging
    assert tolerance(rs, "A", "S1", "mismatch", "DoS", 0.0, levels).level == 0.0
    rs = [rec(0.0), rec(1e-3, final=0.5, rate=-0.1)]  # still decaying: converging
    assert tolerance(rs, "A", "S1", "mismatch", "DoS", 0.0, levels).level == 1e-3
    rs = [rec(0.0, final=2.0, rate=0.3), *(rec(lv, final=5.0, rate=0.3) for lv in levels[1:])]
    t = tolerance(rs, "A", "S1", "mismatch", "DoS", 0.0, levels)
    assert t.top and t.text() == "≥ 0.1 †"
    # the converging criterion allows saturations, and needs converging nominal runs
    rs = [rec(0.0), rec(1e-3, sat=1), rec(1e-2, sat=1, final=0.5, rate=0.1), rec(1e-1)]
    t = tolerance(rs, "A", "S1", "mismatch", "DoS", 0.0, levels, "converging")
    assert (t.level, t.first_failure) == (1e-3, "not converging")
    rs = [rec(0.0, final=2.0, rate=0.1), rec(1e-3)]
    assert tolerance(rs, "A", "S1", "mismatch", "DoS", 0.0, levels, "converging").text() == \
        "none † (not converging at 0)"
