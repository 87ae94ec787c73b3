"""The public operator: ``correct`` one chunk, ``correct_batch`` many (SPEC §1).

::

    ppc_opt.correct(chunk, v, *, mode="closed", accel=None, dp=None, tcp=None,
                    jacobian=None, reach_rows=None, config=None) -> Correction

Modes (one cost, SPEC §2):

* ``"closed"`` -- the closed form (unconstrained optimum; alpha clamped to
  ``[1, T/K]``). Enforces no other constraint and reports none.
* ``"qp"`` -- the constrained QP of SPEC §5 with ``config.backend``. A status the
  solver legitimately reports (not solved: infeasible, an iteration or time limit,
  numerical trouble) gives the safe fallback (the closed form projected onto the box
  constraints, ``fallback_reason`` says why); a malformed problem or a programming
  error raises.
* ``"auto"`` -- the closed form when the chunk it produces satisfies every enabled
  constraint (it is then the exact QP optimum: the constraints are not active),
  otherwise the QP.

Decisions (docs/api.md): constraints hold on the *returned* chunk (the warped real
chunk); ``(alpha, K_exec)`` is a consistent pair in every mode (docs/derivation.md
"Consistent window"); zero target motion returns the input rows bit for bit in
``"closed"``, and in ``"qp"`` / ``"auto"`` whenever those rows meet every enabled
constraint (otherwise the QP's nearest safe chunk, ``fallback_reason`` "input chunk
violates ..."). The stateful :class:`ppc_opt.PPC` calls :func:`_correct`, which adds the
wrapper's plumbing (path weight, window cap, alpha filter, latency lead, its own
backend instance).
"""
from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, replace
from time import perf_counter
from typing import TYPE_CHECKING, Literal

import numpy as np

from ppc_opt.closed_form import DP_EPS_M, ClosedForm, k_exec, solve_closed, solve_closed_batch
from ppc_opt.config import PPCConfig
from ppc_opt.errors import PPCInputError
from ppc_opt.problem import (
    ACTIVE_TOL,
    FEAS_TOL,
    build_problem,
    constraint_margins,
    pinv_position_jacobian,
    project_steps,
)
from ppc_opt.records import keyword_factory
from ppc_opt.validation import (
    CHUNK_UNITS,
    DEFAULT_CONFIG,
    Context,
    backend,
    check_batch_vec,
    check_cap,
    check_chunk,
    check_cut_rows,
    check_jacobian,
    check_lam,
    check_lead,
    check_reach_cut,
    check_reach_rows,
    check_vec3,
    context,
    resolve_constraints,
    vmax_norm,
)
from ppc_opt.warp import warp_batch, warp_chunk, warp_xyz

if TYPE_CHECKING:
    from solvers import Backend

MODES = ("closed", "qp", "auto")
_EMPTY: tuple[str, ...] = ()
_CLAMPS = ("pace_floor", "chunk_budget")
#: Most cut rounds per call when ``reach_rows`` carries a cut oracle (docs/derivation.md
#: "Reachability"): each round is one oracle call that added rows and one re-solve.
MAX_REACH_CUTS = 3
_add_reduce = np.add.reduce


@dataclass(frozen=True, slots=True)
class Correction:
    """Result of :func:`correct` (one chunk reset).

    Attributes
    ----------
    chunk : (k_exec, 7) array
        Rows to execute, in the input's layout (xyz m/step, rotation rad/step, gripper).
    alpha : float
        Pace factor used (1 = the policy's own pace).
    k_exec : int
        Rows in ``chunk`` (env steps to execute before the next policy query).
    deltas : (k_exec, 3) array
        Path offsets added to the warped chunk (m/step). For a projected or fallback
        result: the effective offsets, ``chunk[:, :3]`` minus the warped plan.
    residual : (3,) array
        ``v - (alpha-1) dp``: target motion left to the path channel (m/step). Under
        ``config.alpha_fixed`` the closed form's path channel keeps the *dynamic* pace's
        residual, ``v - t dp`` with the pace law's ``t`` (docs/derivation.md), and this
        field holds that one; a QP result holds it at the executed alpha.
    dp : (3,) array
        Representative planned per-step TCP displacement used (m/step).
    mode_used : str
        ``"closed"``, ``"qp"``, ``"identity"`` or ``"fallback"``.
    enabled_constraints : tuple of str
    active_constraints : tuple of str
        Enabled constraints at their bound on the returned chunk (within 1e-7).
    status : str
        ``"ok"``; ``"projected"`` (the solver's answer was clipped onto the box
        constraints: solver tolerance or the warp's nonlinearity); ``"fallback"``
        (solver failed, the projected closed form satisfies every constraint);
        ``"unsatisfiable"`` (no chunk meets every enabled constraint: the least unsafe
        one is returned, ``fallback_reason`` says which constraint). With zero target
        motion and an input chunk that breaks a constraint, ``fallback_reason`` starts
        with ``"input chunk violates ..."``.
    solver_status : str or None
        The backend's status of the last solve (None: no solve).
    iterations : int
        Solver iterations summed over the solves of this call.
    time_s : float
        Wall time of the call (s).
    fallback_reason : str or None
    time_limit_exceeded : bool
        A solve of this call converged but took longer than
        ``config.solver_time_limit_s``. Its solution is used (it is optimal); the flag
        lets a caller with a real-time budget see the overrun. Never a fallback.
    bypass_reason : str or None
        Why the chunk was passed through unchanged (``identity`` callers: gates).
    reach_cuts : int
        Cut rounds of the reachability cut oracle in this call (``reach_rows``' third
        entry; 0 without one, or when its first check passed). ``time_s`` and
        ``iterations`` include every round.
    """

    chunk: np.ndarray
    alpha: float
    k_exec: int
    deltas: np.ndarray
    residual: np.ndarray
    dp: np.ndarray
    mode_used: str
    enabled_constraints: tuple[str, ...]
    active_constraints: tuple[str, ...]
    status: str
    solver_status: str | None
    iterations: int
    time_s: float
    fallback_reason: str | None
    bypass_reason: str | None
    time_limit_exceeded: bool = False
    reach_cuts: int = 0


