"""The MoveBench xArm6 agent for ManiSkill 3 (SPEC §6; units and signs in docs/robot.md).

Loads the packaged URDF (no downloads). Controllers, each ``arm`` + ``gripper``:

``pd_ee_target_delta_pose`` (default)
    ``[dx, dy, dz, rx, ry, rz, g]``: TCP translation in m per control step and TCP
    rotation vector (axis-angle) in rad per step, both expressed in the robot base
    frame (world-aligned for MoveBench's yaw-0 base), applied to the controller's
    target pose (not the measured one), so commands integrate without drift.
    Translation is clipped per component to 1 m/s * dt, rotation by norm to
    3.14 rad/s * dt (see :mod:`movebench.robot.controllers`).
``pd_joint_pos``
    ``[q1..q6, g]``: absolute joint targets in rad (not clipped).
``pd_joint_delta_pos``
    ``[dq1..dq6, g]``: joint deltas in rad per step added to the *measured* joint
    position (ManiSkill's semantics: the PD lag makes the realised motion smaller).
``pd_joint_target_delta_pos``
    ``[dq1..dq6, g]``: joint deltas in rad per step added to the previous *target*.

Gripper scalar ``g`` in [-1, 1] (all controllers): target opening width
``GRIPPER_MAX_WIDTH_M * (g + 1) / 2`` -- ``+1`` fully open (86 mm), ``-1`` closed
(target width 0, so the fingers squeeze whatever they hold), linear in between.
"""

from __future__ import annotations

from copy import deepcopy

import numpy as np
import sapien
import torch
from mani_skill.agents.base_agent import BaseAgent, Keyframe
from mani_skill.agents.controllers import (
    PDJointPosControllerConfig,
    PDJointPosMimicControllerConfig,
    deepcopy_dict,
)
from mani_skill.agents.registration import register_agent
from mani_skill.utils import common, sapien_utils
from mani_skill.utils.structs import Actor, Link, Pose

from movebench.robot.controllers import AxisAngleEEPoseControllerConfig
from movebench.robot.kinematics import ARM_JOINTS, JOINT_VEL_MAX_RADPS
from movebench.robot.kinematics import TCP_FRAME as TCP_LINK
from movebench.robot.paths import URDF_PATH

XARM6_UID = "movebench_xarm6"
FINGER_JOINTS = ("left_finger_joint", "right_finger_joint")
FINGER_MAX_M = 0.043
"""Travel of one finger (m): the pad's inner face is 0..43 mm from the tool axis."""
GRIPPER_MAX_WIDTH_M = 2 * FINGER_MAX_M
"""Full opening between the pads (m), 86 mm as the xArm gripper."""
TCP_SPEED_MAX_MPS = 1.0
"""xArm6 TCP speed limit (m/s), SPEC §6."""
REST_ARM_QPOS = np.array([0.0, 0.22, -1.23, 0.0, 1.01, 0.0])
REST_QPOS = np.concatenate([REST_ARM_QPOS, [FINGER_MAX_M, FINGER_MAX_M]])
"""Rest keyframe (rad, rad, ..., m, m): arm joints 1-6 then both fingers open."""
REST_ARM_QPOS.setflags(write=False)
REST_QPOS.setflags(write=False)


