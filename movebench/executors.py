"""Where episodes run: a local process pool (default) or Ray actors (issue 4).

An executor gets the run's :class:`~movebench.runner.EvalSpec` and the episode keys
still to do, and yields one :class:`~movebench.results.EpisodeRecord` per key in
completion order. The driver (:func:`movebench.runner.run_eval`) appends each record to
its results file the moment it arrives, so resume, kill safety and the report are the
same for every executor, and the results are identical for any executor and worker
count (every episode reconfigures its scene; :mod:`movebench.runner`).

Every worker holds one :class:`~movebench.runner.EpisodeWorker` built by
:func:`~movebench.runner.make_worker` (one torch thread, ``OMP_NUM_THREADS=1``) and runs
one episode at a time.

* :class:`ProcessExecutor` (``--executor process``): ``workers`` spawned processes on
  this machine; ``workers=1`` runs in this process.
* :class:`RayExecutor` (``--executor ray``): ``workers`` Ray actors (``num_cpus=1``
  each) on a local Ray instance or a cluster. A lost actor (its node died, its process
  was killed) loses no finished work -- those records are already in the results
  files -- and its one in-flight episode is retried on the remaining actors. The run
  stops with :class:`WorkersLostError` when no actor is left, and with
  :class:`EpisodeKillsWorkersError` when one episode was in flight on
  ``max_episode_retries + 1`` actors that were all lost (a crash inside the episode,
  not a lost node); re-running the same command resumes either way.

Ray is an optional dependency (``pip install 'ppc-opt[ray]'``), imported only when a
:class:`RayExecutor` is made. On a cluster every node needs the same ppc-opt and the
policy's checkpoint at the same path; each actor's code and checkpoint are compared with
the driver's when it starts (:class:`WorkerMismatchError`). See docs/evaluation.md,
"Executors".
"""
from __future__ import annotations

import logging
import multiprocessing as mp
import os
import re
from abc import ABC, abstractmethod
from collections import Counter, deque
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Iterator, Sequence

from movebench.results import EpisodeKey, EpisodeRecord

if TYPE_CHECKING:
    from movebench.runner import EpisodeWorker, EvalSpec

log = logging.getLogger(__name__)

#: Executor names of ``movebench eval --executor``.
EXECUTORS: tuple[str, ...] = ("process", "ray")

_RAY_EXTRA = "pip install 'ppc-opt[ray]'"
_ADDRESS = re.compile(r"^(auto|ray://[^\s:/]+:\d+|[^\s:/]+:\d+)$")


class ExecutorError(RuntimeError):
    """The executor could not run the remaining episodes (finished ones are saved)."""


class WorkersLostError(ExecutorError):
    """Every worker was lost before the run finished.

    Attributes
    ----------
    finished : int
        Records this executor delivered (all of them are in the results files).
    remaining : list of EpisodeKey
        Episodes not run; re-running the same command runs exactly these.
    """

    def __init__(self, message: str, finished: int, remaining: list[EpisodeKey]) -> None:
        super().__init__(message)
        self.finished = finished
        self.remaining = remaining


class EpisodeKillsWorkersError(ExecutorError):
    """One episode took down several workers: a crash inside it, not a lost node.

    Attributes
    ----------
    key : EpisodeKey
    """

    def __init__(self, message: str, key: EpisodeKey) -> None:
        super().__init__(message)
        self.key = key


class WorkerMismatchError(ExecutorError):
    """A worker runs other code or another checkpoint than the driver.

    Attributes
    ----------
    differences : dict
        ``{entry: (driver's, worker's)}``.
    """

    def __init__(self, message: str, differences: dict[str, tuple[Any, Any]]) -> None:
        super().__init__(message)
        self.differences = differences


class Executor(ABC):
    """Runs episodes and hands their records back to the driver.

    Attributes
    ----------
    workers : int
        Episodes run at once.
    """

    workers: int

    @abstractmethod
    def run(self, spec: EvalSpec, keys: Sequence[EpisodeKey]) -> Iterator[EpisodeRecord]:
        """Yield one record per key of ``keys``, in completion order.

        Closing the generator early (the driver failed, Ctrl-C) stops the workers.
        """


def _check_workers(workers: Any) -> int:
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers: expected an int >= 1 (worker processes / Ray actors), got {workers!r}")
    return workers


# --------------------------------------------------------------------------- processes


