"""Real-Time Chunking (movebench.wrappers.rtc) on a real flow policy in the kinematic point world."""
from __future__ import annotations

import math

import numpy as np
import pytest
from point_world import LinePolicy

from movebench.policies.base import Snapshot
from movebench.policies.bc import BCChunkPolicy
from movebench.wrappers.open_loop import OpenLoopWrapper
from movebench.wrappers.rtc import RTCWrapper, guidance_weight, guided_sample, prefix_weights

INSTRUCTION = "Pick up the tomato soup can."


# ------------------------------------------------------------ the references' formulas

def test_prefix_weights_match_the_reference_schedule():
    # get_prefix_weights' docstring (kinetix src/model.py): start=2, end=6, total=10
    lin = prefix_weights(2, 6, 10, "linear")
    np.testing.assert_allclose(lin, [1, 1, 4 / 5, 3 / 5, 2 / 5, 1 / 5, 0, 0, 0, 0], atol=1e-15)
    w = lin
    np.testing.assert_allclose(prefix_weights(2, 6, 10, "exp"), w * np.expm1(w) / (math.e - 1), atol=1e-15)
    np.testing.assert_array_equal(prefix_weights(2, 6, 10, "zeros"), [1, 1, 0, 0, 0, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(prefix_weights(2, 6, 10, "ones"), [1, 1, 1, 1, 1, 1, 0, 0, 0, 0])
    # end takes precedence over start; start 0 leaves every row free to change
    np.testing.assert_array_equal(prefix_weights(5, 3, 8, "linear"), [1, 1, 1, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(prefix_weights(0, 6, 16, "linear")[:7], [6 / 7, 5 / 7, 4 / 7, 3 / 7, 2 / 7, 1 / 7, 0])
    assert not prefix_weights(2, 0, 16).any()
    with pytest.raises(ValueError, match="schedule"):
        prefix_weights(2, 6, 10, "cosine")
    with pytest.raises(ValueError, match="start"):
        prefix_weights(-1, 6, 10)


def test_guidance_weight_is_the_papers_clipped_weight():
    assert guidance_weight(0.0, 5.0) == 5.0  # (1 - t) / t is infinite at t = 0: the clip
    assert guidance_weight(0.5, 5.0) == pytest.approx(2.0)  # (0.5 / 0.5) * 0.5 / 0.25
    t = 0.9
    raw = (1 - t) / t * (t * t + (1 - t) ** 2) / (1 - t) ** 2  # 9.11
    assert guidance_weight(t, 5.0) == 5.0 and guidance_weight(t, 20.0) == pytest.approx(raw)
    assert guidance_weight(0.3, 0.0) == 0.0
    with pytest.raises(ValueError, match="t: expected"):
        guidance_weight(1.0, 5.0)


# ------------------------------------------------------------- on a trained policy



@pytest.fixture(scope="module")
def policy(flow_policy):
    """The small flow policy of ``conftest.flow_policy`` (three real Static demonstrations)."""
    return flow_policy


def _rollout(wrapper, ticks: int = 46, seed: int = 3, v_obj=(0.002, 0.0, 0.0)):
    """Point world: the TCP integrates the commanded translation, the object moves at ``v_obj`` m/step."""
    tcp, obj = np.array([0.0, 0.0, 0.25]), np.array([0.15, -0.05, 0.03])
    wrapper.reset(seed)
    actions = []
    for t in range(ticks):
        snap = Snapshot(t, tcp, [np.pi, 0.0, 0.0], 0.08, np.zeros(6), obj, [1, 0, 0, 0],
                        np.asarray(v_obj) / 0.05, instruction=INSTRUCTION)
        a = wrapper.act(snap)
        actions.append(a)
        tcp, obj = tcp + a[:3], obj + np.asarray(v_obj)
    return np.array(actions)


class _Recorder(RTCWrapper):
    """RTC that keeps every delivered chunk with its row-0 tick (to check the frozen rows)."""

    def _plan_rows(self, chunk, stale, pending, obs):
        self.delivered = getattr(self, "delivered", []) + [(pending.row0_tick, pending.ready_tick, chunk.copy())]
        return super()._plan_rows(chunk, stale, pending, obs)


@pytest.mark.sim
@pytest.mark.parametrize("delay", [2, 3])
def test_frozen_prefix_equals_the_previous_chunks_rows_exactly(policy, delay):
    w = _Recorder(policy, delay_steps=delay, timing="drop")
    actions = _rollout(w)
    chunks = w.delivered
    assert len(chunks) >= 4
    resets = w.diagnostics()["resets"]
    assert resets[0]["frozen_rows"] == 0 and all(r["frozen_rows"] == delay for r in resets[1:])
    for (r0_prev, _, prev), (r0, ready, new) in zip(chunks, chunks[1:]):
        assert ready - r0 == delay
        rows = prev[r0 - r0_prev:r0 - r0_prev + delay]
        np.testing.assert_array_equal(new[:delay], rows)  # bit for bit
        # and those are the actions the robot executed during the delay
        np.testing.assert_array_equal(actions[r0:ready], rows)
        # after the delay the robot runs the new chunk's own rows
        np.testing.assert_array_equal(actions[ready], new[delay])


@pytest.mark.sim
def test_guidance_weight_zero_is_plain_sampling(policy):
    snap = Snapshot(0, [0.0, 0.0, 0.25], [np.pi, 0, 0], 0.08, np.zeros(6), [0.15, -0.05, 0.03], [1, 0, 0, 0],
                    np.zeros(3), instruction=INSTRUCTION)
    noise = policy.noise(1, np.random.default_rng(5))
    plain = policy.from_model_space(policy.integrate(noise, policy.flow_context(snap)))[0]
    target = np.full((16, 7), 0.01)
    inpainted = guided_sample(policy, snap, target, prefix_weights(2, 6, 16), 0.0, noise=noise)
    np.testing.assert_array_equal(inpainted, plain)
    # with beta = 0 a whole RTC episode is open-loop execution under drop timing, action
    # for action: same noise draws, and the frozen rows are the ones drop discards
    rtc = _rollout(RTCWrapper(policy, max_guidance_weight=0.0, timing="drop"))
    bare = _rollout(OpenLoopWrapper(policy, timing="drop"))
    np.testing.assert_array_equal(rtc, bare)
    assert not np.array_equal(_rollout(RTCWrapper(policy, timing="drop")), bare)  # beta = 5 changes it


@pytest.mark.sim
def test_guidance_pulls_the_inpainted_rows_toward_the_previous_chunk(policy):
    snap = Snapshot(0, [0.0, 0.0, 0.25], [np.pi, 0, 0], 0.08, np.zeros(6), [0.15, -0.05, 0.03], [1, 0, 0, 0],
                    np.zeros(3), instruction=INSTRUCTION)
    w = prefix_weights(2, 6, 16, "exp")
    target = np.zeros((16, 7))
    target[:, :3] = [0.008, -0.006, -0.004]  # a previous plan unlike this policy's own chunk
    target[:, 6] = -1.0
    errs = []
    for beta in (0.0, 1.0, 5.0):
        out = guided_sample(policy, snap, target, w, beta, noise=policy.noise(1, np.random.default_rng(2)))
        errs.append(float(np.sum(w[:, None] * (out[:, :3] - target[:, :3]) ** 2)))
        np.testing.assert_array_equal(out[w == 0], guided_sample(policy, snap, target, w, beta, noise=policy.noise(
            1, np.random.default_rng(2)))[w == 0])  # deterministic given the noise
    assert errs[2] < errs[1] < errs[0], errs
    assert errs[2] < 0.25 * errs[0], errs


@pytest.mark.sim
def test_shift_timing_freezes_nothing_and_guides_from_row_zero(policy):
    w = _Recorder(policy, delay_steps=2, timing="shift")
    actions = _rollout(w)
    resets = w.diagnostics()["resets"]
    assert all(r["frozen_rows"] == 0 and r["stale_rows"] == 0 for r in resets)
    assert all(r["guided_rows"] == 6 for r in resets[1:])  # T - horizon = 16 - 10
    for r0, ready, chunk in w.delivered:
        assert r0 == ready
        np.testing.assert_array_equal(actions[ready], chunk[0])


@pytest.mark.sim
def test_an_rtc_episode_reproduces_under_its_seed(policy):
    a = _rollout(RTCWrapper(policy, timing="drop"), seed=8)
    np.testing.assert_array_equal(a, _rollout(RTCWrapper(policy, timing="drop"), seed=8))
    assert not np.array_equal(a, _rollout(RTCWrapper(policy, timing="drop"), seed=9))
    cfg = RTCWrapper(policy, horizon=8, schedule="linear", max_guidance_weight=10.0, timing="drop").config()
    assert cfg["name"] == "rtc" and cfg["horizon"] == 8 and cfg["prefix_attention_horizon"] == 8
    assert cfg["schedule"] == "linear" and cfg["max_guidance_weight"] == 10.0 and cfg["timing"] == "drop"


@pytest.mark.sim
def test_bad_settings_are_refused_with_the_argument_named(policy):
    with pytest.raises(ValueError, match="schedule"):
        RTCWrapper(policy, schedule="cosine")
    with pytest.raises(ValueError, match="max_guidance_weight"):
        RTCWrapper(policy, max_guidance_weight=-1.0)
    with pytest.raises(ValueError, match="prefix_attention_horizon"):
        RTCWrapper(policy, prefix_attention_horizon=17)
    with pytest.raises(ValueError, match="horizon"):
        RTCWrapper(policy, horizon=0)


def test_a_policy_without_a_flow_head_is_refused():
    for policy in (BCChunkPolicy.load("checkpoints/bc_movebench"), LinePolicy()):
        with pytest.raises(ValueError, match=r"policy: RTC needs a flow-matching chunk policy .* "
                                              + type(policy).__name__ + " has none"):
            RTCWrapper(policy)
