"""Append-only JSONL results file with resume by episode key (SPEC §7, §10).

Format (one JSON object per line, UTF-8, keys sorted)::

    {"kind": "movebench-results", "format": 1, "config": {...}, "config_hash": "<sha256>",
     "created_utc": "..."}                                      <- line 1: the header
    {"key": {"env": ..., "policy": ..., "wrapper": ..., "seed": 0}, "success": true, ...}
    ...                                                         <- one line per episode

* **Header.** ``config`` is the run configuration -- everything that determines an
  episode's outcome: policy, wrapper, PPC config, velocity source, latency, env
  options and the code version (:func:`code_version`: package version, git commit
  and a hash of the uncommitted diff). Which episodes to run (envs, trial count) is
  *not* part of it, so a run can be extended. ``config_hash`` is the SHA-256 of its
  canonical JSON.
* **Resume.** Opening an existing file with :class:`ResultsFile` checks the recorded
  configuration against the run's: a different one is refused with
  :class:`ResultsConfigMismatch` naming the differing entries. Episodes whose key is
  present are skipped (:meth:`ResultsFile.pending`).
* **A killed writer.** Each record is written as one ``write`` of the whole line,
  then flushed and ``fsync``-ed (one fsync per episode: episodes take seconds, an
  fsync milliseconds). A kill can only leave a last line without its newline: it is
  detected when the file is opened, cut off, and that episode runs again. A broken
  line *with* its newline is corruption, not a kill: :class:`CorruptResultsError`.
* **Duplicates.** Appending a key already present raises
  :class:`DuplicateEpisodeError` -- except over an episode that raised, when the
  file is opened with ``retry_errors=True``: the new record then supersedes it (the
  later line wins on reading).
* **Episodes that raise** are recorded with their error text and ``success =
  False``; the run goes on and the report counts them as failures *and* lists them
  (docs/evaluation.md).
* **Several workers.** One writer: the parent process owns the file (an exclusive
  ``flock`` refuses a second writer) and appends the records its workers send back;
  :func:`read_results` returns records sorted by key, so the final table is the same
  for any worker count or completion order.
* **Packed (shipped) files.** ``<name>.jsonl.xz`` is the same format, LZMA-compressed
  (:mod:`movebench.evaluation.packing` writes them for ``docs/results``): read by
  :func:`read_results` like a plain file, never resumed or appended to.
"""
from __future__ import annotations

import datetime as _dt
import fcntl
import hashlib
import json
import lzma
import math
import os
import subprocess
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from movebench.envs.constants import DT_S
from movebench.jsonsafe import canonical_json, json_safe  # noqa: F401  (re-exported)

KIND = "movebench-results"
FORMAT_VERSION = 1
#: Name endings of results files: written (plain) and packed (LZMA, read-only).
RESULTS_SUFFIX = ".jsonl"
PACKED_SUFFIX = ".jsonl.xz"


class ResultsError(RuntimeError):
    """Base class of results-file errors."""


class ResultsConfigMismatch(ResultsError):
    """The file was written by a run with a different configuration."""


class CorruptResultsError(ResultsError):
    """A line other than a truncated last one does not parse."""


class DuplicateEpisodeError(ResultsError):
    """An episode key is recorded twice."""


class ResultsLockedError(ResultsError):
    """Another process is writing the file."""


def config_hash(config: dict) -> str:
    """SHA-256 hex digest of the canonical JSON of ``config``."""
    return hashlib.sha256(canonical_json(config).encode()).hexdigest()


def code_version(repo_dir: str | os.PathLike | None = None) -> dict[str, Any]:
    """Version of the code that produced the results.

    Returns
    -------
    dict
        ``package``: installed ``ppc-opt`` version (None if not installed);
        ``git_commit``: HEAD commit of ``repo_dir`` (default: this file's checkout),
        None outside git; ``git_diff_sha256``: hash of ``git diff HEAD`` (tracked
        files), None when the tree is clean. Two runs with the same commit and the
        same uncommitted edits get the same version.
    """
    try:
        from importlib.metadata import PackageNotFoundError, version
        try:
            pkg: str | None = version("ppc-opt")
        except PackageNotFoundError:
            pkg = None
    except ImportError:  # pragma: no cover
        pkg = None
    cwd = Path(repo_dir) if repo_dir is not None else Path(__file__).resolve().parent
    commit = diff_hash = None
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True,
                                timeout=10, check=True).stdout.strip() or None
        diff = subprocess.run(["git", "diff", "HEAD", "--"], cwd=cwd, capture_output=True, timeout=30,
                              check=True).stdout
        diff_hash = hashlib.sha256(diff).hexdigest() if diff else None
    except (OSError, subprocess.SubprocessError):
        pass
    return {"package": pkg, "git_commit": commit, "git_diff_sha256": diff_hash}


