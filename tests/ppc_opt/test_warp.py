"""Time-compression application of a correction to a real chunk (SPEC §3)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from ppc_opt.closed_form import k_exec
from ppc_opt.warp import warp_batch, warp_chunk, warp_xyz, warp_xyz_with_slope


def reference_warp_xyz(xyz: np.ndarray, alpha: float, n: int) -> np.ndarray:
    """SPEC §3 by definition, one step at a time: integrate the row rate over [alpha k, alpha (k+1)).

    Row i covers model time [i, i+1) at rate xyz[i]; past the T rows the last row's
    rate continues (the documented extrapolation).
    """
    T = xyz.shape[0]
    out = np.zeros((n, 3))
    for k in range(n):
        a, b = alpha * k, alpha * (k + 1)
        for i in range(T):
            hi = b if i == T - 1 else min(b, i + 1)      # the last row extends to infinity
            lo = max(a, i)
            if hi > lo:
                out[k] += (hi - lo) * xyz[i]
    return out


def random_chunk(rng: np.random.Generator, T_policy: int = 20) -> np.ndarray:
    chunk = np.empty((T_policy, 7))
    chunk[:, :3] = rng.normal(0.0, 0.01, (T_policy, 3))
    chunk[:, 3:6] = rng.normal(0.0, 0.05, (T_policy, 3))
    chunk[:, 6] = rng.uniform(0.0, 1.0, T_policy)
    return chunk


alphas = st.floats(1.0, 8.0, allow_nan=False)
seeds = st.integers(0, 2**32 - 1)


@settings(max_examples=200, deadline=None)
@given(alpha=alphas, seed=seeds, T=st.integers(2, 16))
def test_matches_the_definition_including_extrapolation(alpha, seed, T):
    rng = np.random.default_rng(seed)
    chunk = random_chunk(rng, T + 3)
    n = k_exec(alpha, T, 2 if T >= 2 else 1, T)
    got = warp_xyz(chunk[:T, :3], alpha, n)
    np.testing.assert_allclose(got, reference_warp_xyz(chunk[:T, :3], alpha, n), rtol=0, atol=1e-15)


@settings(max_examples=200, deadline=None)
@given(alpha=alphas, seed=seeds)
def test_constant_chunk_gives_alpha_dp_plus_delta(alpha, seed):
    rng = np.random.default_rng(seed)
    dp = rng.normal(0.0, 0.01, 3)
    chunk = np.tile(np.concatenate([dp, [0.1, -0.2, 0.3, 1.0]]), (16, 1))
    n = k_exec(alpha, 16, 2, 10)
    deltas = rng.normal(0.0, 0.003, (n, 3))
    out = warp_chunk(chunk, alpha, n, deltas, 16)
    np.testing.assert_allclose(out[:, :3], alpha * dp + deltas, rtol=0, atol=1e-16 + 1e-14 * np.abs(dp).max())
    np.testing.assert_array_equal(out[:, 3:], chunk[:n, 3:])


def test_constant_chunk_past_the_entered_rows():
    # alpha * n > T (K_exec uses ceil): the last row's rate continues, rows past T unread.
    dp = np.array([0.01, -0.004, 0.002])
    chunk = np.tile(np.concatenate([dp, [0.0, 0.0, 0.0, 1.0]]), (20, 1))
    chunk[16:, :3] = 99.0                                   # never entered: must not leak in
    alpha = 3.0
    n = math.ceil(16 / alpha)                               # 6 steps = 18 model steps > 16
    out = warp_chunk(chunk, alpha, n, np.zeros((n, 3)), 16)
    np.testing.assert_allclose(out[:, :3], np.tile(alpha * dp, (n, 1)), rtol=1e-13, atol=0)


def test_hand_computed_fractional_rows():
    # Rows 1, 2, 4, 8 (x only), alpha = 1.5: step 0 = row0 + half row1 = 1 + 1 = 2;
    # step 1 = half row1 + row2 = 1 + 4 = 5; step 2 = row 3 + half of row 4 (past T=4:
    # row 3's rate continues) = 8 + 4 = 12.
    chunk = np.zeros((4, 7))
    chunk[:, 0] = [1.0, 2.0, 4.0, 8.0]
    chunk[:, 6] = [10.0, 11.0, 12.0, 13.0]
    out = warp_chunk(chunk, 1.5, 3, np.zeros((3, 3)), 4)
    np.testing.assert_allclose(out[:, 0], [2.0, 5.0, 12.0], rtol=0, atol=1e-15)
    # Rotation/gripper from row floor(1.5 k) = 0, 1, 3.
    np.testing.assert_array_equal(out[:, 6], [10.0, 11.0, 13.0])


@settings(max_examples=100, deadline=None)
@given(alpha=alphas, seed=seeds)
def test_total_translation_is_the_chunk_integral(alpha, seed):
    # Summed output = the chunk's planned translation over [0, alpha n).
    rng = np.random.default_rng(seed)
    chunk = random_chunk(rng, 16)
    n = max(1, math.floor(16 / alpha))                      # alpha n <= T: no extrapolation
    total = warp_xyz(chunk[:, :3], alpha, n).sum(axis=0)
    end = alpha * n
    full = int(math.floor(end))
    expect = chunk[:full, :3].sum(axis=0) + (end - full) * (chunk[full, :3] if full < 16 else 0.0)
    np.testing.assert_allclose(total, expect, rtol=0, atol=1e-14)


def test_identity_is_bit_for_bit():
    rng = np.random.default_rng(3)
    chunk = random_chunk(rng, 20)
    chunk[0, 0] = -0.0
    chunk[1, 2] = 1e-310                                    # subnormal
    out = warp_chunk(chunk, 1.0, 10, np.zeros((10, 3)), 16)
    assert out.tobytes() == chunk[:10].tobytes()
    assert not np.shares_memory(out, chunk)


def test_alpha_one_adds_deltas_to_the_rows():
    rng = np.random.default_rng(4)
    chunk = random_chunk(rng, 16)
    deltas = rng.normal(0.0, 0.001, (10, 3))
    out = warp_chunk(chunk, 1.0, 10, deltas, 16)
    np.testing.assert_array_equal(out[:, :3], chunk[:10, :3] + deltas)
    np.testing.assert_array_equal(out[:, 3:], chunk[:10, 3:])


@pytest.mark.parametrize("seed", range(5))
def test_batch_equals_single_exactly(seed):
    rng = np.random.default_rng(seed)
    B, T = 64, 16
    chunks = np.stack([random_chunk(rng, 18) for _ in range(B)])
    alpha = rng.uniform(1.0, 8.0, B)
    alpha[:8] = 1.0                                         # uncompressed rows, some with deltas
    n = np.array([k_exec(a, T, 2, 10) for a in alpha])
    deltas = rng.normal(0.0, 0.002, (B, int(n.max()), 3))
    deltas[:4] = 0.0                                        # identity rows
    for b in range(B):
        deltas[b, n[b]:] = 0.0
    out = warp_batch(chunks, alpha, n, deltas, T)
    for b in range(B):
        single = warp_chunk(chunks[b], float(alpha[b]), int(n[b]), deltas[b, : n[b]], T)
        assert out[b, : n[b]].tobytes() == single.tobytes(), b
        assert not out[b, n[b]:].any()


@settings(max_examples=150, deadline=None)
@given(alpha=st.floats(1.0, 6.0), seed=seeds)
def test_slope_is_the_alpha_derivative(alpha, seed):
    rng = np.random.default_rng(seed)
    xyz = random_chunk(rng, 16)[:, :3]
    n = k_exec(alpha, 16, 2, 10)
    base, slope = warp_xyz_with_slope(xyz, alpha, n)
    np.testing.assert_array_equal(base, warp_xyz(xyz, alpha, n))
    h = 1e-7
    k = np.arange(n + 1)
    assume(np.array_equal(np.floor((alpha + h) * k), np.floor(alpha * k)))  # no row boundary within h
    fd = (warp_xyz(xyz, alpha + h, n) - base) / h           # piecewise linear: forward difference exact
    np.testing.assert_allclose(slope, fd, rtol=0, atol=1e-8)
    const = np.tile(xyz[0], (16, 1))
    np.testing.assert_allclose(warp_xyz_with_slope(const, alpha, n)[1], np.tile(xyz[0], (n, 1)), rtol=1e-12)
