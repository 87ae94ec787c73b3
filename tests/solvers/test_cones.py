"""Exact second-order cones in the CVXPY backend versus the box model (SPEC §5 vmax)."""
from __future__ import annotations

import numpy as np
import pytest
from qp_factory import box_vs_cone_qp

import solvers

pytestmark = pytest.mark.skipif(not solvers.available()["cvxpy"], reason="needs cvxpy")


def test_cvxpy_imposes_the_cone_exactly():
    problem = box_vs_cone_qp()
    sol = solvers.backend_class("cvxpy")().solve(problem)
    assert sol.status == "solved"
    assert np.linalg.norm(sol.x) <= 1.0 + 1e-9
    np.testing.assert_allclose(sol.x, np.full(2, 1 / np.sqrt(2)), atol=1e-7)
    assert sol.extras["dropped_rows"] == 2
    # The box rows are dropped, so their duals are zero; the cone carries the force.
    np.testing.assert_array_equal(sol.y, 0.0)
    assert sol.extras["cone_duals"][0] > 0


def test_box_model_differs_when_the_box_is_active():
    problem = box_vs_cone_qp()
    box = solvers.backend_class("cvxpy")(use_cones=False).solve(problem)
    cone = solvers.backend_class("cvxpy")(use_cones=True).solve(problem)
    assert box.status == cone.status == "solved"
    np.testing.assert_allclose(box.x, [1.0, 1.0], atol=1e-8)
    assert np.linalg.norm(box.x) > 1.4  # the box corner lies outside the 2-norm ball
    assert np.max(np.abs(box.x - cone.x)) > 0.25
    assert cone.objective > box.objective  # the cone is the tighter constraint


def test_qp_backends_ignore_cones_and_use_the_rows(case, backend):
    sol = backend.solve(box_vs_cone_qp())
    assert sol.status == "solved", sol.extras
    np.testing.assert_allclose(sol.x, [1.0, 1.0], atol=case.atol)


def test_inactive_cone_changes_nothing():
    problem = box_vs_cone_qp()
    inside = solvers.QPProblem(problem.P, np.array([-0.5, -0.2]), problem.A, problem.l,
                               problem.u, row_labels=problem.row_labels, cones=problem.cones)
    sol = solvers.backend_class("cvxpy")().solve(inside)
    assert sol.status == "solved", sol.extras
    np.testing.assert_allclose(sol.x, [0.25, 0.1], atol=1e-8)


def test_cone_with_offset_and_rows_kept_for_other_labels():
    """Cone ``||x - c|| <= r`` replacing only the "vmax" rows; a "workspace" row stays."""
    P, q = np.eye(3), np.array([-3.0, 0.0, 0.0])
    A = np.vstack([np.eye(3), [[0.0, 0.0, 1.0]]])
    l = np.array([-1.0, -1.0, -1.0, 0.5])
    u = np.array([1.0, 1.0, 1.0, np.inf])
    cone = solvers.SecondOrderCone(F=np.eye(3), g=np.zeros(3), r=1.0, replaces="vmax")
    problem = solvers.QPProblem(P, q, A, l, u, row_labels=("vmax",) * 3 + ("workspace",),
                                cones=(cone,))
    sol = solvers.backend_class("cvxpy")().solve(problem)
    # At tol_feas 1e-12 Clarabel called this "AlmostSolved" (x exact to 1e-13): the
    # status is asserted, so the reference's default tolerances must reach "solved".
    assert sol.status == "solved", sol.extras
    assert sol.extras["dropped_rows"] == 3
    # Optimum: on the unit sphere with x3 = 0.5 (the kept row), x1 = sqrt(0.75).
    np.testing.assert_allclose(sol.x, [np.sqrt(0.75), 0.0, 0.5], atol=1e-7)
    assert sol.y[3] < 0  # the kept workspace row is active at its lower bound


def test_reference_retries_at_the_looser_gap_when_it_runs_out_of_progress():
    """At gap 1e-14 Clarabel ends this cone problem "AlmostSolved" (CVXPY
    optimal_inaccurate); the backend then solves it once more at ``retry_tol`` and
    reports that attempt's own status, recording the retry. Without a retry the
    status stays numerical_error."""
    P, q = np.eye(3), np.array([-3.0, 0.0, 0.0])
    A = np.vstack([np.eye(3), [[0.0, 0.0, 1.0]]])
    cone = solvers.SecondOrderCone(F=np.eye(3), g=np.zeros(3), r=1.0, replaces="vmax")
    problem = solvers.QPProblem(P, q, A, np.array([-1.0, -1.0, -1.0, 0.5]),
                                np.array([1.0, 1.0, 1.0, np.inf]),
                                row_labels=("vmax",) * 3 + ("workspace",), cones=(cone,))
    no_retry = solvers.backend_class("cvxpy")(tol=1e-14, retry_tol=None).solve(problem)
    assert no_retry.status == "numerical_error" and no_retry.extras["status"] == "optimal_inaccurate"
    sol = solvers.backend_class("cvxpy")(tol=1e-14, retry_tol=1e-11).solve(problem)
    assert sol.status == "solved", sol.extras
    assert sol.extras["first_attempt"] == "optimal_inaccurate" and sol.extras["retry_tol"] == 1e-11
    np.testing.assert_allclose(sol.x, [np.sqrt(0.75), 0.0, 0.5], atol=1e-9)
