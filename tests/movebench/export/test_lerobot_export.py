"""LeRobot v3.0 export of MoveBench demonstrations: layout, values, stats, errors."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from movebench.export.lerobot_v3 import (
    ACTION_NAMES,
    DATA_PATH,
    ENV_STATE_NAMES,
    FPS,
    QUANTILE_KEYS,
    STATE_NAMES,
    LeRobotExportError,
    SourceEpisode,
    export_lerobot,
    feature_stats,
    write_dataset,
)

ENVS = ["MoveBench-MovingHard-v1", "MoveBench-Static-v1"]
STAT_KEYS = ["min", "max", "mean", "std", "count", *QUANTILE_KEYS]  # lerobot's order


@pytest.fixture(scope="module")
def demo_dir(make_demo_dir):
    return make_demo_dir(ENVS)


@pytest.fixture(scope="module")
def export(demo_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("export") / "ds"
    summary = export_lerobot([demo_dir], out, repo_id="test/movebench")
    return out, summary


def _read(root: Path, rel: str) -> dict:
    return pq.read_table(root / rel).to_pydict()


def _frames(root: Path) -> dict:
    tables = [pq.read_table(p) for p in sorted((root / "data").glob("*/*.parquet"))]
    return pa.concat_tables(tables).to_pydict()


def _source_episodes(demo_dir: Path) -> list[tuple[dict, dict]]:
    """(json episode, raw h5 arrays) of every demo, in the exporter's order (files by name)."""
    out = []
    for h5_path in sorted(demo_dir.glob("*.h5")):
        meta = json.loads(h5_path.with_suffix(".json").read_text())
        with h5py.File(h5_path, "r") as f:
            for ep in meta["episodes"]:
                t = f[f"traj_{ep['episode_id']}"]
                raw = {"actions": t["actions"][:], "qpos": t["obs/agent/qpos"][:],
                       "proprio": t["obs/extra/proprio"][:], "obj_pose": t["obs/extra/obj_pose"][:],
                       "vel": t["obs/extra/obj_linear_velocity"][:]}
                out.append(({**ep, "env_id": meta["env_info"]["env_id"]}, raw))
    return out


def _expected_state(raw: dict) -> np.ndarray:
    """The 26-D state layout of docs/lerobot.md, built from the raw h5 arrays."""
    p, o = raw["proprio"].astype(np.float64), raw["obj_pose"].astype(np.float64)
    s = np.concatenate([p[:, :3], p[:, 3:6], p[:, 6:7], raw["qpos"][:, :6], o[:, :3], o[:, 3:7],
                        raw["vel"], o[:, :3] - p[:, :3]], axis=1)
    return s[:-1].astype(np.float32)  # the observation after the last action has no frame


# ------------------------------------------------------------ real demos

@pytest.mark.sim
def test_counts_indices_and_timestamps(demo_dir, export):
    root, summary = export
    src = _source_episodes(demo_dir)
    lengths = [len(raw["actions"]) for _, raw in src]
    n = sum(lengths)
    assert summary.episodes == len(src) == 4 and summary.frames == n
    fr = _frames(root)
    assert fr["index"] == list(range(n))
    eps = _read(root, "meta/episodes/chunk-000/file-000.parquet")
    assert eps["episode_index"] == [0, 1, 2, 3] and eps["length"] == lengths
    bounds = np.concatenate([[0], np.cumsum(lengths)]).tolist()
    assert eps["dataset_from_index"] == bounds[:-1] and eps["dataset_to_index"] == bounds[1:]
    assert eps["data/chunk_index"] == [0] * 4 and eps["data/file_index"] == [0] * 4
    for e, (lo, hi) in enumerate(zip(bounds[:-1], bounds[1:])):
        assert fr["episode_index"][lo:hi] == [e] * (hi - lo)
        assert fr["frame_index"][lo:hi] == list(range(hi - lo))
    ts = np.array(fr["timestamp"], dtype=np.float32)
    np.testing.assert_array_equal(ts, (np.array(fr["frame_index"]) / FPS).astype(np.float32))
    assert str(pq.read_schema(root / DATA_PATH.format(chunk_index=0, file_index=0)).field("timestamp").type) == "float"


