"""The xArm6 reachability rows against the Pinocchio IK referee (issue 9 §1).

What is guaranteed (movebench/robot/reachability.py): a TCP position that meets the rows
and lies within ``CAP_DEG`` of the current direction (seen from the inner ball's centre)
lies inside the modelled reach solid with ``margin_m`` to spare; and the model's shell is
where the referee's IK (ChunkChecker: held orientation, 1 mm) stops reaching.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from movebench.robot.agent import REST_ARM_QPOS
from movebench.robot.kinematics import XArm6Kinematics
from movebench.robot.reachability import (
    CAP_DEG,
    FAN,
    LINEARISED_STEP_SHARE,
    MARGIN_M,
    SINGULAR_VALUE_GATE,
    WRIST_SINGULAR_RAD,
    ReachabilityRows,
)


@pytest.fixture(scope="module")
def kin():
    return XArm6Kinematics()


@pytest.fixture(scope="module")
def reach(kin):
    return ReachabilityRows(kin)


def _tool_down_state(kin, p, yaw, q_seed):
    """A joint state with the TCP at ``p`` pointing down, turned ``yaw`` about z."""
    _, R0 = kin.fk_tcp(np.array(REST_ARM_QPOS))
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ R0
    r = kin.ik_pose(p, R, q_seed, max_iter=300)
    assert r.success, (p, yaw, r.error_m)
    return r.q


def test_model_constants_are_the_xarm6s(reach):
    np.testing.assert_allclose(reach.shoulder_m, [-0.615, 0.0, 0.267], atol=1e-9)
    assert reach.d_max_m == pytest.approx(0.6406, abs=1e-4)           # joint-2 -> joint-5, stretched
    assert reach.circle_radius_m == pytest.approx(0.076, abs=1e-9)    # joint-5 offset from the tool axis
    np.testing.assert_allclose(reach.circle_centre_tcp_m, [0.0, 0.0, -0.267], atol=1e-9)


@pytest.mark.parametrize("yaw", [0.0, 1.2])
@pytest.mark.parametrize("azimuth", [0.0, 0.8])
@pytest.mark.parametrize("z", [0.02, 0.15, 0.28])
def test_model_shell_is_where_the_referee_stops_reaching(kin, reach, yaw, azimuth, z):
    """March outward 2 mm per waypoint from inside: the referee's IK (check_reachable, the
    ChunkChecker's call) follows up to the model's shell and fails within 2 mm past it."""
    base = np.array([-0.615, 0.0, 0.0])
    d = np.array([math.cos(azimuth), math.sin(azimuth), 0.0])
    q0 = _tool_down_state(kin, base + 0.45 * d + [0.0, 0.0, z], yaw, np.array(REST_ARM_QPOS))
    p0 = kin.fk_tcp(q0)[0]
    way = p0 + np.outer(np.arange(1, 200) * 0.002, d)
    r = kin.check_reachable(q0, way)
    assert r.first_failure is not None
    m = reach.margins(q0, way)
    assert m[r.first_failure] > 0.0                                   # fails only outside the model
    assert m[r.first_failure] <= 0.002 + 1e-9                         # and right at its shell
    assert np.all(m[: r.first_failure] <= 0.001)                      # everything before was followed


def test_rows_lie_inside_the_model_within_the_cap(kin, reach):
    """Sample TCP positions around states across the table: every one that meets the rows and
    lies in the cap is inside the modelled reach solid by margin_m."""
    rng = np.random.default_rng(0)
    base = np.array([-0.615, 0.0, 0.0])
    checked = 0
    for _ in range(12):
        az, z = rng.uniform(-1.0, 1.0), rng.uniform(0.02, 0.3)
        rho = rng.uniform(0.35, 0.066 + math.sqrt(reach.d_max_m ** 2 - z * z))
        p_start = base + [rho * math.cos(az), rho * math.sin(az), z]
        q0 = _tool_down_state(kin, p_start, rng.uniform(-1.5, 1.5), np.array(REST_ARM_QPOS))
        A, b = reach.rows(q0)
        c, _ = reach.ball(q0)
        p0 = kin.fk_tcp(q0)[0]
        P = p0 + rng.uniform(-0.45, 0.45, (4000, 3))
        inside = np.all(P @ A.T <= b, axis=1)
        d = P - c
        ang = np.degrees(np.arccos(np.clip((d @ (p0 - c)) / (np.linalg.norm(d, axis=1) * np.linalg.norm(p0 - c)),
                                           -1.0, 1.0)))
        sel = inside & (ang <= CAP_DEG)
        assert sel.sum() > 100
        assert reach.margins(q0, P[sel]).max() <= -MARGIN_M + 1e-9
        checked += int(sel.sum())
    assert checked > 3000
    assert FAN.shape[1] == 3 and np.allclose(np.linalg.norm(FAN, axis=1), 1.0)


def test_every_waypoint_the_referee_cannot_reach_breaks_a_row(kin, reach):
    """Straight chunks from states near the shell, 1-3 cm per step, outward, sideways or inward: each
    first waypoint the referee's IK fails at violates a row, and each path whose waypoints
    all meet the rows is followed."""
    rng = np.random.default_rng(1)
    base = np.array([-0.615, 0.0, 0.0])
    failures = followed = 0
    for _ in range(60):
        az, z = rng.uniform(-1.0, 1.0), rng.uniform(0.02, 0.28)
        rho = 0.076 + math.sqrt(reach.d_max_m ** 2 - z * z) - rng.uniform(0.02, 0.12)
        q0 = _tool_down_state(kin, base + [rho * math.cos(az), rho * math.sin(az), z], rng.uniform(-1.5, 1.5),
                              np.array(REST_ARM_QPOS))
        p0 = kin.fk_tcp(q0)[0]
        A, b = reach.rows(q0)
        out = np.array([math.cos(az), math.sin(az), 0.0])
        step = rng.normal(0.0, 1.0, 3) * 0.5 + out * rng.choice([1.0, 0.3, -0.5])
        step *= rng.uniform(0.01, 0.03) / np.linalg.norm(step)
        way = p0 + np.outer(np.arange(1, 11), step)
        meets = np.all(way @ A.T <= b, axis=1)
        r = kin.check_reachable(q0, way)
        if r.first_failure is not None:
            failures += 1
            assert not meets[r.first_failure], (r.first_failure, reach.margins(q0, way))
        if meets.all():
            followed += 1
            assert r.ok
    assert failures >= 10 and followed >= 10                          # both sides exercised


def test_rows_cost_one_forward_kinematics(kin, reach):
    A, b = reach.rows(np.array(REST_ARM_QPOS))
    assert A.shape == (FAN.shape[0], 3) and b.shape == (FAN.shape[0],)
    p0 = kin.fk_tcp(np.array(REST_ARM_QPOS))[0]
    assert np.all(A @ p0 < b)                                          # the rest pose is well inside
    with pytest.raises(ValueError, match="q must have shape"):
        reach.rows(np.zeros(5))
    with pytest.raises(ValueError, match="margin_m"):
        ReachabilityRows(kin, margin_m=-0.001)


def _outward_state(kin, reach):
    """A tool-down state 4 cm inside the shell, and the outward direction there."""
    base = np.array([-0.615, 0.0, 0.0])
    z = 0.1
    rho = reach.circle_radius_m + math.sqrt(reach.d_max_m ** 2 - z * z) - 0.04
    q0 = _tool_down_state(kin, base + [rho, 0.0, z], 0.0, np.array(REST_ARM_QPOS))
    return q0, kin.fk_tcp(q0)[0], np.array([1.0, 0.0, 0.0])


def test_rows_and_cut_rows_are_the_rows_bit_for_bit(kin, reach):
    for q in (np.array(REST_ARM_QPOS), _outward_state(kin, reach)[0]):
        A, b = reach.rows(q)
        A2, b2, cut = reach.rows_and_cut(q)
        assert np.array_equal(A, A2) and np.array_equal(b, b2) and callable(cut)


def test_cut_accepts_waypoints_inside_the_model_and_cuts_each_one_outside(kin, reach):
    q0, p0, out = _outward_state(kin, reach)
    _, _, cut = reach.rows_and_cut(q0)
    inside = p0 + np.outer(np.arange(1, 6) * 0.005, out)          # 2.5 cm out: still inside
    assert reach.margins(q0, inside).max() < 0.0
    Ac, bc = cut(inside)
    assert Ac.shape == (0, 3) and bc.shape == (0,)
    way = p0 + np.outer(np.arange(1, 11) * 0.008, out)            # 8 cm out: the last ones leave
    m = reach.margins(q0, way)
    assert (m > 0.0).sum() >= 2
    Ac, bc = cut(way)
    assert Ac.shape == ((m > 0.0).sum(), 3)
    np.testing.assert_allclose(np.linalg.norm(Ac, axis=1), 1.0)
    assert np.all(np.einsum("ij,ij->i", Ac, way[m > 0.0]) > bc)  # each outside waypoint breaks its cut
    c, r = reach.ball(q0)
    np.testing.assert_allclose(Ac @ c + r, bc)                    # tangent planes of the inner ball
    # the cut's half-space keeps the tangent point, which the model accepts with the margin
    assert reach.margins(q0, c + r * Ac).max() <= -reach.margin_m + 1e-9


#: Executed chunk of MoveBench-AccelHard-v1 seed 47 (scripted policy, ppc_qp / ppc_auto, commit
#: d2a80d0): the wrist 4 deg from its singularity (q5 = -0.073 rad), the first step 4.6 cm.
_WRIST_Q0 = np.array([-0.2563032805919647, 0.3643271028995514, -0.7813349962234497,
                      0.6697945594787598, -0.07294753193855286, -0.10161609947681427])
_WRIST_TCP0 = np.array([-0.11263254284858704, -0.19279105961322784, 0.02384442090988159])
_WRIST_STEPS = np.array([[0.00573328972352103, 0.03752025884675278, 0.02593178219329932],
                         [0.00424504560060377, 0.02720871165807843, 0.02600372839892163],
                         [0.00380832061996693, 0.0239025030513735, 0.01097231358027758],
                         [0.00397330658144547, 0.02411536251335708, -0.00151087031806871]])


def test_near_the_wrist_singularity_the_cut_halves_the_step_the_referee_cannot_follow(kin, reach):
    """Deep inside the reach solid (0.29 m), yet the referee's IK loses the first waypoint: holding
    the orientation across the wrist singularity needs joints 4 and 6 to turn 1.2 rad in one
    step (0.16 rad allowed). Split in two the same path is followed; the oracle cuts the step at
    half its length."""
    way = _WRIST_TCP0 + np.cumsum(_WRIST_STEPS, axis=0)
    assert reach.margins(_WRIST_Q0, way).max() < -0.25
    r = kin.check_reachable(_WRIST_Q0, way)
    assert r.first_failure == 0
    halves = _WRIST_TCP0 + np.cumsum(np.repeat(_WRIST_STEPS / 2.0, 2, axis=0), axis=0)
    assert kin.check_reachable(_WRIST_Q0, halves).ok
    _, _, cut = reach.rows_and_cut(_WRIST_Q0)
    Ac, bc = cut(way)
    assert Ac.shape == (1, 3)
    e = _WRIST_STEPS[0] / np.linalg.norm(_WRIST_STEPS[0])
    np.testing.assert_allclose(Ac[0], e, atol=1e-6)               # across the first step's direction
    assert Ac[0] @ way[0] - bc[0] == pytest.approx(0.5 * np.linalg.norm(_WRIST_STEPS[0]), abs=1e-6)
    assert Ac[0] @ _WRIST_TCP0 < bc[0]                            # the TCP itself meets the cut
    # the referee follows the chunk's second half-step path; the first step at half length meets the cut
    assert Ac[0] @ halves[0] <= bc[0] + 1e-6


#: Executed chunks of the BC policy under ppc_auto (commit dbef8d9) that the referee rejected
#: while the oracle, gated by joint speed alone, accepted them (status ok): a wrist 5.4 deg
#: from its singularity with slow steps (AccelHard seed 56), and a chunk whose linearised
#: joint-3 path runs past its 0.192 rad limit (StopAndGo seed 27).
_SLOW_WRIST = (np.array([0.15789104998111725, 0.08728959411382675, -0.8617509007453918, 4.548116207122803,
                         -0.0951070636510849, -4.085144519805908]),
               np.array([-0.09537174552679062, 0.18363894522190094, 0.15874996781349182]),
               np.array([[0.007993667226038715, -0.02931848552349564, 0.0010277295576872634],
                         [-0.0069024670336563145, -0.004131103065145836, 0.0010710322917092357],
                         [-0.0019519474822667705, -0.0012160039660205173, -0.0008171487616892724],
                         [7.302828760943425e-05, -5.0230086777873365e-05, -0.002213803759651257]]))
_JOINT3_LIMIT = (np.array([-0.4447231888771057, -0.4770500957965851, 0.008690305054187775, 1.9486262798309326,
                           1.347568154335022, -2.388218402862549]),
                 np.array([-0.26397019624710083, 0.08347535133361816, 0.1953524649143219]),
                 np.array([[-0.013540364627629448, 0.0014565916368673515, 0.00113867102662328],
                           [-0.012898850992415223, 0.0040761224749062625, 0.0022715186592981466],
                           [-0.015115810350131391, 0.0038505250584409912, -0.0014269759416805036],
                           [-0.017950476732974528, 0.002434210429628003, -0.007586985954615213]]))


@pytest.mark.parametrize("case", [_SLOW_WRIST, _JOINT3_LIMIT], ids=["wrist_singular", "joint3_limit"])
def test_cut_oracle_runs_the_ik_where_the_linearisation_cannot_vouch(kin, reach, case):
    """Slow steps deep inside the model that the referee's IK cannot follow: the oracle cuts."""
    q0, tcp0, steps = case
    way = tcp0 + np.cumsum(steps, axis=0)
    assert reach.margins(q0, way).max() < -0.3                    # deep inside the exact model
    dq = np.linalg.solve(kin.jacobian(q0), np.vstack([np.diff(way, axis=0, prepend=kin.fk_tcp(q0)[0][None]).T,
                                                     np.zeros((3, len(way)))]))
    assert (np.abs(dq) < reach.step_limit_rad[:, None]).all()    # under the limit (0.60-0.62 of it)
    j = kin.check_reachable(q0, way).first_failure
    assert j is not None                                          # the referee rejects
    Ac, bc = reach.rows_and_cut(q0)[2](way)
    assert Ac.shape == (1, 3) and Ac[0] @ way[j] > bc[0]           # cut at the failing waypoint


