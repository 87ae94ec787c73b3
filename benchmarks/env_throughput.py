"""MoveBench env throughput on one core: bare, and with the per-chunk Pinocchio checks.

    taskset -c 0 python benchmarks/env_throughput.py            # all ten envs
    taskset -c 0 python benchmarks/env_throughput.py --envs MovingHard --steps 2000

State observations, the xArm6 EE controller, actions from the oracle's chunk-like
schedule replaced by a fixed, reachable sweep so that every env runs the same work.
"With checks" runs, at every chunk reset (every ``--exec`` steps, default 10 = the
paper's execution horizon), ``XArm6Kinematics.check_reachable`` on the next chunk's
TCP waypoints and ``check_joint_velocity`` on its displacements (SPEC §1: Pinocchio
checks every executed chunk). Prints steps/s, ms per step and the checks' share of a
step; issue 3 asks for <= 10 %.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import movebench.envs.pick_moving  # noqa: F401  (registers the ids)
from movebench.envs import ENV_SUFFIXES
from movebench.robot.kinematics import XArm6Kinematics


def _sweep(n: int, dt_s: float) -> np.ndarray:
    """(n, 7) actions: a slow circle of the TCP (3 cm radius, 4 s period), gripper open."""
    t = np.arange(n) * dt_s
    w = 2 * np.pi / 4.0
    a = np.zeros((n, 7), dtype=np.float32)
    a[:, 0] = -0.03 * w * np.sin(w * t) * dt_s
    a[:, 1] = 0.03 * w * np.cos(w * t) * dt_s
    a[:, 6] = 1.0
    return a


def run(suffix: str, steps: int, exec_steps: int, chunk: int, checks: bool) -> tuple[float, float]:
    """Return (steps per second, seconds spent in the checks)."""
    env = gym.make(f"MoveBench-{suffix}-v1", obs_mode="state", render_backend="cpu")
    u = env.unwrapped
    kin = XArm6Kinematics() if checks else None
    dt = u.control_timestep
    actions = _sweep(steps + chunk, dt)
    env.reset(seed=0)
    for a in actions[:20]:  # warm-up: first steps pay one-time setup
        env.step(a)
    env.reset(seed=0)
    check_s = 0.0
    t0 = time.perf_counter()
    for k in range(steps):
        if checks and k % exec_steps == 0:
            c0 = time.perf_counter()
            q = u.agent.arm_qpos[0].numpy().astype(float)
            p = u.agent.tcp_pos[0].numpy().astype(float)
            dxyz = actions[k : k + chunk, :3].astype(float)
            kin.check_reachable(q, p + np.cumsum(dxyz, axis=0))
            kin.check_joint_velocity(q, dxyz, dt_s=dt)
            check_s += time.perf_counter() - c0
        _, _, terminated, truncated, _ = env.step(actions[k])
        if bool(terminated[0]) or bool(truncated[0]):
            env.reset()
    elapsed = time.perf_counter() - t0
    env.close()
    return steps / elapsed, check_s


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", default=",".join(ENV_SUFFIXES))
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--exec", dest="exec_steps", type=int, default=10, help="steps per chunk reset")
    parser.add_argument("--chunk", type=int, default=16, help="chunk length checked")
    args = parser.parse_args(argv)
    print("| env | bare steps/s | bare ms/step | with checks steps/s | checks ms/step | checks share |")
    print("|---|---|---|---|---|---|")
    shares = []
    for suffix in args.envs.split(","):
        bare, _ = run(suffix, args.steps, args.exec_steps, args.chunk, checks=False)
        with_checks, check_s = run(suffix, args.steps, args.exec_steps, args.chunk, checks=True)
        check_ms = 1e3 * check_s / args.steps
        share = check_ms / (1e3 / bare)
        shares.append(share)
        print(f"| {suffix} | {bare:.0f} | {1e3 / bare:.2f} | {with_checks:.0f} | {check_ms:.3f} | "
              f"{100 * share:.1f} % |", flush=True)
    print(f"\nmax checks share {100 * max(shares):.1f} % of a bare step (target <= 10 %); "
          f"chunk {args.chunk}, a check every {args.exec_steps} steps")
    # The same checks alone, median of many calls: robust to a busy machine.
    kin = XArm6Kinematics()
    q = np.array([0.0, 0.22, -1.23, 0.0, 1.01, 0.0])
    p, _ = kin.fk_tcp(q)
    dxyz = _sweep(args.chunk, 0.05)[:, :3].astype(float)
    times = []
    for _ in range(300):
        c0 = time.perf_counter()
        kin.check_reachable(q, p + np.cumsum(dxyz, axis=0))
        kin.check_joint_velocity(q, dxyz, dt_s=0.05)
        times.append(time.perf_counter() - c0)
    med = float(np.median(times))
    print(f"checks alone: median {1e3 * med:.3f} ms per chunk ({args.chunk} waypoints) = "
          f"{1e3 * med / args.exec_steps:.3f} ms per step at one check per {args.exec_steps} steps")


if __name__ == "__main__":
    main()