@dataclass(frozen=True)
class ProcessExecutor(Executor):
    """``workers`` spawned processes on this machine (1: run in this process).

    ``spawn``, not ``fork``: a forked SAPIEN/PhysX or torch state is not safe to reuse.
    """

    workers: int = 1

    def __post_init__(self) -> None:
        _check_workers(self.workers)

    def run(self, spec: EvalSpec, keys: Sequence[EpisodeKey]) -> Iterator[EpisodeRecord]:
        from movebench.runner import make_worker

        if not keys:
            return
        if self.workers == 1:
            worker = make_worker(spec)
            for key in keys:
                yield worker.run(key)
            return
        ctx = mp.get_context("spawn")
        with ctx.Pool(min(self.workers, len(keys)), initializer=_pool_init, initargs=(spec,)) as pool:
            yield from pool.imap_unordered(_pool_run, keys, chunksize=1)


_POOL_WORKER: EpisodeWorker | None = None


def _pool_init(spec: EvalSpec) -> None:
    from movebench.runner import make_worker

    global _POOL_WORKER
    _POOL_WORKER = make_worker(spec)


def _pool_run(key: EpisodeKey) -> EpisodeRecord:
    if _POOL_WORKER is None:  # pragma: no cover - the pool initializer sets it
        raise RuntimeError("movebench worker process used before its initializer ran")
    return _POOL_WORKER.run(key)


# --------------------------------------------------------------------------- Ray


def import_ray():
    """The ``ray`` module, or an ImportError naming the extra that installs it."""
    try:
        import ray
    except ImportError as exc:
        raise ImportError(f"the ray executor needs the optional dependency Ray ({_RAY_EXTRA}): {exc}") from exc
    return ray


def check_ray_address(address: str | None) -> str | None:
    """``None`` (start a local instance), ``"auto"``, ``"ray://HOST:PORT"`` or ``"HOST:PORT"``."""
    if address is not None and (not isinstance(address, str) or not _ADDRESS.match(address)):
        raise ValueError(f"ray_address: expected 'auto' (the cluster this machine belongs to), "
                         f"'ray://HOST:PORT' (Ray Client) or 'HOST:PORT' (a head node's GCS), got {address!r}")
    return address


@contextmanager
def ray_session(address: str | None = None, num_cpus: int = 1) -> Iterator[bool]:
    """Connect to Ray for the ``with`` block; yield whether this call connected.

    A process already connected (``ray.is_initialized()``) keeps its connection, which
    is left open. Otherwise this connects to ``address`` (None: ``$RAY_ADDRESS``, set
    inside a Ray job) and disconnects at the end, leaving the cluster running; without
    either it starts a local instance with ``num_cpus`` CPUs and shuts it down at the end.
    """
    ray = import_ray()
    check_ray_address(address)
    if ray.is_initialized():
        yield False
        return
    address = address or os.environ.get("RAY_ADDRESS") or None
    if address is None:
        ray.init(address="local", num_cpus=num_cpus, include_dashboard=False)
    else:
        ray.init(address=address)
    try:
        yield True
    finally:
        ray.shutdown()


class EpisodeActor:
    """One Ray worker: an :class:`~movebench.runner.EpisodeWorker` (made a Ray actor class
    by :meth:`RayExecutor.run`, ``num_cpus=1``)."""

    def __init__(self, spec: EvalSpec) -> None:
        from movebench.runner import make_worker

        self.worker = make_worker(spec)

    def fingerprint(self) -> dict[str, Any]:
        import ray

        return {**self.worker.fingerprint(), "node": ray.util.get_node_ip_address()}

    def run(self, key: EpisodeKey) -> EpisodeRecord:
        return self.worker.run(key)


@dataclass(frozen=True)
class RayExecutor(Executor):
    """``workers`` Ray actors, one episode in flight per actor.

    Attributes
    ----------
    workers : int
        Actors (``num_cpus=1`` each); the cluster must have that many CPUs.
    address : str or None
        ``None``: start a local instance with ``workers`` CPUs (shut down at the end),
        or inside a Ray job connect to ``$RAY_ADDRESS``; ``"auto"``,
        ``"ray://HOST:PORT"`` or ``"HOST:PORT"``: connect to a running cluster (left
        running). A process already connected to Ray uses that connection.
    max_episode_retries : int
        How often an episode whose actor was lost is run again on another actor.
    """

    workers: int = 1
    address: str | None = None
    max_episode_retries: int = 1

    def __post_init__(self) -> None:
        _check_workers(self.workers)
        check_ray_address(self.address)
        import_ray()  # a missing extra is reported before the run opens its files
        if isinstance(self.max_episode_retries, bool) or not isinstance(self.max_episode_retries, int) \
                or self.max_episode_retries < 0:
            raise ValueError(f"max_episode_retries: expected an int >= 0, got {self.max_episode_retries!r}")

    def run(self, spec: EvalSpec, keys: Sequence[EpisodeKey]) -> Iterator[EpisodeRecord]:
        from movebench.runner import make_policy, worker_fingerprint

        ray = import_ray()
        if not keys:
            return
        expected = worker_fingerprint(spec.policy, make_policy(spec.policy))
        n = min(self.workers, len(keys))
        with ray_session(self.address, num_cpus=self.workers):
            cpus = ray.cluster_resources().get("CPU", 0)
            if cpus < n:  # an actor without a CPU would wait forever, and its episode with it
                raise ValueError(f"workers: {n} Ray actors need {n} CPUs (num_cpus=1 each); the Ray cluster has "
                                 f"{cpus:g}; lower --workers")
            actor_cls = ray.remote(num_cpus=1, max_restarts=0)(EpisodeActor)
            actors = [actor_cls.remote(spec) for _ in range(n)]
            try:
                try:
                    prints = ray.get([a.fingerprint.remote() for a in actors])
                except ray.exceptions.RayActorError as exc:
                    raise ExecutorError(f"a Ray worker failed to start (is ppc-opt installed on every node, and "
                                        f"the policy's checkpoint at the same path?): {exc}") from exc
                for p in prints:
                    _check_fingerprint(expected, p)
                yield from dispatch(actors, keys, max_episode_retries=self.max_episode_retries)
            finally:
                for a in actors:
                    ray.kill(a)


