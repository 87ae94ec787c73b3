"""Deterministic inference-latency model (SPEC §7, §10).

A policy call issued at env tick ``t`` costs ``d`` env steps: its chunk becomes
available at tick ``t + d``, computed from the observation of tick ``t``. During the
delay the previously planned actions keep executing; when nothing is left the robot
holds (:func:`hold_action`). Two ways to time the delivered rows (``timing``):

``"shift"`` (default)
    The chunk starts executing at its row 0 when it arrives: the whole plan is ``d``
    ticks late. This is what a delta-action policy needs: its rows are displacements
    from the state it saw, so dropping rows would drop planned motion (with MoveBench's
    per-step TCP deltas, dropping two approach rows per chunk leaves the arm 2-3 cm
    short of where the rest of the plan assumes it is, and the dynamics-blind scripted
    policy then failed 7 of 8 MovingEasy seeds that it solved with ``d = 0``). The
    target keeps moving during the delay: that is the staleness PPC can compensate
    (``lead_steps``, :mod:`movebench.wrappers.ppc_adapter`).
``"drop"``
    Row ``i`` is the action for tick ``t + i``; the rows for ticks ``t .. t+d-1`` lie in
    the past on arrival and are dropped; the executor starts at row ``d`` (the right
    choice for absolute-pose actions).

Timeline, open-loop chunking with horizon ``H = 10``, ``d = 2``, ``timing="shift"``
(``A``, ``B``, ``C``: chunks issued at ticks 0, 10, 20; ``A3`` is row 3 of ``A``;
``.`` = hold)::

    tick      0  1  2  3 ...  9  10  11  12  13 ... 21  22
    issue     A                  B                      C
    arrive          A                    B                  C
    execute   .  .  A0 A1 ... A7 A8  A9  B0  B1 ... B9  C0

With ``timing="drop"`` the same schedule executes ``A2 .. A11``, then ``B2 ..``.

One inference engine: at most one call is in flight (a second issue while one is
pending is refused), so a wrapper that wants a chunk every step gets one every
``max(1, d)`` steps. ``d = 0`` is free inference: the chunk is available in the tick
it is issued, and both timings reduce to the textbook executor.

The model has no clock and no randomness: the same sequence of ``issue``/``poll``
calls gives the same timeline, whatever the wall time of the policy.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: The paper's VLA inference time at 20 Hz: ~64 ms = 2 env steps (SPEC §7).
DEFAULT_DELAY_STEPS = 2
#: Row timings of a delivered chunk (module docstring).
TIMINGS = ("shift", "drop")
DEFAULT_TIMING = "shift"


@dataclass(frozen=True)
class PendingChunk:
    """A policy output in flight or just delivered.

    Attributes
    ----------
    issue_tick : int
        Tick of the observation the policy saw.
    ready_tick : int
        ``issue_tick + delay_steps``: first tick the chunk can be executed.
    row0_tick : int
        Tick row 0 of ``chunk`` is meant for: ``ready_tick`` (timing "shift") or
        ``issue_tick`` (timing "drop").
    chunk : (T_policy, 7) array, or (n, T_policy, 7) for a sampling call (BID)
        The policy output.
    compute_s : float
        Wall time the policy call took (s), for diagnostics only: the delay in ticks
        is ``delay_steps`` whatever it is.
    """

    issue_tick: int
    ready_tick: int
    chunk: np.ndarray
    compute_s: float = 0.0
    row0_tick: int | None = None

    def __post_init__(self) -> None:
        if self.row0_tick is None:
            object.__setattr__(self, "row0_tick", self.ready_tick)

    @property
    def stale_rows(self) -> int:
        """Rows of the chunk for ticks before ``ready_tick`` (dropped by the executor)."""
        return self.ready_tick - self.row0_tick


class LatencyBusyError(RuntimeError):
    """A policy call was issued while another one is still in flight."""


class LatencyModel:
    """One inference engine with a fixed delay of ``delay_steps`` env steps.

    Parameters
    ----------
    delay_steps : int
        ``d >= 0``, env steps between issuing a call and its chunk being available.
    timing : {"shift", "drop"}
        How the delivered rows are timed (module docstring).

    Attributes
    ----------
    calls : int
        Policy calls issued since the last :meth:`reset` (the count every report
        shows per episode).
    """

    def __init__(self, delay_steps: int = DEFAULT_DELAY_STEPS, timing: str = DEFAULT_TIMING) -> None:
        if isinstance(delay_steps, bool) or not isinstance(delay_steps, (int, np.integer)) or delay_steps < 0:
            raise ValueError(f"delay_steps: expected an int >= 0 (env steps), got {delay_steps!r}")
        if timing not in TIMINGS:
            raise ValueError(f"timing: expected one of {TIMINGS}, got {timing!r}")
        self.delay_steps = int(delay_steps)
        self.timing = timing
        self.reset()

    def reset(self) -> None:
        """Forget any call in flight and zero the call counter (new episode)."""
        self._pending: PendingChunk | None = None
        self.calls = 0

    @property
    def busy(self) -> bool:
        """Whether a call is in flight (issued, not yet delivered by :meth:`poll`)."""
        return self._pending is not None

    def issue(self, tick: int, chunk: np.ndarray, compute_s: float = 0.0) -> PendingChunk:
        """Register a policy call made at ``tick`` with its (already computed) output.

        Raises
        ------
        LatencyBusyError
            When a call is still in flight.
        """
        if self._pending is not None:
            raise LatencyBusyError(f"a policy call issued at tick {self._pending.issue_tick} is still in flight "
                                   f"(ready at tick {self._pending.ready_tick}); cannot issue another at {tick}")
        ready = int(tick) + self.delay_steps
        p = PendingChunk(int(tick), ready, chunk, float(compute_s),
                         row0_tick=ready if self.timing == "shift" else int(tick))
        self._pending = p
        self.calls += 1
        return p

    def poll(self, tick: int) -> PendingChunk | None:
        """Deliver the call in flight if it is ready at ``tick`` (and clear it)."""
        p = self._pending
        if p is not None and p.ready_tick <= tick:
            self._pending = None
            return p
        return None


def hold_action(gripper: float) -> np.ndarray:
    """The action executed when no planned action is left: stand still, keep the grip.

    Zero translation (m/step), zero rotation (rad/step), the previous gripper command.
    """
    a = np.zeros(7)
    a[6] = gripper
    return a
