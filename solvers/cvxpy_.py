"""CVXPY reference backend: a DPP problem solved by Clarabel at tight tolerance.

This is the ground truth the other backends are compared with (SPEC §5), not a
real-time solver (a DPP re-solve costs ~1.5-2.5 ms here). Per structure (shapes,
which bounds are finite, the cones) one ``cvxpy.Problem`` is built with
``cvxpy.Parameter`` for every number, so a re-solve only re-canonicalises the
parameter values.

``P`` enters as ``1/2 ||F x||^2`` with ``F = diag(sqrt(w)) V'`` from the
eigendecomposition ``P = V diag(w) V'`` (a quadratic form in a parameter matrix
is not DPP; a parameter times the variable is). With ``use_cones=True`` every
:class:`~solvers.problem.SecondOrderCone` of the problem is imposed exactly as
``||F_i x + g_i||_2 <= r_i`` and the linear rows labelled ``cone.replaces`` are
dropped (they are the polyhedral model the QP backends use instead);
``use_cones=False`` keeps the rows and ignores the cones, which makes the
problem identical to what the other backends solve.

Failures: ``cvxpy.error.SolverError`` from ``Problem.solve`` (CVXPY raises it
when Clarabel ends in ``NumericalError``, ``InsufficientProgress`` or
``Unsolved``) becomes ``"numerical_error"`` (after one retry at ``retry_tol``, as
for "AlmostSolved"); any other exception (a DCP/DPP
error, a bad Clarabel setting: ``TypeError``) raises. An optimal status without
a primal or dual value is ``"numerical_error"`` with ``extras["message"]``. A
``P`` with a clearly negative eigenvalue is ``"error"`` (the other backends'
"not convex"), not silently clipped.

Time limit: Clarabel's ``time_limit`` setting, checked once per interior-point
iteration; CVXPY's re-canonicalisation of the parameters (~1 ms) and the
unpacking of the solution are not bounded. Clarabel stopping on it comes back
as CVXPY's ``user_limit``, read as ``"time_limit"`` when fewer than ``max_iter``
iterations ran; ``x`` then holds the last interior-point iterate.
"""
from __future__ import annotations

import warnings
from typing import Any, ClassVar

import clarabel  # noqa: F401  (the solver; imported so a missing one is reported)
import cvxpy as cp
import numpy as np

from solvers.base import Backend, WarmStart, structure_key
from solvers.problem import QPProblem, QPSolution

#: CVXPY statuses -> ours (``user_limit`` is decided in ``_solve``; anything not
#: here, e.g. ``infeasible_or_unbounded``, is "numerical_error").
_STATUS = {
    cp.OPTIMAL: "solved",
    cp.OPTIMAL_INACCURATE: "numerical_error",
    cp.INFEASIBLE: "infeasible",
    cp.INFEASIBLE_INACCURATE: "infeasible",
    cp.UNBOUNDED: "error",
    cp.UNBOUNDED_INACCURATE: "error",
}


class _Workspace:
    """One parametrised ``cvxpy.Problem`` and its parameters (one per structure).

    A parameter or constraint is None when the structure has no such rows.
    """

    __slots__ = (
        "A",
        "F",
        "cone_cons",
        "cones",
        "cons_l",
        "cons_lb",
        "cons_u",
        "cons_ub",
        "dropped",
        "idx_lb",
        "idx_ub",
        "l",
        "lb",
        "problem",
        "q",
        "rows",
        "sel_l",
        "sel_u",
        "u",
        "ub",
        "x",
    )
    problem: cp.Problem
    x: cp.Variable
    F: cp.Parameter              # P = F'F
    q: cp.Parameter
    rows: np.ndarray             # kept rows of A (the others are replaced by cones)
    sel_u: np.ndarray            # kept rows with a finite upper / lower side
    sel_l: np.ndarray
    A: cp.Parameter | None
    u: cp.Parameter | None
    l: cp.Parameter | None
    idx_lb: np.ndarray           # variables with a finite lower / upper bound
    idx_ub: np.ndarray
    lb: cp.Parameter | None
    ub: cp.Parameter | None
    cons_u: cp.Constraint | None
    cons_l: cp.Constraint | None
    cons_lb: cp.Constraint | None
    cons_ub: cp.Constraint | None
    cones: list[tuple[cp.Parameter, cp.Parameter, cp.Parameter]]
    cone_cons: list[cp.Constraint]
    dropped: np.ndarray          # (m,) bool: rows dropped for a cone


