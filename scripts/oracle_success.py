"""Oracle success rate per MoveBench environment (issue 3 acceptance: >= 95 % everywhere).

    python scripts/oracle_success.py                 # 100 seeds (0..99) x 10 envs
    python scripts/oracle_success.py --seeds 20 --envs MovingHard,Teleport

Prints a Markdown table: successes, rate with its 95 % Clopper-Pearson interval, mean
and max steps to success, and the failed seeds. Evaluation seeds 0..99 are the ones
the benchmark protocol uses (SPEC §7); demonstrations use disjoint seeds.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
from scipy.stats import beta

import movebench.envs.pick_moving  # noqa: F401  (registers the ids)
from movebench.envs import ENV_SUFFIXES
from movebench.experts.oracle import Oracle, run_episode


def clopper_pearson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    a = (1 - level) / 2
    lo = 0.0 if k == 0 else float(beta.ppf(a, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1 - a, k + 1, n - k))
    return lo, hi


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=100, help="seeds 0..N-1 per env")
    parser.add_argument("--envs", default=",".join(ENV_SUFFIXES), help="comma-separated suffixes")
    args = parser.parse_args(argv)
    print("| env | success | rate (95 % CI) | mean steps | max steps | failed seeds |")
    print("|---|---|---|---|---|---|")
    t0 = time.perf_counter()
    for suffix in args.envs.split(","):
        env = gym.make(f"MoveBench-{suffix}-v1", obs_mode="state_dict", render_backend="cpu")
        oracle = Oracle(env)
        results = [run_episode(env, s, oracle) for s in range(args.seeds)]
        env.close()
        ok = [r for r in results if r.success]
        lo, hi = clopper_pearson(len(ok), len(results))
        steps = [r.steps for r in ok] or [0]
        failed = ", ".join(f"{r.seed} ({r.object_name})" for r in results if not r.success) or "-"
        print(f"| {suffix} | {len(ok)}/{len(results)} | {100 * len(ok) / len(results):.0f} % "
              f"[{100 * lo:.0f}, {100 * hi:.0f}] | {np.mean(steps):.1f} | {max(steps)} | {failed} |",
              flush=True)
    print(f"\n{time.perf_counter() - t0:.0f} s total")


if __name__ == "__main__":
    main()
