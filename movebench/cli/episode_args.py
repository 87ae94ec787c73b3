"""The flags that define an episode, shared by ``movebench eval`` and ``movebench video``.

:func:`add_episode_args` declares ``--policy --wrappers --delay --timing --velocity
--ppc --v-max-mps --max-steps --no-trajectory``; :func:`spec_from_args` reads them back as an
:class:`~movebench.evaluation.spec.EvalSpec`. A video reproduces an evaluated episode
when it is given the same values, and a flag added for evaluations is a flag of the
video at once.
"""
from __future__ import annotations

import argparse
from collections.abc import Sequence

from movebench.evaluation.spec import MAX_STEPS, POLICY_FORMS, WRAPPER_OPTION_FIELDS, EvalSpec, SpecError
from movebench.wrappers import FLOW_ONLY_WRAPPERS, WRAPPER_NAMES
from movebench.wrappers.velocity import V_MAX_MPS

#: ``--wrappers all``: every wrapper in the report's order but those that need a flow
#: policy (``rtc``, ``rtc_ppc``: name them explicitly). BID still needs a policy with ``sample_chunks``.
ALL_WRAPPERS: tuple[str, ...] = tuple(w for w in WRAPPER_NAMES if w not in FLOW_ONLY_WRAPPERS)
#: Every name ``--wrappers`` accepts.
KNOWN_WRAPPERS: tuple[str, ...] = WRAPPER_NAMES


#: :class:`~movebench.evaluation.spec.EvalSpec` field -> the flag that sets it (error messages).
FLAGS: dict[str, str] = {"policy": "--policy", "wrappers": "--wrappers", "envs": "--envs", "trials": "--trials",
                         "seed_offset": "--seed-offset", "delay_steps": "--delay", "timing": "--timing",
                         "velocity": "--velocity", "max_steps": "--max-steps", "ppc": "--ppc",
                         "v_max_mps": "--v-max-mps", "async_blend": "--async", "bid": "--bid", "rtc": "--rtc",
                         "rtc_ppc": "--rtc-ppc", "feed_forward": "--feed-forward"}

#: The ``--ppc`` study switches (issue 11), listed in its help; docs/wrapper.md and
#: docs/derivation.md define them.
PPC_SWITCHES_HELP = (
    "study switches: alpha_fixed=4 (a fixed pace factor in [1, T/K] instead of the pace law), "
    "use_latch=false (no 2-EMA latch), beta_out=0.08 (latch outer rate; default derived 1-2^(-K/T)), "
    "lucas_branch=false (drop the path's perpendicular-acceleration branch, keep the second-order pace), "
    "second_order=paper|exact|off, nu_baseline=step|chunk|episode (the displacement the nu_t gate "
    "holds against a zero simulator velocity); structural: alpha_cos_theta, use_alpha, path_profile, "
    "delta_perp_projection, use_delta")


def spec_error_exit(command: str, exc: SpecError) -> SystemExit:
    """One line naming the flag behind a bad spec field: ``movebench eval: --delay: ...``."""
    return SystemExit(f"movebench {command}: {FLAGS.get(exc.field, exc.field)}: {exc.message}")


def _wrappers(spec: str) -> tuple[str, ...]:
    if spec == "all":
        return ALL_WRAPPERS
    names = tuple(p.strip() for p in spec.split(",") if p.strip())
    bad = [n for n in names if n not in KNOWN_WRAPPERS]
    if bad:
        raise SystemExit(f"--wrappers: unknown {bad}; expected 'all' or names from {list(KNOWN_WRAPPERS)}")
    return names


