"""Property: for any feasible problem, every backend's x satisfies every constraint."""
from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from qp_factory import degenerate_qp, equality_optimum, feasible_qp

import solvers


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
    # Exact backends solve every one; the others' known ways out are listed in the table
    # (tests/tolerances.py, feasible_statuses), each a reported failure, never an error.
    assert sol.status in case.feasible_statuses, sol.extras
    if sol.status == "solved":
        opt = solvers.check_optimality(problem, sol.x)
        assert opt.primal_residual <= case.atol, opt
        assert np.isfinite(sol.objective)


#: What each backend reports on ``degenerate_qp`` (feasible): solved, except CasADi's
#: daqp plugin, which passes the l == u rows to DAQP as equalities and, with more of
#: them than variables, returns flag 0 ("SOLVER_RET_UNKNOWN"): measured on 200 of 200
#: seeds, where native DAQP, OSQP, qpOASES and Clarabel solved all 200.
DEGENERATE_STATUS = {"casadi-daqp": "numerical_error"}


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1))
def test_degenerate_problems_are_solved_or_reported_never_wrong(case, seed):
    """More consistent equalities than variables (a linearly dependent active set).
    The status is the one this backend gives, and a solved x is the exact optimum."""
    problem = degenerate_qp(seed)
    sol = case.make().solve(problem)
    assert sol.status == DEGENERATE_STATUS.get(case.id, "solved"), sol.extras
    if sol.status == "solved":
        assert solvers.check_optimality(problem, sol.x).primal_residual <= case.atol
        x_exact = equality_optimum(problem)
        case.assert_close(sol.x, x_exact, f"seed {seed}")
    else:
        assert sol.x is None and not sol.found
