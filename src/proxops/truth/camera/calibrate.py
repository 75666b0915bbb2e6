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
