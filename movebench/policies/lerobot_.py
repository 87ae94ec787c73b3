"""LeRobot policies as MoveBench chunk policies (SPEC §7; docs/lerobot.md).

A user's fine-tuned LeRobot checkpoint (ACT, Diffusion, SmolVLA, pi0, pi0.5), saved by
LeRobot's ``save_pretrained`` or its training script, is loaded from a *local* folder
and queried through LeRobot's own pipeline::

    Snapshot --(feature mapping)--> raw frame --preprocessor--> batch
             --policy.predict_action_chunk--> normalised chunk --postprocessor--> actions

- The preprocessor and postprocessor are the ones saved with the checkpoint
  (``policy_preprocessor.json`` / ``policy_postprocessor.json`` and their
  safetensors state): they normalise inputs and *unnormalise actions with the training
  data set's statistics*, so the chunk comes out in the data set's action units.
- MoveBench actions are ``(xyz m/step, axis-angle rad/step, gripper +1 open .. -1
  closed)``; the adapter converts no units, so the checkpoint must have been trained on
  that action space (MoveBench demonstrations exported to LeRobot format). It checks
  the action feature is 7-D and refuses anything else.
- ``select_action`` is not used: it returns one action and hides the rest of the chunk
  in a queue, while MoveBench's execution wrappers need the whole chunk.

Nothing is downloaded: paths that are not existing folders are refused, weights load
through safetensors (LeRobot's format), and a torchvision backbone that the checkpoint
was *initialised* from (``pretrained_backbone_weights``) is not fetched, because the
checkpoint holds the trained backbone weights anyway.

lerobot is an optional dependency (``pip install ppc-opt[lerobot]``); this module
imports it only inside :meth:`LeRobotChunkPolicy.from_pretrained` and the methods that
run the policy, so ``import movebench.policies.lerobot_`` works without it.
"""
from __future__ import annotations

import os
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from movebench.policies.base import ACTION_DIM, STATE_LAYOUT, PolicyOutputError, Snapshot, check_chunks

# LeRobot's feature names (lerobot.utils.constants).
OBS_STATE = "observation.state"
OBS_ENV_STATE = "observation.environment_state"
OBS_IMAGE_PREFIX = "observation.images."
ACTION = "action"

#: LeRobot policy type -> config attribute holding the number of rows that
#: ``predict_action_chunk`` returns (diffusion returns ``n_action_steps`` rows from the
#: current observation on; the others their whole ``chunk_size``).
CHUNK_LENGTH_ATTR: dict[str, str] = {
    "act": "chunk_size",
    "diffusion": "n_action_steps",
    "pi0": "chunk_size",
    "pi05": "chunk_size",
    "smolvla": "chunk_size",
}

#: Policy types whose chunk is a random draw (diffusion; flow matching): these get
#: :meth:`StochasticLeRobotChunkPolicy.sample_chunks`. ACT decodes its CVAE at the
#: prior mean at inference, so it is deterministic.
STOCHASTIC_TYPES = frozenset({"diffusion", "pi0", "pi05", "smolvla"})

#: Default ``state_mapping``: the whole :meth:`Snapshot.state_vector` (26-D).
DEFAULT_STATE_KEYS: tuple[str, ...] = tuple(STATE_LAYOUT)
#: Default ``env_state_mapping``: the object block of the state vector (13-D).
DEFAULT_ENV_STATE_KEYS: tuple[str, ...] = ("obj_pos_m", "obj_quat_wxyz", "obj_vel_reported_mps", "obj_rel_tcp_m")

#: A state-type feature's source: names from :data:`STATE_LAYOUT` (concatenated in the
#: given order) or a function of the snapshot returning a 1-D array.
StateMapping = Sequence[str] | Callable[[Snapshot], Any]


class LeRobotCheckpointError(ValueError):
    """The checkpoint path, its files, or its features do not fit MoveBench."""


# --------------------------------------------------------------------- checkpoint


