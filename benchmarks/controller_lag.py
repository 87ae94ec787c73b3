"""How closely the realised TCP follows ``pd_ee_target_delta_pose`` commands, per PD gain.

For each arm gain pair (kp, kd) and command size c, the TCP is commanded c m/step along
world +x for N = travel / c steps from the rest pose (travel 0.1 m by default, inside
the reach), then 0 for 10 steps. Printed per row:

- ``step1/2/3``: realised displacement of the first three steps as a fraction of c;
- ``lag``: tracking lag at step N in control steps, ``(N*c - realised) / c``;
- ``overshoot``: travel beyond N*c after the command stops (mm);
- ``offaxis``: largest y/z deviation (mm);
- ``rot lag``: the same lag for a 0.05 rad/step rotation about world z (N = 10).

Env-step wall time is measured by ``benchmarks/kinematics_throughput.py``.

Run: ``python benchmarks/controller_lag.py [--sim-freq 100] [--travel-m 0.1]``.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
from scipy.spatial.transform import Rotation

from movebench.robot.agent import XArm6
from movebench.robot.testbed import register_robot_testbed

GAINS = [(1e4, 1e3), (3e4, 1.5e3), (1e5, 2e3), (3e5, 4e3)]
COMMANDS_M = [0.005, 0.01, 0.02]


def _rot(agent) -> Rotation:
    w, x, y, z = agent.tcp_pose.q[0].numpy()
    return Rotation.from_quat([x, y, z, w])


def measure(kp: float, kd: float, c_m: float, travel_m: float, sim_freq: int) -> dict:
    steps = int(round(travel_m / c_m))
    old = XArm6.arm_stiffness, XArm6.arm_damping
    XArm6.arm_stiffness, XArm6.arm_damping = kp, kd
    try:
        env = gym.make(
            register_robot_testbed(),
            control_mode="pd_ee_target_delta_pose",
            obs_mode="state",
            render_backend="cpu",
            sim_config=dict(sim_freq=sim_freq, control_freq=20),
        )
    finally:
        XArm6.arm_stiffness, XArm6.arm_damping = old
    env.reset(seed=0)
    agent = env.unwrapped.agent
    p0 = agent.tcp_pos[0].numpy().copy()
    act = np.zeros(7, np.float32)
    act[6] = 1.0
    act[0] = c_m
    disp = []
    for _ in range(steps):
        env.step(act)
        disp.append(agent.tcp_pos[0].numpy() - p0)
    act[0] = 0.0
    for _ in range(10):
        env.step(act)
        disp.append(agent.tcp_pos[0].numpy() - p0)
    d = np.array(disp)
    x = d[:, 0]
    steps_x = np.diff(np.r_[0.0, x[:3]]) / c_m
    # rotation about world z
    env.reset(seed=0)
    r0 = _rot(agent)
    act[:] = 0
    act[6] = 1.0
    act[5] = 0.05
    for _ in range(10):
        env.step(act)
    rz = (_rot(agent) * r0.inv()).as_rotvec()[2]
    env.close()
    return dict(
        step1=steps_x[0], step2=steps_x[1], step3=steps_x[2],
        lag=(steps * c_m - x[steps - 1]) / c_m,
        overshoot_mm=1e3 * (x[steps:].max() - steps * c_m),
        offaxis_mm=1e3 * np.abs(d[:, 1:]).max(),
        rot_lag=(10 * 0.05 - rz) / 0.05,
        steps=steps,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim-freq", type=int, default=100, help="physics Hz (control is 20 Hz)")
    ap.add_argument("--travel-m", type=float, default=0.1, help="commanded travel (m)")
    args = ap.parse_args()
    print(f"sim_freq {args.sim_freq} Hz, control 20 Hz, travel {args.travel_m} m along +x from the rest pose")
    hdr = f"{'kp':>7} {'kd':>7} {'c mm':>5} {'N':>3} {'step1':>6} {'step2':>6} {'step3':>6} {'lag':>6} {'overshoot mm':>12} {'offaxis mm':>10} {'rot lag':>7}"
    print(hdr)
    for kp, kd in GAINS:
        for c in COMMANDS_M:
            r = measure(kp, kd, c, args.travel_m, args.sim_freq)
            print(
                f"{kp:7.0e} {kd:7.2g} {1e3 * c:5.0f} {r['steps']:3d} {r['step1']:6.2f} {r['step2']:6.2f} {r['step3']:6.2f} "
                f"{r['lag']:6.2f} {r['overshoot_mm']:12.2f} {r['offaxis_mm']:10.2f} {r['rot_lag']:7.2f}"
            )


if __name__ == "__main__":
    main()
