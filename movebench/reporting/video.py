"""Videos of chosen episodes: the same env and seed under several wrappers, side by side.

    movebench video --policy scripted --wrappers open_loop,ppc_auto --env MovingHard --seed 3 --out videos/

Every episode is a pure function of its key (the runner resets with
``reconfigure=True``, :func:`movebench.evaluation.episode.run_episode`), so re-running a key with
rendering reproduces the evaluated episode. :func:`render_video` runs one episode per
wrapper through the runner's own episode loop, rendering the human render camera
(``render_camera`` of :class:`movebench.envs.MoveBenchPickEnv`, resized to
``size_px``) after the reset and after every env step through ``run_episode``'s
``on_step`` hook, and writes one H.264 MP4 (imageio + imageio-ffmpeg) with one
panel per wrapper at the control rate (20 fps = 1 / ``DT_S``: real time).

Panel ``i`` at video frame ``t`` shows the state after ``t`` env steps; an episode
that ended earlier (success terminates it) holds its last frame. Each panel's caption
(PIL) gives the wrapper, the tick, the outcome so far and, for PPC, the pace factor
alpha and mode of the chunk being executed (the latest chunk reset at a tick
``< t``, from the PPC trace in the episode record). Captions are drawn from the
record after the episode, so rendering reads nothing from the wrapper mid-episode.

Rendering does not change the episode: the record of a rendered episode equals the
runner's record of the same key without rendering, action for action
(tests/movebench/reporting/test_video.py; docs/videos.md), and :func:`compare_with_results`
checks a re-run against the configuration and records of a ``movebench eval`` folder.
The episode-defining flags are :func:`movebench.cli.episode_args.add_episode_args`, the same
as ``movebench eval``'s.

* :class:`VideoRenderer` -- one render env and eval worker for many seeds of one env
  (the renderer's ~10 s set-up is paid once); :func:`render_video` -- one video.
* :func:`key_frame_strip` -- still key frames (rows: wrappers, columns: ticks) for
  a README.
* Captions, panel layout and the (atomic) file writers: :mod:`movebench.reporting.video_frames`.
* Memory: frames are kept until the episode pair is encoded, ``3 S^2 (steps + 1)``
  bytes per panel (88 MB for 200 steps at 384 px).
"""
from __future__ import annotations

import json
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from movebench.envs import register_envs
from movebench.evaluation.checker import ChunkChecker
from movebench.evaluation.episode import run_episode
from movebench.evaluation.results import (
    EpisodeKey,
    EpisodeRecord,
    ResultsError,
    canonical_json,
    read_results,
    record_outcome,
)
from movebench.evaluation.runner import results_config, results_path
from movebench.evaluation.spec import MAX_STEPS, EvalSpec, policy_name
from movebench.evaluation.worker import EpisodeWorker, make_env
from movebench.reporting.video_frames import (
    FPS,
    Panel,
    band_height,
    compose,
    panel_at,
    side_by_side,
    write_mp4,
    write_text,
)

DEFAULT_SIZE_PX = 384


# --------------------------------------------------------------------------- results


