"""The camera sensors in the loop: `CameraSensor` (paper's size + offset method) and `CameraPnPSensor`.

Each sense renders the target twice from the true inspector position (LED on,
LED off), runs the detection pipeline and returns a `MeasurementBatch`. The
measurement error comes only from the images (no added noise, as in the paper).

Before rendering, `plan_views` decides from the true geometry (a truth model
may look at the truth) whether the camera can see all five markers; if not the
measurement is a dropout with the reason (TOO_CLOSE, TOO_FAR, OUT_OF_VIEW) and
nothing is rendered. Otherwise only the pixel window holding the markers (plus
a margin) is rendered: its pixels are exactly those of a full frame (a
scissored full-frame draw, `render`), so the detection is unchanged (tests
check it) while a sense step costs a fraction of a full-frame render. Close in,
where that union covers much of the image, each marker's own window is
rendered instead (`marker_windows`, `CameraSensor.uses_marker_windows`), with
the same detection (tests check it) from fewer pixels.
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
from proxops.truth.camera.optics import (
    Optics,
    blur_half_px,
    draw_noise_seed,
    form_pair,
    glare_saturated,
    image_motion_px,
    lights_off_can_saturate,
    undistort_points,
)
from proxops.truth.camera.render import lights_off_radiance_max
from proxops.truth.measurements import Dropout, MeasurementBatch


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
    radii = model.marker_radii_m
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


WINDOW_COST_PX = 3000
"""What one more render window costs beyond its own pixels, in window pixels: measured on llvmpipe with the
physical profile's image formation, a window costs ~1 ms (the draw, resolve, read-back and formation calls)
plus ~330 ns per pixel. Marker windows are rendered only where their pixels plus this per window are fewer
than the union's."""

MIN_IGNORED_BLOB_PX = 50.0
"""Marker windows are used only where a third of the smallest outer marker's area (`size_ratio_max`) is over
this many pixels: a blob the union holds outside the windows would have to be that large (connected pixels of
a marker's colour on the port plate) to change the centroid pipeline's detection."""

EXACT_BLUR_HALF_PX = (3, 5)
"""Blur kernel half-sizes (7 x 7 to 11 x 11) for which marker windows are used, besides no blur at all: OpenCV's
`filter2D` gives such float kernels the same bits at a pixel whatever the image it lies in (tested), but not
3 x 3 or 5 x 5 ones (its vectorised loop treats the last few columns of a row apart: about 1 in 10,000 values
differ in the last bit), and past 11 x 11 it may convolve through the DFT, whose rounding spans the image.
The default blur is 5 x 5 without a velocity and 9 x 9 with one (a trial's measures)."""


