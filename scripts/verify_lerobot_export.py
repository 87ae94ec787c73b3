"""Check a MoveBench LeRobot export against lerobot 0.4.4 itself (run in a venv with lerobot==0.4.4:
    python scripts/verify_lerobot_export.py EXPORT_DIR SCRATCH_DIR; see docs/lerobot.md).

1. Load it with LeRobotDataset; compare every frame with the parquet values.
2. DataLoader with ACT-style delta_timestamps (action chunk of 10), a few batches.
3. Re-record the same frames with lerobot's own writer (LeRobotDataset.create +
   add_frame + save_episode) and diff files: info.json, parquet schemas (+ metadata),
   column values, episodes columns/types, tasks table, stats keys/shapes.
"""
import json
import shutil
import sys
from pathlib import Path

import datasets
import lerobot
import numpy as np
import pandas
import pyarrow
import pyarrow.parquet as pq
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset

export = Path(sys.argv[1])
ref_root = Path(sys.argv[2])
print("lerobot", lerobot.__version__ if hasattr(lerobot, "__version__") else "?", "torch", torch.__version__)
print("datasets", datasets.__version__, "pandas", pandas.__version__, "pyarrow", pyarrow.__version__)

# ---- 1. load
ds = LeRobotDataset("movebench/verify", root=export)
info = json.loads((export / "meta/info.json").read_text())
print("len", len(ds), "episodes", ds.num_episodes, "fps", ds.fps, "features", list(ds.features))
assert len(ds) == info["total_frames"] and ds.num_episodes == info["total_episodes"]
data = pq.read_table(sorted((export / "data").glob("*/*.parquet"))[0]).to_pydict()
tasks = pq.read_table(export / "meta/tasks.parquet").to_pydict()
for i in range(len(ds)):
    item = ds[i]
    for k in ("observation.state", "observation.environment_state", "action"):
        assert item[k].dtype == torch.float32 and torch.equal(item[k], torch.tensor(data[k][i], dtype=torch.float32)), (i, k)
    for k in ("frame_index", "episode_index", "index", "task_index"):
        assert int(item[k]) == data[k][i], (i, k)
    assert float(item["timestamp"]) == np.float32(data["frame_index"][i] / ds.fps)
    assert item["task"] == tasks["__index_level_0__"][data["task_index"][i]], item["task"]
print("1. every frame of LeRobotDataset equals the parquet values; item keys:", sorted(item))
print("   frame 5:", {k: (tuple(v.shape) if hasattr(v, "shape") else v) for k, v in ds[5].items()})
print("   meta.stats keys:", sorted(ds.meta.stats["action"]))

# ---- 2. ACT-like loader
chunk = 10
dt = {"action": [t / ds.fps for t in range(chunk)]}
ds2 = LeRobotDataset("movebench/verify", root=export, delta_timestamps=dt)
loader = torch.utils.data.DataLoader(ds2, batch_size=8, shuffle=True, num_workers=2,
                                     generator=torch.Generator().manual_seed(0))
n = 0
for batch in loader:
    assert batch["action"].shape == (len(batch["index"]), chunk, 7)
    assert batch["action_is_pad"].shape == (len(batch["index"]), chunk)
    for b in range(len(batch["index"])):
        idx, ep = int(batch["index"][b]), int(batch["episode_index"][b])
        e = ds2.meta.episodes[ep]
        for t in range(chunk):
            pad = idx + t >= e["dataset_to_index"]
            assert bool(batch["action_is_pad"][b, t]) == pad
            src = min(idx + t, e["dataset_to_index"] - 1)
            assert torch.equal(batch["action"][b, t], torch.tensor(data["action"][src], dtype=torch.float32))
    n += 1
    if n == 4:
        break
print(f"2. DataLoader(batch 8, 2 workers) + delta_timestamps action chunk {chunk}: {n} batches, "
      f"shapes {tuple(batch['action'].shape)}, {tuple(batch['observation.state'].shape)}, pads checked")

# ---- 3. lerobot's own writer on the same frames
shutil.rmtree(ref_root, ignore_errors=True)
feats = {k: v for k, v in info["features"].items() if k not in ("timestamp", "frame_index", "episode_index", "index", "task_index")}
feats = {k: {**v, "shape": tuple(v["shape"])} for k, v in feats.items()}
ref = LeRobotDataset.create("movebench/ref", fps=info["fps"], features=feats, robot_type=info["robot_type"],
                            root=ref_root, use_videos=False)