@dataclass
class VideoResult:
    """What :func:`render_video` wrote and measured.

    Attributes
    ----------
    path : Path
        The MP4.
    env_id : str
    seed : int
    panels : list of Panel
    n_frames : int
        Video frames (the longest episode's steps + 1).
    width_px, height_px : int
        Video frame size: ``len(panels) * size_px`` wide, ``size_px`` + caption band high.
    max_steps : int
        The episodes' step limit (captions show ``t / max_steps``).
    encode_s : float
        Wall time of composing captions and H.264 encoding (s).
    warmup_s : float
        The renderer's set-up paid for this video (s; :class:`VideoRenderer`, 0 when
        an earlier video of the same renderer paid it).
    records_path : Path or None
        The panels' records (``<video>.records.jsonl``) when written.
    """

    path: Path
    env_id: str
    seed: int
    panels: list[Panel]
    n_frames: int
    width_px: int
    height_px: int
    max_steps: int
    encode_s: float
    warmup_s: float
    records_path: Path | None = None

    @property
    def records(self) -> list[EpisodeRecord]:
        return [p.record for p in self.panels]

    @property
    def render_fps(self) -> float:
        """Rendered frames per second of ``env.render()`` time alone."""
        n = sum(p.frames.shape[0] for p in self.panels)
        return n / max(sum(p.render_s for p in self.panels), 1e-12)

    @property
    def episode_fps(self) -> float:
        """Env steps (= frames) per second of whole episodes: simulation, policy, wrapper, rendering."""
        n = sum(p.frames.shape[0] for p in self.panels)
        return n / max(sum(p.episode_s for p in self.panels), 1e-12)

    def summary(self) -> str:
        """One line per panel: outcome, steps, policy calls, violations; then the speeds."""
        lines = [f"{self.path}  ({self.width_px} x {self.height_px} px, {self.n_frames} frames at {FPS} fps)"]
        for p in self.panels:
            r = p.record
            viol = sum(r.violations.values())
            dist = f"{r.min_tcp_obj_dist_m * 1000:.1f} mm" if r.min_tcp_obj_dist_m is not None else "-"
            err = f"  error: {r.error}" if r.error else ""
            lines.append(f"  {r.key}: {'success' if r.success else 'fail'}, steps {r.steps}, "
                         f"policy calls {r.policy_calls}, min TCP-object {dist}, violating chunks {viol}{err}")
        lines.append(f"  rendering {self.render_fps:.1f} frames/s (env.render only), whole episodes "
                     f"{self.episode_fps:.1f} frames/s, encoding {self.encode_s:.1f} s, "
                     f"renderer set-up {self.warmup_s:.1f} s")
        return "\n".join(lines)


# --------------------------------------------------------------------------- rendering


def _check_size(size_px: Any) -> int:
    if isinstance(size_px, bool) or not isinstance(size_px, (int, np.integer)) or size_px < 32 or size_px % 2:
        raise ValueError(f"size_px: expected an even int >= 32 (pixels per panel side; H.264 needs even "
                         f"frame sizes), got {size_px!r}")
    return int(size_px)


def make_render_env(env_id: str, *, size_px: int = DEFAULT_SIZE_PX, max_steps: int = MAX_STEPS):
    """The evaluation env (:func:`movebench.evaluation.worker.make_env`) with an RGB render camera.

    :func:`~movebench.evaluation.worker.make_env` plus ``render_mode="rgb_array"`` and the human
    render camera resized to ``size_px``; neither changes the simulation (the camera
    exists in every MoveBench env; tests/movebench/reporting/test_video.py).
    """
    ids = register_envs()  # imports the simulator (SAPIEN, ManiSkill)
    size_px = _check_size(size_px)
    if env_id not in gym.registry:
        raise ValueError(f"env_id: {env_id!r} is not registered; MoveBench ids: {list(ids)}")
    return make_env(env_id, max_steps=max_steps, render_mode="rgb_array",
                    human_render_camera_configs={"width": size_px, "height": size_px})


def render_episode(env: Any, wrapper: Any, key: EpisodeKey, checker: ChunkChecker, *,
                   max_steps: int, keep_trajectory: bool = True) -> Panel:
    """Run ``key`` with :func:`movebench.evaluation.episode.run_episode`, rendering every state.

    ``env`` must come from :func:`make_render_env`. Returns the record and the frames
    ``(steps + 1, S, S, 3)`` uint8.
    """
    frames: list[np.ndarray] = []
    render_s = 0.0
    render_error: tuple[int, Exception] | None = None

    def grab(e: Any, tick: int) -> None:
        nonlocal render_s, render_error
        t0 = time.perf_counter()
        try:
            img = e.render()
            frames.append(np.asarray(img[0].cpu().numpy() if hasattr(img, "cpu") else img[0], dtype=np.uint8))
        except Exception as exc:
            render_error = (tick, exc)
            raise  # ends the episode; raised again below, not left in the record as a policy failure
        finally:
            render_s += time.perf_counter() - t0

    t0 = time.perf_counter()
    rec = run_episode(env, wrapper, key, checker, max_steps=max_steps, keep_trajectory=keep_trajectory, on_step=grab)
    episode_s = time.perf_counter() - t0
    if render_error is not None:
        raise RuntimeError(f"episode {key}: rendering failed at tick {render_error[0]}") from render_error[1]
    if not frames:  # the reset itself raised: nothing rendered, the record says why
        raise RuntimeError(f"episode {key} produced no frame: {rec.error}")
    return Panel(key.wrapper, rec, np.stack(frames), render_s, episode_s)


