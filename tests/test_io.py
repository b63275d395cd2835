"""Progress bars only where a reader sees them (swq_gym._io.progress_bar, issue 27): by default
on a terminal only, so a redirected log holds no bars; every bar of the package goes through
the one helper."""

from __future__ import annotations

import io
import re
from pathlib import Path

import pytest

from swq_gym._io import progress_bar, show_progress
from swq_gym.experiments._common import progress_default

PKG = Path(__file__).resolve().parents[1] / "swq_gym"


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def _drawn(progress: bool | None, stream: io.StringIO) -> str:
    for _ in progress_bar(range(3), progress=progress, file=stream, desc="work"):
        pass
    return stream.getvalue()


@pytest.mark.parametrize("progress, terminal, shown", [
    (None, False, False), (None, True, True), (True, False, True), (False, True, False),
])
def test_bars_only_on_a_terminal_by_default(progress: bool | None, terminal: bool,
                                            shown: bool) -> None:
    stream = Terminal() if terminal else io.StringIO()
    assert show_progress(progress, stream) is shown
    assert ("work" in _drawn(progress, stream)) is shown


def test_default_stream_is_stderr(capsys: pytest.CaptureFixture[str]) -> None:
    """Under pytest stderr is captured (not a terminal): no bar, and the evaluate/duel rule
    (progress_default, tqdm's disable) agrees."""
    for _ in progress_bar(range(3), desc="quiet"):
        pass
    assert "quiet" not in capsys.readouterr().err
    assert progress_default(None) is True and progress_default(True) is False


def test_no_bar_bypasses_the_helper() -> None:
    """Every tqdm bar of the package is made by progress_bar (or, in the two modules that use
    progress_default, with its disable=)."""
    bad = []
    for f in sorted(PKG.rglob("*.py")):
        if f.name == "_io.py":
            continue
        text = f.read_text()
        for m in re.finditer(r"\btqdm\(", text):
            line = text[m.start():text.find(")", m.start()) + 200]
            if "disable=progress_default(" not in line:
                bad.append(f"{f.relative_to(PKG)}:{text.count(chr(10), 0, m.start()) + 1}")
    assert not bad, f"tqdm bars that ignore the terminal rule: {bad}"
