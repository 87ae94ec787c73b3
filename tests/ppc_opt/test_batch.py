"""``correct_batch`` equals ``correct`` row by row (closed form)."""
from __future__ import annotations

import numpy as np
import pytest

from ppc_opt.config import PPCConfig
from ppc_opt.correct import BatchCorrection, _correct, correct_batch


def batch_inputs(seed: int, B: int = 96, T_policy: int = 18):
    rng = np.random.default_rng(seed)
    chunks = np.empty((B, T_policy, 7))
    dp = rng.normal(0.0, 1.0, (B, 3))
    dp *= (rng.uniform(0.002, 0.02, B) / np.linalg.norm(dp, axis=1))[:, None]
    chunks[:, :, :3] = dp[:, None, :] + rng.normal(0.0, 0.002, (B, T_policy, 3))
    chunks[:, :, 3:6] = rng.normal(0.0, 0.02, (B, T_policy, 3))
    chunks[:, :, 6] = rng.uniform(0.0, 1.0, (B, T_policy))
    v = rng.normal(0.0, 0.01, (B, 3))
    accel = rng.normal(0.0, 0.001, (B, 3))
    if B > 8:
        v[:5] = 0.0                                          # static targets
        v[5] *= 100.0                                        # capped
        v[6] = -dp[6]                                        # antagonistic: alpha clamped to 1
        v[7] = 20 * dp[7]                                    # chunk budget
        chunks[8, :, :3] = 0.0                               # holding still
        accel[:3] = 0.0
    return chunks, v, accel


def assert_batch_equals_loop(bc: BatchCorrection, chunks, v, accel, dp=None, **kw):
    B = chunks.shape[0]
    assert bc.chunk.shape == (B, int(bc.k_exec.max()), 7)
    for b in range(B):
        c = _correct(chunks[b], v[b], accel=None if accel is None else accel[b],
                    dp=None if dp is None else dp[b], **kw)
        n = c.k_exec
        assert bc.k_exec[b] == n, b
        # Equal up to rounding: the vectorised dot products (einsum) and the single-chunk
        # ones (@) may differ in the last bit.
        assert bc.alpha[b] == pytest.approx(c.alpha, rel=1e-14, abs=0), b
        np.testing.assert_allclose(bc.chunk[b, :n], c.chunk, rtol=1e-12, atol=1e-16, err_msg=str(b))
        np.testing.assert_allclose(bc.deltas[b, :n], c.deltas, rtol=1e-12, atol=1e-16, err_msg=str(b))
        np.testing.assert_allclose(bc.residual[b], c.residual, rtol=1e-12, atol=1e-16, err_msg=str(b))
        np.testing.assert_array_equal(bc.dp[b], c.dp)
        assert not bc.chunk[b, n:].any() and not bc.deltas[b, n:].any()
        if not v[b].any() and (accel is None or not accel[b].any()):
            assert bc.chunk[b, :n].tobytes() == chunks[b, :n].tobytes()     # identity, bit for bit


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("second_order", [False, True])
def test_batch_equals_loop(seed, second_order):
    chunks, v, accel = batch_inputs(seed)
    accel = accel if second_order else None
    assert_batch_equals_loop(correct_batch(chunks, v, accel=accel), chunks, v, accel)


def test_batch_with_dp_lam_cap_and_config():
    chunks, v, accel = batch_inputs(9)
    rng = np.random.default_rng(9)
    dp = rng.normal(0.0, 0.01, (chunks.shape[0], 3))
    cfg = PPCConfig(T=12, K=3, H_eff=8, lam=0.3)
    bc = correct_batch(chunks, v, accel=accel, dp=dp, config=cfg, lam=2.5, kexec_cap=5)
    assert bc.k_exec.max() <= 5
    assert_batch_equals_loop(bc, chunks, v, accel, dp=dp, config=cfg, lam=2.5, kexec_cap=5)


@pytest.mark.parametrize("variant", [dict(use_alpha=False), dict(use_delta=False), dict(path_profile="linear"),
                                     dict(delta_perp_projection=False), dict(alpha_cos_theta=False),
                                     dict(second_order="paper"), dict(second_order="off")])
def test_batch_equals_loop_for_every_ablation(variant):
    chunks, v, accel = batch_inputs(4, B=40)
    cfg = PPCConfig(**variant)
    assert_batch_equals_loop(correct_batch(chunks, v, accel=accel, config=cfg), chunks, v, accel, config=cfg)


def test_batch_of_one():
    chunks, v, accel = batch_inputs(2, B=1)
    assert_batch_equals_loop(correct_batch(chunks, v), chunks, v, None)
