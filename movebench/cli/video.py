"""``movebench video``: render chosen episodes, one panel per wrapper, as MP4.

    movebench video --policy scripted --wrappers open_loop,ppc_auto --env MovingHard --seed 3 --out videos/

The episode flags are those of ``movebench eval`` (:mod:`movebench.cli.episode_args`);
rendering is :class:`movebench.reporting.video.VideoRenderer`.
"""
from __future__ import annotations

from pathlib import Path

from movebench.cli.common import parse_env_ids
from movebench.cli.episode_args import KNOWN_WRAPPERS, add_episode_args, spec_error_exit, spec_from_args
from movebench.evaluation.spec import SpecError
from movebench.reporting.video import (
    DEFAULT_SIZE_PX,
    VideoRenderer,
    _check_fps,
    _check_size,
    compare_with_results,
    key_frame_strip,
)
from movebench.reporting.video_frames import FPS, write_png


def add_parser(sub) -> None:
    """Declare ``movebench video``: the episode flags of ``movebench eval``
    (:func:`movebench.cli.episode_args.add_episode_args`) plus the video's own."""
    p = sub.add_parser("video", help="render chosen episodes, one panel per wrapper, as MP4")
    add_episode_args(p, wrappers_help=f"panels, left to right: 'all' or comma-separated from {KNOWN_WRAPPERS} "
                                        "(rtc, rtc_ppc: a flow policy)")
    p.add_argument("--env", required=True, help="one environment, e.g. MovingHard or MoveBench-MovingHard-v1")
    p.add_argument("--seed", required=True, help="episode seed, or comma-separated seeds (one video each)")
    p.add_argument("--out", required=True, help="output folder (or a .mp4 path for a single seed)")
    p.add_argument("--size", type=int, default=DEFAULT_SIZE_PX, help="panel side in pixels (even)")
    p.add_argument("--fps", type=int, default=FPS, help=f"video frame rate (default {FPS}: real time)")
    p.add_argument("--strip", type=int, default=0, metavar="N",
                   help="also write N key frames per panel as <video>_strip.png (0: none)")
    p.add_argument("--check", default=None, metavar="RESULTS_DIR",
                   help="compare the re-run's configuration and records with this 'movebench eval' folder's")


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
    envs = parse_env_ids(args.env, flag="--env")
    if len(envs) != 1:
        raise SystemExit(f"--env: expected one environment, got {args.env!r}")
    seeds = _parse_seeds(args.seed)
    if args.out.endswith(".mp4") and len(seeds) > 1:
        raise SystemExit(f"--out: a .mp4 path takes one seed, got {len(seeds)}; give a folder")
    if args.check is not None and not Path(args.check).is_dir():
        raise SystemExit(f"--check: {args.check!r} is not a folder (expected a 'movebench eval' results folder)")
    try:
        size_px = _check_size(args.size)
    except ValueError as exc:
        raise SystemExit(f"movebench video: --size: {exc}") from None
    try:
        _check_fps(args.fps)
    except ValueError as exc:
        raise SystemExit(f"movebench video: --fps: {exc}") from None
    if args.strip < 0:
        raise SystemExit(f"movebench video: --strip: expected an int >= 0 (key frames), got {args.strip}")
    spec = spec_from_args(args, envs, trials=1)
    status = 0
    try:
        renderer = VideoRenderer(spec, envs[0], size_px=size_px)
    except SpecError as exc:  # a checkpoint folder that holds no policy, rtc on a policy without a flow head
        raise spec_error_exit("video", exc) from exc
    with renderer:
        for seed in seeds:
            res = renderer.render(seed, args.out, fps=args.fps)
            print(res.summary())
            if args.strip:
                strip = write_png(key_frame_strip(res, n=args.strip), res.path.with_name(res.path.stem + "_strip.png"))
                print(f"  key frames: {strip}")
            if args.check:
                configs = {w: renderer.results_config(w) for w in spec.wrappers}
                diffs = compare_with_results(res.records, args.check, spec, configs)
                print(f"  matches the configuration and records in {args.check}" if not diffs
                      else f"  DIFFERS from {args.check}:")
                for d in diffs:
                    print("    " + d)
                status = status or int(bool(diffs))
    return status
