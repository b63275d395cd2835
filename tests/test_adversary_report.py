"""docs/falsification.md is generated from code and never goes stale."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from swq_gym.adversary.report import render

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "falsification.md"


@pytest.mark.slow  # the whole report regenerated (37 min on a busy 2-core machine); fast: below
def test_committed_falsification_report_is_up_to_date(tmp_path) -> None:
    text, results = render(tmp_path / "cex")
    committed = DOC.read_text()
    assert text == committed, ("docs/falsification.md is stale: regenerate it with "
                               "`swq-gym falsify --report`")
    assert "UNEXPLAINED" not in text
    # every counterexample the report names is committed and replays
    from swq_gym.adversary.falsify import replay

    for r in results:
        if r.counterexample and "files" in r.counterexample:
            name = Path(r.counterexample["files"]["schedule"]).parent.name
            assert replay(ROOT / "docs" / "counterexamples" / name / "schedule.json")[
                "reproduced"], name


def test_every_counterexample_the_committed_report_names_replays() -> None:
    """The fast half of the test above: each counterexample docs/falsification.md names is
    committed and still breaks its claim under today's code, and each closest approach still
    reaches its value."""
    from swq_gym.adversary.falsify import replay

    text = DOC.read_text()
    assert "UNEXPLAINED" not in text
    # every schedule it names: the counterexamples and the closest approaches (which replay
    # to the margin or growth the report gives)
    names = sorted(set(re.findall(r"counterexamples/([A-Za-z0-9_./-]+?)/schedule\.json", text)))
    assert names, "the report names no counterexample"
    assert any("closest-margin" in n for n in names)
    for name in names:
        assert replay(ROOT / "docs" / "counterexamples" / name / "schedule.json")[
            "reproduced"], name
