"""The evaluation report: the paper's tables from episode records (SPEC §7; paper Table 1, App. C).

Pure functions: :func:`build_report` turns a list of
:class:`~movebench.evaluation.results.EpisodeRecord` (any mix of policies, wrappers, envs) into
a JSON-safe dict; :func:`render_markdown` prints it; :func:`write_report` writes
``report.json`` and ``report.md``. Nothing here runs an env.

Tables
------
1. **Success** (Table 1 layout): Static | Moving E/M/H | Accel E/M/H | RandWalk |
   Stop&Go | Teleport | Dyn.Only | All, success % with exact 95 % Clopper-Pearson
   intervals. Dyn.Only and All pool the episodes of their envs (with the same trial
   count per env this is the mean of the per-env rates).
2. **Gain over the bare policy**: points over ``open_loop`` with the same policy,
   and the exact McNemar p-value on the paired episodes (same env and seed). When
   the two do not hold the same episodes (combined or partial runs), both are taken on
   the paired episodes only and the cell says how many (``paired_n``).
3. **alpha distribution** per env (App. C): chunk resets, median, P90, max,
   share with alpha >= 2, share at the chunk budget alpha = T/K.
4. **nu_t activation** per env: share of chunk resets where the sim-consistency gate
   fired.
5. **Wrapper overhead** per chunk reset (mean / median / P90 / P99 / max, ms) next to
   the env step time and the policy's own wall time per call (not the simulated
   latency).
6. **Policy calls** per episode.
7. **Constraint violations** per method: executed chunks violating reachability,
   joint velocity, workspace, V_max (the closed form's counts beside qp/auto's).
8. **Solver outcomes** per PPC method: chunk resets by outcome (bypass, closed form,
   QP solved, projected, fallback, unsatisfiable), fallbacks by solver status, solves
   kept past their time limit, and the fallback reasons.
9. **Errors**: episodes that raised (counted as failures in every table).
"""
from __future__ import annotations

import json
import math
from collections import defaultdict
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from movebench.evaluation.results import VIOLATION_KINDS, EpisodeRecord, json_safe
from movebench.reporting.stats import clopper_pearson, latency_summary, mcnemar_paired
from movebench.wrappers import WRAPPER_NAMES

#: (column label, env id) in the paper's Table 1 order (SPEC §6 ids).
ENV_COLUMNS: tuple[tuple[str, str], ...] = (
    ("Static", "MoveBench-Static-v1"),
    ("Moving E", "MoveBench-MovingEasy-v1"),
    ("Moving M", "MoveBench-MovingMedium-v1"),
    ("Moving H", "MoveBench-MovingHard-v1"),
    ("Accel E", "MoveBench-AccelEasy-v1"),
    ("Accel M", "MoveBench-AccelMedium-v1"),
    ("Accel H", "MoveBench-AccelHard-v1"),
    ("RandWalk", "MoveBench-RandomWalk-v1"),
    ("Stop&Go", "MoveBench-StopAndGo-v1"),
    ("Teleport", "MoveBench-Teleport-v1"),
)
STATIC_ENV = "MoveBench-Static-v1"
DYNAMIC_ENVS: tuple[str, ...] = tuple(e for _, e in ENV_COLUMNS if e != STATIC_ENV)
ALL_ENVS: tuple[str, ...] = tuple(e for _, e in ENV_COLUMNS)
DYN_ONLY, ALL = "Dyn.Only", "All"
#: The reference every gain is measured against (same policy).
BARE_WRAPPER = "open_loop"
#: Row order of wrappers in the tables: the paper's (others follow alphabetically).
WRAPPER_ORDER: tuple[str, ...] = WRAPPER_NAMES
#: Tolerance of "alpha at the chunk budget T/K".
ALPHA_CAP_TOL = 1e-9


def _as_records(records: Iterable[EpisodeRecord | dict]) -> list[EpisodeRecord]:
    return [r if isinstance(r, EpisodeRecord) else EpisodeRecord.from_json(r) for r in records]


