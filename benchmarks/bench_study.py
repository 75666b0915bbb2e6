"""Study speed and memory: the paper study's wall time with 1 and 2 workers, the Dask overhead,
and peak memory of a large study streamed in chunks.

    python benchmarks/bench_study.py [--profile paper|physical] [--memory-trials 1000000] [--pool-only]
"""

from __future__ import annotations

import argparse
import resource
import shutil
import tempfile
import time
from pathlib import Path

from proxops.study import executors, runner
from proxops.study.spec import builtin, from_dict


def timed(spec, executor) -> float:
    out = Path(tempfile.mkdtemp(prefix="proxops-bench-")) / "s"
    try:
        t0 = time.perf_counter()
        runner.run_study(spec, out, executor)
        return time.perf_counter() - t0
    finally:
        executor.close()
        shutil.rmtree(out.parent, ignore_errors=True)


def peak_rss_mb() -> tuple[float, float]:
    """Peak resident memory (MB) of this process and of its largest finished child."""
    return (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--profile", default="physical", choices=["paper", "physical"])
    ap.add_argument("--memory-trials", type=int, default=1_000_000)
    ap.add_argument("--skip-dask", action="store_true")
    ap.add_argument("--memory-only", action="store_true", help="run only the memory study (in a fresh process)")
    ap.add_argument("--pool-only", action="store_true", help="time only the 2-worker process pool (no memory study)")
    a = ap.parse_args()
    spec = builtin("paper").with_profiles([a.profile])
    print(f"# paper study, profile {a.profile}: {spec.n_trials:,} trials, chunks of {spec.chunk_trials}")
    if a.pool_only:
        s = timed(spec, executors.ProcessExecutor(2))
        print(f"process pool, 2 worker(s): {s:6.2f} s  ({spec.n_trials / s:,.0f} trials/s)", flush=True)
        return
    for w in () if a.memory_only else (1, 2):
        ex = executors.InlineExecutor() if w == 1 else executors.ProcessExecutor(w)
        s = timed(spec, ex)
        print(f"process pool, {w} worker(s): {s:6.2f} s  ({spec.n_trials / s:,.0f} trials/s)", flush=True)
    if not (a.skip_dask or a.memory_only):
        from distributed import LocalCluster

        with LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None) as cluster:
            s = timed(spec, executors.DaskExecutor(cluster=cluster))
            print(f"Dask LocalCluster, 2 workers: {s:6.2f} s (cluster already started)", flush=True)
    # memory: a large, cheap study streamed in chunks (short trials: 30 s of free drift + control)
    n_ic = 27
    per_cell = max(1, a.memory_trials // (n_ic * 2))
    big = from_dict({
        "name": "memory", "profiles": [a.profile], "archs": ["deliberative"],
        "grid": {"approach_cm": [254.0, 762.0, 1270.0], "lateral_cm": [0.0, 127.0, -127.0], "cross_cm": [0.0, 94.0, -94.0]},
        "sensors": [{"sensor": "exact", "trials": per_cell}, {"sensor": "laser", "filter": "kalman", "trials": per_cell}],
        "max_time_s": 30.0, "chunk_trials": 20000, "trajectories_per_cell": 0,
    })
    s = timed(big, executors.ProcessExecutor(2))
    me, child = peak_rss_mb()
    print(f"memory study: {big.n_trials:,} trials x 300 steps in {s:.1f} s; peak RSS driver {me:.0f} MB, largest worker {child:.0f} MB")


if __name__ == "__main__":
    main()
