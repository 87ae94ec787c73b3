"""``movebench quickstart``: the README's main job, a short but real MoveBench comparison.

    movebench quickstart                        # ~2 minutes on 2 cores (73 s measured), no downloads, no GPU
    python -m movebench.cli.quickstart          # the same (``make demo`` runs this)

The scripted dynamics-blind chunk policy (:mod:`movebench.policies.scripted`) runs bare
(open-loop chunks) and with PPC (``auto`` mode, oracle velocity) on four environments,
10 seeds each, under the default 2-step inference latency; the Table-1 style report,
the overhead and violation tables and the plots land in ``runs/demo`` (resumed if the
folder exists). The full protocol is ``movebench eval`` (docs/results.md).
"""
from __future__ import annotations

import argparse
import sys

from movebench.cli.common import parse_env_ids
from movebench.cli.episode_args import spec_error_exit
from movebench.evaluation.runner import run_eval
from movebench.evaluation.spec import EvalSpec, SpecError
from movebench.reporting.outputs import write_outputs

DEMO_ENVS = "Static,MovingHard,AccelHard,Teleport"


def _add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="runs/demo", help="results folder (resumed if it exists; default runs/demo)")
    p.add_argument("--envs", default=DEMO_ENVS, help=f"'all' or comma-separated env names (default {DEMO_ENVS})")
    p.add_argument("--trials", type=int, default=10, help="seeds per env (default 10)")
    p.add_argument("--workers", type=int, default=2, help="parallel episode processes (default 2)")


def add_parser(sub) -> None:
    """Declare ``movebench quickstart``."""
    _add_arguments(sub.add_parser("quickstart", help="the README's main job: scripted policy bare vs PPC, "
                                                     "4 envs x 10 seeds (~2 min)"))


def run(args: argparse.Namespace) -> int:
    try:
        spec = EvalSpec(policy="scripted", wrappers=("open_loop", "ppc_auto"), envs=tuple(parse_env_ids(args.envs)),
                        trials=args.trials)
    except SpecError as exc:
        raise spec_error_exit("quickstart", exc) from exc
    if args.workers < 1:
        raise SystemExit(f"movebench quickstart: --workers: expected an int >= 1, got {args.workers}")
    records = run_eval(spec, args.out, workers=args.workers)
    print(write_outputs(records, args.out))
    print(f"(report, plots and per-episode results in {args.out}/)")
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m movebench.cli.quickstart [--out --envs --trials --workers]``."""
    p = argparse.ArgumentParser(prog="python -m movebench.cli.quickstart", description=__doc__.splitlines()[0])
    _add_arguments(p)
    return run(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
