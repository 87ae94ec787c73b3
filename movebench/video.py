"""Videos of chosen episodes: the same env and seed under several wrappers, side by side.

    movebench video --policy scripted --wrappers open_loop,ppc_auto --env MovingHard --seed 3 --out videos/

Every episode is a pure function of its key (the runner resets with
``reconfigure=True``, :func:`movebench.runner.run_episode`), so re-running a key with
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
(tests/movebench/test_video.py; docs/videos.md), and :func:`compare_with_results`
checks a re-run against the records of a ``movebench eval`` folder.

* :class:`VideoRenderer` -- one render env and eval worker for many seeds of one env
  (the renderer's ~10 s set-up is paid once); :func:`render_video` -- one video.
* :func:`key_frame_strip` -- still key frames (rows: wrappers, columns: ticks) for
  a README.
* Memory: frames are kept until the episode pair is encoded, ``3 S^2 (steps + 1)``
  bytes per panel (88 MB for 200 steps at 384 px).
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from movebench.results import EpisodeKey, EpisodeRecord, canonical_json
from movebench.runner import DT_S, ChunkChecker, EpisodeWorker, EvalSpec, policy_name, run_episode

DEFAULT_SIZE_PX = 384
FPS = round(1.0 / DT_S)
"""Video frame rate: one frame per env step, i.e. real time at the 20 Hz control rate."""

#: Record fields that are wall-clock measurements (differ between any two runs).
TIMING_KEYS = frozenset({"env_step_s", "overhead_s", "jacobian_s", "policy_s", "solve_time_s", "wall_s"})

_WHITE, _GREY, _GREEN, _RED = (235, 235, 235), (160, 160, 160), (90, 220, 110), (240, 90, 80)
_BAND_RGB = (24, 24, 28)


# --------------------------------------------------------------------------- results


@dataclass
class Panel:
    """One wrapper's rendered episode.

    Attributes
    ----------
    wrapper : str
    record : EpisodeRecord
        The runner's record of the episode (same as ``movebench eval`` writes).
    frames : np.ndarray
        ``(record.steps + 1, size_px, size_px, 3)`` uint8: after the reset, then after
        every env step.
    render_s : float
        Wall time of the ``env.render()`` calls (s).
    episode_s : float
        Wall time of the whole episode including rendering (s).
    """

    wrapper: str
    record: EpisodeRecord
    frames: np.ndarray
    render_s: float
    episode_s: float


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
                     f"{self.episode_fps:.1f} frames/s, encoding {self.encode_s:.1f} s, renderer set-up {self.warmup_s:.1f} s")
        return "\n".join(lines)


def outcome(record: EpisodeRecord) -> dict[str, Any]:
    """``record`` as JSON data without its wall-clock timings (:data:`TIMING_KEYS`).

    Two runs of the same episode key must give equal outcomes (success, steps, policy
    calls, violations, trajectories, the wrapper's chunk resets and PPC trace).
    """
    def strip(x: Any) -> Any:
        if isinstance(x, dict):
            return {k: strip(v) for k, v in x.items() if k not in TIMING_KEYS}
        if isinstance(x, list):
            return [strip(v) for v in x]
        return x

    return strip(record.to_json())


# --------------------------------------------------------------------------- rendering


def _check_size(size_px: Any) -> int:
    if isinstance(size_px, bool) or not isinstance(size_px, (int, np.integer)) or size_px < 32 or size_px % 2:
        raise ValueError(f"size_px: expected an even int >= 32 (pixels per panel side; H.264 needs even "
                         f"frame sizes), got {size_px!r}")
    return int(size_px)


def make_render_env(env_id: str, *, size_px: int = DEFAULT_SIZE_PX, max_steps: int = 200):
    """The runner's env (``state_dict`` observations, CPU backend) with an RGB render camera.

    Same construction as the evaluation workers (:class:`movebench.runner.EpisodeWorker`) plus
    ``render_mode="rgb_array"`` and the human render camera resized to ``size_px``;
    neither changes the simulation (the camera exists in every MoveBench env).
    """
    import gymnasium as gym

    import movebench  # noqa: F401  (registers the envs)

    size_px = _check_size(size_px)
    if env_id not in gym.registry:
        raise ValueError(f"env_id: {env_id!r} is not registered; MoveBench ids: {list(movebench.ENV_IDS)}")
    return gym.make(env_id, obs_mode="state_dict", render_backend="cpu", max_episode_steps=max_steps,
                    render_mode="rgb_array", human_render_camera_configs={"width": size_px, "height": size_px})


def render_episode(env: Any, wrapper: Any, key: EpisodeKey, checker: ChunkChecker, *,
                   max_steps: int, keep_trajectory: bool = True) -> Panel:
    """Run ``key`` with :func:`movebench.runner.run_episode`, rendering every state.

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


# --------------------------------------------------------------------------- captions


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # pragma: no cover - Pillow < 10.1 or no FreeType: fixed bitmap font
        return ImageFont.load_default()


Segment = tuple[str, tuple[int, int, int]]
"""A run of caption text and its colour (RGB)."""


def caption(record: EpisodeRecord, tick: int, max_steps: int) -> list[list[Segment]]:
    """Caption of a panel at video frame ``tick`` (the state after ``tick`` steps): lines of segments.

    Line 1: wrapper, tick and the outcome so far (``success`` once the episode ended
    with it, ``failed`` once it ended without, else ``running``). Line 2, PPC only:
    alpha, the mode and the path channel's share ``|A*|`` (mm/step) of the chunk being
    executed -- the latest chunk reset at a tick ``< tick``.
    """
    t = min(tick, record.steps)
    if tick >= record.steps and record.success:
        status = (f"success at t = {record.steps}", _GREEN)
    elif tick >= record.steps:
        status = ("error" if record.error else "failed", _RED)
    else:
        status = ("running", _GREY)
    lines = [[(f"{record.key.wrapper}   t = {t}/{max_steps} ({t * DT_S:.1f} s)   ", _WHITE), status]]
    trace = record.wrapper.get("ppc_trace")
    if trace is not None:
        resets = record.wrapper.get("resets", [])
        done = [i for i, r in enumerate(resets) if r.get("ready_tick", 0) < t]
        if not done:
            lines.append([("alpha -   (no chunk yet)", _GREY)])
        else:
            tr = trace[done[-1]]
            text = f"alpha {tr['alpha']:.2f} ({tr.get('mode', '?')})"
            if tr.get("residual_norm") is not None and tr.get("mode") != "identity":
                text += f"   path {1000 * tr['residual_norm']:.1f} mm/step"
            if tr.get("gate_reason"):
                text += f"   {tr['gate_reason']} gate"
            lines.append([(text, _WHITE)])
    return lines


def _font_size(size_px: int) -> int:
    return max(9, size_px // 24)


def band_height(size_px: int) -> int:
    """Caption band height (px, even) under a ``size_px`` panel: room for two text lines."""
    fs = _font_size(size_px)
    return 2 * ((int(2.7 * fs) + 8) // 2)


def panel_image(frame: np.ndarray, lines: Sequence[Sequence[Segment]]) -> np.ndarray:
    """``frame (S, S, 3)`` above a caption band with ``lines``: ``(S + band_height(S), S, 3)`` uint8."""
    from PIL import Image, ImageDraw

    s = frame.shape[1]
    band = Image.new("RGB", (s, band_height(s)), _BAND_RGB)
    draw = ImageDraw.Draw(band)
    fs = _font_size(s)
    font = _font(fs)
    for i, line in enumerate(lines):
        x, y = float(max(3, s // 64)), 4 + i * int(1.3 * fs)
        for text, rgb in line:
            draw.text((x, y), text, fill=rgb, font=font)
            x += draw.textlength(text, font=font)
    return np.concatenate([frame, np.asarray(band)], axis=0)


def compose(panels: Sequence[Panel], tick: int, max_steps: int) -> np.ndarray:
    """Video frame ``tick``: the panels side by side, each holding its last frame once ended."""
    imgs = []
    for i, p in enumerate(panels):
        img = panel_image(p.frames[min(tick, p.frames.shape[0] - 1)], caption(p.record, tick, max_steps))
        if i:  # a 2 px dark seam between panels (inside the panel: the width stays n * S)
            img[:, :2] = _BAND_RGB
        imgs.append(img)
    return np.concatenate(imgs, axis=1)


# --------------------------------------------------------------------------- writing


def write_mp4(frames: Any, path: str | Path, *, fps: int = FPS, quality: float = 6.0) -> Path:
    """Write RGB frames ``(H, W, 3)`` uint8 (any iterable) as H.264 (yuv420p) MP4.

    ``quality`` 1..10 is imageio-ffmpeg's scale (6 -> x264 CRF 20). H and W must be
    even (yuv420p); frames are never rescaled.
    """
    import imageio.v2 as imageio

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with imageio.get_writer(p, format="FFMPEG", mode="I", fps=fps, codec="libx264", quality=quality,
                            pixelformat="yuv420p", macro_block_size=2,
                            ffmpeg_params=["-movflags", "+faststart"]) as w:
        for f in frames:
            w.append_data(f)
    return p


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
    one env for many seeds pays it once. Use as a context manager or call
    :meth:`close`.

    Parameters
    ----------
    spec : EvalSpec
        Policy, wrappers (one panel each, in order), latency, velocity source and
        ``max_steps``, exactly as for ``movebench eval`` (``spec.envs`` is not used).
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
        self.env = make_render_env(env_id, size_px=self.size_px, max_steps=spec.max_steps)
        try:
            self.worker = EpisodeWorker(spec)  # the eval workers' policy, Pinocchio checker and wrappers
            t0 = time.perf_counter()  # set-up outside the episodes, so frames/s measure frames
            self.env.reset(seed=0, options={"reconfigure": True})
            self.env.render()
            self.setup_s = time.perf_counter() - t0
        except BaseException:
            self.env.close()
            raise
        self._setup_unreported = True

    def __enter__(self) -> "VideoRenderer":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        self.env.close()

    def episode(self, wrapper: str, seed: int) -> Panel:
        """Seed ``seed`` under ``wrapper`` (a name of ``spec.wrappers``), rendered."""
        _check_seed(seed)
        if wrapper not in self.spec.wrappers:
            raise ValueError(f"wrapper: expected one of spec.wrappers {self.spec.wrappers}, got {wrapper!r}")
        key = EpisodeKey(self.env_id, policy_name(self.spec.policy), wrapper, int(seed))
        return render_episode(self.env, self.worker.wrapper(wrapper), key, self.worker.checker,
                              max_steps=self.spec.max_steps, keep_trajectory=self.spec.keep_trajectory)

    def render(self, seed: int, out: str | Path, *, fps: int = FPS, write_records: bool = True) -> VideoResult:
        """Render ``seed`` under every wrapper into one MP4 (see :func:`render_video`)."""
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
            rec_path = path.with_suffix(".records.jsonl")
            rec_path.write_text("".join(canonical_json(p.record.to_json()) + "\n" for p in panels))
        setup_s, self._setup_unreported = (self.setup_s if self._setup_unreported else 0.0), False
        s = self.size_px
        return VideoResult(path, self.env_id, int(seed), panels, n_frames, len(panels) * s, s + band_height(s),
                           self.spec.max_steps, encode_s, setup_s, rec_path)


def render_video(spec: EvalSpec, env_id: str, seed: int, out: str | Path, *,
                 size_px: int = DEFAULT_SIZE_PX, fps: int = FPS, write_records: bool = True) -> VideoResult:
    """Render episode ``(env_id, seed)`` under every wrapper of ``spec`` into one MP4.

    Parameters
    ----------
    spec : EvalSpec
        Policy, wrappers (one panel each, in order), latency, velocity source and
        ``max_steps``, exactly as for ``movebench eval`` (``spec.envs`` is not used).
    env_id : str
        A MoveBench env id.
    seed : int
        The episode seed.
    out : path
        A folder (the file is named by :func:`video_name`) or a path ending in ``.mp4``.
    size_px : int
        Panel side (px, even, >= 32).
    fps : int
        Video frame rate (default: the 20 Hz control rate, i.e. real time).
    write_records : bool
        Also write the panels' episode records (``<video>.records.jsonl``, one JSON
        object per line, the results-file record format) beside the video.

    Returns
    -------
    VideoResult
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
    max_steps = result.max_steps
    rows = []
    for p in result.panels:
        cells = [panel_image(p.frames[min(t, p.frames.shape[0] - 1)], caption(p.record, t, max_steps)) for t in ticks]
        for c in cells[1:]:
            c[:, :2] = _BAND_RGB
        rows.append(np.concatenate(cells, axis=1))
    return np.concatenate(rows, axis=0)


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


def write_png(img: np.ndarray, path: str | Path) -> Path:
    from PIL import Image

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(img).save(p, optimize=True)
    return p


# --------------------------------------------------------------------------- checking


def compare_with_results(records: Sequence[EpisodeRecord], results_dir: str | Path, spec: EvalSpec) -> list[str]:
    """Differences between re-run ``records`` and the same keys in a ``movebench eval`` folder.

    Compares :func:`outcome` (everything but timings) field by field. Returns one line
    per differing top-level field, or ``"<key>: not in <file>"``; empty when every
    record matches. The results file's code version may differ from the running
    code: a difference then says the code changed the episode.
    """
    from movebench.runner import results_path

    diffs: list[str] = []
    for rec in records:
        path = results_path(Path(results_dir), spec, rec.key.wrapper)
        old = _find_record(path, rec.key)
        if old is None:
            diffs.append(f"{rec.key}: not in {path}")
            continue
        a, b = outcome(old), outcome(rec)
        for k in sorted(set(a) | set(b)):
            if a.get(k) != b.get(k):
                diffs.append(f"{rec.key}: {k} differs (results file: {_short(a.get(k))}, re-run: {_short(b.get(k))})")
    return diffs


def _short(x: Any) -> str:
    s = json.dumps(x, sort_keys=True)
    return s if len(s) <= 80 else s[:77] + "..."


def _find_record(path: Path, key: EpisodeKey) -> EpisodeRecord | None:
    """The last record of ``key`` in results file ``path`` (lines parsed only when they name the seed)."""
    if not path.exists():
        return None
    needle = f'"seed":{key.seed}'
    found = None
    with path.open() as f:
        next(f, None)  # header
        for line in f:
            if needle not in line or f'"env":"{key.env}"' not in line:
                continue
            try:
                d = json.loads(line)
            except json.JSONDecodeError:  # a killed writer's last line
                continue
            if EpisodeKey.from_dict(d["key"]) == key:
                found = EpisodeRecord.from_json(d)
    return found


# --------------------------------------------------------------------------- command line


def add_parser(sub) -> None:
    """Declare ``movebench video`` (policy, latency and velocity flags as ``movebench eval``)."""
    from movebench.evaluate import ALL_WRAPPERS

    p = sub.add_parser("video", help="render chosen episodes, one panel per wrapper, as MP4")
    p.add_argument("--policy", default="scripted", help="'scripted', 'bc:PATH' or 'lerobot:PATH'")
    p.add_argument("--wrappers", default="open_loop,ppc_auto",
                   help=f"panels, left to right: 'all' or comma-separated from {ALL_WRAPPERS}")
    p.add_argument("--env", required=True, help="one environment, e.g. MovingHard or MoveBench-MovingHard-v1")
    p.add_argument("--seed", required=True, help="episode seed, or comma-separated seeds (one video each)")
    p.add_argument("--out", required=True, help="output folder (or a .mp4 path for a single seed)")
    p.add_argument("--size", type=int, default=DEFAULT_SIZE_PX, help="panel side in pixels (even)")
    p.add_argument("--fps", type=int, default=FPS, help=f"video frame rate (default {FPS}: real time)")
    p.add_argument("--delay", type=int, default=2, help="inference latency in env steps (0 = free)")
    p.add_argument("--timing", default="shift", choices=("shift", "drop"),
                   help="a late chunk starts at row 0 (shift) or skips its rows for past ticks (drop)")
    p.add_argument("--velocity", default="oracle", help="PPC velocity source, as for eval")
    p.add_argument("--max-steps", type=int, default=200, help="env steps per episode")
    p.add_argument("--strip", type=int, default=0, metavar="N",
                   help="also write N key frames per panel as <video>_strip.png (0: none)")
    p.add_argument("--check", default=None, metavar="RESULTS_DIR",
                   help="compare the re-run records with this 'movebench eval' folder's records")


def _parse_seeds(spec: str) -> list[int]:
    try:
        seeds = [int(s) for s in spec.split(",") if s.strip()]
    except ValueError:
        raise SystemExit(f"--seed: expected an int or comma-separated ints, got {spec!r}") from None
    if not seeds:
        raise SystemExit(f"--seed: expected an int or comma-separated ints, got {spec!r}")
    return seeds


def run(args) -> int:
    """``movebench video``: one MP4 per seed; print each panel's record summary."""
    from movebench.cli import parse_env_ids
    from movebench.evaluate import _wrappers

    envs = parse_env_ids(args.env)
    if len(envs) != 1:
        raise SystemExit(f"--env: expected one environment, got {args.env!r}")
    seeds = _parse_seeds(args.seed)
    if args.out.endswith(".mp4") and len(seeds) > 1:
        raise SystemExit(f"--out: a .mp4 path takes one seed, got {len(seeds)}; give a folder")
    try:
        size_px = _check_size(args.size)
        _check_fps(args.fps)
        if args.strip < 0:
            raise ValueError(f"strip: expected an int >= 0 (key frames), got {args.strip}")
        spec = EvalSpec(policy=args.policy, wrappers=_wrappers(args.wrappers), envs=tuple(envs), trials=1,
                        delay_steps=args.delay, timing=args.timing, velocity=args.velocity, max_steps=args.max_steps)
    except ValueError as exc:
        raise SystemExit(f"movebench video: {exc}") from None
    status = 0
    with VideoRenderer(spec, envs[0], size_px=size_px) as renderer:
        for seed in seeds:
            res = renderer.render(seed, args.out, fps=args.fps)
            print(res.summary())
            if args.strip:
                strip = write_png(key_frame_strip(res, n=args.strip), res.path.with_name(res.path.stem + "_strip.png"))
                print(f"  key frames: {strip}")
            if args.check:
                diffs = compare_with_results(res.records, args.check, spec)
                print(f"  matches the records in {args.check}" if not diffs else f"  DIFFERS from {args.check}:")
                for d in diffs:
                    print("    " + d)
                status = status or int(bool(diffs))
    return status
