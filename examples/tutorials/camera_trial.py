"""Tutorial: the camera sensor, from one snapshot to a trial in the loop and the error sweep.

1. what the camera sees at one pose (`proxops snapshot`): lights on, off, their
   difference, the colour mask and the detected marker centroids;
2. one deliberative trial that navigates on the camera alone, recorded step by
   step, and its measurement error against range (the dropouts near the port);
3. the error sweep over range and off-axis angle (`proxops camera-errors`, paper Fig. 7).

    python examples/tutorials/camera_trial.py --out runs/camera

The renderer needs a headless EGL OpenGL context (Mesa's llvmpipe on a CPU).
"""

from __future__ import annotations

import argparse
import csv
from collections import Counter
from pathlib import Path

import numpy as np

from proxops.sim import OUTCOME_NAMES, RunConfig, simulate
from proxops.truth.camera.figures import DEFAULT_RANGES_M, camera_errors, snapshot

SNAPSHOT_M = (5.0, 0.2, -0.1)   # the inspector at (500, 20, -10) cm in LVLH, the port below it on R-bar
TRIAL_M = (2.54, 0.0, 0.0)      # the camera trial's start, m


def take_snapshot(out: Path) -> dict:
    """The five images of one pose; returns their paths and whether the markers were found."""
    paths = snapshot(np.array(SNAPSHOT_M), out)
    reason = paths.pop("reason")
    print(f"snapshot at {tuple(100 * x for x in SNAPSHOT_M)} cm: {', '.join(p.name for p in paths.values())}; "
          + ("markers detected" if reason == 0 else f"no measurement (reason {reason})"))
    return {"paths": paths, "reason": reason}


def crop_markers(difference_png: Path, images: dict[str, Path], out: Path, margin_px: int = 16, scale: int = 6) -> dict:
    """Crops of `images` around the markers (the lit pixels of the difference image), enlarged `scale` times.

    A full frame is 1600 x 900 px and the pattern a few dozen pixels across at 5 m: the crops show it.
    """
    import cv2

    lit = cv2.imread(str(difference_png), cv2.IMREAD_GRAYSCALE) > 0
    rows, cols = np.flatnonzero(lit.any(axis=1)), np.flatnonzero(lit.any(axis=0))
    top, bottom = max(rows[0] - margin_px, 0), rows[-1] + margin_px + 1
    left, right = max(cols[0] - margin_px, 0), cols[-1] + margin_px + 1
    crops = {}
    for name, path in images.items():
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)[top:bottom, left:right]
        crops[name] = out / f"{name}_crop.png"
        cv2.imwrite(str(crops[name]), cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST))
    return crops


def camera_trial(seed: int = 0) -> dict:
    """One deliberative trial on the camera (with the 6-state filter), every step recorded."""
    # --8<-- [start:trial]
    cfg = RunConfig(profile="physical", arch="deliberative", sensor="camera", filter="cw-kalman")
    res = simulate(cfg, np.array([TRIAL_M]), seed=seed, record=True)  # record: every step of the trial
    traj = res.trajectory
    truth = np.stack([traj["x_m"], traj["y_m"], traj["z_m"]], axis=1)
    meas = np.stack([traj["meas_x_m"], traj["meas_y_m"], traj["meas_z_m"]], axis=1)
    est = np.stack([traj["est_x_m"], traj["est_y_m"], traj["est_z_m"]], axis=1)
    # --8<-- [end:trial]
    outcome = OUTCOME_NAMES[int(res.outcome[0])]
    reasons = Counter(str(d) for d in traj["dropout"] if d)
    print(f"camera trial from {tuple(100 * x for x in TRIAL_M)} cm: {outcome} after {res.metrics['time_s'][0]:.1f} s, "
          f"fuel {100 * res.metrics['fuel_l1_mps'][0]:.2f} cm/s, {int(res.metrics['n_dropouts'][0])} dropouts "
          f"({', '.join(f'{k}: {v}' for k, v in reasons.items()) or 'none'})")
    return {"outcome": outcome, "t_s": np.asarray(traj["t_s"]), "truth_m": truth, "meas_m": meas, "est_m": est,
            "dropout": np.asarray(traj["dropout"]), "metrics": {k: v[0] for k, v in res.metrics.items()}}


