"""Per-solve wall time of every QP backend on PPC-shaped problems (docs/solvers.md).

Usage::

    .venv/bin/python benchmarks/solvers_latency.py [--repeats 400] [--windows 2 8 10 16]
    .venv/bin/python benchmarks/solvers_latency.py --plugins   # CasADi plugin survey

The problem is the constrained PPC QP of SPEC §5 in its well-scaled variables
``x = [s, d_0..d_{w-1}]``, ``s = (alpha - 1) |dp|`` (n = 1 + 3w): the tracking cost
of SPEC §2 (lambda = 1), the pace bounds ``0 <= s <= (T/K - 1)|dp|``, the
per-axis V_max box on every step and the workspace box on every waypoint
(m = 6w rows). It is written out here so that this script depends on
``solvers`` only. Two regimes:

* ``free``   no constraint active at the optimum (a slow target);
* ``active`` the V_max box cut at 60 % of the largest planned step, so several
  rows are active (what ``mode="auto"`` hands to the QP);
* ``active, same P/A`` as ``active`` but dp is held fixed, so only q, l, u change
  between calls (the best case for warm-started solvers: no refactorisation).

Otherwise every call gets a freshly drawn problem (new dp, v, a: new P, A, q, l,
u), as PPC does at each chunk reset; problems are built before timing. Timed:
``Backend.solve`` (Python glue included) on a warm backend whose workspace for
that window exists. One CPU thread. p50 / p99 in microseconds of wall time, and
of this thread's CPU time (``time.thread_time``), which leaves out the time the
OS gave to other processes: on a shared machine wall-time p99 mostly measures
preemption.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402
from time import perf_counter, thread_time  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import solvers  # noqa: E402

T, K, DT_S, V_MAX_MPS = 16, 2, 0.05, 1.0
WORKSPACE_M = (np.array([-0.4, -0.4, 0.0]), np.array([0.4, 0.4, 0.3]))

CONFIGS = (  # (label, backend, options, repeats factor)
    ("daqp", "daqp", {}, 1.0),
    ("osqp", "osqp", {}, 1.0),
    ("casadi/daqp", "casadi", {"plugin": "daqp"}, 1.0),
    ("casadi/qpoases", "casadi", {"plugin": "qpoases"}, 0.5),
    ("cvxpy (ref)", "cvxpy", {"use_cones": False}, 0.05),
)


def ppc_problem(rng: np.random.Generator, w: int, active: bool,
                dp: np.ndarray | None = None) -> solvers.QPProblem:
    """The PPC QP of SPEC §5 for window ``w`` (see the module docstring)."""
    if dp is None:
        dp = np.array([0.010, 0.0, -0.002]) + 0.002 * rng.standard_normal(3)  # m / step
    dp_norm = float(np.linalg.norm(dp))
    dp_hat = dp / dp_norm
    v_d = 0.004 * rng.standard_normal(3)                                    # m / step
    a_d = 0.0003 * rng.standard_normal(3)                                   # m / step^2
    n = 1 + 3 * w
    # Waypoint j (1..w) of the correction: j s dp_hat + sum_{i<j} d_i (minus j dp).
    M = np.zeros((3 * w, n))
    target = np.zeros(3 * w)
    for j in range(1, w + 1):
        r = slice(3 * (j - 1), 3 * j)
        M[r, 0] = j * dp_hat
        for i in range(j):
            M[r, 1 + 3 * i:4 + 3 * i] = np.eye(3)
        target[r] = j * v_d + 0.5 * j * j * a_d
    P = M.T @ M
    P[1:, 1:] += np.eye(3 * w)                                             # lambda = 1
    q = -M.T @ target
    step_max = 0.6 * np.abs(dp + v_d).max() if active else V_MAX_MPS * DT_S
    # Step k moves dp + s dp_hat + d_k: per-axis box of half-width step_max.
    A_v = np.zeros((3 * w, n))
    A_v[:, 0] = np.tile(dp_hat, w)
    A_v[:, 1:] = np.eye(3 * w)
    l_v, u_v = np.tile(-step_max - dp, w), np.tile(step_max - dp, w)
    tcp = np.array([0.1, 0.0, 0.15])
    nominal = np.concatenate([tcp + j * dp for j in range(1, w + 1)])
    l_w, u_w = np.tile(WORKSPACE_M[0], w) - nominal, np.tile(WORKSPACE_M[1], w) - nominal
    lb = np.full(n, -np.inf)
    ub = np.full(n, np.inf)
    lb[0], ub[0] = 0.0, (T / K - 1.0) * dp_norm
    return solvers.QPProblem(P, q, np.vstack([A_v, M]), np.concatenate([l_v, l_w]),
                             np.concatenate([u_v, u_w]), lb, ub,
                             row_labels=("vmax",) * (3 * w) + ("workspace",) * (3 * w))


def measure(backend: solvers.Backend, problems: list[solvers.QPProblem]) -> dict:
    backend.prepare(problems[0])
    for p in problems[:5]:                                                  # warm-up
        backend.solve(p)
    times, cpu, iters, statuses, sols = [], [], [], {}, []
    for p in problems:
        c0 = thread_time()
        t0 = perf_counter()
        sol = backend.solve(p)
        t1 = perf_counter()
        cpu.append(thread_time() - c0)
        times.append(t1 - t0)
        iters.append(sol.iterations)
        statuses[sol.status] = statuses.get(sol.status, 0) + 1
        sols.append(sol)
    us = np.array(times) * 1e6
    cpu_us = np.array(cpu) * 1e6
    return {"p50": np.percentile(us, 50), "p99": np.percentile(us, 99),
            "cpu50": np.percentile(cpu_us, 50), "cpu99": np.percentile(cpu_us, 99),
            "iters": float(np.median(iters)), "statuses": statuses, "sols": sols}


PLUGINS = ("daqp", "qpoases", "osqp", "qrqp", "highs", "piqp", "proxqp")


def plugin_survey(args) -> None:
    """CasADi plugins on the ``active`` regime: speed, failures, accuracy vs DAQP."""
    print("| plugin | window | p50 us | CPU p99 us | not solved | max rel. err vs daqp |")
    print("|---|---|---|---|---|---|")
    for w in args.windows:
        rng = np.random.default_rng(args.seed + 7 * w)
        problems = [ppc_problem(rng, w, True) for _ in range(args.repeats)]
        baseline = measure(solvers.backend_class("daqp")(), problems)["sols"]
        for plugin in PLUGINS:
            try:
                res = measure(solvers.backend_class("casadi")(plugin=plugin), problems)
            except RuntimeError as exc:  # a plugin missing from this CasADi build
                print(f"| {plugin} | {w} | - | - | {str(exc).splitlines()[-1][:60]} | - |")
                continue
            bad = sum(v for k, v in res["statuses"].items() if k != "solved")
            errs = [float(np.max(np.abs(s.x - b.x)) / max(np.max(np.abs(b.x)), 1e-3))
                    for s, b in zip(res["sols"], baseline) if s.status == "solved"]
            err = f"{max(errs):.1e}" if errs else "-"
            print(f"| {plugin} | {w} | {res['p50']:.0f} | {res['cpu99']:.0f} | "
                  f"{bad}/{len(problems)} | {err} |", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=400)
    parser.add_argument("--windows", type=int, nargs="+", default=[2, 8, 10, 16])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--plugins", action="store_true",
                        help="survey the CasADi QP plugins instead (default 40 repeats)")
    args = parser.parse_args()
    avail = solvers.available()
    print(f"# python {platform.python_version()}, numpy {np.__version__}, "
          f"{platform.processor() or platform.machine()}, 1 thread, "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    if args.plugins:
        if "--repeats" not in sys.argv:
            args.repeats = 40
        plugin_survey(args)
        return
    print("| regime | window | n | m | backend | p50 us | p99 us | CPU p50 us | CPU p99 us | "
          "iters (median) | max rel. err vs daqp | statuses |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for regime in ("free", "active", "active, same P/A"):
        active = regime != "free"
        for w in args.windows:
            rng = np.random.default_rng(args.seed + 1000 * w + int(active))
            dp = np.array([0.010, 0.001, -0.002]) if regime == "active, same P/A" else None
            problems = [ppc_problem(rng, w, active, dp) for _ in range(args.repeats)]
            baseline = None
            for label, name, options, factor in CONFIGS:
                if not avail[name]:
                    continue
                count = max(20, int(args.repeats * factor))
                res = measure(solvers.backend_class(name)(**options), problems[:count])
                if baseline is None:
                    baseline = res["sols"]
                errs = [float(np.max(np.abs(s.x - b.x)) / max(np.max(np.abs(b.x)), 1e-3))
                        for s, b in zip(res["sols"], baseline)
                        if s.status == "solved" and b.status == "solved"]
                err = f"{max(errs):.1e}" if errs else "-"
                status = ", ".join(f"{k} {v}" for k, v in sorted(res["statuses"].items()))
                print(f"| {regime} | {w} | {1 + 3 * w} | {6 * w} | {label} | "
                      f"{res['p50']:.0f} | {res['p99']:.0f} | {res['cpu50']:.0f} | "
                      f"{res['cpu99']:.0f} | {res['iters']:.0f} | "
                      f"{err} | {status} |", flush=True)


if __name__ == "__main__":
    main()
