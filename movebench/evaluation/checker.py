"""The checks of one executed chunk: reachability, joint velocity, workspace, V_max (SPEC §5, §6)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from movebench.envs.constants import DT_S
from ppc_opt import PPCConfig

_PPC_DEFAULTS = PPCConfig()


@dataclass
class ChunkChecker:
    """Checks of one executed chunk against the xArm6 and the operator's limits (SPEC §5, §6).

    ``reachability``: Pinocchio IK along the commanded TCP waypoints within joint
    limits; ``joint_velocity``: ``|J_pos^+(q) u_k| <= qdot_max dt``; ``workspace``:
    every commanded waypoint in the PPC workspace box; ``vmax``: every step's
    translation within ``V_max dt`` per axis (the QP's box model).
    """

    kin: Any
    workspace_lo_m: np.ndarray = field(default_factory=lambda: np.array(_PPC_DEFAULTS.workspace_lo_m))
    workspace_hi_m: np.ndarray = field(default_factory=lambda: np.array(_PPC_DEFAULTS.workspace_hi_m))
    v_max_mps: float = _PPC_DEFAULTS.v_max_mps
    dt_s: float = DT_S
    tol_m: float = 1e-9
    tol_ratio: float = 1e-9
    """A QP solution sits exactly on its joint-velocity bound: |qdot|/limit = 1 + 1e-16
    is rounding, not a violation."""

    def check(self, q0: np.ndarray, tcp0: np.ndarray, actions: np.ndarray) -> dict[str, bool]:
        xyz = actions[:, :3]
        waypoints = tcp0 + np.cumsum(xyz, axis=0)
        reach = self.kin.check_reachable(q0, waypoints)
        jv = self.kin.check_joint_velocity(q0, xyz, dt_s=self.dt_s)
        ws_ok = bool(np.all(waypoints >= self.workspace_lo_m - self.tol_m)
                     and np.all(waypoints <= self.workspace_hi_m + self.tol_m))
        vmax_ok = bool(np.all(np.abs(xyz) <= self.v_max_mps * self.dt_s + self.tol_m))
        return {"reachability": not reach.ok, "joint_velocity": jv.max_ratio > 1.0 + self.tol_ratio,
                "workspace": not ws_ok, "vmax": not vmax_ok}


