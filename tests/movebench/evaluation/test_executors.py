"""Executors (movebench.evaluation.executors): the Ray executor on a real local Ray instance gives
the same records as one process; lost workers (Ray actors, pool processes) lose no
finished work, their episode runs again, and an episode that keeps killing its workers
is recorded as failed while the run goes on (issue 4, item 5; SPEC §7)."""
from __future__ import annotations

import functools
import logging
import os
import platform
import sys

import numpy as np
import pytest

from movebench.evaluation.executors import (
    EpisodeQueue,
    ExecutorError,
    ProcessExecutor,
    RayExecutor,
    WorkerMismatchError,
    WorkersLostError,
    _check_fingerprint,
    check_ray_address,
    dispatch,
    make_executor,
    ray_session,
    start_actors,
)
from movebench.evaluation.results import EpisodeKey, EpisodeRecord, read_results
from movebench.evaluation.runner import run_eval
from movebench.evaluation.spec import EvalSpec
from movebench.evaluation.worker import make_policy, make_worker, worker_fingerprint

pytestmark = pytest.mark.sim

SPEC = EvalSpec(envs=("MoveBench-Static-v1", "MoveBench-MovingHard-v1"), trials=2,
                wrappers=("open_loop", "ppc_auto"), max_steps=40)
#: For the worker-process tests, whose cost is the processes' start-up.
SMALL = EvalSpec(envs=("MoveBench-Static-v1",), trials=4, wrappers=("open_loop",), max_steps=8)


def _ray():
    return pytest.importorskip("ray", reason="the ray extra (pip install 'ppc-opt[ray]') is not installed")


@pytest.fixture(scope="module")
def ray_instance():
    """One local Ray instance for the module, started (and stopped) by the executors' own helper."""
    ray = _ray()
    with ray_session(None, num_cpus=2) as started:
        assert started and ray.is_initialized()
        yield ray
    assert not ray.is_initialized()  # we started it, so we shut it down


# ------------------------------------------------------------------ comparing records


def _untimed(x):
    """``x`` without its wall-time entries (keys ending in ``_s``), at any depth."""
    if isinstance(x, dict):
        return {k: _untimed(v) for k, v in x.items() if not k.endswith("_s")}
    if isinstance(x, list):
        return [_untimed(v) for v in x]
    return x


def _outcome(rec: EpisodeRecord) -> dict:
    """Every deterministic field of a record: all but the wall times (``env_step_s``,
    overheads, solve times); the wrapper part holds the chunk resets and the PPC trace."""
    return {"success": rec.success, "steps": rec.steps, "policy_calls": rec.policy_calls, "error": rec.error,
            "min_tcp_obj_dist_m": rec.min_tcp_obj_dist_m, "violations": rec.violations,
            "chunks_checked": rec.chunks_checked, "extra": rec.extra, "wrapper": _untimed(rec.wrapper)}


def _differences(a, b, path: str = "") -> list[str]:
    """Where ``a`` and ``b`` differ: ``path: a != b`` for each differing leaf."""
    if isinstance(a, dict) and isinstance(b, dict):
        return [d for k in sorted(set(a) | set(b), key=str)
                for d in (_differences(a.get(k), b.get(k), f"{path}.{k}") if k in a and k in b
                          else [f"{path}.{k}: only in {'the first' if k in a else 'the second'}"])]
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: {len(a)} != {len(b)} entries"]
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in _differences(x, y, f"{path}[{i}]")]
    return [] if a == b else [f"{path}: {a!r} != {b!r}"]


def _assert_same_records(got: list[EpisodeRecord], want: list[EpisodeRecord]) -> None:
    """Same keys, and every deterministic field equal; a failure names the key and field."""
    assert [r.key for r in got] == [r.key for r in want]
    diffs = [f"{g.key}: {d}" for g, w in zip(got, want) for d in _differences(_outcome(g), _outcome(w))]
    assert not diffs, f"{len(diffs)} differences, the first: " + "; ".join(diffs[:5])