@register_agent()
class XArm6(BaseAgent):
    """UFACTORY xArm6 with a two-finger parallel gripper (primitive geometry).

    Joint order of ``robot.get_qpos()``: joint1..joint6, left finger, right finger
    (rad; fingers in m). Gains are class attributes so a study can subclass them
    (docs/robot.md has the lag table they were chosen from).
    """

    uid = XARM6_UID
    urdf_path = str(URDF_PATH)
    urdf_config = dict(
        _materials=dict(gripper=dict(static_friction=2.0, dynamic_friction=2.0, restitution=0.0)),
        link=dict(
            left_finger=dict(material="gripper", patch_radius=0.1, min_patch_radius=0.1),
            right_finger=dict(material="gripper", patch_radius=0.1, min_patch_radius=0.1),
        ),
    )
    # Primitive links overlap at every joint; none of them can meet in a useful pose.
    disable_self_collisions = True
    keyframes = dict(rest=Keyframe(qpos=REST_QPOS.copy(), pose=sapien.Pose()))

    arm_stiffness = 1e5
    arm_damping = 2e3
    arm_force_limit = 500.0
    gripper_stiffness = 1e3
    gripper_damping = 1e2
    gripper_force_limit = 50.0

    @property
    def _controller_configs(self):
        dt_s = 1.0 / self._control_freq
        arm_gains = dict(
            stiffness=self.arm_stiffness,
            damping=self.arm_damping,
            force_limit=self.arm_force_limit,
        )
        ee = AxisAngleEEPoseControllerConfig(
            joint_names=list(ARM_JOINTS),
            pos_lower=-TCP_SPEED_MAX_MPS * dt_s,
            pos_upper=TCP_SPEED_MAX_MPS * dt_s,
            rot_lower=-JOINT_VEL_MAX_RADPS[0] * dt_s,
            rot_upper=JOINT_VEL_MAX_RADPS[0] * dt_s,
            max_translation_m=TCP_SPEED_MAX_MPS * dt_s,
            max_rotation_rad=float(JOINT_VEL_MAX_RADPS[0] * dt_s),
            ee_link=TCP_LINK,
            urdf_path=self.urdf_path,
            **arm_gains,
        )
        joint_pos = PDJointPosControllerConfig(
            list(ARM_JOINTS), lower=None, upper=None, normalize_action=False, **arm_gains
        )
        joint_delta = PDJointPosControllerConfig(
            list(ARM_JOINTS),
            lower=-JOINT_VEL_MAX_RADPS * dt_s,
            upper=JOINT_VEL_MAX_RADPS * dt_s,
            use_delta=True,
            normalize_action=False,
            **arm_gains,
        )
        # One scalar drives both fingers; normalised [-1, 1] -> finger target [0, 43] mm.
        gripper = PDJointPosMimicControllerConfig(
            list(FINGER_JOINTS),
            lower=0.0,
            upper=FINGER_MAX_M,
            stiffness=self.gripper_stiffness,
            damping=self.gripper_damping,
            force_limit=self.gripper_force_limit,
            normalize_action=True,
            mimic={FINGER_JOINTS[1]: {"joint": FINGER_JOINTS[0]}},
        )
        joint_target_delta = deepcopy(joint_delta)
        joint_target_delta.use_target = True
        configs = dict(
            pd_ee_target_delta_pose=dict(arm=ee, gripper=gripper),
            pd_joint_pos=dict(arm=joint_pos, gripper=deepcopy(gripper)),
            pd_joint_delta_pos=dict(arm=joint_delta, gripper=deepcopy(gripper)),
            pd_joint_target_delta_pos=dict(arm=joint_target_delta, gripper=deepcopy(gripper)),
        )
        return deepcopy_dict(configs)

    def _after_init(self) -> None:
        links = self.robot.get_links()
        self.tcp: Link = sapien_utils.get_obj_by_name(links, TCP_LINK)
        self.left_finger: Link = sapien_utils.get_obj_by_name(links, "left_finger")
        self.right_finger: Link = sapien_utils.get_obj_by_name(links, "right_finger")
        names = [j.name for j in self.robot.get_active_joints()]
        self._arm_idx = [names.index(n) for n in ARM_JOINTS]
        self._finger_idx = [names.index(n) for n in FINGER_JOINTS]

    # ------------------------------------------------------------------ state
    @property
    def tcp_pose(self) -> Pose:
        """TCP pose in the world frame (batched ManiSkill ``Pose``, p in m, q wxyz)."""
        return self.tcp.pose

    @property
    def tcp_pos(self) -> torch.Tensor:
        """TCP position in the world frame, (num_envs, 3) m."""
        return self.tcp.pose.p

    @property
    def arm_qpos(self) -> torch.Tensor:
        """Arm joint positions joint1..joint6, (num_envs, 6) rad."""
        return self.robot.get_qpos()[:, self._arm_idx]

    @property
    def gripper_width(self) -> torch.Tensor:
        """Opening between the finger pads' inner faces, (num_envs,) m (0 .. 0.086)."""
        return self.robot.get_qpos()[:, self._finger_idx].sum(dim=1)

    @property
    def ik_failed(self) -> torch.Tensor:
        """(num_envs,) bool: the last EE command's target was unreachable and was dropped.

        Always False for the joint-space controllers.
        """
        arm = self.controller.controllers["arm"]
        flag = getattr(arm, "ik_failed", None)
        if flag is None:
            return torch.zeros(self.scene.num_envs, dtype=torch.bool, device=self.device)
        return flag

    def is_grasping(
        self, obj: Actor | Link, min_force_n: float = 0.5, max_angle_deg: float = 85.0
    ) -> torch.Tensor:
        """Whether both finger pads press on ``obj`` (ManiSkill's contact-force test).

        True per env when each finger's contact force with ``obj`` is at least
        ``min_force_n`` (N) and points within ``max_angle_deg`` of that finger's
        opening direction (the object pushes the pad outwards). Returns (num_envs,) bool.
        """
        flags = []
        for finger in (self.left_finger, self.right_finger):
            force = self.scene.get_pairwise_contact_forces(finger, obj)
            # Each finger's local +y is its opening direction (URDF: right finger yawed by pi).
            opening = finger.pose.to_transformation_matrix()[..., :3, 1]
            angle = common.compute_angle_between(opening, force)
            magnitude = torch.linalg.norm(force, dim=1)
            flags.append((magnitude >= min_force_n) & (torch.rad2deg(angle) <= max_angle_deg))
        return flags[0] & flags[1]

    def is_static(self, threshold_radps: float = 0.2) -> torch.Tensor:
        """(num_envs,) bool: every arm joint slower than ``threshold_radps``."""
        qvel = self.robot.get_qvel()[:, self._arm_idx]
        return torch.max(torch.abs(qvel), dim=1)[0] <= threshold_radps
