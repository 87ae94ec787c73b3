"""Input validation for :mod:`ppc_opt.correct`: config (once per config object), arguments,
constraint resolution and QP backend lookup. Every error is a
:class:`~ppc_opt.errors.PPCInputError` naming the argument and the expected shape/unit.
"""
from __future__ import annotations

import math
import numbers
from typing import TYPE_CHECKING

import numpy as np

from ppc_opt.config import CONSTRAINT_NAMES, PPCConfig
from ppc_opt.errors import PPCInputError

if TYPE_CHECKING:  # solvers is imported lazily: closed-form users never load a backend
    from collections.abc import Callable

    from solvers import Backend

CHUNK_UNITS = "(m/step, rad/step, gripper)"
_add_reduce = np.add.reduce


# ---------------------------------------------------------------------------
# Config validation, once per config object


class Context:
    """What a validated config implies (cached per config object)."""

    __slots__ = ("cfg", "T", "K", "H", "vcap", "vcap2", "explicit", "alpha_max")

    def __init__(self, cfg: PPCConfig):
        self.cfg = cfg
        self.T, self.K, self.H = cfg.T, cfg.K, cfg.H_eff
        self.vcap = cfg.v_max_mps * cfg.dt_s
        self.vcap2 = self.vcap * self.vcap
        self.explicit = None if cfg.constraints == "default" else tuple(cfg.constraints)
        self.alpha_max = cfg.T / cfg.K


DEFAULT_CONFIG = PPCConfig()
_CTX: dict[int, Context] = {}


