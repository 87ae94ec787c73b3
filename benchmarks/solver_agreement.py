"""Every QP backend on the recorded PPC corpus, against an exact reference (docs/solvers.md).

Usage::

    .venv/bin/python scripts/record_qp_corpus.py --out runs/qp_corpus.npz     # the corpus
    .venv/bin/python benchmarks/solver_agreement.py --corpus runs/qp_corpus.npz \\
        [--backends daqp osqp casadi-daqp casadi-qpoases cvxpy casadi-osqp ...] [--active-tol 1e-9]

The corpus holds the QPs that PPC solved in real MoveBench episodes
(``scripts/record_qp_corpus.py``, format ``tests/solvers/qp_corpus.py``). Each backend
configuration solves every problem in corpus order, with ``Backend.reset()`` at every
new episode (as ``PPC.reset_episode`` does), one instance per configuration.

The reference is **exact**: the KKT system on the active set that CVXPY/Clarabel
(``use_cones=False``, gap 1e-13) identifies, solved with LAPACK and verified
(``qp_factory.exact_solution``, the solver tests' reference: every constraint within
1e-10, every multiplier of the right sign); when Clarabel's guess does not verify, the
same on DAQP's active set; a problem where neither verifies is left out (counted).

Backend names: the rows of ``tests/tolerances.py`` (``daqp``, ``osqp``, ``casadi-daqp``,
``casadi-qpoases``, ``cvxpy``: the one tolerance table), or ``casadi-<plugin>`` for any
other CasADi plugin (no documented tolerance: reported, not judged). Per backend:

* solved: share with status ``solved`` (the other statuses listed);
* objective gap: ``|f - f_ref| / |f_ref|`` over the solved problems (median, max);
* x error: ``max_i |x_i - x_ref_i| / max(|x_ref|_inf, 1e-12)`` (max);
* violation: the largest row / bound violation of any solved x (in the row's unit:
  m/step, m, rad/step);
* active set: share of solved problems whose active set (rows and bounds within
  ``--active-tol`` of a side) equals the reference's;
* outside tol.: solved problems that break the backend's documented tolerance
  (``|x - x_ref| <= atol + rtol |x_ref|`` elementwise, violation ``<= atol``,
  ``|f - f_ref| <= atol + rtol |f_ref|``), with the worst ratio error / allowed;
* p50 / p99: ``QPSolution.solve_time_s`` (wall, Python glue included), us.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import datetime  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
from collections import Counter  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402
from pathlib import Path  # noqa: E402
from time import perf_counter  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests"), str(ROOT / "tests" / "solvers")]

import qp_corpus  # noqa: E402
from tolerances import ROWS, Case  # noqa: E402

import solvers  # noqa: E402

#: CasADi plugins besides the tolerance table's (reported, not judged). hpipm is left
#: out: it refuses the PPC structure at build (a configuration error that raises).
EXTRA_PLUGINS = ("osqp", "qrqp", "highs", "piqp", "proxqp")
DEFAULT_BACKENDS = tuple(c.id for c in ROWS) + tuple(f"casadi-{p}" for p in EXTRA_PLUGINS)
#: The guessers of the exact reference, in order of preference.
REFERENCE_GUESSERS = ("cvxpy", "daqp")


def backend_case(name: str) -> tuple[Case, bool]:
    """``(Case, judged)``: the tolerance row ``name``, or an unjudged ``casadi-<plugin>``."""
    for c in ROWS:
        if c.id == name:
            return c, True
    kind, _, plugin = name.partition("-")
    if kind == "casadi" and plugin:
        return Case(name, "casadi", {"plugin": plugin}), False
    known = ", ".join(c.id for c in ROWS)
    raise SystemExit(f"--backends: {name!r} is neither a row of tests/tolerances.py ({known}) "
                     "nor casadi-<plugin>")


@dataclass
class Result:
    """One backend's solutions over the corpus."""

    case: Case
    judged: bool
    status: list[str] = field(default_factory=list)
    x: list[np.ndarray | None] = field(default_factory=list)
    sol: list[solvers.QPSolution] = field(default_factory=list)
    time_s: list[float] = field(default_factory=list)


def solve_all(case: Case, problems: list[solvers.QPProblem], episode: np.ndarray, judged: bool,
              keep: bool) -> Result:
    """Solve every problem with a fresh instance of ``case``, reset at each new episode."""
    backend = case.make()
    res = Result(case, judged)
    last = None
    for prob, ep in zip(problems, episode):
        if ep != last:
            backend.reset()
            last = ep
        sol = backend.solve(prob)
        res.status.append(sol.status)
        res.x.append(sol.x if sol.found else None)
        res.time_s.append(sol.solve_time_s)
        if keep:
            res.sol.append(sol)
    return res


