"""What a solver can report is a status; malformed input and programming errors raise.

The contract of ``solvers/base.py`` ("Outcomes"), which ``ppc_opt`` relies on: a
status for every legitimate solver outcome (including the libraries' own
solver-failure exceptions), an exception for everything else.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from qp_factory import active_qp, feasible_qp, infeasible_qp

import solvers

_AVAILABLE = solvers.available()


def not_convex_qp() -> solvers.QPProblem:
    """``P`` with a negative eigenvalue, unbounded below along ``(-1/3, 1, -1/3, -1/3)``
    (curvature -5/9), a direction the one row ``-1 <= sum(x) <= 1`` leaves free."""
    n = 4
    return solvers.QPProblem(np.diag([1.0, -1.0, 2.0, 1.0]), np.ones(n), np.ones((1, n)),
                             np.array([-1.0]), np.array([1.0]))


def test_infeasible_rows_report_infeasible(case, backend):
    sol = backend.solve(infeasible_qp())
    assert sol.status == "infeasible", sol.extras
    assert sol.x is None
    assert not sol.found


def test_row_with_lower_above_upper_is_infeasible(case, backend):
    n = 5
    A = np.zeros((1, n))
    A[0, 0] = 1.0
    problem = solvers.QPProblem(np.eye(n), np.zeros(n), A, np.array([1.0]), np.array([0.5]))
    assert backend.solve(problem).status == "infeasible"


def test_bounds_contradicting_rows_are_infeasible(case, backend):
    n = 4
    A = np.ones((1, n))
    problem = solvers.QPProblem(np.eye(n), np.zeros(n), A, np.array([10.0]), np.array([np.inf]),
                                lb=np.full(n, -1.0), ub=np.full(n, 1.0))
    assert backend.solve(problem).status == "infeasible"


def test_infeasible_then_feasible_same_structure(case, backend, reference):
    """An infeasible solve leaves the workspace usable for the next problem."""
    bad = infeasible_qp()
    good = solvers.QPProblem(bad.P, bad.q, bad.A, np.array([1.0, -np.inf]),
                             np.array([np.inf, 3.0]))
    assert backend.solve(bad).status == "infeasible"
    sol = backend.solve(good)
    assert sol.status == "solved"
    np.testing.assert_allclose(sol.x, reference.solve(good).x, atol=case.atol, rtol=case.rtol)


@pytest.mark.parametrize("field, value, message", [
    ("P", np.eye(3), "QPProblem.P: expected shape (4, 4)"),
    ("A", np.ones((2, 3)), "QPProblem.A: expected shape (2, 4)"),
    ("l", np.zeros(3), "QPProblem.l: expected shape (2,)"),
    ("lb", np.zeros(5), "QPProblem.lb: expected shape (4,)"),
    ("q", np.array([0.0, np.nan, 0.0, 0.0]), "QPProblem.q: expected no NaN or inf"),
    ("u", np.array([np.nan, 1.0]), "QPProblem.u: expected no NaN"),
])
def test_malformed_problem_raises_naming_the_field(case, backend, field, value, message):
    n, m = 4, 2
    data = dict(P=np.eye(n), q=np.zeros(n), A=np.ones((m, n)), l=-np.ones(m), u=np.ones(m),
                lb=-np.ones(n), ub=np.ones(n))
    data[field] = value
    with pytest.raises(solvers.InvalidProblemError, match=message.replace("(", r"\(")
                       .replace(")", r"\)")) as info:
        backend.solve(solvers.QPProblem(**data))
    assert info.value.field == field
    assert isinstance(info.value, ValueError)


def test_statuses_are_the_documented_set(case, backend):
    problems = (infeasible_qp(), active_qp(np.random.default_rng(2), 2))
    seen = {backend.solve(p).status for p in problems}
    assert seen <= set(solvers.STATUSES)
    assert seen == {"infeasible", "solved"}


def test_a_list_instead_of_an_array_is_malformed_input(case, backend):
    problem = solvers.QPProblem(np.eye(2), [0.0, 1.0], np.zeros((0, 2)), np.zeros(0), np.zeros(0))
    with pytest.raises(solvers.InvalidProblemError, match="QPProblem.q"):
        backend.solve(problem)


# --------------------------------------------------------------------------------------
# Errors inside a backend raise; they are never turned into a status.

#: A setting the library (or the backend's glue) rejects with a TypeError, per backend.
WRONG_TYPE_SETTING = {
    "daqp": {"settings": {"iter_limit": "many"}},        # daqp.Model.settings (Cython)
    "osqp": {"settings": {"max_iter": "many"}},          # osqp.OSQP.setup (pybind11)
    "casadi": {"plugin_options": ["not", "a", "dict"]},  # merged with ** in the build
    "cvxpy": {"solver_options": {"max_iter": "many"}},   # CVXPY's Clarabel settings
}


def test_a_type_error_inside_the_backend_propagates(case):
    backend = solvers.backend_class(case.backend)(**case.options,
                                                  **WRONG_TYPE_SETTING[case.backend])
    with pytest.raises(TypeError):
        backend.solve(active_qp(np.random.default_rng(4), 3))


@pytest.mark.skipif(not _AVAILABLE["casadi"], reason="needs casadi")
def test_casadi_build_error_raises():
    """An unknown plugin option makes ``casadi.conic`` raise while building: a
    configuration error, not a solver outcome."""
    backend = solvers.backend_class("casadi")(plugin_options={"no_such_option": 1})
    with pytest.raises(RuntimeError, match="no_such_option"):
        backend.solve(active_qp(np.random.default_rng(4), 3))


def test_invalid_problem_error_propagates_on_a_known_structure(case, backend):
    """A malformed problem raises even when its structure key matches a workspace
    (here: a list where ``q`` goes, after a solve of the same shapes)."""
    problem = active_qp(np.random.default_rng(5), 2)
    assert backend.solve(problem).status == "solved"
    with pytest.raises(solvers.InvalidProblemError, match="QPProblem.q"):
        backend.solve(dataclasses.replace(problem, q=problem.q.tolist()))


# --------------------------------------------------------------------------------------
# What a library reports as a solver failure (exception or flag) becomes a status.

#: Status for a P that is not positive semidefinite. CasADi's daqp plugin returns
#: flag 0 ("SOLVER_RET_UNKNOWN") instead of DAQP's "non-convex", so it cannot tell.
NOT_CONVEX_STATUS = {"casadi-daqp": "numerical_error"}


def test_a_p_that_is_not_convex_is_reported_never_solved(case, backend):
    sol = backend.solve(not_convex_qp())
    assert sol.status == NOT_CONVEX_STATUS.get(case.id, "error"), sol.extras
    assert sol.x is None and not sol.found
    # The workspace (or its rebuild) serves the next, convex problem of the structure.
    bad = not_convex_qp()
    good = dataclasses.replace(bad, P=np.diag([1.0, 1.0, 2.0, 1.0]))
    sol = backend.solve(good)
    assert sol.status == "solved", sol.extras
    np.testing.assert_allclose(sol.x, solvers.backend_class("daqp")().solve(good).x,
                               atol=case.atol, rtol=case.rtol)


@pytest.mark.skipif(not _AVAILABLE["osqp"], reason="needs osqp")
def test_osqp_setup_exception_becomes_status_error():
    """OSQP's setup raises ``OSQPException(OSQP_NONCVX_ERROR)`` for this P."""
    backend = solvers.backend_class("osqp")()
    sol = backend.solve(not_convex_qp())
    assert sol.status == "error"
    assert sol.extras["exception"].startswith("OSQPException")
    assert "OSQP_NONCVX_ERROR" in sol.extras["message"]
    # The failed workspace is not reused: the next solve of the structure rebuilds.
    backend.solve(not_convex_qp())
    assert backend.setup_count == 2


