"""Per-call latency of ``ppc_opt.correct`` on one CPU thread (issue 2, item 7).

Prints a Markdown table of p50 / p90 / p99 (microseconds per chunk reset) for

* ``closed`` -- the closed form,
* ``auto`` -- no constraint active (the closed form plus the constraint check),
* ``qp/<backend>`` -- the QP with each installed backend, no constraint active,
* ``qp/daqp (vmax active)`` -- the QP with the vmax box binding (informative),
* ``batch closed`` -- ``correct_batch`` at batch 1024, per chunk,
* ``PPC.correct closed`` / ``PPC.correct auto`` -- the stateful wrapper around it
  (gates, latch, filter, trace record), oracle velocity, no constraint active
  (informative: the wrapper's own cost is the difference to the rows above),

for execution windows 2, 4, 8, 10, 16, with a met / not-met column against the
targets of issue 2. Every window uses ``T = 32, K = 2, H_eff = window`` and inputs
whose pace stays in (1, 2), so ``K_exec`` equals the window (the cost and the QP
size depend only on the window). Chunks are non-constant (policy-like jitter).

Run::

    .venv/bin/python benchmarks/latency.py            # full (a few minutes)
    .venv/bin/python benchmarks/latency.py --quick    # fewer calls
    .venv/bin/python benchmarks/latency.py --clock cpu  # thread CPU time (shared machine)
"""
from __future__ import annotations

import os

# One thread, set before NumPy is imported (BLAS pools read these at load time).
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "VECLIB_MAXIMUM_THREADS",
             "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import gc  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402
from time import perf_counter_ns, thread_time_ns  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import ppc_opt  # noqa: E402
import solvers  # noqa: E402
from ppc_opt import PPC, PPCConfig, correct, correct_batch  # noqa: E402
from ppc_opt.closed_form import solve_closed  # noqa: E402

try:  # optional: also pins BLAS pools already started by other imports
    from threadpoolctl import threadpool_limits
except ImportError:  # pragma: no cover
    threadpool_limits = None

TARGET_CLOSED_P50_US = 20.0
TARGET_CLOSED_P99_US = 50.0
TARGET_AUTO_RATIO = 1.5
TARGET_QP_P50_US = 100.0
TARGET_QP_P99_US = 300.0
TARGET_QP_MAX_WINDOW = 10
TARGET_BATCH_SPEEDUP = 10.0
BATCH = 1024


def make_cases(window: int, count: int, seed: int) -> tuple[PPCConfig, list[tuple]]:
    """Random chunks and target motions whose closed form activates no constraint."""
    rng = np.random.default_rng(seed)
    cfg = PPCConfig(T=32, K=2, H_eff=window, solver_time_limit_s=None)
    cases = []
    while len(cases) < count:
        dp = rng.normal(0.0, 1.0, 3)
        dp *= rng.uniform(0.005, 0.015) / np.linalg.norm(dp)
        v = rng.normal(0.0, 0.003, 3)
        chunk = np.zeros((32, 7))
        chunk[:, :3] = dp + rng.normal(0.0, 0.001, (32, 3))
        chunk[:, 3:6] = rng.normal(0.0, 0.02, (32, 3))
        chunk[:, 6] = 1.0
        dp_used = chunk[:2, :3].mean(axis=0)
        cf = solve_closed(dp_used, v, None, cfg)
        if cf.n != window or not (1.02 < cf.alpha_raw < 1.95):
            continue
        if np.abs(cf.alpha * chunk[:32, :3]).max() + np.abs(cf.deltas).max() > 0.04:
            continue
        cases.append((chunk, v))
    return cfg, cases


#: The clock of every measurement: wall time (perf_counter) or this thread's CPU time
#: (thread_time; excludes time the OS gave to other processes on a shared machine).
CLOCK = perf_counter_ns
CLOCK_OVERHEAD_US = 0.0


