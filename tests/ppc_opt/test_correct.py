"""The public operator ``correct`` / ``identity`` (SPEC §1-§5)."""
from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_closed_form import lstsq_optimum

import ppc_opt
import solvers
from ppc_opt.closed_form import cosh_profile, k_exec, solve_closed
from ppc_opt.config import PPCConfig
from ppc_opt.correct import Correction, _correct, correct, identity
from ppc_opt.errors import PPCInputError
from ppc_opt.problem import FEAS_TOL, check_constraints
from ppc_opt.warp import warp_chunk

MODES = ("closed", "qp", "auto")
BACKENDS = solvers.installed()


def policy_chunk(seed: int = 0, T_policy: int = 20) -> np.ndarray:
    rng = np.random.default_rng(seed)
    chunk = np.empty((T_policy, 7))
    chunk[:, :3] = np.array([0.008, 0.002, -0.001]) + rng.normal(0.0, 0.001, (T_policy, 3))
    chunk[:, 3:6] = rng.normal(0.0, 0.02, (T_policy, 3))
    chunk[:, 6] = np.r_[np.ones(T_policy // 2), np.zeros(T_policy - T_policy // 2)]
    return chunk


def test_public_exports():
    assert ppc_opt.correct is correct
    assert ppc_opt.Correction is Correction
    assert dataclasses.is_dataclass(Correction) and Correction.__dataclass_params__.frozen
    assert hasattr(Correction, "__slots__")


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("accel", [None, np.zeros(3)])
def test_static_target_returns_the_input_rows_bit_for_bit(mode, accel):
    chunk = policy_chunk(1)
    chunk[0, 0] = -0.0
    chunk[2, 4] = 5e-324                                     # subnormal
    tcp = np.array([0.0, 0.0, 0.1])
    c = correct(chunk, np.zeros(3), accel=accel, mode=mode, tcp=tcp)
    assert c.mode_used == "identity" and c.alpha == 1.0 and c.k_exec == 10
    assert c.chunk.tobytes() == chunk[:10].tobytes()
    assert not np.shares_memory(c.chunk, chunk)
    assert not c.deltas.any() and c.status == "ok"


@pytest.mark.parametrize("mode", ["qp", "auto"])
def test_static_target_with_an_unsafe_input_chunk_is_made_safe(mode):
    # SPEC §5: qp/auto never return a chunk that breaks an enabled constraint, even
    # when the policy's own chunk does and the target is at rest.
    chunk = policy_chunk(1)
    chunk[3, 0] = 0.2                                        # 4 m/s step: violates vmax
    c = correct(chunk, np.zeros(3), mode=mode)
    assert "vmax" in c.fallback_reason and c.status in ("ok", "projected")
    cap = PPCConfig().v_max_mps * PPCConfig().dt_s
    assert np.all(np.abs(c.chunk[:, :3]) <= cap + 1e-9)
    assert c.alpha == 1.0
    # Rotation and gripper are the policy's; only the offending translation changed.
    np.testing.assert_array_equal(c.chunk[:, 3:], chunk[: c.k_exec, 3:])
    assert np.abs(c.chunk[:, :3] - chunk[: c.k_exec, :3]).max() > 0.1
    closed = correct(chunk, np.zeros(3), mode="closed")     # closed enforces nothing
    assert closed.chunk.tobytes() == chunk[:10].tobytes()


@pytest.mark.parametrize("mode", MODES)
def test_holding_still_is_valid_and_the_path_absorbs_v(mode):
    chunk = policy_chunk(2)
    chunk[:, :3] = 0.0                                       # |dp| = 0: gripper closing in place
    v = np.array([0.003, -0.002, 0.001])
    c = correct(chunk, v, mode=mode)
    assert c.alpha == 1.0 and c.k_exec == 10
    expected = np.outer(cosh_profile(10, 1.0), v)            # all of v, not only a perpendicular part
    np.testing.assert_allclose(c.deltas, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(c.chunk[:, :3], expected, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(c.chunk[:, 3:], chunk[:10, 3:])
    np.testing.assert_allclose(c.residual, v, rtol=0, atol=0)


def test_closed_mode_is_the_closed_form_applied_to_the_chunk():
    chunk = policy_chunk(3)
    v = np.array([0.004, 0.003, 0.0])
    a = np.array([0.0002, 0.0, 0.0001])
    cfg = PPCConfig()
    c = correct(chunk, v, accel=a, config=cfg)
    dp = chunk[:2, :3].mean(axis=0)
    cf = solve_closed(dp, v, a, cfg)
    assert c.alpha == cf.alpha and c.k_exec == cf.n and c.mode_used == "closed"
    np.testing.assert_array_equal(c.deltas, cf.deltas)
    np.testing.assert_array_equal(c.chunk, warp_chunk(chunk, cf.alpha, cf.n, cf.deltas, 16))
    np.testing.assert_array_equal(c.dp, dp)
    assert c.time_s > 0 and c.iterations == 0 and c.solver_status is None


def test_dp_argument_overrides_the_chunk_estimate():
    chunk = policy_chunk(3)
    v = np.array([0.004, 0.0, 0.0])
    c = correct(chunk, v, dp=np.array([0.01, 0.0, 0.0]))
    assert c.alpha == pytest.approx(1.4, rel=1e-12)          # 1 + v.dp / |dp|^2


def test_velocity_is_capped_to_vmax_with_its_direction_kept():
    chunk = policy_chunk(0)
    chunk[:, :3] = [0.01, 0.0, 0.0]
    v = np.array([3.0, 4.0, 0.0])                            # 100 m/s
    c = correct(chunk, v)
    capped = np.array([0.03, 0.04, 0.0])                     # |v| = v_max * dt = 0.05 m/step
    np.testing.assert_allclose(c.residual, capped - (c.alpha - 1.0) * chunk[0, :3], rtol=1e-12)
    assert c.alpha == pytest.approx(min(1.0 + 0.03 / 0.01, 8.0), rel=1e-12)


def test_antagonistic_motion_clamps_alpha_and_reports_it():
    chunk = policy_chunk(0)
    chunk[:, :3] = [0.01, 0.0, 0.0]
    c = correct(chunk, np.array([-0.004, 0.002, 0.0]))
    assert c.alpha == 1.0 and c.active_constraints == ("pace_floor",)
    np.testing.assert_allclose(c.residual, [-0.004, 0.002, 0.0], rtol=0, atol=1e-18)


def test_kexec_cap_and_lam_are_passed_through():
    chunk = policy_chunk(4)
    v = np.array([0.002, 0.003, 0.0])
    c = _correct(chunk, v, kexec_cap=4, lam=0.5)
    assert c.k_exec == 4 and c.chunk.shape == (4, 7)
    cf = solve_closed(chunk[:2, :3].mean(axis=0), v, None, PPCConfig(), lam=0.5, kexec_cap=4)
    np.testing.assert_array_equal(c.deltas, cf.deltas)


@pytest.mark.parametrize("mode", MODES)
def test_alpha_filter_is_called_once_and_its_alpha_used(mode):
    calls = []

    def halve(alpha):
        calls.append(alpha)
        return 1.0 + (alpha - 1.0) / 2

    chunk = policy_chunk(0)
    chunk[:, :3] = [0.01, 0.0, 0.0]
    c = _correct(chunk, np.array([0.004, 0.002, 0.0]), mode=mode, alpha_filter=halve)
    assert len(calls) == 1 and calls[0] == pytest.approx(1.4)
    assert c.alpha == pytest.approx(1.2, rel=1e-12)


def test_identity_is_bit_for_bit_and_records_the_reason():
    chunk = policy_chunk(5)
    c = identity(chunk, PPCConfig(), kexec_cap=4, reason="grasp")
    assert c.chunk.tobytes() == chunk[:4].tobytes() and c.k_exec == 4
    assert c.bypass_reason == "grasp" and c.mode_used == "identity" and c.alpha == 1.0


def test_public_signature_has_only_the_users_arguments():
    """SPEC §1: correct(chunk, v, *, mode, accel, dp, tcp, jacobian, reach_rows, config)
    (reach_rows: issue 9); no ignored q, no wrapper plumbing; mode is a Literal."""
    import inspect
    import typing

    sig = inspect.signature(correct)
    assert list(sig.parameters) == ["chunk", "v", "mode", "accel", "dp", "tcp", "jacobian", "reach_rows", "config"]
    assert all(sig.parameters[k].kind is inspect.Parameter.KEYWORD_ONLY for k in list(sig.parameters)[2:])
    hints = typing.get_type_hints(correct)
    assert typing.get_args(hints["mode"]) == ("closed", "qp", "auto")
    with pytest.raises(TypeError, match="q"):
        correct(policy_chunk(0), np.array([0.001, 0.0, 0.0]), q=np.zeros(6))   # type: ignore[call-arg]
    for plumbing in ("lam", "kexec_cap", "alpha_filter", "lead_steps", "solver"):
        assert plumbing not in sig.parameters and plumbing in inspect.signature(_correct).parameters


def test_closed_mode_reports_only_the_constraints_it_applies():
    """tcp and jacobian switch workspace / joint_velocity on in qp/auto only: closed mode
    clamps alpha and nothing else, and says so, even when its chunk breaks vmax."""
    chunk, v, tcp = _binding_case()
    J = np.zeros((3, 6))
    J[:, :3] = np.eye(3) * 0.3
    c = correct(chunk, v, mode="closed", tcp=tcp, jacobian=J)
    assert c.enabled_constraints == ("pace_floor", "chunk_budget") and c.active_constraints == ()
    assert np.abs(c.chunk[:, :3]).max() > 0.05                      # beyond vmax: not enforced, not claimed
    q = correct(chunk, v, mode="qp", tcp=tcp, jacobian=J)
    assert q.enabled_constraints == ("pace_floor", "chunk_budget", "vmax", "workspace", "joint_velocity")
    assert correct(chunk, v, mode="qp").enabled_constraints == ("pace_floor", "chunk_budget", "vmax")


#: An iteration limit each backend legitimately reports as ``max_iter`` on a QP whose
#: vmax and workspace rows bind (one iteration cannot find that active set).
ITERATION_LIMIT = {"daqp": dict(iter_limit=1), "osqp": dict(max_iter=1)}


def _binding_case():
    chunk = policy_chunk(0)
    chunk[:, :3] = [0.03, 0.0, 0.0]
    v = np.array([0.04, 0.03, 0.0])                          # closed form steps 0.07 m > vmax
    tcp = np.array([0.3, 0.35, 0.1])
    return chunk, v, tcp


@pytest.mark.parametrize("backend", [b for b in ITERATION_LIMIT if b in BACKENDS])
def test_a_solver_outcome_that_is_not_solved_falls_back_safely(backend):
    """SPEC §5: a status the solver legitimately reports (here its iteration limit) gives
    the closed form projected onto the box constraints, with the status in the reason."""
    chunk, v, tcp = _binding_case()
    cfg = PPCConfig(backend=backend, solver_time_limit_s=None)
    solver = solvers.backend_class(backend)(**ITERATION_LIMIT[backend])
    c = _correct(chunk, v, mode="qp", tcp=tcp, config=cfg, solver=solver)
    assert (c.mode_used, c.status, c.solver_status) == ("fallback", "fallback", "max_iter")
    assert c.fallback_reason == f"solver {backend}: max_iter"
    viol = check_constraints(c.chunk[:, :3], tcp, None, cfg, c.enabled_constraints, alpha=c.alpha)
    assert max(viol.values()) <= FEAS_TOL
    assert c.enabled_constraints == ("pace_floor", "chunk_budget", "vmax", "workspace")
    # The fallback is the closed form's pace and window with the steps projected.
    closed = correct(chunk, v, mode="closed", tcp=tcp, config=cfg)
    assert (c.alpha, c.k_exec) == (closed.alpha, closed.k_exec)
    assert np.abs(c.chunk[:, :3]).max() == pytest.approx(cfg.v_max_mps * cfg.dt_s, rel=1e-12)
    # The same problem with the default iteration limit is solved: the failure was the limit.
    ok = _correct(chunk, v, mode="qp", tcp=tcp, config=cfg, solver=solvers.backend_class(backend)())
    assert ok.mode_used == "qp" and ok.status == "ok" and ok.solver_status == "solved"


class _BrokenBackend(solvers.Backend):
    """A backend whose solve raises ``exc``: a malformed problem or a programming error."""

    name = "broken"

    def __init__(self, exc: Exception):
        super().__init__()
        self.exc = exc

    def _build(self, problem, previous):
        return object()

    def _solve(self, ws, problem, warm_start, time_limit_s):
        raise self.exc


@pytest.mark.parametrize("mode", ["qp", "auto"])
@pytest.mark.parametrize("exc", [solvers.InvalidProblemError("P", "a symmetric (n, n) matrix", "an asymmetric one"),
                                 ValueError("a bad value inside the backend"),
                                 TypeError("a programming error inside the backend")],
                         ids=["InvalidProblemError", "ValueError", "TypeError"])
def test_a_malformed_problem_or_a_programming_error_raises(mode, exc):
    """No quiet fallback: what is not a solver's legitimate outcome reaches the caller."""
    chunk, v, tcp = _binding_case()
    cfg = PPCConfig(backend="broken")
    with pytest.raises(type(exc)) as info:
        _correct(chunk, v, mode=mode, tcp=tcp, config=cfg, solver=_BrokenBackend(exc))
    assert info.value is exc
    # closed mode never calls the solver
    assert correct(chunk, v, mode="closed", tcp=tcp, config=cfg).mode_used == "closed"


def test_unsatisfiable_constraints_return_the_least_unsafe_chunk():
    chunk = policy_chunk(0)
    tcp = np.array([0.55, 0.0, 0.1])                         # 15 cm outside the workspace
    c = correct(chunk, np.array([0.002, 0.001, 0.0]), mode="qp", tcp=tcp)
    assert c.status == "unsatisfiable" and "workspace" in c.fallback_reason
    # Every step heads back toward the box at the vmax limit in x, and vmax still holds.
    np.testing.assert_allclose(c.chunk[:3, 0], -0.05, rtol=0, atol=1e-12)
    assert np.abs(c.chunk[:, :3]).max() <= 0.05 + FEAS_TOL


@pytest.mark.parametrize("backend", BACKENDS)
def test_joint_velocity_limit_binds(backend):
    chunk = policy_chunk(0)
    chunk[:, :3] = [0.01, 0.0, 0.0]
    J = np.zeros((3, 6))
    J[:, :3] = np.eye(3) * 0.3                               # pinv: 1/0.3 rad per m
    cfg = PPCConfig(backend=backend, qdot_max_radps=(0.5,) * 6, solver_time_limit_s=5.0)
    c = correct(chunk, np.array([0.004, 0.004, 0.0]), mode="qp", jacobian=J, config=cfg)
    assert c.status == "ok" and "joint_velocity" in c.active_constraints
    dq = np.abs(c.chunk[:, :3] / 0.3)
    assert dq.max() <= 0.5 * 0.05 + 1e-9


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), mode=st.sampled_from(MODES))
def test_output_layout_and_finiteness(seed, mode):
    rng = np.random.default_rng(seed)
    chunk = policy_chunk(int(seed % 1000), T_policy=int(rng.integers(16, 30)))
    v = rng.normal(0.0, 0.01, 3)
    a = rng.normal(0.0, 0.001, 3) if rng.random() < 0.5 else None
    c = correct(chunk, v, accel=a, mode=mode, tcp=np.array([0.0, 0.0, 0.15]))
    assert c.chunk.shape == (c.k_exec, 7) and c.deltas.shape == (c.k_exec, 3)
    assert np.all(np.isfinite(c.chunk)) and 1.0 <= c.alpha <= 8.0 and 2 <= c.k_exec <= 10
    assert c.residual.shape == (3,) and c.dp.shape == (3,)


@pytest.mark.parametrize("variant", [dict(use_alpha=False), dict(use_delta=False),
                                     dict(use_alpha=False, use_delta=False)])
@pytest.mark.parametrize("mode", MODES)
def test_channel_ablations_hold_in_every_mode(variant, mode):
    """use_alpha=False fixes alpha = 1; use_delta=False sets d = 0 (closed form and QP alike)."""
    chunk = policy_chunk(0)
    chunk[:, :3] = [0.01, 0.0, 0.0]
    v = np.array([0.004, 0.003, 0.0])
    cfg = PPCConfig(**variant)
    c = correct(chunk, v, mode=mode, config=cfg)
    assert c.status == "ok"
    if not cfg.use_alpha:
        assert c.alpha == 1.0
    else:
        assert c.alpha == pytest.approx(1.4, rel=1e-9)
    if not cfg.use_delta:
        np.testing.assert_allclose(c.deltas, 0.0, atol=1e-15)
    else:
        expected = np.outer(cosh_profile(c.k_exec, 1.0), v)   # alpha fixed at 1: all of v to the path
        np.testing.assert_allclose(c.deltas, expected, rtol=1e-7, atol=1e-12)


#: (alpha, deltas) tolerance against the least-squares reference: the closed form is
#: exact arithmetic on the same cost; the QP agrees within the DAQP tolerance.
LEAD_RTOL = {"closed": 1e-12, "auto": 1e-12, "qp": 1e-6}


@pytest.mark.parametrize("mode", MODES)
def test_latency_lead_equals_the_least_squares_optimum(mode):
    """Each mode against an independent reference (dense least squares of the SPEC §2
    cost with the target led by 2 steps), not against each other: ``auto`` returns the
    closed form here (no constraint active), so comparing it with ``closed`` could not
    fail."""
    chunk = policy_chunk(3)
    v = np.array([0.002, 0.0015, 0.0])
    c = _correct(chunk, v, mode=mode, lead_steps=2.0)
    assert c.mode_used == ("qp" if mode == "qp" else "closed") and c.status == "ok"
    dp = chunk[:2, :3].mean(axis=0)
    t_ref, d_ref = lstsq_optimum(dp, v, None, c.k_exec, 1.0, lead=2.0)
    assert 0.0 < t_ref < 7.0 and c.k_exec == k_exec(1.0 + t_ref, 16, 2, 10)   # unclamped, consistent
    rtol = LEAD_RTOL[mode]
    assert c.alpha == pytest.approx(1.0 + t_ref, rel=rtol)
    np.testing.assert_allclose(c.deltas, d_ref, rtol=rtol, atol=rtol * np.abs(d_ref).max())
    assert c.alpha > correct(chunk, v, mode=mode).alpha                        # the lead paces up


@pytest.mark.parametrize("bad", [-1.0, float("nan"), "two"])
def test_bad_lead_is_refused(bad):
    with pytest.raises(PPCInputError, match="lead_steps"):
        _correct(policy_chunk(1), np.array([0.001, 0.0, 0.0]), lead_steps=bad)


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_converged_solve_past_its_time_limit_is_kept_and_flagged(backend):
    """A time limit no solver can meet: a solve that still converged is the QP optimum,
    kept and flagged (``time_limit_exceeded``), never a fallback; a solver that stopped
    at its limit without a solution (status ``time_limit``) gives the safe fallback."""
    chunk, v, tcp = _binding_case()
    tight = PPCConfig(backend=backend, solver_time_limit_s=1e-9)
    free = PPCConfig(backend=backend, solver_time_limit_s=None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # cvxpy's "needs up to 0.1 s": meant here
        c = _correct(chunk, v, mode="qp", tcp=tcp, config=tight, solver=solvers.backend_class(backend)())
    ref = _correct(chunk, v, mode="qp", tcp=tcp, config=free, solver=solvers.backend_class(backend)())
    assert ref.status == "ok" and not ref.time_limit_exceeded
    if c.solver_status == "solved":
        assert c.time_limit_exceeded and c.mode_used == "qp" and c.status == "ok"
        assert c.fallback_reason is None
        assert c.chunk.tobytes() == ref.chunk.tobytes() and c.alpha == ref.alpha
    else:
        assert c.solver_status == "time_limit" and c.mode_used == "fallback"
        assert not c.time_limit_exceeded and c.fallback_reason == f"solver {backend}: time_limit"


@pytest.mark.parametrize("backend", BACKENDS)
def test_the_default_time_limit_warns_only_for_a_backend_that_cannot_meet_it(backend):
    """The shipped 1 ms limit: the real-time backends solve the binding case silently;
    the CVXPY reference (``min_time_limit_s`` 0.1 s) is warned about, since its solves
    stop at the limit and fall back."""
    chunk, v, tcp = _binding_case()
    cfg = PPCConfig(backend=backend)
    assert cfg.solver_time_limit_s == 1e-3
    solver = solvers.backend_class(backend)()
    if solver.min_time_limit_s > cfg.solver_time_limit_s:
        with pytest.warns(RuntimeWarning, match=f"backend '{backend}' needs up to .*solver_time_limit_s=None"):
            _correct(chunk, v, mode="qp", tcp=tcp, config=cfg, solver=solver)
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            out = _correct(chunk, v, mode="qp", tcp=tcp, config=cfg, solver=solver)
        assert out.status == "ok" and out.mode_used == "qp"
    assert [n for n in BACKENDS if solvers.backend_class(n).min_time_limit_s > 0] == (
        ["cvxpy"] if "cvxpy" in BACKENDS else [])


# ---------------------------------------------------------------- consistent (alpha, K_exec)

ISSUE_8 = dict(dp=np.array([0.005, 0.0, 0.0]), v=np.array([0.006, 0.0, 0.0]), a=np.array([-0.0015, 0.0, 0.0]))


@pytest.mark.parametrize("mode", MODES)
def test_issue_8_example_returns_a_consistent_pair(mode):
    """Chunk translation (5, 0, 0) mm/step, v (6, 0, 0) mm/step, accel (-1.5, 0, 0)
    mm/step^2: it returned alpha 1.072 with k_exec 8 while K_exec(1.072) = 10. Now
    (1.0, 10) in every mode (the target comes back within the window: no pace-up)."""
    chunk = policy_chunk(0)
    chunk[:, :3] = ISSUE_8["dp"]
    c = correct(chunk, ISSUE_8["v"], accel=ISSUE_8["a"], mode=mode)
    assert (c.alpha, c.k_exec) == (1.0, 10)
    assert k_exec(c.alpha, 16, 2, 10) == c.k_exec == c.chunk.shape[0]
    assert c.mode_used == ("qp" if mode == "qp" else "closed") and c.status == "ok"
    assert "pace_floor" in c.active_constraints


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), mode=st.sampled_from(MODES), near_face=st.booleans(),
       lead=st.sampled_from([0.0, 2.0]))
def test_alpha_and_window_are_a_consistent_pair_in_every_mode(seed, mode, near_face, lead):
    """n == K_exec(alpha) for random chunks, target motions and accelerations, with the
    workspace and vmax rows binding on about half the draws (QP window walk)."""
    rng = np.random.default_rng(seed)
    dp = rng.normal(0.0, 1.0, 3)
    dp *= rng.uniform(0.004, 0.04) / np.linalg.norm(dp)
    chunk = policy_chunk(int(seed % 997))
    chunk[:, :3] = dp + rng.normal(0.0, 0.001, (chunk.shape[0], 3))
    v = rng.normal(0.0, 0.01, 3)
    a = rng.normal(0.0, 0.002, 3)
    x = 0.4 - rng.uniform(0.0, 0.1) if near_face else 0.0
    tcp = np.array([x, rng.uniform(-0.3, 0.3), rng.uniform(0.05, 0.25)])
    cap = int(rng.choice([4, 16]))
    c = _correct(chunk, v, mode=mode, accel=a, tcp=tcp, config=PPCConfig(), kexec_cap=cap if cap < 16 else None,
                 lead_steps=lead)
    assert c.k_exec == k_exec(c.alpha, 16, 2, 10, cap if cap < 16 else None) == c.chunk.shape[0]
    assert c.status in ("ok", "projected")
    viol = check_constraints(c.chunk[:, :3], tcp, None, PPCConfig(), c.enabled_constraints, alpha=c.alpha)
    if mode != "closed":
        assert max(viol.values()) <= FEAS_TOL


# ---------------------------------------------------------------------------
# Reachability rows (issue 9): A p_j <= b on every executed TCP waypoint


def _reach_case():
    """A chunk heading +x at 1 cm/step from x = 0 with the target moving +x too; a row x <= 0.04 m."""
    chunk = policy_chunk(0)
    chunk[:, :3] = [0.01, 0.0, 0.0]
    v = np.array([0.003, 0.001, 0.0])
    tcp = np.array([0.0, 0.0, 0.1])
    rows = (np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]), np.array([0.04, 0.5]))
    return chunk, v, tcp, rows


