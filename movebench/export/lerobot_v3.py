"""Export MoveBench demonstrations to one LeRobot dataset, format v3.0 (SPEC §10).

    movebench export-lerobot --demos demos/ --out lerobot/movebench_all --repo-id me/movebench_all

reads the merged trajectory files that ``movebench demos`` writes (ManiSkill
``RecordEpisode`` ``.h5`` + ``.json``, :func:`movebench.policies.training.load_episodes`, the same
reader behaviour cloning uses) and writes the layout that lerobot's
``LeRobotDataset`` records (lerobot 0.4.4, ``src/lerobot/datasets/``)::

    meta/info.json                         codebase_version "v3.0", fps, totals, features
    meta/stats.json                        per-feature min/max/mean/std/count/q01..q99
    meta/tasks.parquet                     task string (pandas index) -> task_index
    meta/episodes/chunk-000/file-000.parquet  one row per episode (indices, tasks, stats/*)
    data/chunk-{c:03d}/file-{f:03d}.parquet    one row per frame, one row group per episode
    meta/movebench_source.json             provenance (not read by lerobot): env, seed, file

Frames
    Frame ``t`` of an episode pairs the observation before action ``t`` with action
    ``t`` (LeRobot's convention); the observation after the last action (the lifted
    object) has no action and is not exported, so an episode of ``T`` actions gives
    ``T`` frames. ``timestamp = frame_index / fps`` with ``fps = 20`` (the control
    rate, SPEC §3). ``observation.state`` is :meth:`Snapshot.state_vector` (26-D),
    ``observation.environment_state`` its object block (the last 13 values), so the
    adapter :mod:`movebench.policies.lerobot_` reads a policy trained on the export
    with its defaults. Values are float32 (LeRobot's dtype; the recorded ``.h5`` is
    float32 too, so nothing is rounded except ``obj_rel_tcp_m``, a float64
    difference of two float32 vectors).

Statistics
    Same keys, shapes and JSON layout as lerobot writes (``compute_stats.py``), but
    computed exactly with NumPy in float64 over the frames: lerobot estimates
    quantiles from 5000-bin histograms, takes the std as ``sqrt(E[x^2] - E[x]^2)``
    in the data's float32, and averages per-episode quantiles for the dataset's;
    here every figure (per episode and for the whole set) is ``np.min``,
    ``np.max``, ``np.mean``, ``np.std`` (ddof 0) and ``np.quantile`` (linear) of
    the exported values.

Writing is atomic: everything goes to a hidden sibling folder that is renamed onto
``--out`` at the end, so a failed export leaves no half-written dataset.
"""
from __future__ import annotations

import json
import os
import shutil
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from movebench.envs.constants import ENV_IDS
from movebench.policies.base import STATE_DIM, STATE_LAYOUT

CODEBASE_VERSION = "v3.0"
"""``meta/info.json`` ``codebase_version`` lerobot >= 0.4 reads."""
FPS = 20
"""Frames per second = MoveBench's control rate (env ``control_freq``, SPEC §3)."""
ROBOT_TYPE = "xarm6"
CHUNKS_SIZE = 1000
"""Files per ``chunk-NNN`` folder (lerobot ``DEFAULT_CHUNK_SIZE``)."""
DATA_FILES_SIZE_IN_MB = 100
"""A data file is closed before it would reach this size (lerobot ``DEFAULT_DATA_FILE_SIZE_IN_MB``)."""
VIDEO_FILES_SIZE_IN_MB = 200
"""Recorded in ``info.json`` as lerobot does (``DEFAULT_VIDEO_FILE_SIZE_IN_MB``); no video is written."""

CHUNK_FILE_PATTERN = "chunk-{chunk_index:03d}/file-{file_index:03d}"
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"
EPISODES_PATH = "meta/episodes/" + CHUNK_FILE_PATTERN + ".parquet"
DATA_PATH = "data/" + CHUNK_FILE_PATTERN + ".parquet"
SOURCE_PATH = "meta/movebench_source.json"

QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
"""lerobot's ``DEFAULT_QUANTILES``; stored as ``q01`` .. ``q99``."""
QUANTILE_KEYS = tuple(f"q{int(q * 100):02d}" for q in QUANTILES)

ENV_STATE_BLOCKS = ("obj_pos_m", "obj_quat_wxyz", "obj_vel_reported_mps", "obj_rel_tcp_m")
"""``observation.environment_state``: the adapter's default object block (docs/lerobot.md)."""
ENV_STATE_SLICE = slice(STATE_LAYOUT[ENV_STATE_BLOCKS[0]].start, STATE_DIM)

_AXES = {
    "tcp_pos_m": "xyz", "tcp_axis_angle_rad": "xyz", "qpos_rad": None, "obj_pos_m": "xyz",
    "obj_quat_wxyz": "wxyz", "obj_vel_reported_mps": "xyz", "obj_rel_tcp_m": "xyz",
}


def _element_names(block: str) -> list[str]:
    s = STATE_LAYOUT[block]
    n = s.stop - s.start
    if n == 1:
        return [block]
    if block == "qpos_rad":
        return [f"qpos_rad.joint{i + 1}" for i in range(n)]
    return [f"{block}.{a}" for a in _AXES[block]]


STATE_NAMES: list[str] = [name for block in STATE_LAYOUT for name in _element_names(block)]
"""One name per ``observation.state`` value, in :data:`STATE_LAYOUT` order (26)."""
ENV_STATE_NAMES: list[str] = STATE_NAMES[ENV_STATE_SLICE]
ACTION_NAMES = ["delta_x_m", "delta_y_m", "delta_z_m",
                "delta_axis_angle_x_rad", "delta_axis_angle_y_rad", "delta_axis_angle_z_rad",
                "gripper_open_pos1_closed_neg1"]
"""``action`` columns: TCP translation (m/step, world frame), axis-angle delta (rad/step), gripper."""

DEFAULT_FEATURES: dict[str, dict[str, Any]] = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}
"""lerobot's ``DEFAULT_FEATURES``, appended to every dataset's features."""


class LeRobotExportError(ValueError):
    """Bad input to the exporter: a missing or foreign file, or an occupied output folder."""


def dataset_features() -> dict[str, dict[str, Any]]:
    """The ``features`` entry of ``meta/info.json`` (key order = column order)."""
    return {
        "observation.state": {"dtype": "float32", "shape": [STATE_DIM], "names": STATE_NAMES},
        "observation.environment_state": {"dtype": "float32", "shape": [len(ENV_STATE_NAMES)],
                                          "names": ENV_STATE_NAMES},
        "action": {"dtype": "float32", "shape": [len(ACTION_NAMES)], "names": ACTION_NAMES},
        **{k: dict(v) for k, v in DEFAULT_FEATURES.items()},
    }


# ------------------------------------------------------------------ reading

@dataclass(frozen=True)
class SourceEpisode:
    """One demonstration as exported: where it came from and its frames."""

    source_file: Path
    env_id: str
    episode_id: int
    seed: int
    task: str
    state: np.ndarray
    """(T, 26) float32: the observations before each action."""
    action: np.ndarray
    """(T, 7) float32."""