# --------------------------------------------------------------------------- videos


def video_name(env_id: str, seed: int, wrappers: Sequence[str]) -> str:
    """``MovingHard_seed3_open_loop-vs-ppc_auto`` (no extension)."""
    short = env_id.removeprefix("MoveBench-").removesuffix("-v1")
    return f"{short}_seed{seed}_{'-vs-'.join(wrappers)}"


def _check_seed(seed: Any) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"seed: expected an int, got {seed!r}")
    return int(seed)


def _check_fps(fps: Any) -> int:
    if isinstance(fps, bool) or not isinstance(fps, (int, np.integer)) or fps < 1:
        raise ValueError(f"fps: expected an int >= 1 (frames per second), got {fps!r}")
    return int(fps)


class VideoRenderer:
    """Renders seeds of one env under every wrapper of ``spec``; one render env for all.

    The renderer's set-up (~10-15 s on this machine's CPU backend, measured) is paid
    by the first frame rendered while no render env is alive in the process; keeping
    one env for many seeds pays it once. The render env is the worker's env of
    ``env_id``, so :meth:`close` (:meth:`EpisodeWorker.close`) closes it. Use as a
    context manager or call :meth:`close`.

    Parameters
    ----------
    spec : EvalSpec
        Policy, wrappers (one panel each, in order), latency, velocity source, PPC
        overrides, ``max_steps`` and ``keep_trajectory``, exactly as for ``movebench
        eval`` (``spec.envs``, ``trials`` and ``seed_offset`` are not used).
    env_id : str
        A MoveBench env id.
    size_px : int
        Panel side (px, even, >= 32).
    """

    def __init__(self, spec: EvalSpec, env_id: str, *, size_px: int = DEFAULT_SIZE_PX) -> None:
        self.size_px = _check_size(size_px)
        if not spec.wrappers:
            raise ValueError("spec.wrappers: expected at least one wrapper (one panel each)")
        self.spec, self.env_id = spec, env_id
        env = make_render_env(env_id, size_px=self.size_px, max_steps=spec.max_steps)  # a bad id fails first
        try:
            self.worker = EpisodeWorker(spec)  # the eval workers' policy, Pinocchio checker and wrappers
        except BaseException:
            env.close()
            raise
        try:
            for w in spec.wrappers:  # a wrapper the policy cannot take (rtc without a flow head) fails now
                self.worker.wrapper(w)
        except BaseException:
            self.worker.close()
            env.close()
            raise
        self.worker.envs[env_id] = env  # the worker's env of env_id: worker.close() closes it
        try:
            t0 = time.perf_counter()  # set-up outside the episodes, so frames/s measure frames
            env.reset(seed=0, options={"reconfigure": True})
            env.render()
            self.setup_s = time.perf_counter() - t0
        except BaseException:
            self.close()
            raise
        self._setup_unreported = True

    @property
    def env(self) -> Any:
        """The render env (:func:`make_render_env`)."""
        env = self.worker.envs.get(self.env_id)
        if env is None:  # worker.env() would make a plain env without a render camera
            raise RuntimeError(f"VideoRenderer of {self.env_id} is closed")
        return env

    def __enter__(self) -> VideoRenderer:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        """Close the render env (and any other env of the worker)."""
        self.worker.close()

    def results_config(self, wrapper: str) -> dict[str, Any]:
        """The configuration a ``movebench eval`` results file of ``wrapper`` records for
        this renderer's spec (:func:`movebench.evaluation.runner.results_config`)."""
        self._check_wrapper(wrapper)
        return results_config(self.spec, self.worker.wrapper(wrapper), self.worker.policy)

    def _check_wrapper(self, wrapper: str) -> None:
        if wrapper not in self.spec.wrappers:
            raise ValueError(f"wrapper: expected one of spec.wrappers {self.spec.wrappers}, got {wrapper!r}")

    def episode(self, wrapper: str, seed: int) -> Panel:
        """Seed ``seed`` under ``wrapper`` (a name of ``spec.wrappers``), rendered."""
        _check_seed(seed)
        self._check_wrapper(wrapper)
        key = EpisodeKey(self.env_id, policy_name(self.spec.policy), wrapper, int(seed))
        return render_episode(self.env, self.worker.wrapper(wrapper), key, self.worker.checker,
                              max_steps=self.spec.max_steps, keep_trajectory=self.spec.keep_trajectory)

    def render(self, seed: int, out: str | Path, *, fps: int = FPS, write_records: bool = True) -> VideoResult:
        """Render episode ``(env_id, seed)`` under every wrapper of the spec into one MP4.

        Parameters
        ----------
        seed : int
            The episode seed.
        out : path
            A folder (the file is named by :func:`video_name`) or a path ending in ``.mp4``.
        fps : int
            Video frame rate (default: the 20 Hz control rate, i.e. real time).
        write_records : bool
            Also write the panels' episode records (``<video>.records.jsonl``, one JSON
            object per line, the results-file record format) beside the video.

        Each file is written atomically: a failure leaves no partial file, and an
        earlier file of the same name unchanged.

        Returns
        -------
        VideoResult
        """
        _check_seed(seed)
        _check_fps(fps)
        out = Path(out)
        path = out if out.suffix == ".mp4" else out / f"{video_name(self.env_id, seed, self.spec.wrappers)}.mp4"
        panels = [self.episode(w, seed) for w in self.spec.wrappers]
        n_frames = max(p.frames.shape[0] for p in panels)
        t0 = time.perf_counter()
        write_mp4((compose(panels, t, self.spec.max_steps) for t in range(n_frames)), path, fps=int(fps))
        encode_s = time.perf_counter() - t0
        rec_path = None
        if write_records:
            rec_path = write_text("".join(canonical_json(p.record.to_json()) + "\n" for p in panels),
                                  path.with_suffix(".records.jsonl"))
        setup_s, self._setup_unreported = (self.setup_s if self._setup_unreported else 0.0), False
        s = self.size_px
        return VideoResult(path, self.env_id, int(seed), panels, n_frames, len(panels) * s, s + band_height(s),
                           self.spec.max_steps, encode_s, setup_s, rec_path)


