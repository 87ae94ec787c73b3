"""Build the simulator-independent :class:`~movebench.policies.base.Snapshot` from a MoveBench env."""
from __future__ import annotations

from typing import Any

import numpy as np

from movebench.policies.base import Snapshot


def _np(x: Any) -> np.ndarray:
    """First env of a batched ManiSkill tensor as a float64 NumPy array."""
    return np.asarray(x[0].detach().cpu().numpy() if hasattr(x, "detach") else x[0], dtype=float)


def snapshot_from_env(env: Any, tick: int, *, images: dict | None = None) -> Snapshot:
    """Read the state a policy and a wrapper may see at ``tick`` (SPEC §6 "Observation").

    Parameters
    ----------
    env : gymnasium.Env
        A ``MoveBench-*-v1`` env (wrapped or not), CPU backend, one env.
    tick : int
        Env steps since reset.
    images : dict, optional
        Camera frames to attach (``"overhead"``, ``"wrist"``), ``(H, W, 3)`` uint8.
    """
    e = env.unwrapped
    agent = e.agent
    pose = e.obj.pose
    return Snapshot(
        tick=tick,
        tcp_pos_m=_np(agent.tcp_pose.p),
        tcp_axis_angle_rad=_np(e.tcp_axis_angle()),
        gripper_width_m=float(_np(agent.gripper_width[:, None])[0]),
        qpos_rad=_np(agent.robot.get_qpos())[:6],
        obj_pos_m=_np(pose.p),
        obj_quat_wxyz=_np(pose.q),
        obj_vel_reported_mps=_np(e.obj.linear_velocity),
        instruction=e.instruction,
        holding=bool(e.object_grasped()[0]),
        images=images,
    )
