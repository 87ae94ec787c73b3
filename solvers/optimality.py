"""Residual optimality check of a candidate QP solution (no solver needed).

The same three numbers as qpsolvers' ``Solution.is_optimal``: primal residual
(constraint violation), dual residual (stationarity of the Lagrangian) and
duality gap, in the sign convention of OSQP: ``y_i > 0`` when row ``i`` is at
its upper bound, ``y_i < 0`` at its lower bound, so that at the optimum
``P x + q + A' y + z = 0``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solvers.problem import QPProblem


@dataclass(frozen=True)
class Optimality:
    """Residuals of a candidate ``(x, y, z)``.

    Attributes
    ----------
    primal_residual : float
        Largest violation of ``l <= A x <= u`` and ``lb <= x <= ub`` (0 if none).
    dual_residual : float or None
        ``||P x + q + A' y + z||_inf``; None when the duals were not given.
    duality_gap : float or None
        ``|x'Px + q'x + u'y+ - l'y- + ub'z+ - lb'z-|`` with ``y+ = max(y, 0)``,
        ``y- = max(-y, 0)``; None when the duals were not given.
    objective : float
        ``1/2 x'Px + q'x``.
    """

    primal_residual: float
    dual_residual: float | None
    duality_gap: float | None
    objective: float

    def is_optimal(self, tol: float) -> bool:
        """All available residuals are ``<= tol``."""
        return all(r is None or r <= tol
                   for r in (self.primal_residual, self.dual_residual, self.duality_gap))


def _support(lo: np.ndarray, hi: np.ndarray, dual: np.ndarray) -> float:
    """``hi'max(dual,0) - lo'max(-dual,0)``, skipping infinite sides with zero dual."""
    pos = np.maximum(dual, 0.0)
    neg = np.maximum(-dual, 0.0)
    up = np.where(pos > 0, hi, 0.0)
    dn = np.where(neg > 0, lo, 0.0)
    return float(up @ pos - dn @ neg)


def check_optimality(problem: QPProblem, x: np.ndarray, y: np.ndarray | None = None,
                     z: np.ndarray | None = None) -> Optimality:
    """Residuals of ``(x, y, z)`` for ``problem`` (linear rows and bounds; cones ignored).

    Parameters
    ----------
    problem : QPProblem
    x : (n,) array
    y : (m,) array or None
        Duals of the ``A`` rows.
    z : (n,) array or None
        Duals of the simple bounds (zeros assumed when the problem has none).

    Returns
    -------
    Optimality
    """
    x = np.asarray(x, dtype=float)
    P, q, A = problem.P, problem.q, problem.A
    ax = A @ x
    viol = [0.0]
    if problem.m:
        viol += [float(np.max(problem.l - ax)), float(np.max(ax - problem.u))]
    if problem.lb is not None:
        viol.append(float(np.max(problem.lb - x)))
    if problem.ub is not None:
        viol.append(float(np.max(x - problem.ub)))
    primal = max(0.0, *viol)
    objective = float(0.5 * x @ P @ x + q @ x)

    has_bounds = problem.lb is not None or problem.ub is not None
    if y is None and problem.m or (z is None and has_bounds):
        return Optimality(primal, None, None, objective)
    y = np.zeros(0) if y is None else np.asarray(y, dtype=float)
    z = np.zeros(problem.n) if z is None else np.asarray(z, dtype=float)
    stationarity = P @ x + q + A.T @ y + z
    dual = float(np.max(np.abs(stationarity))) if problem.n else 0.0
    lb = np.full(problem.n, -np.inf) if problem.lb is None else problem.lb
    ub = np.full(problem.n, np.inf) if problem.ub is None else problem.ub
    gap = x @ P @ x + q @ x
    if problem.m:
        gap += _support(problem.l, problem.u, y)
    gap += _support(lb, ub, z)
    return Optimality(primal, dual, abs(float(gap)), objective)
