"""What one worker process builds and holds: env per id, the policy, a Pinocchio model, wrappers.

Every executor (:mod:`movebench.evaluation.executors`) holds one
:class:`EpisodeWorker` per worker process, built with :func:`make_worker`;
:func:`make_policy`, :func:`make_env`, :func:`build_wrapper` (with
:func:`~movebench.evaluation.spec.make_velocity`) turn the strings of an :class:`~movebench.evaluation.spec.EvalSpec`
into the objects an episode runs with, and :func:`worker_fingerprint` is what must agree
between the driver and a worker on another machine.
"""
from __future__ import annotations

import importlib
import inspect
import os
import platform
from dataclasses import asdict
from importlib.metadata import PackageNotFoundError, version
from typing import Any

import gymnasium as gym

from movebench.envs import register_envs
from movebench.evaluation.checker import ChunkChecker
from movebench.evaluation.episode import run_episode
from movebench.evaluation.results import EpisodeKey, EpisodeRecord, code_version, json_safe
from movebench.evaluation.spec import MAX_STEPS, POLICY_FORMS, EvalSpec, SpecError, make_velocity, ppc_config
from movebench.evaluation.spec import WRAPPER_OPTION_FIELDS as SPEC_OPTION_FIELDS
from movebench.policies.scripted import ScriptedChunkPolicy
from movebench.robot.kinematics import XArm6Kinematics
from movebench.wrappers import make_wrapper, parse_wrapper_options


class EpisodeWorker:
    """Per-process state: one env per env id, the policy, a Pinocchio model, wrappers.

    Every executor (:mod:`movebench.evaluation.executors`) holds one per worker process, built
    with :func:`make_worker`.
    """

    def __init__(self, spec: EvalSpec) -> None:
        self.spec = spec
        self.envs: dict[str, Any] = {}
        self.policy = make_policy(spec.policy)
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
    ``render_mode="rgb_array"`` (:mod:`movebench.reporting.video`) without changing the episode."""
    register_envs()  # imports the simulator (SAPIEN, ManiSkill)
    return gym.make(env_id, obs_mode=ENV_CONFIG["obs_mode"], render_backend="cpu",
                    max_episode_steps=max_steps, **gym_kwargs)


#: Wrapper -> the :class:`EvalSpec` field holding its ``KEY=VALUE,...`` options
#: (:func:`movebench.wrappers.parse_wrapper_options`; ``--async``, ``--rtc``, ``--feed-forward``).
#: An empty field runs the wrapper's defaults (LeRobot's for ``async_blend``).
WRAPPER_OPTION_FIELDS: dict[str, str] = {name: name for name in SPEC_OPTION_FIELDS}


def wrapper_options(name: str, spec: EvalSpec) -> dict[str, Any]:
    """The options of wrapper ``name`` in ``spec`` (constructor keywords; ``{}`` for none).

    Raises
    ------
    SpecError
        ``field`` = the spec field, naming the option.
    """
    field = WRAPPER_OPTION_FIELDS.get(name)
    text = getattr(spec, field, "") if field else ""
    if not text:
        return {}
    try:
        return parse_wrapper_options(name, text)
    except ValueError as exc:
        raise SpecError(field or name, str(exc)) from exc


def build_wrapper(name: str, policy: Any, spec: EvalSpec, kin: Any):
    """The wrapper ``name`` around ``policy`` with the run's latency and velocity source.

    PPC and ``feed_forward`` get the same velocity source and PPC configuration (the
    feed-forward reads its V_max, gate radius and jump threshold from it), so the two
    compare on the same signals.
    """
    kwargs: dict[str, Any] = {"delay_steps": spec.delay_steps, "timing": spec.timing}
    ppc = name.startswith("ppc_") or name == "rtc_ppc"
    if ppc or name == "feed_forward":
        kwargs["velocity"] = make_velocity(spec.velocity)
        kwargs["config"] = ppc_config(spec.ppc)
    if ppc:
        kwargs["jacobian_fn"] = kin.jacobian_pos
    kwargs.update(wrapper_options(name, spec))
    try:
        return make_wrapper(name, policy, **kwargs)
    except ValueError as exc:
        # A wrapper that cannot run this policy (BID without sample_chunks, RTC without a
        # flow head) or these options: one line naming the flag, not a traceback.
        field = WRAPPER_OPTION_FIELDS.get(name)
        if field and getattr(spec, field, ""):
            raise SpecError(field, f"{name}: {exc}") from exc
        raise SpecError("wrappers", f"{name}: {exc}") from exc


def make_worker(spec: EvalSpec) -> EpisodeWorker:
    """The per-process set-up of every worker: one torch thread, then an :class:`EpisodeWorker`."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:  # one torch thread per worker process (learned / LeRobot policies)
        import torch  # function-level: a scripted-policy worker needs no torch until here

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



