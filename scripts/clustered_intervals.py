"""Pooled intervals when one seed is one scene in every env (seed-clustered statistics).

    python scripts/clustered_intervals.py docs/results/flow docs/results/scripted docs/results/bc \
        [--wrapper ppc_auto] [--bare open_loop] [--boot 10000]

MoveBench draws an episode's object, yaw, spawn point and joint noise from its seed
alone, so seed ``s`` is the same scene in all ten envs. The report's pooled columns
(Dyn.Only, All, the families) apply Clopper-Pearson and McNemar to 900 or 1000 episodes
as if they were independent; they are 100 clusters of 9 or 10. This script recomputes,
for each folder, the dynamic-only success of the bare policy and of ``--wrapper`` and
their paired gain with the seed as the unit:

* ``deff``: the design effect, the clustered variance over the independent one;
* the success intervals and the gain's interval from a seed bootstrap (``--boot``
  resamples of the 100 seeds, percentile, fixed RNG seed 0);
* the gain's p-value from an exact sign-flip test on the per-seed differences
  (Monte Carlo with ``--boot`` draws when there are more than 20 non-zero seeds).

Prints one Markdown table; the report's own (independent) interval and McNemar p are
shown beside them.
"""
from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

import numpy as np

from movebench.evaluation.runner import load_records
from movebench.reporting.stats import clopper_pearson, design_effect, mcnemar_paired, sign_flip_p

STATIC = "MoveBench-Static-v1"


def _per_seed(records, policy_wrapper: tuple[str, str]) -> dict[int, dict[str, bool]]:
    out: dict[int, dict[str, bool]] = defaultdict(dict)
    for r in records:
        if (r.key.policy, r.key.wrapper) == policy_wrapper and r.key.env != STATIC:
            out[r.key.seed][r.key.env] = bool(r.success)
    return out


def analyse(folder: Path, wrapper: str, bare: str, boot: int) -> dict:
    records = load_records(folder)
    policies = sorted({r.key.policy for r in records})
    if len(policies) != 1:
        raise SystemExit(f"{folder}: expected the records of one policy, found {policies}")
    pol = policies[0]
    a, b = _per_seed(records, (pol, wrapper)), _per_seed(records, (pol, bare))
    seeds = sorted(set(a) & set(b))
    if not seeds:
        raise SystemExit(f"{folder}: no seed has both {wrapper} and {bare} records")
    envs = [sorted(set(a[s]) & set(b[s])) for s in seeds]
    xa = [np.array([a[s][e] for e in es], dtype=float) for s, es in zip(seeds, envs)]
    xb = [np.array([b[s][e] for e in es], dtype=float) for s, es in zip(seeds, envs)]
    diff = [u - v for u, v in zip(xa, xb)]
    n = sum(x.size for x in xa)
    rng = np.random.default_rng(0)
    idx = rng.integers(0, len(seeds), size=(boot, len(seeds)))
    sizes = np.array([x.size for x in xa], dtype=float)
    ka, kb = np.array([x.sum() for x in xa]), np.array([x.sum() for x in xb])
    rate_a, rate_b = ka[idx].sum(1) / sizes[idx].sum(1), kb[idx].sum(1) / sizes[idx].sum(1)
    gain = rate_a - rate_b
    flat_a, flat_b = np.concatenate(xa).astype(bool), np.concatenate(xb).astype(bool)
    mc = mcnemar_paired(list(flat_a), list(flat_b))
    per_seed_d = np.array([d.sum() for d in diff]) / sizes
    return {
        "folder": str(folder), "policy": pol, "n": n, "seeds": len(seeds),
        "bare": (100 * flat_b.mean(), clopper_pearson(int(flat_b.sum()), n), np.percentile(100 * rate_b, [2.5, 97.5]),
                 design_effect(xb)),
        "wrapped": (100 * flat_a.mean(), clopper_pearson(int(flat_a.sum()), n),
                    np.percentile(100 * rate_a, [2.5, 97.5]), design_effect(xa)),
        "gain": (100 * (flat_a.mean() - flat_b.mean()), mc.p_value, np.percentile(100 * gain, [2.5, 97.5]),
                 design_effect(diff), sign_flip_p(per_seed_d, rng, boot)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folders", nargs="+", type=Path, help="results folders (one policy each)")
    ap.add_argument("--wrapper", default="ppc_auto")
    ap.add_argument("--bare", default="open_loop")
    ap.add_argument("--boot", type=int, default=10000, help="bootstrap resamples and sign-flip draws")
    args = ap.parse_args()
    print(f"| folder | dynamic-only, {args.bare} (indep. CP / seed bootstrap, deff) | {args.wrapper} "
          f"(same) | gain, points (McNemar p / seed bootstrap 95 % / sign-flip p, deff) |")
    print("|---|---|---|---|")
    for f in args.folders:
        r = analyse(f, args.wrapper, args.bare, args.boot)
        cells = []
        for key in ("bare", "wrapped"):
            rate, cp, bs, deff = r[key]
            cells.append(f"{rate:.1f} [{100 * cp[0]:.1f}, {100 * cp[1]:.1f}] / [{bs[0]:.1f}, {bs[1]:.1f}], {deff:.2f}")
        g, p, bs, deff, p_sf = r["gain"]
        floor = 1.0 / (args.boot + 1)
        sf = f"p < {floor:.0e}" if p_sf <= floor * (1 + 1e-9) else f"p = {p_sf:.2g}"
        cells.append(f"{g:+.1f} (p = {p:.2g} / [{bs[0]:+.1f}, {bs[1]:+.1f}] / {sf}, {deff:.2f})")
        print(f"| `{r['folder']}` ({r['seeds']} seeds, {r['n']} episodes) | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
