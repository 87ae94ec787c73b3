"""Closed-loop success of a policy without a results folder: open-loop chunks on seeds 0..N-1.

What ``movebench train --eval-envs`` reports after training (SPEC §7): the benchmark's
own episode loop (:func:`movebench.evaluation.episode.run_episode`) around
:class:`movebench.wrappers.open_loop.OpenLoopWrapper`, one record per seed. A full
comparison with results files is :func:`movebench.evaluation.runner.run_eval`.
"""
from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym

from movebench.envs import register_envs
from movebench.evaluation.checker import ChunkChecker
from movebench.evaluation.episode import run_episode
from movebench.evaluation.results import EpisodeKey
from movebench.robot.kinematics import XArm6Kinematics
from movebench.wrappers.open_loop import OpenLoopWrapper


def rollout(policy: Any, env_id: str, seeds: Sequence[int], *, horizon: int = 10, delay_steps: int = 0,
            env_kwargs: dict | None = None) -> list[dict[str, Any]]:
    """Run ``policy`` open loop (``horizon`` rows per chunk) on ``env_id`` for each seed.

    The benchmark's own episode loop (:func:`movebench.evaluation.episode.run_episode`) around
    :class:`movebench.wrappers.open_loop.OpenLoopWrapper`; one record per seed:
    ``seed``, ``success``, ``steps``, ``policy_calls``, ``object``, ``error``.
    """
    register_envs()  # imports the simulator (SAPIEN, ManiSkill)

    wrapper = OpenLoopWrapper(policy, horizon=horizon, delay_steps=delay_steps)
    checker = ChunkChecker(XArm6Kinematics())
    env = gym.make(env_id, obs_mode="state_dict", render_backend="cpu", **(env_kwargs or {}))
    records = []
    try:
        for seed in seeds:
            rec = run_episode(env, wrapper, EpisodeKey(env_id, "bc", wrapper.name, int(seed)), checker)
            records.append({"seed": int(seed), "success": rec.success, "steps": rec.steps,
                            "policy_calls": rec.policy_calls, "object": rec.extra.get("object"),
                            "error": rec.error})
    finally:
        env.close()
    return records


def evaluate(policy: Any, env_ids: Sequence[str], n_seeds: int, *, horizon: int = 10, delay_steps: int = 0,
             log: Callable[[str], None] | None = print) -> dict[str, Any]:
    """Success rate per env on evaluation seeds ``0 .. n_seeds-1`` (SPEC §7)."""
    out: dict[str, Any] = {"horizon": horizon, "delay_steps": delay_steps, "seeds": [0, n_seeds - 1], "envs": {}}
    for env_id in env_ids:
        t0 = time.perf_counter()
        recs = rollout(policy, env_id, range(n_seeds), horizon=horizon, delay_steps=delay_steps)
        k = sum(r["success"] for r in recs)
        out["envs"][env_id] = {"success": k, "trials": len(recs), "rate": k / len(recs),
                               "wall_s": time.perf_counter() - t0, "episodes": recs}
        if log:
            log(f"{env_id:<28} success {k}/{len(recs)} ({100 * k / len(recs):.0f} %)  "
                f"horizon {horizon}, delay {delay_steps}")
    return out


