"""The README's main job: a short but real MoveBench comparison on the embedded default.

    python -m movebench.demo            # ~3 minutes on 2 cores, no downloads, no GPU

The scripted dynamics-blind chunk policy (:mod:`movebench.policies.scripted`) runs bare
(open-loop chunks) and with PPC (``auto`` mode, oracle velocity) on four environments,
10 seeds each, under the default 2-step inference latency; the Table-1 style report,
the overhead and violation tables and the plots land in ``runs/demo`` (resumed if the
folder exists). The full protocol is ``movebench eval`` (docs/results.md).
"""
from __future__ import annotations

import argparse
import sys

DEMO_ENVS = "Static,MovingHard,AccelHard,Teleport"


def main(argv: list[str] | None = None) -> int:
    from movebench.cli import parse_env_ids
    from movebench.evaluate import write_outputs
    from movebench.runner import EvalSpec, run_eval

    p = argparse.ArgumentParser(prog="python -m movebench.demo", description=__doc__.splitlines()[0])
    p.add_argument("--out", default="runs/demo")
    p.add_argument("--envs", default=DEMO_ENVS)
    p.add_argument("--trials", type=int, default=10)
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args(argv)
    spec = EvalSpec(policy="scripted", wrappers=("open_loop", "ppc_auto"), envs=tuple(parse_env_ids(args.envs)),
                    trials=args.trials)
    records = run_eval(spec, args.out, workers=args.workers)
    print(write_outputs(records, args.out))
    print(f"(report, plots and per-episode results in {args.out}/)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