@dataclass(frozen=True, order=True)
class EpisodeKey:
    """Identity of one episode: ``(env, policy, wrapper, seed)``; sorts in that order."""

    env: str
    policy: str
    wrapper: str
    seed: int

    def __post_init__(self) -> None:
        for nm in ("env", "policy", "wrapper"):
            if not isinstance(getattr(self, nm), str) or not getattr(self, nm):
                raise ValueError(f"EpisodeKey.{nm}: expected a non-empty str, got {getattr(self, nm)!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)):
            raise ValueError(f"EpisodeKey.seed: expected an int, got {self.seed!r}")
        object.__setattr__(self, "seed", int(self.seed))

    def to_dict(self) -> dict[str, Any]:
        return {"env": self.env, "policy": self.policy, "wrapper": self.wrapper, "seed": self.seed}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> EpisodeKey:
        return cls(d["env"], d["policy"], d["wrapper"], d["seed"])

    def __str__(self) -> str:
        return f"{self.env}/{self.policy}/{self.wrapper}/seed={self.seed}"


#: Violation kinds the runner counts per executed chunk (Pinocchio checks, SPEC §5/§6).
VIOLATION_KINDS: tuple[str, ...] = ("reachability", "joint_velocity", "workspace", "vmax")


@dataclass
class EpisodeRecord:
    """One finished episode (a results line).

    Attributes
    ----------
    key : EpisodeKey
    success : bool
        Grasped and lifted >= 30 mm (SPEC §6); False for an episode that raised.
    steps : int
        Env steps taken.
    policy_calls : int
    error : str or None
        ``"ExceptionType: message"`` when the episode raised.
    min_tcp_obj_dist_m : float or None
        Minimum TCP-object distance over the episode (m).
    violations : dict of str to int
        Executed chunks violating each kind in :data:`VIOLATION_KINDS`.
    chunks_checked : int
        Executed chunks checked.
    env_step_s : list of float
        Wall time of each env step (s).
    wrapper : dict
        ``wrapper.diagnostics()`` (chunk resets, overhead, PPC trace).
    extra : dict
        Anything else (object name, target speed m/s, trajectories for plots).
    """

    key: EpisodeKey
    success: bool
    steps: int
    policy_calls: int = 0
    error: str | None = None
    min_tcp_obj_dist_m: float | None = None
    violations: dict[str, int] = field(default_factory=dict)
    chunks_checked: int = 0
    env_step_s: list[float] = field(default_factory=list)
    wrapper: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.key, EpisodeKey):
            raise ValueError(f"EpisodeRecord.key: expected an EpisodeKey, got {type(self.key).__name__}")
        self.success = bool(self.success)
        if self.error is not None and self.success:
            raise ValueError(f"EpisodeRecord {self.key}: an episode that raised cannot be a success")

    @classmethod
    def failed(cls, key: EpisodeKey, exc: BaseException | str, steps: int = 0, **kw: Any) -> EpisodeRecord:
        """The record of an episode that raised ``exc`` (counted as a failure)."""
        err = exc if isinstance(exc, str) else f"{type(exc).__name__}: {exc}"
        return cls(key=key, success=False, steps=steps, error=err, **kw)

    def to_json(self) -> dict[str, Any]:
        return json_safe({
            "key": self.key.to_dict(), "success": self.success, "steps": self.steps,
            "policy_calls": self.policy_calls, "error": self.error,
            "min_tcp_obj_dist_m": self.min_tcp_obj_dist_m, "violations": self.violations,
            "chunks_checked": self.chunks_checked, "env_step_s": self.env_step_s,
            "wrapper": self.wrapper, "extra": self.extra,
        })

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> EpisodeRecord:
        return cls(key=EpisodeKey.from_dict(d["key"]), success=d["success"], steps=d["steps"],
                   policy_calls=d.get("policy_calls", 0), error=d.get("error"),
                   min_tcp_obj_dist_m=d.get("min_tcp_obj_dist_m"), violations=dict(d.get("violations") or {}),
                   chunks_checked=d.get("chunks_checked", 0), env_step_s=list(d.get("env_step_s") or []),
                   wrapper=dict(d.get("wrapper") or {}), extra=dict(d.get("extra") or {}))


