"""The learned chunk policy and its training (movebench.policies.bc, movebench.policies.training)."""
from __future__ import annotations

import argparse
import json

import gymnasium as gym
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from movebench.cli.train import add_parser, main
from movebench.policies.base import STATE_LAYOUT, StochasticChunkPolicy, check_chunk
from movebench.policies.bc import (
    BCChunkPolicy,
    BCConfig,
    CheckpointError,
    axis_angle_to_matrix,
    feature_names,
    features,
    object_index_of,
    snapshot_from_obs,
    state_vectors_from_obs,
)
from movebench.policies.training import (
    TrainConfig,
    build_dataset,
    chunk_targets,
    load_episodes,
    split_episodes,
    train_policy,
)

pytestmark = pytest.mark.sim

ENV_ID = "MoveBench-Static-v1"
SMALL = BCConfig(hidden_dim=128, decoder_layers=2, latent_dim=4)


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory):
    """Two real oracle episodes written by the real demo writer."""
    from movebench.experts.demonstrations import generate_demos

    out = tmp_path_factory.mktemp("bc_demos")
    summary = generate_demos(ENV_ID, 2, out, progress=False)
    assert summary.episodes == 2
    return out


@pytest.fixture(scope="module")
def episodes(demo_dir):
    return load_episodes([demo_dir])


@pytest.fixture(scope="module")
def trained(episodes):
    """A small policy overfitted on the two episodes, with its history."""
    tc = TrainConfig(epochs=600, batch_size=64, lr=3e-3, val_fraction=0.0, kl_weight=1e-2, weight_decay=0.0, seed=3)
    r = train_policy(episodes, SMALL, tc, snapshot_epochs=[5], log=None)
    return r.policy, r.history, r.snapshots


@pytest.fixture(scope="module")
def env():
    import movebench.envs.pick_moving  # noqa: F401  (registers the ids)

    e = gym.make(ENV_ID, obs_mode="state_dict", render_backend="cpu")
    yield e
    e.close()


# ------------------------------------------------------------------ dataset

def test_episodes_are_read_from_the_demo_writer_files(episodes, demo_dir):
    meta = json.loads((demo_dir / f"{ENV_ID}.json").read_text())
    assert len(episodes) == 2
    for ep, rec in zip(episodes, meta["episodes"]):
        assert ep.env_id == ENV_ID and ep.seed == rec["episode_seed"]
        assert ep.instruction == rec["instruction"]
        assert ep.actions.shape == (rec["elapsed_steps"], 7)
        assert ep.states.shape == (rec["elapsed_steps"] + 1, 26)
        # the demonstration ends lifted, gripper closed (SPEC §6 success)
        assert ep.actions[-1, 6] == -1.0
        assert ep.states[-1, STATE_LAYOUT["obj_pos_m"]][2] > ep.states[0, STATE_LAYOUT["obj_pos_m"]][2] + 0.03


def test_recorded_states_equal_the_live_snapshot_of_the_same_seed(episodes, env):
    ep = episodes[0]
    obs, _ = env.reset(seed=ep.seed)
    snap = snapshot_from_obs(obs, 0, env.unwrapped.instruction)
    assert snap.instruction == ep.instruction
    np.testing.assert_allclose(snap.state_vector(), ep.states[0], atol=1e-6)
    # and the snapshot holds what the simulator holds
    u = env.unwrapped
    np.testing.assert_allclose(snap.tcp_pos_m, u.agent.tcp_pose.p[0].numpy(), atol=1e-6)
    np.testing.assert_allclose(snap.obj_pos_m, u.obj.pose.p[0].numpy(), atol=1e-6)
    np.testing.assert_allclose(snap.qpos_rad, u.agent.robot.get_qpos()[0, :6].numpy(), atol=1e-6)
    np.testing.assert_allclose(state_vectors_from_obs(obs)[0], snap.state_vector())


def test_obs_snapshot_agrees_with_the_runners_snapshot_mid_grasp(episodes, env):
    # replay a demo into the grasp: the training-side mapping (from the obs dict) and the
    # runner's (from the env) give the same state and the same holding flag
    from movebench.evaluation.snapshot import snapshot_from_env

    ep = episodes[1]
    obs, _ = env.reset(seed=ep.seed)
    held = 0
    for t, a in enumerate(ep.actions):
        mine, runner = snapshot_from_obs(obs, t, env.unwrapped.instruction), snapshot_from_env(env, t)
        np.testing.assert_allclose(mine.state_vector(), runner.state_vector(), atol=1e-6)
        assert mine.holding == runner.holding
        held += mine.holding
        obs, *_ = env.step(a.astype(np.float32))
    assert held > 0  # the replay reached the grasp