@pytest.mark.sim
def test_actions_and_states_equal_the_h5_bit_for_bit(demo_dir, export):
    root, _ = export
    fr = _frames(root)
    eps = _read(root, "meta/episodes/chunk-000/file-000.parquet")
    for e, (_, raw) in enumerate(_source_episodes(demo_dir)):
        lo, hi = eps["dataset_from_index"][e], eps["dataset_to_index"][e]
        action = np.array(fr["action"][lo:hi], dtype=np.float32)
        state = np.array(fr["observation.state"][lo:hi], dtype=np.float32)
        env_state = np.array(fr["observation.environment_state"][lo:hi], dtype=np.float32)
        assert raw["actions"].dtype == np.float32
        np.testing.assert_array_equal(action, raw["actions"])
        np.testing.assert_array_equal(state, _expected_state(raw))
        np.testing.assert_array_equal(env_state, state[:, 13:])
        # the raw (not derived) columns round-trip exactly through float32
        np.testing.assert_array_equal(state[:, 7:13], raw["qpos"][:-1, :6])
        np.testing.assert_array_equal(state[:, 13:20], raw["obj_pose"][:-1])


@pytest.mark.sim
def test_tasks_are_the_instructions(demo_dir, export):
    root, summary = export
    src = _source_episodes(demo_dir)
    instructions = [ep["instruction"] for ep, _ in src]
    assert all(i == f"Pick up the {ep['object_name']}." for i, (ep, _) in zip(instructions, src))
    first_seen = list(dict.fromkeys(instructions))  # lerobot numbers tasks by first appearance
    tasks = pq.read_table(root / "meta/tasks.parquet")
    assert tasks.column_names == ["task_index", "__index_level_0__"]
    assert tasks["__index_level_0__"].to_pylist() == first_seen == summary.tasks
    assert tasks["task_index"].to_pylist() == list(range(len(first_seen)))
    pandas_meta = json.loads(tasks.schema.metadata[b"pandas"])
    assert pandas_meta["index_columns"] == ["__index_level_0__"]  # pd.read_parquet restores the task index
    eps = _read(root, "meta/episodes/chunk-000/file-000.parquet")
    assert eps["tasks"] == [[i] for i in instructions]
    fr = _frames(root)
    for e, instr in enumerate(instructions):
        lo, hi = eps["dataset_from_index"][e], eps["dataset_to_index"][e]
        assert set(fr["task_index"][lo:hi]) == {first_seen.index(instr)}
    source = json.loads((root / "meta/movebench_source.json").read_text())
    assert [s["seed"] for s in source["episodes"]] == [ep["episode_seed"] for ep, _ in src]
    assert [s["env_id"] for s in source["episodes"]] == [ep["env_id"] for ep, _ in src]
    assert source["repo_id"] == "test/movebench"


@pytest.mark.sim
def test_info_json(export, make_env):
    root, summary = export
    info = json.loads((root / "meta/info.json").read_text())
    assert list(info) == ["codebase_version", "robot_type", "total_episodes", "total_frames", "total_tasks",
                          "chunks_size", "data_files_size_in_mb", "video_files_size_in_mb", "fps", "splits",
                          "data_path", "video_path", "features"]
    assert info["codebase_version"] == "v3.0" and info["robot_type"] == "xarm6"
    assert info["fps"] == FPS == make_env(ENVS[0]).unwrapped.control_freq == 20
    assert (info["total_episodes"], info["total_frames"], info["total_tasks"]) == (
        summary.episodes, summary.frames, len(summary.tasks))
    assert info["splits"] == {"train": "0:4"} and info["video_path"] is None
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert (info["chunks_size"], info["data_files_size_in_mb"]) == (1000, 100)
    f = info["features"]
    assert list(f) == ["observation.state", "observation.environment_state", "action",
                       "timestamp", "frame_index", "episode_index", "index", "task_index"]
    assert f["observation.state"] == {"dtype": "float32", "shape": [26], "names": STATE_NAMES}
    assert f["observation.environment_state"] == {"dtype": "float32", "shape": [13], "names": ENV_STATE_NAMES}
    assert f["action"] == {"dtype": "float32", "shape": [7], "names": ACTION_NAMES}
    assert STATE_NAMES[:3] == ["tcp_pos_m.x", "tcp_pos_m.y", "tcp_pos_m.z"] and ENV_STATE_NAMES[0] == "obj_pos_m.x"
    assert len(set(STATE_NAMES)) == 26
    for k in ("timestamp", "frame_index", "episode_index", "index", "task_index"):
        assert f[k]["shape"] == [1] and f[k]["names"] is None
    schema = pq.read_schema(root / DATA_PATH.format(chunk_index=0, file_index=0))
    assert schema.names == list(f)
    for key in ("observation.state", "observation.environment_state", "action"):
        t = schema.field(key).type  # datasets' List(Value("float32"), length=D)
        assert pa.types.is_fixed_size_list(t) and t.list_size == f[key]["shape"][0] and t.value_type == pa.float32()


