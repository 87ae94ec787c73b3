"""Per-reset cost of ``PPC.correct`` on the inputs real MoveBench episodes give it (issue 9).

The evaluation records ``overhead_s`` (wall time of ``PPC.correct`` inside each
episode), but that time moves with the machine's load and with everything else the
evaluation runs beside it. This script separates the two:

1. it runs a few episodes of a policy under a PPC wrapper in this process and records
   every ``reset_episode`` / ``observe_tcp`` / ``correct`` call the wrapper makes (the
   arrays copied; the reachability cut oracle kept as the live callable), and the env
   step's wall time;
2. it replays those calls on the same ``PPC`` object, episode by episode, ``--repeats``
   times, timing each ``correct`` with this thread's CPU clock (``--clock cpu``, the
   default: other processes on a shared machine do not count) or wall time, checks
   that every replayed chunk equals the recorded one bit for bit, and prints per reset
   mode (bypass, identity, closed, qp, fallback): resets, share of resets and of time,
   mean / p50 / p99 in microseconds (per call, the median over the repeats: not the
   best, since inside an episode every call runs once, after an env step has evicted
   its data from the caches), and the mean against the env step.

Run::

    .venv/bin/python benchmarks/ppc_in_episode.py                       # flow policy, 4 envs x 3 seeds
    .venv/bin/python benchmarks/ppc_in_episode.py --policy scripted --seeds 5
    .venv/bin/python benchmarks/ppc_in_episode.py --profile 30         # + cProfile of one replay

Seeds start at 5000 (outside the protocol's 0..99 and the demonstrations').
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import copy  # noqa: E402
import cProfile  # noqa: E402
import pstats  # noqa: E402
from collections import defaultdict  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402
from time import perf_counter_ns, thread_time_ns  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from movebench.evaluation.results import EpisodeKey  # noqa: E402
from movebench.evaluation.spec import EvalSpec  # noqa: E402
from movebench.evaluation.worker import make_worker  # noqa: E402

DEFAULT_ENVS = ("MoveBench-Static-v1", "MoveBench-MovingHard-v1", "MoveBench-AccelMedium-v1",
                "MoveBench-RandomWalk-v1")


@dataclass
class Episode:
    """The PPC calls of one episode, in order: ``("observe", tcp)`` or ``("correct", args, kwargs, out)``."""

    calls: list[tuple] = field(default_factory=list)
    env_step_s: list[float] = field(default_factory=list)


def _copy(x: Any) -> Any:
    return np.array(x, copy=True) if isinstance(x, np.ndarray) else x


def record(spec: EvalSpec, wrapper_name: str, keys: list[EpisodeKey]) -> tuple[Any, list[Episode]]:
    """Run ``keys`` under ``wrapper_name``; return its ``PPC`` and each episode's calls."""
    worker = make_worker(spec)
    wrapper = worker.wrapper(wrapper_name)
    ppc = wrapper.ppc
    episodes: list[Episode] = []
    orig_observe, orig_correct = ppc.observe_tcp, ppc.correct

    def observe(p_tcp: Any) -> None:
        episodes[-1].calls.append(("observe", _copy(p_tcp)))
        orig_observe(p_tcp)

    def correct(chunk: np.ndarray, v: Any, **kw: Any) -> Any:
        out = orig_correct(chunk, v, **kw)
        episodes[-1].calls.append(("correct", (_copy(chunk), _copy(v)),
                                   {k: _copy(x) for k, x in kw.items()}, out.chunk.copy()))
        return out

    ppc.observe_tcp, ppc.correct = observe, correct
    try:
        for key in keys:
            episodes.append(Episode())
            rec = worker.run(key)
            if rec.error is not None:
                raise RuntimeError(f"{key}: {rec.error}")
            episodes[-1].env_step_s = list(rec.env_step_s)
    finally:
        del ppc.observe_tcp, ppc.correct
        worker.close()
    return ppc, episodes


def _mode(trace: Any) -> str:
    return "bypass" if trace.bypass_reason is not None else str(trace.mode)