def make_policy(spec: str):
    """Build the chunk policy named by ``spec`` (see :attr:`EvalSpec.policy`)."""
    kind, _, path = spec.partition(":")
    if kind == "scripted" and not path:
        return ScriptedChunkPolicy()
    if kind == "bc" and path:
        from movebench.policies.bc import BCChunkPolicy, CheckpointError  # function-level: torch

        try:
            return BCChunkPolicy.load(path)
        except CheckpointError as exc:
            raise SpecError("policy", f"{spec!r}: {exc}") from exc
    if kind == "lerobot" and path:
        from movebench.policies.lerobot_ import LeRobotCheckpointError, LeRobotChunkPolicy  # function-level

        try:
            return LeRobotChunkPolicy.from_pretrained(path)
        except LeRobotCheckpointError as exc:
            raise SpecError("policy", f"{spec!r}: {exc}") from exc
    if kind == "py" and path:
        return _imported_policy(spec, path)
    raise SpecError("policy", f"expected {POLICY_FORMS}, got {spec!r}")


def _imported_policy(spec: str, target: str):
    """``FACTORY()`` of ``py:MODULE:FACTORY``, checked against the chunk-policy protocol.

    Every worker process imports and calls the factory itself (only the spec text
    travels), so it must build the same policy in each: no arguments, seeded by
    ``reset(seed)``.
    """
    module_name, _, attr = target.partition(":")
    try:
        obj: Any = importlib.import_module(module_name)
    except ImportError as exc:
        raise SpecError("policy", f"{spec!r}: cannot import module {module_name!r} ({exc}); "
                        "is it installed or on PYTHONPATH?") from exc
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise SpecError("policy", f"{spec!r}: module {module_name!r} has no {attr!r}")
        obj = getattr(obj, part)
    if not callable(obj):
        raise SpecError("policy", f"{spec!r}: {attr!r} is a {type(obj).__name__}; expected a callable "
                        "taking no arguments that returns a chunk policy")
    try:
        inspect.signature(obj).bind()
    except TypeError as exc:
        raise SpecError("policy", f"{spec!r}: {attr} cannot be called without arguments ({exc}); give a "
                        "factory that takes none (wrap your constructor in a function)") from None
    except ValueError:  # no signature to read (some builtins): call it and see
        pass
    policy = obj()
    size = getattr(policy, "chunk_size", None)
    if isinstance(size, bool) or not isinstance(size, int) or size < 1:
        raise SpecError("policy", f"{spec!r}: {attr}() returned {type(policy).__name__} whose chunk_size is "
                        f"{size!r}; expected an int >= 1 (rows per chunk, movebench.policies.base.ChunkPolicy)")
    missing = [m for m in ("reset", "predict_chunk") if not callable(getattr(policy, m, None))]
    if missing:
        raise SpecError("policy", f"{spec!r}: {attr}() returned {type(policy).__name__} without {missing}; "
                        "a chunk policy has reset(seed) and predict_chunk(obs) -> (chunk_size, 7) "
                        "(movebench.policies.base.ChunkPolicy)")
    return policy


def policy_config(spec: str, policy: Any) -> dict[str, Any]:
    cfg: dict[str, Any] = {"spec": spec, "chunk_size": int(policy.chunk_size)}
    if hasattr(policy, "config") and hasattr(policy.config, "__dataclass_fields__"):
        cfg["config"] = asdict(policy.config)
    if hasattr(policy, "checkpoint_sha256"):
        cfg["checkpoint_sha256"] = policy.checkpoint_sha256
    return cfg


