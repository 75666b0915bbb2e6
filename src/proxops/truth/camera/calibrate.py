"""Fit the circle pipeline's range curve on this renderer, as the authors fitted theirs on EDGE.

`calibrate` renders the target from known ranges straight down the docking axis,
runs the circle detection (`proxops.truth.camera.circles.detect_circles`) and fits
``range_in = p0 exp(p1 r) + p2 r^2 + p3 r + p4`` to the outer group's mean radius
``r`` (px) with `scipy.optimize.curve_fit`, starting from the authors' EDGE
coefficients. `proxops camera-calibrate` writes the result; the package ships one
(`proxops/data/camera_circles_calibration.json`) that a test regenerates.
"""

from __future__ import annotations

import numpy as np

from proxops.truth.camera.circles import CALIBRATION_FORMAT, EDGE_CALIBRATION, CircleCalibration, CirclesOptions
from proxops.units import IN_M

CALIBRATION_RANGES_M = tuple(float(v) for v in np.round(np.geomspace(0.25, 14.0, 48), 4))
"""Ranges (camera to marker plane, m) of the calibration images: the camera's working range, denser near."""


def _curve(r, p0, p1, p2, p3, p4):
    return p0 * np.exp(p1 * r) + p2 * r**2 + p3 * r + p4


def measure_radii(sensor, ranges_m=CALIBRATION_RANGES_M) -> tuple[np.ndarray, np.ndarray]:
    """Mean outer radius (px) seen from each range on the docking axis by `sensor` (a `CameraCirclesSensor`).

    Returns ``(ranges_m, radius_px)`` of the ranges where the detection succeeded, (k,) each.
    """
    from proxops.truth.camera.circles import CircleDetection

    x0 = float(sensor.model.central.center_m[0])
    ok_r, radius = [], []
    for rng in ranges_m:
        det = sensor.detect(np.array([x0 + rng, 0.0, 0.0]))
        if isinstance(det, CircleDetection) and det.reason == 0:
            ok_r.append(rng)
            radius.append(det.mean_radius_px)
    return np.array(ok_r), np.array(radius)


def fit_curve(radius_px, range_m) -> CircleCalibration:
    """Least-squares fit of the authors' curve form (inches from px) to (k,) samples, in relative error; k >= 5."""
    from scipy.optimize import curve_fit

    r = np.asarray(radius_px, float)
    y = np.asarray(range_m, float) / IN_M
    if r.shape != y.shape or r.ndim != 1 or r.size < 5:
        raise ValueError(f"need two (k,) arrays with k >= 5, got {r.shape} and {y.shape}")
    # relative errors weighed alike (sigma proportional to the range): an absolute fit gives up
    # decimetres near the port to shave the far samples
    p, _ = curve_fit(_curve, r, y, p0=EDGE_CALIBRATION.p, sigma=y, maxfev=20000)
    return CircleCalibration(tuple(float(v) for v in p), "fitted")


def calibrate(options=None, ranges_m=CALIBRATION_RANGES_M) -> dict:
    """Render, detect and fit; returns the calibration document (JSON-ready).

    Parameters
    ----------
    options : `CameraOptions` of the camera to calibrate (None = defaults: the shipped target and lens).
    ranges_m : ranges of the calibration images, m.
    """
    from proxops.truth.camera.circles import CameraCirclesSensor

    sensor = CameraCirclesSensor(options, CirclesOptions(calibration="edge"))
    ok_r, radius = measure_radii(sensor, ranges_m)
    cal = fit_curve(radius, ok_r)
    fitted_m = cal.range_m(radius)
    return {
        "format": CALIBRATION_FORMAT,
        "form": "range_in = p0*exp(p1*r) + p2*r^2 + p3*r + p4, r = mean minEnclosingCircle radius of the outer markers, px",
        "p": list(cal.p),
        "target": sensor.model.name,
        "image_px": [sensor.k.width_px, sensor.k.height_px],
        "samples": {"range_m": ok_r.tolist(), "radius_px": radius.tolist()},
        "rms_error_m": float(np.sqrt(np.mean((fitted_m - ok_r) ** 2))),
        "max_error_m": float(np.max(np.abs(fitted_m - ok_r))),
    }