@pytest.mark.skipif(not _AVAILABLE["casadi"], reason="needs casadi")
def test_casadi_plugin_exception_becomes_status_error():
    """CasADi's osqp plugin raises RuntimeError from the solve when OSQP refuses the
    KKT factorisation of a P that is not positive semidefinite."""
    sol = solvers.backend_class("casadi")(plugin="osqp").solve(not_convex_qp())
    assert sol.status == "error"
    assert sol.extras["exception"].startswith("RuntimeError")
    assert "osqp" in sol.extras["exception"]


@pytest.mark.skipif(not _AVAILABLE["cvxpy"], reason="needs cvxpy")
def test_cvxpy_solver_error_becomes_numerical_error():
    """With steps capped at 1e-12 of the way to the boundary Clarabel makes no progress
    ("InsufficientProgress"), which CVXPY raises as ``cvxpy.error.SolverError``."""
    backend = solvers.backend_class("cvxpy")(use_cones=False,
                                             solver_options={"max_step_fraction": 1e-12})
    sol = backend.solve(active_qp(np.random.default_rng(0), 8))
    assert sol.status == "numerical_error"
    assert sol.extras["exception"].startswith("SolverError")
    assert sol.x is None


@pytest.mark.skipif(not _AVAILABLE["cvxpy"], reason="needs cvxpy")
def test_cvxpy_optimal_without_x_is_numerical_error(monkeypatch):
    """CVXPY reporting "optimal" but leaving the variable without a value (no real
    problem provokes it, so the real solve runs and then its values are cleared) is
    a numerical_error that says why, not a "solved" with x None."""
    import cvxpy as cp

    unpack = cp.Problem.unpack

    def unpack_without_values(self, solution):
        unpack(self, solution)
        for v in self.variables():
            v.save_value(None)

    monkeypatch.setattr(cp.Problem, "unpack", unpack_without_values)
    sol = solvers.backend_class("cvxpy")(use_cones=False).solve(
        active_qp(np.random.default_rng(0), 3))
    assert sol.status == "numerical_error"
    assert sol.extras["status"] == cp.OPTIMAL
    assert "without a value for x" in sol.extras["message"]
    assert sol.x is None and not sol.found