def replay(ppc: Any, episodes: list[Episode], clock: Any) -> tuple[list[int], list[str]]:
    """One replay of every episode: per-``correct`` times (ns) and reset modes.

    Raises
    ------
    AssertionError
        When a replayed chunk differs from the recorded one.
    """
    times: list[int] = []
    modes: list[str] = []
    for ep in episodes:
        ppc.reset_episode()
        for call in ep.calls:
            if call[0] == "observe":
                ppc.observe_tcp(call[1])
                continue
            _, (chunk, v), kw, want = call
            t0 = clock()
            out = ppc.correct(chunk, v, **kw)
            times.append(clock() - t0)
            modes.append(_mode(ppc.trace[-1]))
            if not np.array_equal(out.chunk, want):
                raise AssertionError("a replayed chunk differs from the recorded one: the replay is not faithful")
    return times, modes


def table(times_ns: np.ndarray, modes: list[str], env_step_ms: float) -> str:
    us = times_ns / 1e3
    total = us.sum()
    lines = ["| reset mode | resets | share of resets | share of time | mean us | p50 us | p99 us |",
             "|---|---|---|---|---|---|---|"]
    by: dict[str, list[int]] = defaultdict(list)
    for i, m in enumerate(modes):
        by[m].append(i)
    for m in sorted(by, key=lambda k: -len(by[k])):
        x = us[by[m]]
        lines.append(f"| {m} | {len(x)} | {len(x) / len(us):.1%} | {x.sum() / total:.1%} | {x.mean():.0f} | "
                     f"{np.percentile(x, 50):.0f} | {np.percentile(x, 99):.0f} |")
    lines.append(f"| **all** | {len(us)} | 100 % | 100 % | **{us.mean():.0f}** | {np.percentile(us, 50):.0f} | "
                 f"{np.percentile(us, 99):.0f} |")
    lines += ["", f"Env step (wall, recording episodes): {env_step_ms:.2f} ms mean; PPC mean per reset = "
              f"**{us.mean() / 1e3 / env_step_ms:.1%}** of it, median {np.percentile(us, 50) / 1e3 / env_step_ms:.1%}."]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--policy", default="bc:checkpoints/flow_movebench")
    ap.add_argument("--wrapper", default="ppc_auto", help="a PPC wrapper: ppc_auto, ppc_qp, ppc_closed")
    ap.add_argument("--envs", default=",".join(DEFAULT_ENVS))
    ap.add_argument("--seeds", type=int, default=3, help="seeds per env")
    ap.add_argument("--seed-offset", type=int, default=5000)
    ap.add_argument("--repeats", type=int, default=5, help="replays; each call's median time is kept")
    ap.add_argument("--clock", choices=("cpu", "wall"), default="cpu")
    ap.add_argument("--profile", type=int, default=0, metavar="N",
                    help="also print the N most expensive functions (cumulative) of one replay")
    args = ap.parse_args()
    envs = tuple(e.strip() for e in args.envs.split(",") if e.strip())
    spec = EvalSpec(policy=args.policy, wrappers=(args.wrapper,), envs=envs, trials=args.seeds,
                    seed_offset=args.seed_offset)
    keys = spec.keys(args.wrapper)
    ppc, episodes = record(spec, args.wrapper, keys)
    clock = thread_time_ns if args.clock == "cpu" else perf_counter_ns
    runs: list[list[int]] = []
    modes: list[str] = []
    for _ in range(args.repeats):
        t, modes = replay(ppc, episodes, clock)
        runs.append(t)
    per_call = np.median(np.asarray(runs, dtype=float), axis=0)
    env_ms = 1e3 * float(np.mean([s for ep in episodes for s in ep.env_step_s]))
    print(f"{args.policy} + {args.wrapper}, {len(envs)} envs x {args.seeds} seeds from {args.seed_offset}, "
          f"clock {args.clock}, median of {args.repeats} replays per call (every replayed chunk equal to the "
          f"recorded one)\n")
    print(table(per_call, modes, env_ms))
    if args.profile:
        prof = cProfile.Profile()
        prof.enable()
        replay(ppc, copy.copy(episodes), clock)
        prof.disable()
        pstats.Stats(prof).sort_stats("cumulative").print_stats(args.profile)


if __name__ == "__main__":
    main()