def _method_order(methods: Iterable[tuple[str, str]]) -> list[tuple[str, str]]:
    def rank(m: tuple[str, str]) -> tuple:
        p, w = m
        return (p, WRAPPER_ORDER.index(w) if w in WRAPPER_ORDER else len(WRAPPER_ORDER), w)
    return sorted(set(methods), key=rank)


def _label(method: tuple[str, str]) -> str:
    return f"{method[0]} + {method[1]}"


def _env_label(env: str) -> str:
    for label, e in ENV_COLUMNS:
        if e == env:
            return label
    return env


def _cell(outcomes: Sequence[bool]) -> dict[str, Any] | None:
    n = len(outcomes)
    if n == 0:
        return None
    k = int(sum(outcomes))
    lo, hi = clopper_pearson(k, n)
    return {"k": k, "n": n, "rate": k / n, "ci95": [lo, hi]}


def _columns(envs_present: set[str]) -> list[tuple[str, tuple[str, ...]]]:
    """(label, envs) per column: the ten envs in paper order (present ones), extras, Dyn.Only, All."""
    cols = [(label, (e,)) for label, e in ENV_COLUMNS if e in envs_present]
    cols += [(e, (e,)) for e in sorted(envs_present - set(ALL_ENVS))]
    dyn = tuple(e for e in envs_present if e != STATIC_ENV)
    cols.append((DYN_ONLY, tuple(sorted(dyn))))
    cols.append((ALL, tuple(sorted(envs_present))))
    return cols


def success_tables(records: Sequence[EpisodeRecord], bare_wrapper: str = BARE_WRAPPER) -> dict[str, Any]:
    """Tables 1-2: success with CIs per (method, column), gains and McNemar p vs bare."""
    return grouped_success(records, lambda r: r.key.env, _columns({r.key.env for r in records}), bare_wrapper)


#: The paper's motion families (Fig. 4a): label -> env ids.
FAMILIES: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("Uniform", ("MoveBench-MovingEasy-v1", "MoveBench-MovingMedium-v1", "MoveBench-MovingHard-v1")),
    ("Accelerating", ("MoveBench-AccelEasy-v1", "MoveBench-AccelMedium-v1", "MoveBench-AccelHard-v1")),
    ("Irregular", ("MoveBench-RandomWalk-v1", "MoveBench-StopAndGo-v1", "MoveBench-Teleport-v1")),
)


#: Columns that pool several envs (their rates get one decimal).
POOLED_COLUMNS: frozenset[str] = frozenset({DYN_ONLY, ALL, *(label for label, _ in FAMILIES)})


def family_table(records: Sequence[EpisodeRecord], bare_wrapper: str = BARE_WRAPPER) -> dict[str, Any]:
    """Success per motion family (:data:`FAMILIES`, paper Fig. 4a) with gains and McNemar p vs bare.

    A family column pools the episodes of its envs that are present; a family with none is left out.
    """
    envs = {r.key.env for r in records}
    cols = [(label, tuple(e for e in fam if e in envs)) for label, fam in FAMILIES if set(fam) & envs]
    return grouped_success(records, lambda r: r.key.env, cols, bare_wrapper)


def object_table(records: Sequence[EpisodeRecord], bare_wrapper: str = BARE_WRAPPER) -> dict[str, Any]:
    """Success per object (``extra["object"]``, the nine shapes) with gains and McNemar p vs bare.

    Columns: every object present, by name, then All; episodes without an object name
    are left out.
    """
    recs = [r for r in records if r.extra.get("object")]
    objects = sorted({str(r.extra["object"]) for r in recs})
    cols = [(o, (o,)) for o in objects]
    if cols:
        cols.append((ALL, tuple(objects)))
    return grouped_success(recs, lambda r: str(r.extra["object"]), cols, bare_wrapper)


