"""The ``movebench`` command line: one module per subcommand; all argparse code lives here.

    movebench demos --envs MovingHard,Teleport --count 1000 --out demos/
    movebench demos --envs all --count 1000 --out demos/ --workers 2
    movebench replay demos/MoveBench-MovingHard-v1.h5 [ManiSkill replay options...]
    movebench train --demos demos/ --out ckpt/bc
    movebench export-lerobot --demos demos/ --out lerobot/movebench --repo-id you/movebench
    movebench eval --policy scripted --wrappers open_loop,ppc_auto --envs all --trials 100 --out runs/x
    movebench report --results runs/x
    movebench video --policy scripted --wrappers open_loop,ppc_auto --env MovingHard --seed 3 --out videos/
    movebench quickstart            # the README's main job (``make demo``)

A subcommand is a module ``movebench.cli.<name>`` with ``add_parser(subparsers)``
(declares its flags) and ``run(args) -> int``; register it in
:data:`movebench.cli.main.SUBCOMMANDS`. The library functions they call live in
their packages (``movebench.evaluation``, ``movebench.reporting``, ...).
"""
from movebench.cli.main import SUBCOMMANDS, build_parser, main

__all__ = ["SUBCOMMANDS", "build_parser", "main"]
