"""The BLAS/OpenMP thread limit of the entry points (swq_gym._blas, issue 27): the CLI, the envs
and simulate limit the loaded libraries to one thread by default; SWQ_GYM_BLAS_THREADS and
set_blas_threads override it; bad values are errors naming the culprit."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import swq_gym
from swq_gym import _blas
from swq_gym.errors import OptionError

ROOT = Path(__file__).resolve().parents[1]

#: Prints the thread count of every loaded BLAS/OpenMP library after each entry point.
PROBE = r"""
import json, sys
from threadpoolctl import threadpool_info
import numpy  # loads OpenBLAS with its own thread count (no OMP/OPENBLAS variable set)
def counts():
    return sorted({i["num_threads"] for i in threadpool_info()})
out = {"before": counts()}
import swq_gym
entry = sys.argv[1]
if entry == "simulate":
    swq_gym.simulate("A", "S1", 3, t_end=0.3)
elif entry == "env":
    import gymnasium as gym
    gym.make("SwqDoS-Strategy1-v0", t_end=1.0)
elif entry == "cli":
    from swq_gym.cli import main
    main(["simulate", "--t-end", "0.3", "--dos", "none", "--summary"])
elif entry == "set":
    swq_gym.set_blas_threads(2)
    out["set2"] = counts()
    swq_gym.set_blas_threads(None)
out["after"] = counts()
print("PROBE" + json.dumps(out))
"""


def _probe(entry: str, env_value: str | None = None) -> dict[str, list[int]]:
    env = {k: v for k, v in os.environ.items()
           if k not in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                        _blas.ENV_VAR)}
    env["PYTHONPATH"] = str(ROOT)
    if env_value is not None:
        env[_blas.ENV_VAR] = env_value
    r = subprocess.run([sys.executable, "-c", PROBE, entry], env=env, capture_output=True,
                       text=True, timeout=300, check=True)
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("PROBE")][-1]
    return json.loads(line[len("PROBE"):])  # type: ignore[no-any-return]


@pytest.fixture(scope="module")
def simulated() -> dict[str, list[int]]:
    return _probe("simulate")


@pytest.fixture(scope="module")
def own_threads(simulated: dict[str, list[int]]) -> int:
    """OpenBLAS's own thread count here (one per usable CPU): the tests need more than one."""
    n = max(simulated["before"])
    if n < 2:
        pytest.skip("one CPU: a limit to one thread is not visible")
    return n


def test_simulate_limits_to_one_thread(simulated: dict[str, list[int]], own_threads: int) -> None:
    assert simulated["after"] == [1]


@pytest.mark.parametrize("entry", ["env", "cli"])
def test_entry_points_limit_to_one_thread(entry: str, own_threads: int) -> None:
    out = _probe(entry)
    assert max(out["before"]) == own_threads
    assert out["after"] == [1]


def test_variable_off_leaves_threads_alone(own_threads: int) -> None:
    assert max(_probe("simulate", "none")["after"]) == own_threads


@pytest.mark.parametrize("value, limit", [("0", None), ("none", None), (" None ", None),
                                          ("", 1), ("2", 2), ("16", 16)])
def test_variable_values(value: str, limit: int | None, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(_blas, "_user", _blas._UNSET)
    monkeypatch.setenv(_blas.ENV_VAR, value)
    assert _blas.blas_thread_limit() == limit


def test_set_blas_threads_overrides_and_restores(own_threads: int) -> None:
    out = _probe("set", "1")
    assert out["set2"] == [2]
    assert max(out["after"]) == own_threads  # None puts back the libraries' own counts


@pytest.mark.parametrize("value, message", [
    ("abc", "SWQ_GYM_BLAS_THREADS must be a positive integer, or 0 / none"),
    ("-1", "got '-1'"),
    ("1.5", "got '1.5'"),
])
def test_bad_variable(value: str, message: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(_blas, "_user", _blas._UNSET)
    monkeypatch.setenv(_blas.ENV_VAR, value)
    with pytest.raises(OptionError, match=message):
        _blas.limit_blas_threads()


@pytest.mark.parametrize("threads, message", [
    (0, "got 0"), (-2, "got -2"), ("2", "got '2'"), (True, "got True"), (1.0, "got 1.0"),
])
def test_bad_set_blas_threads(threads: object, message: str) -> None:
    with pytest.raises(OptionError, match=f"set_blas_threads\\(threads\\) must be a positive "
                                          f"integer or None.*{message}"):
        swq_gym.set_blas_threads(threads)  # type: ignore[arg-type]


def test_idempotent_in_process(monkeypatch: pytest.MonkeyPatch) -> None:
    """A second call with nothing new imported does not look at the libraries again."""
    monkeypatch.setattr(_blas, "_user", _blas._UNSET)
    monkeypatch.delenv(_blas.ENV_VAR, raising=False)
    assert _blas.limit_blas_threads() == 1
    calls = []
    import threadpoolctl

    monkeypatch.setattr(threadpoolctl, "ThreadpoolController",
                        lambda: calls.append(1))  # would fail if called
    assert _blas.limit_blas_threads() == 1
    assert calls == []
