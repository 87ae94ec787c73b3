"""Lazy lookup of backends by name (``importlib``, no hand-kept class registry).

A backend ``name`` lives in the module ``solvers.{name}_`` (trailing underscore:
the file never shadows the real package) and defines exactly one
:class:`~solvers.base.Backend` subclass whose ``name`` attribute is ``name``. The
module imports its solver package at top level, so importing it *is* the
installation check; "no such backend" and "its dependency is missing" are told
apart by which module the ``ImportError`` names.
"""
from __future__ import annotations

import importlib
import importlib.util
import sys
from typing import Any

from solvers.base import Backend, WarmStart
from solvers.errors import BackendNotInstalledError, UnknownBackendError
from solvers.problem import QPProblem, QPSolution

#: Known backends -> the importable packages each needs and the pip requirement
#: that provides them (used for ``available()`` without importing anything heavy,
#: and for the install hint of :class:`BackendNotInstalledError`).
_REQUIREMENTS: dict[str, tuple[tuple[str, ...], str]] = {
    "daqp": (("daqp",), "daqp>=0.6"),
    "osqp": (("osqp", "scipy"), "osqp>=1.0"),
    "casadi": (("casadi",), "casadi>=3.6"),
    "cvxpy": (("cvxpy", "clarabel"), "cvxpy>=1.5 clarabel>=0.9"),
}

#: Every backend name this package knows, default first.
BACKENDS: tuple[str, ...] = tuple(_REQUIREMENTS)
DEFAULT_BACKEND = "daqp"

_INSTANCES: dict[tuple[Any, ...], Backend] = {}


def _installed(package: str) -> bool:
    if package in sys.modules:
        return sys.modules[package] is not None
    try:
        return importlib.util.find_spec(package) is not None
    except (ImportError, ValueError):
        return False


def available() -> dict[str, bool]:
    """``{name: installed}`` for every known backend (imports no solver package)."""
    return {name: all(_installed(p) for p in pkgs) for name, (pkgs, _) in _REQUIREMENTS.items()}


def installed() -> tuple[str, ...]:
    """Names of the backends whose dependencies are installed."""
    return tuple(name for name, ok in available().items() if ok)


def backend_class(name: str) -> type[Backend]:
    """The :class:`Backend` subclass registered under ``name``.

    Raises
    ------
    UnknownBackendError
        ``name`` is not one of :data:`BACKENDS`.
    BackendNotInstalledError
        The backend's optional dependency cannot be imported.
    """
    if name not in _REQUIREMENTS:
        raise UnknownBackendError(name, BACKENDS)
    module_name = f"solvers.{name}_"
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        missing = getattr(exc, "name", None) or ""
        if missing == module_name:
            raise UnknownBackendError(name, BACKENDS) from exc
        raise BackendNotInstalledError(
            name, missing or _REQUIREMENTS[name][0][0],
            f"pip install '{_REQUIREMENTS[name][1]}'  (or: pip install 'ppc-opt[qp]')",
        ) from exc
    classes = [obj for obj in vars(module).values()
               if isinstance(obj, type) and issubclass(obj, Backend) and obj.name == name]
    if len(classes) != 1:
        raise UnknownBackendError(name, BACKENDS)
    return classes[0]


def get(name: str = DEFAULT_BACKEND, **options: Any) -> Backend:
    """A (cached) backend instance for ``name`` with ``options``.

    The same ``(name, options)`` returns the same instance, so its workspaces are
    reused across calls. Create private instances with ``backend_class(name)(**options)``.
    """
    key = (name, repr(sorted(options.items()))) if options else (name,)
    backend = _INSTANCES.get(key)
    if backend is None:
        backend = backend_class(name)(**options)
        _INSTANCES[key] = backend
    return backend


def clear_cache() -> None:
    """Forget the cached instances of :func:`get` (their workspaces go with them)."""
    _INSTANCES.clear()


def solve(problem: QPProblem, backend: str | Backend = DEFAULT_BACKEND, *,
          warm_start: WarmStart = None, time_limit_s: float | None = None,
          **options: Any) -> QPSolution:
    """Solve ``problem`` with a backend given by name (or instance).

    Parameters
    ----------
    problem : QPProblem
    backend : str or Backend
        Registry name (see :data:`BACKENDS`) or a backend instance.
    warm_start : QPSolution or (n,) array or None
    time_limit_s : float or None
        Wall-time budget in s (None: the backend's ``time_limit_s`` option).
    **options
        Backend settings (only with a name), e.g. ``eps_abs=1e-6`` for OSQP.

    Returns
    -------
    QPSolution
    """
    if isinstance(backend, Backend):
        if options:
            raise TypeError("options are given to a backend instance when it is created, "
                            "not to solve(); pass a backend name to use options here")
        return backend.solve(problem, warm_start=warm_start, time_limit_s=time_limit_s)
    return get(backend, **options).solve(problem, warm_start=warm_start,
                                         time_limit_s=time_limit_s)
