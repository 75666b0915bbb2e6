"""Wall time of one study under two source trees, alternating, in one run (after ``proxops compile`` in each).

    python benchmarks/compare_study.py benchmarks/six-controllers.toml --baseline-src /path/to/previous/src \\
        --workers 2 --repeat 2

Each tree's ``src`` goes first on ``PYTHONPATH`` of this interpreter; each run writes a fresh study folder under
a temporary directory. Prints every run's seconds, the median per tree, their ratio and the trials/s.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent / "src"


def _env(src: Path) -> dict:
    return dict(os.environ, PYTHONPATH=str(src), PROXOPS_AUTO_BUILD="0")


def _compile(src: Path) -> None:
    subprocess.run([sys.executable, "-m", "proxops", "compile"], env=_env(src), check=True, capture_output=True)


def _run(src: Path, study: Path, workers: int, out: Path) -> tuple[float, int]:
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "proxops", "study", str(study), "--out", str(out), "--workers", str(workers)],
                   env=_env(src), check=True, capture_output=True)
    seconds = time.perf_counter() - t
    report = json.loads((out / "report.json").read_text()) if (out / "report.json").exists() else {}
    return seconds, int(report.get("n_trials", 0))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study", type=Path)
    ap.add_argument("--baseline-src", type=Path, required=True)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=2)
    a = ap.parse_args()
    trees = {"baseline": a.baseline_src.resolve(), "this tree": HERE}
    for src in trees.values():
        _compile(src)
    times: dict[str, list[float]] = {k: [] for k in trees}
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(a.repeat):
            for name, src in trees.items():
                seconds, n = _run(src, a.study.resolve(), a.workers, Path(tmp) / f"{name.replace(' ', '_')}-{rep}")
                times[name].append(seconds)
                print(f"{name:10s} run {rep + 1}: {seconds:8.2f} s" + (f"  ({n / seconds:,.0f} trials/s)" if n else ""),
                      flush=True)
    med = {k: statistics.median(v) for k, v in times.items()}
    for k, v in med.items():
        print(f"{k:10s} median {v:8.2f} s")
    print(f"speed-up: {med['baseline'] / med['this tree']:.2f}x")


if __name__ == "__main__":
    main()
