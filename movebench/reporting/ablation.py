"""The constraint-ablation report: one row per variant (issue 9 §2; ``movebench ablate constraints``).

From the variant folders :func:`movebench.evaluation.ablation.load_ablation` reads,
:func:`build_ablation_report` computes, per variant (and policy):

* **success** per env, Dyn.Only and All with exact 95 % Clopper-Pearson intervals;
* **paired McNemar against** ``all`` per column, on the (env, seed) pairs both ran
  (``all`` may have run more seeds; only the common ones are paired);
* **executed violating chunks** per kind (:data:`~movebench.evaluation.results.VIOLATION_KINDS`:
  the runner's Pinocchio / limit checks of every executed chunk) and their sum, the
  limit violations per checked chunk (a chunk breaking two limits counts twice), and
  the **violating chunks** themselves (each counted once, from the records'
  ``extra["violating_chunks"]``) with their share of the checked chunks (variants run
  on different seed counts: only the share compares across them);
* **how often each constraint is active**: share of PPC chunk resets whose
  correction has it at its bound (``active_constraints`` of each reset);
* **solve time** p50 / p99 (ms) of ``solve_time_s`` in the PPC trace, over every
  reset and over the resets that solved a QP (mode ``qp`` or ``fallback``);
* **solver outcomes and fallbacks**: :func:`movebench.reporting.report.solver_table`.

:func:`render_ablation_markdown` prints it; :func:`ablation_figure` draws success
(Dyn.Only, with its interval) against the share of executed chunks violating a limit;
:func:`write_ablation_report` writes ``report.json``, ``report.md`` and
``success_vs_violations.png``.
"""
from __future__ import annotations

import json
import textwrap
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from movebench.evaluation.ablation import CLOSED_WRAPPER, REFERENCE_VARIANT, SPEC_FIELDS, Variant, VariantResults
from movebench.evaluation.results import VIOLATION_KINDS, EpisodeRecord, json_safe
from movebench.reporting.report import (
    ALL,
    ALL_ENVS,
    DYN_ONLY,
    ENV_COLUMNS,
    FALLBACK_STATUSES,
    FAMILIES,
    SOLVER_OUTCOMES,
    STATIC_ENV,
    md_table,
    pct,
    solver_table,
    success_cell,
)
from movebench.reporting.stats import clopper_pearson, latency_summary, mcnemar_paired

#: Trace modes that ran the QP solver (a fallback is a solve that did not finish).
QP_MODES: frozenset[str] = frozenset({"qp", "fallback"})
#: What the closed form enforces: alpha clamped to [1, T/K] (ppc_opt.correct, mode "closed").
CLOSED_FORM_CLAMPS: tuple[str, ...] = ("pace_floor", "chunk_budget")
PLOT_NAME = "success_vs_violations.png"
#: The sweep figure of a study with axes (success vs the swept value, or a 2-D heat map).
SWEEP_PLOT_NAME = "sweep.png"


def _columns(envs: set[str]) -> list[tuple[str, tuple[str, ...]]]:
    """Per-env columns, then the motion families (paper Fig. 4a) with at least two envs present, pooled,
    then Dyn.Only and All."""
    cols = [(label, (e,)) for label, e in ENV_COLUMNS if e in envs]
    cols += [(e, (e,)) for e in sorted(envs - set(ALL_ENVS))]
    for label, fam in FAMILIES:
        present = tuple(e for e in fam if e in envs)
        if len(present) >= 2:
            cols.append((label, present))
    cols.append((DYN_ONLY, tuple(sorted(e for e in envs if e != STATIC_ENV))))
    cols.append((ALL, tuple(sorted(envs))))
    return cols


def _cell(outcomes: Sequence[bool]) -> dict[str, Any] | None:
    if not outcomes:
        return None
    k, n = int(sum(outcomes)), len(outcomes)
    lo, hi = clopper_pearson(k, n)
    return {"k": k, "n": n, "rate": k / n, "ci95": [lo, hi]}


def _outcomes(records: Sequence[EpisodeRecord]) -> dict[str, dict[int, bool]]:
    by: dict[str, dict[int, bool]] = defaultdict(dict)
    for r in records:
        by[r.key.env][r.key.seed] = r.success
    return by


