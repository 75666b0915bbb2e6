"""The study's per-chunk bookkeeping: does a chunk cost more when the folder already holds thousands?

Runs a study of one-trial chunks in this process (one worker, so the time between two
finished chunks is the chunk's simulation plus its storing) and compares the mean time
per chunk (and the median, which the first chunk's start-up does not move) of the first
and the last 100 chunks: in all, and in storing alone (from the chunk's result to the
progress call: its Parquet files and the manifest bookkeeping).

    python benchmarks/bench_manifest.py [--chunks 3000] [--window 100]
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from proxops.study import executors, runner
from proxops.study.spec import from_dict


class _Timed(executors.InlineExecutor):
    """The in-process executor, noting when each chunk's result is ready."""

    def __init__(self):
        self.ready = []

    def map_unordered(self, fn, tasks):
        for t in tasks:
            result = fn(t)
            self.ready.append(time.perf_counter())
            yield result


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--chunks", type=int, default=3000)
    ap.add_argument("--window", type=int, default=100)
    args = ap.parse_args()
    spec = from_dict({
        "name": "bench-manifest", "archs": ["deliberative"], "max_time_s": 200.0,
        "grid": {"approach_cm": [254.0], "lateral_cm": [0.0], "cross_cm": [0.0]},
        "sensors": [{"sensor": "exact", "trials": args.chunks}], "chunk_trials": 1,
    })
    stamps, executor = [], _Timed()
    out = Path(tempfile.mkdtemp(prefix="proxops-bench-")) / "s"
    try:
        t0 = time.perf_counter()
        runner.run_study(spec, out, executor, progress=lambda done, total: stamps.append(time.perf_counter()))
        wall = time.perf_counter() - t0
    finally:
        shutil.rmtree(out.parent, ignore_errors=True)
    stamps = np.array(stamps)  # stamps[0]: before the first chunk
    per_chunk_ms = np.diff(stamps) * 1e3
    storing_ms = (stamps[1:] - np.array(executor.ready)) * 1e3
    w = args.window
    out = {"chunks": args.chunks, "wall_s": round(wall, 1)}
    for key, ms in (("per_chunk", per_chunk_ms), ("storing", storing_ms)):
        for stat in ("mean", "median"):
            first, last = float(getattr(np, stat)(ms[:w])), float(getattr(np, stat)(ms[-w:]))
            out |= {f"{key}_{stat}_first_ms": round(first, 2), f"{key}_{stat}_last_ms": round(last, 2),
                    f"{key}_{stat}_last_over_first": round(last / first, 2)}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
