"""Every backend agrees with the exact optimum / the reference (SPEC §5)."""
from __future__ import annotations

import functools

import numpy as np
import pytest

import solvers
from qp_factory import active_qp, inactive_qp, random_spd

WINDOWS = range(2, 17)


def _assert_close(x, x_ref, atol, rtol, what):
    err = np.abs(x - x_ref)
    bound = atol + rtol * np.abs(x_ref)
    worst = int(np.argmax(err - bound))
    assert np.all(err <= bound), (
        f"{what}: |x - x_ref| = {err[worst]:.3e} > {bound[worst]:.3e} at index {worst}")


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


@functools.lru_cache(maxsize=None)
def _reference_solutions(w: int):
    """Seeded problems of window ``w`` with their reference solutions, solved once
    per session (the CVXPY reference costs ~0.1 s per new structure)."""
    reference = solvers.backend_class("cvxpy")(use_cones=False)
    rng = np.random.default_rng(200 + w)
    out = []
    for _ in range(PER_WINDOW):
        problem = active_qp(rng, w)
        ref = reference.solve(problem)
        assert ref.status == "solved"
        # The reference is itself checked: KKT residuals of its (x, y, z).
        assert solvers.check_optimality(problem, ref.x, ref.y, ref.z).is_optimal(1e-8)
        out.append((problem, ref))
    return out


@pytest.fixture
def active_problems(reference):
    return _reference_solutions


@pytest.mark.parametrize("w", WINDOWS)
def test_active_constraints_agree_with_reference(case, backend, active_problems, w):
    for problem, ref in active_problems(w):
        sol = backend.solve(problem)
        assert sol.status == "solved", sol.extras
        _assert_close(sol.x, ref.x, case.atol, case.rtol, f"{case.id}, window {w}")
        _assert_feasible(problem, sol.x, case.atol)
        assert abs(sol.objective - ref.objective) <= case.atol * (1 + abs(ref.objective))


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
