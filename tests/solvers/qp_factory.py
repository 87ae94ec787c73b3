"""Seeded random QPs for the solver tests (sizes of the PPC problems, SPEC §5).

``n = 1 + 3 w`` variables for an execution window ``w`` in 2..16 and up to ``~10 w``
constraint rows. Every problem is strictly convex with a controlled condition
number, so its optimum is unique and the backends must agree on ``x``.
"""
from __future__ import annotations

import numpy as np

from solvers import QPProblem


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