# --------------------------------------------------------------------------------------
# Time limits: passed to the solver where it takes one; a converged solution is kept.

#: What a 1e-9 s limit gives on ``active_qp(rng(0), 8)``. OSQP and Clarabel read their
#: clock every iteration and stop; DAQP reads it every 32 iterations and this problem
#: needs 11; the CasADi daqp and qpOASES plugins take no limit.
TINY_LIMIT_STATUS = {"osqp": "time_limit", "cvxpy": "time_limit"}


def test_tiny_time_limit_keeps_a_converged_solution_or_stops(case, backend):
    problem = active_qp(np.random.default_rng(0), 8)
    backend.prepare(problem)
    sol = backend.solve(problem, time_limit_s=1e-9)
    assert sol.time_limit_exceeded
    assert sol.status == TINY_LIMIT_STATUS.get(case.id, "solved"), sol.extras
    if sol.status == "solved":  # kept, not thrown away, and it is the optimum
        unlimited = case.make().solve(problem)
        np.testing.assert_allclose(sol.x, unlimited.x, atol=case.atol, rtol=case.rtol)
    else:
        assert not sol.found
    # The limit is per call: without it the same workspace solves normally.
    sol = backend.solve(problem)
    assert sol.status == "solved" and not sol.time_limit_exceeded


def test_generous_time_limit_is_not_exceeded(case, backend):
    problem = active_qp(np.random.default_rng(0), 8)
    backend.prepare(problem)
    sol = backend.solve(problem, time_limit_s=30.0)
    assert sol.status == "solved" and not sol.time_limit_exceeded


def test_time_limit_option_is_the_default_limit(case):
    backend = solvers.backend_class(case.backend)(**case.options, time_limit_s=1e-9)
    problem = active_qp(np.random.default_rng(0), 8)
    backend.prepare(problem)
    sol = backend.solve(problem)
    assert sol.time_limit_exceeded
    assert sol.status == TINY_LIMIT_STATUS.get(case.id, "solved")
    sol = backend.solve(problem, time_limit_s=30.0)
    assert sol.status == "solved" and not sol.time_limit_exceeded


@pytest.mark.skipif(not _AVAILABLE["daqp"], reason="needs daqp")
def test_daqp_receives_the_limit():
    """A solve of ~170 active-set iterations: DAQP checks its clock at iteration 32
    and stops with exit flag -7 (DAQP_EXIT_TIMELIMIT); x is not handed out."""
    problem = feasible_qp(0, 49, 160, 1e3, 0.8)
    backend = solvers.backend_class("daqp")(reuse_active_set=False)
    sol = backend.solve(problem, time_limit_s=1e-9)
    assert sol.status == "time_limit" and sol.extras["exitflag"] == -7
    assert sol.iterations == 32 and sol.x is None
    sol = backend.solve(problem, time_limit_s=30.0)
    assert sol.status == "solved" and sol.iterations > 32


@pytest.mark.skipif(not _AVAILABLE["casadi"], reason="needs casadi")
def test_casadi_highs_receives_the_limit():
    """HiGHS is the CasADi plugin that takes a limit; it is a build option, so a new
    limit rebuilds the solver (counted in setup_count)."""
    problem = active_qp(np.random.default_rng(1), 3)
    backend = solvers.backend_class("casadi")(plugin="highs")
    assert backend.solve(problem).status == "solved"
    sol = backend.solve(problem, time_limit_s=1e-9)
    assert sol.status == "time_limit", sol.extras
    assert sol.extras["return_status"] == "Time limit reached" and sol.x is None
    assert backend.setup_count == 2
    sol = backend.solve(problem, time_limit_s=30.0)
    assert sol.status == "solved"
    np.testing.assert_allclose(sol.x, solvers.backend_class("daqp")().solve(problem).x,
                               atol=1e-7)
    backend.solve(problem, time_limit_s=30.0)
    assert backend.setup_count == 3  # same limit again: no rebuild


@pytest.mark.parametrize("limit", [0.0, -1e-3, float("nan"), "1 ms"])
def test_a_limit_that_is_not_a_positive_number_raises(case, backend, limit):
    problem = active_qp(np.random.default_rng(0), 2)
    with pytest.raises(ValueError, match="time_limit_s: expected a positive number"):
        backend.solve(problem, time_limit_s=limit)
    with pytest.raises(ValueError, match="time_limit_s: expected a positive number"):
        solvers.backend_class(case.backend)(**case.options, time_limit_s=limit)