def references(problems, guesses: list[Result]) -> tuple[list[solvers.QPSolution | None], Counter]:
    """The exact reference per problem (None where no guess verifies) and which guess gave it."""
    refs: list[solvers.QPSolution | None] = []
    origin: Counter = Counter()
    for i, prob in enumerate(problems):
        try:
            ref, k = qp_corpus.exact_reference(prob, [g.sol[i] for g in guesses])
            origin[guesses[k].case.id] += 1
        except ValueError:
            ref = None
            origin["none"] += 1
        refs.append(ref)
    return refs, origin


def compare(res: Result, problems, refs, active_tol: float) -> dict[str, Any]:
    """The table row of one backend."""
    c = res.case
    gaps, xerr, viol, same, ratio = [], [], [], 0, []
    compared = outside = 0
    details = []
    for i, (prob, x, ref) in enumerate(zip(problems, res.x, refs)):
        if x is None:
            if ref is not None and res.judged and res.status[i] not in c.feasible_statuses:
                details.append((i, f"status {res.status[i]} on a feasible problem (allowed: "
                                   f"{', '.join(c.feasible_statuses)})"))
            continue
        viol.append(qp_corpus.violation(prob, x))
        if ref is None:
            continue
        compared += 1
        f, f_ref = prob.objective(x), ref.objective
        gaps.append(abs(f - f_ref) / max(abs(f_ref), 1e-12))
        xerr.append(float(np.max(np.abs(x - ref.x), initial=0.0)) / max(float(np.max(np.abs(ref.x), initial=0.0)),
                                                                        1e-12))
        same += qp_corpus.active_set(prob, x, active_tol) == qp_corpus.active_set(prob, ref.x, active_tol)
        allowed = c.atol + c.rtol * np.abs(ref.x)
        r = max(float(np.max(np.abs(x - ref.x) / allowed, initial=0.0)), viol[-1] / c.atol,
                abs(f - f_ref) / (c.atol + c.rtol * abs(f_ref)))
        ratio.append(r)
        outside += r > 1.0
        if r > 1.0 and res.judged:
            details.append((i, f"|x - x_ref|_inf {np.max(np.abs(x - ref.x)):.2e} (|x_ref|_inf "
                               f"{np.max(np.abs(ref.x)):.2e}), violation {viol[-1]:.2e}, f {f:.6e} vs "
                               f"{f_ref:.6e}: {r:.1f} x the allowed error"))
    t = np.array(res.time_s) * 1e6
    solved = sum(s == "solved" for s in res.status)
    others = Counter(s for s in res.status if s != "solved")
    return {
        "backend": c.id, "solved": solved, "n": len(res.status), "others": dict(others),
        "gap_med": float(np.median(gaps)) if gaps else np.nan, "gap_max": max(gaps, default=np.nan),
        "xerr_max": max(xerr, default=np.nan), "viol_max": max(viol, default=np.nan),
        "active_same": same, "compared": compared, "outside": outside if res.judged else None,
        "worst_ratio": max(ratio, default=np.nan), "tol": (c.atol, c.rtol) if res.judged else None,
        "p50_us": float(np.percentile(t, 50)), "p99_us": float(np.percentile(t, 99)),
        "details": details,
        "unexpected": sum(d[1].startswith("status") for d in details),
    }


