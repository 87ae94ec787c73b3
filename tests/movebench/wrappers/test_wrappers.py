"""Execution wrappers on one deterministic chunk policy in a kinematic point world.

The policy is dynamics-blind by construction: it plans a straight line from the TCP
to the object's position *at query time*, at most ``speed`` m per step, and closes
the gripper once it is within 1 cm. The world integrates the executed translation
exactly (a perfectly tracking TCP) and moves the object at a constant velocity, so
each wrapper's effect on the tracking error is measured without a simulator. The
PPC adapter runs the real ``ppc_opt.PPC``.
"""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from point_world import LinePolicy, NoisyLinePolicy, PointWorld, oracle, rollout

from movebench.evaluation.results import json_safe
from movebench.policies import PolicyOutputError
from movebench.robot import REST_QPOS
from movebench.robot.kinematics import XArm6Kinematics
from movebench.wrappers import (
    FLOW_ONLY_WRAPPERS,
    WRAPPER_NAMES,
    ACTTemporalEnsembleWrapper,
    BidirectionalDecodingWrapper,
    OpenLoopWrapper,
    make_wrapper,
)
from movebench.wrappers.act_te import ensemble_weights
from movebench.wrappers.bid import bid_select, chunk_distances
from movebench.wrappers.ppc_adapter import PPCWrapper, pad_rows
from movebench.wrappers.velocity import TrackerVelocity
from ppc_opt import PPCConfig


def build(name: str, policy, delay_steps: int = 2, **kw):
    if name.startswith("ppc"):
        kw.setdefault("velocity", oracle())
    return make_wrapper(name, policy, delay_steps=delay_steps, **kw)


# ------------------------------------------------------------------ common


# rtc needs a flow policy (a velocity field): tests/movebench/wrappers/test_rtc.py runs it on one.
@pytest.mark.parametrize("name", [w for w in WRAPPER_NAMES if w not in FLOW_ONLY_WRAPPERS])
@pytest.mark.parametrize("d", [0, 2])
def test_every_wrapper_acts_every_step(name, d):
    pol = NoisyLinePolicy(noise_m=0.002)
    w = build(name, pol, d)
    acts, _ = rollout(w, PointWorld(v_obj=(0.002, 0.001, 0.0)), steps=200)
    assert acts.shape == (200, 7) and np.all(np.isfinite(acts))
    diag = w.diagnostics()
    assert diag["policy_calls"] == w.policy_calls > 0
    assert diag["chunk_resets"] == len(diag["overhead_s"]) == len(diag["resets"])
    assert diag["hold_steps"] >= d  # the first chunk arrives after d steps
    assert all(r["policy_s"] > 0.0 and r["ready_tick"] - r["issue_tick"] == d for r in diag["resets"])
    json.dumps(json_safe(diag), allow_nan=False)  # goes into the results file as is


@pytest.mark.parametrize("name, calls", [("open_loop", 20), ("fast_reinfer", 100), ("act_te", 100),
                                         ("bid", 20), ("ppc_closed", 20)])
def test_policy_calls_per_200_step_episode_static(name, calls):
    w = build(name, NoisyLinePolicy(noise_m=0.001), 2)
    rollout(w, PointWorld())
    assert w.policy_calls == calls


def test_act_before_reset_and_out_of_order_ticks_raise():
    w = OpenLoopWrapper(LinePolicy())
    world = PointWorld()
    with pytest.raises(RuntimeError, match="before reset"):
        w.act(world.snapshot(0))
    w.reset(0)
    w.act(world.snapshot(0))
    with pytest.raises(ValueError, match="obs.tick: expected 1"):
        w.act(world.snapshot(2))


def test_bad_policy_output_is_refused():
    class Broken(LinePolicy):
        def predict_chunk(self, obs):
            c = super().predict_chunk(obs)
            c[3, 0] = np.nan
            return c

    w = OpenLoopWrapper(Broken(), delay_steps=0)
    w.reset(0)
    with pytest.raises(PolicyOutputError, match="non-finite"):
        w.act(PointWorld().snapshot(0))
    w2 = OpenLoopWrapper(type("Short", (LinePolicy,), {"predict_chunk": lambda s, o: np.zeros((4, 7))})())
    w2.reset(0)
    with pytest.raises(PolicyOutputError, match=r"shape \(16, 7\)"):
        w2.act(PointWorld().snapshot(0))


def test_unknown_wrapper_name():
    with pytest.raises(ValueError, match="expected one of"):
        make_wrapper("ppc_fast", LinePolicy())
    with pytest.raises(ValueError, match="velocity source is required"):
        make_wrapper("ppc_auto", LinePolicy())


