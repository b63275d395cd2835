"""swq_gym.analysis.report: docs/reproduction.md is generated from code and never goes stale.

The report is regenerated here and compared with the committed copy: if this test fails, run
``swq-gym reproduce --report`` and commit the
result. The other tests show that the "reproduces?" column is computed, not written down.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from swq_gym.analysis import conditions as cond
from swq_gym.analysis import report

DOC = Path(__file__).resolve().parent.parent / "docs" / "reproduction.md"

# one xdist worker runs the whole module: the rendered report (the module's fixture) is made once
pytestmark = pytest.mark.xdist_group("analysis_report")


@pytest.fixture(scope="module")
def rendered():
    ctx = report._Ctx()
    text, summ = report._render(ctx)
    return ctx, text, summ


def test_committed_report_is_up_to_date(rendered) -> None:
    _, text, _ = rendered
    assert DOC.exists(), "docs/reproduction.md is missing: run `swq-gym reproduce --report`"
    assert DOC.read_text() == text, (
        "docs/reproduction.md is stale: regenerate it with `swq-gym reproduce --report`")


def test_report_is_deterministic(rendered) -> None:
    ctx, text, _ = rendered
    assert report.render_report(ctx) == text
    for word in ("2025", "2026", " seconds", "generated on"):
        assert word not in text


def test_summary_counts_come_from_the_rows(rendered) -> None:
    ctx, text, summ = rendered
    rows = report.build_rows(ctx)
    assert report.summarize(rows) == summ
    values = {r.key for r in rows if r.kind == "value"}
    assert summ.numbers == len(values) == 49
    assert summ.reproduced == len({r.key for r in rows if r.kind == "value" and r.ok})
    assert summ.reproduced_default == sum(r.ok for r in rows if r.kind == "value" and r.primary)
    assert summ.statement() in text
    assert summ.decay_pairs == 20 and summ.decay_valid == 2  # Example C's (xi, eta) only


def test_reproduce_flags_are_computed(rendered) -> None:
    """The same spec with a different printed value flips its verdict; the computed column is the
    theorem function's value."""
    ctx = rendered[0]
    spec = next(s for s in report._specs() if s.example == "A" and s.quantity.startswith(
        "Gamma = "))
    rows = report._rows_of(ctx, spec)
    assert rows[0].verdict == "yes" and rows[0].computed == "1.1541"
    assert rows[0].computed == f"{cond.check('A', 'S1').constants['Gamma']:.4f}"
    wrong = report._rows_of(ctx, dataclasses.replace(spec, printed="1.1600"))
    assert wrong[0].verdict.startswith("no") and not wrong[0].ok
    nu = next(s for s in report._specs() if s.example == "A" and s.quantity == "nu_1")
    r_nu = report._rows_of(ctx, nu)
    assert [r.reading for r in r_nu] == ["constants=paper; default readings",
                                         "constants=paper; b=printed"]
    assert [r.ok for r in r_nu] == [False, True]
    claim = next(s for s in report._specs() if s.example == "C" and s.strategy == "S3"
                 and s.kind == "claim")
    flipped = report._rows_of(ctx, dataclasses.replace(claim, claim=False))
    assert all(not r.ok for r in flipped if r.primary)


def test_compare_rule() -> None:
    assert report._compare("1.1541", 1.15410201, 0.0) == (True, "yes")
    assert report._compare("29.2091", 29.2023, 0.038)[0]
    assert not report._compare("29.2091", 29.2023, 0.001)[0]
    assert not report._compare("0.0420", float("inf"), 0.0)[0]
    assert report._compare("10", 10.0000001, 0.0)[0]


def test_generate_report_writes(tmp_path, rendered) -> None:
    out = tmp_path / "r.md"
    summ = report.generate_report(out)
    assert out.read_text() == rendered[1] and summ.path == str(out)
