"""Oracle demonstrations in ManiSkill's trajectory format, resumable (SPEC §6, issue 3).

Layout of ``out_dir`` for one environment::

    MoveBench-MovingHard-v1/
        shard-00000.h5 / .json     RecordEpisode output (ManiSkill's own format)
        shard-00000.done.json      written last: the shard is complete
        ...
    MoveBench-MovingHard-v1.h5 / .json   all complete shards merged (trajectory ids 0..N-1)

Seeds: demonstrations use ``DEMO_SEED_OFFSET + i`` (10_000, 10_001, ...), disjoint from
the evaluation seeds 0..99 of SPEC §7. Seeds are attempted in order; an episode the
oracle fails is discarded, so a demonstration set of N episodes covers somewhat more
than N seeds (the ``.done.json`` markers list every attempted seed).

Resuming: a shard is written by one ``RecordEpisode`` and sealed by its marker. A run
that is killed leaves its current shard without a marker; the next run deletes that
shard (the half-written episode with it) and redoes its seeds, which gives the same
episodes because every episode is a pure function of its seed. Sealed shards are
never rewritten, so resuming never duplicates an episode.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
from tqdm import tqdm

from movebench.envs import register_envs
from movebench.envs.constants import ENV_IDS

DEMO_SEED_OFFSET = 10_000
"""First demonstration seed; evaluation uses seeds 0..99 (SPEC §7)."""
DEFAULT_SHARD_SIZE = 50
"""Successful episodes per shard: the most a killed run can lose."""
SOURCE_DESC = "MoveBench full-state oracle (movebench.experts.oracle.Oracle): intercept, descend, close, lift"


@dataclass(frozen=True)
class DemoSummary:
    """What one ``generate_demos`` call left on disk for one environment."""

    env_id: str
    episodes: int
    attempted: int
    failed: int
    merged_path: Path | None
    created: int
    """Episodes written by this call (0 when the set was already complete)."""


def _marker(shard_h5: Path) -> Path:
    return shard_h5.with_suffix(".done.json")


def _shards(env_dir: Path) -> list[Path]:
    return sorted(env_dir.glob("shard-*.h5"))


def _scan(env_dir: Path) -> tuple[list[dict], int]:
    """Read sealed shards' markers; delete unsealed shards. Returns (markers, next index)."""
    markers = []
    for h5 in _shards(env_dir):
        marker = _marker(h5)
        if marker.exists():
            markers.append(json.loads(marker.read_text()))
        else:  # killed mid-shard: drop it and its half-written episode
            h5.unlink()
            h5.with_suffix(".json").unlink(missing_ok=True)
    next_index = 1 + max((m["shard"] for m in markers), default=-1)
    return markers, next_index


