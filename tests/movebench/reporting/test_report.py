"""The report's tables on synthetic episode records with hand-computed numbers (movebench.reporting.report)."""
from __future__ import annotations

import json

import pytest

from movebench.evaluation.results import EpisodeKey, EpisodeRecord
from movebench.reporting.report import ALL, DYN_ONLY, build_report, render_markdown, write_report

STATIC, MOVING, TELEPORT = "MoveBench-Static-v1", "MoveBench-MovingEasy-v1", "MoveBench-Teleport-v1"

# Successful seeds (of 0..9) per (wrapper, env).
WINS = {
    ("open_loop", STATIC): range(10), ("open_loop", MOVING): range(4), ("open_loop", TELEPORT): range(6),
    ("ppc_auto", STATIC): range(10), ("ppc_auto", MOVING): range(9), ("ppc_auto", TELEPORT): range(2, 8),
    ("act_te", STATIC): range(10), ("act_te", MOVING): range(3), ("act_te", TELEPORT): (),
}
# PPC traces per env: four resets per episode.
ALPHAS = {STATIC: [1.0, 1.0, 1.0, 1.0], MOVING: [1.0, 1.5, 2.5, 8.0], TELEPORT: [1.0, 1.0, 1.0, 1.0]}
NU = {STATIC: [False] * 4, MOVING: [False] * 4, TELEPORT: [True, False, True, False]}


def records():
    out = []
    for (wrapper, env), wins in WINS.items():
        for seed in range(10):
            key = EpisodeKey(env, "line", wrapper, seed)
            diag = {"overhead_s": [1e-5, 1e-5]}
            if wrapper == "ppc_auto":
                diag = {"overhead_s": [1e-4, 2e-4, 3e-4, 4e-4],
                        "resets": [{"ready_tick": 10 * i, "alpha_cap": 8.0, "policy_s": 0.002 * (i + 1)}
                                   for i in range(4)],
                        "ppc_trace": [{"alpha": a, "nu": n, "k_exec": 10} for a, n in zip(ALPHAS[env], NU[env])]}
            if wrapper == "act_te" and env == TELEPORT and seed == 3:
                out.append(EpisodeRecord.failed(key, "RuntimeError: solver exploded", steps=17, wrapper=diag,
                                                policy_calls=9))
                continue
            out.append(EpisodeRecord(
                key=key, success=seed in wins, steps=150, policy_calls={"act_te": 100}.get(wrapper, 20),
                violations={"workspace": 1 if (wrapper == "open_loop" and env == MOVING) else 0,
                            "joint_velocity": 2 if wrapper == "act_te" else 0},
                chunks_checked=20, env_step_s=[0.003, 0.005], wrapper=diag))
    return out


@pytest.fixture(scope="module")
def report():
    return build_report(records())


def row(table, wrapper):
    return next(r for r in table["rows"] if r["wrapper"] == wrapper)


def test_columns_follow_the_paper_layout(report):
    assert report["success"]["columns"] == ["Static", "Moving E", "Teleport", DYN_ONLY, ALL]
    assert [r["wrapper"] for r in report["success"]["rows"]] == ["open_loop", "act_te", "ppc_auto"]
    assert report["episodes"] == 90


def test_success_cells_with_clopper_pearson(report):
    ppc = row(report["success"], "ppc_auto")["cells"]
    assert (ppc["Moving E"]["k"], ppc["Moving E"]["n"]) == (9, 10)
    assert ppc["Moving E"]["ci95"] == pytest.approx([0.5549839, 0.9974714], abs=1e-7)
    assert ppc["Static"]["ci95"] == pytest.approx([0.6915029, 1.0], abs=1e-7)
    assert (ppc[DYN_ONLY]["k"], ppc[DYN_ONLY]["n"]) == (15, 20)
    assert ppc[DYN_ONLY]["ci95"] == pytest.approx([0.5089541, 0.9134285], abs=1e-7)
    assert ppc[ALL]["rate"] == pytest.approx(25 / 30)
    bare = row(report["success"], "open_loop")["cells"]
    assert bare[DYN_ONLY]["rate"] == 0.5 and bare[ALL]["rate"] == pytest.approx(20 / 30)


def test_gain_and_paired_mcnemar_vs_bare(report):
    g = row(report["success"], "ppc_auto")["gain_vs_bare"]
    assert g["Static"]["points"] == 0.0 and g["Static"]["mcnemar"]["p_value"] == 1.0
    # Moving E: PPC alone wins seeds 4..8 (5), bare alone none: p = 2 / 2^5.
    assert g["Moving E"]["points"] == pytest.approx(50.0)
    assert (g["Moving E"]["mcnemar"]["a_only"], g["Moving E"]["mcnemar"]["b_only"]) == (5, 0)
    assert g["Moving E"]["mcnemar"]["p_value"] == pytest.approx(0.0625)
    # Teleport: 2 vs 2 discordant -> p = 1.
    assert g["Teleport"]["points"] == 0.0 and g["Teleport"]["mcnemar"]["p_value"] == 1.0
    # Dyn.Only pools the pairs: 7 vs 2 discordant: p = 2 (1 + 9 + 36) / 2^9.
    assert g[DYN_ONLY]["points"] == pytest.approx(25.0)
    assert g[DYN_ONLY]["mcnemar"]["p_value"] == pytest.approx(92 / 512)
    assert g[ALL]["points"] == pytest.approx(100 * 5 / 30)
    assert row(report["success"], "open_loop")["gain_vs_bare"] == {}