def resolve_checkpoint_dir(path: str | os.PathLike) -> Path:
    """The local folder holding a LeRobot policy checkpoint.

    Accepts the folder written by ``policy.save_pretrained(dir)`` or a training
    checkpoint folder (``.../checkpoints/005000``), whose ``pretrained_model/``
    subfolder is then used.

    Raises
    ------
    LeRobotCheckpointError
        ``path`` is not an existing local folder (hub ids and URLs are refused: nothing
        is downloaded), or lacks ``config.json`` / ``model.safetensors``.
    """
    if not isinstance(path, (str, os.PathLike)):
        raise LeRobotCheckpointError(f"path: expected a local checkpoint folder (str or Path), "
                                     f"got {type(path).__name__}")
    text = os.fspath(path)
    if "://" in text:
        raise LeRobotCheckpointError(
            f"path: {text!r} is a URL; MoveBench loads LeRobot checkpoints from a local folder only "
            f"and never downloads weights")
    p = Path(text).expanduser()
    if not p.exists():
        raise LeRobotCheckpointError(
            f"path: {text!r} does not exist on disk; MoveBench loads LeRobot checkpoints from a local "
            f"folder only (a hub id is not fetched: download it yourself, e.g. "
            f"`huggingface-cli download REPO --local-dir DIR`, and pass DIR)")
    if not p.is_dir():
        raise LeRobotCheckpointError(f"path: expected a checkpoint folder (with config.json and "
                                     f"model.safetensors), got the file {text!r}")
    if not (p / "config.json").is_file() and (p / "pretrained_model" / "config.json").is_file():
        p = p / "pretrained_model"
    missing = [f for f in ("config.json", "model.safetensors") if not (p / f).is_file()]
    if missing:
        raise LeRobotCheckpointError(f"path: {str(p)!r} is not a LeRobot policy checkpoint: missing "
                                     f"{', '.join(missing)} (written by policy.save_pretrained)")
    for f in ("policy_preprocessor.json", "policy_postprocessor.json"):
        if not (p / f).is_file():
            raise LeRobotCheckpointError(
                f"path: {str(p)!r} has no {f}: it predates LeRobot's processor pipelines (lerobot < 0.4), "
                f"which hold the normalisation statistics; convert it with "
                f"`python -m lerobot.processor.migrate_policy_normalization`")
    return p


# ------------------------------------------------------------------- observations


def state_extractor(mapping: StateMapping, feature: str, dim: int) -> Callable[[Snapshot], np.ndarray]:
    """A function ``Snapshot -> (dim,) float32`` for the state-type ``feature``.

    Parameters
    ----------
    mapping
        Names from :data:`~movebench.policies.base.STATE_LAYOUT`, concatenated in the
        given order (units as in :class:`Snapshot`), or a callable returning ``dim``
        values.
    feature
        The LeRobot feature name (for error messages).
    dim
        The feature's size from the policy config.

    Raises
    ------
    LeRobotCheckpointError
        Unknown names, or names whose total size is not ``dim``.
    """
    if callable(mapping):
        fn = mapping

        def extract(obs: Snapshot) -> np.ndarray:
            v = np.asarray(fn(obs), dtype=np.float32).reshape(-1)
            if v.shape != (dim,) or not np.all(np.isfinite(v)):
                raise LeRobotCheckpointError(f"{feature}: the mapping returned shape {v.shape} "
                                             f"(finite={bool(np.all(np.isfinite(v)))}); the policy expects "
                                             f"({dim},) finite values")
            return v

        return extract
    if isinstance(mapping, str) or not isinstance(mapping, Sequence):
        raise LeRobotCheckpointError(f"{feature}: expected a sequence of STATE_LAYOUT names or a callable, "
                                     f"got {mapping!r}")
    keys = tuple(mapping)
    unknown = [k for k in keys if k not in STATE_LAYOUT]
    if unknown:
        raise LeRobotCheckpointError(f"{feature}: unknown state names {unknown}; expected names from "
                                     f"STATE_LAYOUT: {list(STATE_LAYOUT)}")
    slices = [STATE_LAYOUT[k] for k in keys]
    size = sum(s.stop - s.start for s in slices)
    if size != dim:
        raise LeRobotCheckpointError(
            f"{feature}: the policy expects {dim} values but the mapping {list(keys)} gives {size}; "
            f"pass a mapping of the right size (STATE_LAYOUT sizes: "
            f"{ {k: s.stop - s.start for k, s in STATE_LAYOUT.items()} })")

    def extract_keys(obs: Snapshot) -> np.ndarray:
        s = obs.state_vector()
        return np.concatenate([s[sl] for sl in slices]).astype(np.float32)

    return extract_keys