# ---- the image noise, fitted to a logged trial
LOG_BANDS_IN = ((0.0, 50.0), (50.0, 100.0), (100.0, 200.0), (200.0, 300.0), (300.0, 400.0))
"""Bands of true range (in, the authors' units) where the error statistics are compared; beyond 400 in
the authors' estimate is mostly their fallback's true state, which says nothing about the images."""

JUMP_IN = 2.0
"""A step-to-step change of the filtered range estimate larger than this (in) counts as a jump."""


def read_log(path) -> dict[str, np.ndarray]:
    """A per-step trial log in the authors' format (CSV: ``step_index``, true ``x_in .. vz_in_s``, estimated
    ``est_x_in .. est_vz_in_s``, inches) as SI arrays: ``step`` (k,), ``r_m``, ``v_mps``, ``est_r_m`` (k, 3).
    Raises ValueError naming the file and the missing column."""
    import csv

    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"cannot read the trial log {path}: {e}") from None
    cols = ("step_index", "x_in", "y_in", "z_in", "vx_in_s", "vy_in_s", "vz_in_s", "est_x_in", "est_y_in", "est_z_in")
    if not rows or any(c not in rows[0] for c in cols):
        raise ValueError(f"{path}: a trial log needs the columns {', '.join(cols)}")
    try:
        a = {c: np.array([float(row[c]) for row in rows]) for c in cols}
    except (TypeError, ValueError):
        raise ValueError(f"{path}: every entry of the columns {', '.join(cols)} must be a number") from None
    return {
        "step": a["step_index"].astype(np.int64),
        "r_m": np.stack([a["x_in"], a["y_in"], a["z_in"]], axis=1) * IN_M,
        "v_mps": np.stack([a["vx_in_s"], a["vy_in_s"], a["vz_in_s"]], axis=1) * IN_M,
        "est_r_m": np.stack([a["est_x_in"], a["est_y_in"], a["est_z_in"]], axis=1) * IN_M,
    }


def filtered_estimates(sensor, estimator, r_m, v_mps, step, key: int = 7) -> np.ndarray:
    """The position estimates (k, 3) m that `estimator` makes of `sensor`'s measurements along a given true
    trajectory (k steps, one trial: each frame's noise seeded by the trial `key` and its step, as in a
    simulated trial), one filter call per step."""
    from proxops.rng import Stream
    from proxops.truth.measurements import MeasurementBatch

    step = np.asarray(step, np.int64)
    m = sensor.measure(np.asarray(r_m, float), np.asarray(v_mps, float),
                       Stream(np.full(step.size, key, dtype=np.uint64)), step)
    mem = estimator.init_memory(1)
    out = np.empty((step.size, 3))
    for i in range(step.size):
        mem = estimator.update(mem, MeasurementBatch(m.r_lvlh_m[i:i + 1], m.valid[i:i + 1], m.sigma_m[i:i + 1],
                                                     m.reason[i:i + 1]))
        out[i] = mem["x_m"][0]
    return out


def range_error_stats(true_x_m, est_x_m, bands_in=LOG_BANDS_IN) -> np.ndarray:
    """(n_bands, 3): per band of true range, the filtered range error's mean (bias) and standard deviation (in)
    and the fraction of steps whose estimate moved by more than `JUMP_IN` from the step before."""
    x = np.asarray(true_x_m, float) / IN_M
    e = np.asarray(est_x_m, float) / IN_M
    jump = np.concatenate([[False], np.abs(np.diff(e)) > JUMP_IN])
    out = np.full((len(bands_in), 3), np.nan)
    for b, (lo, hi) in enumerate(bands_in):
        k = (x >= lo) & (x < hi) & np.isfinite(e)
        if k.any():
            out[b] = (np.mean(e[k] - x[k]), np.std(e[k] - x[k]), np.mean(jump[k]))
    return out


