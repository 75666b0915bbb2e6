"""What the per-step route pays per step (us): one paper reactive laser trial stepped one step at a time.

    python benchmarks/bench_step_overhead.py            # this tree's built-in path, best of three
    python benchmarks/bench_step_overhead.py --checked  # and the same controller forced through the checks
                                                        # a user's controller gets (read-only inputs, the Command
                                                        # checked), alternating the two in this process

Run it with two trees first on PYTHONPATH, alternating, to compare them (only same-run ratios count).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from proxops.sim import RunConfig, simulate

CFG = RunConfig(profile="paper", arch="reactive", sensor="laser", max_time_s=100.0)


def per_step_us(n_trials: int = 1, repeat: int = 3) -> float:
    r0 = np.tile([[2.54, 1.27, 0.94]], (n_trials, 1))
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        res = simulate(CFG, r0, seed=1, fused=False, coast_jumps=False)
        best = min(best, time.perf_counter() - t)
    return best / int(res.metrics["n_steps"][0]) * 1e6


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--checked", action="store_true", help="also time the user-controller path, alternating")
    ap.add_argument("--trials", type=int, default=1)
    args = ap.parse_args()
    per_step_us(args.trials, 1)  # warm: models built, kernels loaded
    if not args.checked:
        print(f"{per_step_us(args.trials):.1f}")
        return
    from proxops.sim import commands  # not in trees before the checks: imported only where they are timed

    built_in = commands.is_user
    best = {"built-in": np.inf, "checked": np.inf}
    for _ in range(5):
        for side in best:
            commands.is_user = built_in if side == "built-in" else (lambda ctrl: True)
            best[side] = min(best[side], per_step_us(args.trials, 1))
    commands.is_user = built_in
    print(f"{args.trials} trial(s): built-in {best['built-in']:.1f} us/step, checked {best['checked']:.1f} us/step, "
          f"ratio {best['checked'] / best['built-in']:.3f}")


if __name__ == "__main__":
    main()