def image_tensor(obs: Snapshot, camera: str, feature: str, shape: tuple[int, ...]):
    """``obs.images[camera]`` ``(H, W, 3)`` uint8 as LeRobot's ``(3, H, W)`` float32 in [0, 1].

    Raises
    ------
    LeRobotCheckpointError
        The camera is missing, or its frame is not the feature's ``(3, H, W)`` (the
        policy was trained at that resolution: render the camera at it, no resizing
        is done here).
    """
    import torch

    images = obs.images or {}
    if camera not in images:
        raise LeRobotCheckpointError(f"{feature}: the policy needs camera {camera!r}, but the snapshot has "
                                     f"cameras {sorted(images)}; enable it in the env or pass camera_mapping")
    img = np.asarray(images[camera])
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise LeRobotCheckpointError(f"{feature}: camera {camera!r} gave {img.dtype} {img.shape}; expected "
                                     f"(H, W, 3) uint8")
    if (3, img.shape[0], img.shape[1]) != tuple(shape):
        raise LeRobotCheckpointError(f"{feature}: the policy expects images of shape {tuple(shape)} (C, H, W); "
                                     f"camera {camera!r} gives {(3, img.shape[0], img.shape[1])}")
    return torch.from_numpy(np.ascontiguousarray(img)).permute(2, 0, 1).to(torch.float32) / 255.0


# ------------------------------------------------------------------------ adapter