def test_dataset_pairs_are_next_actions_padded_with_hold_rows(episodes):
    ds = build_dataset(episodes, SMALL)
    T = [len(ep.actions) for ep in episodes]
    assert ds.feats.shape == (sum(T), SMALL.feature_dim) and ds.chunks.shape == (sum(T), 16, 7)
    a = episodes[1].actions
    c = ds.chunks[ds.episode == 1]
    np.testing.assert_array_equal(c[0], a[:16])
    np.testing.assert_array_equal(c[len(a) - 16], a[-16:])
    last = c[-1]  # only its first row is real
    np.testing.assert_array_equal(last[0], a[-1])
    np.testing.assert_array_equal(last[1:, :6], 0.0)
    np.testing.assert_array_equal(last[1:, 6], a[-1, 6])


@settings(max_examples=40, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(1, 30), st.just(7)), elements=st.floats(-1, 1)),
       st.integers(1, 20))
def test_chunk_targets_shift_and_pad(actions, T):
    c = chunk_targets(actions, T)
    n = len(actions)
    assert c.shape == (n, T, 7)
    for t in range(n):
        for i in range(T):
            if t + i < n:
                np.testing.assert_array_equal(c[t, i], actions[t + i])
            else:
                np.testing.assert_array_equal(c[t, i, :6], 0.0)
                assert c[t, i, 6] == actions[-1, 6]


def test_validation_split_is_by_episode_and_seeded():
    tr, va = split_episodes(50, 0.2, seed=7)
    assert len(va) == 10 and len(tr) == 40 and not set(tr) & set(va)
    assert np.array_equal(va, split_episodes(50, 0.2, seed=7)[1])
    assert not np.array_equal(va, split_episodes(50, 0.2, seed=8)[1])
    with pytest.raises(ValueError, match="val_fraction"):
        split_episodes(10, 1.0, seed=0)


# ----------------------------------------------------------------- features

@settings(max_examples=60, deadline=None)
@given(arrays(np.float64, (3,), elements=st.floats(-3.1, 3.1)))
def test_axis_angle_to_matrix_matches_scipy(rotvec):
    np.testing.assert_allclose(axis_angle_to_matrix(rotvec)[0], Rotation.from_rotvec(rotvec).as_matrix(), atol=1e-12)


def test_features_are_continuous_across_the_axis_angle_flip_and_quaternion_sign():
    # a top-down TCP sits at |angle| ~ pi: rotvecs pi*(1, 0, 0) and -pi*(1, 0, 0) are one rotation
    s = np.zeros((2, 26))
    s[:, 0:3] = [0.0, 0.0, 0.2]
    s[0, 3:6], s[1, 3:6] = [np.pi, 0, 0], [-np.pi, 0, 0]
    q = Rotation.from_euler("z", 0.7).as_quat()  # xyzw
    s[0, 16:20] = [q[3], *q[:3]]
    s[1, 16:20] = [-q[3], *(-q[:3])]
    f = features(s, np.array([0, 0]), SMALL)
    np.testing.assert_allclose(f[0], f[1], atol=1e-12)
    names = feature_names(SMALL)
    assert f[0, names.index("sin(1*obj_yaw)")] == pytest.approx(np.sin(0.7))


def test_velocity_is_not_an_input_unless_asked():
    s = np.zeros((1, 26))
    s[0, 3:6] = [np.pi, 0, 0]
    s[0, 16] = 1.0
    moving = s.copy()
    moving[0, STATE_LAYOUT["obj_vel_reported_mps"]] = [0.05, -0.02, 0.0]
    np.testing.assert_array_equal(features(s, [0], SMALL), features(moving, [0], SMALL))
    with_v = BCConfig(use_velocity=True)
    assert not np.array_equal(features(s, [0], with_v), features(moving, [0], with_v))


@settings(max_examples=30, deadline=None)
@given(arrays(np.float64, (2,), elements=st.floats(-0.3, 0.3)), arrays(np.float64, (6,), elements=st.floats(-1, 1)))
def test_default_features_are_invariant_to_a_planar_shift(shift, qpos):
    # the oracle's decisions depend on relative positions; so do the default inputs
    rng = np.random.default_rng(0)
    s = rng.uniform(-0.2, 0.2, (1, 26))
    s[0, 16:20] = [1.0, 0.0, 0.0, 0.0]
    moved = s.copy()
    for sl in ("tcp_pos_m", "obj_pos_m"):
        moved[0, STATE_LAYOUT[sl].start:STATE_LAYOUT[sl].start + 2] += shift
    moved[0, STATE_LAYOUT["qpos_rad"]] = qpos  # another arm pose reaching the shifted TCP
    np.testing.assert_allclose(features(s, [1], SMALL), features(moved, [1], SMALL), atol=1e-12)
    absolute = BCConfig(absolute_position=True)
    diff = features(s, [1], absolute) - features(moved, [1], absolute)
    names = feature_names(absolute)
    np.testing.assert_allclose(diff[0, names.index("tcp_x_m")], -shift[0], atol=1e-12)


