"""Where episodes run: local worker processes (default) or Ray actors (issue 4).

An executor gets the run's :class:`~movebench.evaluation.spec.EvalSpec` and the episode keys
still to do, and yields one :class:`~movebench.evaluation.results.EpisodeRecord` per key in
completion order. The driver (:func:`movebench.evaluation.runner.run_eval`) appends each record to
its results file the moment it arrives, so resume, kill safety and the report are the
same for every executor, and the results are identical for any executor and worker
count (every episode reconfigures its scene; :mod:`movebench.evaluation.episode`).

Every worker holds one :class:`~movebench.evaluation.worker.EpisodeWorker` built by
:func:`~movebench.evaluation.worker.make_worker` (one torch thread, ``OMP_NUM_THREADS=1``) with
every env and wrapper of the spec built when it starts, and runs one episode at a time.

* :class:`ProcessExecutor` (``--executor process``): ``workers`` spawned processes on
  this machine; ``workers=1`` runs in this process. A process that dies (OOM killer,
  segfault) is replaced and its episode runs again.
* :class:`RayExecutor` (``--executor ray``): ``workers`` Ray actors (``num_cpus=1``
  each) on a local Ray instance or a cluster. An actor that fails to start is left
  out; a lost actor (its node died, its process was killed) is not replaced, and its
  episode runs again on the others. The run stops with :class:`WorkersLostError` when
  no actor is left; re-running the same command resumes.

Both share :class:`EpisodeQueue`: a lost worker loses no finished work (those records
are already in the results files), its one in-flight episode goes back to the front of
the queue, and an episode that was in flight on ``max_episode_retries + 1`` lost workers
(a crash inside the episode, not a lost node) is given up as a failed record (SPEC §7:
an error in one episode is recorded and the run goes on).

Ray is an optional dependency (``pip install 'ppc-opt[ray]'``), imported only when a
:class:`RayExecutor` is made. On a cluster every node needs the same software stack and
the policy's checkpoint at the same path; each actor's is compared with the driver's
when it starts (:class:`WorkerMismatchError`). See docs/evaluation.md, "Executors".
"""
from __future__ import annotations

import logging
import multiprocessing as mp
import os
import re
from abc import ABC, abstractmethod
from collections import Counter, deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass
from types import ModuleType
from typing import Any

from movebench.evaluation.results import EpisodeKey, EpisodeRecord, EpisodeRecorder, code_version
from movebench.evaluation.spec import EvalSpec
from movebench.evaluation.worker import EpisodeWorker, make_policy, make_worker, worker_fingerprint

log = logging.getLogger(__name__)

#: Executor names of ``movebench eval --executor``.
EXECUTORS: tuple[str, ...] = ("process", "ray")

_RAY_EXTRA = "pip install 'ppc-opt[ray]'"
_ADDRESS = re.compile(r"^(auto|ray://[^\s:/]+:\d+|[^\s:/]+:\d+)$")

#: Builds a worker's :class:`~movebench.evaluation.worker.EpisodeWorker` from the spec, in the
#: worker's process (default :func:`movebench.evaluation.worker.make_worker`).
WorkerFactory = Callable[["EvalSpec"], "EpisodeWorker"]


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


