"""Scalar Kalman filter on alpha and the velocity-noise unit conversion (SPEC §4)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ppc_opt.confidence import AlphaFilter, accel_gain, kalman_gain, measurement_variance
from ppc_opt.errors import PPCInputError

alphas = st.floats(1.0, 8.0)


@settings(max_examples=200, deadline=None)
@given(st.lists(alphas, min_size=1, max_size=30), st.floats(0.0, 10.0), st.floats(0.0, 1.0))
def test_exact_source_passes_alpha_unchanged(zs, q, beta_revert):
    f = AlphaFilter(q=q, beta_revert=beta_revert)
    for z in zs:
        assert f.predict(R=0.0) == 1.0
        assert f.update(z) == z            # bit for bit
        assert f.P == 0.0


def test_first_gain_is_q_over_q_plus_r():
    f = AlphaFilter(q=1.8)
    assert f.predict(R=0.6) == pytest.approx(1.8 / 2.4, rel=1e-15)    # 0.75
    # x- = 1 (episode prior): the estimate moves 3/4 of the way to z
    assert f.update(3.0) == pytest.approx(1.0 + 0.75 * 2.0, rel=1e-15)
    assert f.P == pytest.approx(0.25 * 1.8, rel=1e-15)


def test_noisy_measurement_shrinks_toward_previous_estimate():
    f = AlphaFilter(q=1.8)
    f.predict(R=0.0)
    f.update(2.0)                         # exact reading: x = 2, P = 0
    K = f.predict(R=1.8)                  # P- = Q = 1.8, so K = 1/2
    assert K == 0.5
    assert 1.0 / K == 2.0                 # lam multiplier > 1
    x = f.update(4.0)
    assert x == 3.0                       # halfway between 2 (previous) and 4 (new)
    assert f.P == 0.9


def test_gain_and_lambda_over_a_noise_sweep():
    f = AlphaFilter(q=1.8)
    gains = []
    for R in [0.0, 0.1, 1.0, 10.0, 100.0]:
        f.reset()
        gains.append(f.predict(R))
    assert gains[0] == 1.0
    assert all(a > b for a, b in zip(gains, gains[1:]))     # more noise, less gain
    assert gains[2] == pytest.approx(1.8 / 2.8, rel=1e-15)
    assert all(1.0 / g > 1.0 for g in gains[1:])


def test_process_noise_grows_variance_and_gain_without_measurements():
    f = AlphaFilter(q=0.5)
    f.predict(0.0)
    f.update(2.0)
    gains = [f.predict(R=1.0) for _ in range(5)]           # no update: P grows by Q
    assert f.P == pytest.approx(2.5, rel=1e-15)
    assert gains == pytest.approx([0.5 / 1.5, 1.0 / 2.0, 1.5 / 2.5, 2.0 / 3.0, 2.5 / 3.5], rel=1e-15)
    assert f.x == 2.0                                       # random walk: no drift


def test_zero_process_noise_settles_on_the_mean():
    f = AlphaFilter(q=0.0)
    f.predict(0.0)
    f.update(2.0)
    assert f.predict(R=0.5) == 0.0                          # P- = 0: prior is certain
    assert f.update(5.0) == 2.0


def test_steady_state_gain_matches_riccati():
    q, R = 1.8, 3.0
    f = AlphaFilter(q=q)
    for _ in range(200):
        f.predict(R)
        f.update(1.5)
    P_prior = f.P + q
    # fixed point of P- = Q + P-(R)/(P- + R): P-^2 - Q P- - Q R = 0
    assert P_prior == pytest.approx((q + math.sqrt(q * q + 4 * q * R)) / 2, rel=1e-12)


def test_reversion_pulls_the_prediction_toward_one():
    f = AlphaFilter(q=1.0, beta_revert=0.25)
    f.predict(0.0)
    f.update(3.0)
    f.predict(R=math.inf)                  # no information: prediction only
    assert f.gain == 0.0
    assert f.x == pytest.approx(1.0 + 0.75 * 2.0, rel=1e-15)   # 2.5
    assert f.update(7.0) == f.x            # gain 0: the measurement is ignored
    f2 = AlphaFilter(q=1.0, beta_revert=1.0)
    f2.predict(0.0)
    f2.update(3.0)
    f2.predict(R=1.0)
    assert f2.x == 1.0                     # full reversion: back to the bare pace


def test_measurement_variance_unit_conversion():
    # 1 mm/step per-axis std and a 10 mm/step plan: alpha std 0.1 -> R = 0.01
    assert measurement_variance(1e-6, 1e-4) == pytest.approx(0.01, rel=1e-12)
    assert measurement_variance(0.0, 0.0) == 0.0
    assert measurement_variance(0.0, 1e-4) == 0.0
    assert measurement_variance(1e-6, 0.0) == math.inf


def test_conversion_matches_monte_carlo_alpha_variance():
    # alpha = 1 + v.dp/|dp|^2 with isotropic noise on v (per-axis std sigma)
    rng = np.random.default_rng(1)
    dp = np.array([0.006, -0.003, 0.002])
    v0 = np.array([0.002, 0.001, 0.0])
    sigma = 0.0015
    vs = v0 + rng.normal(0.0, sigma, (200_000, 3))
    a = 1.0 + vs @ dp / (dp @ dp)
    assert np.var(a) == pytest.approx(measurement_variance(sigma ** 2, float(dp @ dp)), rel=0.02)


def test_kalman_gain_limits():
    assert kalman_gain(1.8, 0.0) == 1.0
    assert kalman_gain(0.0, 0.0) == 1.0
    assert kalman_gain(1.8, math.inf) == 0.0
    assert kalman_gain(0.0, 2.0) == 0.0


def test_bad_knobs_raise():
    with pytest.raises(PPCInputError, match="q"):
        AlphaFilter(q=-1.0)
    with pytest.raises(PPCInputError, match="beta_revert"):
        AlphaFilter(q=1.0, beta_revert=1.5)


# ------------------------------------------------------------ acceleration shrinkage


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 1e-4), st.floats(0.0, 1e-6))
def test_accel_gain_is_a_shrinkage_in_unit_interval(norm2, var):
    g = accel_gain(norm2, var)
    assert 0.0 <= g <= 1.0
    if var == 0.0:
        assert g == 1.0                                   # an exact estimate passes unchanged
    elif norm2 <= 3.0 * var:
        assert g == 0.0                                   # no larger than its noise: dropped


def test_accel_gain_values():
    assert accel_gain(4e-8, 1e-8) == pytest.approx(0.25, rel=1e-15)     # 1 - 3/4
    assert accel_gain(3e-8, 1e-8) == 0.0
    assert accel_gain(0.0, 1e-12) == 0.0
    # monotone: a stronger signal at the same noise keeps more of itself
    gs = [accel_gain(n2, 1e-8) for n2 in (4e-8, 1e-7, 1e-6, 1e-4)]
    assert gs == sorted(gs) and gs[-1] > 0.999
