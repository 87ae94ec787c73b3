"""Executors (movebench.executors): the Ray executor on a real local Ray instance gives
the same records as the process pool and as one process; lost Ray workers lose no
finished work (issue 4, item 5)."""
from __future__ import annotations

import logging
import os
import sys

import pytest

from movebench.executors import (EpisodeKillsWorkersError, ProcessExecutor, RayExecutor, WorkerMismatchError,
                                 WorkersLostError, _check_fingerprint, check_ray_address, dispatch, make_executor,
                                 ray_session)
from movebench.results import EpisodeKey, read_results
from movebench.runner import EvalSpec, run_eval

ray = pytest.importorskip("ray", reason="the ray extra (pip install 'ppc-opt[ray]') is not installed")

pytestmark = pytest.mark.sim

SPEC = EvalSpec(envs=("MoveBench-Static-v1", "MoveBench-MovingHard-v1"), trials=2,
                wrappers=("open_loop", "ppc_auto"), max_steps=40)


@pytest.fixture(scope="module")
def ray_instance():
    """One local Ray instance for the module, started (and stopped) by the executors' own helper."""
    with ray_session(None, num_cpus=2) as started:
        assert started and ray.is_initialized()
        yield
    assert not ray.is_initialized()  # we started it, so we shut it down


def _untimed(x):
    """``x`` without its wall-time entries (keys ending in ``_s``), at any depth."""
    if isinstance(x, dict):
        return {k: _untimed(v) for k, v in x.items() if not k.endswith("_s")}
    if isinstance(x, list):
        return [_untimed(v) for v in x]
    return x


def _outcome(rec) -> tuple:
    """Every deterministic field of a record: all but the wall times (``env_step_s``,
    overheads, solve times); the wrapper part holds the chunk resets and the PPC trace."""
    return (rec.key, rec.success, rec.steps, rec.policy_calls, rec.error, rec.min_tcp_obj_dist_m,
            rec.violations, rec.chunks_checked, rec.extra, _untimed(rec.wrapper))


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """SPEC in this process (ProcessExecutor(1))."""
    return run_eval(SPEC, tmp_path_factory.mktemp("inline"), progress=False)


def test_ray_gives_the_records_of_one_process_and_resumes(ray_instance, reference, tmp_path):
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
    rest = []
    on_ray = run_eval(SPEC, tmp_path, executor=RayExecutor(2), progress=False, on_record=rest.append)
    assert len(reference) == 2 * 2 * 2 and len(rest) == len(reference) - 3
    assert any(r.wrapper.get("ppc_trace") for r in reference)  # the PPC trace is compared too
    assert [_outcome(r) for r in on_ray] == [_outcome(r) for r in reference]
    for w in SPEC.wrappers:  # written by the driver: one file per wrapper, one line per episode
        _, recs = read_results(tmp_path / f"scripted__{w}.jsonl")
        assert sorted(r.key for r in recs) == sorted(SPEC.keys(w))

    # a third call has nothing to run: no episode runs again, the files keep their lines
    before = {p.name: p.read_text() for p in tmp_path.glob("*.jsonl")}
    rerun = []
    again = run_eval(SPEC, tmp_path, executor=RayExecutor(2), progress=False, on_record=rerun.append)
    assert rerun == [] and [_outcome(r) for r in again] == [_outcome(r) for r in on_ray]
    assert {p.name: p.read_text() for p in tmp_path.glob("*.jsonl")} == before


# The process pool against one process: tests/movebench/test_runner.py
# (test_results_are_identical_for_two_workers).


def test_a_connection_we_did_not_start_is_left_open(ray_instance):
    with ray_session("auto", num_cpus=2) as started:
        assert not started
    assert ray.is_initialized()


# ------------------------------------------------------------------ lost workers


def _flaky_actors(n, crash_dir, crash_seeds, always=False):
    """``n`` real Ray actors whose process dies (as when its node is lost) while running
    a key whose seed is in ``crash_seeds``: once per seed, or every time (``always``)."""

    class Flaky:  # defined here so Ray ships it by value to its workers
        def run(self, key):
            marker = crash_dir / f"crashed_{key.seed}"
            if key.seed in crash_seeds and (always or not marker.exists()):
                marker.touch()
                os._exit(1)
            return key

    cls = ray.remote(num_cpus=1, max_restarts=0)(Flaky)
    return [cls.remote() for _ in range(n)]


def _keys(n):
    return [EpisodeKey("MoveBench-Static-v1", "scripted", "open_loop", s) for s in range(n)]


def _kill(actors):
    for a in actors:
        ray.kill(a)


def test_an_episode_of_a_lost_worker_is_retried_on_the_others(ray_instance, tmp_path, caplog):
    actors = _flaky_actors(2, tmp_path, crash_seeds={3})
    try:
        with caplog.at_level(logging.WARNING, logger="movebench.executors"):
            got = list(dispatch(actors, _keys(6)))
    finally:
        _kill(actors)
    assert sorted(got) == _keys(6)  # every key exactly once, the lost one included
    assert (tmp_path / "crashed_3").exists()
    assert "retrying it on the 1 remaining workers" in caplog.text


def test_losing_every_worker_stops_with_the_keys_to_resume(ray_instance, tmp_path):
    actors = _flaky_actors(1, tmp_path, crash_seeds={2})
    got = []
    try:
        with pytest.raises(WorkersLostError, match="re-run the same command to resume") as err:
            for key in dispatch(actors, _keys(5)):
                got.append(key)
    finally:
        _kill(actors)
    assert got == _keys(2)  # what finished before the loss was delivered
    assert err.value.finished == 2 and err.value.remaining == _keys(5)[2:]


def test_an_episode_that_kills_every_worker_it_runs_on_stops_the_run(ray_instance, tmp_path):
    actors = _flaky_actors(2, tmp_path, crash_seeds={0}, always=True)
    try:
        with pytest.raises(EpisodeKillsWorkersError, match="running on 2 Ray workers") as err:
            list(dispatch(actors, _keys(4), max_episode_retries=1))
    finally:
        _kill(actors)
    assert err.value.key == _keys(1)[0]


# ------------------------------------------------------------------ bad input


def test_more_actors_than_cluster_cpus_is_refused(ray_instance, tmp_path):
    with pytest.raises(ValueError, match="3 Ray actors need 3 CPUs"):
        run_eval(SPEC, tmp_path, executor=RayExecutor(3), progress=False)


def test_a_worker_with_other_code_or_checkpoint_is_refused():
    driver = {"package": "0.1.0", "git_commit": "abc", "policy": {"spec": "bc:/ckpt", "checkpoint_sha256": "11"}}
    _check_fingerprint(driver, {**driver, "git_commit": None, "node": "10.0.0.2"})  # a wheel install: no git
    with pytest.raises(WorkerMismatchError, match="10.0.0.2") as err:
        _check_fingerprint(driver, {**driver, "policy": {**driver["policy"], "checkpoint_sha256": "22"},
                                    "node": "10.0.0.2"})
    assert set(err.value.differences) == {"policy"}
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


@pytest.mark.parametrize("address", ["auto", "ray://head.example:10001", "10.0.0.1:6379"])
def test_ray_addresses(address):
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
