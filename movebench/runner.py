"""The evaluation runner: chunk policy x execution wrapper x MoveBench env x seeds (SPEC §7).

One *run* evaluates one policy under one or more wrappers on a list of environments,
``trials`` seeds each (protocol: seeds ``seed_offset + 0..trials-1``, 200 steps). Every
(policy, wrapper) pair writes its own append-only results file
(:class:`movebench.results.ResultsFile`) in the output folder, one line per finished
episode, so an interrupted run resumes by episode key and loses nothing; the report is
built from all files in the folder (:mod:`movebench.report`).

Per episode (:func:`run_episode`): reset the env and the wrapper with the seed; every
tick build a :class:`~movebench.policies.base.Snapshot`, ask the wrapper for the action,
step the env. Each *executed chunk* (the actions between two chunk resets of the
wrapper) is checked with Pinocchio for xArm6 reachability and joint-velocity limits,
and against the workspace box and V_max (counts in the record). An exception inside an
episode is recorded (counted as a failure) and the run goes on.

Parallel workers are processes (ManiSkill's CPU backend runs one env per process): a
local process pool or Ray actors (:mod:`movebench.executors`); each episode depends only
on its key, so results are identical for any worker count and executor, and only this
process writes the results files.
"""
from __future__ import annotations

import os
import time
import types
from contextlib import closing
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np

from movebench.results import EpisodeKey, EpisodeRecord, EpisodeRecorder, ResultsFile, json_safe, run_config

if TYPE_CHECKING:
    from movebench.executors import Executor
    from ppc_opt import PPCConfig

DT_S = 0.05
MAX_STEPS = 200


# --------------------------------------------------------------------------- specs


@dataclass(frozen=True)
class EvalSpec:
    """What one ``movebench eval`` run evaluates.

    Attributes
    ----------
    policy : str
        ``"scripted"`` (the embedded dynamics-blind planner), ``"bc:PATH"`` (a learned
        chunk policy checkpoint) or ``"lerobot:PATH"`` (a local LeRobot checkpoint).
    wrappers : tuple of str
        Names from :data:`movebench.wrappers.WRAPPER_NAMES`.
    envs : tuple of str
        MoveBench env ids.
    trials : int
        Seeds per env.
    seed_offset : int
        First seed (protocol: 0; demonstrations use disjoint seeds).
    delay_steps : int
        Inference latency d (env steps) for every wrapper.
    timing : {"shift", "drop"}
        How a late chunk's rows are timed (:mod:`movebench.latency`).
    velocity : str
        PPC's velocity source: ``"oracle"``, ``"oracle:sigma_v=0.1,sigma_theta_deg=10"``
        or ``"tracker:sigma_p_m=0.002"`` (keyword arguments of
        :class:`movebench.velocity.OracleVelocity` / ``TrackerVelocity``).
    max_steps : int
        Env steps per episode.
    keep_trajectory : bool
        Store TCP and object positions per step (for the trajectory plots).
    ppc : str
        :class:`ppc_opt.PPCConfig` overrides for the PPC wrappers, ``"key=value,..."``
        (e.g. ``"grasp_radius_m=0.015,lam=2"``; ``none``/``true``/``false``, numbers and
        tuples such as ``workspace_lo_m=(-0.3,-0.3,0)``), on top of
        :data:`EVAL_PPC_DEFAULTS` (:func:`ppc_config`).
    """

    policy: str = "scripted"
    wrappers: tuple[str, ...] = ("open_loop", "ppc_auto")
    envs: tuple[str, ...] = ()
    trials: int = 100
    seed_offset: int = 0
    delay_steps: int = 2
    timing: str = "shift"
    velocity: str = "oracle"
    max_steps: int = MAX_STEPS
    keep_trajectory: bool = True
    ppc: str = ""

    def __post_init__(self) -> None:
        from movebench.wrappers import WRAPPER_NAMES

        for w in self.wrappers:
            if w not in WRAPPER_NAMES:
                raise ValueError(f"wrappers: {w!r} is not one of {WRAPPER_NAMES}")
        if self.trials < 1:
            raise ValueError(f"trials: expected an int >= 1, got {self.trials}")
        if self.delay_steps < 0:
            raise ValueError(f"delay_steps: expected an int >= 0 (env steps), got {self.delay_steps}")
        from movebench.latency import TIMINGS

        if self.timing not in TIMINGS:
            raise ValueError(f"timing: expected one of {TIMINGS}, got {self.timing!r}")
        if self.max_steps < 1:
            raise ValueError(f"max_steps: expected an int >= 1 (env steps), got {self.max_steps}")
        parse_velocity(self.velocity)  # validates
        ppc_config(self.ppc)  # validates
        import gymnasium as gym

        import movebench  # noqa: F401  (registers the envs)

        unknown = [e for e in self.envs if e not in gym.registry]
        if unknown:
            raise ValueError(f"envs: {unknown} are not registered; MoveBench ids: {list(movebench.ENV_IDS)}")

    def keys(self, wrapper: str) -> list[EpisodeKey]:
        pname = policy_name(self.policy)
        return [EpisodeKey(env, pname, wrapper, self.seed_offset + i) for env in self.envs for i in range(self.trials)]


