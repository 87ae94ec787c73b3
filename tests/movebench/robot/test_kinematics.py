"""movebench.robot.kinematics: Pinocchio model of the MoveBench xArm6 (no simulator needed)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from movebench.robot.kinematics import (
    BASE_POSITION_M,
    JOINT_VEL_MAX_RADPS,
    XArm6Kinematics,
)

REST = np.array([0.0, 0.22, -1.23, 0.0, 1.01, 0.0])
# Joint table of SPEC §6: (lower, upper) rad.
SPEC_LIMITS = [(-6.283, 6.283), (-2.059, 2.0944), (-3.8, 0.19198), (-6.283, 6.283),
               (-1.69297, 3.14159), (-6.283, 6.283)]


@pytest.fixture(scope="module")
def kin() -> XArm6Kinematics:
    return XArm6Kinematics()


def random_arm_q(rng: np.random.Generator, n: int, spread_rad: float = 0.6) -> np.ndarray:
    """Joint states around the rest pose, clipped to the limits (a working region)."""
    lo, hi = np.array(SPEC_LIMITS).T
    return np.clip(REST + rng.uniform(-spread_rad, spread_rad, (n, 6)), lo, hi)


def test_model_has_spec_limits(kin):
    np.testing.assert_allclose(np.c_[kin.q_lower, kin.q_upper], SPEC_LIMITS)
    np.testing.assert_allclose(kin.qdot_max_radps, JOINT_VEL_MAX_RADPS)


def test_zero_pose_matches_ufactory(kin):
    # UFACTORY: at q = 0 the xArm6 flange is at (207, 0, 112) mm pointing down; the TCP is
    # 0.17 m further along the tool axis. atol 5 um: the published rpy 1.5708 is pi/2 + 3.7e-6.
    p, R = kin.fk_tcp(np.zeros(6))
    np.testing.assert_allclose(p - BASE_POSITION_M, [0.207, 0.0, 0.112 - 0.17], atol=5e-6)
    np.testing.assert_allclose(R[:, 2], [0.0, 0.0, -1.0], atol=1e-5)


def test_base_pose_moves_the_world_frame():
    q = REST + 0.1
    at_origin = XArm6Kinematics(base_position_m=(0, 0, 0))
    yaw = np.pi / 2
    turned = XArm6Kinematics(
        base_position_m=(0.1, -0.2, 0.3), base_quat_wxyz=(np.cos(yaw / 2), 0, 0, np.sin(yaw / 2))
    )
    p0, R0 = at_origin.fk_tcp(q)
    p1, R1 = turned.fk_tcp(q)
    Rz = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(p1, Rz @ p0 + [0.1, -0.2, 0.3], atol=1e-12)
    np.testing.assert_allclose(R1, Rz @ R0, atol=1e-12)
    np.testing.assert_allclose(turned.jacobian_pos(q), Rz @ at_origin.jacobian_pos(q), atol=1e-12)


def test_position_jacobian_matches_finite_differences(kin):
    rng = np.random.default_rng(0)
    h = 1e-6
    for q in random_arm_q(rng, 20, spread_rad=1.5):
        J = kin.jacobian_pos(q)
        J_fd = np.empty((3, 6))
        for i in range(6):
            e = np.zeros(6)
            e[i] = h
            J_fd[:, i] = (kin.fk_tcp(q + e)[0] - kin.fk_tcp(q - e)[0]) / (2 * h)
        np.testing.assert_allclose(J, J_fd, atol=1e-8)


def test_angular_jacobian_matches_finite_differences(kin):
    rng = np.random.default_rng(1)
    h = 1e-6
    for q in random_arm_q(rng, 10, spread_rad=1.5):
        Jw = kin.jacobian(q)[3:]
        Jw_fd = np.empty((3, 6))
        for i in range(6):
            e = np.zeros(6)
            e[i] = h
            Rp, Rm = kin.fk_tcp(q + e)[1], kin.fk_tcp(q - e)[1]
            Jw_fd[:, i] = pin.log3(Rp @ Rm.T) / (2 * h)  # world-frame angular velocity
        np.testing.assert_allclose(Jw, Jw_fd, atol=1e-8)


def test_ik_position_round_trip(kin):
    rng = np.random.default_rng(2)
    for q_true in random_arm_q(rng, 30):
        p, _ = kin.fk_tcp(q_true)
        q0 = q_true + rng.uniform(-0.2, 0.2, 6)
        res = kin.ik_position(p, q0)
        assert res.success, res
        assert res.error_m <= 1e-4
        np.testing.assert_allclose(kin.fk_tcp(res.q)[0], p, atol=1e-4)
        assert np.all(res.q >= kin.q_lower) and np.all(res.q <= kin.q_upper)


def test_ik_pose_round_trip(kin):
    rng = np.random.default_rng(3)
    for q_true in random_arm_q(rng, 30):
        p, R = kin.fk_tcp(q_true)
        res = kin.ik_pose(p, R, q_true + rng.uniform(-0.1, 0.1, 6))
        assert res.success, res
        p1, R1 = kin.fk_tcp(res.q)
        np.testing.assert_allclose(p1, p, atol=1e-4)
        assert np.linalg.norm(pin.log3(R1 @ R.T)) <= 1e-3


def test_ik_stays_within_joint_limits_for_unreachable_target(kin):
    far = np.array(BASE_POSITION_M) + [1.5, 0.0, 0.3]  # beyond the 0.92 m geometric reach
    res = kin.ik_position(far, REST)
    assert not res.success
    assert res.error_m > 0.5
    assert np.all(res.q >= kin.q_lower) and np.all(res.q <= kin.q_upper)


def test_check_reachable_accepts_a_path_the_arm_can_follow(kin):
    # A joint-space sweep keeping the tool pointing down is reachable by construction.
    qs = REST + np.linspace(0, 1, 12)[:, None] * np.array([0.4, 0.15, -0.2, 0.0, 0.35, 0.0])
    R0 = kin.fk_tcp(REST)[1]
    path = np.array([kin.fk_tcp(q)[0] for q in qs])
    res = kin.check_reachable(REST, path, hold_orientation=False)
    assert res.ok and res.first_failure is None
    assert res.max_error_m <= 1e-3
    for q, p in zip(res.q_path, path):
        np.testing.assert_allclose(kin.fk_tcp(q)[0], p, atol=1e-3)
    # Holding the rest orientation: a 10 cm straight line in front of the rest pose.
    p0 = kin.fk_tcp(REST)[0]
    line = p0 + np.linspace(0.01, 0.10, 10)[:, None] * [1.0, 0.3, -0.2]
    res = kin.check_reachable(REST, line)
    assert res.ok, res.errors_m
    for q in res.q_path:
        assert np.linalg.norm(pin.log3(kin.fk_tcp(q)[1] @ R0.T)) <= 1e-2


def test_check_reachable_fails_where_the_arm_ends(kin):
    shoulder = np.array(BASE_POSITION_M) + [0.0, 0.0, 0.267]
    p0 = kin.fk_tcp(REST)[0]
    line = p0 + np.arange(1, 80)[:, None] * [0.01, 0.0, 0.0]
    res = kin.check_reachable(REST, line)
    assert not res.ok
    k = res.first_failure
    # Upper arm 0.2895 + forearm 0.3512 + wrist-to-TCP 0.2776 m: nothing beyond 0.918 m.
    beyond = np.flatnonzero(np.linalg.norm(line - shoulder, axis=1) > 0.918)[0]
    assert 0 < k <= beyond
    assert np.all(res.errors_m[:k] <= 1e-3)
    assert res.errors_m[k] > 1e-3
    assert np.all(res.q_path >= kin.q_lower) and np.all(res.q_path <= kin.q_upper)


def test_check_joint_velocity_known_cases(kin):
    dt = 0.05
    J = kin.jacobian_pos(REST)
    # A joint motion in the row space of J is exactly what J^+ returns for its TCP motion.
    dq = J.T @ np.array([0.3, -0.2, 0.5])
    dq *= 0.9 * 3.14 * dt / np.abs(dq).max()  # peak joint speed 0.9 of the limit
    u = J @ dq
    res = kin.check_joint_velocity(REST, np.stack([u, 0.5 * u, np.zeros(3)]), dt)
    assert res.ok
    np.testing.assert_allclose(res.qdot_radps[0], dq / dt, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(res.ratios, [0.9, 0.45, 0.0], rtol=1e-9, atol=1e-12)
    assert res.max_ratio == pytest.approx(0.9)
    over = kin.check_joint_velocity(REST, np.stack([np.zeros(3), u / 0.9 * 1.5]), dt)
    assert not over.ok
    assert over.max_ratio == pytest.approx(1.5)
    np.testing.assert_allclose(over.ratios, [0.0, 1.5])
    # A custom, per-joint limit halves the headroom when it halves the limit.
    half = kin.check_joint_velocity(REST, u[None], dt, qdot_max_radps=JOINT_VEL_MAX_RADPS / 2)
    assert half.max_ratio == pytest.approx(1.8) and not half.ok


@settings(max_examples=40, deadline=None)
@given(
    u=st.lists(st.floats(-0.05, 0.05), min_size=3, max_size=3),
    scale=st.floats(-4.0, 4.0),
)
def test_joint_velocity_is_linear_in_the_displacement(kin, u, scale):
    u = np.array(u)
    base = kin.check_joint_velocity(REST, u[None], 0.05)
    scaled = kin.check_joint_velocity(REST, scale * u[None], 0.05)
    assert scaled.max_ratio == pytest.approx(abs(scale) * base.max_ratio, rel=1e-9, abs=1e-12)
    # J_pos J_pos^+ = I away from singularities: the joint speeds realise u exactly.
    J = kin.jacobian_pos(REST)
    np.testing.assert_allclose(J @ base.qdot_radps[0] * 0.05, u, atol=1e-12)


@pytest.mark.parametrize(
    "call, name",
    [
        (lambda k: k.fk_tcp(np.zeros(5)), "q"),
        (lambda k: k.fk_tcp([0, 0, 0, 0, 0, np.nan]), "q"),
        (lambda k: k.ik_position(np.zeros(2), REST), "p_target_m"),
        (lambda k: k.check_reachable(REST, np.zeros(3)), "waypoints_m"),
        (lambda k: k.check_joint_velocity(REST, np.zeros((4, 2)), 0.05), "dxyz_m"),
        (lambda k: k.check_joint_velocity(REST, np.zeros((4, 3)), 0.0), "dt_s"),
        (lambda k: XArm6Kinematics(base_position_m=(0, 0)), "base_position_m"),
        (lambda k: XArm6Kinematics(base_quat_wxyz=(1, 1, 0, 0)), "base_quat_wxyz"),
    ],
)
def test_bad_input_names_the_argument(kin, call, name):
    with pytest.raises(ValueError, match=name):
        call(kin)


def test_empty_chunk_is_trivially_fine(kin):
    assert kin.check_reachable(REST, np.zeros((0, 3))).ok
    res = kin.check_joint_velocity(REST, np.zeros((0, 3)), 0.05)
    assert res.ok and res.max_ratio == 0.0