def test_the_record_comparison_names_the_key_and_field():
    key = EpisodeKey("MoveBench-Static-v1", "scripted", "open_loop", 3)
    a = EpisodeRecord(key=key, success=True, steps=10, wrapper={"ppc_trace": [{"alpha": 0.5, "solve_time_s": 1e-3}]})
    b = EpisodeRecord(key=key, success=True, steps=10, wrapper={"ppc_trace": [{"alpha": 0.25, "solve_time_s": 2e-3}]})
    _assert_same_records([a], [EpisodeRecord(**{**a.__dict__, "wrapper": {"ppc_trace": [{"alpha": 0.5}]}})])
    with pytest.raises(AssertionError, match=r"seed=3.*\.wrapper\.ppc_trace\[0\]\.alpha: 0\.5 != 0\.25"):
        _assert_same_records([a], [b])


# ------------------------------------------------------------------ Ray: same records, resume


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """SPEC in this process (ProcessExecutor(1))."""
    return run_eval(SPEC, tmp_path_factory.mktemp("inline"), progress=False)


def test_ray_gives_the_records_of_one_process_and_resumes(ray_instance, reference, tmp_path, monkeypatch, caplog):
    import movebench.evaluation.executors

    class Stop(Exception):
        pass

    seen = []

    def stop_after_three(rec):
        seen.append(rec)
        if len(seen) == 3:
            raise Stop  # the driver dies after its 3rd record: the executor's actors are stopped

    with pytest.raises(Stop):
        run_eval(SPEC, tmp_path, executor=RayExecutor(2), progress=False, on_record=stop_after_three)
    assert sum(len(read_results(p)[1]) for p in tmp_path.glob("*.jsonl")) == 3

    # The driver's edits are not compared with a cluster's workers: a warning says so
    # (here the fixture's connection counts as a cluster this run did not start).
    real = movebench.evaluation.executors.code_version
    monkeypatch.setattr(movebench.evaluation.executors, "code_version", lambda *a, **k: {**real(*a, **k),
                                                                            "git_diff_sha256": "ab" * 32})
    rest = []
    with caplog.at_level(logging.WARNING, logger="movebench.evaluation.executors"):
        on_ray = run_eval(SPEC, tmp_path, executor=RayExecutor(2), progress=False, on_record=rest.append)
    assert "this checkout has uncommitted changes (git diff sha256 abababababab" in caplog.text
    assert len(reference) == 2 * 2 * 2 and len(rest) == len(reference) - 3
    assert any(r.wrapper.get("ppc_trace") for r in reference)  # the PPC trace is compared too
    _assert_same_records(on_ray, reference)
    for w in SPEC.wrappers:  # written by the driver: one file per wrapper, one line per episode
        _, recs = read_results(tmp_path / f"scripted__{w}.jsonl")
        assert sorted(r.key for r in recs) == sorted(SPEC.keys(w))

    # a third call has nothing to run: no episode runs again, the files keep their lines
    before = {p.name: p.read_text() for p in tmp_path.glob("*.jsonl")}
    rerun = []
    again = run_eval(SPEC, tmp_path, executor=RayExecutor(2), progress=False, on_record=rerun.append)
    assert rerun == []
    _assert_same_records(again, on_ray)
    assert {p.name: p.read_text() for p in tmp_path.glob("*.jsonl")} == before


# The process pool against one process: tests/movebench/evaluation/test_runner.py
# (test_results_are_identical_for_two_workers).


def test_a_connection_we_did_not_start_is_left_open(ray_instance):
    with ray_session("auto", num_cpus=2) as started:
        assert not started
    assert ray_instance.is_initialized()


# ------------------------------------------------------------------ the shared bookkeeping


def _keys(n, env="MoveBench-Static-v1"):
    return [EpisodeKey(env, "scripted", "open_loop", s) for s in range(n)]


