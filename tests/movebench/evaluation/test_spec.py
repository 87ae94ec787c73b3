"""EvalSpec's string fields and the one V_max (issue 11): ``--v-max-mps`` moves the PPC
operator's cap and the velocity source's cap together (the checker keeps the hardware's
bound); the PPC study switches parse from ``--ppc``."""
from __future__ import annotations

import argparse
import math
from dataclasses import replace

import numpy as np
import pytest

from movebench.cli.episode_args import add_episode_args, spec_from_args
from movebench.evaluation.checker import ChunkChecker
from movebench.evaluation.spec import EvalSpec, SpecError, make_velocity, parse_ppc_overrides, ppc_config, with_v_max
from movebench.evaluation.worker import build_wrapper
from movebench.policies.scripted import ScriptedChunkPolicy
from movebench.robot.kinematics import XArm6Kinematics
from movebench.wrappers.velocity import V_MAX_MPS, OracleVelocity, TrackerVelocity
from ppc_opt import PPCConfig

ENV = "MoveBench-AccelHard-v1"


class _NoKinematics:
    """build_wrapper reads only ``jacobian_pos`` from the model (no Pinocchio needed here)."""

    def jacobian_pos(self, q):  # pragma: no cover - not called at construction
        raise AssertionError


def test_every_v_max_default_is_the_xarm6_limit():
    assert V_MAX_MPS == 1.0
    assert PPCConfig().v_max_mps == OracleVelocity().v_max_mps == TrackerVelocity().v_max_mps == V_MAX_MPS
    assert ChunkChecker(kin=None).v_max_mps == V_MAX_MPS


def test_default_spec_texts_are_untouched():
    spec = EvalSpec(envs=(ENV,), velocity="oracle:sigma_v=0.1", ppc="lam=2")
    assert (spec.velocity, spec.ppc, spec.v_max_mps) == ("oracle:sigma_v=0.1", "lam=2", 1.0)


@pytest.mark.parametrize("velocity", ["oracle", "oracle:sigma_v=0.3,sigma_theta_deg=20", "tracker:sigma_p_m=0.002"])
def test_one_flag_moves_the_operator_and_the_source_together(velocity):
    spec = EvalSpec(envs=(ENV,), velocity=velocity, ppc="lam=2", v_max_mps=2.0)
    src = make_velocity(spec.velocity)                # what the worker builds from the spec
    cfg = ppc_config(spec.ppc)
    assert src.v_max_mps == cfg.v_max_mps == 2.0 and cfg.lam == 2.0
    assert src.cap_m == pytest.approx(0.1) and cfg.v_max_mps * cfg.dt_s == pytest.approx(0.1)
    w = build_wrapper("ppc_auto", ScriptedChunkPolicy(), spec, _NoKinematics())
    assert w.ppc.config.v_max_mps == w.velocity.v_max_mps == 2.0
    header = w.config()                               # what the results header records
    assert header["ppc"]["v_max_mps"] == header["velocity"]["v_max_mps"] == 2.0
    # the caps act: a 3 m/s target reads 0.1 m/step from the source
    src.reset(0)
    src.update(np.zeros(3))
    est = src.update(np.array([0.15, 0.0, 0.0]))
    if velocity == "oracle":
        assert float(np.linalg.norm(est.v)) == pytest.approx(0.1, rel=1e-12)


def test_the_checker_keeps_the_hardware_bound_unless_given_another():
    """Three steps of 80 mm/step (1.6 m/s): the default (hardware, 1 m/s) checker flags V_max
    also under a 2 m/s operator; one built with the spec's value does not."""
    kin = XArm6Kinematics()
    q0 = np.array([0.0, 0.22, -1.23, 0.0, 1.01, 0.0])              # SPEC §6 rest pose
    tcp0 = kin.fk_tcp(q0)[0]
    actions = np.zeros((3, 7))
    actions[:, 0] = 0.08
    spec = EvalSpec(v_max_mps=2.0)
    assert ChunkChecker(kin).check(q0, tcp0, actions)["vmax"]
    assert not ChunkChecker(kin, v_max_mps=spec.v_max_mps).check(q0, tcp0, actions)["vmax"]
    assert not ChunkChecker(kin).check(q0, tcp0, actions / 2.0)["vmax"]         # 0.8 m/s