def plot_trial(trial: dict, png: Path) -> Path:
    """Measurement and estimate error (cm) against the range to the marker plane, over the trial."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    port_x = 0.127
    rng = trial["truth_m"][:, 0] - port_x
    meas_err = 100 * np.linalg.norm(trial["meas_m"] - trial["truth_m"], axis=1)
    est_err = 100 * np.linalg.norm(trial["est_m"] - trial["truth_m"], axis=1)
    has = np.isfinite(meas_err)
    fig, ax = plt.subplots(figsize=(7, 4.2))
    ax.plot(rng[has], meas_err[has], ".", ms=2, label="camera measurement")
    ax.plot(rng, est_err, "-", lw=1, label="navigation estimate (cw-kalman)")
    drop = trial["dropout"] != ""
    if drop.any():
        ax.axvspan(max(rng[drop].min(), 1e-3), rng[drop].max(), color="0.85", label="camera dropouts")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.invert_xaxis()
    ax.set_xlabel("range to the marker plane (m), the trial runs left to right")
    ax.set_ylabel("position error (cm)")
    ax.set_title(f"one camera trial: {trial['outcome']}")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return png


def on_axis_range_errors(csv_path: Path) -> dict[str, dict[float, float]]:
    """From ``camera_errors.csv``: {estimator: {range_m: |range error| / range}} on the axis, image formation off."""
    out: dict[str, dict[float, float]] = {}
    with open(csv_path, newline="") as f:
        for row in csv.DictReader(f):
            if float(row["lateral_deg"]) != 0.0 or row["reason"] != "0" or row.get("noise", "0") != "0" or row.get("draw", "0") != "0":
                continue
            r = float(row["range_m"])
            if "estimator" in row:  # one row per pipeline and estimator
                ests = {f"{row['pipeline']} {row['estimator']}": float(row["est_x_m"])}
            else:
                ests = {"size+offset": float(row["size_x_m"]), "pnp": float(row["pnp_x_m"])}
            for name, x in ests.items():
                out.setdefault(name, {})[r] = abs(x - float(row["true_x_m"])) / r
    return out


def sweep(out: Path, ranges_m=DEFAULT_RANGES_M) -> dict:
    """The error sweep (`proxops camera-errors`); prints each estimator's range error on the axis."""
    paths = camera_errors(out, ranges_m=ranges_m)
    errors = on_axis_range_errors(paths["csv"])
    names = sorted(errors, key=lambda n: ("size+offset" not in n, n))  # the paper's estimate first
    w = max(len(n) for n in names) + 2
    print("camera-errors, on the axis, image formation off: range error, % of range")
    print(f"  {'range (m)':>9}" + "".join(f"{n:>{w}}" for n in names))
    for r in sorted({r for e in errors.values() for r in e}):
        print(f"  {r:9.2f}" + "".join(f"{100 * errors[n][r]:>{w}.3f}" if r in errors[n] else f"{'-':>{w}}" for n in names))
    return {**paths, "on_axis": errors}


def tutorial(out_dir: str | Path, sweep_ranges_m=DEFAULT_RANGES_M, seed: int = 0) -> dict:
    """Snapshot, one camera trial and the error sweep under `out_dir`; the figures by name."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    snap = take_snapshot(out_dir / "snapshot")
    trial = camera_trial(seed)
    errors = sweep(out_dir / "camera-errors", sweep_ranges_m)
    paths = snap["paths"]
    crops = crop_markers(paths["difference"], {k: paths[k] for k in ("lights_on", "difference", "detection")},
                         out_dir / "snapshot")
    figures = {"lights-on": crops["lights_on"], "detection": crops["detection"], "difference": crops["difference"],
               "trial": plot_trial(trial, out_dir / "trial.png"), "errors": errors["png"]}
    return {"snapshot": snap, "trial": trial, "errors": errors, "figures": figures}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="runs/camera")
    a = ap.parse_args()
    res = tutorial(a.out)
    print("figures: " + ", ".join(str(p) for p in res["figures"].values()))
