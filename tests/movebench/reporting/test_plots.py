"""Figures from episode records (movebench.reporting.plots): files written, sizes, and input checks.

The records come from real rollouts of the wrappers in the point world of
point_world (a dynamics-blind line planner, the real ppc_opt.PPC).
"""
from __future__ import annotations

import numpy as np
import pytest
from matplotlib.image import imread

from movebench.reporting.plots import plot_alpha, plot_success_vs_speed, plot_trajectories
from movebench.evaluation.results import EpisodeKey, EpisodeRecord
from movebench.wrappers import OpenLoopWrapper
from movebench.wrappers.ppc_adapter import PPCWrapper
from point_world import LinePolicy, PointWorld, oracle

ENV = "MoveBench-MovingMedium-v1"


def episode(wrapper, v, seed=0) -> EpisodeRecord:
    world = PointWorld(v_obj=v)
    wrapper.reset(seed)
    tcp, obj = [world.tcp.copy()], [world.obj.copy()]
    for t in range(150):
        world.step(t, wrapper.act(world.snapshot(t)))
        tcp.append(world.tcp.copy())
        obj.append(world.obj.copy())
    d = np.linalg.norm(np.array(tcp) - np.array(obj), axis=1)
    return EpisodeRecord(key=EpisodeKey(ENV, "line", wrapper.name, seed), success=bool(d.min() < 0.01), steps=150,
                         policy_calls=wrapper.policy_calls, wrapper=wrapper.diagnostics(),
                         extra={"trajectory": {"tcp": tcp, "obj": obj},
                                "target_speed_mps": float(np.linalg.norm(v)) / 0.05})


@pytest.fixture(scope="module")
def pair():
    v = (0.003, 0.0015, 0.0)
    return (episode(OpenLoopWrapper(LinePolicy()), v),
            episode(PPCWrapper(LinePolicy(), oracle(), mode="closed"), v))


def is_png(path) -> bool:
    return path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_trajectory_plot(tmp_path, pair):
    p = plot_trajectories(*pair, tmp_path / "traj.png")
    assert is_png(p)
    assert imread(p).shape[:2] == (576, 1200)       # 10 x 4.8 in at 120 dpi


def test_alpha_plot(tmp_path, pair):
    p = plot_alpha(pair[1], tmp_path / "alpha.png")
    assert is_png(p) and imread(p).shape[:2] == (540, 960)
    with pytest.raises(ValueError, match="no PPC trace"):
        plot_alpha(pair[0], tmp_path / "x.png")


def test_success_vs_speed_plot(tmp_path):
    recs = []
    for speed in (0.0, 0.001, 0.002, 0.003, 0.004):
        for seed in range(2):
            recs.append(episode(OpenLoopWrapper(LinePolicy()), (speed, 0.0, 0.0), seed))
            recs.append(episode(PPCWrapper(LinePolicy(), oracle(), mode="closed"), (speed, 0.0, 0.0), seed))
    p = plot_success_vs_speed(recs, tmp_path / "speed.png")
    assert is_png(p) and imread(p).shape[:2] == (540, 840)


def test_inputs_are_checked(tmp_path, pair):
    bare, ppc = pair
    other = EpisodeRecord(key=EpisodeKey(ENV, "line", "ppc_closed", 5), success=False, steps=1,
                          extra=ppc.extra)
    with pytest.raises(ValueError, match="same env and seed"):
        plot_trajectories(bare, other, tmp_path / "x.png")
    no_traj = EpisodeRecord(key=bare.key, success=False, steps=1)
    with pytest.raises(ValueError, match="no extra\\['trajectory'\\]"):
        plot_trajectories(no_traj, ppc, tmp_path / "x.png")
    with pytest.raises(ValueError, match="target_speed_mps"):
        plot_success_vs_speed([no_traj], tmp_path / "x.png")