def test_with_v_max_is_idempotent_and_refuses_a_second_value():
    assert with_v_max("oracle", "", 1.0) == ("oracle", "", 1.0)
    once = with_v_max("oracle:sigma_v=0.1", "lam=2", 2)
    assert once == ("oracle:sigma_v=0.1,v_max_mps=2.0", "lam=2,v_max_mps=2.0", 2.0)
    assert with_v_max(*once) == once
    spec = EvalSpec(v_max_mps=2.0)
    assert replace(spec, ppc="lam=3").ppc == "lam=3,v_max_mps=2.0"     # the ablations' replace keeps it
    with pytest.raises(SpecError, match="v_max_mps=2 in 'oracle:v_max_mps=2.0' disagrees with v_max_mps=3") as e:
        replace(spec, v_max_mps=3.0)
    assert e.value.field == "velocity"
    with pytest.raises(SpecError, match=r"disagrees with v_max_mps=1; set V_max once, with --v-max-mps") as e:
        EvalSpec(ppc="v_max_mps=2")
    assert e.value.field == "ppc"
    with pytest.raises(SpecError) as e:
        EvalSpec(velocity="tracker:v_max_mps=0.5", v_max_mps=2.0)
    assert e.value.field == "velocity"


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf, "fast", True])
def test_bad_v_max_is_refused(bad):
    with pytest.raises(SpecError, match="speed > 0 in m/s") as e:
        EvalSpec(v_max_mps=bad)
    assert e.value.field == "v_max_mps"


def _args(argv):
    p = argparse.ArgumentParser()
    add_episode_args(p)
    return p.parse_args(argv)


def test_cli_flag():
    spec = spec_from_args(_args(["--v-max-mps", "2", "--wrappers", "ppc_closed"]), [ENV], 3)
    assert spec.v_max_mps == 2.0 and make_velocity(spec.velocity).v_max_mps == ppc_config(spec.ppc).v_max_mps == 2.0
    assert spec_from_args(_args([]), [ENV], 3).v_max_mps == V_MAX_MPS
    with pytest.raises(SystemExit, match=r"movebench eval: --v-max-mps: expected a finite speed > 0"):
        spec_from_args(_args(["--v-max-mps", "-1"]), [ENV], 3)
    with pytest.raises(SystemExit, match=r"movebench eval: --ppc: v_max_mps=3 .*--v-max-mps"):
        spec_from_args(_args(["--ppc", "v_max_mps=3"]), [ENV], 3)


def test_study_switches_parse_from_ppc():
    got = parse_ppc_overrides("alpha_fixed=4,use_latch=false,beta_out=0.08,lucas_branch=FALSE,nu_baseline=chunk,"
                              "second_order=paper")
    assert got == {"alpha_fixed": 4.0, "use_latch": False, "beta_out": 0.08, "lucas_branch": False,
                   "nu_baseline": "chunk", "second_order": "paper"}
    assert type(got["alpha_fixed"]) is float           # alpha_fixed=4 and =4.0 are one configuration
    cfg = ppc_config("alpha_fixed=4,use_latch=false,beta_out=0.08,lucas_branch=false,nu_baseline=episode")
    assert (cfg.alpha_fixed, cfg.use_latch, cfg.beta_out, cfg.lucas_branch, cfg.nu_baseline) == (
        4.0, False, 0.08, False, "episode")
    assert ppc_config("alpha_fixed=none").alpha_fixed is None


@pytest.mark.parametrize("text, msg", [
    ("alpha_fixed=9", r"config\.alpha_fixed: expected None or a pace factor in \[1, T/K\] = \[1, 8\]"),
    ("beta_out=1.5", r"config\.beta_out: expected None \(derived"),
    ("nu_baseline=tick", r"config\.nu_baseline: expected 'step', 'chunk' or 'episode'"),
    ("use_latch=maybe", r"use_latch: expected true or false, got 'maybe'"),
    ("use_latch=0", r"config\.use_latch: expected True or False"),
    ("lucas_branch=false,second_order=off", r"config\.lucas_branch: expected True with second_order='off'"),
])
def test_bad_switches_name_the_field(text, msg):
    with pytest.raises(SpecError, match=msg) as e:
        ppc_config(text)
    assert e.value.field == "ppc"
