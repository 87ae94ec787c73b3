"""Applying a correction ``(alpha, n, d)`` to a real action chunk (SPEC §3).

A chunk is ``(T_policy, 7)``: xyz translation per step (m/step, world frame), three
axis-angle rotation deltas (rad/step) and one gripper command. Only its first ``T``
rows enter the wrapper.

Pace is a time compression. Let ``C(tau)`` be the chunk's planned cumulative
translation at model time ``tau`` (steps): the sum of the rows before ``floor(tau)``
plus the fraction ``tau - floor(tau)`` of row ``floor(tau)`` (piecewise linear).
Output step ``k`` carries::

    xyz_k = C(alpha*(k+1)) - C(alpha*k) + d_k
    rot_k, grip_k = chunk[floor(alpha*k)]

For a constant chunk (every row ``dp``) this is exactly ``alpha*dp + d_k``.

Beyond the ``T`` entered rows (``alpha*n`` may exceed ``T`` by less than ``alpha``,
because ``K_exec = ceil(T/alpha)``) ``C`` is extrapolated at the last entered row's
rate, ``C(tau) = C(T) + (tau - T) * chunk[T-1]``: the plan is continued as it was
heading, so a constant chunk stays exactly ``alpha*dp + d_k`` and the rows past ``T``
(which the policy produced but the wrapper was told not to use) are never read.
Rotation and gripper of an output step come from the last entered row in that case.

``alpha == 1`` with all ``d == 0`` returns ``chunk[:n]`` bit for bit (a copy, no
arithmetic), so static scenes are untouched (SPEC §2 "Identity").
"""
from __future__ import annotations

import numpy as np

_STEPS = np.arange(4097, dtype=float)
_accumulate = np.add.accumulate


def _rows_and_fractions(alpha: float, n: int, T: int) -> tuple[np.ndarray, np.ndarray]:
    """Row ``floor(alpha*k)`` (clipped to the last entered row) and ``alpha*k - row - 1``, k = 0..n."""
    tau = alpha * _STEPS[: n + 1] if n < _STEPS.size else alpha * np.arange(n + 1, dtype=float)
    row = tau.astype(np.intp)
    if alpha * n >= T - 1:                   # some end reaches the last entered row or beyond
        np.minimum(row, T - 1, out=row)
    tau -= row
    tau -= 1.0
    return row, tau


def warp_xyz(xyz: np.ndarray, alpha: float, n: int) -> np.ndarray:
    """Planned translation of each output step under pace ``alpha`` (no path offsets).

    Parameters
    ----------
    xyz : (T, 3) array
        The entered rows' translation (m/step); ``T >= 1``.
    alpha : float
        Pace factor (> 0; >= 1 in PPC).
    n : int
        Number of output steps.

    Returns
    -------
    (n, 3) array (m/step): ``C(alpha*(k+1)) - C(alpha*k)``, k = 0..n-1.
    """
    T = xyz.shape[0]
    if alpha == 1.0 and n <= T:
        return xyz[:n].copy()
    row, frac_m1 = _rows_and_fractions(alpha, n, T)
    # C(tau) = cum_inclusive[row] + (tau - row - 1) * xyz[row]  (= sum of rows < row + fraction).
    C = _accumulate(xyz, axis=0).take(row, axis=0)
    C += frac_m1[:, None] * xyz.take(row, axis=0)
    return C[1:] - C[:-1]


