"""The evaluation runner: chunk policy x execution wrapper x MoveBench env x seeds (SPEC §7).

:func:`run_eval` runs (or resumes) an :class:`~movebench.evaluation.spec.EvalSpec`
into a folder. Every (policy, wrapper) pair writes its own append-only results file
(:class:`movebench.evaluation.results.ResultsFile`) in the output folder, one line per
finished episode, so an interrupted run resumes by episode key and loses nothing;
:func:`load_results` reads every file of one or more folders back for the report
(:mod:`movebench.reporting.report`).

Parallel workers are processes (ManiSkill's CPU backend runs one env per process): a
local process pool or Ray actors (:mod:`movebench.evaluation.executors`); each episode
depends only on its key (:mod:`movebench.evaluation.episode`), so results are identical
for any worker count and executor, and only this process writes the results files.
"""
from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from contextlib import closing
from pathlib import Path
from typing import Any

from tqdm import tqdm

from movebench.evaluation.executors import Executor, ProcessExecutor
from movebench.evaluation.results import (
    RESULTS_SUFFIX,
    EpisodeKey,
    EpisodeRecord,
    ResultsFile,
    read_results,
    results_files,
    run_config,
)
from movebench.evaluation.spec import EvalSpec, policy_name
from movebench.evaluation.worker import ENV_CONFIG, build_wrapper, make_policy, policy_config
from movebench.robot.kinematics import XArm6Kinematics


def results_config(spec: EvalSpec, wrapper: Any, policy: Any) -> dict[str, Any]:
    """The configuration a results file of ``spec`` under ``wrapper`` records (and resumes on)."""
    return run_config(policy=policy_config(spec.policy, policy), wrapper=wrapper.config(),
                      env={"max_steps": spec.max_steps, **ENV_CONFIG})


def results_path(out_dir: Path, spec: EvalSpec, wrapper: str) -> Path:
    safe = policy_name(spec.policy).replace(":", "_").replace(os.sep, "_")
    return out_dir / f"{safe}__{wrapper}{RESULTS_SUFFIX}"


def run_eval(spec: EvalSpec, out_dir: str | os.PathLike, *, workers: int = 1, executor: Executor | None = None,
             progress: bool = True, on_record: Callable[[EpisodeRecord], None] | None = None) -> list[EpisodeRecord]:
    """Run (or resume) ``spec`` into ``out_dir``; return every record of the run's keys.

    Episodes already in a results file are skipped; a results file whose recorded
    configuration differs from this run's is refused
    (:class:`movebench.evaluation.results.ResultsConfigMismatch`).

    Parameters
    ----------
    workers : int
        Worker processes of the default executor
        (:class:`movebench.evaluation.executors.ProcessExecutor`); 1 runs in this process.
    executor : Executor, optional
        Where episodes run (:func:`movebench.evaluation.executors.make_executor`), e.g. a
        :class:`~movebench.evaluation.executors.RayExecutor`; its own ``workers`` then counts.
        Records come back to this process, which alone writes the results files.
    """
    if executor is None:
        executor = ProcessExecutor(workers)
    elif workers != 1:
        raise ValueError(f"workers: give the worker count to the executor ({type(executor).__name__}"
                         f"(workers=...)), not to run_eval as well; got workers={workers}")
    probe_policy = make_policy(spec.policy)  # a bad checkpoint fails before the folder is made
    kin = XArm6Kinematics()
    # Every wrapper is built first: one the policy cannot run fails before the folder is made.
    configs = {w: results_config(spec, build_wrapper(w, probe_policy, spec, kin), probe_policy) for w in spec.wrappers}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, ResultsFile] = {}
    todo: list[EpisodeKey] = []
    for w in spec.wrappers:
        files[w] = ResultsFile(results_path(out, spec, w), configs[w])
        todo.extend(files[w].pending(spec.keys(w)))
    # Seed-major, every env and wrapper per seed: a partial run already compares every
    # method on every env over the same seeds.
    todo.sort(key=lambda k: (k.seed, k.env, k.wrapper))
    try:
        _execute(todo, spec, files, executor, progress, on_record, policy=probe_policy)
    finally:
        for f in files.values():
            f.close()
    records = []
    for w, f in files.items():
        wanted = set(spec.keys(w))
        records.extend(r for r in f.sorted_records() if r.key in wanted)
    return sorted(records, key=lambda r: r.key)