def test_the_episode_queue_retries_a_lost_key_first_then_records_it_as_failed(caplog):
    keys = _keys(3)
    q = EpisodeQueue(keys, max_episode_retries=2, workers_name="worker processes")
    assert q.pop() == keys[0] and q.pop() == keys[1]
    with caplog.at_level(logging.WARNING, logger="movebench.evaluation.executors"):
        for _ in (1, 2):
            assert q.lost(keys[1], OSError("killed"), alive=1) is None
            assert list(q.pending) == [keys[1], keys[2]]  # back at the front: seed-major order kept
            assert q.pop() == keys[1]
        assert "retrying it on the 1 remaining worker processes" in caplog.text
        failed = q.lost(keys[1], OSError("killed"), alive=1)  # the 3rd loss with 2 retries: given up
    assert failed.key == keys[1] and not failed.success and failed.steps == 0
    assert failed.error == "RuntimeError: worker process lost 3 times while running this episode: OSError: killed"
    assert "it is recorded as failed and the run goes on" in caplog.text
    assert list(q.pending) == [keys[2]] and q.finished == 1
    q.check_workers_left(1, OSError("killed"))  # a worker left: no error
    with pytest.raises(WorkersLostError, match="1 episodes finished and saved, 1 not run") as err:
        q.check_workers_left(0, OSError("killed"))
    assert err.value.remaining == [keys[2]]


# ------------------------------------------------------------------ worker processes


def _crashing_worker(spec, *, crash_dir, once=(), always=()):
    """A real worker (:func:`make_worker`) whose process dies (``os._exit``, as under the
    OOM killer) when it starts an episode with a seed in ``once`` (the first time) or
    ``always``. Module level: the spawned worker processes unpickle it."""
    worker = make_worker(spec)
    run = worker.run

    def run_or_die(key):
        marker = crash_dir / f"crashed_{key.seed}_{os.getpid()}"
        if key.seed in always or (key.seed in once and not list(crash_dir.glob(f"crashed_{key.seed}_*"))):
            marker.touch()
            os._exit(1)
        return run(key)

    worker.run = run_or_die
    return worker


def test_a_killed_worker_process_is_replaced_and_the_run_completes(tmp_path, caplog):
    crash_dir = tmp_path / "crashes"
    crash_dir.mkdir()
    factory = functools.partial(_crashing_worker, crash_dir=crash_dir, once={1}, always={2})
    with caplog.at_level(logging.WARNING, logger="movebench.evaluation.executors"):
        got = run_eval(SMALL, tmp_path / "pool", executor=ProcessExecutor(2, worker_factory=factory), progress=False)
    # seed 1 died once and ran again; seed 2 killed both processes it ran on: a failed record
    assert len(list(crash_dir.glob("crashed_1_*"))) == 1 and len(list(crash_dir.glob("crashed_2_*"))) == 2
    _, in_file = read_results(tmp_path / "pool" / "scripted__open_loop.jsonl")
    assert sorted(r.key for r in in_file) == SMALL.keys("open_loop")  # every key exactly once
    failed = {r.key.seed: r for r in got if r.error}
    assert list(failed) == [2] and failed[2].error.startswith(
        "RuntimeError: worker process lost 2 times while running this episode: BrokenProcessPool")
    assert "retrying it on the" in caplog.text and "recorded as failed and the run goes on" in caplog.text
    reference = run_eval(SMALL, tmp_path / "inline", progress=False)  # this process, no crash
    assert all(r.error is None and r.steps == SMALL.max_steps for r in reference)
    _assert_same_records([r for r in got if r.key.seed != 2], [r for r in reference if r.key.seed != 2])


def test_a_worker_process_that_cannot_start_stops_the_run_naming_the_cause(tmp_path):
    empty = tmp_path / "no_checkpoint_here"  # a folder (the spec checks that) without a policy in it
    empty.mkdir()
    spec = EvalSpec(policy=f"bc:{empty}", envs=("MoveBench-Static-v1",), trials=1, wrappers=("open_loop",))
    with pytest.raises(ExecutorError, match="a worker process failed to start: .*no_checkpoint_here.*policy.json"):
        list(ProcessExecutor(2).run(spec, spec.keys("open_loop")))  # one key: one process


# ------------------------------------------------------------------ lost Ray actors