def _check_demo_file(h5_path: Path) -> None:
    """Refuse, with a reason, a path that is not a ``movebench demos`` trajectory file."""
    from movebench.robot.agent import XARM6_UID  # function-level: the agent module imports ManiSkill

    if h5_path.suffix != ".h5":
        raise LeRobotExportError(f"--demos: {h5_path} is not a ManiSkill trajectory file (*.h5)")
    meta_path = h5_path.with_suffix(".json")
    if not meta_path.is_file():
        raise LeRobotExportError(f"--demos: {h5_path} has no ManiSkill metadata {meta_path.name} beside it")
    try:
        meta = json.loads(meta_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise LeRobotExportError(f"--demos: {meta_path} is not JSON ({e})") from None
    if not isinstance(meta, dict) or not isinstance(meta.get("episodes"), list) or "env_info" not in meta:
        raise LeRobotExportError(f"--demos: {meta_path} is not ManiSkill trajectory metadata "
                                 f"(needs 'env_info' and an 'episodes' list)")
    env_id = meta["env_info"].get("env_id")
    if env_id not in ENV_IDS:
        raise LeRobotExportError(f"--demos: {h5_path} holds episodes of {env_id!r}, not of a MoveBench "
                                 f"environment {list(ENV_IDS)}")
    robot = meta["env_info"].get("env_kwargs", {}).get("robot_uids", XARM6_UID)
    if robot != XARM6_UID:
        raise LeRobotExportError(f"--demos: {h5_path} was recorded with robot {robot!r}; the export "
                                 f"declares robot_type {ROBOT_TYPE!r} ({XARM6_UID})")
    import h5py

    if not h5py.is_hdf5(h5_path):
        raise LeRobotExportError(f"--demos: {h5_path} is not an HDF5 file")


def read_demos(paths: Iterable[str | os.PathLike]) -> list[SourceEpisode]:
    """Every successful episode of the demo files (or folders) in ``paths``, in order.

    Folders contribute their top-level ``*.h5`` (the merged per-environment sets) in
    name order, files are taken in the order given, episodes in their ``.json``
    order. Reading is :func:`movebench.policies.training.load_episodes`.

    Raises
    ------
    LeRobotExportError
        A path that does not exist, is not a MoveBench demonstration file, or holds
        no successful episode with ``state_dict`` observations and an instruction.
    """
    from movebench.policies.training import demo_files, load_episodes  # function-level: torch

    paths = list(paths)
    if not paths:
        raise LeRobotExportError("--demos: no demonstration file or folder given")
    try:
        files = demo_files(paths)
    except ValueError as e:
        raise LeRobotExportError(str(e)) from None
    out: list[SourceEpisode] = []
    for h5_path in files:
        _check_demo_file(h5_path)
        try:
            episodes = load_episodes([h5_path])
        except ValueError as e:
            raise LeRobotExportError(f"--demos: {h5_path}: {e}") from None
        for ep in episodes:
            action = ep.actions.astype(np.float32)
            if action.ndim != 2 or action.shape[1] != len(ACTION_NAMES) or not np.all(np.isfinite(action)):
                raise LeRobotExportError(f"--demos: {h5_path} traj_{ep.episode_id}: expected finite "
                                         f"(T, 7) actions, got shape {action.shape}")
            out.append(SourceEpisode(
                source_file=h5_path, env_id=ep.env_id, episode_id=ep.episode_id, seed=ep.seed,
                task=ep.instruction, state=ep.states[:-1].astype(np.float32), action=action))
    return out


# --------------------------------------------------------------- statistics

def feature_stats(values: np.ndarray) -> dict[str, np.ndarray]:
    """lerobot's per-feature statistics of ``values`` ``(N,)`` or ``(N, D)``, exactly.

    Returns ``min``, ``max`` (the values' dtype), ``mean``, ``std`` (float64, ddof 0),
    ``count`` (``[N]``) and ``q01 .. q99`` (``np.quantile``, linear), each of shape
    ``(D,)`` (``(1,)`` for a scalar feature), in lerobot's key order.
    """
    a = np.asarray(values)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or len(a) == 0:
        raise ValueError(f"values: expected shape (N >= 1,) or (N >= 1, D), got {np.shape(values)}")
    x = a.astype(np.float64)
    stats = {"min": a.min(axis=0), "max": a.max(axis=0), "mean": x.mean(axis=0), "std": x.std(axis=0),
             "count": np.array([len(a)], dtype=np.int64)}
    for key, q in zip(QUANTILE_KEYS, np.quantile(x, QUANTILES, axis=0)):
        stats[key] = q
    return stats


def _json_stats(stats: dict[str, dict[str, np.ndarray]]) -> dict[str, dict[str, list]]:
    return {k: {s: v.tolist() for s, v in ft.items()} for k, ft in stats.items()}


# ------------------------------------------------------------------ writing

def _columns(ep: SourceEpisode, episode_index: int, first_index: int, task_index: int) -> dict[str, np.ndarray]:
    T = len(ep.action)
    frame_index = np.arange(T, dtype=np.int64)
    return {
        "observation.state": ep.state,
        "observation.environment_state": np.ascontiguousarray(ep.state[:, ENV_STATE_SLICE]),
        "action": ep.action,
        # lerobot records float(frame_index / fps) into a float32 column
        "timestamp": (frame_index / FPS).astype(np.float32),
        "frame_index": frame_index,
        "episode_index": np.full(T, episode_index, dtype=np.int64),
        "index": np.arange(first_index, first_index + T, dtype=np.int64),
        "task_index": np.full(T, task_index, dtype=np.int64),
    }


def _hf_features_json(features: dict[str, dict[str, Any]]) -> bytes:
    """The ``huggingface`` schema metadata ``datasets`` (4.x) attaches to the data files.

    lerobot writes frames through ``datasets.Dataset``; its loader passes the features
    itself, so this is for other readers (``datasets.load_dataset("parquet", ...)``).
    """
    hf = {}
    for key, ft in features.items():
        value = {"dtype": ft["dtype"], "_type": "Value"}
        hf[key] = value if ft["shape"] == [1] else {"feature": value, "length": ft["shape"][0], "_type": "List"}
    return json.dumps({"info": {"features": hf}}).encode()


def _data_schema(features: dict[str, dict[str, Any]]):
    import pyarrow as pa

    fields = []
    for key, ft in features.items():
        t = pa.from_numpy_dtype(np.dtype(ft["dtype"]))
        fields.append(pa.field(key, t if ft["shape"] == [1] else pa.list_(t, ft["shape"][0])))
    return pa.schema(fields, metadata={"huggingface": _hf_features_json(features)})


def _table(columns: dict[str, np.ndarray], schema):
    import pyarrow as pa

    arrays = []
    for field in schema:
        v = columns[field.name]
        if pa.types.is_fixed_size_list(field.type):
            arrays.append(pa.FixedSizeListArray.from_arrays(pa.array(v.reshape(-1), field.type.value_type),
                                                            field.type.list_size))
        else:
            arrays.append(pa.array(v, field.type))
    return pa.Table.from_arrays(arrays, schema=schema)


def _next_file(chunk_index: int, file_index: int, chunks_size: int) -> tuple[int, int]:
    """lerobot's ``update_chunk_file_indices``."""
    return (chunk_index + 1, 0) if file_index == chunks_size - 1 else (chunk_index, file_index + 1)


class _DataWriter:
    """Frames to ``data/chunk-*/file-*.parquet``, one row group per episode.

    A new file starts when the current one plus the new episode, estimated at the
    current file's bytes per frame, would reach ``size_limit_mb`` (lerobot's
    ``_save_episode_data`` rule, with bytes written instead of ``stat`` of a file
    that is still open).
    """

    def __init__(self, root: Path, schema, size_limit_mb: float, chunks_size: int) -> None:
        self.root, self.schema, self.size_limit_mb, self.chunks_size = root, schema, size_limit_mb, chunks_size
        self.chunk_index = self.file_index = 0
        self.frames_in_file = 0
        self.sink = self.writer = None
        self.paths: list[Path] = []

    def _open(self) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        path = self.root / DATA_PATH.format(chunk_index=self.chunk_index, file_index=self.file_index)
        path.parent.mkdir(parents=True, exist_ok=True)
        self.sink = pa.OSFile(str(path), "wb")
        self.writer = pq.ParquetWriter(self.sink, self.schema, compression="snappy", use_dictionary=True)
        self.paths.append(path)
        self.frames_in_file = 0

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.sink.close()
            self.writer = self.sink = None

    def write(self, table) -> tuple[int, int]:
        """Write one episode; return its ``(chunk_index, file_index)``."""
        if self.writer is not None and self.frames_in_file > 0:
            size_mb = self.sink.tell() / 1024**2
            per_frame_mb = size_mb / self.frames_in_file
            if size_mb + per_frame_mb * table.num_rows >= self.size_limit_mb:
                self.close()
                self.chunk_index, self.file_index = _next_file(self.chunk_index, self.file_index, self.chunks_size)
        if self.writer is None:
            self._open()
        self.writer.write_table(table)
        self.frames_in_file += table.num_rows
        return self.chunk_index, self.file_index


def _write_tasks(path: Path, tasks: Sequence[str]) -> None:
    """``meta/tasks.parquet`` as ``pandas.DataFrame({"task_index": ...}, index=tasks).to_parquet``.

    lerobot reads it with ``pd.read_parquet`` and looks tasks up by the index
    (``tasks.iloc[task_index].name``), so the pandas metadata that restores the
    string index is part of the format.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    pandas_meta = {
        "index_columns": ["__index_level_0__"],
        "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "object",
                            "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64",
             "metadata": None},
            {"name": None, "field_name": "__index_level_0__", "pandas_type": "unicode", "numpy_type": "object",
             "metadata": None},
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.3.3",  # what pandas 2.x writes; pandas 3 reads it as well (checked)
    }
    schema = pa.schema([pa.field("task_index", pa.int64()), pa.field("__index_level_0__", pa.string())],
                       metadata={"pandas": json.dumps(pandas_meta)})
    table = pa.Table.from_arrays([pa.array(np.arange(len(tasks), dtype=np.int64)), pa.array(list(tasks))],
                                 schema=schema)
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)


def _write_episodes(path: Path, rows: list[dict[str, Any]]) -> None:
    """``meta/episodes/chunk-000/file-000.parquet``: columns in lerobot's order, types as it infers them."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    columns = {k: [r[k] for r in rows] for k in rows[0]}
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_pydict(columns), path, compression="snappy", use_dictionary=True)


