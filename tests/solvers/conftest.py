"""Fixtures of the solver tests: one backend configuration per row of the one
tolerance table (``tests/tolerances.py``, STYLE.md item 5), and an exact reference."""
from __future__ import annotations

import pytest
from qp_factory import ExactReference
from tolerances import CASES, Case

import solvers

_AVAILABLE = solvers.available()


@pytest.fixture(scope="session", params=CASES, ids=lambda c: c.id)
def case(request) -> Case:
    return request.param


@pytest.fixture
def backend(case: Case) -> solvers.Backend:
    return case.make()


#: Backends whose structure includes the nonzero pattern of P and A.
SPARSE_CASES = tuple(c for c in CASES if c.backend in ("osqp", "casadi"))
#: Backends that warm-start from a previous solution (DAQP: active set; OSQP: x, y).
#: The CasADi plugins used here and Clarabel start every solve afresh.
WARM_CASES = tuple(c for c in CASES if c.backend in ("daqp", "osqp"))


@pytest.fixture(params=SPARSE_CASES, ids=lambda c: c.id)
def sparse_case(request) -> Case:
    return request.param


@pytest.fixture(params=WARM_CASES, ids=lambda c: c.id)
def warm_case(request) -> Case:
    return request.param


@pytest.fixture(scope="session")
def reference() -> ExactReference:
    """The exact optimum of a feasible problem (SPEC §5 ground truth, verified)."""
    if not _AVAILABLE["cvxpy"]:
        pytest.fail("the reference needs cvxpy + clarabel (pip install 'ppc-opt[qp]')")
    return ExactReference()


@pytest.fixture(autouse=True)
def _fresh_registry():
    """Tests that touch ``solvers.get`` start and end with an empty instance cache."""
    solvers.clear_cache()
    yield
    solvers.clear_cache()
