"""The env benchmark's table of every id (``swq-gym bench --envs``): its shape, not its speed
(timings are never asserted here: the machine is shared)."""

from __future__ import annotations

import math

import pytest

from swq_gym.bench_envs import ids_table
from swq_gym.envs.registration import ATTACKER_IDS, DEFENDER_IDS


@pytest.mark.slow  # about a minute: every id's env is built four times (one a short PPO run)
def test_every_registered_id_is_timed() -> None:
    tab = ids_table(0.01, 2, cartpole_steps_per_s=1.0, cartpole_vec_env_steps_per_s=1.0,
                    ppo_timesteps=64, cartpole_ppo_fps=1.0)
    assert set(tab) == set(ATTACKER_IDS.values()) | set(DEFENDER_IDS.values())
    for row in tab.values():
        for key in ("scalar_steps_per_s", "vector_env_steps_per_s", "ratio_scalar",
                    "ratio_vector", "ppo_fps", "ratio_ppo"):
            assert math.isfinite(row[key]) and row[key] > 0
        assert row["vector_steps_measured"] >= 2
    assert tab[ATTACKER_IDS["S4-TT"]]["vector_core"] == "batched"
