"""The compile cache across files (swq_gym._numba_cache): a kernel that calls a compiled
function from another file is recompiled when only that other file changes."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from swq_gym._numba_cache import KERNEL_SOURCES, SourceSet
from swq_gym.engines import kernels

CALLER = """
import sys
from numba import njit
from swq_gym._numba_cache import SourceSet
HERE = __file__.rsplit("/", 1)[0]
SOURCES = SourceSet([HERE + "/caller.py", HERE + "/callee.py"]) if "{mode}" == "set" else None
import callee

@njit(cache=True)
def twice(x):
    return 2.0 * callee.f(x)

print(twice(1.0))
"""

CALLEE = """
from numba import njit

@njit(cache=True)
def f(x):
    return x + {c}
"""


def _run(d: Path) -> str:
    out = subprocess.run([sys.executable, str(d / "caller.py")], cwd=d, capture_output=True,
                         text=True, timeout=300,
                         env={"PYTHONPATH": str(Path(kernels.__file__).parents[1]),
                              "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


@pytest.mark.parametrize("mode", ["set", "numba-alone"])
def test_change_in_another_file_recompiles(tmp_path: Path, mode: str) -> None:
    """With a SourceSet the caller sees the callee's change; without one (numba alone, the
    control) it keeps the stale copy: the test shows the set is what makes the difference."""
    (tmp_path / "caller.py").write_text(textwrap.dedent(CALLER.format(mode=mode)))
    (tmp_path / "callee.py").write_text(CALLEE.format(c=1.0))
    assert _run(tmp_path) == "4.0"
    (tmp_path / "callee.py").write_text(CALLEE.format(c=10.0) + "\n# longer\n")
    expected = "22.0" if mode == "set" else "4.0"  # numba alone: stale
    assert _run(tmp_path) == expected


def test_stamp_is_a_digest_of_every_file(tmp_path: Path) -> None:
    a, b = tmp_path / "a.py", tmp_path / "b.py"
    a.write_text("x = 1\n")
    b.write_text("y = 2\n")
    s1 = SourceSet([a, b]).stamp
    b.write_text("y = 3\n")
    assert SourceSet([a, b]).stamp != s1
    assert str(a) in SourceSet([a, b]) and str(tmp_path / "c.py") not in SourceSet([a, b])


def test_package_kernels_use_the_set() -> None:
    assert kernels.__file__ in KERNEL_SOURCES
    loc = kernels.s1_period._cache._impl._locator
    assert type(loc).__name__.startswith("SourceSet")
    assert loc.get_source_stamp() == KERNEL_SOURCES.stamp


def test_kernel_outside_the_set_is_refused() -> None:
    def outside(x: float) -> float:
        return x

    with pytest.raises(RuntimeError, match="not in its SourceSet"):
        kernels.kernel(outside)


def test_missing_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="nope.py"):
        SourceSet([tmp_path / "nope.py"])
