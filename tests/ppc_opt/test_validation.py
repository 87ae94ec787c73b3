"""Every kind of bad input raises PPCInputError naming the argument (issue 2, item 6)."""
from __future__ import annotations

import numpy as np
import pytest

from ppc_opt.config import PPCConfig
from ppc_opt.correct import _correct, correct, correct_batch, identity
from ppc_opt.errors import PPCError, PPCInputError

GOOD_CHUNK = np.tile([0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], (16, 1))
GOOD_V = np.array([0.002, 0.001, 0.0])


def _nan_at(shape, index, value=np.nan):
    arr = np.tile([0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], (shape, 1))
    arr[index] = value
    return arr


# (argument named in the error, keyword overrides of correct(...))
BAD_CALLS = [
    ("chunk", dict(chunk=np.zeros((12, 7)))),                       # T_policy < T
    ("chunk", dict(chunk=np.zeros((16, 6)))),                       # wrong width
    ("chunk", dict(chunk=np.zeros((16, 7, 1)))),                    # wrong rank
    ("chunk", dict(chunk=np.zeros(7))),
    ("chunk", dict(chunk="not an array")),
    ("chunk", dict(chunk=_nan_at(16, (3, 1)))),                     # NaN in xyz
    ("chunk", dict(chunk=_nan_at(16, (15, 6), np.inf))),            # inf in the gripper
    ("chunk", dict(chunk=_nan_at(20, (19, 4)))),                    # NaN in a row past T
    ("v", dict(v=np.zeros(2))),
    ("v", dict(v=np.zeros((1, 3)))),
    ("v", dict(v=np.array([0.0, np.nan, 0.0]))),
    ("v", dict(v=np.array([np.inf, 0.0, 0.0]))),
    ("accel", dict(accel=np.zeros(4))),
    ("accel", dict(accel=np.array([0.0, 0.0, np.nan]))),
    ("dp", dict(dp=np.zeros(2))),
    ("dp", dict(dp=np.array([np.nan, 0.0, 0.0]))),
    ("tcp", dict(tcp=np.zeros(4))),
    ("tcp", dict(tcp=np.array([0.0, np.inf, 0.0]))),
    ("jacobian", dict(jacobian=np.zeros((6, 3)))),                  # transposed
    ("jacobian", dict(jacobian=np.zeros((3, 7)))),                  # != len(qdot_max_radps)
    ("jacobian", dict(jacobian=np.full((3, 6), np.nan))),
    ("mode", dict(mode="fast")),
    ("mode", dict(mode=None)),
    ("lam", dict(lam=0.0)),
    ("lam", dict(lam=-1.0)),
    ("lam", dict(lam=np.nan)),
    ("kexec_cap", dict(kexec_cap=0)),
    ("kexec_cap", dict(kexec_cap=2.5)),
    ("config", dict(config={"T": 16})),
    ("config.T", dict(config=PPCConfig(T=0))),
    ("config.K", dict(config=PPCConfig(K=-2))),
    ("config.H_eff", dict(config=PPCConfig(H_eff=0))),
    ("config.K/H_eff/T", dict(config=PPCConfig(K=12, H_eff=10))),           # K > H_eff
    ("config.K/H_eff/T", dict(config=PPCConfig(T=8, H_eff=10))),            # H_eff > T
    ("config.lam", dict(config=PPCConfig(lam=0.0))),
    ("config.dt_s", dict(config=PPCConfig(dt_s=0.0))),
    ("config.dt_s", dict(config=PPCConfig(dt_s=-0.05))),
    ("config.v_max_mps", dict(config=PPCConfig(v_max_mps=-1.0))),
    ("config.second_order", dict(config=PPCConfig(second_order="quadratic"))),
    ("config.path_profile", dict(config=PPCConfig(path_profile="cubic"))),
    ("config.dp_source", dict(config=PPCConfig(dp_source="camera"))),
    ("config.constraints", dict(config=PPCConfig(constraints=("vmax", "speed_limit")), mode="qp")),
    ("config.constraints", dict(config=PPCConfig(constraints="vmax"))),
    ("config.workspace_lo_m/hi_m", dict(config=PPCConfig(workspace_lo_m=(0.5, -0.4, 0.0)))),
    ("config.qdot_max_radps", dict(config=PPCConfig(qdot_max_radps=(3.14, -1.0)))),
    ("config.solver_time_limit_s", dict(config=PPCConfig(solver_time_limit_s=0.0))),
    ("config.backend", dict(config=PPCConfig(backend="gurobi"), mode="qp")),
    ("config.backend", dict(config=PPCConfig(backend=""))),
    ("tcp", dict(config=PPCConfig(constraints=("workspace",)), mode="qp")),            # data missing
    ("jacobian", dict(config=PPCConfig(constraints=("joint_velocity",)), mode="auto")),
    ("reach_rows", dict(config=PPCConfig(constraints=("reachability",)), tcp=np.zeros(3), mode="qp")),
    ("reach_rows", dict(reach_rows=(np.zeros((2, 3)), np.zeros(3)), tcp=np.zeros(3))),    # b length != rows
    ("reach_rows", dict(reach_rows=(np.zeros((2, 2)), np.zeros(2)), tcp=np.zeros(3))),    # not 3 columns
    ("reach_rows", dict(reach_rows=np.zeros((2, 3)), tcp=np.zeros(3))),                   # not a pair
    ("reach_rows", dict(reach_rows=(np.full((1, 3), np.nan), np.zeros(1)), tcp=np.zeros(3))),
    ("tcp", dict(reach_rows=(np.zeros((1, 3)), np.zeros(1)), mode="qp")),                 # rows need the start
]


