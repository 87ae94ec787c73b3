"""The pictures of ``movebench video``: captions, panels, side-by-side frames, MP4 and PNG files.

Everything here is a pure function of rendered frames and episode records
(:class:`Panel`); running and rendering the episodes is :mod:`movebench.reporting.video`.

* :func:`caption` -- a panel's caption text at a video frame, from the record alone.
* :func:`panel_image` / :func:`compose` -- one panel above its caption band; the
  panels side by side (``n * S`` wide, ``S + band_height(S)`` high, both even: H.264).
* :func:`write_mp4` / :func:`write_png` -- the files, written atomically
  (:func:`replacing`): a failure never leaves a partial file under the final name.
"""
from __future__ import annotations

import os
import uuid
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from movebench.envs.constants import DT_S
from movebench.evaluation.results import EpisodeRecord

FPS = round(1.0 / DT_S)
"""Video frame rate: one frame per env step, i.e. real time at the 20 Hz control rate."""

_WHITE, _GREY, _GREEN, _RED = (235, 235, 235), (160, 160, 160), (90, 220, 110), (240, 90, 80)
_BAND_RGB = (24, 24, 28)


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


# --------------------------------------------------------------------------- frames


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


def side_by_side(images: Sequence[np.ndarray]) -> np.ndarray:
    """``images`` (equal heights) concatenated left to right, a 2 px dark seam inside
    each but the first (the width stays the sum of the widths)."""
    out = []
    for i, img in enumerate(images):
        if i:
            img = img.copy()
            img[:, :2] = _BAND_RGB
        out.append(img)
    return np.concatenate(out, axis=1)


def panel_at(panel: Panel, tick: int, max_steps: int) -> np.ndarray:
    """``panel`` at video frame ``tick`` with its caption; an ended episode holds its last frame."""
    return panel_image(panel.frames[min(tick, panel.frames.shape[0] - 1)], caption(panel.record, tick, max_steps))


def compose(panels: Sequence[Panel], tick: int, max_steps: int) -> np.ndarray:
    """Video frame ``tick``: the panels side by side, each holding its last frame once ended."""
    return side_by_side([panel_at(p, tick, max_steps) for p in panels])


# --------------------------------------------------------------------------- files


@contextmanager
def replacing(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` that replaces ``path`` when the block succeeds.

    The temporary name (``.<name>.<random>.part<suffix>``, in the same folder, so the
    final ``os.replace`` is one atomic rename on one file system) keeps ``path``'s
    suffix, which ffmpeg and Pillow read the format from. When the block raises, the
    temporary file is removed and ``path`` -- absent or an earlier file -- is untouched.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(f".{p.name}.{uuid.uuid4().hex[:8]}.part{p.suffix}")
    try:
        yield tmp
        os.replace(tmp, p)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_mp4(frames: Any, path: str | Path, *, fps: int = FPS, quality: float = 6.0) -> Path:
    """Write RGB frames ``(H, W, 3)`` uint8 (any iterable) as H.264 (yuv420p) MP4.

    ``quality`` 1..10 is imageio-ffmpeg's scale (6 -> x264 CRF 20). H and W must be
    even (yuv420p); frames are never rescaled. Written atomically (:func:`replacing`):
    an exception while composing or encoding frames leaves no file at ``path``.
    """
    import imageio.v2 as imageio

    p = Path(path)
    with replacing(p) as tmp:
        w = imageio.get_writer(tmp, format="FFMPEG", mode="I", fps=fps, codec="libx264", quality=quality,
                               pixelformat="yuv420p", macro_block_size=2, ffmpeg_params=["-movflags", "+faststart"])
        try:
            for f in frames:
                w.append_data(f)
        finally:
            # Not ``with``: imageio's __exit__ skips close() on an exception, leaving an
            # ffmpeg process that writes the temporary file after it was cleaned up.
            # close() waits for ffmpeg, so the cleanup below it sees the whole file.
            w.close()
    return p


def write_png(img: np.ndarray, path: str | Path) -> Path:
    """Write an RGB image ``(H, W, 3)`` uint8 as an optimised PNG, atomically (:func:`replacing`).

    Returns ``path``; its folder is created when missing.
    """
    from PIL import Image

    p = Path(path)
    with replacing(p) as tmp:
        Image.fromarray(img).save(tmp, optimize=True)
    return p


def write_text(text: str, path: str | Path) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically (:func:`replacing`)."""
    p = Path(path)
    with replacing(p) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return p
