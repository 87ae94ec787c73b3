"""The one problem type every backend accepts and the one solution type it returns.

A convex QP in the OSQP layout::

    minimise    1/2 x^T P x + q^T x
    subject to  l <= A x <= u          (rows may be one-sided: +-inf)
                lb <= x <= ub          (simple bounds, +-inf allowed)
                ||F_i x + g_i||_2 <= r_i   for each cone in ``cones``

``cones`` are optional exact second-order cones. Backends that solve only QPs
(OSQP, CasADi, DAQP) ignore them and use the linear rows labelled
``cone.replaces`` instead (an outer polyhedral model of the same constraint);
a conic backend (CVXPY) drops those rows and imposes the cones exactly.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class SecondOrderCone:
    """``||F x + g||_2 <= r``.

    Attributes
    ----------
    F : (k, n) array
    g : (k,) array
    r : float
    replaces : str
        Label of the linear rows in ``QPProblem.row_labels`` that model the same
        constraint polyhedrally (e.g. ``"vmax"``).
    """

    F: np.ndarray
    g: np.ndarray
    r: float
    replaces: str


@dataclass(frozen=True)
class QPProblem:
    """Dense convex QP (sizes here are tens of variables; dense is fastest).

    Attributes
    ----------
    P : (n, n) symmetric positive semidefinite array
    q : (n,) array
    A : (m, n) array, m may be 0
    l, u : (m,) arrays, entries may be -inf / +inf
    lb, ub : (n,) arrays or None (no simple bounds)
    row_labels : tuple of m str
        Which named constraint each row of ``A`` belongs to (used for
        reporting active constraints and for ``cones``).
    cones : tuple of SecondOrderCone
    """

    P: np.ndarray
    q: np.ndarray
    A: np.ndarray
    l: np.ndarray
    u: np.ndarray
    lb: np.ndarray | None = None
    ub: np.ndarray | None = None
    row_labels: tuple[str, ...] = ()
    cones: tuple[SecondOrderCone, ...] = ()

    @property
    def n(self) -> int:
        return int(self.q.shape[0])

    @property
    def m(self) -> int:
        return int(self.A.shape[0])

    def objective(self, x: np.ndarray) -> float:
        """Cost ``1/2 x'Px + q'x`` of a candidate ``x`` (no solver needed)."""
        return float(0.5 * x @ self.P @ x + self.q @ x)

    def validate(self) -> QPProblem:
        """Check every shape; raise :class:`~solvers.errors.InvalidProblemError`.

        Backends call this whenever they meet a new problem structure (not on every
        solve: a same-structure re-solve only compares shapes). NaN/inf in ``P``,
        ``q`` or ``A`` and NaN in the bounds are reported here too; ``+-inf`` bounds
        are allowed (one-sided rows). ``l > u`` is *not* an error: it is an
        infeasible problem and solving it returns status ``"infeasible"``.

        Returns
        -------
        QPProblem
            ``self``, so ``problem.validate()`` can be chained.
        """
        from solvers.errors import InvalidProblemError

        def _check(name: str, arr: Any, shape: tuple[int, ...], finite: bool) -> None:
            if not isinstance(arr, np.ndarray):
                raise InvalidProblemError(name, f"a numpy array of shape {shape}",
                                          type(arr).__name__)
            if arr.shape != shape:
                raise InvalidProblemError(name, f"shape {shape}", f"shape {arr.shape}")
            if not np.issubdtype(arr.dtype, np.number):
                raise InvalidProblemError(name, "a real (float) array", f"dtype {arr.dtype}")
            bad = ~np.isfinite(arr) if finite else np.isnan(arr)
            if bad.any():
                what = "NaN or inf" if finite else "NaN"
                raise InvalidProblemError(name, f"no {what} entries",
                                          f"{int(bad.sum())} such entries")

        if not isinstance(self.q, np.ndarray) or self.q.ndim != 1:
            raise InvalidProblemError("q", "a 1-D array of shape (n,)",
                                      f"{getattr(self.q, 'shape', type(self.q).__name__)}")
        n = self.q.shape[0]
        if not isinstance(self.A, np.ndarray) or self.A.ndim != 2:
            raise InvalidProblemError("A", f"a 2-D array of shape (m, {n}) (m may be 0)",
                                      f"{getattr(self.A, 'shape', type(self.A).__name__)}")
        m = self.A.shape[0]
        _check("q", self.q, (n,), True)
        _check("P", self.P, (n, n), True)
        _check("A", self.A, (m, n), True)
        _check("l", self.l, (m,), False)
        _check("u", self.u, (m,), False)
        if self.lb is not None:
            _check("lb", self.lb, (n,), False)
        if self.ub is not None:
            _check("ub", self.ub, (n,), False)
        if len(self.row_labels) not in (0, m):
            raise InvalidProblemError("row_labels", f"0 or m = {m} labels",
                                      f"{len(self.row_labels)} labels")
        for i, cone in enumerate(self.cones):
            k = np.shape(cone.g)[0] if np.ndim(cone.g) == 1 else -1
            _check(f"cones[{i}].F", cone.F, (k, n), True)
            _check(f"cones[{i}].g", cone.g, (k,), True)
            if not np.isfinite(cone.r) or cone.r < 0:
                raise InvalidProblemError(f"cones[{i}].r", "a finite radius >= 0", repr(cone.r))
        return self


@dataclass
class QPSolution:
    """What every backend returns.

    Attributes
    ----------
    status : str
        One of :data:`solvers.STATUSES`:

        * ``"solved"``: optimal within the backend's tolerances; ``x`` is finite.
        * ``"infeasible"``: the solver proved (or, for ``l > u``, the backend saw)
          that no ``x`` satisfies the constraints.
        * ``"max_iter"``: stopped at its iteration limit without converging.
        * ``"time_limit"``: stopped by its own time limit without a solution (a
          solve that converged but took longer than the limit is ``"solved"``
          with ``time_limit_exceeded``).
        * ``"numerical_error"``: numerical trouble: an inaccurate or non-finite
          result, cycling, a solver that reported success without a point, or
          CVXPY's ``SolverError`` (Clarabel: numerical error, insufficient
          progress).
        * ``"error"``: the solver found the problem not convex or unbounded
          (``P`` not positive semidefinite), or failed inside the library
          (OSQP's setup exception, a CasADi plugin's exception).

        ``extras["message"]`` says why where the backend decided the status;
        ``extras["exception"]`` holds the ``repr`` of a library exception that
        became a status.
    x : (n,) array or None
        Primal solution. For ``"max_iter"``, ``"time_limit"`` and
        ``"numerical_error"`` some backends (OSQP, CVXPY) leave their last
        iterate here, for diagnosis only: it is not a solution (``found`` is
        False). None when the backend produced nothing usable.
    y : (m,) array or None
        Duals of the ``A`` rows (sign convention of OSQP), where available.
    z : (n,) array or None
        Duals of the simple bounds, where available.
    objective : float or None
    iterations : int
    solve_time_s : float
        Wall time of the solve call (``time.perf_counter``), Python glue included.
    setup_time_s : float
        Wall time spent building or updating the backend workspace.
    time_limit_exceeded : bool
        A time limit was in force and the per-solve phase (update + solve + glue,
        not the one-off workspace build) took longer than it, whatever the status.
    backend : str
    extras : dict
        Backend-specific raw information (raw status code, message, the
        library's exception as ``repr`` ...).
    """

    status: str
    x: np.ndarray | None
    y: np.ndarray | None = None
    z: np.ndarray | None = None
    objective: float | None = None
    iterations: int = 0
    solve_time_s: float = 0.0
    setup_time_s: float = 0.0
    backend: str = ""
    extras: dict[str, Any] = field(default_factory=dict)
    time_limit_exceeded: bool = False

    @property
    def found(self) -> bool:
        """True when the status is ``"solved"`` and ``x`` is finite."""
        return self.status == "solved" and self.x is not None and bool(np.all(np.isfinite(self.x)))