def marker_windows(
    r_lvlh_m: np.ndarray, union_px, model: TargetModel, k: Intrinsics, margin_px: int, pad_px: int
) -> tuple[np.ndarray, np.ndarray]:
    """The render windows of one view's markers, each marker's own, instead of the union `plan_views` gives.

    Each marker's window is its projected disc grown by ``max(margin_px, pad_px + 2)`` (the part kept: what the
    detector reads of it, the disc's multisampled edge, the blur's reach and the one-pixel box round a blob) plus
    `pad_px` (the blur kernel's half-size: the pixels whose blur reads past the window's edge), clipped to the
    union window. Windows may overlap: every window holds the full frame's pixels (`render`), and a pixel
    kept by two windows is the same in both.

    Parameters
    ----------
    r_lvlh_m : (3,) camera position, m (all five markers in view: `plan_views` gave no dropout).
    union_px : (4,) the union window (col0, row0, width, height) `plan_views` gave, px.
    pad_px : the blur kernel's half-size, px (`optics.blur_half_px`; 0 without image formation).

    Returns
    -------
    windows : (5, 4) int64 pixel windows (col0, row0, width, height), the markers' in the model's order
        (central first), inside the union.
    keep : (5, 4) int64 the part of each window whose formed pixels equal the union's: the window less
        `pad_px` on every side that is not on the union's edge (there both replicate the same border pixels).
    """
    centers = model.marker_centers_m
    radii = model.marker_radii_m
    r = np.asarray(r_lvlh_m, float).reshape(1, 3)
    range_m = float(r[0, 0] - centers[0, 0])
    uv = project(centers, r, k)[0]  # (5, 2)
    grow = max(margin_px, pad_px + 2) + pad_px
    rx, ry = k.fx_px * radii / range_m + grow, k.fy_px * radii / range_m + grow
    u0, v0, uw, uh = (int(x) for x in union_px)
    u1, v1 = u0 + uw - 1, v0 + uh - 1  # inclusive
    w = np.stack([np.clip(np.floor(uv[:, 0] - rx), u0, u1), np.clip(np.floor(uv[:, 1] - ry), v0, v1),
                  np.clip(np.ceil(uv[:, 0] + rx), u0, u1), np.clip(np.ceil(uv[:, 1] + ry), v0, v1)],
                 axis=1).astype(np.int64)  # inclusive (c0, r0, c1, r1)
    keep = np.stack([np.where(w[:, 0] > u0, w[:, 0] + pad_px, w[:, 0]), np.where(w[:, 1] > v0, w[:, 1] + pad_px, w[:, 1]),
                     np.where(w[:, 2] < u1, w[:, 2] - pad_px, w[:, 2]), np.where(w[:, 3] < v1, w[:, 3] - pad_px, w[:, 3])],
                    axis=1)
    as_roi = lambda x: np.stack([x[:, 0], x[:, 1], x[:, 2] - x[:, 0] + 1, x[:, 3] - x[:, 1] + 1], axis=1)  # noqa: E731
    return as_roi(w), as_roi(keep)


