"""The ten MoveBench environments: registration, observations, seeding, state round trip."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import sapien
import torch

import movebench
from movebench.envs import (
    CONTROL_FREQ_HZ,
    DT_S,
    ENV_IDS,
    LIFT_SUCCESS_M,
    MAX_EPISODE_STEPS,
    TABLE_REGION,
    register_envs,
)
from movebench.envs.objects import OBJECTS, instruction
from movebench.robot import GRIPPER_MAX_WIDTH_M, XARM6_UID

pytestmark = pytest.mark.sim

EXPECTED_IDS = [
    f"MoveBench-{s}-v1"
    for s in ("Static", "MovingEasy", "MovingMedium", "MovingHard", "AccelEasy", "AccelMedium",
              "AccelHard", "RandomWalk", "StopAndGo", "Teleport")
]




def _actions(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    a = rng.uniform(-1, 1, (n, 7)).astype(np.float32)
    a[:, :3] *= 0.01  # m per step
    a[:, 3:6] *= 0.03  # rad per step
    return a


def _flat(obs) -> np.ndarray:
    parts = []
    for group in ("agent", "extra"):
        for k in sorted(obs[group]):
            parts.append(obs[group][k].float().reshape(-1).numpy())
    return np.concatenate(parts)


def test_all_ten_ids_are_registered_by_register_envs():
    assert list(register_envs()) == list(movebench.ENV_IDS) == EXPECTED_IDS == list(ENV_IDS)
    for env_id in EXPECTED_IDS:
        assert env_id in gym.registry
        assert gym.registry[env_id].max_episode_steps == MAX_EPISODE_STEPS == 200


@pytest.mark.parametrize("env_id", EXPECTED_IDS)
def test_observation_fields_and_shapes(make_env, env_id):
    env = make_env(env_id)
    obs, info = env.reset(seed=3)
    u = env.unwrapped
    assert u.robot_uids == XARM6_UID and u.control_mode == "pd_ee_target_delta_pose"
    assert u.control_freq == CONTROL_FREQ_HZ and 1.0 / u.control_freq == DT_S  # the one DT_S
    assert env.action_space.shape == (7,)
    extra, agent = obs["extra"], obs["agent"]
    assert {k: tuple(v.shape) for k, v in extra.items()} == {
        "proprio": (1, 7), "tcp_pose": (1, 7), "obj_pose": (1, 7),
        "obj_linear_velocity": (1, 3), "is_grasped": (1,),
    }
    assert agent["qpos"].shape == (1, 8) and agent["qvel"].shape == (1, 8)
    proprio = extra["proprio"][0].numpy()
    tcp = u.agent.tcp_pose
    np.testing.assert_allclose(proprio[:3], tcp.p[0].numpy(), atol=1e-7)
    # rotation vector from the tool-down reference: small at rest (joint noise 0.02 rad)
    assert np.linalg.norm(proprio[3:6]) < 0.1
    assert 0.0 <= proprio[6] <= GRIPPER_MAX_WIDTH_M + 1e-4 and proprio[6] > 0.08  # opens at rest
    p_obj = extra["obj_pose"][0, :3].numpy()
    assert TABLE_REGION.contains(p_obj[:2])
    assert p_obj[2] == pytest.approx(u.object_spec.rest_height_m, abs=1e-6)
    assert info["instruction"] == u.instruction == instruction(u.object_spec)
    assert info["instruction"].startswith("Pick up the ") and info["object_name"] == u.object_spec.name
    # flat "state" mode carries the same numbers
    flat = make_env(env_id, obs_mode="state")
    s, _ = flat.reset(seed=3)
    assert s.shape == (1, _flat(obs).size)


@pytest.mark.parametrize("env_id", EXPECTED_IDS)
def test_step_and_seeded_reset_are_reproducible(make_env, env_id):
    env = make_env(env_id)
    runs = []
    for _ in range(2):
        obs, info = env.reset(seed=7)
        traj = [_flat(obs)]
        for a in _actions(15):
            obs, reward, terminated, truncated, info = env.step(a)
            traj.append(_flat(obs))
        runs.append((np.array(traj), env.unwrapped.object_spec.name))
        assert reward.shape == (1,) and terminated.dtype == torch.bool
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert runs[0][1] == runs[1][1]
    obs, _ = env.reset(seed=8)
    assert not np.array_equal(_flat(obs), runs[0][0][0])


@pytest.mark.parametrize("env_id", EXPECTED_IDS)
def test_state_round_trip_restores_motion(make_env, env_id):
    """Save mid-episode, run on, jump to another episode, restore: identical future."""
    env = make_env(env_id)
    u = env.unwrapped
    acts = _actions(30, seed=1)
    env.reset(seed=11)
    for a in acts[:12]:
        env.step(a)
    state = u.get_state_dict()
    assert state["task"].shape == (1, 5)
    def run_on():
        obs = [env.step(a)[0] for a in acts[12:]]
        return np.array([_flat(o) for o in obs]), np.array([o["extra"]["obj_pose"][0].numpy() for o in obs])

    future, future_obj = run_on()
    env.reset(seed=12)  # different object, motion and tick
    for a in acts[:3]:
        env.step(a)
    u.set_state_dict(state)
    replay, replay_obj = run_on()
    # The driven object follows its track exactly; the arm's physics agrees to float32
    # round-off (PhysX solver warm starts are not part of any ManiSkill state).
    np.testing.assert_array_equal(replay_obj, future_obj)
    np.testing.assert_allclose(replay, future, rtol=0, atol=1e-5)


def test_every_object_builds_with_its_mass(make_env):
    env = make_env(EXPECTED_IDS[0])
    env.reset(seed=0)
    for actor, spec in zip(env.unwrapped.objects, OBJECTS):
        assert actor._bodies[0].mass == pytest.approx(spec.mass_kg, rel=1e-4)


@pytest.mark.parametrize("name", [o.name for o in OBJECTS])
def test_object_override_and_parking(make_env, name):
    env = make_env("MoveBench-Static-v1")
    env.reset(seed=5, options={"object_name": name})
    u = env.unwrapped
    assert u.object_spec.name == name
    on_table = [a for a in u.objects if TABLE_REGION.contains(a.pose.p[0, :2].numpy())]
    assert on_table == [u.obj]
    with pytest.raises(ValueError, match="object_name"):
        env.reset(seed=5, options={"object_name": "banana"})


def test_success_needs_grasp_and_lift(make_env):
    """Lifting the object without a grasp is not a success; lift threshold is 30 mm."""
    env = make_env("MoveBench-Static-v1")
    env.reset(seed=0)
    u = env.unwrapped
    info = u.get_info()
    assert not bool(info["success"][0]) and not bool(info["is_grasped"][0])
    # raise the free object 5 cm by hand (kinematic): lifted but not grasped
    p = u.obj.pose.p[0].numpy().copy()
    p[2] += 0.05
    u.obj.set_pose(sapien.Pose(p=p, q=u.obj.pose.q[0].numpy()))
    info = u.get_info()
    assert float(info["lift_m"][0]) > LIFT_SUCCESS_M and not bool(info["success"][0])


def test_proprio_rotation_follows_world_yaw_commands(make_env):
    """Commanding rz = +0.05 rad/step for 6 steps turns the proprio rotation vector by +0.3 about z."""
    env = make_env("MoveBench-Static-v1")
    obs, _ = env.reset(seed=0)
    before = obs["extra"]["proprio"][0, 3:6].numpy()
    turn = np.array([0, 0, 0, 0, 0, 0.05, 1], dtype=np.float32)
    for _ in range(6):
        obs, *_ = env.step(turn)
    for _ in range(4):  # let the controller settle on its target
        obs, *_ = env.step(np.array([0, 0, 0, 0, 0, 0, 1], dtype=np.float32))
    after = obs["extra"]["proprio"][0, 3:6].numpy()
    assert after[2] - before[2] == pytest.approx(0.3, abs=0.02)
    assert np.abs((after - before)[:2]).max() < 0.02


def test_reflections_are_counted_in_info(make_env):
    env = make_env("MoveBench-AccelHard-v1")
    env.reset(seed=0)
    hold = np.array([0, 0, 0, 0, 0, 0, 1], dtype=np.float32)
    for _ in range(120):
        _, _, _, _, info = env.step(hold)
    tr = env.unwrapped.track
    assert int(info["reflections"][0]) == tr.reflections[120 * tr.substeps] >= 1


@pytest.mark.parametrize("reward_mode", ["sparse", "dense", "normalized_dense"])
def test_reward_modes(make_env, reward_mode):
    env = make_env("MoveBench-MovingEasy-v1", reward_mode=reward_mode)
    env.reset(seed=0)
    _, reward, *_ = env.step(np.zeros(7, dtype=np.float32))
    r = float(reward[0])
    if reward_mode == "sparse":
        assert r == 0.0
    else:
        assert 0.0 < r < (5.0 if reward_mode == "dense" else 1.0)


def test_rgb_cameras_with_configurable_size(make_env):
    env = make_env("MoveBench-MovingMedium-v1", obs_mode="rgb", camera_size_px=64)
    obs, _ = env.reset(seed=0)
    cams = obs["sensor_data"]
    assert set(cams) == {"overhead_camera", "wrist_camera"}
    for cam in cams.values():
        rgb = cam["rgb"]
        assert rgb.shape == (1, 64, 64, 3) and rgb.dtype == torch.uint8
        assert rgb.float().std() > 5  # a scene, not a blank frame
    assert obs["extra"]["proprio"].shape == (1, 7)


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="regime"):
        movebench.MoveBenchPickEnv(regime="Sideways", render_backend="cpu")
    with pytest.raises(ValueError, match="camera_size_px"):
        movebench.MoveBenchPickEnv(camera_size_px=4, render_backend="cpu")