class WorkerMismatchError(ExecutorError):
    """A worker runs another software stack or checkpoint than the driver.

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
    def run(self, spec: EvalSpec, keys: Sequence[EpisodeKey], *, policy: Any = None) -> Iterator[EpisodeRecord]:
        """Yield one record per key of ``keys``, in completion order.

        ``policy`` is the driver's loaded chunk policy of ``spec`` (None: loaded here
        where needed). Closing the generator early (the driver failed, Ctrl-C) stops
        the workers.
        """


def _check_workers(workers: Any) -> int:
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers: expected an int >= 1 (worker processes / Ray actors), got {workers!r}")
    return workers


def _check_retries(retries: Any) -> int:
    if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
        raise ValueError(f"max_episode_retries: expected an int >= 0, got {retries!r}")
    return retries


def start_worker(spec: EvalSpec, factory: WorkerFactory | None = None) -> EpisodeWorker:
    """A worker with every env and wrapper of ``spec`` built, so that a node or set-up
    problem (simulator, renderer, checkpoint) shows when the worker starts, not as an
    exception outside an episode."""
    worker = (make_worker if factory is None else factory)(spec)
    for env_id in spec.envs:
        worker.env(env_id)
    for name in spec.wrappers:
        worker.wrapper(name)
    return worker


def _describe(exc: BaseException | None) -> str:
    """One line for a worker's loss: the exception raised inside a Ray task or actor
    constructor, else ``exc``'s first line."""
    cause = getattr(exc, "cause", None)  # RayTaskError: the exception raised in the actor
    err = cause if isinstance(cause, BaseException) else exc
    lines = [ln.strip() for ln in str(err).splitlines() if ln.strip()]
    if getattr(err, "actor_init_failed", False) and lines:  # the message ends with the constructor's error
        return f"{type(err).__name__}, raised in the actor's constructor: {lines[-1]}"
    return f"{type(err).__name__}: {lines[0]}" if lines else type(err).__name__


class EpisodeQueue:
    """The episode keys still to run and how often each was lost with its worker.

    The bookkeeping both executors share; they keep one episode in flight per worker,
    so a lost worker names the one key it held.

    Parameters
    ----------
    keys : iterable of EpisodeKey
    max_episode_retries : int
        How often an episode whose worker was lost runs again.
    workers_name : str
        What the workers are called in messages (``"worker processes"``, ``"Ray workers"``).
    """

    def __init__(self, keys: Iterable[EpisodeKey], *, max_episode_retries: int = 1,
                 workers_name: str = "workers") -> None:
        self.pending: deque[EpisodeKey] = deque(keys)
        self.losses: Counter[EpisodeKey] = Counter()
        self.finished = 0
        self.max_episode_retries = _check_retries(max_episode_retries)
        self.workers_name = workers_name

    def __bool__(self) -> bool:
        return bool(self.pending)

    def pop(self) -> EpisodeKey:
        """The next key to run."""
        return self.pending.popleft()

    def push_back(self, key: EpisodeKey) -> None:
        """Return ``key`` to the front of the queue without counting a loss (it never ran)."""
        self.pending.appendleft(key)

    def done(self) -> None:
        """A record was delivered."""
        self.finished += 1

    def lost(self, key: EpisodeKey, exc: BaseException, alive: int) -> EpisodeRecord | None:
        """Count that the worker running ``key`` was lost (``exc``); ``alive`` workers remain.

        Returns
        -------
        EpisodeRecord or None
            The failed record of ``key`` (to be delivered like any record) once it was
            in flight on ``max_episode_retries + 1`` lost workers; otherwise None, and
            ``key`` is back at the front of the queue.
        """
        self.losses[key] += 1
        n = self.losses[key]
        if n > self.max_episode_retries:
            log.error("episode %s was running on %d %s when each was lost (a crash inside the episode, not a lost "
                      "node?); it is recorded as failed and the run goes on. Last error: %s",
                      key, n, self.workers_name, _describe(exc))
            self.finished += 1
            msg = f"worker process lost {n} times while running this episode: {_describe(exc)}"
            return EpisodeRecorder(key).fail(RuntimeError(msg))
        self.pending.appendleft(key)
        if alive:
            log.warning("a worker was lost while running %s (%s); retrying it on the %d remaining %s",
                        key, _describe(exc), alive, self.workers_name)
        return None

    def check_workers_left(self, alive: int, exc: BaseException) -> None:
        """Raise :class:`WorkersLostError` when keys remain but no worker is ``alive``."""
        if alive == 0 and self.pending:
            raise WorkersLostError(
                f"every one of the {self.workers_name} was lost ({self.finished} episodes finished and saved, "
                f"{len(self.pending)} not run); re-run the same command to resume them. "
                f"Last error: {_describe(exc)}", self.finished, list(self.pending)) from exc


# --------------------------------------------------------------------------- processes


