"""The append-only results file: resume, truncation repair, config check (movebench.evaluation.results)."""
from __future__ import annotations

import json
import random
import re

import numpy as np
import pytest

from movebench.evaluation.results import (
    CorruptResultsError,
    DuplicateEpisodeError,
    EpisodeKey,
    EpisodeRecord,
    EpisodeRecorder,
    ResultsConfigMismatch,
    ResultsFile,
    ResultsLockedError,
    code_version,
    config_hash,
    read_results,
    run_config,
)
from movebench.reporting.report import build_report

CONFIG = {"policy": {"name": "line", "chunk_size": 16}, "wrapper": {"name": "ppc_auto", "delay_steps": 2},
          "velocity": {"source": "oracle", "sigma_v": 0.0}, "code": {"git_commit": "abc"}}


def record(seed: int, env: str = "MoveBench-MovingEasy-v1", wrapper: str = "ppc_auto") -> EpisodeRecord:
    """A deterministic synthetic episode (outcome and numbers derived from the seed)."""
    return EpisodeRecord(key=EpisodeKey(env, "line", wrapper, seed), success=seed % 3 != 0, steps=200 - seed,
                         policy_calls=20 + seed % 2, min_tcp_obj_dist_m=0.001 * seed,
                         violations={"vmax": seed % 2}, chunks_checked=20,
                         env_step_s=[0.003, 0.004], wrapper={"overhead_s": [1e-4, 2e-4]},
                         extra={"target_speed_mps": 0.01 * (seed % 4)})


def canon(records):
    return [json.dumps(r.to_json(), sort_keys=True) for r in records]


def write_all(path, seeds, config=CONFIG):
    with ResultsFile(path, config) as f:
        for s in seeds:
            f.append(record(s))


def test_header_then_one_line_per_episode(tmp_path):
    p = tmp_path / "r.jsonl"
    write_all(p, range(5))
    lines = p.read_text().splitlines()
    assert len(lines) == 6
    head = json.loads(lines[0])
    assert head["kind"] == "movebench-results" and head["format"] == 1
    assert head["config"] == CONFIG and head["config_hash"] == config_hash(CONFIG)
    assert re.fullmatch(r"[0-9a-f]{64}", head["config_hash"])
    assert json.loads(lines[3])["key"] == {"env": "MoveBench-MovingEasy-v1", "policy": "line",
                                          "wrapper": "ppc_auto", "seed": 2}
    header, recs = read_results(p)
    assert canon(recs) == canon(record(s) for s in range(5))


def test_config_hash_is_order_independent_and_content_sensitive():
    a = {"x": 1, "y": {"b": 2.0, "a": [1, 2]}}
    b = {"y": {"a": [1, 2], "b": 2.0}, "x": 1}
    assert config_hash(a) == config_hash(b)
    assert config_hash(a) != config_hash({**a, "x": 2})


def test_resume_skips_done_episodes(tmp_path):
    p = tmp_path / "r.jsonl"
    write_all(p, range(4))
    with ResultsFile(p, CONFIG) as f:
        keys = [EpisodeKey("MoveBench-MovingEasy-v1", "line", "ppc_auto", s) for s in range(8)]
        assert f.pending(keys) == keys[4:]
        assert not f.repaired_truncation