@dataclass(frozen=True, slots=True)
class BatchCorrection:
    """Result of :func:`correct_batch` (closed form, ``B`` chunks).

    Attributes
    ----------
    chunk : (B, n_max, 7) array
        Rows to execute; rows ``>= k_exec[b]`` are zero padding.
    k_exec : (B,) int array
    alpha : (B,) array
    deltas : (B, n_max, 3) array (m/step), zero-padded
    residual : (B, 3) array (m/step)
    dp : (B, 3) array (m/step)
    time_s : float
        Wall time of the whole batch (s).
    """

    chunk: np.ndarray
    k_exec: np.ndarray
    alpha: np.ndarray
    deltas: np.ndarray
    residual: np.ndarray
    dp: np.ndarray
    time_s: float


#: ``Correction`` by keyword at the cost of a positional call (ppc_opt.records).
_new_correction = keyword_factory(Correction)

#: What ``mode`` accepts.
Mode = Literal["closed", "qp", "auto"]


# ---------------------------------------------------------------------------
# Public API


def identity(chunk: np.ndarray, config: PPCConfig | None = None, *, kexec_cap: int | None = None,
             reason: str | None = None) -> Correction:
    """Pass a chunk through unchanged: its first ``K_exec(alpha=1)`` rows, bit for bit.

    Used by the stateful wrapper's gates (SPEC §4) and by :func:`correct` when the
    target does not move.

    Parameters
    ----------
    chunk : (T_policy, 7) array
    config : PPCConfig, optional
    kexec_cap : int, optional
        Upper bound on the rows returned (the latch's ``T//4``).
    reason : str, optional
        Recorded as ``bypass_reason``.
    """
    t0 = perf_counter()
    cfg = DEFAULT_CONFIG if config is None else config
    ctx = context(cfg)
    chunk = check_chunk(chunk, ctx.T)
    if kexec_cap is not None:
        kexec_cap = check_cap(kexec_cap)
    dp = _add_reduce(chunk[: ctx.K, :3], axis=0) / ctx.K
    return _identity(chunk, ctx, kexec_cap, dp, np.zeros(3), reason, t0)


def _identity(chunk, ctx, kexec_cap, dp, residual, reason, t0, enabled=_EMPTY) -> Correction:
    n = k_exec(1.0, ctx.T, ctx.K, ctx.H, kexec_cap)
    return _new_correction(
        chunk=chunk[:n].copy(), alpha=1.0, k_exec=n, deltas=np.zeros((n, 3)), residual=residual, dp=dp,
        mode_used="identity", enabled_constraints=enabled, active_constraints=_EMPTY, status="ok",
        solver_status=None, iterations=0, time_s=perf_counter() - t0, fallback_reason=None, bypass_reason=reason)