#: An eigenvalue of P below -_PSD_TOL * max|eigenvalue| means P is not PSD (eigh's
#: own error is ~n * 1e-16 relative; smaller negative values are rounding, set to 0).
_PSD_TOL = 1e-9


def _factor(P: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, float, float]:
    """``F`` with ``F'F = P`` for a symmetric PSD ``P`` (tiny negative eigenvalues -> 0),
    ``P``'s smallest eigenvalue relative to its largest magnitude (< -_PSD_TOL: not
    PSD), and ``|f_free| = 1/2 q' P^+ q``, the magnitude of the unconstrained optimum's
    cost (over the eigenvalues above ``_PSD_TOL`` times the largest)."""
    w, V = np.linalg.eigh(0.5 * (P + P.T))
    scale = float(np.abs(w).max(initial=0.0))
    rel_min = float(w.min(initial=0.0)) / scale if scale > 0.0 else 0.0
    qv = V.T @ q
    pos = w > _PSD_TOL * scale
    f_free = 0.5 * float(np.sum(qv[pos] ** 2 / w[pos]))
    return np.sqrt(np.maximum(w, 0.0))[:, None] * V.T, rel_min, f_free


class CVXPYBackend(Backend):
    """CVXPY + Clarabel.

    Options
    -------
    use_cones : bool
        Impose ``problem.cones`` exactly (True, default) or use the linear rows.
    tol : float
        Clarabel's ``tol_gap_abs``, ``tol_gap_rel`` and ``tol_ktratio``. 1e-13:
        an objective-gap tolerance ``g`` leaves an error of order
        ``sqrt(g / lambda_min(P))`` in ``x``, and PPC objectives are tiny (mm-scale
        residuals). Measured on the 520 unconstrained PPC problems of the agreement
        test (|x| ~ 3e-3) against native DAQP (the exact optimum there): worst
        relative error 1.2e-6 at 1e-12 (over SPEC §5's 1e-6), 1.6e-7 at 1e-13, all
        520 solved, one more iteration (median 9 vs 8). 1e-14 (1.2e-8) made
        Clarabel end "AlmostSolved" on a 3-variable cone problem; 1e-13 solved it
        and 200 of 200 PPC cone problems.
    retry_tol : float or None
        When Clarabel ends short of ``tol`` ("AlmostSolved" -> CVXPY
        ``optimal_inaccurate``, or "InsufficientProgress" -> ``SolverError``), solve
        once more from scratch with the gap tolerances at ``retry_tol``; the result
        then stands on its own status (``extras["retry_tol"]``,
        ``extras["first_attempt"]`` record it). 1e-11: at 1e-13, 2 of 749 QPs of
        PPC cone problems ended "AlmostSolved" (1 of 749 at 1e-12, 0 at 1e-11).
        None: no retry.
        Clarabel's ``tol_feas`` (relative primal/dual feasibility). 1e-10: at 1e-12
        Clarabel ended "AlmostSolved" (``numerical_error`` here) on 2 of 60 PPC
        problems with exact cones and on a 3-variable cone test problem, with x
        already exact to 1e-13; at 1e-10 all were solved in the same iterations.
    max_iter : int
    cost_scale_max : float
        The objective handed to Clarabel is multiplied by
        ``c = min(cost_scale_max, max(1, 1 / |f_free|))`` (``|f_free| = 1/2 q'P^+ q``,
        the unconstrained optimum's cost) and the duals and objective are divided by
        ``c`` afterwards; the minimiser is the same. Where the constraints leave the
        scaled optimal cost ``|c f*|`` below 1/2, the problem is solved once more with
        ``c = min(cost_scale_max, 1 / |f*|)`` (``extras["first_cost_scale"]``; 5 % of
        the recorded PPC problems). Why: Clarabel's gap test is ``gap_abs <
        tol_gap_abs`` or ``gap_abs / max(1, min(|pcost|, |dcost|)) < tol_gap_rel``, so
        on a cost below 1 it is an absolute 1e-13 on the cost, which leaves ``|x - x*|``
        up to ``sqrt(2 gap / lambda_min(P))``: on 19 near-static PPC problems (|x|
        1e-7..1e-6, cost 1e-13..1e-9) x was 1e-8..8e-8 off the exact optimum (up to
        7.8 x the 1e-8 row), and on one with cost 0.16 (scaled 0.17 by the first pass),
        1.4 x. With both passes all 8661 feasible recorded PPC problems of two corpora
        are within the row (docs/solvers.md). 1e4: a large ``c`` over-scales where
        ``|f_free|`` is far below the constrained cost (problem 2178: ``|f_free| <
        1e-6``, cost 3.5e-5): at 1e6 and 1e8 Clarabel ended "AlmostSolved" there, also
        on the 1e-11 retry (``numerical_error``); unbounded (``c`` up to 2e12) it failed
        ("InsufficientProgress") on 1 of the 19; at 1e4 all are solved. 1 switches the
        scaling off.
    solver_options : dict
        Further Clarabel settings, passed through ``Problem.solve``.
    """

    name = "cvxpy"
    supports_cones = True
    # Re-canonicalisation plus Clarabel: 9 / 14 / 79 ms (P10 / median / P90) of wall time
    # per PPC problem on the idle 2-core machine (docs/solvers.md).
    min_time_limit_s = 0.1
    defaults: ClassVar[dict[str, Any]] = {
        "use_cones": True, "tol": 1e-13, "retry_tol": 1e-11, "tol_feas": 1e-10,
        "max_iter": 200, "cost_scale_max": 1e4, "solver_options": {},
    }

    def _dropped(self, problem: QPProblem) -> np.ndarray:
        dropped = np.zeros(problem.m, dtype=bool)
        if self.options["use_cones"] and problem.cones and problem.row_labels:
            labels = np.asarray(problem.row_labels, dtype=object)
            for cone in problem.cones:
                dropped |= labels == cone.replaces
        return dropped

    def _key(self, problem: QPProblem) -> Any:
        def fin(v: np.ndarray | None) -> bytes | None:
            return None if v is None else np.isfinite(v).tobytes()

        cones = (tuple(c.F.shape for c in problem.cones)
                 if self.options["use_cones"] else ())
        return (structure_key(problem), fin(problem.l), fin(problem.u), fin(problem.lb),
                fin(problem.ub), cones, self._dropped(problem).tobytes())

    def _build(self, problem: QPProblem, previous: Any) -> _Workspace:
        n = problem.n
        ws = _Workspace()
        ws.dropped = self._dropped(problem)
        keep = ~ws.dropped
        ws.x = x = cp.Variable(n)
        ws.F = cp.Parameter((n, n))
        ws.q = cp.Parameter(n)
        constraints = []
        # One auxiliary v = A x (rows kept) so that A appears once as a parameter;
        # then v is bounded on its finite sides. Canonicalising A twice (as
        # A x <= u and A x >= l) was 4x slower and less accurate here.
        ws.rows = np.flatnonzero(keep)
        fin_u = np.isfinite(problem.u[ws.rows])
        fin_l = np.isfinite(problem.l[ws.rows])
        ws.sel_u, ws.sel_l = np.flatnonzero(fin_u), np.flatnonzero(fin_l)
        ws.cons_u = ws.cons_l = ws.cons_lb = ws.cons_ub = None
        ws.A = ws.u = ws.l = ws.lb = ws.ub = None
        if ws.rows.size and (ws.sel_u.size or ws.sel_l.size):
            ws.A = cp.Parameter((ws.rows.size, n))
            v = cp.Variable(ws.rows.size)
            constraints.append(v == ws.A @ x)
            if ws.sel_u.size:
                ws.u = cp.Parameter(ws.sel_u.size)
                ws.cons_u = v[ws.sel_u] <= ws.u
                constraints.append(ws.cons_u)
            if ws.sel_l.size:
                ws.l = cp.Parameter(ws.sel_l.size)
                ws.cons_l = v[ws.sel_l] >= ws.l
                constraints.append(ws.cons_l)
        ws.idx_lb = (np.zeros(0, dtype=int) if problem.lb is None
                     else np.flatnonzero(np.isfinite(problem.lb)))
        ws.idx_ub = (np.zeros(0, dtype=int) if problem.ub is None
                     else np.flatnonzero(np.isfinite(problem.ub)))
        if ws.idx_lb.size:
            ws.lb = cp.Parameter(ws.idx_lb.size)
            ws.cons_lb = x[ws.idx_lb] >= ws.lb
            constraints.append(ws.cons_lb)
        if ws.idx_ub.size:
            ws.ub = cp.Parameter(ws.idx_ub.size)
            ws.cons_ub = x[ws.idx_ub] <= ws.ub
            constraints.append(ws.cons_ub)
        ws.cones = []
        ws.cone_cons = []
        if self.options["use_cones"]:
            for cone in problem.cones:
                F = cp.Parameter(cone.F.shape)
                g = cp.Parameter(cone.g.shape)
                r = cp.Parameter(nonneg=True)
                con = cp.norm(F @ x + g, 2) <= r
                ws.cones.append((F, g, r))
                ws.cone_cons.append(con)
                constraints.append(con)
        objective = cp.Minimize(0.5 * cp.sum_squares(ws.F @ x) + ws.q @ x)
        ws.problem = cp.Problem(objective, constraints)
        return ws

    def _clarabel(self, ws: _Workspace, tol: float, time_limit_s: float | None) -> str | None:
        """Solve ``ws.problem`` with Clarabel at gap tolerance ``tol``; the ``repr`` of
        CVXPY's ``SolverError`` if it raised one, else None (status in ``ws.problem``)."""
        settings = {"tol_gap_abs": tol, "tol_gap_rel": tol,
                    "tol_feas": self.options["tol_feas"],
                    "tol_ktratio": tol, "max_iter": self.options["max_iter"],
                    **self.options["solver_options"]}
        settings["time_limit"] = float("inf") if time_limit_s is None else float(time_limit_s)
        try:
            with warnings.catch_warnings():
                # "Solution may be inaccurate": reported as a status instead.
                warnings.simplefilter("ignore", UserWarning)
                # warm_start=False: a fresh Clarabel solver every time. CVXPY's default
                # updates its cached solver in place, which made the answer depend on
                # the workspace's history (4.8e-13 off a fresh solve of the same problem).
                ws.problem.solve(solver=cp.CLARABEL, warm_start=False, **settings)
        except cp.error.SolverError as exc:
            return repr(exc)
        return None

    @staticmethod
    def _scale_cost(ws: _Workspace, F: np.ndarray, q: np.ndarray, c: float) -> None:
        """Set the objective parameters to ``c (1/2 x'Px + q'x)`` (``F'F = P``)."""
        ws.F.value = F if c == 1.0 else np.sqrt(c) * F
        ws.q.value = q if c == 1.0 else c * q

    def _solve(self, ws: _Workspace, problem: QPProblem, warm_start: WarmStart,
               time_limit_s: float | None) -> QPSolution:
        F, rel_min, f_free = _factor(problem.P, problem.q)
        if rel_min < -_PSD_TOL:
            return QPSolution("error", None, extras={
                "message": f"P is not positive semidefinite (smallest eigenvalue "
                           f"{rel_min:.3e} x the largest magnitude)"})
        # Cost scaling (see the option): c f(x) has the same minimiser, and Clarabel's
        # absolute gap test on it is relative to f's own scale.
        cap = float(self.options["cost_scale_max"])
        c = 1.0 if cap <= 1.0 else cap if f_free * cap <= 1.0 else max(1.0, 1.0 / f_free)
        self._scale_cost(ws, F, problem.q, c)
        if ws.A is not None:
            ws.A.value = problem.A[ws.rows]
        if ws.u is not None:
            ws.u.value = problem.u[ws.rows[ws.sel_u]]
        if ws.l is not None:
            ws.l.value = problem.l[ws.rows[ws.sel_l]]
        # (problem.lb / ub are not None whenever the workspace has the parameter: the
        # structure key includes which bounds are finite.)
        if ws.lb is not None and problem.lb is not None:
            ws.lb.value = problem.lb[ws.idx_lb]
        if ws.ub is not None and problem.ub is not None:
            ws.ub.value = problem.ub[ws.idx_ub]
        for (F_c, g_c, r_c), cone in zip(ws.cones, problem.cones):
            F_c.value, g_c.value, r_c.value = cone.F, cone.g, float(cone.r)
        tol, retry_tol = self.options["tol"], self.options["retry_tol"]
        failure = self._clarabel(ws, tol, time_limit_s)
        extras: dict[str, Any] = {"dropped_rows": int(ws.dropped.sum())}
        if failure is None and ws.problem.status == cp.OPTIMAL and c < cap:
            # The scale came from the unconstrained optimum; where the constraints leave
            # the scaled cost |c f*| below 1/2, Clarabel's gap test was absolute there and
            # more than twice looser than relative: once more with c f* = 1 (within the
            # cap). (Below 1 instead of 1/2: 36 % of the PPC problems would be solved
            # twice, 5 % at 1/2.) If that attempt does not end optimal, the first one is
            # repeated (same result: a fresh solver).
            f_scaled = abs(float(ws.problem.value))
            c2 = min(cap, c / f_scaled) if f_scaled > 0.0 else cap
            if f_scaled < 0.5 and c2 > c:
                extras["first_cost_scale"] = c
                self._scale_cost(ws, F, problem.q, c2)
                again = self._clarabel(ws, tol, time_limit_s)
                if again is None and ws.problem.status == cp.OPTIMAL:
                    c = c2
                else:
                    extras["rescaled_attempt"] = again or ws.problem.status
                    self._scale_cost(ws, F, problem.q, c)
                    failure = self._clarabel(ws, tol, time_limit_s)
        extras["cost_scale"] = c
        if (failure is not None or ws.problem.status == cp.OPTIMAL_INACCURATE) and (
                retry_tol is not None and retry_tol > tol):
            # Clarabel ran out of progress short of the tight gap ("AlmostSolved" or
            # "InsufficientProgress"): once more from scratch at the looser gap.
            extras["first_attempt"] = failure or ws.problem.status
            extras["retry_tol"] = retry_tol
            failure = self._clarabel(ws, retry_tol, time_limit_s)
        if failure is not None:
            extras["exception"] = failure
            return QPSolution("numerical_error", None, extras=extras)
        stats = ws.problem.solver_stats
        raw = ws.problem.status
        iterations = int(stats.num_iters or 0) if stats is not None else 0
        extras["status"] = raw
        if raw == cp.USER_LIMIT:  # Clarabel stopped on iterations or on time
            stopped_early = iterations < self.options["max_iter"]
            status = "time_limit" if time_limit_s is not None and stopped_early else "max_iter"
        else:
            status = _STATUS.get(raw, "numerical_error")
        if status in ("infeasible", "error"):
            return QPSolution(status, None, iterations=iterations, extras=extras)
        x = ws.x.value
        if status != "solved":  # max_iter / time_limit / numerical_error: last iterate
            return QPSolution(status, None if x is None else np.array(x),
                              iterations=iterations, extras=extras)
        values = {"x": x}
        values.update({c: getattr(ws, c).dual_value
                       for c in ("cons_u", "cons_l", "cons_lb", "cons_ub")
                       if getattr(ws, c) is not None})
        values.update({f"cone_cons[{i}]": c.dual_value for i, c in enumerate(ws.cone_cons)})
        missing = [name for name, value in values.items() if value is None]
        if missing:
            # CVXPY said optimal but left values unset: not a solution to hand on.
            extras["message"] = (f"cvxpy status {raw!r} without a value for "
                                 f"{', '.join(missing)}")
            return QPSolution("numerical_error", None, iterations=iterations, extras=extras)
        # Duals and cost of the scaled problem, divided by c: those of the problem itself.
        y = np.zeros(problem.m)
        if ws.cons_u is not None:
            y[ws.rows[ws.sel_u]] += ws.cons_u.dual_value / c
        if ws.cons_l is not None:
            y[ws.rows[ws.sel_l]] -= ws.cons_l.dual_value / c
        z = None
        if problem.lb is not None or problem.ub is not None:
            z = np.zeros(problem.n)
            if ws.cons_ub is not None:
                z[ws.idx_ub] += ws.cons_ub.dual_value / c
            if ws.cons_lb is not None:
                z[ws.idx_lb] -= ws.cons_lb.dual_value / c
        if ws.cone_cons:
            extras["cone_duals"] = [float(np.atleast_1d(con.dual_value)[0]) / c for con in ws.cone_cons]
        return QPSolution(status, np.array(x), y=y, z=z,
                          objective=float(ws.problem.value) / c, iterations=iterations,
                          extras=extras)
