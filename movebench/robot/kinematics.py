"""xArm6 kinematics on Pinocchio for MoveBench's per-chunk checks (SPEC §5, §6).

Loads the same URDF as the ManiSkill agent (``movebench/robot/assets/xarm6.urdf``), with
the finger joints locked, so the model has the six arm joints only. Every quantity is in
the **world frame** of the MoveBench scene: the robot base sits at ``base_position_m``
with orientation ``base_quat_wxyz`` (SAPIEN's convention, default the MoveBench table
scene's yaw-0 base at x = -0.615 m). Units: m, rad, s.

Checks run on every executed chunk, so the hot paths use one Pinocchio call per IK
iteration and 3x3 solves instead of SVDs (numbers in docs/robot.md, command
``python benchmarks/kinematics_throughput.py``).

This module does not import ManiSkill (only NumPy and Pinocchio).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dposv as _posv

from movebench.robot.paths import URDF_PATH  # the URDF the ManiSkill agent loads too

BASE_POSITION_M = (-0.615, 0.0, 0.0)
"""Robot base position in the MoveBench world frame (m): ManiSkill's table-scene base."""
BASE_QUAT_WXYZ = (1.0, 0.0, 0.0, 0.0)
"""Robot base orientation in the world frame (unit quaternion w, x, y, z): yaw 0."""
ARM_JOINTS = ("joint1", "joint2", "joint3", "joint4", "joint5", "joint6")
TCP_FRAME = "tcp"
JOINT_VEL_MAX_RADPS = np.full(6, 3.14)
"""xArm6 joint velocity limits (rad/s), SPEC §6."""
JOINT_VEL_MAX_RADPS.setflags(write=False)


@dataclass(frozen=True)
class IKResult:
    """Outcome of one inverse-kinematics solve.

    Attributes
    ----------
    q : (6,) rad, the final joint state (within the joint limits).
    error_m : float, remaining TCP position error |p_target - p(q)| in m.
    rot_error_rad : float, remaining orientation error (angle), 0 for position-only IK.
    success : bool, both errors within tolerance.
    iterations : int, iterations used.
    """

    q: np.ndarray
    error_m: float
    rot_error_rad: float
    success: bool
    iterations: int


@dataclass(frozen=True)
class ReachabilityResult:
    """Outcome of :meth:`XArm6Kinematics.check_reachable`.

    Attributes
    ----------
    ok : bool, every waypoint solved within tolerance.
    first_failure : int or None, index of the first waypoint that failed (None if ok).
    q_path : (n, 6) rad, joint state solved for each waypoint (warm-started in order;
        rows after a failure continue from the failed solution).
    errors_m : (n,) m, TCP position error per waypoint.
    max_error_m : float, ``errors_m.max()`` (0 for an empty path).
    """

    ok: bool
    first_failure: int | None
    q_path: np.ndarray
    errors_m: np.ndarray
    max_error_m: float


@dataclass(frozen=True)
class JointVelocityResult:
    """Outcome of :meth:`XArm6Kinematics.check_joint_velocity` (SPEC §5 ``joint_velocity``).

    Attributes
    ----------
    ok : bool, ``max_ratio <= 1``.
    max_ratio : float, largest ``|qdot_i| / qdot_max_i`` over steps and joints.
    ratios : (n,) per-step maximum over joints of ``|qdot_i| / qdot_max_i``.
    qdot_radps : (n, 6) rad/s, ``J_pos^+(q) u_k / dt_s``.
    """

    ok: bool
    max_ratio: float
    ratios: np.ndarray
    qdot_radps: np.ndarray


def _as_array(x, shape: Sequence[int | None], name: str, unit: str) -> np.ndarray:
    """``x`` as a float64 array of ``shape`` (None = any length), else a clear ValueError."""
    a = np.asarray(x, dtype=np.float64)
    ok = a.ndim == len(shape) and all(s is None or s == d for s, d in zip(shape, a.shape))
    if not ok:
        want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name} must have shape {want} ({unit}), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite ({unit}), got {a}")
    return a