def correct(
    chunk: np.ndarray,
    v: np.ndarray,
    *,
    mode: Mode = "closed",
    accel: np.ndarray | None = None,
    dp: np.ndarray | None = None,
    tcp: np.ndarray | None = None,
    jacobian: np.ndarray | None = None,
    reach_rows: tuple[np.ndarray, np.ndarray] | None = None,
    config: PPCConfig | None = None,
) -> Correction:
    """Correct one action chunk for a moving target (SPEC §1-§5).

    Parameters
    ----------
    chunk : (T_policy, 7) array
        Policy chunk: xyz (m/step, world frame), axis-angle rotation (rad/step),
        gripper. ``T_policy >= config.T``; only the first ``T`` rows are used.
    v : (3,) array
        Target displacement per env step (m/step); capped to ``v_max_mps*dt_s``.
    mode : {"closed", "qp", "auto"}
        See the module docstring.
    accel : (3,) array, optional
        Target acceleration (m/step^2); used unless ``config.second_order == "off"``.
    dp : (3,) array, optional
        Realised per-step TCP displacement (m/step); None: mean of the chunk's first
        ``K`` xyz rows.
    tcp : (3,) array, optional
        Current TCP position (m, world frame). Giving it switches the ``workspace``
        constraint on (qp/auto, default constraints): every cumulative waypoint
        ``tcp + sum u`` stays in the workspace box.
    jacobian : (3, n_joints) array, optional
        TCP position Jacobian ``J_pos`` at the current joint state (m/rad, e.g. from
        Pinocchio; ``ppc_opt`` knows no robot). Giving it switches the
        ``joint_velocity`` constraint on (qp/auto, default constraints):
        ``|pinv(J_pos) u_k| <= qdot_max * dt`` per step. It is the only way in for
        that constraint; ``ppc_opt`` takes no joint state.
    reach_rows : (A (m, 3), b (m,)) pair of arrays, optional
        Reachability rows ``A p_j <= b`` (m) on every executed TCP waypoint
        ``p_j = tcp + u_0 + .. + u_{j-1}``, j = 1..k_exec, built by the caller from its
        robot model at the current joint state (e.g. an inner polytope of the reachable
        set: ``movebench.robot.reachability``; ``ppc_opt`` knows no robot). Needs
        ``tcp``. Giving it switches the ``reachability`` constraint on (qp/auto,
        default constraints); zero rows enable it with nothing to enforce.
        ``(A, b, cut)`` adds a cut oracle for an exact model the rows only
        approximate: ``cut(waypoints (k_exec, 3) m) -> (A_c (c, 3), b_c (c,))``, the
        rows to add because a waypoint fails the model (``c = 0``: all pass). The
        returned chunk's waypoints are checked; on ``c > 0`` the rows are appended and
        the correction re-run, at most ``MAX_REACH_CUTS`` times (``reach_cuts``); still
        rejected after that: status ``"unsatisfiable"``. A chunk ``cut`` accepts at
        once is returned exactly as with ``(A, b)``.
    config : PPCConfig, optional
        Paper defaults when None.

    Returns
    -------
    Correction
        ``enabled_constraints`` lists what this call enforced, ``active_constraints``
        those at their bound on the returned chunk.

    Raises
    ------
    PPCInputError
        Naming the argument, for any invalid input or config.
    solvers.InvalidProblemError, and any other exception from the backend
        A malformed QP or a programming error (never turned into a fallback).

    Notes
    -----
    Which constraints a call enables (``config.constraints == "default"``):

    ========== ======================================================================
    mode       enabled
    ========== ======================================================================
    closed     ``pace_floor``, ``chunk_budget``: the closed form clamps alpha to
               ``[1, T/K]`` and applies nothing else, whatever ``tcp`` /
               ``jacobian`` say (they are validated, not used).
    qp, auto   ``pace_floor``, ``chunk_budget``, ``vmax`` always (they need no data);
               ``workspace`` when ``tcp`` is given (it needs the start point);
               ``joint_velocity`` when ``jacobian`` is given (it needs the map from
               TCP steps to joint increments); ``reachability`` when ``reach_rows``
               is given.
    ========== ======================================================================

    An explicit ``config.constraints`` tuple enables exactly those names in qp/auto
    and then requires the data they need (``PPCInputError`` naming ``tcp``,
    ``jacobian`` or ``reach_rows`` otherwise).
    """
    return _correct(chunk, v, mode=mode, accel=accel, dp=dp, tcp=tcp, jacobian=jacobian, config=config,
                    reach_rows=reach_rows)


