"""The scripted dynamics-blind chunk planner (the embedded default policy, SPEC §7)."""
from __future__ import annotations

import numpy as np
import pytest

from movebench.policies.base import Snapshot, check_chunk
from movebench.policies.scripted import GRIPPER_CLOSED, GRIPPER_OPEN, ScriptedChunkPolicy


def snap(tcp=(-0.09, 0.0, 0.15), obj=(0.0, 0.05, 0.0285), width=0.086, vel=(0.0, 0.0, 0.0),
         name="rubik's cube", tick=0):
    return Snapshot(tick=tick, tcp_pos_m=tcp, tcp_axis_angle_rad=(np.pi, 0.0, 0.0), gripper_width_m=width,
                    qpos_rad=np.zeros(6), obj_pos_m=obj, obj_quat_wxyz=(1.0, 0.0, 0.0, 0.0),
                    obj_vel_reported_mps=vel, instruction=f"Pick up the {name}.")


def test_chunk_is_valid_and_heads_for_the_hover_point():
    pol = ScriptedChunkPolicy()
    chunk = check_chunk(pol.predict_chunk(snap()), 16)
    assert np.all(chunk[:, 6] == GRIPPER_OPEN)
    step = np.linalg.norm(chunk[0, :2])
    assert step == pytest.approx(0.015)                     # approach speed cap, m/step
    direction = np.array([0.09, 0.05]) / np.linalg.norm([0.09, 0.05])
    np.testing.assert_allclose(chunk[0, :2] / step, direction, atol=1e-9)


def test_it_is_blind_to_the_object_velocity():
    pol = ScriptedChunkPolicy()
    a = pol.predict_chunk(snap())
    b = pol.predict_chunk(snap(vel=(0.08, -0.05, 0.0)))
    assert np.array_equal(a, b)


def test_aligned_above_the_object_it_descends_closes_and_lifts():
    pol = ScriptedChunkPolicy()
    obj = np.array([0.0, 0.05, 0.0285])
    tcp = obj + [0.0, 0.0, 0.04]
    chunk = pol.predict_chunk(snap(tcp=tuple(tcp), obj=tuple(obj)))
    z = tcp[2] + np.cumsum(chunk[:, 2])
    closed = np.flatnonzero(chunk[:, 6] == GRIPPER_CLOSED)
    assert closed.size and z[closed[0]] == pytest.approx(obj[2], abs=0.005)   # closes at grasp height
    assert z.min() >= obj[2] - 1e-9                                         # never below it
    assert chunk[-1, 2] > 0                                                 # lifting at the end


def test_holding_the_object_plans_a_lift():
    pol = ScriptedChunkPolicy()
    obj = (0.0, 0.05, 0.0285)
    chunk = pol.predict_chunk(snap(tcp=obj, obj=obj, width=0.057))
    assert np.all(chunk[:, 6] == GRIPPER_CLOSED) and np.all(chunk[:, 2] >= 0) and chunk[0, 2] > 0


def test_bad_instruction_is_refused():
    with pytest.raises(ValueError, match="instruction"):
        ScriptedChunkPolicy().predict_chunk(Snapshot(
            tick=0, tcp_pos_m=(0, 0, 0.1), tcp_axis_angle_rad=(0, 0, 0), gripper_width_m=0.08,
            qpos_rad=np.zeros(6), obj_pos_m=(0, 0, 0.02), obj_quat_wxyz=(1, 0, 0, 0),
            obj_vel_reported_mps=(0, 0, 0), instruction="grab it"))