@pytest.mark.sim
def test_stats_equal_numpy_over_the_data(export):
    root, _ = export
    fr = _frames(root)
    stats = json.loads((root / "meta/stats.json").read_text())
    eps = _read(root, "meta/episodes/chunk-000/file-000.parquet")
    assert list(stats) == list(fr)
    for key, values in fr.items():
        x = np.array(values)
        x2 = x.reshape(len(x), -1)
        assert list(stats[key]) == STAT_KEYS
        np.testing.assert_array_equal(stats[key]["min"], x2.min(0))
        np.testing.assert_array_equal(stats[key]["max"], x2.max(0))
        np.testing.assert_allclose(stats[key]["mean"], x2.astype(np.float64).mean(0), rtol=1e-14, atol=0)
        np.testing.assert_allclose(stats[key]["std"], x2.astype(np.float64).std(0), rtol=1e-12, atol=1e-18)
        np.testing.assert_allclose(stats[key]["q50"], np.median(x2.astype(np.float64), 0), rtol=1e-14)
        assert stats[key]["count"] == [len(x)]
        for e in range(len(eps["episode_index"])):
            lo, hi = eps["dataset_from_index"][e], eps["dataset_to_index"][e]
            np.testing.assert_array_equal(eps[f"stats/{key}/min"][e], x2[lo:hi].min(0))
            np.testing.assert_array_equal(eps[f"stats/{key}/max"][e], x2[lo:hi].max(0))
            np.testing.assert_allclose(eps[f"stats/{key}/mean"][e], x2[lo:hi].astype(np.float64).mean(0),
                                       rtol=1e-14, atol=0)
            assert eps[f"stats/{key}/count"][e] == [hi - lo]


@pytest.mark.sim
def test_reexport_is_byte_identical_and_overwrite(demo_dir, export, tmp_path):
    root, _ = export
    again = tmp_path / "again"
    export_lerobot([demo_dir], again, repo_id="test/movebench")
    files = sorted(p.relative_to(root) for p in root.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(again) for p in again.rglob("*") if p.is_file())
    assert len(files) == 6
    for rel in files:
        assert (root / rel).read_bytes() == (again / rel).read_bytes(), rel
    with pytest.raises(LeRobotExportError, match="already holds a LeRobot dataset.*--overwrite"):
        export_lerobot([demo_dir], again)
    one = demo_dir / f"{ENVS[1]}.h5"
    s = export_lerobot([one], again, overwrite=True)
    assert s.episodes == 2 and json.loads((again / "meta/info.json").read_text())["total_episodes"] == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["again"]  # no temp or replaced folder left


@pytest.mark.sim
def test_data_file_rollover_keeps_episodes_whole(demo_dir, tmp_path):
    out = tmp_path / "roll"
    s = export_lerobot([demo_dir], out, data_files_size_in_mb=1e-9, chunks_size=2)
    # every episode overflows the tiny limit: one file each, two files per chunk folder
    assert [str(p) for p in s.data_files] == ["data/chunk-000/file-000.parquet", "data/chunk-000/file-001.parquet",
                                              "data/chunk-001/file-000.parquet", "data/chunk-001/file-001.parquet"]
    eps = _read(out, "meta/episodes/chunk-000/file-000.parquet")
    for e in range(4):
        where = dict(chunk_index=eps["data/chunk_index"][e], file_index=eps["data/file_index"][e])
        rows = _read(out, DATA_PATH.format(**where))
        assert rows["index"] == list(range(eps["dataset_from_index"][e], eps["dataset_to_index"][e]))


# -------------------------------------------------------------- bad input

