"""Fixtures shared by the wrapper tests: a small flow-matching policy trained on real demonstrations."""
from __future__ import annotations

import pytest

from movebench.policies.flow import FlowConfig
from movebench.policies.flow_training import FlowTrainConfig, train_flow_policy
from movebench.policies.training import load_episodes


@pytest.fixture(scope="session")
def flow_policy(make_demo_dir):
    """A small flow policy trained on three real Static demonstrations (RTC, RTC + PPC)."""
    episodes = load_episodes([make_demo_dir(["MoveBench-Static-v1"], 3)])
    cfg = FlowConfig(hidden_dim=64, blocks=2, obs_layers=1, time_embed_dim=16, flow_steps=5)
    tc = FlowTrainConfig(epochs=40, batch_size=16, lr=3e-3, val_fraction=0.0, seed=1)
    return train_flow_policy(episodes, cfg, tc, log=None).policy