def _correct(
    chunk: np.ndarray,
    v: np.ndarray,
    *,
    mode: Mode = "closed",
    accel: np.ndarray | None = None,
    dp: np.ndarray | None = None,
    tcp: np.ndarray | None = None,
    jacobian: np.ndarray | None = None,
    config: PPCConfig | None = None,
    lam: float | None = None,
    kexec_cap: int | None = None,
    alpha_filter: Callable[[float], float] | None = None,
    lead_steps: float = 0.0,
    solver: Backend | None = None,
    reach_rows: tuple[np.ndarray, np.ndarray] | None = None,
) -> Correction:
    """:func:`correct` plus the stateful wrapper's plumbing (called by :class:`ppc_opt.PPC`).

    Parameters
    ----------
    chunk, v, mode, accel, dp, tcp, jacobian, config, reach_rows
        As :func:`correct`.
    lam : float, optional
        Path-effort weight overriding ``config.lam`` (the wrapper's ``config.lam/K_kal``).
    kexec_cap : int, optional
        Upper bound on ``K_exec`` (the latch's ``T//4``).
    alpha_filter : callable, optional
        ``alpha -> alpha`` (the wrapper's Kalman filter), called once; the QP then
        keeps that alpha fixed and optimises the path channel. Not called when the
        target is static (the bit-for-bit identity path).
    lead_steps : float
        Env steps between the observation the chunk was planned from and the start of
        its execution (inference latency, >= 0): the target is led by as much
        (docs/derivation.md; for ``second_order="paper"`` the printed formulas extended
        under their own assumption, "Latency lead under second_order='paper'").
    solver : solvers.Backend, optional
        The QP backend instance (a ``PPC`` passes its own); None: one instance per
        backend name shared by every call without one.
    """
    t0 = perf_counter()
    if reach_rows is not None and mode != "closed":
        cut = check_reach_cut(reach_rows)
        if cut is not None:
            # The same call with the plain rows, then cut rounds (every argument as given).
            return _cut_loop(cut, reach_rows, t0, alpha_filter, dict(
                chunk=chunk, v=v, mode=mode, accel=accel, dp=dp, tcp=tcp, jacobian=jacobian, config=config,
                lam=lam, kexec_cap=kexec_cap, lead_steps=lead_steps, solver=solver))
    cfg = DEFAULT_CONFIG if config is None else config
    ctx = context(cfg)
    T = ctx.T
    chunk = check_chunk(chunk, T)
    if type(v) is not np.ndarray or v.dtype != np.float64 or v.shape != (3,):
        v = check_vec3("v", v, "m/step")
    nv2 = float(v @ v)
    if not math.isfinite(nv2):               # NaN/inf (or |v| > 1e154: also not a target motion)
        raise PPCInputError("v", "finite values in m/step", v.tolist())
    if mode not in MODES:
        raise PPCInputError("mode", f"one of {MODES}", repr(mode))
    if accel is not None:
        accel = check_vec3("accel", accel, "m/step^2")
        if cfg.second_order == "off" or not accel.any():
            accel = None
    if lam is not None:
        lam = check_lam(lam)
    if kexec_cap is not None:
        kexec_cap = check_cap(kexec_cap)
    if lead_steps:
        lead_steps = check_lead(lead_steps)
    if dp is None:
        if ctx.K == 2:                                           # the default: two rows, one op
            dp = (chunk[0, :3] + chunk[1, :3]) * 0.5
        else:
            dp = _add_reduce(chunk[: ctx.K, :3], axis=0) / ctx.K # = mean, without its overhead
    else:
        dp = check_vec3("dp", dp, "m/step").copy()  # the record must not share the caller's buffer
    if tcp is not None:
        tcp = check_vec3("tcp", tcp, "m")
    if jacobian is not None:
        jacobian = check_jacobian(jacobian, cfg)
    if reach_rows is not None:
        reach_rows = check_reach_rows(reach_rows, tcp)
    reach = None
    if mode != "closed":
        names = resolve_constraints(ctx, tcp, jacobian, reach_rows)
        if reach_rows is not None and "reachability" in names:
            reach = reach_rows
        if solver is None:                                       # PPC checked its own at construction
            solver = backend(cfg.backend)
    else:
        names = _CLAMPS

    if nv2 > ctx.vcap2:
        v = v * (ctx.vcap / math.sqrt(nv2))
    if accel is None and nv2 == 0.0:
        if mode == "closed":
            return _identity(chunk, ctx, kexec_cap, dp, v.copy(), None, t0, names)
        return _static(chunk, ctx, kexec_cap, dp, v, t0, names, tcp, jacobian, lam, solver, reach)

    cf = solve_closed(dp, v, accel, cfg, lam=lam, kexec_cap=kexec_cap, alpha_filter=alpha_filter,
                      lead_steps=lead_steps)
    if mode == "closed":
        out = warp_chunk(chunk, cf.alpha, cf.n, cf.deltas, T)
        return _closed(out, cf, dp, names, _clamps_active(cf, ctx), t0)

    assert solver is not None                                    # set above for qp / auto
    jp = pinv_position_jacobian(jacobian) if jacobian is not None and "joint_velocity" in names else None
    norm = vmax_norm(solver)
    if mode == "auto" and _closed_is_qp_optimum(cf, ctx, names):
        out = warp_chunk(chunk, cf.alpha, cf.n, cf.deltas, T)
        margins = constraint_margins(out[:, :3], tcp, jp, cfg, names, vmax_norm=norm, reach_rows=reach)
        if not margins or max(margins.values()) <= FEAS_TOL:
            active = tuple(k for k, m in margins.items() if m >= -ACTIVE_TOL) + _clamps_active(cf, ctx)
            return _closed(out, cf, dp, names, active, t0)
    # A filtered or fixed alpha (config.alpha_fixed) is pinned: the QP optimises the path at it.
    return _solve_qp(solver, chunk, v, accel, dp, tcp, jp, cfg, ctx, names, lam, kexec_cap, cf,
                     alpha_filter is not None or cfg.alpha_fixed is not None, t0, norm, lead_steps, reach)


