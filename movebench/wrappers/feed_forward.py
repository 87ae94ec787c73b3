"""Naive feed-forward: move the bare chunk's path with the target (issue 11's baseline).

The first thing an engineer would try before PPC: execute the open-loop window
(``horizon = 10`` rows, :mod:`movebench.wrappers.open_loop`) and add to every row's
translation the target's displacement over the time that row executes, with no pace
change and no optimisation. With the target's offset since the chunk's observation
``w(s) = s v + s^2 a / 2`` (``v`` m/step, ``a`` m/step^2, ``s`` env steps; the same
target model as PPC's cost, docs/derivation.md) and the latency lead ``L`` (ticks from
the observation to the start of execution, as :mod:`movebench.wrappers.ppc_adapter`
passes PPC), the executed waypoint after row ``j`` is moved by ``w(L + j + 1)``::

    row k += v + (2 (L + k) + 1) a / 2                  k >= 1
    row 0 += (L + 1) v + (L + 1)^2 a / 2                catch_up=True (default)
    row 0 += v + (2 L + 1) a / 2                        catch_up=False

``catch_up=True`` also makes up, in row 0, the target's displacement during the delay
``w(L)``: the waypoints then sit exactly on PPC's lead targets ``w_{j+L}``, i.e. this is
PPC's cost solved with the pace fixed at ``alpha = 1`` and no smoothing (``lam -> 0``):
zero residual, all the motion in the path, nothing spread. ``catch_up=False`` adds only
each row's own displacement (the lag ``w(L)`` stays). Without a lead (``L = 0``) the two
are the same. A zero velocity (and no acceleration) leaves the rows bit for bit.

Fair comparison with PPC: the same velocity source (``v``, and ``accel`` when the source
has one and ``use_accel``, shrunk by its confidence as PPC shrinks it,
:func:`ppc_opt.confidence.accel_gain`; ``config.second_order = "off"`` also drops it), ``v`` capped
at ``config.v_max_mps * dt`` as inside :func:`ppc_opt.correct`, the same lead, and with
``gates=True`` the same bypass gates as :class:`ppc_opt.PPC` (``ppc_opt.gates``: the
grasp radius and the robot's grasp detector ``Snapshot.holding`` -- a held object moves
with the hand, and feeding its motion forward would chase the hand's own motion -- and
the nu_t teleport/jump gate); a gated reset executes the bare rows.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from movebench.jsonsafe import json_safe
from movebench.policies.base import ChunkPolicy, Snapshot
from movebench.wrappers.base import OPEN_GRIPPER, PlanWrapper
from movebench.wrappers.latency import DEFAULT_DELAY_STEPS, DEFAULT_TIMING, PendingChunk
from movebench.wrappers.open_loop import HORIZON_CAP
from movebench.wrappers.velocity import OracleVelocity, VelocityEstimate, VelocitySource
from ppc_opt import PPCConfig
from ppc_opt.confidence import accel_gain
from ppc_opt.gates import REASON_HOLDING, grasp_gate, nu_gate


def feed_forward_offsets(n: int, v: np.ndarray, accel: np.ndarray | None = None, lead_steps: float = 0.0,
                         catch_up: bool = True) -> np.ndarray:
    """Translation added to each of ``n`` rows, ``(n, 3)`` m/step (module docstring).

    Parameters
    ----------
    n : int
        Rows (env steps).
    v : (3,) array
        Target displacement per env step (m/step).
    accel : (3,) array, optional
        Target acceleration (m/step^2).
    lead_steps : float
        ``L >= 0``: env steps from the chunk's observation to its first executed row.
    catch_up : bool
        Add the displacement during the lead ``w(L)`` to row 0.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ValueError(f"n: expected an int >= 0 (rows), got {n!r}")
    v = np.asarray(v, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"v: expected a finite (3,) displacement in m/step, got {v!r}")
    L = float(lead_steps)
    if not (math.isfinite(L) and L >= 0.0):
        raise ValueError(f"lead_steps: expected a finite number >= 0 (env steps), got {lead_steps!r}")
    out = np.repeat(v[None, :], n, axis=0)
    if catch_up and n:
        out[0] += L * v
    if accel is not None:
        a = np.asarray(accel, dtype=float)
        if a.shape != (3,) or not np.all(np.isfinite(a)):
            raise ValueError(f"accel: expected a finite (3,) acceleration in m/step^2, got {accel!r}")
        k = np.arange(n, dtype=float)
        out += ((2.0 * (L + k) + 1.0) * 0.5)[:, None] * a[None, :]
        if catch_up and n:
            out[0] += (L * L * 0.5) * a
    return out


