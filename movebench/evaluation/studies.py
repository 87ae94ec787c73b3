"""The studies ``movebench ablate STUDY`` runs: each a named list of variants (issues 9 and 11).

A :class:`Study` is a list of :class:`~movebench.evaluation.ablation.Variant` (a wrapper
plus what the study changes: ``--ppc`` overrides, latency, velocity source), the
variant every other one is paired against, the envs the claim is about, and, for a
sweep, the axes its variants' ``coords`` lie on. Every variant runs into its own
folder and resumes as ``movebench eval`` does
(:func:`~movebench.evaluation.ablation.run_ablation`); the report
(:mod:`movebench.reporting.ablation`) gives per variant success per env with 95 %
intervals and the paired McNemar against its ``compare_to`` variant, and a sweep plot.

Each study's ``claim`` is the paper's statement it reproduces or refutes (seed paper
Sec. 5 and appendices; issue 11's table); docs/results.md has one section per study
with the verdict. Studies that need a switch the operator does not have yet are not
listed (``STUDIES`` holds only runnable ones).
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from movebench.envs.constants import ENV_IDS
from movebench.evaluation.ablation import REFERENCE_VARIANT, Variant, constraint_variants

#: The nine dynamic envs (every env but Static).
DYNAMIC_ENVS: tuple[str, ...] = tuple(e for e in ENV_IDS if "Static" not in e)
#: The envs of the noise study (issue 11: MovingHard, AccelMedium, AccelHard, RandomWalk).
NOISE_ENVS: tuple[str, ...] = tuple(f"MoveBench-{n}-v1" for n in ("MovingHard", "AccelMedium", "AccelHard",
                                                                   "RandomWalk"))
#: The envs of the latency sweep (issue 10's: Static, MovingHard, AccelMedium, RandomWalk).
LATENCY_ENVS: tuple[str, ...] = tuple(f"MoveBench-{n}-v1" for n in ("Static", "MovingHard", "AccelMedium",
                                                                     "RandomWalk"))


@dataclass(frozen=True)
class Study:
    """One study.

    Attributes
    ----------
    name : str
        ``movebench ablate NAME``.
    title : str
        One line for ``--help`` and the report.
    claim : str
        What the paper (or the issue) says, to be reproduced or refuted.
    variants_fn : callable
        Returns the variants in report order (a function, so the constraint study
        reads :data:`ppc_opt.config.CONSTRAINT_NAMES` when run).
    reference : str
        The variant a variant without ``compare_to`` is paired against.
    envs : tuple of str
        The envs ``--envs study`` (the default) runs.
    axes : tuple of str
        Names of the sweep axes of the variants' ``coords`` (empty: not a sweep).
    anchors : tuple of str
        Variants that ``--trials-anchor`` may run on more seeds (constraint study:
        ``all`` and ``none`` on the full protocol).
    """

    name: str
    title: str
    claim: str
    variants_fn: Callable[[], list[Variant]]
    reference: str
    envs: tuple[str, ...] = ENV_IDS
    axes: tuple[str, ...] = ()
    anchors: tuple[str, ...] = field(default=())

    def variants(self) -> list[Variant]:
        out = self.variants_fn()
        names = [v.name for v in out]
        if len(set(names)) != len(names) or self.reference not in names:
            raise ValueError(f"study {self.name}: variant names must be distinct and include the reference "
                             f"{self.reference!r}; got {names}")
        return out

    def compare_to(self, variant: Variant) -> str | None:
        """The variant ``variant`` is paired against (None for the reference itself)."""
        if variant.name == self.reference:
            return None
        return variant.compare_to or self.reference


def _structural() -> list[Variant]:
    # The paper's Table 2 on its own operator (the closed form): one switch off at a time.
    w = "ppc_closed"
    return [Variant("full", w), Variant("no_cos_theta", w, ppc="alpha_cos_theta=false"),
            Variant("linear_delta", w, ppc="path_profile=linear"), Variant("no_alpha", w, ppc="use_alpha=false"),
            Variant("no_perp_projection", w, ppc="delta_perp_projection=false"),
            Variant("no_delta", w, ppc="use_delta=false")]


#: Noise grid of issue 11: sigma_v (relative speed error) x sigma_theta (deg).
NOISE_SIGMA_V: tuple[float, ...] = (0.0, 0.1, 0.3, 0.5)
NOISE_SIGMA_THETA_DEG: tuple[float, ...] = (0.0, 10.0, 20.0, 40.0)
#: Grid points also run on the raw reading (no filter after the noisy oracle).
NOISE_RAW_POINTS: tuple[tuple[float, float], ...] = ((0.3, 20.0), (0.5, 40.0))


def _noise() -> list[Variant]:
    out = [Variant("bare", "open_loop")]
    for sv in NOISE_SIGMA_V:
        for st in NOISE_SIGMA_THETA_DEG:
            out.append(Variant(f"ppc_auto_sv{sv:g}_st{st:g}", "ppc_auto",
                               velocity=f"oracle:sigma_v={sv:g},sigma_theta_deg={st:g}",
                               series="ppc_auto", coords=(sv, st)))
    # What the filter after the raw reading buys (docs/wrapper.md "Velocity noise"): the
    # raw reading at the paper's "typical tracker" level and at the grid's corner.
    for sv, st in NOISE_RAW_POINTS:
        out.append(Variant(f"ppc_auto_raw_sv{sv:g}_st{st:g}", "ppc_auto",
                           velocity=f"oracle:sigma_v={sv:g},sigma_theta_deg={st:g},filter=0",
                           series="ppc_auto (raw reading, filter=0)", coords=(sv, st)))
    out.append(Variant("ppc_auto_tracker", "ppc_auto", velocity="tracker:sigma_p_m=0.002", series="tracker"))
    return out


#: Latency sweep of issue 11: delays (env steps) under both timings.
LATENCY_DELAYS: tuple[int, ...] = (0, 1, 2, 4, 8)
LATENCY_WRAPPERS: tuple[str, ...] = ("open_loop", "fast_reinfer", "ppc_auto")


def _latency() -> list[Variant]:
    out = []
    for timing in ("shift", "drop"):
        for d in LATENCY_DELAYS:
            for w in LATENCY_WRAPPERS:
                out.append(Variant(f"{w}_{timing}_d{d}", w, delay_steps=d, timing=timing,
                                   series=f"{w} ({timing})", coords=(float(d),),
                                   compare_to=None if w == "open_loop" else f"open_loop_{timing}_d{d}"))
    return out


#: Latency sweep of issue 10 (flow policies): delays (env steps) and the methods compared.
FLOW_LATENCY_DELAYS: tuple[int, ...] = (0, 2, 4, 6)
FLOW_LATENCY_WRAPPERS: tuple[str, ...] = ("open_loop", "async_blend", "rtc", "ppc_auto", "rtc_ppc")


def _latency_flow() -> list[Variant]:
    # The timing is the user's --timing (shift by default): with MoveBench's delta actions
    # a flow policy that front-loads its correction fails under drop (docs/wrapper.md
    # "RTC + PPC"), so each timing is its own run, paired within it.
    return [Variant(f"{w}_d{d}", w, delay_steps=d, series=w, coords=(float(d),),
                    compare_to=None if w == "open_loop" else f"open_loop_d{d}")
            for d in FLOW_LATENCY_DELAYS for w in FLOW_LATENCY_WRAPPERS]


def _sweep(wrapper: str, key: str, values: Sequence[float], default: float) -> list[Variant]:
    """``wrapper`` with PPCConfig field ``key`` at each value, paired against the default value."""
    def name(x: float) -> str:
        return f"{wrapper}_{key}_{x:g}"
    return [Variant(name(x), wrapper, ppc=f"{key}={x!r}", series=wrapper, coords=(float(x),),
                    compare_to=None if x == default else name(default)) for x in values]


#: Grasp-gate radii of issue 11 (m).
GRASP_RADII_M: tuple[float, ...] = (0.0, 0.01, 0.02, 0.03, 0.05)
#: Path-effort weights of issue 11.
LAMBDAS: tuple[float, ...] = (0.01, 0.1, 1.0, 3.0, 10.0)


def _grasp_radius() -> list[Variant]:
    return [Variant("bare", "open_loop"), *_sweep("ppc_auto", "grasp_radius_m", GRASP_RADII_M, 0.03)]


def _lambda() -> list[Variant]:
    return [Variant("bare", "open_loop"), *_sweep("ppc_closed", "lam", LAMBDAS, 1.0),
            *_sweep("ppc_auto", "lam", LAMBDAS, 1.0)]


def _closed_switch(pairs: Sequence[tuple[str, str]]) -> list[Variant]:
    """The paper's operator (``ppc_closed``) in full and with each switch of ``pairs`` (name, --ppc)."""
    return [Variant("full", "ppc_closed"), *[Variant(n, "ppc_closed", ppc=p) for n, p in pairs]]


