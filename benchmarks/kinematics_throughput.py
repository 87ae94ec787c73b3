"""Cost of MoveBench's per-chunk Pinocchio checks against one env step (SPEC §5, issue 3).

For chunks of n TCP translations (a planned path from the rest pose, 8 mm per step with
a little curvature, the size MoveBench policies execute) it times, per call:

- ``fk_tcp``, ``jacobian_pos``, ``pos_jacobian_pinv`` (one state);
- ``check_joint_velocity(q, dxyz (n, 3), dt)``;
- ``check_reachable(q, waypoints (n, 3))`` (orientation held, IK warm-started);
- both checks together, as the runner calls them on every executed chunk;

and compares them with one ``pd_ee_target_delta_pose`` step of the robot-only
ManiSkill scene (state obs, CPU): ``% step`` is one call against one env step,
``% amortised`` spreads a chunk's checks over its n executed steps (the checks run once
per executed chunk). Target: the checks cost <= 10 % of an env step.

Run: ``python benchmarks/kinematics_throughput.py [--reps 2000] [--no-env]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from movebench.envs.constants import DT_S
from movebench.robot.kinematics import XArm6Kinematics

REST = np.array([0.0, 0.22, -1.23, 0.0, 1.01, 0.0])
CHUNK_LENGTHS = (2, 8, 10, 16)


def timeit_us(fn, reps: int) -> tuple[float, float]:
    """p50 and p99 wall time of ``fn()`` in microseconds."""
    for _ in range(min(50, reps)):
        fn()
    t = np.empty(reps)
    for i in range(reps):
        t0 = time.perf_counter()
        fn()
        t[i] = time.perf_counter() - t0
    return float(np.percentile(t, 50) * 1e6), float(np.percentile(t, 99) * 1e6)


def chunk(kin: XArm6Kinematics, n: int) -> tuple[np.ndarray, np.ndarray]:
    k = np.arange(n)[:, None]
    dxyz = 0.008 * np.hstack([np.ones((n, 1)), 0.3 * np.sin(0.4 * k), -0.2 * np.ones((n, 1))])
    p0 = kin.fk_tcp(REST)[0]
    return dxyz, p0 + np.cumsum(dxyz, axis=0)


def env_step_us(reps: int) -> tuple[float, float]:
    import gymnasium as gym

    from movebench.robot.testbed import register_robot_testbed

    env = gym.make(register_robot_testbed(), obs_mode="state", render_backend="cpu")
    env.reset(seed=0)
    a = np.zeros(7, np.float32)
    a[6] = 1.0
    state = {"k": 0}

    def step():
        # Oscillate +-x so the arm stays inside its reach for any number of reps.
        state["k"] += 1
        a[0] = 0.004 if (state["k"] // 20) % 2 == 0 else -0.004
        env.step(a)

    out = timeit_us(step, reps)
    env.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=2000, help="timed calls per row")
    ap.add_argument("--no-env", action="store_true", help="skip the ManiSkill env-step reference")
    args = ap.parse_args()
    kin = XArm6Kinematics()
    rows = [
        ("fk_tcp", 1, lambda: kin.fk_tcp(REST)),
        ("jacobian_pos", 1, lambda: kin.jacobian_pos(REST)),
        ("pos_jacobian_pinv", 1, lambda: kin.pos_jacobian_pinv(REST)),
    ]
    for n in CHUNK_LENGTHS:
        dxyz, wp = chunk(kin, n)
        assert kin.check_reachable(REST, wp).ok and kin.check_joint_velocity(REST, dxyz, DT_S).ok
        rows.append(("check_joint_velocity", n, lambda d=dxyz: kin.check_joint_velocity(REST, d, DT_S)))
        rows.append(("check_reachable", n, lambda w=wp: kin.check_reachable(REST, w)))
        rows.append(("both checks", n, lambda d=dxyz, w=wp: (
            kin.check_joint_velocity(REST, d, DT_S), kin.check_reachable(REST, w))))
    step = None if args.no_env else env_step_us(max(200, args.reps // 5))
    print(f"{'call':<22} {'n':>3} {'p50 us':>9} {'p99 us':>9}"
          + ("" if step is None else f" {'% step':>7} {'% amortised':>11}"))
    for name, n, fn in rows:
        p50, p99 = timeit_us(fn, args.reps)
        extra = "" if step is None else f" {100 * p50 / step[0]:7.1f} {100 * p50 / n / step[0]:11.1f}"
        print(f"{name:<22} {n:3d} {p50:9.1f} {p99:9.1f}{extra}")
    if step is not None:
        print(f"{'env step (reference)':<22} {'':>3} {step[0]:9.1f} {step[1]:9.1f}")


if __name__ == "__main__":
    main()