def _flaky_actors(ray, n, crash_dir, crash_seeds, *, always=False, mode="exit", bad_start=(), fingerprint=None):
    """``n`` real Ray actors that fail while running a key whose seed is in ``crash_seeds``
    (once per seed, or every time: ``always``): their process dies as when a node is lost
    (``mode="exit"``) or ``run`` raises (``"raise"``). Actor ``i`` in ``bad_start``
    raises in its constructor (a node without a simulator)."""

    class Flaky:  # defined here so Ray ships it by value to its workers
        def __init__(self, bad):
            if bad:
                raise RuntimeError("no Vulkan device on this node")

        def fingerprint(self):
            return {**fingerprint, "node": "10.0.0.9"}

        def run(self, key):
            marker = crash_dir / f"crashed_{key.seed}"
            if key.seed in crash_seeds and (always or not marker.exists()):
                marker.touch()
                if mode == "exit":
                    os._exit(1)
                raise ValueError(f"a bug outside the episode at seed {key.seed}")
            return key

    cls = ray.remote(num_cpus=1, max_restarts=0)(Flaky)
    return [cls.remote(i in bad_start) for i in range(n)]


def _kill(ray, actors):
    for a in actors:
        ray.kill(a)


@pytest.mark.parametrize("mode", ["exit", "raise"])
def test_an_episode_of_a_lost_worker_is_retried_on_the_others(ray_instance, tmp_path, caplog, mode):
    actors = _flaky_actors(ray_instance, 2, tmp_path, crash_seeds={3}, mode=mode)
    try:
        with caplog.at_level(logging.WARNING, logger="movebench.evaluation.executors"):
            got = list(dispatch(actors, _keys(6)))
    finally:
        _kill(ray_instance, actors)
    assert sorted(got) == _keys(6)  # every key exactly once, the lost one included
    assert (tmp_path / "crashed_3").exists()
    assert "retrying it on the 1 remaining Ray workers" in caplog.text
    if mode == "raise":
        assert "ValueError: a bug outside the episode at seed 3" in caplog.text


def test_losing_every_worker_stops_with_the_keys_to_resume(ray_instance, tmp_path):
    actors = _flaky_actors(ray_instance, 1, tmp_path, crash_seeds={2})
    got = []
    try:
        with pytest.raises(WorkersLostError, match="re-run the same command to resume") as err:
            for key in dispatch(actors, _keys(5)):
                got.append(key)
    finally:
        _kill(ray_instance, actors)
    assert got == _keys(2)  # what finished before the loss was delivered
    assert err.value.finished == 2 and err.value.remaining == _keys(5)[2:]


def test_an_episode_that_kills_its_workers_is_recorded_as_failed_and_the_run_goes_on(ray_instance, tmp_path):
    actors = _flaky_actors(ray_instance, 2, tmp_path, crash_seeds={0}, always=True)
    try:
        got = list(dispatch(actors, _keys(4), max_episode_retries=0))
    finally:
        _kill(ray_instance, actors)
    failed = [r for r in got if isinstance(r, EpisodeRecord)]
    assert sorted(r if not isinstance(r, EpisodeRecord) else r.key for r in got) == _keys(4)
    assert [r.key for r in failed] == _keys(1) and not failed[0].success
    assert failed[0].error.startswith("RuntimeError: worker process lost 1 times while running this episode: "
                                      "ActorDiedError")


def test_a_worker_that_fails_to_start_is_left_out(ray_instance, tmp_path, caplog):
    expected = worker_fingerprint("scripted", make_policy("scripted"))
    actors = _flaky_actors(ray_instance, 2, tmp_path, crash_seeds=set(), bad_start={0}, fingerprint=expected)
    try:
        with caplog.at_level(logging.ERROR, logger="movebench.evaluation.executors"):
            started = start_actors(actors, expected)
        assert started == actors[1:]
        assert "a Ray worker failed to start and is left out" in caplog.text
        assert "no Vulkan device on this node" in caplog.text
        assert sorted(dispatch(started, _keys(3))) == _keys(3)
        with pytest.raises(ExecutorError, match="no Ray worker started.*no Vulkan device"):
            start_actors(actors[:1], expected)
    finally:
        _kill(ray_instance, actors)


# ------------------------------------------------------------------ bad input


def test_more_actors_than_cluster_cpus_is_refused(ray_instance, tmp_path):
    with pytest.raises(ValueError, match="3 Ray actors need 3 CPUs"):
        run_eval(SPEC, tmp_path, executor=RayExecutor(3), progress=False)


