"""Interchangeable QP backends behind one problem type and one solution type.

>>> import numpy as np, solvers
>>> prob = solvers.QPProblem(P=np.eye(2), q=np.array([-1.0, -1.0]),
...                          A=np.array([[1.0, 1.0]]), l=np.array([-np.inf]),
...                          u=np.array([1.0]))
>>> sol = solvers.solve(prob, "daqp")
>>> sol.status, np.round(sol.x, 6).tolist()
('solved', [0.5, 0.5])

Backends (``solvers.BACKENDS``): ``daqp`` (default; native DAQP), ``osqp`` (native
OSQP 1.x), ``casadi`` (``casadi.conic`` with a selectable plugin), ``cvxpy``
(CVXPY + Clarabel reference, exact second-order cones). This package knows
nothing about robots; ``ppc_opt`` builds the problems.
"""
from solvers.base import STATUSES, Backend, WarmStart
from solvers.errors import (
    BackendNotInstalledError,
    InvalidOptionError,
    InvalidProblemError,
    SolverError,
    UnknownBackendError,
)
from solvers.optimality import Optimality, check_optimality
from solvers.problem import QPProblem, QPSolution, SecondOrderCone
from solvers.registry import (
    BACKENDS,
    DEFAULT_BACKEND,
    available,
    backend_class,
    clear_cache,
    get,
    installed,
    solve,
)

__all__ = [
    "BACKENDS", "DEFAULT_BACKEND", "STATUSES", "Backend", "BackendNotInstalledError",
    "InvalidOptionError", "InvalidProblemError", "Optimality", "QPProblem", "QPSolution",
    "SecondOrderCone", "SolverError", "UnknownBackendError", "WarmStart", "available",
    "backend_class", "check_optimality", "clear_cache", "get", "installed", "solve",
]
