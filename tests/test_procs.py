"""Nothing left running (swq_gym._procs, issue 27): a sweep's worker processes exit when the
sweep is killed, SIGKILL included."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from swq_gym._procs import die_with_parent, process_pool

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="parent-death signal: Linux only")


def _children(pid: int) -> set[int]:
    """The live processes whose parent is ``pid`` (from /proc; zombies excluded)."""
    out = set()
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()  # after "pid (comm)": state, ppid, ...
        if int(fields[1]) == pid and fields[0] != "Z":
            out.add(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0] \
            != "Z"
    except OSError:
        return False


def test_sigkilled_sweep_leaves_no_worker(tmp_path: Path) -> None:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen([sys.executable, "-m", "swq_gym.cli", "sweep", "--workers", "2",
                          "--size", "4", "--seeds", "2", "--no-progress",
                          "--out", str(tmp_path / "sweep")], env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 240
        kids: set[int] = set()
        while len(kids) < 2:  # the two pool workers (and maybe multiprocessing's helpers)
            assert p.poll() is None, "the sweep ended before its workers were seen"
            assert time.monotonic() < deadline, "no workers started"
            time.sleep(0.2)
            kids = _children(p.pid)
        p.send_signal(signal.SIGKILL)
        p.wait()
        deadline = time.monotonic() + 5
        while any(_alive(k) for k in kids) and time.monotonic() < deadline:
            time.sleep(0.1)
        left = [k for k in kids if _alive(k)]
        assert not left, f"worker processes {left} outlived their SIGKILLed parent by 5 s"
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


def _ppid_and_arm(parent: int) -> int:
    die_with_parent(parent)
    return os.getppid()


def test_pool_workers_are_armed() -> None:
    with process_pool(1) as ex:
        assert ex.submit(_ppid_and_arm, os.getpid()).result() == os.getpid()


def test_an_orphan_exits_at_once() -> None:
    """A worker whose parent died before it armed the signal exits (status 1) instead of
    running on."""
    code = ("import os\nfrom swq_gym._procs import die_with_parent\n"
            "die_with_parent(os.getppid() + 10**6)\nprint('ran on')")
    r = subprocess.run([sys.executable, "-c", code], env=dict(os.environ, PYTHONPATH=str(ROOT)),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "ran on" not in r.stdout
