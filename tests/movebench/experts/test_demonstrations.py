"""Demonstrations: ManiSkill format, replayable, failures discarded, resumable."""

from __future__ import annotations

import json

import gymnasium as gym
import h5py
import numpy as np
import pytest

from movebench.experts.demonstrations import DEMO_SEED_OFFSET, generate_demos

pytestmark = pytest.mark.sim

ENVS = ["MoveBench-MovingHard-v1", "MoveBench-Teleport-v1"]


@pytest.fixture(scope="module")
def demo_dir(make_demo_dir):
    return make_demo_dir(ENVS)


def test_files_load_with_maniskill_dataset(demo_dir):
    from mani_skill.trajectory.dataset import ManiSkillTrajectoryDataset

    for env_id in ENVS:
        ds = ManiSkillTrajectoryDataset(str(demo_dir / f"{env_id}.h5"), load_count=-1)
        assert len(ds.episodes) == 2
        sample = ds[0]
        assert sample["action"].shape == (7,)
        meta = json.loads((demo_dir / f"{env_id}.json").read_text())
        assert meta["env_info"]["env_id"] == env_id
        seeds = [ep["episode_seed"] for ep in meta["episodes"]]
        assert min(seeds) >= DEMO_SEED_OFFSET  # disjoint from evaluation seeds 0..99
        assert len(set(seeds)) == len(seeds)
        for ep in meta["episodes"]:
            assert ep["success"] and ep["instruction"] == f"Pick up the {ep['object_name']}."


def test_replay_by_actions_and_by_states(demo_dir):
    from mani_skill.trajectory import utils as trajectory_utils
    from mani_skill.trajectory.dataset import load_h5_data

    import movebench.envs.pick_moving  # noqa: F401  (registers the ids)

    env_id = ENVS[0]
    meta = json.loads((demo_dir / f"{env_id}.json").read_text())
    ep = meta["episodes"][1]
    with h5py.File(demo_dir / f"{env_id}.h5", "r") as f:
        traj = f[f"traj_{ep['episode_id']}"]
        actions = traj["actions"][:]
        states = trajectory_utils.dict_to_list_of_dicts(load_h5_data(traj["env_states"]))
        recorded_obj = traj["obs"]["extra"]["obj_pose"][:]
    env = gym.make(env_id, **meta["env_info"]["env_kwargs"])
    try:
        obs, _ = env.reset(**ep["reset_kwargs"])
        objs = [obs["extra"]["obj_pose"][0].numpy()]
        for a in actions:
            obs, _, terminated, truncated, info = env.step(a)
            objs.append(obs["extra"]["obj_pose"][0].numpy())
        assert bool(info["success"][0]) and len(actions) == ep["elapsed_steps"]
        np.testing.assert_allclose(np.array(objs), recorded_obj, atol=1e-5)
        # state replay: restoring any recorded state reproduces the next recorded one
        t = len(states) // 2
        env.reset(seed=0)
        env.unwrapped.set_state_dict({k: _batch(v) for k, v in states[t].items()})
        env.step(actions[t])
        after = env.unwrapped.get_state_dict()
        np.testing.assert_allclose(after["task"].numpy()[0], states[t + 1]["task"])
        np.testing.assert_allclose(
            after["actors"][f"object_{int(states[t]['task'][1])}"].numpy()[0, :3],
            states[t + 1]["actors"][f"object_{int(states[t]['task'][1])}"][:3], atol=1e-5,
        )
    finally:
        env.close()


def _batch(x):
    import torch

    if isinstance(x, dict):
        return {k: _batch(v) for k, v in x.items()}
    return torch.as_tensor(np.asarray(x))[None]


def test_maniskill_replay_tool_succeeds(demo_dir):
    from movebench.cli import main

    assert main(["replay", str(demo_dir / f"{ENVS[1]}.h5"), "--count", "1"]) == 0


def test_resume_drops_a_half_written_shard_and_never_duplicates(tmp_path):
    env_id = ENVS[0]
    first = generate_demos(env_id, 2, tmp_path, shard_size=1, progress=False)
    assert (first.episodes, first.created) == (2, 2)
    shards = sorted((tmp_path / env_id).glob("shard-*.h5"))
    # simulate a run killed while writing the second shard: its seal is missing
    shards[-1].with_suffix(".done.json").unlink()
    again = generate_demos(env_id, 3, tmp_path, shard_size=1, progress=False)
    assert (again.episodes, again.created) == (3, 2)
    meta = json.loads((tmp_path / f"{env_id}.json").read_text())
    seeds = [ep["episode_seed"] for ep in meta["episodes"]]
    assert len(seeds) == 3 == len(set(seeds))
    assert seeds == sorted(seeds) and seeds[0] == DEMO_SEED_OFFSET
    # a complete set is left alone
    done = generate_demos(env_id, 3, tmp_path, shard_size=1, progress=False)
    assert (done.episodes, done.created) == (3, 0)


def test_failed_episodes_are_discarded(tmp_path):
    from movebench.experts.oracle import OracleConfig

    never_descends = OracleConfig(align_tol_m=0.0)
    s = generate_demos(ENVS[0], 1, tmp_path, max_attempts=2, oracle_config=never_descends, progress=False)
    assert (s.episodes, s.attempted, s.failed, s.merged_path) == (0, 2, 2, None)
    (shard,) = (tmp_path / ENVS[0]).glob("shard-*.h5")
    with h5py.File(shard, "r") as f:
        assert len(f.keys()) == 0
    marker = json.loads(shard.with_suffix(".done.json").read_text())
    assert marker["attempted_seeds"] == [DEMO_SEED_OFFSET, DEMO_SEED_OFFSET + 1] and marker["kept"] == []


def test_bad_arguments():
    with pytest.raises(ValueError, match="seed_offset"):
        generate_demos(ENVS[0], 1, "/tmp/unused", seed_offset=5)
    with pytest.raises(ValueError, match="env_id"):
        generate_demos("PickCube-v1", 1, "/tmp/unused")
