"""Engine speed: trials/s and trial-steps/s, batched against a plain per-trial Python loop.

For each architecture and sensor, N trials cycle through the paper's 27 grid initial
conditions. The batched engine runs them as one batch; the baseline is a plain Python
loop calling the same engine (same model, same process) once per trial with
n_trials = 1, timed on a sample of trials and scaled to N.

    python benchmarks/bench_engine.py [--profile paper|physical] [--trials 1000 10000] [--loop-sample 27]
"""

from __future__ import annotations

import argparse
import itertools
import platform
import time

import numpy as np

from proxops.paper_data import GRID_X_CM, GRID_Y_CM, GRID_Z_CM
from proxops.sim import RunConfig, simulate

GRID_M = np.array(list(itertools.product(GRID_X_CM, GRID_Y_CM, GRID_Z_CM))) / 100.0


def initial_conditions(n: int) -> np.ndarray:
    return GRID_M[np.arange(n) % len(GRID_M)]


def bench(cfg: RunConfig, n: int, loop_sample: int) -> dict:
    r0 = initial_conditions(n)
    t0 = time.perf_counter()
    res = simulate(cfg, r0, seed=1)
    batched_s = time.perf_counter() - t0
    steps = int(res.metrics["n_steps"].sum())
    # plain loop over a sample that covers every grid point once, scaled to n trials
    m = min(loop_sample, n)
    t0 = time.perf_counter()
    loop_steps = 0
    for i in range(m):
        one = simulate(cfg, r0[i : i + 1], seed=1, trial_ids=np.array([i]))
        loop_steps += int(one.metrics["n_steps"][0])
    loop_s = (time.perf_counter() - t0) * (steps / loop_steps)  # same trial-steps as the batch
    return {
        "trials": n,
        "batched_s": batched_s,
        "trials_per_s": n / batched_s,
        "trial_steps_per_s": steps / batched_s,
        "loop_trials_per_s": n / loop_s,
        "speedup": loop_s / batched_s,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="paper", choices=["paper", "physical"])
    ap.add_argument("--trials", type=int, nargs="+", default=[1000, 10000])
    ap.add_argument("--loop-sample", type=int, default=27)
    ap.add_argument("--archs", nargs="+", default=["deliberative", "reactive"])
    ap.add_argument("--sensors", nargs="+", default=["exact", "laser"])
    a = ap.parse_args()
    print(f"# proxops engine benchmark, profile {a.profile}, {platform.processor() or platform.machine()}, numpy {np.__version__}")
    print(f"{'arch':<13}{'sensor':<8}{'trials':>7}{'batched s':>11}{'trials/s':>11}{'trial-steps/s':>15}{'loop trials/s':>15}{'speedup':>9}")
    for arch, sensor in itertools.product(a.archs, a.sensors):
        cfg = RunConfig(profile=a.profile, arch=arch, sensor=sensor)
        for n in a.trials:
            r = bench(cfg, n, a.loop_sample)
            print(f"{arch:<13}{sensor:<8}{n:>7}{r['batched_s']:>11.2f}{r['trials_per_s']:>11.0f}{r['trial_steps_per_s']:>15.3g}"
                  f"{r['loop_trials_per_s']:>15.1f}{r['speedup']:>8.0f}x", flush=True)


if __name__ == "__main__":
    main()
