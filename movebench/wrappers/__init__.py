"""Execution wrappers: how a chunk policy's output becomes one action per env step (SPEC §7).

All share :class:`~movebench.wrappers.base.ChunkWrapper` (``reset(seed)``,
``act(obs) -> (7,)``, ``policy_calls``, ``diagnostics()``) and the inference-latency
model of :mod:`movebench.wrappers.latency`. One file per method:

=================  ==========================================  =====================
name               method                                      file
=================  ==========================================  =====================
``open_loop``      bare policy, 10 rows per chunk              ``open_loop.py``
``act_te``         ACT temporal ensembling                     ``act_te.py``
``bid``            Bidirectional Decoding                      ``bid.py``
``fast_reinfer``   re-query every 2 steps (DynamicVLA cadence) ``fast_reinfer.py``
``ppc_closed``,    PPC (``ppc_opt.PPC``) in that mode           ``ppc_adapter.py``
``ppc_qp``,
``ppc_auto``
=================  ==========================================  =====================

:func:`make_wrapper` builds one by name. ``ppc_opt`` imports its QP backends only
when a PPC wrapper solves its first QP, so the other wrappers never need them.
"""
from __future__ import annotations

from typing import Any

from movebench.wrappers.act_te import ACTTemporalEnsembleWrapper
from movebench.wrappers.base import ChunkWrapper, PlanWrapper
from movebench.wrappers.bid import BidirectionalDecodingWrapper
from movebench.wrappers.fast_reinfer import FastReinferWrapper
from movebench.wrappers.open_loop import OpenLoopWrapper
from movebench.wrappers.ppc_adapter import PPCWrapper

#: Wrapper names accepted by :func:`make_wrapper`.
WRAPPER_NAMES: tuple[str, ...] = ("open_loop", "act_te", "bid", "fast_reinfer", "ppc_closed", "ppc_qp", "ppc_auto")


def make_wrapper(name: str, policy: Any, **kwargs: Any) -> ChunkWrapper:
    """Build the wrapper ``name`` around ``policy``.

    ``kwargs`` go to the wrapper's constructor (e.g. ``delay_steps``; for PPC
    ``velocity`` (required), ``config``, ``jacobian_fn``).
    """
    simple = {"open_loop": OpenLoopWrapper, "act_te": ACTTemporalEnsembleWrapper,
              "bid": BidirectionalDecodingWrapper, "fast_reinfer": FastReinferWrapper}
    if name in simple:
        return simple[name](policy, **kwargs)
    if name in ("ppc_closed", "ppc_qp", "ppc_auto"):
        if "velocity" not in kwargs:
            raise ValueError(f"make_wrapper({name!r}): a velocity source is required (velocity=...)")
        return PPCWrapper(policy, mode=name[4:], **kwargs)
    raise ValueError(f"wrapper: expected one of {WRAPPER_NAMES}, got {name!r}")


__all__ = [
    "WRAPPER_NAMES",
    "ACTTemporalEnsembleWrapper",
    "BidirectionalDecodingWrapper",
    "ChunkWrapper",
    "FastReinferWrapper",
    "OpenLoopWrapper",
    "PlanWrapper",
    "make_wrapper",
]
