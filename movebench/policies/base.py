"""The chunk-policy protocol and the observation snapshot it reads (SPEC §6, §7).

A chunk policy maps one observation to an action chunk::

    policy.reset(seed)                      # new episode
    chunk = policy.predict_chunk(obs)       # (policy.chunk_size, 7)

A chunk row is the MoveBench action (SPEC §3): xyz translation of the TCP for one env
step (m/step, world frame), three axis-angle rotation deltas (rad/step), one gripper
command (+1 fully open .. -1 closed, ``movebench.robot.agent``). Row ``i`` is the
action meant for the ``i``-th env step after the observation the chunk was computed
from (row 0: the tick of the observation itself).

A stochastic policy (diffusion, flow matching, a CVAE decoder) also offers
``sample_chunks(obs, n, rng) -> (n, chunk_size, 7)``: ``n`` independent draws for the
same observation. Bidirectional Decoding needs it (:mod:`movebench.wrappers.bid`).

This module imports neither the simulator nor torch: the runner builds a
:class:`Snapshot` from the env's state dict, and everything downstream of it (the
wrappers, the velocity sources) is simulator-independent.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from movebench.robot.action import ACTION_DIM  # noqa: F401  (re-exported: the policy's output width)


class PolicyOutputError(ValueError):
    """A policy returned a chunk of the wrong shape or with non-finite values."""


def _vector(name: str, x: Any, n: int, unit: str) -> np.ndarray:
    try:
        a = np.array(x, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"Snapshot.{name}: expected a ({n},) array in {unit}, got {type(x).__name__}") from None
    if a.shape != (n,):
        raise ValueError(f"Snapshot.{name}: expected shape ({n},) in {unit}, got {np.shape(x)}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"Snapshot.{name}: expected finite values in {unit}, got {a.tolist()}")
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Snapshot:
    """What a policy and a wrapper see at one env tick (SPEC §6 "Observation").

    Every field is in the MoveBench world frame (z up, origin on the table top).
    Arrays are copied, made float64 and read-only, so a snapshot can be kept in a
    buffer without aliasing the env's tensors. Snapshots compare by identity (their
    fields are arrays).

    Attributes
    ----------
    tick : int
        Env step index within the episode (0 at reset). Wrappers require
        consecutive ticks (one :meth:`~movebench.wrappers.base.ChunkWrapper.act`
        call per env step).
    tcp_pos_m : (3,) array
        TCP position (m).
    tcp_axis_angle_rad : (3,) array
        TCP orientation as an axis-angle vector (rad).
    gripper_width_m : float
        Opening between the pads (m), 0 .. 0.086.
    qpos_rad : (6,) array
        Arm joint positions (rad), joint1..joint6.
    obj_pos_m : (3,) array
        Target object position (m), its centre.
    obj_quat_wxyz : (4,) array
        Target object orientation (unit quaternion, w first: SAPIEN's convention).
    obj_vel_reported_mps : (3,) array
        Object linear velocity *as the simulator reports it* (m/s). Zero on a
        kinematic teleport (SPEC §9); only PPC's nu_t gate reads it.
    instruction : str
        ``"Pick up the {name}."``.
    holding : bool
        The gripper reports holding the object (both pads in contact, the robot's own
        grasp detector). PPC's grasp gate reads it: a held object moves with the hand.
    images : mapping of str to array, optional
        Camera frames by name (``"overhead"``, ``"wrist"``), ``(H, W, 3)`` uint8.
    """

    tick: int
    tcp_pos_m: np.ndarray
    tcp_axis_angle_rad: np.ndarray
    gripper_width_m: float
    qpos_rad: np.ndarray
    obj_pos_m: np.ndarray
    obj_quat_wxyz: np.ndarray
    obj_vel_reported_mps: np.ndarray
    instruction: str = ""
    holding: bool = False
    images: Mapping[str, np.ndarray] | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        if isinstance(self.tick, bool) or not isinstance(self.tick, (int, np.integer)) or self.tick < 0:
            raise ValueError(f"Snapshot.tick: expected an int >= 0 (env steps), got {self.tick!r}")
        object.__setattr__(self, "tick", int(self.tick))
        object.__setattr__(self, "tcp_pos_m", _vector("tcp_pos_m", self.tcp_pos_m, 3, "m"))
        object.__setattr__(self, "tcp_axis_angle_rad",
                           _vector("tcp_axis_angle_rad", self.tcp_axis_angle_rad, 3, "rad"))
        w = float(self.gripper_width_m)
        if not math.isfinite(w) or w < 0.0:
            raise ValueError(f"Snapshot.gripper_width_m: expected a finite width >= 0 (m), got {w}")
        object.__setattr__(self, "gripper_width_m", w)
        object.__setattr__(self, "qpos_rad", _vector("qpos_rad", self.qpos_rad, 6, "rad"))
        object.__setattr__(self, "obj_pos_m", _vector("obj_pos_m", self.obj_pos_m, 3, "m"))
        object.__setattr__(self, "obj_quat_wxyz", _vector("obj_quat_wxyz", self.obj_quat_wxyz, 4, "unit quaternion"))
        object.__setattr__(self, "obj_vel_reported_mps",
                           _vector("obj_vel_reported_mps", self.obj_vel_reported_mps, 3, "m/s"))
        object.__setattr__(self, "holding", bool(self.holding))
        if not isinstance(self.instruction, str):
            raise ValueError(f"Snapshot.instruction: expected a str, got {type(self.instruction).__name__}")

    def state_vector(self) -> np.ndarray:
        """The flat state a state-input policy reads, ``(STATE_DIM,) = (26,)`` float64.

        Layout (:data:`STATE_LAYOUT` has the slices): TCP position (3, m), TCP
        axis-angle (3, rad), gripper width (1, m), joint positions (6, rad), object
        position (3, m), object quaternion (4, wxyz), object reported velocity
        (3, m/s), object position relative to the TCP (3, m).
        """
        return np.concatenate([
            self.tcp_pos_m, self.tcp_axis_angle_rad, [self.gripper_width_m], self.qpos_rad,
            self.obj_pos_m, self.obj_quat_wxyz, self.obj_vel_reported_mps,
            self.obj_pos_m - self.tcp_pos_m,
        ])


#: Name -> slice of :meth:`Snapshot.state_vector` (units in the Snapshot docstring).
STATE_LAYOUT: dict[str, slice] = {
    "tcp_pos_m": slice(0, 3),
    "tcp_axis_angle_rad": slice(3, 6),
    "gripper_width_m": slice(6, 7),
    "qpos_rad": slice(7, 13),
    "obj_pos_m": slice(13, 16),
    "obj_quat_wxyz": slice(16, 20),
    "obj_vel_reported_mps": slice(20, 23),
    "obj_rel_tcp_m": slice(23, 26),
}
STATE_DIM = 26


@runtime_checkable
class ChunkPolicy(Protocol):
    """A policy that returns an action chunk per query (SPEC §7).

    Attributes
    ----------
    chunk_size : int
        ``T_policy``, rows per chunk (>= 1).
    """

    chunk_size: int

    def reset(self, seed: int | None = None) -> None:
        """Start an episode; a stochastic policy reseeds its sampler from ``seed``."""

    def predict_chunk(self, obs: Snapshot) -> np.ndarray:
        """Return the chunk ``(chunk_size, 7)`` for ``obs`` (row 0 is for ``obs.tick``)."""


@runtime_checkable
class StochasticChunkPolicy(ChunkPolicy, Protocol):
    """A chunk policy that can draw several chunks for one observation (for BID)."""

    def sample_chunks(self, obs: Snapshot, n: int, rng: np.random.Generator) -> np.ndarray:
        """Return ``n`` independent chunks ``(n, chunk_size, 7)`` drawn with ``rng``."""


def check_chunk(chunk: Any, chunk_size: int, who: str = "policy") -> np.ndarray:
    """Validate one policy output; return it as a float64 ``(chunk_size, 7)`` array.

    Raises
    ------
    PolicyOutputError
        Wrong shape, or a NaN/inf entry (a wrapper never executes those).
    """
    try:
        a = np.asarray(chunk, dtype=float)
    except (TypeError, ValueError):
        raise PolicyOutputError(f"{who}.predict_chunk: expected a ({chunk_size}, {ACTION_DIM}) array "
                                f"(m/step, rad/step, gripper), got {type(chunk).__name__}") from None
    if a.shape != (chunk_size, ACTION_DIM):
        raise PolicyOutputError(f"{who}.predict_chunk: expected shape ({chunk_size}, {ACTION_DIM}) "
                                f"(m/step, rad/step, gripper), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise PolicyOutputError(f"{who}.predict_chunk: returned non-finite actions")
    return a


def check_chunks(chunks: Any, n: int, chunk_size: int, who: str = "policy") -> np.ndarray:
    """Validate ``sample_chunks`` output: float64 ``(n, chunk_size, 7)``, finite."""
    try:
        a = np.asarray(chunks, dtype=float)
    except (TypeError, ValueError):
        raise PolicyOutputError(f"{who}.sample_chunks: expected a ({n}, {chunk_size}, {ACTION_DIM}) array, "
                                f"got {type(chunks).__name__}") from None
    if a.shape != (n, chunk_size, ACTION_DIM):
        raise PolicyOutputError(f"{who}.sample_chunks: expected shape ({n}, {chunk_size}, {ACTION_DIM}), "
                                f"got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise PolicyOutputError(f"{who}.sample_chunks: returned non-finite actions")
    return a


def chunk_size_of(policy: Any) -> int:
    """``policy.chunk_size`` validated as an int >= 1."""
    T = getattr(policy, "chunk_size", None)
    if isinstance(T, bool) or not isinstance(T, (int, np.integer)) or T < 1:
        raise ValueError(f"policy.chunk_size: expected an int >= 1 (rows per chunk), got {T!r}")
    return int(T)
