"""Crash safety: a sweep or a training run killed with SIGKILL resumes to the same result."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from swq_gym._io import atomic_path, atomic_write_text
from swq_gym.errors import OptionError
from swq_gym.experiments.sweep import sweep

ROOT = Path(__file__).resolve().parents[1]
SWEEP = dict(grid="tauD-T", strategies=["S1"], attackers=["search"], seeds=1, size=2)


def _start(args: list[str]) -> subprocess.Popen:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    return subprocess.Popen([sys.executable, "-m", "swq_gym.cli", *args], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def _kill_when(proc: subprocess.Popen, ready, timeout: float = 240.0) -> None:
    t0 = time.time()
    while not ready():
        if proc.poll() is not None:
            err = proc.stderr.read().decode() if proc.stderr else ""
            pytest.fail(f"the run ended before it could be killed (rc {proc.returncode}): "
                        f"{err[-2000:]}")
        if time.time() - t0 > timeout:
            proc.kill()
            pytest.fail("the run made no progress")
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()


def test_sweep_resumes_from_the_chunks_a_killed_run_leaves(tmp_path):
    """What a kill leaves (the settings, the plan and the first chunk, no results) resumes to
    the uninterrupted result, reading the finished chunk instead of running it again: the
    fast, in-process half of the SIGKILL test below."""
    ref = sweep(**{**SWEEP, "attackers": ["periodic"]}, workers=1, out=tmp_path / "ref")
    out = tmp_path / "cut"
    shutil.copytree(tmp_path / "ref" / "chunks", out / "chunks")
    chunks = sorted((out / "chunks").glob("chunk_*.json"))
    assert len(chunks) >= 2, "one chunk: nothing left to resume"
    for f in chunks[1:]:
        f.unlink()
    res = sweep(out=out, resume=True, workers=2)
    assert res["rows"] == ref["rows"]
    assert (out / "sweep.csv").read_text() == (tmp_path / "ref" / "sweep.csv").read_text()
    # a marked row in the kept chunk comes back marked: the chunk was read, not run again
    first = json.loads(chunks[0].read_text())
    first[0]["final_norm"] = -1.0
    chunks[0].write_text(json.dumps(first))
    for f in chunks[1:]:
        f.unlink()
    (out / "sweep.csv").unlink()
    i = json.loads((out / "chunks" / "plan.json").read_text())["chunks"][0][0]
    again = sweep(out=out, resume=True, workers=1)["rows"]
    assert again[i]["final_norm"] == -1.0
    assert [r for j, r in enumerate(again) if j != i] == [
        r for j, r in enumerate(ref["rows"]) if j != i]


@pytest.mark.slow  # a CLI subprocess killed mid-sweep; fast twin: the test above
def test_sweep_killed_mid_run_resumes_to_the_uninterrupted_result(tmp_path):
    ref = sweep(**SWEEP, workers=1, out=tmp_path / "ref")
    out = tmp_path / "killed"
    proc = _start(["sweep", "--grid", "tauD-T", "--strategies", "S1", "--attackers", "search",
                   "--seeds", "1", "--size", "2", "--workers", "1", "--out", str(out),
                   "--no-progress"])
    chunks = out / "chunks"
    _kill_when(proc, lambda: (chunks / "chunk_00000.json").is_file())
    assert proc.returncode == -signal.SIGKILL
    assert not (chunks / "chunk_00001.json").is_file(), "killed too late to test a resume"
    assert not (out / "sweep.csv").exists()
    res = sweep(out=out, resume=True, workers=2)
    assert res["rows"] == ref["rows"]
    assert (out / "sweep.csv").read_text() == (tmp_path / "ref" / "sweep.csv").read_text()


def test_sweep_resume_refuses_another_sweep(tmp_path):
    sweep(grid="tauD-T", strategies=["S1"], attackers=["none"], seeds=1, size=2,
          out=tmp_path / "s", overlay=False)
    with pytest.raises(OptionError, match="another sweep"):
        sweep(grid="tauD-T", strategies=["S3"], attackers=["none"], seeds=1, size=2,
              out=tmp_path / "s", overlay=False)
    with pytest.raises(OptionError, match="no sweep to resume"):
        sweep(out=tmp_path / "empty", resume=True)


@pytest.mark.slow  # a training subprocess killed; fast: test_experiments' resume, atomic writes
def test_training_killed_mid_run_resumes_to_the_requested_total(tmp_path):
    from swq_gym.experiments.train import latest_checkpoint, train

    run = tmp_path / "run"
    proc = _start(["train", "attacker", "--strategy", "S1", "--timesteps", "2048",
                   "--checkpoint-every", "256", "--n-envs", "1", "--run-dir", str(run),
                   "--eval-episodes", "1", "--no-progress"])
    _kill_when(proc, lambda: latest_checkpoint(run) is not None)
    assert not (run / "model.zip").exists()
    ck = latest_checkpoint(run)
    assert ck is not None and not list((run / "checkpoints").glob("*partial*"))
    res = train(resume=run, eval_episodes=1, progress=False)
    cfg = json.loads((run / "config.json").read_text())
    n_steps = cfg["hyperparameters"]["n_steps"]
    assert 2048 <= res["num_timesteps"] < 2048 + n_steps
    assert cfg["resumed"][0]["at"] >= 256
    again = train(resume=run, eval_episodes=1, progress=False)  # already there: no more steps
    assert again["num_timesteps"] == res["num_timesteps"] and again["timesteps_this_run"] == 0


def test_atomic_writes_leave_the_old_file_on_failure(tmp_path):
    p = tmp_path / "r.json"
    atomic_write_text(p, "old")
    with pytest.raises(RuntimeError), atomic_path(p) as tmp:
        tmp.write_text("half")
        raise RuntimeError("crash")
    assert p.read_text() == "old" and sorted(x.name for x in tmp_path.iterdir()) == ["r.json"]


@pytest.mark.ray
def test_ray_sweep_retries_a_task_whose_worker_dies(tmp_path, monkeypatch):
    from swq_gym.experiments.sweep import FAULT_ENV

    args = dict(grid="tauD-T", strategies=["S1"], attackers=["periodic"], seeds=1, size=2,
                overlay=False)
    ref = sweep(**args, workers=1)
    marker = tmp_path / "fault"
    monkeypatch.setenv(FAULT_ENV, str(marker))
    res = sweep(**args, workers=2, backend="ray", out=tmp_path / "ray")
    assert marker.is_file(), "no worker was killed: the fault was not injected"
    assert res["rows"] == ref["rows"]