def _write_json(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as fh:  # lerobot's write_json
        json.dump(data, fh, indent=4, ensure_ascii=False)


@dataclass(frozen=True)
class ExportSummary:
    """What :func:`export_lerobot` wrote."""

    out_dir: Path
    repo_id: str
    episodes: int
    frames: int
    tasks: list[str]
    data_files: list[Path]
    """Relative to ``out_dir``."""


def write_dataset(root: Path, episodes: Sequence[SourceEpisode], *, repo_id: str,
                  data_files_size_in_mb: float = DATA_FILES_SIZE_IN_MB,
                  chunks_size: int = CHUNKS_SIZE) -> ExportSummary:
    """Write ``episodes`` as a LeRobot v3.0 dataset into the empty or new folder ``root``."""
    features = dataset_features()
    schema = _data_schema(features)
    task_index: dict[str, int] = {}
    for ep in episodes:  # lerobot numbers tasks in order of first appearance
        task_index.setdefault(ep.task, len(task_index))

    writer = _DataWriter(root, schema, data_files_size_in_mb, chunks_size)
    rows, sources, all_columns = [], [], []
    frames = 0
    try:
        for i, ep in enumerate(episodes):
            cols = _columns(ep, i, frames, task_index[ep.task])
            chunk, file = writer.write(_table(cols, schema))
            T = len(ep.action)
            row = {"episode_index": i, "tasks": [ep.task], "length": T,
                   "data/chunk_index": chunk, "data/file_index": file,
                   "dataset_from_index": frames, "dataset_to_index": frames + T}
            for key, col in cols.items():
                for stat, v in feature_stats(col).items():
                    row[f"stats/{key}/{stat}"] = v.tolist()
            row["meta/episodes/chunk_index"] = 0
            row["meta/episodes/file_index"] = 0
            rows.append(row)
            sources.append({"episode_index": i, "env_id": ep.env_id, "source_file": ep.source_file.name,
                            "source_episode_id": ep.episode_id, "seed": ep.seed, "task": ep.task})
            all_columns.append(cols)
            frames += T
    finally:
        writer.close()

    _write_episodes(root / EPISODES_PATH.format(chunk_index=0, file_index=0), rows)
    _write_tasks(root / TASKS_PATH, list(task_index))
    stats = {key: feature_stats(np.concatenate([c[key] for c in all_columns])) for key in features}
    _write_json(root / STATS_PATH, _json_stats(stats))
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": ROBOT_TYPE,
        "total_episodes": len(episodes),
        "total_frames": frames,
        "total_tasks": len(task_index),
        "chunks_size": chunks_size,
        "data_files_size_in_mb": data_files_size_in_mb,
        "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB,
        "fps": FPS,
        "splits": {"train": f"0:{len(episodes)}"},
        "data_path": DATA_PATH,
        "video_path": None,
        "features": features,
    }
    _write_json(root / INFO_PATH, info)
    _write_json(root / SOURCE_PATH, {"repo_id": repo_id, "exporter": "movebench.export.lerobot_v3",
                                     "episodes": sources})
    return ExportSummary(root, repo_id, len(episodes), frames, list(task_index),
                         [p.relative_to(root) for p in writer.paths])