def parse_velocity(spec: str) -> tuple[str, dict[str, float]]:
    """``"oracle"`` / ``"oracle:sigma_v=0.1"`` / ``"tracker:sigma_p_m=0.002"`` -> (kind, kwargs)."""
    kind, _, rest = spec.partition(":")
    if kind not in ("oracle", "tracker"):
        raise ValueError(f"velocity: expected 'oracle[:k=v,...]' or 'tracker[:k=v,...]', got {spec!r}")
    kwargs: dict[str, float] = {}
    for item in filter(None, rest.split(",")):
        k, eq, v = item.partition("=")
        if not eq:
            raise ValueError(f"velocity: expected key=value pairs after ':', got {item!r} in {spec!r}")
        try:
            kwargs[k.strip()] = float(v)
        except ValueError:
            raise ValueError(f"velocity: {k.strip()}={v!r} is not a number in {spec!r}") from None
    return kind, kwargs


#: What an evaluation changes in :class:`ppc_opt.PPCConfig`'s deployment defaults.
#: No wall-clock limit on the QP: simulated time stands still while a solver runs,
#: and a 1 ms budget made results depend on the machine's load (on a loaded 2-core
#: machine 5 of 88 learned-policy episodes changed through ``time_limit`` fallbacks).
#: Solve times are still measured per reset (``solve_time_s`` in the trace).
EVAL_PPC_DEFAULTS: dict[str, Any] = {"solver_time_limit_s": None}


def _split_top_level(text: str) -> list[str]:
    """``text`` split at commas outside parentheses/brackets."""
    items, depth, start = [], 0, 0
    for i, ch in enumerate(text):
        depth += ch in "(["
        depth -= ch in ")]"
        if ch == "," and depth == 0:
            items.append(text[start:i])
            start = i + 1
    items.append(text[start:])
    return [it.strip() for it in items if it.strip()]


def _accepts_str(hint: Any) -> bool:
    """Whether a PPCConfig field's type admits a bare string (str, a Literal of str, a union with str)."""
    import typing

    if hint is str:
        return True
    args = typing.get_args(hint)
    if typing.get_origin(hint) is typing.Literal:
        return all(isinstance(a, str) for a in args)
    return any(_accepts_str(a) for a in args) if typing.get_origin(hint) in (typing.Union, types.UnionType) else False


def parse_ppc_overrides(spec: str) -> dict[str, Any]:
    """``"grasp_radius_m=0.015,solver_time_limit_s=none"`` -> ``{"grasp_radius_m": 0.015, ...}``.

    Parameters
    ----------
    spec : str
        Comma-separated ``key=value`` pairs; keys are :class:`ppc_opt.PPCConfig` fields,
        values Python literals (``none``, ``true``, ``false`` in any case; tuples in
        parentheses). A bare word is taken as a string only for string-typed fields
        (``backend=osqp``, ``latch_sticky=paper``); an integer for a float field is
        converted (``lam=2`` and ``lam=2.0`` are the same configuration).

    Raises
    ------
    ValueError
        A pair without ``=``, an unknown or repeated field, or a value of the wrong kind.
    """
    import ast
    import typing

    from ppc_opt import PPCConfig

    hints = typing.get_type_hints(PPCConfig)
    out: dict[str, Any] = {}
    for item in _split_top_level(spec):
        k, eq, v = item.partition("=")
        k, v = k.strip(), v.strip()
        if not eq or not k:
            raise ValueError(f"ppc: expected key=value pairs, got {item!r} in {spec!r}")
        if k not in hints:
            raise ValueError(f"ppc: {k!r} is not a PPCConfig field; fields: {sorted(hints)}")
        if k in out:
            raise ValueError(f"ppc: {k} is given twice in {spec!r}")
        literal = {"none": "None", "true": "True", "false": "False"}.get(v.lower(), v)
        try:
            value = ast.literal_eval(literal)
        except (ValueError, SyntaxError):
            if not _accepts_str(hints[k]):
                raise ValueError(f"ppc: {k}: expected a value of type {hints[k]}, got {v!r}") from None
            value = v
        if hints[k] is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        out[k] = value
    return out


