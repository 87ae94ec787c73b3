"""Target-velocity sources for PPC (SPEC §7; paper App. D "Oracle velocity source").

Every source has the same interface, fed the *true* object position once per env
step (the source decides what it may see of it)::

    src.reset(seed)
    est = src.update(obj_pos_m)        # VelocityEstimate(v, accel, var)

Units are per env step: ``v`` in m/step, ``accel`` in m/step^2, ``var`` the per-axis
variance of ``v`` in (m/step)^2 -- what :meth:`ppc_opt.PPC.correct` takes as
``v_var`` for its confidence filter (``ppc_opt.confidence``).

* :class:`OracleVelocity` -- the paper's source: the one-step finite difference of the
  simulator's ground-truth position, capped at ``V_max dt``; optional multiplicative
  magnitude noise ``sigma_v`` and direction noise ``sigma_theta_deg`` for robustness
  studies (``var`` is then the noise's expected per-axis variance).
* :class:`TrackerVelocity` -- a tracker stand-in: positions observed with Gaussian
  noise ``sigma_p`` and filtered by a per-axis Kalman filter (constant velocity, or
  constant acceleration for an ``accel`` estimate), reporting its own posterior
  velocity variance.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np

from movebench.envs.constants import DT_S  # noqa: F401  (the control period, re-exported)

#: xArm6 TCP speed limit (m/s): with the control period ``DT_S`` (s), the signal cap.
V_MAX_MPS = 1.0


@dataclass(frozen=True)
class VelocityEstimate:
    """One step's target-motion estimate.

    Attributes
    ----------
    v : (3,) array
        Target displacement per env step (m/step), world frame.
    accel : (3,) array or None
        Target acceleration (m/step^2); None when the source has none (yet).
    var : float
        Per-axis variance of ``v`` ((m/step)^2); 0 for an exact source.
    accel_var : float
        Per-axis variance of ``accel`` ((m/step^2)^2); 0 for an exact source (or when
        ``accel`` is None). PPC shrinks the acceleration by its signal-to-noise ratio
        (:func:`ppc_opt.confidence.accel_gain`).
    """

    v: np.ndarray
    accel: np.ndarray | None
    var: float
    accel_var: float = 0.0


class VelocitySource(Protocol):
    """What the PPC adapter reads (module docstring)."""

    def reset(self, seed: int | None = None) -> None: ...

    def update(self, obj_pos_m: np.ndarray) -> VelocityEstimate: ...


def _pos3(x: object) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"obj_pos_m: expected a finite (3,) position in m, got shape {a.shape}")
    return a


def cap_norm(v: np.ndarray, cap: float) -> np.ndarray:
    """``v`` scaled down to norm ``cap`` when longer (direction kept)."""
    n = float(np.linalg.norm(v))
    return v * (cap / n) if n > cap else v


def _check_pos(name: str, x: float) -> float:
    x = float(x)
    if not (x > 0.0 and math.isfinite(x)):
        raise ValueError(f"{name}: expected a finite value > 0, got {x!r}")
    return x


def _check_nonneg(name: str, x: float, unit: str) -> float:
    x = float(x)
    if not (x >= 0.0 and math.isfinite(x)):
        raise ValueError(f"{name}: expected a finite value >= 0 ({unit}), got {x!r}")
    return x


def minmod(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per axis: the smaller magnitude of ``a`` and ``b`` where they agree in sign, else 0."""
    return np.where(a * b > 0.0, np.sign(a) * np.minimum(np.abs(a), np.abs(b)), 0.0)


