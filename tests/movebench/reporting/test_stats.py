"""Exact intervals, the exact McNemar test and timing summaries (movebench.reporting.stats)."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from movebench.reporting.stats import (
    clopper_pearson,
    design_effect,
    latency_summary,
    mcnemar_exact,
    mcnemar_paired,
    sign_flip_p,
)


@pytest.mark.parametrize("k, n, lo, hi", [
    (50, 100, 0.3983211, 0.6016789),
    (0, 10, 0.0, 0.3084971),
    (10, 10, 0.6915029, 1.0),
    (1, 20, 0.0012651, 0.2487328),
    (37, 100, 0.2755666, 0.4723516),
    (900, 900, 0.9959097, 1.0),
])
def test_clopper_pearson_reference_values(k, n, lo, hi):
    # References: inverting the binomial tails (P[X >= k | lo] = P[X <= k | hi] = 0.025)
    # by root finding, independently of the Beta-quantile form the module uses.
    a, b = clopper_pearson(k, n)
    assert a == pytest.approx(lo, abs=5e-7) and b == pytest.approx(hi, abs=5e-7)


@pytest.mark.parametrize("k, n", [(3, 17), (37, 100), (450, 900)])
def test_clopper_pearson_bounds_have_the_exact_tail_probability(k, n):
    from scipy.stats import binom

    lo, hi = clopper_pearson(k, n)
    assert binom.sf(k - 1, n, lo) == pytest.approx(0.025, rel=1e-9)
    assert binom.cdf(k, n, hi) == pytest.approx(0.025, rel=1e-9)


def test_clopper_pearson_zero_successes_has_the_rule_of_three_shape():
    # hi(0, n) = 1 - 0.025^(1/n) exactly.
    for n in (5, 50, 500):
        assert clopper_pearson(0, n)[1] == pytest.approx(1 - 0.025 ** (1 / n), rel=1e-12)


@given(st.integers(1, 400).flatmap(lambda n: st.tuples(st.integers(0, n), st.just(n))))
def test_clopper_pearson_contains_the_estimate_and_is_monotone(kn):
    k, n = kn
    lo, hi = clopper_pearson(k, n)
    assert 0.0 <= lo <= k / n <= hi <= 1.0
    if k < n:
        lo2, hi2 = clopper_pearson(k + 1, n)
        assert lo2 > lo and hi2 > hi
    lo90, hi90 = clopper_pearson(k, n, 0.90)
    assert lo90 >= lo and hi90 <= hi


@pytest.mark.parametrize("k, n", [(-1, 10), (11, 10), (0, 0), (1.5, 10)])
def test_clopper_pearson_bad_counts(k, n):
    with pytest.raises(ValueError):
        clopper_pearson(k, n)


@pytest.mark.parametrize("b, c, p", [
    (10, 2, 158 / 4096),     # 2 * (C(12,0) + C(12,1) + C(12,2)) / 2^12
    (0, 6, 2 / 64),          # 2 * (1/2)^6
    (5, 5, 1.0),             # symmetric: capped at 1
    (0, 0, 1.0),             # no discordant pair
    (3, 9, 2 * 299 / 4096),  # 2 * (1 + 12 + 66 + 220) / 2^12
    (1, 0, 1.0),
])
def test_mcnemar_exact_reference_values(b, c, p):
    assert mcnemar_exact(b, c) == pytest.approx(p, rel=1e-12)
    assert mcnemar_exact(c, b) == pytest.approx(p, rel=1e-12)


def test_mcnemar_paired_counts_the_table():
    a = [True, True, False, True, False, True, True, False]
    b = [True, False, False, False, True, False, False, False]
    r = mcnemar_paired(a, b)
    assert (r.n, r.a_only, r.b_only, r.both, r.neither) == (8, 4, 1, 1, 2)
    assert r.p_value == pytest.approx(2 * (1 + 5) / 32)   # b=4, c=1: 2 * P[X <= 1], X ~ Bin(5, 1/2)
    with pytest.raises(ValueError, match="equal length"):
        mcnemar_paired([True], [True, False])


def test_latency_summary_numbers():
    s = latency_summary(np.arange(1, 101, dtype=float))
    assert s == {"n": 100, "mean": 50.5, "median": 50.5, "p90": pytest.approx(90.1), "p99": pytest.approx(99.01),
                 "max": 100.0}
    e = latency_summary([])
    assert e["n"] == 0 and np.isnan(e["mean"])
    with pytest.raises(ValueError, match="finite"):
        latency_summary([1.0, float("nan")])


# ------------------------------------------------------------------ clustered outcomes


def test_design_effect_is_one_for_independent_values_and_the_cluster_size_for_copies():
    rng = np.random.default_rng(3)
    indep = [rng.random(9) < 0.5 for _ in range(400)]
    assert design_effect(indep) == pytest.approx(1.0, abs=0.12)
    copies = [np.full(9, float(rng.random() < 0.5)) for _ in range(400)]   # one scene decides all envs
    assert design_effect(copies) == pytest.approx(9.0, rel=0.01)
    assert np.isnan(design_effect([np.ones(3), np.ones(3)]))                # nothing varies
    with pytest.raises(ValueError, match="clusters"):
        design_effect([np.ones(3)])


def test_design_effect_matches_the_variance_of_cluster_resampling():
    # The clustered variance it uses is what resampling whole clusters gives.
    rng = np.random.default_rng(4)
    clusters = [(rng.random(9) < p).astype(float) for p in rng.random(100)]
    x = np.concatenate(clusters)
    totals = np.array([c.sum() for c in clusters])
    boot = rng.integers(0, 100, size=(20000, 100))
    var_boot = np.var(totals[boot].sum(1) / 900.0)
    assert design_effect(clusters) == pytest.approx(var_boot / (x.var(ddof=1) / x.size), rel=0.05)


def test_sign_flip_p_exact_cases():
    assert sign_flip_p([]) == 1.0 and sign_flip_p([0.0, 0.0]) == 1.0
    assert sign_flip_p([1.0] * 5) == pytest.approx(2 / 32)            # all-plus or all-minus of 32
    assert sign_flip_p([1.0, -1.0]) == 1.0
    assert sign_flip_p([3.0, 1.0, 1.0]) == pytest.approx(2 / 8)       # |sum| = 5 for 2 of the 8 sign patterns
    many = [0.5] * 40
    p = sign_flip_p(many, draws=2000)
    assert p == pytest.approx(1 / 2001)                                # the Monte-Carlo floor
