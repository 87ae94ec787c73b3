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
            # The chunks behind those counts: ``none``'s reachability and vmax break the
            # same chunks as its workspace violations, so 2 chunks carry its 2 to 4 counts.
            odd, moving = seed % 2 == 1, env == MOVING
            if name == "none":
                chunks = [[10, ["reachability", "workspace"] if odd else ["workspace"]],
                          [20, ["workspace", "vmax"] if moving else ["workspace"]]]
            else:
                chunks = [[10, ["reachability"]]] if odd else []
            recs.append(EpisodeRecord(EpisodeKey(env, "scripted", "ppc_qp", seed), success=(env, seed) in wins,
                                      steps=100, violations=viol, chunks_checked=10, wrapper=diag,
                                      extra={"violating_chunks": chunks}))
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
    assert none["violations_per_chunk"] == pytest.approx(0.3)
    # Each chunk once: 2 violating chunks per episode, although 3 or 4 limit counts on most.
    assert none["violating_chunks_unique"] == 24
    assert none["violating_share"] == pytest.approx(0.2)
    assert (row(report, "all")["violating_chunks_unique"], row(report, "all")["violating_share"]) == \
        (6, pytest.approx(0.05))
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
    assert "| only_vmax | ppc_qp | – | vmax | 6 | 3 | 0 |" in md   # no definitions: no "Changes"
    # Per-limit counts, their sum and per chunk; then the chunks once each and their share.
    assert "| none | 120 | 6 | 0 | 24 | 6 | 36 | 0.300 | 24 | 20.0 |" in md
    assert "| all | 24 | 100.0 | 50.0 | 100.0 |" in md
    assert "| only_vmax | 12 | 50.0 | – | 50.0 |" in md  # workspace not enabled: "–"
    assert "+100.0 (p=0.25, 3/0 of 3)" in md


def test_the_figure_plots_each_variants_dynamic_success_against_its_violations(report):
    fig = ablation_figure(report)
    ax = fig.axes[0]
    points = [ln for ln in ax.lines if ln.get_label() in ("all", "none", "only_vmax")]
    assert [ln.get_label() for ln in points] == ["all", "none", "only_vmax"]
    # The share of checked chunks (10 per episode), not the count: reachability on every odd
    # seed (all: 6 of 120; only_vmax, half the seeds: 2 of 60); none's 36 limit counts sit
    # in 24 chunks (24 of 120), each counted once.
    assert [float(ln.get_xdata()[0]) for ln in points] == pytest.approx([5.0, 20.0, 100 * 2 / 60])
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


# ---------------------------------------------------------------- studies with sweep axes

def _sweep_variant(name, wins_on_moving, wrapper="ppc_auto"):
    """Six seeds on Static (all won) and Moving H (``wins_on_moving`` seeds won)."""
    # A non-PPC wrapper's diagnostics as a real run writes them: resets, no ppc_trace.
    diag = ({"resets": [{"issue_tick": 0, "rows": 16}, {"issue_tick": 10, "rows": 16}], "chunk_resets": 2}
            if wrapper == "open_loop" else {})
    recs = [EpisodeRecord(EpisodeKey(env, "scripted", wrapper, s),
                          success=env == STATIC or s in wins_on_moving, steps=50, wrapper=diag)
            for env in (STATIC, MOVING) for s in range(6)]
    return VariantResults(name, recs, wrapper, "default" if wrapper != "open_loop" else None, [])


