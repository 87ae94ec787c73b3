"""Confidence: a scalar Kalman filter on the pace factor alpha (SPEC §4; paper App. A.7, D).

One filter step per chunk reset. State: the estimate ``x`` of alpha and its variance
``P`` (dimensionless, alpha units squared).

    predict   x- = 1 + (1 - beta_revert) (x - 1)        reversion toward alpha = 1
              P- = (1 - beta_revert)^2 P + Q
    gain      K_kal = P- / (P- + R)                      known before the measurement
    update    x = x- + K_kal (z - x-),   P = (1 - K_kal) P-

``beta_revert = 0`` is a random walk (the paper's default); ``beta_revert = 1`` forgets
the past and predicts the bare policy's pace (alpha = 1) each reset. The measurement
``z`` is the clamped closed-form alpha of the reset. Because the gain is known before
``z``, the wrapper passes ``lam = config.lam / K_kal`` to the correction (paper App.
A.7: uncertain signals shrink the spatial offsets), then feeds ``z`` through
:meth:`AlphaFilter.update` as the correction's ``alpha_filter`` hook.

Measurement noise ``R`` comes from the velocity source: a per-axis variance ``v_var``
of the target displacement in (m/step)^2. Since ``alpha - 1 = (v . dp_hat)/|dp|`` and
the variance of an isotropic vector's projection on a unit vector is its per-axis
variance, ``R = v_var / |dp|^2`` (:func:`measurement_variance`). The oracle has
``v_var = 0``: ``R = 0``, gain exactly 1, and alpha passes unchanged.

At the start of an episode the filter sits at ``x = 1`` with ``P = 0``, as if the
previous (virtual) reset had run the bare policy; the first gain is ``Q/(Q + R)``.

The acceleration channel has its own confidence (issue 11): a source that reports the
per-axis variance ``accel_var`` of its acceleration estimate gets the estimate shrunk
by its signal-to-noise ratio, ``a <- g a`` with the positive-part James-Stein factor
``g = max(0, 1 - 3 accel_var / |a|^2)`` (:func:`accel_gain`): ``|a|^2 - 3 accel_var`` is
the unbiased estimate of the signal's power, so ``g`` is the Wiener gain with that
estimate plugged in. An estimate no larger than its own noise gives ``g = 0`` (the
second-order terms are off for the reset); an exact source (``accel_var = 0``) gives
``g = 1`` and the acceleration passes unchanged.
"""
from __future__ import annotations

import math

from ppc_opt.errors import PPCInputError

#: Smallest gain used for ``lam = config.lam / K_kal``: caps lam at 1e6 * config.lam
#: (path offsets then at most n(n+1)/2 * 1e-6 of A*, 5.5e-5 at n = 10), so lam stays
#: finite when R is infinite (a noisy source and a chunk that plans no translation).
GAIN_FLOOR = 1e-6


def measurement_variance(v_var_m2: float, dp_norm2: float) -> float:
    """Velocity-source noise converted to alpha units: ``R = v_var / |dp|^2``.

    Parameters
    ----------
    v_var_m2 : float
        Per-axis variance of the target displacement estimate, (m/step)^2, >= 0.
    dp_norm2 : float
        ``|dp|^2`` of the reset's planned per-step TCP displacement, (m/step)^2.

    Returns
    -------
    float
        ``R`` (dimensionless^2); 0 for an exact source, ``inf`` when a noisy source
        meets a chunk that plans no translation (alpha is then not measurable).
    """
    if v_var_m2 == 0.0:
        return 0.0
    if dp_norm2 == 0.0:
        return math.inf
    return v_var_m2 / dp_norm2


