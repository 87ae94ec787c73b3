"""What the learned chunk policies share: inputs, normalisation, checkpoint checks.

The behaviour-cloning CVAE (:mod:`movebench.policies.bc`) and the flow-matching policy
(:mod:`movebench.policies.flow`) read the same observation encoding
(:func:`features`, docs/learned_policy.md "Inputs"), normalise with the same
training-set statistics (:class:`NormStats`) and keep their checkpoints in the same
two-file layout (``model.pt`` state_dict + ``policy.json``), validated by the same
functions (:func:`read_meta`, :func:`read_state`, :func:`check_state`). The code moved
here unchanged from ``bc.py`` (issue 10), so a BC checkpoint loads and acts bit for bit
as before (``tests/movebench/policies/test_bc_reference.py``).
"""
from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from torch import nn

from movebench.envs.constants import TOOL_DOWN_ROTATION
from movebench.envs.objects import OBJECTS, instruction
from movebench.policies.base import STATE_DIM, STATE_LAYOUT

WEIGHTS_FILE = "model.pt"
META_FILE = "policy.json"

#: Columns of an action row predicted in normalised units (xyz, axis-angle); the
#: gripper column (index 6) stays in its own units ([-1, 1]).
MOTION_DIM = 6
GRIPPER_COL = 6


class CheckpointError(ValueError):
    """A policy checkpoint is missing, corrupt, or does not match its config."""


class InputConfig(Protocol):
    """The input switches :func:`features` reads (fields of ``BCConfig`` / ``FlowConfig``)."""

    @property
    def use_velocity(self) -> bool: ...
    @property
    def use_instruction(self) -> bool: ...
    @property
    def absolute_position(self) -> bool: ...


class ChunkInputConfig(InputConfig, Protocol):
    """An :class:`InputConfig` with the chunk length the training pairs need."""

    @property
    def chunk_size(self) -> int: ...


# ------------------------------------------------------------------- features

def _object_names() -> tuple[str, ...]:
    return tuple(spec.name for spec in OBJECTS)


def _instructions() -> dict[str, int]:
    return {instruction(spec): i for i, spec in enumerate(OBJECTS)}


def object_index_of(instruction: str) -> int:
    """Index into ``movebench.envs.objects.OBJECTS`` of ``"Pick up the {name}."``.

    Raises
    ------
    ValueError
        The instruction names no MoveBench object.
    """
    table = _instructions()
    if instruction not in table:
        raise ValueError(f"instruction: expected one of {sorted(table)}, got {instruction!r}")
    return table[instruction]


_RELATIVE_FEATURES = (
    ["obj_rel_tcp_x_m", "obj_rel_tcp_y_m", "obj_rel_tcp_z_m", "obj_rel_tcp_xy_dist_m"]
    + ["tcp_z_m", "obj_z_m"]
    + [f"tcp_rot_R{i}{j}" for i in range(3) for j in range(3)]
    + ["gripper_width_m"]
    + ["obj_qw", "obj_qx", "obj_qy", "obj_qz"]
    + [f"{f}({k}*obj_yaw)" for k in (1, 2, 4) for f in ("sin", "cos")]
    + [f"{f}({k}*(obj_yaw-jaw_yaw))" for k in (2, 4) for f in ("sin", "cos")]
)
_ABSOLUTE_FEATURES = ["tcp_x_m", "tcp_y_m", "obj_x_m", "obj_y_m"] + [f"q{i}_rad" for i in range(1, 7)]


def feature_names(config: InputConfig) -> list[str]:
    """Names of the columns :func:`features` returns, in order."""
    names = list(_RELATIVE_FEATURES)
    if config.absolute_position:
        names += _ABSOLUTE_FEATURES
    if config.use_velocity:
        names += ["obj_vx_mps", "obj_vy_mps", "obj_vz_mps"]
    if config.use_instruction:
        names += [f"object={n}" for n in _object_names()]
    return names


