"""Bidirectional Decoding (Liu et al. 2024, "Bidirectional Decoding: Improving Action
Chunking via Closed-Loop Resampling", arXiv:2408.17355; SPEC §7; paper App. D).

At each chunk boundary BID draws ``N`` chunks from a stochastic policy and executes
the one that minimises

    L(a) = L_B(a) + L_F(a)

* **backward coherence** ``L_B``: distance to the previous decision over the overlap
  window, ``sum_{j < W} w_j ||a_j - prior_j||`` with ``w_j = decay^j`` normalised,
  where ``prior`` are the previous chosen chunk's planned, not yet executed actions
  for the same ticks. The official implementation first keeps only the ``N //
  num_mode`` samples with the smallest ``L_B`` and applies the forward criterion to
  those;
* **forward contrast** ``L_F``: mean distance to the nearest other samples of the
  (strong) policy minus mean distance to the nearest samples of a weak policy
  (an early checkpoint), ``dist(a, b) = mean_j ||a_j - b_j||_2`` over the chunk.

This follows the reference code (``YuejiangLIU/bid_diffusion``,
``diffusion_policy/sampler/multi.py``, ``bidirectional_sampler``; decay 0.5 as in its
``script/eval_bid.sh``) with these documented differences (docs/evaluation.md):

* the paper's MoveBench deployment: ``n_samples = 4``, ``horizon = 10``, overlap
  window 4. ``num_mode`` defaults to 2 (the reference script's 3 would keep
  ``4 // 3 = 1`` sample after the backward step and leave nothing to contrast);
* the weak policy is optional (``weak_policy=None``: no negative term, as the
  reference code allows); MoveBench ships no early checkpoint;
* the negative term is the mean distance from candidate ``a`` to *its* nearest weak
  samples. The reference code indexes that matrix along the other axis (weak sample
  ``i``'s distance to the strong samples is subtracted from strong sample ``i``),
  which only coincides with the paper's formula for symmetric draws;
* distances are over the live rows (from the delivery tick on: under inference
  latency the stale rows are never executed) of the raw 7-D actions, as the reference
  code uses unnormalised actions;
* one sampling call (``N`` draws in one batch, plus the weak policy's) counts as one
  policy call and costs the same latency as any other call;
* ``noise_scale`` (optional) is the sampling temperature of BID's draws on a flow
  policy (``FlowChunkPolicy.noise_scale``, ``x_0 = noise_scale * eps``) for its calls
  only: a policy shipped at temperature 0 (deterministic, the shipped flow checkpoint)
  gives ``N`` identical draws and BID nothing to choose between; the policy's other
  users (and its own default) are unchanged.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from movebench.policies.base import Snapshot, StochasticChunkPolicy, check_chunks, chunk_size_of
from movebench.wrappers.base import OPEN_GRIPPER, PlanWrapper
from movebench.wrappers.latency import DEFAULT_DELAY_STEPS, DEFAULT_TIMING, PendingChunk
from movebench.wrappers.open_loop import HORIZON_CAP

N_SAMPLES = 4
OVERLAP = 4
DECAY = 0.5
NUM_MODE = 2


def chunk_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``D[i, j] = mean_t ||a[i, t] - b[j, t]||_2`` for ``a (N, L, 7)``, ``b (M, L, 7)`` -> ``(N, M)``."""
    return np.linalg.norm(a[:, None] - b[None, :], axis=-1).mean(axis=-1)


def _mean_nearest(D: np.ndarray, k: int, skip_self: bool) -> np.ndarray:
    """Mean of the ``k`` smallest entries of each row (after the row's own zero if ``skip_self``)."""
    if k <= 0:
        return np.zeros(D.shape[0])
    s = np.sort(D, axis=1)
    s = s[:, 1:k + 1] if skip_self else s[:, :k]
    return s.mean(axis=1) if s.shape[1] else np.zeros(D.shape[0])