def test_bad_inputs_are_refused_with_the_argument_named():
    with pytest.raises(ValueError, match="states"):
        features(np.zeros((3, 25)), None, SMALL)
    with pytest.raises(ValueError, match="object_index"):
        features(np.zeros((1, 26)), None, SMALL)
    with pytest.raises(ValueError, match="instruction"):
        object_index_of("Pick up the banana.")
    with pytest.raises(ValueError, match="latent_dim"):
        BCConfig(latent_dim=0)
    with pytest.raises(ValueError, match="actions"):
        chunk_targets(np.zeros((4, 6)), 16)


# ------------------------------------------------------------------ training

def test_model_overfits_a_tiny_dataset(trained, episodes):
    policy, history, _ = trained
    first, last = history[0]["recon"], history[-1]["recon"]
    assert last < first / 20, (first, last)
    # the deterministic chunk (z = 0) reproduces the demonstrations' next 16 actions far
    # better than the best constant chunk (the per-row, per-column mean of the targets)
    pred, target = [], []
    for ep in episodes:
        chunks = chunk_targets(ep.actions, 16)
        for t in range(len(ep.actions)):
            pred.append(policy.predict_chunk(_snapshot_from_state(ep.states[t], t, ep.instruction))[:, :3])
            target.append(chunks[t, :, :3])
    pred, target = np.array(pred), np.array(target)
    rmse_mm = float(np.sqrt(np.mean((pred - target) ** 2))) * 1e3
    const_mm = float(np.sqrt(np.mean((target - target.mean(0)) ** 2))) * 1e3
    assert rmse_mm < 0.45 * const_mm, (rmse_mm, const_mm)


def test_training_is_seeded(episodes):
    tc = TrainConfig(epochs=3, batch_size=16, val_fraction=0.0, seed=11)
    h1 = train_policy(episodes, SMALL, tc, log=None).history
    h2 = train_policy(episodes, SMALL, tc, log=None).history
    assert [r["loss"] for r in h1] == [r["loss"] for r in h2]


def test_early_snapshot_is_the_weak_policy_of_the_run(trained, episodes):
    policy, history, snapshots = trained
    assert list(snapshots) == [5]
    weak = snapshots[5]
    snap = _snapshot_from_state(episodes[0].states[3], 3, episodes[0].instruction)
    assert weak.sample_chunks(snap, 2, np.random.default_rng(0)).shape == (2, 16, 7)
    assert not np.allclose(weak.predict_chunk(snap), policy.predict_chunk(snap))


# ------------------------------------------------------------------- policy

def test_loaded_policy_returns_valid_chunks_for_a_live_snapshot(trained, env, tmp_path):
    policy, _, _ = trained
    policy.save(tmp_path / "p")
    loaded = BCChunkPolicy.load(tmp_path / "p")
    assert isinstance(loaded, StochasticChunkPolicy) and loaded.chunk_size == 16
    obs, _ = env.reset(seed=5)
    snap = snapshot_from_obs(obs, 0, env.unwrapped.instruction)
    chunk = check_chunk(loaded.predict_chunk(snap), 16)
    assert np.all(np.abs(chunk[:, 6]) <= 1.0)
    assert np.all(np.abs(chunk[:, :3]) < 0.05)  # m/step: within the controller's 1 m/s * dt clip
    # one executed step: the env accepts it
    env.step(chunk[0].astype(np.float32))


def test_save_load_round_trip_gives_identical_chunks(trained, episodes, tmp_path):
    policy, _, _ = trained
    loaded = BCChunkPolicy.load(policy.save(tmp_path / "p"))
    snap = _snapshot_from_state(episodes[1].states[4], 4, episodes[1].instruction)
    np.testing.assert_array_equal(policy.predict_chunk(snap), loaded.predict_chunk(snap))
    a = policy.sample_chunks(snap, 4, np.random.default_rng(9))
    b = loaded.sample_chunks(snap, 4, np.random.default_rng(9))
    np.testing.assert_array_equal(a, b)
    assert loaded.metadata["train_config"]["epochs"] == 600


