"""``movebench.reporting.video``: rendered re-runs of chosen episodes, side by side, as MP4.

One short real episode pair (MovingHard seed 12, 30 steps, 64 px panels) is rendered
once per module; the tests decode the MP4, check the layout, and check that rendering
leaves the episode exactly as the runner plays it without rendering.
"""
from __future__ import annotations

import json

import imageio.v2 as imageio
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from movebench.evaluation.episode import run_episode
from movebench.evaluation.results import (
    TIMING_KEYS,
    EpisodeKey,
    EpisodeRecord,
    ResultsFile,
    read_results,
    record_outcome,
)
from movebench.evaluation.runner import results_path
from movebench.evaluation.spec import EvalSpec
from movebench.evaluation.worker import EpisodeWorker, build_wrapper
from movebench.reporting.video import (
    VideoRenderer,
    compare_with_results,
    default_key_ticks,
    json_differences,
    key_frame_strip,
    render_episode,
    render_video,
)
from movebench.reporting.video_frames import (
    Panel,
    band_height,
    caption,
    compose,
    panel_image,
    replacing,
    write_mp4,
    write_png,
)

ENV = "MoveBench-MovingHard-v1"
SEED = 12  # runs/full_scripted: the bare policy fails, PPC auto lifts the object at step 25
SIZE = 64
MAX_STEPS = 30
WRAPPERS = ("open_loop", "ppc_auto")


@pytest.fixture(scope="module")
def spec() -> EvalSpec:
    return EvalSpec(wrappers=WRAPPERS, envs=(ENV,), trials=1, max_steps=MAX_STEPS)


@pytest.fixture(scope="module")
def renderer(spec):
    # One renderer for the module: while its env lives, later render envs skip the
    # renderer's ~10 s set-up.
    with VideoRenderer(spec, ENV, size_px=SIZE) as r:
        yield r


@pytest.fixture(scope="module")
def video(renderer, tmp_path_factory):
    return renderer.render(SEED, tmp_path_factory.mktemp("video"))


