"""docs/falsification.md is generated from code and never goes stale."""

from __future__ import annotations

from pathlib import Path

from swq_gym.adversary.report import render

ROOT = Path(__file__).resolve().parents[1]


def test_committed_falsification_report_is_up_to_date(tmp_path) -> None:
    text, results = render(tmp_path / "cex")
    committed = (ROOT / "docs" / "falsification.md").read_text()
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
