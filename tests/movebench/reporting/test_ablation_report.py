"""The constraint-ablation report on episode records with hand-computed numbers (movebench.reporting.ablation)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from movebench.evaluation.ablation import VariantResults
from movebench.evaluation.results import EpisodeKey, EpisodeRecord
from movebench.reporting.ablation import (
    PLOT_NAME,
    ablation_figure,
    build_ablation_report,
    render_ablation_markdown,
    write_ablation_report,
)
from movebench.reporting.report import ALL, DYN_ONLY

STATIC, MOVING = "MoveBench-Static-v1", "MoveBench-MovingHard-v1"

# variant -> (seeds per env, successful (env, seed) pairs). ``all`` runs six seeds,
# ``only_vmax`` three: on Moving H ``all`` wins only on seeds 3..5, which only_vmax
# never ran, and only_vmax wins on 0..2, where ``all`` failed.
PLAN = {
    "all": (6, {(STATIC, s) for s in range(6)} | {(MOVING, s) for s in (3, 4, 5)}),
    "none": (6, {(STATIC, s) for s in range(6)} | {(MOVING, s) for s in (3, 4, 5)}),
    "only_vmax": (3, {(STATIC, s) for s in range(3)} | {(MOVING, s) for s in range(3)}),
}
CONSTRAINTS = {"all": ("vmax", "workspace"), "none": (), "only_vmax": ("vmax",)}
# Per episode: two resets; (mode, solve time s, active constraints) of each.
RESETS = {
    "all": [("qp", 1e-3, ["vmax"]), ("qp", 3e-3, ["vmax", "workspace"])],
    "none": [("qp", 2e-3, []), ("identity", 1e-5, [])],
    "only_vmax": [("closed", 1e-5, []), ("fallback", 4e-3, ["vmax"])],
}


def variant(name):
    n, wins = PLAN[name]
    recs = []
    for env in (STATIC, MOVING):
        for seed in range(n):
            resets = RESETS[name]
            diag = {"resets": [{"active_constraints": act} for _, _, act in resets],
                    "ppc_trace": [{"mode": m, "solve_time_s": t, "status": "fallback" if m == "fallback" else "ok",
                                   "solver_status": "max_iter" if m == "fallback" else None} for m, t, _ in resets]}
            viol = {"reachability": seed % 2, "joint_velocity": 0, "workspace": 2 if name == "none" else 0,
                    "vmax": 1 if (name == "none" and env == MOVING) else 0}
            recs.append(EpisodeRecord(EpisodeKey(env, "scripted", "ppc_qp", seed), success=(env, seed) in wins,
                                      steps=100, violations=viol, chunks_checked=10, wrapper=diag))
    return VariantResults(name, recs, "ppc_qp", CONSTRAINTS[name], [])


@pytest.fixture(scope="module")
def variants():
    return [variant("all"), variant("none"), variant("only_vmax")]


@pytest.fixture(scope="module")
def report(variants):
    return build_ablation_report(variants)


def row(report, name):
    return next(r for r in report["rows"] if r["variant"] == name)


def test_rows_columns_and_success_with_intervals(report):
    assert [r["variant"] for r in report["rows"]] == ["all", "none", "only_vmax"]
    assert report["columns"] == ["Static", "Moving H", DYN_ONLY, ALL]
    assert report["constraints"] == ["vmax", "workspace"]
    a = row(report, "all")["success"]
    assert (a["Moving H"]["k"], a["Moving H"]["n"], a[ALL]["k"], a[ALL]["n"]) == (3, 6, 9, 12)
    assert a["Moving H"]["ci95"] == pytest.approx([0.11811, 0.88189], abs=1e-5)  # Clopper-Pearson 3/6
    o = row(report, "only_vmax")
    assert (o["success"][DYN_ONLY]["k"], o["success"][DYN_ONLY]["n"]) == (3, 3)
    assert o["seeds_per_env"] == {MOVING: 3, STATIC: 3}


def test_mcnemar_pairs_only_the_seeds_both_variants_ran(report):
    assert row(report, "all")["mcnemar_vs_reference"] == {}
    m = row(report, "only_vmax")["mcnemar_vs_reference"]
    # Moving H, common seeds 0..2: only_vmax 3/3, all 0/3 -> 3 discordant pairs, p = 2 * 0.5**3.
    assert {k: m["Moving H"][k] for k in ("n", "a_only", "b_only", "both", "neither")} == \
        {"n": 3, "a_only": 3, "b_only": 0, "both": 0, "neither": 0}
    assert m["Moving H"]["p_value"] == pytest.approx(0.25)
    assert m["Moving H"]["points"] == pytest.approx(100.0)  # on the pairs: 100 % vs 0 %, not vs all's 50 %
    assert (m[ALL]["n"], m[ALL]["a_only"], m[ALL]["both"]) == (6, 3, 3)
    n = row(report, "none")["mcnemar_vs_reference"][ALL]
    assert (n["n"], n["a_only"], n["b_only"], n["p_value"], n["points"]) == (12, 0, 0, 1.0, 0.0)


def test_violations_activity_solve_times_and_solver_outcomes(report):
    none = row(report, "none")
    # 12 episodes; reachability on the odd seeds (3 per env), workspace 2 each, vmax 1 per Moving H episode.
    assert none["violating_chunks"] == {"reachability": 6, "joint_velocity": 0, "workspace": 24, "vmax": 6}
    assert (none["violating_chunks_total"], none["chunks_checked"]) == (36, 120)
    a = row(report, "all")
    assert a["resets"] == 24
    assert a["active"] == {"vmax": {"resets": 24, "share": 1.0}, "workspace": {"resets": 12, "share": 0.5}}
    assert a["any_active"] == {"resets": 24, "share": 1.0}
    assert a["solve_ms"]["all"]["p50"] == pytest.approx(2.0)
    assert a["solve_ms"]["all"]["p99"] == pytest.approx(np.percentile([1.0] * 12 + [3.0] * 12, 99))
    o = row(report, "only_vmax")
    assert o["solve_ms"]["qp"] == {"n": 6, "p50": pytest.approx(4.0), "p99": pytest.approx(4.0)}
    assert o["solver"]["outcomes"]["fallback"] == 6 and o["solver"]["outcomes"]["closed"] == 6
    assert o["solver"]["fallback_by_status"]["max_iter"] == 6
    assert row(report, "none")["solve_ms"]["qp"]["n"] == 12


def test_markdown_labels_rows_by_variant(report):
    md = render_ablation_markdown(report)
    assert "| only_vmax | ppc_qp | vmax | 6 | 3 | 0 |" in md
    assert "| none | 120 | 6 | 0 | 24 | 6 | 36 |" in md
    assert "| all | 24 | 100.0 | 50.0 | 100.0 |" in md
    assert "| only_vmax | 12 | 50.0 | – | 50.0 |" in md  # workspace not enabled: "–"
    assert "+100.0 (p=0.25, 3/0 of 3)" in md


def test_the_figure_plots_each_variants_dynamic_success_against_its_violations(report):
    fig = ablation_figure(report)
    ax = fig.axes[0]
    points = [ln for ln in ax.lines if ln.get_label() in ("all", "none", "only_vmax")]
    assert [ln.get_label() for ln in points] == ["all", "none", "only_vmax"]
    # Reachability on every odd seed (all: 3 per env; only_vmax: seed 1 per env) plus none's 30 others.
    assert [float(ln.get_xdata()[0]) for ln in points] == [6.0, 36.0, 2.0]
    assert [float(ln.get_ydata()[0]) for ln in points] == pytest.approx([50.0, 50.0, 100.0])
    # The interval bars: Clopper-Pearson of 3/6 for all and none, 3/3 for only_vmax (in %).
    (bars,) = ax.containers[0].lines[2]
    segs = bars.get_segments()
    ends = [y for s in segs for y in (s[0][1], s[1][1])]
    assert ends == pytest.approx([11.811, 88.189, 11.811, 88.189, 100 * 0.025 ** (1 / 3), 100.0], abs=1e-3)
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["all", "none", "only_vmax"]
    assert DYN_ONLY in ax.get_ylabel()


def test_write_ablation_report(tmp_path, variants):
    rep, md = write_ablation_report(variants, tmp_path)
    assert json.loads((tmp_path / "report.json").read_text()) == json.loads(json.dumps(rep))
    assert (tmp_path / "report.md").read_text() == md and PLOT_NAME in md
    assert (tmp_path / PLOT_NAME).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