def grouped_success(records: Sequence[EpisodeRecord], group: Callable[[EpisodeRecord], str],
                    columns: Sequence[tuple[str, tuple[str, ...]]], bare_wrapper: str = BARE_WRAPPER) -> dict[str, Any]:
    """Success with CIs per (method, column) and gains with McNemar p vs bare.

    Parameters
    ----------
    records : sequence of EpisodeRecord
    group : callable
        The group an episode belongs to (its env, its object, ...).
    columns : sequence of (label, groups)
        Each column pools the episodes of its groups; pairs for McNemar are (env, seed).
    bare_wrapper : str
        The reference wrapper (same policy).
    """
    by: dict[tuple[str, str], dict[str, dict[tuple[str, int], bool]]] = defaultdict(lambda: defaultdict(dict))
    for r in records:
        by[(r.key.policy, r.key.wrapper)][group(r)][(r.key.env, r.key.seed)] = r.success
    methods = _method_order(by)
    rows = []
    for m in methods:
        cells, gains = {}, {}
        bare = by.get((m[0], bare_wrapper))
        for label, col_groups in columns:
            outs = [s for g in col_groups for s in by[m].get(g, {}).values()]
            cells[label] = _cell(outs)
            if bare is None or m[1] == bare_wrapper or cells[label] is None:
                continue
            b_outs = [s for g in col_groups for s in bare.get(g, {}).values()]
            if not b_outs:
                continue
            pa, pb = [], []
            for g in col_groups:
                for k in sorted(set(by[m].get(g, {})) & set(bare.get(g, {}))):
                    pa.append(by[m][g][k])
                    pb.append(bare[g][k])
            cmp = mcnemar_paired(pa, pb) if pa else None
            if len(pa) == len(outs) == len(b_outs):  # the same episodes on both sides (every shipped run)
                gains[label] = {"points": 100.0 * (cells[label]["rate"] - float(np.mean(b_outs))),
                                "mcnemar": None if cmp is None else cmp.to_dict()}
            elif pa:  # partial or combined runs: the gain on the episodes both ran, and how many
                gains[label] = {"points": 100.0 * (float(np.mean(pa)) - float(np.mean(pb))),
                                "mcnemar": cmp.to_dict() if cmp is not None else None, "paired_n": len(pa)}
        rows.append({"policy": m[0], "wrapper": m[1], "label": _label(m), "cells": cells, "gain_vs_bare": gains})
    return {"columns": [label for label, _ in columns], "column_envs": {label: list(e) for label, e in columns},
            "bare_wrapper": bare_wrapper, "rows": rows}


def _ppc_traces(r: EpisodeRecord) -> tuple[list[dict], list[float]]:
    """(trace dicts, alpha caps) of a PPC episode; empty for other wrappers."""
    tr = r.wrapper.get("ppc_trace") or []
    resets = r.wrapper.get("resets") or []
    caps = [float(x.get("alpha_cap", math.nan)) for x in resets] if len(resets) == len(tr) else [math.nan] * len(tr)
    return tr, caps


def alpha_table(records: Sequence[EpisodeRecord]) -> dict[str, Any]:
    """Table 3 (paper App. C) per PPC method and env: chunks, median, P90, max, >= 2, = T/K."""
    acc: dict[tuple[str, str], dict[str, list[tuple[float, float]]]] = defaultdict(lambda: defaultdict(list))
    for r in records:
        tr, caps = _ppc_traces(r)
        for t, cap in zip(tr, caps):
            if t.get("alpha") is not None:
                acc[(r.key.policy, r.key.wrapper)][r.key.env].append((float(t["alpha"]), cap))
    out = []
    for m in _method_order(acc):
        envs = []
        for env in sorted(acc[m], key=lambda e: (ALL_ENVS.index(e) if e in ALL_ENVS else 99, e)):
            a = np.array([x for x, _ in acc[m][env]])
            cap = np.array([c for _, c in acc[m][env]])
            envs.append({"env": env, "label": _env_label(env), "chunks": int(a.size),
                         "median": float(np.median(a)), "p90": float(np.percentile(a, 90)), "max": float(a.max()),
                         "frac_ge_2": float(np.mean(a >= 2.0)),
                         "frac_at_cap": float(np.mean(a >= cap - ALPHA_CAP_TOL)) if np.all(np.isfinite(cap)) else None})
        out.append({"policy": m[0], "wrapper": m[1], "label": _label(m), "envs": envs})
    return {"rows": out}


