"""Claims the data can carry (issue 26): no interval or claim from degenerate data, ties are
ties, 'strongest' only where it separates, binomial intervals for shares, identical rows."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swq_gym.experiments.compare import claims
from swq_gym.experiments.stats import (
    NOT_ENOUGH,
    fmt_ci,
    fmt_share,
    identical_groups,
    mean_ci,
    point,
    ratio_ci,
    separated,
    share_ci,
    strongest,
)


@pytest.mark.parametrize("values", [[-0.87, -0.87, -0.87], [1.0, 1.0, 2.0, 2.0, 1.0], [3.0]])
def test_identical_or_too_few_distinct_episodes_give_no_interval(values) -> None:
    d = mean_ci(values)
    assert math.isnan(d["low"]) and math.isnan(d["high"])
    assert NOT_ENOUGH in d["reason"] and NOT_ENOUGH in fmt_ci(d)


def test_no_claim_from_zero_width_intervals() -> None:
    """examples/train_and_evaluate_attacker.py --quick once listed 9 claims built from three
    identical episodes ([-0.87, -0.87]); now none."""
    rows = {"a": {"damage": mean_ci([-0.87] * 3)}, "b": {"damage": mean_ci([-2.0] * 3)},
            "c": {"damage": mean_ci([-5.0, -5.0, -5.0])}}
    assert claims(rows) == []
    zero = {"low": 1.0, "high": 1.0, "mean": 1.0}
    assert separated(zero, {"low": -1.0, "high": 0.0, "mean": -0.5}) == 0
    # a constant to compare with is given as a point, and still works
    rng = np.random.default_rng(0)
    assert separated(mean_ci(list(rng.normal(1, 0.1, 30))), point(0.0)) == 1


def test_an_exact_tie_is_a_tie() -> None:
    a = {"low": 0.5, "high": 1.5, "mean": 0.88}
    b = {"low": 0.6, "high": 1.4, "mean": 0.88}
    assert separated(a, b) == 0
    s = strongest({"x": a, "y": b})
    assert s["name"] is None and "exact tie" in s["text"] and set(s["tied"]) == {"x", "y"}


def test_strongest_only_where_it_separates_from_the_runner_up() -> None:
    rng = np.random.default_rng(1)
    hi = mean_ci(list(rng.normal(2.0, 0.1, 40)))
    mid = mean_ci(list(rng.normal(1.0, 0.1, 40)))
    mid2 = mean_ci(list(rng.normal(1.02, 0.1, 40)))
    assert strongest({"hi": hi, "mid": mid})["name"] == "hi"
    s = strongest({"mid": mid, "mid2": mid2})
    assert s["name"] is None and "overlap" in s["text"]
    # lowest wins with higher=False (e.g. the stable share under an attacker)
    assert strongest({"hi": hi, "mid": mid}, higher=False)["name"] == "mid"


def test_ratio_needs_distinct_pairs() -> None:
    r = ratio_ci([1.0, 1.0, 1.0], [2.0, 2.0, 2.0])
    assert r["value"] == 0.5 and math.isnan(r["low"]) and NOT_ENOUGH in r["reason"]


def test_shares_carry_a_binomial_interval() -> None:
    from scipy import stats

    d = share_ci(7, 10)
    ci = stats.binomtest(7, 10).proportion_ci(method="wilson")
    assert d["share"] == 0.7 and (d["low"], d["high"]) == (ci.low, ci.high)
    assert d["low"] < 0.7 < d["high"]
    assert "7/10" in fmt_share(d)
    assert math.isnan(share_ci(0, 0)["share"])


def test_identical_rows_are_found() -> None:
    g = identical_groups({"trained": [1.0, 2.0], "periodic": [1.0, 2.0], "mdf": [1.0, 2.0],
                          "random": [0.5, 2.0]})
    assert g == [["trained", "periodic", "mdf"]]


def test_fmt_ci_reads_an_interval_back_from_json() -> None:
    """A JSON file stores NaN as null: an interval read back from one prints as it did."""
    import json

    from swq_gym.experiments._common import jsonable
    from swq_gym.experiments.stats import NOT_ENOUGH, fmt_ci, mean_ci

    for d in (mean_ci([1.0, 1.0, 1.0]), mean_ci([1.0, 2.0, 4.0, 8.0])):
        back = json.loads(json.dumps(jsonable(d)))
        assert fmt_ci(back) == fmt_ci(d)
    assert NOT_ENOUGH in fmt_ci(json.loads(json.dumps(jsonable(mean_ci([1.0, 1.0, 1.0])))))