def _cut_loop(cut: Callable[[np.ndarray], object], reach_rows: tuple, t0: float,
              alpha_filter: Callable[[float], float] | None, kw: dict) -> Correction:
    """The reachability cutting-plane loop (docs/derivation.md "Reachability").

    Round 0 is the plain correction with ``rows``; each further round appends the rows
    ``cut`` returned for the previous chunk's waypoints and corrects again. The
    wrapper's alpha filter is stateful: it is called once, its answer reused (every
    round sees the same closed-form alpha).
    """
    if alpha_filter is not None:
        memo: list[float] = []

        def once(alpha: float) -> float:
            if not memo:
                memo.append(alpha_filter(alpha))
            return memo[0]
        kw["alpha_filter"] = once
    out = _correct(**kw, reach_rows=(reach_rows[0], reach_rows[1]))      # validates every argument
    if "reachability" not in out.enabled_constraints:
        return out
    A, b = check_reach_rows(reach_rows, kw["tcp"])
    tcp = check_vec3("tcp", kw["tcp"], "m")
    iterations = out.iterations
    overrun = out.time_limit_exceeded
    cuts = 0
    while True:
        way = tcp + np.cumsum(out.chunk[:, :3], axis=0)
        Ac, bc = check_cut_rows(cut(way))
        if Ac.shape[0] == 0:
            break
        if cuts == MAX_REACH_CUTS:
            why = (f"reachability: the cut oracle still rejects the waypoints after {cuts} cuts "
                   "(the last round's chunk returned)")
            reason = why if out.fallback_reason is None else f"{out.fallback_reason}; {why}"
            out = replace(out, status="unsatisfiable", fallback_reason=reason)
            break
        cuts += 1
        A = np.concatenate([A, Ac])
        b = np.concatenate([b, bc])
        out = _correct(**kw, reach_rows=(A, b))
        iterations += out.iterations
        overrun = overrun or out.time_limit_exceeded   # any round's solve past the limit
    return replace(out, iterations=iterations, time_s=perf_counter() - t0, reach_cuts=cuts,
                   time_limit_exceeded=overrun)


def _closed(out: np.ndarray, cf: ClosedForm, dp: np.ndarray, names: tuple[str, ...], active: tuple[str, ...],
            t0: float) -> Correction:
    return _new_correction(
        chunk=out, alpha=cf.alpha, k_exec=cf.n, deltas=cf.deltas, residual=cf.residual, dp=dp, mode_used="closed",
        enabled_constraints=names, active_constraints=active, status="ok", solver_status=None, iterations=0,
        time_s=perf_counter() - t0, fallback_reason=None, bypass_reason=None)


def _clamps_active(cf: ClosedForm, ctx: Context) -> tuple[str, ...]:
    """The pace bound the closed form clamped alpha to (``alpha_raw`` outside ``[1, T/K]``
    and alpha at that bound: a filtered alpha elsewhere is not held by it)."""
    if cf.alpha_raw < 1.0 and cf.alpha == 1.0:
        return ("pace_floor",)
    if cf.alpha_raw > ctx.alpha_max and cf.alpha == ctx.alpha_max:
        return ("chunk_budget",)
    return _EMPTY


def _closed_is_qp_optimum(cf, ctx: Context, names: tuple[str, ...]) -> bool:
    """The closed form clamps alpha to [1, T/K]: optimal only if those bounds are enabled when hit."""
    if cf.alpha_raw < 1.0 and cf.alpha == 1.0 and "pace_floor" not in names:
        return False
    if cf.alpha_raw > ctx.alpha_max and "chunk_budget" not in names:
        return False
    return True


