"""Failures are statuses, never exceptions; malformed input raises clearly."""
from __future__ import annotations

import numpy as np
import pytest

import solvers
from qp_factory import active_qp, infeasible_qp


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


def test_tiny_time_limit_reports_time_limit(case, backend):
    problem = active_qp(np.random.default_rng(0), 8)
    backend.prepare(problem)
    sol = backend.solve(problem, time_limit_s=1e-9)
    assert sol.status == "time_limit", sol.extras
    assert not sol.found
    # The limit is per call: without it the same workspace solves normally.
    assert backend.solve(problem).status == "solved"


def test_time_limit_option_is_the_default_limit(case):
    backend = solvers.backend_class(case.backend)(**case.options, time_limit_s=1e-9)
    problem = active_qp(np.random.default_rng(1), 3)
    backend.prepare(problem)
    assert backend.solve(problem).status == "time_limit"
    assert backend.solve(problem, time_limit_s=10.0).status == "solved"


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
