"""``movebench replay``: ManiSkill's ``replay_trajectory`` with the MoveBench ids registered.

    movebench replay demos/MoveBench-MovingHard-v1.h5 [ManiSkill replay options...]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from movebench.envs import register_envs


def add_parser(sub) -> None:
    p = sub.add_parser("replay", help="ManiSkill's replay_trajectory with the MoveBench ids registered",
                       add_help=False)
    p.add_argument("traj_path", help="a MoveBench .h5 trajectory file")
    p.add_argument("rest", nargs=argparse.REMAINDER, help="options for mani_skill.trajectory.replay_trajectory")


def run(args: argparse.Namespace) -> int:
    from mani_skill.trajectory import replay_trajectory  # function-level: the simulator

    traj = Path(args.traj_path)
    for f in (traj, traj.with_suffix(".json")):
        if not f.is_file():
            raise SystemExit(f"movebench replay: traj_path: no such file {str(f)!r} (a trajectory is a .h5 "
                             f"file with its .json beside it)")
    register_envs()  # before ManiSkill looks the ids up
    replay_trajectory.main(replay_trajectory.parse_args(["--traj-path", args.traj_path, *args.rest]))
    return 0