# -------------------------------------------------------------------- PPC


@pytest.mark.parametrize("mode", ["closed", "qp", "auto"])
@pytest.mark.parametrize("d", [0, 2])
def test_ppc_on_static_target_is_the_open_loop_baseline_bit_for_bit(mode, d):
    bare, _ = rollout(OpenLoopWrapper(LinePolicy(), delay_steps=d), PointWorld())
    # The point world's joint state is a placeholder (zeros), not the arm behind its TCP, so
    # rows built from it say nothing about this TCP: reachability is tested in ArmPointWorld.
    w = PPCWrapper(LinePolicy(), oracle(), mode=mode, delay_steps=d, reachability=False)
    ppc, _ = rollout(w, PointWorld())
    assert np.array_equal(bare, ppc)
    tr = w.diagnostics()["ppc_trace"]
    assert len(tr) == 20 and all(t["alpha"] == 1.0 and t["k_exec"] == 10 for t in tr)


@pytest.mark.parametrize("d, ratio", [(0, 0.6), (2, 0.5)])
def test_ppc_tracks_a_moving_target_better_than_open_loop(d, ratio):
    # 9 cm/s diagonal: the blind planner chases where the object was. Measured here
    # (mean TCP-object distance over ticks 100-199; minimum over the episode):
    # d = 0: bare 32.5 mm (min 22.4), PPC 16.5 mm (min 0.02); d = 2 ("shift" timing):
    # bare 41.4 mm (min 19.6), PPC 16.7 mm (min 0.09), PPC without the latency lead
    # 20.9 mm (min 6.8). PPC hands back to the bare policy inside the 30 mm grasp
    # radius, which this point world never closes.
    v = (0.004, 0.002, 0.0)
    _, d_bare = rollout(OpenLoopWrapper(LinePolicy(), delay_steps=d), PointWorld(v_obj=v))
    w = PPCWrapper(LinePolicy(), oracle(), mode="closed", delay_steps=d)
    _, d_ppc = rollout(w, PointWorld(v_obj=v))
    assert d_ppc[100:].mean() < ratio * d_bare[100:].mean()
    assert d_ppc.min() < 0.001 and d_bare.min() > 0.015
    if d:
        no_lead = PPCWrapper(LinePolicy(), oracle(), mode="closed", delay_steps=d, latency_lead=False)
        _, d_nl = rollout(no_lead, PointWorld(v_obj=v))
        assert d_nl[100:].mean() > 1.15 * d_ppc[100:].mean() and d_nl.min() > 0.005
    alphas = [t["alpha"] for t in w.diagnostics()["ppc_trace"]]
    # The pace channel engages (max alpha measured: 2.3 at d = 0; 1.29 at d = 2, where
    # the chunks start closer to the target and the lead moves part of the work to d).
    assert max(alphas) > (2.0 if d == 0 else 1.2)


def test_ppc_trace_and_overhead_are_recorded():
    w = PPCWrapper(LinePolicy(), oracle(), mode="auto")
    rollout(w, PointWorld(v_obj=(0.002, 0.0, 0.0)), steps=60)
    d = w.diagnostics()
    assert len(d["ppc_trace"]) == d["chunk_resets"] == len(d["overhead_s"])
    first = d["ppc_trace"][0]
    assert {"alpha", "k_exec", "nu", "latch_m", "mode", "wall_s"} <= set(first)
    assert all(o > 0.0 for o in d["overhead_s"])
    r = d["resets"][1]
    assert r["alpha_cap"] == 8.0 and r["stale_rows"] == 0 and r["padded_rows"] == 0
    assert r["v"] == pytest.approx([0.002, 0.0, 0.0], abs=1e-15)
    assert w.name == "ppc_auto"


def test_ppc_nu_gate_bypasses_a_teleport():
    # Static object that jumps 10 cm just before tick 10 (reported velocity 0 there), the
    # tick of the second chunk reset (d = 0, alpha = 1 windows of 10): v is the jump
    # (capped at V_max dt = 5 cm) with zero reported velocity -> nu_t fires, identity.
    world = PointWorld(teleport={10: (0.15, 0.05, 0.03)})
    w = PPCWrapper(LinePolicy(), oracle(), mode="closed", delay_steps=0)
    rollout(w, world, steps=30)
    tr = w.diagnostics()["ppc_trace"]
    assert [r["ready_tick"] for r in w.diagnostics()["resets"]] == [0, 10, 20]
    assert [t["nu"] for t in tr] == [False, True, False]
    assert tr[1]["gate_reason"] == "nu_teleport" and tr[1]["alpha"] == 1.0 and tr[1]["v_norm"] == pytest.approx(0.05)  # the oracle caps the 10 cm jump