#: Record fields that are wall-clock measurements: they differ between any two runs of
#: the same episode, and :func:`record_outcome` drops them wherever they occur.
#:
#: * ``env_step_s`` -- the record's wall time of each ``env.step`` (s, one per step);
#: * ``overhead_s`` -- the wrapper's per-chunk-reset overhead list and each reset's
#:   own entry (s);
#: * ``wall_s`` -- a reset's wall time of taking in the chunk, and a PPC trace entry's
#:   wall time of the whole ``PPC.correct`` call (s);
#: * ``policy_s`` -- a reset's policy-call compute time (s);
#: * ``jacobian_s`` -- a PPC reset's Jacobian evaluation time (s);
#: * ``reach_s`` -- a PPC reset's time to build the reachability rows (s);
#: * ``solve_time_s`` -- a PPC trace entry's solver time (s).
TIMING_KEYS: frozenset[str] = frozenset({"env_step_s", "overhead_s", "wall_s", "policy_s", "jacobian_s", "reach_s",
                                         "solve_time_s"})


def record_outcome(record: EpisodeRecord) -> dict[str, Any]:
    """``record`` as JSON data (:meth:`EpisodeRecord.to_json`) without its timings.

    Drops every field named in :data:`TIMING_KEYS`, at any depth (the record, the
    wrapper diagnostics, each chunk reset and each PPC trace entry); everything else
    is kept: key, success, steps, policy calls, error, closest TCP-object distance,
    violations, chunks checked, the wrapper's resets (ticks, padding, velocity,
    active constraints, ...) and PPC trace (alpha, mode, gates, solver status and
    iterations, ...) and ``extra`` (object, target speed, trajectories). Two runs of
    the same episode key -- any worker count, executor, or with rendering -- must
    give equal outcomes.
    """
    def strip(x: Any) -> Any:
        if isinstance(x, dict):
            return {k: strip(v) for k, v in x.items() if k not in TIMING_KEYS}
        if isinstance(x, list):
            return [strip(v) for v in x]
        return x

    return strip(record.to_json())


def run_config(*, policy: dict[str, Any], wrapper: dict[str, Any], env: dict[str, Any] | None = None,
               extra: dict[str, Any] | None = None, repo_dir: str | os.PathLike | None = None) -> dict[str, Any]:
    """The run configuration recorded in the header (and compared on resume).

    Parameters
    ----------
    policy : dict
        Policy identity and parameters (name, checkpoint path and its SHA-256, chunk size).
    wrapper : dict
        ``wrapper.config()``: wrapper parameters, latency, and for PPC its config and
        velocity source.
    env : dict, optional
        Env options that change outcomes (control mode, max steps, sim frequency).
    extra : dict, optional
        Anything else that changes outcomes.
    """
    return json_safe({"policy": policy, "wrapper": wrapper, "env": env or {}, "extra": extra or {},
                      "code": code_version(repo_dir)})