def add_episode_args(p: argparse.ArgumentParser, *, wrappers_help: str | None = None) -> None:
    """Declare the flags that define an episode: ``--policy --wrappers --delay --timing
    --velocity --ppc --v-max-mps --max-steps --no-trajectory``.

    One definition for ``movebench eval`` and ``movebench video``, read back by
    :func:`spec_from_args`: a video reproduces an evaluated episode when it is given
    the same values, and a flag added for evaluations is a flag of the video at once.
    Which episodes run (envs, trials, seeds) is each command's own.
    """
    p.add_argument("--policy", default="scripted", help=POLICY_FORMS)
    p.add_argument("--wrappers", default="open_loop,ppc_auto",
                   help=wrappers_help or f"'all' ({', '.join(ALL_WRAPPERS)}) or comma-separated from "
                                         f"{KNOWN_WRAPPERS}")
    p.add_argument("--delay", type=int, default=2, help="inference latency in env steps (0 = free)")
    p.add_argument("--timing", default="shift", choices=("shift", "drop"),
                   help="a late chunk starts at row 0 (shift) or skips its rows for past ticks (drop)")
    p.add_argument("--velocity", default="oracle", help="PPC velocity source, e.g. oracle, "
                   "'oracle:sigma_v=0.1,sigma_theta_deg=10', 'tracker:sigma_p_m=0.002'")
    p.add_argument("--ppc", default="", metavar="KEY=VALUE,...",
                   help="PPCConfig overrides for the PPC wrappers, e.g. 'grasp_radius_m=0.015,lam=2' "
                        "(evaluations run the QP without a wall-clock limit unless solver_time_limit_s is given); "
                        + PPC_SWITCHES_HELP)
    p.add_argument("--v-max-mps", type=float, default=V_MAX_MPS, metavar="M_PER_S",
                   help="the one V_max of the operator (m/s; default the xArm6 TCP limit): PPC's cap and vmax "
                        "constraint and the velocity source's cap move together (the chunk checker and the arm's "
                        "controller keep the hardware's 1 m/s)")
    p.add_argument("--async", dest="async_blend", default="", metavar="KEY=VALUE,...",
                   help="async_blend options, e.g. 'aggregate_fn_name=average,chunk_size_threshold=0.3' "
                        "(docs/wrapper.md 'Async blending')")
    p.add_argument("--bid", default="", metavar="KEY=VALUE,...",
                   help="bid options, e.g. 'noise_scale=0.5' (the temperature of BID's draws on a flow policy; "
                        "docs/evaluation.md 'BID')")
    p.add_argument("--rtc", default="", metavar="KEY=VALUE,...",
                   help="rtc options, e.g. 'schedule=linear,max_guidance_weight=10' (docs/wrapper.md 'RTC')")
    p.add_argument("--rtc-ppc", dest="rtc_ppc", default="", metavar="KEY=VALUE,...",
                   help="rtc_ppc options (RTC's mask and clip, and guide=executed|raw), e.g. 'guide=raw' "
                        "(docs/wrapper.md 'RTC + PPC'); its PPC options come from --ppc")
    p.add_argument("--feed-forward", dest="feed_forward", default="", metavar="KEY=VALUE,...",
                   help="feed_forward options, e.g. 'catch_up=false' (docs/wrapper.md 'Naive feed-forward')")
    p.add_argument("--max-steps", type=int, default=MAX_STEPS, help="env steps per episode")
    p.add_argument("--no-trajectory", action="store_true", help="do not store per-step positions (smaller files)")


def spec_from_args(args: argparse.Namespace, envs: Sequence[str], trials: int, *, seed_offset: int = 0) -> EvalSpec:
    """The :class:`~movebench.evaluation.spec.EvalSpec` of :func:`add_episode_args`' flags on ``envs``.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed flags of :func:`add_episode_args` (``args.command`` names the command
        in error messages).
    envs : sequence of str
        MoveBench env ids.
    trials : int
        Seeds per env.
    seed_offset : int
        First seed.

    Raises
    ------
    SystemExit
        Naming the command and the problem (an unknown wrapper, velocity source or
        PPCConfig field, a negative delay, ...), before anything runs and without a
        traceback.
    """
    command = getattr(args, "command", None) or "eval"
    try:
        return EvalSpec(policy=args.policy, wrappers=_wrappers(args.wrappers), envs=tuple(envs), trials=trials,
                        seed_offset=seed_offset, delay_steps=args.delay, timing=args.timing, velocity=args.velocity,
                        max_steps=args.max_steps, keep_trajectory=not args.no_trajectory, ppc=args.ppc,
                        v_max_mps=getattr(args, "v_max_mps", V_MAX_MPS),
                        **{f: getattr(args, f, "") for f in WRAPPER_OPTION_FIELDS})
    except SpecError as exc:
        raise spec_error_exit(command, exc) from exc