def test_ppc_joint_velocity_constraint_uses_the_pinocchio_jacobian():
    kin = XArm6Kinematics()
    q0 = np.asarray(REST_QPOS, dtype=float)[:6]  # arm joints (REST_QPOS also holds the fingers)
    tcp0, _ = kin.fk_tcp(q0)
    calls = []

    def jac(q):
        calls.append(np.array(q))
        return kin.jacobian_pos(q)

    cfg = PPCConfig(qdot_max_radps=(0.05,) * 6)  # a tight joint-speed limit so the constraint binds
    w = PPCWrapper(LinePolicy(speed=0.01), oracle(), mode="qp", config=cfg, jacobian_fn=jac, delay_steps=0)
    world = PointWorld(v_obj=(0.0, 0.004, 0.0), tcp0=tcp0, obj0=tcp0 + [0.12, 0.0, -0.1], qpos=q0)
    rollout(w, world, steps=30)
    assert len(calls) == w.diagnostics()["chunk_resets"] and np.array_equal(calls[0], q0)
    resets = w.diagnostics()["resets"]
    assert any("joint_velocity" in r["active_constraints"] for r in resets)
    assert all(r["jacobian_s"] > 0.0 for r in resets)


class ArmPointWorld(PointWorld):
    """The point world with the xArm6 behind the TCP: every step the arm follows the
    commanded TCP by IK at the held (tool-down) orientation, as far as it reaches, and the
    snapshot's joint state is the arm's."""

    def __init__(self, kin, q0, **kw) -> None:
        tcp0, self.R = kin.fk_tcp(q0)
        super().__init__(tcp0=tcp0, qpos=q0, **kw)
        self.kin = kin

    def step(self, t, action) -> None:
        super().step(t, action)
        r = self.kin.ik_pose(self.tcp, self.R, self.qpos, max_iter=100)
        self.qpos = r.q
        self.tcp = self.kin.fk_tcp(r.q)[0]


def _unreachable_chunks(w, kin, world, steps):
    """Roll out like movebench.evaluation.episode and count executed chunks the referee's IK rejects."""
    w.reset(0)
    bad = chunks = 0
    seg: list = []
    q = tcp = last = None
    for t in range(steps):
        snap = world.snapshot(t)
        a = w.act(snap)
        if w.last_reset_tick != last:
            if seg:
                chunks += 1
                bad += not kin.check_reachable(q, tcp + np.cumsum(np.array(seg)[:, :3], axis=0)).ok
            seg, q, tcp, last = [], snap.qpos_rad.copy(), snap.tcp_pos_m.copy(), w.last_reset_tick
        seg.append(a)
        world.step(t, a)
    return bad, chunks


@pytest.mark.parametrize("mode", ["qp", "auto"])
def test_ppc_reachability_rows_keep_the_executed_chunks_reachable(mode):
    """An object running out of the arm's reach (+x at 4 mm/step from 0.6 m from the base):
    without the rows PPC chases it past the reach shell and the referee (Pinocchio IK, as
    ChunkChecker) rejects executed chunks; with them (the default in qp/auto) none."""
    kin = XArm6Kinematics()
    q_rest = np.asarray(REST_QPOS, dtype=float)[:6]
    _, R = kin.fk_tcp(q_rest)
    q0 = kin.ik_pose(np.array([-0.05, 0.0, 0.1]), R, q_rest, max_iter=200).q   # 0.565 m from the base
    runs = {}
    for reach in (False, True):
        w = PPCWrapper(LinePolicy(speed=0.02), oracle(), mode=mode, jacobian_fn=kin.jacobian_pos, delay_steps=0,
                       reachability=reach)
        world = ArmPointWorld(kin, q0, v_obj=(0.004, 0.0, 0.0), obj0=(0.0, 0.0, 0.1))
        runs[reach] = _unreachable_chunks(w, kin, world, 80), w
    (bad_off, n_off), _ = runs[False]
    (bad_on, n_on), w_on = runs[True]
    assert bad_off >= 3 and n_off >= 5                                   # the chase leaves the reach
    assert bad_on == 0 and n_on >= 5
    resets = w_on.diagnostics()["resets"]
    assert any("reachability" in r["active_constraints"] for r in resets)
    assert all(r["reach_s"] > 0.0 for r in resets)
    assert w_on.config()["reachability"] is True and runs[False][1].config()["reachability"] is False


