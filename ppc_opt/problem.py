"""The PPC cost as a constrained QP, and constraint checks on real chunks (SPEC §5).

Decision vector (well scaled, SPEC §5 "Engineering notes")::

    x = [s, d_0, ..., d_{n-1}]        s = (alpha - 1) * |dp|   (m/step),  d_k in m/step

With ``e = dp/|dp|``, the waypoint residual of the SPEC §2 cost is
``r_j = j s e + sigma_j - b_j`` with ``b_j = j v + j^2 a/2``, so the cost is
``1/2 |M x - b|^2 + lam/2 |d|^2`` with ``M = [c (x) e | S (x) I3]`` (``c_j = j``,
``S`` the lower-triangular summation matrix)::

    P = [[sum j^2,   (w (x) e)'           ],
         [w (x) e,   (S'S) (x) I3 + lam I ]]      w_i  = sum_{j>i} j
    q = -[e.(sum j^2 v + sum j^3 a/2),  w_i v + w2_i a/2]   w2_i = sum_{j>i} j^2

(the constant ``|b|^2/2`` is dropped). Its unconstrained optimum is the closed form of
:mod:`ppc_opt.closed_form`. Everything that depends on ``n`` and ``lam`` only is cached;
per call only the ``dp`` direction enters ``P`` (one row/column) and ``q``, ``l``, ``u``
are vectors.

Constraints (each switchable by name) are written on the *real* chunk: step ``k``'s
translation is ``u_k = base_k + (s - s_ref)/|dp| * slope_k + d_k`` where ``base_k`` is
the warped chunk's planned translation at the reference pace ``alpha_ref``, ``slope_k``
its derivative in alpha (:func:`ppc_opt.warp.warp_xyz_with_slope`) and ``s_ref =
(alpha_ref - 1)|dp|``. This is exact for constant chunks (``slope_k = dp``) and, for any
chunk, for every alpha that keeps each ``alpha*k`` in the same chunk row as
``alpha_ref*k``; beyond that :mod:`ppc_opt.correct` checks the returned chunk and
re-solves with alpha fixed when it matters.

========================  ===================================================
``pace_floor``            ``s >= 0``                         (bound)
``chunk_budget``          ``s <= (T/K - 1)|dp|``             (bound)
``vmax``                  ``|u_k|_inf <= v_max*dt``          (rows "vmax"; plus one
                          exact cone ``|u_k|_2 <= v_max*dt`` per step replacing them)
``workspace``             ``lo <= p_tcp + u_0 + .. + u_{j-1} <= hi``, j = 1..n
``joint_velocity``        ``|pinv(J_pos) u_k| <= qdot_max*dt`` per joint
``reachability``          ``A_r (p_tcp + u_0 + .. + u_{j-1}) <= b_r``, j = 1..n: the
                          caller's rows (e.g. an inner polytope of the robot's
                          reachable set; ``ppc_opt`` knows no robot)
========================  ===================================================

When alpha is fixed (``|dp| ~ 0``, ``use_alpha=False``, a filtered alpha, or the
re-solve) ``s`` is not a variable: its value moves into ``q``, ``l``, ``u``.
With ``use_delta=False`` the ``d`` columns are dropped (``d = 0``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ppc_opt.closed_form import DP_EPS_M
from ppc_opt.config import PPCConfig
from ppc_opt.warp import warp_xyz_with_slope
from solvers.problem import QPProblem, SecondOrderCone

#: A chunk satisfies a constraint when it violates it by at most this much
#: (m/step for vmax, m for workspace, rad/step for joint_velocity; alpha for the bounds).
FEAS_TOL = 1e-9
#: A constraint is reported active when its margin is within this of its bound.
ACTIVE_TOL = 1e-7

_ZERO3 = np.zeros(3)
_ZERO3.flags.writeable = False


@dataclass(frozen=True)
class _Structure:
    """Matrices that depend only on the window ``n`` (lam is added per call: it varies)."""

    n: int
    c: np.ndarray            # (n,)   j = 1..n
    sum_j2: float
    sum_j3: float
    w: np.ndarray            # (n,)   sum_{j>i} j
    w2: np.ndarray           # (n,)   sum_{j>i} j^2
    P: np.ndarray            # (1+3n, 1+3n) with the s row/column to be filled per call
    S3: np.ndarray           # (3n, 3n) kron(S, I3): waypoint j = sum of the first j steps
    I3n: np.ndarray          # (3n, 3n) identity
    neg_w: np.ndarray        # (n, 1)  -w
    d_diag: np.ndarray       # flat indices of the d diagonal of P


@lru_cache(maxsize=64)
def _structure(n: int) -> _Structure:
    c = np.arange(1, n + 1, dtype=float)
    rev1 = np.cumsum(c[::-1])[::-1]            # sum_{j>=i+1} j  (0-indexed i)
    rev2 = np.cumsum((c * c)[::-1])[::-1]
    i = np.arange(n)
    StS = (n - np.maximum(i[:, None], i[None, :])).astype(float)
    P = np.zeros((1 + 3 * n, 1 + 3 * n))
    P[0, 0] = float(c @ c)
    P[1:, 1:] = np.kron(StS, np.eye(3))          # + lam on the d diagonal, per call (lam varies)
    S3 = np.kron(np.tril(np.ones((n, n))), np.eye(3))
    I3n = np.eye(3 * n)
    for arr in (c, rev1, rev2, P, S3, I3n):
        arr.flags.writeable = False
    d_diag = np.arange(1, 1 + 3 * n) * (1 + 3 * n + 1)            # flat indices of P's d diagonal
    d_diag.flags.writeable = False
    return _Structure(n=n, c=c, sum_j2=float(c @ c), sum_j3=float(c @ (c * c)), w=rev1[:, None],
                      w2=rev2[:, None], P=P, S3=S3, I3n=I3n, neg_w=-rev1[:, None],
                      d_diag=d_diag)


@dataclass(frozen=True)
class _Rows:
    """Constraint-row template for one (n, constraint set, n_joints): the ``d`` columns."""

    A: np.ndarray            # (m, 1+3n), column 0 to be filled per call
    labels: tuple[str, ...]
    vmax: slice
    workspace: slice
    joint: slice


@lru_cache(maxsize=512)
def _rows(n: int, names: tuple[str, ...], n_joints: int) -> _Rows:
    st = _structure(n)
    blocks, labels = [], []
    sl = {}
    m = 0
    for name, d_block, size in (("vmax", st.I3n, 3 * n), ("workspace", st.S3, 3 * n),
                                ("joint_velocity", None, n_joints * n)):
        if name in names:
            A = np.zeros((size, 1 + 3 * n))
            if d_block is not None:
                A[:, 1:] = d_block
            blocks.append(A)
            labels += [name] * size
            sl[name] = slice(m, m + size)
            m += size
        else:
            sl[name] = slice(m, m)
    A = np.vstack(blocks) if blocks else np.zeros((0, 1 + 3 * n))
    A.flags.writeable = False
    return _Rows(A=A, labels=tuple(labels), vmax=sl["vmax"], workspace=sl["workspace"],
                 joint=sl["joint_velocity"])


@lru_cache(maxsize=512)
def _bounds(nv: int, floor: bool, budget: bool) -> tuple[np.ndarray, np.ndarray]:
    """Read-only simple-bound templates: ``s >= 0`` when ``floor``; ``ub[0]`` is set per call."""
    lb = np.full(nv, -np.inf)
    ub = np.full(nv, np.inf)
    if floor:
        lb[0] = 0.0
    lb.flags.writeable = False
    ub.flags.writeable = False
    return lb, ub


@dataclass(frozen=True)
class PPCProblem:
    """A built PPC QP and how to read its solution.

    Attributes
    ----------
    qp : solvers.QPProblem
    n : int
        Window (env steps).
    alpha_ref : float
        Pace at which the constraint rows are exact.
    dp_norm : float
        ``|dp|`` (m/step).
    e : (3,) array
        ``dp / |dp|`` (zeros when ``|dp| ~ 0``).
    alpha_free : bool
        Whether ``s`` is a decision variable (else alpha is fixed at ``alpha_ref``).
    delta_free : bool
        Whether the ``d`` are decision variables (else zero).
    constraints : tuple of str
        Enabled constraint names.
    """

    qp: QPProblem
    n: int
    alpha_ref: float
    dp_norm: float
    e: np.ndarray
    alpha_free: bool
    delta_free: bool
    constraints: tuple[str, ...]

    def decode(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """``x -> (alpha, deltas (n, 3))``."""
        if self.alpha_free:
            alpha = 1.0 + float(x[0]) / self.dp_norm
            d = x[1:]
        else:
            alpha = self.alpha_ref
            d = x
        deltas = d.reshape(self.n, 3) if self.delta_free else np.zeros((self.n, 3))
        return alpha, deltas

    def encode(self, alpha: float, deltas: np.ndarray) -> np.ndarray:
        """``(alpha, deltas) -> x`` (e.g. a warm start from the closed form)."""
        parts = []
        if self.alpha_free:
            parts.append(np.array([(alpha - 1.0) * self.dp_norm]))
        if self.delta_free:
            parts.append(np.asarray(deltas, dtype=float).reshape(-1))
        return np.concatenate(parts) if parts else np.zeros(0)


def pinv_position_jacobian(jacobian: np.ndarray) -> np.ndarray:
    """``pinv(J_pos)``: (n_joints, 3) map from a TCP step (m) to joint increments (rad)."""
    return np.linalg.pinv(jacobian)


def build_problem(
    chunk_xyz: np.ndarray,
    dp: np.ndarray,
    v: np.ndarray,
    a: np.ndarray | None,
    n: int,
    config: PPCConfig,
    constraints: tuple[str, ...],
    *,
    lam: float | None = None,
    alpha_ref: float = 1.0,
    alpha_fixed: bool = False,
    tcp: np.ndarray | None = None,
    jacobian_pinv: np.ndarray | None = None,
    with_cones: bool = True,
    lead_steps: float = 0.0,
    reach_rows: tuple[np.ndarray, np.ndarray] | None = None,
) -> PPCProblem:
    """Build the QP of SPEC §5 for window ``n``.

    Parameters
    ----------
    chunk_xyz : (T, 3) array
        The entered rows' translation (m/step).
    dp : (3,) array
        Representative planned per-step TCP displacement (m/step).
    v : (3,) array
        Target displacement per step (m/step), already capped.
    a : (3,) array or None
        Target acceleration (m/step^2); None or ``second_order="off"``: first order.
    n : int
        Window (env steps).
    config : PPCConfig
        ``T, K, dt_s, v_max_mps, workspace_*, qdot_max_radps, use_alpha, use_delta``.
    constraints : tuple of str
        Enabled names (validated by the caller).
    lam : float, optional
        Overrides ``config.lam``.
    alpha_ref : float
        Reference pace of the constraint rows; the fixed pace when alpha is fixed.
    alpha_fixed : bool
        Fix alpha at ``alpha_ref`` (also implied by ``use_alpha=False`` or ``|dp| ~ 0``).
    tcp : (3,) array, optional
        Current TCP position (m); needed by ``workspace``.
    jacobian_pinv : (n_joints, 3) array, optional
        ``pinv(J_pos)``; needed by ``joint_velocity``.
    with_cones : bool
        Also build the exact ``vmax`` cones (only a conic backend reads them).
    lead_steps : float
        Latency lead ``L`` (env steps): the target offsets become
        ``(j+L) v + (j+L)^2 a/2`` (docs/derivation.md), as in the closed form.
    reach_rows : (A (m, 3), b (m,)), optional
        ``A p_j <= b`` for every waypoint ``p_j = tcp + u_0 + .. + u_{j-1}``; needed by
        ``reachability`` (with ``tcp``).

    Returns
    -------
    PPCProblem
    """
    cfg = config
    lam = cfg.lam if lam is None else float(lam)
    if a is not None and cfg.second_order == "off":
        a = None
    if "workspace" in constraints and tcp is None:
        raise ValueError("build_problem: the workspace constraint needs tcp (3,) in m")
    if "joint_velocity" in constraints and jacobian_pinv is None:
        raise ValueError("build_problem: the joint_velocity constraint needs jacobian_pinv (n_joints, 3)")
    reach = "reachability" in constraints and reach_rows is not None and reach_rows[0].shape[0] > 0
    if "reachability" in constraints and (reach_rows is None or tcp is None):
        raise ValueError("build_problem: the reachability constraint needs reach_rows (A (m, 3), b (m,)) and tcp")
    st = _structure(n)
    dpn = math.sqrt(float(dp @ dp))
    pace_on = cfg.use_alpha and dpn > DP_EPS_M
    alpha_free = pace_on and not alpha_fixed
    e = dp / dpn if pace_on else _ZERO3
    s_ref = (alpha_ref - 1.0) * dpn if pace_on else 0.0
    if not pace_on:
        alpha_ref = 1.0

    nv = 1 + 3 * n
    P = st.P.copy()
    P.flat[st.d_diag] += lam
    we = (st.w * e).reshape(-1)
    P[0, 1:] = we
    P[1:, 0] = we
    q = np.empty(nv)
    ev = float(e @ v)
    qd = q[1:].reshape(n, 3)
    np.multiply(st.neg_w, v, out=qd)                                   # -(w_i v)
    L = float(lead_steps)
    if not L:
        if a is None:
            q[0] = -st.sum_j2 * ev
        else:
            q[0] = -(st.sum_j2 * ev + 0.5 * st.sum_j3 * float(e @ a))
            qd -= st.w2 * (0.5 * a)                                     # -(w2_i a/2)
    else:
        # sum_{j>i} (j+L) = w_i + L (n-i);  sum_{j>i} (j+L)^2 = w2_i + 2L w_i + L^2 (n-i)
        cnt = np.arange(n, 0, -1, dtype=float)[:, None]
        sum_j = float(st.c.sum())
        qd -= (L * cnt) * v
        q[0] = -(st.sum_j2 + L * sum_j) * ev
        if a is not None:
            q[0] -= 0.5 * (st.sum_j3 + 2.0 * L * st.sum_j2 + L * L * sum_j) * float(e @ a)
            qd -= (st.w2 + 2.0 * L * st.w + (L * L) * cnt) * (0.5 * a)

    nj = 0 if jacobian_pinv is None else jacobian_pinv.shape[0]
    rows = _rows(n, constraints if type(constraints) is tuple else tuple(constraints), nj)
    A = rows.A.copy()
    labels = rows.labels
    m0 = A.shape[0]
    if reach:
        assert reach_rows is not None
        Ar = reach_rows[0]
        mr = Ar.shape[0]
        # waypoint j = tcp + sum_{i<j} u_i: row block j has Ar on the d columns of steps 0..j-1
        A = np.vstack([A, np.hstack([np.zeros((n * mr, 1)), np.kron(np.tril(np.ones((n, n))), Ar)])])
        labels = labels + ("reachability",) * (n * mr)
    m = A.shape[0]
    l = np.empty(m)
    u = np.empty(m)
    cones: list[SecondOrderCone] = []
    if m:
        # u_k = base_k(alpha_ref) + (alpha - alpha_ref) slope_k + d_k, alpha - alpha_ref = (s - s_ref)/|dp|
        base, slope = warp_xyz_with_slope(chunk_xyz, alpha_ref, n)     # (n, 3) each
        if pace_on:
            e_rows = slope * (1.0 / dpn)                                # d u_k / d s
            shift = base - s_ref * e_rows if s_ref else base            # u_k = shift_k + s e_rows_k + d_k
        else:
            e_rows = slope * 0.0
            shift = base
        if rows.vmax.stop > rows.vmax.start:
            r = cfg.v_max_mps * cfg.dt_s
            sv = rows.vmax
            A[sv, 0] = e_rows.reshape(-1)
            sh = shift.reshape(-1)
            np.subtract(-r, sh, out=l[sv])
            np.subtract(r, sh, out=u[sv])
            if with_cones:
                Av = A[sv]
                cones = [SecondOrderCone(F=Av[3 * k:3 * k + 3].copy(), g=shift[k].copy(), r=r, replaces="vmax")
                         for k in range(n)]
        if rows.workspace.stop > rows.workspace.start:
            sw = rows.workspace
            A[sw, 0] = np.cumsum(e_rows, axis=0).reshape(-1)
            way = np.cumsum(shift, axis=0)
            way += tcp                                                  # waypoints at s = 0, d = 0
            l[sw] = (np.asarray(cfg.workspace_lo_m) - way).reshape(-1)
            u[sw] = (np.asarray(cfg.workspace_hi_m) - way).reshape(-1)
        if rows.joint.stop > rows.joint.start:
            Jp = jacobian_pinv
            assert Jp is not None                                       # checked above (nj > 0)
            sj = rows.joint
            lim = np.asarray(cfg.qdot_max_radps, dtype=float) * cfg.dt_s
            A[sj, 0] = (e_rows @ Jp.T).reshape(-1)
            A[sj, 1:] = np.kron(np.eye(n), Jp)
            sh = shift @ Jp.T                                           # (n, nj)
            l[sj] = (-lim - sh).reshape(-1)
            u[sj] = (lim - sh).reshape(-1)
        if reach:
            assert reach_rows is not None and tcp is not None
            Ar, br = reach_rows
            sr = slice(m0, m)
            A[sr, 0] = (np.cumsum(e_rows, axis=0) @ Ar.T).reshape(-1)
            way = np.cumsum(shift, axis=0)
            way += tcp
            l[sr] = -np.inf
            u[sr] = (br - way @ Ar.T).reshape(-1)

    lb = ub = None
    floor = "pace_floor" in constraints
    budget = "chunk_budget" in constraints
    if alpha_free and (floor or budget):
        lb, ub = _bounds(nv, floor, budget)
        if budget:
            ub = ub.copy()
            ub[0] = (cfg.T / cfg.K - 1.0) * dpn

    delta_free = cfg.use_delta
    if not alpha_free or not delta_free:
        P, q, A, l, u, lb, ub, cones = _restrict(P, q, A, l, u, lb, ub, cones, s_ref, alpha_free, delta_free)
    qp = QPProblem(P=P, q=q, A=A, l=l, u=u, lb=lb, ub=ub, row_labels=labels, cones=tuple(cones))
    return PPCProblem(qp=qp, n=n, alpha_ref=alpha_ref, dp_norm=dpn, e=e, alpha_free=alpha_free,
                      delta_free=delta_free, constraints=tuple(constraints))


def _restrict(P, q, A, l, u, lb, ub, cones, s_fix, alpha_free, delta_free):
    """Drop the fixed variables (s at ``s_fix`` and/or d at 0), moving their effect into vectors."""
    nv = P.shape[0]
    keep = np.ones(nv, dtype=bool)
    x0 = np.zeros(nv)
    if not alpha_free:
        keep[0] = False
        x0[0] = s_fix
    if not delta_free:
        keep[1:] = False
    fixed = ~keep
    q = q[keep] + P[np.ix_(keep, fixed)] @ x0[fixed]
    P = P[np.ix_(keep, keep)]
    if A.shape[0]:
        shift = A[:, fixed] @ x0[fixed]
        l = l - shift
        u = u - shift
    A = A[:, keep]
    if lb is not None:
        lb, ub = lb[keep], ub[keep]
    cones = [SecondOrderCone(F=c.F[:, keep], g=c.g + c.F[:, fixed] @ x0[fixed], r=c.r, replaces=c.replaces)
             for c in cones]
    return P, q, A, l, u, lb, ub, cones


# ---------------------------------------------------------------------------
# Cost and constraint checks without a solver


def evaluate_cost(dp: np.ndarray, v: np.ndarray, a: np.ndarray | None, lam: float, alpha: float,
                  deltas: np.ndarray) -> float:
    """The SPEC §2 cost ``L(alpha, d)`` of a candidate (paper eq. 1, general lambda).

    ``1/2 sum_j |j alpha dp + sigma_j - ptilde_j|^2 + lam/2 sum_k |d_k|^2`` with
    ``ptilde_j = j dp + j v + j^2 a/2``. Units: m^2.

    Parameters
    ----------
    dp, v : (3,) arrays (m/step)
    a : (3,) array or None (m/step^2)
    lam : float
    alpha : float
    deltas : (n, 3) array (m/step)
    """
    deltas = np.asarray(deltas, dtype=float)
    n = deltas.shape[0]
    j = np.arange(1, n + 1, dtype=float)[:, None]
    sigma = np.cumsum(deltas, axis=0)
    target = j * dp + j * v
    if a is not None:
        target = target + 0.5 * j * j * a
    r = j * alpha * dp + sigma - target
    return float(0.5 * np.sum(r * r) + 0.5 * lam * np.sum(deltas * deltas))


def constraint_margins(
    chunk_xyz: np.ndarray,
    tcp: np.ndarray | None,
    jacobian_pinv: np.ndarray | None,
    config: PPCConfig,
    names: tuple[str, ...],
    *,
    alpha: float | None = None,
    vmax_norm: str = "inf",
    reach_rows: tuple[np.ndarray, np.ndarray] | None = None,
) -> dict[str, float]:
    """Signed worst margin of each named constraint on an executed chunk.

    ``> 0`` is a violation by that much, ``<= 0`` is satisfied (``~ 0``: active). Units:
    m/step (vmax), m (workspace), rad/step (joint_velocity), alpha (pace bounds).
    ``vmax_norm``: ``"inf"`` (the per-axis box the QP backends impose) or ``"2"`` (the
    exact speed cone of a conic backend).
    ``pace_floor`` / ``chunk_budget`` need ``alpha``; without it they are left out.
    A constraint whose data is missing (workspace without ``tcp``, joint_velocity
    without a Jacobian, reachability without ``tcp`` or rows, or with zero rows) is
    left out too. ``reachability``: ``max_j,r (A p_j - b)_r`` (m for unit normals).
    """
    out: dict[str, float] = {}
    cfg = config
    for name in names:
        if name == "vmax":
            if vmax_norm == "2":
                speed = float(np.sqrt(np.einsum("ij,ij->i", chunk_xyz, chunk_xyz).max()))
            else:
                speed = float(np.abs(chunk_xyz).max())
            out[name] = speed - cfg.v_max_mps * cfg.dt_s
        elif name == "workspace":
            if tcp is None:
                continue
            way = tcp + np.cumsum(chunk_xyz, axis=0)
            lo = np.asarray(cfg.workspace_lo_m)
            hi = np.asarray(cfg.workspace_hi_m)
            out[name] = float(max((way - hi).max(), (lo - way).max()))
        elif name == "joint_velocity":
            if jacobian_pinv is None:
                continue
            dq = np.abs(chunk_xyz @ jacobian_pinv.T)
            out[name] = float((dq - np.asarray(cfg.qdot_max_radps) * cfg.dt_s).max())
        elif name == "reachability":
            if tcp is None or reach_rows is None or not reach_rows[0].shape[0]:
                continue
            way = tcp + np.cumsum(chunk_xyz, axis=0)
            out[name] = float((way @ reach_rows[0].T - reach_rows[1]).max())
        elif name == "pace_floor" and alpha is not None:
            out[name] = 1.0 - alpha
        elif name == "chunk_budget" and alpha is not None:
            out[name] = alpha - cfg.T / cfg.K
    return out


def check_constraints(
    chunk_xyz: np.ndarray,
    tcp: np.ndarray | None,
    jacobian: np.ndarray | None,
    config: PPCConfig,
    names: tuple[str, ...],
    *,
    alpha: float | None = None,
    vmax_norm: str = "inf",
    reach_rows: tuple[np.ndarray, np.ndarray] | None = None,
) -> dict[str, float]:
    """Worst violation (>= 0; 0 = satisfied) of each named constraint on an executed chunk.

    Parameters
    ----------
    chunk_xyz : (n, 3) array
        Executed per-step translations (m/step).
    tcp : (3,) array or None
        TCP position before the first step (m); needed by ``workspace``.
    jacobian : (3, n_joints) array or None
        Position Jacobian ``J_pos`` at the current joint state; needed by
        ``joint_velocity``.
    config : PPCConfig
    names : tuple of str
    alpha : float, optional
        Pace, to check ``pace_floor`` / ``chunk_budget``.
    vmax_norm : {"inf", "2"}
        Per-axis box (QP backends) or Euclidean speed (the conic backend).
    reach_rows : (A (m, 3), b (m,)), optional
        Waypoint rows ``A p_j <= b``; needed by ``reachability`` (with ``tcp``).

    Returns
    -------
    dict name -> violation (m/step, m, rad/step, or alpha units).
    """
    jp = None if jacobian is None else pinv_position_jacobian(np.asarray(jacobian, dtype=float))
    rows = None if reach_rows is None else (np.asarray(reach_rows[0], float), np.asarray(reach_rows[1], float))
    margins = constraint_margins(np.asarray(chunk_xyz, dtype=float), None if tcp is None else np.asarray(tcp, float),
                                 jp, config, names, alpha=alpha, vmax_norm=vmax_norm, reach_rows=rows)
    return {k: max(0.0, m) for k, m in margins.items()}


def project_steps(
    steps: np.ndarray,
    tcp: np.ndarray | None,
    jacobian_pinv: np.ndarray | None,
    config: PPCConfig,
    names: tuple[str, ...],
    vmax_norm: str = "inf",
    reach_rows: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Project per-step translations onto the box constraints, step by step (SPEC §5 fallback).

    For each step in order: clip the next waypoint into the workspace box (if enabled),
    clip the step to the ``vmax`` box (``vmax_norm="2"``: scale it to the speed ball),
    then scale it down to meet the joint-velocity limits, then scale it down until the
    next waypoint meets the reachability rows ``A p <= b`` (if enabled; the rows bound a
    convex set, so when the current waypoint meets them the segment towards the next
    one meets them up to a largest fraction; a row the current waypoint already breaks
    only forbids steps that break it further). Each operation keeps the previous ones satisfied (a clip or a down-scaling
    moves the waypoint toward the current one, which is inside the box), so the result
    satisfies every enabled constraint whenever that is possible at all. If the TCP
    starts outside the workspace, the steps move toward the box as fast as the other
    limits allow (the least unsafe chunk) and the workspace check still fails.

    Parameters
    ----------
    steps : (n, 3) array (m/step)

    Returns
    -------
    (n, 3) array (m/step), a new array.
    """
    cfg = config
    out = np.array(steps, dtype=float)
    use_ws = "workspace" in names and tcp is not None
    use_v = "vmax" in names
    use_j = "joint_velocity" in names and jacobian_pinv is not None
    use_r = "reachability" in names and tcp is not None and reach_rows is not None and reach_rows[0].shape[0] > 0
    r = cfg.v_max_mps * cfg.dt_s
    lo = np.asarray(cfg.workspace_lo_m, dtype=float)
    hi = np.asarray(cfg.workspace_hi_m, dtype=float)
    lim = np.asarray(cfg.qdot_max_radps, dtype=float) * cfg.dt_s
    p = None if tcp is None else np.array(tcp, dtype=float)
    for k in range(out.shape[0]):
        u = out[k]
        if use_ws:
            u = np.clip(p + u, lo, hi) - p
        if use_v:
            if vmax_norm == "2":
                norm = float(np.sqrt(u @ u))
                if norm > r:
                    u = u * (r / norm)
            else:
                u = np.clip(u, -r, r)
        if use_j:
            dq = np.abs(jacobian_pinv @ u)
            worst = float(np.max(dq / lim))
            if worst > 1.0:
                u = u / worst
        if use_r:
            assert reach_rows is not None and p is not None
            slack = reach_rows[1] - reach_rows[0] @ p                 # >= 0: row met at p
            rate = reach_rows[0] @ u
            grow = rate > 0.0
            if grow.any():
                frac = np.where(slack[grow] > 0.0, slack[grow], 0.0) / rate[grow]
                t = float(frac.min())
                if t < 1.0:
                    u = u * t
        out[k] = u
        if p is not None:
            p = p + u
    return out
