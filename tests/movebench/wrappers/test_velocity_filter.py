"""The Kalman filter after a white-noise velocity reading (movebench.wrappers.velocity_filter)."""
from __future__ import annotations

import numpy as np
import pytest

from movebench.evaluation.spec import SpecError, make_velocity
from movebench.wrappers.velocity import OracleVelocity, TrackerVelocity
from movebench.wrappers.velocity_filter import FilteredVelocity


def line(v, n, p0=(0.1, -0.2, 0.03), a=(0.0, 0.0, 0.0)):
    t = np.arange(n, dtype=float)[:, None]
    return np.asarray(p0) + t * np.asarray(v) + 0.5 * t * t * np.asarray(a)


def errors(src, pos, start=30):
    """Velocity errors (m/step) of ``src`` against the true one-step difference, after ``start``."""
    out = []
    for k, p in enumerate(pos):
        est = src.update(p)
        if k >= start:
            out.append(np.asarray(est.v) - (pos[k] - pos[k - 1]))
    return np.array(out)


def test_exact_source_passes_through_bit_for_bit():
    pos = line((0.01, -0.004, 0.0), 60, a=(2e-4, 1e-4, 0.0))
    raw, filt = OracleVelocity(), FilteredVelocity(OracleVelocity())
    for p in pos:
        a, b = raw.update(p), filt.update(p)
        np.testing.assert_array_equal(a.v, b.v)
        assert a.var == b.var == 0.0 and a.accel_var == b.accel_var == 0.0
        assert (a.accel is None) == (b.accel is None)
        if a.accel is not None:
            np.testing.assert_array_equal(a.accel, b.accel)
    assert filt.restarts == 0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_filter_cuts_the_velocity_error_of_a_noisy_reading(seed):
    # the paper's "typical tracker" level on a 0.3 m/s target that accelerates at 9 cm/s^2
    pos = line((0.015, 0.0, 0.0), 200, a=(2.25e-4, 0.0, 0.0))
    kw = dict(sigma_v=0.3, sigma_theta_deg=20.0, seed=seed)
    e_raw = errors(OracleVelocity(**kw), pos)
    filt = FilteredVelocity(OracleVelocity(**kw))
    e_f = errors(filt, pos)
    rms_raw, rms_f = np.sqrt((e_raw ** 2).sum(1).mean()), np.sqrt((e_f ** 2).sum(1).mean())
    assert rms_f < 0.5 * rms_raw                  # measured here: ~0.3x
    assert filt.restarts == 0                     # noise alone never trips the innovation gate


def test_posterior_variances_are_below_the_readings_and_accel_is_shrinkable():
    pos = line((0.015, 0.0, 0.0), 120)
    raw = OracleVelocity(sigma_v=0.3, sigma_theta_deg=20.0, seed=4)
    filt = FilteredVelocity(OracleVelocity(sigma_v=0.3, sigma_theta_deg=20.0, seed=4))
    for p in pos:
        r, f = raw.update(p), filt.update(p)
    assert 0.0 < f.var < 0.5 * r.var
    assert f.accel is not None and f.accel_var > 0.0
    # the raw second difference: white noise twice over
    assert r.accel_var == pytest.approx(2.0 * r.var, rel=0.2)


def test_accel_estimate_converges_with_small_noise():
    a_true = np.array([2.25e-4, -1e-4, 0.0])
    pos = line((0.005, 0.002, 0.0), 100, a=a_true)             # stays under the 5 cm/step cap
    filt = FilteredVelocity(OracleVelocity(sigma_v=0.02, sigma_theta_deg=1.0, seed=5))
    for p in pos:
        est = filt.update(p)
    assert np.linalg.norm(est.accel - a_true) < 0.25 * np.linalg.norm(a_true)
    assert est.accel_var < float(a_true @ a_true) / 3.0 * 0.5      # confident enough to be kept


def test_a_teleport_restarts_the_filter():
    pos = line((0.01, 0.0, 0.0), 80)
    pos[40:] += np.array([0.0, 0.2, 0.0])                              # a 20 cm jump at step 40
    filt = FilteredVelocity(OracleVelocity(sigma_v=0.1, sigma_theta_deg=5.0, seed=6))
    raw = OracleVelocity(sigma_v=0.1, sigma_theta_deg=5.0, seed=6)
    ests = [filt.update(p) for p in pos]
    readings = [raw.update(p) for p in pos]
    assert filt.restarts >= 1
    # the jump's reading (capped, then noisy) passes unfiltered, without an acceleration ...
    np.testing.assert_array_equal(ests[40].v, readings[40].v)
    assert ests[40].accel is None and np.linalg.norm(ests[40].v) > 0.04
    # ... and the filter is back on the target's velocity within a few steps
    assert np.linalg.norm(ests[50].v - np.array([0.01, 0.0, 0.0])) < 0.004


def test_reset_reseeds_the_source_and_forgets_the_state():
    pos = line((0.01, 0.0, 0.0), 40)
    filt = FilteredVelocity(OracleVelocity(sigma_v=0.3, sigma_theta_deg=20.0))
    filt.reset(11)
    a = [filt.update(p).v for p in pos]
    filt.reset(11)
    b = [filt.update(p).v for p in pos]
    np.testing.assert_array_equal(np.array(a), np.array(b))


@pytest.mark.parametrize("kw, name", [({"jerk_std": 0.0}, "jerk_std"), ({"accel0_std": -1.0}, "accel0_std"),
                                      ({"gate_nis": float("nan")}, "gate_nis")])
def test_bad_parameters_name_the_argument(kw, name):
    with pytest.raises(ValueError, match=name):
        FilteredVelocity(OracleVelocity(), **kw)
    with pytest.raises(ValueError, match="source"):
        FilteredVelocity(object())  # type: ignore[arg-type]


def test_make_velocity_puts_the_filter_after_a_noisy_oracle_only():
    assert type(make_velocity("oracle")) is OracleVelocity
    src = make_velocity("oracle:sigma_v=0.3,sigma_theta_deg=20")
    assert isinstance(src, FilteredVelocity) and src.source.sigma_v == 0.3
    assert src.config()["filter"] == "kalman_va"                       # in every results header
    assert make_velocity("oracle:sigma_v=0.3,jerk_std=1e-4").jerk_std == 1e-4
    assert type(make_velocity("oracle:sigma_v=0.3,filter=0")) is OracleVelocity
    assert type(make_velocity("tracker:sigma_p_m=0.002")) is TrackerVelocity
    with pytest.raises(SpecError, match="tracker filters itself"):
        make_velocity("tracker:filter=1")
    with pytest.raises(SpecError, match="filter: expected 0 or 1"):
        make_velocity("oracle:sigma_v=0.3,filter=2")
    with pytest.raises(SpecError, match="noise-free oracle"):
        make_velocity("oracle:jerk_std=1e-4")
