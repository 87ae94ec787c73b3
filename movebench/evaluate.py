"""``movebench eval`` and ``movebench report``: run a comparison, write its tables and plots.

    movebench eval --policy scripted --wrappers open_loop,ppc_auto --envs all --trials 100 --out runs/scripted
    movebench report --results runs/scripted

    movebench eval ... --executor ray --workers 32 --ray-address auto   # on a Ray cluster

``eval`` resumes whatever is already in ``--out`` (episode keys), then writes
``report.md`` / ``report.json`` and the plots into the same folder and prints the
Markdown tables. ``report`` rebuilds them from the results files alone.
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

from movebench.results import EpisodeRecord

if TYPE_CHECKING:
    from movebench.executors import Executor
    from movebench.runner import EvalSpec

#: The comparison methods of the paper, in its table order.
ALL_WRAPPERS = ("open_loop", "act_te", "bid", "fast_reinfer", "ppc_closed", "ppc_qp", "ppc_auto")


def write_outputs(records: Sequence[EpisodeRecord], out_dir: str | Path, *, bare_wrapper: str = "open_loop") -> str:
    """Write ``report.md``, ``report.json`` and the plots; return the Markdown."""
    from movebench.report import write_report

    out = Path(out_dir)
    _, md_path = write_report(records, out, bare_wrapper=bare_wrapper)
    plots = write_plots(records, out / "plots", bare_wrapper=bare_wrapper)
    md = md_path.read_text()
    if plots:
        md += "\n## Plots\n\n" + "\n".join(f"![{p.stem}](plots/{p.name})" for p in plots) + "\n"
        md_path.write_text(md)
    return md


def write_plots(records: Sequence[EpisodeRecord], out_dir: Path, *, bare_wrapper: str = "open_loop") -> list[Path]:
    """Trajectory (bare vs PPC, same seed), alpha per chunk, success vs target speed."""
    from movebench.plots import plot_alpha, plot_success_vs_speed, plot_trajectories

    paths: list[Path] = []
    if not records:
        return paths
    paths.append(plot_success_vs_speed(records, out_dir / "success_vs_speed.png"))
    by_key = {(r.key.env, r.key.policy, r.key.wrapper, r.key.seed): r for r in records}
    ppc_names = [w for w in ("ppc_auto", "ppc_qp", "ppc_closed") if any(r.key.wrapper == w for r in records)]
    if not ppc_names:
        return paths
    ppc = ppc_names[0]
    # The most telling pair: a dynamic env and seed where the bare policy failed and PPC
    # succeeded; else any pair with trajectories.
    pairs = []
    for r in records:
        if r.key.wrapper != bare_wrapper or "trajectory" not in r.extra:
            continue
        other = by_key.get((r.key.env, r.key.policy, ppc, r.key.seed))
        if other is not None and "trajectory" in other.extra:
            score = (not r.success and other.success, "Static" not in r.key.env)
            pairs.append((score, r, other))
    if pairs:
        pairs.sort(key=lambda p: p[0], reverse=True)
        _, bare, corr = pairs[0]
        paths.append(plot_trajectories(bare, corr, out_dir / "trajectories.png"))
        paths.append(plot_alpha(corr, out_dir / "alpha_per_chunk.png"))
    return paths


def _wrappers(spec: str) -> tuple[str, ...]:
    if spec == "all":
        return ALL_WRAPPERS
    names = tuple(p.strip() for p in spec.split(",") if p.strip())
    bad = [n for n in names if n not in ALL_WRAPPERS]
    if bad:
        raise SystemExit(f"--wrappers: unknown {bad}; expected 'all' or names from {list(ALL_WRAPPERS)}")
    return names


def add_episode_args(p: argparse.ArgumentParser, *, wrappers_help: str | None = None) -> None:
    """Declare the flags that define an episode: ``--policy --wrappers --delay --timing
    --velocity --ppc --max-steps --no-trajectory``.

    One definition for ``movebench eval`` and ``movebench video``, read back by
    :func:`spec_from_args`: a video reproduces an evaluated episode when it is given
    the same values, and a flag added for evaluations is a flag of the video at once.
    Which episodes run (envs, trials, seeds) is each command's own.
    """
    p.add_argument("--policy", default="scripted", help="'scripted', 'bc:PATH' or 'lerobot:PATH'")
    p.add_argument("--wrappers", default="open_loop,ppc_auto",
                   help=wrappers_help or f"'all' or comma-separated from {ALL_WRAPPERS}")
    p.add_argument("--delay", type=int, default=2, help="inference latency in env steps (0 = free)")
    p.add_argument("--timing", default="shift", choices=("shift", "drop"),
                   help="a late chunk starts at row 0 (shift) or skips its rows for past ticks (drop)")
    p.add_argument("--velocity", default="oracle", help="PPC velocity source, e.g. oracle, "
                   "'oracle:sigma_v=0.1,sigma_theta_deg=10', 'tracker:sigma_p_m=0.002'")
    p.add_argument("--ppc", default="", metavar="KEY=VALUE,...",
                   help="PPCConfig overrides for the PPC wrappers, e.g. 'grasp_radius_m=0.015,lam=2' "
                        "(evaluations run the QP without a wall-clock limit unless solver_time_limit_s is given)")
    p.add_argument("--max-steps", type=int, default=200, help="env steps per episode")
    p.add_argument("--no-trajectory", action="store_true", help="do not store per-step positions (smaller files)")


def spec_from_args(args: argparse.Namespace, envs: Sequence[str], trials: int, *, seed_offset: int = 0) -> EvalSpec:
    """The :class:`~movebench.runner.EvalSpec` of :func:`add_episode_args`' flags on ``envs``.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed flags of :func:`add_episode_args` (``args.command`` names the command
        in error messages).
    envs : sequence of str
        MoveBench env ids.
    trials : int
        Seeds per env.
    seed_offset : int
        First seed.

    Raises
    ------
    SystemExit
        Naming the command and the problem (an unknown wrapper, velocity source or
        PPCConfig field, a negative delay, ...), before anything runs and without a
        traceback.
    """
    from movebench.runner import EvalSpec

    command = getattr(args, "command", None) or "eval"
    try:
        return EvalSpec(policy=args.policy, wrappers=_wrappers(args.wrappers), envs=tuple(envs), trials=trials,
                        seed_offset=seed_offset, delay_steps=args.delay, timing=args.timing, velocity=args.velocity,
                        max_steps=args.max_steps, keep_trajectory=not args.no_trajectory, ppc=args.ppc)
    except ValueError as exc:
        raise SystemExit(f"movebench {command}: {exc}") from exc


def add_eval_parser(sub) -> None:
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


def cmd_eval(args: argparse.Namespace) -> int:
    from movebench.cli import parse_env_ids
    from movebench.runner import run_eval

    executor = executor_from_args(args)  # a bad --executor combination fails before anything loads
    spec = spec_from_args(args, parse_env_ids(args.envs), args.trials, seed_offset=args.seed_offset)
    records = run_eval(spec, args.out, executor=executor, progress=not args.quiet)
    print(write_outputs(records, args.out))
    return 0


def executor_from_args(args: argparse.Namespace) -> Executor:
    """The :class:`movebench.executors.Executor` of ``--executor/--workers/--ray-address``."""
    from movebench.executors import make_executor

    if args.ray_address is not None and args.executor != "ray":
        raise SystemExit(f"--ray-address: only with --executor ray (got --executor {args.executor})")
    if args.workers < 1:
        raise SystemExit(f"--workers: expected an int >= 1, got {args.workers}")
    try:
        return make_executor(args.executor, workers=args.workers, ray_address=args.ray_address)
    except (ValueError, ImportError) as exc:
        raise SystemExit(f"--executor {args.executor}: {exc}") from exc


def add_report_parser(sub) -> None:
    p = sub.add_parser("report", help="rebuild report.md / report.json / plots from a results folder")
    p.add_argument("--results", required=True, nargs="+", metavar="DIR",
                   help="folder(s) with *.jsonl results files; several combine runs whose episodes do not overlap")
    p.add_argument("--out", default=None, help="output folder (default: the results folder)")
    p.add_argument("--bare", default="open_loop", help="wrapper the gains are measured against")


def cmd_report(args: argparse.Namespace) -> int:
    from movebench.runner import load_results

    try:
        records, sources = load_results(*args.results)
    except ValueError as exc:
        raise SystemExit(f"--{exc}") from exc  # "--results: ..."
    if not records:
        raise SystemExit(f"--results: no episode records in {args.results} (expected *.jsonl files)")
    out = Path(args.out or args.results[0])
    md = write_outputs(records, out, bare_wrapper=args.bare)
    md += "\n" + sources_markdown(sources)
    (out / "report.md").write_text(md)
    print(md)
    return 0


def sources_markdown(sources: Sequence[dict]) -> str:
    """A "Sources" section: which results file (and code version) each row comes from."""
    lines = ["## Sources", "", "| file | policy | wrapper | episodes | git commit | PPC overrides |", "|---|---|---|---|---|---|"]
    for s in sources:
        code = s["code"]
        commit = (code.get("git_commit") or "-")[:10] + (" (+diff)" if code.get("git_diff_sha256") else "")
        ppc = "-" if s["ppc"] is None else _ppc_overrides_text(s["ppc"])
        lines.append(f"| `{Path(s['file']).name}` | {s['policy']} | {s['wrapper']} | {s['episodes']} | `{commit}` | {ppc} |")
    return "\n".join(lines) + "\n"


def _ppc_overrides_text(ppc: dict) -> str:
    """The fields of a recorded PPCConfig that differ from the deployment defaults."""
    from dataclasses import asdict

    from movebench.results import json_safe
    from ppc_opt import PPCConfig

    default = json_safe(asdict(PPCConfig()))
    diff = [f"{k}={v}" for k, v in ppc.items() if default.get(k) != v]
    return ", ".join(diff) if diff else "none"
