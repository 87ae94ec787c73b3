"""The stateful PPC wrapper end to end (SPEC §4): gates -> latch -> confidence -> correct.

The closed-loop tests run a point "robot" whose TCP moves by exactly the executed xyz
row each env step, and a dynamics-blind chunk planner that plans a straight line at
10 mm/step toward the object's position at query time.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import ppc_opt
from ppc_opt import PPC, PPCConfig, ResetTrace
from ppc_opt.correct import _correct
from ppc_opt.errors import PPCInputError
from ppc_opt.wrapper import TRACE_FIELDS

MODES = ["closed", "qp", "auto"]
CFG = PPCConfig()
BARE_WINDOW = min(CFG.T, CFG.H_eff)   # the open-loop baseline executes 10 steps per chunk
SPEED = 0.01                          # planner speed, m/step


def plan_chunk(tcp: np.ndarray, goal: np.ndarray, t: int) -> np.ndarray:
    """Dynamics-blind chunk: straight line toward the snapshot goal, varying rot/grip."""
    d = goal - tcp
    dist = float(np.linalg.norm(d))
    chunk = np.zeros((CFG.T, 7))
    if dist > 0:
        chunk[:, :3] = d / dist * min(SPEED, dist / CFG.T)
    k = np.arange(CFG.T)
    chunk[:, 3] = 0.01 * np.sin(0.3 * (k + t))      # rotation deltas differ per row
    chunk[:, 5] = -0.002 * k
    chunk[:, 6] = (k + t) % 7 < 3                   # gripper command toggles
    return chunk


def rollout(ppc: PPC, obj_motion, steps: int = 120, tcp0=(-0.2, 0.0, 0.15),
            obj0=(0.1, -0.05, 0.02), sim_velocity: bool = True, v_var: float = 0.0,
            teleport_ticks: tuple[int, ...] = ()):
    """Closed loop: returns [(chunk, v, tcp, Correction)] per reset and the final TCP.

    ``obj_motion(t)`` is the object's displacement during tick t; the simulator reports
    its velocity as that displacement / dt, except at ``teleport_ticks`` (set_pose:
    reported velocity exactly zero).
    """
    tcp = np.array(tcp0, dtype=float)
    obj = np.array(obj0, dtype=float)
    prev_obj = obj.copy()
    queue: list[np.ndarray] = []
    resets = []
    ppc.reset_episode()
    for t in range(steps):
        obj_vel_sim = np.zeros(3) if t - 1 in teleport_ticks else (obj - prev_obj) / CFG.dt_s
        ppc.observe_tcp(tcp)
        if not queue:
            chunk = plan_chunk(tcp, obj, t)
            v = obj - prev_obj
            out = ppc.correct(chunk, v, tcp=tcp, obj_pos=obj,
                              obj_vel=obj_vel_sim if sim_velocity else None, v_var=v_var)
            resets.append((chunk, v, tcp, out))
            queue = list(out.chunk)
        tcp = tcp + queue.pop(0)[:3]
        prev_obj = obj.copy()
        obj = obj + obj_motion(t)
    return resets, tcp


def static(t):
    return np.zeros(3)


# ---------------------------------------------------------------- static scene

@pytest.mark.parametrize("mode", MODES)
def test_static_scene_is_bit_identical_to_the_bare_policy(mode):
    ppc = PPC(CFG, mode=mode)
    resets, _ = rollout(ppc, static, steps=200)
    assert len(resets) == 200 // BARE_WINDOW
    for chunk, v, _, out in resets:
        assert not v.any()
        assert out.k_exec == BARE_WINDOW
        assert out.chunk.tobytes() == chunk[:BARE_WINDOW].tobytes()
        assert out.alpha == 1.0
    tr = ppc.trace_arrays()
    assert not tr["latch_m"].any() and not tr["tau"].any() and not tr["nu"].any()
    assert (tr["latch_L"] == 0.0).all()


@pytest.mark.parametrize("mode", MODES)
def test_static_scene_bit_identical_also_inside_the_grasp_radius(mode):
    # the planner reaches the object: the grasp gate bypasses, still the bare chunk
    ppc = PPC(CFG, mode=mode)
    resets, tcp = rollout(ppc, static, steps=200, tcp0=(0.0, 0.0, 0.1), obj0=(0.05, 0.0, 0.05))
    assert np.linalg.norm(tcp - np.array([0.05, 0.0, 0.05])) < CFG.grasp_radius_m
    assert any(tr.grasp for tr in ppc.trace)
    for chunk, _, _, out in resets:
        assert out.k_exec == BARE_WINDOW
        assert out.chunk.tobytes() == chunk[:BARE_WINDOW].tobytes()


# ---------------------------------------------------------------- moving target

@pytest.mark.parametrize("mode", MODES)
def test_moving_target_compresses_along_the_motion(mode):
    # object recedes along the plan direction (+x) at 4 mm/step = 8 cm/s
    ppc = PPC(CFG, mode=mode)
    resets, _ = rollout(ppc, lambda t: np.array([0.004, 0.0, 0.0]), steps=60)
    tr = ppc.trace_arrays()
    moving = tr["v_norm"] > 0
    assert moving.sum() >= 3
    assert (tr["alpha"][moving] > 1.2).all()
    assert (tr["alpha"][moving] <= CFG.T / CFG.K + 1e-9).all()
    assert (tr["dp_source"][1:] == "tcp").all() and tr["dp_source"][0] == "chunk"
    assert not tr["nu"].any() and not tr["latch_m"].any()


@pytest.mark.parametrize("mode", MODES)
def test_oracle_source_equals_the_stateless_operator(mode):
    # v_var = 0: gain 1, no lam override, no hook: PPC adds only dp, gates and the cap.
    # A generous solver time limit: on a loaded machine the default 1 ms can make one of
    # the two otherwise identical solves fall back, which is not what this test is about.
    cfg = dataclasses.replace(CFG, solver_time_limit_s=1.0)
    ppc = PPC(cfg, mode=mode)
    resets, _ = rollout(ppc, lambda t: np.array([0.002, 0.003, 0.0]), steps=80)
    corrected = 0
    for (chunk, v, tcp, out), tr in zip(resets, ppc.trace):
        if tr.gate_reason is not None:
            assert tr.kalman_gain == 0.0            # a bypass carries no measurement
            continue
        assert tr.kalman_gain == 1.0 and tr.lam == CFG.lam
        dp = out.dp if tr.dp_source == "tcp" else None
        ref = _correct(chunk, v, mode=mode, dp=dp, tcp=tcp, config=cfg,
                              kexec_cap=CFG.T // 4 if tr.latch_m else None)
        assert (out.k_exec, out.mode_used, out.status) == (ref.k_exec, ref.mode_used, ref.status)
        if out.mode_used == "qp":
            # the backend keeps a warm-started workspace between calls: the same
            # problem solved twice may differ in the last bits (measured 3e-17 m)
            np.testing.assert_allclose(out.chunk, ref.chunk, rtol=0, atol=1e-12)
            assert out.alpha == pytest.approx(ref.alpha, abs=1e-12)
        else:
            assert out.chunk.tobytes() == ref.chunk.tobytes()
            assert out.alpha == ref.alpha
        corrected += 1
    assert corrected >= 5


def test_dp_is_the_realised_tcp_motion_over_the_last_K_steps():
    ppc = PPC(CFG, mode="closed")
    chunk = plan_chunk(np.zeros(3), np.array([1.0, 0.0, 0.0]), 0)
    for p in ([0.0, 0.0, 0.1], [0.004, 0.001, 0.1], [0.010, 0.003, 0.1]):
        ppc.observe_tcp(np.array(p))
    out = ppc.correct(chunk, np.array([0.003, 0.0, 0.0]))
    np.testing.assert_allclose(out.dp, [0.005, 0.0015, 0.0], rtol=0, atol=1e-15)
    assert ppc.trace[-1].dp_source == "tcp"
    # alpha = 1 + v.dp/|dp|^2 with the realised dp (0.005, 0.0015, 0)
    assert out.alpha == pytest.approx(1 + 0.003 * 0.005 / (0.005 ** 2 + 0.0015 ** 2), rel=1e-12)


def test_chunk_dp_source_ignores_the_tcp():
    ppc = PPC(PPCConfig(dp_source="chunk"), mode="closed")
    resets, _ = rollout(ppc, lambda t: np.array([0.004, 0.0, 0.0]), steps=40)
    assert all(tr.dp_source == "chunk" for tr in ppc.trace)
    for chunk, _, _, out in resets:
        np.testing.assert_array_equal(out.dp, chunk[:CFG.K, :3].mean(axis=0))


# ---------------------------------------------------------------- latch in the loop

def _fixed_chunk() -> np.ndarray:
    chunk = np.zeros((CFG.T, 7))
    chunk[:, 2] = -0.01                      # plan straight down, 10 mm/step
    return chunk


@pytest.mark.parametrize("mode", MODES)
def test_direction_shift_caps_the_window_for_two_resets(mode):
    ppc = PPC(CFG, mode=mode)
    chunk = _fixed_chunk()
    east, north = np.array([0.002, 0.0, 0.0]), np.array([0.0, 0.002, 0.0])
    ks = [ppc.correct(chunk, v).k_exec for v in [east, east, north, north, north, north]]
    assert ks == [BARE_WINDOW, BARE_WINDOW, CFG.T // 4, CFG.T // 4, BARE_WINDOW, BARE_WINDOW]
    assert [tr.latch_m for tr in ppc.trace] == [False, False, True, True, False, False]


def test_teleport_bypasses_and_is_recorded():
    ppc = PPC(CFG, mode="auto")
    chunk = _fixed_chunk()
    ppc.correct(chunk, np.array([0.002, 0.0, 0.0]), obj_vel=np.array([0.04, 0.0, 0.0]))
    L_before, C_before = ppc.latch.L, ppc.latch.C
    out = ppc.correct(chunk, np.array([0.0, 0.1, 0.0]), obj_vel=np.zeros(3))
    assert out.mode_used == "identity" and out.bypass_reason == "nu_teleport"
    assert out.chunk.tobytes() == chunk[:BARE_WINDOW].tobytes()
    tr = ppc.trace[-1]
    assert tr.nu and not tr.grasp and tr.gate_reason == "nu_teleport" and tr.alpha == 1.0
    # the rejected displacement never reaches the latch (and no trigger was recorded)
    assert (ppc.latch.L, ppc.latch.C) == (L_before, C_before) and not tr.tau
    # the same direction afterwards does not trigger either
    ppc.correct(chunk, np.array([0.002, 0.0, 0.0]), obj_vel=np.array([0.04, 0.0, 0.0]))
    assert not ppc.trace[-1].tau


def test_teleport_in_a_closed_loop_is_bypassed():
    def jump(t):
        return np.array([0.0, 0.1, 0.0]) if t == 29 else np.zeros(3)
    ppc = PPC(CFG, mode="closed")
    resets, _ = rollout(ppc, jump, steps=60, teleport_ticks=(29,))
    tr = ppc.trace_arrays()
    # the reset at t = 30 sees the jump as a one-step displacement with zero velocity
    assert tr["nu"].sum() == 1 and tr["index"][tr["nu"]][0] == 3
    assert tr["gate_reason"][tr["nu"]][0] == "nu_teleport"
    assert np.linalg.norm(resets[3][1]) == pytest.approx(0.1, rel=1e-12)
    assert resets[3][3].chunk.tobytes() == resets[3][0][:BARE_WINDOW].tobytes()
    # the same jump with the finite difference as reported velocity (a dynamic body
    # shoved, not teleported) is not a teleport; it exceeds V_max and is capped
    rollout(ppc, jump, steps=60)
    assert not ppc.trace_arrays()["nu"].any()


def test_jump_detector_without_simulator_velocity():
    ppc = PPC(CFG, mode="closed")
    chunk = _fixed_chunk()
    out = ppc.correct(chunk, np.array([0.06, 0.0, 0.0]))         # 1.2 m/s: a jump
    assert out.bypass_reason == "nu_jump" and ppc.trace[-1].nu
    out = ppc.correct(chunk, np.array([0.004, 0.0, 0.0]))        # 8 cm/s: real motion
    assert out.bypass_reason is None and not ppc.trace[-1].nu


def test_grasp_gate_bypasses_and_resets_the_latch():
    ppc = PPC(CFG, mode="closed")
    chunk = _fixed_chunk()
    for v in ([0.002, 0, 0], [-0.002, 0, 0], [0.002, 0, 0]):
        ppc.correct(chunk, np.array(v, dtype=float))
    assert ppc.latch.m and ppc.latch.L > 0.3
    tcp = np.array([0.0, 0.0, 0.1])
    out = ppc.correct(chunk, np.array([-0.002, 0.0, 0.0]), tcp=tcp, obj_pos=tcp + [0.0, 0.02, 0.0])
    assert out.mode_used == "identity" and out.bypass_reason == "grasp"
    assert out.k_exec == BARE_WINDOW
    assert (ppc.latch.L, ppc.latch.C, ppc.latch.m) == (0.0, 0.0, False)
    assert ppc.trace[-1].grasp and ppc.trace[-1].latch_L == 0.0
    # outside the radius the wrapper corrects again
    out = ppc.correct(chunk, np.array([0.002, 0.0, 0.0]), tcp=tcp, obj_pos=tcp + [0.0, 0.03, 0.0])
    assert out.bypass_reason is None and out.mode_used == "closed"


def test_holding_bypasses_outside_the_grasp_radius():
    # A held object moves with the hand (MoveBench Static after the lift: the ball's
    # centre 40 mm from the TCP): its motion is not the target's, so no correction.
    ppc = PPC(CFG, mode="closed")
    chunk = _fixed_chunk()
    tcp = np.array([0.0, 0.0, 0.1])
    far = tcp + [0.0, 0.0, -0.04]
    out = ppc.correct(chunk, np.array([0.0, 0.0, -0.005]), tcp=tcp, obj_pos=far, holding=True)
    assert out.mode_used == "identity" and out.bypass_reason == "holding"
    assert np.array_equal(out.chunk, chunk[:BARE_WINDOW])
    assert ppc.trace[-1].grasp and ppc.latch.L == 0.0
    out = ppc.correct(chunk, np.array([0.0, 0.0, -0.005]), tcp=tcp, obj_pos=far, holding=False)
    assert out.bypass_reason is None and out.alpha > 1.0


def test_grasp_and_teleport_together():
    ppc = PPC(CFG, mode="closed")
    tcp = np.zeros(3)
    ppc.correct(_fixed_chunk(), np.array([0.1, 0, 0]), tcp=tcp, obj_pos=tcp, obj_vel=np.zeros(3))
    assert ppc.trace[-1].gate_reason == "grasp+nu_teleport"


# ---------------------------------------------------------------- confidence in the loop

def test_noisy_source_shrinks_alpha_and_raises_lambda():
    ppc = PPC(CFG, mode="closed")
    chunk = _fixed_chunk()                                        # dp = (0, 0, -0.01)
    v = np.array([0.001, 0.0, -0.004])                            # alpha_raw = 1.4
    v_var = 1e-4 * 1.8                                            # R = v_var/|dp|^2 = 1.8 = Q
    out = ppc.correct(chunk, v, v_var=v_var)
    tr = ppc.trace[-1]
    assert tr.kalman_gain == pytest.approx(0.5, rel=1e-12)        # Q/(Q + R)
    assert tr.lam == pytest.approx(2.0, rel=1e-12)                # lam = 1/K_kal
    assert out.alpha == pytest.approx(1.2, rel=1e-12)             # halfway from the prior 1
    ref = _correct(chunk, v, mode="closed", lam=2.0,
                          alpha_filter=lambda a: 1.0 + 0.5 * (a - 1.0))
    np.testing.assert_allclose(out.chunk, ref.chunk, rtol=0, atol=1e-15)
    # the oracle at the next reset: gain 1, alpha exactly the closed form
    out = ppc.correct(chunk, v)
    assert out.alpha == ppc_opt.correct(chunk, v, mode="closed").alpha
    assert ppc.alpha_filter.x == out.alpha and ppc.alpha_filter.P == 0.0


def test_noisy_source_with_a_still_plan_suppresses_the_path_channel():
    ppc = PPC(CFG, mode="closed")
    chunk = np.zeros((CFG.T, 7))                                  # plans no translation
    out = ppc.correct(chunk, np.array([0.003, 0.0, 0.0]), v_var=1e-6)
    assert out.alpha == 1.0
    assert ppc.trace[-1].kalman_gain == 0.0
    # lam = 1e6 (GAIN_FLOOR): offsets <= n(n+1)/2 * 1e-6 of A* (5.5e-5 at n = 10)
    assert np.abs(out.deltas).max() <= 5.5e-5 * 0.003
    # the oracle with the same plan: the path channel absorbs all of v
    out = ppc.correct(chunk, np.array([0.003, 0.0, 0.0]))
    assert out.deltas[0, 0] > 0.002


def test_accel_variance_shrinks_or_drops_the_acceleration():
    chunk = _fixed_chunk()
    v = np.array([0.004, 0.001, 0.0])
    a = np.array([2e-4, -1e-4, 0.0])                              # |a|^2 = 5e-8
    exact = PPC(CFG, mode="closed").correct(chunk, v, accel=a)
    same = PPC(CFG, mode="closed")
    out = same.correct(chunk, v, accel=a, accel_var=0.0)
    np.testing.assert_array_equal(out.chunk, exact.chunk)         # exact acceleration: bit for bit
    assert same.trace[-1].accel_gain == 1.0
    half = PPC(CFG, mode="closed")
    out = half.correct(chunk, v, accel=a, accel_var=5e-8 / 6.0)   # g = 1 - 3 var/|a|^2 = 1/2
    assert half.trace[-1].accel_gain == pytest.approx(0.5, rel=1e-12)
    ref = PPC(CFG, mode="closed").correct(chunk, v, accel=0.5 * a)
    np.testing.assert_allclose(out.chunk, ref.chunk, rtol=0, atol=1e-15)
    noise = PPC(CFG, mode="closed")
    out = noise.correct(chunk, v, accel=a, accel_var=1e-7)         # |a|^2 < 3 var: dropped
    assert noise.trace[-1].accel_gain == 0.0
    np.testing.assert_array_equal(out.chunk, PPC(CFG, mode="closed").correct(chunk, v).chunk)
    with pytest.raises(PPCInputError, match="accel_var"):
        PPC(CFG, mode="closed").correct(chunk, v, accel=a, accel_var=-1.0)
    with pytest.raises(PPCInputError, match="accel_var"):
        PPC(CFG, mode="closed").correct(chunk, v, accel=a, accel_var=math.inf)


# ---------------------------------------------------------------- trace and state

def test_trace_length_fields_and_arrays():
    ppc = PPC(CFG, mode="closed")
    resets, _ = rollout(ppc, lambda t: np.array([0.0, 0.003, 0.0]), steps=100)
    assert len(ppc.trace) == len(resets) > 5
    assert all(isinstance(tr, ResetTrace) for tr in ppc.trace)
    assert [tr.index for tr in ppc.trace] == list(range(len(resets)))
    arr = ppc.trace_arrays()
    assert set(arr) == set(TRACE_FIELDS)
    assert all(len(a) == len(resets) for a in arr.values())
    assert arr["alpha"].dtype == float and arr["k_exec"].dtype == np.int64
    assert arr["latch_m"].dtype == bool
    np.testing.assert_array_equal(arr["k_exec"], [out.k_exec for *_, out in resets])
    np.testing.assert_array_equal(arr["n"], arr["k_exec"])
    assert (arr["wall_s"] >= arr["solve_time_s"]).all()
    np.testing.assert_allclose(arr["v_norm"], [np.linalg.norm(r[1]) for r in resets], rtol=1e-15)
    np.testing.assert_allclose(arr["residual_norm"], [np.linalg.norm(o.residual) for *_, o in resets],
                               rtol=1e-15)


def test_reset_episode_clears_state():
    ppc = PPC(CFG, mode="closed")
    chunk = _fixed_chunk()
    for p in ([0, 0, 0.1], [0, 0, 0.09], [0, 0, 0.08]):
        ppc.observe_tcp(np.array(p, dtype=float))
    for v in ([0.002, 0, 0], [-0.002, 0, 0]):
        ppc.correct(chunk, np.array(v, dtype=float), v_var=1e-6)
    assert ppc.trace and ppc.latch.m and ppc.realised_dp() is not None and ppc.alpha_filter.P > 0
    old = ppc.trace
    ppc.reset_episode()
    assert ppc.trace == [] and len(old) == 2                     # the old list is kept intact
    assert (ppc.latch.L, ppc.latch.C, ppc.latch.m) == (0.0, 0.0, False)
    assert (ppc.alpha_filter.x, ppc.alpha_filter.P) == (1.0, 0.0)
    assert ppc.realised_dp() is None
    # the first reading of the new episode cannot trigger (no stored direction)
    ppc.correct(chunk, np.array([0.0, 0.002, 0.0]))
    assert not ppc.trace[0].tau and ppc.trace[0].dp_source == "chunk"


# ---------------------------------------------------------------- bad input

def test_bad_input_raises_naming_the_argument():
    ppc = PPC(CFG, mode="closed")
    chunk = _fixed_chunk()
    with pytest.raises(PPCInputError, match=r"^v: expected shape \(3,\)"):
        ppc.correct(chunk, np.zeros(2))
    with pytest.raises(PPCInputError, match="^v: expected finite"):
        ppc.correct(chunk, np.array([np.nan, 0.0, 0.0]), obj_vel=np.zeros(3))  # not a bypass
    with pytest.raises(PPCInputError, match="^obj_vel"):
        ppc.correct(chunk, np.zeros(3), obj_vel=[0.0, 0.0])
    with pytest.raises(PPCInputError, match="^tcp"):
        ppc.correct(chunk, np.zeros(3), obj_pos=np.zeros(3))     # grasp gate needs a TCP
    with pytest.raises(PPCInputError, match="^v_var"):
        ppc.correct(chunk, np.zeros(3), v_var=-1.0)
    with pytest.raises(PPCInputError, match="^v_var.*got True"):
        ppc.correct(chunk, np.zeros(3), v_var=True)
    with pytest.raises(PPCInputError, match="^accel_var"):
        ppc.correct(chunk, np.zeros(3), accel_var=np.float32(np.inf))
    with pytest.raises(PPCInputError, match="^p_tcp"):
        ppc.observe_tcp([0.0, math.inf, 0.0])
    with pytest.raises(PPCInputError, match="^chunk"):
        ppc.correct(chunk[:, :6], np.array([0.001, 0.0, 0.0]))
    assert len(ppc.trace) == 0                                    # nothing recorded


def test_numpy_scalar_variances_are_numbers():
    # A tracker's float32 variance is as good as a Python float (it was refused once).
    chunk, v = _fixed_chunk(), np.array([0.002, 0.0, 0.0])
    out32 = PPC(mode="closed").correct(chunk, v, v_var=np.float32(1e-6), accel=np.full(3, 1e-5),
                                       accel_var=np.float32(1e-12))
    out64 = PPC(mode="closed").correct(chunk, v, v_var=float(np.float32(1e-6)), accel=np.full(3, 1e-5),
                                       accel_var=float(np.float32(1e-12)))
    assert out32.chunk.tobytes() == out64.chunk.tobytes()
    assert not np.array_equal(out32.chunk, chunk[: out32.k_exec])   # a correction, not a pass-through


def test_a_failed_call_changes_no_state():
    ppc = PPC(CFG, mode="closed")
    chunk = _fixed_chunk()
    ppc.correct(chunk, np.array([0.002, 0.0, 0.0]), v_var=1e-6)
    latch_before, filt_before = ppc.latch.snapshot(), ppc.alpha_filter.snapshot()
    bad = chunk.copy()
    bad[3, 1] = np.nan
    with pytest.raises(PPCInputError, match="^chunk"):
        ppc.correct(bad, np.array([0.0, 0.002, 0.0]), v_var=1e-6)   # would trigger the latch
    with pytest.raises(PPCInputError, match="^jacobian"):
        ppc.correct(chunk, np.array([0.0, 0.002, 0.0]), jacobian=np.zeros((3, 2)))
    assert ppc.latch.snapshot() == latch_before
    assert ppc.alpha_filter.snapshot() == filt_before
    assert len(ppc.trace) == 1
    # and the next good call behaves as if the failed ones never happened
    ppc.correct(chunk, np.array([0.0, 0.002, 0.0]))
    assert ppc.trace[-1].tau and ppc.trace[-1].latch_m


@pytest.mark.parametrize("kwargs, name", [
    (dict(beta_in=0.0), "config.beta_in"),
    (dict(grasp_radius_m=-0.01), "config.grasp_radius_m"),
    (dict(jump_threshold_m=0.0), "config.jump_threshold_m"),
    (dict(kalman_q=-1.0), "config.kalman_q"),
    (dict(kalman_beta_revert=2.0), "config.kalman_beta_revert"),
    (dict(dp_source="vision"), "config.dp_source"),
    (dict(K=4, H_eff=3), "config.K"),
    (dict(latch_sticky="sticky"), "config.latch_sticky"),
    (dict(use_delta=1), "config.use_delta"),
    (dict(use_alpha="no"), "config.use_alpha"),
    (dict(alpha_cos_theta=None), "config.alpha_cos_theta"),
    (dict(delta_perp_projection=0), "config.delta_perp_projection"),
])
def test_bad_config_raises(kwargs, name):
    with pytest.raises(PPCInputError, match=f"^{name}"):
        PPC(PPCConfig(**kwargs))


def test_bad_mode_raises():
    with pytest.raises(PPCInputError, match="^mode"):
        PPC(CFG, mode="fast")


# ---------------------------------------------------------------- invariants

vel = st.tuples(*[st.floats(-0.008, 0.008)] * 3)


@settings(max_examples=60, deadline=None)
@given(st.lists(vel, min_size=1, max_size=25), st.sampled_from(["closed", "auto"]))
def test_window_respects_latch_and_bounds_for_any_stream(stream, mode):
    ppc = PPC(CFG, mode=mode)
    chunk = _fixed_chunk()
    for v in stream:
        out = ppc.correct(chunk, np.array(v), obj_vel=np.array(v) / CFG.dt_s)
        tr = ppc.trace[-1]
        assert CFG.K <= out.k_exec <= BARE_WINDOW
        if tr.latch_m:
            assert out.k_exec <= CFG.T // 4
        assert 1.0 <= out.alpha <= CFG.T / CFG.K
        assert out.chunk.shape == (out.k_exec, 7)
        if not any(v):
            assert out.chunk.tobytes() == chunk[:out.k_exec].tobytes()
    assert len(ppc.trace) == len(stream)


def test_reset_episode_cold_starts_the_qp_backend():
    """An episode's QP corrections do not depend on what the process solved before:
    after ``reset_episode`` the same inputs give bit-identical chunks and iterations."""
    rng = np.random.default_rng(5)
    ppc = PPC(mode="qp")
    chunk = np.zeros((16, 7))
    chunk[:, 0] = 0.012
    inputs = [(chunk, rng.normal(0.0, 0.004, 3)) for _ in range(6)]

    def episode():
        ppc.reset_episode()
        out = [ppc.correct(c, v) for c, v in inputs]
        return [o.chunk for o in out], [t.iterations for t in ppc.trace]

    first = episode()
    for c, v in reversed(inputs):  # other problems in between, leaving warm state behind
        ppc.correct(c, 1.5 * v)
    second = episode()
    assert first[1] == second[1] and any(i > 0 for i in first[1])
    for a, b in zip(first[0], second[0]):
        np.testing.assert_array_equal(a, b)


def _qp_inputs(seed: int, count: int = 8) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Chunks heading out of the workspace's +x face at varying speeds: the QP's
    workspace and vmax rows bind, so warm starts change iteration counts."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        chunk = np.zeros((16, 7))
        chunk[:, 0] = rng.uniform(0.02, 0.045)
        chunk[:, 1] = rng.normal(0.0, 0.004)
        tcp = np.array([0.4 - rng.uniform(0.01, 0.1), rng.uniform(-0.2, 0.2), 0.15])
        out.append((chunk, rng.normal(0.0, 0.006, 3), tcp))
    return out


def _run(ppc: PPC, inputs) -> list[tuple[bytes, int, str]]:
    res = []
    for chunk, v, tcp in inputs:
        c = ppc.correct(chunk, v, tcp=tcp)
        res.append((c.chunk.tobytes(), ppc.trace[-1].iterations, c.status))
    return res


@pytest.mark.parametrize("mode", ["qp", "auto"])
def test_two_ppc_objects_do_not_share_solver_state(mode):
    """Each PPC owns its backend: interleaving two objects gives each the results it
    gets alone (chunks bit for bit, iteration counts), and one object's
    ``reset_episode`` does not cold-start the other's solver."""
    cfg = dataclasses.replace(CFG, solver_time_limit_s=None)
    ins_a, ins_b = _qp_inputs(1), _qp_inputs(2)
    alone_a = PPC(cfg, mode=mode)
    alone_a.reset_episode()
    ref_a = _run(alone_a, ins_a)
    alone_b = PPC(cfg, mode=mode)
    alone_b.reset_episode()
    ref_b = _run(alone_b, ins_b)
    assert sum(it for _, it, _ in ref_a) > 0                 # warm starts have something to change

    a, b = PPC(cfg, mode=mode), PPC(cfg, mode=mode)
    assert a.solver is not b.solver
    a.reset_episode()
    b.reset_episode()
    got_a, got_b = [], []
    for i, (xa, xb) in enumerate(zip(ins_a, ins_b)):
        got_a += _run(a, [xa])
        if i == 3:
            b.reset_episode()                                # must leave a's warm state alone
            got_b = []
            got_b += _run(b, ins_b[:i])                      # b replays its episode so far
        got_b += _run(b, [xb])
    assert got_a == ref_a
    assert got_b == ref_b