#: Fixed pace factors of the paper's fixed-alpha study (Fig. 5b).
FIXED_ALPHAS: tuple[float, ...] = (2.0, 4.0, 6.0, 8.0)
#: beta_out values of the paper's sweep (Fig. 5a); the derived default is 1 - 2^(-K/T).
BETA_OUTS: tuple[float, ...] = (0.02, 0.04, 0.06, 0.12, 0.16, 0.25, 0.4)
#: The derived beta_out at the default chunk geometry (K = 2, T = 16), 0.0830.
BETA_OUT_DERIVED: float = 1.0 - 2.0 ** (-2 / 16)


def _fixed_alpha() -> list[Variant]:
    return [Variant("full", "ppc_closed", series="dynamic"),
            *[Variant(f"alpha_{a:g}", "ppc_closed", ppc=f"alpha_fixed={a!r}", series="fixed alpha", coords=(a,))
              for a in FIXED_ALPHAS]]


def _beta_out() -> list[Variant]:
    out = [Variant("full", "ppc_closed", series="ppc_closed", coords=(BETA_OUT_DERIVED,))]
    out += [Variant(f"beta_out_{b:g}", "ppc_closed", ppc=f"beta_out={b!r}", series="ppc_closed", coords=(b,))
            for b in BETA_OUTS]
    return sorted(out, key=lambda v: v.coords)


