"""A robot-only ManiSkill scene for measuring the agent (tests, benchmarks).

The MoveBench xArm6 at MoveBench's base pose in an otherwise empty scene (no ground,
no table: nothing but the commanded motion moves the arm), reset to ``REST_QPOS`` or
to ``options["qpos"]``. Registered on demand by :func:`register_robot_testbed`, so
``import movebench`` registers only the ten benchmark environments (SPEC §6).
"""

from __future__ import annotations

import numpy as np
import sapien
import torch

from movebench.robot.agent import REST_QPOS, XARM6_UID
from movebench.robot.kinematics import BASE_POSITION_M, BASE_QUAT_WXYZ

ROBOT_TESTBED_ID = "MoveBenchRobotTestbed-v1"


def register_robot_testbed() -> str:
    """Register the robot-only env (idempotent); returns its id for ``gym.make``.

    ``gym.make(ROBOT_TESTBED_ID, control_mode=..., render_backend="cpu")``; reset with
    ``options={"qpos": (8,) array}`` to start elsewhere than the rest keyframe.
    Optional kwargs: ``box_half_size_m`` adds a kinematic box (actor ``env.box``) placed
    between the open fingers at reset, for grasp tests; ``camera_size_px`` sets the
    square side of the ``overview`` camera (used when ``obs_mode`` includes rgb).
    """
    from mani_skill.envs.sapien_env import BaseEnv
    from mani_skill.sensors.camera import CameraConfig
    from mani_skill.utils import sapien_utils
    from mani_skill.utils.registration import REGISTERED_ENVS, register_env

    if ROBOT_TESTBED_ID in REGISTERED_ENVS:
        return ROBOT_TESTBED_ID

    base_pose = sapien.Pose(p=list(BASE_POSITION_M), q=list(BASE_QUAT_WXYZ))

    @register_env(ROBOT_TESTBED_ID, max_episode_steps=100_000)
    class RobotTestbedEnv(BaseEnv):
        SUPPORTED_ROBOTS = [XARM6_UID]
        SUPPORTED_REWARD_MODES = ["none"]

        def __init__(
            self, *args, robot_uids=XARM6_UID, box_half_size_m=None, camera_size_px=128, **kwargs
        ):
            self.box_half_size_m = box_half_size_m
            self.camera_size_px = camera_size_px
            super().__init__(*args, robot_uids=robot_uids, **kwargs)

        @property
        def _default_sensor_configs(self):
            pose = sapien_utils.look_at([0.4, -0.8, 0.7], [-0.3, 0.0, 0.25])
            n = self.camera_size_px
            return [CameraConfig("overview", pose, n, n, np.pi / 3, 0.01, 10)]

        def _load_agent(self, options: dict):
            super()._load_agent(options, base_pose)

        def _load_scene(self, options: dict):
            self.box = None
            if self.box_half_size_m is not None:
                builder = self.scene.create_actor_builder()
                builder.add_box_collision(half_size=list(self.box_half_size_m))
                builder.add_box_visual(half_size=list(self.box_half_size_m))
                builder.initial_pose = sapien.Pose(p=[0, 0, 1])
                self.box = builder.build_kinematic(name="box")

        def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
            qpos = np.asarray(options.get("qpos", REST_QPOS), dtype=np.float32)
            self.agent.reset(torch.as_tensor(qpos))
            self.agent.robot.set_pose(base_pose)
            if self.box is not None:
                self.box.set_pose(self.agent.tcp.pose)

        def evaluate(self):
            return {}

        def _get_obs_extra(self, info: dict):
            return {}

    return ROBOT_TESTBED_ID
