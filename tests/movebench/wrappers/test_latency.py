"""The inference-latency model and the timelines it gives each wrapper (movebench.wrappers.latency).

The policy here stamps each row with where it came from: row ``i`` of the chunk
computed at tick ``s`` is ``(s, i, 0, 0, 0, 0, gripper)``, so the executed action
says which chunk and row ran at every tick, and the expected timelines are written
out by hand.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from movebench.policies import Snapshot
from movebench.wrappers import ACTTemporalEnsembleWrapper, FastReinferWrapper, OpenLoopWrapper
from movebench.wrappers.act_te import ensemble_weights
from movebench.wrappers.latency import LatencyBusyError, LatencyModel, hold_action

HOLD = None  # expected entry for a tick where the robot holds


class StampPolicy:
    """Deterministic chunk policy: row i of the chunk issued at tick s is (s, i, 0, 0, 0, 0, g)."""

    def __init__(self, chunk_size: int = 16, gripper: float = -1.0) -> None:
        self.chunk_size = chunk_size
        self.gripper = gripper
        self.calls: list[int] = []

    def reset(self, seed=None) -> None:
        self.calls = []

    def predict_chunk(self, obs: Snapshot) -> np.ndarray:
        self.calls.append(obs.tick)
        c = np.zeros((self.chunk_size, 7))
        c[:, 0] = obs.tick
        c[:, 1] = np.arange(self.chunk_size)
        c[:, 6] = self.gripper
        return c


def snapshot(tick: int) -> Snapshot:
    return Snapshot(tick=tick, tcp_pos_m=[0.0, 0.0, 0.2], tcp_axis_angle_rad=[0.0, 0.0, 0.0], gripper_width_m=0.08,
                    qpos_rad=np.zeros(6), obj_pos_m=[0.1, 0.0, 0.02], obj_quat_wxyz=[1, 0, 0, 0],
                    obj_vel_reported_mps=[0.0, 0.0, 0.0])


def run(wrapper, steps: int, seed: int = 0) -> np.ndarray:
    wrapper.reset(seed)
    return np.array([wrapper.act(snapshot(t)) for t in range(steps)])


def stamps(actions: np.ndarray) -> list:
    """(issue tick, row) per tick, None where the action is the hold action."""
    out = []
    for a in actions:
        if np.array_equal(a, hold_action(a[6])) and a[6] == 1.0:
            out.append(HOLD)
        else:
            out.append((int(a[0]), int(a[1])))
    return out


# --------------------------------------------------------------- the model


def test_model_delivers_after_delay_and_counts_calls():
    m = LatencyModel(delay_steps=2, timing="drop")
    p = m.issue(5, np.zeros((4, 7)))
    assert (p.issue_tick, p.ready_tick, p.row0_tick, p.stale_rows, m.calls) == (5, 7, 5, 2, 1)
    assert m.busy and m.poll(5) is None and m.poll(6) is None
    got = m.poll(7)
    assert got is p and not m.busy and m.poll(8) is None
    m.issue(8, np.zeros((4, 7)))
    assert m.calls == 2
    m.reset()
    assert m.calls == 0 and not m.busy


def test_shift_timing_starts_the_chunk_on_arrival():
    m = LatencyModel(delay_steps=2)  # default timing "shift"
    p = m.issue(5, np.zeros((4, 7)))
    assert (p.issue_tick, p.ready_tick, p.row0_tick, p.stale_rows) == (5, 7, 7, 0)
    with pytest.raises(ValueError, match="timing"):
        LatencyModel(2, timing="late")


def test_one_call_in_flight():
    m = LatencyModel(delay_steps=3)
    m.issue(0, np.zeros((2, 7)))
    with pytest.raises(LatencyBusyError, match="still in flight"):
        m.issue(1, np.zeros((2, 7)))


def test_zero_delay_is_available_at_once():
    m = LatencyModel(delay_steps=0)
    p = m.issue(4, np.zeros((2, 7)))
    assert m.poll(4) is p


@pytest.mark.parametrize("bad", [-1, 1.5, True, "2"])
def test_bad_delay_rejected(bad):
    with pytest.raises(ValueError, match="delay_steps"):
        LatencyModel(bad)


def test_hold_action_keeps_gripper():
    np.testing.assert_array_equal(hold_action(-0.5), [0, 0, 0, 0, 0, 0, -0.5])


# ----------------------------------------------------------- the timelines


def test_open_loop_timeline_free_inference():
    acts = run(OpenLoopWrapper(StampPolicy(), horizon=10, delay_steps=0), 25)
    expected = [(10 * (t // 10), t % 10) for t in range(25)]
    assert stamps(acts) == expected


def test_open_loop_timeline_two_step_delay_shift():
    # Chunk A (issued 0) arrives at 2 and runs rows 0..9 at ticks 2..11; B is issued at
    # 10 (d ticks before A's plan ends), arrives at 12 and starts at its row 0.
    pol = StampPolicy()
    acts = run(OpenLoopWrapper(pol, horizon=10, delay_steps=2), 25)
    expected = [HOLD, HOLD] + [(0, t - 2) for t in range(2, 12)] + [(10, t - 12) for t in range(12, 22)] + \
        [(20, t - 22) for t in range(22, 25)]
    assert stamps(acts) == expected
    assert pol.calls == [0, 10, 20]


def test_open_loop_timeline_two_step_delay_drop():
    # Chunk A (issued 0) arrives at 2: rows 0-1 are stale, rows 2..11 run at ticks 2..11;
    # B is issued at 10 (d ticks before A's plan ends) and arrives at 12, and so on.
    pol = StampPolicy()
    acts = run(OpenLoopWrapper(pol, horizon=10, delay_steps=2, timing="drop"), 25)
    expected = [HOLD, HOLD] + [(0, t) for t in range(2, 12)] + [(10, t - 10) for t in range(12, 22)] + \
        [(20, t - 20) for t in range(22, 25)]
    assert stamps(acts) == expected
    assert pol.calls == [0, 10, 20]


def test_fast_reinfer_timeline_two_step_delay_shift():
    pol = StampPolicy()
    acts = run(FastReinferWrapper(pol, delay_steps=2), 10)
    assert stamps(acts) == [HOLD, HOLD, (0, 0), (0, 1), (2, 0), (2, 1), (4, 0), (4, 1), (6, 0), (6, 1)]
    assert pol.calls == [0, 2, 4, 6, 8]


def test_fast_reinfer_timeline_two_step_delay_drop():
    # Every call is in flight while the previous chunk's two live rows execute.
    pol = StampPolicy()
    w = FastReinferWrapper(pol, delay_steps=2, timing="drop")
    acts = run(w, 10)
    assert stamps(acts) == [HOLD, HOLD, (0, 2), (0, 3), (2, 2), (2, 3), (4, 2), (4, 3), (6, 2), (6, 3)]
    assert pol.calls == [0, 2, 4, 6, 8]


def test_plan_shorter_than_delay_holds_with_previous_gripper():
    # A 3-row chunk with d = 2 has one live row: the robot holds every other tick,
    # keeping the gripper command of the last executed row (-1, closed).
    acts = run(OpenLoopWrapper(StampPolicy(chunk_size=3, gripper=-1.0), delay_steps=2, timing="drop"), 8)
    np.testing.assert_array_equal(acts[0], hold_action(1.0))    # before any action: initial (open)
    np.testing.assert_array_equal(acts[3], hold_action(-1.0))   # after a row with gripper -1
    assert [(int(a[0]), int(a[1])) if a[1] else None for a in acts] == \
        [None, None, (2 - 2, 2), None, (2, 2), None, (4, 2), None]


@pytest.mark.parametrize("d, expected_calls", [(0, 200), (1, 200), (2, 100), (3, 67)])
def test_act_te_cadence_is_limited_by_latency(d, expected_calls):
    w = ACTTemporalEnsembleWrapper(StampPolicy(), delay_steps=d)
    run(w, 200)
    assert w.policy_calls == expected_calls == math.ceil(200 / max(1, d))


def test_act_te_timeline_two_step_delay():
    # Calls at 0, 2, 4 ... arrive at 2, 4, 6 ...; tick t averages every buffered chunk's
    # row for t, the oldest with weight exp(0) (ACT: w_i = exp(-m i), i = 0 oldest).
    acts = run(ACTTemporalEnsembleWrapper(StampPolicy(), delay_steps=2, timing="drop"), 6)
    assert stamps(acts[:2]) == [HOLD, HOLD]
    np.testing.assert_array_equal(acts[2, :2], [0, 2])
    np.testing.assert_array_equal(acts[3, :2], [0, 3])
    w = ensemble_weights(2, 0.01)
    np.testing.assert_allclose(w, [0.5024999791668749, 0.4975000208331251], rtol=0, atol=1e-15)
    # tick 4: rows (0, 4) and (2, 2); tick 5: rows (0, 5) and (2, 3).
    np.testing.assert_allclose(acts[4, :2], w @ np.array([[0, 4], [2, 2]]), rtol=0, atol=1e-15)
    np.testing.assert_allclose(acts[5, :2], w @ np.array([[0, 5], [2, 3]]), rtol=0, atol=1e-15)
    assert acts[4, 0] == pytest.approx(0.99500004, abs=1e-8)


@pytest.mark.parametrize("d, calls", [(0, 20), (2, 20), (5, 20)])
def test_open_loop_makes_one_call_per_horizon(d, calls):
    w = OpenLoopWrapper(StampPolicy(), delay_steps=d)
    acts = run(w, 200)
    assert acts.shape == (200, 7) and w.policy_calls == calls
    assert w.diagnostics()["hold_steps"] == d


def test_deterministic_timeline():
    a = run(OpenLoopWrapper(StampPolicy(), delay_steps=2), 60)
    b = run(OpenLoopWrapper(StampPolicy(), delay_steps=2), 60)
    np.testing.assert_array_equal(a, b)
