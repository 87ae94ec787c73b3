"""Render the docs pictures of docs/movebench.md (one frame per env + motion tracks).

    python scripts/render_movebench_frames.py            # writes docs/img/*.png

Frame: the human render camera (512 x 512) after ``--step`` oracle steps of seed ``i`` for the i-th env,
with the episode's overhead and wrist camera views (128 px) inset at the bottom.
Tracks: the object's planar path over a whole episode (robot idle) for seeds 0..3.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np
from PIL import Image

import movebench.envs.pick_moving  # noqa: F401  (registers the ids)
from movebench.envs import ENV_SUFFIXES, SPAWN_CENTER_M, SPAWN_HALF_SIZE_M, TABLE_REGION
from movebench.experts.oracle import Oracle

OUT = Path(__file__).resolve().parents[1] / "docs" / "img"


def frame(suffix: str, step: int, seed: int) -> np.ndarray:
    env = gym.make(f"MoveBench-{suffix}-v1", obs_mode="rgb", render_mode="rgb_array",
                   render_backend="cpu", camera_size_px=128)
    obs, _ = env.reset(seed=seed)
    oracle = Oracle(env)
    for _ in range(step):
        obs, *_ = env.step(oracle.act())
    img = env.render()[0].cpu().numpy().copy()
    cams = obs["sensor_data"]
    inset = np.concatenate([cams["overhead_camera"]["rgb"][0].numpy(), cams["wrist_camera"]["rgb"][0].numpy()], 1)
    img[-inset.shape[0]:, : inset.shape[1]] = inset
    name = env.unwrapped.object_spec.name
    env.close()
    return img, name


def tracks(seeds=(0, 1, 2, 3)) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 5, figsize=(16, 6.6), sharex=True, sharey=True)
    for ax, suffix in zip(axes.ravel(), ENV_SUFFIXES):
        env = gym.make(f"MoveBench-{suffix}-v1", obs_mode="state_dict", render_backend="cpu")
        for seed in seeds:
            env.reset(seed=seed)
            tr = env.unwrapped.track
            p = tr.tick_position_m()
            style = dict(ls="none", marker=".", ms=3) if suffix == "Teleport" else dict(lw=1)
            ax.plot(p[:, 0], p[:, 1], **style)
            ax.plot(p[0, 0], p[0, 1], "ko", ms=3)
        env.close()
        r = TABLE_REGION
        ax.add_patch(plt.Rectangle((r.x_min_m, r.y_min_m), r.x_max_m - r.x_min_m, r.y_max_m - r.y_min_m,
                                   fill=False, lw=1.5))
        c, h = SPAWN_CENTER_M, SPAWN_HALF_SIZE_M
        ax.add_patch(plt.Rectangle((c[0] - h, c[1] - h), 2 * h, 2 * h, fill=False, ls="--", color="gray"))
        ax.set_title(suffix)
        ax.set_aspect("equal")
    for ax in axes[-1]:
        ax.set_xlabel("x (m)")
    for ax in axes[:, 0]:
        ax.set_ylabel("y (m)")
    fig.suptitle("Object paths over 200 steps (seeds 0-3, dot = start; box = table region, dashed = spawn square)")
    fig.tight_layout()
    fig.savefig(OUT / "motion_tracks.png", dpi=90)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--step", type=int, default=12)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    OUT.mkdir(parents=True, exist_ok=True)
    for i, suffix in enumerate(ENV_SUFFIXES):  # seed + i: a different object per picture
        img, name = frame(suffix, args.step, args.seed + i)
        Image.fromarray(img).save(OUT / f"{suffix}.png")
        print(f"{suffix}: {name}")
    tracks()


if __name__ == "__main__":
    main()