def _traces(r: EpisodeRecord) -> list[tuple[dict[str, Any], list[str]]]:
    """(trace, active constraints) per PPC chunk reset of ``r``; empty for a wrapper without a PPC trace."""
    if "ppc_trace" not in r.wrapper:          # open_loop, fast_reinfer, feed_forward, ...: no PPC resets
        return []
    tr = r.wrapper.get("ppc_trace") or []
    resets = r.wrapper.get("resets") or []
    if len(resets) != len(tr):
        raise ValueError(f"record {r.key}: {len(tr)} PPC trace entries but {len(resets)} resets")
    return [(t, list(x.get("active_constraints") or [])) for t, x in zip(tr, resets)]


def unique_violating_chunks(records: Sequence[EpisodeRecord]) -> int | None:
    """Executed chunks that broke at least one limit, each counted once, over ``records``.

    From each record's ``extra["violating_chunks"]`` (one ``[reset_tick, kinds]`` entry
    per violating chunk, :meth:`~movebench.evaluation.results.EpisodeRecorder.chunk_checked`);
    the per-limit ``violations`` counts cannot give it, since a chunk breaking two limits
    is in two of them. ``None`` when a record predates that list (no guess is made).
    """
    if any("violating_chunks" not in r.extra for r in records):
        return None
    return int(sum(len(r.extra["violating_chunks"]) for r in records))


def _ms(x: float) -> float | None:
    return None if not np.isfinite(x) else 1e3 * x


def variant_row(v: VariantResults, policy: str, records: Sequence[EpisodeRecord],
                reference: Sequence[EpisodeRecord] | None, cols: list[tuple[str, tuple[str, ...]]],
                constraint_names: Sequence[str]) -> dict[str, Any]:
    """One variant's row of :func:`build_ablation_report` (module docstring for the fields)."""
    own = _outcomes(records)
    ref = _outcomes(reference) if reference is not None else None
    cells, paired = {}, {}
    for label, envs in cols:
        cells[label] = _cell([s for e in envs for s in own.get(e, {}).values()])
        if ref is None or cells[label] is None:
            continue
        a, b = [], []
        for e in envs:
            for seed in sorted(set(own.get(e, {})) & set(ref.get(e, {}))):
                a.append(own[e][seed])
                b.append(ref[e][seed])
        if a:
            cmp = mcnemar_paired(a, b)
            paired[label] = {**cmp.to_dict(), "points": 100.0 * (float(np.mean(a)) - float(np.mean(b)))}
    viol = {k: int(sum(int(r.violations.get(k, 0)) for r in records)) for k in VIOLATION_KINDS}
    checked = int(sum(r.chunks_checked for r in records))
    unique = unique_violating_chunks(records)
    resets = [x for r in records for x in _traces(r)]
    active_counts = {n: 0 for n in constraint_names}
    any_active = 0
    for _, act in resets:
        for n in act:
            active_counts[n] = active_counts.get(n, 0) + 1
        any_active += bool(act)
    solve_all = [float(t["solve_time_s"]) for t, _ in resets if t.get("solve_time_s") is not None]
    solve_qp = [float(t["solve_time_s"]) for t, _ in resets
                if t.get("solve_time_s") is not None and t.get("mode") in QP_MODES]
    s_all, s_qp = latency_summary(solve_all), latency_summary(solve_qp)
    solver = solver_table(records)["rows"]
    alphas = [float(t["alpha"]) for t, _ in resets if t.get("alpha") is not None]
    nu_by_env: dict[str, list[bool]] = defaultdict(list)
    for r in records:
        for t, _ in _traces(r):
            nu_by_env[r.key.env].append(bool(t.get("nu")))
    return {
        "variant": v.name, "policy": policy, "label": v.name, "wrapper": v.wrapper,
        "constraints": None if v.constraints is None else (v.constraints if isinstance(v.constraints, str)
                                                           else list(v.constraints)),
        "episodes": len(records), "errors": int(sum(r.error is not None for r in records)),
        "seeds_per_env": {e: len(s) for e, s in sorted(own.items())},
        "success": cells, "mcnemar_vs_reference": paired,
        "chunks_checked": checked,
        "violating_chunks": viol, "violating_chunks_total": int(sum(viol.values())),
        "violations_per_chunk": sum(viol.values()) / checked if checked else None,
        "violating_chunks_unique": unique,
        "violating_share": unique / checked if checked and unique is not None else None,
        "resets": len(resets),
        "active": {n: {"resets": c, "share": c / len(resets) if resets else None}
                   for n, c in active_counts.items()},
        "any_active": {"resets": any_active, "share": any_active / len(resets) if resets else None},
        "solve_ms": {"all": {"n": s_all["n"], "p50": _ms(s_all["median"]), "p99": _ms(s_all["p99"])},
                     "qp": {"n": s_qp["n"], "p50": _ms(s_qp["median"]), "p99": _ms(s_qp["p99"])}},
        "solver": solver[0] if solver else None,
        "pace": {"alpha_p50": float(np.median(alphas)) if alphas else None,
                 "alpha_p90": float(np.percentile(alphas, 90)) if alphas else None,
                 "alpha_ge2_share": float(np.mean(np.asarray(alphas) >= 2.0)) if alphas else None,
                 "nu_share": float(np.mean([x for v in nu_by_env.values() for x in v])) if resets else None,
                 "nu_share_by_env": {e: float(np.mean(v)) for e, v in sorted(nu_by_env.items()) if v}},
    }


