"""Real-Time Chunking (Black, Galliker, Levine 2025, "Real-Time Execution of Action
Chunking Flow Policies", arXiv:2506.07339; issue 10).

While a chunk executes, the next one is requested ``s`` ticks after the previous
request (the execution horizon). Its observation is ``d`` ticks old when it arrives
(``delay_steps``), and the ``d`` actions of the current chunk that run meanwhile are
the new chunk's *frozen prefix*. The new chunk is sampled by guided flow integration
(inpainting): at every Euler step of the policy's sampler the velocity is corrected
toward the previous chunk's unexecuted rows ``Y`` under a soft mask ``W``,

    A1_hat = x + (1 - t) v(x, t | o)
    v_guided = v + min(beta, (1 - t) / (t r_t^2)) * [(Y - A1_hat) * W]^T dA1_hat/dx,
    r_t^2 = (1 - t)^2 / (t^2 + (1 - t)^2)

(the paper's eq. 2-4, the reference's ``FlowPolicy.realtime_action`` in
``Physical-Intelligence/real-time-chunking-kinetix/src/model.py``; the vector-Jacobian
product is computed by torch autograd through the policy's velocity field
``FlowChunkPolicy.velocity``), and after sampling the frozen rows are replaced by the
previous chunk's rows exactly: they are what the robot executes during the delay.

Soft mask (:func:`prefix_weights`, the reference's ``get_prefix_weights``): weight 1 on
the ``d`` frozen rows, then decaying to 0 at the *prefix attention horizon* (rows of the
new chunk that still attend to the previous one), 0 after; schedules ``"exp"``,
``"linear"``, ``"ones"``, ``"zeros"`` (hard masking). Defaults and their sources:

=========================  =================  ===========================================
setting                    default            source
=========================  =================  ===========================================
execution horizon ``s``    10                 MoveBench's cap on every chunk-boundary
                                              method (``open_loop.HORIZON_CAP``); also
                                              LeRobot ``RTCConfig.execution_horizon``
prefix attention horizon   ``T - s``          kinetix ``eval_flow.py``:
                                              ``action_chunk_size - execute_horizon``
schedule                   ``"exp"``          kinetix ``RealtimeMethodConfig``
                                              (LeRobot's default is ``LINEAR``)
max guidance weight beta   5.0                kinetix ``RealtimeMethodConfig``, the paper
                                              (LeRobot's default is 10.0)
=========================  =================  ===========================================

Timing. RTC's chunk row ``i`` is the action for ``i`` ticks after its observation,
and the rows for the delay are discarded on arrival (LeRobot's
``ActionQueue._replace_actions_queue`` drops ``real_delay`` rows; the reference
executes ``prev[:d]`` then ``new[d:s]``): that is MoveBench's ``timing="drop"``
(:mod:`movebench.wrappers.latency`). Under ``"drop"`` the frozen prefix is ``d`` rows and
the executor starts at row ``d``, so no planned motion is lost. Under ``"shift"`` the
delivered chunk's row 0 is for the delivery tick: no row of the new chunk lies in the
delay, the frozen prefix is empty, and RTC reduces to soft guidance of the new chunk
toward the previous chunk's rows for the same ticks (weights from row 0).

Differences from the references (docs/wrapper.md, "RTC"):

* LeRobot's ``RTCProcessor.denoise_step`` evaluates the velocity before ``x_t``
  requires a gradient, so its correction is the weighted error itself (the Jacobian
  of ``A1_hat`` taken as the identity); this wrapper back-propagates through the
  velocity field as the reference and the paper do.
* The first chunk of an episode (no previous chunk) is plain sampling, as in both.
* One guided call counts as one policy call and costs the same latency as any other.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from movebench.policies.base import Snapshot, check_chunk
from movebench.policies.flow_head import has_flow_head
from movebench.wrappers.base import OPEN_GRIPPER, PlanWrapper
from movebench.wrappers.latency import DEFAULT_DELAY_STEPS, DEFAULT_TIMING, PendingChunk
from movebench.wrappers.open_loop import HORIZON_CAP

#: Soft-mask schedules of the reference (``PrefixAttentionSchedule``).
SCHEDULES = ("exp", "linear", "ones", "zeros")
DEFAULT_SCHEDULE = "exp"
DEFAULT_MAX_GUIDANCE_WEIGHT = 5.0


def prefix_weights(start: int, end: int, total: int, schedule: str = DEFAULT_SCHEDULE) -> np.ndarray:
    """Soft prefix mask ``(total,)`` (the reference's ``get_prefix_weights``).

    ``start`` rows (the frozen prefix) get weight 1; from ``start`` the weight decays to
    0 at ``end`` (exclusive: rows ``>= end`` get 0); ``end`` takes precedence (``start``
    is lowered to ``end``). With ``start=2, end=6, total=10``, ``"linear"`` gives
    ``1 1 4/5 3/5 2/5 1/5 0 0 0 0``; ``"exp"`` maps each weight ``w`` to
    ``w (e^w - 1) / (e - 1)``; ``"ones"`` is 1 before ``end``; ``"zeros"`` is 1 on the
    first ``start`` rows only (hard masking).
    """
    for nm, v in (("start", start), ("end", end), ("total", total)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
            raise ValueError(f"{nm}: expected an int >= 0 (chunk rows), got {v!r}")
    if schedule not in SCHEDULES:
        raise ValueError(f"schedule: expected one of {SCHEDULES}, got {schedule!r}")
    start = min(int(start), int(end))
    i = np.arange(total, dtype=float)
    if schedule == "ones":
        w = np.ones(total)
    elif schedule == "zeros":
        w = (i < start).astype(float)
    else:
        w = np.clip((start - 1 - i) / (end - start + 1) + 1, 0.0, 1.0)
        if schedule == "exp":
            w = w * np.expm1(w) / (math.e - 1)
    return np.where(i >= end, 0.0, w)


def guidance_weight(t: float, max_guidance_weight: float) -> float:
    """``min(beta, (1 - t) / t * (t^2 + (1 - t)^2) / (1 - t)^2)`` at flow time ``t`` in [0, 1).

    The paper's ``(1 - t) / (t r_t^2)`` clipped at ``beta`` (infinite at ``t = 0``: ``beta``).
    """
    if not 0.0 <= t < 1.0:
        raise ValueError(f"t: expected a flow time in [0, 1), got {t!r}")
    if t == 0.0:
        return float(max_guidance_weight)
    w = (1 - t) / t * (t * t + (1 - t) ** 2) / (1 - t) ** 2
    return float(min(w, max_guidance_weight))


def guided_sample(policy: Any, obs: Snapshot, target: np.ndarray, weights: np.ndarray,
                  max_guidance_weight: float, noise: Any = None) -> np.ndarray:
    """One chunk ``(T, 7)`` inpainted toward ``target`` by guided Euler integration.

    Parameters
    ----------
    policy : FlowChunkPolicy
        A policy with the flow hook (:func:`movebench.policies.flow_head.has_flow_head`).
    obs : Snapshot
        The observation of the call (its context is computed once).
    target : (T, 7) array
        ``Y``: the previous chunk's rows for the new chunk's ticks (m/step, rad/step,
        gripper); rows with weight 0 are ignored.
    weights : (T,) array
        The soft mask ``W`` (:func:`prefix_weights`).
    max_guidance_weight : float
        ``beta >= 0`` (0: plain sampling).
    noise : (1, T, 7) tensor, optional
        ``x_0``; default: the policy's episode generator (``policy.noise(1)``), the draw
        ``predict_chunk`` would have made.
    """
    import torch  # function-level: movebench.wrappers is imported by runs that need no torch (scripted policy)

    T = policy.chunk_size
    y = policy.to_model_space(np.asarray(target, dtype=float).reshape(1, T, -1))
    w = torch.as_tensor(np.asarray(weights, dtype=float).reshape(1, T, 1), dtype=torch.float32)
    ctx = policy.flow_context(obs)
    x = policy.noise(1) if noise is None else noise
    dt = 1.0 / policy.flow_steps
    for t in policy.time_grid():
        with torch.enable_grad():
            xg = x.detach().requires_grad_(True)
            v = policy.velocity(xg, t, ctx)
            a1 = xg + (1 - t) * v
            err = ((y - a1) * w).detach()
            (correction,) = torch.autograd.grad(a1, xg, grad_outputs=err)
        x = x + dt * (v.detach() + guidance_weight(t, max_guidance_weight) * correction)
    return policy.from_model_space(x)[0]


def check_rtc_settings(chunk_size: int, horizon: int, prefix_attention_horizon: int | None, schedule: str,
                       max_guidance_weight: float) -> tuple[int, str, float]:
    """Validated ``(prefix_attention_horizon, schedule, max_guidance_weight)`` of an RTC executor.

    ``prefix_attention_horizon=None`` is the reference's ``chunk_size - horizon``.

    Raises
    ------
    ValueError
        Naming the setting: a horizon outside ``[0, chunk_size]`` rows, an unknown
        schedule, a guidance clip that is not a finite number ``>= 0``.
    """
    pah = chunk_size - horizon if prefix_attention_horizon is None else prefix_attention_horizon
    if isinstance(pah, bool) or not isinstance(pah, (int, np.integer)) or not 0 <= pah <= chunk_size:
        raise ValueError(f"prefix_attention_horizon: expected an int in [0, {chunk_size}] (chunk rows), "
                         f"got {prefix_attention_horizon!r}")
    if schedule not in SCHEDULES:
        raise ValueError(f"schedule: expected one of {SCHEDULES}, got {schedule!r}")
    beta = float(max_guidance_weight)
    if not (math.isfinite(beta) and beta >= 0.0):
        raise ValueError(f"max_guidance_weight: expected a finite weight >= 0, got {max_guidance_weight!r}")
    return int(pah), schedule, beta


def rtc_query(policy: Any, obs: Snapshot, prev: tuple[int, np.ndarray] | None, *, delay_steps: int, timing: str,
              plan_end_tick: int, prefix_attention_horizon: int, schedule: str,
              max_guidance_weight: float) -> tuple[np.ndarray, dict[str, Any]]:
    """One RTC policy call issued at ``obs.tick``: the inpainted chunk and its record fields.

    Parameters
    ----------
    policy : FlowChunkPolicy
    obs : Snapshot
        The observation of the call.
    prev : (int, (n, 7) array) or None
        The previous chunk: the tick its row 0 is for, and its rows (per-step actions).
        None: plain sampling (the first call of an episode).
    delay_steps, timing :
        The latency model's ``d`` and row timing (row 0 of the new chunk is for
        ``obs.tick`` under ``"drop"``, ``obs.tick + d`` under ``"shift"``).
    plan_end_tick : int
        First tick the executing plan has no row for: the frozen prefix is the new
        chunk's rows for ticks ``[row 0, min(obs.tick + d, plan_end_tick))``.
    prefix_attention_horizon, schedule, max_guidance_weight :
        The mask's end (rows), its schedule and the guidance clip ``beta``
        (:func:`check_rtc_settings`); the end is clipped to the rows ``prev`` has left.

    Returns
    -------
    chunk : (T, 7) array
        Its frozen rows equal ``prev``'s rows for those ticks exactly.
    info : dict
        ``frozen_rows`` and ``guided_rows`` (rows with a non-zero mask weight).
    """
    T = policy.chunk_size
    if prev is None:
        return check_chunk(policy.predict_chunk(obs), T, type(policy).__name__), {"frozen_rows": 0, "guided_rows": 0}
    d = int(delay_steps)
    row0 = obs.tick if timing == "drop" else obs.tick + d  # LatencyModel.issue's row0_tick
    ready = obs.tick + d
    prev_row0, rows = prev
    offset = row0 - prev_row0
    left = int(min(T, max(0, rows.shape[0] - offset)))  # previous rows for ticks >= row0
    target = np.zeros((T, rows.shape[1]))
    target[:left] = rows[offset:offset + left]
    # frozen: the rows for ticks [row0, ready) the current plan executes anyway
    frozen = int(min(left, max(0, min(ready, plan_end_tick) - row0)))
    end = min(prefix_attention_horizon, left)
    w = prefix_weights(frozen, end, T, schedule)
    chunk = guided_sample(policy, obs, target, w, max_guidance_weight)
    chunk[:frozen] = target[:frozen]
    return check_chunk(chunk, T, type(policy).__name__), {"frozen_rows": frozen, "guided_rows": int(np.count_nonzero(w))}


class RTCSampling:
    """The policy call shared by :class:`RTCWrapper` and ``rtc_ppc``: :func:`rtc_query` with the
    executor's latency, its executing plan and its RTC settings (a mixin for a
    :class:`~movebench.wrappers.base.PlanWrapper` with ``prefix_attention_horizon``,
    ``schedule`` and ``max_guidance_weight``)."""

    def _rtc_query(self: Any, obs: Snapshot, prev: tuple[int, np.ndarray] | None) -> np.ndarray:
        chunk, self._query_info = rtc_query(
            self.policy, obs, prev, delay_steps=self.delay_steps, timing=self.latency.timing,
            plan_end_tick=self._plan_start + self._plan.shape[0],
            prefix_attention_horizon=self.prefix_attention_horizon, schedule=self.schedule,
            max_guidance_weight=self.max_guidance_weight)
        return chunk


class RTCWrapper(RTCSampling, PlanWrapper):
    """Real-Time Chunking on a flow-matching chunk policy (module docstring).

    Parameters
    ----------
    policy : FlowChunkPolicy
        Must offer the flow hook (``flow_context``, ``velocity``, ``noise``, ``time_grid``,
        ``to_model_space``, ``from_model_space``).
    horizon : int
        Execution horizon ``s``: rows executed per chunk from its delivery tick (so a
        request every ``s`` ticks), capped at 10 as every baseline.
    prefix_attention_horizon : int, optional
        Rows of the new chunk guided toward the previous one (``end`` of the mask);
        default ``chunk_size - horizon``; never more than the previous chunk has left.
    schedule : {"exp", "linear", "ones", "zeros"}
        Soft-mask schedule.
    max_guidance_weight : float
        ``beta >= 0``, the guidance clip (0: plain sampling; the frozen rows are still
        copied from the previous chunk).
    delay_steps, timing, initial_gripper :
        As every wrapper (:mod:`movebench.wrappers.latency`).
    """

    name = "rtc"

    def __init__(self, policy: Any, *, horizon: int = HORIZON_CAP, prefix_attention_horizon: int | None = None,
                 schedule: str = DEFAULT_SCHEDULE, max_guidance_weight: float = DEFAULT_MAX_GUIDANCE_WEIGHT,
                 delay_steps: int = DEFAULT_DELAY_STEPS, timing: str = DEFAULT_TIMING,
                 initial_gripper: float = OPEN_GRIPPER) -> None:
        if not has_flow_head(policy):
            raise ValueError(f"policy: RTC needs a flow-matching chunk policy with a velocity field "
                             f"(flow_context, velocity, noise, time_grid, to_model_space, from_model_space: "
                             f"movebench.policies.flow.FlowChunkPolicy); {type(policy).__name__} has none "
                             f"(train one with movebench train --arch flow)")
        super().__init__(policy, delay_steps=delay_steps, timing=timing, initial_gripper=initial_gripper)
        if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
            raise ValueError(f"horizon: expected an int >= 1 (env steps per chunk), got {horizon!r}")
        self.horizon = min(int(horizon), self.chunk_size)
        self.prefix_attention_horizon, self.schedule, self.max_guidance_weight = check_rtc_settings(
            self.chunk_size, self.horizon, prefix_attention_horizon, schedule, max_guidance_weight)

    def config(self) -> dict[str, Any]:
        return {**super().config(), "horizon": self.horizon, "prefix_attention_horizon": self.prefix_attention_horizon,
                "schedule": self.schedule, "max_guidance_weight": self.max_guidance_weight}

    def _reset_state(self, seed: int | None) -> None:
        super()._reset_state(seed)
        self._prev: tuple[int, np.ndarray] | None = None  # (row-0 tick, executed chunk)
        self._query_info: dict[str, Any] = {}

    def _query(self, obs: Snapshot) -> np.ndarray:
        return self._rtc_query(obs, self._prev)

    def _plan_rows(self, chunk: np.ndarray, stale: int, pending: PendingChunk,
                   obs: Snapshot) -> tuple[np.ndarray, dict[str, Any]]:
        row0 = pending.ready_tick if pending.row0_tick is None else pending.row0_tick  # PendingChunk's default
        self._prev = (row0, chunk)
        return chunk[stale:stale + self.horizon], dict(self._query_info)
