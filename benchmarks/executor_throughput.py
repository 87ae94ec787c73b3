"""Episode throughput of the executors (movebench.evaluation.executors) on this machine.

One scripted-policy run (``--envs`` x ``--trials`` seeds x open_loop, ppc_auto,
``--max-steps`` steps) per executor: in this process, a 2-process pool, 2 Ray actors on
a local Ray instance. Printed per executor:

- ``start s``: Ray only, ``ray.init`` of a local instance;
- ``first s``: from the call to the first record (worker start-up: imports, env build,
  plus one episode);
- ``total s``: all episodes;
- ``ep/s``: steady throughput, ``(n - w) / (t_last - t_w)`` with ``t_w`` the arrival of the
  w-th record (w = workers): the start-up is excluded.

Each record is the same for every executor (tests/movebench/evaluation/test_executors.py); this
measures only time.

Run: ``python benchmarks/executor_throughput.py [--trials 3] [--max-steps 200] [--workers 2]``.
"""
from __future__ import annotations

import argparse
import time
from contextlib import ExitStack

from movebench.evaluation.executors import ProcessExecutor, RayExecutor, ray_session
from movebench.evaluation.spec import EvalSpec


def measure(executor, spec: EvalSpec) -> tuple[float, float, float, int]:
    keys = sorted((k for w in spec.wrappers for k in spec.keys(w)), key=lambda k: (k.seed, k.env, k.wrapper))
    t0 = time.perf_counter()
    arrivals = [time.perf_counter() - t0 for _ in executor.run(spec, keys)]
    w = min(executor.workers, len(arrivals))
    steady = (len(arrivals) - w) / (arrivals[-1] - arrivals[w - 1]) if len(arrivals) > w else float("nan")
    return arrivals[0], arrivals[-1], steady, len(arrivals)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--envs", default="MoveBench-Static-v1,MoveBench-MovingHard-v1")
    p.add_argument("--trials", type=int, default=3)
    p.add_argument("--max-steps", type=int, default=200)
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args()
    spec = EvalSpec(envs=tuple(args.envs.split(",")), trials=args.trials, wrappers=("open_loop", "ppc_auto"),
                    max_steps=args.max_steps)
    rows = []
    for name in ("process x1", f"process x{args.workers}", f"ray x{args.workers}"):
        with ExitStack() as stack:
            start = float("nan")
            if name.startswith("ray"):
                t = time.perf_counter()
                stack.enter_context(ray_session(None, num_cpus=args.workers))
                start = time.perf_counter() - t
                executor = RayExecutor(args.workers)
            else:
                executor = ProcessExecutor(int(name.split("x")[1]))
            first, total, steady, n = measure(executor, spec)
        rows.append((name, n, start, first, total, steady))
        print(f"done: {name}", flush=True)
    print(f"\n{'executor':<12} {'episodes':>8} {'start s':>8} {'first s':>8} {'total s':>8} {'ep/s':>6}")
    for name, n, start, first, total, steady in rows:
        print(f"{name:<12} {n:>8} {start:>8.1f} {first:>8.1f} {total:>8.1f} {steady:>6.2f}")


if __name__ == "__main__":
    main()