class EpisodeRecorder:
    """Collects one episode's per-step data into an :class:`EpisodeRecord` (runner glue).

    Per step: :meth:`step` with the snapshot the wrapper saw, the executed action and
    the env step's wall time. Per executed chunk: :meth:`chunk_checked` with the
    violation flags of the runner's Pinocchio / limit checks. At the end:
    :meth:`finish` (or :meth:`fail` when the episode raised).

    Parameters
    ----------
    key : EpisodeKey
    keep_trajectory : bool
        Store TCP and object positions per step in ``extra["trajectory"]`` (for
        :func:`movebench.reporting.plots.plot_trajectories`; ~10 kB per episode).
    grasp_radius_m : float
        ``extra["target_speed_mps"]`` is the mean planar speed the simulator reports
        for the object up to the first tick the TCP comes this close (afterwards the
        object may move with the hand); ``extra["target_accel_mps2"]`` the median, over
        the same ticks, of the planar acceleration ``|v_t - v_{t-1}| / DT_S`` (the median
        leaves out the edge reflections' and teleports' one-tick jumps).
    """

    def __init__(self, key: EpisodeKey, *, keep_trajectory: bool = False, grasp_radius_m: float = 0.03) -> None:
        self.key = key
        self.keep_trajectory = keep_trajectory
        self.grasp_radius_m = float(grasp_radius_m)
        self.steps = 0
        self.min_dist = math.inf
        self.env_step_s: list[float] = []
        self.violations = {k: 0 for k in VIOLATION_KINDS}
        self.chunks_checked = 0
        self._violating: list[list[Any]] = []
        self._speeds: list[float] = []
        self._accels: list[float] = []
        self._prev_vel: np.ndarray | None = None
        self._reached = False
        self._tcp: list[list[float]] = []
        self._obj: list[list[float]] = []

    def step(self, obs: Any, action: np.ndarray, env_step_s: float) -> None:
        """Record one env step: ``obs`` is the :class:`~movebench.policies.Snapshot` acted on."""
        d = float(np.linalg.norm(obs.tcp_pos_m - obs.obj_pos_m))
        self.min_dist = min(self.min_dist, d)
        if d < self.grasp_radius_m:
            self._reached = True
        if not self._reached:
            vel = np.asarray(obs.obj_vel_reported_mps[:2], dtype=float)
            self._speeds.append(float(np.linalg.norm(vel)))
            if self._prev_vel is not None:
                self._accels.append(float(np.linalg.norm(vel - self._prev_vel)) / DT_S)
            self._prev_vel = vel
        self.env_step_s.append(float(env_step_s))
        if self.keep_trajectory:
            self._tcp.append(obs.tcp_pos_m.tolist())
            self._obj.append(obs.obj_pos_m.tolist())
        self.steps += 1

    def chunk_checked(self, violated: dict[str, bool], reset_tick: int | None = None) -> None:
        """Count one executed chunk and the limits it violated (keys of :data:`VIOLATION_KINDS`).

        A violating chunk is also listed, with the tick of the chunk reset it started at
        (``reset_tick``: the wrapper's ``resets[i]["ready_tick"]``), in
        ``extra["violating_chunks"]`` as ``[reset_tick, [kind, ...]]``: a violation is
        then attributed to its reset (gate, status, fallback) in the wrapper's record.
        """
        unknown = set(violated) - set(VIOLATION_KINDS)
        if unknown:
            raise ValueError(f"violated: unknown kinds {sorted(unknown)}, expected keys of {VIOLATION_KINDS}")
        self.chunks_checked += 1
        kinds = [k for k in VIOLATION_KINDS if violated.get(k)]
        for k in kinds:
            self.violations[k] += 1
        if kinds:
            self._violating.append([reset_tick, kinds])

    def _common(self, wrapper: Any) -> dict[str, Any]:
        extra: dict[str, Any] = {"target_speed_mps": float(np.mean(self._speeds)) if self._speeds else 0.0,
                                 "target_accel_mps2": float(np.median(self._accels)) if self._accels else 0.0,
                                 "violating_chunks": [list(v) for v in self._violating]}
        if self.keep_trajectory:
            extra["trajectory"] = {"tcp": self._tcp, "obj": self._obj}
        return {"steps": self.steps, "policy_calls": 0 if wrapper is None else wrapper.policy_calls,
                "min_tcp_obj_dist_m": self.min_dist if self.steps else None, "violations": dict(self.violations),
                "chunks_checked": self.chunks_checked, "env_step_s": list(self.env_step_s),
                "wrapper": {} if wrapper is None else wrapper.diagnostics(), "extra": extra}

    def finish(self, success: bool, wrapper: Any, **extra: Any) -> EpisodeRecord:
        """The record of a finished episode (``extra`` merges into ``record.extra``)."""
        c = self._common(wrapper)
        c["extra"].update(extra)
        return EpisodeRecord(key=self.key, success=bool(success), **c)

    def fail(self, exc: BaseException | str, wrapper: Any = None) -> EpisodeRecord:
        """The record of an episode that raised ``exc`` after :attr:`steps` steps (a failure)."""
        c = self._common(wrapper)
        return EpisodeRecord.failed(self.key, exc, **c)


