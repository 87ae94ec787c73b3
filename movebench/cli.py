"""``movebench`` command line: one subcommand per job.

    movebench demos --envs MovingHard,Teleport --count 1000 --out demos/
    movebench demos --envs all --count 1000 --out demos/ --workers 2
    movebench replay demos/MoveBench-MovingHard-v1.h5 [ManiSkill replay options...]
    movebench train --demos demos/ --out ckpt/bc
    movebench export-lerobot --demos demos/ --out lerobot/movebench --repo-id you/movebench
    movebench eval --policy scripted --wrappers open_loop,ppc_auto --envs all --trials 100 --out runs/x
    movebench report --results runs/x

A subcommand is a function ``_cmd_<name>(args)`` plus an ``_add_<name>(subparsers)``
that declares its arguments; register both in ``SUBCOMMANDS``.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import Callable


def parse_env_ids(spec: str) -> list[str]:
    """``'all'`` or comma-separated names (``MovingHard`` or full ids) -> MoveBench env ids."""
    from movebench.envs import ENV_IDS, ENV_SUFFIXES

    if spec == "all":
        return list(ENV_IDS)
    out = []
    for part in (p.strip() for p in spec.split(",") if p.strip()):
        env_id = part if part.startswith("MoveBench-") else f"MoveBench-{part}-v1"
        if env_id not in ENV_IDS:
            raise SystemExit(f"--envs: unknown environment {part!r}; use 'all' or names from {list(ENV_SUFFIXES)}")
        out.append(env_id)
    return out


# ------------------------------------------------------------------- demos
def _add_demos(sub) -> None:
    from movebench.demos import DEFAULT_SHARD_SIZE, DEMO_SEED_OFFSET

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


def _cmd_demos(args) -> int:
    from movebench.demos import generate_many

    summaries = generate_many(
        parse_env_ids(args.envs), args.count, args.out, workers=args.workers,
        obs_mode=args.obs_mode, camera_size_px=args.camera_size, shard_size=args.shard_size,
        seed_offset=args.seed_offset, progress=not args.quiet,
    )
    print(f"{'env':<28} {'episodes':>8} {'new':>5} {'seeds tried':>11} {'failed':>6}  file")
    for s in summaries:
        print(f"{s.env_id:<28} {s.episodes:>8} {s.created:>5} {s.attempted:>11} {s.failed:>6}  {s.merged_path}")
    return 0 if all(s.episodes >= args.count for s in summaries) else 1


# ------------------------------------------------------------------ replay
def _add_replay(sub) -> None:
    p = sub.add_parser("replay", help="ManiSkill's replay_trajectory with the MoveBench ids registered",
                       add_help=False)
    p.add_argument("traj_path", help="a MoveBench .h5 trajectory file")
    p.add_argument("rest", nargs=argparse.REMAINDER, help="options for mani_skill.trajectory.replay_trajectory")


def _cmd_replay(args) -> int:
    import movebench  # noqa: F401  (registers the ids before ManiSkill looks them up)
    from mani_skill.trajectory import replay_trajectory

    replay_trajectory.main(replay_trajectory.parse_args(["--traj-path", args.traj_path, *args.rest]))
    return 0


def _lazy(module: str, attr: str) -> Callable:
    """``module.attr`` called on demand, so ``movebench --help`` imports no simulator."""
    def call(*args):
        return getattr(importlib.import_module(module), attr)(*args)

    return call


#: name -> (declare the subparser, run it)
SUBCOMMANDS: dict[str, tuple[Callable, Callable]] = {
    "demos": (_add_demos, _cmd_demos),
    "replay": (_add_replay, _cmd_replay),
    "eval": (_lazy("movebench.evaluate", "add_eval_parser"), _lazy("movebench.evaluate", "cmd_eval")),
    "report": (_lazy("movebench.evaluate", "add_report_parser"), _lazy("movebench.evaluate", "cmd_report")),
    "train": (_lazy("movebench.train", "add_parser"), _lazy("movebench.train", "run")),
    "video": (_lazy("movebench.video", "add_parser"), _lazy("movebench.video", "run")),
    "export-lerobot": (_lazy("movebench.lerobot_export", "add_parser"), _lazy("movebench.lerobot_export", "run")),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="movebench", description="MoveBench: moving-target pick benchmark")
    sub = parser.add_subparsers(dest="command", required=True)
    for add, _ in SUBCOMMANDS.values():
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return SUBCOMMANDS[args.command][1](args)


if __name__ == "__main__":
    sys.exit(main())