def _waypoints(c, tcp):
    return tcp + np.cumsum(c.chunk[:, :3], axis=0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_auto_solves_the_qp_when_the_closed_form_breaks_reachability(backend):
    chunk, v, tcp, rows = _reach_case()
    cfg = PPCConfig(backend=backend, solver_time_limit_s=5.0)
    closed = correct(chunk, v, mode="closed", tcp=tcp, reach_rows=rows, config=cfg)
    assert _waypoints(closed, tcp)[:, 0].max() > 0.1                   # the closed form runs through x = 0.04
    assert "reachability" not in closed.enabled_constraints            # closed mode reports none
    # Without rows auto keeps the closed form (nothing else binds here) ...
    free = correct(chunk, v, mode="auto", tcp=tcp, config=cfg)
    assert free.mode_used == "closed" and "reachability" not in free.enabled_constraints
    # ... with them it solves the QP and equals mode="qp".
    auto = correct(chunk, v, mode="auto", tcp=tcp, reach_rows=rows, config=cfg)
    qp = correct(chunk, v, mode="qp", tcp=tcp, reach_rows=rows, config=cfg)
    assert auto.mode_used == "qp" and auto.solver_status == "solved", auto.fallback_reason
    assert auto.status in ("ok", "projected") and "reachability" in auto.active_constraints
    assert auto.enabled_constraints == ("pace_floor", "chunk_budget", "vmax", "workspace", "reachability")
    np.testing.assert_allclose(auto.chunk[:, :3], qp.chunk[:, :3], rtol=0, atol=1e-7)
    way = _waypoints(auto, tcp)
    assert way[:, 0].max() <= 0.04 + FEAS_TOL
    assert way[:, 0].max() == pytest.approx(0.04, abs=1e-7)           # it goes as far as the row allows
    assert check_constraints(auto.chunk[:, :3], tcp, None, cfg, ("reachability",),
                             reach_rows=rows) == {"reachability": pytest.approx(0.0, abs=FEAS_TOL)}


def test_auto_keeps_the_closed_form_when_it_meets_the_rows():
    chunk, v, tcp, rows = _reach_case()
    far = (rows[0], np.array([1.0, 0.5]))                              # x <= 1 m: never reached
    auto = correct(chunk, v, mode="auto", tcp=tcp, reach_rows=far)
    closed = correct(chunk, v, mode="closed", tcp=tcp)
    assert auto.mode_used == "closed" and "reachability" in auto.enabled_constraints
    assert "reachability" not in auto.active_constraints
    np.testing.assert_array_equal(auto.chunk, closed.chunk)


def test_unsatisfiable_reachability_returns_the_least_unsafe_chunk():
    """The TCP already 10 cm past a row: no chunk meets it; the answer says so and never
    moves further out (the fallback's projection)."""
    chunk, v, tcp, rows = _reach_case()
    rows = (rows[0], np.array([-0.1, 0.5]))                           # x <= -0.1 m, TCP at x = 0
    for mode in ("qp", "auto"):
        c = correct(chunk, v, mode=mode, tcp=tcp, reach_rows=rows)
        assert c.status == "unsatisfiable", (mode, c.status)
        assert "reachability" in c.fallback_reason
        assert _waypoints(c, tcp)[:, 0].max() <= tcp[0] + 1e-12
    # A static target with an input chunk that breaks the rows: the same answer.
    s = correct(chunk, np.zeros(3), mode="qp", tcp=tcp, reach_rows=rows)
    assert s.status == "unsatisfiable" and s.fallback_reason.startswith("input chunk violates reachability")


def test_empty_reach_rows_enable_the_constraint_with_nothing_to_enforce():
    chunk, v, tcp, _ = _reach_case()
    c = correct(chunk, v, mode="auto", tcp=tcp, reach_rows=(np.zeros((0, 3)), np.zeros(0)))
    ref = correct(chunk, v, mode="auto", tcp=tcp)
    assert "reachability" in c.enabled_constraints and c.mode_used == "closed"
    np.testing.assert_array_equal(c.chunk, ref.chunk)


def test_ppc_wrapper_passes_reach_rows_every_reset():
    chunk, v, tcp, rows = _reach_case()
    ppc = ppc_opt.PPC(PPCConfig(), mode="auto")
    ppc.observe_tcp(tcp)
    out = ppc.correct(chunk, v, tcp=tcp, reach_rows=rows)
    assert out.mode_used == "qp" and "reachability" in out.active_constraints
    assert _waypoints(out, tcp)[:, 0].max() <= 0.04 + FEAS_TOL
    # The grasp-gate path (qp/auto: the bare chunk unless it breaks a constraint) too.
    gated = ppc.correct(chunk, v, tcp=tcp, reach_rows=rows, obj_pos=tcp + [0.0, 0.0, 0.01])
    assert gated.bypass_reason is not None and _waypoints(gated, tcp)[:, 0].max() <= 0.04 + FEAS_TOL
