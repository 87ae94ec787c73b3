"""Packed results files (movebench.evaluation.packing): lossless but for trajectories, read like plain ones."""
from __future__ import annotations

import json
import lzma

import pytest

from movebench.cli.main import main
from movebench.evaluation.packing import pack_file, pack_folders
from movebench.evaluation.results import (
    CorruptResultsError,
    EpisodeKey,
    EpisodeRecord,
    ResultsFile,
    read_results,
    results_files,
)
from movebench.evaluation.runner import load_results

CONFIG = {"policy": {"spec": "scripted"}, "wrapper": {"name": "open_loop"}}


def _record(seed: int, *, success: bool = True, error: str | None = None) -> EpisodeRecord:
    key = EpisodeKey("MoveBench-Static-v1", "scripted", "open_loop", seed)
    traj = {"tcp": [[0.1 * seed, 0.0, 0.2], [0.1 * seed, 0.01, 0.19]], "obj": [[0.0, 0.0, 0.014]] * 2}
    if error is not None:
        return EpisodeRecord.failed(key, error, steps=3)
    return EpisodeRecord(key=key, success=success, steps=2, policy_calls=1, min_tcp_obj_dist_m=0.0123456789,
                         violations={"vmax": 0, "workspace": 1}, chunks_checked=2,
                         env_step_s=[0.0087654321, 0.0091234567], wrapper={"chunk_resets": 1},
                         extra={"object": "banana", "target_speed_mps": 0.0, "trajectory": traj})


def _run(folder, records, config=CONFIG, name="scripted__open_loop.jsonl"):
    folder.mkdir(parents=True, exist_ok=True)
    with ResultsFile(folder / name, config) as f:
        for r in records:
            f.append(r)
    return folder / name


def test_pack_keeps_every_field_but_the_trajectories(tmp_path):
    src = _run(tmp_path / "run", [_record(2), _record(0, success=False), _record(1)])
    dest = tmp_path / "pub" / "scripted__open_loop.jsonl.xz"
    keep = EpisodeKey("MoveBench-Static-v1", "scripted", "open_loop", 1)
    assert pack_file(src, dest, keep_trajectory=[keep]) == 3
    h0, plain = read_results(src)
    h1, packed = read_results(dest)
    assert h1 == h0
    assert [r.key.seed for r in packed] == [0, 1, 2]
    for a, b in zip(plain, packed):
        want = a.to_json()
        if a.key != keep:
            del want["extra"]["trajectory"]
        assert b.to_json() == want                # floats, timings included, exactly
    assert "trajectory" in packed[1].extra and "trajectory" not in packed[0].extra
    assert lzma.decompress(dest.read_bytes()).count(b"\n") == 4   # header + 3 records


def test_superseded_error_is_packed_once_as_its_new_record(tmp_path):
    src = tmp_path / "run" / "scripted__open_loop.jsonl"
    _run(tmp_path / "run", [_record(0, error="RuntimeError: boom")])
    with ResultsFile(src, CONFIG, retry_errors=True) as f:
        f.append(_record(0))
    pack_file(src, tmp_path / "p.jsonl.xz")
    (rec,) = read_results(tmp_path / "p.jsonl.xz")[1]
    assert rec.error is None and rec.success


def test_pack_refuses_overwrite_bad_names_and_appending(tmp_path):
    src = _run(tmp_path / "run", [_record(0)])
    dest = tmp_path / "p.jsonl.xz"
    pack_file(src, dest)
    with pytest.raises(ValueError, match="exists"):
        pack_file(src, dest)
    with pytest.raises(ValueError, match=r"\.jsonl\.xz"):
        pack_file(src, tmp_path / "p.jsonl")
    with pytest.raises(ValueError, match="packed"):
        ResultsFile(dest, CONFIG)
    (tmp_path / "bad.jsonl.xz").write_bytes(b"not lzma")
    with pytest.raises(CorruptResultsError, match="packed"):
        read_results(tmp_path / "bad.jsonl.xz")


def test_pack_folders_mirrors_variant_folders_and_checks_before_writing(tmp_path):
    study = tmp_path / "study"
    _run(study / "all", [_record(0)])
    _run(study / "none", [_record(0), _record(1)])
    out = tmp_path / "pub"
    packed = pack_folders([study], out)
    assert sorted(p.relative_to(out).as_posix() for _, p, _ in packed) == [
        "all/scripted__open_loop.jsonl.xz", "none/scripted__open_loop.jsonl.xz"]
    assert [r.key.seed for r in load_results(out / "none")[0]] == [0, 1]
    # Two runs whose files have the same name would collide: refused, nothing written.
    a, b = _run(tmp_path / "a", [_record(0)]).parent, _run(tmp_path / "b", [_record(1)]).parent
    with pytest.raises(ValueError, match="both be packed"):
        pack_folders([a, b], tmp_path / "pub2")
    assert not (tmp_path / "pub2").exists()
    # A corrupt file in the second source: refused before anything is written.
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "scripted__open_loop.jsonl").write_text('{"kind": "something else"}\n')
    with pytest.raises(CorruptResultsError):
        pack_folders([study, bad], tmp_path / "pub3")
    assert not (tmp_path / "pub3").exists()
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no results files"):
        pack_folders([tmp_path / "empty"], tmp_path / "x")
    with pytest.raises(ValueError, match="not a folder"):
        pack_folders([tmp_path / "missing"], tmp_path / "x")