def test_an_episode_that_raised_is_a_failure_and_is_listed(report):
    act = row(report["success"], "act_te")["cells"]
    assert (act["Teleport"]["k"], act["Teleport"]["n"]) == (0, 10)
    errs = row(report["errors"], "act_te")
    assert errs["errors"] == 1 and errs["episodes"][0] == {"env": TELEPORT, "seed": 3,
                                                           "error": "RuntimeError: solver exploded"}
    assert row(report["errors"], "ppc_auto")["errors"] == 0


def test_alpha_distribution_table(report):
    envs = {e["env"]: e for e in row(report["alpha"], "ppc_auto")["envs"]}
    m = envs[MOVING]
    # 40 resets: ten each of 1.0, 1.5, 2.5, 8.0.
    assert m["chunks"] == 40 and m["median"] == 2.0 and m["p90"] == 8.0 and m["max"] == 8.0
    assert m["frac_ge_2"] == 0.5 and m["frac_at_cap"] == 0.25
    s = envs[STATIC]
    assert (s["median"], s["p90"], s["max"], s["frac_ge_2"], s["frac_at_cap"]) == (1.0, 1.0, 1.0, 0.0, 0.0)
    assert [e["env"] for e in row(report["alpha"], "ppc_auto")["envs"]] == [STATIC, MOVING, TELEPORT]
    assert len(report["alpha"]["rows"]) == 1  # only PPC episodes carry a trace


def test_nu_rates(report):
    nu = row(report["nu"], "ppc_auto")["envs"]
    assert nu["Teleport"] == {"resets": 40, "rate": 0.5}
    assert nu["Moving E"]["rate"] == 0.0


def test_overhead_calls_and_violations(report):
    o = row(report["overhead"], "ppc_auto")
    assert o["overhead_ms"]["n"] == 120
    assert o["overhead_ms"]["mean"] == pytest.approx(0.25)
    assert o["overhead_ms"]["median"] == pytest.approx(0.25)
    assert o["overhead_ms"]["max"] == pytest.approx(0.4)
    assert o["env_step_ms"]["mean"] == pytest.approx(4.0)
    assert o["policy_call_ms"]["mean"] == pytest.approx(5.0) and o["policy_call_ms"]["max"] == pytest.approx(8.0)
    assert row(report["overhead"], "open_loop")["policy_call_ms"]["n"] == 0
    calls = {r["wrapper"]: r["mean_calls"] for r in report["calls"]["rows"]}
    assert calls == {"open_loop": 20.0, "ppc_auto": 20.0, "act_te": pytest.approx((29 * 100 + 9) / 30)}
    v = {r["wrapper"]: r for r in report["violations"]["rows"]}
    assert v["open_loop"]["violating_chunks"]["workspace"] == 10
    assert v["open_loop"]["episodes_with_violation"]["workspace"] == 10
    assert v["act_te"]["violating_chunks"]["joint_velocity"] == 58
    assert v["ppc_auto"]["violating_chunks"] == {"reachability": 0, "joint_velocity": 0, "workspace": 0, "vmax": 0}
    assert v["ppc_auto"]["chunks_checked"] == 600


def test_markdown_and_json_output(tmp_path, report):
    md = render_markdown(report)
    assert "| line + ppc_auto | 100 [69–100] | 90 [55–100] | 60 [26–88] | 75.0 [51–91] | 83.3 [65–94] |" in md
    assert "| line + ppc_auto | +0.0 (p=1) | +50.0 (p=0.062) | +0.0 (p=1) | +25.0 (p=0.18) | +16.7 (p=0.18) |" in md
    assert "| line + ppc_auto | Moving E | 40 | 2.00 | 8.00 | 8.00 | 50.0 % | 25.0 % |" in md
    assert "RuntimeError: solver exploded" in md
    pj, pm = write_report(records(), tmp_path)
    assert json.loads(pj.read_text()) == report
    assert pm.read_text() == md


def test_report_is_independent_of_record_order(report):
    assert build_report(list(reversed(records()))) == report