def _static(chunk, ctx, kexec_cap, dp, v, t0, names, tcp, jacobian, lam, solver, reach=None) -> Correction:
    """Zero target motion in qp/auto: the input rows unchanged when they meet every enabled
    constraint (bit for bit); otherwise the closest chunk that does (the QP with alpha = 1
    and the target at rest: its cost is the deviation from the plan), status from the QP."""
    n = k_exec(1.0, ctx.T, ctx.K, ctx.H, kexec_cap)
    jp = pinv_position_jacobian(jacobian) if "joint_velocity" in names else None
    norm = vmax_norm(solver)
    margins = constraint_margins(chunk[:n, :3], tcp, jp, ctx.cfg, names, alpha=1.0, vmax_norm=norm,
                                 reach_rows=reach)
    bad = [k for k, m in margins.items() if m > FEAS_TOL]
    if bad:
        cf = solve_closed(dp, v, None, ctx.cfg, lam=lam, kexec_cap=kexec_cap)
        out = _solve_qp(solver, chunk, v, None, dp, tcp, jp, ctx.cfg, ctx, names, lam, kexec_cap, cf, True, t0,
                        norm, reach=reach)
        why = f"input chunk violates {', '.join(bad)}"
        reason = why if out.fallback_reason is None else f"{why}; {out.fallback_reason}"
        return replace(out, fallback_reason=reason)
    active = tuple(k for k, m in margins.items() if -ACTIVE_TOL <= m <= FEAS_TOL)
    return _new_correction(
        chunk=chunk[:n].copy(), alpha=1.0, k_exec=n, deltas=np.zeros((n, 3)), residual=v.copy(), dp=dp,
        mode_used="identity", enabled_constraints=names, active_constraints=active, status="ok",
        solver_status=None, iterations=0, time_s=perf_counter() - t0, fallback_reason=None, bypass_reason=None)


# ---------------------------------------------------------------------------
# The QP path (SPEC §5): solve, check the real chunk, re-solve at fixed alpha, project


class _Solves:
    """One correction's QP solves: runs them and accumulates what the record reports."""

    __slots__ = ("solver", "limit", "backend", "iterations", "status", "overrun")

    def __init__(self, solver: Backend, cfg: PPCConfig):
        self.solver = solver
        self.limit = cfg.solver_time_limit_s
        if self.limit is not None and self.limit < solver.min_time_limit_s:
            warnings.warn(f"backend {solver.name!r} needs up to {solver.min_time_limit_s:g} s per PPC problem; "
                          f"config.solver_time_limit_s = {self.limit:g} s stops most solves, which then fall "
                          "back to the projected closed form (set solver_time_limit_s=None to use its answers)",
                          RuntimeWarning, stacklevel=4)
        self.backend = cfg.backend
        self.iterations = 0
        self.status: str | None = None
        self.overrun = False

    def run(self, prob) -> np.ndarray | None:
        """``x`` of a solved problem, None for any other status the solver reports."""
        sol = self.solver.solve(prob.qp, time_limit_s=self.limit)
        self.iterations += sol.iterations
        self.status = sol.status
        if sol.status != "solved" or sol.x is None:      # solvers turns non-finite x into a status
            return None
        # A converged solve that overran its limit is kept (optimal), and flagged.
        self.overrun = self.overrun or sol.time_limit_exceeded
        return sol.x


