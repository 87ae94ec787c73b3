"""Property: for any feasible problem, every backend's x satisfies every constraint."""
from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import solvers
from qp_factory import degenerate_qp, feasible_qp


@settings(max_examples=30, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), w=st.integers(2, 16),
       rows_per_step=st.integers(0, 10), log_cond=st.floats(0.0, 4.0),
       tight=st.floats(0.0, 1.0))
def test_every_solution_is_feasible(case, seed, w, rows_per_step, log_cond, tight):
    n = 1 + 3 * w
    m = rows_per_step * w
    problem = feasible_qp(seed, n, m, 10.0**log_cond, tight)
    sol = case.make().solve(problem)
    if case.always_solves:
        assert sol.status == "solved", sol.extras
    else:
        # A feasible problem is never called infeasible and never errors; ADMM may stop
        # early on an ill-conditioned one (OSQP's "max iter" or "solved inaccurate" ->
        # numerical_error, both reported, so the caller falls back).
        assert sol.status in ("solved", "max_iter", "numerical_error"), sol.extras
    if sol.status == "solved":
        opt = solvers.check_optimality(problem, sol.x)
        assert opt.primal_residual <= case.atol, opt
        assert np.isfinite(sol.objective)


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1))
def test_degenerate_problems_are_solved_or_reported_never_wrong(case, seed):
    """More consistent equalities than variables. Native DAQP, OSQP, qpOASES and
    Clarabel solve it; CasADi's daqp plugin passes l == u rows to DAQP as
    equalities and reports a failure status. Either is safe; a "solved" x that
    violates the rows is not."""
    problem = degenerate_qp(seed)
    sol = case.make().solve(problem)
    assert sol.status in solvers.STATUSES
    if sol.status == "solved":
        assert solvers.check_optimality(problem, sol.x).primal_residual <= case.atol
    else:
        assert not sol.found
