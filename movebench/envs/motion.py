"""Motion regimes of MoveBench (SPEC §6, paper App. B.2) as small pure rules.

Every regime is split in two parts:

1. a frozen *spec* holding the regime's ranges from SPEC §6 (``MovingSpec`` ...), whose
   ``sample(rng, ...)`` draws the per-episode parameters once at reset from a NumPy
   ``Generator``;
2. the drawn *motion* (``ConstantVelocity`` ...), a frozen dataclass whose
   ``displacement_m(t_s)`` / ``velocity_mps(t_s)`` are pure functions of time: the
   object's planar motion on an unbounded table.

``rollout`` then turns a motion into a ``Track`` -- the object's planar position at
every physics substep of the episode -- by folding the unbounded path into the
bounded table ``Region``: the object is specularly reflected at the region's edges
(the velocity component normal to the edge flips sign; for the accelerated regime
the acceleration is mirrored with it, so a reflected trajectory is the mirror image
of the unbounded one and never sticks to a wall). Reflections are counted.

Because a free (not grasped) object is driven kinematically and cannot be pushed
(SPEC §9), its whole free trajectory is a pure function of (spec, seed, start):
the environment only indexes the precomputed track, and its save/restore state is
just the seed, the start and the tick.

Units: positions in m (world frame, table plane), velocities in m/s, accelerations
in m/s^2, time in s; ``tick`` is one control step (``dt_s`` = 0.05 s at 20 Hz).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

CM = 0.01
"""One centimetre in metres (SPEC §6 writes speeds in cm/s)."""


# --------------------------------------------------------------------------- #
# Table region and reflection
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class Region:
    """Axis-aligned planar region (m) that the object's centre stays inside."""

    x_min_m: float
    x_max_m: float
    y_min_m: float
    y_max_m: float

    def __post_init__(self):
        if not (self.x_max_m > self.x_min_m and self.y_max_m > self.y_min_m):
            raise ValueError(f"Region bounds must satisfy min < max, got {self}")

    @property
    def low(self) -> np.ndarray:
        return np.array([self.x_min_m, self.y_min_m])

    @property
    def high(self) -> np.ndarray:
        return np.array([self.x_max_m, self.y_max_m])

    def contains(self, xy: np.ndarray, tol_m: float = 1e-9) -> np.ndarray:
        """Whether points ``xy`` (..., 2) lie inside the region (bool array (...))."""
        xy = np.asarray(xy, dtype=float)
        return np.all((xy >= self.low - tol_m) & (xy <= self.high + tol_m), axis=-1)

    def fold(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fold an unbounded path into the region by specular reflection.

        Parameters
        ----------
        xy:
            ``(N, 2)`` positions (m) of a continuous path on the unbounded plane.

        Returns
        -------
        folded:
            ``(N, 2)`` positions inside the region (m): the path as seen with
            reflecting walls.
        mirror:
            ``(N, 2)`` signs (+1 / -1): the folded velocity is ``mirror *`` the
            unbounded velocity (each reflection flips that axis).
        """
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        span = self.high - self.low
        u = (xy - self.low) / span
        k = np.floor(u)
        frac = u - k
        odd = (k.astype(np.int64) % 2) == 1
        folded = self.low + span * np.where(odd, 1.0 - frac, frac)
        mirror = np.where(odd, -1.0, 1.0)
        return folded, mirror

    def cell_index(self, xy: np.ndarray) -> np.ndarray:
        """Integer reflection cell of unbounded points (N, 2); a change = one reflection."""
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        return np.floor((xy - self.low) / (self.high - self.low)).astype(np.int64)


# --------------------------------------------------------------------------- #
# Drawn per-episode motions (pure functions of time)
# --------------------------------------------------------------------------- #
class Motion(Protocol):
    """A planar motion on the unbounded table, sampled once per episode."""

    def displacement_m(self, t_s: np.ndarray) -> np.ndarray:
        """Displacement from the start at times ``t_s`` (N,): ``(N, 2)`` m."""

    def velocity_mps(self, t_s: np.ndarray) -> np.ndarray:
        """Velocity at times ``t_s`` (N,): ``(N, 2)`` m/s (unbounded, before folding)."""


def _unit(angle_rad: float) -> np.ndarray:
    return np.array([np.cos(angle_rad), np.sin(angle_rad)])


@dataclass(frozen=True)
class Still:
    """No motion (Static)."""

    def displacement_m(self, t_s):
        return np.zeros((np.size(t_s), 2))

    def velocity_mps(self, t_s):
        return np.zeros((np.size(t_s), 2))


@dataclass(frozen=True)
class ConstantVelocity:
    """One planar direction at constant speed (Moving E/M/H)."""

    speed_mps: float
    heading_rad: float

    @property
    def velocity(self) -> np.ndarray:
        return self.speed_mps * _unit(self.heading_rad)

    def displacement_m(self, t_s):
        return np.outer(np.asarray(t_s, dtype=float).ravel(), self.velocity)

    def velocity_mps(self, t_s):
        return np.tile(self.velocity, (np.size(t_s), 1))


@dataclass(frozen=True)
class ConstantAcceleration:
    """Initial velocity plus a constant planar acceleration (Accel E/M/H).

    The acceleration direction is drawn independently of the initial heading (the
    paper speaks of "a per-episode acceleration vector").
    """

    speed0_mps: float
    heading0_rad: float
    accel_mps2: float
    accel_heading_rad: float

    @property
    def v0(self) -> np.ndarray:
        return self.speed0_mps * _unit(self.heading0_rad)

    @property
    def a(self) -> np.ndarray:
        return self.accel_mps2 * _unit(self.accel_heading_rad)

    def displacement_m(self, t_s):
        t = np.asarray(t_s, dtype=float).ravel()[:, None]
        return t * self.v0 + 0.5 * t**2 * self.a

    def velocity_mps(self, t_s):
        t = np.asarray(t_s, dtype=float).ravel()[:, None]
        return self.v0 + t * self.a


@dataclass(frozen=True)
class PiecewiseVelocity:
    """Velocity constant within each control tick, given per tick (base class).

    ``tick_velocity_mps[k]`` applies during ``[k*dt_s, (k+1)*dt_s)``; after the last
    tick the velocity is zero.
    """

    dt_s: float
    tick_velocity_mps: np.ndarray = field(repr=False)

    def _tick_of(self, t_s):
        t = np.asarray(t_s, dtype=float).ravel()
        # A tiny epsilon keeps k*dt exactly in tick k despite float rounding.
        return np.floor(t / self.dt_s + 1e-9).astype(np.int64), t

    def velocity_mps(self, t_s):
        k, _ = self._tick_of(t_s)
        v = np.zeros((k.size, 2))
        valid = (k >= 0) & (k < len(self.tick_velocity_mps))
        v[valid] = self.tick_velocity_mps[k[valid]]
        return v

    def displacement_m(self, t_s):
        k, t = self._tick_of(t_s)
        n = len(self.tick_velocity_mps)
        cum = np.vstack([np.zeros((1, 2)), np.cumsum(self.tick_velocity_mps * self.dt_s, axis=0)])
        kc = np.clip(k, 0, n)
        base = cum[kc]
        frac_t = np.where(k < n, t - kc * self.dt_s, 0.0)[:, None]
        return base + frac_t * self.velocity_mps(t)

    def change_ticks(self) -> np.ndarray:
        """Ticks ``k >= 1`` whose velocity differs from tick ``k-1`` (int array)."""
        d = np.any(np.diff(self.tick_velocity_mps, axis=0) != 0.0, axis=1)
        return np.nonzero(d)[0] + 1


@dataclass(frozen=True)
class RandomWalk(PiecewiseVelocity):
    """Constant speed; a fresh uniform heading at each tick in ``heading_ticks``."""

    speed_mps: float = 0.0
    heading_ticks: tuple[int, ...] = ()
    headings_rad: tuple[float, ...] = ()


@dataclass(frozen=True)
class StopAndGo(PiecewiseVelocity):
    """Alternating go / pause phases along one heading; ``go_starts``/``pause_starts`` ticks."""

    speed_mps: float = 0.0
    heading_rad: float = 0.0
    go_starts: tuple[int, ...] = ()
    pause_starts: tuple[int, ...] = ()


@dataclass(frozen=True)
class Teleport:
    """Stationary except for set-pose jumps at ``jump_ticks`` to absolute ``targets_m``.

    The jump of tick ``k`` happens at the start of that tick, so the object rests at
    the new place during the whole tick (its reported velocity is zero, SPEC §4).
    """

    dt_s: float
    jump_ticks: tuple[int, ...]
    targets_m: tuple[tuple[float, float], ...]

    def displacement_m(self, t_s):  # relative motion is handled by ``rollout``
        return np.zeros((np.size(t_s), 2))

    def velocity_mps(self, t_s):
        return np.zeros((np.size(t_s), 2))


# --------------------------------------------------------------------------- #
# Regime specs (SPEC §6 ranges) and their samplers
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class StaticSpec:
    name: str = "static"

    def sample(self, rng: np.random.Generator, dt_s: float, n_ticks: int) -> Still:
        return Still()


@dataclass(frozen=True)
class MovingSpec:
    """Constant speed drawn from ``U[speed_min, speed_max]``, uniform heading."""

    speed_min_mps: float
    speed_max_mps: float
    name: str = "moving"

    def sample(self, rng, dt_s, n_ticks) -> ConstantVelocity:
        speed = rng.uniform(self.speed_min_mps, self.speed_max_mps)
        return ConstantVelocity(speed_mps=float(speed), heading_rad=float(rng.uniform(-np.pi, np.pi)))


@dataclass(frozen=True)
class AccelSpec:
    """``v0 ~ U[2, 3]`` cm/s and an acceleration magnitude ``U[a_min, a_max]``."""

    accel_min_mps2: float
    accel_max_mps2: float
    speed0_min_mps: float = 2 * CM
    speed0_max_mps: float = 3 * CM
    name: str = "accel"

    def sample(self, rng, dt_s, n_ticks) -> ConstantAcceleration:
        return ConstantAcceleration(
            speed0_mps=float(rng.uniform(self.speed0_min_mps, self.speed0_max_mps)),
            heading0_rad=float(rng.uniform(-np.pi, np.pi)),
            accel_mps2=float(rng.uniform(self.accel_min_mps2, self.accel_max_mps2)),
            accel_heading_rad=float(rng.uniform(-np.pi, np.pi)),
        )


@dataclass(frozen=True)
class RandomWalkSpec:
    """5 cm/s; a fresh heading every ``U{5..12}`` ticks (inclusive)."""

    speed_mps: float = 5 * CM
    interval_min_ticks: int = 5
    interval_max_ticks: int = 12
    name: str = "random_walk"

    def sample(self, rng, dt_s, n_ticks) -> RandomWalk:
        ticks, headings = [], []
        k = 0
        while k < n_ticks:
            ticks.append(k)
            headings.append(float(rng.uniform(-np.pi, np.pi)))
            k += int(rng.integers(self.interval_min_ticks, self.interval_max_ticks + 1))
        vel = np.zeros((n_ticks, 2))
        for i, (k0, h) in enumerate(zip(ticks, headings)):
            k1 = ticks[i + 1] if i + 1 < len(ticks) else n_ticks
            vel[k0:k1] = self.speed_mps * _unit(h)
        return RandomWalk(
            dt_s=dt_s,
            tick_velocity_mps=vel,
            speed_mps=self.speed_mps,
            heading_ticks=tuple(ticks),
            headings_rad=tuple(headings),
        )


@dataclass(frozen=True)
class StopAndGoSpec:
    """7 cm/s for ``U{3..7}`` ticks, then a pause of ``U{3..6}`` ticks, repeated.

    The heading is drawn once per episode (each go phase resumes it).
    """

    speed_mps: float = 7 * CM
    go_min_ticks: int = 3
    go_max_ticks: int = 7
    pause_min_ticks: int = 3
    pause_max_ticks: int = 6
    name: str = "stop_and_go"

    def sample(self, rng, dt_s, n_ticks) -> StopAndGo:
        heading = float(rng.uniform(-np.pi, np.pi))
        vel = np.zeros((n_ticks, 2))
        go_starts, pause_starts = [], []
        k = 0
        while k < n_ticks:
            go = int(rng.integers(self.go_min_ticks, self.go_max_ticks + 1))
            pause = int(rng.integers(self.pause_min_ticks, self.pause_max_ticks + 1))
            go_starts.append(k)
            vel[k : k + go] = self.speed_mps * _unit(heading)
            k += go
            if k < n_ticks:
                pause_starts.append(k)
            k += pause
        return StopAndGo(
            dt_s=dt_s,
            tick_velocity_mps=vel,
            speed_mps=self.speed_mps,
            heading_rad=heading,
            go_starts=tuple(go_starts),
            pause_starts=tuple(pause_starts),
        )


@dataclass(frozen=True)
class TeleportSpec:
    """Two jumps: the first at tick ``U{3..10}``, the second ``U{20..50}`` ticks later.

    Each lands uniformly inside the region at least ``min_jump_m`` (8 cm) from where
    the object was (rejection sampling).
    """

    first_min_tick: int = 3
    first_max_tick: int = 10
    gap_min_ticks: int = 20
    gap_max_ticks: int = 50
    min_jump_m: float = 0.08
    name: str = "teleport"

    def sample_jumps(self, rng, dt_s, start_xy, region: Region) -> Teleport:
        t1 = int(rng.integers(self.first_min_tick, self.first_max_tick + 1))
        t2 = t1 + int(rng.integers(self.gap_min_ticks, self.gap_max_ticks + 1))
        targets = []
        here = np.asarray(start_xy, dtype=float)
        for _ in range(2):
            for _attempt in range(10_000):
                cand = rng.uniform(region.low, region.high)
                if np.linalg.norm(cand - here) >= self.min_jump_m:
                    break
            else:  # pragma: no cover - needs a region smaller than the jump
                raise ValueError(f"region {region} too small for {self.min_jump_m} m jumps")
            targets.append((float(cand[0]), float(cand[1])))
            here = cand
        return Teleport(dt_s=dt_s, jump_ticks=(t1, t2), targets_m=tuple(targets))


RegimeSpec = StaticSpec | MovingSpec | AccelSpec | RandomWalkSpec | StopAndGoSpec | TeleportSpec

REGIMES: dict[str, RegimeSpec] = {
    "Static": StaticSpec(),
    "MovingEasy": MovingSpec(1 * CM, 2 * CM, name="moving_easy"),
    "MovingMedium": MovingSpec(2 * CM, 4 * CM, name="moving_medium"),
    "MovingHard": MovingSpec(4 * CM, 8 * CM, name="moving_hard"),
    "AccelEasy": AccelSpec(2 * CM, 3 * CM, name="accel_easy"),
    "AccelMedium": AccelSpec(3 * CM, 5 * CM, name="accel_medium"),
    "AccelHard": AccelSpec(5 * CM, 9 * CM, name="accel_hard"),
    "RandomWalk": RandomWalkSpec(),
    "StopAndGo": StopAndGoSpec(),
    "Teleport": TeleportSpec(),
}
"""Regime spec per environment suffix (``MoveBench-{key}-v1``)."""


# --------------------------------------------------------------------------- #
# Rollout into a bounded, substep-resolved track
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class Track:
    """The object's free planar trajectory over an episode, per physics substep.

    Index ``i`` is the state at the end of substep ``i`` (``i = 0``: the start);
    control tick ``k`` covers substeps ``k*substeps + 1 .. (k+1)*substeps``.

    Attributes
    ----------
    position_m: ``(M+1, 2)`` folded positions inside the region (m).
    rule_velocity_mps: ``(M+1, 2)`` the rule's velocity at the midpoint of substep
        ``i`` after reflection (m/s; row 0 is the velocity at t = 0). Zero on a
        teleport row.
    jump: ``(M+1,)`` bool, True on the first substep of a teleport tick (the env
        ``set_pose``\\ s instead of moving the kinematic target there).
    reflections: ``(M+1,)`` int, cumulative number of edge reflections.
    """

    substeps: int
    dt_s: float
    position_m: np.ndarray = field(repr=False)
    rule_velocity_mps: np.ndarray = field(repr=False)
    jump: np.ndarray = field(repr=False)
    reflections: np.ndarray = field(repr=False)

    @property
    def n_ticks(self) -> int:
        return (len(self.position_m) - 1) // self.substeps

    def index(self, tick: int, substep: int) -> int:
        """Track row reached at the end of ``substep`` (0-based) of control ``tick``."""
        return tick * self.substeps + substep + 1

    def tick_position_m(self) -> np.ndarray:
        """``(n_ticks+1, 2)`` position at each control-tick boundary (m)."""
        return self.position_m[:: self.substeps]


def start_position(
    motion: Motion, anchor_xy: np.ndarray, region: Region, lead_s: float
) -> np.ndarray:
    """Upstream start so that the folded path passes ``anchor_xy`` at ``t = lead_s``.

    Objects at 5 cm/s travel 50 cm in 200 steps (SPEC §9): starting upstream keeps
    them in the reachable spawn square when the robot arrives. Returns the
    *unbounded* start (2,); ``region.fold`` of it is the on-table start.
    """
    return np.asarray(anchor_xy, dtype=float) - motion.displacement_m(np.array([lead_s]))[0]


def rollout(
    motion: Motion,
    unbounded_start_xy: np.ndarray,
    region: Region,
    n_ticks: int,
    substeps: int,
    dt_s: float,
) -> Track:
    """Sample ``motion`` at every substep and fold it into ``region`` (see ``Track``)."""
    if n_ticks < 1 or substeps < 1 or dt_s <= 0:
        raise ValueError(f"need n_ticks >= 1, substeps >= 1, dt_s > 0; got {n_ticks}, {substeps}, {dt_s}")
    m = n_ticks * substeps
    h = dt_s / substeps
    t = np.arange(m + 1) * h
    jump = np.zeros(m + 1, dtype=bool)
    if isinstance(motion, Teleport):
        start, _ = region.fold(np.asarray(unbounded_start_xy)[None])
        pos = np.repeat(start, m + 1, axis=0)
        for k, target in zip(motion.jump_ticks, motion.targets_m):
            if k < n_ticks:
                i = k * substeps + 1
                pos[i:] = target
                jump[i] = True
        vel = np.zeros((m + 1, 2))
        refl = np.zeros(m + 1, dtype=np.int64)
        return Track(substeps, dt_s, pos, vel, jump, refl)
    unbounded = np.asarray(unbounded_start_xy, dtype=float) + motion.displacement_m(t)
    pos, mirror = region.fold(unbounded)
    cells = region.cell_index(unbounded)
    refl = np.concatenate([[0], np.cumsum(np.abs(np.diff(cells, axis=0)).sum(axis=1))])
    t_mid = np.concatenate([[0.0], t[1:] - 0.5 * h])
    vel = motion.velocity_mps(t_mid)
    # mirror of the substep's midpoint cell (a reflection inside a substep is rare
    # and only affects that one row)
    _, mirror_mid = region.fold(
        np.asarray(unbounded_start_xy, dtype=float) + motion.displacement_m(t_mid)
    )
    return Track(substeps, dt_s, pos, mirror_mid * vel, jump, refl.astype(np.int64))


def sample_track(
    spec: RegimeSpec,
    rng: np.random.Generator,
    anchor_xy: np.ndarray,
    region: Region,
    n_ticks: int,
    substeps: int,
    dt_s: float,
    lead_s: float,
) -> tuple[Motion, Track]:
    """Draw one episode's motion from ``spec`` and roll it out.

    ``anchor_xy`` is the point the object passes at ``lead_s`` (moving regimes) or
    starts at (Static, Teleport), inside ``region``.
    """
    if isinstance(spec, TeleportSpec):
        motion = spec.sample_jumps(rng, dt_s, anchor_xy, region)
        start = np.asarray(anchor_xy, dtype=float)
    else:
        motion = spec.sample(rng, dt_s, n_ticks)
        start = start_position(motion, anchor_xy, region, lead_s)
    return motion, rollout(motion, start, region, n_ticks, substeps, dt_s)
