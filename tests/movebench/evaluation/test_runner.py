"""The evaluation runner end to end on real MoveBench envs (SPEC §7, issue 4 acceptance)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from movebench.evaluation.results import EpisodeKey, ResultsConfigMismatch, record_outcome
from movebench.evaluation.runner import load_records, run_eval
from movebench.evaluation.spec import EvalSpec, SpecError, parse_velocity, policy_name

pytestmark = pytest.mark.sim

SMOKE = EvalSpec(envs=("MoveBench-Static-v1", "MoveBench-MovingHard-v1"), trials=2,
                 wrappers=("open_loop", "ppc_auto"))


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("smoke")
    return out, run_eval(SMOKE, out, progress=False)


def test_smoke_evaluation_writes_one_record_per_key(smoke_run):
    out, records = smoke_run
    keys = [r.key for r in records]
    assert len(keys) == len(set(keys)) == 2 * 2 * 2
    assert {p.name for p in out.glob("*.jsonl")} == {"scripted__open_loop.jsonl", "scripted__ppc_auto.jsonl"}
    for r in records:
        assert r.error is None, r.error
        assert 1 <= r.steps <= 200 and r.policy_calls >= 1
        assert r.chunks_checked >= 1 and r.min_tcp_obj_dist_m is not None
        assert len(r.extra["trajectory"]["tcp"]) == r.steps
    assert load_records(out) == records


def test_ppc_leaves_static_identical_to_the_bare_policy(smoke_run):
    # Same seeds, same actions: the executed TCP paths coincide exactly, so do outcomes.
    _, records = smoke_run
    by = {(r.key.env, r.key.wrapper, r.key.seed): r for r in records}
    for seed in range(2):
        bare = by[("MoveBench-Static-v1", "open_loop", seed)]
        ppc = by[("MoveBench-Static-v1", "ppc_auto", seed)]
        assert bare.success == ppc.success and bare.steps == ppc.steps
        assert np.array_equal(np.array(bare.extra["trajectory"]["tcp"]), np.array(ppc.extra["trajectory"]["tcp"]))
        assert all(t["alpha"] == 1.0 for t in ppc.wrapper["ppc_trace"])


def test_qp_auto_execute_no_chunk_violating_the_enforced_limits(smoke_run):
    _, records = smoke_run
    for r in records:
        if r.key.wrapper == "ppc_auto":
            assert r.violations["workspace"] == r.violations["vmax"] == r.violations["joint_velocity"] == 0, r.key


def test_resume_after_a_kill_gives_the_same_records(tmp_path, smoke_run):
    _, full = smoke_run
    # An interrupted run: the first 3 episodes of one file, the last line cut mid-write.
    spec = EvalSpec(envs=SMOKE.envs, trials=2, wrappers=("open_loop",))
    partial = run_eval(EvalSpec(envs=SMOKE.envs[:1], trials=2, wrappers=("open_loop",)), tmp_path, progress=False)
    assert len(partial) == 2
    f = tmp_path / "scripted__open_loop.jsonl"
    text = f.read_text()
    f.write_text(text[: len(text) - 40])  # a killed writer: truncated last line
    resumed = run_eval(spec, tmp_path, progress=False)
    want = [r for r in full if r.key.wrapper == "open_loop"]
    assert [r.key for r in resumed] == [r.key for r in want]
    # every field but the wall-clock timings: trajectories, chunk resets, violations, ...
    assert [record_outcome(r) for r in resumed] == [record_outcome(r) for r in want]


def test_results_are_identical_for_two_workers(tmp_path, smoke_run):
    _, full = smoke_run
    spec = EvalSpec(envs=("MoveBench-MovingHard-v1",), trials=2, wrappers=("ppc_auto",))
    two = run_eval(spec, tmp_path, workers=2, progress=False)
    want = [r for r in full if r.key.wrapper == "ppc_auto" and r.key.env == "MoveBench-MovingHard-v1"]
    assert [r.key for r in two] == [r.key for r in want]
    # Every field but the wall-clock timings (results.TIMING_KEYS): success, steps, violations,
    # trajectories, every chunk reset and the whole PPC trace.
    assert [record_outcome(r) for r in two] == [record_outcome(r) for r in want]


def test_a_changed_configuration_is_refused(tmp_path):
    run_eval(EvalSpec(envs=("MoveBench-Static-v1",), trials=1, wrappers=("open_loop",)), tmp_path, progress=False)
    with pytest.raises(ResultsConfigMismatch):
        run_eval(EvalSpec(envs=("MoveBench-Static-v1",), trials=1, wrappers=("open_loop",), delay_steps=0),
                 tmp_path, progress=False)


class _FailingPolicy:
    """A real chunk policy that breaks at tick 5 (a bug in a user's policy)."""

    chunk_size = 16

    def reset(self, seed=None):
        pass

    def predict_chunk(self, obs):
        if obs.tick >= 5:
            raise RuntimeError("policy exploded")
        return np.zeros((16, 7))


def test_an_exception_in_an_episode_is_recorded_and_the_run_goes_on(tmp_path):
    import gymnasium as gym

    from movebench.evaluation.checker import ChunkChecker
    from movebench.evaluation.episode import run_episode
    from movebench.robot.kinematics import XArm6Kinematics
    from movebench.wrappers import make_wrapper

    env = gym.make("MoveBench-Static-v1", obs_mode="state_dict", render_backend="cpu")
    checker = ChunkChecker(XArm6Kinematics())
    key = EpisodeKey("MoveBench-Static-v1", "failing", "fast_reinfer", 0)
    rec = run_episode(env, make_wrapper("fast_reinfer", _FailingPolicy()), key, checker)
    # fast re-inference queries at ticks 0, 2, 4, 6: the call at tick 6 raises after 6 steps
    assert not rec.success and rec.error == "RuntimeError: policy exploded" and rec.steps == 6
    # the same env runs the next episode normally
    ok = run_episode(env, make_wrapper("open_loop", __import__("movebench.policies.scripted",
                     fromlist=["x"]).ScriptedChunkPolicy()), EpisodeKey("MoveBench-Static-v1", "scripted",
                     "open_loop", 0), checker)
    assert ok.error is None and ok.success


def test_unknown_env_is_refused_before_running():
    with pytest.raises(ValueError, match="not registered"):
        EvalSpec(envs=("MoveBench-NoSuchEnv-v1",), trials=1)


def test_report_command_rebuilds_tables_and_plots(tmp_path, smoke_run, capsys):
    from movebench.cli import main

    out, _ = smoke_run
    assert main(["report", "--results", str(out), "--out", str(tmp_path)]) == 0
    md = (tmp_path / "report.md").read_text()
    assert "Success rate" in md and "scripted + ppc_auto" in md
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep
    assert (tmp_path / "plots" / "success_vs_speed.png").stat().st_size > 1000
    assert "scripted + open_loop" in capsys.readouterr().out


@pytest.mark.parametrize("spec, kind, kwargs", [
    ("oracle", "oracle", {}),
    ("oracle:sigma_v=0.1,sigma_theta_deg=10", "oracle", {"sigma_v": 0.1, "sigma_theta_deg": 10.0}),
    ("tracker:sigma_p_m=0.002", "tracker", {"sigma_p_m": 0.002}),
])
def test_velocity_specs(spec, kind, kwargs):
    assert parse_velocity(spec) == (kind, kwargs)


@pytest.mark.parametrize("bad", ["kalman", "oracle:sigma_v", "oracle:sigma_v=x"])
def test_bad_velocity_spec_is_refused(bad):
    with pytest.raises(ValueError, match="velocity"):
        parse_velocity(bad)


def test_bad_specs_are_refused():
    with pytest.raises(ValueError, match="wrappers"):
        EvalSpec(envs=("MoveBench-Static-v1",), wrappers=("magic",))
    with pytest.raises(ValueError, match="trials"):
        EvalSpec(envs=("MoveBench-Static-v1",), trials=0)
    assert policy_name("bc:/tmp/x/ckpt") == "bc:ckpt"
    assert EvalSpec(envs=("MoveBench-Static-v1",), trials=2).keys("open_loop") == [
        EpisodeKey("MoveBench-Static-v1", "scripted", "open_loop", 0),
        EpisodeKey("MoveBench-Static-v1", "scripted", "open_loop", 1)]


# ------------------------------------------------------------------ your own policy: py:MODULE:FACTORY

SCRIPTED_BY_IMPORT = "py:movebench.policies.scripted:ScriptedChunkPolicy"


def test_an_imported_policy_runs_the_same_episodes_as_the_built_in_one(tmp_path, smoke_run):
    # The embedded planner named by its import path: the same actions, so the same episode.
    _, built_in = smoke_run
    spec = EvalSpec(policy=SCRIPTED_BY_IMPORT, envs=("MoveBench-MovingHard-v1",), trials=1, wrappers=("ppc_auto",))
    (rec,) = run_eval(spec, tmp_path, progress=False)
    assert rec.key == EpisodeKey("MoveBench-MovingHard-v1", SCRIPTED_BY_IMPORT, "ppc_auto", 0)
    assert rec.error is None
    ref = next(r for r in built_in if r.key == EpisodeKey("MoveBench-MovingHard-v1", "scripted", "ppc_auto", 0))
    assert (rec.success, rec.steps, rec.policy_calls) == (ref.success, ref.steps, ref.policy_calls)
    assert np.array_equal(np.array(rec.extra["trajectory"]["tcp"]), np.array(ref.extra["trajectory"]["tcp"]))
    assert [p.name for p in tmp_path.glob("*.jsonl")] == [
        "py_movebench.policies.scripted_ScriptedChunkPolicy__ppc_auto.jsonl"]


@pytest.mark.parametrize("policy, match", [
    ("py:movebench.policies.scripted", "expected py:MODULE:FACTORY"),
    ("py:no_such_module_here:make", "cannot import module 'no_such_module_here'"),
    ("py:movebench.policies.scripted:NoSuchFactory", "has no 'NoSuchFactory'"),
    ("py:math:pi", "'pi' is a float; expected a callable"),
    ("py:movebench.policies.base:Snapshot", "cannot be called without arguments"),
    ("py:builtins:object", "chunk_size is None; expected an int >= 1"),
])
def test_a_bad_imported_policy_is_refused_before_running(tmp_path, policy, match):
    spec_env = ("MoveBench-Static-v1",)
    with pytest.raises(SpecError, match=match) as e:
        run_eval(EvalSpec(policy=policy, envs=spec_env, trials=1, wrappers=("open_loop",)), tmp_path, progress=False)
    assert e.value.field == "policy"
    assert not list(tmp_path.iterdir())  # nothing was written


# ------------------------------------------------------------------ PPC config of a run


def test_eval_ppc_config_defaults_to_no_wall_clock_limit():
    from movebench.evaluation.spec import EVAL_PPC_DEFAULTS, ppc_config
    from ppc_opt import PPCConfig

    cfg = ppc_config("")
    assert EVAL_PPC_DEFAULTS == {"solver_time_limit_s": None}
    assert cfg.solver_time_limit_s is None
    # everything else is the deployment default
    assert cfg == PPCConfig(solver_time_limit_s=None)
    assert ppc_config("solver_time_limit_s=0.001").solver_time_limit_s == 0.001


def test_eval_ppc_overrides_parse_literals_tuples_and_strings():
    from movebench.evaluation.spec import parse_ppc_overrides, ppc_config

    got = parse_ppc_overrides("grasp_radius_m=0, workspace_lo_m=(-0.3,-0.3,0.0),backend=osqp,use_alpha=FALSE,"
                              "solver_time_limit_s=none")
    assert got == {"grasp_radius_m": 0.0, "workspace_lo_m": (-0.3, -0.3, 0.0), "backend": "osqp",
                   "use_alpha": False, "solver_time_limit_s": None}
    assert isinstance(got["grasp_radius_m"], float)  # lam=2 and lam=2.0 are one configuration
    assert parse_ppc_overrides("latch_sticky=paper") == {"latch_sticky": "paper"}
    cfg = ppc_config("grasp_radius_m=0.015,lam=2")
    assert (cfg.grasp_radius_m, cfg.lam) == (0.015, 2)


@pytest.mark.parametrize("spec, match", [
    ("foo=1", "'foo' is not a PPCConfig field"),
    ("grasp_radius_m", "expected key=value"),
    ("lam=-1", "config.lam"),
    ("grasp_radius_m=-0.01", "config.grasp_radius_m"),
    ("grasp_radius_m=0.01=2", "grasp_radius_m: expected a number, got '0.01=2'"),
    ("solver_time_limit_s=abc", "solver_time_limit_s: expected a number or None, got 'abc'"),
    ("lam=2,lam=3", "lam is given twice"),
    ("backend=nope", "config.backend"),
    ("dt_s=0.1", "dt_s: fixed by the env's control period"),
    ("qdot_max_radps=(1.0,1.0)", "qdot_max_radps: expected 6 values"),
])
def test_eval_ppc_overrides_reject_bad_input(spec, match):
    from movebench.evaluation.spec import ppc_config

    with pytest.raises(ValueError, match=match):
        ppc_config(spec)
    with pytest.raises(ValueError, match=match):
        EvalSpec(envs=("MoveBench-Static-v1",), ppc=spec)


def test_eval_ppc_overrides_reach_the_wrapper_and_its_recorded_config():
    from movebench.evaluation.worker import build_wrapper, make_policy
    from movebench.robot.kinematics import XArm6Kinematics

    spec = EvalSpec(envs=("MoveBench-Static-v1",), ppc="grasp_radius_m=0.015")
    w = build_wrapper("ppc_auto", make_policy("scripted"), spec, XArm6Kinematics())
    assert w.ppc.config.grasp_radius_m == 0.015 and w.ppc.config.solver_time_limit_s is None
    assert w.config()["ppc"]["grasp_radius_m"] == 0.015
    assert w.config()["ppc"]["solver_time_limit_s"] is None


# ------------------------------------------------------------------ reports over several folders


def test_report_combines_folders_and_refuses_overlapping_runs(smoke_run, tmp_path):
    import shutil

    from movebench.cli import main
    from movebench.evaluation.runner import results_sources

    out, records = smoke_run
    a, b = tmp_path / "bare", tmp_path / "ppc"
    a.mkdir(), b.mkdir()
    shutil.copy(out / "scripted__open_loop.jsonl", a)
    shutil.copy(out / "scripted__ppc_auto.jsonl", b)
    assert load_records(a, b) == records
    src = {s["wrapper"]: s for s in results_sources(a, b)}
    assert {w: s["episodes"] for w, s in src.items()} == {"open_loop": 4, "ppc_auto": 4}
    assert src["open_loop"]["ppc"] is None and src["ppc_auto"]["ppc"]["solver_time_limit_s"] is None

    assert main(["report", "--results", str(a), str(b), "--out", str(tmp_path / "rep")]) == 0
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "## Sources" in md and "| `scripted__ppc_auto.jsonl` | scripted | ppc_auto | 4 |" in md
    assert "solver_time_limit_s=None" in md  # the evaluation default, shown as an override

    shutil.copy(out / "scripted__open_loop.jsonl", b)
    with pytest.raises(ValueError, match="is in both"):
        load_records(a, b)
    with pytest.raises(SystemExit, match="--results: episode .* is in both"):
        main(["report", "--results", str(a), str(b)])

    # PPC at another delay beside this bare run: the report would pair unlike episodes.
    c = tmp_path / "ppc_d0"
    c.mkdir()
    lines = (out / "scripted__ppc_auto.jsonl").read_text().splitlines(keepends=True)
    header = json.loads(lines[0])
    header["config"]["wrapper"]["delay_steps"] = 0
    (c / "scripted__ppc_auto.jsonl").write_text(json.dumps(header) + "\n" + "".join(lines[1:]))
    with pytest.raises(ValueError, match=r"ran 'scripted' under different conditions \{'delay_steps': \(2, 0\)\}"):
        load_records(a, c)
    with pytest.raises(ValueError, match="is not a folder"):
        load_records(tmp_path / "missing")