def markdown(rows: list[dict[str, Any]], active_tol: float) -> str:
    head = ("| backend | solved | other statuses | objective gap median | objective gap max | x error max | "
            f"max violation | same active set (tol {active_tol:g}) | documented tol (atol, rtol) | "
            "outside tol. (worst ratio) | status not allowed on a feasible problem | p50 us | p99 us |")
    out = [head, "|" + "---|" * 13]
    for r in rows:
        tol = "not documented" if r["tol"] is None else f"{r['tol'][0]:.0e}, {r['tol'][1]:.0e}"
        outside = "not judged" if r["outside"] is None else f"{r['outside']} ({r['worst_ratio']:.1e})"
        others = ", ".join(f"{k} {v}" for k, v in sorted(r["others"].items())) or "-"
        out.append(
            f"| {r['backend']} | {r['solved']}/{r['n']} ({100 * r['solved'] / r['n']:.1f} %) | {others} | "
            f"{r['gap_med']:.1e} | {r['gap_max']:.1e} | {r['xerr_max']:.1e} | {r['viol_max']:.1e} | "
            f"{r['active_same']}/{r['compared']} ({100 * r['active_same'] / max(r['compared'], 1):.1f} %) | "
            f"{tol} | {outside} | {r['unexpected'] if r['tol'] is not None else '-'} | "
            f"{r['p50_us']:.0f} | {r['p99_us']:.0f} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--corpus", type=Path, default=Path("runs/qp_corpus.npz"),
                    help="corpus file (scripts/record_qp_corpus.py)")
    ap.add_argument("--backends", nargs="+", default=list(DEFAULT_BACKENDS),
                    help="tests/tolerances.py row ids or casadi-<plugin>")
    ap.add_argument("--active-tol", type=float, default=1e-9,
                    help="slack below which a row or bound counts as active (row units: m/step, m, rad/step)")
    ap.add_argument("--limit", type=int, default=None, help="only the first N problems")
    args = ap.parse_args(argv)
    if not args.corpus.is_file():
        ap.error(f"--corpus: {args.corpus} does not exist; make it with scripts/record_qp_corpus.py")
    if not args.active_tol > 0:
        ap.error(f"--active-tol: expected a slack > 0, got {args.active_tol}")
    cases = [backend_case(b) for b in args.backends]
    installed = solvers.available()
    missing = [c.id for c, _ in cases if not installed[c.backend]]
    if missing:
        ap.error(f"--backends: not installed here: {missing}")

    data = qp_corpus.load(args.corpus)
    problems = qp_corpus.unpack(data)
    episode = data["episode"]
    if args.limit is not None:
        problems, episode = problems[:args.limit], episode[:args.limit]
    load0 = os.getloadavg()
    t0 = perf_counter()
    guess_ids = {"cvxpy": "cvxpy", "daqp": "daqp"}
    results: dict[str, Result] = {}
    for c, judged in cases:
        results[c.id] = solve_all(c, problems, episode, judged, keep=c.id in guess_ids.values())
    guessers = []
    for g in REFERENCE_GUESSERS:
        if guess_ids[g] not in results:
            c = backend_case(guess_ids[g])[0]
            results_g = solve_all(c, problems, episode, True, keep=True)
        else:
            results_g = results[guess_ids[g]]
        guessers.append(results_g)
    refs, origin = references(problems, guessers)
    rows = [compare(results[c.id], problems, refs, args.active_tol) for c, _ in cases]
    load1 = os.getloadavg()

    act = data["active"][:len(problems)]
    names = [str(s) for s in data["constraint_names"]]
    kinds = ", ".join(f"{nm} {int(np.sum(act & (1 << i) != 0))}" for i, nm in enumerate(names))
    windows = Counter(int(w) for w in data["window"][:len(problems)])
    print(f"# Solver agreement on {len(problems)} recorded PPC problems ({args.corpus})\n")
    print(f"- command: `.venv/bin/python benchmarks/solver_agreement.py {' '.join(sys.argv[1:] if argv is None else argv)}`")
    print(f"- date: {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC; {platform.machine()}, "
          f"{os.cpu_count()} CPUs, load average {load0[0]:.1f} before / {load1[0]:.1f} after; "
          f"{perf_counter() - t0:.0f} s")
    print(f"- corpus: {np.unique(episode).size} episodes; policies {', '.join(map(str, data['policy_names']))}; "
          f"windows {dict(sorted(windows.items()))}; some constraint active (DAQP multiplier) in "
          f"{int(np.sum(act != 0))}: {kinds}")
    print(f"- exact reference verified on {len(problems) - origin['none']}/{len(problems)} problems "
          f"(active set from {', '.join(f'{k} {v}' for k, v in origin.items() if k != 'none')}"
          f"{'; none verified: ' + str(origin['none']) if origin['none'] else ''})\n")
    print(markdown(rows, args.active_tol))
    bad = [r["backend"] for r in rows if r["details"]]
    if bad:
        print(f"\nBackends with a tolerance row that break it (x, violation, objective outside the row, or a "
              f"status the row does not allow on a feasible problem): {', '.join(bad)}\n")
        envs, pols = data["env_names"], data["policy_names"]
        for r in rows:
            for i, what in r["details"]:
                print(f"- {r['backend']}: problem {i} ({envs[data['env'][i]]}, {pols[data['policy'][i]]}, seed "
                      f"{data['seed'][i]}, reset {data['reset'][i]}, window {data['window'][i]}): {what}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
