"""Configuration of the Pace-and-Path Correction operator (SPEC §2-§5, paper App. D)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

SecondOrder = Literal["exact", "paper", "off"]
PathProfile = Literal["optimal", "linear"]
DpSource = Literal["tcp", "chunk"]
NuBaseline = Literal["step", "chunk", "episode"]

#: Constraint names understood by the QP (SPEC §5).
CONSTRAINT_NAMES: tuple[str, ...] = ("pace_floor", "chunk_budget", "vmax", "workspace", "joint_velocity",
                                     "reachability")

#: xArm6 joint velocity limits (rad/s, SPEC §6).
XARM6_QDOT_MAX_RADPS: tuple[float, ...] = (3.14, 3.14, 3.14, 3.14, 3.14, 3.14)


@dataclass(frozen=True)
class PPCConfig:
    """All knobs of the operator. Defaults are the paper's (App. D).

    Chunk geometry
        T : steps of the policy chunk that enter the wrapper (rows beyond are unused).
        K : floor of the execution window ``K_exec`` (env steps).
        H_eff : ceiling of the execution window (env steps).
    Cost
        lam : path-effort weight lambda (dimensionless); 1 gives the Fibonacci profile.
        second_order : ``"exact"`` (true optimum of the acceleration-aware cost, SPEC §2),
            ``"paper"`` (the paper's printed formulas, for reproduction), ``"off"``.
            Both ``"exact"`` and ``"paper"`` take a latency lead (docs/derivation.md).
        lucas_branch : False removes only the path channel's response to the target
            acceleration perpendicular to the plan (the paper's Lucas branch
            ``Lambda_k(n) B*``; in ``"exact"`` its exact counterpart
            ``(g2 + 2L g1 + L^2 g0)[k] a_perp/2``), keeping the second-order pace
            (alpha and the window walk) and, in ``"exact"``, the parallel path term.
            Needs ``second_order`` ``"exact"`` or ``"paper"`` (paper's "Lucas branch
            removed" ablation; docs/derivation.md).
    Units
        dt_s : control period (s). Displacements everywhere are metres per env step.
        v_max_mps : TCP/target speed bound (m/s); the target signal is capped to
            ``v_max_mps * dt_s`` per step and the ``vmax`` constraint uses it too.
    Realised motion
        dp_source : ``"tcp"`` (realised TCP motion over the last K steps, paper App. D)
            or ``"chunk"`` (mean of the chunk's first K xyz rows).
    Structural ablations (paper Table 2; all True/"optimal" = full PPC)
        alpha_cos_theta : False drops the cos-theta projection: alpha = 1 + |v|/|dp|.
        use_alpha : False fixes alpha = 1 (no pace channel).
        path_profile : ``"optimal"`` (Fibonacci / cosh, the exact optimum) or ``"linear"``.
        delta_perp_projection : False feeds the full v (not its perpendicular part) to
            the path channel.
        use_delta : False sets every delta to zero (no path channel).
        These switches, ``lucas_branch`` and ``second_order="paper"`` shape the closed
        form only: the QP always optimises the exact cost (``alpha_fixed`` alone reaches
        it, as a pinned alpha). Run them with mode ``closed`` (``ppc_closed``, as the
        paper's ablations do): in ``auto`` a reset whose switched closed form meets every
        constraint returns it, and one that needs the QP returns the exact optimum.
        alpha_fixed : None (default: the dynamic alpha of the pace law, SPEC §2) or a
            fixed pace factor (dimensionless, in ``[1, T/K]``) executed at every
            corrected reset instead: no pace law, no window walk, no confidence
            filter on alpha; the window is ``K_exec(alpha_fixed)`` (latch cap still
            applies). The closed form's path channel stays the one of the dynamic
            pace for that window (only the compression factor is replaced); the QP
            (qp, auto when it solves) pins alpha and optimises the path at it. Zero
            target motion and a chunk that plans no translation keep alpha = 1
            (paper Fig. 5b "fixed alpha" study; docs/derivation.md).
    Constraints (SPEC §5)
        constraints : ``"default"`` or a tuple of names from ``CONSTRAINT_NAMES``.
            ``"default"``: pace_floor, chunk_budget, vmax always; workspace when a TCP
            position is given; joint_velocity when a Jacobian is given; reachability
            when reachability rows (``reach_rows``, built by the caller) are given.
        workspace_lo_m, workspace_hi_m : workspace box corners (m, world frame).
        qdot_max_radps : joint velocity limits (rad/s), one per Jacobian column.
        backend : QP backend name (``solvers`` registry).
        solver_time_limit_s : per-solve time limit (s), or None for none. A solve the
            limit stops without a solution falls back to the projected closed form; one
            that converged past it is kept and flagged (``time_limit_exceeded``). How each
            backend enforces it: docs/solvers.md (DAQP reads its clock every 32
            iterations, and PPC problems take 1-20). The CVXPY reference backend needs
            tens of ms: ``correct`` warns below its ``min_time_limit_s``; give it None.
    Stateful wrapper (SPEC §4)
        beta_in : inner EMA rate of the latch (the single free knob).
        beta_out : None (default: derived, ``1 - 2^(-K/T)``) or the outer EMA rate of
            the latch in (0, 1) (paper Fig. 5a "beta_out sweep"). ``L_th = R_TH``
            stay derived from ``beta_in``.
        use_latch : False disables the 2-EMA latch: it is never updated (no direction
            memory, ``L = C = 0``, ``m = 0``, trace ``rho`` NaN) and ``K_exec`` is never
            capped at ``T // 4`` (paper "latch off" ablation).
        latch_sticky : ``"prior"`` (default: the sticky factor counts only triggers
            before the current one, so an isolated trigger latches exactly two resets as
            the paper's calibration intends) or ``"paper"`` (the printed formula, which
            holds an isolated trigger for four resets at the defaults; docs/wrapper.md).
        grasp_radius_m : TCP-object distance below which the wrapper bypasses.
        kalman_q : process noise Q of the scalar Kalman filter on alpha.
        kalman_beta_revert : mean reversion of that filter (0: random walk).
        jump_threshold_m : one-step target displacement treated as a jump by the
            nu_t gate when no simulator velocity is available (m per step).
        nu_baseline : the observed displacement the nu_t gate holds against a
            simulator velocity of exactly zero: ``"step"`` (default: ``v``, the one-step
            finite difference), ``"chunk"`` (object displacement since the previous
            chunk reset) or ``"episode"`` (since the episode's first reset). The last
            two need ``obj_pos`` at every reset; the jump detector (no simulator
            velocity) stays one-step. docs/wrapper.md "nu_t displacement baseline".
    """

    T: int = 16
    K: int = 2
    H_eff: int = 10
    lam: float = 1.0
    second_order: SecondOrder = "exact"
    dt_s: float = 0.05
    v_max_mps: float = 1.0
    dp_source: DpSource = "tcp"
    alpha_cos_theta: bool = True
    use_alpha: bool = True
    path_profile: PathProfile = "optimal"
    delta_perp_projection: bool = True
    use_delta: bool = True
    alpha_fixed: float | None = None
    lucas_branch: bool = True
    constraints: str | tuple[str, ...] = "default"
    workspace_lo_m: tuple[float, float, float] = (-0.4, -0.4, 0.0)
    workspace_hi_m: tuple[float, float, float] = (0.4, 0.4, 0.3)
    qdot_max_radps: tuple[float, ...] = XARM6_QDOT_MAX_RADPS
    backend: str = "daqp"
    solver_time_limit_s: float | None = 1e-3
    beta_in: float = 0.3
    latch_sticky: Literal["prior", "paper"] = "prior"
    beta_out: float | None = None
    use_latch: bool = True
    grasp_radius_m: float = 0.03
    kalman_q: float = 1.8
    kalman_beta_revert: float = 0.0
    jump_threshold_m: float = 0.05
    nu_baseline: NuBaseline = "step"
