"""Evaluation, training, sweeps and their CLI."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import pytest

from swq_gym.experiments import METRIC_KEYS, evaluate
from swq_gym.experiments.cli import add_subcommands
from swq_gym.experiments.sweep import make_tasks, run_batch, run_task, sweep
from swq_gym.experiments.train import latest_checkpoint, train


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser()
    add_subcommands(ap.add_subparsers(dest="cmd", required=True))
    return ap


def test_evaluate_metrics_and_determinism():
    r1 = evaluate("S1", "switch-aware", episodes=3, seed=7)
    for k in METRIC_KEYS:
        assert k in r1
    for k in ("median", "q25", "q75", "iqr"):
        assert k in r1["final_norm"] and k in r1["peak_norm"]
    assert r1["budget_ok_fraction"] == 1.0
    r2 = evaluate("S1", "switch-aware", episodes=3, seed=7)
    assert r1["per_episode"] == r2["per_episode"]
    r3 = evaluate("S1", "random", episodes=2, seed=7)
    r4 = evaluate("S1", "random", episodes=2, seed=7)
    assert r3["per_episode"] == r4["per_episode"]


def test_evaluate_defender_side():
    r = evaluate("S1", "attack-aware", episodes=2, seed=0, side="defender",
                 env_kwargs={"attacker": "greedy"})
    assert r["episodes"] == 2 and r["mean_return"] < 0


def test_train_resume_and_evaluate_model(tmp_path, capsys):
    run = tmp_path / "run"
    res = train("attacker", "S1", "maskable-ppo", 256, 0, n_envs=2, run_dir=run,
                checkpoint_every=128, eval_episodes=1, progress=False)
    assert res["num_timesteps"] >= 256
    for f in ("config.json", "model.zip", "metrics.json"):
        assert (run / f).is_file()
    assert latest_checkpoint(run) is not None
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["algo_class"] == "MaskablePPO" and cfg["timesteps"] == 256
    res2 = train(resume=run, timesteps=512, eval_episodes=1, progress=False)  # a new total
    assert res2["num_timesteps"] >= 512 > res["num_timesteps"]
    assert len(json.loads((run / "config.json").read_text())["resumed"]) == 1
    ev = evaluate("S1", str(run), episodes=2, seed=0)
    assert "pickles" in capsys.readouterr().err
    assert ev["budget_ok_fraction"] == 1.0


def test_train_dqn_defender(tmp_path):
    res = train("defender", "S1", "dqn", 128, 0, n_envs=1, run_dir=tmp_path / "d",
                eval_episodes=1, progress=False, env_kwargs={"attacker": "greedy"})
    assert (tmp_path / "d" / "model.zip").is_file() and res["fps"] > 0


def test_sweep_deterministic_across_workers(tmp_path):
    kw = dict(grid="tauD-T", strategies=["S1"], attackers=["periodic", "switch-aware"],
              seeds=2, size=2, overlay=False)
    a = sweep(workers=1, **kw)
    b = sweep(workers=2, out=tmp_path / "sw", **kw)
    assert a["rows"] == b["rows"]
    assert (tmp_path / "sw" / "sweep.csv").is_file()
    assert (tmp_path / "sw" / "heatmaps.png").is_file()
    assert all(r["budget_ok"] for r in a["rows"])


def test_sweep_n_taud_task():
    r = run_task({"strategy": "S1", "attacker": "max-duration-first", "seed": 0, "N": 5,
                  "tau_d": 4.0, "i": 0, "j": 0})
    assert r["budget_ok"] and r["periods"] > 0


def test_cli_evaluate_and_sweep(tmp_path, capsys):
    ap = _parser()
    args = ap.parse_args(["evaluate", "--strategy", "S3", "--attacker", "periodic",
                          "--episodes", "2", "--out", str(tmp_path / "ev"), "--no-progress"])
    assert args.func(args) == 0
    assert (tmp_path / "ev" / "metrics.json").is_file()
    assert (tmp_path / "ev" / "eval.png").is_file()
    args = ap.parse_args(["sweep", "--grid", "N-taud", "--strategies", "S1", "--attackers",
                          "periodic", "--seeds", "1", "--size", "2", "--workers", "1",
                          "--out", str(tmp_path / "sw"), "--no-progress"])
    assert args.func(args) == 0
    assert "periods/s" in capsys.readouterr().out


def test_cli_train(tmp_path):
    ap = _parser()
    args = ap.parse_args(["train", "attacker", "--strategy", "S3", "--algo", "ppo",
                          "--timesteps", "128", "--n-envs", "2", "--run-dir",
                          str(tmp_path / "r"), "--eval-episodes", "1", "--no-progress"])
    assert args.func(args) == 0
    assert (tmp_path / "r" / "model.zip").is_file()


@pytest.mark.ray
def test_sweep_ray_matches_local():
    pytest.importorskip("ray")
    kw = dict(grid="tauD-T", strategies=["S1"], attackers=["periodic"], seeds=1, size=2,
              overlay=False)
    assert sweep(workers=2, backend="ray", **kw)["rows"] == sweep(workers=1, **kw)["rows"]


def test_ray_missing_is_a_clear_error():
    try:
        import ray  # noqa: F401

        pytest.skip("ray is installed")
    except ImportError:
        pass
    from swq_gym.errors import OptionError

    with pytest.raises(OptionError, match="needs Ray"):
        sweep(grid="tauD-T", strategies=["S1"], attackers=["periodic"], seeds=1, size=1,
              backend="ray", overlay=False)


def test_duel_alternates_and_logs_exploitability(tmp_path):
    """Two tiny RARL rounds on the game: each logs the best response's return, the previous
    attacker's, their paired difference with an interval, damages (log growth) and the search
    attacker's, and leaves the round's models on disk; a resume continues after the last."""
    from swq_gym.experiments.train import duel

    kw = {"t_end": 2.0}
    out = duel("S1", rounds=1, timesteps=128, seed=0, run_dir=tmp_path / "duel",
               eval_episodes=3, progress=False, env_kwargs=kw, n_envs=2)
    assert [e["round"] for e in out["log"]] == [1]
    e = out["log"][0]
    diffs = e["exploitability"]
    assert diffs["mean"] == pytest.approx(e["attacker_return_best_response"]["mean"]
                                          - e["attacker_return_previous_attacker"]["mean"])
    # 3 episodes give an interval only from 3 distinct differences (else none: a claim
    # cannot rest on it, issue 26)
    if "reason" in diffs:
        assert math.isnan(diffs["low"]) and "not enough episodes" in diffs["reason"]
    else:
        assert diffs["low"] <= diffs["mean"] <= diffs["high"]
    for k in ("damage_best_response", "damage_previous_attacker", "damage_search"):
        assert math.isfinite(e[k]["mean"])
    assert Path(e["attacker"]).is_file() and Path(e["defender"]).is_file()
    again = duel("S1", rounds=2, run_dir=tmp_path / "duel", resume=True, progress=False)
    assert [e["round"] for e in again["log"]] == [1, 2]
    # as JSON: a missing interval is NaN in memory (never ==) and null once written to disk
    def norm(d: dict) -> str:
        return json.dumps(d, sort_keys=True).replace("NaN", "null")

    assert norm(again["log"][0]) == norm(out["log"][0])



@pytest.mark.parametrize("grid", ["tauD-T", "N-taud"])
def test_batched_sweep_rows_are_run_task_rows(grid):
    """The batched sweep (one BatchLoop per strategy, attacker and N) gives exactly the rows of
    the one-run-per-task reference, for every core attacker."""
    strategies = ["S1", "S2", "S3"] if grid == "tauD-T" else ["S1-cor", "S3", "S4-TT", "S4-ET"]
    tasks = make_tasks(grid, strategies, ["periodic", "random", "switch-aware",
                                          "max-duration-first", "none"], 2, 2)
    if grid == "N-taud":
        tasks = tasks[::3]
    assert run_batch(tasks) == [run_task(t) for t in tasks]


def test_sweep_engines():
    """The sweep's ``engine=``: "reference" and "batched" rows are bit for bit "auto"'s; the
    compiled engine's agree to rounding (the same jams, saturations and verdicts); former names
    are errors naming the new one."""
    from swq_gym.errors import OptionError

    tasks = make_tasks("tauD-T", ["S1", "S3"], ["periodic", "switch-aware"], 1, 2)
    auto = run_batch(tasks)
    assert run_batch(tasks, "reference") == auto == run_batch(tasks, "batched")
    comp = run_batch(tasks, "compiled")
    for a, c in zip(auto, comp):
        assert {k: c[k] for k in ("jams", "saturations", "stabilised", "periods")} == \
            {k: a[k] for k in ("jams", "saturations", "stabilised", "periods")}
        # rounding grows over the 600 periods: measured up to 1.1e-7 relative (S1, periodic)
        assert math.isclose(c["final_norm"], a["final_norm"], rel_tol=1e-6)
    with pytest.raises(OptionError, match="engine='batch' is now engine='batched'"):
        run_batch(tasks, "batch")
    res = sweep("tauD-T", ["S1"], ["periodic"], seeds=1, size=2, workers=1, overlay=False,
                engine="reference")
    assert res["engine"] == "reference"
    args = argparse.ArgumentParser().add_subparsers()
    add_subcommands(args)
    with pytest.raises(SystemExit):
        args.choices["sweep"].parse_args(["--engine", "rows"])


def test_training_logs_episode_returns_to_tensorboard(tmp_path):
    """VecMonitor gives SB3 the episode returns: rollout/ep_rew_mean is in the TensorBoard log."""
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run = tmp_path / "tb_run"
    train("attacker", "S1", "maskable-ppo", 1300, 0, n_envs=2, run_dir=run,
          checkpoint_every=4096, eval_episodes=1, progress=False,
          env_kwargs={"t_end": 1.5})
    logs = list((run / "tb").rglob("events.out.tfevents.*"))
    assert logs
    acc = EventAccumulator(str(logs[0].parent))
    acc.Reload()
    assert "rollout/ep_rew_mean" in acc.Tags()["scalars"]


def test_sweep_takes_a_custom_system(tmp_path):
    """sweep --system FILE: the grid around the given setting; batched rows equal run_task."""
    from swq_gym.errors import OptionError
    from swq_gym.experiments.sweep import run_task

    root = Path(__file__).resolve().parents[1]
    path = str(root / "examples" / "system_template.json")
    base = {"N": 3, "tau_d": 4.0, "t_end": 5.0, "tau_D": 2.0, "T": 2.0}
    res = sweep("N-taud", ["S1"], ["periodic"], seeds=1, size=2, workers=1, system=path,
                base=base, out=tmp_path / "sw", overlay=False)
    assert res["runs"] == 4 and all(r["system"] == path for r in res["rows"])
    assert all(r["periods"] == 50 for r in res["rows"])  # t_end 5 s at tau_s 0.1
    t = {k: v for k, v in res["rows"][0].items() if k in ("strategy", "attacker", "seed", "i",
                                                            "j", "tau_d", "N", "system", "base")}
    single = run_task(t)
    assert single["final_norm"] == res["rows"][0]["final_norm"]
    with pytest.raises(OptionError, match="--tau-D, --T"):
        sweep("N-taud", ["S1"], ["periodic"], seeds=1, size=2, system=path,
              base={"N": 3, "tau_d": 4.0, "t_end": 5.0})


def test_pickle_notice_once_per_model_file(tmp_path, capsys) -> None:
    """The demo loads each trained model twice (two seed sets): the notice that an SB3 zip
    holds pickles is printed once per file and process (issue 27)."""
    from swq_gym.experiments import _common

    a, b = tmp_path / "a.zip", tmp_path / "b.zip"
    for p in (a, b, tmp_path / "." / "a.zip", a):
        _common.pickle_warning(p)
    err = capsys.readouterr().err
    assert err.count("SB3 .zip files contain pickles") == 2
    assert err.count(str(a)) == 1 and err.count(str(b)) == 1


def _heatmap_texts(monkeypatch, certified) -> list[str]:
    """The suptitle and panel titles plot_heatmaps draws for a 2x2 S1 grid."""
    from pathlib import Path

    import numpy as np

    from swq_gym import _io
    from swq_gym.experiments.sweep import plot_heatmaps

    seen = []
    monkeypatch.setattr(_io, "atomic_savefig", lambda fig, path, **kw: seen.append(fig))
    rows = [{"strategy": "S1", "attacker": "periodic", "i": i, "j": j, "stabilised": 1}
            for i in range(2) for j in range(2)]
    plot_heatmaps(rows, "tauD-T", 2, {k: np.asarray(v) for k, v in certified.items()},
                  Path("unused.png"))
    fig = seen[0]
    return [fig._suptitle.get_text()] + [ax.get_title() for ax in fig.axes]


def test_heatmap_names_the_certified_region_only_where_drawn(monkeypatch) -> None:
    empty = _heatmap_texts(monkeypatch, {"S1": [[False, False], [False, False]]})
    assert "certified" not in empty[0] and "(no cell certified)" in empty[1]
    none = _heatmap_texts(monkeypatch, {})
    assert "certified" not in none[0] and "no certified region computed" in none[1]
    some = _heatmap_texts(monkeypatch, {"S1": [[False, True], [False, True]]})
    assert "hatched: certified" in some[0] and some[1] == "S1 vs periodic"


def test_state_panels_have_y_labels() -> None:
    import swq_gym
    from swq_gym.plotting import panels

    fig = panels(swq_gym.simulate("A", "S1", 3, t_end=1.0))
    assert [ax.get_ylabel() for ax in fig.axes[:3]] == ["mode", r"state $x_i(t)$",
                                                        "range, state norm (log)"]


def test_quiet_logger_leaves_no_empty_sb3_folder_in_the_temp_directory(tmp_path, monkeypatch):
    """SB3's default logger (no tensorboard) makes an empty SB3-<date> folder at every
    learn(); the duel's models (and train's without tensorboard) get a logger with no output."""
    import tempfile

    import gymnasium as gym
    from stable_baselines3 import PPO

    from swq_gym.experiments.train import quiet_logger

    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    monkeypatch.delenv("SB3_LOGDIR", raising=False)

    def learn(quiet: bool) -> None:
        m = PPO("MlpPolicy", gym.make("CartPole-v1"), n_steps=32, batch_size=32, n_epochs=1,
                device="cpu", verbose=0)
        (quiet_logger(m) if quiet else m).learn(32)

    learn(quiet=True)
    assert not list(tmp.glob("SB3-*"))
    learn(quiet=False)  # the control: SB3's own logger does make one
    assert len(list(tmp.glob("SB3-*"))) == 1
