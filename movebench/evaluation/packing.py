"""Packed results for publication: what ``docs/results`` ships (issue 11, "Records anyone can recompute").

A packed file is a results file (:mod:`movebench.evaluation.results`: header line, one
record per line, canonical JSON) with three differences:

* LZMA-compressed, named ``<name>.jsonl.xz`` (:data:`~movebench.evaluation.results.PACKED_SUFFIX`);
  :func:`~movebench.evaluation.results.read_results` and every report read it as they read
  a plain file, and nothing appends to it;
* the per-step trajectories (``extra["trajectory"]``, 2 x 3 floats per env step, about
  half of a record) are dropped, except for the episodes named in ``keep_trajectory``
  (the pair the report's trajectory plot shows);
* the records are the file's final ones, sorted by key (an errored episode that a
  ``retry_errors`` run superseded appears once, as its new record).

Every other field is copied as it was measured, timings included, so a report built
from the packed folder is the published one; ``movebench report --results <packed>``
(or ``movebench ablate ... --report-only``) rebuilds it byte for byte, which
``tests/movebench/test_published_results.py`` checks for every folder under
``docs/results``.
"""
from __future__ import annotations

import json
import lzma
import os
from collections.abc import Collection, Sequence
from pathlib import Path

from movebench.evaluation.results import (
    PACKED_SUFFIX,
    RESULTS_SUFFIX,
    EpisodeKey,
    EpisodeRecord,
    read_results,
    results_files,
)
from movebench.jsonsafe import canonical_json

#: LZMA preset of packed files (the smallest output; packing is a one-off).
LZMA_PRESET = 9 | lzma.PRESET_EXTREME


def pack_file(src: str | os.PathLike, dest: str | os.PathLike, *,
              keep_trajectory: Collection[EpisodeKey] = ()) -> int:
    """Pack one results file ``src`` into ``dest`` (a ``*.jsonl.xz`` path); return its record count.

    Parameters
    ----------
    src : path-like
        A plain (or already packed) results file.
    dest : path-like
        Must end with ``.jsonl.xz`` and not exist.
    keep_trajectory : collection of EpisodeKey
        Episodes whose ``extra["trajectory"]`` is kept.

    Raises
    ------
    ValueError
        ``dest`` has another suffix or exists.
    movebench.evaluation.results.CorruptResultsError
        ``src`` is not a results file.
    """
    src, dest = Path(src), Path(dest)
    if not dest.name.endswith(PACKED_SUFFIX):
        raise ValueError(f"dest: expected a file name ending with {PACKED_SUFFIX!r}, got {dest.name!r}")
    if dest.exists():
        raise ValueError(f"dest: {dest} exists; packing never overwrites (remove it to pack again)")
    header, records = read_results(src)
    _write_packed(dest, header, records, keep_trajectory)
    return len(records)


def _write_packed(dest: Path, header: dict, records: Sequence[EpisodeRecord],
                  keep_trajectory: Collection[EpisodeKey]) -> None:
    keep = set(keep_trajectory)
    lines = [canonical_json(header)]
    for rec in records:
        obj = rec.to_json()
        if rec.key not in keep:
            obj["extra"].pop("trajectory", None)
        lines.append(canonical_json(obj))
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_name(dest.name + ".part")
    tmp.write_bytes(lzma.compress(("\n".join(lines) + "\n").encode(), preset=LZMA_PRESET))
    tmp.replace(dest)              # a killed packer leaves no half-written .jsonl.xz


def packed_name(src: Path) -> str:
    """``a__b.jsonl`` -> ``a__b.jsonl.xz`` (a packed name stays as it is)."""
    name = src.name
    if name.endswith(PACKED_SUFFIX):
        return name
    if not name.endswith(RESULTS_SUFFIX):
        raise ValueError(f"src: {src} is not a results file (*{RESULTS_SUFFIX} or *{PACKED_SUFFIX})")
    return name + ".xz"


#: A published folder's report (``movebench report`` / ``movebench ablate``): names its study.
REPORT_JSON = "report.json"


def _named_study(folder: Path, arg: str) -> tuple[bool, str | None]:
    """``(folder has a report.json, the study it names)``; None: a run's report (``movebench report``)."""
    f = folder / REPORT_JSON
    if not f.is_file():
        return False, None
    try:
        report = json.loads(f.read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"{arg}: {f} is not a movebench report ({exc})") from None
    if not isinstance(report, dict) or not isinstance(report.get("study", ""), str):
        raise ValueError(f"{arg}: {f} is not a movebench report (a JSON object whose 'study', if any, is a name)")
    return True, report.get("study")


def _policy_spec(header: dict) -> str:
    """The policy spec of a results file's header."""
    return str(header.get("config", {}).get("policy", {}).get("spec"))


def _policy(path: Path) -> str:
    """The policy spec of a results file, from its header line alone (no record is read)."""
    opener = lzma.open if path.name.endswith(PACKED_SUFFIX) else open
    with opener(path, "rt") as f:
        return _policy_spec(json.loads(f.readline()))