class _Recording:
    """The wrapper unchanged, plus a copy of every action it returns."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.actions: list[np.ndarray] = []

    def act(self, obs):
        a = self.inner.act(obs)
        self.actions.append(np.array(a, copy=True))
        return a

    def __getattr__(self, name):
        return getattr(self.inner, name)


# ------------------------------------------------------------------ the MP4


def test_mp4_decodes_to_every_frame_at_the_layout_size(video):
    frames = imageio.mimread(video.path, format="FFMPEG", memtest=False)
    longest = max(p.record.steps for p in video.panels)
    assert len(frames) == video.n_frames == longest + 1
    assert video.width_px == len(WRAPPERS) * SIZE
    assert video.height_px == SIZE + band_height(SIZE)
    assert {f.shape for f in frames} == {(video.height_px, video.width_px, 3)}
    assert imageio.get_reader(video.path, format="FFMPEG").get_meta_data()["fps"] == pytest.approx(20.0)
    # The decoded video shows the rendered frames (H.264 is lossy: compare the mean error).
    first = compose(video.panels, 0, MAX_STEPS)
    assert np.abs(frames[0].astype(float) - first).mean() < 6.0


def test_each_panel_has_one_frame_per_state_and_the_runner_record(video):
    assert [p.wrapper for p in video.panels] == list(WRAPPERS)
    for p in video.panels:
        assert p.record.key == EpisodeKey(ENV, "scripted", p.wrapper, SEED)
        assert p.record.error is None
        assert p.frames.shape == (p.record.steps + 1, SIZE, SIZE, 3) and p.frames.dtype == np.uint8
        assert p.frames.std() > 10  # a rendered scene, not a blank image
        assert not np.array_equal(p.frames[0], p.frames[-1])  # the robot moved
    bare, ppc = video.panels
    assert not bare.record.success and bare.record.steps == MAX_STEPS
    assert ppc.record.success and ppc.record.steps < MAX_STEPS


def test_a_finished_episode_holds_its_last_frame(video):
    bare, ppc = video.panels
    last = ppc.frames.shape[0] - 1
    late = compose(video.panels, MAX_STEPS, MAX_STEPS)
    # Right panel (after its 2 px seam) = PPC's final frame; left panel = the bare run's last frame.
    np.testing.assert_array_equal(late[:SIZE, SIZE + 2:], ppc.frames[last][:, 2:])
    np.testing.assert_array_equal(late[:SIZE, :SIZE], bare.frames[MAX_STEPS])
    assert caption(ppc.record, MAX_STEPS, MAX_STEPS)[0][1][0] == f"success at t = {ppc.record.steps}"
    assert caption(bare.record, MAX_STEPS, MAX_STEPS)[0][1][0] == "failed"
    assert caption(bare.record, MAX_STEPS - 1, MAX_STEPS)[0][1][0] == "running"


def test_ppc_caption_shows_the_executed_chunks_alpha(video):
    ppc = video.panels[1].record
    resets, trace = ppc.wrapper["resets"], ppc.wrapper["ppc_trace"]
    assert caption(ppc, 0, MAX_STEPS)[1][0][0].startswith("alpha -")
    t = resets[1]["ready_tick"] + 1  # the second chunk's first executed row produced this state
    assert caption(ppc, t, MAX_STEPS)[1][0][0].startswith(f"alpha {trace[1]['alpha']:.2f} ({trace[1]['mode']})")
    assert len(caption(video.panels[0].record, t, MAX_STEPS)) == 1  # no PPC line for open_loop


def test_records_file_beside_the_video(video):
    lines = video.records_path.read_text().splitlines()
    assert [record_outcome(EpisodeRecord.from_json(json.loads(s))) for s in lines] == [
        record_outcome(r) for r in video.records]


def test_key_frame_strip_layout(video):
    short = video.panels[1].frames.shape[0] - 1  # PPC finished first
    assert default_key_ticks(video, 4) == [0, round(short / 2), short, MAX_STEPS]
    assert default_key_ticks(video, 1) == [MAX_STEPS] and default_key_ticks(video, 2) == [0, MAX_STEPS]
    strip = key_frame_strip(video, n=4)
    assert strip.shape == (len(WRAPPERS) * (SIZE + band_height(SIZE)), 4 * SIZE, 3)
    # Row 0 = open_loop; column 2 = the tick PPC finished, column 3 = the last frame.
    np.testing.assert_array_equal(strip[:SIZE, 2 * SIZE + 2:3 * SIZE], video.panels[0].frames[short][:, 2:])
    np.testing.assert_array_equal(strip[:SIZE, 3 * SIZE + 2:], video.panels[0].frames[MAX_STEPS][:, 2:])
    with pytest.raises(ValueError, match="n: expected"):
        default_key_ticks(video, 0)
    with pytest.raises(ValueError, match="ticks"):
        key_frame_strip(video, [0, video.n_frames])


# ------------------------------------------------------------------ determinism


def test_rendering_does_not_change_the_episode(spec, renderer, video):
    """Runner path without rendering (the eval worker's env) == rendered path, action for action."""
    worker = EpisodeWorker(spec)
    render_env = renderer.env
    try:
        for w, shown in zip(WRAPPERS, video.panels):
            key = EpisodeKey(ENV, "scripted", w, SEED)
            plain = _Recording(worker.wrapper(w))
            rec_plain = run_episode(worker.env(ENV), plain, key, worker.checker, max_steps=MAX_STEPS,
                                    keep_trajectory=True)
            drawn = _Recording(build_wrapper(w, worker.policy, spec, worker.kin))
            panel = render_episode(render_env, drawn, key, worker.checker, max_steps=MAX_STEPS)
            assert rec_plain.error is None
            assert record_outcome(panel.record) == record_outcome(rec_plain)  # steps, trajectories, PPC trace...
            assert record_outcome(shown.record) == record_outcome(rec_plain)  # render_video's own record too
            np.testing.assert_array_equal(np.array(drawn.actions), np.array(plain.actions))
            assert len(plain.actions) == rec_plain.steps
    finally:
        worker.close()


def _key_paths(x, prefix=()):
    """Every key path of a JSON value (list items are one level, index-free)."""
    if isinstance(x, dict):
        return {q for k, v in x.items() for q in {prefix + (k,)} | _key_paths(v, prefix + (k,))}
    if isinstance(x, list):
        return {q for v in x for q in _key_paths(v, prefix)}
    return set()


def test_record_outcome_drops_exactly_the_timings(video):
    rec = video.panels[1].record  # ppc_auto: resets, PPC trace, trajectories
    raw, out = _key_paths(rec.to_json()), _key_paths(record_outcome(rec))
    timing = {p for p in raw if any(k in TIMING_KEYS for k in p)}
    # every documented timing field occurs in a real PPC record, and only they are dropped
    assert {k for p in timing for k in p if k in TIMING_KEYS} == TIMING_KEYS
    assert out == raw - timing
    kept = record_outcome(rec)
    assert kept["steps"] == rec.steps and kept["extra"]["trajectory"] == rec.extra["trajectory"]
    assert [t["alpha"] for t in kept["wrapper"]["ppc_trace"]] == [t["alpha"] for t in rec.wrapper["ppc_trace"]]


def _write_results(folder, spec, configs, records):
    for r in records:
        with ResultsFile(results_path(folder, spec, r.key.wrapper), configs[r.key.wrapper]) as f:
            f.append(r)


def test_compare_with_results_finds_equal_and_changed_records(spec, renderer, video, tmp_path):
    configs = {w: renderer.results_config(w) for w in WRAPPERS}
    _write_results(tmp_path, spec, configs, video.records)
    assert compare_with_results(video.records, tmp_path, spec, configs) == []
    changed = EpisodeRecord.from_json({**video.records[1].to_json(), "steps": video.records[1].steps + 1})
    diffs = compare_with_results([video.records[0], changed], tmp_path, spec, configs)
    assert len(diffs) == 1 and "steps differs" in diffs[0] and "ppc_auto" in diffs[0]
    other = EpisodeRecord.from_json({**video.records[0].to_json(),
                                     "key": {**video.records[0].key.to_dict(), "seed": 999}})
    assert compare_with_results([other], tmp_path, spec, configs) == [f"{other.key}: not in "
                                                                     f"{results_path(tmp_path, spec, 'open_loop')}"]
    assert read_results(results_path(tmp_path, spec, "ppc_auto"))[1][0].steps == video.records[1].steps
    with pytest.raises(ValueError, match=r"configs: .*missing \['ppc_auto'\]"):
        compare_with_results(video.records, tmp_path, spec, {"open_loop": configs["open_loop"]})


def test_compare_with_results_checks_the_configuration_first(spec, renderer, video, tmp_path):
    configs = {w: renderer.results_config(w) for w in WRAPPERS}
    assert configs["ppc_auto"]["wrapper"]["ppc"]["solver_time_limit_s"] is None  # the evaluation default
    # Another code version is not a difference of the configuration (the video runs today's code).
    other_code = {w: {**c, "code": {"package": "0.0", "git_commit": "0" * 40, "git_diff_sha256": None}}
                  for w, c in configs.items()}
    _write_results(tmp_path / "same", spec, other_code, video.records)
    assert compare_with_results(video.records, tmp_path / "same", spec, configs) == []
    # A run with the deployment time limit: named, with both values; its records are not compared.
    timed = json.loads(json.dumps(configs["ppc_auto"]))
    timed["wrapper"]["ppc"]["solver_time_limit_s"] = 0.001
    changed = EpisodeRecord.from_json({**video.records[1].to_json(), "steps": 1})
    _write_results(tmp_path / "timed", spec, {**configs, "ppc_auto": timed}, [video.records[0], changed])
    path = results_path(tmp_path / "timed", spec, "ppc_auto")
    assert compare_with_results(video.records, tmp_path / "timed", spec, configs) == [
        f"{path}: config differs: wrapper.ppc.solver_time_limit_s (results 0.001, video None)"]
    missing = compare_with_results(video.records, tmp_path / "empty", spec, configs)
    assert missing == [f"{results_path(tmp_path / 'empty', spec, w)}: no such results file (wrapper {w})"
                       for w in WRAPPERS]


def test_json_differences_names_leaves_and_absent_keys():
    a = {"wrapper": {"delay_steps": 2, "ppc": {"lam": 1.0}}, "env": {"max_steps": 200}}
    b = {"wrapper": {"delay_steps": 3, "ppc": {"lam": 1.0, "new": True}}, "env": {"max_steps": 200}}
    assert json_differences(a, b) == [("wrapper.delay_steps", 2, 3), ("wrapper.ppc.new", "<absent>", True)]
    assert json_differences(a, a) == []


# ------------------------------------------------------------------ atomic files


def test_a_failed_write_leaves_no_partial_file_and_the_old_one_intact(video, tmp_path):
    path = tmp_path / "v.mp4"
    path.write_bytes(b"earlier video")

    def frames():
        yield compose(video.panels, 0, MAX_STEPS)
        yield compose(video.panels, 1, MAX_STEPS)
        raise RuntimeError("composition failed")

    with pytest.raises(RuntimeError, match="composition failed"):
        write_mp4(frames(), path)
    assert path.read_bytes() == b"earlier video" and [p.name for p in tmp_path.iterdir()] == ["v.mp4"]
    with pytest.raises(TypeError):
        write_png(np.zeros((4, 4, 3, 2)), tmp_path / "s.png")  # not an image
    with pytest.raises(OSError, match="disk full"):
        with replacing(tmp_path / "r.records.jsonl") as tmp:
            tmp.write_text("half a line")
            raise OSError("disk full")
    assert [p.name for p in tmp_path.iterdir()] == ["v.mp4"]
    # a successful write replaces the earlier file
    write_mp4([compose(video.panels, t, MAX_STEPS) for t in range(3)], path)
    assert len(imageio.mimread(path, format="FFMPEG", memtest=False)) == 3
    assert [p.name for p in tmp_path.iterdir()] == ["v.mp4"]


# ------------------------------------------------------------------ layout property


@settings(max_examples=25, deadline=None)
@given(n=st.integers(1, 4), half=st.integers(16, 120), tick=st.integers(0, 12))
def test_layout_is_n_panels_wide_and_even(video, n, half, tick):
    size = 2 * half
    rec = video.records[1]
    frames = np.zeros((6, size, size, 3), np.uint8)
    img = compose([Panel("ppc_auto", rec, frames, 0.0, 0.0)] * n, tick, MAX_STEPS)
    assert img.shape == (size + band_height(size), n * size, 3)
    assert img.shape[0] % 2 == 0 and img.shape[1] % 2 == 0  # H.264 / yuv420p
    assert panel_image(frames[0], caption(rec, tick, MAX_STEPS)).shape == (size + band_height(size), size, 3)


# ------------------------------------------------------------------ bad input and the CLI


@pytest.mark.parametrize("size", [0, -64, 63, 16, 64.0, True])
def test_bad_size_is_refused_before_any_env(spec, tmp_path, size):
    with pytest.raises(ValueError, match="size_px"):
        render_video(spec, ENV, SEED, tmp_path, size_px=size)
    assert not list(tmp_path.iterdir())


def test_bad_env_wrapper_seed_are_refused(spec, tmp_path):
    with pytest.raises(ValueError, match="env_id"):
        render_video(spec, "MoveBench-Nope-v1", SEED, tmp_path, size_px=SIZE)
    with pytest.raises(ValueError, match="wrappers"):
        EvalSpec(wrappers=("open_loop", "ppc_magic"), envs=(ENV,))
    with pytest.raises(ValueError, match="seed"):
        render_video(spec, ENV, "3", tmp_path, size_px=SIZE)
    with pytest.raises(ValueError, match="fps"):
        render_video(spec, ENV, SEED, tmp_path, size_px=SIZE, fps=0)


@pytest.mark.parametrize("argv, message", [
    (["--env", "Nope"], "--env"),
    (["--env", "MovingHard,Teleport"], "--env: expected one"),
    (["--wrappers", "open_loop,magic"], "--wrappers"),
    (["--size", "0"], "movebench video: --size: size_px"),
    (["--fps", "0"], "movebench video: --fps: "),
    (["--strip", "-1"], "movebench video: --strip: expected an int >= 0"),
    (["--seed", "three"], "--seed"),
    (["--ppc", "foo=1"], "movebench video: --ppc: 'foo' is not a PPCConfig field"),
    (["--delay", "-1"], "movebench video: --delay: expected an int >= 0"),
    (["--velocity", "kalman"], "movebench video: --velocity: expected "),
    (["--check", "/nonexistent/results"], "--check: .* is not a folder"),
])
def test_cli_bad_input(tmp_path, argv, message):
    from movebench.cli import main

    base = {"--env": "MovingHard", "--seed": "3", "--out": str(tmp_path)}
    for k, v in zip(argv[::2], argv[1::2]):
        base[k] = v
    with pytest.raises(SystemExit, match=message):
        main(["video", *[x for kv in base.items() for x in kv]])
    assert not list(tmp_path.iterdir())


EPISODE_ARGV = ["--policy", "scripted", "--wrappers", "open_loop,ppc_qp", "--delay", "3", "--timing", "drop",
                "--velocity", "tracker:sigma_p_m=0.002", "--ppc", "solver_time_limit_s=0.001,lam=2",
                "--max-steps", "50", "--no-trajectory"]


def test_eval_and_video_share_every_episode_flag():
    """One definition (evaluate.add_episode_args): the same flags give the same EvalSpec."""
    import argparse

    from movebench.cli import build_parser
    from movebench.cli.episode_args import add_episode_args, spec_from_args

    episode = argparse.ArgumentParser()
    add_episode_args(episode)
    flags = {s for a in episode._actions for s in a.option_strings} - {"-h", "--help"}
    assert flags == {"--policy", "--wrappers", "--delay", "--timing", "--velocity", "--ppc", "--v-max-mps",
                     "--async", "--bid", "--rtc", "--rtc-ppc", "--feed-forward", "--max-steps", "--no-trajectory"}
    parser = build_parser()
    ev = parser.parse_args(["eval", *EPISODE_ARGV, "--envs", "MovingHard", "--trials", "1", "--out", "x"])
    vid = parser.parse_args(["video", *EPISODE_ARGV, "--env", "MovingHard", "--seed", "4", "--out", "y"])
    want = EvalSpec(policy="scripted", wrappers=("open_loop", "ppc_qp"), envs=(ENV,), trials=1, delay_steps=3,
                    timing="drop", velocity="tracker:sigma_p_m=0.002", ppc="solver_time_limit_s=0.001,lam=2",
                    max_steps=50, keep_trajectory=False)
    assert spec_from_args(ev, [ENV], 1) == spec_from_args(vid, [ENV], 1) == want
    # The defaults are eval's, unchanged (users' scripts depend on them), for both commands.
    ev0 = parser.parse_args(["eval", "--out", "x"])
    vid0 = parser.parse_args(["video", "--env", "MovingHard", "--seed", "4", "--out", "y"])
    for ns in (ev0, vid0):
        assert (ns.policy, ns.wrappers, ns.delay, ns.timing, ns.velocity, ns.ppc, ns.max_steps, ns.no_trajectory) == (
            "scripted", "open_loop,ppc_auto", 2, "shift", "oracle", "", 200, False)
    assert (ev0.envs, ev0.trials, ev0.seed_offset, ev0.workers, ev0.executor, ev0.ray_address, ev0.quiet) == (
        "all", 100, 0, 1, "process", None, False)
    assert spec_from_args(ev0, [ENV], 100) == EvalSpec(envs=(ENV,))


def test_cli_video_reproduces_an_eval_run_and_checks_its_configuration(renderer, tmp_path, capsys):
    """eval, then video with the same flags: --check matches; another --delay is a config difference."""
    from movebench.cli import main

    flags = ["--wrappers", "open_loop", "--max-steps", "6", "--no-trajectory"]
    results = tmp_path / "eval"
    assert main(["eval", *flags, "--envs", "MovingHard", "--trials", "1", "--seed-offset", str(SEED),
                 "--out", str(results), "--quiet"]) == 0
    capsys.readouterr()
    out = tmp_path / "video"
    rc = main(["video", *flags, "--env", "MovingHard", "--seed", str(SEED), "--size", "32", "--out", str(out),
               "--strip", "2", "--check", str(results)])
    printed = capsys.readouterr().out
    assert rc == 0, printed
    assert f"matches the configuration and records in {results}" in printed
    name = f"MovingHard_seed{SEED}_open_loop"
    assert len(imageio.mimread(out / f"{name}.mp4", format="FFMPEG", memtest=False)) == 7
    strip = imageio.imread(out / f"{name}_strip.png")
    assert strip.shape == (32 + band_height(32), 2 * 32, 3)
    (line,) = (out / f"{name}.records.jsonl").read_text().splitlines()
    assert "trajectory" not in json.loads(line)["extra"]  # --no-trajectory reached the video's spec
    assert sorted(p.name for p in out.iterdir()) == [f"{name}.mp4", f"{name}.records.jsonl", f"{name}_strip.png"]
    assert "open_loop/seed=12: fail, steps 6" in printed and "frames/s" in printed

    rc = main(["video", *flags, "--delay", "3", "--env", "MovingHard", "--seed", str(SEED), "--size", "32",
               "--out", str(out), "--check", str(results)])
    printed = capsys.readouterr().out
    assert rc == 1
    assert "config differs: wrapper.delay_steps (results 2, video 3)" in printed


def test_a_render_failure_raises_instead_of_becoming_an_episode_failure(spec, renderer):
    class _Broken:
        def __init__(self, env) -> None:
            self.env, self.calls = env, 0

        def render(self):
            self.calls += 1
            if self.calls == 3:
                raise RuntimeError("no render device")
            return self.env.render()

        def __getattr__(self, name):
            return getattr(self.env, name)

    key = EpisodeKey(ENV, "scripted", "open_loop", SEED)
    with pytest.raises(RuntimeError, match="rendering failed at tick 2") as info:
        render_episode(_Broken(renderer.env), renderer.worker.wrapper("open_loop"), key, renderer.worker.checker,
                       max_steps=MAX_STEPS)
    assert "no render device" in str(info.value.__cause__)


def test_close_closes_the_render_env_through_the_worker(spec):
    r = VideoRenderer(spec, ENV, size_px=32)
    env = r.env
    assert r.worker.envs == {ENV: env}  # the render env is the worker's env of ENV
    r.close()
    assert r.worker.envs == {}
    with pytest.raises(RuntimeError, match="closed"):
        r.env  # noqa: B018  (never a plain env without a render camera)


@pytest.mark.parametrize("command, argv", [
    ("eval", ["--envs", "Static", "--trials", "1"]),
    ("video", ["--env", "Static", "--seed", "0"]),
])
def test_a_bad_episode_flag_names_the_command_and_the_field(tmp_path, command, argv):
    from movebench.cli import main

    with pytest.raises(SystemExit, match=f"movebench {command}: .*'foo' is not a PPCConfig field"):
        main([command, *argv, "--ppc", "foo=1", "--out", str(tmp_path / "out")])
    assert not list(tmp_path.iterdir())
