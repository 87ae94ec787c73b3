"""Exceptions of the ``solvers`` package (they carry the data needed to act on them).

These are raised for *programming* errors: an unknown backend name, a backend
whose optional dependency is missing, an unknown option, a malformed problem.
Whatever a solver can legitimately report (infeasible, a limit, numerical
trouble, not convex, the solver library's own solver-failure exception) is not an
exception but a :class:`~solvers.problem.QPSolution` ``status``; any other
exception from inside a backend propagates unchanged (``solvers/base.py``,
"Outcomes").
"""
from __future__ import annotations

from collections.abc import Iterable


class SolverError(Exception):
    """Base class of every exception raised by ``solvers``."""


class UnknownBackendError(SolverError, KeyError):
    """No backend of this name exists.

    Attributes
    ----------
    name : str
        The name asked for.
    known : tuple of str
        Every backend name the package knows (installed or not).
    """

    def __init__(self, name: str, known: Iterable[str]):
        self.name = name
        self.known = tuple(known)
        super().__init__(name)

    def __str__(self) -> str:
        return f"no such backend {self.name!r}; known backends: {', '.join(self.known)}"


class BackendNotInstalledError(SolverError, ImportError):
    """The backend exists but its optional dependency cannot be imported.

    Attributes
    ----------
    name : str
        Backend name (e.g. ``"osqp"``).
    package : str
        The module whose import failed (e.g. ``"osqp"``).
    hint : str
        The command that installs it.
    """

    def __init__(self, name: str, package: str, hint: str):
        self.package = package
        self.hint = hint
        self.name = name
        super().__init__(str(self))
        self.name = name  # ImportError.__init__ resets .name to None

    def __str__(self) -> str:
        return (
            f"backend {self.name!r} is known but its optional dependency {self.package!r} "
            f"is missing; install it with: {self.hint}"
        )


class InvalidProblemError(SolverError, ValueError):
    """A :class:`~solvers.problem.QPProblem` field has the wrong shape or type.

    Attributes
    ----------
    field : str
        The offending field (``"P"``, ``"l"`` ...).
    expected : str
        What was expected, e.g. ``"(n, n) = (7, 7)"``.
    got : str
        What was given.
    """

    def __init__(self, field: str, expected: str, got: str):
        self.field = field
        self.expected = expected
        self.got = got
        super().__init__(f"QPProblem.{field}: expected {expected}, got {got}")


class InvalidOptionError(SolverError, TypeError):
    """A backend was given a setting it does not know."""

    def __init__(self, backend: str, unknown: Iterable[str], known: Iterable[str]):
        self.backend = backend
        self.unknown = tuple(sorted(unknown))
        self.known = tuple(sorted(known))
        super().__init__(
            f"backend {backend!r}: unknown option(s) {', '.join(self.unknown)}; "
            f"known options: {', '.join(self.known)}"
        )
