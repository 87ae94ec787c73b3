"""The MoveBench xArm6: URDF, Pinocchio kinematics, ManiSkill agent and controllers (docs/robot.md).

=================  ==============================================================
module             holds
=================  ==============================================================
``paths``          the URDF's location (no simulator)
``action``         the action vector's layout and gripper commands (no simulator)
``kinematics``     Pinocchio model: FK, Jacobians, IK and limit checks (no simulator)
``controllers``    the axis-angle EE-pose controller (ManiSkill)
``agent``          the ManiSkill agent; importing it registers ``XARM6_UID``
``testbed``        a robot-only scene for the robot tests (ManiSkill)
=================  ==============================================================

Importing this package imports no simulator; the agent's names
(``movebench.robot.XArm6``, ``XARM6_UID``, ``REST_QPOS``, ...) are read from
:mod:`movebench.robot.agent` on first access (PEP 562), which registers the agent.
"""

from __future__ import annotations

import importlib
from typing import Any

from movebench.robot.paths import URDF_PATH

#: Names read from :mod:`movebench.robot.agent` on first access (imports ManiSkill).
_AGENT_NAMES = (
    "ARM_JOINTS",
    "FINGER_JOINTS",
    "FINGER_MAX_M",
    "GRIPPER_MAX_WIDTH_M",
    "JOINT_VEL_MAX_RADPS",
    "REST_ARM_QPOS",
    "REST_QPOS",
    "TCP_LINK",
    "TCP_SPEED_MAX_MPS",
    "XARM6_UID",
    "XArm6",
)


def __getattr__(name: str) -> Any:
    if name in _AGENT_NAMES:
        return getattr(importlib.import_module("movebench.robot.agent"), name)
    raise AttributeError(f"module 'movebench.robot' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_AGENT_NAMES])


__all__ = ["URDF_PATH", *_AGENT_NAMES]
