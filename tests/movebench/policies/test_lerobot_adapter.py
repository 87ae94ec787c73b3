"""LeRobot adapter (movebench.policies.lerobot_): real tiny LeRobot policies, saved and reloaded.

Tests that need lerobot (the optional extra ``ppc-opt[lerobot]``) skip when it is not
importable; path and state-mapping checks need no lerobot and always run. Each
checkpoint is a randomly initialised LeRobot policy built here with small dimensions and
saved with LeRobot's own ``save_pretrained`` (weights, config, processor pipelines with
non-trivial data-set statistics), then loaded back through the adapter.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from movebench.policies.base import (
    STATE_LAYOUT,
    ChunkPolicy,
    Snapshot,
    StochasticChunkPolicy,
    check_chunk,
    check_chunks,
)
from movebench.policies.lerobot_ import (
    LeRobotCheckpointError,
    LeRobotChunkPolicy,
    StochasticLeRobotChunkPolicy,
    resolve_checkpoint_dir,
    state_extractor,
)

#: A 7-D robot-only observation.state.
ROBOT_KEYS = ("tcp_pos_m", "tcp_axis_angle_rad", "gripper_width_m")
IMG_HW = (24, 32)


def snapshot(tick: int = 0, *, shift: float = 0.0, images=None, instruction="Pick up the cube.") -> Snapshot:
    return Snapshot(tick=tick, tcp_pos_m=[0.1 + shift, -0.05, 0.3], tcp_axis_angle_rad=[3.1, 0.0, 0.1],
                    gripper_width_m=0.08, qpos_rad=[0.0, 0.2, -0.4, 0.0, 1.1, 0.0],
                    obj_pos_m=[0.2, 0.1 - shift, 0.02], obj_quat_wxyz=[1.0, 0.0, 0.0, 0.0],
                    obj_vel_reported_mps=[0.0, -0.05, 0.0], instruction=instruction, images=images)


def camera(seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (*IMG_HW, 3), dtype=np.uint8)


# ------------------------------------------------------------ no lerobot needed


@pytest.mark.parametrize("bad, match", [
    ("lerobot/smolvla_base", "does not exist on disk"),
    ("hf://lerobot/act_aloha", "is a URL"),
    ("https://huggingface.co/lerobot/pi0", "is a URL"),
    (42, "expected a local checkpoint folder"),
])
def test_non_local_paths_are_refused(bad, match):
    with pytest.raises(LeRobotCheckpointError, match=match):
        resolve_checkpoint_dir(bad)


def test_incomplete_folders_are_refused(tmp_path):
    f = tmp_path / "model.safetensors"
    f.write_bytes(b"")
    with pytest.raises(LeRobotCheckpointError, match="got the file"):
        resolve_checkpoint_dir(f)
    with pytest.raises(LeRobotCheckpointError, match="missing config.json"):
        resolve_checkpoint_dir(tmp_path)
    (tmp_path / "config.json").write_text("{}")
    with pytest.raises(LeRobotCheckpointError, match="no policy_preprocessor.json"):
        resolve_checkpoint_dir(tmp_path)
    (tmp_path / "policy_preprocessor.json").write_text("{}")
    (tmp_path / "policy_postprocessor.json").write_text("{}")
    assert resolve_checkpoint_dir(tmp_path) == tmp_path
    # a training checkpoint folder points into its pretrained_model/
    run = tmp_path / "run"
    (run / "pretrained_model").mkdir(parents=True)
    for name in ("config.json", "model.safetensors", "policy_preprocessor.json", "policy_postprocessor.json"):
        (run / "pretrained_model" / name).write_text("{}")
    assert resolve_checkpoint_dir(run) == run / "pretrained_model"


@settings(max_examples=40, deadline=None)
@given(st.lists(st.sampled_from(list(STATE_LAYOUT)), min_size=1, max_size=8, unique=True),
       st.floats(-0.3, 0.3))
def test_state_mapping_concatenates_the_named_slices(keys, shift):
    obs = snapshot(shift=shift)
    dim = sum(STATE_LAYOUT[k].stop - STATE_LAYOUT[k].start for k in keys)
    got = state_extractor(keys, "observation.state", dim)(obs)
    want = np.concatenate([obs.state_vector()[STATE_LAYOUT[k]] for k in keys])
    assert got.dtype == np.float32 and got.shape == (dim,)
    np.testing.assert_array_equal(got, want.astype(np.float32))


def test_state_mapping_errors_name_the_feature():
    with pytest.raises(LeRobotCheckpointError, match=r"observation.state: the policy expects 6 values .* gives 7"):
        state_extractor(ROBOT_KEYS, "observation.state", 6)
    with pytest.raises(LeRobotCheckpointError, match="unknown state names \\['tcp_vel'\\]"):
        state_extractor(("tcp_pos_m", "tcp_vel"), "observation.state", 6)
    with pytest.raises(LeRobotCheckpointError, match="sequence of STATE_LAYOUT names or a callable"):
        state_extractor("tcp_pos_m", "observation.state", 3)
    bad = state_extractor(lambda o: o.tcp_pos_m, "observation.environment_state", 4)
    with pytest.raises(LeRobotCheckpointError, match=r"observation.environment_state: .*shape \(3,\).*\(4,\)"):
        bad(snapshot())


# --------------------------------------------------------- real LeRobot policies


@pytest.fixture(scope="module")
def lr():
    """The lerobot modules the tests build checkpoints with (skip without the extra)."""
    pytest.importorskip("lerobot", reason="optional extra ppc-opt[lerobot] not installed")
    import torch
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors

    return dict(torch=torch, FeatureType=FeatureType, PolicyFeature=PolicyFeature, ACTConfig=ACTConfig,
                DiffusionConfig=DiffusionConfig, get_policy_class=get_policy_class,
                make_pre_post_processors=make_pre_post_processors)


def _stats(lr, features, seed):
    """Non-trivial data-set statistics (mean/std and min/max) for every feature."""
    g = lr["torch"].Generator().manual_seed(seed)
    torch = lr["torch"]
    out = {}
    for name, f in features.items():
        shape = (3, 1, 1) if f.type is lr["FeatureType"].VISUAL else f.shape
        lo = -1.0 - torch.rand(shape, generator=g)
        out[name] = {"mean": 0.5 * torch.randn(shape, generator=g), "std": 0.2 + torch.rand(shape, generator=g),
                     "min": lo, "max": lo + 1.0 + torch.rand(shape, generator=g)}
    return out


def _save(lr, path, cfg, seed=0):
    """Build a random policy from ``cfg``, save it with its processors; return (policy, pre, post)."""
    torch = lr["torch"]
    torch.manual_seed(seed)
    policy = lr["get_policy_class"](cfg.type)(cfg).eval()
    pre, post = lr["make_pre_post_processors"](
        cfg, dataset_stats=_stats(lr, {**cfg.input_features, **cfg.output_features}, seed))
    policy.save_pretrained(path)
    pre.save_pretrained(path)
    post.save_pretrained(path)
    return policy, pre, post


def _features(lr, **dims):
    F, P = lr["FeatureType"], lr["PolicyFeature"]
    feats = {}
    if "state" in dims:
        feats["observation.state"] = P(F.STATE, (dims["state"],))
    if "env" in dims:
        feats["observation.environment_state"] = P(F.ENV, (dims["env"],))
    for cam in dims.get("cameras", ()):
        feats[f"observation.images.{cam}"] = P(F.VISUAL, (3, *IMG_HW))
    return feats, {"action": P(F.ACTION, (dims.get("action", 7),))}


def _act_config(lr, inputs, outputs):
    return lr["ACTConfig"](input_features=inputs, output_features=outputs, device="cpu", chunk_size=8,
                           n_action_steps=8, dim_model=32, n_heads=2, dim_feedforward=64, n_encoder_layers=1,
                           n_decoder_layers=1, n_vae_encoder_layers=1, latent_dim=8,
                           pretrained_backbone_weights=None)


@pytest.fixture(scope="module")
def act_ckpt(lr, tmp_path_factory):
    """ACT on the 26-D state and the 13-D object block as environment state."""
    path = tmp_path_factory.mktemp("act")
    policy, pre, post = _save(lr, path, _act_config(lr, *_features(lr, state=26, env=13)))
    return path, policy, pre, post


@pytest.fixture(scope="module")
def act_image_ckpt(lr, tmp_path_factory):
    """ACT on a 7-D robot state and one camera (random ResNet-18 backbone)."""
    path = tmp_path_factory.mktemp("act_img")
    _save(lr, path, _act_config(lr, *_features(lr, state=7, cameras=("overhead",))), seed=1)
    return path


@pytest.fixture(scope="module")
def diffusion_ckpt(lr, tmp_path_factory):
    """Diffusion (DDPM sampler: noise at every step) with two observation steps."""
    path = tmp_path_factory.mktemp("diffusion")
    inputs, outputs = _features(lr, state=26, env=13)
    cfg = lr["DiffusionConfig"](input_features=inputs, output_features=outputs, device="cpu", n_obs_steps=2,
                                horizon=16, n_action_steps=8, down_dims=(16, 32), diffusion_step_embed_dim=16,
                                kernel_size=3, n_groups=4, num_train_timesteps=10, noise_scheduler_type="DDPM",
                                num_inference_steps=4)
    _save(lr, path, cfg, seed=2)
    return path


def load(path, **kw):
    return LeRobotChunkPolicy.from_pretrained(path, **kw)


def test_act_loads_as_a_deterministic_chunk_policy(act_ckpt):
    policy = load(act_ckpt[0])
    assert type(policy) is LeRobotChunkPolicy and policy.policy_type == "act"
    assert isinstance(policy, ChunkPolicy) and not isinstance(policy, StochasticChunkPolicy)
    assert policy.chunk_size == policy.native_chunk_size == 8
    assert policy.input_features == {"observation.state": (26,), "observation.environment_state": (13,)}
    policy.reset(0)
    chunk = policy.predict_chunk(snapshot())
    assert chunk.dtype == np.float64
    np.testing.assert_array_equal(check_chunk(chunk, 8, "act"), chunk)
    np.testing.assert_array_equal(policy.predict_chunk(snapshot()), chunk)
    policy.reset(123)
    np.testing.assert_array_equal(policy.predict_chunk(snapshot()), chunk)
    again = load(act_ckpt[0], chunk_size=3)
    again.reset(0)
    np.testing.assert_array_equal(again.predict_chunk(snapshot()), chunk[:3])


def test_act_output_is_lerobots_pipeline_unnormalised(act_ckpt, lr):
    """Adapter == post(predict_action_chunk(pre(frame))) of the policy *before* saving."""
    torch = lr["torch"]
    path, policy, pre, post = act_ckpt
    obs = snapshot(shift=0.05)
    frame = {"observation.state": torch.tensor(obs.state_vector(), dtype=torch.float32),
             # the default env-state mapping: the object block, the last 13 state values
             "observation.environment_state": torch.tensor(obs.state_vector()[13:], dtype=torch.float32),
             "task": obs.instruction}
    with torch.no_grad():
        raw = policy.predict_action_chunk(pre(frame))[0]
    want = post(raw).numpy()
    stats = post.steps[0].stats["action"]
    np.testing.assert_allclose(want, raw.numpy() * stats["std"].numpy() + stats["mean"].numpy(), rtol=1e-6)
    got = load(path).predict_chunk(obs)
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)
    assert np.max(np.abs(got - raw.numpy())) > 0.1  # the data-set statistics were applied


def test_chunk_depends_only_on_mapped_inputs(act_image_ckpt):
    policy = load(act_image_ckpt, state_mapping=ROBOT_KEYS)
    base = snapshot(images={"overhead": camera(0), "wrist": camera(9)})
    chunk = policy.predict_chunk(base)
    # qpos, the object, the instruction and the unused wrist camera are not inputs of this policy
    other = replace(base, qpos_rad=[0.5] * 6, obj_pos_m=[0.0, 0.3, 0.02], instruction="Pick up the can.",
                    images={"overhead": camera(0), "wrist": camera(10)})
    np.testing.assert_array_equal(policy.predict_chunk(other), chunk)
    assert not np.allclose(policy.predict_chunk(snapshot(shift=0.1, images={"overhead": camera(0)})), chunk)
    assert not np.allclose(policy.predict_chunk(snapshot(images={"overhead": camera(1)})), chunk)
    renamed = load(act_image_ckpt, state_mapping=ROBOT_KEYS, camera_mapping={"observation.images.overhead": "top"})
    np.testing.assert_array_equal(renamed.predict_chunk(snapshot(images={"top": camera(0)})), chunk)


def test_feature_mismatches_are_named(act_ckpt, act_image_ckpt):
    with pytest.raises(LeRobotCheckpointError, match="observation.environment_state: the policy expects 13 values"):
        load(act_ckpt[0], env_state_mapping=("obj_pos_m",))
    with pytest.raises(LeRobotCheckpointError, match="observation.state: the policy expects 26 values"):
        load(act_ckpt[0], state_mapping=ROBOT_KEYS)
    with pytest.raises(LeRobotCheckpointError, match="observation.state: the policy expects 7 values .* gives 26"):
        load(act_image_ckpt)
    img = load(act_image_ckpt, state_mapping=ROBOT_KEYS)
    with pytest.raises(LeRobotCheckpointError, match=r"observation.images.overhead: .*camera 'overhead'.*\[\]"):
        img.predict_chunk(snapshot())
    with pytest.raises(LeRobotCheckpointError, match=r"expects images of shape \(3, 24, 32\).*\(3, 32, 24\)"):
        img.predict_chunk(snapshot(images={"overhead": np.zeros((32, 24, 3), np.uint8)}))
    with pytest.raises(LeRobotCheckpointError, match=r"expected \(H, W, 3\) uint8"):
        img.predict_chunk(snapshot(images={"overhead": np.zeros((*IMG_HW, 3), np.float32)}))
    with pytest.raises(LeRobotCheckpointError, match="camera_mapping: \\['observation.images.wrist'\\]"):
        load(act_image_ckpt, state_mapping=ROBOT_KEYS, camera_mapping={"observation.images.wrist": "wrist"})
    for bad in (0, 9, True, 2.0):
        with pytest.raises(ValueError, match=r"chunk_size: expected an int in 1..8"):
            load(act_ckpt[0], chunk_size=bad)


def test_non_movebench_action_space_is_refused(lr, tmp_path):
    _save(lr, tmp_path, _act_config(lr, *_features(lr, state=26, env=13, action=14)))
    with pytest.raises(LeRobotCheckpointError, match=r"output feature 'action': MoveBench needs shape \(7,\)"):
        load(tmp_path)


def test_diffusion_samples_are_independent_and_reproducible(diffusion_ckpt, lr):
    torch = lr["torch"]
    policy = load(diffusion_ckpt)
    assert isinstance(policy, StochasticLeRobotChunkPolicy) and isinstance(policy, StochasticChunkPolicy)
    assert policy.chunk_size == 8 and policy.n_obs_steps == 2
    obs = snapshot(tick=5)
    policy.reset(0)
    before = torch.get_rng_state()
    draws = policy.sample_chunks(obs, 4, np.random.default_rng(7))
    assert torch.equal(torch.get_rng_state(), before)  # the global torch RNG is not consumed
    check_chunks(draws, 4, 8, "diffusion")
    spread = [np.max(np.abs(draws[i] - draws[j])) for i in range(4) for j in range(i + 1, 4)]
    assert min(spread) > 1e-3
    np.testing.assert_array_equal(policy.sample_chunks(obs, 4, np.random.default_rng(7)), draws)
    assert not np.allclose(policy.sample_chunks(obs, 4, np.random.default_rng(8)), draws)
    # predict_chunk: one draw from the generator that reset(seed) seeds
    policy.reset(3)
    first = check_chunk(policy.predict_chunk(obs), 8, "diffusion")
    second = policy.predict_chunk(obs)
    assert not np.allclose(first, second)
    policy.reset(3)
    np.testing.assert_array_equal(policy.predict_chunk(obs), first)
    with pytest.raises(ValueError, match="n: expected an int >= 1"):
        policy.sample_chunks(obs, 0, np.random.default_rng(0))
    with pytest.raises(ValueError, match="rng: expected a numpy.random.Generator"):
        policy.sample_chunks(obs, 2, 7)


def test_diffusion_reads_its_observation_history(diffusion_ckpt):
    policy = load(diffusion_ckpt)
    now, prev = snapshot(tick=5), snapshot(tick=4, shift=0.2)

    def draw(*seen):
        policy.reset(0)
        for s in seen:
            policy.observe(s)
        return policy.sample_chunks(now, 2, np.random.default_rng(1))

    alone = draw()
    # a missing tick 4 is filled with the current snapshot (LeRobot's episode-start rule)
    np.testing.assert_array_equal(draw(snapshot(tick=4)), alone)
    # a tick older than the history window is not read
    np.testing.assert_array_equal(draw(snapshot(tick=3, shift=0.2)), alone)
    assert not np.allclose(draw(prev), alone)


def test_act_trained_from_imagenet_backbone_loads_offline(act_image_ckpt, tmp_path):
    """A real fine-tuned ACT records ``pretrained_backbone_weights``; loading must not fetch them."""
    import json
    import shutil

    ckpt = tmp_path / "act_imagenet"
    shutil.copytree(act_image_ckpt, ckpt)
    cfg = json.loads((ckpt / "config.json").read_text())
    cfg["pretrained_backbone_weights"] = "ResNet18_Weights.IMAGENET1K_V1"  # ACTConfig's default
    (ckpt / "config.json").write_text(json.dumps(cfg))
    obs = snapshot(images={"overhead": camera(3)})
    want = load(act_image_ckpt, state_mapping=ROBOT_KEYS).predict_chunk(obs)
    np.testing.assert_array_equal(load(ckpt, state_mapping=ROBOT_KEYS).predict_chunk(obs), want)


def test_missing_weights_are_an_error(act_ckpt, tmp_path):
    """LeRobot's loader only logs missing keys (random weights); the adapter is strict by default."""
    import shutil

    from safetensors.torch import load_file, save_file

    ckpt = tmp_path / "act_partial"
    shutil.copytree(act_ckpt[0], ckpt)
    weights = load_file(ckpt / "model.safetensors")
    dropped = sorted(weights)[0]
    del weights[dropped]
    save_file(weights, ckpt / "model.safetensors")
    with pytest.raises(RuntimeError, match="Missing key"):
        load(ckpt)
    assert load(ckpt, strict=False).predict_chunk(snapshot()).shape == (8, 7)
