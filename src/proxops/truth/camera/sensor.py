"""The camera sensors in the loop: `CameraSensor` (paper's size + offset method) and `CameraPnPSensor`.

Each sense renders the target twice from the true inspector position (LED on,
LED off), runs the detection pipeline and returns a `MeasurementBatch`. The
measurement error comes only from the images (no added noise, as in the paper).

Before rendering, `plan_views` decides from the true geometry (a truth model
may look at the truth) whether the camera can see all five markers; if not the
measurement is a dropout with the reason (TOO_CLOSE, TOO_FAR, OUT_OF_VIEW) and
nothing is rendered. Otherwise only the pixel window holding the markers (plus
a margin) is rendered: the markers' pixels are exactly those of a full frame,
so the detection is unchanged (tests check it) while a sense step costs a
fraction of a full-frame render.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from proxops.scene.target import TargetModel, load_target
from proxops.truth.camera import covariance
from proxops.truth.camera.detect import (
    Detection,
    RangeCalibration,
    colour_classes,
    detect_markers,
    estimate_pnp,
    estimate_position,
)
from proxops.truth.camera.geometry import Intrinsics, project
from proxops.truth.camera.optics import Optics, form_pair, glare_saturated, image_motion_px, undistort_points
from proxops.truth.sensors import Dropout, MeasurementBatch


def min_visible_range_m(model: TargetModel, k: Intrinsics, margin_px: float) -> float:
    """The closest range (camera to marker plane, m) at which the centred marker pattern still fits the image."""
    extent = model.marker_extent_m
    return extent * max(k.fx_px / (k.cx_px - margin_px), k.fy_px / (k.cy_px - margin_px))


def plan_views(
    r_lvlh_m: np.ndarray, model: TargetModel, k: Intrinsics, min_range_m: float, max_range_m: float, margin_px: int
) -> tuple[np.ndarray, np.ndarray]:
    """Visibility and render window per trial (pure, batched).

    Parameters
    ----------
    r_lvlh_m : (n, 3) camera (inspector) positions, m.

    Returns
    -------
    reason : (n,) int8 `Dropout` code (NONE where all five markers are in view).
    roi : (n, 4) int64 pixel window (col0, row0, width, height) holding every marker plus `margin_px`.
    """
    centers = model.marker_centers_m
    radii = 0.5 * np.array([model.central.diameter_m] + [m.diameter_m for m in model.outer])
    range_m = r_lvlh_m[:, 0] - centers[0, 0]  # camera to marker plane, along the optical axis
    reason = np.zeros(r_lvlh_m.shape[0], np.int8)
    reason[range_m > max_range_m] = Dropout.TOO_FAR
    reason[range_m < min_range_m] = Dropout.TOO_CLOSE
    safe = np.where(range_m > 0, range_m, np.inf)  # behind the plane: already TOO_CLOSE, keep the numbers finite
    uv = np.nan_to_num(project(centers, r_lvlh_m, k))  # (n, 5, 2)
    rx = k.fx_px * radii[None, :] / safe[:, None]
    ry = k.fy_px * radii[None, :] / safe[:, None]
    lo_c, hi_c = np.min(uv[..., 0] - rx, axis=1), np.max(uv[..., 0] + rx, axis=1)
    lo_r, hi_r = np.min(uv[..., 1] - ry, axis=1), np.max(uv[..., 1] + ry, axis=1)
    # every marker must lie wholly inside the frame (its edge at least one pixel in)
    inside = (lo_c >= 1) & (hi_c <= k.width_px - 2) & (lo_r >= 1) & (hi_r <= k.height_px - 2)
    lo_c, hi_c, lo_r, hi_r = lo_c - margin_px, hi_c + margin_px, lo_r - margin_px, hi_r + margin_px
    reason[(reason == 0) & ~inside] = Dropout.OUT_OF_VIEW
    ok = reason == 0
    c0 = np.clip(np.floor(np.where(ok, lo_c, 0)), 0, k.width_px - 1).astype(np.int64)
    r0 = np.clip(np.floor(np.where(ok, lo_r, 0)), 0, k.height_px - 1).astype(np.int64)
    c1 = np.clip(np.ceil(np.where(ok, hi_c, k.width_px - 1)), 0, k.width_px - 1).astype(np.int64)
    r1 = np.clip(np.ceil(np.where(ok, hi_r, k.height_px - 1)), 0, k.height_px - 1).astype(np.int64)
    return reason, np.stack([c0, r0, c1 - c0 + 1, r1 - r0 + 1], axis=1)


@dataclass(frozen=True)
class CameraOptions:
    """Camera sensor settings (SI; pixels where named). Defaults are the paper's camera (docs/camera.md)."""

    intrinsics: Intrinsics = field(default_factory=Intrinsics)
    model_path: str | None = None
    """Target description file; None = the shipped default (`proxops/data/target_default.json`)."""
    max_range_m: float = 15.0
    """Past this range (camera to marker plane) the outer markers are under ~2 px: TOO_FAR."""
    min_range_m: float | None = None
    """Closer than this: TOO_CLOSE. None = where the centred pattern stops fitting the image."""
    margin_px: int = 6
    samples: int = 4
    sun_dir_lvlh: tuple[float, float, float] = (0.3, 0.6, 0.75)
    sun_intensity: float = 0.25
    led_intensity: float = 0.9
    size_ratio_max: float = 3.0
    calibration: RangeCalibration = field(default_factory=RangeCalibration)
    sigma_scale: float = 1.0
    """Factor on the stated sigma (`sigma_m`, what the estimator weighs the measurement by) of the
    calibrated covariance model (`proxops.truth.camera.covariance`); 1 = the fitted model."""
    region_only: bool = True
    """Render only the window around the markers (same result, faster); False renders full frames."""
    frame_rate_hz: float = 0.0
    """Frames per second the camera takes, at t = 0, 1/rate, 2/rate, ...; a measurement reports the latest frame,
    so it is up to one frame period old. 0: a frame exactly when measured (no latency)."""
    dt_s: float = 0.1
    """The simulation time step (the profile's): a measurement at step k is taken at t = k dt."""
    optics: Optics = field(default_factory=Optics)
    """Image formation on the rendered frames (exposure, noise, blur, background, sun glare, lens distortion;
    `proxops.truth.camera.optics`); off by default; on in both profiles (the paper profile at its fitted exposure)."""

    def __post_init__(self):
        if self.optics.distorted and self.region_only:
            # the lens moves the markers off their pinhole window: distort whole frames
            object.__setattr__(self, "region_only", False)


