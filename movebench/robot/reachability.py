"""xArm6 reachability at a held TCP orientation as linear rows on TCP waypoints (issue 9 §1).

The model (docs/derivation.md "Reachability"): with the TCP orientation held at ``R0``
(what :meth:`XArm6Kinematics.check_reachable`, the referee, holds), the joint-6 axis is
the tool axis and the joint-5 origin lies on a circle of radius ``a`` (0.076 m) around
it, at a fixed point ``p + R0 c`` of the TCP frame (0.267 m up the tool axis). The
distance from the shoulder (joint-2 origin, which joint 1 does not move) to the joint-5
origin depends on joint 3 only; its largest value over joint 3's range is ``d_max``
(0.6406 m, at q3 = -2.71 rad, well inside the limits). So a TCP position ``p`` is
reachable from the outer shell's point of view iff some point of that circle lies
within ``d_max`` of the shoulder. Measured against the referee's IK (1 mm tolerance,
tool down, marching outward 1 mm per waypoint): the model's boundary
``rho = a + sqrt(d_max^2 - z^2)`` agrees within 1 mm at every height 0..0.3 m, yaw and
azimuth tried.

The rows: fixing the circle point at the one nearest the shoulder *now* gives a ball
that lies inside the reachable set (one point of the circle within ``d_max``
suffices)::

    |p + k - s| <= d_max,   k = R0 c + a * (unit of the circle's offset towards s)

and the rows are the tangent planes of that ball, shrunk so that the polytope they
bound lies inside the ball (minus ``margin_m``) for every direction within
``CAP_DEG`` of the current one (seen from the ball's centre): a fan of
``len(FAN)`` planes. Guarantee (tests/movebench/robot/test_reachability.py): every
``p`` that meets the rows and lies in that cap satisfies the model with ``margin_m``
to spare. Directions outside the cap (a chunk that travels more than ~0.4 m sideways;
at 0.64 m from the centre the cap is 0.37 m wide each side) are covered by the cut
oracle of :meth:`ReachabilityRows.rows_and_cut`, which ``ppc_opt`` calls on each
corrected chunk's waypoints: a waypoint outside the exact model gets the ball's tangent
plane in its direction, and the correction is re-solved.

Per reset: one forward kinematics and a (F, 3) rotation of the fan (~20 us).
The inner hole (q3 at its upper limit: ``|s - j5| >= 0.092 m``) and the other joint
limits are not rows: no executed chunk in the survey failed for them
(benchmarks/reachability_survey.py). What the model cannot see is the wrist
singularity: the orientation is held, so a step that crosses it needs joints 4 and 6
to turn far faster than their limit, and the referee's IK loses the path although every
waypoint is reachable; near the stretched elbow the same happens with small steps
(the IK, warm-started on the path, stays stretched while the model's best joint-5 point
is elsewhere on the circle). The cut oracle checks such steps with the referee's IK
(gated by the held-orientation joint speed and the Jacobian's conditioning, so it runs
only near a singularity or a limit) and halves the step it cannot follow.
"""
from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pinocchio as pin

from movebench.robot.kinematics import JOINT_VEL_MAX_RADPS, XArm6Kinematics

#: Half-angle of the cap of directions the fan covers (deg, seen from the ball centre).
CAP_DEG = 30.0
#: Rings of the fan: (polar angle deg, planes on the ring).
_RINGS = ((0.0, 1), (10.0, 6), (20.0, 12), (30.0, 16))
#: Default distance kept from the modelled shell (m): the IK referee converges slowly at
#: full stretch; 5 mm covers it (docs/derivation.md).
MARGIN_M = 0.005
#: Control period the joint-speed gate of the cut oracle uses (s): MoveBench's 20 Hz.
DT_S = 0.05
#: The cut oracle also runs the IK when joint 5 is this close to 0 or pi (rad): at a
#: wrist singularity the linearised joint increments say nothing about what the IK can
#: follow (BC episodes whose wrist wound up there executed unreachable chunks, issue 9).
WRIST_SINGULAR_RAD = 0.35
#: ... and when the linearised joint path of the chunk comes this close to a joint limit
#: (rad): the IK clips at the limit, where held-orientation steps fail.
JOINT_LIMIT_MARGIN_RAD = 0.1
#: ... and when a linearised joint increment exceeds this share of the per-step limit
#: ``qdot_max dt``: the linearisation's error grows with the step, so it vouches for a
#: step only well inside the limit (a flow-policy chunk at 0.155 of 0.157 rad, 0.354 rad
#: from the wrist singularity, needed 0.23 rad of the IK and lost it; docs/derivation.md,
#: "What the gates' edges missed").
LINEARISED_STEP_SHARE = 0.5
#: ... and when the smallest singular value of the 6-D Jacobian at ``q0`` is below this
#: (m/rad and rad/rad mixed, as the IK's Newton step sees them): near any singularity,
#: not only the wrist's, the linearised increments are small while the IK cannot follow
#: (flow-policy chunks on Static under `drop` timing, the arm stretched at the workspace's
#: edge: singular values 0.009-0.018, increments under half the limit, the IK lost by the
#: fourth waypoint; followable chunks of held-out episodes: 0.032 and above;
#: docs/derivation.md, "What the gates' edges missed").
SINGULAR_VALUE_GATE = 0.05