def render_video(spec: EvalSpec, env_id: str, seed: int, out: str | Path, *,
                 size_px: int = DEFAULT_SIZE_PX, fps: int = FPS, write_records: bool = True) -> VideoResult:
    """Render episode ``(env_id, seed)`` under every wrapper of ``spec`` into one MP4.

    One :class:`VideoRenderer` ``(spec, env_id, size_px=size_px)`` for one
    :meth:`VideoRenderer.render` ``(seed, out, fps=fps, write_records=write_records)``;
    the parameters are documented there. Bad arguments are refused before any env
    is made.
    """
    _check_size(size_px)
    _check_seed(seed)
    _check_fps(fps)
    with VideoRenderer(spec, env_id, size_px=size_px) as r:
        return r.render(seed, out, fps=fps, write_records=write_records)


# --------------------------------------------------------------------------- stills


def key_frame_strip(result: VideoResult, ticks: Sequence[int] | None = None, *, n: int = 4) -> np.ndarray:
    """Key frames as one image: one row per panel, one column per tick (captions included).

    ``ticks`` default: the video's last frame (every episode's outcome) preceded by
    ``n - 1`` evenly spaced ticks from 0 to the end of the shortest episode (the
    moment the first method finishes); ``n`` evenly spaced ticks over the video when
    all episodes are equally long. Returns ``(len(panels) * (S + band), len(ticks) * S, 3)``
    uint8.
    """
    if ticks is None:
        ticks = default_key_ticks(result, n)
    bad = [t for t in ticks if not 0 <= t < result.n_frames]
    if bad:
        raise ValueError(f"ticks: {bad} outside the video's frames 0..{result.n_frames - 1}")
    return np.concatenate([side_by_side([panel_at(p, t, result.max_steps) for t in ticks]) for p in result.panels],
                          axis=0)