def _check_fingerprint(driver: dict[str, Any], worker: dict[str, Any]) -> None:
    diff = {k: (driver[k], worker[k]) for k in ("package", "policy") if driver[k] != worker[k]}
    if driver["git_commit"] and worker["git_commit"] and driver["git_commit"] != worker["git_commit"]:
        diff["git_commit"] = (driver["git_commit"], worker["git_commit"])
    if diff:
        raise WorkerMismatchError(f"the Ray worker on node {worker['node']} runs other code or another checkpoint "
                                  f"than this driver (driver's, worker's): {diff}; install the same ppc-opt and "
                                  f"checkpoints on every node", diff)


def dispatch(actors: Sequence[Any], keys: Sequence[EpisodeKey], *,
             max_episode_retries: int = 1) -> Iterator[Any]:
    """Run ``actor.run.remote(key)`` for every key on ``actors``; yield results as they finish.

    At most one call per actor is in flight, so an actor's loss costs one episode, which
    goes back to the front of the queue for the remaining actors. (``ray.util.ActorPool``
    does the same bounded dispatch but raises on a lost actor without telling which
    key it held, so the key could not be retried.)

    Raises
    ------
    WorkersLostError
        No actor is left (the results yielded before stay valid).
    EpisodeKillsWorkersError
        One episode was in flight on ``max_episode_retries + 1`` actors that were all
        lost.
    """
    import ray
    from ray.exceptions import RayActorError

    queue: deque[EpisodeKey] = deque(keys)
    idle = list(actors)
    running: dict[Any, tuple[Any, EpisodeKey]] = {}
    losses: Counter[EpisodeKey] = Counter()
    finished = 0

    def submit() -> None:
        while idle and queue:
            actor, key = idle.pop(), queue.popleft()
            running[actor.run.remote(key)] = (actor, key)

    submit()
    while running:
        [ref], _ = ray.wait(list(running), num_returns=1)
        actor, key = running.pop(ref)
        try:
            result = ray.get(ref)
        except RayActorError as exc:
            ray.kill(actor)  # an unreachable actor may still be running: make the loss final
            losses[key] += 1
            if losses[key] > max_episode_retries:
                raise EpisodeKillsWorkersError(
                    f"episode {key} was running on {losses[key]} Ray workers when each was lost: a crash inside "
                    f"the episode, not a lost node? Last error: {exc}", key) from exc
            queue.appendleft(key)
            alive = len(idle) + len(running)
            if alive == 0:
                raise WorkersLostError(
                    f"every Ray worker was lost ({finished} episodes finished and saved, {len(queue)} not run); "
                    f"re-run the same command to resume them. Last error: {exc}", finished, list(queue)) from exc
            log.warning("a Ray worker was lost while running %s (%s); retrying it on the %d remaining workers",
                        key, type(exc).__name__, alive)
        else:
            idle.append(actor)
            finished += 1
            yield result
        submit()


# --------------------------------------------------------------------------- by name


def make_executor(name: str = "process", *, workers: int = 1, ray_address: str | None = None) -> Executor:
    """The executor ``name`` (one of :data:`EXECUTORS`) with ``workers`` workers.

    ``ray_address`` is for ``"ray"`` only (None: a local Ray instance).
    """
    if name == "process":
        if ray_address is not None:
            raise ValueError(f"ray_address: only the 'ray' executor connects to Ray; got {ray_address!r} with "
                             f"executor 'process'")
        return ProcessExecutor(workers)
    if name == "ray":
        return RayExecutor(workers, address=ray_address)
    raise ValueError(f"executor: expected one of {EXECUTORS}, got {name!r}")
