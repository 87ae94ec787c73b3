"""The scripted, dynamics-blind chunk planner: MoveBench's embedded default policy (SPEC §7).

At every query it plans the whole chunk from the snapshot **as if the object were
static where it is now**: fly to a hover point above it while turning the jaw onto its
narrow side, descend, close, lift. Between queries nothing is re-planned, so a moving
target drifts away from the plan — exactly the blind spot PPC addresses. It reads the
object's identity from the instruction (as a language-conditioned policy would) to know
its size; it never reads the object's velocity.

The planner is memoryless: the phase is inferred from the snapshot geometry at each
query (holding, closing on it, low and aligned, or far), then rolled forward through a
kinematic model of the TCP (every commanded delta realised exactly) for ``chunk_size``
rows. Speeds match a VLA fine-tuned on the oracle's demonstrations (approach 15 mm per
step, descent 8 mm per step; SPEC §9).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from movebench.envs.objects import ObjectSpec, object_by_name
from movebench.experts.grasp import clip_norm, grasp_heights, jaw_yaw_error
from movebench.policies.base import ACTION_DIM, Snapshot
from movebench.robot.action import GRIPPER_CLOSED, GRIPPER_OPEN


@dataclass(frozen=True)
class ScriptedConfig:
    """Gains and limits of the scripted planner (m, m/step, rad, steps)."""

    chunk_size: int = 16
    approach_step_m: float = 0.015
    descend_step_m: float = 0.008
    descend_min_step_m: float = 0.0015
    lift_step_m: float = 0.012
    hover_clearance_m: float = 0.05
    fingertip_below_tcp_m: float = 0.010
    table_clearance_m: float = 0.004
    align_tol_m: float = 0.008
    """xy error below which the plan descends."""
    escape_tol_m: float = 0.03
    """xy error above which a low TCP rises back to hover height."""
    yaw_gain: float = 0.8
    yaw_step_max_rad: float = 0.15
    yaw_tol_rad: float = math.radians(6.0)
    close_steps: int = 6
    """Rows of closing (zero translation) before the plan starts lifting."""
    hold_xy_tol_m: float = 0.02
    hold_z_tol_m: float = 0.025
    lift_height_m: float = 0.10


def _rotation_from_axis_angle(r: np.ndarray) -> np.ndarray:
    theta = float(np.linalg.norm(r))
    if theta < 1e-12:
        return np.eye(3)
    k = r / theta
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(theta) * K + (1.0 - math.cos(theta)) * (K @ K)


def _object_from_instruction(instruction: str) -> ObjectSpec:
    prefix, suffix = "Pick up the ", "."
    if not (instruction.startswith(prefix) and instruction.endswith(suffix)):
        raise ValueError(f"Snapshot.instruction: expected 'Pick up the {{name}}.', got {instruction!r}")
    return object_by_name(instruction[len(prefix):-len(suffix)])


class ScriptedChunkPolicy:
    """Dynamics-blind pick planner implementing the :class:`~movebench.policies.base.ChunkPolicy` protocol.

    Parameters
    ----------
    config : ScriptedConfig, optional
    """

    name = "scripted"

    def __init__(self, config: ScriptedConfig | None = None) -> None:
        self.config = config or ScriptedConfig()
        if self.config.chunk_size < 1:
            raise ValueError(f"config.chunk_size: expected an int >= 1 (rows), got {self.config.chunk_size}")
        self.chunk_size = self.config.chunk_size

    def reset(self, seed: int | None = None) -> None:
        """Nothing to reset: the planner is deterministic and memoryless."""

    def predict_chunk(self, obs: Snapshot) -> np.ndarray:
        """Plan ``(chunk_size, 7)`` rows from ``obs`` with the object assumed static.

        Row layout: xyz TCP translation (m/step, world), axis-angle rotation (rad/step,
        world; only a yaw about z is used), gripper command (+1 open .. -1 closed).
        """
        c = self.config
        spec = _object_from_instruction(obs.instruction)
        p_obj = obs.obj_pos_m
        z_grasp, z_hover = grasp_heights(spec, float(p_obj[2]), fingertip_below_tcp_m=c.fingertip_below_tcp_m,
                                         table_clearance_m=c.table_clearance_m,
                                         hover_clearance_m=c.hover_clearance_m)
        yaw_err = jaw_yaw_error(spec, obs.obj_quat_wxyz, _rotation_from_axis_angle(obs.tcp_axis_angle_rad))

        p = obs.tcp_pos_m.copy()
        xy_err0 = float(np.linalg.norm(p_obj[:2] - p[:2]))
        between_fingers = xy_err0 < c.hold_xy_tol_m and abs(p[2] - z_grasp) < c.hold_z_tol_m
        narrowed = obs.gripper_width_m < spec.grasp_width_m + 0.004
        if between_fingers and narrowed:
            phase, closed_for = "lift", c.close_steps
        elif between_fingers and obs.gripper_width_m < 0.080:
            phase, closed_for = "close", c.close_steps // 2  # already closing on it
        else:
            phase, closed_for = "approach", 0
        z_top = z_grasp + c.lift_height_m

        chunk = np.zeros((self.chunk_size, ACTION_DIM))
        for k in range(self.chunk_size):
            row = chunk[k]
            xy_err = float(np.linalg.norm(p_obj[:2] - p[:2]))
            rz = 0.0
            if phase == "approach" and xy_err < c.align_tol_m and abs(yaw_err) < c.yaw_tol_rad \
                    and p[2] < z_hover + 0.02:
                phase = "descend"
            if phase == "descend" and xy_err > c.escape_tol_m:
                phase = "approach"
            if phase == "descend" and p[2] - z_grasp < 0.004 and xy_err < c.align_tol_m:
                phase = "close"
            if phase == "close" and closed_for >= c.close_steps:
                phase = "lift"

            if phase == "approach":
                target = np.array([p_obj[0], p_obj[1], z_hover])
                step = target - p
                step[:2] = clip_norm(step[:2], c.approach_step_m)
                step[2] = float(np.clip(step[2], -c.approach_step_m, c.approach_step_m))
                rz = float(np.clip(c.yaw_gain * yaw_err, -c.yaw_step_max_rad, c.yaw_step_max_rad))
                gripper = GRIPPER_OPEN
            elif phase == "descend":
                # Proportional near the bottom (half the remaining height per step): a
                # chunk that starts late (inference latency) then overshoots by at most
                # a few millimetres instead of a full step into the table.
                dz = min(c.descend_step_m, max(0.5 * (p[2] - z_grasp), c.descend_min_step_m))
                target = np.array([p_obj[0], p_obj[1], max(z_grasp, p[2] - dz)])
                step = target - p
                step[:2] = clip_norm(step[:2], c.approach_step_m)
                rz = float(np.clip(c.yaw_gain * yaw_err, -c.yaw_step_max_rad, c.yaw_step_max_rad))
                gripper = GRIPPER_OPEN
            elif phase == "close":
                step = np.zeros(3)
                gripper = GRIPPER_CLOSED
                closed_for += 1
            else:  # lift
                step = np.array([0.0, 0.0, min(c.lift_step_m, max(z_top - p[2], 0.0))])
                gripper = GRIPPER_CLOSED
            row[:3] = step
            row[5] = rz
            row[6] = gripper
            p = p + step
            yaw_err -= rz
        return chunk