#: Executed chunk of the flow policy under ppc_auto, grasp_radius_m=0 (MoveBench-AccelMedium-v1
#: seed 7, reset at tick 182, commit d056313) that the referee rejected at a reset with status ok:
#: the largest linearised joint increment 0.155 rad (limit 0.157) and joint 5 0.354 rad from
#: its singularity (gate 0.35), both just inside the gates the oracle had then.
_EDGE_Q0 = np.array([0.5717692971229553, 0.7201226949691772, -1.1329020261764526, 0.4957236051559448,
                     -0.3540344834327698, 0.0029555445071309805])
_EDGE_TCP0 = np.array([-0.019361742521514805, 0.29059183342816136, 0.015487209976873889])
_EDGE_STEPS = np.array([[0.024500371911442054, 0.01822572104259279, 0.00016301229934642322],
                        [0.00781669743480616, 0.013955348966178227, -0.015650222276220288],
                        [-0.0010651979570202377, 0.0005014635918501043, 0.0008394475755486956],
                        [0.007817984755554987, 0.006664193380828909, 0.016095977297470185]])


def test_cut_oracle_does_not_trust_the_linearisation_near_the_step_limit(kin, reach):
    """A step whose linearised joint increment is 99 % of the limit: the IK needs 1.5x that and
    loses the chunk at its fourth waypoint, though half-steps follow the same path. The oracle
    runs the IK beyond LINEARISED_STEP_SHARE of the limit, so it cuts."""
    way = _EDGE_TCP0 + np.cumsum(_EDGE_STEPS, axis=0)
    assert reach.margins(_EDGE_Q0, way).max() < -0.1                # inside the exact model
    assert abs(np.sin(_EDGE_Q0[4])) > np.sin(WRIST_SINGULAR_RAD)    # outside the wrist gate
    rhs = np.zeros((6, 4))
    rhs[:3] = _EDGE_STEPS.T
    ratio = np.abs(np.linalg.solve(kin.jacobian(_EDGE_Q0), rhs)) / reach.step_limit_rad[:, None]
    assert 0.98 < ratio.max() < 1.0                                 # under the limit, over the share
    assert ratio.max() > LINEARISED_STEP_SHARE
    r = kin.check_reachable(_EDGE_Q0, way)
    assert r.first_failure == 3 and r.errors_m[3] > 0.1            # the referee rejects
    halves = _EDGE_TCP0 + np.cumsum(np.repeat(_EDGE_STEPS / 2.0, 2, axis=0), axis=0)
    assert kin.check_reachable(_EDGE_Q0, halves).ok                 # the path itself is reachable
    Ac, bc = reach.rows_and_cut(_EDGE_Q0)[2](way)
    assert Ac.shape == (1, 3) and Ac[0] @ way[3] > bc[0]            # cut at the failing waypoint


