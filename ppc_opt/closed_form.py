"""Closed forms of the PPC cost (SPEC §2; paper App. A).

The cost over an execution window of ``n`` env steps is::

    L(alpha, d) = 1/2 sum_{j=1..n} || j*alpha*dp + sigma_j - ptilde_j ||^2 + lam/2 sum_k ||d_k||^2
    sigma_j = d_0 + ... + d_{j-1},   ptilde_j = j*dp + j*v + 1/2 j^2 a

All vectors are metres per env step (``a``: metres per env step squared), world frame.

Exact optimum (derived in docs/derivation.md). Write ``t = alpha - 1`` and stack the
waypoint targets ``W = c v' + c2 a'/2`` with ``c_j = j`` and ``c2_j = j^2``. For fixed
``t`` the cost is a ridge regression in ``d`` whose solution is
``d = G (W - t c dp')`` with ``G = (S'S + lam I)^{-1} S'`` (``S`` the lower-triangular
summation matrix), i.e.::

    d_k = g1[k] * (v - t*dp) + g2[k] * a/2,      g1 = G c,  g2 = G c2

and the reduced cost is a 1-D convex quadratic in ``t`` with minimiser::

    t* = (dp.v + kappa * dp.a/2) / |dp|^2,       kappa = (c2' M c) / (c' M c),  M = I - S G

``g1`` is the paper's Fibonacci / cosh profile (App. A.5, A.7); ``g2`` and ``kappa`` are
the second-order coefficients that the paper's printed formulas (App. A.8) get wrong.

Inference latency (our extension, docs/derivation.md): a chunk that starts executing
``L`` steps after the observation it was planned from sees the target ``L`` steps
further on, ``w_j = (j+L) v + (j+L)^2 a/2``. The same algebra with ``G 1 = g0`` and
``mu = (1' M c)/(c' M c)`` gives ``t* = ((1 + L mu) dp.v + (kappa + 2L + L^2 mu) dp.a/2)
/ |dp|^2`` and ``d_k = g1[k] (v - t dp) + L g0[k] v + (g2 + 2L g1 + L^2 g0)[k] a/2``.
Because the reduced cost is a convex quadratic in ``t``, clamping ``t`` to its interval
and then taking ``d`` for that ``t`` is the exact optimum of the bound-constrained
problem as well (SPEC §2 "Clamping").
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from ppc_opt.config import PPCConfig

#: Below this planned per-step TCP displacement (m/step) the chunk "plans no
#: translation": alpha is fixed at 1 and the path channel absorbs all of v (SPEC §2).
DP_EPS_M = 1e-6


def k_exec(alpha: float, T: int, K: int, H_eff: int, cap: int | None = None) -> int:
    """Execution window ``max(K, min(ceil(T/alpha), T, H_eff))`` (paper App. A.9).

    ``cap`` (the latch's ``T//4``, SPEC §4) bounds it from above; the result is never
    below 1.
    """
    n = max(K, min(math.ceil(T / alpha - 1e-12), T, H_eff))
    if cap is not None:
        n = min(n, cap)
    return max(1, n)


def consistent_window(t_of: Callable[[int], float], n0: int, T: int, K: int, H_eff: int,
                      cap: int | None = None) -> tuple[int, float, bool]:
    """A window ``n`` and pace ``t = alpha - 1`` with ``n == K_exec(alpha)`` (SPEC §2).

    ``t_of(n)`` is the optimal unclamped pace of window ``n`` (it depends on ``n`` in
    second order and with a latency lead). Write ``f(n) = K_exec(1 + clamp(t_of(n)))``
    and ``g(n) = f(n) - n``. Starting at ``n0`` (the first-order window), walk one
    window at a time in the direction ``g`` points (``g > 0``: the window's optimal
    alpha is too small for it, try a longer window) until ``g`` is zero or changes
    sign:

    * ``g(m) = 0``: a fixed point; ``(1 + t_of(m), m)`` is the exact optimum of the
      cost over window ``m`` and consistent.
    * ``g`` changes sign between ``m`` and ``m + 1`` (``g(m) > 0 > g(m+1)``): no
      fixed point there (the iteration ``n -> f(n)`` would cycle between the two).
      Both windows' optima lie across the boundary ``alpha = T/m`` between them,
      which is the optimum of window ``m``'s cost over the alphas whose window is
      ``m`` (a convex quadratic in ``t``, minimised at the end of the interval):
      return ``(T/m, m)``.

    The walk always ends: ``g >= 0`` at the shortest window and ``g <= 0`` at the
    longest. For a monotone ``f`` (acceleration without lead) it returns the limit
    of the fixed-point iteration started at ``n0``. docs/derivation.md has the
    derivation; usually ``g(n0) = 0`` and this costs one ``t_of`` call.

    Returns
    -------
    n : int
    t_raw : float
        ``t_of(n)`` for a fixed point, ``T/n - 1`` for a boundary.
    boundary : bool
    """
    t_max = T / K - 1.0

    def f(t: float) -> int:  # the window the pace factor 1 + t (clamped) asks for
        return k_exec(1.0 + min(max(t, 0.0), t_max), T, K, H_eff, cap)

    t = t_of(n0)
    fn = f(t)
    if fn == n0:
        return n0, t, False
    step = 1 if fn > n0 else -1
    n = n0
    for _ in range(T):
        m = n + step
        tm = t_of(m)
        fm = f(tm)
        if fm == m:
            return m, tm, False
        if (fm > m) != (step > 0):
            nb = min(n, m)
            return nb, T / nb - 1.0, True
        n = m
    raise RuntimeError("consistent_window: the walk left the window range")  # unreachable: see above


# ---------------------------------------------------------------------------
# Path profiles (first-order branch g1)


def fibonacci_profile(n: int) -> np.ndarray:
    """``1 - F_{2k+1}/F_{2n+1}``, k = 0..n-1: the lam = 1 path profile (paper eq. delta_fib).

    Returns
    -------
    (n,) array, dimensionless.
    """
    fib = [0, 1]
    while len(fib) <= 2 * n + 1:
        fib.append(fib[-1] + fib[-2])
    denom = float(fib[2 * n + 1])
    return np.array([1.0 - fib[2 * k + 1] / denom for k in range(n)])


def cosh_profile(n: int, lam: float) -> np.ndarray:
    """``1 - cosh((k+1/2) w) / cosh((n+1/2) w)``, ``w = arccosh(1 + 1/(2 lam))`` (paper eq. delta_cosh).

    Returns
    -------
    (n,) array, dimensionless. Equals :func:`fibonacci_profile` at ``lam = 1``.
    """
    w = math.acosh(1.0 + 0.5 / lam)
    k = np.arange(n, dtype=float)
    # Ratio of cosh written with exponentials of non-positive arguments: no overflow
    # for large windows or small lam.
    num = np.exp((k - n) * w) + np.exp(-(k + n + 1.0) * w)
    den = 1.0 + math.exp(-(2.0 * n + 1.0) * w)
    return 1.0 - num / den


def linear_profile(n: int) -> np.ndarray:
    """``1 - k/n``: the "linear delta" ablation of the paper's Table 2."""
    return 1.0 - np.arange(n, dtype=float) / n


def lucas_profile(n: int) -> np.ndarray:
    """The paper's printed second-order profile ``Lambda_k(n)`` (App. A.8), k = 0..n-1.

    ``Lambda_k = (2k+1) - L_{2k+1} + F_{2k+1}/F_{2n+1} (L_{2n+1} - (2n+1))`` with Lucas
    numbers ``L_0 = 2, L_1 = 1``. Kept for reproduction; it is not the optimum (SPEC §2).
    """
    fib = [0, 1]
    luc = [2, 1]
    while len(fib) <= 2 * n + 1:
        fib.append(fib[-1] + fib[-2])
        luc.append(luc[-1] + luc[-2])
    tail = luc[2 * n + 1] - (2 * n + 1)
    return np.array(
        [(2 * k + 1) - luc[2 * k + 1] + fib[2 * k + 1] / fib[2 * n + 1] * tail for k in range(n)],
        dtype=float,
    )


def paper_alpha_coefficient(n: int) -> float:
    """The paper's second-order pace coefficient ``3n(n+1) / (4(2n+1))`` (= S3 / (2 S2))."""
    return 3.0 * n * (n + 1) / (4.0 * (2 * n + 1))


# ---------------------------------------------------------------------------
# Exact coefficients per window


@dataclass(frozen=True)
class WindowCoefficients:
    """Coefficients of the exact optimum for one window length ``n`` and weight ``lam``.

    Attributes
    ----------
    n : int
    lam : float
    g1 : (n,) array
        First-order path profile (equals :func:`cosh_profile`).
    g2 : (n,) array
        Response of ``d_k`` to ``a/2`` at fixed alpha.
    kappa : float
        ``t* = (dp.v + kappa dp.a/2) / |dp|^2``.
    g0 : (n,) array
        Response of ``d_k`` to a constant target offset (the latency lead).
    mu : float
        Pace response to a constant offset, ``(1' M c) / (c' M c)``.
    """

    n: int
    lam: float
    g1: np.ndarray
    g2: np.ndarray
    kappa: float
    g0: np.ndarray
    mu: float


@lru_cache(maxsize=4096)
def window_coefficients(n: int, lam: float) -> WindowCoefficients:
    """Exact-optimum coefficients for window ``n`` (steps) and path weight ``lam`` (cached)."""
    if n < 1:
        raise ValueError(f"n: expected a window length >= 1, got {n}")
    if not lam > 0:
        raise ValueError(f"lam: expected a path-effort weight > 0, got {lam}")
    S = np.tril(np.ones((n, n)))
    G = np.linalg.solve(S.T @ S + lam * np.eye(n), S.T)
    M = np.eye(n) - S @ G
    c = np.arange(1, n + 1, dtype=float)
    c2 = c * c
    cMc = float(c @ M @ c)
    kappa = float(c2 @ M @ c) / cMc
    mu = float(M.sum(axis=0) @ c) / cMc
    g1 = cosh_profile(n, lam)
    g2 = G @ c2
    g0 = G.sum(axis=1)
    for arr in (g1, g2, g0):
        arr.flags.writeable = False
    return WindowCoefficients(n=n, lam=float(lam), g1=g1, g2=g2, kappa=kappa, g0=g0, mu=mu)


@lru_cache(maxsize=1024)
def _profile(kind: str, n: int, lam: float) -> np.ndarray:
    # The first-order profile needs no linear solve: a lam that changes every reset
    # (the confidence filter's 1/K_kal) costs one cosh evaluation, not a solve.
    prof = linear_profile(n) if kind == "linear" else cosh_profile(n, lam)
    prof.flags.writeable = False
    return prof


# ---------------------------------------------------------------------------
# Single chunk


class ClosedForm(NamedTuple):
    """Result of :func:`solve_closed` (an immutable record; a NamedTuple because it is
    built on the hot path, where a frozen dataclass costs 0.5 us more).

    Attributes
    ----------
    alpha : float
        Pace factor used (after clamping to [1, T/K] and the optional filter).
    alpha_raw : float
        Unclamped optimum ``1 + t*`` (before clamp and filter).
    n : int
        Execution window (env steps) the deltas are computed for.
    t : float
        ``alpha - 1``.
    deltas : (n, 3) array
        Path offsets ``d_k`` (m/step).
    residual : (3,) array
        ``v - t dp``: the part of the target motion the pace channel leaves to the
        path channel (``A*`` of the paper in first order), m/step.
    boundary : bool
        The pair ``(alpha, n)`` sits on a window boundary (``alpha = T/n``, see
        :func:`consistent_window`): no window's own optimum is consistent, and
        ``alpha_raw`` is that boundary alpha.
    """

    alpha: float
    alpha_raw: float
    n: int
    t: float
    deltas: np.ndarray
    residual: np.ndarray
    boundary: bool = False


def paper_lead_mu(n: int) -> float:
    """``S1/S2 = 3/(2n+1)``: the pace response to a constant target offset under the
    paper's assumption that the path channel is perpendicular to the plan (``M = I``;
    docs/derivation.md "Latency lead under second_order='paper'")."""
    return 3.0 / (2 * n + 1)


def _pace_coefficients(cfg: PPCConfig, n: int, lam: float, lead: float, accel: bool) -> tuple[float, float]:
    """``(kv, ka)`` with ``t* = (kv dp.v + ka dp.a/2) / |dp|^2`` for window ``n``."""
    if cfg.second_order == "paper":
        if not lead:
            return 1.0, 2.0 * paper_alpha_coefficient(n)
        # The printed coefficient is S3/S2 = kappa at M = I; the lead adds the same terms
        # as in the exact case with mu at M = I (S1/S2).
        mu = paper_lead_mu(n)
        return 1.0 + lead * mu, 2.0 * paper_alpha_coefficient(n) + 2.0 * lead + lead * lead * mu
    if not lead and not accel:
        return 1.0, 0.0
    wc = window_coefficients(n, lam)
    return 1.0 + lead * wc.mu, wc.kappa + 2.0 * lead + lead * lead * wc.mu


def _t_raw(cfg: PPCConfig, dp: np.ndarray, v: np.ndarray, a: np.ndarray | None,
           dp_norm2: float, n: int, lam: float, lead: float = 0.0) -> float:
    """Unclamped ``t = alpha - 1`` for window ``n`` under the configured variant."""
    kv, ka = _pace_coefficients(cfg, n, lam, lead, a is not None)
    if not cfg.alpha_cos_theta:
        # Ablation "alpha w/o cos-theta": magnitudes instead of projections.
        dpn = math.sqrt(dp_norm2)
        t = kv * float(np.linalg.norm(v)) / dpn
        if a is not None:
            t += 0.5 * ka * float(np.linalg.norm(a)) / dpn
        return t
    t = kv * float(dp @ v) / dp_norm2
    if a is not None:
        t += 0.5 * ka * float(dp @ a) / dp_norm2
    return t


def solve_closed(
    dp: np.ndarray,
    v: np.ndarray,
    a: np.ndarray | None,
    config: PPCConfig,
    *,
    lam: float | None = None,
    kexec_cap: int | None = None,
    alpha_filter: Callable[[float], float] | None = None,
    lead_steps: float = 0.0,
) -> ClosedForm:
    """Closed-form PPC correction of one chunk (SPEC §2).

    Parameters
    ----------
    dp : (3,) array
        Representative planned per-step TCP displacement (m/step).
    v : (3,) array
        Target displacement per env step (m/step), already capped to ``V_max*dt``.
    a : (3,) array or None
        Target acceleration (m/step^2); ignored when ``config.second_order == "off"``.
    config : PPCConfig
        Chunk geometry, cost weight, variant and ablation switches. Inputs are assumed
        validated (``ppc_opt.correct`` does it).
    lam : float, optional
        Overrides ``config.lam`` (the confidence filter's ``1/K_kal``, SPEC §4).
    kexec_cap : int, optional
        Upper bound on the execution window (the latch's ``T//4``).
    alpha_filter : callable, optional
        ``alpha -> alpha`` applied once to the clamped optimum (the Kalman filter);
        the window and the path channel then follow the filtered alpha.
    lead_steps : float
        Env steps between the observation the chunk was planned from and the start of
        its execution (inference latency); the target is led by that many steps
        (module docstring; for ``second_order="paper"`` the paper's formulas extended
        under their own assumption, docs/derivation.md).

    Returns
    -------
    ClosedForm

    Notes
    -----
    ``config.alpha_fixed`` replaces the pace law's alpha by a constant (paper Fig. 5b):
    the window is ``K_exec(alpha_fixed)`` (no window walk: the pair is consistent by
    construction), ``alpha_filter`` is not called, and the path channel is computed as
    without the switch for that window, i.e. from the residual of the *dynamic* pace
    (``v - t_dyn dp``): only the compression factor is replaced. ``config.lucas_branch``
    False drops the path channel's perpendicular-acceleration response (docs/derivation.md).
    """
    cfg = config
    lam = cfg.lam if lam is None else float(lam)
    lead = float(lead_steps)
    if a is not None and (cfg.second_order == "off" or not a.any()):
        a = None
    T, K, H = cfg.T, cfg.K, cfg.H_eff
    t_max = T / K - 1.0
    dp_norm2 = float(dp @ dp)
    pace_on = cfg.use_alpha and dp_norm2 > DP_EPS_M * DP_EPS_M

    boundary = False
    if pace_on:
        if cfg.alpha_cos_theta:  # the hot path, inlined: t = dp.v / |dp|^2
            t_raw = float(dp @ v) / dp_norm2
        else:
            t_raw = _t_raw(cfg, dp, v, None, dp_norm2, H, lam)
        n = k_exec(1.0 + min(max(t_raw, 0.0), t_max), T, K, H, kexec_cap)
        if a is not None or lead:
            # First-order t without lead does not depend on n; with acceleration or a
            # lead it does (kappa(n), mu(n)) while n = K_exec(alpha): find a consistent
            # pair by the window walk (docs/derivation.md "Consistent window").
            if cfg.alpha_fixed is None:
                n, t_raw, boundary = consistent_window(
                    lambda m: _t_raw(cfg, dp, v, a, dp_norm2, m, lam, lead), n, T, K, H, kexec_cap)
        if cfg.alpha_fixed is not None:
            # Fixed pace: its own window; the path channel keeps the dynamic pace's
            # residual for that window (only the compression factor is replaced).
            n = k_exec(float(cfg.alpha_fixed), T, K, H, kexec_cap)
            if a is not None or lead:
                t_raw = _t_raw(cfg, dp, v, a, dp_norm2, n, lam, lead)
        t = min(max(t_raw, 0.0), t_max)
    else:
        t_raw = t = 0.0
        n = k_exec(1.0, T, K, H, kexec_cap)

    alpha = 1.0 + t
    if alpha_filter is not None and not (pace_on and cfg.alpha_fixed is not None):
        alpha = min(max(float(alpha_filter(alpha)), 1.0), T / K) if pace_on else 1.0
        t = alpha - 1.0
        n = k_exec(alpha, T, K, H, kexec_cap)

    residual = v - t * dp if t != 0.0 else v.copy()
    if not cfg.use_delta:
        deltas = np.zeros((n, 3))
    elif cfg.second_order == "paper":
        deltas = _paper_deltas(cfg, dp, v, a, dp_norm2, n, lam, pace_on, lead)
    else:
        base = v if not cfg.delta_perp_projection else residual
        # Broadcasting, not np.outer (which re-validates and ravels its inputs).
        deltas = _profile(cfg.path_profile, n, lam)[:, None] * base
        if a is not None or lead:
            wc = window_coefficients(n, lam)
            if lead:
                deltas += (lead * wc.g0)[:, None] * v
            if a is not None:
                a_in = a if cfg.lucas_branch else _parallel(a, dp, dp_norm2)
                deltas += (wc.g2 + 2.0 * lead * wc.g1 + lead * lead * wc.g0)[:, None] * (0.5 * a_in)
    if pace_on and cfg.alpha_fixed is not None:
        alpha = float(cfg.alpha_fixed)
        return ClosedForm(alpha=alpha, alpha_raw=alpha, n=n, t=alpha - 1.0, deltas=deltas, residual=residual)
    return ClosedForm(alpha=alpha, alpha_raw=1.0 + t_raw, n=n, t=t, deltas=deltas, residual=residual,
                      boundary=boundary)


def _parallel(a: np.ndarray, dp: np.ndarray, dp_norm2: float) -> np.ndarray:
    """The component of ``a`` along the plan ``dp`` (zero when the chunk plans no translation:
    then every direction is perpendicular to it)."""
    if dp_norm2 > DP_EPS_M * DP_EPS_M:
        return (float(dp @ a) / dp_norm2) * dp
    return np.zeros(3)


def _paper_deltas(cfg: PPCConfig, dp: np.ndarray, v: np.ndarray, a: np.ndarray | None,
                  dp_norm2: float, n: int, lam: float, pace_on: bool, lead: float = 0.0) -> np.ndarray:
    """The paper's printed path channel: ``profile_k A* + Lambda_k(n) B*`` (App. A.8).

    ``A* = v - (alpha_1 - 1) dp`` with ``alpha_1`` the clamped first-order pace (so
    ``A* = v_perp`` unless clamped, App. A.4), ``B* = a_perp / 2``. ``Lambda`` is
    defined by the paper at lam = 1 only and is used as printed for any lam.
    ``config.lucas_branch=False`` drops the ``Lambda_k(n) B*`` term.

    With a latency lead ``L`` (docs/derivation.md) the same assumption (the path channel
    absorbs the perpendicular targets ``(j+L) v_perp + (j+L)^2 a_perp/2``) adds
    ``L g0_k A*`` and ``(2L g1 + L^2 g0)_k B*``; ``L = 0`` is the printed form exactly.
    """
    if pace_on:
        t1 = min(max(float(dp @ v) / dp_norm2, 0.0), cfg.T / cfg.K - 1.0) if cfg.use_alpha else 0.0
        A = v if not cfg.delta_perp_projection else v - t1 * dp
    else:
        A = v
    deltas = np.outer(_profile(cfg.path_profile, n, lam), A)
    wc = window_coefficients(n, lam) if lead else None
    if wc is not None:
        deltas += np.outer(lead * wc.g0, A)
    if a is not None and cfg.lucas_branch:
        a_perp = a - (float(dp @ a) / dp_norm2) * dp if dp_norm2 > DP_EPS_M * DP_EPS_M else a
        if not cfg.delta_perp_projection:
            a_perp = a
        resp = lucas_profile(n)
        if wc is not None:
            resp = resp + 2.0 * lead * wc.g1 + lead * lead * wc.g0
        deltas += np.outer(resp, 0.5 * a_perp)
    return deltas


# ---------------------------------------------------------------------------
# Batch (vectorised over chunks)


@lru_cache(maxsize=64)
def _tables(T: int, lam: float, kind: str) -> dict[str, np.ndarray]:
    """Zero-padded coefficient tables indexed by window n = 0..T (rows (T+1, T) or (T+1,))."""
    tab: dict[str, np.ndarray] = {k: np.zeros((T + 1, T)) for k in ("prof", "g1", "g2", "g0")}
    tab.update({k: np.zeros(T + 1) for k in ("kappa", "mu")})
    for n in range(1, T + 1):
        wc = window_coefficients(n, lam)
        tab["prof"][n, :n] = _profile(kind, n, lam)
        tab["g1"][n, :n] = wc.g1
        tab["g2"][n, :n] = wc.g2
        tab["g0"][n, :n] = wc.g0
        tab["kappa"][n] = wc.kappa
        tab["mu"][n] = wc.mu
    return tab


def _k_exec_vec(alpha: np.ndarray, T: int, K: int, H: int, cap: int | None) -> np.ndarray:
    n = np.maximum(K, np.minimum(np.minimum(np.ceil(T / alpha - 1e-12), T), H)).astype(np.int64)
    if cap is not None:
        n = np.minimum(n, cap)
    return np.maximum(n, 1)


def _consistent_window_vec(t_of: Callable[[np.ndarray], np.ndarray], n0: np.ndarray, T: int, K: int, H: int,
                           cap: int | None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`consistent_window` for ``B`` chunks at once: every chunk walks in lock
    step, a chunk that has found its pair stops moving (at most ``T`` passes, usually
    one: a handful of (B,) array operations each)."""
    t_max = T / K - 1.0
    t = t_of(n0)
    f = _k_exec_vec(1.0 + np.clip(t, 0.0, t_max), T, K, H, cap)
    done = f == n0
    if done.all():
        return n0, t
    step = np.where(f > n0, 1, -1)
    n = n0.copy()
    n_out = n0.copy()
    t_out = t.copy()
    for _ in range(T):
        m = np.where(done, n, n + step)
        tm = t_of(m)
        fm = _k_exec_vec(1.0 + np.clip(tm, 0.0, t_max), T, K, H, cap)
        fixed = ~done & (fm == m)
        cross = ~done & ~fixed & ((fm > m) != (step > 0))
        n_out[fixed] = m[fixed]
        t_out[fixed] = tm[fixed]
        nb = np.minimum(n, m)[cross]
        n_out[cross] = nb
        t_out[cross] = T / nb - 1.0
        done |= fixed | cross
        if done.all():
            return n_out, t_out
        n = m
    raise RuntimeError("consistent_window: the walk left the window range")  # unreachable


def solve_closed_batch(
    dp: np.ndarray,
    v: np.ndarray,
    a: np.ndarray | None,
    config: PPCConfig,
    *,
    lam: float | None = None,
    kexec_cap: int | None = None,
    lead_steps: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Vectorised :func:`solve_closed` over ``B`` chunks (same config for all).

    Parameters
    ----------
    dp, v : (B, 3) arrays (m/step)
    a : (B, 3) array or None (m/step^2)
    lam, kexec_cap, lead_steps : as :func:`solve_closed`, shared by all chunks

    Returns
    -------
    alpha : (B,) array
    n : (B,) int array
    deltas : (B, n_max, 3) array, rows ``>= n[b]`` are zero (m/step)
    residual : (B, 3) array (m/step)

    Notes
    -----
    Supports ``second_order`` "exact" and "off" and every ablation switch except
    ``alpha_cos_theta=False`` with acceleration, ``alpha_fixed`` and
    ``lucas_branch=False``; those variants fall back to a loop over
    :func:`solve_closed` (same results, not vectorised).
    """
    cfg = config
    lam = cfg.lam if lam is None else float(lam)
    lead = float(lead_steps)
    if a is not None and cfg.second_order == "off":
        a = None
    if cfg.second_order == "paper" or (not cfg.alpha_cos_theta and a is not None) or cfg.alpha_fixed is not None \
            or not cfg.lucas_branch:
        return _batch_by_loop(dp, v, a, cfg, lam, kexec_cap, lead)
    T, K, H = cfg.T, cfg.K, cfg.H_eff
    t_max = T / K - 1.0
    tab = _tables(T, lam, cfg.path_profile)
    B = dp.shape[0]
    dp2 = np.einsum("bi,bi->b", dp, dp)
    pace_on = dp2 > DP_EPS_M * DP_EPS_M
    if not cfg.use_alpha:
        pace_on = np.zeros(B, dtype=bool)
    safe = np.where(pace_on, dp2, 1.0)
    if cfg.alpha_cos_theta:
        t1 = np.einsum("bi,bi->b", dp, v) / safe
    else:
        t1 = np.linalg.norm(v, axis=1) / np.sqrt(safe)
    t1 = np.where(pace_on, t1, 0.0)
    n = _k_exec_vec(1.0 + np.clip(t1, 0.0, t_max), T, K, H, kexec_cap)
    if a is not None or lead:
        dpa = np.zeros(B) if a is None else np.where(pace_on, np.einsum("bi,bi->b", dp, a) / safe, 0.0)

        def t_of(n: np.ndarray) -> np.ndarray:
            mu = tab["mu"][n]
            return (1.0 + lead * mu) * t1 + 0.5 * (tab["kappa"][n] + 2.0 * lead + lead * lead * mu) * dpa

        n, t_raw = _consistent_window_vec(t_of, n, T, K, H, kexec_cap)
    else:
        t_raw = t1
    t = np.clip(t_raw, 0.0, t_max)
    alpha = 1.0 + t
    residual = v - t[:, None] * dp
    n_max = int(n.max()) if B else 0
    if not cfg.use_delta:
        deltas = np.zeros((B, n_max, 3))
    else:
        base = v if not cfg.delta_perp_projection else residual
        deltas = tab["prof"][n, :n_max, None] * base[:, None, :]
        if lead:
            deltas += (lead * tab["g0"][n, :n_max, None]) * v[:, None, :]
        if a is not None:
            resp = tab["g2"][n, :n_max] + 2.0 * lead * tab["g1"][n, :n_max] + lead * lead * tab["g0"][n, :n_max]
            deltas += resp[:, :, None] * (0.5 * a)[:, None, :]
    return alpha, n, deltas, residual


def _batch_by_loop(dp, v, a, cfg, lam, kexec_cap, lead):
    res = [solve_closed(dp[b], v[b], None if a is None else a[b], cfg, lam=lam, kexec_cap=kexec_cap, lead_steps=lead)
           for b in range(dp.shape[0])]
    n = np.array([r.n for r in res], dtype=np.int64)
    n_max = int(n.max()) if len(res) else 0
    deltas = np.zeros((len(res), n_max, 3))
    for b, r in enumerate(res):
        deltas[b, : r.n] = r.deltas
    alpha = np.array([r.alpha for r in res])
    residual = np.array([r.residual for r in res]).reshape(-1, 3)
    return alpha, n, deltas, residual
