"""PPC in the loop: the stateful :class:`ppc_opt.PPC` as an execution wrapper (SPEC §4, §7).

Every env step the adapter feeds PPC the realised TCP position
(:meth:`ppc_opt.PPC.observe_tcp`) and updates the velocity source with the object's
position. At each chunk reset (a chunk delivered by the latency model) it calls
:meth:`ppc_opt.PPC.correct` with

* the chunk's live rows (rows for ticks from now on: every row under the default
  ``timing="shift"``; under ``timing="drop"`` the stale ones are dropped as by every
  wrapper, :mod:`movebench.wrappers.latency`), padded to ``config.T`` rows by repeating
  the last live row when latency left fewer -- the same "continue as it was heading"
  rule :mod:`ppc_opt.warp` applies beyond ``T``;
* the velocity source's estimate ``v`` (m/step), its acceleration (when the source
  has one and ``use_accel``) and their variances ``v_var`` and ``accel_var`` (PPC's
  confidence filter and acceleration shrinkage, :mod:`ppc_opt.confidence`);
* the current TCP position (grasp gate, workspace constraint), the object position
  (grasp gate) and the simulator-reported object velocity (nu_t gate; None with
  ``sim_velocity_gate=False``, which turns nu_t into the jump detector);
* the joint state and, when the runner supplies ``jacobian_fn(qpos) -> (3, 6)``
  (Pinocchio, :mod:`movebench.robot.kinematics`), the TCP position Jacobian for the
  ``joint_velocity`` constraint;
* in qp/auto, the reachability rows ``A p <= b`` on the TCP waypoints built from the
  joint state (:class:`movebench.robot.reachability.ReachabilityRows`: an inner
  polytope of the xArm6's reachable set at the held orientation) for the
  ``reachability`` constraint, with its cut oracle (the exact model, and the IK near a
  wrist singularity: :meth:`~movebench.robot.reachability.ReachabilityRows.rows_and_cut`);

executes ``Correction.chunk`` (its ``K_exec`` rows) and re-queries ``delay_steps``
before they run out, like every :class:`~movebench.wrappers.base.PlanWrapper`.

With a static target PPC's output is its input bit for bit and its window at
``alpha = 1`` is ``min(T, H_eff) = 10``, the open-loop horizon: the adapter then
executes exactly the open-loop baseline's actions (tests/movebench/wrappers/test_wrappers.py).

Per reset it records the PPC trace (:class:`ppc_opt.ResetTrace` fields) and the
wrapper overhead: ``perf_counter`` around the :meth:`~ppc_opt.PPC.correct` call
(``overhead_s``), the Jacobian evaluation separately (``jacobian_s``), the
reachability rows separately (``reach_s``), and the cut rounds of the reset
(``reach_cuts``: :attr:`ppc_opt.Correction.reach_cuts`; their cost is inside ``overhead_s``).
"""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict
from typing import Any

import numpy as np

from movebench.jsonsafe import json_safe
from movebench.policies.base import ChunkPolicy, Snapshot
from movebench.robot.kinematics import XArm6Kinematics
from movebench.robot.reachability import ReachabilityRows
from movebench.wrappers.base import OPEN_GRIPPER, PlanWrapper
from movebench.wrappers.latency import DEFAULT_DELAY_STEPS, DEFAULT_TIMING, PendingChunk
from movebench.wrappers.velocity import VelocityEstimate, VelocitySource
from ppc_opt import PPC, PPCConfig

JacobianFn = Callable[[np.ndarray], np.ndarray]
ReachFn = Callable[[np.ndarray], tuple[Any, ...]]
_MODES = ("closed", "qp", "auto")


def pad_rows(rows: np.ndarray, T: int) -> np.ndarray:
    """``rows`` extended to ``T`` rows by repeating its last row (unchanged if long enough)."""
    n = rows.shape[0]
    if n >= T:
        return rows
    if n == 0:
        raise ValueError("chunk: no live rows left to correct (chunk_size <= delay_steps)")
    return np.concatenate([rows, np.repeat(rows[-1:], T - n, axis=0)])


