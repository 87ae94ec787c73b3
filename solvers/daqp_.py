"""DAQP backend (native ``daqp.Model``): the fastest exact solver measured here (SPEC §5).

DAQP is a dual active-set method for strictly convex dense QPs. The workspace is
one ``daqp.Model`` per structure: ``setup`` once (factorises ``P`` and forms the
constraint data), then each solve calls ``Model.update`` with only what changed
(``P`` and ``A`` are compared with the stored copies, because refreshing them
refactorises, the dominant cost at window 16) and keeps the previous *active
set* as the warm start. Simple bounds are passed natively (DAQP's first ``n``
bound entries), not as extra rows.

Time limit: passed as DAQP's ``time_limit`` setting (0 there means none). DAQP reads its clock only every 32 active-set iterations (``src/daqp.c``,
``iter % 32 == 0``), so a solve of fewer iterations (every PPC problem measured
needs 1-20) is never stopped; its clock starts inside ``daqp_solve``, so the
``update`` (refactorisation of a new ``P``) and the Python glue are not bounded.
Measured (daqp 0.11.0): at 1e-9 s a 50-iteration solve stops after 32 with exit
flag -7; an 18-iteration one converges. ``QPSolution.time_limit_exceeded`` reports
every overrun (see :mod:`solvers.base`).

Failures: ``daqp.Model`` reports everything through exit flags (no exception is
caught here). ``x`` is None for every status but ``"solved"``: DAQP computes the
primal point only on success and otherwise returns its buffer unchanged (the
previous solve's point).
"""
from __future__ import annotations

from math import isfinite
from typing import Any, ClassVar

import daqp
import numpy as np

from solvers.base import Backend, WarmStart, split_warm_start
from solvers.problem import QPProblem, QPSolution

# DAQP exit flags (daqp/include/constants.h).
_STATUS = {
    2: "solved",            # DAQP_EXIT_SOFT_OPTIMAL
    1: "solved",            # DAQP_EXIT_OPTIMAL
    -1: "infeasible",       # DAQP_EXIT_INFEASIBLE
    -2: "numerical_error",  # DAQP_EXIT_CYCLE
    -3: "error",            # DAQP_EXIT_UNBOUNDED (P not positive definite)
    -4: "max_iter",         # DAQP_EXIT_ITERLIMIT
    -5: "error",            # DAQP_EXIT_NONCONVEX
    -6: "numerical_error",  # DAQP_EXIT_OVERDETERMINED_INITIAL (bad warm active set)
    -7: "time_limit",       # DAQP_EXIT_TIMELIMIT
    -8: "error",            # DAQP_EXIT_UNSUPPORTED
}
_ACTIVE, _LOWER = 1, 2  # DAQP constraint-sense bits
_WARM_TOL = 1e-9


class _Workspace:
    """One ``daqp.Model`` and the arrays it reads (one per structure)."""

    __slots__ = (
        "A",
        "A_bytes",
        "P",
        "P_bytes",
        "bl",
        "bl_box",
        "bl_rows",
        "bu",
        "bu_box",
        "bu_rows",
        "f",
        "model",
        "ms",
        "ready",
        "settings",
        "time_limit",
        "zeros_sense",
    )
    model: Any                   # daqp.Model
    ms: int                      # simple bounds DAQP holds (n, or 0 without bounds)
    P: np.ndarray
    A: np.ndarray
    f: np.ndarray
    bu: np.ndarray               # (ms + m,) DAQP's bound vectors: simple bounds, then rows
    bl: np.ndarray
    bu_rows: np.ndarray          # views into bu, bl
    bl_rows: np.ndarray
    bu_box: np.ndarray
    bl_box: np.ndarray
    P_bytes: bytes
    A_bytes: bytes
    zeros_sense: np.ndarray
    ready: bool                  # set up successfully (else set up again on the next solve)
    settings: dict[str, Any]
    time_limit: float            # DAQP's time_limit setting in s (0: none)

    def __init__(self, ms: int):
        self.ms = ms
        self.ready = False
        self.time_limit = 0.0  # DAQP's setting: 0 = no limit


