"""The env benchmark's table of every id (``swq-gym bench --envs``): its shape, not its speed
(timings are never asserted here: the machine is shared)."""

from __future__ import annotations

import math

import pytest

from swq_gym import bench_envs
from swq_gym.bench_envs import ids_table, select_ids
from swq_gym.cli import bench_table, build_parser
from swq_gym.envs.registration import ATTACKER_IDS, DEFENDER_IDS
from swq_gym.errors import OptionError


@pytest.mark.slow  # about a minute: every id's env is built four times, and 2 short PPO pairs
def test_every_registered_id_is_timed() -> None:
    tab = ids_table(0.01, 2, cartpole_steps_per_s=1.0, cartpole_vec_env_steps_per_s=1.0,
                    ppo_timesteps=64, ppo_pairs=2)
    assert set(tab) == set(ATTACKER_IDS.values()) | set(DEFENDER_IDS.values())
    for row in tab.values():
        for key in ("scalar_steps_per_s", "vector_env_steps_per_s", "ratio_scalar",
                    "ratio_vector", "ppo_fps", "ratio_ppo", "ratio_ppo_min", "ratio_ppo_max",
                    "cartpole_ppo_fps"):
            assert math.isfinite(row[key]) and row[key] > 0
        assert row["vector_steps_measured"] >= 2
        # the raw runs are kept; the figure is the median of the pair ratios, in their range
        assert row["ppo_pairs"] == 2
        assert len(row["ppo_fps_runs"]) == len(row["cartpole_ppo_fps_runs"]) == 2
        ratios = [o / c for c, o in zip(row["cartpole_ppo_fps_runs"], row["ppo_fps_runs"])]
        assert row["ppo_pair_ratios"] == pytest.approx(ratios, rel=1e-2)
        assert row["ratio_ppo_min"] <= row["ratio_ppo"] <= row["ratio_ppo_max"]
    assert tab[ATTACKER_IDS["S4-TT"]]["vector_core"] == "compiled"
    assert tab[DEFENDER_IDS["S4-TT"]]["vector_core"] == "compiled"


def test_ppo_pairs_alternate_and_take_the_median(monkeypatch: pytest.MonkeyPatch) -> None:
    """CartPole then the id, pair by pair; the ratio is the median of the pair ratios (not the
    ratio of the medians), with the min and max pair ratio beside it."""
    calls: list[str] = []
    fps = iter([100.0, 90.0, 200.0, 100.0, 100.0, 120.0])  # pair ratios 0.9, 0.5, 1.2

    def fake(env_id: str, timesteps: int, maskable: bool = False) -> float:
        calls.append(env_id)
        return next(fps)

    monkeypatch.setattr(bench_envs, "_ppo_fps", fake)
    row = bench_envs.ppo_pair_ratios("SwqDoS-Strategy4TT-v0", 64, 3)
    assert calls == ["CartPole-v1", "SwqDoS-Strategy4TT-v0"] * 3
    assert row["ratio_ppo"] == 0.9
    assert (row["ratio_ppo_min"], row["ratio_ppo_max"]) == (0.5, 1.2)
    assert row["ppo_pair_ratios"] == [0.9, 0.5, 1.2]
    assert row["ppo_fps_runs"] == [90.0, 100.0, 120.0]
    assert row["cartpole_ppo_fps_runs"] == [100.0, 200.0, 100.0]
    assert row["ppo_fps"] == 100.0 and row["cartpole_ppo_fps"] == 100.0
    with pytest.raises(OptionError):
        bench_envs.ppo_pair_ratios("SwqDoS-Strategy4TT-v0", 64, 0)


def test_ids_filter() -> None:
    attackers = select_ids("SwqDoS-Strategy*")  # the built-in ids (a plug-in's: SwqDoS-<name>)
    builtin = {s: i for s, i in ATTACKER_IDS.items() if i.startswith("SwqDoS-Strategy")}
    assert attackers["attacker"] == builtin and attackers["defender"] == {}
    two = select_ids("SwqDoS-Strategy4TT-v0, SwqDoSDefender-Strategy1-v0")
    assert two == {"attacker": {"S4-TT": "SwqDoS-Strategy4TT-v0"},
                   "defender": {"S1": "SwqDoSDefender-Strategy1-v0"}}
    assert select_ids(None) == select_ids("") == {"attacker": ATTACKER_IDS,
                                                  "defender": DEFENDER_IDS}
    with pytest.raises(OptionError, match="NoSuch"):
        select_ids("SwqDoS-Strategy1-v0,NoSuch*")


def test_bench_options_and_table() -> None:
    args = build_parser().parse_args(["bench", "--envs", "--ppo-pairs", "5", "--ids",
                                      "SwqDoS-Strategy*", "--ppo-timesteps", "1024"])
    assert (args.ppo_pairs, args.ids, args.ppo_timesteps) == (5, "SwqDoS-Strategy*", 1024)
    assert build_parser().parse_args(["bench"]).ppo_pairs == 3
    with pytest.raises(SystemExit):
        build_parser().parse_args(["bench", "--ppo-pairs", "0"])
    res = {"envs": {"sb3_ppo": {"ratio": 1.05, "pairwise_ratios": [1.0, 1.1]},
                    "ids": {"X-v0": {"ratio_scalar": 1.5, "ratio_ppo": 0.9,
                                     "ratio_ppo_min": 0.85, "ratio_ppo_max": 0.97,
                                     "ppo_pair_ratios": [0.85, 0.9, 0.97]}}}}
    lines = bench_table(res).splitlines()
    assert any(ln.startswith("envs.sb3_ppo.ratio ") and ln.endswith("1.050") for ln in lines)
    assert any(ln.startswith("envs.ids.X-v0.ratio_scalar ") and ln.endswith("1.500")
               for ln in lines)
    ppo = [ln for ln in lines if "ratio_ppo" in ln]
    assert len(ppo) == 1 and ppo[0].endswith("0.900 [0.850, 0.970]")