def _clock_overhead_us(clock) -> float:
    """Median cost of one clock read pair (subtracted from every measurement)."""
    ts = []
    for _ in range(20000):
        t0 = clock()
        ts.append(clock() - t0)
    return float(np.median(ts)) * 1e-3


def time_calls(fn, cases, repeats: int) -> np.ndarray:
    """Per-call time (us) of ``fn(chunk, v)`` over ``repeats`` passes through ``cases``."""
    for chunk, v in cases[:50]:                               # warm-up: caches, workspaces
        fn(chunk, v)
    out = np.empty(repeats * len(cases))
    i = 0
    clock = CLOCK
    gc.collect()
    gc.disable()
    try:
        for _ in range(repeats):
            for chunk, v in cases:
                t0 = clock()
                fn(chunk, v)
                out[i] = (clock() - t0) * 1e-3
                i += 1
    finally:
        gc.enable()
    return out - CLOCK_OVERHEAD_US


def pct(x: np.ndarray) -> tuple[float, float, float, float]:
    """(p1, p50, p90, p99). p1 approximates the uncontended cost on a shared machine."""
    return tuple(float(v) for v in np.percentile(x, [1, 50, 90, 99]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--windows", type=int, nargs="+", default=[2, 4, 8, 10, 16])
    ap.add_argument("--cases", type=int, default=400, help="distinct random problems per window")
    ap.add_argument("--repeats", type=int, default=5, help="passes over the cases (closed/auto/qp)")
    ap.add_argument("--cvxpy-cases", type=int, default=100)
    ap.add_argument("--batch-repeats", type=int, default=30)
    ap.add_argument("--quick", action="store_true", help="fewer calls (a smoke run)")
    ap.add_argument("--no-header", action="store_true", help="only the table rows (to interleave runs)")
    ap.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                    help="wall: perf_counter; cpu: this thread's CPU time (use on a shared, loaded machine)")
    args = ap.parse_args()
    global CLOCK, CLOCK_OVERHEAD_US
    CLOCK = perf_counter_ns if args.clock == "wall" else thread_time_ns
    CLOCK_OVERHEAD_US = _clock_overhead_us(CLOCK)
    if args.quick:
        args.cases, args.repeats, args.cvxpy_cases, args.batch_repeats = 100, 2, 20, 5
    if threadpool_limits is not None:
        threadpool_limits(1)

    backends = []
    for b in ("daqp", "osqp", "casadi", "cvxpy"):
        try:
            solvers.get(b)
            backends.append(b)
        except solvers.SolverError as exc:
            print(f"# skipping backend {b}: {exc}")
    if not args.no_header:
        print(f"# ppc_opt latency, one thread: Python {platform.python_version()}, NumPy {np.__version__}, "
              f"{platform.machine()} ({platform.processor() or 'cpu'})")
        print(f"# cases/window {args.cases} x {args.repeats} passes; cvxpy {args.cvxpy_cases}; "
              f"batch {BATCH} x {args.batch_repeats}; clock {args.clock} "
              f"(read overhead {CLOCK_OVERHEAD_US:.2f} us, subtracted); load average "
              f"{' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} CPUs")
        print(f"# code: {Path(ppc_opt.__file__).parent}")
        print()
        print("| case | window | p1 us | p50 us | p90 us | p99 us | target | met |")
        print("|---|---:|---:|---:|---:|---:|---|---|")

    for window in args.windows:
        cfg, cases = make_cases(window, args.cases, seed=window)
        rows = []
        closed = time_calls(lambda c, v, cfg=cfg: correct(c, v, config=cfg), cases, args.repeats)
        _, c50, c90, c99 = pct(closed)
        ok = c50 <= TARGET_CLOSED_P50_US and c99 <= TARGET_CLOSED_P99_US
        rows.append(("closed", pct(closed), f"p50 <= {TARGET_CLOSED_P50_US:g}, p99 <= {TARGET_CLOSED_P99_US:g}",
                     ok))

        def auto(c, v, cfg=cfg):
            r = correct(c, v, mode="auto", config=cfg)
            assert r.mode_used == "closed", r.mode_used
        a = pct(time_calls(auto, cases, args.repeats))
        rows.append(("auto (none active)", a, f"p50 <= {TARGET_AUTO_RATIO:g} x closed ({a[1] / c50:.2f}x)",
                     a[1] <= TARGET_AUTO_RATIO * c50))

        for backend in backends:
            bcfg = PPCConfig(**{**cfg.__dict__, "backend": backend})
            sub = cases[: args.cvxpy_cases] if backend == "cvxpy" else cases
            reps = 1 if backend == "cvxpy" else args.repeats

            def qp(c, v, bcfg=bcfg):
                r = correct(c, v, mode="qp", config=bcfg)
                assert r.mode_used == "qp" and r.status == "ok", (r.status, r.fallback_reason)
            t = pct(time_calls(qp, sub, reps))
            if backend == "daqp":
                if window <= TARGET_QP_MAX_WINDOW:
                    rows.append((f"qp/{backend} (default)", t,
                                 f"p50 <= {TARGET_QP_P50_US:g}, p99 <= {TARGET_QP_P99_US:g}",
                                 t[1] <= TARGET_QP_P50_US and t[3] <= TARGET_QP_P99_US))
                else:
                    rows.append((f"qp/{backend} (default)", t, f"(target is for window <= {TARGET_QP_MAX_WINDOW})",
                                 None))
            else:
                rows.append((f"qp/{backend}", t, "reported", None))

        # The stateful wrapper (public API only, so this script also times older code).
        for ppc_mode in ("closed", "auto"):
            ppc = PPC(cfg, mode=ppc_mode)
            ppc.reset_episode()

            def wrapped(c, v, ppc=ppc):
                ppc.correct(c, v)
            w = pct(time_calls(wrapped, cases, args.repeats))
            rows.append((f"PPC.correct {ppc_mode}", w, "reported", None))

        # Informative: the vmax box binds (fast target along a fast plan).
        fast = [(c * 3.0, v * 0 + 0.03 * c[0, :3] / np.linalg.norm(c[0, :3])) for c, v in cases[:100]]

        def qp_active(c, v, cfg=cfg):
            correct(c, v, mode="qp", config=cfg)
        rows.append(("qp/daqp (vmax active)", pct(time_calls(qp_active, fast, args.repeats)), "reported", None))

        # Batch: per-chunk time of one correct_batch call over 1024 chunks.
        rng = np.random.default_rng(window)
        pick = rng.integers(0, len(cases), BATCH)
        chunks = np.stack([cases[i][0] for i in pick])
        vs = np.stack([cases[i][1] for i in pick])
        correct_batch(chunks, vs, config=cfg)
        per = np.empty(args.batch_repeats)
        gc.collect()
        gc.disable()
        try:
            for r in range(args.batch_repeats):
                t0 = CLOCK()
                correct_batch(chunks, vs, config=cfg)
                per[r] = ((CLOCK() - t0) * 1e-3 - CLOCK_OVERHEAD_US) / BATCH
        finally:
            gc.enable()
        b = pct(per)
        rows.append((f"batch closed (B={BATCH}, per chunk)", b,
                     f">= {TARGET_BATCH_SPEEDUP:g}x cheaper than closed ({c50 / b[1]:.1f}x)",
                     c50 / b[1] >= TARGET_BATCH_SPEEDUP))

        for name, (p1, p50, p90, p99), target, ok in rows:
            met = "-" if ok is None else ("met" if ok else "NOT met")
            print(f"| {name} | {window} | {p1:.1f} | {p50:.1f} | {p90:.1f} | {p99:.1f} | {target} | {met} |",
                  flush=True)


if __name__ == "__main__":
    main()