def _positive_int(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise PPCInputError(name, "an integer >= 1 (env steps)", repr(value))
    return int(value)


def _positive_float(name: str, value: object, unit: str) -> float:
    try:
        f = float(value)  # type: ignore[arg-type]  # anything float() accepts; the rest is refused below
    except (TypeError, ValueError):
        raise PPCInputError(name, f"a finite number > 0 ({unit})", repr(value)) from None
    if not (math.isfinite(f) and f > 0):
        raise PPCInputError(name, f"a finite number > 0 ({unit})", repr(value))
    return f


def validate_config(cfg: PPCConfig) -> None:
    """Raise :class:`PPCInputError` naming the first invalid field of ``cfg``."""
    if not isinstance(cfg, PPCConfig):
        raise PPCInputError("config", "a ppc_opt.PPCConfig or None", type(cfg).__name__)
    T = _positive_int("config.T", cfg.T)
    K = _positive_int("config.K", cfg.K)
    H = _positive_int("config.H_eff", cfg.H_eff)
    if not K <= H <= T:
        raise PPCInputError("config.K/H_eff/T", "K <= H_eff <= T (env steps)", f"K={K}, H_eff={H}, T={T}")
    _positive_float("config.lam", cfg.lam, "dimensionless")
    _positive_float("config.dt_s", cfg.dt_s, "s")
    _positive_float("config.v_max_mps", cfg.v_max_mps, "m/s")
    if cfg.second_order not in ("exact", "paper", "off"):
        raise PPCInputError("config.second_order", "'exact', 'paper' or 'off'", repr(cfg.second_order))
    if cfg.path_profile not in ("optimal", "linear"):
        raise PPCInputError("config.path_profile", "'optimal' or 'linear'", repr(cfg.path_profile))
    if cfg.dp_source not in ("tcp", "chunk"):
        raise PPCInputError("config.dp_source", "'tcp' or 'chunk'", repr(cfg.dp_source))
    _check_switches(cfg, T, K)
    if cfg.constraints != "default":
        names = cfg.constraints
        if isinstance(names, str) or not all(isinstance(n, str) for n in names):
            raise PPCInputError("config.constraints", f"'default' or a tuple of names from {CONSTRAINT_NAMES}",
                                repr(names))
        unknown = [n for n in names if n not in CONSTRAINT_NAMES]
        if unknown:
            raise PPCInputError("config.constraints", f"names from {CONSTRAINT_NAMES}", f"unknown {unknown}")
    lo = np.asarray(cfg.workspace_lo_m, dtype=float)
    hi = np.asarray(cfg.workspace_hi_m, dtype=float)
    if lo.shape != (3,) or hi.shape != (3,) or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise PPCInputError("config.workspace_lo_m/hi_m", "two finite (3,) corners (m)",
                            f"{cfg.workspace_lo_m}, {cfg.workspace_hi_m}")
    if not np.all(lo < hi):
        raise PPCInputError("config.workspace_lo_m/hi_m", "lo < hi in every axis (m)",
                            f"{cfg.workspace_lo_m}, {cfg.workspace_hi_m}")
    qd = np.asarray(cfg.qdot_max_radps, dtype=float)
    if qd.ndim != 1 or qd.size == 0 or not np.all(np.isfinite(qd)) or not np.all(qd > 0):
        raise PPCInputError("config.qdot_max_radps", "a non-empty tuple of finite limits > 0 (rad/s)",
                            repr(cfg.qdot_max_radps))
    if not isinstance(cfg.backend, str) or not cfg.backend:
        raise PPCInputError("config.backend", "a backend name (str), see solvers.available()", repr(cfg.backend))
    if cfg.solver_time_limit_s is not None:
        _positive_float("config.solver_time_limit_s", cfg.solver_time_limit_s, "s")


def is_real(x: object) -> bool:
    """A real number (Python or NumPy scalar, float32 included), not a bool."""
    return isinstance(x, numbers.Real) and not isinstance(x, (bool, np.bool_))


def _flag(name: str, value: object) -> None:
    if not isinstance(value, (bool, np.bool_)):
        raise PPCInputError(name, "True or False", repr(value))


def _check_switches(cfg: PPCConfig, T: int, K: int) -> None:
    """The ablation / study switches of issue 11 (docs/wrapper.md, docs/derivation.md)."""
    for name in ("lucas_branch", "use_latch", "use_alpha", "use_delta", "alpha_cos_theta", "delta_perp_projection"):
        _flag(f"config.{name}", getattr(cfg, name))
    b_in = cfg.beta_in
    if not is_real(b_in) or not 0.0 < b_in < 1.0:
        raise PPCInputError("config.beta_in", "an EMA rate in (0, 1)", repr(b_in))
    if cfg.latch_sticky not in ("prior", "paper"):
        raise PPCInputError("config.latch_sticky", "'prior' or 'paper'", repr(cfg.latch_sticky))
    if cfg.alpha_fixed is not None:
        if not is_real(cfg.alpha_fixed):
            raise PPCInputError("config.alpha_fixed", f"None or a pace factor in [1, T/K] = [1, {T / K:g}]",
                                repr(cfg.alpha_fixed))
        a = _positive_float("config.alpha_fixed", cfg.alpha_fixed, f"pace factor in [1, T/K] = [1, {T / K:g}]")
        if not 1.0 <= a <= T / K:
            raise PPCInputError("config.alpha_fixed", f"None or a pace factor in [1, T/K] = [1, {T / K:g}] "
                                "(the pace_floor and chunk_budget bounds)", a)
        if not cfg.use_alpha:
            raise PPCInputError("config.alpha_fixed", "None when use_alpha=False (no pace channel to fix)",
                                cfg.alpha_fixed)
    if not cfg.lucas_branch and cfg.second_order == "off":
        raise PPCInputError("config.lucas_branch", "True with second_order='off' (there is no Lucas branch to "
                            "remove; use second_order='exact' or 'paper')", cfg.lucas_branch)
    if cfg.beta_out is not None:
        b = cfg.beta_out
        if not is_real(b) or not 0.0 < b < 1.0:
            raise PPCInputError("config.beta_out", "None (derived: 1 - 2^(-K/T)) or an EMA rate in (0, 1)", repr(b))
    if cfg.nu_baseline not in ("step", "chunk", "episode"):
        raise PPCInputError("config.nu_baseline", "'step', 'chunk' or 'episode'", repr(cfg.nu_baseline))


def context(cfg: PPCConfig) -> Context:
    ctx = _CTX.get(id(cfg))
    if ctx is not None and ctx.cfg is cfg:
        return ctx
    validate_config(cfg)
    if len(_CTX) > 256:
        _CTX.clear()
    ctx = _CTX[id(cfg)] = Context(cfg)
    return ctx


# ---------------------------------------------------------------------------
# Input checks (cheap on the hot path: one shape test, one finiteness test)


def _as_float_array(name: str, x: object, expected: str) -> np.ndarray:
    if type(x) is np.ndarray and x.dtype == np.float64:
        return x
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise PPCInputError(name, expected, type(x).__name__) from None
    return arr


def check_chunk(chunk: object, T: int, name: str = "chunk") -> np.ndarray:
    if type(chunk) is np.ndarray and chunk.dtype == np.float64:
        arr = chunk  # the hot path: no message is formatted unless it is needed
    else:
        arr = _as_float_array(name, chunk, f"shape (T_policy >= {T}, 7) in {CHUNK_UNITS}")
    if arr.ndim != 2 or arr.shape[1] != 7 or arr.shape[0] < T:
        raise PPCInputError(name, f"shape (T_policy >= {T}, 7) in {CHUNK_UNITS}", arr.shape)
    # One reduction instead of isfinite + all; a sum that overflows is re-checked.
    if not math.isfinite(_add_reduce(arr, axis=None)) and not np.isfinite(arr).all():
        raise PPCInputError(name, f"finite values {CHUNK_UNITS}", "NaN or inf")
    return arr


def check_vec3(name: str, x: object, unit: str) -> np.ndarray:
    expected = f"shape (3,) in {unit}"
    arr = _as_float_array(name, x, expected)
    if arr.shape != (3,):
        raise PPCInputError(name, expected, arr.shape)
    if not (math.isfinite(arr[0]) and math.isfinite(arr[1]) and math.isfinite(arr[2])):
        raise PPCInputError(name, f"finite values in {unit}", arr.tolist())
    return arr


def check_lam(lam: object) -> float:
    return _positive_float("lam", lam, "path-effort weight, dimensionless")


def check_lead(lead: object) -> float:
    try:
        x = float(lead)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise PPCInputError("lead_steps", "a number of env steps >= 0", repr(lead)) from None
    if not (math.isfinite(x) and x >= 0.0):
        raise PPCInputError("lead_steps", "a number of env steps >= 0", x)
    return x


def check_cap(kexec_cap: object) -> int:
    return _positive_int("kexec_cap", kexec_cap)


def check_jacobian(jacobian: object, cfg: PPCConfig) -> np.ndarray:
    nj = len(cfg.qdot_max_radps)
    expected = f"shape (3, {nj}) position Jacobian (m/rad), one column per config.qdot_max_radps entry"
    arr = _as_float_array("jacobian", jacobian, expected)
    if arr.shape != (3, nj):
        raise PPCInputError("jacobian", expected, arr.shape)
    if not np.isfinite(arr).all():
        raise PPCInputError("jacobian", "finite values (m/rad)", "NaN or inf")
    return arr


def check_reach_rows(reach_rows: object, tcp: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """``reach_rows = (A (m, 3), b (m,)[, cut])``: ``A p <= b`` (m) for every TCP waypoint ``p``; needs ``tcp``.

    Returns the pair ``(A, b)``; the optional third entry (the cut oracle) is checked by
    :func:`check_reach_cut`.
    """
    expected = ("a pair (A (m, 3) in 1/m or unitless, b (m,) in m): A p <= b for every TCP waypoint p, "
                "optionally with a cut oracle as a third entry")
    if not isinstance(reach_rows, (tuple, list)) or len(reach_rows) not in (2, 3):
        raise PPCInputError("reach_rows", expected, type(reach_rows).__name__)
    A = _as_float_array("reach_rows", reach_rows[0], expected)
    b = _as_float_array("reach_rows", reach_rows[1], expected)
    if A.ndim != 2 or A.shape[1] != 3 or b.shape != (A.shape[0],):
        raise PPCInputError("reach_rows", expected, f"A {A.shape}, b {b.shape}")
    if not (np.isfinite(A).all() and np.isfinite(b).all()):
        raise PPCInputError("reach_rows", "finite A and b", "NaN or inf")
    if tcp is None:
        raise PPCInputError("tcp", "a (3,) TCP position (m): reach_rows constrain the waypoints tcp + sum u", None)
    return A, b


def check_reach_cut(reach_rows: object) -> Callable[[np.ndarray], object] | None:
    """The cut oracle of ``reach_rows = (A, b, cut)`` (None for a pair or ``cut=None``).

    ``cut(waypoints (k, 3) m) -> (A_c (c, 3), b_c (c,))``: rows the caller's exact model
    adds because some waypoint fails it (``c = 0``: every waypoint passes).
    """
    if not isinstance(reach_rows, (tuple, list)) or len(reach_rows) != 3 or reach_rows[2] is None:
        return None
    cut = reach_rows[2]
    if not callable(cut):
        raise PPCInputError("reach_rows", "a callable cut(waypoints (k, 3) m) -> (A_c (c, 3), b_c (c,)) "
                            "as the third entry", type(cut).__name__)
    return cut


def check_cut_rows(rows: object) -> tuple[np.ndarray, np.ndarray]:
    """What a cut oracle returned: ``(A_c (c, 3), b_c (c,))``, finite (``c = 0``: no cut)."""
    expected = "the cut oracle to return (A_c (c, 3), b_c (c,) in m), c >= 0 (0: every waypoint passes)"
    if not isinstance(rows, (tuple, list)) or len(rows) != 2:
        raise PPCInputError("reach_rows", expected, type(rows).__name__)
    A = _as_float_array("reach_rows", rows[0], expected)
    b = _as_float_array("reach_rows", rows[1], expected)
    if A.ndim != 2 or A.shape[1] != 3 or b.shape != (A.shape[0],):
        raise PPCInputError("reach_rows", expected, f"A_c {A.shape}, b_c {b.shape}")
    if not (np.isfinite(A).all() and np.isfinite(b).all()):
        raise PPCInputError("reach_rows", "finite cut rows A_c and b_c", "NaN or inf")
    return A, b


def resolve_constraints(ctx: Context, tcp: np.ndarray | None, jacobian: np.ndarray | None,
                        reach_rows: object = None) -> tuple[str, ...]:
    """The constraint names a qp/auto call enables (docs/api.md "Which constraints")."""
    names: tuple[str, ...]
    if ctx.explicit is None:
        names = ("pace_floor", "chunk_budget", "vmax")
        if tcp is not None:
            names += ("workspace",)
        if jacobian is not None:
            names += ("joint_velocity",)
        if reach_rows is not None:
            names += ("reachability",)
        return names
    names = ctx.explicit
    if "reachability" in names and reach_rows is None:
        raise PPCInputError("reach_rows", "(A (m, 3), b (m,)) waypoint rows: the 'reachability' constraint is "
                            "enabled", None)
    if "workspace" in names and tcp is None:
        raise PPCInputError("tcp", "a (3,) TCP position (m): the 'workspace' constraint is enabled", None)
    if "joint_velocity" in names and jacobian is None:
        raise PPCInputError("jacobian", "a (3, n_joints) position Jacobian: the 'joint_velocity' "
                            "constraint is enabled", None)
    return names


# ---------------------------------------------------------------------------
# Solvers. Every PPC object owns its backend instance (its workspaces and warm starts
# are that object's state, cleared by its reset_episode). The stateless
# ``ppc_opt.correct`` uses one shared instance per backend name, created on first use.

_SOLVERS: dict[str, Backend] = {}


def new_backend(name: str) -> Backend:
    """A fresh instance of QP backend ``name`` (default options), owned by the caller.

    Raises
    ------
    PPCInputError
        ``config.backend`` names no installed backend.
    """
    import solvers
    from solvers.errors import SolverError

    try:
        return solvers.backend_class(name)()
    except SolverError as exc:
        raise PPCInputError("config.backend", f"an installed QP backend, one of {solvers.installed()}",
                            f"{name!r} ({exc})") from exc


def backend(name: str) -> Backend:
    """The shared instance of backend ``name`` used by the stateless :func:`ppc_opt.correct`."""
    s = _SOLVERS.get(name)
    if s is None:
        s = _SOLVERS[name] = new_backend(name)
    return s


def check_solver(solver: object, cfg: PPCConfig) -> Backend:
    """A caller's backend instance: a :class:`solvers.Backend` named ``config.backend``."""
    from solvers import Backend as _Backend

    if not isinstance(solver, _Backend) or solver.name != cfg.backend:
        raise PPCInputError("solver", f"a solvers.Backend instance of config.backend = {cfg.backend!r}",
                            type(solver).__name__ if not isinstance(solver, _Backend) else repr(solver.name))
    return solver


def vmax_norm(solver: Backend) -> str:
    """``"2"`` when the backend imposes the exact speed cones (CVXPY), else ``"inf"`` (the box)."""
    conic = solver.supports_cones
    return "2" if conic and solver.options.get("use_cones", True) else "inf"


def check_batch_vec(name: str, x: object, B: int, unit: str) -> np.ndarray:
    expected = f"shape ({B}, 3) NumPy array in {unit}"
    if not isinstance(x, np.ndarray):
        raise PPCInputError(name, expected, type(x).__name__)
    arr = np.asarray(x, dtype=float)
    if arr.shape != (B, 3):
        raise PPCInputError(name, expected, arr.shape)
    if not np.isfinite(arr).all():
        raise PPCInputError(name, f"finite values in {unit}", "NaN or inf")
    return arr
