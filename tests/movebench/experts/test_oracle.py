"""The full-state oracle solves every environment (a few seeds each; the 100-seed table
is scripts/oracle_success.py)."""

from __future__ import annotations

import gymnasium as gym
import pytest

from movebench.envs import ENV_IDS
from movebench.experts.oracle import Oracle, run_episode

pytestmark = pytest.mark.sim

SEEDS = (0, 1, 2)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_oracle_succeeds(env_id):
    env = gym.make(env_id, obs_mode="state_dict", render_backend="cpu")
    try:
        oracle = Oracle(env)
        results = [run_episode(env, seed, oracle) for seed in SEEDS]
    finally:
        env.close()
    assert all(r.success for r in results), results
    assert all(r.steps < 200 for r in results)


def test_oracle_grasps_every_object_on_the_hardest_motion():
    from movebench.envs.objects import OBJECT_NAMES

    env = gym.make("MoveBench-AccelHard-v1", obs_mode="state_dict", render_backend="cpu")
    try:
        oracle = Oracle(env)
        results = {n: run_episode(env, 4, oracle, options={"object_name": n}) for n in OBJECT_NAMES}
    finally:
        env.close()
    assert {n: r.success for n, r in results.items()} == {n: True for n in OBJECT_NAMES}


def test_oracle_rejects_other_controllers():
    env = gym.make("MoveBench-Static-v1", control_mode="pd_joint_pos", render_backend="cpu")
    try:
        with pytest.raises(ValueError, match="control_mode"):
            Oracle(env)
    finally:
        env.close()
