"""Camera characterisation for the CLI: the error sweep (paper Fig. 7), the camera's covariance model, snapshots.

`error_sweep` is pure (arrays in, arrays out); `camera_errors` and `snapshot`
write files (PNG, CSV, JSON) and are what `proxops camera-errors` and `proxops
snapshot` call. matplotlib is imported only inside `camera_errors`.

The sweep runs each pipeline (`camera-centroids`: the sub-pixel centroids, with the
size + offset estimate and `cv2.solvePnP` on the same detection; `camera-circles`:
the authors' enclosing-circle pipeline) with the profile's image formation off
(the renders as they are: one draw per pose) and on (`camera_optics`: noise,
blur, background; `draws` frames per pose, each with its own seeded generator).
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from proxops.truth.camera.covariance import file_json, fit_covariance
from proxops.truth.camera.detect import detect_markers, estimate_pnp
from proxops.truth.camera.sensor import CameraOptions, CameraSensor, plan_views
from proxops.truth.measurements import Dropout

DEFAULT_RANGES_M = tuple(np.round(np.geomspace(0.25, 14.0, 24), 3))
DEFAULT_LATERAL_DEG = (0.0, 10.0, 25.0)
DEFAULT_DRAWS = 3
PIPELINES = ("camera-centroids", "camera-circles")
"""The pipelines `camera_errors` compares, by sensor name."""


def error_sweep(sensor: CameraSensor, ranges_m, lateral_deg, draws: int = 1, seed: int = 0) -> dict[str, np.ndarray]:
    """Detect at every (range, lateral angle) pose `draws` times; the lateral offset is split equally between y and z.

    Each draw d of pose (j, i) forms its images with the generator of ``SeedSequence([seed, j, i, d])`` (only
    read where the sensor's image formation is on; without it every draw is the same render).

    Returns
    -------
    dict of arrays shaped (n_lateral, n_range, draws): ``r_true_m`` (.., 3) (the same for every draw),
    ``r_est_m`` (.., 3) the sensor's own estimate, ``r_pnp_m`` (.., 3) `cv2.solvePnP` on the same
    detection (NaN where the detection is not centroids), ``reason`` (int), plus ``ranges_m`` (n_range,)
    and ``lateral_deg`` (n_lateral,). Range is camera to marker plane.
    """
    if draws < 1:
        raise ValueError(f"draws must be at least 1, got {draws}")
    ranges = np.asarray(ranges_m, float)
    lat = np.asarray(lateral_deg, float)
    plane_x = sensor.model.central.center_m[0]
    off = ranges[None, :] * np.tan(np.radians(lat))[:, None] / np.sqrt(2.0)
    r_pose = np.stack([plane_x + np.broadcast_to(ranges, off.shape), off, -off], axis=-1)
    shape = (*off.shape, draws)
    r_true = np.broadcast_to(r_pose[:, :, None, :], (*shape, 3)).copy()
    r_est = np.full((*shape, 3), np.nan)
    r_pnp = np.full((*shape, 3), np.nan)
    reason = np.zeros(shape, np.int8)
    for j, i, d in np.ndindex(shape):
        rng = np.random.default_rng(np.random.SeedSequence([seed, j, i, d]))
        det = sensor.detect(r_pose[j, i], None, rng)
        reason[j, i, d] = det.reason
        if det.reason == Dropout.NONE:
            est = sensor.estimate(det)
            if np.isfinite(est).all():
                r_est[j, i, d] = est
            else:
                reason[j, i, d] = Dropout.WRONG_COUNT
            if type(det).__name__ == "Detection":  # centroids: the PnP variant on the same detection
                r_pnp[j, i, d] = estimate_pnp(det, sensor.model, sensor.k)
    return {"ranges_m": ranges, "lateral_deg": lat, "r_true_m": r_true, "r_est_m": r_est, "r_pnp_m": r_pnp,
            "reason": reason}


def rms_by_range(sw: dict, key: str = "r_est_m") -> np.ndarray:
    """(n_range, 3) RMS error per axis over every lateral angle and draw with a valid estimate (bias and spread
    together); NaN at ranges without one."""
    err = sw[key] - sw["r_true_m"]
    ok = np.isfinite(err).all(axis=-1)
    e2 = np.where(ok[..., None], err, 0.0) ** 2
    n = ok.sum(axis=(0, 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.sqrt(e2.sum(axis=(0, 2)) / np.where(n > 0, n, np.nan)[:, None])


def sweeps(profile, ranges_m=DEFAULT_RANGES_M, lateral_deg=DEFAULT_LATERAL_DEG, pipelines=PIPELINES,
           draws: int = DEFAULT_DRAWS, seed: int = 0, camera_target=None) -> dict[tuple[str, bool], dict]:
    """`error_sweep` of each pipeline (sensor name) of `profile` with its image formation off and on:
    {(pipeline, noise): sweep}."""
    out = {}
    for name in pipelines:
        for noise in (False, True):
            prof = profile.with_params({"camera_optics": noise})
            sensor = prof.sensor(name, camera_target)
            out[(name, noise)] = error_sweep(sensor, ranges_m, lateral_deg, draws if noise else 1, seed)
    return out


def camera_errors(
    out_dir: str | Path,
    ranges_m=DEFAULT_RANGES_M,
    lateral_deg=DEFAULT_LATERAL_DEG,
    profile=None,
    pipelines=PIPELINES,
    draws: int = DEFAULT_DRAWS,
    seed: int = 0,
    fit: str | Path | None = None,
    command: str = "proxops camera-errors",
    camera_target=None,
) -> dict[str, Path]:
    """Render the sweeps, write ``camera_errors.png`` (RMS estimate error against range per pipeline, image
    formation off and on: paper Fig. 7) and ``camera_errors.csv`` (every pose and draw); with `fit`, also the
    covariance models fitted to the noisy sweeps, one per estimator (size + offset and solvePnP on the centroids,
    the circle pipeline where it was swept; `proxops.truth.camera.covariance`), to that file. `profile`: a `Profile` (default: physical). Returns the written paths by name ("png", "csv"[, "fit"]).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from proxops import profiles

    prof = profiles.PHYSICAL if profile is None else profile
    out = Path(out_dir)
    sw = sweeps(prof, ranges_m, lateral_deg, pipelines, draws, seed, camera_target)
    if fit is not None:  # fitted before anything is written: a sweep too sparse to fit writes nothing
        key = ("camera-centroids", True)
        if key not in sw:
            raise ValueError("the covariance fit needs the camera-centroids pipeline in the sweep")
        s = sw[key]
        settings = {"profile": prof.name, "lateral_deg": [float(a) for a in lateral_deg], "draws": int(draws),
                    "seed": int(seed)}
        models = {est: fit_covariance(s["ranges_m"], rms_by_range(s, k), command=command, settings=settings)
                  for est, k in (("size+offset", "r_est_m"), ("pnp", "r_pnp_m"))}
        if ("camera-circles", True) in sw:  # the circle pipeline states its own (larger) error
            c = sw[("camera-circles", True)]
            models["circles"] = fit_covariance(c["ranges_m"], rms_by_range(c, "r_est_m"), command=command, settings=settings)
    panels = []
    for name in pipelines:
        panels.append((name, "r_est_m", name + (": size + offset" if name == "camera-centroids" else "")))
        if name == "camera-centroids":
            panels.append((name, "r_pnp_m", name + ": solvePnP"))
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 4.4), sharey=True, squeeze=False)
    for ax, (name, key, title) in zip(axes[0], panels):
        for noise, style in ((False, "--"), (True, "-")):
            s = sw[(name, noise)]
            rms = rms_by_range(s, key)
            lab = "noise on" if noise else "noise off"
            ax.plot(s["ranges_m"], np.maximum(100 * rms[:, 0], 1e-4), "o" + style, ms=3, color="C0",
                    label=f"range (x), {lab}")
            ax.plot(s["ranges_m"], np.maximum(100 * np.hypot(rms[:, 1], rms[:, 2]), 1e-4), "s" + style, ms=3,
                    color="C1", label=f"lateral (y, z), {lab}")
        if key == "r_est_m" and name == "camera-centroids":  # what the camera states (its covariance model)
            from proxops.truth.camera.covariance import packaged

            zz = np.geomspace(s["ranges_m"].min(), s["ranges_m"].max(), 60)
            sig = dict(prof.camera).get("sigma_scale", 1.0) * packaged().sigma(zz)  # as the profile's sensor states it
            ax.plot(zz, 100 * sig[:, 0], "-", lw=0.8, color="k", label="stated sigma, range (x)")
            ax.plot(zz, 100 * np.hypot(sig[:, 1], sig[:, 2]), ":", lw=1.0, color="k", label="stated sigma, lateral")
            ax.legend(fontsize=7)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("range, camera to marker plane (m)")
        ax.set_title(title, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].set_ylabel("RMS error over off-axis angles and draws (cm)")
    axes[0, -1].legend(fontsize=7)
    fig.suptitle(f"camera estimate error against range ({prof.name} profile; {draws} noisy frames per pose, "
                 f"off-axis {', '.join(f'{a:g}' for a in lateral_deg)} deg)", fontsize=10)
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    png = out / "camera_errors.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)
    csv = out / "camera_errors.csv"
    rows = ["pipeline,estimator,noise,draw,lateral_deg,range_m,reason,true_x_m,true_y_m,true_z_m,est_x_m,est_y_m,est_z_m"]
    for (name, noise), s in sw.items():
        keys = [("r_est_m", "size+offset" if name == "camera-centroids" else "circles")]
        if name == "camera-centroids":
            keys.append(("r_pnp_m", "pnp"))
        for key, est_name in keys:
            for j, i, d in np.ndindex(s["reason"].shape):
                vals = np.concatenate([s["r_true_m"][j, i, d], s[key][j, i, d]])
                rows.append(f"{name},{est_name},{int(noise)},{d},{s['lateral_deg'][j]:g},{s['ranges_m'][i]:g},"
                            f"{int(s['reason'][j, i, d])}," + ",".join(f"{v:.6g}" for v in vals))
    csv.write_text("\n".join(rows) + "\n")
    paths = {"png": png, "csv": csv}
    if fit is not None:
        fit = Path(fit)
        fit.write_text(json.dumps(file_json(models, command), indent=1) + "\n")
        paths["fit"] = fit
    return paths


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
