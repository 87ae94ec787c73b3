"""``movebench export-lerobot``: demonstrations to one LeRobot v3.0 dataset (parquet).

    movebench export-lerobot --demos demos/ --out lerobot/movebench --repo-id you/movebench

The exporter is :func:`movebench.export.lerobot_v3.export_lerobot`.
"""
from __future__ import annotations

import argparse

from movebench.export.lerobot_v3 import FPS, LeRobotExportError, export_lerobot


def add_parser(sub) -> None:
    """Declare ``movebench export-lerobot``."""
    p = sub.add_parser("export-lerobot", help="export demonstrations to one LeRobot v3.0 dataset (parquet)")
    p.add_argument("--demos", nargs="+", required=True,
                   help="merged demo files (MoveBench-<X>-v1.h5) or folders of them")
    p.add_argument("--out", required=True, help="dataset root folder (new, empty, or a dataset with --overwrite)")
    p.add_argument("--repo-id", default=None, help="dataset name, e.g. you/movebench (default movebench/<out name>)")
    p.add_argument("--overwrite", action="store_true", help="replace a LeRobot dataset already at --out")


def run(args: argparse.Namespace) -> int:
    """Run ``movebench export-lerobot``; bad input exits with the reason (status 1)."""
    try:
        s = export_lerobot(args.demos, args.out, repo_id=args.repo_id, overwrite=args.overwrite)
    except LeRobotExportError as e:
        raise SystemExit(f"movebench export-lerobot: {e}") from None
    print(f"wrote {s.out_dir}: {s.episodes} episodes, {s.frames} frames at {FPS} fps, {len(s.tasks)} tasks, "
          f"{len(s.data_files)} data file(s)")
    print(f"load: LeRobotDataset({s.repo_id!r}, root={str(s.out_dir)!r})")
    return 0
