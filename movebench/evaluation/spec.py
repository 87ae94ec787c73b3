"""What one evaluation run is: :class:`EvalSpec` and the parsers of its string fields (SPEC §7).

One *run* evaluates one policy under one or more wrappers on a list of environments,
``trials`` seeds each (protocol: seeds ``seed_offset + 0..trials-1``, 200 steps).
:func:`parse_velocity` reads the velocity-source spec, :func:`parse_ppc_overrides`
and :func:`ppc_config` the :class:`ppc_opt.PPCConfig` overrides; :func:`policy_name`
is the policy's name in episode keys.

The operator's V_max lives in two places that must agree: the PPC operator's signal cap
and ``vmax`` constraint (``PPCConfig.v_max_mps``) and the velocity source's cap
(``OracleVelocity`` / ``TrackerVelocity(v_max_mps=)``). One field sets both:
:attr:`EvalSpec.v_max_mps` (``--v-max-mps``), written into :attr:`EvalSpec.velocity` and
:attr:`EvalSpec.ppc` (:func:`with_v_max`) so that everything built from the spec carries
it, and recorded in every PPC results header through both. The executed-chunk check
(:class:`~movebench.evaluation.checker.ChunkChecker`) and the arm's controller clip are
the hardware's (1 m/s) and do not move (docs/wrapper.md "One V_max").
"""
from __future__ import annotations

import ast
import inspect
import math
import re
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym

from movebench.envs import register_envs
from movebench.envs.constants import DT_S, MAX_EPISODE_STEPS
from movebench.evaluation.results import EpisodeKey
from movebench.wrappers import WRAPPER_NAMES, WRAPPER_OPTIONS, parse_wrapper_options
from movebench.wrappers.latency import TIMINGS
from movebench.wrappers.velocity import V_MAX_MPS, OracleVelocity, TrackerVelocity
from movebench.wrappers.velocity_filter import FilteredVelocity
from ppc_opt import PPC, PPCConfig
from ppc_opt.validation import backend

MAX_STEPS = MAX_EPISODE_STEPS
"""Env steps per evaluation episode (protocol, SPEC §7): the env's episode cap, 200."""


