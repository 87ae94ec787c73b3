"""``movebench.video``: rendered re-runs of chosen episodes, side by side, as MP4.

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

from movebench.results import EpisodeKey, EpisodeRecord, ResultsFile, read_results
from movebench.runner import EvalSpec, EpisodeWorker, build_wrapper, results_path, run_episode
from movebench.video import (
    TIMING_KEYS,
    Panel,
    VideoRenderer,
    band_height,
    caption,
    compare_with_results,
    compose,
    default_key_ticks,
    key_frame_strip,
    outcome,
    panel_image,
    render_episode,
    render_video,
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
    assert [outcome(EpisodeRecord.from_json(json.loads(s))) for s in lines] == [outcome(r) for r in video.records]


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
            assert outcome(panel.record) == outcome(rec_plain)  # success, steps, trajectories, PPC trace
            assert outcome(shown.record) == outcome(rec_plain)  # render_video's own record too
            np.testing.assert_array_equal(np.array(drawn.actions), np.array(plain.actions))
            assert len(plain.actions) == rec_plain.steps
    finally:
        for e in worker.envs.values():
            e.close()


def test_outcome_drops_exactly_the_timings(video):
    rec = video.panels[1].record
    out = outcome(rec)
    assert "env_step_s" not in out and "overhead_s" not in out["wrapper"]
    assert all(not (set(r) & TIMING_KEYS) for r in out["wrapper"]["resets"] + out["wrapper"]["ppc_trace"])
    assert out["steps"] == rec.steps and out["wrapper"]["ppc_trace"][0]["alpha"] == rec.wrapper["ppc_trace"][0]["alpha"]


def test_compare_with_results_finds_equal_and_changed_records(spec, video, tmp_path):
    for p in video.panels:
        f = ResultsFile(results_path(tmp_path, spec, p.wrapper), {"test": p.wrapper})
        try:
            f.append(p.record)
        finally:
            f.close()
    assert compare_with_results(video.records, tmp_path, spec) == []
    changed = EpisodeRecord.from_json({**video.records[1].to_json(), "steps": video.records[1].steps + 1})
    diffs = compare_with_results([video.records[0], changed], tmp_path, spec)
    assert len(diffs) == 1 and "steps differs" in diffs[0] and "ppc_auto" in diffs[0]
    other = EpisodeRecord.from_json({**video.records[0].to_json(), "key": {**video.records[0].key.to_dict(), "seed": 999}})
    assert compare_with_results([other], tmp_path, spec) == [f"{other.key}: not in "
                                                            f"{results_path(tmp_path, spec, 'open_loop')}"]
    assert read_results(results_path(tmp_path, spec, "ppc_auto"))[1][0].steps == video.records[1].steps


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
    (["--size", "0"], "size_px"),
    (["--seed", "three"], "--seed"),
])
def test_cli_bad_input(tmp_path, argv, message):
    from movebench.cli import main

    base = {"--env": "MovingHard", "--seed": "3", "--out": str(tmp_path)}
    for k, v in zip(argv[::2], argv[1::2]):
        base[k] = v
    with pytest.raises(SystemExit, match=message):
        main(["video", *[x for kv in base.items() for x in kv]])


def test_cli_writes_video_records_and_strip(renderer, tmp_path, capsys):
    from movebench.cli import main

    rc = main(["video", "--env", "MovingHard", "--seed", str(SEED), "--wrappers", "open_loop", "--size", "32",
               "--max-steps", "6", "--out", str(tmp_path), "--strip", "2"])
    assert rc == 0
    name = f"MovingHard_seed{SEED}_open_loop"
    assert len(imageio.mimread(tmp_path / f"{name}.mp4", format="FFMPEG", memtest=False)) == 7
    strip = imageio.imread(tmp_path / f"{name}_strip.png")
    assert strip.shape == (32 + band_height(32), 2 * 32, 3)
    assert len((tmp_path / f"{name}.records.jsonl").read_text().splitlines()) == 1
    out = capsys.readouterr().out
    assert "open_loop/seed=12: fail, steps 6" in out and "frames/s" in out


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
