"""RTC and PPC composed: real-time chunking for the latency, PPC for the target's motion (issue 10).

RTC (:mod:`movebench.wrappers.rtc`) keeps consecutive chunks continuous under
inference latency: the new chunk is sampled by guided flow integration so that its
first rows agree with the actions the robot executes while it is being computed. It
knows nothing of the target. PPC (:mod:`movebench.wrappers.ppc_adapter`) corrects a
chunk's pace and path for the target's motion and knows nothing of the sampler. They
act on different things, so they compose in one order only: **RTC samples, then PPC
corrects** the delivered chunk's live rows (PPC cannot run before a chunk exists, and
RTC's guidance is a property of sampling). The choice that remains is what RTC's
"previous chunk" is (``guide``):

``"executed"`` (default)
    The plan the robot is executing: PPC's corrected rows. The frozen prefix is then
    exactly what runs during the delay (RTC's contract, bit for bit), and the guided
    rows continue the *corrected* motion. The plan ends where PPC's window ends, so
    after the ``d`` frozen rows nothing is left to guide toward (the mask's end is
    clipped to the rows the previous chunk has left, as in RTC).
``"raw"``
    The previous chunk as RTC sampled it, before PPC: RTC runs as if PPC were not
    there (its full soft mask over the rows past the previous execution horizon), and
    PPC corrects the result. The frozen rows are the raw rows, not the executed ones,
    and the raw chunk's row ``i`` is for ``i`` ticks after its row 0 only when PPC's
    pace is 1.

docs/wrapper.md ("RTC + PPC") has the measurement behind the default. Under
``timing="shift"`` no row of the new chunk lies in the delay and, with
``guide="executed"``, the executing plan ends where the new chunk starts: nothing is
frozen or guided and ``rtc_ppc`` is ``ppc_auto`` with the policy's plain sampler
(``drop`` is RTC's definition; report it there).

Everything else is :class:`~movebench.wrappers.ppc_adapter.PPCWrapper`'s: the velocity
source, the latency lead, the constraints, the gates, the per-reset trace; each reset
record also has RTC's ``frozen_rows`` and ``guided_rows``.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from movebench.policies.base import ChunkPolicy, Snapshot
from movebench.policies.flow_head import has_flow_head
from movebench.wrappers.latency import PendingChunk
from movebench.wrappers.ppc_adapter import PPCWrapper
from movebench.wrappers.rtc import DEFAULT_MAX_GUIDANCE_WEIGHT, DEFAULT_SCHEDULE, RTCSampling, check_rtc_settings
from movebench.wrappers.velocity import VelocitySource

#: What RTC guides toward (module docstring).
GUIDES = ("executed", "raw")
DEFAULT_GUIDE = "executed"


class RTCPPCWrapper(RTCSampling, PPCWrapper):
    """RTC sampling, then PPC on the delivered chunk (module docstring).

    Parameters
    ----------
    policy : FlowChunkPolicy
        A flow-matching chunk policy with the flow hook
        (:func:`movebench.policies.flow_head.has_flow_head`).
    velocity : VelocitySource
        As :class:`~movebench.wrappers.ppc_adapter.PPCWrapper`.
    mode : {"closed", "qp", "auto"}
        PPC's mode (default ``"auto"``).
    prefix_attention_horizon : int, optional
        RTC's mask end (rows); default ``chunk_size - min(config.T, config.H_eff)``:
        the rows of a chunk past PPC's window at pace 1 (6 for 16-row chunks), as RTC's
        ``chunk_size - horizon``.
    schedule, max_guidance_weight :
        RTC's soft-mask schedule and guidance clip (:class:`~movebench.wrappers.rtc.RTCWrapper`).
    guide : {"executed", "raw"}
        RTC's previous chunk: PPC's executed plan, or RTC's own uncorrected sample.
    **ppc_kwargs :
        :class:`~movebench.wrappers.ppc_adapter.PPCWrapper`'s keywords (``config``,
        ``jacobian_fn``, ``delay_steps``, ``timing``, ...).
    """

    def __init__(self, policy: ChunkPolicy, velocity: VelocitySource, *, mode: str = "auto",
                 prefix_attention_horizon: int | None = None, schedule: str = DEFAULT_SCHEDULE,
                 max_guidance_weight: float = DEFAULT_MAX_GUIDANCE_WEIGHT, guide: str = DEFAULT_GUIDE,
                 **ppc_kwargs: Any) -> None:
        if not has_flow_head(policy):
            raise ValueError(f"policy: rtc_ppc needs a flow-matching chunk policy with a velocity field "
                             f"(movebench.policies.flow.FlowChunkPolicy); {type(policy).__name__} has none "
                             f"(train one with movebench train --arch flow)")
        if guide not in GUIDES:
            raise ValueError(f"guide: expected one of {GUIDES}, got {guide!r}")
        super().__init__(policy, velocity, mode=mode, **ppc_kwargs)
        cfg = self.ppc.config
        self.guide = guide
        self.prefix_attention_horizon, self.schedule, self.max_guidance_weight = check_rtc_settings(
            self.chunk_size, min(cfg.T, cfg.H_eff), prefix_attention_horizon, schedule, max_guidance_weight)

    @property
    def name(self) -> str:  # type: ignore[override]
        return "rtc_ppc"

    def config(self) -> dict[str, Any]:
        return {**super().config(), "prefix_attention_horizon": self.prefix_attention_horizon,
                "schedule": self.schedule, "max_guidance_weight": self.max_guidance_weight, "guide": self.guide}

    def _reset_state(self, seed: int | None) -> None:
        super()._reset_state(seed)
        self._raw: tuple[int, np.ndarray] | None = None  # (row-0 tick, RTC's chunk before PPC)
        self._query_info: dict[str, Any] = {}

    def _query(self, obs: Snapshot) -> np.ndarray:
        if self.guide == "executed":
            return self._rtc_query(obs, None if self._raw is None else (self._plan_start, self._plan))
        return self._rtc_query(obs, self._raw)

    def _plan_rows(self, chunk: np.ndarray, stale: int, pending: PendingChunk,
                   obs: Snapshot) -> tuple[np.ndarray, dict[str, Any]]:
        self._raw = (pending.ready_tick if pending.row0_tick is None else pending.row0_tick, chunk)
        rows, extra = super()._plan_rows(chunk, stale, pending, obs)
        return rows, {**extra, **self._query_info}
