"""The command line, driven through ``swq_gym.cli.main`` with argument lists."""

from __future__ import annotations

import json

import numpy as np
import pytest

from swq_gym.cli import main
from swq_gym.loop import TRACE_KEYS, load_trace


@pytest.mark.parametrize("system,strategy", [("A", "S1"), ("A", "S1-cor"), ("B", "S4-TT"),
                                             ("B", "S4-ET"), ("C", "S2"), ("B", "S3")])
def test_simulate_summary_is_one_json_object_with_the_documented_keys(capsys, system, strategy):
    """S1-cor and S4 default to switching on the sampling grid (their premise)."""
    assert main(["simulate", "--system", system, "--strategy", strategy, "--t-end", "3",
                 "--summary"]) == 0
    d = json.loads(capsys.readouterr().out)
    for key in ("final_norm", "max_norm", "initial_norm", "saturations",
                "uniformity_violations", "packets_sent", "packets_lost", "bits_sent"):
        assert key in d
    assert d["premise_ok"] is True
    assert d["uniformity_violations"] == 0


def test_simulate_writes_the_trace_and_the_plot(tmp_path, capsys):
    out, png = tmp_path / "t.npz", tmp_path / "t.png"
    assert main(["simulate", "--system", "A", "--strategy", "S1", "--t-end", "2", "--out",
                 str(out), "--plot", str(png), "--summary"]) == 0
    d = load_trace(out)
    assert set(TRACE_KEYS) <= set(d)
    assert d["x"].shape == (41, 4) and png.stat().st_size > 10_000
    assert np.all(np.isnan(d["decoded"][~d["delivered"]]))


@pytest.mark.parametrize("argv,message", [
    (["simulate", "--N", "4"], "N must be an odd integer"),
    (["simulate", "--option", "bogus=1"], "bogus"),
    (["simulate", "--t-end", "-1"], "t_end"),
    (["simulate", "--system", "Z"], "unknown system"),
    (["check", "--system", "A", "--strategy", "S2", "--tau-d", "-1"], "tau_d"),
])
def test_bad_input_exits_2_and_names_the_culprit(capsys, argv, message):
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_train_duel_runs_from_the_command_line(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    """`swq-gym train duel` end to end at a tiny size (it once passed a flag the parser did not
    define); the round reports the yardstick against the frozen defender."""
    run = tmp_path / "duel"
    assert main(["train", "duel", "--rounds", "1", "--timesteps", "64", "--eval-episodes", "1",
                 "--effort", "quick", "--n-envs", "1", "--run-dir", str(run),
                 "--no-progress"]) == 0
    entry = json.loads((run / "duel.json").read_text())["log"][0]
    assert entry["yardstick_effort"] == "quick"
    # at least as strong as the trained best response on the seed (it is one of its seeds)
    assert entry["attacker_return_search"]["mean"] >= entry["attacker_return_best_response"][
        "mean"] - 1e-12
    capsys.readouterr()
