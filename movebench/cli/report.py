"""``movebench report``: rebuild ``report.md`` / ``report.json`` / plots from results files alone.

    movebench report --results runs/scripted [runs/more ...] [--out DIR] [--bare open_loop]
"""
from __future__ import annotations

import argparse
from pathlib import Path

from movebench.evaluation.runner import load_results
from movebench.reporting.outputs import sources_markdown, write_outputs


def add_parser(sub) -> None:
    p = sub.add_parser("report", help="rebuild report.md / report.json / plots from a results folder")
    p.add_argument("--results", required=True, nargs="+", metavar="DIR",
                   help="folder(s) with *.jsonl results files; several combine runs whose episodes do not overlap")
    p.add_argument("--out", default=None, help="output folder (default: the results folder)")
    p.add_argument("--bare", default="open_loop", help="wrapper the gains are measured against")


def run(args: argparse.Namespace) -> int:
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