class XArm6Kinematics:
    """Forward kinematics, TCP Jacobian, IK and chunk checks of the MoveBench xArm6.

    Parameters
    ----------
    base_position_m : (3,) m, robot base position in the world frame.
    base_quat_wxyz : (4,) robot base orientation in the world frame (w, x, y, z).
    urdf_path : the URDF to load (default: the packaged one the agent uses).
    tcp_frame : name of the TCP link in the URDF.

    Not thread-safe: one instance owns one Pinocchio ``Data`` workspace.
    """

    def __init__(
        self,
        base_position_m: Sequence[float] = BASE_POSITION_M,
        base_quat_wxyz: Sequence[float] = BASE_QUAT_WXYZ,
        urdf_path: Path | str = URDF_PATH,
        tcp_frame: str = TCP_FRAME,
    ) -> None:
        p = _as_array(base_position_m, (3,), "base_position_m", "m")
        quat = _as_array(base_quat_wxyz, (4,), "base_quat_wxyz", "unit quaternion w,x,y,z")
        if abs(np.linalg.norm(quat) - 1.0) > 1e-6:
            raise ValueError(f"base_quat_wxyz must be a unit quaternion, got norm {np.linalg.norm(quat)}")
        full = pin.buildModelFromUrdf(str(urdf_path))
        locked = [full.getJointId(n) for n in full.names[1:] if n not in ARM_JOINTS]
        self.model = pin.buildReducedModel(full, locked, pin.neutral(full))
        if tuple(self.model.names[1:]) != ARM_JOINTS:
            raise ValueError(f"{urdf_path} must have arm joints {ARM_JOINTS}, got {tuple(self.model.names[1:])}")
        # Base pose enters as the universe->base placement, so Pinocchio works in world.
        base = pin.SE3(pin.Quaternion(quat[0], quat[1], quat[2], quat[3]).matrix(), p)
        self.model.jointPlacements[1] = base * self.model.jointPlacements[1]
        if not self.model.existFrame(tcp_frame):
            raise ValueError(f"tcp_frame {tcp_frame!r} is not a frame of {urdf_path}")
        self.data = self.model.createData()
        self.tcp_id = self.model.getFrameId(tcp_frame)
        self.base_position_m = p
        self.base_rotation = base.rotation.copy()
        self.q_lower = self.model.lowerPositionLimit.copy()
        self.q_upper = self.model.upperPositionLimit.copy()
        self.qdot_max_radps = self.model.velocityLimit.copy()

    # ---------------------------------------------------------------- basics
    def _q(self, q) -> np.ndarray:
        return _as_array(q, (6,), "q", "rad, joint1..joint6")

    def fk_tcp(self, q) -> tuple[np.ndarray, np.ndarray]:
        """TCP pose in the world frame.

        Parameters
        ----------
        q : (6,) rad.

        Returns
        -------
        pos : (3,) m.
        R : (3, 3) rotation matrix (columns: TCP axes in world; column 2 = tool axis).
        """
        q = self._q(q)
        pin.forwardKinematics(self.model, self.data, q)
        M = pin.updateFramePlacement(self.model, self.data, self.tcp_id)
        return M.translation.copy(), M.rotation.copy()

    def jacobian_pos(self, q) -> np.ndarray:
        """World-frame TCP position Jacobian ``d p_tcp / d q``, (3, 6) m/rad."""
        return self._jacobian(self._q(q))[:3].copy()

    def jacobian(self, q) -> np.ndarray:
        """World-frame TCP Jacobian, (6, 6): rows 0-2 linear (m/rad), 3-5 angular (rad/rad).

        Expressed at the TCP with world-aligned axes (``LOCAL_WORLD_ALIGNED``).
        """
        return self._jacobian(self._q(q)).copy()

    def _jacobian(self, q: np.ndarray) -> np.ndarray:
        # computeFrameJacobian also runs forward kinematics, so oMf is fresh afterwards.
        J = pin.computeFrameJacobian(self.model, self.data, q, self.tcp_id, pin.LOCAL_WORLD_ALIGNED)
        pin.updateFramePlacement(self.model, self.data, self.tcp_id)
        self._J = J
        return J

    def pos_jacobian_pinv(self, q) -> np.ndarray:
        """``J_pos^+(q)``, (6, 3) rad/m: minimum-norm joint motion per TCP translation (SPEC §5)."""
        return self._pinv(self._jacobian(self._q(q))[:3])

    @staticmethod
    def _pinv(J: np.ndarray) -> np.ndarray:
        """Minimum-norm right inverse ``J^T (J J^T)^-1`` of a (3, 6) Jacobian."""
        (a, b, c), (_, d, e), (_, _, f) = (J @ J.T).tolist()
        # Symmetric 3x3 inverse by cofactors: ~10x cheaper than np.linalg.inv + cond.
        c0, c1, c2 = d * f - e * e, c * e - b * f, b * e - c * d
        det = a * c0 + b * c1 + c * c2
        if abs(det) <= 1e-12 * max(a, d, f) ** 3:  # (near-)singular: SVD pseudo-inverse
            return np.linalg.pinv(J)
        inv = np.array([[c0, c1, c2],
                        [c1, a * f - c * c, b * c - a * e],
                        [c2, b * c - a * e, a * d - b * b]]) / det
        return J.T @ inv

    # ------------------------------------------------------------------- IK
    def ik_position(
        self,
        p_target_m,
        q0,
        tol_m: float = 1e-4,
        max_iter: int = 50,
        damping: float = 1e-3,
    ) -> IKResult:
        """Position-only IK by damped least squares within the joint limits.

        ``dq = J^T (J J^T + damping^2 I)^-1 e``, ``q <- clip(q + dq, lower, upper)``.
        Orientation is free (3 redundant DOF follow the minimum-norm step from ``q0``).

        Parameters
        ----------
        p_target_m : (3,) m, TCP target in the world frame.
        q0 : (6,) rad, initial guess (the current joint state).
        tol_m : success tolerance on the position error, m.
        max_iter : iteration cap.
        damping : DLS damping (m); keeps steps bounded near singularities.
        """
        p = _as_array(p_target_m, (3,), "p_target_m", "m, world frame")
        return self._ik(p, None, self._q(q0).copy(), tol_m, np.inf, max_iter, damping)

    def ik_pose(
        self,
        p_target_m,
        R_target,
        q0,
        tol_m: float = 1e-4,
        tol_rad: float = 1e-3,
        max_iter: int = 50,
        damping: float = 1e-3,
    ) -> IKResult:
        """Full TCP pose IK (position + orientation) by damped least squares in limits.

        Parameters
        ----------
        p_target_m : (3,) m, world frame.  R_target : (3, 3) rotation, world frame.
        q0 : (6,) rad.  tol_m, tol_rad: success tolerances (m, rad).
        """
        p = _as_array(p_target_m, (3,), "p_target_m", "m, world frame")
        R = _as_array(R_target, (3, 3), "R_target", "rotation matrix")
        return self._ik(p, R, self._q(q0).copy(), tol_m, tol_rad, max_iter, damping)

    def _ik(self, p, R, q, tol_m, tol_rad, max_iter, damping) -> IKResult:
        q = np.minimum(np.maximum(q, self.q_lower), self.q_upper)
        self._jacobian(q)
        q, err_p, err_r, success, it = self._ik_from(p, R, q, tol_m, tol_rad, max_iter, damping)
        return IKResult(q, err_p, err_r, success, it)

    def _ik_from(self, p, R, q, tol_m, tol_rad, max_iter, damping):
        """DLS iterations from ``q``, whose Jacobian ``self._J`` and ``self.data`` are current.

        Returns ``(q, err_p, err_r, success, iterations)``. On return ``self.data`` and
        ``self._J`` hold the kinematics of the returned ``q``, so a path of waypoints
        evaluates each joint state once. This loop is the hot path of
        :meth:`check_reachable`: NumPy calls cost ~1 us each here, so it avoids
        temporaries (docs/robot.md has the timings).
        """
        model, data, fid = self.model, self.data, self.tcp_id
        lo, hi = self.q_lower, self.q_upper
        d2 = damping * damping
        full = R is not None
        e = np.empty(6 if full else 3)
        tol2, tolr2 = tol_m * tol_m, tol_rad * tol_rad
        J, M = self._J, data.oMf[fid]
        it = 0
        while True:
            e[:3] = p - M.translation
            ep2 = float(e[:3] @ e[:3])
            er2 = 0.0
            if full:
                # World-frame rotation error log(R_target R^T), the LOCAL_WORLD_ALIGNED twist.
                e[3:] = pin.log3(R @ M.rotation.T)
                er2 = float(e[3:] @ e[3:])
            if ep2 <= tol2 and er2 <= tolr2:
                success = True
                break
            if it == max_iter:
                success = False
                break
            Jt = J if full else J[:3]
            A = Jt @ Jt.T
            A.flat[:: A.shape[0] + 1] += d2
            # Cholesky solve of the SPD damped system: ~1 us against ~5-9 for linalg.solve.
            _, x, info = _posv(A, e)
            if info != 0:
                x = np.linalg.lstsq(A, e, rcond=None)[0]
            q = np.minimum(np.maximum(q + Jt.T @ x, lo), hi)
            J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)
            M = pin.updateFramePlacement(model, data, fid)
            it += 1
        self._J = J
        return q, ep2**0.5, er2**0.5, success, it

    # --------------------------------------------------------------- checks
    def check_reachable(
        self,
        q0,
        waypoints_m,
        tol_m: float = 1e-3,
        hold_orientation: bool = True,
        tol_rad: float = 1e-2,
        max_iter: int = 30,
    ) -> ReachabilityResult:
        """Can the TCP follow ``waypoints_m`` from ``q0`` within the joint limits?

        Solves IK for each waypoint in order, warm-started from the previous solution
        (as the arm would move), and fails at the first waypoint whose error exceeds
        ``tol_m``.

        Parameters
        ----------
        q0 : (6,) rad, current joint state.
        waypoints_m : (n, 3) m, TCP positions in the world frame (e.g. the cumulative
            sum of a chunk's translations added to the current TCP position).
        tol_m : position tolerance, m.
        hold_orientation : keep the TCP orientation of ``q0`` (what the EE controller
            does when the chunk's rotation deltas are zero; the default) or leave it free.
        tol_rad : orientation tolerance when holding it, rad.
        max_iter : IK iterations per waypoint.
        """
        q = self._q(q0).copy()
        W = _as_array(waypoints_m, (None, 3), "waypoints_m", "m, world frame")
        n = W.shape[0]
        R = None
        if hold_orientation:
            pin.forwardKinematics(self.model, self.data, q)
            R = pin.updateFramePlacement(self.model, self.data, self.tcp_id).rotation.copy()
        q_path = np.empty((n, 6))
        errors = np.empty(n)
        first = None
        t_r = tol_rad if hold_orientation else np.inf
        q = np.minimum(np.maximum(q, self.q_lower), self.q_upper)
        self._jacobian(q)
        for k in range(n):
            # Warm start: the previous solution and its Jacobian (one evaluation per state).
            q, err_p, _, success, _ = self._ik_from(W[k], R, q, tol_m, t_r, max_iter, 1e-3)
            q_path[k] = q
            errors[k] = err_p
            if first is None and not success:
                first = k
        return ReachabilityResult(
            ok=first is None,
            first_failure=first,
            q_path=q_path,
            errors_m=errors,
            max_error_m=float(errors.max()) if n else 0.0,
        )

    def check_joint_velocity(
        self,
        q,
        dxyz_m,
        dt_s: float,
        qdot_max_radps=None,
    ) -> JointVelocityResult:
        """Joint speeds a chunk of TCP translations needs, against the limits (SPEC §5).

        ``qdot_k = J_pos^+(q) u_k / dt_s`` with the Jacobian at the current state ``q``
        (the linearisation the QP's ``joint_velocity`` constraint uses).

        Parameters
        ----------
        q : (6,) rad, current joint state.
        dxyz_m : (n, 3) m per step, TCP translations in the world frame.
        dt_s : control period, s (0.05 at 20 Hz).
        qdot_max_radps : (6,) rad/s or scalar; default the xArm6 limits (3.14 rad/s).
        """
        U = _as_array(dxyz_m, (None, 3), "dxyz_m", "m per step, world frame")
        if not (np.isfinite(dt_s) and dt_s > 0):
            raise ValueError(f"dt_s must be a positive period in s, got {dt_s}")
        if qdot_max_radps is None:
            lim = JOINT_VEL_MAX_RADPS
        else:
            lim = np.broadcast_to(np.asarray(qdot_max_radps, dtype=np.float64), (6,))
            if not np.all(lim > 0):
                raise ValueError(f"qdot_max_radps must be positive (rad/s), got {qdot_max_radps}")
        P = self.pos_jacobian_pinv(q)
        qdot = (U @ P.T) / dt_s
        ratios = np.max(np.abs(qdot) / lim, axis=1) if len(U) else np.zeros(0)
        max_ratio = float(ratios.max()) if len(U) else 0.0
        return JointVelocityResult(max_ratio <= 1.0, max_ratio, ratios, qdot)
