"""The studies of ``movebench ablate STUDY`` (movebench.evaluation.studies): well-formed, buildable, paired."""
from __future__ import annotations

import pytest

from movebench.evaluation.ablation import Variant, constraint_variants, variant_spec
from movebench.evaluation.spec import EvalSpec, SpecError, parse_ppc_overrides
from movebench.evaluation.studies import NOISE_SIGMA_THETA_DEG, NOISE_SIGMA_V, STUDIES, get_study
from movebench.wrappers import WRAPPER_NAMES


@pytest.mark.parametrize("name", list(STUDIES))
def test_a_study_is_well_formed(name):
    study = STUDIES[name]
    variants = study.variants()
    names = [v.name for v in variants]
    assert len(set(names)) == len(names) and study.reference in names
    assert set(study.anchors) <= set(names)
    for v in variants:
        assert v.wrapper in WRAPPER_NAMES, (name, v)
        against = study.compare_to(v)
        assert (against is None) == (v.name == study.reference)
        assert against is None or against in names
        parse_ppc_overrides(v.ppc_overrides())                      # a valid --ppc text
        if study.axes and v.coords:
            assert len(v.coords) == len(study.axes), v
    if study.axes:
        assert any(v.coords for v in variants)


@pytest.mark.sim
@pytest.mark.parametrize("name", list(STUDIES))
def test_every_variant_of_every_study_makes_a_valid_spec(name):
    study = STUDIES[name]
    base = EvalSpec(policy="scripted", wrappers=("open_loop",), envs=study.envs[:1], trials=1)
    for v in study.variants():
        spec = variant_spec(base, v, 3)
        assert spec.wrappers == (v.wrapper,) and spec.trials == 3
        assert spec.delay_steps == (v.delay_steps if v.delay_steps is not None else base.delay_steps)
        assert spec.timing == (v.timing or base.timing)
        assert spec.v_max_mps == (v.v_max_mps or base.v_max_mps)
        if v.v_max_mps in (None, base.v_max_mps):
            assert spec.velocity == (v.velocity or base.velocity)


def test_constraint_variants_keep_their_ppc_text():
    # Results folders of the constraint study resume on this text: it must not change.
    by = {v.name: v for v in constraint_variants(("vmax", "workspace", "reachability"))}
    assert by["all"].ppc_overrides() == "constraints=('vmax','workspace','reachability')"
    assert by["none"].ppc_overrides() == "constraints=()"
    assert by["only_vmax"].ppc_overrides() == "constraints=('vmax',)"
    assert by["closed"].ppc_overrides() == ""
    assert STUDIES["constraints"].anchors == ("all", "none")


@pytest.mark.sim
def test_variant_spec_applies_latency_and_velocity_and_refuses_a_clashing_ppc():
    base = EvalSpec(policy="scripted", wrappers=("open_loop",), envs=("MoveBench-Static-v1",), trials=1,
                    ppc="lam=2")
    v = Variant("x", "ppc_auto", ppc="grasp_radius_m=0.01", delay_steps=4, timing="drop",
                velocity="oracle:sigma_v=0.3,sigma_theta_deg=20")
    spec = variant_spec(base, v, 5)
    assert (spec.delay_steps, spec.timing, spec.velocity) == (4, "drop", "oracle:sigma_v=0.3,sigma_theta_deg=20")
    assert parse_ppc_overrides(spec.ppc) == {"lam": 2.0, "grasp_radius_m": 0.01}
    with pytest.raises(SpecError, match="grasp_radius_m: set by each ablation variant"):
        variant_spec(base.__class__(**{**base.__dict__, "ppc": "grasp_radius_m=0.02"}), v, 5)


def test_noise_study_is_the_issue_grid_paired_against_bare():
    study = get_study("noise")
    grid = {v.coords for v in study.variants() if v.series == "ppc_auto"}
    assert grid == {(sv, st) for sv in NOISE_SIGMA_V for st in NOISE_SIGMA_THETA_DEG}
    assert {study.compare_to(v) for v in study.variants()} == {None, "bare"}
    # every noisy point goes through the default filter; the raw rows switch it off
    from movebench.evaluation.spec import make_velocity
    from movebench.wrappers.velocity import OracleVelocity
    from movebench.wrappers.velocity_filter import FilteredVelocity
    for v in study.variants():
        if v.series == "ppc_auto":
            assert isinstance(make_velocity(v.velocity), FilteredVelocity if any(v.coords) else OracleVelocity)
        elif v.name.startswith("ppc_auto_raw"):
            assert type(make_velocity(v.velocity)) is OracleVelocity and v.coords in grid


def test_latency_study_pairs_each_method_with_bare_at_its_delay_and_timing():
    study = get_study("latency")
    by = {v.name: v for v in study.variants()}
    assert study.compare_to(by["ppc_auto_drop_d4"]) == "open_loop_drop_d4"
    assert study.compare_to(by["fast_reinfer_shift_d0"]) == "open_loop_shift_d0"
    assert by["ppc_auto_drop_d4"].delay_steps == 4 and by["ppc_auto_drop_d4"].timing == "drop"


def test_flow_latency_study_pairs_with_bare_at_its_delay_and_leaves_the_timing_to_the_user():
    study = get_study("latency_flow")
    by = {v.name: v for v in study.variants()}
    assert len(by) == 4 * 5 and study.reference == "open_loop_d2"
    assert study.compare_to(by["rtc_ppc_d6"]) == "open_loop_d6" and by["rtc_ppc_d6"].delay_steps == 6
    assert all(v.timing is None for v in by.values())  # --timing decides
    assert {v.wrapper for v in by.values()} == {"open_loop", "async_blend", "rtc", "ppc_auto", "rtc_ppc"}


def test_sweeps_pair_against_their_default_value():
    lam = {v.name: v for v in get_study("lambda").variants()}
    assert get_study("lambda").compare_to(lam["ppc_auto_lam_10"]) == "ppc_auto_lam_1"
    assert get_study("lambda").compare_to(lam["ppc_closed_lam_0.01"]) == "ppc_closed_lam_1"
    radius = get_study("grasp_radius")
    assert radius.reference == "ppc_auto_grasp_radius_m_0.03"


@pytest.mark.sim
def test_the_vmax_study_moves_both_caps_together():
    from movebench.evaluation.spec import make_velocity, ppc_config

    base = EvalSpec(policy="scripted", wrappers=("open_loop",), envs=("MoveBench-AccelHard-v1",), trials=1)
    (v,) = [v for v in get_study("vmax").variants() if v.name == "ppc_auto_vmax_2"]
    spec = variant_spec(base, v, 1)
    assert ppc_config(spec.ppc).v_max_mps == 2.0 and make_velocity(spec.velocity).v_max_mps == 2.0


def test_beta_out_sweep_holds_the_derived_default_on_its_axis():
    study = get_study("beta_out")
    xs = [v.coords[0] for v in study.variants()]
    assert xs == sorted(xs) and 1.0 - 2.0 ** (-2 / 16) in xs
    assert [v.name for v in study.variants() if not v.ppc] == ["full"]


def test_unknown_study_names_the_known_ones():
    with pytest.raises(ValueError, match="unknown study 'nope'; expected one of"):
        get_study("nope")
