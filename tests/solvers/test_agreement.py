"""Every backend agrees with the exact optimum (SPEC §5).

The reference is exact, not another backend's answer: ``-P^-1 q`` when no
constraint is active, else the verified KKT solution on the active set
(``qp_factory.exact_solution``). The CVXPY row is therefore held to the exact
optimum like every other row, never compared with itself.
"""
from __future__ import annotations

import functools

import numpy as np
import pytest
from qp_factory import ExactReference, active_qp, inactive_qp, random_spd

import solvers

WINDOWS = range(2, 17)


def _assert_feasible(problem, x, tol):
    viol = solvers.check_optimality(problem, x).primal_residual
    assert viol <= tol, f"constraint violation {viol:.3e} > {tol:.1e}"


@pytest.mark.parametrize("w", WINDOWS)
def test_no_active_constraint_equals_exact_optimum(case, backend, w):
    rng = np.random.default_rng(100 + w)
    for _ in range(PER_WINDOW):
        problem, x_exact = inactive_qp(rng, w)
        sol = backend.solve(problem)
        assert sol.status == "solved", sol.extras
        rel = np.max(np.abs(sol.x - x_exact)) / np.max(np.abs(x_exact))
        assert rel <= 1e-6, f"relative error {rel:.2e} vs -P^-1 q (SPEC §5: 1e-6)"
        assert sol.objective == pytest.approx(problem.objective(x_exact), rel=1e-9, abs=1e-12)


PER_WINDOW = 2


@functools.cache
def _exact_solutions(w: int):
    """Seeded problems of window ``w`` with their exact solutions, computed once per
    session (the CVXPY guess costs ~0.1 s per new structure)."""
    reference = ExactReference()
    rng = np.random.default_rng(200 + w)
    out = []
    for _ in range(PER_WINDOW):
        problem = active_qp(rng, w)
        exact = reference.solve(problem)
        # The guessing solver is itself checked against the exact point (measured worst
        # 4.7e-11 over 90 such problems; the table's cvxpy row holds it to 1e-8).
        guess = reference.guesser.solve(problem)
        np.testing.assert_allclose(guess.x, exact.x, atol=1e-10, rtol=0)
        out.append((problem, exact))
    return out


@pytest.fixture
def active_problems(reference):
    return _exact_solutions


@pytest.mark.parametrize("w", WINDOWS)
def test_active_constraints_agree_with_the_exact_optimum(case, backend, active_problems, w):
    for problem, exact in active_problems(w):
        sol = backend.solve(problem)
        assert sol.status == "solved", sol.extras
        case.assert_close(sol.x, exact.x, f"window {w}")
        _assert_feasible(problem, sol.x, case.atol)
        assert case.objective_close(sol.objective, exact.objective), (sol.objective, exact.objective)


def test_constraints_are_really_active(reference):
    """Guard of the test above: its problems do cut off the unconstrained optimum."""
    rng = np.random.default_rng(7)
    for w in WINDOWS:
        problem = active_qp(rng, w)
        ref = reference.solve(problem)
        x_free = np.linalg.solve(problem.P, -problem.q)
        assert np.max(np.abs(ref.x - x_free)) > 1e-3
        assert np.count_nonzero(np.abs(ref.y) > 1e-8) >= 1


def test_solution_record_is_complete(case, backend):
    rng = np.random.default_rng(3)
    problem = active_qp(rng, 4)
    sol = backend.solve(problem)
    assert sol.status in solvers.STATUSES
    assert sol.backend == case.backend
    assert sol.x.shape == (problem.n,)
    assert sol.y.shape == (problem.m,)
    assert sol.z.shape == (problem.n,)
    assert sol.objective == pytest.approx(problem.objective(sol.x), rel=1e-8, abs=1e-10)
    assert sol.solve_time_s > 0.0
    assert sol.setup_time_s > 0.0  # first solve of this structure built the workspace
    assert sol.found
    # Duals in OSQP's sign convention satisfy stationarity P x + q + A'y + z = 0.
    opt = solvers.check_optimality(problem, sol.x, sol.y, sol.z)
    assert opt.dual_residual <= case.atol * (1 + np.abs(problem.q).max())


@pytest.mark.parametrize("with_bounds", [False, True])
def test_problems_without_rows(case, backend, with_bounds):
    """m = 0: no A rows at all (with or without simple bounds)."""
    rng = np.random.default_rng(21)
    n = 7
    P = random_spd(rng, n, 100.0)
    q = rng.standard_normal(n)
    x_free = np.linalg.solve(P, -q)
    lb = ub = None
    if with_bounds:
        lb, ub = x_free - 1.0, x_free + 1.0
        ub[0] = x_free[0] - 0.5  # cuts the free optimum: x[0] at its upper bound
    problem = solvers.QPProblem(P, q, np.zeros((0, n)), np.zeros(0), np.zeros(0), lb, ub)
    sol = backend.solve(problem)
    assert sol.status == "solved", sol.extras
    assert sol.y.shape == (0,)
    if with_bounds:
        assert sol.x[0] == pytest.approx(ub[0], abs=case.atol)
        assert sol.z[0] > 0  # upper bound active: positive multiplier (OSQP convention)
        _assert_feasible(problem, sol.x, case.atol)
    else:
        np.testing.assert_allclose(sol.x, x_free, rtol=1e-6, atol=0)
