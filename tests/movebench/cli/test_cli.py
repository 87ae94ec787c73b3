"""The ``movebench`` command line: one module per subcommand, a parser that starts no simulator."""
from __future__ import annotations

import importlib
import subprocess
import sys
from pathlib import Path

import pytest

from movebench.cli import SUBCOMMANDS, build_parser
from movebench.cli.common import parse_env_ids

ROOT = Path(__file__).resolve().parents[3]


def test_every_subcommand_is_a_module_with_add_parser_and_run():
    assert list(SUBCOMMANDS) == ["demos", "replay", "eval", "report", "train", "video", "export-lerobot", "quickstart"]
    for name, module in SUBCOMMANDS.items():
        mod = importlib.import_module(module)
        assert callable(mod.add_parser) and callable(mod.run), name
        assert module == f"movebench.cli.{name.replace('-', '_')}"


def test_help_lists_every_subcommand():
    out = subprocess.run([sys.executable, "-m", "movebench.cli", "--help"], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    for name in SUBCOMMANDS:
        assert name in out.stdout


def test_quickstart_defaults_are_the_readme_job():
    args = build_parser().parse_args(["quickstart"])
    assert (args.out, args.envs, args.trials, args.workers) == ("runs/demo", "Static,MovingHard,AccelHard,Teleport", 10, 2)
    from movebench.cli.quickstart import run

    assert importlib.import_module(SUBCOMMANDS[args.command]).run is run


def test_parse_env_ids():
    assert parse_env_ids("MovingHard,MoveBench-Teleport-v1") == ["MoveBench-MovingHard-v1", "MoveBench-Teleport-v1"]
    assert len(parse_env_ids("all")) == 10
    with pytest.raises(SystemExit, match=r"--envs: unknown environment 'Sideways'"):
        parse_env_ids("Static,Sideways")
