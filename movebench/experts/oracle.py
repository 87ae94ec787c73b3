"""Full-state oracle for MoveBench: intercept, descend, close, lift (SPEC §6 "Demonstrations").

The oracle reads the simulator's true object pose and reported linear velocity (and a
finite-difference acceleration estimate from consecutive velocities) and emits the
same 7-D action the policies use, closed loop at 20 Hz, for the xArm6 controller
``pd_ee_target_delta_pose``: ``[dx, dy, dz]`` m per step and ``[rx, ry, rz]`` rad per
step in the world frame, gripper ``+1`` open / ``-1`` closed (docs/robot.md).

Phases (a small state machine, re-evaluated every step):

``approach``  fly at hover height to where the object will be (lead by its velocity),
              turning the jaw onto the object's narrow side;
``descend``   keep tracking the predicted position while lowering to grasp height;
              back to ``approach`` when the object escapes (e.g. a teleport);
``close``     keep tracking, close the gripper until both pads hold the object;
              reopen and retry when it does not hold within ``close_timeout_steps``;
``lift``      raise the TCP with the gripper closed; retry if the object slips out.

The oracle never reads the motion track or the regime: only what a perfect tracker
would report (pose, velocity), so its demonstrations react like a closed-loop policy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from movebench.experts.grasp import clip_norm, grasp_heights, jaw_yaw_error
from movebench.robot.action import GRIPPER_CLOSED, GRIPPER_OPEN
from movebench.robot.agent import XARM6_UID


@dataclass(frozen=True)
class OracleConfig:
    """Gains and limits of the oracle (m, m per step, rad, steps)."""

    approach_step_m: float = 0.015
    """Largest TCP translation per step while approaching (0.3 m/s at 20 Hz)."""
    track_step_m: float = 0.04
    """Largest translation per step while tracking at low height (object may be fast)."""
    descend_step_m: float = 0.008
    """Largest downward translation per step while descending."""
    lift_step_m: float = 0.012
    """Upward translation per step while lifting."""
    hover_clearance_m: float = 0.05
    """Fingertip clearance above the object's top while approaching."""
    fingertip_below_tcp_m: float = 0.010
    """Fingertips reach this far beyond the TCP along the tool axis (docs/robot.md)."""
    table_clearance_m: float = 0.004
    """Lowest fingertip height above the table."""
    lead_steps: float = 1.0
    """Prediction horizon (control steps) to compensate the controller's lag."""
    align_tol_m: float = 0.008
    """xy error below which the oracle starts/continues to descend."""
    escape_tol_m: float = 0.03
    """xy error above which a descent is aborted (back to approach)."""
    yaw_gain: float = 0.8
    """Fraction of the yaw error corrected per step."""
    yaw_tol_rad: float = np.deg2rad(6.0)
    close_timeout_steps: int = 14
    lift_height_m: float = 0.08
    """TCP rise above the grasp height at the end of the lift."""


