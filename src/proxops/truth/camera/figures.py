"""Camera characterisation for the CLI: the error sweep (paper Fig. 7) and one-pose snapshots.

`error_sweep` is pure (arrays in, arrays out); `camera_errors` and `snapshot`
write files (PNG, CSV) and are what `proxops camera-errors` and `proxops
snapshot` call. matplotlib is imported only inside `camera_errors`.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from proxops.truth.camera.detect import detect_markers, estimate_pnp, estimate_position
from proxops.truth.camera.sensor import CameraOptions, CameraSensor, plan_views
from proxops.truth.sensors import Dropout

DEFAULT_RANGES_M = tuple(np.round(np.geomspace(0.25, 14.0, 24), 3))
DEFAULT_LATERAL_DEG = (0.0, 10.0, 25.0)


def error_sweep(sensor: CameraSensor, ranges_m, lateral_deg) -> dict[str, np.ndarray]:
    """Detect at every (range, lateral angle) pose; the lateral offset is split equally between y and z.

    Returns
    -------
    dict of arrays shaped (n_lateral, n_range): ``r_true_m`` (.., 3), ``r_size_m``
    (.., 3) size + offset estimate, ``r_pnp_m`` (.., 3), ``reason`` (int), plus
    ``ranges_m`` (n_range,) and ``lateral_deg`` (n_lateral,). Range is camera to marker plane.
    """
    ranges = np.asarray(ranges_m, float)
    lat = np.asarray(lateral_deg, float)
    plane_x = sensor.model.central.center_m[0]
    off = ranges[None, :] * np.tan(np.radians(lat))[:, None] / np.sqrt(2.0)
    r_true = np.stack([plane_x + np.broadcast_to(ranges, off.shape), off, -off], axis=-1)
    r_size = np.full(r_true.shape, np.nan)
    r_pnp = np.full(r_true.shape, np.nan)
    reason = np.zeros(off.shape, np.int8)
    for idx in np.ndindex(off.shape):
        det = sensor.detect(r_true[idx])
        reason[idx] = det.reason
        if det.reason == Dropout.NONE:
            r_size[idx] = estimate_position(det, sensor.model, sensor.k, sensor.options.calibration)
            r_pnp[idx] = estimate_pnp(det, sensor.model, sensor.k)
    return {"ranges_m": ranges, "lateral_deg": lat, "r_true_m": r_true, "r_size_m": r_size, "r_pnp_m": r_pnp, "reason": reason}


def camera_errors(
    out_dir: str | Path,
    ranges_m=DEFAULT_RANGES_M,
    lateral_deg=DEFAULT_LATERAL_DEG,
    options: CameraOptions | None = None,
) -> dict[str, Path]:
    """Render the sweep, write ``camera_errors.png`` (estimate error vs distance, paper Fig. 7) and ``camera_errors.csv``.

    Returns the written paths by name ("png", "csv").
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sensor = CameraSensor(options)
    sw = error_sweep(sensor, ranges_m, lateral_deg)
    rng = sw["ranges_m"]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for ax, key, title in ((axes[0], "r_size_m", "size + offset (paper)"), (axes[1], "r_pnp_m", "solvePnP")):
        err = sw[key] - sw["r_true_m"]
        for j, deg in enumerate(sw["lateral_deg"]):
            ax.plot(rng, np.maximum(100 * np.abs(err[j, :, 0]), 1e-4), "o-", ms=3, label=f"range error, {deg:g} deg off axis")
            ax.plot(rng, np.maximum(100 * np.linalg.norm(err[j, :, 1:], axis=1), 1e-4), "s--", ms=3, label=f"lateral error, {deg:g} deg off axis")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("range, camera to marker plane (m)")
        ax.set_title(f"camera estimate error: {title}")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("absolute error (cm; exact zeros drawn at 1e-4)")
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    png = out / "camera_errors.png"
    fig.savefig(png, dpi=120)
    plt.close(fig)
    csv = out / "camera_errors.csv"
    rows = ["lateral_deg,range_m,reason,true_x_m,true_y_m,true_z_m,size_x_m,size_y_m,size_z_m,pnp_x_m,pnp_y_m,pnp_z_m"]
    for j, deg in enumerate(sw["lateral_deg"]):
        for i, r in enumerate(rng):
            vals = np.concatenate([sw["r_true_m"][j, i], sw["r_size_m"][j, i], sw["r_pnp_m"][j, i]])
            rows.append(f"{deg:g},{r:g},{int(sw['reason'][j, i])}," + ",".join(f"{v:.6g}" for v in vals))
    csv.write_text("\n".join(rows) + "\n")
    return {"png": png, "csv": csv}


def snapshot(r_lvlh_m, out_dir: str | Path, options: CameraOptions | None = None) -> dict[str, Path]:
    """Write the full-frame lights-on, lights-off, difference and mask images of one inspector position (3,) m.

    Also writes ``detection.png`` (the difference with the detected centroids
    circled). Returns the paths by name; the detection's reason is in the
    returned dict under "reason" as an int.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sensor = CameraSensor(options)
    r = np.asarray(r_lvlh_m, float)
    if r.shape != (3,):
        raise ValueError(f"r_lvlh_m must have shape (3,), got {r.shape}")
    on, off = (a.copy() for a in sensor.render_pair(r))
    diff = cv2.subtract(on, off)
    hsv = cv2.cvtColor(diff, cv2.COLOR_RGB2HSV)
    mask = np.zeros(diff.shape[:2], np.uint8)
    for cc in sensor.classes:
        for lo, hi in cc.hsv_ranges:
            mask |= cv2.inRange(hsv, lo, hi)
    reason, _ = plan_views(r[None], sensor.model, sensor.k, sensor.min_range_m, sensor.options.max_range_m, sensor.options.margin_px)
    det = detect_markers(on, off, sensor.classes, sensor.k) if reason[0] == Dropout.NONE else None
    annotated = diff[..., ::-1].copy()
    if det is not None and det.reason == Dropout.NONE:
        for (u, v) in det.centroids_px:
            cv2.circle(annotated, (int(round(u)), int(round(v))), 12, (255, 255, 0), 1)
    paths = {}
    for name, img in (("lights_on", on[..., ::-1]), ("lights_off", off[..., ::-1]), ("difference", diff[..., ::-1]),
                      ("mask", mask), ("detection", annotated)):
        paths[name] = out / f"{name}.png"
        cv2.imwrite(str(paths[name]), img)
    paths["reason"] = int(reason[0] if det is None else det.reason)
    return paths
