"""The action vector the xArm6's ``pd_ee_target_delta_pose`` controller takes (docs/robot.md).

One row: translation of the TCP target (3, m per step), axis-angle rotation
(3, rad per step), gripper command (1). The gripper command maps linearly to the jaw
opening ``GRIPPER_MAX_WIDTH_M * (g + 1) / 2`` (:mod:`movebench.robot.agent`).
"""

ACTION_DIM = 7
"""Columns of one action row: xyz (m/step), axis-angle (rad/step), gripper."""
GRIPPER_OPEN = 1.0
"""Gripper command for a fully open jaw (86 mm)."""
GRIPPER_CLOSED = -1.0
"""Gripper command for a closed jaw."""