def build_ablation_report(variants: Sequence[VariantResults], *, reference: str = REFERENCE_VARIANT,
                          constraint_names: Sequence[str] | None = None,
                          definitions: Sequence[Variant] | None = None, title: str = "Constraint ablation",
                          axes: Sequence[str] = (), study: str = "constraints") -> dict[str, Any]:
    """Every variant's row as one JSON-safe dict.

    Parameters
    ----------
    variants : sequence of VariantResults
        :func:`movebench.evaluation.ablation.load_ablation`'s folders, in row order.
    reference : str
        The variant McNemar pairs against (same policy) when the variant's definition
        names no ``compare_to``; absent: no paired column.
    constraint_names : sequence of str, optional
        Columns of the "active" table (default: every name any variant enables or
        finds active, in first-seen order).
    definitions : sequence of Variant, optional
        The study's variant definitions (:mod:`movebench.evaluation.studies`), by name:
        each row takes its ``compare_to``, ``series`` and ``coords``; a folder without
        a definition is paired against ``reference``.
    title : str
        The report's heading.
    axes : sequence of str
        The sweep axes the definitions' ``coords`` lie on (empty: no sweep plot).
    study : str
        The study's name (``movebench ablate STUDY``), recorded so the report can be rebuilt.

    Returns
    -------
    dict
        ``{"study", "title", "episodes", "reference", "axes", "columns", "column_envs",
        "constraints", "rows"}``; rows ordered by policy, then as ``variants``; each row
        has ``compare_to``, ``series`` and ``coords``.
    """
    if constraint_names is None:
        seen: dict[str, None] = {}
        for v in variants:
            if isinstance(v.constraints, tuple):
                seen.update(dict.fromkeys(v.constraints))
            for r in v.records:
                for _, act in _traces(r):
                    seen.update(dict.fromkeys(act))
        constraint_names = list(seen)
    defs = {d.name: d for d in (definitions or ())}
    envs = {r.key.env for v in variants for r in v.records}
    cols = _columns(envs)
    by_policy: dict[str, dict[str, list[EpisodeRecord]]] = defaultdict(dict)
    for v in variants:
        for r in v.records:
            by_policy[r.key.policy].setdefault(v.name, []).append(r)
    rows = []
    for policy in sorted(by_policy):
        for v in variants:
            recs = by_policy[policy].get(v.name)
            if not recs:
                continue
            d = defs.get(v.name)
            against = None if v.name == reference else ((d.compare_to if d is not None else None) or reference)
            ref = by_policy[policy].get(against) if against is not None else None
            row = variant_row(v, policy, recs, ref, cols, constraint_names)
            row.update({"compare_to": against if ref is not None else None, "changes": _changes(d),
                        "series": d.series if d is not None else None,
                        "coords": list(d.coords) if d is not None else []})
            rows.append(row)
    return json_safe({"study": study, "title": title, "episodes": sum(len(v.records) for v in variants), "reference": reference,
                      "axes": list(axes), "columns": [c for c, _ in cols],
                      "column_envs": {c: list(e) for c, e in cols}, "constraints": list(constraint_names),
                      "rows": rows})