def nu_table(records: Sequence[EpisodeRecord]) -> dict[str, Any]:
    """Table 4: share of chunk resets with the nu_t gate firing, per PPC method and env."""
    acc: dict[tuple[str, str], dict[str, list[bool]]] = defaultdict(lambda: defaultdict(list))
    for r in records:
        tr, _ = _ppc_traces(r)
        for t in tr:
            acc[(r.key.policy, r.key.wrapper)][r.key.env].append(bool(t.get("nu")))
    out = []
    for m in _method_order(acc):
        rates = {_env_label(e): {"resets": len(v), "rate": float(np.mean(v)) if v else None}
                 for e, v in sorted(acc[m].items(), key=lambda kv: ALL_ENVS.index(kv[0]) if kv[0] in ALL_ENVS else 99)}
        out.append({"policy": m[0], "wrapper": m[1], "label": _label(m), "envs": rates})
    return {"rows": out}


def _by_method(records: Sequence[EpisodeRecord]) -> dict[tuple[str, str], list[EpisodeRecord]]:
    g: dict[tuple[str, str], list[EpisodeRecord]] = defaultdict(list)
    for r in records:
        g[(r.key.policy, r.key.wrapper)].append(r)
    return g


def overhead_table(records: Sequence[EpisodeRecord]) -> dict[str, Any]:
    """Table 5: wrapper overhead per chunk reset, env step time and policy call time, ms, per method."""
    out = []
    g = _by_method(records)
    for m in _method_order(g):
        over = [1e3 * x for r in g[m] for x in (r.wrapper.get("overhead_s") or []) if x is not None]
        step = [1e3 * x for r in g[m] for x in r.env_step_s if x is not None]
        pol = [1e3 * x["policy_s"] for r in g[m] for x in (r.wrapper.get("resets") or [])
               if x.get("policy_s") is not None]
        out.append({"policy": m[0], "wrapper": m[1], "label": _label(m),
                    "overhead_ms": latency_summary(over), "env_step_ms": latency_summary(step),
                    "policy_call_ms": latency_summary(pol)})
    return {"rows": out}


def calls_table(records: Sequence[EpisodeRecord]) -> dict[str, Any]:
    """Table 6: policy calls per episode (mean, and per env) per method."""
    out = []
    g = _by_method(records)
    for m in _method_order(g):
        per_env: dict[str, list[int]] = defaultdict(list)
        for r in g[m]:
            per_env[r.key.env].append(r.policy_calls)
        allc = [c for v in per_env.values() for c in v]
        out.append({"policy": m[0], "wrapper": m[1], "label": _label(m),
                    "mean_calls": float(np.mean(allc)), "episodes": len(allc),
                    "mean_steps": float(np.mean([r.steps for r in g[m]])),
                    "per_env": {_env_label(e): float(np.mean(v)) for e, v in per_env.items()}})
    return {"rows": out}


def violations_table(records: Sequence[EpisodeRecord]) -> dict[str, Any]:
    """Table 7: executed chunks violating each limit, per method (totals over episodes)."""
    out = []
    g = _by_method(records)
    for m in _method_order(g):
        counts = {k: int(sum(int(r.violations.get(k, 0)) for r in g[m])) for k in VIOLATION_KINDS}
        episodes_with = {k: int(sum(1 for r in g[m] if r.violations.get(k, 0))) for k in VIOLATION_KINDS}
        out.append({"policy": m[0], "wrapper": m[1], "label": _label(m),
                    "chunks_checked": int(sum(r.chunks_checked for r in g[m])),
                    "violating_chunks": counts, "episodes_with_violation": episodes_with})
    return {"rows": out}


