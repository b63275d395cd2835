"""Fuzz the command line and system files: every input ends in exit status 0 or 2 (a message
naming the culprit), never in an internal error (status 1) or a traceback."""

from __future__ import annotations

import json

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swq_gym.cli import main

NUM = st.sampled_from(["0", "-1", "1", "2", "3", "5", "0.5", "1.5", "2.5", "nan", "inf", "-inf",
                       "1e9", "x", "", "4", "125"])
FLAGS = {
    "--system": st.sampled_from(["A", "B", "C", "Z", "nofile.json", "bad.toml", "A.txt"]),
    "--strategy": st.sampled_from(["S1", "S1-cor", "S2", "S3", "S4-TT", "S4-ET", "S9", ""]),
    "--N": NUM, "--tau-d": NUM, "--tau-D": NUM, "--T": NUM, "--n0": NUM, "--kappa": NUM,
    "--n-min": NUM, "--n-max": NUM, "--seed": NUM, "--E0": NUM,
    "--switching": st.sampled_from(["random", "periodic", "corollary", "none", "bad"]),
    "--dos": st.sampled_from(["random", "periodic", "none", "bad"]),
    "--dos-period": NUM, "--dos-duration": NUM,
    "--option": st.sampled_from(["bogus=1", "gamma1_factor=proof", "x", "constants=paper",
                                 "decoder_centre=odd"]),
}
SHORT = st.sampled_from(["0.2", "0.5", "-1", "0", "nan", "x", "1e12"])


@st.composite
def argv(draw):
    cmd = draw(st.sampled_from(["simulate", "check", "attack"]))
    args = [cmd]
    names = draw(st.lists(st.sampled_from(sorted(FLAGS)), max_size=6, unique=True))
    if cmd == "check":
        names = [n for n in names if n not in ("--seed", "--E0", "--switching", "--dos",
                                               "--dos-period", "--dos-duration")]
    for n in names:
        args += [n, draw(FLAGS[n])]
    if cmd == "simulate":
        args += ["--t-end", draw(SHORT), "--summary"]
    elif cmd == "attack":
        args += ["--horizon", draw(st.sampled_from(["1", "3", "0", "-2", "x"])), "--json"]
    return args


def _run(args: list[str]) -> int:
    try:
        return main(args)
    except SystemExit as e:  # argparse: a malformed flag value, exit status 2 with usage
        return int(e.code or 0)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
@given(args=argv())
def test_cli_never_fails_internally(args, capsys):
    rc = _run(args)
    err = capsys.readouterr().err
    assert rc in (0, 2), f"{args}: exit {rc}: {err[-800:]}"
    assert "Traceback" not in err and "internal error" not in err, (args, err[-800:])
    if rc == 2:
        assert "error" in err, args


JSONISH = st.recursive(
    st.none() | st.booleans() | st.floats(allow_nan=True) | st.integers(-5, 5)
    | st.text(max_size=4),
    lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=3), c, max_size=3),
    max_leaves=12)


@st.composite
def system_files(draw):
    """Mostly well-formed systems with one thing wrong, and some garbage."""
    good = {"A": [[[0.0, 1.0], [-1.0, -1.0]], [[0.0, 1.0], [-2.0, -1.0]]],
            "B": [[[0.0], [1.0]], [[0.0], [1.0]]], "K": [[[-1.0, -1.0]], [[-1.0, -1.0]]],
            "tau_s": 0.1, "x0": [1.0, 0.0]}
    kind = draw(st.sampled_from(["drop", "replace", "garbage", "huge", "good"]))
    if kind == "garbage":
        return draw(JSONISH)
    d = json.loads(json.dumps(good))
    if kind == "drop":
        d.pop(draw(st.sampled_from(sorted(d))))
    elif kind == "replace":
        d[draw(st.sampled_from(sorted(d) + ["extra"]))] = draw(JSONISH)
    elif kind == "huge":
        d["A"][0][0][0] = draw(st.sampled_from([1e300, 1e30, -1e200, 1e6]))
    return d


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(body=system_files(), raw=st.booleans())
def test_system_files_never_fail_internally(body, raw, tmp_path, capsys):
    p = tmp_path / "sys.json"
    p.write_text(json.dumps(body) if not raw else json.dumps(body)[:-1])
    rc = _run(["simulate", "--system", str(p), "--t-end", "0.3", "--tau-d", "1", "--dos", "none",
               "--summary"])
    err = capsys.readouterr().err
    assert rc in (0, 2), f"{body}: exit {rc}: {err[-800:]}"
    assert "Traceback" not in err and "internal error" not in err