def default_key_ticks(result: VideoResult, n: int = 4) -> list[int]:
    """The default ticks of :func:`key_frame_strip` (see there)."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n: expected an int >= 1 (key frames), got {n!r}")
    last = result.n_frames - 1
    short = min(p.frames.shape[0] for p in result.panels) - 1
    if n == 1:
        return [last]
    if short == last or n == 2:
        return sorted({int(round(x)) for x in np.linspace(0, last, n)})
    return sorted({int(round(x)) for x in np.linspace(0, short, n - 1)} | {last})


# --------------------------------------------------------------------------- checking


def compare_with_results(records: Sequence[EpisodeRecord], results_dir: str | Path, spec: EvalSpec,
                         configs: Mapping[str, dict[str, Any]]) -> list[str]:
    """Differences between re-run ``records`` and a ``movebench eval`` folder: configuration first.

    Per wrapper of ``records``, the results file :func:`movebench.evaluation.runner.results_path`
    of ``results_dir`` is read once (:func:`movebench.evaluation.results.read_results`):

    1. its header's ``config`` is compared with ``configs[wrapper]`` (the re-run's,
       :meth:`VideoRenderer.results_config`), leaf by leaf, except ``code`` (the
       code version: the video runs the code of today). Each difference is one line
       ``"<file>: config differs: wrapper.ppc.solver_time_limit_s (results 0.001,
       video None)"``; the records of a file whose configuration differs are not
       compared (they are episodes of another experiment).
    2. each record is compared with the file's record of its key by
       :func:`movebench.evaluation.results.record_outcome` (everything but wall-clock timings):
       one line per differing top-level field, or ``"<key>: not in <file>"``.

    Returns the lines; empty when configuration and records all match. With equal
    configurations, a record difference says the code changed the episode (the
    results header's ``code`` names the commit that wrote it).
    """
    by_wrapper: dict[str, list[EpisodeRecord]] = {}
    for rec in records:
        by_wrapper.setdefault(rec.key.wrapper, []).append(rec)
    missing = sorted(set(by_wrapper) - set(configs))
    if missing:
        raise ValueError(f"configs: expected the re-run's results configuration of every wrapper, missing {missing}")
    diffs: list[str] = []
    for wrapper, recs in by_wrapper.items():
        path = results_path(Path(results_dir), spec, wrapper)
        if not path.is_file():
            diffs.append(f"{path}: no such results file (wrapper {wrapper})")
            continue
        try:
            header, stored = read_results(path)
        except ResultsError as exc:
            diffs.append(f"{path}: unreadable results file ({exc})")
            continue
        old_cfg = {k: v for k, v in header.get("config", {}).items() if k != "code"}
        new_cfg = {k: v for k, v in configs[wrapper].items() if k != "code"}
        config_diffs = json_differences(old_cfg, new_cfg)
        if config_diffs:
            diffs.extend(f"{path}: config differs: {where} (results {_value(a)}, video {_value(b)})"
                         for where, a, b in config_diffs)
            continue
        by_key = {r.key: r for r in stored}
        for rec in recs:
            old = by_key.get(rec.key)
            if old is None:
                diffs.append(f"{rec.key}: not in {path}")
                continue
            a, b = record_outcome(old), record_outcome(rec)
            diffs.extend(f"{rec.key}: {k} differs (results file: {_value(a.get(k))}, re-run: {_value(b.get(k))})"
                         for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k))
    return diffs


_ABSENT = object()


def json_differences(a: Any, b: Any, prefix: str = "") -> list[tuple[str, Any, Any]]:
    """Leaves where two JSON values differ: ``(dotted path, value in a, value in b)``.

    A key present on one side only is a difference whose other value is ``"<absent>"``.
    """
    if isinstance(a, dict) and isinstance(b, dict):
        out: list[tuple[str, Any, Any]] = []
        for k in sorted(set(a) | set(b), key=str):
            out.extend(json_differences(a.get(k, _ABSENT), b.get(k, _ABSENT), f"{prefix}.{k}" if prefix else str(k)))
        return out
    if a is _ABSENT or b is _ABSENT:
        return [(prefix, "<absent>" if a is _ABSENT else a, "<absent>" if b is _ABSENT else b)]
    return [] if a == b else [(prefix or "<root>", a, b)]


def _value(x: Any) -> str:
    """A value for a difference line: Python's spelling for scalars, short JSON otherwise."""
    s = repr(x) if x is None or isinstance(x, (bool, int, float, str)) else json.dumps(x, sort_keys=True)
    return s if len(s) <= 80 else s[:77] + "..."
