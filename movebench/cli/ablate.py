"""``movebench ablate constraints``: ``ppc_qp`` under every constraint variant (resumable), then one report.

    movebench ablate constraints --policy scripted --envs all --trials 30 --trials-all-none 100 \\
        --workers 8 --out runs/ablate_constraints
    movebench ablate constraints --out runs/ablate_constraints --report-only

Variants (:mod:`movebench.evaluation.ablation`): ``all``, ``none``, ``no_<c>`` and
``only_<c>`` for each constraint of ``ppc_opt.config.CONSTRAINT_NAMES``, and
``closed`` (the ``ppc_closed`` wrapper); ``--variants`` picks some. Each writes
``<out>/<variant>/`` (resumed like ``movebench eval``); ``all`` and ``none`` run
``--trials-all-none`` seeds per env, the others ``--trials`` (the first seeds are
common: paired). ``report.md`` / ``report.json`` / ``success_vs_violations.png`` go
to ``--out`` (:mod:`movebench.reporting.ablation`).
"""
from __future__ import annotations

import argparse
import sys

from movebench.cli.common import parse_env_ids
from movebench.cli.episode_args import add_episode_args, spec_error_exit, spec_from_args
from movebench.cli.eval import executor_from_args
from movebench.evaluation.ablation import (
    ANCHOR_VARIANTS,
    Variant,
    constraint_variants,
    load_ablation,
    run_ablation,
    select_variants,
    variant_spec,
)
from movebench.evaluation.results import ResultsError
from movebench.evaluation.spec import EvalSpec, SpecError
from movebench.reporting.ablation import write_ablation_report

#: What ``movebench ablate`` can ablate (one study today).
STUDIES: tuple[str, ...] = ("constraints",)


def add_parser(sub) -> None:
    p = sub.add_parser("ablate", help="ablation studies: ppc_qp under every constraint variant (resumable)")
    p.add_argument("study", choices=STUDIES, help="what to ablate: 'constraints' (PPCConfig.constraints)")
    add_episode_args(p, wrappers_help=argparse.SUPPRESS)
    p.set_defaults(wrappers=None)  # refused in run() when given: the variants pick the wrapper
    p.add_argument("--variants", default="default", metavar="NAMES",
                   help="'default' (every variant) or comma-separated from all, none, no_<c>, only_<c>, closed "
                        "(<c> a constraint of ppc_opt.config.CONSTRAINT_NAMES)")
    p.add_argument("--envs", default="all", help="'all' or comma-separated names, e.g. MovingHard,Teleport")
    p.add_argument("--trials", type=int, default=30, help="seeds per env of every variant (issue 9: >= 30)")
    p.add_argument("--trials-all-none", type=int, default=None, metavar="N",
                   help=f"seeds per env of {' and '.join(ANCHOR_VARIANTS)} (protocol: 100; default: --trials); "
                        "the first --trials seeds are shared by every variant (paired)")
    p.add_argument("--seed-offset", type=int, default=0, help="first seed (protocol: 0)")
    p.add_argument("--workers", type=int, default=1, help="episodes at once (processes, or Ray actors)")
    p.add_argument("--executor", default="process", choices=("process", "ray"), help="as for movebench eval")
    p.add_argument("--ray-address", default=None, metavar="ADDR", help="as for movebench eval")
    p.add_argument("--out", required=True, help="study folder: one sub-folder per variant (resumed if present)")
    p.add_argument("--report-only", action="store_true",
                   help="run nothing: rebuild report.md / report.json / the plot from the folders in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _fail(flag: str, message: str) -> SystemExit:
    return SystemExit(f"movebench ablate: {flag}: {message}")


def _variants(args: argparse.Namespace) -> list[Variant]:
    try:
        return select_variants(args.variants, constraint_variants())
    except ValueError as exc:
        raise _fail("--variants", str(exc)) from exc


def run(args: argparse.Namespace) -> int:
    if args.report_only:
        return _report(args.out)
    if args.wrappers is not None:
        raise _fail("--wrappers", "not an ablation flag: every variant runs ppc_qp (closed: ppc_closed); "
                                  "pick variants with --variants")
    variants = _variants(args)
    if args.trials < 1:
        raise _fail("--trials", f"expected an int >= 1 (seeds per env), got {args.trials}")
    if args.trials_all_none is not None and args.trials_all_none < 1:
        raise _fail("--trials-all-none", f"expected an int >= 1 (seeds per env), got {args.trials_all_none}")
    try:
        executor = executor_from_args(args)
    except SystemExit as exc:  # "--workers: ..." -> "movebench ablate: --workers: ..."
        raise SystemExit(f"movebench ablate: {exc.code}") from exc
    args.command = "ablate"  # spec errors read "movebench ablate: --flag: ..."
    args.wrappers = "ppc_qp"
    base = spec_from_args(args, parse_env_ids(args.envs), args.trials, seed_offset=args.seed_offset)
    for v in variants:  # every variant's spec is checked before anything runs
        try:
            variant_spec(base, v, args.trials)
        except SpecError as exc:
            raise spec_error_exit("ablate", exc) from exc

    def announce(v: Variant, spec: EvalSpec) -> None:
        if not args.quiet:
            print(f"movebench ablate: variant {v.name} ({spec.wrappers[0]}, {spec.trials} seeds x "
                  f"{len(spec.envs)} envs) -> {args.out}/{v.name}", file=sys.stderr)

    try:
        run_ablation(base, variants, args.out, trials=args.trials, trials_all_none=args.trials_all_none,
                     executor=executor, progress=not args.quiet, on_variant=announce)
    except SpecError as exc:
        raise spec_error_exit("ablate", exc) from exc
    except ResultsError as exc:
        raise _fail("--out", str(exc)) from exc
    return _report(args.out)


def _report(out: str) -> int:
    try:
        variants = load_ablation(out)
    except ValueError as exc:
        raise _fail("--out", str(exc).removeprefix("out: ")) from exc
    _, md = write_ablation_report(variants, out)
    print(md, end="")
    return 0
