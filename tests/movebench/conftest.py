"""Shared simulator fixtures for tests/movebench (keep small)."""

from __future__ import annotations

import gymnasium as gym
import pytest


@pytest.fixture(scope="session")
def robot_env_factory():
    """``make(control_mode=..., **kwargs)``: a fresh robot-only env (movebench.robot.testbed).

    Envs are closed at the end of the session. CPU rendering (lavapipe) is the default.
    """
    from movebench.robot.testbed import register_robot_testbed

    env_id = register_robot_testbed()
    made = []

    def make(control_mode: str = "pd_ee_target_delta_pose", **kwargs):
        kwargs.setdefault("obs_mode", "state")
        kwargs.setdefault("render_backend", "cpu")
        env = gym.make(env_id, control_mode=control_mode, **kwargs)
        made.append(env)
        return env

    yield make
    for env in made:
        env.close()