def axis_angle_to_matrix(rotvec: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: ``(N, 3)`` rotation vectors (rad) -> ``(N, 3, 3)`` matrices."""
    rotvec = np.asarray(rotvec, dtype=float).reshape(-1, 3)
    angle = np.linalg.norm(rotvec, axis=1)
    safe = np.where(angle > 1e-12, angle, 1.0)
    k = rotvec / safe[:, None]
    K = np.zeros((len(k), 3, 3))
    K[:, 0, 1], K[:, 0, 2] = -k[:, 2], k[:, 1]
    K[:, 1, 0], K[:, 1, 2] = k[:, 2], -k[:, 0]
    K[:, 2, 0], K[:, 2, 1] = -k[:, 1], k[:, 0]
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    R = np.eye(3)[None] + s * K + (1 - c) * (K @ K)
    R[angle <= 1e-12] = np.eye(3)
    return R


def features(states: np.ndarray, object_index: np.ndarray | None, config: InputConfig) -> np.ndarray:
    """Model inputs (before normalisation) from state vectors.

    Parameters
    ----------
    states : (N, 26) array
        :meth:`Snapshot.state_vector` rows (layout :data:`STATE_LAYOUT`).
    object_index : (N,) int array or None
        Object identity per row (index into ``movebench.envs.objects.OBJECTS``); needed
        when ``config.use_instruction``.
    config : InputConfig
        The input switches (:class:`~movebench.policies.bc.BCConfig`,
        :class:`~movebench.policies.flow.FlowConfig`).

    Returns
    -------
    (N, config.feature_dim) float64 array, columns named by :func:`feature_names`.
    """
    s = np.asarray(states, dtype=float)
    if s.ndim != 2 or s.shape[1] != STATE_DIM:
        raise ValueError(f"states: expected shape (N, {STATE_DIM}) (Snapshot.state_vector rows), got {s.shape}")
    n = len(s)
    rel = s[:, STATE_LAYOUT["obj_rel_tcp_m"]]
    # the proprio axis-angle is Log(R_tcp R_ref^T) (movebench.envs.pick_moving._tcp_axis_angle)
    R = axis_angle_to_matrix(s[:, STATE_LAYOUT["tcp_axis_angle_rad"]])
    jaw = (R @ TOOL_DOWN_ROTATION)[:, :, 1]  # TCP y axis = jaw closing axis (movebench.experts.oracle)
    jaw_yaw = np.arctan2(jaw[:, 1], jaw[:, 0])
    q = s[:, STATE_LAYOUT["obj_quat_wxyz"]]
    q = q * np.where(q[:, :1] < 0, -1.0, 1.0)  # q and -q are one rotation
    w, x, y, z = q.T
    obj_yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    tcp, obj = s[:, STATE_LAYOUT["tcp_pos_m"]], s[:, STATE_LAYOUT["obj_pos_m"]]
    cols = [
        rel, np.linalg.norm(rel[:, :2], axis=1, keepdims=True), tcp[:, 2:], obj[:, 2:],
        R.reshape(n, 9), s[:, STATE_LAYOUT["gripper_width_m"]], q,
    ]
    cols += [f(k * obj_yaw)[:, None] for k in (1, 2, 4) for f in (np.sin, np.cos)]
    cols += [f(k * (obj_yaw - jaw_yaw))[:, None] for k in (2, 4) for f in (np.sin, np.cos)]
    if config.absolute_position:
        cols += [tcp[:, :2], obj[:, :2], s[:, STATE_LAYOUT["qpos_rad"]]]
    if config.use_velocity:
        cols.append(s[:, STATE_LAYOUT["obj_vel_reported_mps"]])
    if config.use_instruction:
        if object_index is None:
            raise ValueError("object_index: required when config.use_instruction is True")
        idx = np.asarray(object_index).reshape(-1)
        n_obj = len(_object_names())
        if idx.shape != (n,) or np.any(idx < 0) or np.any(idx >= n_obj):
            raise ValueError(f"object_index: expected ({n},) ints in [0, {n_obj}), got {idx!r}")
        cols.append(np.eye(n_obj)[idx.astype(int)])
    return np.concatenate(cols, axis=1)


# -------------------------------------------------------------- normalisation

@dataclass(frozen=True)
class NormStats:
    """Training-set statistics: inputs and the motion columns of the targets.

    Attributes
    ----------
    feature_mean, feature_std : (F,) arrays
        Per-feature mean and std (std floored: a constant column gets std 1).
    action_mean, action_std : (6,) arrays
        Per-column mean and std of the xyz (m/step) and axis-angle (rad/step)
        columns over all chunk rows.
    """

    feature_mean: np.ndarray
    feature_std: np.ndarray
    action_mean: np.ndarray
    action_std: np.ndarray

    @staticmethod
    def _floored(std: np.ndarray, floor: float) -> np.ndarray:
        return np.where(std > floor, std, 1.0)

    @classmethod
    def fit(cls, feats: np.ndarray, chunks: np.ndarray) -> NormStats:
        """Statistics of ``feats`` ``(N, F)`` and ``chunks`` ``(N, T, 7)``."""
        motion = np.asarray(chunks)[..., :MOTION_DIM].reshape(-1, MOTION_DIM)
        return cls(feature_mean=feats.mean(0), feature_std=cls._floored(feats.std(0), 1e-6),
                   action_mean=motion.mean(0), action_std=cls._floored(motion.std(0), 1e-6))

    def to_dict(self) -> dict[str, list[float]]:
        return {k: np.asarray(v, dtype=float).tolist() for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], feature_dim: int) -> NormStats:
        want = {"feature_mean": feature_dim, "feature_std": feature_dim,
                "action_mean": MOTION_DIM, "action_std": MOTION_DIM}
        out = {}
        for key, n in want.items():
            if key not in d:
                raise CheckpointError(f"policy.json stats: missing {key!r}")
            a = np.asarray(d[key], dtype=float)
            if a.shape != (n,) or not np.all(np.isfinite(a)):
                raise CheckpointError(f"policy.json stats.{key}: expected ({n},) finite values, got shape {a.shape}")
            if key.endswith("std") and np.any(a <= 0):
                raise CheckpointError(f"policy.json stats.{key}: expected positive values")
            out[key] = a
        return cls(**out)


# ---------------------------------------------------------------------- model

def mlp(d_in: int, width: int, layers: int, d_out: int) -> nn.Sequential:
    """``layers`` x (Linear, LayerNorm, SiLU), then a Linear to ``d_out``."""
    mods: list[nn.Module] = []
    d = d_in
    for _ in range(layers):
        mods += [nn.Linear(d, width), nn.LayerNorm(width), nn.SiLU()]
        d = width
    mods.append(nn.Linear(d, d_out))
    return nn.Sequential(*mods)


def param_count(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return int(sum(p.numel() for p in model.parameters() if p.requires_grad))


# ----------------------------------------------------------------- checkpoint

def check_config_fields(config: Any, ints: tuple[str, ...], bools: tuple[str, ...]) -> None:
    """A policy config's int fields are ints >= 1 and its switches bools (``ValueError`` naming ``Class.field``)."""
    who = type(config).__name__
    for name in ints:
        v = getattr(config, name)
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise ValueError(f"{who}.{name}: expected an int >= 1, got {v!r}")
    for name in bools:
        if not isinstance(getattr(config, name), bool):
            raise ValueError(f"{who}.{name}: expected a bool, got {getattr(config, name)!r}")


def config_from_dict(cls: type, d: Mapping[str, Any]) -> Any:
    """``cls(**d)`` for a checkpoint's ``policy.json`` config; unknown keys raise :class:`CheckpointError`."""
    known = {f.name for f in fields(cls)}
    unknown = set(d) - known
    if unknown:
        raise CheckpointError(f"policy.json config: unknown keys {sorted(unknown)} (expected {sorted(known)})")
    return cls(**d)


def read_meta(folder: str | Path, expected_format: str | tuple[str, ...]) -> dict[str, Any]:
    """``policy.json`` of a checkpoint folder, after checking both files exist and the format.

    Raises
    ------
    CheckpointError
        A missing ``policy.json`` or ``model.pt``, invalid JSON, or a ``format`` not in
        ``expected_format``.
    """
    folder = Path(folder)
    meta_path, weights_path = folder / META_FILE, folder / WEIGHTS_FILE
    for p in (meta_path, weights_path):
        if not p.is_file():
            # `movebench train --out DIR` writes the policy to DIR/policy: name that folder.
            hint = (f" ({folder / 'policy'} holds one: `movebench train --out DIR` saves its policy "
                    f"in DIR/policy)" if (folder / "policy" / p.name).is_file() else "")
            raise CheckpointError(f"policy checkpoint {folder}: missing {p.name}{hint}")
    try:
        meta = json.loads(meta_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise CheckpointError(f"{meta_path}: not valid JSON ({e})") from None
    formats = (expected_format,) if isinstance(expected_format, str) else tuple(expected_format)
    if not isinstance(meta, dict) or meta.get("format") not in formats:
        got = meta.get("format") if isinstance(meta, dict) else type(meta).__name__
        raise CheckpointError(f"{meta_path}: expected format {' or '.join(map(repr, formats))}, got {got!r}")
    return meta


def read_state(weights_path: Path, expected: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """``model.pt`` as a state_dict of tensors (``weights_only``: nothing else is unpickled), checked."""
    try:
        state = torch.load(weights_path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises several types for corrupt / unsafe files
        raise CheckpointError(f"{weights_path}: unreadable weights ({type(e).__name__}: {e})") from None
    check_state(state, expected, weights_path)
    return state


def write_checkpoint(folder: str | Path, model: nn.Module, meta: Mapping[str, Any]) -> Path:
    """Write ``model.pt`` (plain state_dict) and ``policy.json`` into ``folder`` (created); return it."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    torch.save(state, folder / WEIGHTS_FILE)
    (folder / META_FILE).write_text(json.dumps(dict(meta), indent=1))
    return folder


def check_state(state: Any, expected: Mapping[str, torch.Tensor], where: Path) -> None:
    """Refuse a loaded ``state`` whose tensor names, shapes or values do not match ``expected``."""
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise CheckpointError(f"{where}: expected a state_dict of tensors")
    missing = sorted(set(expected) - set(state))
    extra = sorted(set(state) - set(expected))
    if missing or extra:
        raise CheckpointError(f"{where}: tensors do not match the config: missing {missing}, unexpected {extra}")
    for k, ref in expected.items():
        if tuple(state[k].shape) != tuple(ref.shape):
            raise CheckpointError(f"{where}: tensor {k!r} has shape {tuple(state[k].shape)}, "
                                  f"the config builds {tuple(ref.shape)}")
        if not torch.all(torch.isfinite(state[k])):
            raise CheckpointError(f"{where}: tensor {k!r} has non-finite values")
