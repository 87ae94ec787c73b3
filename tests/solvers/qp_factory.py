"""Seeded random QPs for the solver tests (sizes of the PPC problems, SPEC §5).

``n = 1 + 3 w`` variables for an execution window ``w`` in 2..16 and up to ``~10 w``
constraint rows. Every problem is strictly convex with a controlled condition
number, so its optimum is unique and the backends must agree on ``x``.
"""
from __future__ import annotations

import numpy as np

from solvers import QPProblem, QPSolution, backend_class


def window_size(w: int) -> tuple[int, int]:
    """``(n, m)`` of a PPC-like problem for window ``w``."""
    return 1 + 3 * w, 6 * w


def random_spd(rng: np.random.Generator, n: int, cond: float) -> np.ndarray:
    """Symmetric positive definite ``(n, n)`` with eigenvalues log-spaced in ``[1, cond]``."""
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    eig = np.logspace(0.0, np.log10(cond), n)
    return (Q * eig) @ Q.T


def random_rows(rng: np.random.Generator, m: int, n: int, density: float = 0.3) -> np.ndarray:
    """Sparse-ish random ``(m, n)`` constraint matrix, no empty row."""
    A = rng.standard_normal((m, n)) * (rng.random((m, n)) < density)
    for i in np.flatnonzero(~A.any(axis=1)):
        A[i, rng.integers(n)] = 1.0
    return A


def unconstrained_optimum(P: np.ndarray, q: np.ndarray) -> np.ndarray:
    return np.linalg.solve(P, -q)


def inactive_qp(rng: np.random.Generator, w: int,
                cond: float = 1e3) -> tuple[QPProblem, np.ndarray]:
    """A QP whose constraints and bounds are all strictly inactive at the optimum.

    Returns the problem and its exact optimum ``-P^-1 q``.
    """
    n, m = window_size(w)
    P = random_spd(rng, n, cond)
    q = rng.standard_normal(n)
    x = unconstrained_optimum(P, q)
    A = random_rows(rng, m, n)
    ax = A @ x
    slack = 0.1 + rng.random(m)
    l, u = ax - slack, ax + slack
    # One-sided rows too (the other side infinite), as the PPC bounds are.
    one = rng.random(m) < 0.3
    l[one & (rng.random(m) < 0.5)] = -np.inf
    u[one & ~np.isinf(l)] = np.inf
    lb = x - 0.1 - rng.random(n)
    ub = np.full(n, np.inf)
    ub[0] = x[0] + 0.5
    return QPProblem(P, q, A, l, u, lb, ub), x


def active_qp(rng: np.random.Generator, w: int, cond: float = 1e3) -> QPProblem:
    """A feasible QP where a random subset of rows and a bound cut off the
    unconstrained optimum (so they are active at the solution)."""
    n, m = window_size(w)
    P = random_spd(rng, n, cond)
    q = rng.standard_normal(n)
    x_free = unconstrained_optimum(P, q)
    A = random_rows(rng, m, n)
    ax = A @ x_free
    # A point every constraint accepts: feasibility is guaranteed by construction.
    x_feas = x_free * rng.uniform(0.0, 0.5)
    af = A @ x_feas
    cut = rng.random(m) < 0.35
    u = np.where(cut & (ax > af), 0.5 * (ax + af), np.maximum(ax, af) + 0.5)
    l = np.where(cut & (ax < af), 0.5 * (ax + af), np.minimum(ax, af) - 0.5)
    l[~cut & (rng.random(m) < 0.3)] = -np.inf
    lb = np.full(n, -np.inf)
    ub = np.full(n, np.inf)
    lb[0] = min(x_feas[0], 0.5 * (x_free[0] + x_feas[0]))   # may cut x_free[0]
    ub[0] = max(x_feas[0], x_free[0]) + 1.0
    return QPProblem(P, q, A, l, u, lb, ub)