RENDERERS = ("fast", "moderngl")
"""The renderers `CameraOptions.renderer` names."""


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
    marker_windows: bool = True
    """With `region_only`: render each marker's own window (`marker_windows`) where that is fewer pixels than
    their union and gives the detector the union's pixels (`CameraSensor.uses_marker_windows`); the pixels
    between the windows are left black. False: always the union."""
    frame_rate_hz: float = 0.0
    """Frames per second the camera takes, at t = 0, 1/rate, 2/rate, ...; a measurement reports the latest frame,
    so it is up to one frame period old. 0: a frame exactly when measured (no latency)."""
    dt_s: float = 0.1
    """The simulation time step (the profile's): a measurement at step k is taken at t = k dt."""
    optics: Optics = field(default_factory=Optics)
    """Image formation on the rendered frames (exposure, noise, blur, background, sun glare, lens distortion;
    `proxops.truth.camera.optics`); off by default; on in both profiles (the paper profile at its fitted exposure)."""

    renderer: str = "fast"
    """What renders the scene: "fast" (`proxops.truth.camera.fast`: an analytic ray caster on the CPU, the
    same scene, lights and multisampling) or "moderngl" (`proxops.truth.camera.render`: the rasterizer on
    an EGL context, Mesa's llvmpipe or a GPU; the reference the fast one is tested against)."""

    def __post_init__(self):
        if self.renderer not in RENDERERS:
            raise ValueError(f"camera renderer must be one of {', '.join(RENDERERS)}, got {self.renderer!r}")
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
        self._windows_ok = None
        self._glare_possible = None
        self.window_origin_px = (0, 0)
        """Full-frame (col, row) of the top-left pixel of the images `form_images` is given."""

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state

    @property
    def renderer(self):
        """The renderer `CameraOptions.renderer` names, made on first use (moderngl: raises RuntimeError
        where no EGL context can be made)."""
        if self._renderer is None:
            o = self.options
            if o.renderer == "fast":
                from proxops.truth.camera.fast import FastRenderer as cls
            else:
                from proxops.truth.camera.render import Renderer as cls
            self._renderer = cls(self.model, self.k, o.sun_dir_lvlh, o.sun_intensity, o.led_intensity, samples=o.samples)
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
        return form_pair(on, off, coverage, o, self.k, self.window_origin_px, self.options.sun_dir_lvlh,
                         self.options.sun_intensity, motion_px=self._motion_px(r_lvlh_m, v_lvlh_mps), rng=stream_or_rng)

    def _motion_px(self, r_lvlh_m, v_lvlh_mps):
        """The central marker's image motion (dcol, drow) px over the exposure (zero without a velocity)."""
        if v_lvlh_mps is None:
            return (0.0, 0.0)
        return image_motion_px(r_lvlh_m, v_lvlh_mps, self.model.central.center_m, self.k, self.options.optics.exposure_s)

    @property
    def uses_marker_windows(self) -> bool:
        """Whether a sense step may render each marker's own window (`marker_windows`) instead of their union.

        Every window holds the full frame's pixels (`render`), the noise is keyed on full-frame positions
        and a window keeps only the pixels its blur computes from its own, so inside the markers' windows
        the detector sees the union's pixels bit for bit; between them it sees black. What the union holds
        there (close in: the port plate between the markers) passes no colour mask but for noise, and the
        centroid pipeline ignores a blob smaller than a third of an outer marker (`_marker_plan` keeps the
        windows to where that is over `MIN_IGNORED_BLOB_PX`), so its detection is the union's (tests).
        Used where `CameraOptions.marker_windows` and `region_only` are set, the image formation and the
        detector are `CameraSensor`'s own (a subclass overriding `form_images` or `detect_images`, the circle
        pipeline among them, gets the union), the lens is undistorted, and no lights-off pixel can saturate
        (`optics.lights_off_can_saturate`: the glare test counts saturated pixels over the whole window).
        """
        if self._windows_ok is None:
            o = self.options
            ok = (o.region_only and o.marker_windows and type(self).form_images is CameraSensor.form_images
                  and type(self).detect_images in _WINDOW_DETECTORS)
            if ok and o.optics.enabled:
                ok = not o.optics.distorted and not self.glare_possible
            self._windows_ok = bool(ok)
        return self._windows_ok

    @property
    def glare_possible(self) -> bool:
        """Whether a lights-off frame could be saturated by the sun (`optics.glare_saturated`): False where the
        image formation is `CameraSensor`'s own and no lights-off pixel can reach 255 whatever the pose, window
        and noise (`optics.lights_off_can_saturate`), so the detectors skip the test (it would find nothing)."""
        if self._glare_possible is None:
            o = self.options
            self._glare_possible = bool(
                o.optics.enabled and (type(self).form_images is not CameraSensor.form_images or o.optics.distorted
                                      or lights_off_can_saturate(o.optics, self.k,
                                                                 lights_off_radiance_max(self.model, o.sun_intensity),
                                                                 o.sun_dir_lvlh, o.sun_intensity)))
        return self._glare_possible

    def detect_images(self, on, off, origin) -> Detection:
        """One image pair -> `Detection`; `origin` = (col, row) of the images' top-left pixel in the full frame."""
        o = self.options.optics
        if self.glare_possible and glare_saturated(off):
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
        if not self.uses_marker_windows:
            for j, on, off, coverage in self.renderer.render_batch(r_lvlh_m[due], windows):
                i = int(due[j])
                origin = (int(windows[j, 0]), int(windows[j, 1]))
                self.window_origin_px = origin
                v = None if v_lvlh_mps is None else v_lvlh_mps[i]
                on, off = self.form_images(on, off, coverage, r_lvlh_m[i], v, rng_of(i), i)
                yield i, self.detect_images(on, off, origin)
            return
        plans, cams, views = [], [], []
        for j, i in enumerate(due):
            plan = self._marker_plan(r_lvlh_m[i], None if v_lvlh_mps is None else v_lvlh_mps[i], windows[j])
            plans.append(plan)
            win = windows[j:j + 1] if plan is None else plan[0]
            cams.append(np.repeat(r_lvlh_m[i][None], win.shape[0], axis=0))
            views.append(win)
        if not plans:
            return
        rendered = self.renderer.render_batch(np.concatenate(cams), np.concatenate(views))
        for j, i in enumerate(due):
            i, v = int(i), None if v_lvlh_mps is None else v_lvlh_mps[i]
            c0, r0, w, h = (int(x) for x in windows[j])
            if plans[j] is None:
                _, on, off, coverage = next(rendered)
                self.window_origin_px = (c0, r0)
                on, off = self.form_images(on, off, coverage, r_lvlh_m[i], v, rng_of(i), i)
                yield i, self.detect_images(on, off, (c0, r0))
                continue
            win, keep, motion = plans[j]
            rng = rng_of(i) if o.optics.enabled else None
            seed = None if rng is None else draw_noise_seed(rng)  # the frame pair's one draw, for every window
            on_all, off_all = np.zeros((h, w, 3), np.uint8), np.zeros((h, w, 3), np.uint8)
            for m in range(win.shape[0]):
                _, on, off, coverage = next(rendered)
                wc, wr = int(win[m, 0]), int(win[m, 1])
                self.window_origin_px = (wc, wr)
                if o.optics.enabled:
                    on, off = form_pair(on, off, coverage, o.optics, self.k, (wc, wr), o.sun_dir_lvlh,
                                        o.sun_intensity, motion_px=motion, seed=seed)
                kc, kr, kw, kh = (int(x) for x in keep[m])
                src = (slice(kr - wr, kr - wr + kh), slice(kc - wc, kc - wc + kw))
                dst = (slice(kr - r0, kr - r0 + kh), slice(kc - c0, kc - c0 + kw))
                on_all[dst], off_all[dst] = on[src], off[src]
            self.window_origin_px = (c0, r0)
            yield i, self.detect_images(on_all, off_all, (c0, r0))

    def _marker_plan(self, r_lvlh_m, v_lvlh_mps, union_px):
        """``(windows, keep, motion_px)`` of one view's marker windows (`marker_windows`), or None where the
        union is fewer pixels (counting `WINDOW_COST_PX` per window beyond the first), the blur kernel's
        size is not one OpenCV convolves position-independently (`EXACT_BLUR_HALF_PX`) or the outer markers
        are too small (`MIN_IGNORED_BLOB_PX`)."""
        o = self.options
        motion = self._motion_px(r_lvlh_m, v_lvlh_mps)
        pad = blur_half_px(o.optics, motion)
        if pad and not EXACT_BLUR_HALF_PX[0] <= pad <= EXACT_BLUR_HALF_PX[1]:
            return None
        range_m = float(r_lvlh_m[0] - self.model.central.center_m[0])
        outer_px2 = min(np.pi * (0.5 * m.diameter_m) ** 2 for m in self.model.outer) * self.k.fx_px * self.k.fy_px / range_m**2
        if outer_px2 / o.size_ratio_max <= MIN_IGNORED_BLOB_PX:
            return None
        win, keep = marker_windows(r_lvlh_m, union_px, self.model, self.k, o.margin_px, pad)
        cost = int(np.sum(win[:, 2] * win[:, 3])) + WINDOW_COST_PX * (win.shape[0] - 1)
        if cost >= int(union_px[2]) * int(union_px[3]):
            return None
        return win, keep, motion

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


_WINDOW_DETECTORS = {CameraSensor.detect_images}
"""The `detect_images` whose results marker windows leave unchanged (`CameraSensor.uses_marker_windows`)."""


class CameraPnPSensor(CameraSensor):
    """The variant: full relative pose from `cv2.solvePnP` on the five marker centres; reports the position."""

    name = "camera-pnp"
    velocity_check = False
    """Its pose error drifts with range by millimetres a frame: that would read as a velocity error."""
    covariance_estimator = "pnp"

    def estimate(self, det: Detection) -> np.ndarray:
        return estimate_pnp(det, self.model, self.k)