class FeedForwardWrapper(PlanWrapper):
    """Open-loop window plus the target's displacement on every row (module docstring).

    Parameters
    ----------
    policy : ChunkPolicy
    velocity : VelocitySource, optional
        As for PPC (:mod:`movebench.wrappers.velocity`); None: ``OracleVelocity()``.
    horizon : int
        Rows executed per chunk (the open-loop horizon, 10).
    config : PPCConfig, optional
        Where the shared settings come from: ``v_max_mps``, ``dt_s``, ``grasp_radius_m``,
        ``jump_threshold_m``, ``second_order`` (the PPC wrappers' configuration).
    use_accel : bool
        Add the acceleration term when the source has an estimate.
    latency_lead : bool
        Count the target's motion from the chunk's observation (PPC's ``lead_steps``).
    catch_up : bool
        Row 0 also makes up the displacement during the lead.
    gates : bool
        PPC's grasp/holding and nu_t gates bypass the feed-forward (bare rows).
    sim_velocity_gate : bool
        nu_t reads the simulator-reported velocity (else the jump detector), as PPC.
    delay_steps : int
        Inference latency (env steps).
    """

    name = "feed_forward"

    def __init__(self, policy: ChunkPolicy, velocity: VelocitySource | None = None, *,
                 horizon: int = HORIZON_CAP, config: PPCConfig | None = None, use_accel: bool = True,
                 latency_lead: bool = True, catch_up: bool = True, gates: bool = True,
                 sim_velocity_gate: bool = True, delay_steps: int = DEFAULT_DELAY_STEPS,
                 timing: str = DEFAULT_TIMING, initial_gripper: float = OPEN_GRIPPER) -> None:
        super().__init__(policy, delay_steps=delay_steps, timing=timing, initial_gripper=initial_gripper)
        if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
            raise ValueError(f"horizon: expected an int >= 1 (env steps per chunk), got {horizon!r}")
        velocity = OracleVelocity() if velocity is None else velocity
        if not (callable(getattr(velocity, "update", None)) and callable(getattr(velocity, "reset", None))):
            raise ValueError("velocity: expected a velocity source with reset(seed) and update(obj_pos_m)")
        cfg = PPCConfig() if config is None else config
        if not isinstance(cfg, PPCConfig):
            raise ValueError(f"config: expected a ppc_opt.PPCConfig or None, got {type(cfg).__name__}")
        if cfg.nu_baseline != "step":
            # Its nu_t gate is the one-step reading; another baseline would gate different
            # resets than PPC's under the same config.
            raise ValueError(f"config.nu_baseline: feed_forward gates on the one-step displacement ('step'), "
                             f"got {cfg.nu_baseline!r}")
        self.horizon = min(int(horizon), self.chunk_size)
        self.velocity = velocity
        self.v_cap = float(cfg.v_max_mps) * float(cfg.dt_s)
        self.grasp_radius_m = float(cfg.grasp_radius_m)
        self.jump_threshold_m = float(cfg.jump_threshold_m)
        self.use_accel = bool(use_accel) and cfg.second_order != "off"
        self.latency_lead = bool(latency_lead)
        self.catch_up = bool(catch_up)
        self.gates = bool(gates)
        self.sim_velocity_gate = bool(sim_velocity_gate)

    def config(self) -> dict[str, Any]:
        vconfig = getattr(self.velocity, "config", None)
        vcfg = vconfig() if callable(vconfig) else {"source": type(self.velocity).__name__}
        return {**super().config(), "horizon": self.horizon, "velocity": vcfg, "v_cap_m_per_step": self.v_cap,
                "use_accel": self.use_accel, "latency_lead": self.latency_lead, "catch_up": self.catch_up,
                "gates": self.gates, "grasp_radius_m": self.grasp_radius_m,
                "jump_threshold_m": self.jump_threshold_m, "sim_velocity_gate": self.sim_velocity_gate}

    def _reset_state(self, seed: int | None) -> None:
        super()._reset_state(seed)
        self.velocity.reset(seed)
        self._est: VelocityEstimate | None = None

    def _observe(self, obs: Snapshot) -> None:
        self._est = self.velocity.update(obs.obj_pos_m)

    def _gate(self, v: np.ndarray, obs: Snapshot) -> str | None:
        """The reason PPC would bypass this reset (grasp, holding, nu), or None."""
        if not self.gates:
            return None
        _, reason = grasp_gate(obs.tcp_pos_m.tolist(), obs.obj_pos_m.tolist(), self.grasp_radius_m)
        if reason is None and obs.holding:
            reason = REASON_HOLDING
        reported = obs.obj_vel_reported_mps.tolist() if self.sim_velocity_gate else None
        _, nu = nu_gate(v.tolist(), reported, self.jump_threshold_m)
        if nu is not None:
            reason = nu if reason is None else f"{reason}+{nu}"
        return reason

    def _plan_rows(self, chunk: np.ndarray, stale: int, pending: PendingChunk,
                   obs: Snapshot) -> tuple[np.ndarray, dict[str, Any]]:
        rows = np.array(chunk[stale:stale + self.horizon], dtype=float)
        est = self._est
        assert est is not None  # _observe ran this tick
        v = np.asarray(est.v, dtype=float)
        reason = self._gate(v, obs)
        nv = float(np.linalg.norm(v))
        if nv > self.v_cap:  # as ppc_opt.correct: the direction is kept
            v = v * (self.v_cap / nv)
        a = est.accel if (self.use_accel and est.accel is not None) else None
        if a is not None and est.accel_var > 0.0:  # the same shrinkage as PPC's (ppc_opt.confidence)
            a_arr = np.asarray(a, dtype=float)
            g = accel_gain(float(a_arr @ a_arr), float(est.accel_var))
            a = None if g == 0.0 else a_arr * g
        lead = float(obs.tick - pending.issue_tick) if self.latency_lead else 0.0
        moving = bool(np.any(v != 0.0)) or (a is not None and bool(np.any(np.asarray(a) != 0.0)))
        if reason is None and moving:
            rows[:, :3] += feed_forward_offsets(rows.shape[0], v, a, lead, self.catch_up)
        return rows, {"v": json_safe(v), "accel": None if a is None else json_safe(a), "lead_steps": lead,
                      "gate_reason": reason, "fed_forward": reason is None and moving}
