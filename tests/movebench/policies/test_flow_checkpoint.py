"""The shipped flow-matching checkpoint ``checkpoints/flow_movebench`` (issue 10; docs/learned_policy.md)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from test_bc_reference import _snapshots

from movebench.envs.constants import ENV_IDS
from movebench.policies.bc import BCChunkPolicy
from movebench.policies.flow import FlowChunkPolicy

ROOT = Path(__file__).resolve().parents[3]
CHECKPOINT = ROOT / "checkpoints" / "flow_movebench"


def test_shipped_flow_checkpoint_loads_with_its_training_record_and_temperature_zero():
    policy = BCChunkPolicy.load(CHECKPOINT)  # the `bc:PATH` spec hands a flow checkpoint to FlowChunkPolicy
    assert isinstance(policy, FlowChunkPolicy)
    assert (policy.chunk_size, policy.flow_steps, policy.noise_scale) == (16, 10, 0.0)
    meta = policy.metadata
    assert meta["episodes"] == 10_000 and sorted(meta["envs"]) == sorted(ENV_IDS)
    assert meta["demo_seeds"] == [10_000, 10_999]  # disjoint from the evaluation seeds
    assert meta["noise_scale_selection"]["chosen"] == 0.0


def test_at_temperature_zero_the_chunk_depends_on_the_observation_not_the_seed():
    policy = FlowChunkPolicy.load(CHECKPOINT)
    snaps = _snapshots()
    policy.reset(seed=1)
    a = np.stack([policy.predict_chunk(s) for s in snaps])
    policy.reset(seed=2)
    b = np.stack([policy.predict_chunk(s) for s in snaps])
    np.testing.assert_array_equal(a, b)
    assert a.shape == (6, 16, 7) and np.all(np.abs(a[..., 6]) <= 1.0)
    assert np.ptp(a[:, :, :3], axis=0).max() > 1e-4  # m/step: not one constant chunk
    # the trained sampler is still stochastic at temperature 1 (what BID's draws use when set)
    policy.noise_scale = 1.0
    policy.reset(seed=1)
    c = policy.predict_chunk(snaps[0])
    policy.reset(seed=2)
    assert not np.array_equal(c, policy.predict_chunk(snaps[0]))
