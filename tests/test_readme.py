"""README.md is true as written: every ```python block runs (in a subprocess, in a temporary
working directory), and every ``swq-gym`` line of a ```bash block parses with the real
command-line parser; the quick ones run, and the ``check`` example prints the verdict the README
explains. The ```python blocks of the guides (docs/guide/*.md) run too, and their
``swq-gym`` lines parse."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from swq_gym.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def _blocks(lang: str, text: str = README) -> list[str]:
    return re.findall(rf"^```{lang}\n(.*?)^```", text, flags=re.S | re.M)


PYTHON = _blocks("python")
GUIDES = [pytest.param(code, id=f"{path.stem}-{i}")
          for path in sorted((ROOT / "docs" / "guide").glob("*.md"))
          for i, code in enumerate(_blocks("python", path.read_text()))]


def _commands(text: str) -> list[str]:
    return [line.split("#", 1)[0].strip() for block in _blocks("bash", text)
            for line in block.splitlines() if line.strip().startswith("swq-gym ")]


COMMANDS = _commands(README)
GUIDE_COMMANDS = [c for path in sorted((ROOT / "docs" / "guide").glob("*.md"))
                  for c in _commands(path.read_text())]
#: commands quick enough to run in the default suite (a few seconds each)
RUN = ("simulate", "attack", "check")


def _env(tmp_path: Path) -> dict[str, str]:
    env = dict(os.environ, MPLBACKEND="Agg", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    return env


def test_readme_has_the_snippets() -> None:
    assert len(PYTHON) >= 2, "README.md lost its Python snippets"
    assert GUIDES, "docs/guide/*.md lost their Python snippets"
    assert {c.split()[1] for c in COMMANDS} >= {"attack", "evaluate", "check"}


@pytest.mark.parametrize("code", PYTHON + GUIDES, ids=lambda c: c.splitlines()[0][:40])
def test_python_snippet_runs(code: str, tmp_path: Path) -> None:
    res = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=_env(tmp_path),
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]


@pytest.mark.parametrize("command", COMMANDS + GUIDE_COMMANDS)
def test_command_parses(command: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ROOT)  # the snippets' relative paths are from the repository's top folder
    argv = shlex.split(command)[1:]
    args = build_parser().parse_args(argv)  # argparse exits on an unknown flag or a bad value
    assert args.cmd == argv[0]


@pytest.mark.parametrize("command", [c for c in COMMANDS if c.split()[1] in RUN])
def test_quick_command_runs(command: str, tmp_path: Path) -> None:
    argv = shlex.split(command)
    exe = Path(sys.executable).with_name("swq-gym")
    cmd = [str(exe), *argv[1:]] if exe.exists() else [sys.executable, "-m", "swq_gym.cli",
                                                       *argv[1:]]
    res = subprocess.run(cmd, cwd=tmp_path, env=_env(tmp_path), capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    if argv[1] == "check":  # the README explains this verdict: it must still be the verdict
        assert "verdict: FAIL (rho||B^d||+b<1, equ_con2)" in res.stdout
        assert "some nu_p >= 1" in res.stdout
        assert "meaning: the theorem does not certify this setting" in res.stdout
