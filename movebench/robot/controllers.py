"""MoveBench's end-effector delta-pose controller (SPEC §3, §9).

ManiSkill's ``PDEEPoseController`` with ``use_target=True, normalize_action=False``
already reads translation in metres per step; this subclass fixes the three things
SPEC §9 and the upstream issues warn about:

1. **Rotation is a rotation vector (axis-angle), not XYZ Euler angles.** Upstream reads
   ``action[3:6]`` as intrinsic XYZ Euler angles (ManiSkill issue #1138) while the
   MoveBench chunk layout (SPEC §3) is axis-angle. The two agree only to first order;
   here ``R_target = Exp(omega) @ R_target_prev`` exactly, with ``omega`` in the robot
   root (base) frame, applied about the TCP. The sign inversion of issue #1469 lives in
   upstream's ``_clip_and_scale_action`` (rotation scaled by the negative
   ``rot_lower``), which ``normalize_action=False`` never calls.
2. **Commands are clipped to the hardware speed.** Without normalisation upstream
   accepts any step (a 50 mm/step command moves 50 mm). We clip each translation
   component to ``max_translation_m`` (V_max * dt, SPEC §3) and the rotation vector's
   norm to ``max_rotation_rad``, both per control step.
3. **An unreachable target is not accumulated.** Upstream keeps integrating the virtual
   target when IK fails while the arm silently holds still (SPEC §9: it froze 157 mm
   away). Here a failed IK keeps the last reachable target and raises the per-env flag
   ``ik_failed`` for that step, so the env can report it.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from mani_skill.agents.controllers.pd_ee_pose import (
    PDEEPoseController,
    PDEEPoseControllerConfig,
)
from mani_skill.utils.geometry.rotation_conversions import (
    axis_angle_to_quaternion,
    quaternion_multiply,
)
from mani_skill.utils.structs import Pose
from mani_skill.utils.structs.types import Array


class AxisAngleEEPoseController(PDEEPoseController):
    """Delta TCP pose in the root frame: ``[dx, dy, dz, rx, ry, rz]`` (m, rad per step)."""

    config: AxisAngleEEPoseControllerConfig

    def reset(self) -> None:
        super().reset()
        self.ik_failed = torch.zeros(self.scene.num_envs, dtype=torch.bool, device=self.device)

    def _preprocess_action(self, action: Array) -> torch.Tensor:
        action = super()._preprocess_action(action)
        if not torch.isfinite(action).all():
            raise ValueError(f"EE delta-pose action must be finite, got {action}")
        lim = self.config.max_translation_m
        pos = action[:, :3].clamp(-lim, lim)
        rot = action[:, 3:6]
        norm = torch.linalg.norm(rot, dim=1, keepdim=True)
        scale = torch.clamp(self.config.max_rotation_rad / norm.clamp_min(1e-12), max=1.0)
        return torch.hstack([pos, rot * scale])

    def compute_target_pose(self, prev_ee_pose_at_base: Pose, action: torch.Tensor) -> Pose:
        delta_q = axis_angle_to_quaternion(action[:, 3:6])
        q = quaternion_multiply(delta_q, prev_ee_pose_at_base.q)
        p = prev_ee_pose_at_base.p + action[:, :3]
        return Pose.create_from_pq(p, q)

    def set_action(self, action: Array) -> None:
        if self.scene.gpu_sim_enabled:
            raise NotImplementedError("MoveBench's EE controller runs on the CPU backend only")
        action = self._preprocess_action(action)
        self._step = 0
        self._start_qpos = self.qpos
        previous_target = self._target_pose
        target = self.compute_target_pose(previous_target, action)
        qpos = self.kinematics.compute_ik(
            pose=target,
            q0=self.articulation.get_qpos(),
            solver_config=self.config.delta_solver_config,
        )
        if qpos is None:
            # Keep the last reachable target (and its joint target) instead of drifting.
            self.ik_failed[:] = True
        else:
            self.ik_failed[:] = False
            self._target_pose = target
            self._target_qpos = qpos
        if self.config.interpolate:
            self._step_size = (self._target_qpos - self._start_qpos) / self._sim_steps
        else:
            self.set_drive_targets(self._target_qpos)


@dataclass
class AxisAngleEEPoseControllerConfig(PDEEPoseControllerConfig):
    """Config of :class:`AxisAngleEEPoseController`.

    ``max_translation_m``: per-component clip of the translation, m per control step.
    ``max_rotation_rad``: clip of the rotation vector's norm, rad per control step.
    """

    max_translation_m: float = 0.05
    max_rotation_rad: float = 0.157
    use_target: bool = True
    normalize_action: bool = False
    frame: str = "root_translation:root_aligned_body_rotation"
    controller_cls = AxisAngleEEPoseController