def _solve_qp(solver, chunk, v, accel, dp, tcp, jp, cfg, ctx, names, lam, kexec_cap, cf, alpha_pinned, t0, norm,
              lead=0.0, reach=None):
    """SPEC §5 with a consistent window (docs/derivation.md "Consistent window").

    No try/except here (issue 8): a solver reports what it legitimately can (not
    converged, infeasible, an iteration or time limit, numerical trouble) as its
    status, and that leads to the safe fallback; a malformed problem
    (``solvers.InvalidProblemError``) or a programming error raises to the caller.
    """
    T, K, H = ctx.T, ctx.K, ctx.H
    xyz = chunk[:T, :3]
    cones = norm == "2"
    runs = _Solves(solver, cfg)

    def build(n: int, alpha_ref: float, fixed: bool):
        return build_problem(xyz, dp, v, accel, n, cfg, names, lam=lam, alpha_ref=alpha_ref, alpha_fixed=fixed,
                             tcp=tcp, jacobian_pinv=jp, with_cones=cones, lead_steps=lead, reach_rows=reach)

    def fail(what: str) -> Correction:
        return _fallback(chunk, cf, v, dp, tcp, jp, cfg, ctx, names, runs.status, runs.iterations,
                         f"solver {cfg.backend}{what}: {runs.status}", t0, norm, runs.overrun, reach)

    n = cf.n
    prob = build(n, cf.alpha, alpha_pinned)
    if prob.qp.n == 0:
        # Both channels fixed (use_delta=False and alpha fixed): nothing to optimise;
        # the chunk at alpha_ref is still made to meet the constraints.
        out = warp_chunk(chunk, prob.alpha_ref, n, np.zeros((n, 3)), T)
        margins = constraint_margins(out[:, :3], tcp, jp, cfg, names, vmax_norm=norm, reach_rows=reach)
        status = "ok"
        if margins and max(margins.values()) > FEAS_TOL:
            out, margins = _project(chunk, out, prob.alpha_ref, n, tcp, jp, cfg, names, norm, reach)
            status = "projected"
        deltas = out[:, :3] - warp_xyz(xyz, prob.alpha_ref, n)
        return _finish(out, prob.alpha_ref, n, deltas, v, dp, "qp", names, margins, status, None, 0, t0,
                       None, ctx)
    x = runs.run(prob)
    if x is None:
        return fail("")
    alpha, deltas = prob.decode(x)
    alpha = _clip_alpha(alpha, ctx, names)
    if prob.alpha_free:
        fn = k_exec(alpha, T, K, H, kexec_cap)
        if fn != n:
            # The constraints moved alpha out of the window's interval: the closed
            # form's window walk, one QP per window (closed_form.consistent_window).
            step = 1 if fn > n else -1
            for _ in range(T):
                m = n + step
                prob_m = build(m, alpha, False)
                x = runs.run(prob_m)
                if x is None:
                    return fail(f" (window {m})")
                alpha_m, deltas_m = prob_m.decode(x)
                alpha_m = _clip_alpha(alpha_m, ctx, names)
                fm = k_exec(alpha_m, T, K, H, kexec_cap)
                if fm == m:
                    n, alpha, deltas, prob = m, alpha_m, deltas_m, prob_m
                    break
                if (fm > m) != (step > 0):
                    # Both windows' optima lie across the boundary alpha = T/nb: the
                    # optimum over window nb's alphas is at that boundary (exact, fixed).
                    n = min(n, m)
                    alpha = T / n
                    prob = build(n, alpha, True)
                    x = runs.run(prob)
                    if x is None:
                        return fail(f" (window {n} at its boundary alpha)")
                    deltas = prob.decode(x)[1]
                    break
                n, alpha = m, alpha_m
    out = warp_chunk(chunk, alpha, n, deltas, T)
    margins = constraint_margins(out[:, :3], tcp, jp, cfg, names, vmax_norm=norm, reach_rows=reach)
    worst = max(margins.values()) if margins else -np.inf
    if worst > FEAS_TOL and prob.alpha_free and alpha != prob.alpha_ref:
        # The rows were linearised around the reference alpha; at the QP's alpha the
        # real chunk differs: re-solve d with alpha fixed (exact).
        prob = build(n, alpha, True)
        x = runs.run(prob)
        if x is None:
            return fail(" (re-solve at fixed alpha)")
        deltas = prob.decode(x)[1]
        out = warp_chunk(chunk, alpha, n, deltas, T)
        margins = constraint_margins(out[:, :3], tcp, jp, cfg, names, vmax_norm=norm, reach_rows=reach)
        worst = max(margins.values()) if margins else -np.inf
    status = "ok"
    if worst > FEAS_TOL:
        out, margins = _project(chunk, out, alpha, n, tcp, jp, cfg, names, norm, reach)
        status = "projected"
        deltas = out[:, :3] - warp_xyz(xyz, alpha, n)
    return _finish(out, alpha, n, deltas, v, dp, "qp", names, margins, status, runs.status, runs.iterations, t0,
                   None, ctx, runs.overrun)


def _clip_alpha(alpha: float, ctx: Context, names: tuple[str, ...]) -> float:
    """Remove solver-tolerance excursions past the enabled pace bounds."""
    if "pace_floor" in names and alpha < 1.0:
        alpha = 1.0
    if "chunk_budget" in names and alpha > ctx.alpha_max:
        alpha = ctx.alpha_max
    return alpha if alpha > 0.0 else 1.0


def _project(chunk, out, alpha, n, tcp, jp, cfg, names, norm, reach=None):
    steps = project_steps(out[:, :3], tcp, jp, cfg, names, vmax_norm=norm, reach_rows=reach)
    out = out.copy()
    out[:, :3] = steps
    return out, constraint_margins(steps, tcp, jp, cfg, names, vmax_norm=norm, reach_rows=reach)


def _fallback(chunk, cf, v, dp, tcp, jp, cfg, ctx, names, solver_status, iterations, reason, t0, norm,
              overrun=False, reach=None):
    """SPEC §5 safe fallback: the closed form projected onto the box constraints."""
    T = ctx.T
    alpha = min(max(cf.alpha, 1.0), ctx.alpha_max)
    n = cf.n
    out = warp_chunk(chunk, alpha, n, cf.deltas, T)
    out, margins = _project(chunk, out, alpha, n, tcp, jp, cfg, names, norm, reach)
    deltas = out[:, :3] - warp_xyz(chunk[:T, :3], alpha, n)
    return _finish(out, alpha, n, deltas, v, dp, "fallback", names, margins, "fallback", solver_status,
                   iterations, t0, reason, ctx, overrun)


