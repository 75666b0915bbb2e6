"""Tutorial: your controller against the built-ins in a dispersed study, and reading the report.

The study file `controller_study.toml` (next to this script) compares the
`pd-approach` controller of `examples/my_controller.py` with the built-in
deliberative, glideslope and LQR controllers on Sobol-drawn initial states with a
dispersed laser error. This script runs it, writes the report, reads the ranking
and the paired differences from ``report.json`` and draws fuel against time from
the results store with DuckDB.

    python examples/tutorials/controller_study.py --out runs/controllers            # 64 states, as the file says
    python examples/tutorials/controller_study.py --out runs/small --states 8       # a quick look

The same study from the command line: ``proxops study examples/tutorials/controller_study.toml --out runs/controllers``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from proxops.report.build import build_report
from proxops.study import executors, runner, store
from proxops.study.spec import from_dict, load

STUDY = Path(__file__).with_name("controller_study.toml")


def run(out: str | Path, states: int | None = None, workers: int = 1) -> dict:
    """Run the study into `out` (resumes if already there), write its report and return report.json.

    `states`: the number of drawn initial states (default: the study file's 64; use a power of two).
    """
    spec = load(STUDY)
    if states is not None:
        data = spec.model_dump()
        data["ics"]["n"] = states
        spec = from_dict(data, f"{STUDY} with {states} states")
    executor = executors.make_executor(workers, None, None)
    try:
        runner.run_study(spec, out, executor)
    finally:
        executor.close()
    build_report(out)
    return json.loads((Path(out) / "report.json").read_text())


def ranking(report: dict) -> list[dict]:
    """The report's cells, one per label, best capture rate first, then least fuel."""
    cells = [c for c in report["cells"] if c["ic_group"] == "dispersed"]
    return sorted(cells, key=lambda c: (-c["capture_rate"], c["fuel_l1_cm_s"] if c["fuel_l1_cm_s"] is not None else 1e9))


def print_summary(report: dict) -> None:
    """Print the ranking and each paired difference against the deliberative controller."""
    print(f"{report['n_trials']} trials; outcomes {report['outcomes']}")
    print(f"{'label':<14}{'docked':>8}{'capture (95 % CI)':>22}{'fuel L1 (cm/s)':>16}{'time (s)':>10}")
    for c in ranking(report):
        lo, hi = c["capture_rate_ci95"]
        fuel = "-" if c["fuel_l1_cm_s"] is None else f"{c['fuel_l1_cm_s']:.2f}"
        time = "-" if c["time_s"] is None else f"{c['time_s']:.0f}"
        print(f"{c['label']:<14}{c['n_docked']:>4}/{c['n_trials']:<3}{c['capture_rate']:>8.0%} [{lo:.0%}, {hi:.0%}]"
              f"{fuel:>16}{time:>10}")
    print("against deliberative, paired on the trials both docked (mean difference [95 % bootstrap interval]):")
    for p in report["paired"]:
        if p["ic_group"] != "dispersed" or "deliberative" not in (p["label_a"], p["label_b"]):
            continue
        sign, other = (1, p["label_b"]) if p["label_a"] == "deliberative" else (-1, p["label_a"])  # report: b - a
        parts = []
        for key, unit in (("fuel_l1_cm_s", "cm/s fuel"), ("time_s", "s")):
            d = p[key]
            if d is not None:
                lo, hi = sorted(sign * x for x in d["ci95"])
                parts.append(f"{sign * d['mean']:+.2f} {unit} [{lo:+.2f}, {hi:+.2f}]")
        print(f"  {other:<13}{p['n_both_docked']:>3} pairs: " + ("; ".join(parts) or "too few pairs"))


def plot_fuel_time(out: str | Path, png: str | Path) -> Path:
    """Fuel against time of every docked trial, one colour per label, from the results store (DuckDB)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # --8<-- [start:query]
    con = store.connect(out)  # DuckDB, with views `trials` and `trajectories` over the study's files
    rows = con.execute("""
        SELECT label, time_s, fuel_l1_mps * 100 AS fuel_cm_s
        FROM trials WHERE outcome_name = 'docked' ORDER BY label, trial_id
    """).fetchall()
    # --8<-- [end:query]
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for label in sorted({r[0] for r in rows}):
        pts = [(t, f) for lab, t, f in rows if lab == label]
        ax.plot([p[0] for p in pts], [p[1] for p in pts], "o", ms=4, alpha=0.8, label=label)
    ax.set_xlabel("time to capture (s)")
    ax.set_ylabel("fuel, sum of per-axis |dv| (cm/s)")
    ax.set_yscale("log")
    ax.set_title("docked trials: fuel against time")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return Path(png)


def tutorial(out_dir: str | Path, states: int = 8) -> dict:
    """The tutorial at the given size: the study folder, the printed summary and the figure, under `out_dir`."""
    out_dir = Path(out_dir)
    report = run(out_dir / "study", states=states)
    print_summary(report)
    return {"report": report, "figures": {"fuel-time": plot_fuel_time(out_dir / "study", out_dir / "fuel-time.png")}}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="runs/controllers")
    ap.add_argument("--states", type=int, default=None, help="drawn initial states (default: the study file's)")
    ap.add_argument("--workers", type=int, default=1)
    a = ap.parse_args()
    rep = run(a.out, a.states, a.workers)
    print_summary(rep)
    print(f"figure: {plot_fuel_time(a.out, Path(a.out) / 'fuel-time.png')}; report: {Path(a.out) / 'report.html'}")