class DAQPBackend(Backend):
    """DAQP, native API.

    Options
    -------
    primal_tol : float
        Constraint violation accepted at the solution (absolute). DAQP's default
        1e-6 is loose for data in metres per step (1e-3..1e-2): on one of 200
        window-16 PPC problems it accepted a 2.4e-7 violation and an x 7.7e-5
        (relative) away from the optimum; 1e-9 costs no extra iteration.
    dual_tol : float
        Dual feasibility tolerance (DAQP default 1e-12).
    iter_limit : int
        Active-set changes allowed; 1000 is far above the 1-20 a PPC problem needs
        and caps a pathological solve well below DAQP's default 10000.
    reuse_active_set : bool
        Start each solve from the previous active set of the same structure
        (True); False starts every solve cold (reproducible iteration counts).
    settings : dict
        Any other ``daqp.Model.settings`` entry, passed through.
    """

    name = "daqp"
    defaults: ClassVar[dict[str, Any]] = {
        "primal_tol": 1e-9,
        "dual_tol": 1e-12,
        "iter_limit": 1000,
        "reuse_active_set": True,
        "settings": {},
    }

    def _build(self, problem: QPProblem, previous: Any) -> _Workspace:
        n, m = problem.n, problem.m
        has_bounds = problem.lb is not None or problem.ub is not None
        ws = _Workspace(n if has_bounds else 0)
        ms = ws.ms
        ws.P = np.array(problem.P, dtype=float, order="C")
        ws.A = np.array(problem.A, dtype=float, order="C").reshape(m, n)
        ws.P_bytes = ws.P.tobytes()
        ws.A_bytes = ws.A.tobytes()
        ws.f = np.array(problem.q, dtype=float)
        # DAQP's bound vectors: the n simple bounds first, then the m rows; the
        # views let each solve write into them without building new arrays.
        ws.bu = np.full(ms + m, np.inf)
        ws.bl = np.full(ms + m, -np.inf)
        ws.bu_box, ws.bl_box = ws.bu[:ms], ws.bl[:ms]
        ws.bu_rows, ws.bl_rows = ws.bu[ms:], ws.bl[ms:]
        ws.zeros_sense = np.zeros(ms + m, dtype=np.intc)
        self._load_bounds(ws, problem)
        ws.settings = {
            "primal_tol": self.options["primal_tol"],
            "dual_tol": self.options["dual_tol"],
            "iter_limit": self.options["iter_limit"],
            **self.options["settings"],
        }
        ws.model = daqp.Model()
        self._setup(ws)
        return ws

    def _setup(self, ws: _Workspace) -> None:
        flag, _ = ws.model.setup(ws.P, ws.f, ws.A, ws.bu, ws.bl)
        ws.model.settings = {**ws.settings, "time_limit": ws.time_limit}
        ws.ready = flag >= 0

    @staticmethod
    def _load_bounds(ws: _Workspace, problem: QPProblem) -> None:
        if ws.ms:
            if problem.ub is not None:
                ws.bu_box[...] = problem.ub
            if problem.lb is not None:
                ws.bl_box[...] = problem.lb
        ws.bu_rows[...] = problem.u
        ws.bl_rows[...] = problem.l

    def _sense(self, ws: _Workspace, problem: QPProblem, warm_start: WarmStart) -> np.ndarray:
        """DAQP active-set flags from a warm start (duals if given, else primal)."""
        n, ms = problem.n, ws.ms
        x, y, z = split_warm_start(warm_start, n, problem.m)
        sense = np.zeros(ws.bu.shape[0], dtype=np.intc)
        if y is not None or z is not None:
            lam = np.concatenate([(z if z is not None else np.zeros(n))[:ms],
                                  y if y is not None else np.zeros(problem.m)])
        elif x is not None:
            v = np.concatenate([x[:ms], ws.A @ x])
            up = np.abs(v - ws.bu) <= _WARM_TOL * (1.0 + np.abs(ws.bu))
            lo = np.abs(v - ws.bl) <= _WARM_TOL * (1.0 + np.abs(ws.bl))
            lam = up.astype(float) - (lo & ~up).astype(float)
        else:
            return sense
        sense[lam > 0] = _ACTIVE
        sense[lam < 0] = _ACTIVE | _LOWER
        return sense

    def _solve(self, ws: _Workspace, problem: QPProblem, warm_start: WarmStart,
               time_limit_s: float | None) -> QPSolution:
        model = ws.model
        limit = 0.0 if time_limit_s is None else float(time_limit_s)
        if limit != ws.time_limit:
            ws.time_limit = limit
            if ws.ready:
                model.settings = {"time_limit": limit}
        update: dict[str, Any] = {}
        # Refreshing P or A refactorises (the dominant cost at n = 49): only do it
        # when the bytes changed. tobytes() is ~10x cheaper than (a == b).all() here.
        P_bytes = problem.P.tobytes()
        if P_bytes != ws.P_bytes:
            ws.P[...] = problem.P
            ws.P_bytes = P_bytes
            update["H"] = ws.P
        if problem.m:
            A_bytes = problem.A.tobytes()
            if A_bytes != ws.A_bytes:
                ws.A[...] = problem.A
                ws.A_bytes = A_bytes
                update["A"] = ws.A
        ws.f[...] = problem.q
        self._load_bounds(ws, problem)
        warm = warm_start is not None
        if warm:
            update["sense"] = self._sense(ws, problem, warm_start)
        elif not self.options["reuse_active_set"]:
            update["sense"] = np.zeros_like(ws.zeros_sense)
        if ws.bu.shape[0]:
            update["bupper"] = ws.bu
            update["blower"] = ws.bl
        if not ws.ready:
            self._setup(ws)
            flag = 0 if ws.ready else -1
        else:
            flag = model.update(f=ws.f, **update)
        if flag < 0:
            # DAQP refuses data with some lower bound above its upper bound: that
            # problem is infeasible. Anything else is reported as an error.
            if (ws.bl > ws.bu).any():
                return QPSolution("infeasible", None, extras={"message": "some l > u"})
            ws.ready = False  # rebuild on the next call
            return QPSolution("error", None, extras={"message": f"daqp update/setup flag {flag}"})
        x, fval, flag, info = model.solve()
        restarted = False
        if (warm or self.options["reuse_active_set"]) and (
                flag in (-2, -6) or not isfinite(float(x @ x))):
            # A stale warm active set can be degenerate for the new data: DAQP then
            # cycles, rejects it, or (measured: 14 of 90 random problems) returns
            # NaN with exit flag 1. Retry once from scratch.
            model.update(sense=np.zeros_like(ws.zeros_sense))
            x, fval, flag, info = model.solve()
            restarted = True
        status = _STATUS.get(flag, "error")
        lam = info["lam"]
        ms = ws.ms
        extras = {"exitflag": flag}
        if restarted:
            extras["cold_restart"] = True
        if status != "solved":
            return QPSolution(status, None, iterations=info["iterations"], extras=extras)
        return QPSolution(
            status, x, y=lam[ms:], z=lam[:ms] if ms else None, objective=fval,
            iterations=info["iterations"], extras=extras,
        )
