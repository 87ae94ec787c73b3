"""``movebench demos``: write oracle demonstrations (ManiSkill .h5 + .json), resumable.

    movebench demos --envs MovingHard,Teleport --count 1000 --out demos/ --workers 2
"""

from __future__ import annotations

import argparse

from movebench.cli.common import parse_env_ids
from movebench.experts.demonstrations import DEFAULT_SHARD_SIZE, DEMO_SEED_OFFSET, generate_many


def add_parser(sub) -> None:
    p = sub.add_parser("demos", help="write oracle demonstrations (ManiSkill .h5 + .json), resumable")
    p.add_argument("--envs", default="all", help="'all' or comma-separated names, e.g. MovingHard,Teleport")
    p.add_argument("--count", type=int, required=True, help="successful episodes per environment")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--workers", type=int, default=1, help="processes (one environment each)")
    p.add_argument("--obs-mode", default="state_dict", help="recorded observation mode (state_dict, state, rgb)")
    p.add_argument("--camera-size", type=int, default=128, help="camera width = height in pixels (rgb modes)")
    p.add_argument("--shard-size", type=int, default=DEFAULT_SHARD_SIZE, help="episodes per sealed shard")
    p.add_argument("--seed-offset", type=int, default=DEMO_SEED_OFFSET, help="first demonstration seed")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    for flag, value in (("--count", args.count), ("--workers", args.workers), ("--shard-size", args.shard_size),
                        ("--camera-size", args.camera_size)):
        if value < 1:
            raise SystemExit(f"movebench demos: {flag}: expected an int >= 1, got {value}")
    if args.seed_offset < 0:
        raise SystemExit(f"movebench demos: --seed-offset: expected an int >= 0, got {args.seed_offset}")
    summaries = generate_many(
        parse_env_ids(args.envs), args.count, args.out, workers=args.workers,
        obs_mode=args.obs_mode, camera_size_px=args.camera_size, shard_size=args.shard_size,
        seed_offset=args.seed_offset, progress=not args.quiet,
    )
    print(f"{'env':<28} {'episodes':>8} {'new':>5} {'seeds tried':>11} {'failed':>6}  file")
    for s in summaries:
        print(f"{s.env_id:<28} {s.episodes:>8} {s.created:>5} {s.attempted:>11} {s.failed:>6}  {s.merged_path}")
    return 0 if all(s.episodes >= args.count for s in summaries) else 1
