"""ACT temporal ensembling (Zhao et al. 2023, "Learning Fine-Grained Bimanual
Manipulation with Low-Cost Hardware", §3.3; SPEC §7; paper App. D).

The policy is queried at every step (execution horizon 1) and the action for tick
``t`` is a weighted average of every buffered chunk's prediction for ``t``::

    a_t = sum_i w_i a_t^(i) / sum_i w_i,    w_i = exp(-m * i),   i = 0 the OLDEST

This is the convention of ACT's reference implementation (``imitate_episodes.py``,
``eval_bc``: ``all_time_actions[:, t]`` is ordered by query time and
``exp_weights = np.exp(-k * np.arange(n))`` with ``k = 0.01``): the oldest prediction
weighs most, and a smaller ``m`` incorporates new observations faster. The paper's
deployment: ``decay_m = 0.01``, ``buffer_size = 20`` (chunks kept), ``exec_horizon = 1``.

Decisions (docs/evaluation.md):

* Chunks are aligned by the latency model's timing: row ``i`` of a chunk issued at
  tick ``s`` and delivered ``d`` ticks late is for tick ``s + d + i`` under the default
  ``timing="shift"``, and for tick ``s + i`` under ``timing="drop"``, where the rows for
  past ticks drop out by themselves. Only rows for the current tick are ever read.
* With one inference engine (:mod:`movebench.wrappers.latency`) a query every step becomes a
  query every ``max(1, d)`` steps; the ensemble averages whatever is buffered.
* ACT's reference code drops predictions that are exactly zero in every dimension
  (``actions_populated``), a side effect of its zero-initialised buffer; this
  implementation tracks which chunks cover a tick instead, so a genuine all-zero
  action is averaged like any other.
* Gripper commands are averaged like the other dimensions, as ACT does.
"""
from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from movebench.policies.base import ChunkPolicy, Snapshot
from movebench.wrappers.base import OPEN_GRIPPER, ChunkWrapper
from movebench.wrappers.latency import DEFAULT_DELAY_STEPS, DEFAULT_TIMING, PendingChunk

#: ACT's default weight decay ``m`` (per buffered chunk, dimensionless).
DECAY_M = 0.01
#: Chunks kept in the ensemble buffer (paper App. D).
BUFFER_SIZE = 20


def ensemble_weights(n: int, decay_m: float = DECAY_M) -> np.ndarray:
    """Normalised ACT weights ``exp(-m i) / sum``, ``i = 0`` the oldest prediction, ``(n,)``."""
    w = np.exp(-decay_m * np.arange(n, dtype=float))
    return w / w.sum()


class ACTTemporalEnsembleWrapper(ChunkWrapper):
    """ACT temporal ensembling over the last ``buffer_size`` chunks.

    Parameters
    ----------
    policy : ChunkPolicy
    decay_m : float
        Weight decay ``m >= 0`` per chunk of age (0: plain average).
    buffer_size : int
        Chunks kept (the oldest beyond it are forgotten).
    exec_horizon : int
        Env steps between queries (1: every step, ACT's setting).
    delay_steps : int
        Inference latency (env steps).
    """

    name = "act_te"

    def __init__(self, policy: ChunkPolicy, *, decay_m: float = DECAY_M, buffer_size: int = BUFFER_SIZE,
                 exec_horizon: int = 1, delay_steps: int = DEFAULT_DELAY_STEPS, timing: str = DEFAULT_TIMING,
                 initial_gripper: float = OPEN_GRIPPER) -> None:
        super().__init__(policy, delay_steps=delay_steps, timing=timing, initial_gripper=initial_gripper)
        if not (float(decay_m) >= 0.0 and np.isfinite(decay_m)):
            raise ValueError(f"decay_m: expected a finite decay >= 0 per chunk, got {decay_m!r}")
        for nm, val in (("buffer_size", buffer_size), ("exec_horizon", exec_horizon)):
            if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val < 1:
                raise ValueError(f"{nm}: expected an int >= 1, got {val!r}")
        self.decay_m = float(decay_m)
        self.buffer_size = int(buffer_size)
        self.exec_horizon = int(exec_horizon)

    def config(self) -> dict[str, Any]:
        return {**super().config(), "decay_m": self.decay_m, "buffer_size": self.buffer_size,
                "exec_horizon": self.exec_horizon}

    def _reset_state(self, seed: int | None) -> None:
        self._buffer: deque[tuple[int, np.ndarray]] = deque(maxlen=self.buffer_size)
        self._next_query = 0

    def _wants_query(self, tick: int) -> bool:
        return tick >= self._next_query

    def _query(self, obs: Snapshot) -> np.ndarray:
        self._next_query = obs.tick + self.exec_horizon
        return super()._query(obs)

    def _on_chunk(self, pending: PendingChunk, obs: Snapshot) -> dict[str, Any]:
        self._buffer.append((pending.row0_tick, pending.chunk))
        return {"buffered": len(self._buffer)}

    def _action(self, tick: int) -> np.ndarray | None:
        rows = [chunk[tick - s] for s, chunk in self._buffer if 0 <= tick - s < chunk.shape[0]]
        if not rows:
            return None
        return ensemble_weights(len(rows), self.decay_m) @ np.asarray(rows)