def test_the_fingerprint_holds_the_software_stack():
    from importlib.metadata import version

    fp = worker_fingerprint("scripted", make_policy("scripted"))
    assert fp["stack"] == {"mani_skill": version("mani_skill"), "sapien": version("sapien"), "numpy": np.__version__,
                           "torch": version("torch"), "pin": version("pin"), "daqp": version("daqp"),
                           "osqp": version("osqp")}
    assert fp["python"] == platform.python_version() and fp["machine"] == platform.machine()
    assert fp["policy"]["spec"] == "scripted"


@pytest.mark.parametrize("entry, other", [
    ("policy", {"spec": "bc:/ckpt", "checkpoint_sha256": "22"}),
    ("stack", {"numpy": "1.26.4"}),
    ("machine", "aarch64"),
    ("python", "3.12.1"),
    ("package", "0.2.0"),
])
def test_a_worker_with_another_software_stack_or_checkpoint_is_refused(entry, other):
    driver = {"package": "0.1.0", "git_commit": "abc", "stack": {"numpy": "2.4.6"}, "python": "3.11.7",
              "machine": "x86_64", "policy": {"spec": "bc:/ckpt", "checkpoint_sha256": "11"}}
    _check_fingerprint(driver, {**driver, "git_commit": None, "node": "10.0.0.2"})  # a wheel install: no git
    with pytest.raises(WorkerMismatchError, match="10.0.0.2") as err:
        _check_fingerprint(driver, {**driver, entry: other, "node": "10.0.0.2"})
    assert err.value.differences == {entry: (driver[entry], other)}
    with pytest.raises(WorkerMismatchError, match="git_commit"):
        _check_fingerprint(driver, {**driver, "git_commit": "def", "node": "10.0.0.3"})


def test_missing_ray_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now raises ImportError
    with pytest.raises(ImportError, match=r"pip install 'ppc-opt\[ray\]'"):
        RayExecutor(2)
    assert isinstance(make_executor("process", workers=2), ProcessExecutor)  # the default needs no Ray


@pytest.mark.parametrize("kwargs, match", [
    ({"name": "dask"}, "executor: expected one of"),
    ({"name": "process", "workers": 0}, "workers: expected an int >= 1"),
    ({"name": "ray", "workers": 0}, "workers: expected an int >= 1"),
    ({"name": "process", "ray_address": "auto"}, "only the 'ray' executor"),
    ({"name": "ray", "ray_address": "http://head:8265"}, "ray_address: expected 'auto'"),
    ({"name": "ray", "ray_address": "ray://head"}, "ray_address: expected 'auto'"),
])
def test_bad_executor_arguments_are_refused(kwargs, match):
    name = kwargs.pop("name")
    with pytest.raises(ValueError, match=match):
        make_executor(name, **kwargs)


@pytest.mark.parametrize("retries", [-1, 1.5, True])
def test_bad_retry_counts_are_refused(retries):
    with pytest.raises(ValueError, match="max_episode_retries: expected an int >= 0"):
        ProcessExecutor(2, max_episode_retries=retries)


@pytest.mark.parametrize("address", ["auto", "ray://head.example:10001", "10.0.0.1:6379"])
def test_ray_addresses(address):
    _ray()
    assert check_ray_address(address) == address
    assert RayExecutor(4, address=address).address == address


def test_run_eval_refuses_workers_beside_an_executor(tmp_path):
    with pytest.raises(ValueError, match="workers: give the worker count to the executor"):
        run_eval(SPEC, tmp_path, workers=2, executor=ProcessExecutor(2), progress=False)


@pytest.mark.parametrize("argv, match", [
    (["--executor", "process", "--ray-address", "auto"], "--ray-address: only with --executor ray"),
    (["--executor", "ray", "--workers", "0"], "--workers: expected an int >= 1"),
    (["--executor", "ray", "--ray-address", "localhost"], "--executor ray: ray_address: expected"),
    (["--executor", "mpi"], None),
])
def test_eval_cli_refuses_bad_executor_flags(tmp_path, argv, match, capsys):
    from movebench.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["eval", "--envs", "Static", "--trials", "1", "--out", str(tmp_path), *argv])
    if match is None:  # argparse's own choices check
        assert exc.value.code == 2 and "invalid choice: 'mpi'" in capsys.readouterr().err
    else:
        assert match in str(exc.value.code)
    assert not list(tmp_path.glob("*.jsonl"))  # refused before anything ran