@pytest.mark.sim
def test_bad_input_is_refused_and_leaves_nothing(demo_dir, tmp_path):
    out = tmp_path / "out"
    with pytest.raises(LeRobotExportError, match="neither a trajectory file nor a folder"):
        export_lerobot([tmp_path / "missing.h5"], out)
    txt = tmp_path / "notes.txt"
    txt.write_text("x")
    with pytest.raises(LeRobotExportError, match=r"not a ManiSkill trajectory file \(\*\.h5\)"):
        export_lerobot([txt], out)
    lone = tmp_path / "lone.h5"
    shutil.copy(demo_dir / f"{ENVS[0]}.h5", lone)
    with pytest.raises(LeRobotExportError, match="no ManiSkill metadata lone.json"):
        export_lerobot([lone], out)
    meta = json.loads((demo_dir / f"{ENVS[0]}.json").read_text())
    meta["env_info"]["env_id"] = "PickCube-v1"
    lone.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(LeRobotExportError, match="'PickCube-v1', not of a MoveBench environment"):
        export_lerobot([lone], out)
    lone.with_suffix(".json").write_text(json.dumps({"episodes": 3}))
    with pytest.raises(LeRobotExportError, match="not ManiSkill trajectory metadata"):
        export_lerobot([lone], out)
    fake = tmp_path / "fake.h5"
    fake.write_bytes(b"not hdf5")
    shutil.copy(demo_dir / f"{ENVS[0]}.json", fake.with_suffix(".json"))
    with pytest.raises(LeRobotExportError, match="not an HDF5 file"):
        export_lerobot([fake], out)
    # episodes without instructions (a plain RecordEpisode file, not `movebench demos`)
    bare = tmp_path / "bare.h5"
    shutil.copy(demo_dir / f"{ENVS[0]}.h5", bare)
    meta = json.loads((demo_dir / f"{ENVS[0]}.json").read_text())
    for ep in meta["episodes"]:
        del ep["instruction"]
    bare.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(LeRobotExportError, match="has no instruction"):
        export_lerobot([bare], out)
    assert not out.exists()
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "thesis.tex").write_text("keep me")
    with pytest.raises(LeRobotExportError, match="not empty and holds no LeRobot dataset"):
        export_lerobot([demo_dir], busy, overwrite=True)
    assert [p.name for p in busy.iterdir()] == ["thesis.tex"]
    with pytest.raises(LeRobotExportError, match="data_files_size_in_mb"):
        export_lerobot([demo_dir], out, data_files_size_in_mb=0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bare.h5", "bare.json", "busy", "fake.h5", "fake.json",
                                                          "lone.h5", "lone.json", "notes.txt"]


@pytest.mark.sim
def test_cli(demo_dir, tmp_path, capsys):
    from movebench.cli import main

    out = tmp_path / "cli"
    assert main(["export-lerobot", "--demos", str(demo_dir / f"{ENVS[0]}.h5"), str(demo_dir / f"{ENVS[1]}.h5"),
                 "--out", str(out), "--repo-id", "me/mb"]) == 0
    printed = capsys.readouterr().out
    assert "4 episodes" in printed and "LeRobotDataset('me/mb'" in printed
    with pytest.raises(SystemExit, match="already holds a LeRobot dataset"):
        main(["export-lerobot", "--demos", str(demo_dir), "--out", str(out)])
    assert main(["export-lerobot", "--demos", str(demo_dir), "--out", str(out), "--overwrite"]) == 0


@pytest.mark.sim
def test_loads_with_lerobot(export):
    lerobot_dataset = pytest.importorskip(
        "lerobot.datasets.lerobot_dataset",
        reason="lerobot not installed in this environment (it would replace torch, docs/lerobot.md); "
               "the export was checked against lerobot 0.4.4 in a separate venv, see the docs")
    root, summary = export
    ds = lerobot_dataset.LeRobotDataset("test/movebench", root=root, delta_timestamps={"action": [0.0, 0.05]})
    assert len(ds) == summary.frames and ds.num_episodes == summary.episodes and ds.fps == FPS
    fr = _frames(root)
    item = ds[3]
    np.testing.assert_array_equal(item["observation.state"].numpy(), np.array(fr["observation.state"][3], np.float32))
    np.testing.assert_array_equal(item["action"].numpy(), np.array(fr["action"][3:5], np.float32))
    assert item["task"] == summary.tasks[fr["task_index"][3]]


# ------------------------------------------------------ synthetic episodes

def _synthetic(lengths: list[int], seed: int) -> list[SourceEpisode]:
    rng = np.random.default_rng(seed)
    return [SourceEpisode(Path(f"src{i % 2}.h5"), "MoveBench-Static-v1", i, 10_000 + i, f"Pick up the thing {i % 3}.",
                          rng.normal(size=(T, 26)).astype(np.float32), rng.normal(size=(T, 7)).astype(np.float32))
            for i, T in enumerate(lengths)]


