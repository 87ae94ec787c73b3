"""Every QP backend against the closed form and against CVXPY (SPEC §5 "Agreement")."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from tolerances import default_row

import solvers
from ppc_opt.closed_form import solve_closed
from ppc_opt.config import CONSTRAINT_NAMES, PPCConfig
from ppc_opt.correct import correct
from ppc_opt.problem import FEAS_TOL, build_problem, check_constraints, pinv_position_jacobian

BACKENDS = solvers.installed()
QP_ONLY = tuple(b for b in BACKENDS if b != "cvxpy")

#: A generous time limit: these tests check answers, not speed (the machine is shared).
TEST_TIME_LIMIT_S = 5.0


def _config(n: int, backend: str, **kw) -> PPCConfig:
    """Execution window exactly n for alpha < 4 (T = 4n, K = 2, H_eff = n)."""
    return PPCConfig(T=4 * n, K=2, H_eff=n, backend=backend, solver_time_limit_s=TEST_TIME_LIMIT_S, **kw)


def _chunk(rng, T, dp, jitter):
    chunk = np.zeros((T, 7))
    chunk[:, :3] = dp + rng.normal(0.0, jitter, (T, 3))
    chunk[:, 3:6] = rng.normal(0.0, 0.02, (T, 3))
    chunk[:, 6] = 1.0
    return chunk


def unconstrained_cases(count: int, seed: int = 0) -> list[dict]:
    """Random problems whose closed form activates no constraint (alpha interior, steps < vmax)."""
    rng = np.random.default_rng(seed)
    cases = []
    while len(cases) < count:
        n = int(rng.integers(2, 17))
        lam = float(rng.uniform(0.1, 10.0))
        dp = rng.normal(0.0, 1.0, 3)
        dp *= rng.uniform(0.004, 0.015) / np.linalg.norm(dp)
        v = rng.normal(0.0, 0.004, 3)
        a = rng.normal(0.0, 0.0004, 3) if rng.random() < 0.5 else None
        cfg = _config(n, "daqp", lam=lam)
        cf = solve_closed(dp, v, a, cfg)
        steps = cf.alpha * dp + cf.deltas
        if cf.n != n or not (1.001 < cf.alpha_raw < 3.9) or np.abs(steps).max() > 0.04:
            continue
        cases.append(dict(n=n, lam=lam, dp=dp, v=v, a=a, chunk=_chunk(rng, 4 * n, dp, 0.002), cf=cf))
    return cases


CASES = unconstrained_cases(520)


def _x(alpha, deltas, dp):
    return np.concatenate([[(alpha - 1.0) * np.linalg.norm(dp)], deltas.reshape(-1)])


@pytest.mark.parametrize("backend", BACKENDS)
def test_no_active_constraint_every_backend_equals_the_closed_form(backend):
    worst = 0.0
    for i, case in enumerate(CASES):
        cfg = _config(case["n"], backend, lam=case["lam"])
        c = correct(case["chunk"], case["v"], accel=case["a"], dp=case["dp"], mode="qp", config=cfg)
        assert c.mode_used == "qp" and c.status == "ok", (i, c.status, c.solver_status, c.fallback_reason)
        cf = case["cf"]
        assert c.k_exec == cf.n
        x_cf = _x(cf.alpha, cf.deltas, case["dp"])
        err = np.linalg.norm(_x(c.alpha, c.deltas, case["dp"]) - x_cf) / np.linalg.norm(x_cf)
        worst = max(worst, err)
        assert err <= 1e-6, (i, err)
        assert c.active_constraints == ()
    assert len(CASES) >= 500
    print(f"{backend}: worst relative error on x over {len(CASES)} problems: {worst:.2e}")


def constrained_case(rng):
    """A problem where vmax, workspace, joint_velocity and/or reachability bind.

    Reachability: 1-8 random unit-normal waypoint rows that the TCP meets with 5-100 mm to
    spare (a convex region around it, as an inner polytope of a robot's reachable set is).
    """
    n = int(rng.integers(2, 11))
    cfg = PPCConfig(T=16, K=2, H_eff=n, qdot_max_radps=(float(rng.uniform(0.3, 3.14)),) * 6,
                    constraints=CONSTRAINT_NAMES, solver_time_limit_s=TEST_TIME_LIMIT_S)
    dp = rng.normal(0.0, 1.0, 3)
    dp *= rng.uniform(0.005, 0.03) / np.linalg.norm(dp)
    v = rng.normal(0.0, 0.02, 3)
    a = rng.normal(0.0, 0.002, 3) if rng.random() < 0.3 else None
    tcp = rng.uniform([-0.38, -0.38, 0.02], [0.38, 0.38, 0.28])
    J = rng.normal(0.0, 0.3, (3, 6))
    chunk = _chunk(rng, 16, dp, float(rng.choice([0.0, 0.004])))
    m = int(rng.integers(1, 9))
    A = rng.normal(0.0, 1.0, (m, 3))
    A /= np.linalg.norm(A, axis=1, keepdims=True)
    rows = (A, A @ tcp + rng.uniform(0.005, 0.1, m))
    return cfg, chunk, dp, v, a, tcp, J, rows


@pytest.mark.parametrize("backend", QP_ONLY)
def test_active_constraints_agree_with_cvxpy(backend):
    if "cvxpy" not in BACKENDS:
        pytest.fail("the CVXPY reference backend is not installed")
    ref = solvers.get("cvxpy", use_cones=False)
    solver = solvers.get(backend)
    tol = default_row(backend)                              # the one tolerance table
    rng = np.random.default_rng(7)
    compared = 0
    while compared < 60:
        cfg, chunk, dp, v, a, tcp, J, rows = constrained_case(rng)
        cf = solve_closed(dp, v, a, cfg)
        prob = build_problem(chunk[:16, :3], dp, v, a, cf.n, cfg, CONSTRAINT_NAMES, alpha_ref=cf.alpha,
                             tcp=tcp, jacobian_pinv=pinv_position_jacobian(J), reach_rows=rows)
        s_ref = ref.solve(prob.qp, time_limit_s=None)
        s = solver.solve(prob.qp, time_limit_s=None)
        assert s_ref.status == "solved", ("reference", s_ref.status, s_ref.extras)
        assert s.status == "solved", (backend, s.status, s.extras)
        x_unc = np.linalg.solve(prob.qp.P, -prob.qp.q)
        if np.allclose(s_ref.x, x_unc, atol=1e-7):
            continue                                        # no constraint active: covered above
        tol.assert_close(s.x, s_ref.x, f"vs cvxpy, problem {compared}")
        f, f_ref = prob.qp.objective(s.x), prob.qp.objective(s_ref.x)
        # Relative: PPC objectives are ~1e-2, so the table's atol would be loose here.
        assert abs(f - f_ref) <= tol.rtol * abs(f_ref), (f, f_ref)
        compared += 1


@pytest.mark.parametrize("backend", BACKENDS)
@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_every_returned_chunk_satisfies_every_enabled_constraint(backend, seed):
    rng = np.random.default_rng(seed)
    cfg, chunk, dp, v, a, tcp, J, rows = constrained_case(rng)
    cfg = PPCConfig(**{**cfg.__dict__, "backend": backend})
    for mode in ("qp", "auto"):
        c = correct(chunk, v, accel=a, dp=dp, tcp=tcp, jacobian=J, reach_rows=rows, mode=mode, config=cfg)
        # Every backend solves these feasible QPs: a fallback (the safe answer to a solver
        # failure) is a failure here, not a pass. Measured: 0 fallbacks and 0 projections
        # in 300 seeds x 2 modes per backend; "projected" (the QP's chunk re-checked at its
        # own alpha and projected) is still a solved QP.
        assert c.status in ("ok", "projected"), (c.status, c.solver_status, c.fallback_reason)
        if c.mode_used == "qp":
            assert c.solver_status == "solved", c.solver_status
        else:
            assert mode == "auto" and c.mode_used == "closed", (mode, c.mode_used)
        viol = check_constraints(c.chunk[:, :3], tcp, J, cfg, CONSTRAINT_NAMES, alpha=c.alpha, reach_rows=rows)
        assert "reachability" in viol and max(viol.values()) <= FEAS_TOL, viol
        assert c.enabled_constraints == CONSTRAINT_NAMES
        if backend == "cvxpy":
            # The conic reference imposes the exact 2-norm speed bound (SPEC §5), and the
            # returned chunk is checked (and projected) against it.
            speed = np.linalg.norm(c.chunk[:, :3], axis=1).max()
            assert speed <= cfg.v_max_mps * cfg.dt_s * (1 + 1e-7), speed


@pytest.mark.parametrize("backend", QP_ONLY)
def test_auto_is_closed_when_feasible_and_the_qp_when_not(backend):
    rng = np.random.default_rng(11)
    case = CASES[0]
    cfg = _config(case["n"], backend, lam=case["lam"])
    c = correct(case["chunk"], case["v"], accel=case["a"], dp=case["dp"], mode="auto", config=cfg)
    assert c.mode_used == "closed" and c.solver_status is None
    ref = correct(case["chunk"], case["v"], accel=case["a"], dp=case["dp"], mode="closed", config=cfg)
    np.testing.assert_array_equal(c.chunk, ref.chunk)
    # Fast target: the closed form breaks vmax, auto solves the QP and equals mode="qp".
    chunk = _chunk(rng, 16, np.array([0.03, 0.0, 0.0]), 0.0)
    v = np.array([0.04, 0.03, 0.0])                         # alpha = 1 + 4/3: x step 0.07 > 0.05
    cfg = PPCConfig(backend=backend, solver_time_limit_s=TEST_TIME_LIMIT_S)
    closed = correct(chunk, v, mode="closed", config=cfg)
    assert np.abs(closed.chunk[:, :3]).max() > 0.05
    auto = correct(chunk, v, mode="auto", config=cfg)
    qp = correct(chunk, v, mode="qp", config=cfg)
    assert auto.mode_used == "qp" and "vmax" in auto.active_constraints
    # Translation and pace agree; rotation rows follow floor(alpha k), which at alpha = 5/3
    # (vmax-limited: 5/3 * 0.03 = 0.05) sits on a row boundary where 1 ulp of alpha decides.
    np.testing.assert_allclose(auto.chunk[:, :3], qp.chunk[:, :3], rtol=0, atol=1e-12)
    assert auto.alpha == pytest.approx(qp.alpha, abs=1e-12)
    assert np.abs(auto.chunk[:, :3]).max() <= 0.05 + FEAS_TOL


@pytest.mark.parametrize("backend", BACKENDS)
def test_non_constant_chunk_constraints_hold_after_alpha_moves(backend):
    """The rows are linearised at the closed form's alpha; the returned chunk is checked at the QP's."""
    T = 16
    chunk = np.zeros((T, 7))
    chunk[:, 0] = np.linspace(0.002, 0.045, T)              # accelerating plan, last rows near vmax
    dp = chunk[:2, :3].mean(axis=0)
    v = np.array([0.006, 0.01, 0.0])                         # alpha ~ 2.8: compressed into the fast rows
    cfg = PPCConfig(backend=backend, solver_time_limit_s=TEST_TIME_LIMIT_S)
    c = correct(chunk, v, dp=dp, mode="qp", config=cfg)
    assert c.status in ("ok", "projected"), (c.status, c.fallback_reason, c.solver_status)
    assert np.abs(c.chunk[:, :3]).max() <= cfg.v_max_mps * cfg.dt_s + FEAS_TOL


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_qp_cost_is_never_above_the_safe_fallback(seed):
    """The QP optimises: on a constant chunk (rows exact at every alpha) its SPEC §2 cost is at
    most that of the projected closed form, which is feasible too."""
    from ppc_opt.problem import evaluate_cost

    rng = np.random.default_rng(seed)
    cfg, chunk, dp, v, a, tcp, J, rows = constrained_case(rng)
    chunk[:, :3] = dp                                        # constant chunk
    qp = correct(chunk, v, accel=a, dp=dp, tcp=tcp, jacobian=J, reach_rows=rows, mode="qp", config=cfg)
    if "osqp" not in BACKENDS:
        pytest.fail("this test reaches the fallback through OSQP's time limit; osqp is not installed")
    # The safe fallback, reached the way a real-time caller meets it: OSQP reads its clock
    # every ADMM iteration, so at 1e-9 s it stops without a solution ("time_limit").
    # (DAQP would keep a converged solution and only flag the overrun.)
    fb_cfg = PPCConfig(**{**cfg.__dict__, "backend": "osqp", "solver_time_limit_s": 1e-9})
    fb = correct(chunk, v, accel=a, dp=dp, tcp=tcp, jacobian=J, reach_rows=rows, mode="qp", config=fb_cfg)
    assert fb.mode_used == "fallback" and fb.solver_status == "time_limit", fb.fallback_reason
    assume(qp.k_exec == fb.k_exec)                           # different windows: costs not comparable
    lam = cfg.lam
    v_used = qp.residual + (qp.alpha - 1.0) * dp               # v after the V_max cap
    cost_qp = evaluate_cost(dp, v_used, a, lam, qp.alpha, qp.deltas)
    cost_fb = evaluate_cost(dp, v_used, a, lam, fb.alpha, fb.deltas)
    assert cost_qp <= cost_fb * (1 + 1e-9) + 1e-15