def _fan() -> np.ndarray:
    """Unit normals of the fan around +z, (F, 3)."""
    out = []
    for polar, count in _RINGS:
        th = math.radians(polar)
        for i in range(count):
            ph = 2.0 * math.pi * (i + 0.5 * (len(out) % 2)) / count
            out.append((math.sin(th) * math.cos(ph), math.sin(th) * math.sin(ph), math.cos(th)))
    return np.array(out)


def _shrink(fan: np.ndarray, cap_deg: float) -> float:
    """``f``: the polytope ``{fan x <= 1}`` reaches at most ``f`` along any direction in the cap.

    Dense sampling of the cap (polar step 0.25 deg, azimuth step 0.5 deg), then 0.1 % more.
    """
    th = np.radians(np.arange(0.0, cap_deg + 1e-9, 0.25))
    ph = np.radians(np.arange(0.0, 360.0, 0.5))
    T, P = np.meshgrid(th, ph, indexing="ij")
    d = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)], axis=-1).reshape(-1, 3)
    proj = d @ fan.T                                                # (N, F)
    with np.errstate(divide="ignore"):
        reach = np.where(proj > 1e-12, 1.0 / proj, np.inf).min(axis=1)
    return float(reach.max()) * 1.001


FAN = _fan()
FAN.flags.writeable = False
FAN_SHRINK = _shrink(FAN, CAP_DEG)

#: ``cut(waypoints (k, 3) m) -> (A_c (c, 3), b_c (c,))`` (:meth:`ReachabilityRows.rows_and_cut`).
CutOracle = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
_NO_ROWS = (np.zeros((0, 3)), np.zeros(0))
for _a in _NO_ROWS:
    _a.flags.writeable = False