@dataclass(frozen=True)
class ProcessExecutor(Executor):
    """``workers`` spawned processes on this machine (1: run in this process).

    ``spawn``, not ``fork``: a forked SAPIEN/PhysX or torch state is not safe to reuse.
    Each worker process is a one-process :class:`concurrent.futures.ProcessPoolExecutor`:
    a process that dies (OOM killer, segfault) breaks only its own pool, which names
    the one episode it held; that worker is replaced and the episode re-queued
    (:class:`EpisodeQueue`). An exception raised by a worker outside an episode is
    handled the same way (the process is replaced). With ``workers=1`` the episodes
    run in this process and such an exception propagates.

    Attributes
    ----------
    workers : int
    max_episode_retries : int
        How often an episode whose process was lost runs again before it is recorded
        as failed.
    worker_factory : callable, optional
        ``spec -> EpisodeWorker`` run in each worker process (default
        :func:`movebench.evaluation.worker.make_worker`); a module-level function, since it is
        pickled to the spawned processes.
    """

    workers: int = 1
    max_episode_retries: int = 1
    worker_factory: WorkerFactory | None = None

    def __post_init__(self) -> None:
        _check_workers(self.workers)
        _check_retries(self.max_episode_retries)

    def run(self, spec: EvalSpec, keys: Sequence[EpisodeKey], *, policy: Any = None) -> Iterator[EpisodeRecord]:
        if not keys:
            return
        if self.workers == 1:
            worker = start_worker(spec, self.worker_factory)
            try:
                for key in keys:
                    yield worker.run(key)
            finally:
                worker.close()
            return
        yield from _run_processes(spec, keys, min(self.workers, len(keys)), self.worker_factory,
                                  self.max_episode_retries)


class _WorkerProcess:
    """One worker process: a one-process pool started with :func:`_process_start`."""

    def __init__(self, spec: EvalSpec, factory: WorkerFactory | None, ctx: Any) -> None:
        self.pool = ProcessPoolExecutor(1, mp_context=ctx)
        # Not the pool's initializer: an initializer's exception is only logged in the
        # child, while a task's comes back here (a missing checkpoint is named).
        self.started: Future = self.pool.submit(_process_start, spec, factory)

    def submit(self, key: EpisodeKey) -> Future:
        return self.pool.submit(_process_run, key)

    def stop(self, kill: bool) -> None:
        """Shut the process down; ``kill``: at once, even in the middle of an episode."""
        if kill:
            if hasattr(self.pool, "kill_workers"):  # Python >= 3.14
                self.pool.kill_workers()
            else:
                for p in list((self.pool._processes or {}).values()):  # what 3.14's kill_workers does
                    p.kill()
        self.pool.shutdown(wait=True, cancel_futures=True)


def _run_processes(spec: EvalSpec, keys: Sequence[EpisodeKey], n: int, factory: WorkerFactory | None,
                   max_episode_retries: int) -> Iterator[EpisodeRecord]:
    ctx = mp.get_context("spawn")
    queue = EpisodeQueue(keys, max_episode_retries=max_episode_retries, workers_name="worker processes")
    starting: dict[Future, _WorkerProcess] = {}
    running: dict[Future, tuple[_WorkerProcess, EpisodeKey]] = {}
    idle: list[_WorkerProcess] = []

    def start() -> None:
        w = _WorkerProcess(spec, factory, ctx)
        starting[w.started] = w

    def submit() -> None:
        while idle and queue:
            w, key = idle.pop(), queue.pop()
            try:
                running[w.submit(key)] = (w, key)
            except BrokenProcessPool:  # died while idle: its episode never started
                queue.push_back(key)
                w.stop(kill=True)
                start()

    for _ in range(n):
        start()
    try:
        while starting or running:
            done, _ = wait([*starting, *running], return_when=FIRST_COMPLETED)
            # Finished episodes first: a failed start below must not drop their records.
            for fut in sorted(done, key=lambda f: f in starting):
                if fut in starting:
                    w = starting.pop(fut)
                    try:
                        fut.result()
                    except Exception as exc:  # the set-up every process of this machine shares failed
                        w.stop(kill=True)
                        raise ExecutorError(f"a worker process failed to start: {_describe(exc)}") from exc
                    idle.append(w)
                    continue
                w, key = running.pop(fut)
                try:
                    rec = fut.result()
                except Exception as exc:  # BrokenProcessPool: the process died; else run() raised
                    w.stop(kill=True)
                    failed = queue.lost(key, exc, alive=len(idle) + len(running) + len(starting) + 1)
                    if queue:
                        start()  # the replacement; its start-up is checked like the first ones
                    if failed is not None:
                        yield failed
                    continue
                idle.append(w)
                queue.done()
                yield rec
            submit()
    finally:
        for w in [*starting.values(), *(w for w, _ in running.values())]:
            w.stop(kill=True)
        for w in idle:
            w.stop(kill=False)


