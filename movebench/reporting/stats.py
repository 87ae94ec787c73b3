"""Statistics for the evaluation report (SPEC §7, §10): exact intervals and paired tests.

* :func:`clopper_pearson` -- the exact binomial confidence interval of a success rate
  (the paper's 95 % intervals; SPEC §7).
* :func:`mcnemar_exact` / :func:`mcnemar_paired` -- the exact McNemar test for two
  methods run on the same seeds: under H0 (equal success probability) the discordant
  pairs split Binomial(b + c, 1/2); the two-sided p-value is
  ``min(1, 2 * P[X <= min(b, c)])``.
* :func:`latency_summary` -- mean / median / P90 / P99 / max of timing samples
  (percentiles with NumPy's default linear interpolation).
* :func:`design_effect` / :func:`sign_flip_p` -- the pooled mean of clustered outcomes
  (one seed = one scene in every env): the clustered over the independent variance, and
  a sign-flip test of per-cluster differences (``scripts/clustered_intervals.py``).
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass

import numpy as np
from scipy import stats as _st


def _count(name: str, x: int) -> int:
    if isinstance(x, bool) or not isinstance(x, (int, np.integer)) or x < 0:
        raise ValueError(f"{name}: expected an int >= 0, got {x!r}")
    return int(x)


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Exact (Clopper-Pearson) interval for a binomial proportion ``k / n``.

    ``lo = Beta(a/2; k, n-k+1)``, ``hi = Beta(1-a/2; k+1, n-k)`` quantiles with
    ``a = 1 - confidence``; ``lo = 0`` at ``k = 0`` and ``hi = 1`` at ``k = n``.

    Parameters
    ----------
    k, n : int
        Successes and trials, ``0 <= k <= n``, ``n >= 1``.
    confidence : float
        Coverage in (0, 1).

    Returns
    -------
    (lo, hi) : floats in [0, 1].

    Examples
    --------
    >>> [round(x, 3) for x in clopper_pearson(50, 100)]
    [0.398, 0.602]
    """
    k, n = _count("k", k), _count("n", n)
    if n < 1 or k > n:
        raise ValueError(f"k, n: expected 0 <= k <= n and n >= 1 trials, got k={k}, n={n}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence: expected a coverage in (0, 1), got {confidence!r}")
    a = 1.0 - confidence
    lo = 0.0 if k == 0 else float(_st.beta.ppf(a / 2.0, k, n - k + 1))
    hi = 1.0 if k == n else float(_st.beta.ppf(1.0 - a / 2.0, k + 1, n - k))
    return lo, hi


def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact McNemar p-value from the discordant counts.

    Parameters
    ----------
    b : int
        Pairs where method A succeeded and B failed.
    c : int
        Pairs where B succeeded and A failed.

    Returns
    -------
    float
        ``min(1, 2 * BinomCDF(min(b, c); b + c, 1/2))``; 1 when there is no
        discordant pair.
    """
    b, c = _count("b", b), _count("c", c)
    n = b + c
    if n == 0:
        return 1.0
    return float(min(1.0, 2.0 * _st.binom.cdf(min(b, c), n, 0.5)))


@dataclass(frozen=True)
class PairedComparison:
    """Outcome of :func:`mcnemar_paired` (A = the method, B = the reference).

    Attributes
    ----------
    n : int
        Paired trials.
    a_only, b_only : int
        Discordant pairs (A succeeded alone / B succeeded alone).
    both, neither : int
        Concordant pairs.
    p_value : float
        Exact two-sided McNemar p-value.
    """

    n: int
    a_only: int
    b_only: int
    both: int
    neither: int
    p_value: float

    def to_dict(self) -> dict:
        return asdict(self)


def mcnemar_paired(a: Sequence[bool], b: Sequence[bool]) -> PairedComparison:
    """Exact McNemar test of two paired success sequences (same seeds, same order)."""
    a = np.asarray(a, dtype=bool)
    b = np.asarray(b, dtype=bool)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"a, b: expected two 1-D outcome sequences of equal length, got {a.shape} and {b.shape}")
    a_only = int(np.sum(a & ~b))
    b_only = int(np.sum(~a & b))
    return PairedComparison(int(a.size), a_only, b_only, int(np.sum(a & b)), int(np.sum(~a & ~b)),
                            mcnemar_exact(a_only, b_only))


def latency_summary(samples: Iterable[float]) -> dict[str, float]:
    """``{"n", "mean", "median", "p90", "p99", "max"}`` of timing samples (same unit as given).

    An empty input gives ``n = 0`` and NaN statistics.
    """
    x = np.asarray(list(samples), dtype=float)
    if x.size == 0:
        nan = float("nan")
        return {"n": 0, "mean": nan, "median": nan, "p90": nan, "p99": nan, "max": nan}
    if not np.all(np.isfinite(x)):
        raise ValueError("samples: expected finite timing samples")
    return {"n": int(x.size), "mean": float(x.mean()), "median": float(np.median(x)),
            "p90": float(np.percentile(x, 90)), "p99": float(np.percentile(x, 99)), "max": float(x.max())}


def design_effect(clusters: Sequence[np.ndarray]) -> float:
    """Clustered over independent variance of the pooled mean of ``clusters``' values.

    ``clusters``: one 1-D array per cluster (a seed's outcomes over the envs, or their
    paired differences). The clustered variance is the ratio estimator's,
    ``m/(m-1) sum_c (T_c - xbar n_c)^2 / n^2``; 1 for independent values, up to the
    cluster size for identical ones. NaN when the values do not vary.
    """
    if len(clusters) < 2:
        raise ValueError(f"clusters: expected at least 2 clusters, got {len(clusters)}")
    x = np.concatenate([np.asarray(c, dtype=float) for c in clusters])
    n, m = x.size, len(clusters)
    var_ind = x.var(ddof=1) / n
    if not var_ind > 0:
        return float("nan")
    mean = x.mean()
    dev = np.array([np.sum(c) - mean * np.size(c) for c in clusters], dtype=float)
    return float(m / (m - 1) * np.sum(dev ** 2) / n ** 2 / var_ind)


def sign_flip_p(d: Sequence[float], rng: np.random.Generator | None = None, draws: int = 10000) -> float:
    """Two-sided p of ``sum(d)`` (per-cluster differences) under random sign flips.

    Exact enumeration for at most 20 non-zero differences, else ``draws`` Monte-Carlo
    flips with the ``(hits + 1) / (draws + 1)`` estimate (never 0).
    """
    x = np.asarray(d, dtype=float)
    x = x[x != 0]
    if x.size == 0:
        return 1.0
    obs = abs(float(x.sum())) - 1e-12 * max(1.0, float(np.abs(x).sum()))
    if x.size <= 20:
        signs = np.array(np.meshgrid(*[[-1.0, 1.0]] * x.size)).reshape(x.size, -1).T
        return float(np.mean(np.abs(signs @ x) >= obs))
    rng = np.random.default_rng(0) if rng is None else rng
    hits = int(np.sum(np.abs(rng.choice([-1.0, 1.0], size=(draws, x.size)) @ x) >= obs))
    return (hits + 1) / (draws + 1)
