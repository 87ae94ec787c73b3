"""The backend protocol: one ``solve(problem) -> QPSolution`` for every QP solver.

Every backend instance is reusable and keeps one *workspace* per problem
*structure* (shapes, which simple bounds exist, and for sparse solvers the
nonzero pattern of ``P`` and ``A``). A second problem of the same structure
updates the workspace in place and warm-starts from the previous solution; it
never rebuilds it. ``setup_count`` counts builds, so tests (and users) can see
that reuse happens.

Outcomes (the contract ``ppc_opt`` relies on; docs/solvers.md "Statuses and
exceptions"):

* What a solver can legitimately report is a :class:`QPSolution` ``status``:
  optimal (``"solved"``), infeasible, an iteration or time limit, numerical
  trouble, a problem the solver finds not convex or unbounded (``"error"``), and
  the solver library's own solver-failure exceptions, which each backend catches
  *at its library call* and turns into a status (OSQP ``OSQPException`` for a
  non-convex or unfactorisable KKT system at setup, CVXPY ``SolverError``,
  CasADi's ``RuntimeError`` from evaluating the plugin).
* Everything else raises: a malformed problem
  (:class:`~solvers.errors.InvalidProblemError`, checked before any solve), a bad
  argument (``ValueError`` / ``TypeError`` naming it), and programming errors
  (``TypeError``, ``AttributeError``, ``IndexError``, ``KeyError`` ... in the
  backend or its glue). Nothing here catches a blanket ``Exception``.

Time limits (SPEC §5: guard every solve with ~1 ms and fall back safely): the
limit covers the per-solve phase (update + solve + glue), not the one-off build
of a new structure's workspace, which ``prepare`` can do ahead of time. Each
backend passes the limit to its solver where the solver takes one (checked
between the solver's iterations; what each one bounds is in docs/solvers.md).
A solve that converged is kept even if it overran the limit: its status stays
``"solved"`` and ``QPSolution.time_limit_exceeded`` is True, so a caller with a
real-time budget sees the overrun and decides. ``"time_limit"`` means only that
the solver stopped because of its limit, without a solution.
"""
from __future__ import annotations

import abc
from collections import OrderedDict
from math import isfinite
from time import perf_counter
from typing import Any, ClassVar

import numpy as np

from solvers.errors import InvalidOptionError
from solvers.problem import QPProblem, QPSolution

#: Every status a :class:`QPSolution` may carry (meanings: :class:`QPSolution`).
STATUSES = ("solved", "infeasible", "max_iter", "time_limit", "numerical_error", "error")

#: What ``warm_start=`` accepts: a previous solution (primal and duals used where the
#: backend can), a primal guess ``x`` of shape ``(n,)``, or None.
WarmStart = QPSolution | np.ndarray | None


def check_time_limit(name: str, value: Any) -> float | None:
    """``value`` if it is None or a positive number of seconds, else ``ValueError``.

    Zero is refused because the solvers disagree on it (OSQP and DAQP read 0 as "no
    limit", Clarabel as "stop at once"); pass None for no limit.
    """
    if value is None:
        return None
    try:
        ok = value > 0  # False for NaN
    except TypeError:
        ok = False
    if not ok or isinstance(value, bool):
        raise ValueError(f"{name}: expected a positive number of seconds or None, got {value!r}")
    return float(value)


def structure_key(problem: QPProblem) -> tuple[Any, ...]:
    """Shapes and bound presence of ``problem`` (cheap: no array is read)."""
    return (
        problem.P.shape, problem.q.shape, problem.A.shape, problem.l.shape, problem.u.shape,
        None if problem.lb is None else problem.lb.shape,
        None if problem.ub is None else problem.ub.shape,
    )


def split_warm_start(warm_start: WarmStart, n: int, m: int
                     ) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None]:
    """``(x, y, z)`` from a warm start, each None where not available or mis-shaped."""
    if warm_start is None:
        return None, None, None
    if isinstance(warm_start, QPSolution):
        x, y, z = warm_start.x, warm_start.y, warm_start.z
    else:
        x, y, z = warm_start, None, None
    x = x if x is not None and np.shape(x) == (n,) and np.all(np.isfinite(x)) else None
    y = y if y is not None and np.shape(y) == (m,) and np.all(np.isfinite(y)) else None
    z = z if z is not None and np.shape(z) == (n,) and np.all(np.isfinite(z)) else None
    return x, y, z


