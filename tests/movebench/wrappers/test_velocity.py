"""Velocity sources (movebench.wrappers.velocity): oracle finite difference, noise, Kalman tracker."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from movebench.wrappers.velocity import OracleVelocity, TrackerVelocity, cap_norm, rotate


def feed(src, positions):
    return [src.update(p) for p in positions]


def line(v, n, p0=(0.1, -0.2, 0.03), a=(0.0, 0.0, 0.0)):
    t = np.arange(n, dtype=float)[:, None]
    return np.asarray(p0) + t * np.asarray(v) + 0.5 * t * t * np.asarray(a)


# ------------------------------------------------------------------ oracle


def test_oracle_is_the_one_step_finite_difference():
    pos = line((0.0025, -0.001, 0.0), 5)
    est = feed(OracleVelocity(), pos)
    np.testing.assert_array_equal(est[0].v, np.zeros(3))       # no previous position yet
    for k in range(1, 5):
        np.testing.assert_array_equal(est[k].v, pos[k] - pos[k - 1])
        assert est[k].var == 0.0
    assert est[0].accel is None and est[1].accel is None and est[2].accel is not None
    np.testing.assert_allclose(est[3].accel, np.zeros(3), atol=1e-17)


def test_oracle_accel_is_the_second_difference():
    pos = line((0.001, 0.0, 0.0), 6, a=(2e-4, 1e-4, 0.0))
    est = feed(OracleVelocity(), pos)
    np.testing.assert_allclose(est[4].accel, [2e-4, 1e-4, 0.0], rtol=1e-9, atol=1e-18)


def test_limited_accel_keeps_a_sustained_acceleration():
    pos = line((0.001, 0.0, 0.0), 8, a=(2e-4, -1e-4, 0.0))
    plain, limited = feed(OracleVelocity(), pos), feed(OracleVelocity(limit_accel=True), pos)
    assert limited[2].accel is not None and not limited[2].accel.any()  # one difference: nothing to agree with
    for k in range(3, 8):
        np.testing.assert_allclose(limited[k].accel, plain[k].accel, rtol=1e-9, atol=1e-18)
        np.testing.assert_allclose(limited[k].accel, [2e-4, -1e-4, 0.0], rtol=1e-6, atol=1e-18)
        np.testing.assert_array_equal(limited[k].v, plain[k].v)            # v is untouched


@pytest.mark.parametrize("v_after", [(0.0, 0.0, 0.0), (0.007, 0.0, 0.0), (0.0, 0.0035, 0.0)],
                         ids=["stop", "speed-up", "new-heading"])
def test_limited_accel_drops_a_velocity_step(v_after):
    # StopAndGo / RandomWalk: constant velocity, one step change, constant again.
    v0, v1 = np.array([0.0035, 0.0, 0.0]), np.array(v_after)
    pos = [np.zeros(3)]
    for k in range(10):
        pos.append(pos[-1] + (v0 if k < 5 else v1))
    plain, limited = feed(OracleVelocity(), pos), feed(OracleVelocity(limit_accel=True), pos)
    step = next(k for k in range(len(pos)) if plain[k].accel is not None and np.abs(plain[k].accel).max() > 1e-9)
    np.testing.assert_allclose(plain[step].accel, v1 - v0, atol=1e-15)     # the plain impulse ...
    for e in limited[2:]:
        assert np.abs(e.accel).max() < 1e-15                             # ... is never extrapolated


def test_limited_accel_is_a_velocity_spec_parameter_recorded_only_when_set():
    from movebench.evaluation.spec import SpecError, make_velocity

    src = make_velocity("oracle:limit_accel=1")
    assert isinstance(src, OracleVelocity) and src.limit_accel
    assert src.config()["limit_accel"] is True
    assert "limit_accel" not in make_velocity("oracle").config()          # old record headers unchanged
    with pytest.raises(SpecError, match="limit_accel"):
        make_velocity("oracle:limit_accel=0.5")


def test_oracle_caps_at_vmax_dt_keeping_direction():
    o = OracleVelocity(v_max_mps=1.0, dt_s=0.05)
    o.update([0.0, 0.0, 0.0])
    e = o.update([0.06, 0.08, 0.0])                             # a 10 cm teleport
    np.testing.assert_allclose(e.v, [0.03, 0.04, 0.0], rtol=1e-15)
    assert o.cap_m == pytest.approx(0.05)


def test_oracle_reset_forgets_the_previous_position():
    o = OracleVelocity()
    o.update([0.0, 0.0, 0.0])
    o.update([0.01, 0.0, 0.0])
    o.reset()
    np.testing.assert_array_equal(o.update([0.5, 0.5, 0.0]).v, np.zeros(3))


def _angles_deg(est, v_true):
    u = v_true / np.linalg.norm(v_true)
    return np.degrees([math.atan2(np.cross(u, e.v)[2], u @ e.v) for e in est])


def test_planar_direction_noise_has_the_stated_spread_and_stays_planar():
    v = np.array([0.002, 0.001, 0.0])
    o = OracleVelocity(sigma_theta_deg=10.0, seed=7)
    est = feed(o, line(v, 4001))[1:]
    ang = _angles_deg(est, v)
    assert np.std(ang) == pytest.approx(10.0, rel=0.05)          # 4000 draws: std error ~1 %
    assert abs(np.mean(ang)) < 0.5
    assert all(e.v[2] == 0.0 for e in est)
    np.testing.assert_allclose([np.linalg.norm(e.v) for e in est], np.linalg.norm(v), rtol=1e-12)


def test_magnitude_noise_and_reported_variance_match_the_empirical_error():
    v = np.array([0.002, 0.001, 0.0])
    o = OracleVelocity(sigma_v=0.2, sigma_theta_deg=15.0, direction_noise="3d", seed=1)
    est = feed(o, line(v, 4001))[1:]
    mags = np.array([np.linalg.norm(e.v) for e in est]) / np.linalg.norm(v)
    assert np.std(mags) == pytest.approx(0.2, rel=0.05)
    err = np.array([e.v - v for e in est])
    empirical_per_axis = float(np.mean(np.sum(err ** 2, axis=1))) / 3.0
    assert est[0].var == pytest.approx(empirical_per_axis, rel=0.08)
    # 3-D direction noise rotates about axes perpendicular to v: out-of-plane components appear.
    assert np.std([e.v[2] for e in est]) > 1e-4


def test_noise_is_seeded():
    a = [e.v for e in feed(OracleVelocity(sigma_v=0.1, sigma_theta_deg=5, seed=3), line((0.002, 0, 0), 20))]
    o = OracleVelocity(sigma_v=0.1, sigma_theta_deg=5, seed=99)
    o.reset(3)
    b = [e.v for e in feed(o, line((0.002, 0, 0), 20))]
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("kw, match", [({"v_max_mps": 0.0}, "v_max_mps"), ({"sigma_v": -0.1}, "sigma_v"),
                                       ({"direction_noise": "xy"}, "direction_noise")])
def test_oracle_bad_arguments(kw, match):
    with pytest.raises(ValueError, match=match):
        OracleVelocity(**kw)


def test_bad_position_rejected():
    with pytest.raises(ValueError, match=r"obj_pos_m: expected a finite \(3,\)"):
        OracleVelocity().update([0.0, 0.0])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3), st.floats(0.0, 2 * math.pi))
def test_rotation_preserves_norm_and_cap_never_lengthens(v, angle):
    v = np.asarray(v)
    axis = np.array([0.0, 0.0, 1.0])
    assert np.linalg.norm(rotate(v, axis, angle)) == pytest.approx(np.linalg.norm(v), abs=1e-12)
    c = cap_norm(v, 0.05)
    assert np.linalg.norm(c) <= 0.05 + 1e-15 or np.array_equal(c, v)


# ----------------------------------------------------------------- tracker


def test_tracker_on_constant_velocity_beats_differencing_and_is_conservative():
    v = np.array([0.0025, -0.001, 0.0])
    errs, vars_ = [], []
    for seed in range(20):
        est = feed(TrackerVelocity(sigma_p_m=0.002, seed=seed), line(v, 120))
        errs.append(np.array([e.v - v for e in est[60:]]))
        vars_.append([e.var for e in est[60:]])
    err = np.concatenate(errs)
    empirical = float(np.mean(err ** 2))                          # per axis, (m/step)^2
    # Three times better than differencing the raw observations (std sqrt(2) sigma_p).
    assert math.sqrt(empirical) < math.sqrt(2) * 0.002 / 3
    assert np.mean(err[:, 0]) == pytest.approx(0.0, abs=2e-4)     # no bias at constant speed
    # The model allows accelerations this motion does not have: the reported variance
    # is an upper bound (measured: 1.56e-6 reported vs 5.0e-7 realised).
    assert float(np.mean(vars_)) > empirical


def test_tracker_variance_is_calibrated_when_the_motion_matches_its_model():
    # Positions from the filter's own model (white acceleration of std process_std):
    # the reported posterior variance must equal the realised squared error.
    q, sp = 1e-4, 0.002
    errs, vars_ = [], []
    for seed in range(40):
        rng = np.random.default_rng(1000 + seed)
        p, vel, pos, vtrue = np.array([0.0, 0.0, 0.03]), np.array([0.002, 0.0, 0.0]), [], []
        for _ in range(150):
            pos.append(p.copy())
            vtrue.append(vel.copy())
            acc = q * rng.standard_normal(3)
            p = p + vel + 0.5 * acc
            vel = vel + acc
        est = feed(TrackerVelocity(sigma_p_m=sp, process_std=q, jump_m=1.0, seed=seed), pos)
        errs.append(np.array([e.v - vt for e, vt in zip(est[50:], vtrue[50:])]))
        vars_.append([e.var for e in est[50:]])
    empirical = float(np.mean(np.concatenate(errs) ** 2))
    assert empirical == pytest.approx(float(np.mean(vars_)), rel=0.1)


def test_tracker_variance_starts_large_and_shrinks():
    tr = TrackerVelocity(sigma_p_m=0.002, seed=0)
    var = [e.var for e in feed(tr, line((0.0, 0.0, 0.0), 50))]
    assert var[0] == pytest.approx(tr.cap_m ** 2)
    assert all(b <= a + 1e-18 for a, b in zip(var[:10], var[1:11]))
    assert var[-1] < 0.01 * var[0]


def test_constant_acceleration_model_estimates_acceleration():
    a = np.array([2e-4, 0.0, 0.0])                                # 8 cm/s^2 at 20 Hz
    acc = []
    for seed in range(10):
        tr = TrackerVelocity(sigma_p_m=0.0005, model="ca", process_std=1e-5, seed=seed)
        acc.append([e.accel for e in feed(tr, line((0.001, 0.0, 0.0), 150, a=a))[100:]])
    mean_acc = np.mean(np.concatenate(acc), axis=0)
    assert mean_acc[0] == pytest.approx(2e-4, rel=0.15)
    assert TrackerVelocity(model="cv").update([0, 0, 0]).accel is None


def test_tracker_restarts_on_a_jump():
    tr = TrackerVelocity(sigma_p_m=0.0, seed=0)
    pos = list(line((0.002, 0.0, 0.0), 20)) + list(line((0.002, 0.0, 0.0), 5, p0=(0.3, 0.2, 0.03)))
    est = feed(tr, pos)
    assert tr.restarts == 1
    np.testing.assert_array_equal(est[20].v, np.zeros(3))        # restarted at the new position
    assert est[20].var == pytest.approx(tr.cap_m ** 2)


def test_noiseless_tracker_converges_to_the_exact_velocity():
    v = np.array([0.002, 0.001, 0.0])
    est = feed(TrackerVelocity(sigma_p_m=0.0, seed=0), line(v, 80))
    err = [float(np.linalg.norm(e.v - v)) for e in est]
    assert err[-1] < 1e-5 * np.linalg.norm(v) and err[-1] < err[40] < err[10]


def test_accel_variances_of_the_sources():
    # oracle: white noise, so the second difference's variance is the two readings' sum
    pos = line((0.004, 0.002, 0.0), 6, a=(1e-4, 0.0, 0.0))
    est = feed(OracleVelocity(sigma_v=0.2, sigma_theta_deg=10.0, seed=2), pos)
    assert est[1].accel is None and est[1].accel_var == 0.0
    for k in range(2, 6):
        assert est[k].accel_var == est[k].var + est[k - 1].var > 0.0
    assert all(e.accel_var == 0.0 for e in feed(OracleVelocity(), pos))
    # tracker: its posterior acceleration variance (ca), none without an acceleration (cv)
    ca = TrackerVelocity(sigma_p_m=0.001, model="ca", seed=0)
    e = feed(ca, line((0.004, 0.0, 0.0), 30))[-1]
    assert e.accel_var == ca._P[2, 2] > 0.0
    assert feed(TrackerVelocity(sigma_p_m=0.001, seed=0), line((0.004, 0.0, 0.0), 30))[-1].accel_var == 0.0
