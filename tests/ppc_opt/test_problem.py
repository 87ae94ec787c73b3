"""The PPC QP formulation (SPEC §5) against independent constructions, no solver needed."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from ppc_opt.closed_form import solve_closed
from ppc_opt.config import CONSTRAINT_NAMES, PPCConfig
from ppc_opt.problem import (
    build_problem,
    check_constraints,
    constraint_margins,
    evaluate_cost,
    pinv_position_jacobian,
    project_steps,
)
from ppc_opt.warp import warp_xyz

ALL = CONSTRAINT_NAMES


def dense_model(dp, v, a, n, lam):
    """Residual map of the SPEC §2 cost in x = [s, d]: cost = 1/2 |M x - b|^2 + lam/2 |d|^2 (+ const)."""
    e = dp / np.linalg.norm(dp)
    M = np.zeros((3 * n, 1 + 3 * n))
    b = np.zeros(3 * n)
    for j in range(1, n + 1):
        rows = slice(3 * (j - 1), 3 * j)
        M[rows, 0] = j * e
        for i in range(j):
            M[rows, 1 + 3 * i:4 + 3 * i] = np.eye(3)
        b[rows] = j * v + (0.0 if a is None else 0.5 * j * j * a)
    R = np.diag(np.r_[0.0, np.full(3 * n, lam)])
    return M, b, M.T @ M + R, -M.T @ b


def window_config(n, **kw):
    """Execution window exactly n for alpha < 4 (T = 4n, K = 2, H_eff = n)."""
    return PPCConfig(T=4 * n, K=2, H_eff=n, **kw)


def random_case(rng, n, second_order=True):
    dp = rng.normal(0.0, 0.01, 3)
    v = rng.normal(0.0, 0.004, 3)
    a = rng.normal(0.0, 0.0005, 3) if second_order else None
    return dp, v, a


@pytest.mark.parametrize("n", [1, 2, 5, 10, 16])
@pytest.mark.parametrize("second", [False, True])
def test_P_and_q_equal_the_dense_least_squares_model(n, second):
    rng = np.random.default_rng(n)
    dp, v, a = random_case(rng, n, second)
    lam = 0.37
    cfg = window_config(n)
    prob = build_problem(np.tile(dp, (cfg.T, 1)), dp, v, a, n, cfg, (), lam=lam)
    _, _, P, q = dense_model(dp, v, a, n, lam)
    np.testing.assert_allclose(prob.qp.P, P, rtol=0, atol=1e-12)
    np.testing.assert_allclose(prob.qp.q, q, rtol=1e-13, atol=1e-16)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 16), lam=st.floats(0.1, 10.0))
def test_qp_objective_is_the_spec_cost_up_to_a_constant(seed, n, lam):
    rng = np.random.default_rng(seed)
    dp, v, a = random_case(rng, n)
    cfg = window_config(n)
    prob = build_problem(np.tile(dp, (cfg.T, 1)), dp, v, a, n, cfg, (), lam=lam)
    const = 0.5 * float(np.sum(dense_model(dp, v, a, n, lam)[1] ** 2))
    for _ in range(3):
        alpha = rng.uniform(0.5, 3.0)
        deltas = rng.normal(0.0, 0.003, (n, 3))
        x = prob.encode(alpha, deltas)
        assert math.isclose(prob.qp.objective(x) + const, evaluate_cost(dp, v, a, lam, alpha, deltas),
                            rel_tol=1e-9, abs_tol=1e-15)
        alpha2, deltas2 = prob.decode(x)
        assert math.isclose(alpha2, alpha, rel_tol=1e-12)
        np.testing.assert_array_equal(deltas2, deltas)


def test_evaluate_cost_by_hand():
    # n = 2, dp = (1,0,0), v = (0,1,0), a = 0, lam = 2, alpha = 1.5, d0 = (0,1,0), d1 = 0:
    # j=1: 1.5 dp + d0 - (dp + v) = (0.5, 0, 0) -> 0.25
    # j=2: 3 dp + d0 - (2 dp + 2 v) = (1, -1, 0) -> 2 ; path: 2/2 * 1 = 1
    dp = np.array([1.0, 0.0, 0.0])
    v = np.array([0.0, 1.0, 0.0])
    deltas = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0]])
    assert evaluate_cost(dp, v, None, 2.0, 1.5, deltas) == pytest.approx(0.5 * (0.25 + 2.0) + 1.0, rel=1e-15)
    # With a = (0, 0, 2): targets gain j^2 a / 2 = (0,0,1) and (0,0,4).
    a = np.array([0.0, 0.0, 2.0])
    assert evaluate_cost(dp, v, a, 2.0, 1.5, deltas) == pytest.approx(0.5 * (0.25 + 1 + 2.0 + 16) + 1.0,
                                                                      rel=1e-15)


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 16), lam=st.floats(0.1, 10.0),
       second=st.booleans(), lead=st.sampled_from([0.0, 2.0, 3.5]))
def test_unconstrained_optimum_is_the_exact_closed_form(seed, n, lam, second, lead):
    """KKT of the unconstrained QP (numpy solve) = closed form within 1e-8 (SPEC §2 exact),
    with and without the latency lead."""
    rng = np.random.default_rng(seed)
    dp, v, a = random_case(rng, n, second)
    cfg = window_config(n, lam=lam, v_max_mps=100.0)
    cf = solve_closed(dp, v, a, cfg, lead_steps=lead)
    assume(1.0 < cf.alpha_raw < cfg.T / cfg.K and cf.n == n)   # clamped: covered by the bound test
    prob = build_problem(np.tile(dp, (cfg.T, 1)), dp, v, a, n, cfg, (), lam=lam, lead_steps=lead)
    x = np.linalg.solve(prob.qp.P, -prob.qp.q)
    alpha, deltas = prob.decode(x)
    x_cf = prob.encode(cf.alpha, cf.deltas)
    assert np.linalg.norm(x - x_cf) <= 1e-8 * max(np.linalg.norm(x_cf), 1e-12)
    assert alpha == pytest.approx(cf.alpha, rel=1e-8)


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 16), lam=st.floats(0.1, 10.0))
def test_fixed_alpha_optimum_is_the_closed_form_path_channel(seed, n, lam):
    rng = np.random.default_rng(seed)
    dp, v, a = random_case(rng, n)
    cfg = window_config(n, lam=lam)
    alpha = rng.uniform(1.0, 3.0)
    prob = build_problem(np.tile(dp, (cfg.T, 1)), dp, v, a, n, cfg, (), lam=lam, alpha_ref=alpha,
                         alpha_fixed=True)
    assert not prob.alpha_free and prob.qp.n == 3 * n
    deltas = np.linalg.solve(prob.qp.P, -prob.qp.q).reshape(n, 3)
    cf = solve_closed(dp, v, a, cfg, alpha_filter=lambda _: alpha)   # the closed form at that alpha
    np.testing.assert_allclose(deltas, cf.deltas, rtol=0, atol=1e-10 * np.abs(cf.deltas).max())


def test_zero_dp_fixes_alpha_and_path_absorbs_v():
    n = 6
    cfg = window_config(n)
    v = np.array([0.002, -0.001, 0.003])
    prob = build_problem(np.zeros((cfg.T, 3)), np.zeros(3), v, None, n, cfg, ALL[:3])
    assert not prob.alpha_free
    deltas = np.linalg.solve(prob.qp.P, -prob.qp.q).reshape(n, 3)
    cf = solve_closed(np.zeros(3), v, None, cfg)
    assert cf.alpha == 1.0
    np.testing.assert_allclose(deltas, cf.deltas, rtol=1e-12, atol=0)


def test_use_delta_false_leaves_only_the_pace():
    n = 4
    cfg = window_config(n, use_delta=False)
    dp = np.array([0.01, 0.0, 0.0])
    prob = build_problem(np.tile(dp, (cfg.T, 1)), dp, np.array([0.003, 0.002, 0.0]), None, n, cfg, ())
    assert prob.qp.n == 1 and prob.alpha_free and not prob.delta_free
    s = -prob.qp.q[0] / prob.qp.P[0, 0]
    assert 1.0 + s / 0.01 == pytest.approx(1.3, rel=1e-12)   # alpha* = 1 + v.dp/|dp|^2


def _jacobian(rng, nj=6):
    return rng.normal(0.0, 0.3, (3, nj))


def reach_rows_around(rng, tcp, m=None, slack=(0.005, 0.1)):
    """Random waypoint rows ``A p <= b`` (unit normals) that ``tcp`` meets with 5-100 mm to spare."""
    m = int(rng.integers(1, 9)) if m is None else m
    A = rng.normal(0.0, 1.0, (m, 3))
    A /= np.linalg.norm(A, axis=1, keepdims=True)
    return A, A @ tcp + rng.uniform(*slack, m)


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 12), constant=st.booleans())
def test_constraint_rows_equal_margins_on_the_warped_chunk(seed, n, constant):
    """A x - bounds reproduce the constraint margins of the real chunk at alpha_ref (exact rows)."""
    rng = np.random.default_rng(seed)
    cfg = window_config(n)
    dp = rng.normal(0.0, 0.01, 3)
    xyz = np.tile(dp, (cfg.T, 1)) if constant else dp + rng.normal(0.0, 0.004, (cfg.T, 3))
    v = rng.normal(0.0, 0.003, 3)
    tcp = rng.uniform(-0.3, 0.3, 3)
    J = _jacobian(rng)
    jp = pinv_position_jacobian(J)
    reach = reach_rows_around(rng, tcp)
    alpha_ref = rng.uniform(1.0, 3.0)
    prob = build_problem(xyz, dp, v, None, n, cfg, ALL, alpha_ref=alpha_ref, tcp=tcp, jacobian_pinv=jp,
                         reach_rows=reach)
    # Any x evaluated at s = s_ref (alpha = alpha_ref): rows exact for every chunk.
    deltas = rng.normal(0.0, 0.004, (n, 3))
    x = prob.encode(alpha_ref, deltas)
    steps = warp_xyz(xyz, alpha_ref, n) + deltas
    Ax = prob.qp.A @ x
    labels = np.array(prob.qp.row_labels)
    margins = constraint_margins(steps, tcp, jp, cfg, ("vmax", "workspace", "joint_velocity", "reachability"),
                                 reach_rows=reach)
    assert len(margins) == 4
    for name, m in margins.items():
        rows = labels == name
        row_margin = max((Ax[rows] - prob.qp.u[rows]).max(), (prob.qp.l[rows] - Ax[rows]).max())
        assert row_margin == pytest.approx(m, abs=1e-12), name
    # The cones are the 2-norm of each step.
    for k, cone in enumerate(prob.qp.cones):
        assert cone.replaces == "vmax"
        np.testing.assert_allclose(cone.F @ x + cone.g, steps[k], rtol=0, atol=1e-15)
    # Bounds: s in [0, (T/K - 1)|dp|].
    assert prob.qp.lb[0] == 0.0 and prob.qp.ub[0] == pytest.approx((cfg.T / cfg.K - 1) * np.linalg.norm(dp))
    # Any chunk: exact for an alpha that keeps every alpha*k in the same row (linear there).
    alpha2 = alpha_ref + 1e-4
    k = np.arange(n + 1)
    if np.array_equal(np.floor(alpha2 * k), np.floor(alpha_ref * k)) and not constant:
        x2 = prob.encode(alpha2, deltas)
        steps2 = warp_xyz(xyz, alpha2, n) + deltas
        m2 = constraint_margins(steps2, tcp, jp, cfg, ("vmax", "workspace", "joint_velocity", "reachability"),
                                reach_rows=reach)
        Ax2 = prob.qp.A @ x2
        for name, m in m2.items():
            rows = labels == name
            row_margin = max((Ax2[rows] - prob.qp.u[rows]).max(), (prob.qp.l[rows] - Ax2[rows]).max())
            assert row_margin == pytest.approx(m, abs=1e-12), name
    if constant:
        # Constant chunk: the rows are exact at every alpha.
        alpha = rng.uniform(1.0, 3.0)
        x2 = prob.encode(alpha, deltas)
        steps2 = alpha * dp + deltas
        m2 = constraint_margins(steps2, tcp, jp, cfg, ("vmax",))["vmax"]
        rows = labels == "vmax"
        Ax2 = prob.qp.A @ x2
        assert max((Ax2[rows] - prob.qp.u[rows]).max(), (prob.qp.l[rows] - Ax2[rows]).max()) == pytest.approx(
            m2, abs=1e-12)


def test_check_constraints_by_hand():
    cfg = PPCConfig()                                       # vmax 0.05 m/step, box +-0.4, z in [0, 0.3]
    steps = np.array([[0.06, 0.0, 0.0], [0.0, -0.01, 0.0]])
    tcp = np.array([0.38, 0.0, 0.1])
    J = np.zeros((3, 6))
    J[:, :3] = np.eye(3) * 0.2                              # pinv: 5x on joints 0..2
    viol = check_constraints(steps, tcp, J, cfg, ("vmax", "workspace", "joint_velocity", "pace_floor"),
                             alpha=0.9)
    assert viol["vmax"] == pytest.approx(0.01)
    assert viol["workspace"] == pytest.approx(0.04)         # x reaches 0.44 > 0.4
    assert viol["joint_velocity"] == pytest.approx(0.30 - 3.14 * 0.05)  # 5 * 0.06 rad/step vs 0.157
    assert viol["pace_floor"] == pytest.approx(0.1)
    ok = check_constraints(steps * 0.1, np.zeros(3) + [0, 0, 0.1], None, cfg, ("vmax", "workspace"))
    assert ok == {"vmax": 0.0, "workspace": 0.0}


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 16))
def test_projection_meets_every_box_constraint(seed, n):
    rng = np.random.default_rng(seed)
    cfg = PPCConfig(qdot_max_radps=(0.5,) * 6)
    steps = rng.normal(0.0, 0.05, (n, 3))
    tcp = rng.uniform(-0.35, 0.35, 3) * [1, 1, 0] + [0, 0, rng.uniform(0.0, 0.3)]
    jp = pinv_position_jacobian(_jacobian(rng))
    rows = reach_rows_around(rng, tcp, slack=(0.0, 0.1))    # tcp may sit on a row
    out = project_steps(steps, tcp, jp, cfg, ALL, reach_rows=rows)
    margins = constraint_margins(out, tcp, jp, cfg, ALL, reach_rows=rows)
    assert set(margins) == {"vmax", "workspace", "joint_velocity", "reachability"}
    assert max(margins.values()) <= 1e-12
    # A feasible input is returned unchanged.
    again = project_steps(out, tcp, jp, cfg, ALL, reach_rows=rows)
    np.testing.assert_allclose(again, out, rtol=0, atol=1e-15)


def test_projection_never_moves_further_out_of_reachability_rows():
    """A TCP that already breaks a row: the projected steps never increase that row's
    violation (the fallback cannot meet it: the reset is reported unsatisfiable)."""
    cfg = PPCConfig()
    tcp = np.array([0.1, 0.0, 0.1])
    rows = (np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]), np.array([0.05, 0.2]))   # x <= 0.05: broken by 5 cm
    steps = np.tile([0.01, 0.02, 0.0], (5, 1))
    out = project_steps(steps, tcp, None, cfg, ("vmax", "reachability"), reach_rows=rows)
    way = tcp + np.cumsum(out, axis=0)
    assert np.all(way[:, 0] <= 0.1 + 1e-15)                    # never further out in x
    np.testing.assert_allclose(out, 0.0)                       # every step heads out in x: stopped
    inward = project_steps(-steps, tcp, None, cfg, ("vmax", "reachability"), reach_rows=rows)
    np.testing.assert_array_equal(inward, -steps)              # steps back inside are kept
    assert constraint_margins(out, tcp, None, cfg, ("reachability",), reach_rows=rows)["reachability"] == \
        pytest.approx(0.05)


def test_projection_from_outside_the_workspace_heads_back_at_vmax():
    cfg = PPCConfig()
    tcp = np.array([0.6, 0.0, 0.1])                         # 0.2 m outside in x
    out = project_steps(np.zeros((3, 3)), tcp, None, cfg, ("vmax", "workspace"))
    np.testing.assert_allclose(out[:, 0], [-0.05, -0.05, -0.05])
    # Worst waypoint is the first: 0.55 m, 0.15 m outside.
    assert constraint_margins(out, tcp, None, cfg, ("workspace",))["workspace"] == pytest.approx(0.15)


def test_vmax_as_the_exact_speed_ball():
    cfg = PPCConfig()                                       # 0.05 m/step
    steps = np.array([[0.04, 0.04, 0.0], [0.01, 0.0, 0.0]])
    box = constraint_margins(steps, None, None, cfg, ("vmax",))["vmax"]
    ball = constraint_margins(steps, None, None, cfg, ("vmax",), vmax_norm="2")["vmax"]
    assert box == pytest.approx(-0.01) and ball == pytest.approx(0.04 * math.sqrt(2) - 0.05)
    out = project_steps(steps, None, None, cfg, ("vmax",), vmax_norm="2")
    np.testing.assert_allclose(out[0], [0.05 / math.sqrt(2)] * 2 + [0.0], rtol=1e-12)
    np.testing.assert_array_equal(out[1], steps[1])