def ppc_config(spec: str = "") -> PPCConfig:
    """The :class:`ppc_opt.PPCConfig` of an evaluation: :data:`EVAL_PPC_DEFAULTS` plus ``spec``.

    Checks what would otherwise only fail inside every episode: each field's value
    (:class:`ppc_opt.PPC`), that the QP backend is installed, ``dt_s`` equal to the
    env's control period and one ``qdot_max_radps`` entry per xArm6 joint.

    Raises
    ------
    ValueError
        Naming the field (message prefix ``ppc:``).
    """
    from ppc_opt import PPC, PPCConfig
    from ppc_opt.validation import backend

    overrides = parse_ppc_overrides(spec)
    try:
        cfg = PPCConfig(**{**EVAL_PPC_DEFAULTS, **overrides})
        PPC(cfg)  # validates every field
        backend(cfg.backend)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"ppc: {exc}") from exc
    if cfg.dt_s != DT_S:
        raise ValueError(f"ppc: dt_s: fixed by the env's control period {DT_S} s, got {cfg.dt_s}")
    if len(cfg.qdot_max_radps) != 6:
        raise ValueError(f"ppc: qdot_max_radps: expected 6 values (rad/s, one per xArm6 joint), "
                         f"got {len(cfg.qdot_max_radps)}")
    return cfg


def make_velocity(spec: str):
    from movebench.velocity import OracleVelocity, TrackerVelocity

    kind, kwargs = parse_velocity(spec)
    return OracleVelocity(**kwargs) if kind == "oracle" else TrackerVelocity(**kwargs)


def policy_name(spec: str) -> str:
    """Short name of a policy spec used in episode keys (``scripted``, ``bc:<dir name>``)."""
    kind, _, path = spec.partition(":")
    return kind if not path else f"{kind}:{Path(path).name}"


def make_policy(spec: str):
    """Build the chunk policy named by ``spec`` (see :attr:`EvalSpec.policy`)."""
    kind, _, path = spec.partition(":")
    if kind == "scripted" and not path:
        from movebench.policies.scripted import ScriptedChunkPolicy

        return ScriptedChunkPolicy()
    if kind == "bc" and path:
        from movebench.policies.bc import BCChunkPolicy

        return BCChunkPolicy.load(path)
    if kind == "lerobot" and path:
        from movebench.policies.lerobot_ import LeRobotChunkPolicy

        return LeRobotChunkPolicy.from_pretrained(path)
    raise ValueError(f"policy: expected 'scripted', 'bc:PATH' or 'lerobot:PATH', got {spec!r}")


def policy_config(spec: str, policy: Any) -> dict[str, Any]:
    cfg: dict[str, Any] = {"spec": spec, "chunk_size": int(policy.chunk_size)}
    if hasattr(policy, "config") and hasattr(policy.config, "__dataclass_fields__"):
        cfg["config"] = asdict(policy.config)
    if hasattr(policy, "checkpoint_sha256"):
        cfg["checkpoint_sha256"] = policy.checkpoint_sha256
    return cfg


# --------------------------------------------------------------------------- episode


