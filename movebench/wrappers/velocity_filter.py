"""A Kalman filter after a velocity source whose readings carry white noise (issue 11).

A tracker's raw per-step velocity reading -- the noisy :class:`~movebench.wrappers.velocity.OracleVelocity`
of the robustness studies -- has an error drawn afresh every step. PPC reads ``v`` at
each chunk reset and, for its second-order terms, an acceleration that the source can
only form as a second difference of two such readings: at the paper's "typical tracker"
noise (``sigma_v = 0.3``, ``sigma_theta = 20`` deg) the second difference's error is
~30 times MoveBench's largest target acceleration, and the exact second-order
correction (``0.5 a t^2`` over a 16-step chunk) turns it into offsets of tens of
centimetres. :class:`FilteredVelocity` is the filter a user puts after such a source:

* a per-axis Kalman filter on the state ``(v, a)`` (m/step, m/step^2) with white
  jerk of standard deviation ``jerk_std`` (m/step^3), fed each reading ``v`` with the
  source's own per-axis variance ``var`` as the measurement noise;
* it reports the posterior mean of ``v`` and ``a`` and their posterior variances
  (``var``, ``accel_var``), so PPC's confidence machinery sees what the filter knows:
  the pace filter (:mod:`ppc_opt.confidence`) gets a smaller ``v_var``, and the
  acceleration is shrunk by its signal-to-noise ratio
  (:func:`ppc_opt.confidence.accel_gain`) -- zero while the filter cannot tell it from
  noise;
* an exact reading (``var = 0``: the noise-free oracle, or a target at rest under
  multiplicative noise) passes through unchanged, bit for bit, and the filter restarts
  from it; a reading whose innovation fails a chi-square test (normalised innovation
  squared over the three axes above ``gate_nis``: a teleport, or a turn far larger
  than the noise) restarts it at that reading.

The filter's velocity lags a real change of the target's motion by a few steps; the
default ``jerk_std`` is set from MoveBench's motion (docs/wrapper.md "Velocity noise").
"""
from __future__ import annotations

import numpy as np

from movebench.wrappers.velocity import VelocityEstimate, VelocitySource, _check_pos, cap_norm

#: Innovation gate, NIS = |innovation|^2 / S: (8 sigma)^2. A per-axis ``var`` spreads
#: planar noise over three axes, so noise alone reaches a NIS of 1.5 chi2(2): this gate
#: is its 1e-9 tail (a 21.1 gate, chi2(3)'s 99.99 %, tripped on ~14 % of 200-step
#: episodes at sigma_v = 0.3, 20 deg). A teleport's capped reading gives NIS > 100.
GATE_NIS = 64.0

_F = np.array([[1.0, 1.0], [0.0, 1.0]])
_G = np.array([[0.5], [1.0]])


class FilteredVelocity:
    """Kalman filter on ``(v, a)`` after a source with white reading noise (module docstring).

    Parameters
    ----------
    source : VelocitySource
        The raw source (its ``update`` is called once per step; its ``var`` is the
        measurement variance, per axis, (m/step)^2).
    jerk_std : float
        Process noise: white jerk standard deviation (m/step^3). Default 5e-5
        (0.4 m/s^3 at 20 Hz): MoveBench's accelerations reach 9 cm/s^2 = 2.25e-4
        m/step^2 and change over seconds.
    accel0_std : float
        Acceleration standard deviation assumed at a (re)start (m/step^2); default
        1e-3 (0.4 m/s^2, four times MoveBench's largest).
    gate_nis : float
        Normalised innovation squared above which the filter restarts at the reading.
    cap_m : float, optional
        Cap of the reported ``|v|`` (m/step); default the source's ``cap_m``.

    Attributes
    ----------
    restarts : int
        Restarts in the current episode (innovation gate; exact readings not counted).
    """

    def __init__(self, source: VelocitySource, *, jerk_std: float = 5e-5, accel0_std: float = 1e-3,
                 gate_nis: float = GATE_NIS, cap_m: float | None = None) -> None:
        if not (callable(getattr(source, "update", None)) and callable(getattr(source, "reset", None))):
            raise ValueError("source: expected a velocity source with reset(seed) and update(obj_pos_m)")
        self.source = source
        self.jerk_std = _check_pos("jerk_std", jerk_std)
        self.accel0_std = _check_pos("accel0_std", accel0_std)
        self.gate_nis = _check_pos("gate_nis", gate_nis)
        cap = getattr(source, "cap_m", None) if cap_m is None else cap_m
        self.cap_m = None if cap is None else _check_pos("cap_m", cap)
        self._Q = self.jerk_std ** 2 * (_G @ _G.T)
        self.reset()

    @property
    def v_max_mps(self) -> float | None:
        """The source's speed cap (m/s), as every source reports it."""
        return getattr(self.source, "v_max_mps", None)

    def config(self) -> dict:
        inner = self.source.config() if callable(getattr(self.source, "config", None)) else {}
        return {**inner, "filter": "kalman_va", "jerk_std": self.jerk_std, "accel0_std": self.accel0_std,
                "gate_nis": self.gate_nis}

    def reset(self, seed: int | None = None) -> None:
        """New episode: reset the source (with ``seed``) and forget the filter state."""
        self.source.reset(seed)
        self._x: np.ndarray | None = None     # (2, 3): (v, a) per axis in columns
        self._P = np.zeros((2, 2))            # shared by the axes (same model, same noise)
        self.restarts = 0

    def _start(self, z: np.ndarray, R: float) -> None:
        self._x = np.zeros((2, 3))
        self._x[0] = z
        self._P = np.diag([R, self.accel0_std ** 2])

    def update(self, obj_pos_m: np.ndarray) -> VelocityEstimate:
        """Read the source for this step, filter, return the posterior estimate."""
        est = self.source.update(obj_pos_m)
        z = np.asarray(est.v, dtype=float)
        R = float(est.var)
        if R == 0.0 or self._x is None:
            # An exact reading (or the first one): it is the estimate; restart from it.
            self._start(z, R)
            return est
        x = _F @ self._x
        P = _F @ self._P @ _F.T + self._Q
        innov = z - x[0]
        S = P[0, 0] + R
        if float(innov @ innov) / S > self.gate_nis:
            self.restarts += 1
            self._start(z, R)
            return VelocityEstimate(z, None, R, 0.0)
        K = P[:, 0] / S
        self._x = x + np.outer(K, innov)
        self._P = P - np.outer(K, P[0, :])
        v = self._x[0].copy()
        if self.cap_m is not None:
            v = cap_norm(v, self.cap_m)
        return VelocityEstimate(v, self._x[1].copy(), float(self._P[0, 0]), float(self._P[1, 1]))