def warp_xyz_with_slope(xyz: np.ndarray, alpha: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`warp_xyz` and its derivative with respect to alpha.

    ``d/dalpha [C(alpha(k+1)) - C(alpha k)] = (k+1) xyz[row(alpha(k+1))] - k xyz[row(alpha k)]``
    (the rate of the row each end falls in; right derivative at a row boundary). For a
    constant chunk it is ``dp`` for every step.

    Returns
    -------
    base : (n, 3) array (m/step)
    slope : (n, 3) array (m/step per unit alpha)
    """
    T = xyz.shape[0]
    row, frac_m1 = _rows_and_fractions(alpha, n, T)
    X = xyz.take(row, axis=0)                                   # rate at each end, (n+1, 3)
    C = _accumulate(xyz, axis=0).take(row, axis=0)
    C += frac_m1[:, None] * X
    X *= _STEPS[: n + 1, None] if n < _STEPS.size else np.arange(n + 1, dtype=float)[:, None]
    base = xyz[:n].copy() if (alpha == 1.0 and n <= T) else C[1:] - C[:-1]
    return base, X[1:] - X[:-1]


def warp_chunk(chunk: np.ndarray, alpha: float, n: int, deltas: np.ndarray, T: int) -> np.ndarray:
    """Apply pace ``alpha`` and path offsets ``deltas`` to a chunk (SPEC §3).

    Parameters
    ----------
    chunk : (T_policy, 7) array
        Policy chunk, ``T_policy >= T``.
    alpha : float
        Pace factor.
    n : int
        Output steps (``K_exec``), ``1 <= n``.
    deltas : (n, 3) array
        Path offsets ``d_k`` (m/step).
    T : int
        Rows of the chunk that enter the wrapper.

    Returns
    -------
    (n, 7) array in the chunk's layout. ``chunk[:n].copy()`` when ``alpha == 1`` and
    every delta is zero.
    """
    if alpha == 1.0 and n <= T:
        out = chunk[:n].copy()
        if deltas.any():
            out[:, :3] += deltas
        return out
    row, frac_m1 = _rows_and_fractions(alpha, n, T)
    A = chunk.take(row, axis=0)                      # rows alpha*k falls in, k = 0..n
    C = _accumulate(chunk[:T, :3], axis=0).take(row, axis=0)
    C += frac_m1[:, None] * A[:, :3]
    out = A[:-1]                                     # rotation, gripper of row floor(alpha*k)
    np.subtract(C[1:], C[:-1], out=out[:, :3])
    out[:, :3] += deltas
    return out


def warp_batch(chunks: np.ndarray, alpha: np.ndarray, n: np.ndarray, deltas: np.ndarray, T: int) -> np.ndarray:
    """Vectorised :func:`warp_chunk` over ``B`` chunks.

    Parameters
    ----------
    chunks : (B, T_policy, 7) array
    alpha : (B,) array
    n : (B,) int array
        Output steps per chunk.
    deltas : (B, n_max, 3) array, ``n_max = max(n)``
        Rows ``>= n[b]`` are ignored.
    T : int

    Returns
    -------
    (B, n_max, 7) array; rows ``>= n[b]`` are zero. A chunk with ``alpha == 1`` and
    zero deltas gets its first ``n[b]`` rows bit for bit; every row equals
    :func:`warp_chunk` on that chunk.
    """
    B = chunks.shape[0]
    n_max = deltas.shape[1]
    # Same arithmetic as warp_chunk, so every row equals the single-chunk result.
    tau = alpha[:, None] * np.arange(n_max + 1, dtype=float)          # (B, n_max+1)
    row = tau.astype(np.intp)
    np.minimum(row, T - 1, out=row)
    tau -= row
    tau -= 1.0
    bidx = np.arange(B)[:, None]
    A = chunks[bidx, row]                                             # (B, n_max+1, 7)
    C = _accumulate(chunks[:, :T, :3], axis=1)[bidx, row]
    C += tau[:, :, None] * A[:, :, :3]
    out = A[:, :-1]
    np.subtract(C[:, 1:], C[:, :-1], out=out[:, :, :3])
    # alpha == 1: no compression, the rows themselves (as warp_chunk does).
    unit = alpha == 1.0
    if unit.any() and n_max <= T:
        out[unit] = chunks[unit, :n_max]
    out[:, :, :3] += deltas
    # Identity chunks: bit for bit (x + 0.0 would turn -0.0 into +0.0).
    ident = unit & ~deltas.reshape(B, -1).any(axis=1)
    if ident.any() and n_max <= T:
        out[ident] = chunks[ident, :n_max]
    out[np.arange(n_max)[None, :] >= n[:, None]] = 0.0
    return out
