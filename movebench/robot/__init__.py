"""The MoveBench xArm6: URDF, ManiSkill agent and its controllers (docs/robot.md).

Importing this package registers the agent uid ``XARM6_UID`` with ManiSkill.
"""

from movebench.robot.agent import (
    ARM_JOINTS,
    FINGER_JOINTS,
    FINGER_MAX_M,
    GRIPPER_MAX_WIDTH_M,
    JOINT_VEL_MAX_RADPS,
    REST_ARM_QPOS,
    REST_QPOS,
    TCP_LINK,
    TCP_SPEED_MAX_MPS,
    XARM6_UID,
    XArm6,
)
from movebench.robot.paths import URDF_PATH

__all__ = [
    "ARM_JOINTS",
    "FINGER_JOINTS",
    "FINGER_MAX_M",
    "GRIPPER_MAX_WIDTH_M",
    "JOINT_VEL_MAX_RADPS",
    "REST_ARM_QPOS",
    "REST_QPOS",
    "TCP_LINK",
    "TCP_SPEED_MAX_MPS",
    "URDF_PATH",
    "XARM6_UID",
    "XArm6",
]
