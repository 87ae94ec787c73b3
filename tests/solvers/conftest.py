"""The one tolerance table of the solver tests (STYLE.md item 5).

One row per backend configuration, generated only for the backends installed
here (``solvers.available()``). ``atol``/``rtol`` are what the backend is held
to on the O(1)-scale random problems of ``qp_factory``: ``|x - x_ref| <= atol +
rtol |x_ref|`` against the reference, constraint violation ``<= atol``,
objective within ``atol (1 + |f_ref|)``. They are the measured worst case over
90 seeded problems rounded up by about one decade (docs/solvers.md):

* daqp, casadi/daqp, casadi/qpoases: exact active-set solvers, worst 2.2e-10.
* osqp: ADMM at eps 1e-5, made exact by the active-set polish when the active
  set is identified; when it is not, the ADMM point stands: worst 1.1e-6.
* cvxpy: Clarabel at 1e-12 (the reference itself; vs exact: 1.5e-12).

``always_solves`` says whether the backend is held to solving every feasible
problem (the property tests), see its comment.

With no constraint active every backend must equal the exact optimum within
1e-6 relative (SPEC §5); that bound is SPEC's and lives in the test.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import pytest

import solvers


@dataclass(frozen=True)
class Case:
    """One backend configuration and the tolerance it is held to."""

    id: str
    backend: str
    options: dict[str, Any] = field(default_factory=dict)
    atol: float = 1e-8
    rtol: float = 1e-8
    #: Whether every feasible problem is solved. False for ADMM (OSQP): on degenerate
    #: problems (many rows tight at one vertex) it can stop at max_iter, measured on
    #: 3 of 300 random feasible problems at eps 1e-6 / 4000 iterations. It then says so
    #: (status "max_iter"), which the caller treats as a failure and falls back.
    always_solves: bool = True

    def make(self) -> solvers.Backend:
        """A fresh instance (its own workspaces)."""
        return solvers.backend_class(self.backend)(**self.options)


_ROWS = (
    Case("daqp", "daqp", {}, atol=1e-8, rtol=1e-8),
    Case("osqp", "osqp", {}, atol=1e-5, rtol=1e-5, always_solves=False),
    Case("casadi-daqp", "casadi", {"plugin": "daqp"}, atol=1e-8, rtol=1e-8),
    Case("casadi-qpoases", "casadi", {"plugin": "qpoases"}, atol=1e-8, rtol=1e-8),
    Case("cvxpy", "cvxpy", {"use_cones": False}, atol=1e-8, rtol=1e-8),
)
_AVAILABLE = solvers.available()
CASES = tuple(c for c in _ROWS if _AVAILABLE[c.backend])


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
def reference() -> solvers.Backend:
    """CVXPY + Clarabel at 1e-12 on the linear rows: the ground truth (SPEC §5)."""
    if not _AVAILABLE["cvxpy"]:
        pytest.skip("the reference backend needs cvxpy + clarabel (pip install 'ppc-opt[qp]')")
    return solvers.backend_class("cvxpy")(use_cones=False)


@pytest.fixture(autouse=True)
def _fresh_registry():
    """Tests that touch ``solvers.get`` start and end with an empty instance cache."""
    solvers.clear_cache()
    yield
    solvers.clear_cache()
