"""Motion regimes: the pure rules (movebench.envs.motion) and what the simulator realises."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from movebench.envs.motion import (
    CM,
    REGIMES,
    ConstantAcceleration,
    ConstantVelocity,
    MovingSpec,
    RandomWalkSpec,
    Region,
    StopAndGoSpec,
    Teleport,
    TeleportSpec,
    rollout,
    sample_track,
)

REGION = Region(-0.20, 0.02, -0.18, 0.18)
DT = 0.05
SUBSTEPS = 5
N_TICKS = 200


def _track(name: str, seed: int, anchor=(-0.09, 0.0)):
    return sample_track(
        REGIMES[name], np.random.default_rng(seed), np.array(anchor), REGION,
        n_ticks=N_TICKS, substeps=SUBSTEPS, dt_s=DT, lead_s=2.5,
    )


# --------------------------------------------------------------------- region
def test_fold_reflects_specularly():
    r = Region(0.0, 1.0, 0.0, 1.0)
    folded, mirror = r.fold(np.array([[0.25, 0.5], [1.25, 0.5], [2.25, -0.25], [-0.5, 3.5]]))
    np.testing.assert_allclose(folded, [[0.25, 0.5], [0.75, 0.5], [0.25, 0.25], [0.5, 0.5]])
    np.testing.assert_array_equal(mirror, [[1, 1], [-1, 1], [1, -1], [-1, -1]])


def test_region_rejects_empty_bounds():
    with pytest.raises(ValueError, match="min < max"):
        Region(0.1, 0.0, 0.0, 1.0)


def test_reflection_count_matches_closed_form():
    # 8 cm/s along +x from x = -0.19: wall hits every 22 cm of travel
    motion = ConstantVelocity(speed_mps=0.08, heading_rad=0.0)
    track = rollout(motion, np.array([-0.19, 0.0]), REGION, N_TICKS, SUBSTEPS, DT)
    travel = 0.08 * N_TICKS * DT  # 0.8 m
    expected = int(np.floor((-0.19 + travel - REGION.x_min_m) / (REGION.x_max_m - REGION.x_min_m)))
    assert track.reflections[-1] == expected == 3
    assert np.all(np.diff(track.reflections) >= 0)


# ------------------------------------------------------------ per-regime rules
@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), name=st.sampled_from(sorted(REGIMES)))
def test_track_stays_on_the_table_and_moves_at_rule_speed(seed, name):
    motion, track = _track(name, seed)
    assert REGION.contains(track.position_m).all()
    h = DT / SUBSTEPS
    realised = np.linalg.norm(np.diff(track.position_m, axis=0), axis=1) / h
    rule = np.linalg.norm(track.rule_velocity_mps[1:], axis=1)
    plain = (np.diff(track.reflections) == 0) & ~track.jump[1:]
    np.testing.assert_allclose(realised[plain], rule[plain], rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize(
    "name, lo, hi", [("MovingEasy", 1, 2), ("MovingMedium", 2, 4), ("MovingHard", 4, 8)]
)
def test_moving_speed_in_range_and_constant(name, lo, hi):
    speeds = []
    for seed in range(200):
        motion, track = _track(name, seed)
        assert isinstance(motion, ConstantVelocity)
        speed = np.linalg.norm(track.rule_velocity_mps, axis=1)
        np.testing.assert_allclose(speed, motion.speed_mps, rtol=1e-12)
        speeds.append(motion.speed_mps)
    assert lo * CM <= min(speeds) and max(speeds) <= hi * CM
    # the draw spans the range (uniform): both ends within 10 % of it
    assert min(speeds) < (lo + 0.1 * (hi - lo)) * CM and max(speeds) > (hi - 0.1 * (hi - lo)) * CM


@pytest.mark.parametrize("name, lo, hi", [("AccelEasy", 2, 3), ("AccelMedium", 3, 5), ("AccelHard", 5, 9)])
def test_accel_draws_and_kinematics(name, lo, hi):
    for seed in range(100):
        motion, _ = _track(name, seed)
        assert isinstance(motion, ConstantAcceleration)
        assert 2 * CM <= motion.speed0_mps <= 3 * CM
        assert lo * CM <= motion.accel_mps2 <= hi * CM
        t = np.array([0.0, 1.0, 3.7])
        np.testing.assert_allclose(motion.velocity_mps(t), motion.v0 + t[:, None] * motion.a)
        np.testing.assert_allclose(
            motion.displacement_m(t), t[:, None] * motion.v0 + 0.5 * t[:, None] ** 2 * motion.a
        )


def test_random_walk_schedule():
    spec = RandomWalkSpec()
    for seed in range(100):
        motion = spec.sample(np.random.default_rng(seed), DT, N_TICKS)
        gaps = np.diff(motion.heading_ticks)
        assert motion.heading_ticks[0] == 0
        assert gaps.min() >= 5 and gaps.max() <= 12
        np.testing.assert_allclose(np.linalg.norm(motion.tick_velocity_mps, axis=1), 5 * CM)
        # the heading changes exactly at the scheduled ticks
        np.testing.assert_array_equal(motion.change_ticks(), motion.heading_ticks[1:])


def test_stop_and_go_schedule():
    spec = StopAndGoSpec()
    for seed in range(100):
        motion = spec.sample(np.random.default_rng(seed), DT, N_TICKS)
        speed = np.linalg.norm(motion.tick_velocity_mps, axis=1)
        assert set(np.round(speed / CM, 9)) <= {0.0, 7.0}
        go = np.asarray(motion.go_starts)
        pause = np.asarray(motion.pause_starts)
        assert go[0] == 0
        go_len = pause - go[: len(pause)]
        pause_len = go[1:] - pause[: len(go) - 1]
        assert go_len.min() >= 3 and go_len.max() <= 7
        assert pause_len.min() >= 3 and pause_len.max() <= 6
        np.testing.assert_array_equal(motion.change_ticks(), np.sort(np.concatenate([go[1:], pause])))


def test_teleport_jumps():
    spec = TeleportSpec()
    for seed in range(300):
        motion, track = _track("Teleport", seed)
        assert isinstance(motion, Teleport)
        t1, t2 = motion.jump_ticks
        assert 3 <= t1 <= 10 and 20 <= t2 - t1 <= 50
        rows = np.nonzero(track.jump)[0]
        np.testing.assert_array_equal(rows, [t1 * SUBSTEPS + 1, t2 * SUBSTEPS + 1])
        for r in rows:
            assert np.linalg.norm(track.position_m[r] - track.position_m[r - 1]) >= spec.min_jump_m
        steps = np.linalg.norm(np.diff(track.position_m, axis=0), axis=1)
        assert np.count_nonzero(steps) == 2  # stationary except for the two jumps
        assert REGION.contains(np.asarray(motion.targets_m)).all()
        assert np.all(track.rule_velocity_mps == 0.0)


def test_static_never_moves():
    _, track = _track("Static", 3)
    assert np.all(track.position_m == track.position_m[0]) and track.reflections[-1] == 0


@pytest.mark.parametrize("name", sorted(REGIMES))
def test_sampling_is_deterministic(name):
    (_, a), (_, b) = _track(name, 11), _track(name, 11)
    np.testing.assert_array_equal(a.position_m, b.position_m)
    _, c = _track(name, 12)
    if name != "Static":
        assert not np.array_equal(a.position_m, c.position_m)


@pytest.mark.parametrize("name", ["MovingHard", "AccelHard", "RandomWalk", "StopAndGo"])
def test_upstream_start_passes_the_anchor(name):
    anchor = np.array([-0.08, 0.03])
    _, track = _track(name, 5, anchor=anchor)
    np.testing.assert_allclose(track.tick_position_m()[int(round(2.5 / DT))], anchor, atol=1e-9)


def test_moving_spec_samples_uniform_heading():
    spec = MovingSpec(1 * CM, 2 * CM)
    headings = [spec.sample(np.random.default_rng(s), DT, N_TICKS).heading_rad for s in range(400)]
    hist, _ = np.histogram(headings, bins=4, range=(-np.pi, np.pi))
    assert hist.min() > 70  # 100 expected per quadrant


def test_rollout_rejects_bad_arguments():
    with pytest.raises(ValueError, match="n_ticks"):
        rollout(ConstantVelocity(0.01, 0.0), np.zeros(2), REGION, 0, SUBSTEPS, DT)
    with pytest.raises(ValueError, match="dt_s"):
        rollout(ConstantVelocity(0.01, 0.0), np.zeros(2), REGION, 10, SUBSTEPS, -1.0)


# ------------------------------------------------------------ in the simulator


def _free_run(make_env, env_id: str, seed: int, ticks: int):
    """Step with the robot holding still; return the env and per-tick obs arrays."""
    env = make_env(env_id)
    obs, _ = env.reset(seed=seed)
    hold = np.zeros(7, dtype=np.float32)
    hold[6] = 1.0
    pos, vel = [obs["extra"]["obj_pose"][0, :3].numpy()], [obs["extra"]["obj_linear_velocity"][0].numpy()]
    for _ in range(ticks):
        obs, *_ = env.step(hold)
        pos.append(obs["extra"]["obj_pose"][0, :3].numpy())
        vel.append(obs["extra"]["obj_linear_velocity"][0].numpy())
    return env.unwrapped, np.array(pos), np.array(vel)


def _heading_changes(v: np.ndarray, tol_rad: float) -> set[int]:
    """Ticks k where the velocity direction of tick k differs from tick k-1."""
    out = set()
    for k in range(2, len(v)):
        a, b = v[k - 1, :2], v[k, :2]
        na, nb = np.linalg.norm(a), np.linalg.norm(b)
        if (na == 0) != (nb == 0):
            out.add(k - 1)
        elif na > 0 and np.arccos(np.clip(a @ b / (na * nb), -1, 1)) > tol_rad:
            out.add(k - 1)
    return out


@pytest.mark.sim
@pytest.mark.parametrize("suffix", ["MovingEasy", "MovingMedium", "MovingHard", "AccelEasy",
                                    "AccelMedium", "AccelHard", "RandomWalk", "StopAndGo"])
def test_measured_velocity_matches_the_rule(make_env, suffix):
    env, pos, vel = _free_run(make_env, f"MoveBench-{suffix}-v1", seed=4, ticks=80)
    tr = env.track
    # obs after tick k reports the velocity of its last substep (row (k+1)*S)
    rows = (np.arange(80) + 1) * tr.substeps
    rule = tr.rule_velocity_mps[rows]
    measured = vel[1:, :2]
    refl = np.diff(tr.reflections)[rows - 1] > 0
    speed_rule = np.linalg.norm(rule, axis=1)
    speed_meas = np.linalg.norm(measured, axis=1)
    moving = (speed_rule > 0) & ~refl
    assert moving.sum() > 20
    np.testing.assert_allclose(speed_meas[moving], speed_rule[moving], rtol=0.05)
    assert np.all(speed_meas[speed_rule == 0] == 0.0)
    np.testing.assert_allclose(pos[:, :2], tr.tick_position_m()[:81], atol=1e-6)
    np.testing.assert_allclose(vel[1:, 2], 0.0, atol=1e-7)  # planar
    if suffix.startswith("Accel"):
        return  # heading turns continuously under a constant acceleration
    # direction changes when and only when the rule (or a reflection) says so
    expected = set()
    if hasattr(env.motion, "change_ticks"):
        expected |= {int(k) for k in env.motion.change_ticks() if 1 <= k < 80}
    refl_ticks = {int(k) for k in range(1, 80) if tr.reflections[(k + 1) * tr.substeps] > tr.reflections[k * tr.substeps]}
    got = _heading_changes(vel[:, :2], tol_rad=np.deg2rad(1.0))
    assert expected <= got
    assert got - expected <= refl_ticks | {k + 1 for k in refl_ticks}


@pytest.mark.sim
def test_teleports_jump_and_read_zero_velocity(make_env):
    for seed in (0, 1, 2):
        env, pos, vel = _free_run(make_env, "MoveBench-Teleport-v1", seed=seed, ticks=70)
        t1, t2 = env.motion.jump_ticks
        jumps = np.linalg.norm(np.diff(pos[:, :2], axis=0), axis=1)
        moved = set(np.nonzero(jumps > 1e-9)[0])
        assert moved == {t1, t2}  # obs index k+1 is after tick k
        assert jumps[t1] >= 0.08 and jumps[t2] >= 0.08
        assert np.all(vel == 0.0)  # bit-zero: what the nu_t gate keys on


@pytest.mark.sim
def test_grasped_object_is_no_longer_driven(make_env):
    from movebench.experts.oracle import Oracle

    env = make_env("MoveBench-MovingHard-v1")
    env.reset(seed=2, options={"object_name": "rubik's cube"})
    u = env.unwrapped
    oracle = Oracle(env)
    released = None
    for t in range(120):
        obs, _, term, _, info = env.step(oracle.act())
        if not bool(info["driven"][0]):
            released = t
            break
    assert released is not None, "the oracle never grasped the object"
    assert not u._obj_body.kinematic
    # hold the hand still and closed: a driven object would keep going (>= 4 cm/s)
    start_tick = u._tick
    p_obj, offsets = [], []
    for _ in range(12):
        obs, *_ = env.step(np.array([0, 0, 0, 0, 0, 0, -1], dtype=np.float32))
        p_obj.append(obs["extra"]["obj_pose"][0, :3].numpy())
        offsets.append(p_obj[-1] - obs["extra"]["proprio"][0, :3].numpy())
    p_obj, offsets = np.array(p_obj), np.array(offsets)
    assert np.ptp(offsets, axis=0).max() < 0.003  # it stays in the hand
    assert np.linalg.norm(p_obj[-1, :2] - p_obj[0, :2]) < 0.003
    rows = [start_tick * u.track.substeps, (start_tick + 12) * u.track.substeps]
    track_moved = np.linalg.norm(np.diff(u.track.position_m[rows], axis=0))
    assert track_moved > 0.015  # the rule ran on (0.6 s at >= 4 cm/s); the object did not
