"""Print the comparison of a study's controllers from its report: capture rate (Wilson 95 % interval), fuel, time
(the means over the docked trials; "-" where none docked).

    python examples/rl/compare.py runs/rl-study
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def table(run_dir: Path) -> str:
    """The ranking of every cell of the study in `run_dir` (its report.json), as a Markdown table."""
    report = json.loads((Path(run_dir) / "report.json").read_text())
    lines = ["| controller | docked | capture rate (95 % CI) | fuel L1 (cm/s) | time (s) | contact speed (cm/s) |",
             "|---|---|---|---|---|---|"]
    def num(x, fmt):
        return "-" if x is None else format(x, fmt)

    for group in report["ranking"]:
        for r in group["rows"]:
            lo, hi = r["capture_rate_ci95"]
            lines.append(f"| {r['label']} | {r['n_docked']} / {r['n_trials']} | {100 * r['capture_rate']:.1f} % "
                         f"({100 * lo:.1f}-{100 * hi:.1f}) | {num(r['fuel_l1_cm_s'], '.2f')} | {num(r['time_s'], '.0f')} | "
                         f"{num(r['contact_speed_l2_cm_s'], '.2f')} |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(table(Path(sys.argv[1] if len(sys.argv) > 1 else "runs/rl-study")))
