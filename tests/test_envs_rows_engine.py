"""The env shells of swq_gym/envs/rows.py step their loops through the reference engine
(:class:`~swq_gym.engines.ReferenceRows`): the rows' loops (and the defender's attack-free
twins) are the engine's, every ``ClosedLoop.step`` happens inside ``ReferenceRows.step``, the
engine's ``k`` advances with the env, and rows not stepped (vector autoreset) stay put."""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import swq_gym  # noqa: F401
from swq_gym.engines import ReferenceRows
from swq_gym.envs.rows import AttackerRows, DefenderRows
from swq_gym.loop import ClosedLoop


@pytest.fixture
def engine_calls(monkeypatch: pytest.MonkeyPatch) -> dict[str, int]:
    """Counts ``ReferenceRows.step`` calls and fails a ``ClosedLoop.step`` made outside one."""
    calls = {"engine": 0, "loop": 0}
    inside = [False]
    eng_step, loop_step = ReferenceRows.step, ClosedLoop.step

    def counted_engine(self: ReferenceRows, *a: Any, **kw: Any) -> None:
        calls["engine"] += 1
        inside[0] = True
        try:
            eng_step(self, *a, **kw)
        finally:
            inside[0] = False

    def checked_loop(self: ClosedLoop, *a: Any, **kw: Any) -> None:
        assert inside[0], "a ClosedLoop stepped outside ReferenceRows.step"
        calls["loop"] += 1
        loop_step(self, *a, **kw)

    monkeypatch.setattr(ReferenceRows, "step", counted_engine)
    monkeypatch.setattr(ClosedLoop, "step", checked_loop)
    return calls


def _make(env_id: str, **kw: Any) -> Any:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return gym.make(env_id, engine="reference", **kw)


@pytest.mark.parametrize("env_id", ["SwqDoS-Strategy2-v0", "SwqDoS-Strategy4ET-v0"])
def test_attacker_rows_step_through_their_engine(env_id: str,
                                                 engine_calls: dict[str, int]) -> None:
    env = _make(env_id)
    core = env.unwrapped.rows
    assert isinstance(core, AttackerRows) and isinstance(core.engine, ReferenceRows)
    assert core.loops == [None] and not core.engine.filled(0)
    env.reset(seed=3)
    loop = core.loops[0]
    assert loop is core.engine.loops[0]
    for t in range(1, 21):
        _, _, term, trunc, _ = env.step(t % 2)
        assert not (term or trunc)
        assert core.engine.k.tolist() == [t] == [core.k[0]]
        assert np.array_equal(core.engine.x[:, 0], core.x[0])
    assert engine_calls == {"engine": 20, "loop": 20}
    env.reset(seed=4)  # a new loop, put in the engine
    assert core.loops[0] is core.engine.loops[0] is not loop and core.engine.k.tolist() == [0]


def test_defender_rows_and_twins_step_through_their_engines(
        engine_calls: dict[str, int]) -> None:
    env = _make("SwqDoSDefender-Strategy1-v0", reward="excess")
    core = env.unwrapped.rows
    assert isinstance(core, DefenderRows) and isinstance(core.twin_engine, ReferenceRows)
    env.reset(seed=1)
    for t in range(1, 16):
        env.step(1)
        assert core.engine.k.tolist() == core.twin_engine.k.tolist() == [t]
    assert core.twins[0] is core.twin_engine.loops[0] is not core.loops[0]
    assert engine_calls == {"engine": 30, "loop": 30}  # each period: the row, then its twin
    no_twin = _make("SwqDoSDefender-Strategy1-v0", reward="growth").unwrapped.rows
    assert no_twin.twin_engine is None and no_twin.twins == [None]


def test_vector_rows_not_stepped_stay_on_the_engine(engine_calls: dict[str, int]) -> None:
    """A vector env on the rows engine: all rows step on the engines; when only some rows step
    (the vector env's autoreset step), the others stay put on both engines (``rows=``)."""
    env = gym.make_vec("SwqDoSDefender-Strategy1-v0", num_envs=3,
                       vectorization_mode="vector_entry_point", engine="reference",
                       reward="excess")
    core = env.unwrapped.rows
    assert isinstance(core, DefenderRows)
    env.reset(seed=2)
    for _ in range(4):
        env.step(np.ones(3, dtype=np.int64))
    assert core.engine.k.tolist() == core.twin_engine.k.tolist() == [4, 4, 4]
    assert engine_calls == {"engine": 8, "loop": 24}
    x1, t1 = core.engine.x[:, 1].copy(), core.twin_engine.x[:, 1].copy()
    core.step(np.ones(3, dtype=np.int64), np.array([0, 2]))
    assert core.engine.k.tolist() == core.twin_engine.k.tolist() == [5, 4, 5]
    assert np.array_equal(core.engine.x[:, 1], x1) and np.array_equal(core.x[1], x1)
    assert np.array_equal(core.twin_engine.x[:, 1], t1)
    assert engine_calls == {"engine": 10, "loop": 28}
    for i in range(3):
        assert core.loops[i] is core.engine.loops[i]
        assert core.twins[i] is core.twin_engine.loops[i]
