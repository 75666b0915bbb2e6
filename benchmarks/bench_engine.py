"""Engine speed: trials/s and trial-steps/s, batched against a plain per-trial Python loop.

For each architecture and sensor, N trials cycle through the paper's 27 grid initial
conditions. The batched engine runs them as one batch; the baseline is a plain Python
loop calling the same engine (same model, same process) once per trial with
n_trials = 1, timed on a sample of trials and scaled to N.

    python benchmarks/bench_engine.py [--profile paper|physical] [--trials 1000 10000] [--loop-sample 27]

``--targets BASELINE_PYTHON`` instead times the speed targets as whole commands (and one
in-process trial), alternating this tree's interpreter with BASELINE_PYTHON (a second venv
with the previous commit installed) so machine load affects both sides alike:

    python benchmarks/bench_engine.py --targets /tmp/prev-eng-venv/bin/python [--repeat 3]

``--targets jit`` times this tree against itself without its ahead-of-time build
(``PROXOPS_AOT=0``: numba's JIT), which is what ``proxops compile`` buys:

    proxops compile && python benchmarks/bench_engine.py --targets jit

``--kernels BASELINE_PYTHON`` times batches in-process on one thread (CPU seconds of
`simulate` after a warm-up, kernels loaded), the two sides alternating the same way:

    python benchmarks/bench_engine.py --kernels /tmp/prev-eng-venv/bin/python [--repeat 3]
"""

from __future__ import annotations

import argparse
import itertools
import os
import platform
import shutil
import subprocess
import sys
import tempfile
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


ONE_TRIAL = """
import time, numpy as np
from proxops.sim import RunConfig, simulate
cfg, r0 = RunConfig(arch="reactive"), np.array([[12.70, 1.27, 0.94]])
simulate(cfg, r0)  # warm: models built, kernels loaded
t = []
for _ in range(5):
    t0 = time.perf_counter()
    simulate(cfg, r0)
    t.append(time.perf_counter() - t0)
print(min(t))
"""


POOL_STUDY = """
import shutil, tempfile, time
from pathlib import Path
from proxops.study import executors, runner
from proxops.study.spec import builtin
spec, out = builtin("paper").with_profiles(["{profile}"]), Path(tempfile.mkdtemp()) / "s"
ex = executors.ProcessExecutor(2)
t0 = time.perf_counter()
runner.run_study(spec, out, ex)
print(time.perf_counter() - t0)
ex.close()
shutil.rmtree(out.parent)
"""
"""The paper study's trials on a 2-worker pool, without the CLI and the report (as `bench_study.py --pool-only`)."""


KERNEL_BATCH = """
import time, numpy as np
from proxops.sim import RunConfig, simulate
cfg = RunConfig(profile="{profile}", arch="{arch}", sensor="{sensor}", filter="{filt}")
r0 = np.tile([[12.70, 1.27, 0.94]], ({trials}, 1))
params = {{"laser_rel_error": np.random.default_rng(0).uniform(0.0, 0.2, {trials})}} if {dispersed} else None
take = lambda p, k: None if p is None else {{n: v[:k] for n, v in p.items()}}
simulate(cfg, r0[:64], params=take(params, 64), parallel=False)  # warm: models built, kernels loaded
t0 = time.process_time()
res = simulate(cfg, r0, params=params, parallel=False)
print(time.process_time() - t0, int(res.metrics["n_steps"].sum()))
"""
"""One batch from (1270, 127, 94) cm in-process, on one thread: CPU seconds and trial-steps (`dispersed`: the laser's
relative error drawn per trial)."""

KERNEL_CASES = (("paper", "deliberative", "exact", "none", False, 10000),
                ("physical", "deliberative", "exact", "none", False, 3000),
                ("physical", "deliberative", "laser", "none", False, 3000),
                ("physical", "deliberative", "laser", "kalman", False, 3000),
                ("physical", "deliberative", "laser", "kalman", True, 1000),
                ("paper", "reactive", "exact", "none", False, 3000),
                ("physical", "reactive", "laser", "none", False, 1000),
                ("physical", "reactive", "laser", "kalman", True, 300),
                ("physical", "glideslope", "laser", "none", False, 1000),
                ("physical", "lqr", "laser", "none", False, 1000),
                ("physical", "deliberative", "laser", "cw-kalman", False, 300))