def _check_one_report(sources: Sequence[tuple[Path, bool]], out: Path, policies: Collection[str]) -> None:
    """Refuse a packing that would mix two reports' records in ``out``.

    Packing beside published records is allowed (a second batch of wrappers into a run's
    folder, more variants into the same study's folder, docs/results.md); what is refused:
    run and study folders in one call, two studies in one call, a study into a folder
    whose ``report.json`` names another study (or a run's report; a study source must then
    name its own), a run into a study's folder, and records of a policy that ``out``'s
    packed records do not have. ``sources``: ``(folder, is a study)`` pairs.
    """
    studies = [s for s, is_study in sources if is_study]
    runs = [s for s, is_study in sources if not is_study]
    if studies and runs:
        raise ValueError(f"results: {runs[0]} is a run folder and {studies[0]} a study folder; "
                         "pack each into a folder of its own")
    names = {s: _named_study(s, "results")[1] for s in studies}
    if len(set(names.values()) - {None}) > 1:
        raise ValueError(f"results: {sorted(set(names.values()) - {None})} are different studies; "
                         "pack each into a folder of its own")
    has_report, out_study = _named_study(out, "out")
    if has_report:
        for s, name in names.items():
            if name is None or name != out_study:
                what = f"study {name!r}" if name else "a study without report.json"
                there = f"study {out_study!r}" if out_study else "a run"
                raise ValueError(f"out: {out} publishes {there}; packing {what} ({s}) there would mix the "
                                 "two reports' records (pack into a folder of its own)")
        if runs and out_study is not None:
            raise ValueError(f"out: {out} publishes study {out_study!r}; packing a run ({runs[0]}) there "
                             "would mix the two reports' records (pack into a folder of its own)")
    if out.is_dir():
        held = {_policy(f) for d in [out, *(d for d in out.iterdir() if d.is_dir())] for f in results_files(d)}
        extra = sorted(set(policies) - held)
        if held and extra:
            raise ValueError(f"out: {out} holds records of {sorted(held)}; packing records of {extra} there "
                             "would mix two policies' reports (pack into a folder of its own)")


def pack_folders(sources: Sequence[str | os.PathLike], dest: str | os.PathLike, *,
                 keep_trajectory: Collection[EpisodeKey] = ()) -> list[tuple[Path, Path, int]]:
    """Pack every results file of ``sources`` into ``dest``, keeping each file's sub-folder.

    A results file directly in a source folder goes to ``dest/``; one in a sub-folder
    ``S/v/`` (an ablation's variant folder) goes to ``dest/v/``. Everything is checked,
    every source file read and parsed, before the first file is written.

    Parameters
    ----------
    sources : sequence of path-like
        Run folders (``movebench eval --out``) or study folders (``movebench ablate --out``).
    dest : path-like
        Output folder (created); may hold other files (the report), not these.
    keep_trajectory : collection of EpisodeKey
        Episodes whose trajectory is kept (:func:`pack_file`).

    Returns
    -------
    list of (source file, packed file, records)

    Raises
    ------
    ValueError
        A source is not a folder or holds no results file; two sources would write the
        same packed file; a packed file exists already; the packing would mix two
        reports' records (:func:`_check_one_report`: run and study folders or two
        studies in one call, ``dest``'s ``report.json`` naming another study or a run,
        a study source without its ``report.json`` beside a published report, a policy
        that ``dest``'s records do not have); a ``report.json`` that is not a report.
    movebench.evaluation.results.CorruptResultsError
        A source file is not a results file (nothing written).
    """
    if not sources:
        raise ValueError("results: expected at least one results folder")
    out = Path(dest)
    plan: dict[Path, Path] = {}
    kinds: list[tuple[Path, bool]] = []
    for s in map(Path, sources):
        if not s.is_dir():
            raise ValueError(f"results: {str(s)!r} is not a folder")
        files = {d: results_files(d) for d in [s, *sorted(d for d in s.iterdir() if d.is_dir())]}
        kinds.append((s, any(fs for d, fs in files.items() if d != s)))    # variant folders: a study
        found = False
        for d, fs in files.items():
            for f in fs:
                target = out / d.relative_to(s) / packed_name(f)
                if target in plan:
                    raise ValueError(f"results: {f} and {plan[target]} would both be packed into {target}")
                if target.exists():
                    raise ValueError(f"out: {target} exists; packing never overwrites (remove it to pack again)")
                plan[target] = f
                found = True
        if not found:
            raise ValueError(f"results: no results files (*{RESULTS_SUFFIX}) in {str(s)!r} or its sub-folders")
    parsed = {target: read_results(src) for target, src in plan.items()}
    _check_one_report(kinds, out, {_policy_spec(h) for h, _ in parsed.values()})
    out_rows = []
    for target, (header, records) in parsed.items():
        _write_packed(target, header, records, keep_trajectory)
        out_rows.append((plan[target], target, len(records)))
    return out_rows
