"""Workspaces are built once per structure, updated in place, and warm-started."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from qp_factory import active_qp, feasible_qp

import solvers


def _perturbed(problem: solvers.QPProblem, rng, scale=0.05) -> solvers.QPProblem:
    """Same structure (shapes, pattern, finite bounds), different numbers."""
    P = problem.P + scale * np.diag(rng.random(problem.n))
    A = problem.A * (1.0 + scale * rng.standard_normal(problem.A.shape))
    q = problem.q + scale * rng.standard_normal(problem.n)
    return dataclasses.replace(problem, P=P, q=q, A=A)


def test_same_structure_reuses_workspace_and_applies_new_data(case, backend, reference):
    rng = np.random.default_rng(11)
    first = active_qp(rng, 5)
    second = _perturbed(first, rng)
    sol1 = backend.solve(first)
    sol2 = backend.solve(second)
    assert backend.setup_count == 1, "the second, same-structure solve rebuilt the workspace"
    assert backend.solve_count == 2
    assert sol2.setup_time_s == 0.0 < sol1.setup_time_s
    # The update really happened: the second answer is the second problem's optimum.
    ref2 = reference.solve(second)
    np.testing.assert_allclose(sol2.x, ref2.x, atol=case.atol, rtol=case.rtol)
    assert np.max(np.abs(sol2.x - sol1.x)) > 1e-3


def test_new_structure_gets_its_own_workspace(case, backend):
    rng = np.random.default_rng(12)
    p2, p3 = active_qp(rng, 2), active_qp(rng, 3)
    for p in (p2, p3, p2, p3):
        assert backend.solve(p).status == "solved"
    assert backend.setup_count == 2  # one per window length, both kept


def test_pattern_growth_rebuilds_once_then_settles(sparse_case, reference):
    case, backend = sparse_case, sparse_case.make()
    rng = np.random.default_rng(13)
    base = active_qp(rng, 4)
    zero = np.argwhere(base.A == 0)[0]
    A = base.A.copy()
    A[tuple(zero)] = 0.7  # a nonzero outside the first pattern
    grown = dataclasses.replace(base, A=A)
    backend.solve(base)
    sol = backend.solve(grown)
    assert backend.setup_count == 2
    np.testing.assert_allclose(sol.x, reference.solve(grown).x, atol=case.atol, rtol=case.rtol)
    backend.solve(base)  # its pattern is inside the united one
    assert backend.setup_count == 2


def test_resolving_the_same_problem_starts_warm(warm_case):
    case, backend = warm_case, warm_case.make()
    problem = active_qp(np.random.default_rng(14), 8)
    cold = backend.solve(problem)
    warm = backend.solve(problem)
    assert cold.iterations > 1
    assert warm.iterations < cold.iterations
    np.testing.assert_allclose(warm.x, cold.x, atol=case.atol, rtol=case.rtol)


def test_explicit_warm_start_from_another_instance(case, backend):
    problem = active_qp(np.random.default_rng(15), 6)
    donor = case.make().solve(problem)
    cold = case.make().solve(problem)
    warm = backend.solve(problem, warm_start=donor)
    assert warm.status == "solved"
    np.testing.assert_allclose(warm.x, cold.x, atol=case.atol, rtol=case.rtol)
    if case.backend in ("daqp", "osqp"):
        assert warm.iterations < cold.iterations
    # A bare primal guess is accepted as well.
    assert backend.solve(problem, warm_start=donor.x).status == "solved"


def test_wrongly_shaped_warm_start_is_ignored(case, backend):
    problem = active_qp(np.random.default_rng(16), 3)
    sol = backend.solve(problem, warm_start=np.zeros(problem.n + 1))
    assert sol.status == "solved"


def test_daqp_warm_start_from_a_stale_active_set_recovers():
    """Reusing the previous active set on new data: DAQP may return NaN with exit
    flag 1 (seen on 14 of 90 random problems); the backend retries cold."""
    backend = solvers.backend_class("daqp")()
    cold = solvers.backend_class("daqp")(reuse_active_set=False)
    rng = np.random.default_rng(1)
    problems = [active_qp(rng, w) for w in range(2, 17) for _ in range(3)]
    for problem in problems:
        sol = backend.solve(problem)
        assert sol.status == "solved"
        np.testing.assert_allclose(sol.x, cold.solve(problem).x, atol=1e-8, rtol=1e-8)


def test_prepare_builds_without_solving(case, backend):
    problem = active_qp(np.random.default_rng(17), 2)
    backend.prepare(problem)
    assert backend.setup_count == 1 and backend.solve_count == 0
    assert backend.solve(problem).setup_time_s == 0.0


@pytest.mark.skipif(not solvers.available()["osqp"], reason="needs osqp")
def test_osqp_polish_recovers_a_stalled_admm():
    """ADMM stops at max_iter on this degenerate problem (found by hypothesis); the
    active-set polish still finds a verified KKT point, so the status is "solved"."""
    problem = feasible_qp(2541, 13, 36, 1.0, 0.375)
    sol = solvers.backend_class("osqp")().solve(problem)
    assert sol.iterations == 4000  # ADMM's own test never passed
    assert sol.status == "solved" and sol.extras["polished"]
    exact = solvers.backend_class("daqp")().solve(problem)
    np.testing.assert_allclose(sol.x, exact.x, atol=1e-8, rtol=1e-8)
    opt = solvers.check_optimality(problem, sol.x, sol.y, sol.z)
    assert opt.is_optimal(1e-9), opt


def test_reset_makes_the_next_solves_those_of_a_fresh_backend(case, backend):
    """After ``reset()`` a sequence of solves is bit-identical (x and iteration counts)
    to the same sequence on a new instance, whatever was solved before."""
    rng = np.random.default_rng(17)
    history = [active_qp(rng, w) for w in (4, 8, 4, 8, 4)]
    sequence = [_perturbed(active_qp(rng, w), rng) for w in (4, 4, 8, 4)]
    for p in history:
        backend.solve(p)
    built = backend.setup_count
    backend.reset()
    after = [backend.solve(p) for p in sequence]
    fresh = case.make()
    expected = [fresh.solve(p) for p in sequence]
    for got, want in zip(after, expected):
        assert got.status == want.status == "solved"
        np.testing.assert_array_equal(got.x, want.x)
        assert got.iterations == want.iterations
    assert backend.setup_count == built + fresh.setup_count  # counting goes on
