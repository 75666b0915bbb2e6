"""Report speed: `build_report` of a study folder with its figures drawn in this process (workers=1)
against drawn by the rendering pool (the default), each in a fresh process, alternating.

    python benchmarks/bench_report.py STUDY_DIR [--repeat 3]

STUDY_DIR is a finished study, e.g. from ``proxops study paper --profile paper --out STUDY_DIR``.
Both sides write the same report files (the figures' PNG bytes are equal: tests/test_report.py).
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys

BUILD = """
import time
t0 = time.perf_counter()
from proxops.report.build import build_report
build_report({root!r}, workers={workers})
print(time.perf_counter() - t0)
"""
"""One report, imports included: wall seconds."""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", help="a finished study folder")
    ap.add_argument("--repeat", type=int, default=3, help="runs per side (the best counts)")
    a = ap.parse_args()
    sides = {"in this process (workers=1)": 1, "rendering pool (default)": None}
    times = {name: [] for name in sides}
    for _ in range(a.repeat):
        for name, workers in sides.items():  # alternate, so load affects both alike
            done = subprocess.run([sys.executable, "-c", BUILD.format(root=os.path.abspath(a.root), workers=workers)],
                                  capture_output=True, text=True, check=True)
            times[name].append(float(done.stdout))
    print(f"# build_report({a.root}), {platform.processor() or platform.machine()}, {os.cpu_count()} cores")
    for name, t in times.items():
        print(f"{name:<32} best {min(t):6.2f} s   runs {' '.join(f'{x:.2f}' for x in t)}")
    serial, pooled = (min(t) for t in times.values())
    print(f"{'ratio':<32} {serial / pooled:.2f}x")


if __name__ == "__main__":
    main()
