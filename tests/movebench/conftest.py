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


@pytest.fixture(scope="module")
def make_env():
    """``make(env_id, **kwargs)``: one cached MoveBench env per (id, kwargs), closed at module end."""
    import movebench.envs.pick_moving  # noqa: F401  (registers the ids)

    cache = {}

    def make(env_id, **kwargs):
        kwargs.setdefault("obs_mode", "state_dict")
        kwargs.setdefault("render_backend", "cpu")
        key = (env_id, tuple(sorted(kwargs.items())))
        if key not in cache:
            cache[key] = gym.make(env_id, **kwargs)
        return cache[key]

    yield make
    for env in cache.values():
        env.close()


@pytest.fixture(scope="session")
def make_demo_dir(tmp_path_factory):
    """``make(env_ids, count=2)``: a folder of real oracle demonstrations
    (:func:`movebench.experts.demonstrations.generate_many`, one episode per shard), made once per
    (env_ids, count) in the session."""
    from movebench.experts.demonstrations import generate_many

    cache = {}

    def make(env_ids, count: int = 2):
        key = (tuple(env_ids), count)
        if key not in cache:
            out = tmp_path_factory.mktemp("demos")
            summaries = generate_many(list(env_ids), count, out, shard_size=1, progress=False)
            assert [s.episodes for s in summaries] == [count] * len(env_ids)
            cache[key] = out
        return cache[key]

    return make