def test_ppc_closed_mode_builds_no_reachability_rows():
    w = PPCWrapper(LinePolicy(), oracle(), mode="closed")
    assert w.reach_fn is None
    explicit = PPCWrapper(LinePolicy(), oracle(), mode="qp", config=PPCConfig(constraints=("vmax",)))
    assert explicit.reach_fn is None                                     # not enabled: not built
    enabled = PPCConfig(constraints=("vmax", "reachability"))
    assert PPCWrapper(LinePolicy(), oracle(), mode="qp", config=enabled).reach_fn is not None
    with pytest.raises(ValueError, match="reachability: config.constraints enables 'reachability'"):
        PPCWrapper(LinePolicy(), oracle(), mode="qp", config=enabled, reachability=False)
    calls = []
    custom = PPCWrapper(LinePolicy(), oracle(), mode="auto",
                        reachability=lambda q: calls.append(q) or (np.zeros((0, 3)), np.zeros(0)))
    rollout(custom, PointWorld(v_obj=(0.002, 0.0, 0.0)), steps=30)
    assert len(calls) == custom.diagnostics()["chunk_resets"]            # a callable is called every reset


def test_ppc_with_a_tracker_feeds_its_variance():
    w = PPCWrapper(LinePolicy(), TrackerVelocity(sigma_p_m=0.001, seed=3), mode="closed", sim_velocity_gate=False)
    rollout(w, PointWorld(v_obj=(0.002, 0.0, 0.0)), steps=80)
    resets = w.diagnostics()["resets"]
    tr = w.diagnostics()["ppc_trace"]
    assert all(r["v_var"] > 0.0 for r in resets)
    # A noisy source gets a Kalman gain below 1, hence lambda above its configured 1.
    assert all(t["kalman_gain"] < 1.0 and t["lam"] > 1.0 for t in tr if not (t["nu"] or t["grasp"]))


def test_ppc_refuses_a_chunk_shorter_than_its_T():
    with pytest.raises(ValueError, match=r"config.T: expected <= policy.chunk_size = 8"):
        PPCWrapper(LinePolicy(chunk_size=8), oracle())
    PPCWrapper(LinePolicy(chunk_size=8), oracle(), config=PPCConfig(T=8, H_eff=8))


def test_pad_rows():
    rows = np.arange(14 * 7, dtype=float).reshape(14, 7)
    p = pad_rows(rows, 16)
    assert p.shape == (16, 7) and np.array_equal(p[:14], rows) and np.array_equal(p[14], rows[-1])
    assert pad_rows(rows, 10) is rows


# ----------------------------------------------------------------- ACT-TE


def test_act_weights_oldest_first():
    w = ensemble_weights(3, 0.01)
    e = np.exp(-0.01)
    np.testing.assert_allclose(w, np.array([1.0, e, e * e]) / (1 + e + e * e), rtol=0, atol=1e-16)
    assert w[0] > w[1] > w[2]
    np.testing.assert_allclose(ensemble_weights(4, 0.0), [0.25] * 4)


def test_act_te_on_a_constant_policy_is_the_policy():
    # Every chunk predicts the same action for every tick: the ensemble must return it.
    w = ACTTemporalEnsembleWrapper(LinePolicy(speed=1e-9), delay_steps=0)
    acts, _ = rollout(w, PointWorld(obj0=(0.0, 0.0, 0.25 + 1e-6)), steps=30)
    assert np.allclose(acts[:, :3], acts[0, :3], atol=1e-15)


# -------------------------------------------------------------------- BID


def test_bid_backward_picks_the_candidate_closest_to_the_prior():
    c = np.zeros((4, 3, 7))
    c[:, :, 0] = np.array([0.0, 1.0, 2.0, 3.0])[:, None]
    prior = np.full((2, 7), 0.0)
    prior[:, 0] = 2.2
    best, info = bid_select(c, prior, decay=0.5, num_mode=2)
    # Backward distances |x - 2.2| = 2.2, 1.2, 0.2, 0.8: keep 4 // 2 = 2 -> {2, 3};
    # forward: one neighbour each, distance 1 -> tie, the backward term decides.
    assert info["kept"] == [2, 3] and best == 2
    np.testing.assert_allclose(info["backward"], [0.2, 0.8])
    np.testing.assert_allclose(info["positive"], [1.0, 1.0])


