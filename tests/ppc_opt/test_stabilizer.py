"""Hierarchical 2-EMA latch (SPEC §4; paper App. A.8)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ppc_opt.errors import PPCInputError
from ppc_opt.stabilizer import Latch, derived_constants, direction_trust, latch_update

EAST = (0.004, 0.0, 0.0)   # 8 cm/s at 20 Hz, in m/step
NORTH = (0.0, 0.004, 0.0)
ZERO = (0.0, 0.0, 0.0)


def run(latch: Latch, stream) -> list[bool]:
    return [latch.update(v) for v in stream]


def latched_run_lengths(ms: list[bool]) -> list[int]:
    runs, n = [], 0
    for m in ms:
        if m:
            n += 1
        elif n:
            runs.append(n)
            n = 0
    if n:
        runs.append(n)
    return runs


# ---------------------------------------------------------------- derived constants

@pytest.mark.parametrize("K, T, beta_out", [
    (2, 16, 0.0830),   # paper App. A.8 (a): ~0.083
    (1, 16, 0.0424),
    (2, 20, 0.0670),
    (4, 16, 0.1591),
    (2, 10, 0.1294),
    (5, 50, 0.0670),   # only K/T matters
])
def test_beta_out_derived_from_chunk_geometry(K, T, beta_out):
    b_out, L_th = derived_constants(0.3, K, T)
    assert b_out == pytest.approx(beta_out, abs=5e-5)
    # outer half-life = one chunk-budget cycle of T/K resets
    assert (1.0 - b_out) ** (T / K) == pytest.approx(0.5, rel=1e-12)
    assert L_th == pytest.approx(0.147, abs=1e-12)  # independent of (K, T)


@pytest.mark.parametrize("beta_in, L_th", [(0.3, 0.147), (0.2, 0.128), (0.5, 0.125), (0.1, 0.081)])
def test_threshold_derived_from_beta_in(beta_in, L_th):
    latch = Latch(beta_in, K=2, T=16)
    assert latch.L_th == pytest.approx(L_th, abs=1e-12)
    assert latch.R_TH == latch.L_th
    assert latch.cap == 4


@pytest.mark.parametrize("T, cap", [(16, 4), (20, 5), (10, 2), (3, 1)])
def test_cap_is_quarter_chunk(T, cap):
    assert Latch(0.3, K=1, T=T).cap == cap


def test_bad_knobs_raise():
    with pytest.raises(PPCInputError, match="beta_in"):
        Latch(1.0, K=2, T=16)
    with pytest.raises(PPCInputError, match="sticky"):
        Latch(0.3, K=2, T=16, sticky="lucky")


# ---------------------------------------------------------------- trigger

def test_direction_trust_values():
    assert direction_trust(EAST, EAST) == 1.0
    assert direction_trust(EAST, NORTH) == 0.0
    assert direction_trust(EAST, (-0.004, 0.0, 0.0)) == 0.0       # clipped at 0
    diag = (0.004, 0.004, 0.0)
    assert direction_trust(diag, EAST) == pytest.approx(math.cos(math.pi / 4), rel=1e-15)
    assert math.isnan(direction_trust(EAST, None))
    assert math.isnan(direction_trust(ZERO, EAST))
    assert math.isnan(direction_trust(EAST, ZERO))


@pytest.mark.parametrize("deg, fires", [(59.0, False), (61.0, True), (90.0, True), (180.0, True), (10.0, False)])
def test_trigger_threshold_is_sixty_degrees(deg, fires):
    latch = Latch(0.3, K=2, T=16)
    th = math.radians(deg)
    latch.update(EAST)
    latch.update((0.004 * math.cos(th), 0.004 * math.sin(th), 0.0))
    assert latch.tau is fires
    assert latch.m is fires


# ---------------------------------------------------------------- latch behaviour

@pytest.mark.parametrize("K, T", [(2, 16), (1, 16), (2, 20), (4, 16)])
@pytest.mark.parametrize("beta_in", [0.3, 0.2, 0.5])
def test_isolated_trigger_latches_exactly_two_resets(K, T, beta_in):
    latch = Latch(beta_in, K=K, T=T)
    ms = run(latch, [EAST] * 6 + [NORTH] * 10)
    assert ms == [False] * 6 + [True, True] + [False] * 8
    # the inner EMA follows beta_in (1 - beta_in)^n: s = 0 for an isolated trigger
    latch = Latch(beta_in, K=K, T=T)
    run(latch, [EAST, NORTH, NORTH, NORTH, NORTH])  # trigger, then three decays
    assert latch.L == pytest.approx(beta_in * (1 - beta_in) ** 3, rel=1e-14)


def test_paper_sticky_variant_latches_four_resets_at_defaults():
    # The printed s = C/(C + R_TH) includes the trigger being decayed (s = 0.36): the
    # isolated trigger then holds four resets, not the two of the paper's calibration.
    latch = Latch(0.3, K=2, T=16, sticky="paper")
    ms = run(latch, [EAST] * 3 + [NORTH] * 8)
    assert latched_run_lengths(ms) == [4]
    assert ms[3:7] == [True] * 4


def test_earlier_trigger_in_memory_makes_the_next_one_stick_longer():
    latch = Latch(0.3, K=2, T=16)
    ms = run(latch, [EAST] + [NORTH] * 20 + [EAST] * 10)
    assert latched_run_lengths(ms) == [2, 3]


def test_chronic_direction_flips_hold_the_latch():
    latch = Latch(0.3, K=2, T=16)
    stream = [EAST if k % 2 == 0 else (-0.004, 0.0, 0.0) for k in range(60)]
    ms = run(latch, stream)
    assert ms[0] is False and all(ms[1:])
    assert latch.L > 0.999 and latch.C > 0.99


@pytest.mark.parametrize("period", [3, 4, 5])
def test_chronic_triggers_with_gaps_hold_through_the_gaps(period):
    # A trigger every `period` resets (a random walk): the sticky factor holds the
    # latch through the gaps (test_sticky_factor_matters_for_period_four).
    latch = Latch(0.3, K=2, T=16)
    stream, d = [], 1.0
    for k in range(120):
        if k % period == 0:
            d = -d
        stream.append((0.004 * d, 0.0, 0.0))
    ms = run(latch, stream)
    assert all(ms[40:])


def test_sticky_factor_matters_for_period_four():
    # The same trigger pattern with s forced to 0 (r_th = inf in the pure update):
    # standard decay alone releases once per period.
    beta_in, (beta_out, L_th) = 0.3, derived_constants(0.3, 2, 16)
    L = C = E = 0.0
    ms = []
    for k in range(120):
        L, C, E = latch_update(L, C, E, k % 4 == 0, beta_in=beta_in, beta_out=beta_out,
                               r_th=math.inf)  # s = E/(E + inf) = 0
        ms.append(L > L_th)
    assert ms[40:44].count(False) == 1


def test_periodic_triggers_latch_intermittently():
    latch = Latch(0.3, K=2, T=16)
    stream, d = [], 1.0
    for k in range(200):
        if k % 10 == 0:
            d = -d
        stream.append((0.004 * d, 0.0, 0.0))
    ms = run(latch, stream)
    # each event holds longer than an isolated one, and releases in between
    assert latched_run_lengths(ms[100:]) == [4] * 10


def test_grasp_reset_clears_state_and_direction():
    latch = Latch(0.3, K=2, T=16)
    run(latch, [EAST, NORTH, EAST, NORTH])
    assert latch.m and latch.L > 0 and latch.C > 0
    latch.reset()
    assert (latch.L, latch.C, latch.m) == (0.0, 0.0, False)
    # the stored direction is gone: the first reading after the reset cannot trigger
    assert latch.update(EAST) is False and latch.tau is False and math.isnan(latch.rho)


# ---------------------------------------------------------------- zero velocity

def test_static_stream_never_latches():
    latch = Latch(0.3, K=2, T=16)
    assert not any(run(latch, [ZERO] * 100))
    assert (latch.L, latch.C) == (0.0, 0.0)


def test_stop_and_go_in_one_direction_does_not_trigger():
    latch = Latch(0.3, K=2, T=16)
    stream = ([EAST] * 3 + [ZERO] * 3) * 10
    assert not any(run(latch, stream))


def test_direction_is_remembered_across_a_pause():
    latch = Latch(0.3, K=2, T=16)
    ms = run(latch, [EAST, EAST, ZERO, ZERO, ZERO, NORTH, NORTH, NORTH, NORTH])
    assert ms == [False] * 5 + [True, True, False, False]


def test_sub_epsilon_jitter_has_no_direction():
    latch = Latch(0.3, K=2, T=16)
    rng = np.random.default_rng(0)
    jitter = [tuple(rng.normal(0.0, 1e-7, 3)) for _ in range(50)]
    assert not any(run(latch, jitter))


# ---------------------------------------------------------------- invariants

vec = st.tuples(*[st.floats(-0.05, 0.05, allow_nan=False)] * 3)


@settings(max_examples=200, deadline=None)
@given(st.lists(vec, min_size=1, max_size=60), st.floats(0.05, 0.95),
       st.sampled_from(["prior", "paper"]))
def test_states_stay_in_unit_interval(stream, beta_in, sticky):
    latch = Latch(beta_in, K=2, T=16, sticky=sticky)
    for v in stream:
        m = latch.update(v)
        assert 0.0 <= latch.L <= 1.0 and 0.0 <= latch.C <= 1.0
        assert 0.0 <= latch.E <= latch.C
        assert m == (latch.L > latch.L_th)
        assert latch.tau == (latch.rho < 0.5)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(1e-4, 0.05), min_size=1, max_size=40),
       st.tuples(*[st.floats(-1, 1)] * 3).filter(lambda d: sum(x * x for x in d) > 1e-3))
def test_one_direction_never_latches_whatever_the_speed(speeds, d):
    # accelerating / decelerating along a fixed direction is not a direction shift
    latch = Latch(0.3, K=2, T=16)
    assert not any(latch.update(tuple(s * x for x in d)) for s in speeds)
