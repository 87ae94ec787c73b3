"""RTC + PPC (movebench.wrappers.rtc_ppc) on a real flow policy in the kinematic point world."""
from __future__ import annotations

import numpy as np
import pytest
from point_world import LinePolicy, oracle
from test_rtc import _rollout

from movebench.wrappers import make_wrapper
from movebench.wrappers.ppc_adapter import PPCWrapper
from movebench.wrappers.rtc import RTCWrapper
from movebench.wrappers.rtc_ppc import RTCPPCWrapper


def _build(policy, **kw):
    kw.setdefault("reachability", False)  # the point world has no arm: its joint state is zeros
    return RTCPPCWrapper(policy, oracle(), **kw)


class _Recorder(RTCPPCWrapper):
    """RTC + PPC that keeps, at every query, the executing plan and, at every delivery, the raw chunk."""

    def _query(self, obs):
        chunk = super()._query(obs)
        raw = None if self._raw is None else (self._raw[0], self._raw[1].copy())
        self.queried = getattr(self, "queried", []) + [(obs.tick, self._plan_start, self._plan.copy(), chunk.copy(),
                                                        raw)]
        return chunk


@pytest.mark.sim
@pytest.mark.parametrize("delay", [2, 3])
def test_frozen_prefix_equals_the_executed_corrected_rows_exactly(flow_policy, delay):
    w = _Recorder(flow_policy, oracle(), delay_steps=delay, timing="drop", reachability=False)
    actions = _rollout(w, ticks=60)
    resets = w.diagnostics()["resets"]
    assert resets[0]["frozen_rows"] == 0 and all(r["frozen_rows"] == delay for r in resets[1:])
    moved = 0.0
    for tick, plan_start, plan, chunk, (raw_row0, raw) in w.queried[1:]:
        rows = plan[tick - plan_start:tick - plan_start + delay]
        assert rows.shape[0] == delay
        np.testing.assert_array_equal(chunk[:delay], rows)  # bit for bit: PPC's corrected rows
        np.testing.assert_array_equal(actions[tick:tick + delay], rows)  # what ran during the delay
        moved = max(moved, float(np.abs(rows - raw[tick - raw_row0:tick - raw_row0 + delay]).max()))
    # the target moves at 2 mm/step: PPC changed the executed rows, so they are not RTC's own rows
    assert moved > 1e-4, moved


@pytest.mark.sim
def test_raw_guide_on_a_static_target_is_rtc_action_for_action(flow_policy):
    # v = 0: PPC's closed form returns its input bit for bit over a 10-row window, RTC's
    # horizon; guiding toward the raw chunk is then RTC itself (closed: auto would also
    # keep this policy's last rows inside the workspace box, which RTC does not know)
    ours = _rollout(_build(flow_policy, guide="raw", timing="drop", mode="closed"), v_obj=(0.0, 0.0, 0.0))
    rtc = _rollout(RTCWrapper(flow_policy, timing="drop"), v_obj=(0.0, 0.0, 0.0))
    np.testing.assert_array_equal(ours, rtc)


@pytest.mark.sim
def test_under_shift_timing_nothing_is_frozen_and_it_is_ppc_auto(flow_policy):
    w = _build(flow_policy, timing="shift")
    ours = _rollout(w)
    assert all(r["frozen_rows"] == 0 and r["guided_rows"] == 0 for r in w.diagnostics()["resets"])
    ppc = _rollout(PPCWrapper(flow_policy, oracle(), mode="auto", timing="shift", reachability=False))
    np.testing.assert_array_equal(ours, ppc)


@pytest.mark.sim
def test_guidance_changes_the_chunks_and_episodes_reproduce(flow_policy):
    a = _rollout(_build(flow_policy, timing="drop"), seed=4)
    np.testing.assert_array_equal(a, _rollout(_build(flow_policy, timing="drop"), seed=4))
    off = _rollout(_build(flow_policy, timing="drop", max_guidance_weight=0.0), seed=4)
    assert not np.array_equal(a, off)
    ppc = _rollout(PPCWrapper(flow_policy, oracle(), mode="auto", timing="drop", reachability=False), seed=4)
    np.testing.assert_array_equal(off, ppc)  # beta = 0: plain sampling, the frozen rows are the dropped ones


@pytest.mark.sim
def test_config_registry_and_bad_settings(flow_policy):
    w = make_wrapper("rtc_ppc", flow_policy, velocity=oracle(), timing="drop", reachability=False,
                     schedule="linear", guide="raw")
    cfg = w.config()
    assert w.name == "rtc_ppc" and cfg["mode"] == "auto" and cfg["guide"] == "raw"
    assert cfg["prefix_attention_horizon"] == 6 and cfg["schedule"] == "linear" and cfg["max_guidance_weight"] == 5.0
    with pytest.raises(ValueError, match="velocity source is required"):
        make_wrapper("rtc_ppc", flow_policy)
    with pytest.raises(ValueError, match="guide: expected one of"):
        _build(flow_policy, guide="previous")
    with pytest.raises(ValueError, match="max_guidance_weight"):
        _build(flow_policy, max_guidance_weight=float("nan"))
    with pytest.raises(ValueError, match="prefix_attention_horizon"):
        _build(flow_policy, prefix_attention_horizon=17)


def test_a_policy_without_a_flow_head_is_refused():
    with pytest.raises(ValueError, match=r"policy: rtc_ppc needs a flow-matching chunk policy .* LinePolicy has none"):
        RTCPPCWrapper(LinePolicy(), oracle())