task_of = tasks["__index_level_0__"]
eps = sorted(set(data["episode_index"]))
for ep in eps:
    rows = [i for i, e in enumerate(data["episode_index"]) if e == ep]
    for i in rows:
        ref.add_frame({k: np.array(data[k][i], dtype=np.float32) for k in feats} | {"task": task_of[data["task_index"][i]]})
    ref.save_episode()
ref.finalize()


def schema_of(p):
    s = pq.read_schema(p)
    return s, {k.decode(): v.decode() for k, v in (s.metadata or {}).items()}


mine_info = info
ref_info = json.loads((ref_root / "meta/info.json").read_text())
print("3. info.json keys equal:", list(mine_info) == list(ref_info))
for k in mine_info:
    if mine_info[k] != ref_info[k]:
        print(f"   info[{k!r}]: mine {json.dumps(mine_info[k])[:200]}  lerobot {json.dumps(ref_info[k])[:200]}")
for rel in ["data/chunk-000/file-000.parquet", "meta/episodes/chunk-000/file-000.parquet", "meta/tasks.parquet"]:
    sm, mm = schema_of(export / rel)
    sr, mr = schema_of(ref_root / rel)
    print(f"   {rel}: schema equal (names+types): {sm.remove_metadata().equals(sr.remove_metadata())}, "
          f"metadata keys mine {sorted(mm)} lerobot {sorted(mr)}")
    if not sm.remove_metadata().equals(sr.remove_metadata()):
        names_m, names_r = sm.names, sr.names
        print("     column names equal:", names_m == names_r)
        for f in sr:
            if f.name not in names_m:
                print("     only lerobot:", f.name, f.type)
            elif sm.field(f.name).type != f.type:
                print("     type differs:", f.name, "mine", sm.field(f.name).type, "lerobot", f.type)
        for f in sm:
            if f.name not in names_r:
                print("     only mine:", f.name, f.type)
        if names_m != names_r and set(names_m) == set(names_r):
            print("     order mine:", names_m[:12])
            print("     order lerobot:", names_r[:12])
    for key in mm:
        if key in mr and mm[key] != mr[key]:
            if key == "pandas":
                a, b = json.loads(mm[key]), json.loads(mr[key])
                for kk in a:
                    if a[kk] != b.get(kk):
                        print(f"     pandas meta {kk}: mine {a[kk]} lerobot {b.get(kk)}")
            else:
                print(f"     metadata {key} differs:\n       mine    {mm[key][:600]}\n       lerobot {mr[key][:600]}")
    tm, tr = pq.read_table(export / rel), pq.read_table(ref_root / rel)
    for name in tr.column_names:
        if name in tm.column_names and not name.startswith("stats/"):
            if tm[name].to_pylist() != tr[name].to_pylist():
                print("     values differ:", name)
    print(f"     row groups mine {pq.ParquetFile(export / rel).num_row_groups} lerobot {pq.ParquetFile(ref_root / rel).num_row_groups}")
sm_ = json.loads((export / "meta/stats.json").read_text())
sr_ = json.loads((ref_root / "meta/stats.json").read_text())
print("   stats features equal:", sorted(sm_) == sorted(sr_), "; per-feature stat keys equal:",
      all(list(sm_[k]) == list(sr_[k]) for k in sr_))
for k in sr_:
    for s in sr_[k]:
        a, b = np.array(sm_[k][s]), np.array(sr_[k][s])
        if a.shape != b.shape:
            print("   shape differs", k, s, a.shape, b.shape)
        elif s in ("min", "max", "count") and not np.array_equal(a, b):
            print("   differs", k, s)
        elif s in ("mean",):
            print(f"   {k} {s}: max |mine - lerobot| = {np.max(np.abs(a - b)):.3g}") if np.max(np.abs(a - b)) > 0 else None
        elif s == "std" or s.startswith("q"):
            d = np.max(np.abs(a - b))
            if d > 0:
                print(f"   {k} {s}: max |mine - lerobot| = {d:.3g}")
# load the reference too, compare item by item with mine
refds = LeRobotDataset("movebench/ref", root=ref_root)
for i in range(len(ds)):
    a, b = ds[i], refds[i]
    assert sorted(a) == sorted(b)
    for k in a:
        if isinstance(a[k], torch.Tensor):
            assert torch.equal(a[k], b[k]), (i, k)
        else:
            assert a[k] == b[k], (i, k)
print(f"   LeRobotDataset items of mine and of lerobot's own recording: identical over all {len(ds)} frames")
print("OK")
