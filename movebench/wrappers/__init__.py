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
``async_blend``    LeRobot async client: refill + aggregation ``async_blend.py``
``rtc``            Real-Time Chunking (flow policies only)    ``rtc.py``
``feed_forward``   naive feed-forward of the target's motion   ``feed_forward.py``
``ppc_closed``,    PPC (``ppc_opt.PPC``) in that mode           ``ppc_adapter.py``
``ppc_qp``,
``ppc_auto``
``rtc_ppc``        RTC sampling, then PPC auto (flow only)     ``rtc_ppc.py``
=================  ==========================================  =====================

:func:`make_wrapper` builds one by name; :func:`parse_wrapper_options` reads the
``KEY=VALUE,...`` options of the wrappers in :data:`WRAPPER_OPTIONS`. ``ppc_opt`` imports
its QP backends only when a PPC wrapper solves its first QP, so the other wrappers never
need them.
"""
from __future__ import annotations

from typing import Any

from movebench.wrappers.act_te import ACTTemporalEnsembleWrapper
from movebench.wrappers.async_blend import AsyncBlendWrapper
from movebench.wrappers.base import ChunkWrapper, PlanWrapper
from movebench.wrappers.bid import BidirectionalDecodingWrapper
from movebench.wrappers.fast_reinfer import FastReinferWrapper
from movebench.wrappers.feed_forward import FeedForwardWrapper
from movebench.wrappers.open_loop import OpenLoopWrapper
from movebench.wrappers.ppc_adapter import PPCWrapper
from movebench.wrappers.rtc import RTCWrapper
from movebench.wrappers.rtc_ppc import RTCPPCWrapper

#: Wrapper names accepted by :func:`make_wrapper`, in the protocol's (and the report's) order:
#: the bare policy, the latency/chunking baselines, the naive feed-forward, then PPC (and RTC + PPC).
WRAPPER_NAMES: tuple[str, ...] = ("open_loop", "act_te", "bid", "fast_reinfer", "async_blend", "rtc", "feed_forward",
                                  "ppc_closed", "ppc_qp", "ppc_auto", "rtc_ppc")
#: Wrappers that need a flow-matching policy (a velocity field to guide): named explicitly,
#: never part of ``--wrappers all`` (which every chunk policy with ``sample_chunks`` runs).
FLOW_ONLY_WRAPPERS: tuple[str, ...] = ("rtc", "rtc_ppc")

#: Options each configurable wrapper takes as ``KEY=VALUE`` (:func:`parse_wrapper_options`):
#: constructor keyword -> (type, whether ``none`` is allowed).
WRAPPER_OPTIONS: dict[str, dict[str, tuple[type, bool]]] = {
    "async_blend": {"chunk_size_threshold": (float, False), "aggregate_fn_name": (str, False),
                    "actions_per_chunk": (int, True), "gripper_aggregate": (str, True),
                    "similarity_atol_deg": (float, True)},
    "bid": {"noise_scale": (float, True), "n_samples": (int, False), "overlap": (int, False),
            "num_mode": (int, False)},
    "rtc": {"horizon": (int, False), "prefix_attention_horizon": (int, True), "schedule": (str, False),
            "max_guidance_weight": (float, False)},
    "rtc_ppc": {"prefix_attention_horizon": (int, True), "schedule": (str, False),
                "max_guidance_weight": (float, False), "guide": (str, False)},
    "feed_forward": {"horizon": (int, False), "use_accel": (bool, False), "latency_lead": (bool, False),
                     "catch_up": (bool, False), "gates": (bool, False), "sim_velocity_gate": (bool, False)},
}


def _option_value(name: str, key: str, text: str, kind: type, nullable: bool) -> Any:
    low = text.strip().lower()
    if nullable and low == "none":
        return None
    try:
        if kind is bool:
            if low not in ("true", "false"):
                raise ValueError
            return low == "true"
        if kind is int:
            return int(text)
        if kind is float:
            return float(text)
    except ValueError:
        allowed = " or none" if nullable else ""
        raise ValueError(f"{name} option {key}: expected a {kind.__name__}{allowed}, got {text!r}") from None
    return text.strip()


def parse_wrapper_options(name: str, spec: str) -> dict[str, Any]:
    """``"aggregate_fn_name=average,chunk_size_threshold=0.3"`` -> constructor keywords of ``name``.

    Parameters
    ----------
    name : str
        A wrapper of :data:`WRAPPER_OPTIONS`.
    spec : str
        Comma-separated ``key=value`` pairs (empty: no option). Booleans are
        ``true``/``false``; ``none`` where the option allows it.

    Raises
    ------
    ValueError
        Naming the wrapper and the option: an unknown wrapper or key, a repeated key, a
        pair without ``=``, or a value of the wrong type. The values themselves are
        checked by the wrapper's constructor (e.g. a threshold outside [0, 1]).
    """
    if name not in WRAPPER_OPTIONS:
        raise ValueError(f"wrapper options: {name!r} takes none; wrappers with options: {list(WRAPPER_OPTIONS)}")
    known = WRAPPER_OPTIONS[name]
    out: dict[str, Any] = {}
    for item in filter(None, (p.strip() for p in spec.split(","))):
        key, eq, value = (x.strip() for x in item.partition("="))
        if not eq or not key:
            raise ValueError(f"{name} options: expected key=value pairs, got {item!r} in {spec!r}")
        if key not in known:
            raise ValueError(f"{name} options: {key!r} is not an option; options: {sorted(known)}")
        if key in out:
            raise ValueError(f"{name} options: {key} is given twice in {spec!r}")
        out[key] = _option_value(name, key, value, *known[key])
    return out


def make_wrapper(name: str, policy: Any, **kwargs: Any) -> ChunkWrapper:
    """Build the wrapper ``name`` around ``policy``.

    ``kwargs`` go to the wrapper's constructor (e.g. ``delay_steps``; for PPC
    ``velocity`` (required), ``config``, ``jacobian_fn`` (also ``rtc_ppc``); for ``feed_forward``
    ``velocity`` (default: the oracle) and ``config``).
    """
    simple = {"open_loop": OpenLoopWrapper, "act_te": ACTTemporalEnsembleWrapper,
              "bid": BidirectionalDecodingWrapper, "fast_reinfer": FastReinferWrapper,
              "async_blend": AsyncBlendWrapper, "feed_forward": FeedForwardWrapper, "rtc": RTCWrapper}
    if name in simple:
        return simple[name](policy, **kwargs)
    if name in ("ppc_closed", "ppc_qp", "ppc_auto", "rtc_ppc"):
        if "velocity" not in kwargs:
            raise ValueError(f"make_wrapper({name!r}): a velocity source is required (velocity=...)")
        if name == "rtc_ppc":
            return RTCPPCWrapper(policy, **kwargs)
        return PPCWrapper(policy, mode=name[4:], **kwargs)
    raise ValueError(f"wrapper: expected one of {WRAPPER_NAMES}, got {name!r}")


__all__ = [
    "WRAPPER_NAMES",
    "WRAPPER_OPTIONS",
    "FLOW_ONLY_WRAPPERS",
    "RTCWrapper",
    "RTCPPCWrapper",
    "ACTTemporalEnsembleWrapper",
    "AsyncBlendWrapper",
    "BidirectionalDecodingWrapper",
    "ChunkWrapper",
    "FastReinferWrapper",
    "FeedForwardWrapper",
    "OpenLoopWrapper",
    "PlanWrapper",
    "make_wrapper",
    "parse_wrapper_options",
]