class LeRobotChunkPolicy:
    """A LeRobot policy behind MoveBench's :class:`~movebench.policies.base.ChunkPolicy`.

    Build it with :meth:`from_pretrained` (a local checkpoint). Stochastic policy types
    (:data:`STOCHASTIC_TYPES`) come back as :class:`StochasticLeRobotChunkPolicy`.

    Parameters
    ----------
    policy
        A ``lerobot.policies.pretrained.PreTrainedPolicy`` in eval mode.
    preprocessor, postprocessor
        Its ``PolicyProcessorPipeline`` pair (normalisation with the data-set stats).
    chunk_size
        Rows per MoveBench chunk, ``1 ..`` the policy's own chunk length (the first rows
        are kept). ``None``: the policy's own length.
    state_mapping
        Source of ``observation.state`` (see :data:`StateMapping`); default the full
        26-D :meth:`Snapshot.state_vector`.
    env_state_mapping
        Source of ``observation.environment_state`` when the policy reads it; default
        the 13-D object block :data:`DEFAULT_ENV_STATE_KEYS`.
    camera_mapping
        LeRobot image feature -> ``Snapshot.images`` camera name. Default: feature
        ``observation.images.NAME`` reads camera ``NAME``.
    device
        Torch device the policy runs on (``"cpu"``, ``"cuda"``).

    Attributes
    ----------
    chunk_size : int
    policy_type : str
        LeRobot's name (``"act"``, ``"diffusion"``, ...).
    native_chunk_size : int
        Rows ``predict_action_chunk`` returns.
    n_obs_steps : int
        Observation history the policy reads (diffusion: 2 by default).
    """

    def __init__(self, policy: Any, preprocessor: Any, postprocessor: Any, *, chunk_size: int | None = None,
                 state_mapping: StateMapping | None = None, env_state_mapping: StateMapping | None = None,
                 camera_mapping: Mapping[str, str] | None = None, device: str = "cpu") -> None:
        config = policy.config
        self.policy = policy
        self.preprocessor = preprocessor
        self.postprocessor = postprocessor
        self.device = str(device)
        self.policy_type = str(config.type)
        if self.policy_type not in CHUNK_LENGTH_ATTR:
            raise LeRobotCheckpointError(f"policy type {self.policy_type!r} is not supported; expected one of "
                                         f"{sorted(CHUNK_LENGTH_ATTR)} (policies that predict action chunks)")
        self.native_chunk_size = int(getattr(config, CHUNK_LENGTH_ATTR[self.policy_type]))
        if chunk_size is None:
            chunk_size = self.native_chunk_size
        if (isinstance(chunk_size, bool) or not isinstance(chunk_size, (int, np.integer))
                or not 1 <= chunk_size <= self.native_chunk_size):
            raise ValueError(f"chunk_size: expected an int in 1..{self.native_chunk_size} (rows the "
                             f"{self.policy_type} policy predicts), got {chunk_size!r}")
        self.chunk_size = int(chunk_size)
        self.n_obs_steps = int(getattr(config, "n_obs_steps", 1))

        action = (config.output_features or {}).get(ACTION)
        if action is None or tuple(action.shape) != (ACTION_DIM,):
            got = None if action is None else tuple(action.shape)
            raise LeRobotCheckpointError(
                f"output feature {ACTION!r}: MoveBench needs shape ({ACTION_DIM},) (xyz m/step, axis-angle "
                f"rad/step, gripper +1 open..-1 closed), the policy has {got}")
        self._extractors: dict[str, Callable[[Snapshot], np.ndarray]] = {}
        self._cameras: dict[str, tuple[str, tuple[int, ...]]] = {}
        camera_mapping = dict(camera_mapping or {})
        unknown = sorted(set(camera_mapping) - set(config.input_features or {}))
        if unknown:
            raise LeRobotCheckpointError(f"camera_mapping: {unknown} are not input features of the policy "
                                         f"(it reads {sorted(config.input_features or {})})")
        for name, feat in (config.input_features or {}).items():
            kind = getattr(feat.type, "value", feat.type)
            shape = tuple(feat.shape)
            if name == OBS_STATE:
                self._extractors[name] = state_extractor(
                    DEFAULT_STATE_KEYS if state_mapping is None else state_mapping, name, shape[0])
            elif name == OBS_ENV_STATE:
                self._extractors[name] = state_extractor(
                    DEFAULT_ENV_STATE_KEYS if env_state_mapping is None else env_state_mapping, name, shape[0])
            elif kind == "VISUAL":
                camera = camera_mapping.get(name, name.removeprefix(OBS_IMAGE_PREFIX))
                self._cameras[name] = (camera, shape)
            else:
                raise LeRobotCheckpointError(f"input feature {name!r} (type {kind}, shape {shape}) has no "
                                             f"MoveBench source; supported: {OBS_STATE!r}, {OBS_ENV_STATE!r}, "
                                             f"{OBS_IMAGE_PREFIX}* images")
        self._history: deque[Snapshot] = deque(maxlen=self.n_obs_steps)
        self._rng = np.random.default_rng()

    # ---------------------------------------------------------------- loading

    @classmethod
    def from_pretrained(cls, path: str | os.PathLike, *, device: str = "cpu", chunk_size: int | None = None,
                        state_mapping: StateMapping | None = None,
                        env_state_mapping: StateMapping | None = None,
                        camera_mapping: Mapping[str, str] | None = None,
                        strict: bool = True) -> LeRobotChunkPolicy:
        """Load a LeRobot checkpoint from the local folder ``path``.

        Parameters
        ----------
        path
            Folder written by ``save_pretrained`` (or a training checkpoint folder with
            ``pretrained_model/``). Hub ids and URLs are refused.
        device, chunk_size, state_mapping, env_state_mapping, camera_mapping
            See the class docstring.
        strict
            Require every weight of the model in ``model.safetensors`` (LeRobot's own
            loader only logs missing keys, which would leave them random).

        Returns
        -------
        LeRobotChunkPolicy or StochasticLeRobotChunkPolicy
            The latter for :data:`STOCHASTIC_TYPES`.

        Raises
        ------
        ImportError
            lerobot is not installed.
        LeRobotCheckpointError
            Bad path or files, unsupported type, or features MoveBench cannot feed.
        """
        ckpt = resolve_checkpoint_dir(path)
        try:
            from lerobot.configs.policies import PreTrainedConfig
            from lerobot.policies.factory import get_policy_class, make_pre_post_processors
        except ImportError as e:
            raise ImportError(f"LeRobotChunkPolicy needs the optional dependency lerobot "
                              f"(pip install 'ppc-opt[lerobot]'): {e}") from e

        config = PreTrainedConfig.from_pretrained(ckpt, local_files_only=True)
        if config.type not in CHUNK_LENGTH_ATTR:
            raise LeRobotCheckpointError(f"{ckpt}: policy type {config.type!r} is not supported; expected one "
                                         f"of {sorted(CHUNK_LENGTH_ATTR)}")
        if getattr(config, "use_peft", False):
            raise LeRobotCheckpointError(f"{ckpt}: a PEFT adapter checkpoint needs its base model; merge the "
                                         f"adapter into the policy and save_pretrained it first")
        config.device = str(device)
        if getattr(config, "pretrained_backbone_weights", None) is not None:
            # The checkpoint holds the trained backbone; its ImageNet initialisation would
            # otherwise be downloaded by torchvision while building the model.
            config.pretrained_backbone_weights = None
        policy = get_policy_class(config.type).from_pretrained(ckpt, config=config, local_files_only=True,
                                                               strict=strict)
        policy.eval()
        pre, post = make_pre_post_processors(
            config, pretrained_path=str(ckpt),
            preprocessor_overrides={"device_processor": {"device": str(device)}},
            postprocessor_overrides={"device_processor": {"device": "cpu"}},
        )
        kind = StochasticLeRobotChunkPolicy if config.type in STOCHASTIC_TYPES else LeRobotChunkPolicy
        return kind(policy, pre, post, chunk_size=chunk_size, state_mapping=state_mapping,
                    env_state_mapping=env_state_mapping, camera_mapping=camera_mapping, device=device)

    # --------------------------------------------------------------- protocol

    @property
    def input_features(self) -> dict[str, tuple[int, ...]]:
        """The policy's inputs, name -> shape (what the snapshot is mapped to)."""
        return {k: tuple(f.shape) for k, f in (self.policy.config.input_features or {}).items()}

    def reset(self, seed: int | None = None) -> None:
        """New episode: clear the observation history and the policy's caches; reseed sampling."""
        self._history.clear()
        self._rng = np.random.default_rng(seed)
        self.policy.reset()

    def observe(self, obs: Snapshot) -> None:
        """Record the snapshot of a tick without querying (for ``n_obs_steps > 1``).

        A policy with an observation history (diffusion) reads the last
        ``n_obs_steps`` snapshots. MoveBench's wrappers call :meth:`predict_chunk` only
        at query ticks; a caller that calls ``observe`` every tick gives the policy the
        consecutive history it was trained on. Missing ticks are filled with the
        nearest later snapshot (at worst the current one: LeRobot's own episode-start
        rule).
        """
        if not isinstance(obs, Snapshot):
            raise ValueError(f"obs: expected a movebench.policies.Snapshot, got {type(obs).__name__}")
        if self._history and obs.tick == self._history[-1].tick:
            self._history.pop()  # the latest snapshot of a tick wins
        elif self._history and obs.tick < self._history[-1].tick:
            self._history.clear()  # ticks went back: a new episode without reset()
        self._history.append(obs)

    def predict_chunk(self, obs: Snapshot) -> np.ndarray:
        """The chunk ``(chunk_size, 7)`` for ``obs`` (m/step, rad/step, gripper), float64."""
        return self._chunks(obs, 1, self._rng)[0]

    # --------------------------------------------------------------- internal

    def _frames(self, obs: Snapshot) -> list[dict[str, Any]]:
        """Raw LeRobot frames for ticks ``obs.tick - n_obs_steps + 1 .. obs.tick``."""
        import torch

        self.observe(obs)
        by_tick = {s.tick: s for s in self._history}
        later = obs
        history: list[Snapshot] = []
        for t in range(obs.tick, obs.tick - self.n_obs_steps, -1):
            later = by_tick.get(t, later)
            history.append(later)
        frames = []
        for s in reversed(history):
            frame: dict[str, Any] = {k: torch.from_numpy(fn(s)) for k, fn in self._extractors.items()}
            for name, (camera, shape) in self._cameras.items():
                frame[name] = image_tensor(s, camera, name, shape)
            frame["task"] = s.instruction
            frames.append(frame)
        return frames

    def _chunks(self, obs: Snapshot, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` chunks ``(n, chunk_size, 7)``, every random draw from a torch RNG seeded by ``rng``."""
        import torch

        if not isinstance(obs, Snapshot):
            raise ValueError(f"obs: expected a movebench.policies.Snapshot, got {type(obs).__name__}")
        batches = [_repeat_batch(self.preprocessor(f), n) for f in self._frames(obs)]
        devices = [torch.device(self.device)] if torch.device(self.device).type == "cuda" else []
        seed = int(rng.integers(0, 2**63 - 1))
        with torch.random.fork_rng(devices=devices), torch.inference_mode():
            torch.manual_seed(seed)  # fork_rng: the global torch RNG is left as it was
            if self.n_obs_steps > 1 or self.policy_type == "diffusion":
                raw = self._predict_with_queues(batches)
            else:
                raw = self.policy.predict_action_chunk(batches[-1])
            if raw.ndim != 3 or raw.shape[0] != n or raw.shape[1] != self.native_chunk_size:
                raise PolicyOutputError(
                    f"{self.policy_type}.predict_action_chunk returned shape {tuple(raw.shape)}; expected "
                    f"({n}, {self.native_chunk_size}, {ACTION_DIM})")
            rows = raw[:, : self.chunk_size].reshape(n * self.chunk_size, raw.shape[2])
            actions = self.postprocessor(rows)
        a = actions.detach().to("cpu", torch.float64).numpy().reshape(n, self.chunk_size, -1)
        return check_chunks(a, n, self.chunk_size, f"LeRobotChunkPolicy[{self.policy_type}]")

    def _predict_with_queues(self, batches: list[dict[str, Any]]):
        """Diffusion-style policies read their history from ``policy._queues``.

        lerobot 0.4's ``DiffusionPolicy.predict_action_chunk`` stacks the queues that
        ``select_action`` fills; this fills them the same way (``populate_queues``,
        camera images stacked under ``observation.images``) from the adapter's history
        instead of executing ``select_action``.
        """
        import torch
        from lerobot.policies.utils import populate_queues

        self.policy.reset()
        image_keys = list(self.policy.config.image_features)
        batch: dict[str, Any] = {}
        for b in batches:
            batch = {k: v for k, v in b.items() if k != ACTION}  # as select_action: no action key
            if image_keys:
                batch["observation.images"] = torch.stack([batch[k] for k in image_keys], dim=-4)
            self.policy._queues = populate_queues(self.policy._queues, batch)
        return self.policy.predict_action_chunk(batch)


class StochasticLeRobotChunkPolicy(LeRobotChunkPolicy):
    """A stochastic LeRobot policy (diffusion, flow matching): also draws chunks for BID.

    :meth:`predict_chunk` is one draw from the adapter's own generator, seeded by
    :meth:`reset`; so an episode is reproducible from its seed.
    """

    def sample_chunks(self, obs: Snapshot, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` independent chunks ``(n, chunk_size, 7)`` for ``obs``, drawn with ``rng``.

        The ``n`` draws run as one batch; their initial noise and any sampler noise come
        from a torch RNG seeded from ``rng`` (so equal ``rng`` states give equal draws).
        """
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n: expected an int >= 1 (number of chunks), got {n!r}")
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
        return self._chunks(obs, int(n), rng)


def _repeat_batch(batch: dict[str, Any], n: int) -> dict[str, Any]:
    """Repeat every batch-of-one entry of a preprocessed batch ``n`` times along dim 0."""
    if n == 1:
        return batch
    import torch

    out: dict[str, Any] = {}
    for k, v in batch.items():
        if isinstance(v, torch.Tensor) and v.ndim >= 1 and v.shape[0] == 1:
            out[k] = v.repeat(n, *([1] * (v.ndim - 1)))
        elif isinstance(v, list) and len(v) == 1:
            out[k] = v * n
        else:
            out[k] = v
    return out


__all__ = [
    "CHUNK_LENGTH_ATTR",
    "DEFAULT_ENV_STATE_KEYS",
    "DEFAULT_STATE_KEYS",
    "LeRobotCheckpointError",
    "LeRobotChunkPolicy",
    "STOCHASTIC_TYPES",
    "StateMapping",
    "StochasticLeRobotChunkPolicy",
    "image_tensor",
    "resolve_checkpoint_dir",
    "state_extractor",
]