def _changes(d: Variant | None) -> str | None:
    """What a variant definition sets beyond its wrapper and constraints (None: no definition)."""
    if d is None:
        return None
    parts = [d.ppc.strip()] if d.ppc.strip() else []
    parts += [f"{k}={getattr(d, k)}" for k in SPEC_FIELDS if getattr(d, k) is not None]
    return "; ".join(parts)


# ------------------------------------------------------------------ Markdown


def _fmt(x: float | None, nd: int = 3) -> str:
    return "–" if x is None else f"{x:.{nd}f}"


def _row_label(r: dict[str, Any], several_policies: bool) -> str:
    return f"{r['policy']} / {r['variant']}" if several_policies else r["variant"]


def render_ablation_markdown(report: dict[str, Any]) -> str:
    """The report as Markdown: variants, success, McNemar, violations, activity, solve time, solver."""
    rows_in = report["rows"]
    many = len({r["policy"] for r in rows_in}) > 1
    cols, ref = report["columns"], report["reference"]
    policies = sorted({r["policy"] for r in rows_in})
    parts = [f"# {report['title']} ({report['episodes']} episodes; policy: {', '.join(policies)})", "",
             "## Variants", ""]
    parts += [md_table(["Variant", "Wrapper", "Changes", "Constraints", "Episodes", "Seeds per env", "Errors"], [
        [_row_label(r, many), r["wrapper"], r["changes"] or "–", _constraints_text(r),
         str(r["episodes"]), _seeds_text(r["seeds_per_env"]), str(r["errors"])] for r in rows_in]), ""]

    parts += ["## Success rate (%), 95 % Clopper–Pearson interval", ""]
    rows = []
    for r in rows_in:
        rows.append([_row_label(r, many), *[success_cell(r["success"].get(c), c) for c in cols]])
    parts += [md_table(["Variant", *cols], rows), ""]

    parts += ["## Paired: points over the variant's reference, exact McNemar p on the (env, seed) episodes "
              "both ran", ""]
    rows = []
    for r in rows_in:
        if not r["mcnemar_vs_reference"]:
            continue
        cells = []
        for c in cols:
            m = r["mcnemar_vs_reference"].get(c)
            cells.append("–" if m is None else f"{m['points']:+.1f} (p={m['p_value']:.2g}, "
                                               f"{m['a_only']}/{m['b_only']} of {m['n']})")
        rows.append([_row_label(r, many), f"`{r['compare_to']}`", *cells])
    parts += [md_table(["Variant", "Against", *cols], rows) if rows else f"_no variant paired with `{ref}`_", "",
              "Cells: points over the reference on the paired episodes (p; episodes only this variant / only the "
              "reference succeeded in, of the paired ones).", ""]

    parts += ["## Executed chunks violating a limit (Pinocchio checks)", ""]
    parts += [md_table(["Variant", "Chunks checked", *VIOLATION_KINDS, "Sum", "Per checked chunk",
                        "Violating chunks", "% of checked"], [
        [_row_label(r, many), str(r["chunks_checked"]), *[str(r["violating_chunks"][k]) for k in VIOLATION_KINDS],
         str(r["violating_chunks_total"]), _fmt(r["violations_per_chunk"], 3),
         _fmt(r["violating_chunks_unique"], 0), pct(r["violating_share"], 1)] for r in rows_in]), "",
        "Per-limit columns, their sum and the sum per checked chunk count a chunk once per limit it breaks; "
        "*Violating chunks* and *% of checked* count it once (`extra.violating_chunks` of the records; "
        "`–` where a record predates that list).", ""]

    names = report["constraints"]
    parts += ["## Active constraints: share of PPC chunk resets with the constraint at its bound (%)", ""]
    parts += [md_table(["Variant", "Resets", *names, "any"], [
        [_row_label(r, many), str(r["resets"]),
         *[_active_text(r, n) for n in names], pct(r["any_active"]["share"], 1)] for r in rows_in]), "",
              "`–`: the variant does not enable the constraint (the closed form reports its alpha clamps).", ""]

    parts += ["## Solve time per chunk reset (ms, `solve_time_s` of the PPC trace)", ""]
    parts += [md_table(["Variant", "Resets", "p50", "p99", "QP solves", "QP p50", "QP p99"], [
        [_row_label(r, many), str(r["solve_ms"]["all"]["n"]), _fmt(r["solve_ms"]["all"]["p50"]),
         _fmt(r["solve_ms"]["all"]["p99"]), str(r["solve_ms"]["qp"]["n"]), _fmt(r["solve_ms"]["qp"]["p50"]),
         _fmt(r["solve_ms"]["qp"]["p99"])] for r in rows_in]), ""]

    prow = [r for r in rows_in if r["pace"]["alpha_p50"] is not None]
    if prow:
        gate_envs = sorted({e for r in prow for e in r["pace"]["nu_share_by_env"]})
        teleport = [e for e in gate_envs if "Teleport" in e]
        parts += ["## Pace and the nu_t gate (PPC chunk resets; bypassed resets count with alpha = 1)", ""]
        parts += [md_table(["Variant", "Resets", "alpha p50", "alpha p90", "alpha >= 2 (%)", "nu_t fired (%)",
                            *[f"nu_t on {e.removeprefix('MoveBench-').removesuffix('-v1')} (%)" for e in teleport]], [
            [_row_label(r, many), str(r["resets"]), _fmt(r["pace"]["alpha_p50"], 2), _fmt(r["pace"]["alpha_p90"], 2),
             pct(r["pace"]["alpha_ge2_share"], 1), pct(r["pace"]["nu_share"], 1),
             *[pct(r["pace"]["nu_share_by_env"].get(e), 1) for e in teleport]] for r in prow]), ""]

    parts += ["## PPC chunk resets by solver outcome (fallback = the projected closed form)", ""]
    rows = []
    for r in rows_in:
        s = r["solver"]
        if s is None:
            continue
        rows.append([_row_label(r, many), str(s["resets"]), *[str(s["outcomes"][k]) for k in SOLVER_OUTCOMES],
                     ", ".join(f"{k} {s['fallback_by_status'].get(k, 0)}" for k in FALLBACK_STATUSES
                               if s["fallback_by_status"].get(k)) or "–",
                     "; ".join(f"{why} ({n})" for why, n in list(s["reasons"].items())[:2]) or "–"])
    parts += [md_table(["Variant", "Resets", *SOLVER_OUTCOMES, "Fallbacks by status", "Top reasons"], rows)
              if rows else "_no PPC resets_", ""]
    return "\n".join(parts) + "\n"