def errors_table(records: Sequence[EpisodeRecord]) -> dict[str, Any]:
    """Table 9: episodes that raised, per method (each is a failure in every table)."""
    out = []
    g = _by_method(records)
    for m in _method_order(g):
        errs = [{"env": r.key.env, "seed": r.key.seed, "error": r.error} for r in g[m] if r.error is not None]
        out.append({"policy": m[0], "wrapper": m[1], "label": _label(m), "errors": len(errs), "episodes": errs})
    return {"rows": out}


#: Solver-outcome categories of one PPC chunk reset, in table order (SPEC §5: a failed
#: solve falls back to the projected closed form and says why; this table shows it).
SOLVER_OUTCOMES: tuple[str, ...] = ("bypass", "closed", "solved", "projected", "fallback", "unsatisfiable")
#: The solver statuses a fallback is broken down by (solvers.base.STATUSES less "solved").
FALLBACK_STATUSES: tuple[str, ...] = ("infeasible", "max_iter", "time_limit", "numerical_error", "error")


def solver_outcome(trace: dict[str, Any]) -> str:
    """The :data:`SOLVER_OUTCOMES` category of one reset's trace (a ``ResetTrace`` dict).

    ``unsatisfiable`` wins over the mode (no chunk met every enabled limit; the least
    violating one was executed); ``fallback`` is a solve the backend did not finish
    (its ``solver_status`` says why); ``projected`` a QP solution moved onto the
    constraints after the solve; ``closed`` the closed form, accepted without a QP
    (``auto``) or by design (``closed``); ``bypass`` a gate or a target at rest.
    """
    if trace.get("status") == "unsatisfiable":
        return "unsatisfiable"
    mode = trace.get("mode")
    if mode == "fallback" or trace.get("status") == "fallback":
        return "fallback"
    if mode == "qp":
        return "projected" if trace.get("status") == "projected" else "solved"
    if mode == "closed":
        return "closed"
    return "bypass"


def solver_table(records: Sequence[EpisodeRecord]) -> dict[str, Any]:
    """Table 8: PPC chunk resets by solver outcome, fallbacks by solver status and reason.

    Per PPC method: resets per :data:`SOLVER_OUTCOMES` category, fallbacks per
    :data:`FALLBACK_STATUSES` (the backend's ``solver_status``), resets whose solve
    converged past its time limit and was kept (``time_limit_exceeded``), and the
    fallback reasons with their counts. A ``ppc_qp`` row whose resets are all
    ``fallback`` is the projected closed form, and shows as such.
    """
    out = []
    g = _by_method(records)
    for m in _method_order(g):
        traces = [t for r in g[m] for t in _ppc_traces(r)[0]]
        if not traces:
            continue
        outcomes = {k: 0 for k in SOLVER_OUTCOMES}
        by_status = {k: 0 for k in FALLBACK_STATUSES}
        reasons: dict[str, int] = defaultdict(int)
        for t in traces:
            cat = solver_outcome(t)
            outcomes[cat] += 1
            if cat == "fallback":
                st = str(t.get("solver_status"))
                by_status[st] = by_status.get(st, 0) + 1
            if t.get("fallback_reason") and cat in ("fallback", "unsatisfiable"):
                reasons[str(t["fallback_reason"])] += 1
        out.append({"policy": m[0], "wrapper": m[1], "label": _label(m), "resets": len(traces),
                    "outcomes": outcomes, "fallback_by_status": by_status,
                    "time_limit_exceeded": int(sum(bool(t.get("time_limit_exceeded")) for t in traces)),
                    "reasons": dict(sorted(reasons.items(), key=lambda kv: (-kv[1], kv[0])))})
    return {"rows": out}


def build_report(records: Iterable[EpisodeRecord | dict], bare_wrapper: str = BARE_WRAPPER) -> dict[str, Any]:
    """Every table as one JSON-safe dict (module docstring for the contents)."""
    recs = sorted(_as_records(records), key=lambda r: r.key)
    return json_safe({
        "episodes": len(recs),
        "success": success_tables(recs, bare_wrapper),
        "families": family_table(recs, bare_wrapper),
        "objects": object_table(recs, bare_wrapper),
        "alpha": alpha_table(recs),
        "nu": nu_table(recs),
        "overhead": overhead_table(recs),
        "calls": calls_table(recs),
        "violations": violations_table(recs),
        "solver": solver_table(recs),
        "errors": errors_table(recs),
    })