def _header(config: dict) -> dict[str, Any]:
    return {"kind": KIND, "format": FORMAT_VERSION, "config": json_safe(config), "config_hash": config_hash(config),
            "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}


def _diff_keys(a: Any, b: Any, prefix: str = "") -> list[str]:
    """Dotted paths where two JSON values differ."""
    if isinstance(a, dict) and isinstance(b, dict):
        out: list[str] = []
        for k in sorted(set(a) | set(b)):
            p = f"{prefix}.{k}" if prefix else str(k)
            if k not in a or k not in b:
                out.append(p)
            else:
                out.extend(_diff_keys(a[k], b[k], p))
        return out
    return [] if a == b else [prefix or "<root>"]


@dataclass
class _Parsed:
    header: dict[str, Any] | None
    records: dict[EpisodeKey, EpisodeRecord]
    good_bytes: int          # length of the prefix made of complete, valid lines
    truncated: bool          # a last line without newline was found (and is dropped)


def _parse(path: Path, *, retry_errors: bool) -> _Parsed:
    data = path.read_bytes()
    if path.name.endswith(PACKED_SUFFIX):
        try:
            data = lzma.decompress(data)
        except lzma.LZMAError as e:
            raise CorruptResultsError(f"{path}: not a valid packed results file ({e})") from None
    if not data:
        return _Parsed(None, {}, 0, False)
    end = data.rfind(b"\n") + 1          # bytes up to and including the last newline
    truncated = end < len(data)
    lines = data[:end].split(b"\n")[:-1] if end else []
    header = None
    records: dict[EpisodeKey, EpisodeRecord] = {}
    for i, raw in enumerate(lines, start=1):
        try:
            obj = json.loads(raw)
        except json.JSONDecodeError as e:
            raise CorruptResultsError(f"{path}:{i}: not valid JSON ({e.msg}); only a truncated last line "
                                      f"(a killed writer) is repaired automatically") from None
        if i == 1:
            if not (isinstance(obj, dict) and obj.get("kind") == KIND):
                raise CorruptResultsError(f"{path}:1: not a MoveBench results header (kind != {KIND!r})")
            if obj.get("format") != FORMAT_VERSION:
                raise CorruptResultsError(f"{path}:1: results format {obj.get('format')!r}, this code reads "
                                          f"{FORMAT_VERSION}")
            header = obj
            continue
        try:
            rec = EpisodeRecord.from_json(obj)
        except (KeyError, TypeError, ValueError) as e:
            raise CorruptResultsError(f"{path}:{i}: not an episode record ({e})") from None
        old = records.get(rec.key)
        if old is not None and not (old.error is not None and retry_errors):
            raise DuplicateEpisodeError(f"{path}:{i}: episode {rec.key} is recorded twice")
        records[rec.key] = rec
    return _Parsed(header, records, end, truncated)


def results_files(folder: str | os.PathLike) -> list[Path]:
    """The results files directly in ``folder`` (plain ``*.jsonl`` and packed ``*.jsonl.xz``), sorted."""
    d = Path(folder)
    return sorted([*d.glob(f"*{RESULTS_SUFFIX}"), *d.glob(f"*{PACKED_SUFFIX}")])


def read_results(path: str | os.PathLike) -> tuple[dict[str, Any], list[EpisodeRecord]]:
    """Read a results file: ``(header, records sorted by key)``.

    A truncated last line is ignored (not repaired: reading never writes). A record
    superseding an errored one (``retry_errors``) replaces it. A ``*.jsonl.xz`` file
    (:data:`PACKED_SUFFIX`) is decompressed first.
    """
    p = Path(path)
    parsed = _parse(p, retry_errors=True)
    if parsed.header is None:
        raise CorruptResultsError(f"{p}: no header line (empty or truncated file)")
    return parsed.header, [parsed.records[k] for k in sorted(parsed.records)]


class ResultsFile:
    """Writer of one results file (module docstring for the semantics).

    Parameters
    ----------
    path : path-like
        Created (with its header) when missing or empty; resumed otherwise.
    config : dict
        The run configuration (JSON-serialisable). Must equal the recorded one.
    retry_errors : bool
        Treat episodes that raised as not done: they run again and their new record
        supersedes the old one.

    Attributes
    ----------
    records : dict of EpisodeKey to EpisodeRecord
        Everything recorded so far (resumed ones included).
    repaired_truncation : bool
        Whether a truncated last line was cut off when opening.
    """

    def __init__(self, path: str | os.PathLike, config: dict, *, retry_errors: bool = False) -> None:
        if not isinstance(config, dict):
            raise ValueError(f"config: expected a dict (the run configuration), got {type(config).__name__}")
        self.path = Path(path)
        if self.path.name.endswith(PACKED_SUFFIX):
            raise ValueError(f"path: {self.path} is a packed (read-only) results file; run into a folder of "
                             f"plain {RESULTS_SUFFIX} files (the packed ones are read by read_results)")
        self.config = json_safe(config)
        self.config_hash = config_hash(config)
        self.retry_errors = bool(retry_errors)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "a+b")
        try:
            fcntl.flock(self._f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self._f.close()
            raise ResultsLockedError(f"{self.path}: another process is writing this results file") from None
        try:
            self._open()
        except BaseException:
            self.close()
            raise

    def _open(self) -> None:
        parsed = _parse(self.path, retry_errors=self.retry_errors)
        self.repaired_truncation = parsed.truncated
        if parsed.truncated:
            self._f.truncate(parsed.good_bytes)
            self._sync()
        if parsed.header is None:
            self._write_line(_header(self.config))
            self.records: dict[EpisodeKey, EpisodeRecord] = {}
            return
        rec_hash = parsed.header.get("config_hash")
        if rec_hash != self.config_hash:
            diff = _diff_keys(parsed.header.get("config"), self.config)
            shown = ", ".join(diff[:8]) + (" ..." if len(diff) > 8 else "")
            raise ResultsConfigMismatch(
                f"{self.path} was written with a different run configuration (differs in: {shown}); "
                f"refusing to resume. Use a new results file, or rerun with the recorded configuration.")
        self.records = parsed.records

    # ------------------------------------------------------------------ API

    def done(self, key: EpisodeKey) -> bool:
        """Whether ``key`` needs no run (recorded; an errored one only without ``retry_errors``)."""
        r = self.records.get(key)
        return r is not None and not (self.retry_errors and r.error is not None)

    def pending(self, keys: Iterable[EpisodeKey]) -> list[EpisodeKey]:
        """The keys still to run, sorted, duplicates removed."""
        return sorted({k for k in keys if not self.done(k)})

    def append(self, record: EpisodeRecord) -> None:
        """Write one finished episode (one line, flushed and fsync-ed).

        Raises
        ------
        DuplicateEpisodeError
            When its key is already done.
        """
        if not isinstance(record, EpisodeRecord):
            raise ValueError(f"record: expected an EpisodeRecord, got {type(record).__name__}")
        if self.done(record.key):
            raise DuplicateEpisodeError(f"{self.path}: episode {record.key} is already recorded")
        self._write_line(record.to_json())
        self.records[record.key] = record

    def sorted_records(self) -> list[EpisodeRecord]:
        """Records sorted by key (independent of the order they finished in)."""
        return [self.records[k] for k in sorted(self.records)]

    def close(self) -> None:
        if not self._f.closed:
            try:
                fcntl.flock(self._f.fileno(), fcntl.LOCK_UN)
            finally:
                self._f.close()

    def __enter__(self) -> ResultsFile:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __iter__(self) -> Iterator[EpisodeRecord]:
        return iter(self.sorted_records())

    # ------------------------------------------------------------- internal

    def _write_line(self, obj: dict) -> None:
        line = (canonical_json(obj) + "\n").encode()
        self._f.seek(0, os.SEEK_END)
        self._f.write(line)
        self._sync()

    def _sync(self) -> None:
        self._f.flush()
        os.fsync(self._f.fileno())
