"""Top-down grasp geometry shared by the oracle and the scripted policy (pure functions).

Units: metres, radians, world frame (z up, table top at the object's resting base).
"""
from __future__ import annotations

import math

import numpy as np

from movebench.envs.objects import ObjectSpec


def wrap_angle(angle: float, period: float) -> float:
    """Wrap ``angle`` (rad) to ``[-period/2, period/2)``."""
    return (angle + period / 2.0) % period - period / 2.0


def yaw_of(quat_wxyz: np.ndarray) -> float:
    """Yaw (rad, about world z) of a unit quaternion ``(w, x, y, z)``."""
    w, x, y, z = quat_wxyz
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def clip_norm(v: np.ndarray, cap: float) -> np.ndarray:
    """``v`` scaled down to norm ``cap`` if longer."""
    n = float(np.linalg.norm(v))
    return v if n <= cap else v * (cap / n)


def jaw_yaw_error(spec: ObjectSpec, obj_quat_wxyz: np.ndarray, tcp_rot: np.ndarray) -> float:
    """Yaw (rad) that turns the jaw's closing axis across the object's narrow side.

    The closing axis is the TCP's y axis (docs/robot.md); the error is wrapped by the
    object's yaw symmetry. Round objects: 0.
    """
    period = spec.yaw_symmetry_rad
    if period == 0.0:
        return 0.0
    yaw_obj = yaw_of(obj_quat_wxyz)
    # close across the narrow side: along the object's x axis if x is narrower
    sx, sy = spec.size_m[0], spec.size_m[1]
    desired = yaw_obj if sx <= sy else yaw_obj + math.pi / 2.0
    closing = math.atan2(tcp_rot[1, 1], tcp_rot[0, 1])
    return wrap_angle(desired - closing, period)


def grasp_heights(spec: ObjectSpec, obj_z_m: float, *, fingertip_below_tcp_m: float,
                  table_clearance_m: float, hover_clearance_m: float) -> tuple[float, float]:
    """TCP heights (m) to close at and to hover at above an object resting at ``obj_z_m``.

    Grasp: the object's centre, but the fingertips (``fingertip_below_tcp_m`` beyond the
    TCP) stay ``table_clearance_m`` above the table. Hover: fingertips
    ``hover_clearance_m`` above the object's top.
    """
    half_z = float(spec.half_extents_m[2])
    z_table = obj_z_m - half_z
    z_grasp = max(obj_z_m, z_table + fingertip_below_tcp_m + table_clearance_m)
    z_hover = z_table + 2.0 * half_z + hover_clearance_m + fingertip_below_tcp_m
    return z_grasp, z_hover