@pytest.mark.sim
def test_a_broken_backend_shows_as_fallbacks_in_the_solver_table():
    """A QP backend that never converges must show in the report as fallbacks by solver
    status, not as QP successes (issue 8: no quiet fallback)."""
    from movebench.evaluation.spec import EvalSpec
    from movebench.evaluation.worker import EpisodeWorker
    from movebench.reporting.report import solver_outcome
    from solvers import backend_class

    spec = EvalSpec(policy="scripted", wrappers=("ppc_qp",), envs=("MoveBench-MovingHard-v1",), trials=1,
                    ppc="backend=osqp")
    worker = EpisodeWorker(spec)
    try:
        wrapper = worker.wrapper("ppc_qp")
        # a real OSQP solve stopped after one ADMM iteration: status "max_iter", no polish
        wrapper.ppc.solver = backend_class("osqp")(max_iter=1, polishing=False)
        rec = worker.run(EpisodeKey("MoveBench-MovingHard-v1", "scripted", "ppc_qp", 0))
    finally:
        worker.close()
    assert rec.error is None
    traces = rec.wrapper["ppc_trace"]
    corrected = [t for t in traces if solver_outcome(t) != "bypass"]
    assert corrected, "the episode must have corrected resets to test"
    row = build_report([rec])["solver"]["rows"][0]
    assert row["wrapper"] == "ppc_qp" and row["resets"] == len(traces)
    assert row["outcomes"]["solved"] == 0 and row["outcomes"]["projected"] == 0
    assert row["outcomes"]["fallback"] + row["outcomes"]["unsatisfiable"] == len(corrected)
    assert row["fallback_by_status"]["max_iter"] == row["outcomes"]["fallback"] > 0
    assert any("max_iter" in why for why in row["reasons"])
    md = render_markdown(build_report([rec]))
    assert f"max_iter {row['outcomes']['fallback']}" in md


def test_family_and_object_tables_pool_and_pair_by_env_and_seed():
    """Uniform = Moving E/M/H, Accelerating = Accel E/M/H; PPC wins Accel H seeds 0, 1 where bare failed."""
    def rec(env, wrapper, seed, ok, obj):
        return EpisodeRecord(EpisodeKey(f"MoveBench-{env}-v1", "scripted", wrapper, seed), success=ok, steps=10,
                             extra={"object": obj})
    recs = []
    for seed in range(4):
        obj = "jar" if seed % 2 else "wood block"
        for env in ("MovingEasy", "MovingHard"):
            recs += [rec(env, "open_loop", seed, True, obj), rec(env, "ppc_auto", seed, True, obj)]
        recs += [rec("AccelHard", "open_loop", seed, seed >= 2, obj), rec("AccelHard", "ppc_auto", seed, True, obj)]
    rep = build_report(recs)
    fam = {r["wrapper"]: r for r in rep["families"]["rows"]}
    assert rep["families"]["columns"] == ["Uniform", "Accelerating"]          # no irregular env present
    assert fam["open_loop"]["cells"]["Uniform"]["n"] == 8 and fam["open_loop"]["cells"]["Accelerating"]["k"] == 2
    g = fam["ppc_auto"]["gain_vs_bare"]["Accelerating"]
    assert g["points"] == pytest.approx(50.0) and g["mcnemar"]["n"] == 4
    obj = {r["wrapper"]: r for r in rep["objects"]["rows"]}
    assert rep["objects"]["columns"] == ["jar", "wood block", ALL]
    assert obj["open_loop"]["cells"]["wood block"]["k"] == 5       # seeds 0, 2: Moving x2 each, AccelHard seed 2
    assert obj["open_loop"]["cells"]["jar"]["k"] == 5              # seeds 1, 3: Moving x2 each, AccelHard seed 3
    assert obj["ppc_auto"]["gain_vs_bare"]["wood block"]["points"] == pytest.approx(100 / 6)
    md = render_markdown(rep)
    assert "## Success per motion family" in md and "| scripted + open_loop | 100.0 [63–100] | 50.0 [7–93] |" in md
    assert "## Success per object" in md


def test_gain_of_runs_with_different_episodes_is_taken_on_the_pairs_only():
    """Bare ran MovingEasy (all solved) and AccelHard (all failed), PPC only AccelHard (all
    failed): the pooled rates differ by 50 points, the paired episodes by none."""
    def rec(env, wrapper, seed, ok):
        return EpisodeRecord(EpisodeKey(f"MoveBench-{env}-v1", "scripted", wrapper, seed), success=ok, steps=10)
    recs = [rec("MovingEasy", "open_loop", s, True) for s in range(10)]
    recs += [rec("AccelHard", w, s, False) for w in ("open_loop", "ppc_auto") for s in range(10)]
    rep = build_report(recs)
    row = next(r for r in rep["success"]["rows"] if r["wrapper"] == "ppc_auto")
    g = row["gain_vs_bare"][DYN_ONLY]
    assert g["points"] == 0.0 and g["paired_n"] == 10 and g["mcnemar"]["n"] == 10
    assert row["gain_vs_bare"]["Accel H"]["points"] == 0.0
    assert "paired_n" not in row["gain_vs_bare"]["Accel H"]              # same episodes: the plain form
    assert "+0.0 (p=1, 10 paired)" in render_markdown(rep)
