"""Are two ``movebench eval`` folders the same episodes, bit for bit (timings aside)?

    python scripts/compare_results.py RUNS_A RUNS_B [--show 5] [--allow-added]

Reads every results file (``*.jsonl``) of both folders, pairs the records by episode
key (env, policy, wrapper, seed) and compares each pair's
:func:`~movebench.evaluation.results.record_outcome` (the whole record without the
fields named in ``TIMING_KEYS``): outcome, steps, TCP and object paths, every chunk
reset's trace, violations. Floats are compared exactly (JSON round trip), so
"identical" means bit-identical. The run headers are compared too, less the code
version (which is the point of the comparison: two commits).

Prints one row per results file and exits 0 only when every episode of each folder
has an identical twin in the other. ``--allow-added`` accepts fields that only B's
records have (a newer code version that records more, e.g. a new trace field): every
field both have must still be identical.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from movebench.evaluation.results import read_results, record_outcome

#: Header fields that may differ between the two runs being compared: the code
#: version (``config.code``), the hash that covers it, and the creation time.
IGNORED_HEADER_KEYS = frozenset({"code", "config_hash", "created_utc"})


def diff_paths(a: Any, b: Any, prefix: str = "", *, allow_added: bool = False) -> list[str]:
    """Dotted paths at which two JSON values differ (exact comparison); with
    ``allow_added``, keys that only ``b`` has are not differences."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b), key=str):
            if k not in a and allow_added:
                continue
            if k not in a or k not in b:
                out.append(f"{prefix}{k} (only in {'B' if k not in a else 'A'})")
            else:
                out.extend(diff_paths(a[k], b[k], f"{prefix}{k}.", allow_added=allow_added))
        return out
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{prefix.rstrip('.')} (length {len(a)} vs {len(b)})"]
        return [p for i, (x, y) in enumerate(zip(a, b))
                for p in diff_paths(x, y, f"{prefix}{i}.", allow_added=allow_added)]
    return [] if a == b and type(a) is type(b) else [prefix.rstrip(".")]


def _load(folder: Path) -> dict[str, tuple[dict, dict]]:
    """results-file name -> (header config, {episode key: outcome})."""
    files = sorted(folder.glob("*.jsonl"))
    if not files:
        raise SystemExit(f"{folder}: no results files (*.jsonl)")
    out = {}
    for f in files:
        header, records = read_results(f)
        out[f.name] = (header, {str(r.key): record_outcome(r) for r in records})
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("a", type=Path, help="first results folder")
    p.add_argument("b", type=Path, help="second results folder")
    p.add_argument("--show", type=int, default=5, help="differing fields shown per differing episode")
    p.add_argument("--allow-added", action="store_true", help="accept fields that only B's records have")
    args = p.parse_args(argv)
    a, b = _load(args.a), _load(args.b)
    ok = set(a) == set(b)
    print(f"{'results file':<42} {'episodes':>8} {'identical':>9} {'differ':>6} {'only A':>6} {'only B':>6}")
    total = same = 0
    for name in sorted(set(a) | set(b)):
        if name not in a or name not in b:
            print(f"{name:<42} only in {'B' if name not in a else 'A'}")
            continue
        (ha, ra), (hb, rb) = a[name], b[name]
        hdiff = [d for d in diff_paths(ha, hb, allow_added=args.allow_added) if d.split(".")[0] not in IGNORED_HEADER_KEYS
                 and not any(part in IGNORED_HEADER_KEYS for part in d.split("."))]
        common = sorted(set(ra) & set(rb))
        differing = [k for k in common if diff_paths(ra[k], rb[k], allow_added=args.allow_added)]
        only_a, only_b = len(set(ra) - set(rb)), len(set(rb) - set(ra))
        total += len(common)
        same += len(common) - len(differing)
        print(f"{name:<42} {len(common):>8} {len(common) - len(differing):>9} {len(differing):>6} {only_a:>6} {only_b:>6}")
        for d in hdiff:
            print(f"    header differs: {d}")
        for k in differing[:10]:
            paths = diff_paths(ra[k], rb[k], allow_added=args.allow_added)
            print(f"    {k}: {len(paths)} fields differ, e.g. {', '.join(paths[:args.show])}")
        ok = ok and not hdiff and not differing and not only_a and not only_b
    print(f"{same} of {total} paired episodes identical" + ("" if ok else " (NOT all identical)"))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