# ------------------------------------------------------------------ Markdown


def pct(x: float | None, nd: int = 0) -> str:
    """A share as a percentage with ``nd`` decimals; ``–`` for None."""
    return "–" if x is None else f"{100.0 * x:.{nd}f}"


def md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A Markdown table (every cell already a string)."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] * len(header)) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def success_cell(cell: dict[str, Any] | None, column: str) -> str:
    """One success-table cell: ``rate [lo–hi]`` in %, one decimal in the pooled columns."""
    if cell is None:
        return "–"
    nd = 1 if column in POOLED_COLUMNS else 0
    return f"{pct(cell['rate'], nd)} [{pct(cell['ci95'][0])}–{pct(cell['ci95'][1])}]"


def _fmt_ms(x: float | None) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.3f}"


def _success_sections(s: dict[str, Any], title: str, gain_title: str) -> list[str]:
    """A success table and its gain-over-bare table (Markdown lines)."""
    cols = s["columns"]
    parts = [f"## {title}", ""]
    rows = [[r["label"], *[success_cell(r["cells"].get(c), c) for c in cols]] for r in s["rows"]]
    parts += [md_table(["Method", *cols], rows), ""]
    parts += [f"## {gain_title}", ""]
    rows = []
    for r in s["rows"]:
        if not r["gain_vs_bare"]:
            continue
        cells = []
        for c in cols:
            g = r["gain_vs_bare"].get(c)
            if g is None:
                cells.append("–")
                continue
            p = g["mcnemar"]["p_value"] if g["mcnemar"] else None
            n = f", {g['paired_n']} paired" if "paired_n" in g else ""  # not every episode had a partner
            cells.append(f"{g['points']:+.1f} (p={p:.2g}{n})" if p is not None else f"{g['points']:+.1f}")
        rows.append([r["label"], *cells])
    parts += [md_table(["Method", *cols], rows) if rows else "_no method beside the bare policy_", ""]
    return parts


