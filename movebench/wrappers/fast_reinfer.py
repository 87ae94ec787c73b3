"""Fast re-inference: re-query the policy every 2 env steps (SPEC §7; paper App. D).

The paper's stand-in for DynamicVLA, whose streaming pipeline a synchronous simulator
loop cannot reproduce: "re-inference every 2 env-steps, the same minimum cadence as
PPC's K_exec floor". It is open-loop execution with horizon 2, so under the latency
model (d = 2) a call is in flight at every tick: the cadence is then limited by the
inference time itself, and it makes five times the calls of the baseline.
"""
from __future__ import annotations

from movebench.policies.base import ChunkPolicy
from movebench.wrappers.base import OPEN_GRIPPER
from movebench.wrappers.latency import DEFAULT_DELAY_STEPS, DEFAULT_TIMING
from movebench.wrappers.open_loop import OpenLoopWrapper

#: DynamicVLA cadence used by the paper (env steps between policy calls).
REINFER_EVERY = 2


class FastReinferWrapper(OpenLoopWrapper):
    """Open-loop execution of ``every`` rows per chunk (default 2).

    Parameters
    ----------
    policy : ChunkPolicy
    every : int
        Env steps between policy calls (the execution horizon).
    delay_steps : int
        Inference latency (env steps).
    """

    name = "fast_reinfer"

    def __init__(self, policy: ChunkPolicy, *, every: int = REINFER_EVERY,
                 delay_steps: int = DEFAULT_DELAY_STEPS, timing: str = DEFAULT_TIMING, initial_gripper: float = OPEN_GRIPPER) -> None:
        super().__init__(policy, horizon=every, delay_steps=delay_steps, timing=timing, initial_gripper=initial_gripper)