class PPCWrapper(PlanWrapper):
    """Pace-and-Path Correction around a chunk policy.

    Parameters
    ----------
    policy : ChunkPolicy
    velocity : VelocitySource
        :class:`movebench.wrappers.velocity.OracleVelocity` or ``TrackerVelocity`` (or any
        object with ``reset(seed)`` / ``update(obj_pos) -> VelocityEstimate``).
    mode : {"closed", "qp", "auto"}
        :func:`ppc_opt.correct` mode.
    config : PPCConfig, optional
        Operator configuration (paper defaults).
    jacobian_fn : callable, optional
        ``qpos (6,) -> (3, 6)`` TCP position Jacobian (world frame, m/rad) for the
        joint-velocity constraint.
    use_accel : bool
        Pass the source's acceleration estimate (second-order PPC) when it has one.
    sim_velocity_gate : bool
        Pass the simulator-reported object velocity to the nu_t gate (True in
        simulation, as the paper); False: the gate is a jump detector.
    delay_steps : int
        Inference latency (env steps).
    latency_lead : bool
        Lead the target by the steps between the chunk's observation and the start of
        its execution (``lead_steps`` of :func:`ppc_opt.correct`): the policy planned
        for where the target was, PPC corrects for where it will be.
    reachability : bool or callable
        qp/auto: pass reachability rows each reset. True: built with
        :meth:`~movebench.robot.reachability.ReachabilityRows.rows_and_cut` (rows and
        cut oracle) on the Pinocchio model behind ``jacobian_fn`` (a bound
        :class:`XArm6Kinematics` method) or a default one; a callable
        ``qpos (6,) -> (A (m, 3), b (m,))`` or ``(A, b, cut)`` builds them itself; False:
        none (the ``reachability`` constraint stays off). Closed mode and an explicit
        ``config.constraints`` without ``"reachability"`` never build rows.
    warmup : bool
        Run one throw-away correction at construction so that one-time costs (the QP
        backend's lazy import and set-up: ~11 ms measured here for DAQP, against
        0.2 ms per solve afterwards) are not counted as the first reset's overhead.
    """

    def __init__(self, policy: ChunkPolicy, velocity: VelocitySource, *, mode: str = "auto",
                 config: PPCConfig | None = None, jacobian_fn: JacobianFn | None = None,
                 use_accel: bool = True, sim_velocity_gate: bool = True,
                 delay_steps: int = DEFAULT_DELAY_STEPS, timing: str = DEFAULT_TIMING, initial_gripper: float = OPEN_GRIPPER,
                 warmup: bool = True, latency_lead: bool = True,
                 reachability: bool | ReachFn = True) -> None:
        super().__init__(policy, delay_steps=delay_steps, timing=timing, initial_gripper=initial_gripper)
        if mode not in _MODES:
            raise ValueError(f"mode: expected one of {_MODES}, got {mode!r}")
        if not (callable(getattr(velocity, "update", None)) and callable(getattr(velocity, "reset", None))):
            raise ValueError("velocity: expected a velocity source with reset(seed) and update(obj_pos_m)")
        if jacobian_fn is not None and not callable(jacobian_fn):
            raise ValueError("jacobian_fn: expected a callable qpos (6,) -> (3, 6) position Jacobian")
        self.mode = mode
        self.ppc = PPC(config, mode=mode)
        self.velocity = velocity
        self.jacobian_fn = jacobian_fn
        self.use_accel = bool(use_accel)
        self.sim_velocity_gate = bool(sim_velocity_gate)
        self.latency_lead = bool(latency_lead)
        self.reach_fn = self._reach_fn(reachability)
        if self.chunk_size < self.ppc.config.T:
            raise ValueError(f"config.T: expected <= policy.chunk_size = {self.chunk_size} (rows PPC may read), "
                             f"got {self.ppc.config.T}; pass PPCConfig(T={self.chunk_size})")
        if self.chunk_size - self.delay_steps < 1:
            raise ValueError(f"delay_steps: {self.delay_steps} leaves no live row of a {self.chunk_size}-row chunk")
        if warmup:
            self._warmup()

    def _reach_fn(self, reachability: bool | ReachFn) -> ReachFn | None:
        cons = self.ppc.config.constraints
        wanted = self.mode != "closed" and (cons == "default" or "reachability" in cons)
        if callable(reachability):
            return reachability if wanted else None
        if not isinstance(reachability, bool):
            raise ValueError("reachability: expected a bool or a callable qpos (6,) -> (A (m, 3), b (m,)[, cut])")
        if not reachability and self.mode != "closed" and cons != "default" and "reachability" in cons:
            raise ValueError("reachability: config.constraints enables 'reachability', which needs rows; "
                             "pass reachability=True or a row builder")
        if not (reachability and wanted):
            return None
        kin = getattr(self.jacobian_fn, "__self__", None)
        rows = ReachabilityRows(kin if isinstance(kin, XArm6Kinematics) else XArm6Kinematics())
        return rows.rows_and_cut

    def _warmup(self) -> None:
        """One correction of a synthetic chunk (qp/auto: one that needs the solver), then a clean state."""
        cfg = self.ppc.config
        chunk = np.zeros((cfg.T, 7))
        chunk[:, 0] = 0.01
        # The TCP 1 mm inside the workspace's +x face, the chunk heading out of it: the
        # closed form leaves the box, so "auto" solves the QP as "qp" does.
        tcp = 0.5 * (np.asarray(cfg.workspace_lo_m) + np.asarray(cfg.workspace_hi_m))
        tcp[0] = cfg.workspace_hi_m[0] - 0.001
        # Empty rows: the reachability constraint (when this wrapper passes rows) is enabled
        # with nothing to enforce; a robot's rows need its joint state, which comes per reset.
        rows = (np.zeros((0, 3)), np.zeros(0)) if self.reach_fn is not None else None
        # Likewise a well-conditioned stand-in Jacobian (0.3 m/rad on three joints) when the
        # real one will come per reset: the warm-up's QP then has the resets' rows.
        J = None
        if self.jacobian_fn is not None:
            k = min(3, len(cfg.qdot_max_radps))
            J = np.zeros((3, len(cfg.qdot_max_radps)))
            J[:, :k] = 0.3 * np.eye(3)[:, :k]
        self.ppc.correct(chunk, np.array([0.0, 0.003, 0.0]), tcp=tcp, reach_rows=rows, jacobian=J)
        self.ppc.reset_episode()

    @property
    def name(self) -> str:  # type: ignore[override]
        return f"ppc_{self.mode}"

    def config(self) -> dict[str, Any]:
        vcfg = self.velocity.config() if callable(getattr(self.velocity, "config", None)) \
            else {"source": type(self.velocity).__name__}
        return {**super().config(), "mode": self.mode, "ppc": json_safe(asdict(self.ppc.config)),
                "velocity": vcfg, "jacobian": self.jacobian_fn is not None, "use_accel": self.use_accel,
                "sim_velocity_gate": self.sim_velocity_gate, "latency_lead": self.latency_lead,
                "reachability": self.reach_fn is not None}

    def _reset_state(self, seed: int | None) -> None:
        super()._reset_state(seed)
        self.ppc.reset_episode()
        self.velocity.reset(seed)
        self._est: VelocityEstimate | None = None

    def _observe(self, obs: Snapshot) -> None:
        self._est = self.velocity.update(obs.obj_pos_m)
        self.ppc.observe_tcp(obs.tcp_pos_m)

    def _plan_rows(self, chunk: np.ndarray, stale: int, pending: PendingChunk,
                   obs: Snapshot) -> tuple[np.ndarray, dict[str, Any]]:
        live = chunk[stale:]
        T = self.ppc.config.T
        rows_in = pad_rows(live, T)
        J = None
        jac_s = 0.0
        if self.jacobian_fn is not None:
            t0 = time.perf_counter()
            J = np.asarray(self.jacobian_fn(obs.qpos_rad), dtype=float)
            jac_s = time.perf_counter() - t0
        rows = None
        reach_s = 0.0
        if self.reach_fn is not None:
            t0 = time.perf_counter()
            rows = self.reach_fn(obs.qpos_rad)
            reach_s = time.perf_counter() - t0
        est = self._est
        accel = est.accel if (self.use_accel and est.accel is not None) else None
        t0 = time.perf_counter()
        out = self.ppc.correct(
            rows_in, est.v, accel=accel, tcp=obs.tcp_pos_m, obj_pos=obs.obj_pos_m,
            obj_vel=obs.obj_vel_reported_mps if self.sim_velocity_gate else None,
            jacobian=J, v_var=float(est.var), accel_var=float(est.accel_var) if accel is not None else 0.0,
            holding=obs.holding,
            lead_steps=float(obs.tick - pending.issue_tick) if self.latency_lead else 0.0, reach_rows=rows)
        overhead = time.perf_counter() - t0
        trace = json_safe(asdict(self.ppc.trace[-1]))
        extra = {
            "overhead_s": overhead,
            "jacobian_s": jac_s,
            "reach_s": reach_s,
            "reach_cuts": out.reach_cuts,
            "padded_rows": max(0, T - live.shape[0]),
            "v": json_safe(est.v),
            "v_var": float(est.var),
            "accel_var": float(est.accel_var),
            "alpha_cap": T / self.ppc.config.K,
            "active_constraints": list(out.active_constraints),
            "ppc": trace,
        }
        return out.chunk, extra

    def diagnostics(self) -> dict[str, Any]:
        """As the base class, with the PPC trace moved out of ``resets`` into ``ppc_trace``."""
        d = super().diagnostics()
        d["ppc_trace"] = [r.pop("ppc") for r in d["resets"]]
        return d
