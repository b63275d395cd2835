"""The command line's parser (issue 27): `swq-gym --help` imports no command module, every
command's parser is built on demand, a typo'd flag or command gets the closest match, and the
package registers its Gymnasium ids whichever of swq_gym and gymnasium is imported first."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

import pytest

from swq_gym.cli import COMMANDS, build_parser, main

ROOT = Path(__file__).resolve().parents[1]


def _python(code: str) -> str:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                       timeout=300, check=True)
    return r.stdout.strip()


def test_importing_the_cli_imports_no_heavy_module() -> None:
    out = _python("import sys, swq_gym.cli\n"
                  "print(sorted(m for m in ('numpy', 'scipy', 'numba', 'torch', 'gymnasium', "
                  "'matplotlib') if m in sys.modules))")
    assert out == "[]"


def test_help_lists_every_command_without_importing_them() -> None:
    code = ("import sys, io, contextlib\nfrom swq_gym.cli import main\nbuf = io.StringIO()\n"
            "with contextlib.redirect_stdout(buf):\n    try:\n        main(['--help'])\n"
            "    except SystemExit as e:\n        assert e.code == 0\n"
            "print(sorted(m for m in ('numpy', 'gymnasium') if m in sys.modules))\n"
            "print(buf.getvalue())")
    out = _python(code)
    assert out.splitlines()[0] == "[]"
    for name, (help_line, _) in COMMANDS.items():
        assert name in out and help_line.split()[0] in out


def test_every_command_has_a_full_parser_and_nothing_else() -> None:
    ap = build_parser()
    sub = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction))
    assert list(sub.choices) == list(COMMANDS)
    for name, p in sub.choices.items():
        assert p.get_default("func") is not None, f"{name} has no command function"
        assert any(o == "-h" for a in p._actions for o in a.option_strings), name


def test_only_the_named_command_is_built() -> None:
    ap = build_parser(["check"])
    sub = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction))
    assert sub.choices["check"].get_default("func") is not None
    assert sub.choices["simulate"].get_default("func") is None  # a stub


@pytest.mark.parametrize("argv, message", [
    (["simulate", "--sytem", "A"], "--sytem: did you mean --system?"),
    (["check", "--stratgy", "S1"], "--stratgy: did you mean --strategy?"),
    (["sweep", "--wrkers=2"], "--wrkers: did you mean --workers?"),
    (["simulate", "--zzzzzz"], "unrecognized arguments: --zzzzzz"),
    (["simulat"], "unknown command 'simulat' (did you mean simulate?)"),
    (["sweap", "--help"], "invalid choice: 'sweap'"),
])
def test_typos_get_the_closest_match(argv: list[str], message: str,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert message in err
    if "zzzz" in message:
        assert "did you mean" not in err


@pytest.mark.parametrize("first", ["swq_gym", "gymnasium"])
def test_ids_registered_whichever_is_imported_first(first: str) -> None:
    other = "gymnasium" if first == "swq_gym" else "swq_gym"
    out = _python(f"import {first}, {other}, sys\nimport gymnasium as gym\n"
                  "print('SwqDoS-Strategy1-v0' in gym.registry, "
                  "'SwqDoSDefender-Strategy1-v0' in gym.registry)")
    assert out == "True True"