class Oracle:
    """Closed-loop scripted picker with full simulator state.

    Usage::

        oracle = Oracle(env)
        obs, info = env.reset(seed=s); oracle.reset()
        while not done: obs, r, term, trunc, info = env.step(oracle.act())
    """

    def __init__(self, env, config: OracleConfig | None = None):
        self.env = env.unwrapped
        if self.env.robot_uids != XARM6_UID:
            raise ValueError(
                f"the oracle's action units are those of {XARM6_UID!r}; env uses {self.env.robot_uids!r}"
            )
        if self.env.control_mode != "pd_ee_target_delta_pose":
            raise ValueError(
                f"the oracle needs control_mode='pd_ee_target_delta_pose', env uses {self.env.control_mode!r}"
            )
        self.config = config or OracleConfig()
        self.reset()

    def reset(self) -> None:
        """Forget the previous episode (call after ``env.reset``)."""
        self.phase = "approach"
        self._phase_steps = 0
        self._prev_velocity = None
        self._grasp_z = None

    # ---------------------------------------------------------------- helpers
    def _state(self):
        e = self.env
        obj_pose = e.obj.pose
        p_obj = obj_pose.p[0].cpu().numpy().astype(float)
        q_obj = obj_pose.q[0].cpu().numpy().astype(float)
        v_obj = e.obj.linear_velocity[0].cpu().numpy().astype(float)
        tcp = e.agent.tcp_pose
        p_tcp = tcp.p[0].cpu().numpy().astype(float)
        r_tcp = tcp.to_transformation_matrix()[0, :3, :3].cpu().numpy().astype(float)
        grasped = bool(e.object_grasped()[0])
        return p_obj, q_obj, v_obj, p_tcp, r_tcp, grasped

    def _set_phase(self, phase: str) -> None:
        if phase != self.phase:
            self.phase, self._phase_steps = phase, 0

    def _yaw_command(self, q_obj: np.ndarray, r_tcp: np.ndarray) -> float:
        err = jaw_yaw_error(self.env.object_spec, q_obj, r_tcp)
        return float(np.clip(self.config.yaw_gain * err, -0.15, 0.15))

    # -------------------------------------------------------------------- act
    def act(self) -> np.ndarray:
        """Next action (7,) float32 for the current simulator state."""
        c = self.config
        dt = self.env.control_timestep
        spec = self.env.object_spec
        p_obj, q_obj, v_obj, p_tcp, r_tcp, grasped = self._state()

        accel = np.zeros(3)
        if self._prev_velocity is not None and np.linalg.norm(v_obj) > 0:
            accel = (v_obj - self._prev_velocity) / dt
            if np.linalg.norm(accel) > 1.0:  # a jump or a stop, not an acceleration
                accel = np.zeros(3)
        self._prev_velocity = v_obj
        horizon = c.lead_steps * dt
        pred = p_obj + v_obj * horizon + 0.5 * accel * horizon**2

        z_grasp, z_hover = grasp_heights(spec, float(p_obj[2]), fingertip_below_tcp_m=c.fingertip_below_tcp_m,
                                         table_clearance_m=c.table_clearance_m,
                                         hover_clearance_m=c.hover_clearance_m)
        xy_err = float(np.linalg.norm(pred[:2] - p_tcp[:2]))
        rz = self._yaw_command(q_obj, r_tcp)
        yaw_ok = abs(rz) < c.yaw_gain * c.yaw_tol_rad

        gripper = GRIPPER_OPEN
        if self.phase == "approach":
            target = np.array([pred[0], pred[1], z_hover])
            step_cap = c.approach_step_m
            if xy_err < c.align_tol_m and yaw_ok and p_tcp[2] < z_hover + 0.02:
                self._set_phase("descend")
        elif self.phase == "descend":
            z = max(z_grasp, p_tcp[2] - c.descend_step_m)
            target = np.array([pred[0], pred[1], z])
            step_cap = c.track_step_m
            if xy_err > c.escape_tol_m:
                self._set_phase("approach")
            elif p_tcp[2] - z_grasp < 0.004 and xy_err < c.align_tol_m:
                self._set_phase("close")
        elif self.phase == "close":
            target = np.array([pred[0], pred[1], z_grasp])
            step_cap = c.track_step_m
            gripper = GRIPPER_CLOSED
            if grasped:
                self._grasp_z = p_tcp[2]
                self._set_phase("lift")
            elif self._phase_steps >= c.close_timeout_steps or xy_err > c.escape_tol_m:
                self._set_phase("approach")
                gripper = GRIPPER_OPEN
        else:  # lift
            gripper = GRIPPER_CLOSED
            z_top = (self._grasp_z or p_tcp[2]) + c.lift_height_m
            target = np.array([p_tcp[0], p_tcp[1], min(z_top, p_tcp[2] + c.lift_step_m)])
            step_cap = c.lift_step_m
            if not grasped and self._phase_steps > 3:
                self._set_phase("approach")
                gripper = GRIPPER_OPEN
        self._phase_steps += 1

        delta = target - p_tcp
        delta[:2] = clip_norm(delta[:2], step_cap)
        delta[2] = float(np.clip(delta[2], -max(step_cap, c.descend_step_m), max(step_cap, c.lift_step_m)))
        if self.phase in ("close", "lift"):
            rz = 0.0
        action = np.array([delta[0], delta[1], delta[2], 0.0, 0.0, rz, gripper], dtype=np.float32)
        return action


@dataclass(frozen=True)
class RolloutResult:
    """Outcome of one oracle episode."""

    seed: int
    success: bool
    steps: int
    object_name: str


def run_episode(env, seed: int, oracle: Oracle | None = None, options: dict | None = None) -> RolloutResult:
    """Reset ``env`` with ``seed`` and run the oracle until success or the step cap."""
    oracle = oracle or Oracle(env)
    _, info = env.reset(seed=seed, options=options)
    oracle.reset()
    steps, success = 0, False
    while True:
        _, _, terminated, truncated, info = env.step(oracle.act())
        steps += 1
        success = bool(info["success"][0])
        if success or bool(terminated) or bool(truncated):
            break
    return RolloutResult(seed=seed, success=success, steps=steps, object_name=env.unwrapped.object_spec.name)