#: Policy kinds of :attr:`EvalSpec.policy` and whether each takes a ``:PATH``.
POLICY_KINDS: dict[str, bool] = {"scripted": False, "bc": True, "lerobot": True, "py": True}
#: The forms of :attr:`EvalSpec.policy`, for error messages and help texts.
POLICY_FORMS = "'scripted', 'bc:PATH', 'lerobot:PATH' or 'py:MODULE:FACTORY'"
#: ``py:`` target: an importable module and a callable in it (dotted attributes allowed).
_PY_TARGET = re.compile(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*(\.[A-Za-z_]\w*)*")


class SpecError(ValueError):
    """A bad :class:`EvalSpec` field. ``field`` names it (the CLI turns it into its
    flag, e.g. ``delay_steps`` -> ``--delay``); ``message`` says what was expected."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message

    def __reduce__(self) -> tuple[type, tuple[str, str]]:  # crosses process boundaries (worker start-up)
        return (SpecError, (self.field, self.message))


#: The wrappers whose ``KEY=VALUE`` options an :class:`EvalSpec` carries, each in the field of its name.
WRAPPER_OPTION_FIELDS: tuple[str, ...] = tuple(WRAPPER_OPTIONS)


@dataclass(frozen=True)
class EvalSpec:
    """What one ``movebench eval`` run evaluates.

    Attributes
    ----------
    policy : str
        ``"scripted"`` (the embedded dynamics-blind planner), ``"bc:PATH"`` (a learned
        chunk policy checkpoint), ``"lerobot:PATH"`` (a local LeRobot checkpoint) or
        ``"py:MODULE:FACTORY"`` (your own: ``FACTORY()`` in the importable ``MODULE``
        returns a :class:`movebench.policies.base.ChunkPolicy`; docs/evaluation.md
        "Your own policy").
    wrappers : tuple of str
        Names from :data:`movebench.wrappers.WRAPPER_NAMES`.
    envs : tuple of str
        MoveBench env ids.
    trials : int
        Seeds per env.
    seed_offset : int
        First seed (protocol: 0; demonstrations use disjoint seeds).
    delay_steps : int
        Inference latency d (env steps) for every wrapper.
    timing : {"shift", "drop"}
        How a late chunk's rows are timed (:mod:`movebench.wrappers.latency`).
    velocity : str
        PPC's velocity source: ``"oracle"``, ``"oracle:sigma_v=0.1,sigma_theta_deg=10"``
        or ``"tracker:sigma_p_m=0.002"`` (keyword arguments of
        :class:`movebench.wrappers.velocity.OracleVelocity` / ``TrackerVelocity``). A noisy
        oracle is followed by :class:`movebench.wrappers.velocity_filter.FilteredVelocity`
        (``filter=0`` turns it off, ``jerk_std=`` sets its process noise):
        :func:`make_velocity`.
    max_steps : int
        Env steps per episode.
    keep_trajectory : bool
        Store TCP and object positions per step (for the trajectory plots).
    ppc : str
        :class:`ppc_opt.PPCConfig` overrides for the PPC wrappers, ``"key=value,..."``
        (e.g. ``"grasp_radius_m=0.015,lam=2"``; ``none``/``true``/``false``, numbers and
        tuples such as ``workspace_lo_m=(-0.3,-0.3,0)``), on top of
        :data:`EVAL_PPC_DEFAULTS` (:func:`ppc_config`).
    v_max_mps : float
        The operator's one V_max (m/s, default the xArm6 TCP limit 1 m/s): the PPC
        operator's cap and ``vmax`` constraint and the velocity source's cap. A value
        other than the default is written into ``velocity`` and ``ppc`` as
        ``v_max_mps=...`` (:func:`with_v_max`); giving ``v_max_mps`` there with another
        value is refused.
    async_blend, bid, rtc, rtc_ppc, feed_forward : str
        That wrapper's options, ``"key=value,..."``
        (:func:`movebench.wrappers.parse_wrapper_options`; empty: its defaults), e.g.
        ``async_blend="aggregate_fn_name=average,chunk_size_threshold=0.3"``.
    """

    policy: str = "scripted"
    wrappers: tuple[str, ...] = ("open_loop", "ppc_auto")
    envs: tuple[str, ...] = ()
    trials: int = 100
    seed_offset: int = 0
    delay_steps: int = 2
    timing: str = "shift"
    velocity: str = "oracle"
    max_steps: int = MAX_STEPS
    keep_trajectory: bool = True
    ppc: str = ""
    v_max_mps: float = V_MAX_MPS
    async_blend: str = ""
    bid: str = ""
    rtc: str = ""
    rtc_ppc: str = ""
    feed_forward: str = ""

    def __post_init__(self) -> None:
        for w in self.wrappers:
            if w not in WRAPPER_NAMES:
                raise SpecError("wrappers", f"{w!r} is not one of {WRAPPER_NAMES}")
        if self.trials < 1:
            raise SpecError("trials", f"expected an int >= 1, got {self.trials}")
        if self.delay_steps < 0:
            raise SpecError("delay_steps", f"expected an int >= 0 (env steps), got {self.delay_steps}")
        if self.timing not in TIMINGS:
            raise SpecError("timing", f"expected one of {TIMINGS}, got {self.timing!r}")
        if self.max_steps < 1:
            raise SpecError("max_steps", f"expected an int >= 1 (env steps), got {self.max_steps}")
        if self.seed_offset < 0:
            raise SpecError("seed_offset", f"expected an int >= 0, got {self.seed_offset}")
        check_policy_spec(self.policy)
        velocity, ppc, v_max = with_v_max(self.velocity, self.ppc, self.v_max_mps)
        object.__setattr__(self, "v_max_mps", v_max)
        object.__setattr__(self, "velocity", velocity)
        object.__setattr__(self, "ppc", ppc)
        for name in WRAPPER_OPTION_FIELDS:
            try:
                parse_wrapper_options(name, getattr(self, name))
            except ValueError as exc:
                raise SpecError(name, str(exc)) from exc
        make_velocity(self.velocity)  # validates the source's parameters too
        ppc_config(self.ppc)  # validates
        ids = register_envs()  # imports the simulator (SAPIEN, ManiSkill)
        unknown = [e for e in self.envs if e not in gym.registry]
        if unknown:
            raise SpecError("envs", f"{unknown} are not registered; MoveBench ids: {list(ids)}")

    def keys(self, wrapper: str) -> list[EpisodeKey]:
        pname = policy_name(self.policy)
        return [EpisodeKey(env, pname, wrapper, self.seed_offset + i) for env in self.envs for i in range(self.trials)]




def parse_velocity(spec: str) -> tuple[str, dict[str, float]]:
    """``"oracle"`` / ``"oracle:sigma_v=0.1"`` / ``"tracker:sigma_p_m=0.002"`` -> (kind, kwargs)."""
    kind, _, rest = spec.partition(":")
    if kind not in ("oracle", "tracker"):
        raise SpecError("velocity", f"expected 'oracle[:k=v,...]' or 'tracker[:k=v,...]', got {spec!r}")
    kwargs: dict[str, float] = {}
    for item in filter(None, rest.split(",")):
        k, eq, v = item.partition("=")
        if not eq:
            raise SpecError("velocity", f"expected key=value pairs after ':', got {item!r} in {spec!r}")
        try:
            kwargs[k.strip()] = float(v)
        except ValueError:
            raise SpecError("velocity", f"{k.strip()}={v!r} is not a number in {spec!r}") from None
    return kind, kwargs


def _v_max(value: object) -> float:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise SpecError("v_max_mps", f"expected a speed > 0 in m/s, got {value!r}") from None
    if isinstance(value, bool) or not (math.isfinite(v) and v > 0.0):
        raise SpecError("v_max_mps", f"expected a finite speed > 0 in m/s, got {value!r}")
    return v


_ONE_V_MAX = ("set V_max once, with --v-max-mps (EvalSpec.v_max_mps): it moves the PPC cap and the velocity "
              "source's cap together (a spec made with another v_max_mps carries it in its velocity and ppc "
              "texts: derive the new spec from one without)")


def with_v_max(velocity: str, ppc: str, v_max_mps: float) -> tuple[str, str, float]:
    """``(velocity, ppc, v_max)`` with the one V_max written into both texts.

    Nothing is written at the default (:data:`~movebench.wrappers.velocity.V_MAX_MPS`,
    which is also ``PPCConfig``'s and the source's default), so default specs, and the
    results headers built from them, are unchanged. Idempotent: a text that already
    carries the same value is left as it is.

    Raises
    ------
    SpecError
        ``field="v_max_mps"`` for a value that is not a finite speed > 0;
        ``field="velocity"`` / ``"ppc"`` when that text gives ``v_max_mps`` another value.
    """
    v_max = _v_max(v_max_mps)
    kind, kwargs = parse_velocity(velocity)
    own = kwargs.get("v_max_mps")
    if own is not None and own != v_max:
        raise SpecError("velocity", f"v_max_mps={own:g} in {velocity!r} disagrees with v_max_mps={v_max:g}; "
                        + _ONE_V_MAX)
    if own is None and v_max != V_MAX_MPS:
        params = velocity.partition(":")[2]
        sep = "," if params.strip() else ("" if velocity.endswith(":") else ":")
        velocity = f"{velocity}{sep}v_max_mps={v_max!r}"
    over = parse_ppc_overrides(ppc)
    own = over.get("v_max_mps")
    if own is not None and own != v_max:
        raise SpecError("ppc", f"v_max_mps={own:g} in {ppc!r} disagrees with v_max_mps={v_max:g}; " + _ONE_V_MAX)
    if own is None and v_max != V_MAX_MPS:
        ppc = f"{ppc},v_max_mps={v_max!r}" if ppc.strip() else f"v_max_mps={v_max!r}"
    return velocity, ppc, v_max


#: Keys of an oracle spec that configure the filter after it, not the oracle.
FILTER_KEYS = ("filter", "jerk_std")


def make_velocity(spec: str) -> OracleVelocity | TrackerVelocity | FilteredVelocity:
    """The velocity source of ``spec`` (:func:`parse_velocity`), its parameters checked.

    A noisy oracle (``sigma_v`` or ``sigma_theta_deg`` > 0) models a tracker's raw,
    white-noise reading; it comes wrapped in the filter a user would put after it,
    :class:`~movebench.wrappers.velocity_filter.FilteredVelocity` (issue 11, docs/wrapper.md
    "Velocity noise"). ``filter=0`` gives the raw reading (the study's ablation);
    ``jerk_std=`` is the filter's process noise. A noise-free oracle and the tracker
    (a Kalman filter itself) are returned as they are.

    Raises
    ------
    SpecError
        ``field="velocity"``: an unknown source or parameter, or a bad value.
    """
    kind, kwargs = parse_velocity(spec)
    cls = OracleVelocity if kind == "oracle" else TrackerVelocity
    fkw = {k: kwargs.pop(k) for k in FILTER_KEYS if k in kwargs}
    if fkw and kind != "oracle":
        raise SpecError("velocity", f"{sorted(fkw)} configure the filter after a noisy oracle; the tracker "
                        f"filters itself (in {spec!r})")
    use_filter = fkw.pop("filter", 1.0)
    if use_filter not in (0.0, 1.0):
        raise SpecError("velocity", f"filter: expected 0 or 1, got {use_filter:g} (in {spec!r})")
    try:
        src = cls(**kwargs)
        if isinstance(src, OracleVelocity) and src.noisy and use_filter:
            return FilteredVelocity(src, **fkw)
        if fkw:
            raise ValueError(f"{sorted(fkw)} set a filter that a {'noise-free oracle' if use_filter else 'filter=0'} "
                             "does not have")
        return src
    except TypeError:
        known = sorted(p for p in inspect.signature(cls).parameters)
        raise SpecError("velocity", f"unknown parameter in {spec!r}; {kind} takes {known}") from None
    except ValueError as exc:
        raise SpecError("velocity", f"{exc} (in {spec!r})") from exc


def check_policy_spec(spec: str) -> None:
    """Check the form of a policy spec and that its checkpoint folder exists (loading is
    :func:`movebench.evaluation.worker.make_policy`'s).

    Raises
    ------
    SpecError
        ``field="policy"``.
    """
    kind, sep, path = spec.partition(":")
    if kind not in POLICY_KINDS or POLICY_KINDS[kind] != bool(path) or (sep and not path):
        raise SpecError("policy", f"expected {POLICY_FORMS}, got {spec!r}")
    if kind == "py":
        if not _PY_TARGET.fullmatch(path):
            raise SpecError("policy", f"{spec!r}: expected py:MODULE:FACTORY, e.g. "
                            "'py:my_lab.policies:make_policy' (an importable module, a callable in it)")
    elif path and not Path(path).is_dir():
        raise SpecError("policy", f"{spec!r}: no checkpoint folder at {path!r}")


#: What an evaluation changes in :class:`ppc_opt.PPCConfig`'s deployment defaults.
#: No wall-clock limit on the QP: simulated time stands still while a solver runs,
#: and a 1 ms budget made results depend on the machine's load (on a loaded 2-core
#: machine 5 of 88 learned-policy episodes changed through ``time_limit`` fallbacks).
#: Solve times are still measured per reset (``solve_time_s`` in the trace).
EVAL_PPC_DEFAULTS: dict[str, Any] = {"solver_time_limit_s": None}


def _type_text(hint: Any) -> str:
    """A PPCConfig field's type in words: ``float`` -> "a number", ``float | None`` ->
    "a number or None", tuples and literals as Python writes them."""
    words = {float: "a number", int: "an integer", bool: "true or false", str: "a string", type(None): "None"}
    if hint in words:
        return words[hint]
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        return " or ".join(_type_text(h) for h in typing.get_args(hint))
    return f"a value of type {hint}"


def _split_top_level(text: str) -> list[str]:
    """``text`` split at commas outside parentheses/brackets."""
    items, depth, start = [], 0, 0
    for i, ch in enumerate(text):
        depth += ch in "(["
        depth -= ch in ")]"
        if ch == "," and depth == 0:
            items.append(text[start:i])
            start = i + 1
    items.append(text[start:])
    return [it.strip() for it in items if it.strip()]


def _accepts_str(hint: Any) -> bool:
    """Whether a PPCConfig field's type admits a bare string (str, a Literal of str, a union with str)."""
    if hint is str:
        return True
    args = typing.get_args(hint)
    if typing.get_origin(hint) is typing.Literal:
        return all(isinstance(a, str) for a in args)
    return any(_accepts_str(a) for a in args) if typing.get_origin(hint) in (typing.Union, types.UnionType) else False


def parse_ppc_overrides(spec: str) -> dict[str, Any]:
    """``"grasp_radius_m=0.015,solver_time_limit_s=none"`` -> ``{"grasp_radius_m": 0.015, ...}``.

    Parameters
    ----------
    spec : str
        Comma-separated ``key=value`` pairs; keys are :class:`ppc_opt.PPCConfig` fields,
        values Python literals (``none``, ``true``, ``false`` in any case; tuples in
        parentheses). A bare word is taken as a string only for string-typed fields
        (``backend=osqp``, ``latch_sticky=paper``, ``nu_baseline=chunk``); an integer for
        a float field is converted (``lam=2`` and ``lam=2.0`` are the same configuration,
        as ``alpha_fixed=4`` and ``alpha_fixed=4.0``).

    Raises
    ------
    SpecError
        ``field="ppc"``: a pair without ``=``, an unknown or repeated field, or a value
        of the wrong kind.
    """
    hints = typing.get_type_hints(PPCConfig)
    out: dict[str, Any] = {}
    for item in _split_top_level(spec):
        k, eq, v = item.partition("=")
        k, v = k.strip(), v.strip()
        if not eq or not k:
            raise SpecError("ppc", f"expected key=value pairs, got {item!r} in {spec!r}")
        if k not in hints:
            raise SpecError("ppc", f"{k!r} is not a PPCConfig field; fields: {sorted(hints)}")
        if k in out:
            raise SpecError("ppc", f"{k} is given twice in {spec!r}")
        literal = {"none": "None", "true": "True", "false": "False"}.get(v.lower(), v)
        try:
            value = ast.literal_eval(literal)
        except (ValueError, SyntaxError):
            if not _accepts_str(hints[k]):
                raise SpecError("ppc", f"{k}: expected {_type_text(hints[k])}, got {v!r}") from None
            value = v
        is_float = hints[k] is float or (typing.get_origin(hints[k]) in (typing.Union, types.UnionType)
                                         and float in typing.get_args(hints[k]))
        if is_float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        out[k] = value
    return out


def ppc_config(spec: str = "") -> PPCConfig:
    """The :class:`ppc_opt.PPCConfig` of an evaluation: :data:`EVAL_PPC_DEFAULTS` plus ``spec``.

    Checks what would otherwise only fail inside every episode: each field's value
    (:class:`ppc_opt.PPC`), that the QP backend is installed, ``dt_s`` equal to the
    env's control period and one ``qdot_max_radps`` entry per xArm6 joint.

    Raises
    ------
    SpecError
        ``field="ppc"``, the message naming the PPCConfig field.
    """
    overrides = parse_ppc_overrides(spec)
    try:
        cfg = PPCConfig(**{**EVAL_PPC_DEFAULTS, **overrides})
        PPC(cfg)  # validates every field
        backend(cfg.backend)
    except (TypeError, ValueError) as exc:
        raise SpecError("ppc", str(exc)) from exc
    if cfg.dt_s != DT_S:
        raise SpecError("ppc", f"dt_s: fixed by the env's control period {DT_S} s, got {cfg.dt_s}")
    if len(cfg.qdot_max_radps) != 6:
        raise SpecError("ppc", f"qdot_max_radps: expected 6 values (rad/s, one per xArm6 joint), "
                         f"got {len(cfg.qdot_max_radps)}")
    return cfg


def policy_name(spec: str) -> str:
    """Short name of a policy spec used in episode keys (``scripted``, ``bc:<dir name>``,
    ``py:MODULE:FACTORY`` whole)."""
    kind, _, path = spec.partition(":")
    if kind == "py":
        return spec
    return kind if not path else f"{kind}:{Path(path).name}"