def test_killed_writer_truncated_line_is_dropped_and_redone(tmp_path):
    full, killed = tmp_path / "full.jsonl", tmp_path / "killed.jsonl"
    write_all(full, range(10))
    write_all(killed, range(6))
    # The writer was killed in the middle of episode 6's line.
    line6 = (json.dumps(record(6).to_json(), sort_keys=True) + "\n").encode()
    with open(killed, "ab") as fh:
        fh.write(line6[: len(line6) // 2])
    with pytest.raises(json.JSONDecodeError):
        json.loads(killed.read_text().splitlines()[-1])
    with ResultsFile(killed, CONFIG) as f:
        assert f.repaired_truncation
        keys = [EpisodeKey("MoveBench-MovingEasy-v1", "line", "ppc_auto", s) for s in range(10)]
        todo = f.pending(keys)
        assert [k.seed for k in todo] == [6, 7, 8, 9]
        for k in todo:
            f.append(record(k.seed))
    assert canon(read_results(killed)[1]) == canon(read_results(full)[1])
    # The repaired file holds only complete lines (the half line is gone).
    assert all(json.loads(x) for x in killed.read_text().splitlines())
    assert build_report(read_results(killed)[1]) == build_report(read_results(full)[1])


def test_truncated_header_is_rewritten(tmp_path):
    p = tmp_path / "r.jsonl"
    p.write_bytes(b'{"kind": "movebench-res')          # killed while writing the header
    with ResultsFile(p, CONFIG) as f:
        assert f.repaired_truncation and f.records == {}
        f.append(record(0))
    header, recs = read_results(p)
    assert header["config_hash"] == config_hash(CONFIG) and [r.key.seed for r in recs] == [0]


def test_config_mismatch_is_refused_naming_the_difference(tmp_path):
    p = tmp_path / "r.jsonl"
    write_all(p, range(2))
    other = json.loads(json.dumps(CONFIG))
    other["velocity"]["sigma_v"] = 0.1
    with pytest.raises(ResultsConfigMismatch, match=r"differs in: velocity\.sigma_v\).*refusing to resume"):
        ResultsFile(p, other)
    # The refused open left the file untouched.
    assert len(p.read_text().splitlines()) == 3


def test_duplicate_keys_are_rejected(tmp_path):
    p = tmp_path / "r.jsonl"
    with ResultsFile(p, CONFIG) as f:
        f.append(record(1))
        with pytest.raises(DuplicateEpisodeError, match="seed=1"):
            f.append(record(1))
    # A duplicate that reached the file (two writers) is refused on reading too.
    with open(p, "a") as fh:
        fh.write(json.dumps(record(1).to_json()) + "\n")
    with pytest.raises(DuplicateEpisodeError, match="recorded twice"):
        ResultsFile(p, CONFIG)


def test_corrupt_middle_line_is_not_silently_repaired(tmp_path):
    p = tmp_path / "r.jsonl"
    write_all(p, range(3))
    lines = p.read_text().splitlines()
    lines[2] = lines[2][:10]
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(CorruptResultsError, match=r"r\.jsonl:3: not valid JSON"):
        ResultsFile(p, CONFIG)


def test_episode_that_raised_is_recorded_as_a_failure_and_can_be_retried(tmp_path):
    p = tmp_path / "r.jsonl"
    key = EpisodeKey("MoveBench-Teleport-v1", "line", "ppc_auto", 7)
    with ResultsFile(p, CONFIG) as f:
        f.append(EpisodeRecord.failed(key, RuntimeError("IK diverged"), steps=42))
        f.append(record(8))
    header, recs = read_results(p)
    bad = [r for r in recs if r.key == key][0]
    assert bad.error == "RuntimeError: IK diverged" and bad.success is False and bad.steps == 42
    with ResultsFile(p, CONFIG) as f:
        assert f.pending([key]) == []                       # default: counted, not redone
    with ResultsFile(p, CONFIG, retry_errors=True) as f:
        assert f.pending([key]) == [key]
        f.append(EpisodeRecord(key=key, success=True, steps=120))
        with pytest.raises(DuplicateEpisodeError):
            f.append(EpisodeRecord(key=key, success=True, steps=120))
    recs = read_results(p)[1]
    assert [(r.key.seed, r.success, r.error) for r in recs if r.key.env.endswith("Teleport-v1")] == [(7, True, None)]
    with pytest.raises(ValueError, match="cannot be a success"):
        EpisodeRecord(key=key, success=True, steps=1, error="boom")


def test_a_second_writer_is_refused(tmp_path):
    p = tmp_path / "r.jsonl"
    with ResultsFile(p, CONFIG):
        with pytest.raises(ResultsLockedError, match="another process"):
            ResultsFile(p, CONFIG)
    ResultsFile(p, CONFIG).close()                          # free again after close


@pytest.mark.parametrize("workers", [1, 3])
def test_final_records_do_not_depend_on_completion_order(tmp_path, workers):
    # Workers finish in any order; the single writer appends as they come.
    seeds = list(range(12))
    order = seeds if workers == 1 else random.Random(workers).sample(seeds, len(seeds))
    p = tmp_path / f"w{workers}.jsonl"
    write_all(p, order)
    ref = tmp_path / "ref.jsonl"
    write_all(ref, seeds)
    assert canon(read_results(p)[1]) == canon(read_results(ref)[1])


def test_nan_values_are_stored_as_null(tmp_path):
    p = tmp_path / "r.jsonl"
    r = record(1)
    r.min_tcp_obj_dist_m = float("nan")
    r.wrapper = {"rho": [float("nan"), 0.5]}
    with ResultsFile(p, CONFIG) as f:
        f.append(r)
    back = read_results(p)[1][0]
    assert back.min_tcp_obj_dist_m is None and back.wrapper["rho"] == [None, 0.5]


def test_code_version_of_this_checkout():
    v = code_version()
    assert re.fullmatch(r"[0-9a-f]{40}", v["git_commit"])
    assert v["git_diff_sha256"] is None or re.fullmatch(r"[0-9a-f]{64}", v["git_diff_sha256"])


def test_bad_key():
    with pytest.raises(ValueError, match="EpisodeKey.seed"):
        EpisodeKey("e", "p", "w", "3")
    with pytest.raises(ValueError, match="EpisodeKey.env"):
        EpisodeKey("", "p", "w", 3)


def test_run_config_records_the_code_version():
    cfg = run_config(policy={"name": "line"}, wrapper={"name": "open_loop", "delay_steps": 2})
    assert cfg["policy"] == {"name": "line"} and cfg["env"] == {} and cfg["code"] == code_version()
    assert config_hash(cfg) == config_hash(json.loads(json.dumps(cfg)))


def test_episode_recorder_collects_a_real_rollout(tmp_path):
    from point_world import LinePolicy, PointWorld

    from movebench.wrappers import OpenLoopWrapper

    world = PointWorld(v_obj=(0.001, 0.0, 0.0))
    w = OpenLoopWrapper(LinePolicy())
    w.reset(0)
    rec = EpisodeRecorder(EpisodeKey("MoveBench-MovingEasy-v1", "line", w.name, 0), keep_trajectory=True)
    for t in range(40):
        obs = world.snapshot(t)
        a = w.act(obs)
        if w.last_reset_tick == t and t > 0:
            rec.chunk_checked({"vmax": bool(np.abs(a[:3]).max() > 0.05), "workspace": t == 12}, reset_tick=t)
        world.step(t, a)
        rec.step(obs, a, env_step_s=0.004)
    r = rec.finish(True, w, object="cube")  # chunk resets at ticks 2, 12, 22, 32
    assert r.steps == 40 and r.policy_calls == w.policy_calls == 4
    assert r.chunks_checked == 4 and r.violations == {"reachability": 0, "joint_velocity": 0, "workspace": 1,
                                                      "vmax": 0}
    assert len(r.extra["trajectory"]["tcp"]) == 40 and r.extra["object"] == "cube"
    assert r.extra["target_speed_mps"] == pytest.approx(0.02)      # 1 mm/step at 20 Hz
    assert r.extra["target_accel_mps2"] == 0.0                       # constant velocity
    assert r.extra["violating_chunks"] == [[12, ["workspace"]]]       # attributed to its reset
    assert r.min_tcp_obj_dist_m == pytest.approx(min(np.linalg.norm(np.subtract(p, o)) for p, o in
                                                     zip(r.extra["trajectory"]["tcp"], r.extra["trajectory"]["obj"])))
    with ResultsFile(tmp_path / "r.jsonl", CONFIG) as f:
        f.append(r)
        failed = EpisodeRecorder(EpisodeKey("MoveBench-Static-v1", "line", w.name, 1)).fail(ValueError("late"), w)
        f.append(failed)
    back = read_results(tmp_path / "r.jsonl")[1]
    assert canon(back) == canon([r, failed])                        # sorted by key: MovingEasy < Static
    assert back[1].error == "ValueError: late" and back[1].success is False and back[1].steps == 0
    with pytest.raises(ValueError, match="unknown kinds"):
        rec.chunk_checked({"collision": True})


def test_target_acceleration_is_the_median_planar_rate_before_reach():
    """A constant 2 cm/s^2 along x, one reflection (vx flips: a one-tick jump), z ignored."""
    from types import SimpleNamespace

    rec = EpisodeRecorder(EpisodeKey("MoveBench-AccelMedium-v1", "line", "open_loop", 0))
    dt, a = 0.05, 0.02
    vx = [0.03 + a * dt * t for t in range(12)]
    vx[8:] = [-v for v in vx[8:]]                                    # the edge reflection at tick 8
    for v in vx:
        obs = SimpleNamespace(tcp_pos_m=np.array([0.5, 0.5, 0.3]), obj_pos_m=np.zeros(3),
                              obj_vel_reported_mps=np.array([v, 0.0, 0.7]))
        rec.step(obs, np.zeros(7), env_step_s=0.001)
    r = rec.finish(False, None)
    assert r.extra["target_accel_mps2"] == pytest.approx(a)            # the median leaves the jump out
