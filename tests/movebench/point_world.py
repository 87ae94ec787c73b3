"""A kinematic point world and a dynamics-blind line planner: wrapper tests without a simulator.

Shared by tests/movebench/wrappers/test_wrappers.py, reporting/test_plots.py and
evaluation/test_results.py (importable as ``point_world``: pytest puts this folder,
the one of tests/movebench/conftest.py, on ``sys.path``).
"""
from __future__ import annotations

import numpy as np

from movebench.policies import Snapshot
from movebench.wrappers.velocity import OracleVelocity

DT = 0.05


class LinePolicy:
    """Straight line to the object as seen at query time (a real, dynamics-blind planner)."""

    def __init__(self, chunk_size: int = 16, speed: float = 0.01, z_offset: float = 0.0) -> None:
        self.chunk_size = chunk_size
        self.speed = speed
        self.z_offset = z_offset

    def reset(self, seed=None) -> None:
        pass

    def _plan(self, tcp: np.ndarray, goal: np.ndarray) -> np.ndarray:
        c = np.zeros((self.chunk_size, 7))
        p = tcp.copy()
        for i in range(self.chunk_size):
            d = goal - p
            n = float(np.linalg.norm(d))
            step = d if n <= self.speed else d * (self.speed / n)
            c[i, :3] = step
            p = p + step
            c[i, 6] = -1.0 if np.linalg.norm(goal - p) < 0.01 else 1.0
        return c

    def predict_chunk(self, obs: Snapshot) -> np.ndarray:
        return self._plan(obs.tcp_pos_m, obs.obj_pos_m + [0.0, 0.0, self.z_offset])


class NoisyLinePolicy(LinePolicy):
    """The line planner with Gaussian noise on the goal: a stochastic policy for BID."""

    def __init__(self, noise_m: float = 0.01, **kw) -> None:
        super().__init__(**kw)
        self.noise_m = noise_m
        self._rng = np.random.default_rng(0)

    def reset(self, seed=None) -> None:
        self._rng = np.random.default_rng(seed)

    def predict_chunk(self, obs: Snapshot) -> np.ndarray:
        return self.sample_chunks(obs, 1, self._rng)[0]

    def sample_chunks(self, obs: Snapshot, n: int, rng: np.random.Generator) -> np.ndarray:
        goal = obs.obj_pos_m + [0.0, 0.0, self.z_offset]
        return np.stack([self._plan(obs.tcp_pos_m, goal + self.noise_m * rng.standard_normal(3)) for _ in range(n)])


class PointWorld:
    """TCP integrates the commanded translation; the object moves at ``v_obj`` m/step.

    ``teleport``: {tick: new position} -- set_pose-like jumps, reported velocity 0 that tick.
    """

    def __init__(self, v_obj=(0.0, 0.0, 0.0), tcp0=(0.0, 0.0, 0.25), obj0=(0.15, -0.05, 0.03),
                 teleport=None, qpos=None) -> None:
        self.v = np.asarray(v_obj, dtype=float)
        self.tcp = np.asarray(tcp0, dtype=float)
        self.obj = np.asarray(obj0, dtype=float)
        self.teleport = teleport or {}
        self.qpos = np.zeros(6) if qpos is None else np.asarray(qpos, dtype=float)
        self.reported = self.v / DT

    def snapshot(self, t: int) -> Snapshot:
        return Snapshot(t, self.tcp, np.zeros(3), 0.08, self.qpos, self.obj, [1, 0, 0, 0], self.reported)

    def step(self, t: int, action: np.ndarray) -> None:
        self.tcp = self.tcp + action[:3]
        if t + 1 in self.teleport:
            self.obj = np.asarray(self.teleport[t + 1], dtype=float)
            self.reported = np.zeros(3)
        else:
            self.obj = self.obj + self.v
            self.reported = self.v / DT


def rollout(wrapper, world: PointWorld, steps: int = 200, seed: int = 0):
    wrapper.reset(seed)
    acts, dist = [], []
    for t in range(steps):
        a = wrapper.act(world.snapshot(t))
        acts.append(a)
        world.step(t, a)
        dist.append(float(np.linalg.norm(world.tcp - world.obj)))
    return np.array(acts), np.array(dist)


def oracle() -> OracleVelocity:
    return OracleVelocity(v_max_mps=1.0, dt_s=DT)
