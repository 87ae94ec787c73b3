"""The stateful PPC wrapper (SPEC §4): gates -> latch -> confidence -> ``correct``.

It is backbone-agnostic: it takes chunks and signals (target displacement, TCP and
object positions, the simulator's object velocity when there is one), never a
simulator. One :meth:`PPC.correct` call per chunk reset, one :meth:`PPC.observe_tcp`
call per env step. docs/wrapper.md has the derivations and decisions; in short:

1. **Gates** (:mod:`ppc_opt.gates`). Grasp (TCP within ``grasp_radius_m`` of the
   object): bypass and reset the latch. ``nu`` (teleport / jump): bypass; the rejected
   displacement is not a velocity, so the latch and the filter never see it. A
   bypassed reset returns the bare policy's chunk with the bare window.
2. **Latch** (:mod:`ppc_opt.stabilizer`): ``m = 1`` caps ``K_exec`` at ``T // 4``
   (``config.use_latch=False``: never updated, never caps; ``config.beta_out``
   overrides the derived outer rate).
3. **Confidence** (:mod:`ppc_opt.confidence`): the Kalman gain ``K_kal`` is known
   before the measurement; ``lam = config.lam / K_kal`` goes to the correction and the
   filter update is its ``alpha_filter`` hook. With an exact velocity source
   (``v_var = 0``) the gain is 1 and neither is passed: the result is then exactly
   ``ppc_opt.correct(...)`` with the latch's window cap.
4. ``dp`` from the realised TCP (``config.dp_source == "tcp"``): ``(p[t] - p[t-K])/K``
   from the last ``K + 1`` observed TCP positions; until there are that many (the first
   chunk of an episode) the correction takes the mean of the chunk's first K rows.
"""
from __future__ import annotations

import math
import time
import warnings
from collections import deque
from dataclasses import dataclass, fields, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from ppc_opt.confidence import GAIN_FLOOR, AlphaFilter, accel_gain, measurement_variance
from ppc_opt.config import PPCConfig
from ppc_opt.correct import MODES, Correction, Mode, _correct
from ppc_opt.correct import identity as _identity
from ppc_opt.errors import PPCInputError
from ppc_opt.gates import REASON_HOLDING, grasp_gate, nu_gate
from ppc_opt.stabilizer import Latch
from ppc_opt.validation import check_solver, is_real, new_backend, validate_config

if TYPE_CHECKING:
    from solvers import Backend



@dataclass(slots=True)
class ResetTrace:
    """What one chunk reset did (SPEC §4 "Trace"). Units: m/step, s.

    Attributes
    ----------
    index : int
        Reset number within the episode (0-based).
    alpha : float
        Executed pace factor (1 for a bypass).
    k_exec : int
        Execution window (env steps).
    n : int
        Rows returned (``Correction.chunk.shape[0]``).
    v_norm : float
        ``|v|`` as given (m/step, before the V_max cap).
    residual_norm : float
        ``|A*|``, the part of ``v`` left to the path channel (m/step).
    latch_L, latch_C : float
        Inner and outer EMA after this reset (0 with ``config.use_latch=False``).
    latch_m : bool
        Latch output (True: window capped at ``T // 4``).
    rho : float
        Direction trust ``max(0, cos(v_t, v_prev))``; NaN when undefined, bypassed or
        the latch is off.
    tau : bool
        Direction-shift trigger.
    nu : bool
        The sim-consistency / jump gate fired.
    grasp : bool
        The grasp gate fired (latch reset).
    gate_reason : str or None
        ``"grasp"`` (TCP within the grasp radius), ``"holding"`` (the gripper holds the
        object: ``PPC.correct(holding=True)``), ``"nu_teleport"``, ``"nu_jump"``, or a
        grasp gate and a nu_t gate together (``"grasp+nu_..."``, ``"holding+nu_..."``).
    kalman_gain : float
        ``K_kal`` of this reset (0 for a bypass: no measurement).
    accel_gain : float
        Shrinkage applied to the acceleration (:func:`ppc_opt.confidence.accel_gain`;
        1 without an acceleration or with an exact one, 0 when it was dropped as noise).
    lam : float
        Path-effort weight used (``config.lam / K_kal``).
    dp_source : str
        ``"tcp"`` (realised TCP) or ``"chunk"`` (mean of the chunk's first K rows).
    mode : str
        Mode that produced the rows (``Correction.mode_used``; ``"identity"`` etc.).
    status, solver_status : str or None
        ``Correction.status`` and ``Correction.solver_status``.
    iterations : int
        Solver iterations (0 for the closed form).
    solve_time_s : float
        ``Correction.time_s``.
    wall_s : float
        Wall time of the whole :meth:`PPC.correct` call (gates, latch, filter, trace).
    bypass_reason, fallback_reason : str or None
        As reported by the correction.
    time_limit_exceeded : bool
        A QP solve converged past ``config.solver_time_limit_s`` (its solution was
        used; ``Correction.time_limit_exceeded``).
    """

    index: int
    alpha: float
    k_exec: int
    n: int
    v_norm: float
    residual_norm: float
    latch_L: float
    latch_C: float
    latch_m: bool
    rho: float
    tau: bool
    nu: bool
    grasp: bool
    gate_reason: str | None
    kalman_gain: float
    accel_gain: float
    lam: float
    dp_source: str
    mode: str
    status: Any
    solver_status: Any
    iterations: int
    solve_time_s: float
    wall_s: float
    bypass_reason: str | None
    fallback_reason: str | None
    time_limit_exceeded: bool