def rotate(v: np.ndarray, axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Rodrigues rotation of ``v`` about the unit ``axis`` by ``angle_rad``."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return v * c + np.cross(axis, v) * s + axis * float(axis @ v) * (1.0 - c)


class OracleVelocity:
    """Finite difference of the true position, capped at ``V_max dt`` (paper App. D).

    Parameters
    ----------
    v_max_mps : float
        Speed cap (m/s); the signal is capped at ``v_max_mps * dt_s`` per step.
    dt_s : float
        Control period (s).
    sigma_v : float
        Relative magnitude noise: ``|v| <- |v| * max(0, 1 + sigma_v * N(0, 1))``.
    sigma_theta_deg : float
        Direction noise (degrees, standard deviation of the rotation angle).
    direction_noise : {"planar", "3d"}
        ``"planar"`` (default): rotate about the world z axis, so planar motion stays
        in the table plane, as a top-down tracker's error would. ``"3d"``: about a
        uniformly random axis perpendicular to ``v``.
    seed : int, optional
        Noise seed; :meth:`reset` with a seed replaces it.
    limit_accel : bool
        False (default): ``accel`` is the latest second difference. True: the minmod
        of the last two second differences, per axis (the slope limiter of TVD
        schemes): their smaller value where they agree in sign, else 0. A sustained
        acceleration passes unchanged (two equal differences); a velocity step (a
        stop, a start, a new heading, a jump) is one isolated difference and gives 0,
        so PPC does not extrapolate it as ``a t^2 / 2`` over a chunk
        (docs/wrapper.md "The acceleration of a velocity step").

    Notes
    -----
    The first update of an episode has no previous position: ``v = 0``. ``accel`` is
    the second difference (m/step^2) of the capped signal, None until two
    differences exist (from the third update on; the first update's ``v = 0`` is not
    a difference). ``var`` is 0 without noise; with noise it is the noise's
    expected per-axis variance at the current speed,
    ``|v|^2 (sigma_v^2 + 2 (1 - exp(-sigma_theta^2 / 2))) / 3`` (magnitude and angle
    errors of a rotated vector, split over three axes). The noise is white (drawn
    afresh each step), so ``accel_var`` is the sum of the two readings' ``var``.
    A noisy reading is what a tracker would deliver before any filtering:
    :class:`movebench.wrappers.velocity_filter.FilteredVelocity` is the filter the
    evaluation puts after it by default (``make_velocity``).
    """

    def __init__(self, v_max_mps: float = V_MAX_MPS, dt_s: float = DT_S, sigma_v: float = 0.0,
                 sigma_theta_deg: float = 0.0, direction_noise: Literal["planar", "3d"] = "planar",
                 seed: int | None = None, limit_accel: bool = False) -> None:
        self.v_max_mps = _check_pos("v_max_mps", v_max_mps)
        self.dt_s = _check_pos("dt_s", dt_s)
        self.sigma_v = _check_nonneg("sigma_v", sigma_v, "relative")
        self.sigma_theta_deg = _check_nonneg("sigma_theta_deg", sigma_theta_deg, "deg")
        if direction_noise not in ("planar", "3d"):
            raise ValueError(f"direction_noise: expected 'planar' or '3d', got {direction_noise!r}")
        self.direction_noise = direction_noise
        if limit_accel not in (0, 1):  # bool, or the 0 / 1 of a velocity spec text
            raise ValueError(f"limit_accel: expected True or False (0 or 1), got {limit_accel!r}")
        self.limit_accel = bool(limit_accel)
        self._seed = seed
        self.reset(seed)

    @property
    def cap_m(self) -> float:
        """Per-step cap ``V_max dt`` (m/step)."""
        return self.v_max_mps * self.dt_s

    @property
    def noisy(self) -> bool:
        return self.sigma_v > 0.0 or self.sigma_theta_deg > 0.0

    def config(self) -> dict:
        cfg = {"source": "oracle", "v_max_mps": self.v_max_mps, "dt_s": self.dt_s, "sigma_v": self.sigma_v,
               "sigma_theta_deg": self.sigma_theta_deg, "direction_noise": self.direction_noise}
        if self.limit_accel:  # only when set: the default's record headers stay as they were
            cfg["limit_accel"] = True
        return cfg

    def reset(self, seed: int | None = None) -> None:
        """New episode (forget the previous position); reseed the noise when ``seed`` is given."""
        self._rng = np.random.default_rng(self._seed if seed is None else seed)
        self._prev: np.ndarray | None = None
        self._prev_v: np.ndarray | None = None
        self._prev_var = 0.0
        self._prev_diff: np.ndarray | None = None

    def _noise(self, v: np.ndarray) -> np.ndarray:
        speed = float(np.linalg.norm(v))
        if speed == 0.0:
            return v
        if self.sigma_v > 0.0:
            v = v * max(0.0, 1.0 + self.sigma_v * self._rng.standard_normal())
        if self.sigma_theta_deg > 0.0:
            angle = math.radians(self.sigma_theta_deg) * self._rng.standard_normal()
            if self.direction_noise == "planar":
                axis = np.array([0.0, 0.0, 1.0])
            else:
                r = self._rng.standard_normal(3)
                u = v / np.linalg.norm(v)
                axis = r - (r @ u) * u
                axis /= np.linalg.norm(axis)
            v = rotate(v, axis, angle)
        return v

    def update(self, obj_pos_m: np.ndarray) -> VelocityEstimate:
        """Read the true position of this step; return the estimate (module docstring)."""
        p = _pos3(obj_pos_m)
        first = self._prev is None
        if first:
            v = np.zeros(3)
        else:
            v = cap_norm(p - self._prev, self.cap_m)
        self._prev = p
        var = 0.0
        if self.noisy:
            th = math.radians(self.sigma_theta_deg)
            var = float(v @ v) * (self.sigma_v ** 2 + 2.0 * (1.0 - math.exp(-th * th / 2.0))) / 3.0
            v = self._noise(v)
        accel = None if self._prev_v is None else v - self._prev_v
        accel_var = 0.0 if accel is None else var + self._prev_var
        if not first:  # the first reading's v = 0 is no difference: no acceleration from it
            self._prev_v = v
            self._prev_var = var
        if self.limit_accel and accel is not None:
            diff, prev = accel, self._prev_diff
            self._prev_diff = diff
            accel = np.zeros(3) if prev is None else minmod(diff, prev)
        return VelocityEstimate(v, accel, var, accel_var)


def _kalman_model(order: int, q: float) -> tuple[np.ndarray, np.ndarray]:
    """Discrete white-noise model per axis, ``dt = 1`` step: (F, Q).

    ``order = 2``: state (p, v), white acceleration of variance ``q`` (m/step^2)^2.
    ``order = 3``: state (p, v, a), white jerk of variance ``q`` (m/step^3)^2.
    """
    if order == 2:
        F = np.array([[1.0, 1.0], [0.0, 1.0]])
        G = np.array([[0.5], [1.0]])
    else:
        F = np.array([[1.0, 1.0, 0.5], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
        G = np.array([[1.0 / 6.0], [0.5], [1.0]])
    return F, q * (G @ G.T)


class TrackerVelocity:
    """Kalman-filtered velocity from noisy position observations (a tracker stand-in).

    Parameters
    ----------
    sigma_p_m : float
        Standard deviation of the position observation noise (m), per axis.
    model : {"cv", "ca"}
        Constant-velocity (``accel`` None) or constant-acceleration (``accel``
        estimated) per-axis filter.
    process_std : float
        White acceleration (cv, m/step^2) or jerk (ca, m/step^3) standard deviation.
        Default 1e-3 m/step^2 (0.4 m/s^2 at 20 Hz): MoveBench's accelerations reach
        9 cm/s^2 = 2.25e-4 m/step^2 and random-walk turns change v by 5 cm/s at once.
    v_max_mps, dt_s : float
        Cap of the reported velocity, as the oracle's.
    jump_m : float
        Innovation norm above which the filter restarts at the new observation
        (a teleport; the nu_t gate sees the jump in the simulator's velocity).
    seed : int, optional
        Observation-noise seed; :meth:`reset` with a seed replaces it.

    Notes
    -----
    The filter starts at the first observation with velocity 0 and velocity
    variance ``(V_max dt)^2`` (anything up to the speed cap), so the reported
    ``var`` starts large and shrinks as the filter converges: PPC's confidence
    filter then starts cautious (small Kalman gain, large lambda) by itself.
    ``var`` is the posterior velocity variance of one axis (the three axes have the
    same model and noise, hence the same variance).
    """

    def __init__(self, sigma_p_m: float = 0.002, *, model: Literal["cv", "ca"] = "cv",
                 process_std: float = 1e-3, v_max_mps: float = V_MAX_MPS, dt_s: float = DT_S,
                 jump_m: float = 0.05, seed: int | None = None) -> None:
        self.sigma_p_m = _check_nonneg("sigma_p_m", sigma_p_m, "m")
        if model not in ("cv", "ca"):
            raise ValueError(f"model: expected 'cv' or 'ca', got {model!r}")
        self.model = model
        self.process_std = _check_pos("process_std", process_std)
        self.v_max_mps = _check_pos("v_max_mps", v_max_mps)
        self.dt_s = _check_pos("dt_s", dt_s)
        self.jump_m = _check_pos("jump_m", jump_m)
        self._order = 2 if model == "cv" else 3
        self._F, self._Q = _kalman_model(self._order, self.process_std ** 2)
        self._seed = seed
        self.reset(seed)

    @property
    def cap_m(self) -> float:
        return self.v_max_mps * self.dt_s

    def config(self) -> dict:
        return {"source": "tracker", "sigma_p_m": self.sigma_p_m, "model": self.model,
                "process_std": self.process_std, "v_max_mps": self.v_max_mps, "dt_s": self.dt_s,
                "jump_m": self.jump_m}

    def reset(self, seed: int | None = None) -> None:
        """New episode; reseed the observation noise when ``seed`` is given."""
        self._rng = np.random.default_rng(self._seed if seed is None else seed)
        self._x: np.ndarray | None = None   # (order, 3): state per axis in columns
        self._P: np.ndarray | None = None   # (order, order), shared by the axes
        self.restarts = 0

    def _start(self, z: np.ndarray) -> None:
        self._x = np.zeros((self._order, 3))
        self._x[0] = z
        P = np.zeros((self._order, self._order))
        P[0, 0] = max(self.sigma_p_m ** 2, 1e-12)
        P[1, 1] = self.cap_m ** 2
        if self._order == 3:
            P[2, 2] = (2.0 * self.cap_m) ** 2
        self._P = P

    def observe(self, obj_pos_m: np.ndarray) -> np.ndarray:
        """The noisy observation of a true position (m)."""
        p = _pos3(obj_pos_m)
        if self.sigma_p_m == 0.0:
            return p
        return p + self.sigma_p_m * self._rng.standard_normal(3)

    def update(self, obj_pos_m: np.ndarray) -> VelocityEstimate:
        """Observe the true position through the noise, filter, return the estimate."""
        z = self.observe(obj_pos_m)
        if self._x is None:
            self._start(z)
        else:
            F, Q = self._F, self._Q
            x = F @ self._x
            P = F @ self._P @ F.T + Q
            innov = z - x[0]
            if float(np.linalg.norm(innov)) > self.jump_m:
                self.restarts += 1
                self._start(z)
            else:
                S = P[0, 0] + self.sigma_p_m ** 2
                Kg = P[:, 0] / S if S > 0.0 else np.eye(self._order)[:, 0]
                self._x = x + np.outer(Kg, innov)
                self._P = P - np.outer(Kg, P[0, :])
        v = cap_norm(self._x[1].copy(), self.cap_m)
        if self._order == 3:
            return VelocityEstimate(v, self._x[2].copy(), float(self._P[1, 1]), float(self._P[2, 2]))
        return VelocityEstimate(v, None, float(self._P[1, 1]))