def test_predict_is_deterministic_and_samples_differ(trained, episodes):
    policy, _, _ = trained
    snap = _snapshot_from_state(episodes[0].states[2], 2, episodes[0].instruction)
    np.testing.assert_array_equal(policy.predict_chunk(snap), policy.predict_chunk(snap))
    s = policy.sample_chunks(snap, 5, np.random.default_rng(0))
    assert s.shape == (5, 16, 7) and np.all(np.isfinite(s)) and np.all(np.abs(s[..., 6]) <= 1)
    assert np.ptp(s[..., :3], axis=0).max() > 0  # distinct draws
    with pytest.raises(ValueError, match="rng"):
        policy.sample_chunks(snap, 2, 0)


def test_mismatched_or_corrupt_checkpoints_are_refused(trained, tmp_path):
    policy, _, _ = trained
    good = policy.save(tmp_path / "good")

    def copy(name):
        d = tmp_path / name
        d.mkdir()
        for f in good.iterdir():
            (d / f.name).write_bytes(f.read_bytes())
        return d

    d = copy("wider")  # config says another width than the weights have
    meta = json.loads((d / "policy.json").read_text())
    meta["config"]["hidden_dim"] = 256
    (d / "policy.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="shape"):
        BCChunkPolicy.load(d)

    d = copy("truncated")
    raw = (d / "model.pt").read_bytes()
    (d / "model.pt").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(CheckpointError, match="unreadable"):
        BCChunkPolicy.load(d)

    d = copy("pickle")  # an arbitrary pickled object is never unpickled
    torch.save({"x": argparse.Namespace(a=1)}, d / "model.pt")
    with pytest.raises(CheckpointError, match="unreadable"):
        BCChunkPolicy.load(d)

    d = copy("stats")
    meta = json.loads((d / "policy.json").read_text())
    meta["stats"]["feature_mean"] = meta["stats"]["feature_mean"][:-1]
    (d / "policy.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="feature_mean"):
        BCChunkPolicy.load(d)

    d = copy("format")
    meta = json.loads((d / "policy.json").read_text())
    meta["format"] = "something-else"
    (d / "policy.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="format"):
        BCChunkPolicy.load(d)

    d = copy("missing")
    (d / "model.pt").unlink()
    with pytest.raises(CheckpointError, match="missing model.pt"):
        BCChunkPolicy.load(d)


# ---------------------------------------------------------------------- CLI

def test_train_cli_writes_policy_curve_and_summary(demo_dir, tmp_path):
    out = tmp_path / "run"
    rc = main(["--demos", str(demo_dir), "--out", str(out), "--epochs", "3", "--batch-size", "16",
               "--hidden-dim", "64", "--latent-dim", "2", "--val-fraction", "0.5", "--quiet",
               "--eval-envs", "Static", "--eval-seeds", "1"])
    assert rc == 0
    lines = (out / "training_curve.csv").read_text().strip().splitlines()
    assert len(lines) == 1 + 3 and lines[0].startswith("epoch,")
    assert (out / "training_curve.png").stat().st_size > 1000
    summary = json.loads((out / "train_summary.json").read_text())
    assert summary["train_episodes"] == 1 and summary["val_episodes"] == 1
    assert np.isfinite(summary["final"]["val_recon"]) and summary["train_wall_s"] > 0
    assert BCChunkPolicy.load(out / "policy").config.hidden_dim == 64
    assert BCChunkPolicy.load(out / "policy_weak").metadata["epoch"] == 1  # epochs // 10, at least 1
    assert summary["weak_policy"]["epoch"] == 1
    (ep,) = summary["evaluation"]["envs"][ENV_ID]["episodes"]  # one closed-loop rollout, seed 0
    assert ep["seed"] == 0 and 1 <= ep["steps"] <= 200 and ep["policy_calls"] >= ep["steps"] // 10


def test_add_parser_hooks_into_a_subcommand_parser(demo_dir):
    parser = argparse.ArgumentParser(prog="movebench")
    sub = parser.add_subparsers(dest="command")
    add_parser(sub)
    args = parser.parse_args(["train", "--demos", str(demo_dir), "--out", "x", "--chunk-size", "16"])
    assert args.command == "train" and args.chunk_size == 16 and args.threads == 1
    with pytest.raises(SystemExit, match="neither"):
        main(["--demos", str(demo_dir / "nope"), "--out", "x"])


def _snapshot_from_state(s, tick, instruction):
    from movebench.policies.base import Snapshot

    L = STATE_LAYOUT
    return Snapshot(tick=tick, tcp_pos_m=s[L["tcp_pos_m"]], tcp_axis_angle_rad=s[L["tcp_axis_angle_rad"]],
                    gripper_width_m=float(s[L["gripper_width_m"]][0]), qpos_rad=s[L["qpos_rad"]],
                    obj_pos_m=s[L["obj_pos_m"]], obj_quat_wxyz=s[L["obj_quat_wxyz"]],
                    obj_vel_reported_mps=s[L["obj_vel_reported_mps"]], instruction=instruction)