TRACE_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(ResetTrace))
_new = object.__new__


def _vec3(name: str, x: Any, unit: str) -> tuple[np.ndarray, list[float]]:
    """Validate a 3-vector argument; return it as an array and as Python floats."""
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise PPCInputError(name, f"a (3,) array of float in {unit}", type(x).__name__) from None
    if a.shape != (3,):
        raise PPCInputError(name, f"shape (3,) in {unit}", a.shape)
    t = a.tolist()
    if not (math.isfinite(t[0]) and math.isfinite(t[1]) and math.isfinite(t[2])):
        raise PPCInputError(name, f"finite values in {unit}", t)
    return a, t

class PPC:
    """Stateful Pace-and-Path Correction wrapper around :func:`ppc_opt.correct`.

    Parameters
    ----------
    config : PPCConfig, optional
        All knobs (paper App. D defaults).
    mode : {"closed", "qp", "auto"}
        Correction mode passed to :func:`ppc_opt.correct` (SPEC §1).
    solver : solvers.Backend, optional
        The QP backend instance this object owns (its workspaces and warm starts are
        this object's state). Default: a fresh instance of ``config.backend`` with its
        default options, created at construction for ``qp`` / ``auto``. Two ``PPC``
        objects never share one unless the caller passes the same instance to both.

    Attributes
    ----------
    trace : list of ResetTrace
        One record per :meth:`correct` call since the last :meth:`reset_episode`.
    latch : ppc_opt.stabilizer.Latch
    alpha_filter : ppc_opt.confidence.AlphaFilter
    solver : solvers.Backend or None
        The backend instance (None for ``mode="closed"`` without one given).

    Examples
    --------
    >>> ppc = PPC(PPCConfig(), mode="closed")
    >>> ppc.reset_episode()
    >>> for t in range(200):                                   # doctest: +SKIP
    ...     ppc.observe_tcp(obs_tcp)                           # every env step
    ...     if need_new_chunk:
    ...         out = ppc.correct(chunk, v, tcp=obs_tcp, obj_pos=obj, obj_vel=obj_vel_sim)
    ...         queue = list(out.chunk)                        # execute out.k_exec rows
    """

    def __init__(self, config: PPCConfig | None = None, mode: Mode = "auto", *,
                 solver: Backend | None = None) -> None:
        cfg = PPCConfig() if config is None else config
        if not isinstance(cfg, PPCConfig):
            raise PPCInputError("config", "a PPCConfig", type(cfg).__name__)
        if mode not in MODES:
            raise PPCInputError("mode", "one of 'closed', 'qp', 'auto'", repr(mode))
        validate_config(cfg)
        if not (cfg.grasp_radius_m >= 0.0 and math.isfinite(cfg.grasp_radius_m)):
            raise PPCInputError("config.grasp_radius_m", "a finite radius >= 0 (m)", cfg.grasp_radius_m)
        if not cfg.jump_threshold_m > 0.0:
            raise PPCInputError("config.jump_threshold_m", "a bound > 0 (m per step)", cfg.jump_threshold_m)
        if not (cfg.kalman_q >= 0.0 and math.isfinite(cfg.kalman_q)):
            raise PPCInputError("config.kalman_q", "a finite variance >= 0 (alpha units^2)", cfg.kalman_q)
        if not 0.0 <= cfg.kalman_beta_revert <= 1.0:
            raise PPCInputError("config.kalman_beta_revert", "a rate in [0, 1]", cfg.kalman_beta_revert)
        self.config = cfg
        self.mode: Mode = mode
        if solver is not None:
            self.solver: Backend | None = check_solver(solver, cfg)
        else:
            self.solver = None if mode == "closed" else new_backend(cfg.backend)
        self.latch = Latch(cfg.beta_in, cfg.K, cfg.T, sticky=cfg.latch_sticky, beta_out=cfg.beta_out)
        self.alpha_filter = AlphaFilter(cfg.kalman_q, cfg.kalman_beta_revert)
        self._use_tcp_dp = cfg.dp_source == "tcp"
        self._tcp_hist: deque[list[float]] = deque(maxlen=cfg.K + 1)
        self._tcp_last: list[float] | None = None  # a copy: callers may reuse their buffer
        # Object position the nu gate's displacement is measured from (nu_baseline
        # "chunk": the previous reset's; "episode": the episode's first reset's).
        self._nu_ref: list[float] | None = None
        self.trace: list[ResetTrace] = []

    # ------------------------------------------------------------------ state

    def reset_episode(self) -> None:
        """Clear the latch, the filter, the TCP history and the trace (new episode).

        Also cold-starts this object's QP backend (its workspaces and warm starts): an
        episode's corrections then do not depend on the problems solved before it, so
        an evaluation's results do not depend on which worker process ran which
        episodes. Other ``PPC`` objects' backends are not touched.
        """
        if self.solver is not None:
            self.solver.reset()
        self.latch.reset()
        self.alpha_filter.reset()
        self._tcp_hist.clear()
        self._tcp_last = None
        self._nu_ref = None
        self.trace = []

    def observe_tcp(self, p_tcp: Any) -> None:
        """Record the realised TCP position (3,) in m; call once per env step.

        At a reset tick call it before :meth:`correct`, so that ``dp`` ends at the
        current position.
        """
        t = _vec3("p_tcp", p_tcp, "m")[1]
        self._tcp_hist.append(t)
        self._tcp_last = t

    def realised_dp(self) -> np.ndarray | None:
        """``(p[t] - p[t-K]) / K`` (m/step) from the observed TCP; None until K+1 samples."""
        h = self._tcp_hist
        if len(h) < self.config.K + 1:
            return None
        new, old, K = h[-1], h[0], self.config.K
        return np.array([(new[0] - old[0]) / K, (new[1] - old[1]) / K, (new[2] - old[2]) / K])

    # -------------------------------------------------------------- per reset

    def correct(self, chunk: np.ndarray, v: Any, *, accel: Any = None, tcp: Any = None,
                obj_pos: Any = None, obj_vel: Any = None, q: Any = None,
                jacobian: Any = None, v_var: float = 0.0, accel_var: float = 0.0, holding: bool = False,
                lead_steps: float = 0.0, reach_rows: Any = None) -> Correction:
        """Correct one chunk at a chunk reset.

        Parameters
        ----------
        chunk : (T_policy, 7) array
            The policy's chunk (m/step, rad/step, gripper); ``T_policy >= config.T``.
        v : (3,) array
            Target displacement over the last env step (m/step), world frame.
        accel : (3,) array, optional
            Target acceleration (m/step^2).
        tcp : (3,) array, optional
            Current TCP position (m) for the grasp gate and the workspace constraint;
            default: the latest :meth:`observe_tcp` sample (None if there is none).
        obj_pos : (3,) array, optional
            Object position (m); enables the grasp gate (needs a TCP position).
        obj_vel : (3,) array, optional
            Simulator-reported object linear velocity over the same step as ``v``;
            None outside simulation (the nu gate is then a jump detector). With
            ``config.nu_baseline`` ``"chunk"`` / ``"episode"`` the gate holds it against
            the object's displacement since the previous reset / the episode's first
            reset, which needs ``obj_pos`` at every reset.
        q : (n_joints,) array, optional
            Deprecated and unused: the correction takes no joint state. Pass
            ``jacobian`` (computed by the caller at its joint state) to enable the
            joint-velocity constraint. Giving ``q`` warns (``DeprecationWarning``);
            it will be removed.
        jacobian : (3, n_joints) array, optional
            TCP position Jacobian at ``q`` for the joint-velocity constraint.
        v_var : float
            Per-axis variance of ``v`` from the velocity source, (m/step)^2; 0 for the
            oracle (filter gain 1).
        accel_var : float
            Per-axis variance of ``accel``, (m/step^2)^2; the acceleration is shrunk by
            its signal-to-noise ratio (:func:`ppc_opt.confidence.accel_gain`). 0 (an
            exact acceleration) passes it unchanged.
        holding : bool
            The gripper holds the object (the robot's own grasp detector). Fires the
            grasp gate whatever the TCP-object distance: a held object moves with the
            hand, and its motion is not the target's (docs/wrapper.md).
        lead_steps : float
            Env steps between the chunk's observation and the start of its execution
            (inference latency); the correction leads the target by as much.
        reach_rows : (A (m, 3), b (m,)), optional
            Reachability rows ``A p <= b`` on every executed TCP waypoint, built by the
            caller at the current joint state (:func:`ppc_opt.correct`); switches the
            ``reachability`` constraint on in qp/auto. Needs a TCP position.

        Returns
        -------
        Correction
            As :func:`ppc_opt.correct`; ``.chunk`` holds the ``k_exec`` rows to execute.
        """
        t0 = time.perf_counter()
        cfg = self.config
        if q is not None:
            warnings.warn("PPC.correct(q=...): q is not used (the correction takes no joint state); pass "
                          "jacobian= for the joint-velocity constraint. q will be removed.",
                          DeprecationWarning, stacklevel=2)
        _, vt = _vec3("v", v, "m/step")
        if not (is_real(v_var) and v_var >= 0.0 and not math.isnan(v_var)):
            raise PPCInputError("v_var", "a per-axis variance >= 0 in (m/step)^2", repr(v_var))
        if not (is_real(accel_var) and accel_var >= 0.0 and math.isfinite(accel_var)):
            raise PPCInputError("accel_var", "a finite per-axis variance >= 0 in (m/step^2)^2", repr(accel_var))
        v_var, accel_var = float(v_var), float(accel_var)  # NumPy scalars (float32 ...) included
        a_gain = 1.0
        if accel is not None and accel_var > 0.0:
            a_arr, at = _vec3("accel", accel, "m/step^2")
            a_gain = accel_gain(at[0] * at[0] + at[1] * at[1] + at[2] * at[2], float(accel_var))
            accel = None if a_gain == 0.0 else a_arr * a_gain
        if tcp is None:
            tcp_t = self._tcp_last
            tcp = None if tcp_t is None else np.array(tcp_t)
        else:
            tcp, tcp_t = _vec3("tcp", tcp, "m")

        grasp = nu = False
        gate_reason = None
        obj_t = None
        if obj_pos is not None:
            if tcp_t is None:
                raise PPCInputError("tcp", "the current TCP position (3,) in m (or observe_tcp() "
                                    "before correct()) when obj_pos is given for the grasp gate")
            obj_t = _vec3("obj_pos", obj_pos, "m")[1]
            grasp, gate_reason = grasp_gate(tcp_t, obj_t, cfg.grasp_radius_m)
        if holding and not grasp:
            grasp, gate_reason = True, REASON_HOLDING
        ov = None if obj_vel is None else _vec3("obj_vel", obj_vel, "m/s")[1]
        disp = None
        nu_base = cfg.nu_baseline
        if nu_base != "step" and ov is not None:
            if obj_t is None:
                raise PPCInputError("obj_pos", f"the object position (3,) in m at every reset: config.nu_baseline="
                                    f"{nu_base!r} holds obj_vel against the object's displacement since the "
                                    f"{'previous reset' if nu_base == 'chunk' else 'episode start'}")
            ref = self._nu_ref
            # No earlier reset (the first of the episode): no displacement yet.
            disp = [0.0, 0.0, 0.0] if ref is None else [obj_t[0] - ref[0], obj_t[1] - ref[1], obj_t[2] - ref[2]]
        nu, nu_reason = nu_gate(vt, ov, cfg.jump_threshold_m, displacement=disp)
        if nu:
            assert nu_reason is not None                         # nu_gate names why it fired
            gate_reason = nu_reason if gate_reason is None else gate_reason + "+" + nu_reason

        latch = self.latch
        filt = self.alpha_filter
        dp = self.realised_dp() if self._use_tcp_dp else None
        dp_source = "chunk" if dp is None else "tcp"
        # A call that raises (the chunk or a constraint input is checked inside
        # ``correct``) leaves the latch and the filter as they were.
        snapshot = latch.snapshot(), filt.snapshot()
        try:
            if grasp or nu:
                if grasp:
                    latch.reset()
                filt.predict(math.inf)  # a reset without a measurement
                rho, tau, lam = math.nan, False, cfg.lam
                if self.mode == "closed":
                    out = _identity(chunk, cfg, kexec_cap=None, reason=gate_reason)
                else:
                    # qp/auto: the bare chunk, unless it breaks an enabled constraint
                    # (then the closest chunk that does not; SPEC §5 "never unsafe").
                    out = _correct(chunk, np.zeros(3), mode=self.mode, dp=dp, tcp=tcp, jacobian=jacobian,
                                   config=cfg, solver=self.solver, reach_rows=reach_rows)
                    out = replace(out, bypass_reason=gate_reason)
            else:
                if cfg.use_latch:
                    m = latch.update(vt)
                    rho, tau = latch.rho, latch.tau
                else:
                    m, rho, tau = False, math.nan, False
                if v_var == 0.0:
                    R = 0.0
                else:
                    if dp is None:
                        dp = _chunk_dp(chunk, cfg.K)
                    R = measurement_variance(float(v_var), float(dp @ dp))
                gain = filt.predict(R)
                if gain == 1.0:
                    lam, lam_arg, hook = cfg.lam, None, None
                else:
                    lam = lam_arg = cfg.lam / max(gain, GAIN_FLOOR)
                    hook = filt.update
                out = _correct(
                    chunk, v, mode=self.mode, accel=accel, dp=dp, tcp=tcp, jacobian=jacobian,
                    config=cfg, lam=lam_arg, kexec_cap=latch.cap if m else None, alpha_filter=hook,
                    lead_steps=lead_steps, solver=self.solver, reach_rows=reach_rows)
                if not filt.measured:
                    # Gain 1 (the filter output is the measurement itself), or a path of
                    # ``correct`` that did not call the hook (zero target motion): the
                    # executed alpha is the reset's measurement.
                    filt.update(out.alpha)
        except Exception:
            latch.restore(snapshot[0])
            filt.restore(snapshot[1])
            raise
        if nu_base != "step" and obj_t is not None and (nu_base == "chunk" or self._nu_ref is None):
            self._nu_ref = obj_t

        res = out.residual
        # Every field by name. Attribute stores on a fresh slots instance: a keyword call
        # of the 27-field class costs ~2.5 us more (CPython packs the keywords into a
        # dict); test_trace_fields_are_all_set checks that none is left out.
        tr = _new(ResetTrace)
        tr.index = len(self.trace)
        tr.alpha = out.alpha
        tr.k_exec = out.k_exec
        tr.n = out.chunk.shape[0]
        tr.v_norm = math.sqrt(vt[0] * vt[0] + vt[1] * vt[1] + vt[2] * vt[2])
        tr.residual_norm = math.sqrt(float(res @ res))
        tr.latch_L = latch.L
        tr.latch_C = latch.C
        tr.latch_m = latch.m
        tr.rho = rho
        tr.tau = tau
        tr.nu = nu
        tr.grasp = grasp
        tr.gate_reason = gate_reason
        tr.kalman_gain = filt.gain
        tr.accel_gain = a_gain
        tr.lam = lam
        tr.dp_source = dp_source
        tr.mode = out.mode_used
        tr.status = out.status
        tr.solver_status = out.solver_status
        tr.iterations = out.iterations
        tr.solve_time_s = out.time_s
        tr.bypass_reason = out.bypass_reason
        tr.fallback_reason = out.fallback_reason
        tr.time_limit_exceeded = out.time_limit_exceeded
        tr.wall_s = time.perf_counter() - t0
        self.trace.append(tr)
        return out

    # ---------------------------------------------------------------- analysis

    def trace_arrays(self) -> dict[str, np.ndarray]:
        """The trace as one array per :class:`ResetTrace` field (length = resets).

        Numeric and boolean fields get numeric/bool dtypes; text fields are object arrays.
        """
        tr = self.trace
        out: dict[str, np.ndarray] = {}
        for name in TRACE_FIELDS:
            col = [getattr(r, name) for r in tr]
            if col and all(isinstance(c, bool) for c in col):
                out[name] = np.array(col, dtype=bool)
            elif col and all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in col):
                out[name] = np.array(col, dtype=float if any(isinstance(c, float) for c in col) else np.int64)
            else:
                out[name] = np.array(col, dtype=object)
        return out


def _chunk_dp(chunk: Any, K: int) -> np.ndarray:
    """Mean of the chunk's first K xyz rows (m/step): ``correct``'s default ``dp`` (SPEC §3)."""
    c = np.asarray(chunk, dtype=float)
    if c.ndim != 2 or c.shape[0] < K or c.shape[1] != 7:
        raise PPCInputError("chunk", f"shape (T_policy >= {K}, 7) in (m/step, rad/step, gripper)", c.shape)
    return c[:K, :3].mean(axis=0)
