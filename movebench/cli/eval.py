"""``movebench eval``: run a comparison (resumable), then write its tables and plots.

    movebench eval --policy scripted --wrappers open_loop,ppc_auto --envs all --trials 100 --out runs/scripted
    movebench eval ... --executor ray --workers 32 --ray-address auto   # on a Ray cluster

``eval`` resumes whatever is already in ``--out`` (episode keys), then writes
``report.md`` / ``report.json`` and the plots into the same folder and prints the
Markdown tables (:func:`movebench.reporting.outputs.write_outputs`).
"""
from __future__ import annotations

import argparse

from movebench.cli.common import parse_env_ids
from movebench.cli.episode_args import add_episode_args, spec_error_exit, spec_from_args
from movebench.evaluation.executors import Executor, make_executor
from movebench.evaluation.results import ResultsError
from movebench.evaluation.runner import run_eval
from movebench.evaluation.spec import SpecError
from movebench.reporting.outputs import write_outputs


def add_parser(sub) -> None:
    p = sub.add_parser("eval", help="evaluate a chunk policy under execution wrappers (resumable)")
    add_episode_args(p)
    p.add_argument("--envs", default="all", help="'all' or comma-separated names, e.g. MovingHard,Teleport")
    p.add_argument("--trials", type=int, default=100, help="seeds per environment (protocol: 100)")
    p.add_argument("--seed-offset", type=int, default=0, help="first seed (protocol: 0)")
    p.add_argument("--workers", type=int, default=1,
                   help="episodes at once: processes, or Ray actors with --executor ray; results do not depend on it")
    p.add_argument("--executor", default="process", choices=("process", "ray"),
                   help="where episodes run: local processes, or Ray actors (pip install 'ppc-opt[ray]')")
    p.add_argument("--ray-address", default=None, metavar="ADDR",
                   help="with --executor ray: 'auto', 'ray://HOST:PORT' or 'HOST:PORT' of a running cluster "
                        "(default: start a local Ray instance with --workers CPUs)")
    p.add_argument("--out", required=True, help="results folder (resumed if it exists)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    executor = executor_from_args(args)  # a bad --executor combination fails before anything loads
    spec = spec_from_args(args, parse_env_ids(args.envs), args.trials, seed_offset=args.seed_offset)
    try:
        records = run_eval(spec, args.out, executor=executor, progress=not args.quiet)
    except SpecError as exc:  # e.g. a checkpoint folder that holds no loadable policy
        raise spec_error_exit("eval", exc) from exc
    except ResultsError as exc:  # a results file of another configuration, locked or corrupt
        raise SystemExit(f"movebench eval: --out: {exc}") from exc
    print(write_outputs(records, args.out))
    return 0


def executor_from_args(args: argparse.Namespace) -> Executor:
    """The :class:`movebench.evaluation.executors.Executor` of ``--executor/--workers/--ray-address``."""
    if args.ray_address is not None and args.executor != "ray":
        raise SystemExit(f"--ray-address: only with --executor ray (got --executor {args.executor})")
    if args.workers < 1:
        raise SystemExit(f"--workers: expected an int >= 1, got {args.workers}")
    try:
        return make_executor(args.executor, workers=args.workers, ray_address=args.ray_address)
    except (ValueError, ImportError) as exc:
        raise SystemExit(f"--executor {args.executor}: {exc}") from exc