def accel_gain(accel_norm2: float, accel_var: float) -> float:
    """Shrinkage factor of a noisy acceleration estimate (module docstring).

    Parameters
    ----------
    accel_norm2 : float
        ``|a|^2`` of the estimate, (m/step^2)^2.
    accel_var : float
        Per-axis variance of the estimate, (m/step^2)^2, >= 0.

    Returns
    -------
    float
        ``max(0, 1 - 3 accel_var / |a|^2)`` in [0, 1]; exactly 1 for ``accel_var = 0``
        and 0 for a zero estimate with noise.
    """
    if accel_var == 0.0:
        return 1.0
    if accel_norm2 <= 3.0 * accel_var:
        return 0.0
    return 1.0 - 3.0 * accel_var / accel_norm2


def kalman_gain(P_prior: float, R: float) -> float:
    """``P- / (P- + R)``, with the limits ``R = 0 -> 1`` and ``R = inf -> 0`` made exact."""
    if R == 0.0:
        return 1.0
    if math.isinf(R) or P_prior == 0.0:
        return 0.0
    return P_prior / (P_prior + R)


class AlphaFilter:
    """Scalar Kalman filter on alpha (module docstring for the model).

    Parameters
    ----------
    q : float
        Process noise variance ``Q`` per reset (alpha units^2, >= 0; paper 1.8).
    beta_revert : float
        Reversion rate toward alpha = 1 per reset, in [0, 1] (0: random walk).

    Attributes
    ----------
    x, P : float
        Posterior estimate of alpha and its variance.
    gain : float
        ``K_kal`` of the latest :meth:`predict`.
    measured : bool
        Whether the latest predict received a measurement.

    Examples
    --------
    >>> f = AlphaFilter(q=1.8, beta_revert=0.0)
    >>> f.predict(R=0.0), f.update(2.5)
    (1.0, 2.5)
    """

    __slots__ = ("q", "beta_revert", "x", "P", "_x_prior", "_P_prior", "_R", "gain", "measured")

    def __init__(self, q: float, beta_revert: float = 0.0) -> None:
        if not (q >= 0.0 and math.isfinite(q)):
            raise PPCInputError("q", "a finite process-noise variance >= 0 (alpha units^2)", q)
        if not 0.0 <= beta_revert <= 1.0:
            raise PPCInputError("beta_revert", "a reversion rate in [0, 1] per reset", beta_revert)
        self.q = float(q)
        self.beta_revert = float(beta_revert)
        self.reset()

    def reset(self) -> None:
        """Back to the episode-start prior ``x = 1, P = 0``."""
        self.x = 1.0
        self.P = 0.0
        self._x_prior = 1.0
        self._P_prior = 0.0
        self._R = 0.0
        self.gain = 1.0
        self.measured = False

    def snapshot(self) -> tuple:
        """The mutable state, for :meth:`restore` (the wrapper undoes a failed call)."""
        return (self.x, self.P, self._x_prior, self._P_prior, self._R, self.gain, self.measured)

    def restore(self, state: tuple) -> None:
        """Go back to a :meth:`snapshot`."""
        self.x, self.P, self._x_prior, self._P_prior, self._R, self.gain, self.measured = state

    def predict(self, R: float) -> float:
        """Advance one reset and return the gain ``K_kal`` a measurement of noise ``R`` gets.

        Until :meth:`update` is called the posterior is the prediction (a reset with no
        measurement, e.g. a bypassed one).
        """
        keep = 1.0 - self.beta_revert
        x = self.x if keep == 1.0 else 1.0 + keep * (self.x - 1.0)
        P = keep * keep * self.P + self.q
        self._x_prior = self.x = x
        self._P_prior = self.P = P
        self._R = R
        self.gain = kalman_gain(P, R)
        self.measured = False
        return self.gain

    def update(self, z: float) -> float:
        """Fuse the measurement ``z`` (alpha) of the current reset; return the estimate.

        With gain 1 the output is ``z`` itself (bit for bit); when ``z`` equals the
        prediction it is the prediction itself.
        """
        K = self.gain
        if K == 1.0:
            x = z
        else:
            x = self._x_prior + K * (z - self._x_prior)
        self.x = x
        self.P = (1.0 - K) * self._P_prior
        self.measured = True
        return x