#: Executed chunk of the flow policy under ppc_auto, `drop` timing, delay 4 (MoveBench-Static-v1
#: seed 18, reset at tick 194, commit 14bfa58) that the referee rejected at a reset with status
#: ok: the arm stretched low at the workspace's y = 0.4 m edge, every gate of the oracle shut
#: (increments under half the limit, joint 5 0.61 rad from its singularity, no joint near a limit).
_STRETCH_Q0 = np.array([0.24845290184020996, 1.506427526473999, -2.425219774246216, -1.2841923236846924,
                        -0.6102156043052673, 1.5155653953552246])
_STRETCH_TCP0 = np.array([0.09304162046264576, 0.3926715733413756, 0.02772082540063424])
_STRETCH_STEPS = np.array([[-0.0003214200198294326, 0.0043004089612248, -0.0060801269454760845],
                           [6.498644276896337e-05, 0.003028017697399632, -0.004342338189580637],
                           [0.000614706020074629, 0.0, 1.0045444577565926e-05],
                           [0.0006467466439984276, 0.0, 1.0569048221196337e-05],
                           [0.0003405157810806997, 0.0, 5.564663912389911e-06]])


def test_cut_oracle_runs_the_ik_where_the_jacobian_is_near_singular(kin, reach):
    """Small steps 6.5 cm inside the exact model, from a stretched arm whose 6-D Jacobian has a
    singular value of 0.014: the linearised increments pass every other gate, yet the referee
    loses the chunk at its second waypoint. The conditioning gate runs the IK, so it cuts."""
    way = _STRETCH_TCP0 + np.cumsum(_STRETCH_STEPS, axis=0)
    assert reach.margins(_STRETCH_Q0, way).max() < -0.06             # inside the exact model
    assert abs(np.sin(_STRETCH_Q0[4])) > np.sin(WRIST_SINGULAR_RAD)  # outside the wrist gate
    J = kin.jacobian(_STRETCH_Q0)
    rhs = np.zeros((6, len(way)))
    rhs[:3] = _STRETCH_STEPS.T
    ratio = np.abs(np.linalg.solve(J, rhs)) / reach.step_limit_rad[:, None]
    assert ratio.max() < LINEARISED_STEP_SHARE                      # under the step gate
    assert np.linalg.svd(J, compute_uv=False)[-1] < SINGULAR_VALUE_GATE / 3
    r = kin.check_reachable(_STRETCH_Q0, way)
    assert r.first_failure == 1 and r.errors_m[1] > 2e-3            # the referee rejects
    Ac, bc = reach.rows_and_cut(_STRETCH_Q0)[2](way)
    assert Ac.shape == (1, 3) and Ac[0] @ way[1] > bc[0]            # cut at the failing waypoint


def test_cut_oracle_skips_the_ik_away_from_singularities(kin, reach, monkeypatch):
    """A slow chunk far from any singularity: the joint-speed gate does not call the IK."""
    q0 = np.array(REST_ARM_QPOS)
    p0 = kin.fk_tcp(q0)[0]
    _, _, cut = reach.rows_and_cut(q0)
    calls = []
    monkeypatch.setattr(kin, "check_reachable", lambda *a, **k: calls.append(1))
    Ac, _ = cut(p0 + np.outer(np.arange(1, 6) * 0.003, [0.0, 1.0, 0.0]))
    assert Ac.shape == (0, 3) and not calls


def test_bad_dt_raises(kin):
    with pytest.raises(ValueError, match="dt_s"):
        ReachabilityRows(kin, dt_s=0.0)