def test_bid_forward_contrast_picks_the_medoid_without_prior():
    # Samples at 0, 1, 1.2, 5 (one row): mean distance to the 2 nearest others is
    # 1.1, 0.6, 0.7, 3.9 -> sample 1.
    c = np.zeros((4, 1, 7))
    c[:, 0, 0] = [0.0, 1.0, 1.2, 5.0]
    best, info = bid_select(c, None)
    assert best == 1
    np.testing.assert_allclose(info["positive"], [1.1, 0.6, 0.7, 3.9])


def test_bid_negative_samples_push_away_from_the_weak_policy():
    c = np.zeros((4, 1, 7))
    c[:, 0, 0] = [0.0, 1.0, 2.0, 3.0]
    weak = np.zeros((4, 1, 7))
    weak[:, 0, 0] = [1.0, 1.0, 1.0, 1.0]
    # positive (2 nearest others): 1.5, 1, 1, 1.5; negative (2 nearest weak): 1, 0, 1, 2
    best, info = bid_select(c, None, weak)
    np.testing.assert_allclose(info["negative"], [1.0, 0.0, 1.0, 2.0])
    assert best == 3  # 1.5 - 2.0 is the smallest score


def test_chunk_distance_is_mean_over_rows_of_l2():
    a = np.zeros((1, 2, 7))
    b = np.zeros((1, 2, 7))
    b[0, 0, :2] = [3.0, 4.0]
    assert chunk_distances(a, b)[0, 0] == pytest.approx(2.5)


def test_bid_wrapper_is_seeded_and_needs_a_stochastic_policy():
    def run(seed):
        w = BidirectionalDecodingWrapper(NoisyLinePolicy(noise_m=0.01))
        acts, _ = rollout(w, PointWorld(v_obj=(0.001, 0.0, 0.0)), steps=50, seed=seed)
        return acts, w.diagnostics()

    a0, d0 = run(0)
    a1, _ = run(0)
    a2, _ = run(1)
    assert np.array_equal(a0, a1) and not np.array_equal(a0, a2)
    assert all(0 <= r["chosen"] < 4 for r in d0["resets"])
    assert d0["resets"][0]["overlap_rows"] == 0 and d0["resets"][1]["overlap_rows"] == 4
    with pytest.raises(ValueError, match="sample_chunks"):
        BidirectionalDecodingWrapper(LinePolicy())


def test_bid_noise_scale_is_the_temperature_of_its_own_draws_only():
    from movebench.policies.bc import BCChunkPolicy

    policy = BCChunkPolicy.load("checkpoints/flow_movebench")  # shipped at temperature 0
    assert policy.noise_scale == 0.0
    snap = dataclasses.replace(PointWorld().snapshot(0), instruction="Pick up the jar.")

    def draws(**kw):
        w = BidirectionalDecodingWrapper(policy, **kw)
        w.reset(3)
        return w._query(snap)

    same = draws()
    assert all(np.array_equal(same[0], c) for c in same[1:])  # nothing for BID to choose between
    warm = draws(noise_scale=0.5)
    assert not np.array_equal(warm[0], warm[1])
    np.testing.assert_array_equal(warm, draws(noise_scale=0.5))  # seeded
    assert policy.noise_scale == 0.0  # the policy's own temperature is restored
    assert BidirectionalDecodingWrapper(policy, noise_scale=0.5).config()["noise_scale"] == 0.5
    with pytest.raises(ValueError, match="noise_scale: NoisyLinePolicy has no sampling temperature"):
        BidirectionalDecodingWrapper(NoisyLinePolicy(noise_m=0.01), noise_scale=0.5)
    with pytest.raises(ValueError, match="noise_scale: expected a finite temperature"):
        BidirectionalDecodingWrapper(policy, noise_scale=-1.0)


def test_bid_is_more_coherent_than_open_loop_on_a_noisy_policy():
    # The executed translation jumps at chunk seams; BID's backward coherence keeps the
    # seam jumps smaller than open loop on the same stochastic planner (same seeds).
    def seam_jump(w, seed):
        acts, _ = rollout(w, PointWorld(obj0=(0.4, 0.3, 0.1)), steps=60, seed=seed)
        ticks = [r["ready_tick"] for r in w.diagnostics()["resets"]][1:]
        return np.mean([np.linalg.norm(acts[t, :3] - acts[t - 1, :3]) for t in ticks])

    ol = np.mean([seam_jump(OpenLoopWrapper(NoisyLinePolicy(noise_m=0.05)), s) for s in range(5)])
    bid = np.mean([seam_jump(BidirectionalDecodingWrapper(NoisyLinePolicy(noise_m=0.05)), s) for s in range(5)])
    assert bid < 0.8 * ol
