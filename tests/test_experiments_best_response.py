"""The yardstick against a frozen defender (swq_gym.experiments.best_response): every figure is a
replayed episode, and it is at least as strong as every candidate on the seed."""

from __future__ import annotations

import pytest

from swq_gym.errors import OptionError
from swq_gym.experiments.best_response import CANDIDATES, ScheduleAttack, best_response, play
from swq_gym.experiments.evaluate import make_policy

KW = {"t_end": 10.0}  # 200 periods of Example A: the test stays short


@pytest.fixture(scope="module")
def result():  # type: ignore[no-untyped-def]
    d, _ = make_policy("corollary1", side="defender")
    return d, best_response("S1", d, 3000, env_kwargs=KW, effort="quick", rounds=2,
                            seeds={"never-jam": [0] * 200})


def test_at_least_as_strong_as_every_candidate(result) -> None:  # type: ignore[no-untyped-def]
    _, br = result
    assert set(CANDIDATES) | {"seed:never-jam"} == set(br.candidates)
    for ep in br.candidates.values():
        assert br.best.defender_return <= ep.defender_return
    assert len(br.best.jam) == 200


def test_the_best_is_a_replayed_episode(result) -> None:  # type: ignore[no-untyped-def]
    d, br = result
    again = play("SwqDoSDefender-Strategy1-v0", KW, d, ScheduleAttack(br.best.jam), 3000, "x")
    assert again.defender_return == br.best.defender_return
    assert again.jam == br.best.jam
    assert again.damage == br.best.damage


def test_schedule_attack_is_held_to_the_budget() -> None:
    d, _ = make_policy("corollary1", side="defender")
    ep = play("SwqDoSDefender-Strategy1-v0", KW, d, ScheduleAttack([1] * 200), 0, "all")
    greedy = play("SwqDoSDefender-Strategy1-v0", KW, d, "max-duration-first", 0, "greedy")
    assert ep.jam == greedy.jam  # asking for every period is jamming whenever allowed
    assert sum(ep.jam) < 200


def test_bad_arguments_are_named() -> None:
    d, _ = make_policy("corollary1", side="defender")
    with pytest.raises(OptionError, match="rank"):
        best_response("S1", d, 0, rank="fun")
    with pytest.raises(OptionError, match="rounds"):
        best_response("S1", d, 0, rounds=-1)
    with pytest.raises(OptionError, match="effort"):
        best_response("S1", d, 0, effort="enormous")
