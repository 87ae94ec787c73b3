"""Open-loop chunk execution: the bare policy (SPEC §7; paper App. D).

Execute ``min(horizon, T_policy)`` rows of each chunk, then re-query. The paper caps
the execution horizon of every chunk-boundary method at 10 env steps ("Comparison
Baseline Deployment"), so ``horizon = 10`` is the baseline every gain is measured
against. Under inference latency ``d`` (:mod:`movebench.wrappers.latency`) the executed
rows are ``0 .. H-1`` of each chunk with the default ``timing="shift"`` (the chunk starts
when it arrives), and ``d .. d+H-1`` with ``timing="drop"`` (the rows for the ticks that
passed during the call are dropped): the same number of rows either way.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from movebench.policies.base import ChunkPolicy, Snapshot
from movebench.wrappers.base import OPEN_GRIPPER, PlanWrapper
from movebench.wrappers.latency import DEFAULT_DELAY_STEPS, DEFAULT_TIMING, PendingChunk

#: The paper's cap on the execution horizon of chunk-boundary methods (env steps).
HORIZON_CAP = 10


class OpenLoopWrapper(PlanWrapper):
    """Execute ``horizon`` rows per chunk, then re-query.

    Parameters
    ----------
    policy : ChunkPolicy
    horizon : int
        Execution horizon ``H`` (env steps per chunk), capped at the chunk's live rows.
    delay_steps : int
        Inference latency (env steps).
    """

    name = "open_loop"

    def __init__(self, policy: ChunkPolicy, *, horizon: int = HORIZON_CAP,
                 delay_steps: int = DEFAULT_DELAY_STEPS, timing: str = DEFAULT_TIMING, initial_gripper: float = OPEN_GRIPPER) -> None:
        super().__init__(policy, delay_steps=delay_steps, timing=timing, initial_gripper=initial_gripper)
        if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
            raise ValueError(f"horizon: expected an int >= 1 (env steps per chunk), got {horizon!r}")
        self.horizon = min(int(horizon), self.chunk_size)

    def config(self) -> dict[str, Any]:
        return {**super().config(), "horizon": self.horizon}

    def _plan_rows(self, chunk: np.ndarray, stale: int, pending: PendingChunk,
                   obs: Snapshot) -> tuple[np.ndarray, dict[str, Any]]:
        return chunk[stale:stale + self.horizon], {}