_PROCESS_WORKER: EpisodeWorker | None = None


def _process_start(spec: EvalSpec, factory: WorkerFactory | None) -> None:
    global _PROCESS_WORKER
    _PROCESS_WORKER = start_worker(spec, factory)


def _process_run(key: EpisodeKey) -> EpisodeRecord:
    if _PROCESS_WORKER is None:  # pragma: no cover - _process_start is the first task of every process
        raise RuntimeError("movebench worker process used before it was started")
    return _PROCESS_WORKER.run(key)


# --------------------------------------------------------------------------- Ray


def import_ray() -> ModuleType:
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


def _session_address(address: str | None) -> str | None:
    return address or os.environ.get("RAY_ADDRESS") or None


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
    address = _session_address(address)
    if address is None:
        ray.init(address="local", num_cpus=num_cpus, include_dashboard=False)
    else:
        ray.init(address=address)
    try:
        yield True
    finally:
        ray.shutdown()


class EpisodeActor:
    """One Ray worker: a started :class:`~movebench.evaluation.worker.EpisodeWorker`
    (:func:`start_worker`; made a Ray actor class by :meth:`RayExecutor.run`,
    ``num_cpus=1``)."""

    def __init__(self, spec: EvalSpec) -> None:
        self.worker = start_worker(spec)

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
        Actors (``num_cpus=1`` each); the cluster must have that many CPUs in total
        (``ray.cluster_resources()``: on a shared cluster actors wait for free CPUs;
        on an autoscaling one only the nodes up now count).
    address : str or None
        ``None``: start a local instance with ``workers`` CPUs (shut down at the end),
        or inside a Ray job connect to ``$RAY_ADDRESS``; ``"auto"``,
        ``"ray://HOST:PORT"`` or ``"HOST:PORT"``: connect to a running cluster (left
        running). A process already connected to Ray uses that connection.
    max_episode_retries : int
        How often an episode whose actor was lost runs again on another actor before
        it is recorded as failed.
    """

    workers: int = 1
    address: str | None = None
    max_episode_retries: int = 1

    def __post_init__(self) -> None:
        _check_workers(self.workers)
        check_ray_address(self.address)
        import_ray()  # a missing extra is reported before the run opens its files
        _check_retries(self.max_episode_retries)

    def run(self, spec: EvalSpec, keys: Sequence[EpisodeKey], *, policy: Any = None) -> Iterator[EpisodeRecord]:
        ray = import_ray()
        if not keys:
            return
        expected = worker_fingerprint(spec.policy, make_policy(spec.policy) if policy is None else policy)
        n = min(self.workers, len(keys))
        started_local = ray.is_initialized() is False and _session_address(self.address) is None
        with ray_session(self.address, num_cpus=self.workers):
            diff = code_version()["git_diff_sha256"]
            if diff is not None and not started_local:
                log.warning("this checkout has uncommitted changes (git diff sha256 %s...), which are not compared "
                            "with the Ray workers': workers on other nodes may run the committed code while the "
                            "results header records the edited one", diff[:12])
            cpus = ray.cluster_resources().get("CPU", 0)
            if cpus < n:  # an actor without a CPU would wait forever, and its episode with it
                raise ValueError(f"workers: {n} Ray actors need {n} CPUs (num_cpus=1 each); the Ray cluster has "
                                 f"{cpus:g}; lower --workers")
            actor_cls = ray.remote(num_cpus=1, max_restarts=0)(EpisodeActor)
            actors = [actor_cls.remote(spec) for _ in range(n)]
            try:
                started = start_actors(actors, expected)
                yield from dispatch(started, keys, max_episode_retries=self.max_episode_retries)
            finally:
                for a in actors:
                    ray.kill(a)


def start_actors(actors: Sequence[Any], expected: dict[str, Any]) -> list[Any]:
    """The actors of ``actors`` that started, each checked against the driver's fingerprint.

    An actor whose construction (or ``fingerprint()``) raised is killed and left out,
    with an error logged (one bad node does not stop a cluster run).

    Raises
    ------
    ExecutorError
        No actor started.
    WorkerMismatchError
        A started actor's software stack or checkpoint differs from ``expected``.
    """
    import ray
    from ray.exceptions import RayActorError, RayTaskError

    refs = [a.fingerprint.remote() for a in actors]
    started, last = [], None
    for actor, ref in zip(actors, refs):
        try:
            fp = ray.get(ref)
        except (RayActorError, RayTaskError) as exc:
            ray.kill(actor)
            last = exc
            log.error("a Ray worker failed to start and is left out (is ppc-opt installed on its node, and the "
                      "policy's checkpoint at the same path?): %s", _describe(exc))
            continue
        _check_fingerprint(expected, fp)
        started.append(actor)
    if not started:
        raise ExecutorError(f"no Ray worker started (is ppc-opt installed on every node, and the policy's "
                            f"checkpoint at the same path?): {_describe(last)}") from last
    return started


def _check_fingerprint(driver: dict[str, Any], worker: dict[str, Any]) -> None:
    diff = {k: (driver[k], worker.get(k)) for k in driver
            if k not in ("git_commit", "node") and driver[k] != worker.get(k)}
    if driver.get("git_commit") and worker.get("git_commit") and driver["git_commit"] != worker["git_commit"]:
        diff["git_commit"] = (driver["git_commit"], worker["git_commit"])
    if diff:
        raise WorkerMismatchError(f"the Ray worker on node {worker.get('node')} runs another software stack or "
                                  f"checkpoint than this driver (driver's, worker's): {diff}; install the same "
                                  f"ppc-opt, dependencies and checkpoints on every node", diff)


def dispatch(actors: Sequence[Any], keys: Sequence[EpisodeKey], *,
             max_episode_retries: int = 1) -> Iterator[Any]:
    """Run ``actor.run.remote(key)`` for every key on ``actors``; yield results as they finish.

    At most one call per actor is in flight, so an actor's loss costs one episode
    (:class:`EpisodeQueue`). An actor is lost when it dies (``RayActorError``) or its
    ``run`` raises (``RayTaskError``: an exception outside the episode, whose state is
    not trusted); it is killed and not replaced. An episode in flight on
    ``max_episode_retries + 1`` lost actors is yielded as a failed record.
    (``ray.util.ActorPool`` does the same bounded dispatch but raises on a lost actor
    without telling which key it held, so the key could not be retried.)

    Raises
    ------
    WorkersLostError
        No actor is left (the results yielded before stay valid).
    """
    import ray
    from ray.exceptions import RayActorError, RayTaskError

    queue = EpisodeQueue(keys, max_episode_retries=max_episode_retries, workers_name="Ray workers")
    idle = list(actors)
    running: dict[Any, tuple[Any, EpisodeKey]] = {}

    def submit() -> None:
        while idle and queue:
            actor, key = idle.pop(), queue.pop()
            running[actor.run.remote(key)] = (actor, key)

    submit()
    while running:
        [ref], _ = ray.wait(list(running), num_returns=1)
        actor, key = running.pop(ref)
        try:
            result = ray.get(ref)
        except (RayActorError, RayTaskError) as exc:
            ray.kill(actor)  # an unreachable actor may still be running: make the loss final
            alive = len(idle) + len(running)
            failed = queue.lost(key, exc, alive)
            if failed is not None:
                yield failed
            queue.check_workers_left(alive, exc)
        else:
            idle.append(actor)
            queue.done()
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