def _is_dataset(path: Path) -> bool:
    return (path / INFO_PATH).is_file()


def export_lerobot(demos: Iterable[str | os.PathLike], out_dir: str | os.PathLike, *,
                   repo_id: str | None = None, overwrite: bool = False,
                   data_files_size_in_mb: float = DATA_FILES_SIZE_IN_MB,
                   chunks_size: int = CHUNKS_SIZE) -> ExportSummary:
    """Export MoveBench demonstration files to one LeRobot v3.0 dataset at ``out_dir``.

    Parameters
    ----------
    demos:
        Merged demo files (``MoveBench-<X>-v1.h5``, ``.json`` beside) or folders of them.
    out_dir:
        Dataset root: absent, an empty folder, or (with ``overwrite``) an existing
        LeRobot dataset, which is replaced. Load it with
        ``LeRobotDataset(repo_id, root=out_dir)``.
    repo_id:
        Name recorded in ``meta/movebench_source.json`` (default ``movebench/<out_dir name>``);
        LeRobot itself only uses it to name the dataset when pushing to a hub.
    data_files_size_in_mb, chunks_size:
        lerobot's file rollover settings (recorded in ``info.json``).

    Raises
    ------
    LeRobotExportError
        Bad ``demos`` (:func:`read_demos`), or ``out_dir`` holds a dataset and
        ``overwrite`` is false, or holds something that is not a LeRobot dataset.
    """
    out = Path(out_dir)
    if not (isinstance(data_files_size_in_mb, (int, float)) and data_files_size_in_mb > 0):
        raise LeRobotExportError(f"data_files_size_in_mb: expected a size > 0 (MB), got {data_files_size_in_mb!r}")
    if isinstance(chunks_size, bool) or not isinstance(chunks_size, int) or chunks_size < 1:
        raise LeRobotExportError(f"chunks_size: expected an int >= 1 (files per chunk), got {chunks_size!r}")
    if out.exists():
        if not out.is_dir():
            raise LeRobotExportError(f"--out: {out} exists and is not a folder")
        if _is_dataset(out):
            if not overwrite:
                raise LeRobotExportError(f"--out: {out} already holds a LeRobot dataset; "
                                         f"pass --overwrite to replace it")
        elif any(out.iterdir()):
            raise LeRobotExportError(f"--out: {out} is not empty and holds no LeRobot dataset "
                                     f"({INFO_PATH} missing); refusing to write into or delete it")
    episodes = read_demos(demos)
    repo_id = repo_id or f"movebench/{out.resolve().name}"

    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.export-{os.getpid()}"
    old = out.parent / f".{out.name}.replaced-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    moved = False
    try:
        summary = write_dataset(tmp, episodes, repo_id=repo_id, data_files_size_in_mb=data_files_size_in_mb,
                                chunks_size=chunks_size)
        if out.exists():
            out.rename(old)  # an existing dataset (checked above) or an empty folder
            moved = True
        tmp.rename(out)
    except BaseException:
        if moved and not out.exists():  # the new one could not take its place: put the old one back
            old.rename(out)
        raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    shutil.rmtree(old, ignore_errors=True)
    return replace(summary, out_dir=out)
