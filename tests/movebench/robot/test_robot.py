"""The MoveBench xArm6 in ManiSkill/SAPIEN: URDF, Pinocchio agreement, controller units."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from movebench.robot import (
    ARM_JOINTS,
    FINGER_JOINTS,
    GRIPPER_MAX_WIDTH_M,
    REST_QPOS,
    XARM6_UID,
    XArm6,
)
from movebench.robot.kinematics import BASE_POSITION_M, XArm6Kinematics

pytestmark = pytest.mark.sim

STEP_M = 0.005
N_STEPS = 10
# Measured steady lag of the realised TCP behind the target at kp 1e5 / kd 2e3:
# 0.09-0.10 control steps (benchmarks/controller_lag.py). Allow twice that.
MAX_LAG_STEPS = 0.2
MAX_OFF_AXIS_M = 0.5e-3  # measured <= 0.11 mm on a 50 mm move


@pytest.fixture(scope="module")
def ee_env(robot_env_factory):
    return robot_env_factory("pd_ee_target_delta_pose")


def tcp_rotation(agent) -> Rotation:
    w, x, y, z = agent.tcp_pose.q[0].numpy()
    return Rotation.from_quat([x, y, z, w])


def action(**kw) -> np.ndarray:
    """A 7-D EE action: keys dx dy dz rx ry rz g (default g = +1, open)."""
    a = np.zeros(7, np.float32)
    names = ["dx", "dy", "dz", "rx", "ry", "rz", "g"]
    a[6] = 1.0
    for k, v in kw.items():
        a[names.index(k)] = v
    return a


def test_agent_is_registered_with_spec_joints(ee_env):
    agent = ee_env.unwrapped.agent
    assert isinstance(agent, XArm6) and agent.uid == XARM6_UID
    names = [j.name for j in agent.robot.get_active_joints()]
    assert names == list(ARM_JOINTS + FINGER_JOINTS)
    limits = agent.robot.get_qlimits()[0].numpy()
    np.testing.assert_allclose(
        limits[:6],
        [(-6.283, 6.283), (-2.059, 2.0944), (-3.8, 0.19198), (-6.283, 6.283),
         (-1.69297, 3.14159), (-6.283, 6.283)],
        atol=1e-6,
    )
    np.testing.assert_allclose(limits[6:], [(0.0, 0.043)] * 2, atol=1e-7)
    masses = [agent.robot.links_map[n].get_mass()[0].item() for n in
              ["link_base", "link1", "link2", "link3", "link4", "link5", "link6"]]
    np.testing.assert_allclose(masses, [2.7, 2.16, 1.71, 1.384, 1.115, 1.275, 0.11], rtol=1e-6)


def test_reset_goes_to_rest_keyframe_at_base_pose(ee_env):
    ee_env.reset(seed=0)
    agent = ee_env.unwrapped.agent
    np.testing.assert_allclose(agent.robot.get_qpos()[0].numpy(), REST_QPOS, atol=1e-6)
    np.testing.assert_allclose(agent.robot.pose.p[0].numpy(), BASE_POSITION_M, atol=1e-7)
    assert agent.gripper_width.item() == pytest.approx(GRIPPER_MAX_WIDTH_M, abs=1e-6)


def test_pinocchio_tcp_pose_equals_sapien(ee_env):
    ee_env.reset(seed=0)
    agent = ee_env.unwrapped.agent
    kin = XArm6Kinematics()
    rng = np.random.default_rng(0)
    lo, hi = kin.q_lower, kin.q_upper
    pos_err, rot_err = [], []
    for _ in range(60):
        q = np.r_[rng.uniform(lo, hi), rng.uniform(0, 0.043, 2)]
        agent.robot.set_qpos(torch.as_tensor(q, dtype=torch.float32)[None])
        p_sim = agent.tcp_pose.p[0].numpy().astype(np.float64)
        p_pin, R_pin = kin.fk_tcp(agent.arm_qpos[0].numpy().astype(np.float64))
        pos_err.append(np.linalg.norm(p_sim - p_pin))
        rot_err.append((tcp_rotation(agent) * Rotation.from_matrix(R_pin).inv()).magnitude())
    assert max(pos_err) < 1e-3  # SPEC §6 requirement
    assert np.rad2deg(max(rot_err)) < 0.1
    # Same URDF, same maths: only SAPIEN's float32 poses differ (measured 6.9e-7 m,
    # 7.4e-5 deg over 500 states), so a wrong origin or axis shows up far above this.
    assert max(pos_err) < 1e-5
    assert np.rad2deg(max(rot_err)) < 1e-3


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_translation_units_and_signs(ee_env, axis, sign):
    ee_env.reset(seed=0)
    agent = ee_env.unwrapped.agent
    p0 = agent.tcp_pos[0].numpy().copy()
    R0 = tcp_rotation(agent)
    a = action(**{["dx", "dy", "dz"][axis]: sign * STEP_M})
    for _ in range(N_STEPS):
        ee_env.step(a)
        assert not agent.ik_failed.item()
    d = agent.tcp_pos[0].numpy() - p0
    along = sign * d[axis]
    commanded = N_STEPS * STEP_M
    assert commanded - MAX_LAG_STEPS * STEP_M <= along <= commanded + 1e-4
    assert np.abs(np.delete(d, axis)).max() <= MAX_OFF_AXIS_M
    assert (tcp_rotation(agent) * R0.inv()).magnitude() < np.deg2rad(0.1)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_rotation_is_a_world_frame_rotation_vector(ee_env, axis):
    """+0.05 rad/step about world axis i for 10 steps turns the TCP ~+0.5 rad about i."""
    ee_env.reset(seed=0)
    agent = ee_env.unwrapped.agent
    p0 = agent.tcp_pos[0].numpy().copy()
    R0 = tcp_rotation(agent)
    step_rad = 0.05
    for _ in range(N_STEPS):
        ee_env.step(action(**{["rx", "ry", "rz"][axis]: step_rad}))
    rotvec = (tcp_rotation(agent) * R0.inv()).as_rotvec()  # world frame
    commanded = N_STEPS * step_rad
    assert commanded - MAX_LAG_STEPS * step_rad <= rotvec[axis] <= commanded + 1e-3
    assert np.abs(np.delete(rotvec, axis)).max() < 1e-2
    # The rotation is about the TCP: it stays in place.
    assert np.linalg.norm(agent.tcp_pos[0].numpy() - p0) < 1e-3


def test_rotation_vector_is_not_read_as_euler(ee_env):
    """A combined 0.3 rad step about (x, z) matches Exp(r), which XYZ Euler does not."""
    ee_env.reset(seed=0)
    agent = ee_env.unwrapped.agent
    R0 = tcp_rotation(agent)
    r = np.array([0.1, 0.0, 0.1])
    for _ in range(3):
        ee_env.step(action(rx=r[0], rz=r[2]))
    for _ in range(5):
        ee_env.step(action())
    got = tcp_rotation(agent) * R0.inv()
    want = Rotation.from_rotvec(3 * r)
    euler = Rotation.from_matrix(Rotation.from_euler("XYZ", r).as_matrix()) ** 3
    assert (got * want.inv()).magnitude() < np.deg2rad(0.3)
    assert (want * euler.inv()).magnitude() > np.deg2rad(0.5)  # the test can tell them apart


def test_translation_is_clipped_to_one_metre_per_second(ee_env):
    ee_env.reset(seed=0)
    agent = ee_env.unwrapped.agent
    p0 = agent.tcp_pos[0].numpy().copy()
    for _ in range(2):
        ee_env.step(action(dy=0.2))  # 4 m/s requested
    for _ in range(5):
        ee_env.step(action())
    assert agent.tcp_pos[0, 1].item() - p0[1] == pytest.approx(2 * 0.05, abs=2e-4)


def test_unreachable_target_is_dropped_not_accumulated(ee_env):
    ee_env.reset(seed=0)
    agent = ee_env.unwrapped.agent
    failed = []
    for _ in range(60):  # 0.6 m outwards: well beyond the reach
        ee_env.step(action(dx=0.01))
        failed.append(agent.ik_failed.item())
    assert any(failed) and not failed[0]
    x_stop = agent.tcp_pos[0, 0].item()
    for _ in range(5):
        ee_env.step(action(dx=-0.01))
    # It comes back at once: no wound-up target beyond the reach to unwind first.
    assert x_stop - agent.tcp_pos[0, 0].item() == pytest.approx(0.05, abs=MAX_LAG_STEPS * 0.01 + 1e-3)


def test_pinocchio_reachability_predicts_where_the_controller_stops(ee_env):
    """check_reachable's first failing waypoint is the step where the EE controller's IK fails."""
    ee_env.reset(seed=0)
    agent = ee_env.unwrapped.agent
    kin = XArm6Kinematics()
    p0 = agent.tcp_pos[0].numpy().astype(np.float64)
    step = np.array([0.01, 0.0, 0.0])
    predicted = kin.check_reachable(REST_QPOS[:6], p0 + np.arange(1, 41)[:, None] * step)
    assert not predicted.ok
    failed_at = None
    for k in range(40):
        ee_env.step(action(dx=step[0]))
        if agent.ik_failed.item():
            failed_at = k
            break
    assert failed_at == predicted.first_failure


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_non_finite_action_raises(ee_env, bad):
    ee_env.reset(seed=0)
    with pytest.raises(ValueError, match="NaN|finite"):
        ee_env.step(action(dx=bad))


@pytest.mark.parametrize("g, width_m", [(1.0, 0.086), (0.0, 0.043), (0.5, 0.0645), (-1.0, 0.0)])
def test_gripper_command_sets_the_opening_width(ee_env, g, width_m):
    ee_env.reset(seed=0)
    agent = ee_env.unwrapped.agent
    for _ in range(20):
        ee_env.step(action(g=g))
    assert agent.gripper_width.item() == pytest.approx(width_m, abs=5e-4)
    q = agent.robot.get_qpos()[0].numpy()
    assert q[6] == pytest.approx(q[7], abs=1e-4)  # both fingers move together


def test_is_grasping_a_box_between_the_pads(robot_env_factory):
    env = robot_env_factory("pd_ee_target_delta_pose", box_half_size_m=[0.02, 0.02, 0.02])
    env.reset(seed=0)
    agent, box = env.unwrapped.agent, env.unwrapped.box
    assert not agent.is_grasping(box).item()
    for _ in range(15):
        env.step(action(g=-1.0))
    assert agent.gripper_width.item() == pytest.approx(0.040, abs=1e-3)  # the box's width
    assert agent.is_grasping(box).item()
    for _ in range(15):
        env.step(action(g=1.0))
    assert not agent.is_grasping(box).item()


def test_joint_position_controllers(robot_env_factory):
    env = robot_env_factory("pd_joint_pos")
    env.reset(seed=0)
    agent = env.unwrapped.agent
    target = REST_QPOS[:6] + [0.2, -0.1, 0.1, 0.3, -0.2, 0.4]
    for _ in range(20):
        env.step(np.r_[target, 1.0].astype(np.float32))
    np.testing.assert_allclose(agent.arm_qpos[0].numpy(), target, atol=1e-3)

    dq = np.array([0.05, 0.0, 0.0, 0.0, 0.0, -0.05], np.float32)
    # Target deltas integrate exactly: 5 steps of dq end at rest + 5 dq.
    env = robot_env_factory("pd_joint_target_delta_pos")
    env.reset(seed=0)
    agent = env.unwrapped.agent
    for _ in range(5):
        env.step(np.r_[dq, 1.0].astype(np.float32))
    for _ in range(10):
        env.step(np.r_[np.zeros(6), 1.0].astype(np.float32))
    np.testing.assert_allclose(agent.arm_qpos[0].numpy(), REST_QPOS[:6] + 5 * dq, atol=1e-3)

    # ManiSkill's pd_joint_delta_pos: each step's target is the measured qpos + dq.
    env = robot_env_factory("pd_joint_delta_pos")
    env.reset(seed=0)
    agent = env.unwrapped.agent
    arm = agent.controller.controllers["arm"]
    for _ in range(5):
        q_before = agent.arm_qpos[0].numpy().copy()
        env.step(np.r_[dq, 1.0].astype(np.float32))
        np.testing.assert_allclose(arm._target_qpos[0].numpy(), q_before + dq, atol=1e-6)


def test_cpu_rendering_shows_the_robot(robot_env_factory):
    """The Vulkan (lavapipe) CPU renderer draws the arm: two poses give two images."""
    env = robot_env_factory("pd_joint_pos", obs_mode="rgb", camera_size_px=64)
    obs, _ = env.reset(seed=0)
    img0 = obs["sensor_data"]["overview"]["rgb"][0].numpy().astype(float)
    assert img0.shape == (64, 64, 3)
    assert img0.std() > 5.0  # not a blank frame
    target = np.r_[REST_QPOS[:6] + [0.8, 0, 0, 0, 0, 0], 1.0].astype(np.float32)
    for _ in range(10):
        obs, *_ = env.step(target)
    img1 = obs["sensor_data"]["overview"]["rgb"][0].numpy().astype(float)
    assert np.abs(img1 - img0).mean() > 1.0