def stats_misfit(sim: np.ndarray, log: np.ndarray) -> float:
    """How far simulated error statistics are from the logged ones: the mean over bands of the squared
    bias and spread differences in units of the log's spread (at least 5 in), plus the squared jump-rate
    difference in units of the log's rate (at least 0.05). Bands the log does not reach are left out; a band
    the log reaches and the simulation does not counts 1e6."""
    seen = np.isfinite(log).all(axis=1)
    if not seen.any():
        raise ValueError("the log has no step in any band of range")
    sim, log = sim[seen], log[seen]
    s = np.maximum(log[:, 1], 5.0)
    j = np.maximum(log[:, 2], 0.05)
    terms = ((sim[:, 0] - log[:, 0]) / s) ** 2 + ((sim[:, 1] - log[:, 1]) / s) ** 2 + ((sim[:, 2] - log[:, 2]) / j) ** 2
    return float(np.mean(np.where(np.isfinite(terms), terms, 1e6)))


def fit_exposure(profile, log: dict, exposures_s, key: int = 7) -> dict:
    """The camera exposure whose image noise makes `profile`'s camera + Kalman filter err along the logged
    true trajectory most like the logged estimates (`range_error_stats`, `stats_misfit`).

    Each candidate exposure t keeps the image's brightness (the gain is the reference exposure over t), so
    a shorter exposure means fewer electrons per pixel and relatively more shot and read noise, as in a
    camera that raises its gain in dim light. Returns ``{"exposure_s", "gain", "misfit", "table"}``, the
    table holding every candidate's statistics and misfit, and the log's own statistics.
    """
    from proxops import params
    from proxops.truth.camera.optics import REFERENCE_EXPOSURE_S

    log_stats = range_error_stats(log["r_m"][:, 0], log["est_r_m"][:, 0])
    candidates = []  # every candidate checked before any is flown (ValueError / ParamError name the bad one)
    for t in exposures_s:
        if not float(t) > 0.0:
            raise ValueError(f"exposure {t!r} s: an exposure must be positive")
        gain = REFERENCE_EXPOSURE_S / float(t)
        candidates.append((float(t), gain, params.apply(profile, {"camera_optics": True, "camera_exposure_s": float(t),
                                                                  "camera_gain": gain})))
    table = []
    for t, gain, p in candidates:
        est = filtered_estimates(p.sensor("camera"), p.estimator("kalman"), log["r_m"], log["v_mps"], log["step"], key)
        st = range_error_stats(log["r_m"][:, 0], est[:, 0])
        table.append({"exposure_s": float(t), "gain": gain, "stats": st.tolist(), "misfit": stats_misfit(st, log_stats)})
    best = min(table, key=lambda row: row["misfit"])
    return {"exposure_s": best["exposure_s"], "gain": best["gain"], "misfit": best["misfit"],
            "log_stats": log_stats.tolist(), "bands_in": [list(b) for b in LOG_BANDS_IN], "table": table}


if __name__ == "__main__":  # python -m proxops.truth.camera.calibrate LOG.csv [EXPOSURE_S ...]
    import json
    import sys

    from proxops import profiles

    if len(sys.argv) < 2:
        sys.exit("usage: python -m proxops.truth.camera.calibrate LOG.csv [EXPOSURE_S ...]")
    try:
        trial_log = read_log(sys.argv[1])
        candidates = [float(v) for v in sys.argv[2:]] or [5e-3, 1e-3, 5e-4, 3e-4, 2e-4, 1e-4, 5e-5]
    except ValueError as exc:
        print(exc, file=sys.stderr)
        sys.exit(2)
    from proxops.params import ParamError

    try:
        fitted = fit_exposure(profiles.get("paper"), trial_log, candidates)
    except (ValueError, ParamError) as exc:
        print(f"exposure: {exc}", file=sys.stderr)
        sys.exit(2)
    print(json.dumps(fitted, indent=1))
