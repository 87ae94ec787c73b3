"""The execution-wrapper base: one policy, one latency model, one action per env step.

Every wrapper (open loop, ACT temporal ensembling, BID, fast re-inference, PPC) is a
:class:`ChunkWrapper`::

    wrapper.reset(seed)                 # new episode: resets the policy too
    for tick in range(200):
        action = wrapper.act(snapshot)  # (7,), once per env step, snapshot.tick == tick
    wrapper.policy_calls, wrapper.diagnostics()

``act`` runs the same three phases at every tick, so that all wrappers see the same
latency model (:mod:`movebench.wrappers.latency`) and can make the same number of env steps:

1. deliver the chunk in flight if it is ready (``_on_chunk``: the wrapper's logic at
   a *chunk reset*; its wall time is the wrapper's overhead);
2. issue a policy call if the wrapper wants one and none is in flight (``_query``);
   with ``delay_steps = 0`` it is delivered in the same tick;
3. return the wrapper's action for this tick, or the hold action (zero motion,
   previous gripper command) when it has none.

:class:`PlanWrapper` is the executor shared by the wrappers that execute a plan of
rows and re-query when it runs out (open loop, fast re-inference, BID, PPC): at a
chunk reset it turns the chunk's *live* rows (the rows from the delivery tick on; the
stale ones are dropped under ``timing="drop"``, :mod:`movebench.wrappers.latency`) into the plan, and it issues the
next call ``delay_steps`` ticks before the plan ends, so the next chunk arrives as the
plan runs out and the previous actions keep executing during the delay.
"""
from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from typing import Any, ClassVar

import numpy as np

from movebench.policies.base import ChunkPolicy, Snapshot, check_chunk, chunk_size_of
from movebench.robot.action import GRIPPER_OPEN
from movebench.wrappers.latency import DEFAULT_DELAY_STEPS, DEFAULT_TIMING, LatencyModel, PendingChunk, hold_action

#: Gripper command at the start of an episode, before any action was executed
#: (fully open, :data:`movebench.robot.action.GRIPPER_OPEN`).
OPEN_GRIPPER = GRIPPER_OPEN