@dataclass
class ChunkChecker:
    """Checks of one executed chunk against the xArm6 and the operator's limits (SPEC §5, §6).

    ``reachability``: Pinocchio IK along the commanded TCP waypoints within joint
    limits; ``joint_velocity``: ``|J_pos^+(q) u_k| <= qdot_max dt``; ``workspace``:
    every commanded waypoint in the PPC workspace box; ``vmax``: every step's
    translation within ``V_max dt`` per axis (the QP's box model).
    """

    kin: Any
    workspace_lo_m: np.ndarray = field(default_factory=lambda: np.array([-0.4, -0.4, 0.0]))
    workspace_hi_m: np.ndarray = field(default_factory=lambda: np.array([0.4, 0.4, 0.3]))
    v_max_mps: float = 1.0
    dt_s: float = DT_S
    tol_m: float = 1e-9
    tol_ratio: float = 1e-9
    """A QP solution sits exactly on its joint-velocity bound: |qdot|/limit = 1 + 1e-16
    is rounding, not a violation."""

    def check(self, q0: np.ndarray, tcp0: np.ndarray, actions: np.ndarray) -> dict[str, bool]:
        xyz = actions[:, :3]
        waypoints = tcp0 + np.cumsum(xyz, axis=0)
        reach = self.kin.check_reachable(q0, waypoints)
        jv = self.kin.check_joint_velocity(q0, xyz, dt_s=self.dt_s)
        ws_ok = bool(np.all(waypoints >= self.workspace_lo_m - self.tol_m)
                     and np.all(waypoints <= self.workspace_hi_m + self.tol_m))
        vmax_ok = bool(np.all(np.abs(xyz) <= self.v_max_mps * self.dt_s + self.tol_m))
        return {"reachability": not reach.ok, "joint_velocity": jv.max_ratio > 1.0 + self.tol_ratio,
                "workspace": not ws_ok, "vmax": not vmax_ok}


def run_episode(env: Any, wrapper: Any, key: EpisodeKey, checker: ChunkChecker, *,
                max_steps: int = MAX_STEPS, keep_trajectory: bool = False,
                on_step: Callable[[Any, int], None] | None = None) -> EpisodeRecord:
    """Run one episode; never raises for an error inside the episode (it is recorded).

    ``on_step(env, tick)``, when given, is called after the reset (``tick = 0``) and
    after every env step (``tick`` = steps taken), e.g. to render a frame; it must not
    change the env's state.
    """
    from movebench.snapshot import snapshot_from_env

    rec = EpisodeRecorder(key, keep_trajectory=keep_trajectory)
    seg: list[np.ndarray] = []
    seg_q = seg_tcp = None
    last_reset = None
    success = False
    info: dict = {}

    def close_segment() -> None:
        if seg:
            rec.chunk_checked(checker.check(seg_q, seg_tcp, np.array(seg)))
            seg.clear()

    try:
        # Reconfigure (0.21 s) instead of a plain reset (3.5 ms): a plain reset leaves
        # PhysX state from the previous episode, which made the same seed's TCP path
        # differ by 2e-5 m with the episode order, i.e. with the worker count.
        env.reset(seed=key.seed, options={"reconfigure": True})
        wrapper.reset(key.seed)
        if on_step is not None:
            on_step(env, 0)
        for tick in range(max_steps):
            snap = snapshot_from_env(env, tick)
            action = wrapper.act(snap)
            if wrapper.last_reset_tick != last_reset:  # a chunk reset happened at this tick
                close_segment()
                last_reset = wrapper.last_reset_tick
                seg_q, seg_tcp = snap.qpos_rad, snap.tcp_pos_m
            if seg_q is not None:
                seg.append(action)
            t0 = time.perf_counter()
            _, _, terminated, truncated, info = env.step(action.astype(np.float32)[None])
            rec.step(snap, action, time.perf_counter() - t0)
            if on_step is not None:
                on_step(env, tick + 1)
            success = bool(info["success"][0])
            if success or bool(terminated[0]) or bool(truncated[0]):
                break
        close_segment()
        e = env.unwrapped
        extra = {"object": e.object_spec.name,
                 "reflections": int(info["reflections"][0]) if "reflections" in info else 0,
                 "teleports": int(info["teleports"][0]) if "teleports" in info else 0}
        return rec.finish(success, wrapper, **extra)
    except Exception as exc:  # recorded, the run goes on (SPEC §7)
        return rec.fail(exc, wrapper)


# --------------------------------------------------------------------------- workers