def kernels(baseline: str, repeat: int) -> None:
    sides = {"previous": baseline, "now": sys.executable}
    env = dict(os.environ, PROXOPS_NUMBA="1", NUMBA_NUM_THREADS="1")
    print(f"# in-process batches, one thread, {platform.processor() or platform.machine()}; previous = {baseline}")
    print(f"{'profile':<10}{'arch':<14}{'sensor':<8}{'filter':<11}{'dispersed':<11}{'trials':>7}{'previous ns/step':>18}"
          f"{'now ns/step':>13}{'ratio':>8}")
    for profile, arch, sensor, filt, dispersed, trials in KERNEL_CASES:
        best = {side: float("inf") for side in sides}
        code = KERNEL_BATCH.format(profile=profile, arch=arch, sensor=sensor, filt=filt, dispersed=dispersed, trials=trials)
        for _ in range(repeat):
            for side, py in sides.items():  # alternate, so load affects both alike
                done = subprocess.run([py, "-c", code], capture_output=True, text=True, env=env)
                if done.returncode != 0:
                    raise SystemExit(f"{side}: {profile} {arch} {sensor} failed:\n{done.stderr}")
                cpu_s, steps = done.stdout.split()
                best[side] = min(best[side], float(cpu_s) / int(steps) * 1e9)
        print(f"{profile:<10}{arch:<14}{sensor:<8}{filt:<11}{'yes' if dispersed else 'no':<11}{trials:>7}"
              f"{best['previous']:>18.1f}{best['now']:>13.1f}"
              f"{best['previous'] / best['now']:>7.2f}x", flush=True)


def target_commands(out: str) -> dict[str, list[str]]:
    """The issue's targets: name -> argv after the interpreter."""
    run = ["-m", "proxops", "run"]
    return {
        "run --trials 1 (whole command)": [*run, "--trials", "1"],
        "run paper deliberative exact 500,50,37 in x10000": [*run, "--profile", "paper", "--arch", "deliberative", "--sensor",
                                                            "exact", "--ic", "500,50,37", "--units", "in", "--trials", "10000"],
        "study paper --profile paper, 2 workers": ["-m", "proxops", "study", "paper", "--profile", "paper", "--workers", "2",
                                                  "--out", os.path.join(out, "s")],
        "study paper --profile physical, 2 workers": ["-m", "proxops", "study", "paper", "--profile", "physical", "--workers",
                                                     "2", "--out", os.path.join(out, "s")],
        "paper study, profile paper, 2-worker pool (no CLI, report)": ["-c", POOL_STUDY.format(profile="paper")],
        "paper study, profile physical, 2-worker pool (no CLI, report)": ["-c", POOL_STUDY.format(profile="physical")],
        "one reactive trial from (1270,127,94) cm, in-process": ["-c", ONE_TRIAL],
    }


def targets(baseline: str, repeat: int, only: list[str] | None) -> None:
    jit = baseline == "jit"  # this tree without its ahead-of-time build
    sides = {"previous": sys.executable if jit else baseline, "now": sys.executable}
    envs = {"previous": dict(os.environ, PROXOPS_AOT="0") if jit else None, "now": None}
    print(f"# speed targets, {platform.processor() or platform.machine()}, {os.cpu_count()} cores; previous = {'this tree, PROXOPS_AOT=0' if jit else baseline}")
    print(f"{'target':<64}{'previous s':>12}{'now s':>10}{'ratio':>8}")
    out = tempfile.mkdtemp(prefix="proxops-bench-")
    try:
        for name, argv in target_commands(out).items():
            if only and not any(o in name for o in only):
                continue
            best = {side: float("inf") for side in sides}
            for _ in range(repeat):
                for side, py in sides.items():  # alternate, so load affects both alike
                    shutil.rmtree(os.path.join(out, "s"), ignore_errors=True)
                    t0 = time.perf_counter()
                    done = subprocess.run([py, *argv], capture_output=True, text=True, cwd=out, env=envs[side])
                    wall = time.perf_counter() - t0
                    if done.returncode != 0:
                        raise SystemExit(f"{side}: {' '.join(argv)} failed:\n{done.stderr}")
                    best[side] = min(best[side], float(done.stdout) if argv[0] == "-c" else wall)
            print(f"{name:<64}{best['previous']:>12.3f}{best['now']:>10.3f}{best['previous'] / best['now']:>7.1f}x", flush=True)
    finally:
        shutil.rmtree(out, ignore_errors=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--targets", metavar="BASELINE_PYTHON",
                    help="time the speed targets against this interpreter ('jit': this tree without its ahead-of-time build)")
    ap.add_argument("--kernels", metavar="BASELINE_PYTHON", help="time in-process batches against this interpreter")
    ap.add_argument("--repeat", type=int, default=3, help="with --targets or --kernels: runs per side (the best counts)")
    ap.add_argument("--only", nargs="+", help="with --targets: only targets whose name contains one of these")
    ap.add_argument("--profile", default="paper", choices=["paper", "physical"])
    ap.add_argument("--trials", type=int, nargs="+", default=[1000, 10000])
    ap.add_argument("--loop-sample", type=int, default=27)
    ap.add_argument("--archs", nargs="+", default=["deliberative", "reactive"])
    ap.add_argument("--sensors", nargs="+", default=["exact", "laser"])
    a = ap.parse_args()
    if a.targets:
        targets(a.targets, a.repeat, a.only)
        return
    if a.kernels:
        kernels(a.kernels, a.repeat)
        return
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