def _report(folder, study=None):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "report.json").write_text(json.dumps({"episodes": 1} if study is None else {"study": study}))


def test_pack_folders_never_mixes_two_reports_records(tmp_path):
    study = tmp_path / "runs" / "latency"
    _run(study / "open_loop_d0", [_record(0)])
    _report(study, "latency")
    run = _run(tmp_path / "runs" / "more", [_record(1)]).parent
    other = tmp_path / "pub" / "latency_flow"                   # another study's published folder
    _report(other, "latency_flow")
    with pytest.raises(ValueError, match="publishes study 'latency_flow'; packing study 'latency'"):
        pack_folders([study], other)
    with pytest.raises(ValueError, match="publishes study 'latency_flow'; packing a run"):
        pack_folders([run], other)
    published_run = tmp_path / "pub" / "bc"
    _report(published_run)
    with pytest.raises(ValueError, match="publishes a run; packing study 'latency'"):
        pack_folders([study], published_run)
    (study / "report.json").unlink()
    with pytest.raises(ValueError, match="a study without report.json"):
        pack_folders([study], published_run)
    assert not list(other.glob("*/*.xz")) and not list(published_run.glob("*.xz"))
    # Beside the same study's or the same run's published records: allowed.
    _report(study, "latency")
    same = tmp_path / "pub" / "latency"
    _report(same, "latency")
    assert len(pack_folders([study], same)) == 1
    assert len(pack_folders([run], published_run)) == 1
    assert len(pack_folders([study], tmp_path / "pub" / "new")) == 1    # no report yet: a new folder
    # The same study name, another policy (the scripted and the flow latency studies): refused.
    flow = {"policy": {"spec": "bc:checkpoints/flow_movebench"}, "wrapper": {"name": "open_loop"}}
    flow_study = tmp_path / "runs" / "latency_flow_policy"
    _run(flow_study / "open_loop_d1", [_record(0)], flow)
    _report(flow_study, "latency")
    with pytest.raises(ValueError, match=r"holds records of \['scripted'\]; packing records of \['bc:"):
        pack_folders([flow_study], same)
    flow_run = _run(tmp_path / "runs" / "flow_run", [_record(2)], flow, "bc_flow__open_loop.jsonl").parent
    with pytest.raises(ValueError, match="two policies"):
        pack_folders([flow_run], published_run)
    # Two studies, or a study and a run, in one call: refused even into a fresh folder.
    lucas = tmp_path / "runs" / "lucas"
    _run(lucas / "off", [_record(0)])
    _report(lucas, "lucas")
    with pytest.raises(ValueError, match="different studies"):
        pack_folders([study, lucas], tmp_path / "pub" / "two")
    with pytest.raises(ValueError, match="a run folder and .* a study folder"):
        pack_folders([run, lucas], tmp_path / "pub" / "two")
    assert not (tmp_path / "pub" / "two").exists()
    # A report.json that is not a report: named, not taken for a run's.
    (published_run / "report.json").write_text("[1, 2]")
    with pytest.raises(ValueError, match="is not a movebench report"):
        pack_folders([flow_run], published_run)


def test_plain_and_packed_copies_of_a_run_are_refused_together(tmp_path):
    run = tmp_path / "run"
    src = _run(run, [_record(0)])
    pack_file(src, run / "scripted__open_loop.jsonl.xz")
    assert [p.name for p in results_files(run)] == ["scripted__open_loop.jsonl", "scripted__open_loop.jsonl.xz"]
    with pytest.raises(ValueError, match="in both"):
        load_results(run)


def test_cli_pack_names_the_flag_on_bad_input(tmp_path, capsys):
    with pytest.raises(SystemExit, match="--results: .* is not a folder"):
        main(["pack", "--results", str(tmp_path / "missing"), "--out", str(tmp_path / "o")])
    src = _run(tmp_path / "run", [_record(0)])
    assert main(["pack", "--results", str(src.parent), "--out", str(tmp_path / "o")]) == 0
    assert "1 episodes" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="--out: .* exists"):
        main(["pack", "--results", str(src.parent), "--out", str(tmp_path / "o")])