class EpisodeWorker:
    """Per-process state: one env per env id, the policy, a Pinocchio model, wrappers.

    Every executor (:mod:`movebench.executors`) holds one per worker process, built
    with :func:`make_worker`.
    """

    def __init__(self, spec: EvalSpec) -> None:
        self.spec = spec
        self.envs: dict[str, Any] = {}
        self.policy = make_policy(spec.policy)
        from movebench.kinematics import XArm6Kinematics

        self.kin = XArm6Kinematics()
        self.checker = ChunkChecker(self.kin)
        self.wrappers: dict[str, Any] = {}

    def env(self, env_id: str):
        if env_id not in self.envs:
            self.envs[env_id] = make_env(env_id, max_steps=self.spec.max_steps)
        return self.envs[env_id]

    def close(self) -> None:
        """Close every env this worker made (SAPIEN scenes, renderer)."""
        envs, self.envs = self.envs, {}
        for env in envs.values():
            env.close()

    def wrapper(self, name: str):
        if name not in self.wrappers:
            self.wrappers[name] = build_wrapper(name, self.policy, self.spec, self.kin)
        return self.wrappers[name]

    def run(self, key: EpisodeKey) -> EpisodeRecord:
        return run_episode(self.env(key.env), self.wrapper(key.wrapper), key, self.checker,
                           max_steps=self.spec.max_steps, keep_trajectory=self.spec.keep_trajectory)

    def fingerprint(self) -> dict[str, Any]:
        """This process's code and policy (:func:`worker_fingerprint`)."""
        return worker_fingerprint(self.spec.policy, self.policy)


#: How every evaluation env is made (:func:`make_env`); recorded in each results header.
ENV_CONFIG: dict[str, Any] = {"control_mode": "pd_ee_target_delta_pose", "obs_mode": "state_dict"}


def make_env(env_id: str, *, max_steps: int = MAX_STEPS, **gym_kwargs: Any):
    """The MoveBench env ``env_id`` as evaluations make it (CPU physics and renderer,
    ``state_dict`` observations); ``gym_kwargs`` add options such as
    ``render_mode="rgb_array"`` (:mod:`movebench.video`) without changing the episode."""
    import gymnasium as gym

    import movebench  # noqa: F401  (registers the envs)

    return gym.make(env_id, obs_mode=ENV_CONFIG["obs_mode"], render_backend="cpu",
                    max_episode_steps=max_steps, **gym_kwargs)


def results_config(spec: EvalSpec, wrapper: Any, policy: Any) -> dict[str, Any]:
    """The configuration a results file of ``spec`` under ``wrapper`` records (and resumes on)."""
    return run_config(policy=policy_config(spec.policy, policy), wrapper=wrapper.config(),
                      env={"max_steps": spec.max_steps, **ENV_CONFIG})


def build_wrapper(name: str, policy: Any, spec: EvalSpec, kin: Any):
    """The wrapper ``name`` around ``policy`` with the run's latency and velocity source."""
    from movebench.wrappers import make_wrapper

    kwargs: dict[str, Any] = {"delay_steps": spec.delay_steps, "timing": spec.timing}
    if name.startswith("ppc_"):
        kwargs["velocity"] = make_velocity(spec.velocity)
        kwargs["config"] = ppc_config(spec.ppc)
        kwargs["jacobian_fn"] = kin.jacobian_pos
    return make_wrapper(name, policy, **kwargs)