def _finish(out, alpha, n, deltas, v, dp, mode_used, names, margins, status, solver_status, iterations, t0,
            reason, ctx, overrun=False) -> Correction:
    bad = [k for k, m in margins.items() if m > FEAS_TOL]
    if bad:
        status = "unsatisfiable"
        why = f"no chunk meets {', '.join(bad)} (e.g. the TCP starts outside the workspace)"
        reason = why if reason is None else f"{reason}; {why}"
    dpn2 = float(dp @ dp)
    pace_on = ctx.cfg.use_alpha and dpn2 > DP_EPS_M * DP_EPS_M
    active = [k for k, m in margins.items() if m >= -ACTIVE_TOL]
    if pace_on and "pace_floor" in names and alpha <= 1.0 + ACTIVE_TOL:
        active.append("pace_floor")
    if pace_on and "chunk_budget" in names and alpha >= ctx.alpha_max - ACTIVE_TOL:
        active.append("chunk_budget")
    t = alpha - 1.0 if pace_on else 0.0
    residual = v - t * dp
    return _new_correction(
        chunk=out, alpha=float(alpha), k_exec=int(n), deltas=deltas, residual=residual, dp=dp, mode_used=mode_used,
        enabled_constraints=names, active_constraints=tuple(active), status=status, solver_status=solver_status,
        iterations=int(iterations), time_s=perf_counter() - t0, fallback_reason=reason, bypass_reason=None,
        time_limit_exceeded=overrun)


# ---------------------------------------------------------------------------
# Batch (closed form, vectorised)


def correct_batch(
    chunks: np.ndarray,
    v: np.ndarray,
    *,
    accel: np.ndarray | None = None,
    dp: np.ndarray | None = None,
    config: PPCConfig | None = None,
    lam: float | None = None,
    kexec_cap: int | None = None,
) -> BatchCorrection:
    """Closed-form correction of ``B`` chunks at once (vectorised NumPy).

    Equals calling ``correct(chunks[b], v[b], accel=..., dp=..., mode="closed")`` for
    every ``b`` (rows past ``k_exec[b]`` are zero padding; with ``lam`` / ``kexec_cap``
    the wrapper-level ``_correct`` with the same arguments), including the consistent
    window of the second order (docs/derivation.md). NumPy arrays only: a torch user
    passes ``tensor.cpu().numpy()``.

    Parameters
    ----------
    chunks : (B, T_policy, 7) array
    v : (B, 3) array (m/step)
    accel : (B, 3) array, optional (m/step^2)
    dp : (B, 3) array, optional (m/step); None: mean of each chunk's first K xyz rows.
    config : PPCConfig, optional (one for the whole batch)
    lam : float, optional
    kexec_cap : int, optional

    Returns
    -------
    BatchCorrection
    """
    t0 = perf_counter()
    cfg = DEFAULT_CONFIG if config is None else config
    ctx = context(cfg)
    T = ctx.T
    expected = f"shape (B, T_policy >= {T}, 7) NumPy array in {CHUNK_UNITS}"
    if not isinstance(chunks, np.ndarray):
        raise PPCInputError("chunks", expected, type(chunks).__name__)
    chunks = np.asarray(chunks, dtype=float)
    if chunks.ndim != 3 or chunks.shape[2] != 7 or chunks.shape[1] < T or chunks.shape[0] < 1:
        raise PPCInputError("chunks", expected, chunks.shape)
    if not np.isfinite(chunks).all():
        raise PPCInputError("chunks", f"finite values {CHUNK_UNITS}", "NaN or inf")
    B = chunks.shape[0]
    v = check_batch_vec("v", v, B, "m/step")
    accel = None if accel is None else check_batch_vec("accel", accel, B, "m/step^2")
    if accel is not None and cfg.second_order == "off":
        accel = None
    dp = _add_reduce(chunks[:, : ctx.K, :3], axis=1) / ctx.K if dp is None else check_batch_vec("dp", dp, B, "m/step")
    if lam is not None:
        lam = check_lam(lam)
    if kexec_cap is not None:
        kexec_cap = check_cap(kexec_cap)
    nv = np.sqrt(np.einsum("bi,bi->b", v, v))
    over = nv > ctx.vcap
    if over.any():
        v = v.copy()
        v[over] *= (ctx.vcap / nv[over])[:, None]
    alpha, n, deltas, residual = solve_closed_batch(dp, v, accel, cfg, lam=lam, kexec_cap=kexec_cap)
    if accel is not None:
        static = ~(v.any(axis=1) | accel.any(axis=1))
    else:
        static = ~v.any(axis=1)
    if static.any():
        # Zero target motion: alpha = 1 and d = 0 exactly (SPEC §2 identity); the
        # closed form gives that already, this makes it independent of rounding.
        alpha[static] = 1.0
        deltas[static] = 0.0
    out = warp_batch(chunks, alpha, n, deltas, T)
    return BatchCorrection(chunk=out, k_exec=n, alpha=alpha, deltas=deltas, residual=residual, dp=dp,
                           time_s=perf_counter() - t0)