def bid_select(candidates: np.ndarray, prior: np.ndarray | None, weak: np.ndarray | None = None, *,
               decay: float = DECAY, num_mode: int = NUM_MODE) -> tuple[int, dict[str, Any]]:
    """Pick one of ``N`` candidate chunks by backward coherence + forward contrast.

    Parameters
    ----------
    candidates : (N, L, 7) array
        Strong-policy samples (live rows only).
    prior : (W, 7) array or None
        Previous decision's planned actions for the first ``W`` ticks of the
        candidates (W <= L; None or W = 0 at the first chunk: no backward term).
    weak : (M, L, 7) array or None
        Weak-policy samples for the negative term.
    decay : float
        Backward weights ``decay^j``, normalised.
    num_mode : int
        The backward step keeps ``max(1, N // num_mode)`` candidates.

    Returns
    -------
    (index, info)
        Index into ``candidates``; ``info`` holds ``backward``, ``positive``,
        ``negative`` (per kept candidate) and ``kept`` (their indices).
    """
    N = candidates.shape[0]
    keep = np.arange(N)
    backward = np.zeros(N)
    weak_keep = weak
    if prior is not None and prior.shape[0] > 0:
        W = prior.shape[0]
        w = decay ** np.arange(W, dtype=float)
        w /= w.sum()
        backward = np.linalg.norm(candidates[:, :W] - prior[None], axis=-1) @ w
        n_keep = max(1, N // num_mode)
        keep = np.argsort(backward, kind="stable")[:n_keep]
        if weak is not None:
            wb = np.linalg.norm(weak[:, :W] - prior[None], axis=-1) @ w
            weak_keep = weak[np.argsort(wb, kind="stable")[:max(1, weak.shape[0] // num_mode)]]
    kept = candidates[keep]
    K = kept.shape[0]
    positive = _mean_nearest(chunk_distances(kept, kept), K // 2, skip_self=True)
    if weak_keep is not None:
        negative = _mean_nearest(chunk_distances(kept, weak_keep), max(1, weak_keep.shape[0] // 2), skip_self=False)
    else:
        negative = np.zeros(K)
    score = backward[keep] + positive - negative
    best = int(keep[int(np.argmin(score))])
    return best, {"kept": keep.tolist(), "backward": backward[keep].tolist(), "positive": positive.tolist(),
                  "negative": negative.tolist()}


class BidirectionalDecodingWrapper(PlanWrapper):
    """BID on a stochastic chunk policy (module docstring for the criterion).

    Parameters
    ----------
    policy : StochasticChunkPolicy
        Must implement ``sample_chunks(obs, n, rng)``.
    n_samples : int
        Draws per chunk boundary ``N``.
    horizon : int
        Execution horizon (env steps per chunk), capped at 10 as every baseline.
    overlap : int
        Backward-coherence window ``W`` (env steps).
    decay : float
        Backward weight decay per step.
    num_mode : int
        ``N // num_mode`` candidates survive the backward step.
    weak_policy : StochasticChunkPolicy, optional
        Source of negative samples (same chunk size).
    delay_steps : int
        Inference latency (env steps).
    noise_scale : float, optional
        Temperature of BID's draws (a policy with a ``noise_scale`` attribute, e.g.
        :class:`movebench.policies.flow.FlowChunkPolicy`); None: the policy's own.
    """

    name = "bid"

    def __init__(self, policy: StochasticChunkPolicy, *, n_samples: int = N_SAMPLES, horizon: int = HORIZON_CAP,
                 overlap: int = OVERLAP, decay: float = DECAY, num_mode: int = NUM_MODE,
                 weak_policy: StochasticChunkPolicy | None = None, delay_steps: int = DEFAULT_DELAY_STEPS, timing: str = DEFAULT_TIMING,
                 initial_gripper: float = OPEN_GRIPPER, noise_scale: float | None = None) -> None:
        super().__init__(policy, delay_steps=delay_steps, timing=timing, initial_gripper=initial_gripper)
        if not callable(getattr(policy, "sample_chunks", None)):
            raise ValueError(f"policy: BID needs a stochastic policy with sample_chunks(obs, n, rng); "
                             f"{type(policy).__name__} has none")
        for nm, val in (("n_samples", n_samples), ("horizon", horizon), ("overlap", overlap), ("num_mode", num_mode)):
            if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val < 1:
                raise ValueError(f"{nm}: expected an int >= 1, got {val!r}")
        if not 0.0 < float(decay) <= 1.0:
            raise ValueError(f"decay: expected a weight decay in (0, 1], got {decay!r}")
        if weak_policy is not None:
            if not callable(getattr(weak_policy, "sample_chunks", None)):
                raise ValueError("weak_policy: expected a stochastic policy with sample_chunks(obs, n, rng)")
            if chunk_size_of(weak_policy) != self.chunk_size:
                raise ValueError(f"weak_policy.chunk_size: expected {self.chunk_size} (the policy's), "
                                 f"got {weak_policy.chunk_size}")
        if noise_scale is not None:
            if not isinstance(getattr(policy, "noise_scale", None), float):
                raise ValueError(f"noise_scale: {type(policy).__name__} has no sampling temperature "
                                 f"(a flow policy's noise_scale); leave it None")
            if not (np.isfinite(noise_scale) and noise_scale >= 0.0):
                raise ValueError(f"noise_scale: expected a finite temperature >= 0, got {noise_scale!r}")
        self.noise_scale = None if noise_scale is None else float(noise_scale)
        self.n_samples = int(n_samples)
        self.horizon = min(int(horizon), self.chunk_size)
        self.overlap = int(overlap)
        self.decay = float(decay)
        self.num_mode = int(num_mode)
        self.weak_policy = weak_policy

    def config(self) -> dict[str, Any]:
        return {**super().config(), "n_samples": self.n_samples, "horizon": self.horizon, "overlap": self.overlap,
                "decay": self.decay, "num_mode": self.num_mode, "weak_policy": self.weak_policy is not None,
                "noise_scale": self.noise_scale}

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        if self.weak_policy is not None:
            self.weak_policy.reset(seed)

    def _reset_state(self, seed: int | None) -> None:
        super()._reset_state(seed)
        self._rng = np.random.default_rng(seed)
        self._prev: tuple[int, np.ndarray] | None = None  # (row-0 tick, chosen chunk)

    def _query(self, obs: Snapshot) -> np.ndarray:
        who = type(self.policy).__name__
        own = getattr(self.policy, "noise_scale", None)
        if self.noise_scale is not None:
            self.policy.noise_scale = self.noise_scale
        try:
            draws = check_chunks(self.policy.sample_chunks(obs, self.n_samples, self._rng),
                                 self.n_samples, self.chunk_size, who)
        finally:
            if self.noise_scale is not None:
                self.policy.noise_scale = own
        if self.weak_policy is not None:
            weak = check_chunks(self.weak_policy.sample_chunks(obs, self.n_samples, self._rng),
                                self.n_samples, self.chunk_size, type(self.weak_policy).__name__)
            draws = np.concatenate([draws, weak])
        return draws

    def _plan_rows(self, chunk: np.ndarray, stale: int, pending: PendingChunk,
                   obs: Snapshot) -> tuple[np.ndarray, dict[str, Any]]:
        strong = chunk[:self.n_samples, stale:]
        weak = chunk[self.n_samples:, stale:] if self.weak_policy is not None else None
        prior = None
        if self._prev is not None:
            s, prev = self._prev
            lo = obs.tick - s
            prior = prev[lo:lo + min(self.overlap, strong.shape[1])]
        best, info = bid_select(strong, prior, weak, decay=self.decay, num_mode=self.num_mode)
        chosen = chunk[best]
        self._prev = (pending.row0_tick, chosen)
        info["chosen"] = best
        info["overlap_rows"] = 0 if prior is None else int(prior.shape[0])
        return chosen[stale:stale + self.horizon], info