def test_definitions_pair_each_row_with_its_own_reference_and_draw_the_sweep(tmp_path):
    from movebench.evaluation.ablation import Variant
    from movebench.reporting.ablation import SWEEP_PLOT_NAME, sweep_figure

    defs = [Variant("bare", "open_loop"),
            Variant("a_0", "ppc_auto", ppc="lam=0.5", series="auto", coords=(0.5,)),
            Variant("a_1", "ppc_auto", ppc="lam=1.0", series="auto", coords=(1.0,), compare_to="a_0")]
    vs = [_sweep_variant("bare", {0}, "open_loop"), _sweep_variant("a_0", {0, 1, 2}), _sweep_variant("a_1", {0, 1})]
    rep = build_ablation_report(vs, reference="bare", definitions=defs, title="Lambda", axes=("lam",), study="lambda")
    rows = {r["variant"]: r for r in rep["rows"]}
    assert rep["study"] == "lambda" and rep["title"] == "Lambda"
    assert rows["bare"]["compare_to"] is None and rows["bare"]["mcnemar_vs_reference"] == {}
    assert rows["a_0"]["compare_to"] == "bare"
    assert rows["a_0"]["mcnemar_vs_reference"][DYN_ONLY]["points"] == pytest.approx(100 * (3 - 1) / 6)
    assert rows["a_1"]["compare_to"] == "a_0"      # its definition's compare_to, not the study reference
    assert rows["a_1"]["mcnemar_vs_reference"][DYN_ONLY]["points"] == pytest.approx(-100 / 6)
    assert rows["a_1"]["changes"] == "lam=1.0" and rows["a_1"]["coords"] == [1.0]
    md = render_ablation_markdown(rep)
    assert "# Lambda (36 episodes" in md and "| a_1 | `a_0` |" in md
    fig = sweep_figure(rep)
    ax = fig.axes[0]
    line = ax.lines[0]
    assert list(line.get_xdata()) == [0.5, 1.0]
    assert list(line.get_ydata()) == pytest.approx([50.0, 100 * 2 / 6])
    write_ablation_report(vs, tmp_path, reference="bare", definitions=defs, title="Lambda", axes=("lam",))
    assert (tmp_path / SWEEP_PLOT_NAME).stat().st_size > 0
    assert f"![sweep]({SWEEP_PLOT_NAME})" in (tmp_path / "report.md").read_text()


def test_two_series_with_the_same_numbers_are_drawn_side_by_side():
    from movebench.evaluation.ablation import Variant
    from movebench.reporting.ablation import sweep_figure

    defs = [Variant(f"{w}_d{d}", w, delay_steps=d, series=w, coords=(float(d),))
            for d in (0, 4) for w in ("ppc_auto", "rtc_ppc")]
    vs = [_sweep_variant(v.name, {0, 1}, v.wrapper) for v in defs]
    rep = build_ablation_report(vs, reference="ppc_auto_d0", definitions=defs, axes=("delay_steps",))
    first, second = (c.lines[0] for c in sweep_figure(rep).axes[0].containers)  # the errorbar data lines
    a, b = (np.asarray(line.get_xdata(), dtype=float) for line in (first, second))
    assert list(first.get_ydata()) == list(second.get_ydata()) == pytest.approx([100 * 2 / 6, 100 * 2 / 6])
    # 1.5 % of the value range (4) apart, centred on each value: neither line hides the other
    assert a == pytest.approx([-0.03, 3.97]) and b == pytest.approx([0.03, 4.03])


def test_a_two_axis_sweep_is_a_heat_map_of_points_over_the_reference():
    from movebench.evaluation.ablation import Variant
    from movebench.reporting.ablation import sweep_figure

    wins = {(0.0, 0.0): {0, 1, 2, 3}, (0.0, 20.0): {0, 1, 2}, (0.3, 0.0): {0, 1}, (0.3, 20.0): set()}
    defs = [Variant("bare", "open_loop")]
    vs = [_sweep_variant("bare", {0, 1}, "open_loop")]
    for (sv, st), w in wins.items():
        defs.append(Variant(f"p_{sv}_{st}", "ppc_auto", series="ppc_auto", coords=(sv, st)))
        vs.append(_sweep_variant(f"p_{sv}_{st}", w))
    rep = build_ablation_report(vs, reference="bare", definitions=defs, axes=("sigma_v", "sigma_theta_deg"))
    fig = sweep_figure(rep)
    grid = fig.axes[0].images[0].get_array()
    # rows: sigma_theta 0, 20; columns: sigma_v 0, 0.3; points over bare (2 of 6 won) on Moving H
    assert np.asarray(grid) == pytest.approx(np.array([[100 * 2 / 6, 0.0], [100 / 6, -100 * 2 / 6]]))
    with pytest.raises(ValueError, match="1 or 2 axes"):
        sweep_figure({**rep, "axes": []})