def feasible_qp(seed: int, n: int, m: int, cond: float, tight: float) -> QPProblem:
    """A feasible QP built around a random point ``x0`` (property tests).

    ``tight`` in [0, 1] is the fraction of rows whose bounds pass through
    ``A x0`` (zero slack) rather than leaving room.
    """
    rng = np.random.default_rng(seed)
    P = random_spd(rng, n, cond)
    q = rng.standard_normal(n) * 3.0
    A = random_rows(rng, m, n)
    x0 = rng.standard_normal(n)
    ax = A @ x0
    # Tight rows touch x0 on their upper side only; the lower side keeps a gap, so
    # no row is an equality (see degenerate_qp for those).
    slack = np.where(rng.random(m) < tight, 0.0, rng.random(m))
    l = ax - slack - 0.05 - rng.random(m)
    u = ax + slack
    l[rng.random(m) < 0.2] = -np.inf
    lb = x0 - rng.random(n)
    ub = x0 + rng.random(n)
    return QPProblem(P, q, A, l, u, lb, ub)


def infeasible_qp(n: int = 7) -> QPProblem:
    """``x1 + x2 >= 1`` and ``x1 + x2 <= -1`` on two rows (not a single l > u row)."""
    A = np.zeros((2, n))
    A[:, :2] = 1.0
    return QPProblem(np.eye(n), np.ones(n), A, np.array([1.0, -np.inf]),
                     np.array([np.inf, -1.0]))


def box_vs_cone_qp() -> QPProblem:
    """``min ||x - (2, 2)||^2`` with the box ``|x_i| <= 1`` labelled ``"vmax"`` and the
    cone ``||x|| <= 1`` that it models: the box optimum is (1, 1), the cone's (1, 1)/sqrt 2."""
    from solvers import SecondOrderCone

    P = 2.0 * np.eye(2)
    q = np.array([-4.0, -4.0])
    A = np.eye(2)
    cone = SecondOrderCone(F=np.eye(2), g=np.zeros(2), r=1.0, replaces="vmax")
    return QPProblem(P, q, A, -np.ones(2), np.ones(2), row_labels=("vmax", "vmax"),
                     cones=(cone,))


def degenerate_qp(seed: int, n: int = 7, m: int = 14) -> QPProblem:
    """``m > n`` consistent equality rows (``l == u``) through one point: feasible,
    but its active set is linearly dependent."""
    rng = np.random.default_rng(seed)
    A = random_rows(rng, m, n)
    b = A @ rng.standard_normal(n)
    return QPProblem(random_spd(rng, n, 10.0), rng.standard_normal(n), A, b, b.copy())


#: A constraint is taken as active when its multiplier exceeds this (relative to 1 +
#: the largest) and its slack at the guess is below _ACTIVE_SLACK (O(1) data). Both:
#: an interior-point guess gives near-active constraints multipliers ~ gap / slack
#: (measured: 1.8e-9 on a row with slack 2.5e-4).
_ACTIVE_MULT = 1e-9
_ACTIVE_SLACK = 1e-8
#: Slack of the exact solution's verification (O(1) data; LAPACK's error is ~1e-14).
_KKT_TOL = 1e-10


