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

    def make(self) -> solvers.Backend:
        """A fresh instance (its own workspaces)."""
        return solvers.backend_class(self.backend)(**self.options)


_ROWS = (
    Case("daqp", "daqp", {}, atol=1e-8, rtol=1e-8),
    Case("osqp", "osqp", {}, atol=1e-5, rtol=1e-5),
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