@pytest.mark.parametrize("argument, overrides", BAD_CALLS, ids=[f"{a}-{i}" for i, (a, _) in enumerate(BAD_CALLS)])
def test_bad_input_names_the_argument(argument, overrides):
    kwargs = dict(chunk=GOOD_CHUNK, v=GOOD_V)
    kwargs.update(overrides)
    # lam / kexec_cap are the wrapper's plumbing: only the private _correct takes them
    fn = _correct if {"lam", "kexec_cap"} & set(overrides) else correct
    with pytest.raises(PPCInputError) as info:
        fn(kwargs.pop("chunk"), kwargs.pop("v"), **kwargs)
    err = info.value
    assert err.argument == argument
    assert str(err).startswith(f"{argument}: expected ")
    assert isinstance(err, ValueError) and isinstance(err, PPCError)


def test_chunk_message_states_shape_and_units():
    with pytest.raises(PPCInputError) as info:
        correct(np.zeros((12, 6)), GOOD_V)
    assert str(info.value) == (
        "chunk: expected shape (T_policy >= 16, 7) in (m/step, rad/step, gripper), got (12, 6)")


def test_unknown_backend_lists_the_installed_ones():
    with pytest.raises(PPCInputError) as info:
        correct(GOOD_CHUNK, GOOD_V, mode="qp", config=PPCConfig(backend="gurobi"))
    assert "gurobi" in str(info.value) and "daqp" in str(info.value)


def test_valid_edge_cases_do_not_raise():
    # Integer arrays, lists, an exactly-T chunk, dp = 0 and K = H_eff = T are all valid.
    correct(GOOD_CHUNK.astype(int), [0, 0, 0])
    correct(GOOD_CHUNK.tolist(), GOOD_V.tolist(), dp=np.zeros(3))
    correct(GOOD_CHUNK, GOOD_V, config=PPCConfig(T=16, K=16, H_eff=16))
    # Default constraints without tcp / jacobian: the workspace / joint constraints are off.
    c = correct(GOOD_CHUNK, GOOD_V, mode="qp")
    assert c.enabled_constraints == ("pace_floor", "chunk_budget", "vmax")


def test_config_is_validated_once_per_object():
    cfg = PPCConfig(dt_s=0.05)
    correct(GOOD_CHUNK, GOOD_V, config=cfg)
    bad = PPCConfig(dt_s=-1.0)
    for _ in range(2):                                       # rejected every time, not cached
        with pytest.raises(PPCInputError):
            correct(GOOD_CHUNK, GOOD_V, config=bad)


BAD_BATCH = [
    ("chunks", dict(chunks=np.zeros((4, 12, 7)))),
    ("chunks", dict(chunks=np.zeros((16, 7)))),
    ("chunks", dict(chunks=[[[0.0] * 7] * 16] * 4)),                 # not a NumPy array
    ("chunks", dict(chunks=np.full((4, 16, 7), np.nan))),
    ("v", dict(v=np.zeros((3, 3)))),
    ("v", dict(v=np.full((4, 3), np.inf))),
    ("accel", dict(accel=np.zeros((4, 2)))),
    ("dp", dict(dp=np.zeros(3))),
    ("lam", dict(lam=-0.1)),
    ("config.K/H_eff/T", dict(config=PPCConfig(K=11))),
]


@pytest.mark.parametrize("argument, overrides", BAD_BATCH, ids=[f"{a}-{i}" for i, (a, _) in enumerate(BAD_BATCH)])
def test_bad_batch_input_names_the_argument(argument, overrides):
    kwargs = dict(chunks=np.tile(GOOD_CHUNK, (4, 1, 1)), v=np.tile(GOOD_V, (4, 1)))
    kwargs.update(overrides)
    with pytest.raises(PPCInputError) as info:
        correct_batch(kwargs.pop("chunks"), kwargs.pop("v"), **kwargs)
    assert info.value.argument == argument


def test_identity_validates_its_chunk():
    with pytest.raises(PPCInputError) as info:
        identity(np.zeros((3, 7)), reason="grasp")
    assert info.value.argument == "chunk"
