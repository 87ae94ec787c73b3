"""The episode loop of every evaluation (SPEC §7): reset, then snapshot -> wrapper -> env step.

Per episode (:func:`run_episode`): reset the env and the wrapper with the seed; every
tick build a :class:`~movebench.policies.base.Snapshot`, ask the wrapper for the action,
step the env. Each *executed chunk* (the actions between two chunk resets of the
wrapper) is checked (:class:`~movebench.evaluation.checker.ChunkChecker`) with
Pinocchio for xArm6 reachability and joint-velocity limits, and against the workspace
box and V_max (counts in the record). An exception inside an episode is recorded
(counted as a failure) and the run goes on.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from movebench.evaluation.checker import ChunkChecker
from movebench.evaluation.results import EpisodeKey, EpisodeRecord, EpisodeRecorder
from movebench.evaluation.snapshot import snapshot_from_env
from movebench.evaluation.spec import MAX_STEPS


def run_episode(env: Any, wrapper: Any, key: EpisodeKey, checker: ChunkChecker, *,
                max_steps: int = MAX_STEPS, keep_trajectory: bool = False,
                on_step: Callable[[Any, int], None] | None = None) -> EpisodeRecord:
    """Run one episode; never raises for an error inside the episode (it is recorded).

    ``on_step(env, tick)``, when given, is called after the reset (``tick = 0``) and
    after every env step (``tick`` = steps taken), e.g. to render a frame; it must not
    change the env's state.
    """
    rec = EpisodeRecorder(key, keep_trajectory=keep_trajectory)
    seg: list[np.ndarray] = []
    seg_q = seg_tcp = None
    seg_tick: int | None = None
    last_reset = None
    success = False
    info: dict = {}

    def close_segment() -> None:
        if seg:
            rec.chunk_checked(checker.check(seg_q, seg_tcp, np.array(seg)), reset_tick=seg_tick)
            seg.clear()

    try:
        # Reconfigure (0.21 s) instead of a plain reset (3.5 ms): a plain reset leaves
        # PhysX state from the previous episode, which made the same seed's TCP path
        # differ by 2e-5 m with the episode order, i.e. with the worker count.
        env.reset(seed=key.seed, options={"reconfigure": True})
        wrapper.reset(key.seed)
        if on_step is not None:
            on_step(env, 0)
        for tick in range(max_steps):
            snap = snapshot_from_env(env, tick)
            action = wrapper.act(snap)
            if wrapper.last_reset_tick != last_reset:  # a chunk reset happened at this tick
                close_segment()
                last_reset = wrapper.last_reset_tick
                seg_q, seg_tcp, seg_tick = snap.qpos_rad, snap.tcp_pos_m, tick
            if seg_q is not None:
                seg.append(action)
            t0 = time.perf_counter()
            _, _, terminated, truncated, info = env.step(action.astype(np.float32)[None])
            rec.step(snap, action, time.perf_counter() - t0)
            if on_step is not None:
                on_step(env, tick + 1)
            success = bool(info["success"][0])
            if success or bool(terminated[0]) or bool(truncated[0]):
                break
        close_segment()
        e = env.unwrapped
        extra = {"object": e.object_spec.name,
                 "reflections": int(info["reflections"][0]) if "reflections" in info else 0,
                 "teleports": int(info["teleports"][0]) if "teleports" in info else 0}
        return rec.finish(success, wrapper, **extra)
    except Exception as exc:  # recorded, the run goes on (SPEC §7)
        return rec.fail(exc, wrapper)