class ReachabilityRows:
    """Builds the reachability rows ``A p <= b`` of one reset from the joint state.

    Parameters
    ----------
    kin : XArm6Kinematics
        The Pinocchio model (its ``data`` workspace is used; not thread-safe).
    margin_m : float
        Distance kept inside the modelled shell (m).
    dt_s : float
        Control period (s) of the cut oracle's joint-speed gate (:meth:`rows_and_cut`).
    """

    def __init__(self, kin: XArm6Kinematics, margin_m: float = MARGIN_M, dt_s: float = DT_S) -> None:
        if not (math.isfinite(margin_m) and margin_m >= 0.0):
            raise ValueError(f"margin_m must be a distance >= 0 in m, got {margin_m}")
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s must be a control period > 0 in s, got {dt_s}")
        #: Joint increment per control step the arm allows, ``qdot_max dt`` (rad).
        self.step_limit_rad = JOINT_VEL_MAX_RADPS * float(dt_s)
        #: Linearised held-orientation increment above which the cut oracle runs the IK (rad).
        self.ik_gate_rad = LINEARISED_STEP_SHARE * self.step_limit_rad
        self.kin = kin
        self.margin_m = float(margin_m)
        model, data = kin.model, kin.data
        q = pin.neutral(model)
        pin.forwardKinematics(model, data, q)
        #: Shoulder: the joint-2 origin (on joint 1's axis, so fixed in the world), m.
        self.shoulder_m = data.oMi[2].translation.copy()
        self.d_max_m, self.d_min_m = self._shoulder_wrist_range(kin)
        # The joint-5 circle in the TCP frame (independent of q: the TCP is rigid on link 6).
        M = pin.updateFramePlacement(model, data, kin.tcp_id)
        Rt = M.rotation.T
        j5 = Rt @ (data.oMi[5].translation - M.translation)
        j6 = Rt @ (data.oMi[6].translation - M.translation)
        axis = Rt @ data.oMi[6].rotation[:, 2]
        along = float((j5 - j6) @ axis)
        self.circle_centre_tcp_m = j6 + along * axis
        perp = j5 - self.circle_centre_tcp_m
        self.circle_radius_m = float(np.linalg.norm(perp))
        self.circle_axis_tcp = axis
        self._radius = self.d_max_m - self.margin_m
        self._tcp_id = kin.tcp_id
        self._s = tuple(self.shoulder_m.tolist())

    @staticmethod
    def _shoulder_wrist_range(kin: XArm6Kinematics) -> tuple[float, float]:
        """Largest / smallest joint-2 -> joint-5 distance over joint 3's range (m)."""
        model, data = kin.model, kin.data
        lo, hi = float(kin.q_lower[2]), float(kin.q_upper[2])

        def dist(q3: float) -> float:
            q = np.zeros(6)
            q[2] = q3
            pin.forwardKinematics(model, data, q)
            return float(np.linalg.norm(data.oMi[5].translation - data.oMi[2].translation))

        grid = np.linspace(lo, hi, 721)
        d = np.array([dist(x) for x in grid])
        i = int(d.argmax())
        a, b = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
        for _ in range(60):                                     # golden section on the bracket
            m1, m2 = a + 0.382 * (b - a), a + 0.618 * (b - a)
            if dist(m1) < dist(m2):
                a = m1
            else:
                b = m2
        return max(dist(0.5 * (a + b)), float(d.max())), float(d.min())

    def _pose(self, q0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q = q0 if (type(q0) is np.ndarray and q0.shape == (6,) and q0.dtype == np.float64) else self.kin._q(q0)
        kin = self.kin
        pin.forwardKinematics(kin.model, kin.data, q)
        M = pin.updateFramePlacement(kin.model, kin.data, self._tcp_id)
        return M.translation, M.rotation

    def ball(self, q0: np.ndarray) -> tuple[np.ndarray, float]:
        """Centre (3,) m and radius (m) of the inner ball for TCP positions at ``q0``'s orientation."""
        p, R = self._pose(q0)
        return self._ball(p, R)

    def _ball(self, p: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, float]:
        # Plain floats: these are 3-vectors, and NumPy calls cost ~1 us each here.
        (cx, cy, cz) = (R @ self.circle_centre_tcp_m).tolist()
        (nx, ny, nz) = (R @ self.circle_axis_tcp).tolist()
        px, py, pz = p.tolist()
        sx, sy, sz = self._s
        wx, wy, wz = sx - (px + cx), sy - (py + cy), sz - (pz + cz)
        wn = wx * nx + wy * ny + wz * nz
        wx, wy, wz = wx - wn * nx, wy - wn * ny, wz - wn * nz
        nw = math.sqrt(wx * wx + wy * wy + wz * wz)
        a = self.circle_radius_m
        if nw > 1e-9:                      # the circle point nearest the shoulder
            ox, oy, oz = wx * (a / nw), wy * (a / nw), wz * (a / nw)
        else:                              # on the axis every circle point is as near
            ox, oy, oz = (a * _any_perp(np.array([nx, ny, nz]))).tolist()
        # ball centre s - k with k = R0 c + o (the circle point's offset from the TCP)
        return np.array([sx - cx - ox, sy - cy - oy, sz - cz - oz]), self._radius

    def rows(self, q0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(A (F, 3), b (F,))``: ``A p <= b`` for TCP positions ``p`` (m, world) at ``q0``'s orientation.

        The fan is centred on the current TCP's direction from the ball centre.
        """
        p, R = self._pose(q0)
        c, r = self._ball(p, R)
        return self._fan_rows(p, c, r)

    @staticmethod
    def _fan_rows(p: np.ndarray, c: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
        d = p - c
        nd = math.sqrt(float(d @ d))
        A = FAN @ _frame(d / nd if nd > 1e-9 else np.array([1.0, 0.0, 0.0])).T
        b = A @ c
        b += r / FAN_SHRINK
        return A, b

    def rows_and_cut(self, q0: np.ndarray) -> tuple[np.ndarray, np.ndarray, CutOracle]:
        """``(A, b, cut)``: :meth:`rows` plus the cut oracle of this reset (``ppc_opt``'s
        ``reach_rows`` triple, docs/derivation.md "Reachability").

        ``cut(waypoints (k, 3) m) -> (A_c (c, 3), b_c (c,))``, checked in this order:

        1. the exact model (:meth:`margins`): for every waypoint outside it, the inner
           ball's tangent plane at that waypoint's direction from the centre (valid for
           every waypoint: the ball is inside the reach solid);
        2. only when the IK could fail inside the model -- the held-orientation joint
           increments of some step, linearised at ``q0`` (``J_6^-1 [u_k; 0]``, the full
           6-D Jacobian: the orientation is held), exceed :data:`LINEARISED_STEP_SHARE`
           of ``qdot_max dt``; or joint 5 is
           within :data:`WRIST_SINGULAR_RAD` of a wrist singularity; or that Jacobian's
           smallest singular value is below :data:`SINGULAR_VALUE_GATE`; or the linearised
           joint path comes within :data:`JOINT_LIMIT_MARGIN_RAD` of a joint limit --
           the referee's IK
           (:meth:`XArm6Kinematics.check_reachable`, the same call as ``ChunkChecker``); at
           its first failing waypoint ``j`` a plane across that step's direction ``e`` at half
           its length, ``e . p <= e . p_{j-1} + |p_j - p_{j-1}| / 2`` (``p_{-1}``: the TCP);
        3. otherwise no rows (accepted).
        """
        p, R = self._pose(q0)
        c, r = self._ball(p, R)
        A, b = self._fan_rows(p, c, r)
        q = np.array(self.kin._q(q0), dtype=float)
        p = p.copy()
        R = R.copy()
        circle_c = R @ self.circle_centre_tcp_m
        axis = R @ self.circle_axis_tcp
        kin, gate = self.kin, self.ik_gate_rad
        wrist_singular = abs(math.sin(float(q[4]))) < math.sin(WRIST_SINGULAR_RAD)
        lo_safe = kin.q_lower[:6] + JOINT_LIMIT_MARGIN_RAD
        hi_safe = kin.q_upper[:6] - JOINT_LIMIT_MARGIN_RAD

        r2 = r * r
        jac: np.ndarray | None = None                                   # J(q0), once per reset
        singular = wrist_singular

        def cut(waypoints_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            nonlocal jac, singular
            W = np.asarray(waypoints_m, dtype=float).reshape(-1, 3)
            d = W - c
            if (np.einsum("ij,ij->i", d, d) > r2).any():                # the ball is inside the model
                out = self._margins(circle_c, axis, W) > 0.0
                if out.any():
                    n = d[out] / np.linalg.norm(d[out], axis=1, keepdims=True)
                    return n, n @ c + r
            steps = np.diff(W, axis=0, prepend=p[None])
            if jac is None:
                jac = kin.jacobian(q)
                singular = singular or float(np.linalg.svd(jac, compute_uv=False)[-1]) < SINGULAR_VALUE_GATE
            risky = singular
            if not risky:                  # well-conditioned (sigma_min >= the gate): solve is safe
                rhs = np.zeros((6, steps.shape[0]))
                rhs[:3] = steps.T
                dq = np.linalg.solve(jac, rhs)                          # (6, k) rad per step
                risky = bool((np.abs(dq) > gate[:, None]).any())
            if not risky:
                path = q[:, None] + np.cumsum(dq, axis=1)                # linearised joint path
                risky = bool((path < lo_safe[:, None]).any() or (path > hi_safe[:, None]).any())
            if not risky:
                return _NO_ROWS
            res = kin.check_reachable(q, W)
            if res.first_failure is None:
                return _NO_ROWS
            j = res.first_failure
            st = steps[j]
            ns = float(np.linalg.norm(st))
            if ns < 1e-9:                                               # no motion to cut
                return _NO_ROWS
            e = st / ns
            prev = W[j] - st
            return e[None], np.array([e @ prev + 0.5 * ns])

        return A, b, cut

    def margins(self, q0: np.ndarray, waypoints_m: np.ndarray) -> np.ndarray:
        """Signed model margin per waypoint (m): ``> 0`` outside the modelled shell by that much.

        The exact model (every point of the joint-5 circle), not the rows.
        """
        kin = self.kin
        q = kin._q(q0)
        pin.forwardKinematics(kin.model, kin.data, q)
        R = pin.updateFramePlacement(kin.model, kin.data, self._tcp_id).rotation
        W = np.asarray(waypoints_m, dtype=float).reshape(-1, 3)
        return self._margins(R @ self.circle_centre_tcp_m, R @ self.circle_axis_tcp, W)

    def _margins(self, circle_c: np.ndarray, n: np.ndarray, W: np.ndarray) -> np.ndarray:
        C = W + circle_c
        w = self.shoulder_m - C
        wn = w @ n
        wp = np.linalg.norm(w - wn[:, None] * n, axis=1)
        h_min = np.sqrt((wp - self.circle_radius_m) ** 2 + wn * wn)
        return h_min - self.d_max_m


def _any_perp(n: np.ndarray) -> np.ndarray:
    t = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    v = t - (t @ n) * n
    return v / np.linalg.norm(v)


def _frame(z: np.ndarray) -> np.ndarray:
    """A rotation whose third column is the unit vector ``z`` (plain floats: no np.cross)."""
    zx, zy, zz = z.tolist()
    if abs(zx) < 0.9:                      # x = unit(e_x - zx z)
        xx, xy, xz = 1.0 - zx * zx, -zx * zy, -zx * zz
    else:                                  # x = unit(e_y - zy z)
        xx, xy, xz = -zy * zx, 1.0 - zy * zy, -zy * zz
    m = math.sqrt(xx * xx + xy * xy + xz * xz)
    xx, xy, xz = xx / m, xy / m, xz / m
    yx, yy, yz = zy * xz - zz * xy, zz * xx - zx * xz, zx * xy - zy * xx
    return np.array([[xx, yx, zx], [xy, yy, zy], [xz, yz, zz]])