def generate_demos(
    env_id: str,
    count: int,
    out_dir: str | os.PathLike,
    *,
    seed_offset: int = DEMO_SEED_OFFSET,
    shard_size: int = DEFAULT_SHARD_SIZE,
    obs_mode: str = "state_dict",
    camera_size_px: int = 128,
    max_attempts: int | None = None,
    oracle_config=None,
    progress: bool = True,
    progress_position: int = 0,
) -> DemoSummary:
    """Write ``count`` successful oracle episodes of ``env_id`` under ``out_dir``.

    Parameters
    ----------
    env_id:
        A registered MoveBench id, e.g. ``"MoveBench-MovingHard-v1"``.
    count:
        Number of successful episodes wanted in total (existing ones count).
    out_dir:
        Output folder; ``out_dir/<env_id>/`` holds the shards, ``out_dir/<env_id>.h5``
        the merged set.
    seed_offset:
        First seed tried; must keep the demo seeds off the evaluation seeds 0..99.
    shard_size:
        Successful episodes per sealed shard.
    obs_mode:
        Observation mode recorded (``"state_dict"``, ``"state"``, ``"rgb"``, ...).
    max_attempts:
        Stop after this many seeds in this call even if fewer episodes succeeded
        (default ``4 * count`` + 20: a guard against an oracle that keeps failing).
    oracle_config:
        ``movebench.experts.oracle.OracleConfig`` for the oracle (default gains).
    """
    # function-level: the simulator (SAPIEN, ManiSkill; the oracle imports the xArm6 agent)
    from mani_skill.trajectory.merge_trajectory import merge_trajectories
    from mani_skill.utils.wrappers.record import RecordEpisode

    from movebench.experts.oracle import Oracle

    register_envs()

    if env_id not in ENV_IDS:
        raise ValueError(f"env_id must be one of {list(ENV_IDS)}, got {env_id!r}")
    if count < 0 or shard_size < 1:
        raise ValueError(f"need count >= 0 and shard_size >= 1, got {count}, {shard_size}")
    if seed_offset < 100:
        raise ValueError(f"seed_offset must be >= 100 so demo seeds avoid evaluation seeds 0..99, got {seed_offset}")
    out_dir = Path(out_dir)
    env_dir = out_dir / env_id
    env_dir.mkdir(parents=True, exist_ok=True)
    markers, shard_index = _scan(env_dir)
    done = sum(m["episodes"] for m in markers)
    next_seed = max((m["next_seed"] for m in markers), default=seed_offset)
    attempted_before = sum(len(m["attempted_seeds"]) for m in markers)
    budget = max_attempts if max_attempts is not None else 4 * count + 20
    created, attempts = 0, 0

    bar = tqdm(total=count, initial=min(done, count), desc=env_id, unit="ep",
               position=progress_position, disable=not progress, leave=True, dynamic_ncols=True)
    while done < count and attempts < budget:
        name = f"shard-{shard_index:05d}"
        env = gym.make(env_id, obs_mode=obs_mode, render_backend="cpu", camera_size_px=camera_size_px)
        env = RecordEpisode(env, str(env_dir), trajectory_name=name, save_video=False,
                            save_on_reset=False, source_type="oracle", source_desc=SOURCE_DESC)
        oracle = Oracle(env, oracle_config)
        kept, tried = [], []
        while len(kept) < min(shard_size, count - done) and attempts < budget:
            seed = next_seed
            next_seed += 1
            attempts += 1
            tried.append(seed)
            _, info = env.reset(seed=seed)
            oracle.reset()
            steps = 0
            while True:
                _, _, terminated, truncated, info = env.step(oracle.act())
                steps += 1
                if bool(terminated[0]) or bool(truncated[0]):
                    break
            success = bool(info["success"][0])
            env.flush_trajectory(save=success)
            if success:
                u = env.unwrapped
                kept.append(dict(seed=seed, object_name=u.object_spec.name,
                                 instruction=u.instruction, steps=steps))
                bar.update(1)
        env.close()
        h5 = env_dir / f"{name}.h5"
        marker = dict(shard=shard_index, env_id=env_id, episodes=len(kept), attempted_seeds=tried,
                      next_seed=next_seed, kept=kept, obs_mode=obs_mode)
        _marker(h5).write_text(json.dumps(marker, indent=1))  # seals the shard
        markers.append(marker)
        done += len(kept)
        created += len(kept)
        shard_index += 1
    bar.close()

    merged = None
    if done:
        merged = out_dir / f"{env_id}.h5"
        sealed = [env_dir / f"shard-{m['shard']:05d}.h5" for m in sorted(markers, key=lambda m: m["shard"])
                  if m["episodes"] > 0]
        merge_trajectories(str(merged), sealed)
        _annotate(merged, [k for m in sorted(markers, key=lambda m: m["shard"]) for k in m["kept"]])
    attempted = attempted_before + attempts
    return DemoSummary(env_id=env_id, episodes=done, attempted=attempted, failed=attempted - done,
                       merged_path=merged, created=created)


def _annotate(merged_h5: Path, kept: list[dict]) -> None:
    """Add each episode's instruction and object name to the merged json."""
    path = merged_h5.with_suffix(".json")
    data = json.loads(path.read_text())
    episodes = data["episodes"]
    if len(episodes) != len(kept):
        raise RuntimeError(f"{path}: {len(episodes)} episodes but markers list {len(kept)}")
    for ep, k in zip(episodes, kept):
        seed = ep["reset_kwargs"].get("seed", ep.get("episode_seed"))
        if int(seed) != k["seed"]:
            raise RuntimeError(f"{path}: episode {ep['episode_id']} has seed {seed}, marker says {k['seed']}")
        ep["instruction"] = k["instruction"]
        ep["object_name"] = k["object_name"]
    data["seed_offset_note"] = f"demonstration seeds start at {DEMO_SEED_OFFSET}; evaluation uses 0..99"
    path.write_text(json.dumps(data, indent=2))


def _worker(job: tuple) -> DemoSummary:
    position, env_id, kwargs = job
    return generate_demos(env_id, progress_position=position, **kwargs)


def generate_many(env_ids: list[str], count: int, out_dir, *, workers: int = 1, **kwargs) -> list[DemoSummary]:
    """``generate_demos`` for several environments, one process per environment.

    The CPU backend simulates one env per process (SPEC §9), so parallelism is across
    environments; ``workers=1`` runs them one after another in this process.
    """
    jobs = [(i, e, dict(count=count, out_dir=out_dir, **kwargs)) for i, e in enumerate(env_ids)]
    if workers <= 1 or len(env_ids) == 1:
        return [_worker(j) for j in jobs]
    with mp.get_context("spawn").Pool(min(workers, len(env_ids))) as pool:
        return pool.map(_worker, jobs)
