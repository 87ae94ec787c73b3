"""Lazy lookup by name; "no such backend" apart from "its dependency is missing"."""
from __future__ import annotations

import sys

import numpy as np
import pytest
from qp_factory import active_qp

import solvers


def test_backends_lists_the_four_names_default_first():
    assert solvers.BACKENDS == ("daqp", "osqp", "casadi", "cvxpy")
    assert solvers.DEFAULT_BACKEND == "daqp"


def test_available_reports_every_known_backend():
    avail = solvers.available()
    assert set(avail) == set(solvers.BACKENDS)
    assert all(isinstance(v, bool) for v in avail.values())
    assert solvers.installed() == tuple(name for name in solvers.BACKENDS if avail[name])


def test_unknown_backend_lists_known_names():
    with pytest.raises(solvers.UnknownBackendError) as info:
        solvers.get("gurobi")
    msg = str(info.value)
    assert "no such backend 'gurobi'" in msg
    for name in solvers.BACKENDS:
        assert name in msg
    assert info.value.known == solvers.BACKENDS


@pytest.mark.parametrize("name", ["base", "registry", "../osqp", "osqp_", ""])
def test_internal_module_names_are_not_backends(name):
    with pytest.raises(solvers.UnknownBackendError):
        solvers.backend_class(name)


def test_missing_dependency_is_reported_with_an_install_hint(monkeypatch):
    # None in sys.modules makes "import osqp" fail for real.
    monkeypatch.setitem(sys.modules, "osqp", None)
    monkeypatch.delitem(sys.modules, "solvers.osqp_", raising=False)
    solvers.clear_cache()
    assert solvers.available()["osqp"] is False
    with pytest.raises(solvers.BackendNotInstalledError) as info:
        solvers.get("osqp")
    err = info.value
    assert (err.name, err.package) == ("osqp", "osqp")
    assert "pip install" in err.hint
    assert "optional dependency 'osqp' is missing" in str(err)
    assert isinstance(err, ImportError)
    # Other backends are unaffected.
    assert solvers.available()["daqp"] == (solvers.installed().count("daqp") == 1)


def test_get_caches_one_instance_per_name_and_options():
    a = solvers.get("daqp")
    assert solvers.get("daqp") is a
    b = solvers.get("daqp", primal_tol=1e-8)
    assert b is not a and b.options["primal_tol"] == 1e-8
    assert solvers.get("daqp", primal_tol=1e-8) is b


def test_unknown_option_is_rejected_naming_the_known_ones():
    with pytest.raises(solvers.InvalidOptionError, match="unknown option.*eps_abs") as info:
        solvers.get("daqp", eps_abs=1e-6)
    assert "primal_tol" in info.value.known


@pytest.mark.parametrize("name", solvers.installed())
def test_solve_by_name_and_by_instance_agree(name):
    problem = active_qp(np.random.default_rng(5), 3)
    by_name = solvers.solve(problem, name)
    instance = solvers.backend_class(name)()
    by_instance = solvers.solve(problem, instance)
    assert by_name.backend == by_instance.backend == name
    np.testing.assert_allclose(by_name.x, by_instance.x, atol=1e-5)
    with pytest.raises(TypeError, match="options"):
        solvers.solve(problem, instance, eps_abs=1.0)


def test_default_backend_solves():
    problem = active_qp(np.random.default_rng(6), 2)
    sol = solvers.solve(problem)
    assert sol.backend == "daqp" and sol.status == "solved"