def _execute(todo: Sequence[EpisodeKey], spec: EvalSpec, files: dict[str, ResultsFile], executor: Executor,
             progress: bool, on_record: Callable[[EpisodeRecord], None] | None, *, policy: Any = None) -> None:
    """Append every record the executor yields, as it arrives (one writer: this process).

    ``policy``: the driver's loaded policy, handed to the executor (not loaded twice)."""
    if not todo:
        return
    bar = _progress(len(todo), progress)
    # closing(): an exception here (or Ctrl-C) stops the executor's workers at once.
    with bar, closing(executor.run(spec, todo, policy=policy)) as records:
        for rec in records:
            files[rec.key.wrapper].append(rec)
            if on_record is not None:
                on_record(rec)
            bar.update(1)
            bar.set_postfix_str(f"{rec.key.env.removeprefix('MoveBench-')} {rec.key.wrapper} "
                                f"seed {rec.key.seed}: {'ok' if rec.success else 'fail'}")


def _progress(total: int, enabled: bool):
    return tqdm(total=total, disable=not enabled, unit="ep", dynamic_ncols=True, desc="movebench eval")


def load_results(*out_dirs: str | os.PathLike) -> tuple[list[EpisodeRecord], list[dict[str, Any]]]:
    """Every episode record of every results file in ``out_dirs`` (sorted by key), and
    each file's provenance, from one pass over the files.

    Several folders combine runs, e.g. new wrappers beside an earlier bare run; an
    episode key found in two files is refused (ValueError naming both), since the
    report would otherwise count it twice, and so are two files of one policy run under
    different conditions (env configuration, inference delay, timing), whose episodes the
    report would pair. A provenance row holds the file, policy,
    wrapper, episode count, code version (git commit, uncommitted-diff hash) and the
    PPC configuration.
    """
    records: list[EpisodeRecord] = []
    sources: list[dict[str, Any]] = []
    seen: dict[EpisodeKey, Path] = {}
    # What every wrapper of one policy must share for its episodes to pair: the env
    # configuration (max_steps ...), the inference delay and the timing.
    conditions: dict[Any, tuple[dict[str, Any], Path]] = {}
    for path, header, recs in _results_files(out_dirs):
        cfg = header.get("config", {})
        wrapper = cfg.get("wrapper", {})
        policy = cfg.get("policy", {}).get("spec")
        cond = {"env": cfg.get("env"), "delay_steps": wrapper.get("delay_steps"), "timing": wrapper.get("timing")}
        if policy in conditions and conditions[policy][0] != cond:
            first, where = conditions[policy]
            diff = {k: (first.get(k), cond.get(k)) for k in sorted(set(first) | set(cond)) if first.get(k) != cond.get(k)}
            raise ValueError(f"results: {where} and {path} ran {policy!r} under different conditions {diff}; "
                             "a report pairs their episodes, so combine only runs of one delay, timing and env")
        conditions.setdefault(policy, (cond, path))
        for r in recs:
            if r.key in seen:
                raise ValueError(f"results: episode {r.key} is in both {seen[r.key]} and {path}; "
                                 "pass folders whose runs do not overlap")
            seen[r.key] = path
        records.extend(recs)
        sources.append({"file": str(path), "policy": policy,
                        "wrapper": wrapper.get("name"), "episodes": len(recs), "code": cfg.get("code", {}),
                        "ppc": wrapper.get("ppc")})
    return sorted(records, key=lambda r: r.key), sources


def load_records(*out_dirs: str | os.PathLike) -> list[EpisodeRecord]:
    """The records of :func:`load_results`."""
    return load_results(*out_dirs)[0]


def results_sources(*out_dirs: str | os.PathLike) -> list[dict[str, Any]]:
    """The provenance rows of :func:`load_results`."""
    return load_results(*out_dirs)[1]


def _results_files(out_dirs: Sequence[str | os.PathLike]):
    if not out_dirs:
        raise ValueError("results: expected at least one results folder")
    for d in out_dirs:
        if not Path(d).is_dir():
            raise ValueError(f"results: {str(d)!r} is not a folder")
        for p in results_files(d):
            header, recs = read_results(p)
            yield p, header, recs