@settings(max_examples=15, deadline=None)
@given(lengths=st.lists(st.integers(1, 40), min_size=1, max_size=8), limit_kb=st.sampled_from([0.001, 4, 12, 1e5]),
       chunks_size=st.integers(1, 3))
def test_layout_invariants_over_rollover(tmp_path_factory, lengths, limit_kb, chunks_size):
    root = tmp_path_factory.mktemp("syn")
    eps = _synthetic(lengths, seed=len(lengths))
    s = write_dataset(root, eps, repo_id="t/syn", data_files_size_in_mb=limit_kb / 1024, chunks_size=chunks_size)
    meta = _read(root, "meta/episodes/chunk-000/file-000.parquet")
    assert s.frames == sum(lengths) and meta["length"] == lengths
    seen = []
    for rel in s.data_files:  # files in write order hold the frames in order, episodes whole
        rows = _read(root, str(rel))
        seen += rows["index"]
        c, f = int(rel.parent.name[6:]), int(rel.stem[5:])
        assert f < chunks_size
        in_file = [e for e in range(len(eps)) if (meta["data/chunk_index"][e], meta["data/file_index"][e]) == (c, f)]
        assert in_file and sorted(set(rows["episode_index"])) == in_file
    assert seen == list(range(sum(lengths)))
    for e, ep in enumerate(eps):
        where = dict(chunk_index=meta["data/chunk_index"][e], file_index=meta["data/file_index"][e])
        rows = _read(root, DATA_PATH.format(**where))
        sel = [i for i, x in enumerate(rows["episode_index"]) if x == e]
        np.testing.assert_array_equal(np.array([rows["action"][i] for i in sel], np.float32), ep.action)
        assert [rows["frame_index"][i] for i in sel] == list(range(len(ep.action)))


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 60), st.integers(1, 5), st.integers(0, 2**31))
def test_feature_stats_match_numpy(n, d, seed):
    x = np.random.default_rng(seed).normal(size=(n, d)).astype(np.float32)
    s = feature_stats(x)
    assert list(s) == STAT_KEYS
    np.testing.assert_array_equal(s["min"], x.min(0))
    np.testing.assert_array_equal(s["max"], x.max(0))
    np.testing.assert_array_equal(s["mean"], x.astype(np.float64).mean(0))
    np.testing.assert_array_equal(s["std"], x.astype(np.float64).std(0))
    np.testing.assert_array_equal(s["count"], [n])
    qs = np.stack([s[k] for k in QUANTILE_KEYS])
    assert np.all(np.diff(qs, axis=0) >= 0) and np.all(qs[0] >= s["min"]) and np.all(qs[-1] <= s["max"])
    # a constant column has std exactly 0 (lerobot's float32 sqrt(E[x^2] - E[x]^2) need not)
    assert feature_stats(np.full((n, 2), 0.7, np.float32))["std"].tolist() == [0.0, 0.0]
    assert feature_stats(np.arange(n))["min"].dtype == np.int64  # integer columns keep integer min/max
    with pytest.raises(ValueError, match=r"expected shape \(N >= 1,\)"):
        feature_stats(np.zeros((0, 3)))


def test_feature_stats_closed_form_values():
    # 0..100: every linear quantile q is 100 q exactly; std (ddof 0) = sqrt((101^2 - 1) / 12)
    s = feature_stats(np.arange(101, dtype=np.float32)[:, None])
    assert s["min"].tolist() == [0.0] and s["max"].tolist() == [100.0] and s["count"].tolist() == [101]
    assert s["mean"].tolist() == [50.0]
    np.testing.assert_allclose(s["std"], [np.sqrt((101**2 - 1) / 12)], rtol=1e-12)
    for key in QUANTILE_KEYS:
        assert s[key].tolist() == [float(int(key[1:]))], key


@pytest.mark.sim
def test_a_failed_replace_puts_the_old_dataset_back(demo_dir, tmp_path, monkeypatch):
    out = tmp_path / "ds"
    export_lerobot([demo_dir / f"{ENVS[1]}.h5"], out)
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    real_rename = Path.rename

    def rename(self, target):
        if self.name.startswith(".ds.export-"):
            raise OSError("simulated: the new dataset cannot be moved into place")
        return real_rename(self, target)

    monkeypatch.setattr(Path, "rename", rename)
    with pytest.raises(OSError, match="simulated"):
        export_lerobot([demo_dir], out, overwrite=True)
    assert {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]  # no temp or replaced folder left
