"""The flow-matching chunk policy and its training (movebench.policies.flow, movebench.policies.flow_training)."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from movebench.cli.train import main
from movebench.policies.base import STATE_LAYOUT, Snapshot, StochasticChunkPolicy
from movebench.policies.bc import BCChunkPolicy, CheckpointError
from movebench.policies.flow import FLOW_CHECKPOINT_FORMAT, FlowChunkPolicy, FlowConfig
from movebench.policies.flow_head import FlowHead, has_flow_head
from movebench.policies.flow_training import FlowTrainConfig, TrainStateError, train_flow_policy
from movebench.policies.training import chunk_targets, load_episodes

pytestmark = pytest.mark.sim

ENV_ID = "MoveBench-Static-v1"
SMALL = FlowConfig(hidden_dim=128, blocks=2, obs_layers=1, time_embed_dim=32, flow_steps=4)


@pytest.fixture(scope="module")
def demo_dir(make_demo_dir):
    return make_demo_dir([ENV_ID], 3)


@pytest.fixture(scope="module")
def episodes(demo_dir):
    return load_episodes([demo_dir])


@pytest.fixture(scope="module")
def trained(episodes):
    """A small flow policy fitted to the three real episodes, with its history."""
    tc = FlowTrainConfig(epochs=300, batch_size=16, lr=3e-3, weight_decay=0.0, val_fraction=0.0, seed=2)
    r = train_flow_policy(episodes, SMALL, tc, snapshot_epochs=[3], log=None)
    return r.policy, r.history, r.snapshots


def _snapshot(s: np.ndarray, tick: int, instruction: str) -> Snapshot:
    L = STATE_LAYOUT
    return Snapshot(tick=tick, tcp_pos_m=s[L["tcp_pos_m"]], tcp_axis_angle_rad=s[L["tcp_axis_angle_rad"]],
                    gripper_width_m=float(s[L["gripper_width_m"]][0]), qpos_rad=s[L["qpos_rad"]],
                    obj_pos_m=s[L["obj_pos_m"]], obj_quat_wxyz=s[L["obj_quat_wxyz"]],
                    obj_vel_reported_mps=s[L["obj_vel_reported_mps"]], instruction=instruction)


# ------------------------------------------------------------------ training

def test_training_reduces_the_loss_and_the_sampled_chunks_fit_the_demonstrations(trained, episodes):
    policy, history, snapshots = trained
    assert history[-1]["loss"] < history[0]["loss"] / 4, (history[0]["loss"], history[-1]["loss"])
    assert np.isnan(history[-1]["val_loss"])  # no validation split asked for
    # chunks *sampled* by the policy (4 Euler steps from noise) are closer to the
    # demonstrations' next 16 actions than the best constant chunk (per-row, per-column
    # mean of the targets) and than the same run's policy after 3 epochs
    def rmse_mm(p):
        pred, target = [], []
        p.reset(0)
        for ep in episodes:
            chunks = chunk_targets(ep.actions, 16)
            for t in range(len(ep.actions)):
                pred.append(p.predict_chunk(_snapshot(ep.states[t], t, ep.instruction))[:, :3])
                target.append(chunks[t, :, :3])
        pred, target = np.array(pred), np.array(target)
        const = float(np.sqrt(np.mean((target - target.mean(0)) ** 2))) * 1e3
        return float(np.sqrt(np.mean((pred - target) ** 2))) * 1e3, const

    fitted, const = rmse_mm(policy)
    early, _ = rmse_mm(snapshots[3])
    print(f"loss {history[0]['loss']:.3f} -> {history[-1]['loss']:.3f}; sampled-chunk RMSE {fitted:.2f} mm/step, "
          f"constant chunk {const:.2f}, after 3 epochs {early:.2f}")
    assert fitted < 0.9 * const and fitted < 0.7 * early, (fitted, const, early)


def test_training_is_seeded(episodes):
    tc = FlowTrainConfig(epochs=2, batch_size=16, val_fraction=0.34, seed=5)
    h1 = train_flow_policy(episodes, SMALL, tc, log=None).history
    h2 = train_flow_policy(episodes, SMALL, tc, log=None).history
    assert [(r["loss"], r["val_loss"]) for r in h1] == [(r["loss"], r["val_loss"]) for r in h2]
    h3 = train_flow_policy(episodes, SMALL, FlowTrainConfig(epochs=2, batch_size=16, val_fraction=0.34, seed=6),
                           log=None).history
    assert h3[0]["loss"] != h1[0]["loss"]


# ------------------------------------------------------------------ sampling

class _Stop(Exception):
    pass


def _same_weights(a: torch.nn.Module, b: torch.nn.Module) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


def test_an_interrupted_training_resumes_to_the_uninterrupted_result(episodes, tmp_path):
    tc = FlowTrainConfig(epochs=4, batch_size=16, val_fraction=0.34, seed=3)
    full = train_flow_policy(episodes, SMALL, tc, snapshot_epochs=[1], log=None)
    state = tmp_path / "train_state.pt"

    def stop_after_epoch_2(msg: str) -> None:
        if msg.startswith("epoch    2"):
            raise _Stop

    with pytest.raises(_Stop):
        train_flow_policy(episodes, SMALL, tc, snapshot_epochs=[1], state_path=state, log=stop_after_epoch_2)
    msgs: list[str] = []
    resumed = train_flow_policy(episodes, SMALL, tc, snapshot_epochs=[1], state_path=state, log=msgs.append)
    assert any(m.endswith("after epoch 2 of 4") for m in msgs), msgs
    assert not any(m.startswith(("epoch    1", "epoch    2")) for m in msgs)  # epochs 1-2 were not re-run

    def drop_time(h):
        return [{k: v for k, v in row.items() if k != "wall_s"} for row in h]

    assert drop_time(resumed.history) == drop_time(full.history)
    assert _same_weights(resumed.policy.model, full.policy.model)
    assert _same_weights(resumed.snapshots[1].model, full.snapshots[1].model)
    assert not _same_weights(resumed.snapshots[1].model, full.policy.model)
    # a state written by another run (here: another epoch count, so another schedule) is refused
    with pytest.raises(TrainStateError, match="differs in train_config"):
        train_flow_policy(episodes, SMALL, FlowTrainConfig(epochs=5, batch_size=16, val_fraction=0.34, seed=3),
                          snapshot_epochs=[1], state_path=state, log=None)
    state.write_bytes(b"not a state")
    with pytest.raises(TrainStateError, match="not a readable training state"):
        train_flow_policy(episodes, SMALL, tc, state_path=state, log=None)


def test_sampling_is_deterministic_under_a_seed_and_seeds_differ(trained, episodes):
    policy, _, _ = trained
    ep = episodes[0]
    snaps = [_snapshot(ep.states[t], t, ep.instruction) for t in (0, 5, 9)]

    def episode(seed):
        policy.reset(seed)
        return np.stack([policy.predict_chunk(s) for s in snaps])

    a, b, c = episode(11), episode(11), episode(12)
    np.testing.assert_array_equal(a, b)  # bit for bit
    assert not np.array_equal(a, c)
    assert np.all(np.abs(a[..., 6]) <= 1.0)
    s1 = policy.sample_chunks(snaps[1], 4, np.random.default_rng(3))
    s2 = policy.sample_chunks(snaps[1], 4, np.random.default_rng(3))
    np.testing.assert_array_equal(s1, s2)
    assert s1.shape == (4, 16, 7) and np.ptp(s1[..., :3], axis=0).max() > 0  # distinct draws
    assert not np.array_equal(s1, policy.sample_chunks(snaps[1], 4, np.random.default_rng(4)))
    with pytest.raises(ValueError, match="rng"):
        policy.sample_chunks(snaps[1], 2, 3)
    with pytest.raises(ValueError, match="n: expected"):
        policy.sample_chunks(snaps[1], 0, np.random.default_rng(0))


def test_noise_scale_zero_samples_one_chunk_per_observation(trained, episodes):
    policy, _, _ = trained
    ep = episodes[0]
    snap = _snapshot(ep.states[6], 6, ep.instruction)
    assert policy.noise_scale == 1.0  # the default: the reference's sampler
    try:
        policy.noise_scale = 0.0
        policy.reset(1)
        a = policy.predict_chunk(snap)
        policy.reset(2)
        np.testing.assert_array_equal(a, policy.predict_chunk(snap))  # no draw left in the chunk
        assert not policy.noise(3, np.random.default_rng(0)).any()
        policy.noise_scale = 0.5
        half = policy.noise(1, np.random.default_rng(4))
    finally:
        policy.noise_scale = 1.0
    np.testing.assert_allclose(half.numpy(), 0.5 * policy.noise(1, np.random.default_rng(4)).numpy())
    with pytest.raises(ValueError, match="noise_scale"):
        FlowConfig(noise_scale=-0.1)


def test_predict_chunk_is_the_euler_flow_of_the_velocity_hook(trained, episodes):
    # the RTC hook reproduces predict_chunk: same noise draw, same velocity, same grid
    policy, _, _ = trained
    ep = episodes[1]
    snap = _snapshot(ep.states[4], 4, ep.instruction)
    policy.reset(7)
    chunk = policy.predict_chunk(snap)
    policy.reset(7)
    x = policy.noise(1)
    ctx = policy.flow_context(snap)
    for t in policy.time_grid():
        x = x + (1.0 / policy.flow_steps) * policy.velocity(x, t, ctx).detach()
    np.testing.assert_array_equal(policy.from_model_space(x)[0], chunk)
    assert policy.time_grid() == [0.0, 0.25, 0.5, 0.75]
    # the velocity is differentiable in x (what RTC's guidance back-propagates through)
    xg = policy.noise(1, np.random.default_rng(0)).requires_grad_(True)
    (g,) = torch.autograd.grad(policy.velocity(xg, 0.5, ctx).sum(), xg)
    assert g.shape == (1, 16, 7) and torch.isfinite(g).all() and g.abs().sum() > 0
    # model space: motion columns normalised, gripper as is; round trip
    a = policy.sample_chunks(snap, 2, np.random.default_rng(1))
    np.testing.assert_allclose(policy.from_model_space(policy.to_model_space(a)), a, rtol=1e-6, atol=1e-9)


def test_the_flow_policy_is_a_stochastic_policy_with_a_flow_head(trained):
    policy, _, _ = trained
    assert isinstance(policy, StochasticChunkPolicy) and isinstance(policy, FlowHead) and has_flow_head(policy)
    shipped = BCChunkPolicy.load("checkpoints/bc_movebench")
    assert not has_flow_head(shipped)


# ---------------------------------------------------------------- checkpoint

def test_save_load_round_trip_and_bc_spec_loads_the_flow_checkpoint(trained, episodes, tmp_path):
    policy, _, _ = trained
    folder = policy.save(tmp_path / "p")
    assert json.loads((folder / "policy.json").read_text())["format"] == FLOW_CHECKPOINT_FORMAT
    for loaded in (FlowChunkPolicy.load(folder), BCChunkPolicy.load(folder)):  # bc:PATH reads either arch
        assert isinstance(loaded, FlowChunkPolicy) and loaded.config == SMALL
        snap = _snapshot(episodes[2].states[3], 3, episodes[2].instruction)
        policy.reset(4)
        loaded.reset(4)
        np.testing.assert_array_equal(policy.predict_chunk(snap), loaded.predict_chunk(snap))
        np.testing.assert_array_equal(policy.sample_chunks(snap, 3, np.random.default_rng(9)),
                                      loaded.sample_chunks(snap, 3, np.random.default_rng(9)))


def test_corrupt_flow_checkpoints_are_refused(trained, tmp_path):
    policy, _, _ = trained
    good = policy.save(tmp_path / "good")

    def edited(name, edit):
        d = tmp_path / name
        d.mkdir()
        for f in good.iterdir():
            (d / f.name).write_bytes(f.read_bytes())
        meta = json.loads((d / "policy.json").read_text())
        edit(meta)
        (d / "policy.json").write_text(json.dumps(meta))
        return d

    wider = edited("wider", lambda m: m["config"].update(hidden_dim=256))
    with pytest.raises(CheckpointError, match="shape"):
        FlowChunkPolicy.load(wider)
    unknown = edited("unknown", lambda m: m["config"].update(latent_dim=4))
    with pytest.raises(CheckpointError, match="unknown keys"):
        FlowChunkPolicy.load(unknown)
    other = edited("other", lambda m: m.update(format="movebench-bc-v1"))
    with pytest.raises(CheckpointError, match="format"):
        FlowChunkPolicy.load(other)
    nowhere = edited("nowhere", lambda m: m.update(format="something-else"))
    with pytest.raises(CheckpointError, match="movebench-bc-v1.*movebench-flow-v1"):
        BCChunkPolicy.load(nowhere)
    with pytest.raises(ValueError, match="flow_steps"):
        FlowConfig(flow_steps=0)
    with pytest.raises(ValueError, match="time_embed_dim"):
        FlowConfig(time_embed_dim=15)


# ---------------------------------------------------------------------- CLI

def test_train_cli_arch_flow_writes_policy_curve_and_summary(demo_dir, tmp_path):
    out = tmp_path / "run"
    args = ["--arch", "flow", "--demos", str(demo_dir), "--out", str(out), "--epochs", "3", "--batch-size", "16",
            "--hidden-dim", "32", "--blocks", "1", "--flow-steps", "3", "--noise-scale", "0.5",
            "--val-fraction", "0.34", "--quiet"]
    rc = main(args)
    assert rc == 0
    lines = (out / "training_curve.csv").read_text().strip().splitlines()
    assert len(lines) == 1 + 3
    assert lines[0] == "epoch,loss,val_loss,val_xyz_rmse_mm,val_gripper_mae,wall_s"
    assert (out / "training_curve.png").stat().st_size > 1000
    summary = json.loads((out / "train_summary.json").read_text())
    assert summary["arch"] == "flow" and summary["config"]["flow_steps"] == 3 and summary["train_episodes"] == 2
    assert np.isfinite(summary["final"]["val_xyz_rmse_mm"]) and summary["train_wall_s"] > 0
    policy = BCChunkPolicy.load(out / "policy")
    assert isinstance(policy, FlowChunkPolicy) and policy.config.hidden_dim == 32 and policy.flow_steps == 3
    assert policy.noise_scale == 0.5
    assert FlowChunkPolicy.load(out / "policy_weak").metadata["epoch"] == 1
    assert (out / "train_state.pt").is_file()
    # the same command again resumes after its last epoch: no training, the same policy
    first = (out / "policy" / "model.pt").read_bytes()
    assert main(args) == 0
    assert (out / "policy" / "model.pt").read_bytes() == first
    with pytest.raises(SystemExit, match=r"train_state.pt: written by another training run \(differs in train_config\)"):
        main([*args[:args.index("--epochs") + 1], "4", *args[args.index("--epochs") + 2:]])


def test_train_cli_refuses_flags_of_the_other_arch(demo_dir):
    with pytest.raises(SystemExit, match="--latent-dim: only for --arch bc"):
        main(["--arch", "flow", "--demos", str(demo_dir), "--out", "x", "--latent-dim", "4"])
    with pytest.raises(SystemExit, match="--flow-steps: only for --arch flow"):
        main(["--demos", str(demo_dir), "--out", "x", "--flow-steps", "4"])
    with pytest.raises(SystemExit, match="--flow-steps: expected an int >= 1"):
        main(["--arch", "flow", "--demos", str(demo_dir), "--out", "x", "--flow-steps", "0"])