def _constraints_text(r: dict[str, Any]) -> str:
    if r["constraints"] is None:
        return "closed form (alpha clamped to [1, T/K])" if r["wrapper"] == CLOSED_WRAPPER else "–"
    c = r["constraints"]
    return (", ".join(c) if isinstance(c, list) else c) or "(none)"


def _active_text(r: dict[str, Any], name: str) -> str:
    cons = r["constraints"]
    enabled = name in CLOSED_FORM_CLAMPS if cons is None else (cons == "default" or name in cons)
    a = r["active"].get(name)
    if not enabled and (a is None or a["resets"] == 0):
        return "–"
    return pct(None if a is None else a["share"], 1)


def _seeds_text(per_env: dict[str, int]) -> str:
    counts = sorted(set(per_env.values()))
    return ", ".join(map(str, counts)) if counts else "0"


# ------------------------------------------------------------------ plot


def _plot_column(report: dict[str, Any]) -> str:
    """Dyn.Only when there is a dynamic env, else All."""
    return DYN_ONLY if report["column_envs"].get(DYN_ONLY) else ALL


def ablation_figure(report: dict[str, Any]) -> Figure:
    """Success (Dyn.Only, 95 % interval bars) against the share of violating chunks, one point per variant.

    The share (executed chunks breaking at least one limit, each counted once, over the
    checked ones, in %), not the count: the anchors (``all``, ``none``) run more seeds
    than the other variants. A variant whose records predate ``extra["violating_chunks"]``
    (``violating_share`` is ``None``) has no point.

    Parameters
    ----------
    report : dict
        :func:`build_ablation_report`'s output.

    Returns
    -------
    Figure
        One axes; ``ax.lines[k]`` is variant ``k``'s point (``x`` =
        100 x ``violating_share``, ``y`` = success in %, in row order; its label the
        variant), ``ax.containers[0]`` the 95 % interval bars.
    """
    col = _plot_column(report)
    rows = [r for r in report["rows"] if r["success"].get(col) and r["violating_share"] is not None]
    many = len({r["policy"] for r in rows}) > 1
    x = np.array([100.0 * r["violating_share"] for r in rows], dtype=float)
    y = np.array([100.0 * r["success"][col]["rate"] for r in rows])
    lo = np.array([100.0 * r["success"][col]["ci95"][0] for r in rows])
    hi = np.array([100.0 * r["success"][col]["ci95"][1] for r in rows])
    fig = Figure(figsize=(9.0, 4.8))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    ax.errorbar(x, y, yerr=np.vstack([y - lo, hi - y]), fmt="none", capsize=3, color="0.6", zorder=1)
    # One marker per variant (colour x shape), named in the legend: labels beside the
    # points overlap when variants share a violation count.
    markers = "os^DvP*X"
    for i, (xi, yi, r) in enumerate(zip(x, y, rows)):
        ax.plot([xi], [yi], linestyle="none", marker=markers[(i // 10) % len(markers)], color=f"C{i % 10}",
                markersize=7, label=_row_label(r, many), zorder=2)
    if rows:
        ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=7, frameon=False)
    else:  # no variant has a share: nothing checked, or records without the list of violating chunks
        ax.text(0.5, 0.5, "no variant with a share of violating chunks", ha="center", va="center",
                transform=ax.transAxes)
    ax.set_xlabel("executed chunks violating at least one limit, % of checked "
                  "(reachability, joint velocity, workspace, V_max)")
    ax.set_ylabel(f"success, {col} (%)")
    ax.set_title("Constraint ablation: success vs violations per variant (95 % CI)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def sweep_figure(report: dict[str, Any]) -> Figure:
    """The sweep of a study with axes, in the Dyn.Only column (All without a dynamic env).

    One axis: success (%, 95 % interval bars) against the swept value, one line per
    (policy, series); rows without coordinates (e.g. the bare policy) as dashed
    horizontal lines. Two axes: one heat-map panel per (policy, series) of the points
    over each cell's paired reference (McNemar p in the cell).

    Raises
    ------
    ValueError
        The report has no axes, more than two, or no row with coordinates.
    """
    axes = report["axes"]
    if len(axes) not in (1, 2):
        raise ValueError(f"report: a sweep figure needs 1 or 2 axes, got {axes}")
    col = _plot_column(report)
    rows = [r for r in report["rows"] if r["success"].get(col)]
    many = len({r["policy"] for r in rows}) > 1
    groups: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        if len(r["coords"]) == len(axes):
            groups[(f"{r['policy']} / " if many else "") + str(r["series"] or r["wrapper"])].append(r)
    if not groups:
        raise ValueError("report: no row has coordinates on the sweep axes")
    if len(axes) == 1:
        fig = Figure(figsize=(8.0, 4.8))
        FigureCanvasAgg(fig)
        ax = fig.add_subplot(1, 1, 1)
        # Series side by side around each value, so that two series with the same
        # numbers (e.g. a composition that reduces to one of its parts) both stay visible.
        values = sorted({r["coords"][0] for rs in groups.values() for r in rs})
        dodge = 0.015 * ((values[-1] - values[0]) or 1.0)
        for i, (label, rs) in enumerate(groups.items()):
            rs = sorted(rs, key=lambda r: r["coords"][0])
            x = np.array([r["coords"][0] for r in rs]) + dodge * (i - (len(groups) - 1) / 2)
            y = np.array([100.0 * r["success"][col]["rate"] for r in rs])
            lo = np.array([100.0 * r["success"][col]["ci95"][0] for r in rs])
            hi = np.array([100.0 * r["success"][col]["ci95"][1] for r in rs])
            ax.errorbar(x, y, yerr=np.vstack([y - lo, hi - y]), marker="o", capsize=3, color=f"C{i % 10}",
                        label=label)
        for j, r in enumerate(r for r in rows if not r["coords"]):
            ax.axhline(100.0 * r["success"][col]["rate"], linestyle="--", color=f"0.{3 + 2 * (j % 3)}",
                       label=_row_label(r, many))
        ax.set_xticks(values, [f"{v:g}" for v in values])
        ax.set_xlabel(axes[0])
        ax.set_ylabel(f"success, {col} (%)")
        ax.set_title(textwrap.fill(f"{report['title']} (95 % CI)", 90), fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, frameon=False)
        fig.tight_layout()
        return fig
    fig = Figure(figsize=(5.2 * len(groups), 4.6))
    FigureCanvasAgg(fig)
    for k, (label, rs) in enumerate(groups.items()):
        ax = fig.add_subplot(1, len(groups), k + 1)
        xs = sorted({r["coords"][0] for r in rs})
        ys = sorted({r["coords"][1] for r in rs})
        grid = np.full((len(ys), len(xs)), np.nan)
        for r in rs:
            m = r["mcnemar_vs_reference"].get(col)
            if m is None:
                continue
            i, j = ys.index(r["coords"][1]), xs.index(r["coords"][0])
            grid[i, j] = m["points"]
            ax.text(j, i, f"{m['points']:+.1f}\np={m['p_value']:.2g}", ha="center", va="center", fontsize=7)
        lim = float(np.nanmax(np.abs(grid))) if np.isfinite(grid).any() else 1.0
        im = ax.imshow(grid, origin="lower", cmap="RdBu", vmin=-lim, vmax=lim, aspect="auto")
        ax.set_xticks(range(len(xs)), [f"{x:g}" for x in xs])
        ax.set_yticks(range(len(ys)), [f"{y:g}" for y in ys])
        ax.set_xlabel(axes[0])
        ax.set_ylabel(axes[1])
        against = sorted({str(r["compare_to"]) for r in rs})
        ax.set_title(f"{label}: points over {', '.join(against)} ({col})", fontsize=9)
        fig.colorbar(im, ax=ax, shrink=0.8)
    fig.tight_layout()
    return fig


def sources_markdown(variants: Sequence[VariantResults]) -> str:
    """A "Sources" section: each variant's results files, episodes and code version (git commit)."""
    rows = []
    for v in variants:
        for src in v.sources:
            code = src.get("code") or {}
            commit = (code.get("git_commit") or "-")[:10] + (" (+diff)" if code.get("git_diff_sha256") else "")
            rows.append([v.name, f"`{Path(src['file']).parent.name}/{Path(src['file']).name}`", str(src["policy"]),
                         str(src["episodes"]), f"`{commit}`"])
    return "## Sources\n\n" + (md_table(["Variant", "File", "Policy", "Episodes", "Git commit"], rows)
                                if rows else "_no results files_") + "\n"


def write_ablation_report(variants: Sequence[VariantResults], out_dir: str | Path, *,
                          reference: str = REFERENCE_VARIANT, definitions: Sequence[Variant] | None = None,
                          title: str = "Constraint ablation", axes: Sequence[str] = (),
                          study: str = "constraints") -> tuple[dict[str, Any], str]:
    """Write ``report.json``, ``report.md`` and the plots into ``out_dir``; return (report, Markdown).

    Arguments as :func:`build_ablation_report`; with ``axes``, also :data:`SWEEP_PLOT_NAME`.
    """
    rep = build_ablation_report(variants, reference=reference, definitions=definitions, title=title, axes=axes,
                                study=study)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "report.json").write_text(json.dumps(rep, indent=1, sort_keys=True, allow_nan=False) + "\n")
    md = render_ablation_markdown(rep) + "\n" + sources_markdown(variants)
    if rep["rows"]:
        fig = ablation_figure(rep)
        fig.savefig(out / PLOT_NAME, dpi=120)
        md += f"\n## Plot\n\n![success vs violations]({PLOT_NAME})\n"
        if axes and any(len(r["coords"]) == len(axes) for r in rep["rows"]):
            sweep_figure(rep).savefig(out / SWEEP_PLOT_NAME, dpi=120)
            md += f"\n![sweep]({SWEEP_PLOT_NAME})\n"
    (out / "report.md").write_text(md)
    return rep, md