class Backend(abc.ABC):
    """Base class of every QP backend.

    Parameters
    ----------
    **options
        Backend settings; the accepted names and their defaults are in the class
        attribute ``defaults``. Every backend accepts ``time_limit_s`` (a positive
        float in s, or None: the limit used when ``solve`` is called with
        ``time_limit_s=None``).

    Raises
    ------
    InvalidOptionError
        An option name the backend does not know.
    ValueError
        ``time_limit_s`` is not None or a positive number.

    Attributes
    ----------
    name : str
        Registry name (``"daqp"``, ``"osqp"`` ...).
    options : dict
        Effective settings.
    setup_count : int
        Number of workspaces built so far (one per new structure).
    solve_count : int
        Number of ``solve`` calls.
    """

    name: ClassVar[str] = ""
    #: Whether the backend imposes ``QPProblem.cones`` exactly (else it uses the rows they replace).
    supports_cones: ClassVar[bool] = False
    #: Shortest per-solve time limit (s) the backend meets on a PPC problem; 0: any
    #: (the real-time backends solve in well under SPEC §5's ~1 ms). ``ppc_opt`` warns
    #: when given a shorter limit, since most solves would then stop and fall back.
    min_time_limit_s: ClassVar[float] = 0.0
    defaults: ClassVar[dict[str, Any]] = {}
    #: Workspaces kept per instance (least recently used is dropped first). PPC
    #: alternates between a handful of window lengths, each its own structure.
    max_workspaces: ClassVar[int] = 32

    def __init__(self, **options: Any):
        unknown = set(options) - set(self.defaults) - {"time_limit_s"}
        if unknown:
            raise InvalidOptionError(self.name, unknown, [*self.defaults, "time_limit_s"])
        check_time_limit("time_limit_s", options.get("time_limit_s"))
        self.options: dict[str, Any] = {"time_limit_s": None, **self.defaults, **options}
        self.setup_count = 0
        self.solve_count = 0
        self._workspaces: OrderedDict[Any, Any] = OrderedDict()

    def reset(self) -> None:
        """Drop every workspace, and with it every warm start.

        The next solve of any structure builds its workspace afresh and starts cold,
        exactly as in a new process: a sequence of solves after ``reset()`` gives the
        same solutions and iteration counts whatever was solved before. ``setup_count``
        and ``solve_count`` keep counting.
        """
        self._workspaces.clear()

    def __repr__(self) -> str:
        changed = {k: v for k, v in self.options.items()
                   if k != "time_limit_s" and self.defaults.get(k) != v}
        return f"{type(self).__name__}({', '.join(f'{k}={v!r}' for k, v in changed.items())})"

    # ------------------------------------------------------------------ public
    def prepare(self, problem: QPProblem) -> None:
        """Build (or find) the workspace for ``problem``'s structure, without solving.

        Raises
        ------
        InvalidProblemError
            ``problem`` is malformed.
        """
        self._workspace(problem)

    def solve(self, problem: QPProblem, *, warm_start: WarmStart = None,
              time_limit_s: float | None = None) -> QPSolution:
        """Solve ``problem``.

        Parameters
        ----------
        problem : QPProblem
        warm_start : QPSolution or (n,) array or None
            Starting point. Without it a reused workspace starts from the
            previous solution of the same structure (the usual receding-horizon
            warm start).
        time_limit_s : float or None
            Wall-time budget of this solve in s (> 0); None uses
            ``options["time_limit_s"]`` (None there: no limit). Passed to the
            solver where it takes one; a converged solve that overran it is kept
            and flagged ``time_limit_exceeded``.

        Returns
        -------
        QPSolution
            Every outcome a solver can report is a ``status`` (see
            :class:`QPSolution`), including the library's own solver-failure
            exceptions, which the backend converts where it calls the library
            (``extras["exception"]`` keeps the original).

        Raises
        ------
        InvalidProblemError
            ``problem`` is malformed (shapes, dtypes, NaN/inf; checked on every new
            structure before anything is solved).
        ValueError
            ``time_limit_s`` is not None or a positive number.
        Exception
            Anything else raised inside the backend (a programming error: a
            ``TypeError``, ``AttributeError``, ``IndexError`` ...) propagates
            unchanged; it is never turned into a status.
        """
        t0 = perf_counter()
        limit = self.options["time_limit_s"] if time_limit_s is None else time_limit_s
        if time_limit_s is not None:
            check_time_limit("time_limit_s", time_limit_s)
        self.solve_count += 1
        ws, setup_time = self._workspace(problem)
        t_solve = perf_counter()
        sol = self._solve(ws, problem, warm_start, limit)
        t1 = perf_counter()
        if sol.status == "solved":
            if sol.x is None:  # a bug in the backend, not a solver outcome
                raise TypeError(f"backend {self.name!r} returned status 'solved' without x")
            # x @ x is NaN/inf iff some entry is (or |x| > 1e154, equally unusable).
            if not isfinite(float(sol.x @ sol.x)):
                sol.status = "numerical_error"
                sol.extras["message"] = "the solver reported success with a non-finite x"
        sol.time_limit_exceeded = limit is not None and t1 - t_solve > limit
        sol.solve_time_s = t1 - t0
        sol.setup_time_s = setup_time
        sol.backend = self.name
        return sol

    # ------------------------------------------------------------ for subclasses
    def _key(self, problem: QPProblem) -> Any:
        """Structure key; the default (shapes, bound presence) suits dense backends."""
        return structure_key(problem)

    def _fits(self, ws: Any, problem: QPProblem) -> bool:
        """Whether ``ws`` (found under ``problem``'s key) can take ``problem`` as is."""
        return True

    @abc.abstractmethod
    def _build(self, problem: QPProblem, previous: Any) -> Any:
        """Build a workspace for ``problem`` (``previous``: the one that did not fit)."""

    @abc.abstractmethod
    def _solve(self, ws: Any, problem: QPProblem, warm_start: WarmStart,
               time_limit_s: float | None) -> QPSolution:
        """Load ``problem``'s data into ``ws``, solve, and return the solution.

        Pass ``time_limit_s`` to the solver if it takes a limit. Catch only the
        library's solver-failure exceptions, around the library call that raises
        them, and return them as a status; let everything else propagate.
        """

    # ---------------------------------------------------------------- internal
    def _workspace(self, problem: QPProblem) -> tuple[Any, float]:
        try:
            key = self._key(problem)
        except (AttributeError, TypeError, ValueError):  # e.g. a list where an array goes
            problem.validate()  # raises InvalidProblemError naming the field
            raise
        ws = self._workspaces.get(key)
        if ws is not None and self._fits(ws, problem):
            self._workspaces.move_to_end(key)
            return ws, 0.0
        t0 = perf_counter()
        problem.validate()
        new = self._build(problem, ws)
        self.setup_count += 1
        self._workspaces[key] = new
        self._workspaces.move_to_end(key)
        while len(self._workspaces) > self.max_workspaces:
            self._workspaces.popitem(last=False)
        return new, perf_counter() - t0