@pytest.mark.parametrize("mode", MODES)
def test_trace_fields_are_all_set(mode):
    """The trace is filled field by field (by name): none may be left unset, in every
    kind of reset (corrected, static target, bypassed)."""
    ppc = PPC(CFG, mode=mode)
    chunk = _fixed_chunk()
    ppc.correct(chunk, np.array([0.003, 0.001, 0.0]))
    ppc.correct(chunk, np.zeros(3))
    ppc.correct(chunk, np.array([0.003, 0.001, 0.0]), holding=True)
    for tr in ppc.trace:
        d = dataclasses.asdict(tr)                        # raises for an unset slot
        assert tuple(d) == TRACE_FIELDS
    assert [tr.index for tr in ppc.trace] == [0, 1, 2]
    assert ppc.trace[2].gate_reason is not None and ppc.trace[0].time_limit_exceeded is False


def test_q_is_deprecated_and_unused():
    chunk = _fixed_chunk()
    v = np.array([0.003, 0.001, 0.0])
    ref = PPC(CFG, mode="closed").correct(chunk, v)
    with pytest.warns(DeprecationWarning, match="jacobian"):
        out = PPC(CFG, mode="closed").correct(chunk, v, q=np.zeros(6))
    assert out.chunk.tobytes() == ref.chunk.tobytes()