def exact_solution(problem: QPProblem, guess: QPSolution) -> QPSolution:
    """The exact optimum on the active set that ``guess`` identifies, verified.

    A row or bound whose multiplier in ``guess`` (OSQP convention: > 0 at the upper
    side) exceeds ``1e-9 (1 + max |multiplier|)`` in magnitude and whose slack at
    ``guess.x`` on that side is below 1e-8 is taken as active there; the
    equality-constrained KKT system ``[[P, C'], [C, 0]]`` of those constraints is
    solved with LAPACK. The result is accepted only if it is a KKT point within
    1e-10: every row and bound satisfied and every multiplier of the right sign
    (stationarity holds by construction). So the answer does not inherit the
    guessing solver's tolerance: it is exact, or the test fails here.
    """
    n, m = problem.n, problem.m
    y = np.zeros(m) if guess.y is None else guess.y
    z = np.zeros(n) if guess.z is None else guess.z
    thr = _ACTIVE_MULT * (1.0 + max(np.abs(y).max(initial=0.0), np.abs(z).max(initial=0.0)))
    eye = np.eye(n)
    lb = np.full(n, -np.inf) if problem.lb is None else problem.lb
    ub = np.full(n, np.inf) if problem.ub is None else problem.ub
    ax, x0 = problem.A @ guess.x, guess.x
    # (matrix rows, right-hand sides, which constraints, sign the multiplier must have)
    groups = [
        (problem.A, problem.u, (y > thr) & (problem.u - ax <= _ACTIVE_SLACK), +1),
        (problem.A, problem.l, (y < -thr) & (ax - problem.l <= _ACTIVE_SLACK), -1),
        (eye, ub, (z > thr) & (ub - x0 <= _ACTIVE_SLACK), +1),
        (eye, lb, (z < -thr) & (x0 - lb <= _ACTIVE_SLACK), -1),
    ]
    C = np.vstack([M[sel] for M, _, sel, _ in groups])
    d = np.concatenate([b[sel] for _, b, sel, _ in groups])
    k = C.shape[0]
    K = np.block([[problem.P, C.T], [C, np.zeros((k, k))]])
    sol = np.linalg.solve(K, np.concatenate([-problem.q, d]))
    x, lam = sol[:n], sol[n:]
    y_exact, z_exact = np.zeros(m), np.zeros(n)
    start = 0
    for i, (_, _, sel, sign) in enumerate(groups):
        count = int(sel.sum())
        part = lam[start:start + count]
        start += count
        assert np.all(sign * part >= -_KKT_TOL), f"active-set guess: a multiplier of the wrong sign ({part})"
        (y_exact if i < 2 else z_exact)[sel] = part
    ax = problem.A @ x
    viol = max(np.max(ax - problem.u, initial=0.0), np.max(problem.l - ax, initial=0.0),
               np.max(x - ub, initial=0.0), np.max(lb - x, initial=0.0))
    assert viol <= _KKT_TOL, f"active-set guess: the exact KKT point violates a constraint by {viol:.2e}"
    return QPSolution("solved", x, y=y_exact, z=None if problem.lb is None and problem.ub is None
                      else z_exact, objective=problem.objective(x), backend="exact")


def equality_optimum(problem: QPProblem) -> np.ndarray:
    """Exact optimum of a problem whose rows are all equalities (``l == u``) and that has
    no bounds, rank-deficient rows allowed: ``x = x_p + N w`` over the null space ``N``
    of ``A`` (SVD), ``w`` from the reduced system ``N'PN w = -N'(P x_p + q)``."""
    assert np.array_equal(problem.l, problem.u) and problem.lb is None and problem.ub is None
    x_p = np.linalg.lstsq(problem.A, problem.l, rcond=None)[0]
    _, s, Vt = np.linalg.svd(problem.A)
    rank = int(np.sum(s > s.max() * max(problem.A.shape) * np.finfo(float).eps))
    N = Vt[rank:].T
    if N.shape[1] == 0:
        return x_p
    w = np.linalg.solve(N.T @ problem.P @ N, -N.T @ (problem.P @ x_p + problem.q))
    return x_p + N @ w


class ExactReference:
    """The exact optimum, trusted independently of any backend's tolerance.

    CVXPY/Clarabel at 1e-13 (on the linear rows) only *guesses* the active set; the
    answer is the KKT solution on that set, solved with LAPACK and accepted only if
    it verifies (``qp_factory.exact_solution``). So the cvxpy row of the table is
    compared with an exact solution, not with itself.
    """

    def __init__(self) -> None:
        self.guesser = backend_class("cvxpy")(use_cones=False)

    def solve(self, problem: QPProblem) -> QPSolution:
        guess = self.guesser.solve(problem)
        assert guess.status == "solved", guess.extras
        return exact_solution(problem, guess)
