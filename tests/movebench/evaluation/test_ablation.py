"""Constraint-ablation variants and their specs (movebench.evaluation.ablation)."""
from __future__ import annotations

import pytest

import ppc_opt.config
from movebench.evaluation.ablation import (
    Variant,
    constraint_names,
    constraint_variants,
    select_variants,
    variant_spec,
    variant_trials,
)
from movebench.evaluation.spec import SpecError, parse_ppc_overrides


def names_and_sets(variants):
    return [(v.name, v.wrapper, v.constraints) for v in variants]


def test_variants_of_three_constraints_are_the_exact_list():
    assert names_and_sets(constraint_variants(("a", "b", "c"))) == [
        ("all", "ppc_qp", ("a", "b", "c")),
        ("none", "ppc_qp", ()),
        ("no_a", "ppc_qp", ("b", "c")),
        ("no_b", "ppc_qp", ("a", "c")),
        ("no_c", "ppc_qp", ("a", "b")),
        ("only_a", "ppc_qp", ("a",)),
        ("only_b", "ppc_qp", ("b",)),
        ("only_c", "ppc_qp", ("c",)),
        ("closed", "ppc_closed", None),
    ]


def test_duplicate_constraint_sets_are_dropped():
    # Two names: only_a = no_b and only_b = no_a.
    assert [v.name for v in constraint_variants(("a", "b"), closed=False)] == ["all", "none", "no_a", "no_b"]
    # One name: no_a = none, only_a = all.
    assert [v.name for v in constraint_variants(("a",), closed=False)] == ["all", "none"]
    with pytest.raises(ValueError, match="distinct"):
        constraint_variants(("a", "a"))


def test_the_default_variants_follow_ppc_opts_constraint_names(monkeypatch):
    names = ppc_opt.config.CONSTRAINT_NAMES
    assert constraint_names() == names
    assert len(constraint_variants()) == 2 + 2 * len(names) + 1
    # A constraint added to ppc_opt is ablated without a change here (read at call time).
    monkeypatch.setattr(ppc_opt.config, "CONSTRAINT_NAMES", (*names, "extra"))
    vs = {v.name: v for v in constraint_variants()}
    assert vs["all"].constraints == (*names, "extra")
    assert vs["only_extra"].constraints == ("extra",) and vs["no_extra"].constraints == names


@pytest.mark.parametrize("constraints", [(), ("vmax",), ("pace_floor", "workspace"), ppc_opt.config.CONSTRAINT_NAMES])
def test_the_ppc_text_of_a_variant_parses_back_to_its_tuple(constraints):
    text = Variant("x", "ppc_qp", constraints).ppc_overrides()
    assert parse_ppc_overrides(text) == {"constraints": constraints}
    assert Variant("closed", "ppc_closed", None).ppc_overrides() == ""


def test_select_variants():
    vs = constraint_variants(("a", "b", "c"))
    assert select_variants("default", vs) == vs
    # Report order, whatever the order given.
    assert [v.name for v in select_variants("only_b, all,none", vs)] == ["all", "none", "only_b"]
    with pytest.raises(ValueError, match=r"unknown variants \['no_d', 'some'\]; expected 'default' or names"):
        select_variants("all,no_d,some", vs)
    with pytest.raises(ValueError, match="expected 'default' or names"):
        select_variants(" , ", vs)


def test_trials_of_the_anchor_variants():
    all_, none, no_a, closed = (Variant("all", "ppc_qp", ("a",)), Variant("none", "ppc_qp", ()),
                                Variant("no_a", "ppc_qp", ()), Variant("closed", "ppc_closed", None))
    assert [variant_trials(v, 30, 100) for v in (all_, none, no_a, closed)] == [100, 100, 30, 30]
    assert [variant_trials(v, 30, None) for v in (all_, none, no_a, closed)] == [30, 30, 30, 30]


@pytest.mark.sim
def test_variant_spec_sets_the_constraints_on_top_of_the_users_overrides():
    from movebench.evaluation.spec import EvalSpec, ppc_config

    base = EvalSpec(envs=("MoveBench-Static-v1",), trials=5, ppc="lam=2")
    spec = variant_spec(base, Variant("only_vmax", "ppc_qp", ("vmax",)), 3)
    assert (spec.wrappers, spec.trials, spec.envs) == (("ppc_qp",), 3, base.envs)
    cfg = ppc_config(spec.ppc)
    assert (cfg.constraints, cfg.lam) == (("vmax",), 2.0)
    closed = variant_spec(base, Variant("closed", "ppc_closed", None), 3)
    assert (closed.wrappers, ppc_config(closed.ppc).constraints) == (("ppc_closed",), "default")
    with pytest.raises(SpecError, match="constraints: set by each ablation variant") as exc:
        variant_spec(EvalSpec(envs=base.envs, ppc="constraints=('vmax',)"), Variant("none", "ppc_qp", ()), 3)
    assert exc.value.field == "ppc"