@pytest.mark.parametrize("argv_, message", [
    (["simulate", "--system", "nofile.json"], "does not exist"),
    (["simulate", "--tau-d", "0"], "--tau-d"),
    (["simulate", "--no-paper-defaults"], "--tau-d"),
    (["simulate", "--dos", "none", "--t-end", "1e9", "--summary"], "limit"),
    (["simulate", "--t-end", "1e9", "--summary"], "--dos random"),
])
def test_named_errors(argv_, message, capsys):
    assert _run(argv_) == 2
    assert message in capsys.readouterr().err


def test_a_broken_model_file_is_named(tmp_path, capsys):
    p = tmp_path / "m.zip"
    p.write_text("junk")
    assert _run(["evaluate", "--attacker", str(p), "--episodes", "1"]) == 2
    assert "cannot load the MaskablePPO model" in capsys.readouterr().err


def test_check_names_every_missing_parameter_at_once(capsys):
    assert _run(["check", "--system", "A", "--strategy", "S1", "--no-paper-defaults"]) == 2
    assert "N, tau_d, tau_D, T required" in capsys.readouterr().err


def test_evaluate_labels_a_defender_and_its_opponent(tmp_path, capsys):
    out = tmp_path / "ev"
    assert _run(["evaluate", "--side", "defender", "--defender", "fixed-dwell", "--opponent",
                 "greedy", "--episodes", "1", "--no-progress", "--out", str(out)]) == 0
    d = json.loads((out / "metrics.json").read_text())
    assert (d["side"], d["defender"], d["opponent"]) == ("defender", "fixed-dwell", "greedy")
    assert "attacker" not in d
    assert _run(["evaluate", "--side", "defender", "--attacker", "periodic"]) == 2
    assert _run(["evaluate", "--opponent", "greedy"]) == 2


def test_defenders_side_by_side(tmp_path, capsys):
    out = tmp_path / "defs"
    assert _run(["evaluate", "--side", "defender", "--defender", "never", "corollary1",
                 "attack-aware", "--opponent", "greedy", "--episodes", "3", "--no-progress",
                 "--env", "t_end=3.0", "--env", "max_episode_steps=60", "--out", str(out)]) == 0
    d = json.loads((out / "defenders.json").read_text())
    assert set(d["rows"]) == {"never", "corollary1", "attack-aware"}
    assert d["rows"]["never"]["switches"]["mean"] == 0.0
    for r in d["rows"].values():
        assert 0.0 <= r["lag_fraction"]["mean"] <= 1.0
    assert "lag fraction" in (out / "defenders.md").read_text()


def test_a_closed_pipe_ends_the_command_quietly(monkeypatch, capfd) -> None:  # type: ignore[no-untyped-def]
    """`swq-gym ... | head`: the reader closing the pipe is no internal error (exit 141, as a
    process killed by SIGPIPE reports in a shell, and nothing on stderr)."""
    import io
    import os
    import sys

    from swq_gym.cli import main

    r, w = os.pipe()

    class Closed(io.TextIOWrapper):
        def write(self, s: str) -> int:
            raise BrokenPipeError(32, "Broken pipe")

    out = Closed(os.fdopen(w, "wb"))
    monkeypatch.setattr(sys, "stdout", out)
    try:
        assert main(["simulate", "--system", "A", "--summary"]) == 141
    finally:
        monkeypatch.undo()
        os.close(r)
    assert "internal error" not in capfd.readouterr().err