def _vmax() -> list[Variant]:
    return [Variant("bare", "open_loop"),
            *[Variant(f"{w}_vmax_{v:g}", w, v_max_mps=v, compare_to=None if v == 1.0 else f"{w}_vmax_1")
              for w in ("ppc_closed", "ppc_auto") for v in (1.0, 2.0)]]


def _nu_gate() -> list[Variant]:
    return [Variant(f"{w}_nu_{b}", w, ppc=f"nu_baseline={b}", compare_to=None if b == "step" else f"{w}_nu_step")
            for w in ("ppc_closed", "ppc_auto") for b in ("step", "chunk", "episode")]


def _feed_forward() -> list[Variant]:
    return [Variant("bare", "open_loop"), Variant("feed_forward", "feed_forward"),
            Variant("ppc_closed", "ppc_closed"), Variant("ppc_auto", "ppc_auto")]


STUDIES: dict[str, Study] = {s.name: s for s in (
    Study("constraints", "ppc_qp under every constraint variant (issue 9 §2)",
          "what each QP constraint costs in success and buys in safety (not in the paper)",
          constraint_variants, REFERENCE_VARIANT, anchors=("all", "none")),
    Study("structural", "the closed form with one component off (paper Table 2)",
          "GR00T, dyn-only: full 66.1; no cos-theta 57.6; linear delta 50.9; no alpha 37.8; "
          "delta without perpendicular projection 59.7; no delta 41.9",
          _structural, "full", envs=DYNAMIC_ENVS),
    Study("noise", "PPC auto under velocity noise (sigma_v x sigma_theta) and the Kalman tracker",
          "PPC never falls below bare; at sigma_v <= 0.3, sigma_theta <= 20 deg it keeps most of its gain",
          _noise, "bare", envs=NOISE_ENVS, axes=("sigma_v", "sigma_theta_deg")),
    Study("latency", "bare, fast re-inference and PPC auto at delay 0..8 under shift and drop timing",
          "not in the paper (its loop is synchronous)", _latency, "open_loop_shift_d2", envs=LATENCY_ENVS,
          axes=("delay_steps",)),
    Study("latency_flow", "a flow policy at delay 0, 2, 4, 6: bare, async blending, RTC, PPC auto, RTC + PPC "
          "(under --timing)", "issue 10: rtc_ppc at least as good as the better of rtc and ppc_auto at every delay",
          _latency_flow, "open_loop_d2", envs=LATENCY_ENVS, axes=("delay_steps",)),
    Study("grasp_radius", "PPC auto's grasp gate radius 0..50 mm",
          "not ablated in the paper; ours: 30 mm costs 5.7 points on the scripted policy",
          _grasp_radius, "ppc_auto_grasp_radius_m_0.03", axes=("grasp_radius_m",)),
    Study("lambda", "path-effort weight lambda 0.01..10 (closed form and auto)",
          "the paper fixes lambda = 1", _lambda, "ppc_closed_lam_1", axes=("lam",)),
    Study("latch", "the 2-EMA latch off (paper: -6.0 points)", "latch off: -6.0 (GR00T, dyn-only)",
          lambda: _closed_switch([("latch_off", "use_latch=false")]), "full", envs=DYNAMIC_ENVS),
    Study("lucas", "second-order terms: the Lucas branch alone removed, all off, the paper's printed formulas",
          "Lucas branch removed: -3.4 (GR00T, dyn-only)",
          lambda: _closed_switch([("no_lucas", "lucas_branch=false"), ("second_order_off", "second_order=off"),
                                  ("paper", "second_order=paper"),
                                  ("paper_no_lucas", "second_order=paper,lucas_branch=false")]),
          "full", envs=DYNAMIC_ENVS),
    Study("fixed_alpha", "a fixed pace factor alpha in {2, 4, 6, 8} against the dynamic pace law",
          "fixed alpha 4 or 6 ~58 %, collapse at 8; dynamic 66.1 (GR00T, dyn-only)",
          _fixed_alpha, "full", envs=DYNAMIC_ENVS, axes=("alpha_fixed",)),
    Study("beta_out", "the latch's outer EMA rate beta_out (derived default 0.083)",
          "peak ~68 % near beta_out = 0.08 (GR00T, dyn-only)", _beta_out, "full", envs=DYNAMIC_ENVS,
          axes=("beta_out",)),
    Study("vmax", "V_max 1 -> 2 m/s (both caps) on AccelHard", "AccelHard 33 -> 27 % (GR00T)", _vmax,
          "bare", envs=("MoveBench-AccelHard-v1",)),
    Study("nu_gate", "the nu_t gate's displacement baseline: one step, since the last reset, since the episode start",
          "nu_t fires on 82.7 % of Teleport resets, 0 % elsewhere", _nu_gate, "ppc_closed_nu_step"),
    Study("feed_forward", "naive feed-forward (target displacement added to every row) against PPC",
          "not in the paper; PPC must beat it to justify itself", _feed_forward, "feed_forward"),
)}


def get_study(name: str) -> Study:
    """The study ``name``.

    Raises
    ------
    ValueError
        Naming the known studies.
    """
    try:
        return STUDIES[name]
    except KeyError:
        raise ValueError(f"unknown study {name!r}; expected one of {list(STUDIES)}") from None
