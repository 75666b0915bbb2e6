"""A user's controller as a per-trial kernel (fused) against the same law written with numpy (per-step route).

Both controllers steer toward the port at a speed proportional to the distance (examples/my_controller.py,
examples/kernel_controller.py); the same starts, the same sensor and filter, in one process. Prints trials/s
and trial-steps/s of each, and their ratio; the first run's time is printed apart (the kernel's compile, once per
process, and the first time on a machine the fused loop's, which numba then caches).

    python benchmarks/bench_kernel_controller.py [--trials 2000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from proxops.gnc import plugins
from proxops.sim import RunConfig, simulate

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=3, help="runs of each (the best counts)")
    a = ap.parse_args()
    plugins.load(EXAMPLES / "my_controller.py")
    plugins.load(EXAMPLES / "kernel_controller.py")
    rng = np.random.default_rng(0)
    r0 = np.column_stack([rng.uniform(1.5, 4.0, a.trials), rng.uniform(-1.0, 1.0, a.trials),
                          rng.uniform(-1.0, 1.0, a.trials)])
    t0 = time.perf_counter()
    simulate(RunConfig(profile="physical", arch="pd-kernel", sensor="laser", filter="kalman"), r0[:8], seed=1)
    print(f"first run (compiles, 8 trials): {time.perf_counter() - t0:.1f} s")
    print(f"{'controller':<34}{'trials/s':>12}{'trial-steps/s':>16}")
    rates = {}
    for label, arch, fused in (("pd-approach (numpy, per step)", "pd-approach", True),
                               ("pd-kernel, per-step route", "pd-kernel", False),
                               ("pd-kernel (fused)", "pd-kernel", True)):
        cfg = RunConfig(profile="physical", arch=arch, sensor="laser", filter="kalman")
        best, steps = float("inf"), 0
        for _ in range(a.repeat):
            t0 = time.perf_counter()
            res = simulate(cfg, r0, seed=1, fused=fused)
            best = min(best, time.perf_counter() - t0)
            steps = int(res.metrics["n_steps"].sum())
        rates[label] = a.trials / best
        print(f"{label:<34}{a.trials / best:>12.0f}{steps / best:>16.3g}", flush=True)
    print(f"fused kernel / numpy controller: {rates['pd-kernel (fused)'] / rates['pd-approach (numpy, per step)']:.1f}x")


if __name__ == "__main__":
    main()
