"""Registration of the async_blend and feed_forward wrappers: names, options, build_wrapper."""
from __future__ import annotations

import pytest

from movebench.evaluation.spec import EvalSpec, SpecError
from movebench.evaluation.worker import build_wrapper, wrapper_options
from movebench.policies.scripted import ScriptedChunkPolicy
from movebench.reporting.report import WRAPPER_ORDER
from movebench.wrappers import WRAPPER_NAMES, AsyncBlendWrapper, FeedForwardWrapper, parse_wrapper_options


def test_names_in_protocol_order():
    assert WRAPPER_NAMES == ("open_loop", "act_te", "bid", "fast_reinfer", "async_blend", "rtc", "feed_forward",
                             "ppc_closed", "ppc_qp", "ppc_auto", "rtc_ppc")
    assert WRAPPER_ORDER == WRAPPER_NAMES  # the report's row order


def test_parse_wrapper_options():
    assert parse_wrapper_options("async_blend", "") == {}
    assert parse_wrapper_options("async_blend", "aggregate_fn_name=average, chunk_size_threshold=0.25,"
                                 "actions_per_chunk=none,gripper_aggregate=latest_only") == {
        "aggregate_fn_name": "average", "chunk_size_threshold": 0.25, "actions_per_chunk": None,
        "gripper_aggregate": "latest_only"}
    assert parse_wrapper_options("feed_forward", "catch_up=false,horizon=8,gates=TRUE") == {
        "catch_up": False, "horizon": 8, "gates": True}


@pytest.mark.parametrize("name, text, msg", [
    ("async_blend", "threshold=0.3", "'threshold' is not an option"),
    ("async_blend", "chunk_size_threshold=half", "chunk_size_threshold: expected a float"),
    ("async_blend", "chunk_size_threshold", "expected key=value"),
    ("async_blend", "aggregate_fn_name=average,aggregate_fn_name=average", "given twice"),
    ("feed_forward", "catch_up=yes", "catch_up: expected a bool"),
    ("feed_forward", "horizon=none", "horizon: expected a int"),
    ("open_loop", "horizon=5", "takes none"),
    ("rtc_ppc", "horizon=8", "'horizon' is not an option"),  # PPC's window is the horizon
])
def test_bad_options_name_the_wrapper_and_option(name, text, msg):
    with pytest.raises(ValueError, match=msg):
        parse_wrapper_options(name, text)


def test_build_wrapper_defaults_without_option_fields():
    spec = EvalSpec(delay_steps=3, timing="drop", velocity="oracle:sigma_v=0.1", ppc="grasp_radius_m=0.01")
    pol = ScriptedChunkPolicy()
    a = build_wrapper("async_blend", pol, spec, None)
    assert isinstance(a, AsyncBlendWrapper)
    assert (a.delay_steps, a.latency.timing, a.chunk_size_threshold, a.aggregate_fn_name) == (3, "drop", 0.5,
                                                                                           "weighted_average")
    f = build_wrapper("feed_forward", pol, spec, None)
    assert isinstance(f, FeedForwardWrapper)
    cfg = f.config()
    # the PPC wrappers' velocity source and PPCConfig
    assert cfg["velocity"]["sigma_v"] == 0.1 and cfg["grasp_radius_m"] == 0.01 and cfg["delay_steps"] == 3
    assert wrapper_options("async_blend", spec) == {}


def test_build_wrapper_reads_the_option_fields():
    spec = EvalSpec(async_blend="aggregate_fn_name=conservative,chunk_size_threshold=0.25",
                      feed_forward="catch_up=false,latency_lead=false")
    pol = ScriptedChunkPolicy()
    a = build_wrapper("async_blend", pol, spec, None)
    assert (a.aggregate_fn_name, a.chunk_size_threshold) == ("conservative", 0.25)
    assert a.config()["aggregate_fn_name"] == "conservative"  # in the results header
    f = build_wrapper("feed_forward", pol, spec, None)
    assert (f.catch_up, f.latency_lead) == (False, False)
    # an unknown option is refused when the spec is made, naming the field (--async)
    with pytest.raises(SpecError, match="async_blend options: 'x' is not an option") as e:
        EvalSpec(async_blend="x=1")
    assert e.value.field == "async_blend"
    # a well-formed value the constructor refuses names the field when the wrapper is built
    with pytest.raises(SpecError, match="chunk_size_threshold: expected a fraction") as e:
        build_wrapper("async_blend", pol, EvalSpec(async_blend="chunk_size_threshold=2"), None)
    assert e.value.field == "async_blend"