def make_worker(spec: EvalSpec) -> EpisodeWorker:
    """The per-process set-up of every worker: one torch thread, then an :class:`EpisodeWorker`."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:  # one torch thread per worker process (learned / LeRobot policies)
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is a dependency of mani-skill
        pass
    return EpisodeWorker(spec)


def worker_fingerprint(policy_spec: str, policy: Any) -> dict[str, Any]:
    """What must agree between the driver and a worker on another machine.

    Identical records need an identical software stack: ``package`` (installed
    ``ppc-opt`` version), ``git_commit`` (None outside a checkout), ``stack`` (versions
    of the packages that compute an episode: ManiSkill, SAPIEN, NumPy, torch,
    Pinocchio, DAQP, OSQP), ``python`` (version), ``machine`` (``platform.machine()``:
    PhysX CPU results are not guaranteed to agree across CPU types) and ``policy``
    (:func:`policy_config`, with the checkpoint's SHA-256). The uncommitted-diff hash
    is left out: editing a file while a run starts would make it differ between
    processes of one machine.
    """
    import platform
    from importlib.metadata import PackageNotFoundError, version

    from movebench.results import code_version

    def installed(dist: str) -> str | None:
        try:
            return version(dist)
        except PackageNotFoundError:
            return None

    code = code_version()
    return {"package": code["package"], "git_commit": code["git_commit"],
            "stack": {d: installed(d) for d in ("mani_skill", "sapien", "numpy", "torch", "pin", "daqp", "osqp")},
            "python": platform.python_version(), "machine": platform.machine(),
            "policy": json_safe(policy_config(policy_spec, policy))}


# --------------------------------------------------------------------------- run


def results_path(out_dir: Path, spec: EvalSpec, wrapper: str) -> Path:
    safe = policy_name(spec.policy).replace(":", "_").replace(os.sep, "_")
    return out_dir / f"{safe}__{wrapper}.jsonl"


def run_eval(spec: EvalSpec, out_dir: str | os.PathLike, *, workers: int = 1, executor: Executor | None = None,
             progress: bool = True, on_record: Callable[[EpisodeRecord], None] | None = None) -> list[EpisodeRecord]:
    """Run (or resume) ``spec`` into ``out_dir``; return every record of the run's keys.

    Episodes already in a results file are skipped; a results file whose recorded
    configuration differs from this run's is refused
    (:class:`movebench.results.ResultsConfigMismatch`).

    Parameters
    ----------
    workers : int
        Worker processes of the default executor
        (:class:`movebench.executors.ProcessExecutor`); 1 runs in this process.
    executor : Executor, optional
        Where episodes run (:func:`movebench.executors.make_executor`), e.g. a
        :class:`~movebench.executors.RayExecutor`; its own ``workers`` then counts.
        Records come back to this process, which alone writes the results files.
    """
    from movebench.executors import ProcessExecutor

    if executor is None:
        executor = ProcessExecutor(workers)
    elif workers != 1:
        raise ValueError(f"workers: give the worker count to the executor ({type(executor).__name__}"
                         f"(workers=...)), not to run_eval as well; got workers={workers}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    probe_policy = make_policy(spec.policy)
    from movebench.kinematics import XArm6Kinematics

    kin = XArm6Kinematics()
    files: dict[str, ResultsFile] = {}
    todo: list[EpisodeKey] = []
    for w in spec.wrappers:
        cfg = results_config(spec, build_wrapper(w, probe_policy, spec, kin), probe_policy)
        files[w] = ResultsFile(results_path(out, spec, w), cfg)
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
    from tqdm import tqdm

    return tqdm(total=total, disable=not enabled, unit="ep", dynamic_ncols=True, desc="movebench eval")


def load_results(*out_dirs: str | os.PathLike) -> tuple[list[EpisodeRecord], list[dict[str, Any]]]:
    """Every episode record of every results file in ``out_dirs`` (sorted by key), and
    each file's provenance, from one pass over the files.

    Several folders combine runs, e.g. new wrappers beside an earlier bare run; an
    episode key found in two files is refused (ValueError naming both), since the
    report would otherwise count it twice. A provenance row holds the file, policy,
    wrapper, episode count, code version (git commit, uncommitted-diff hash) and the
    PPC configuration.
    """
    records: list[EpisodeRecord] = []
    sources: list[dict[str, Any]] = []
    seen: dict[EpisodeKey, Path] = {}
    for path, header, recs in _results_files(out_dirs):
        for r in recs:
            if r.key in seen:
                raise ValueError(f"results: episode {r.key} is in both {seen[r.key]} and {path}; "
                                 "pass folders whose runs do not overlap")
            seen[r.key] = path
        records.extend(recs)
        cfg = header.get("config", {})
        wrapper = cfg.get("wrapper", {})
        sources.append({"file": str(path), "policy": cfg.get("policy", {}).get("spec"),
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
    from movebench.results import read_results

    if not out_dirs:
        raise ValueError("results: expected at least one results folder")
    for d in out_dirs:
        if not Path(d).is_dir():
            raise ValueError(f"results: {str(d)!r} is not a folder")
        for p in sorted(Path(d).glob("*.jsonl")):
            header, recs = read_results(p)
            yield p, header, recs