class CameraSensor:
    """The paper's camera sensor: range from the outer markers' apparent size, offsets from the central marker.

    Implements the `Sensor` protocol. The GL context is made on first use (so a
    profile can build the sensor cheaply) and is not pickled (a Dask worker
    makes its own).
    """

    name = "camera-centroids"
    covariance_estimator = "size+offset"
    """Which calibrated covariance model (`proxops.truth.camera.covariance`) states this sensor's sigma."""
    velocity_check = True
    """Blind near the port (TOO_CLOSE), and its fixes agree from frame to frame well enough to show how far
    navigation's dead-reckoned velocity is off: navigation checks it (`Navigator.for_sensor`)."""

    def __init__(self, options: CameraOptions | None = None, **kwargs):
        if options is not None and kwargs:
            raise TypeError("pass either options or keyword settings, not both")
        self.options = CameraOptions(**kwargs) if options is None else options
        o = self.options
        self.model = load_target(o.model_path)
        self.k = o.intrinsics
        self.min_range_m = min_visible_range_m(self.model, self.k, o.margin_px) if o.min_range_m is None else o.min_range_m
        self.classes = colour_classes(self.model)
        self._renderer = None
        self.window_origin_px = (0, 0)
        """Full-frame (col, row) of the top-left pixel of the images `form_images` is given."""

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state

    @property
    def renderer(self):
        if self._renderer is None:
            from proxops.truth.camera.render import Renderer

            o = self.options
            self._renderer = Renderer(
                self.model, self.k, o.sun_dir_lvlh, o.sun_intensity, o.led_intensity, samples=o.samples
            )
        return self._renderer

    # ---- the overridable stages: form the images, detect, estimate
    def form_images(self, on, off, coverage, r_lvlh_m, v_lvlh_mps, stream_or_rng, index):
        """Image formation between the renderer and the detector; this class returns the images unchanged.

        Parameters
        ----------
        on, off : (h, w, 3) uint8 lights-on and lights-off renders of the trial's pixel window (the
            window's top-left full-frame pixel is `self.window_origin_px`).
        coverage : (h, w) float32 target coverage of each pixel (1 target, 0 clear background,
            fractional at multisampled edges), the same for both renders.
        r_lvlh_m : (3,) camera position the frame shows, m; v_lvlh_mps : (3,) its velocity, m/s, or None.
        stream_or_rng : a `numpy.random.Generator` for this trial and frame (seeded from the trial's
            stream key and the frame number, so the same frame gets the same draws whatever the batch),
            or None when the caller gave no stream.
        index : the trial's row in the measured batch.

        Returns ``(on, off)`` of the same shape and dtype: unchanged unless `CameraOptions.optics` is
        enabled, then the frames the camera would deliver (`proxops.truth.camera.optics.form_pair`).
        """
        o = self.options.optics
        if not o.enabled:
            return on, off
        motion = (0.0, 0.0) if v_lvlh_mps is None else image_motion_px(
            r_lvlh_m, v_lvlh_mps, self.model.central.center_m, self.k, o.exposure_s)
        return form_pair(on, off, coverage, o, self.k, self.window_origin_px, self.options.sun_dir_lvlh,
                         self.options.sun_intensity, motion_px=motion, rng=stream_or_rng)

    def detect_images(self, on, off, origin) -> Detection:
        """One image pair -> `Detection`; `origin` = (col, row) of the images' top-left pixel in the full frame."""
        o = self.options.optics
        if o.enabled and glare_saturated(off):
            return Detection(int(Dropout.SUN_GLARE), np.full((5, 2), np.nan), np.full(5, np.nan), 0)
        det = detect_markers(on, off, self.classes, self.k, origin, self.options.size_ratio_max)
        if o.distorted and det.reason == Dropout.NONE:  # the centroids back onto the pinhole image
            det = replace(det, centroids_px=undistort_points(det.centroids_px, self.k, o.distortion))
        return det

    def estimate(self, det: Detection) -> np.ndarray:
        """Camera position (3,) LVLH m from a detection (NaN where it cannot)."""
        return estimate_position(det, self.model, self.k, self.options.calibration)

    # ---- one view
    def render_pair(self, r_lvlh_m: np.ndarray, roi=None, with_coverage: bool = False):
        """Lights-on and lights-off images of camera position (3,) (fresh arrays, one draw); with
        `with_coverage` also the target coverage (see `form_images`): ``(on, off, coverage)``."""
        window = (0, 0, self.k.width_px, self.k.height_px) if roi is None else tuple(int(v) for v in roi)
        _, on, off, coverage = next(self.renderer.render_batch(np.asarray(r_lvlh_m, float)[None], np.array([window])))
        return (on, off, coverage) if with_coverage else (on, off)

    def detect(self, r_lvlh_m: np.ndarray, v_lvlh_mps=None, rng=None) -> Detection:
        """Plan, render, form the images and detect for one camera position (3,); failures are a
        `Detection` with a reason. `v_lvlh_mps` and `rng` go to `form_images` (index 0)."""
        r = np.asarray(r_lvlh_m, float).reshape(1, 3)
        o = self.options
        reason, roi = plan_views(r, self.model, self.k, self.min_range_m, o.max_range_m, o.margin_px)
        if reason[0] != Dropout.NONE:
            return Detection(int(reason[0]), np.full((5, 2), np.nan), np.full(5, np.nan), 0)
        v = None if v_lvlh_mps is None else np.asarray(v_lvlh_mps, float).reshape(1, 3)
        ((_, det),) = self._detect_views(r, v, roi, np.array([0]), lambda i: rng)
        return det

    def _detect_views(self, r_lvlh_m, v_lvlh_mps, roi, due, rng_of):
        """Render the views `due` (rows of r_lvlh_m / roi) in one batch, form the images and detect.

        Yields ``(i, Detection)`` per due row, in the renderer's order. Each view is rendered,
        formed and detected exactly as it would be alone (the batch shares only the GL state).
        """
        o = self.options
        full = np.array([0, 0, self.k.width_px, self.k.height_px])
        windows = roi[due] if o.region_only else np.broadcast_to(full, (due.size, 4))
        for j, on, off, coverage in self.renderer.render_batch(r_lvlh_m[due], windows):
            i = int(due[j])
            origin = (int(windows[j, 0]), int(windows[j, 1]))
            self.window_origin_px = origin
            v = None if v_lvlh_mps is None else v_lvlh_mps[i]
            on, off = self.form_images(on, off, coverage, r_lvlh_m[i], v, rng_of(i), i)
            yield i, self.detect_images(on, off, origin)

    def frame_rng(self, stream, step, index: int):
        """The `form_images` generator of trial `index` at `step`: seeded from the trial's stream key and
        the number of the frame shown (`step` without a frame rate); None without a stream."""
        if stream is None:
            return None
        s = int(np.broadcast_to(np.asarray(step, np.int64), stream.keys.shape)[index])
        o = self.options
        if o.frame_rate_hz > 0.0:
            s = int(np.floor(s * o.dt_s * o.frame_rate_hz + 1e-9))
        return np.random.default_rng(np.random.SeedSequence([int(stream.keys[index]), s, 0xCA3E4A]))

    # ---- the Sensor protocol
    def measure(self, r_lvlh_m, v_lvlh_mps, stream, step) -> MeasurementBatch:
        """Measure each trial's inspector position.

        Parameters
        ----------
        r_lvlh_m : (n_trials, 3) true inspector positions, m.
        v_lvlh_mps, step : with a frame rate, the latest frame shows the inspector where it was one frame age
            ago, ``r - v * age`` (straight-line motion over less than a frame period).
        stream : seeds the per-trial generator `form_images` gets (`frame_rng`); the plain camera draws nothing.

        Returns
        -------
        MeasurementBatch with positions (n_trials, 3) m (NaN at dropouts), the
        validity mask, `Dropout` reasons and the stated sigma (n_trials, 3) m.
        """
        r_lvlh_m = np.asarray(r_lvlh_m, float)
        if r_lvlh_m.ndim != 2 or r_lvlh_m.shape[1] != 3:
            raise ValueError(f"r_lvlh_m must have shape (n_trials, 3), got {r_lvlh_m.shape}")
        n = r_lvlh_m.shape[0]
        o = self.options
        v = None if v_lvlh_mps is None else np.asarray(v_lvlh_mps, float)
        if o.frame_rate_hz > 0.0:
            r_lvlh_m = r_lvlh_m - v * self.frame_age_s(step)[:, None]
        reason, roi = plan_views(r_lvlh_m, self.model, self.k, self.min_range_m, o.max_range_m, o.margin_px)
        r_meas = np.full((n, 3), np.nan)
        due = np.flatnonzero(reason == Dropout.NONE)
        for i, det in self._detect_views(r_lvlh_m, v, roi, due, lambda i: self.frame_rng(stream, step, i)):
            if det.reason != Dropout.NONE:
                reason[i] = det.reason
                continue
            est = self.estimate(det)
            if not np.isfinite(est).all():
                reason[i] = Dropout.WRONG_COUNT
            elif est[0] - self.model.central.center_m[0] > o.max_range_m:
                reason[i] = Dropout.TOO_FAR
            else:
                r_meas[i] = est
        valid = reason == Dropout.NONE
        return MeasurementBatch(r_meas, valid, self._sigma(r_meas), reason.astype(np.int8))

    def frame_age_s(self, step) -> np.ndarray:
        """Age of the latest frame at each trial's step, s (0 without a frame rate)."""
        o = self.options
        t = np.asarray(step, np.float64) * o.dt_s
        if not o.frame_rate_hz > 0.0:
            return np.zeros_like(t)
        period = 1.0 / o.frame_rate_hz
        return t - np.floor(t / period + 1e-9) * period  # a frame due at t itself counts as taken

    def _sigma(self, r_lvlh_m: np.ndarray) -> np.ndarray:
        """Stated 1-sigma (n, 3) m at the measured positions (NaN at dropouts): the calibrated per-axis
        model of the camera's RMS error against the measured range (`proxops.truth.camera.covariance`,
        fitted to the physical profile's rendered sweep), times `CameraOptions.sigma_scale`."""
        z = np.clip(r_lvlh_m[:, 0] - self.model.central.center_m[0], self.min_range_m, self.options.max_range_m)
        return self.options.sigma_scale * covariance.packaged(self.covariance_estimator).sigma(z)


class CameraPnPSensor(CameraSensor):
    """The variant: full relative pose from `cv2.solvePnP` on the five marker centres; reports the position."""

    name = "camera-pnp"
    velocity_check = False
    """Its pose error drifts with range by millimetres a frame: that would read as a velocity error."""
    covariance_estimator = "pnp"

    def estimate(self, det: Detection) -> np.ndarray:
        return estimate_pnp(det, self.model, self.k)