class ChunkWrapper(ABC):
    """Base class of all execution wrappers (module docstring for the protocol).

    Parameters
    ----------
    policy : ChunkPolicy
        The chunk policy (``chunk_size`` rows per call).
    delay_steps : int
        Inference latency ``d`` in env steps (:class:`movebench.wrappers.latency.LatencyModel`).
    initial_gripper : float
        Gripper command held before the first action of an episode.

    Attributes
    ----------
    name : str
        Wrapper name used in results keys and reports.
    latency : LatencyModel
    last_reset_tick : int or None
        Tick of the latest chunk reset (a delivered chunk); the runner checks the
        actions executed between two resets as one executed chunk.
    """

    name: ClassVar[str] = "wrapper"

    def __init__(self, policy: ChunkPolicy, *, delay_steps: int = DEFAULT_DELAY_STEPS,
                 timing: str = DEFAULT_TIMING, initial_gripper: float = OPEN_GRIPPER) -> None:
        self.policy = policy
        self.chunk_size = chunk_size_of(policy)
        self.latency = LatencyModel(delay_steps, timing)
        obs_hook = getattr(policy, "observe", None)
        self._policy_observe = obs_hook if callable(obs_hook) else None
        g = float(initial_gripper)
        if not math.isfinite(g):
            raise ValueError(f"initial_gripper: expected a finite gripper command, got {initial_gripper!r}")
        self.initial_gripper = g
        self._tick = 0
        self._gripper = g
        self._holds = 0
        self._resets: list[dict[str, Any]] = []
        self._episode_started = False
        self.last_reset_tick: int | None = None

    # ----------------------------------------------------------------- public

    @property
    def delay_steps(self) -> int:
        """Inference latency ``d`` (env steps)."""
        return self.latency.delay_steps

    @property
    def policy_calls(self) -> int:
        """Policy calls issued in this episode."""
        return self.latency.calls

    def config(self) -> dict[str, Any]:
        """The wrapper's parameters as a JSON-safe dict (goes into the results header)."""
        return {"name": self.name, "delay_steps": self.delay_steps, "timing": self.latency.timing,
                "initial_gripper": self.initial_gripper}

    def reset(self, seed: int | None = None) -> None:
        """Start an episode: reset the policy (with ``seed``), the latency model and all state."""
        self.policy.reset(seed)
        self.latency.reset()
        self._tick = 0
        self._gripper = self.initial_gripper
        self._holds = 0
        self._resets = []
        self.last_reset_tick = None
        self._reset_state(seed)
        self._episode_started = True

    def act(self, obs: Snapshot) -> np.ndarray:
        """The action ``(7,)`` for env tick ``obs.tick`` (call once per env step, in order).

        Raises
        ------
        RuntimeError
            Before :meth:`reset`.
        ValueError
            When ``obs.tick`` is not the next tick of the episode.
        """
        if not self._episode_started:
            raise RuntimeError(f"{type(self).__name__}.act called before reset(seed)")
        if not isinstance(obs, Snapshot):
            raise ValueError(f"obs: expected a movebench.policies.Snapshot, got {type(obs).__name__}")
        t = self._tick
        if obs.tick != t:
            raise ValueError(f"obs.tick: expected {t} (one act() per env step, in order), got {obs.tick}")
        self._observe(obs)
        if self._policy_observe is not None:
            # Policies with an observation history (LeRobot's diffusion queues) see
            # every tick, not only the ticks they are queried at.
            self._policy_observe(obs)
        pending = self.latency.poll(t)
        if pending is not None:
            self._deliver(pending, obs)
        if not self.latency.busy and self._wants_query(t):
            t0 = time.perf_counter()
            chunk = self._query(obs)
            self.latency.issue(t, chunk, time.perf_counter() - t0)
            pending = self.latency.poll(t)  # delay_steps == 0: available now
            if pending is not None:
                self._deliver(pending, obs)
        a = self._action(t)
        if a is None:
            a = hold_action(self._gripper)
            self._holds += 1
        else:
            a = np.array(a, dtype=float)
        self._gripper = float(a[6])
        self._tick = t + 1
        return a

    def diagnostics(self) -> dict[str, Any]:
        """Per-episode diagnostics (JSON-safe): calls, chunk resets with overhead, holds."""
        return {
            "wrapper": self.name,
            "policy_calls": self.policy_calls,
            "chunk_resets": len(self._resets),
            "hold_steps": self._holds,
            "overhead_s": [r["overhead_s"] for r in self._resets],
            "resets": [dict(r) for r in self._resets],
        }

    # ------------------------------------------------------------------ hooks

    def _reset_state(self, seed: int | None) -> None:  # noqa: B027 (optional hook)
        """Clear the subclass's per-episode state."""

    def _observe(self, obs: Snapshot) -> None:  # noqa: B027 (optional hook)
        """Read the snapshot of every tick (before any delivery or query)."""

    @abstractmethod
    def _wants_query(self, tick: int) -> bool:
        """Whether the wrapper wants a new policy call at ``tick`` (none is in flight)."""

    def _query(self, obs: Snapshot) -> np.ndarray:
        """The policy call: ``(chunk_size, 7)`` computed from ``obs`` (validated)."""
        return check_chunk(self.policy.predict_chunk(obs), self.chunk_size, type(self.policy).__name__)

    @abstractmethod
    def _on_chunk(self, pending: PendingChunk, obs: Snapshot) -> dict[str, Any]:
        """Chunk reset: take in a delivered chunk; return extra fields for the reset record."""

    @abstractmethod
    def _action(self, tick: int) -> np.ndarray | None:
        """The planned action for ``tick``, or None (the base class then holds)."""

    # --------------------------------------------------------------- internal

    def _deliver(self, pending: PendingChunk, obs: Snapshot) -> None:
        t0 = time.perf_counter()
        extra = self._on_chunk(pending, obs)
        wall = time.perf_counter() - t0
        rec: dict[str, Any] = {"issue_tick": pending.issue_tick, "ready_tick": obs.tick, "wall_s": wall,
                               "policy_s": pending.compute_s}
        rec.update(extra)
        rec.setdefault("overhead_s", wall)
        self._resets.append(rec)
        self.last_reset_tick = obs.tick


class PlanWrapper(ChunkWrapper):
    """Executor of a plan of rows, re-queried ``delay_steps`` before the plan ends.

    Subclasses implement :meth:`_plan_rows`: from the chunk's live rows (rows for
    ticks ``>=`` the delivery tick) return the rows to execute from the delivery tick
    on, plus extra record fields.
    """

    def _reset_state(self, seed: int | None) -> None:
        self._plan = np.empty((0, 7))
        self._plan_start = 0
        self._next_query = 0

    def _wants_query(self, tick: int) -> bool:
        return tick >= self._next_query

    def _action(self, tick: int) -> np.ndarray | None:
        i = tick - self._plan_start
        if 0 <= i < self._plan.shape[0]:
            return self._plan[i]
        return None

    def _on_chunk(self, pending: PendingChunk, obs: Snapshot) -> dict[str, Any]:
        stale = obs.tick - pending.row0_tick
        rows, extra = self._plan_rows(pending.chunk, stale, pending, obs)
        rows = np.asarray(rows, dtype=float)
        n = rows.shape[0]
        self._plan = rows
        self._plan_start = obs.tick
        # Issue the next call d ticks before the plan runs out (never in the past).
        self._next_query = obs.tick + max(0, n - self.delay_steps)
        extra = dict(extra)
        extra.update({"stale_rows": stale, "rows": n})
        return extra

    @abstractmethod
    def _plan_rows(self, chunk: np.ndarray, stale: int, pending: PendingChunk,
                   obs: Snapshot) -> tuple[np.ndarray, dict[str, Any]]:
        """Rows to execute from ``obs.tick`` on; ``chunk[stale:]`` are the live rows."""