def render_markdown(report: dict[str, Any]) -> str:
    """The report as Markdown (the tables of the module docstring, in that order)."""
    parts = [f"# MoveBench evaluation ({report['episodes']} episodes)", ""]
    parts += _success_sections(report["success"], "Success rate (%), 95 % Clopper–Pearson interval",
                               f"Gain over the bare policy ({report['success']['bare_wrapper']}), points; exact McNemar "
                               "p on paired seeds")
    if report.get("families", {}).get("columns"):
        parts += _success_sections(report["families"], "Success per motion family (%, paper Fig. 4a: Uniform = "
                                   "Moving E/M/H, Accelerating = Accel E/M/H, Irregular = RandWalk, Stop&Go, "
                                   "Teleport)", "Gain per motion family, points; exact McNemar p on paired seeds")
    if report.get("objects", {}).get("columns"):
        parts += _success_sections(report["objects"], "Success per object (%, every env pooled)",
                                   "Gain per object, points; exact McNemar p on paired seeds")

    parts += ["## alpha per chunk reset (paper App. C)", ""]
    rows = []
    for r in report["alpha"]["rows"]:
        for e in r["envs"]:
            rows.append([r["label"], e["label"], str(e["chunks"]), f"{e['median']:.2f}", f"{e['p90']:.2f}",
                         f"{e['max']:.2f}", f"{pct(e['frac_ge_2'], 1)} %",
                         "–" if e["frac_at_cap"] is None else f"{pct(e['frac_at_cap'], 1)} %"])
    parts += [md_table(["Method", "Env", "Chunks", "Median", "P90", "Max", "alpha >= 2", "alpha = T/K"], rows)
              if rows else "_no PPC episodes_", ""]

    parts += ["## nu_t (sim-consistency gate) activation, share of chunk resets", ""]
    rows = [[r["label"], lab, str(v["resets"]), f"{pct(v['rate'], 1)} %"]
            for r in report["nu"]["rows"] for lab, v in r["envs"].items()]
    parts += [md_table(["Method", "Env", "Resets", "nu_t rate"], rows) if rows else "_no PPC episodes_", ""]

    parts += ["## Wrapper overhead per chunk reset and env step time (ms)", ""]
    rows = []
    for r in report["overhead"]["rows"]:
        o, e, p = r["overhead_ms"], r["env_step_ms"], r["policy_call_ms"]
        rows.append([r["label"], str(o["n"]), _fmt_ms(o["mean"]), _fmt_ms(o["median"]), _fmt_ms(o["p90"]),
                     _fmt_ms(o["p99"]), _fmt_ms(o["max"]), _fmt_ms(e["mean"]), _fmt_ms(e["p99"]), _fmt_ms(p["mean"])])
    parts += [md_table(["Method", "Resets", "Mean", "Median", "P90", "P99", "Max", "Env step mean", "Env step P99",
                         "Policy call mean"], rows), ""]

    parts += ["## Policy calls per episode", ""]
    rows = [[r["label"], str(r["episodes"]), f"{r['mean_calls']:.1f}", f"{r['mean_steps']:.1f}"]
            for r in report["calls"]["rows"]]
    parts += [md_table(["Method", "Episodes", "Calls / episode", "Steps / episode"], rows), ""]

    parts += ["## Executed chunks violating a limit (Pinocchio checks)", ""]
    rows = [[r["label"], str(r["chunks_checked"]), *[str(r["violating_chunks"][k]) for k in VIOLATION_KINDS]]
            for r in report["violations"]["rows"]]
    parts += [md_table(["Method", "Chunks checked", *VIOLATION_KINDS], rows), ""]

    parts += ["## PPC chunk resets by solver outcome (fallback = the projected closed form)", ""]
    solver_rows = report.get("solver", {"rows": []})["rows"]
    rows = [[r["label"], str(r["resets"]), *[str(r["outcomes"][k]) for k in SOLVER_OUTCOMES],
             ", ".join(f"{k} {v}" for k, v in r["fallback_by_status"].items() if v) or "–",
             str(r["time_limit_exceeded"])] for r in solver_rows]
    parts += [md_table(["Method", "Resets", *SOLVER_OUTCOMES, "Fallbacks by solver status",
                         "Solved past the time limit"], rows) if rows else "_no PPC episodes_", ""]
    reason_rows = [[r["label"], str(n), why] for r in solver_rows for why, n in list(r["reasons"].items())[:5]]
    if reason_rows:
        parts += ["Fallback and unsatisfiable reasons (the five most frequent per method):", "",
                  md_table(["Method", "Resets", "Reason"], reason_rows), ""]

    errs = [r for r in report["errors"]["rows"] if r["errors"]]
    parts += ["## Episodes that raised (counted as failures)", ""]
    if errs:
        rows = [[r["label"], str(r["errors"]), "; ".join(f"{_env_label(x['env'])}/{x['seed']}: {x['error']}"
                                                        for x in r["episodes"][:3])] for r in errs]
        parts += [md_table(["Method", "Errors", "First ones"], rows)]
    else:
        parts += ["none"]
    return "\n".join(parts) + "\n"


def write_report(records: Iterable[EpisodeRecord | dict], out_dir: str | Path,
                 bare_wrapper: str = BARE_WRAPPER) -> tuple[Path, Path]:
    """Write ``report.json`` and ``report.md`` into ``out_dir``; return their paths."""
    rep = build_report(records, bare_wrapper)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    pj, pm = out / "report.json", out / "report.md"
    pj.write_text(json.dumps(rep, indent=1, sort_keys=True, allow_nan=False) + "\n")
    pm.write_text(render_markdown(rep))
    return pj, pm
