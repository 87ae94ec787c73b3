"""Bypass gates: nu_t sim-consistency / jump detector, grasp radius (SPEC §4)."""
from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ppc_opt.gates import REASON_GRASP, REASON_JUMP, REASON_TELEPORT, grasp_gate, nu_gate

JUMP = 0.05  # PPCConfig.jump_threshold_m (m/step)


def test_teleport_bypasses():
    # set_pose teleport: 0.1 m in one step, the simulator reports exactly zero velocity
    assert nu_gate((0.1, 0.0, 0.0), (0.0, 0.0, 0.0), JUMP) == (True, REASON_TELEPORT)
    assert nu_gate((0.0, -0.06, 0.08), (0.0, 0.0, 0.0), JUMP) == (True, REASON_TELEPORT)


def test_tiny_displacement_with_zero_reported_velocity_is_also_inconsistent():
    # the gate is a consistency check, not a size check: any nonzero displacement
    assert nu_gate((1e-9, 0.0, 0.0), (0.0, 0.0, 0.0), JUMP) == (True, REASON_TELEPORT)


def test_moving_object_does_not_bypass():
    v = (0.004, 0.001, 0.0)                 # m/step
    obj_vel = (0.08, 0.02, 0.0)             # m/s, consistent
    assert nu_gate(v, obj_vel, JUMP) == (False, None)
    # one nonzero component is enough to be "not exactly zero"
    assert nu_gate((0.1, 0.0, 0.0), (0.0, 0.0, 1e-12), JUMP) == (False, None)


def test_static_object_does_not_fire():
    assert nu_gate((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), JUMP) == (False, None)
    assert nu_gate((0.0, 0.0, 0.0), None, JUMP) == (False, None)


def test_with_simulator_velocity_the_jump_bound_is_not_used():
    # a fast but consistent object (reported velocity nonzero) is not a teleport
    assert nu_gate((0.2, 0.0, 0.0), (4.0, 0.0, 0.0), JUMP) == (False, None)


@pytest.mark.parametrize("v, fires", [
    ((0.1, 0.0, 0.0), True),
    ((0.03, 0.03, 0.03), True),             # |v| = 0.052 m/step
    ((0.03, 0.03, 0.0), False),             # |v| = 0.042 m/step
    ((0.004, 0.0, 0.0), False),
    ((JUMP, 0.0, 0.0), False),              # the bound itself is not a jump
    ((math.nextafter(JUMP, 1.0), 0.0, 0.0), True),
])
def test_jump_detector_without_simulator_velocity(v, fires):
    assert nu_gate(v, None, JUMP) == ((True, REASON_JUMP) if fires else (False, None))


@pytest.mark.parametrize("d, fires", [
    (0.0, True),
    (0.01, True),
    (math.nextafter(0.03, 0.0), True),
    (0.03, False),                           # boundary: strict "<"
    (0.031, False),
    (0.5, False),
])
def test_grasp_radius_boundary(d, fires):
    tcp = (0.0, 0.0, 0.0)          # at the origin so that d is represented exactly
    obj = (0.0, d, 0.0)
    expected = (True, REASON_GRASP) if fires else (False, None)
    assert grasp_gate(tcp, obj, 0.03) == expected
    assert grasp_gate(obj, tcp, 0.03) == expected     # symmetric


def test_grasp_distance_is_euclidean_3d():
    # 0.02 m on each axis: |d| = 0.0346 m > 0.03 although every axis is inside
    assert grasp_gate((0.0, 0.0, 0.0), (0.02, 0.02, 0.02), 0.03) == (False, None)
    assert grasp_gate((0.0, 0.0, 0.0), (0.017, 0.017, 0.017), 0.03) == (True, REASON_GRASP)


@settings(max_examples=200, deadline=None)
@given(st.tuples(*[st.floats(-0.2, 0.2)] * 3), st.tuples(*[st.floats(-2.0, 2.0)] * 3))
def test_nonzero_reported_velocity_never_bypasses(v, obj_vel):
    if any(c != 0.0 for c in obj_vel):
        assert nu_gate(v, obj_vel, JUMP) == (False, None)
    else:
        assert nu_gate(v, obj_vel, JUMP)[0] == any(c != 0.0 for c in v)
