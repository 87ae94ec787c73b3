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
    # Our --help prints ManiSkill's options too (its parser owns every other option).
    p.add_argument("-h", "--help", action="store_true", help="show this command's and ManiSkill's options")
    p.add_argument("traj_path", nargs="?", help="a MoveBench .h5 trajectory file")
    p.add_argument("rest", nargs=argparse.REMAINDER, help="options for mani_skill.trajectory.replay_trajectory")


def run(args: argparse.Namespace) -> int:
    from mani_skill.trajectory import replay_trajectory  # function-level: the simulator

    if args.help or args.traj_path is None or "-h" in args.rest or "--help" in args.rest:
        print("movebench replay TRAJ_PATH [options]: ManiSkill's replay_trajectory with the MoveBench ids "
              "registered; TRAJ_PATH is a MoveBench .h5 file (its .json beside it). Its options:\n")
        replay_trajectory.parse_args(["--help"])  # prints ManiSkill's options and exits
    traj = Path(args.traj_path)
    for f in (traj, traj.with_suffix(".json")):
        if not f.is_file():
            raise SystemExit(f"movebench replay: traj_path: no such file {str(f)!r} (a trajectory is a .h5 "
                             f"file with its .json beside it)")
    register_envs()  # before ManiSkill looks the ids up
    replay_trajectory.main(replay_trajectory.parse_args(["--traj-path", args.traj_path, *args.rest]))
    return 0