def test_pace_and_nu_gate_table_counts_resets_per_env():
    tele = "MoveBench-Teleport-v1"
    recs = []
    for env, nus in ((tele, [True, False, True, True]), (MOVING, [False, False, False, False])):
        trace = [{"mode": "closed", "solve_time_s": 1e-5, "alpha": a, "nu": n} for a, n in zip((1.0, 2.0, 3.0, 1.0),
                                                                                                  nus)]
        diag = {"resets": [{"active_constraints": []}] * 4, "ppc_trace": trace}
        recs.append(EpisodeRecord(EpisodeKey(env, "scripted", "ppc_closed", 0), success=True, steps=10, wrapper=diag))
    rep = build_ablation_report([VariantResults("full", recs, "ppc_closed", None, [])], reference="full")
    pace = rep["rows"][0]["pace"]
    assert pace["nu_share_by_env"] == {MOVING: 0.0, tele: 0.75}
    assert pace["nu_share"] == pytest.approx(3 / 8)
    assert pace["alpha_p50"] == pytest.approx(1.5) and pace["alpha_ge2_share"] == pytest.approx(0.5)
    md = render_ablation_markdown(rep)
    assert "| full | 8 | 1.50 | 3.00 | 50.0 | 37.5 | 75.0 |" in md


def test_family_columns_pool_their_envs_and_pair_like_the_others():
    # Uniform (Moving E/M/H): two of its envs present -> a pooled column; Irregular has one -> none
    envs = ("MoveBench-MovingEasy-v1", "MoveBench-MovingHard-v1", "MoveBench-Teleport-v1")
    wins = {"a": {(envs[0], 0), (envs[0], 1), (envs[1], 0)}, "b": {(envs[0], 0)}}

    def results(name):
        recs = [EpisodeRecord(EpisodeKey(e, "scripted", "ppc_closed", s), success=(e, s) in wins[name], steps=50)
                for e in envs for s in range(2)]
        return VariantResults(name, recs, "ppc_closed", None, [])

    rep = build_ablation_report([results("a"), results("b")], reference="a")
    assert rep["columns"] == ["Moving E", "Moving H", "Teleport", "Uniform", DYN_ONLY, ALL]
    assert rep["column_envs"]["Uniform"] == list(envs[:2])
    u = row(rep, "b")["success"]["Uniform"]
    assert (u["k"], u["n"]) == (1, 4)
    m = row(rep, "b")["mcnemar_vs_reference"]["Uniform"]
    assert (m["n"], m["a_only"], m["b_only"], m["points"]) == (4, 0, 2, -50.0)
    md = render_ablation_markdown(rep)
    assert "| Teleport | Uniform | Dyn.Only | All |" in md and "| 25.0 [1–81] |" in md  # pooled: one decimal


def test_records_without_the_chunk_list_have_no_share_and_no_point(variants):
    """A record that predates ``extra.violating_chunks``: the share is unknown, not the per-limit sum."""
    old = variant("none")
    old.records[0].extra.pop("violating_chunks")
    rep = build_ablation_report([variants[0], old])
    r = row(rep, "none")
    assert (r["violating_chunks_unique"], r["violating_share"]) == (None, None)
    assert r["violations_per_chunk"] == pytest.approx(0.3)
    md = render_ablation_markdown(rep)
    none_line = next(line for line in md.splitlines() if line.startswith("| none ") and "| 120 |" in line)
    assert none_line.rstrip().endswith("| 0.300 | – | – |")
    ax = ablation_figure(rep).axes[0]
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["all"]
