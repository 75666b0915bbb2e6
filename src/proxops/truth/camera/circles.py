"""The authors' circle pipeline (their published code, paper section V-B1) as a camera sensor.

Where `CameraSensor` measures intensity-weighted sub-pixel centroids and uses the
true intrinsics, the authors' pipeline works on whole pixels and one constant:

1. the marker mask (see below), then `cv2.findContours` (tree, simple chain);
2. each contour's `cv2.minEnclosingCircle`; repeated circles dropped; the
   circles sorted by radius, largest first;
3. the central marker is the largest-area contour; its pixel position is the
   centre of its `cv2.minAreaRect`;
4. among the ten largest circles, the largest group whose successive radii
   differ by at most 0.5 px are the outer markers; the gap is widened or
   narrowed by 0.01 px (at most 100 tries) until the group has exactly four;
5. range = p0 exp(p1 r) + p2 r^2 + p3 r + p4 (inches) of the group's mean
   radius r (px): a calibration curve fitted on rendered images of known range
   (`CircleCalibration`; `proxops camera-calibrate` fits it on this renderer);
6. lateral offsets = range x (marker pixel - image centre) / 566.89611163 px
   on both image axes (one focal constant, although the pixels are not square);
   within one pixel of the centre on both axes the offsets are zero.

The mask: the authors kept the pixels of the wrapping difference lights-off
minus lights-on whose every RGB channel lies in [100, 200], then a grey
threshold at 127. That band selects EDGE's white marker highlight; the shipped
target's markers are red and green, whose difference the band rejects (no
marker pixel passes it at any range), so this pipeline masks the markers by
their colours on the lights-on minus lights-off difference (`colour_classes`,
the same mask as `CameraSensor`) and follows the authors from there on.

The paper's fallback (`CirclesOptions.fallback`, the `paper` profile only): a
failed detection is replaced by the true position (the authors' previous true
state plus dt times its velocity), reported as a valid measurement whose
`reason` keeps the failure code. It leaks the truth to navigation, which is why
only the profile that reproduces the paper turns it on.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path

import cv2
import numpy as np

from proxops.truth.camera.detect import ColourClass, Detection
from proxops.truth.camera.optics import glare_saturated
from proxops.truth.camera.sensor import CameraSensor
from proxops.truth.measurements import Dropout, MeasurementBatch
from proxops.units import IN_M

PAPER_FOCAL_PX = 566.89611163
"""The authors' one focal constant for both image axes (px)."""

CALIBRATION_FORMAT = "proxops-circles-calibration/1"
CALIBRATION_FILE = "camera_circles_calibration.json"
"""The calibration fitted on this package's renderer (`proxops camera-calibrate`), in `proxops/data/`."""


@dataclass(frozen=True)
class CircleCalibration:
    """Range from the outer markers' mean enclosing-circle radius: p0 exp(p1 r) + p2 r^2 + p3 r + p4.

    Attributes
    ----------
    p : the five coefficients, giving inches from a radius in pixels (the authors' units).
    name : where they come from ("edge", "proxops", or a file path).
    """

    p: tuple[float, float, float, float, float]
    name: str = "custom"

    def __post_init__(self):
        if len(self.p) != 5 or not all(np.isfinite(self.p)):
            raise ValueError(f"a circle calibration needs five finite coefficients, got {self.p}")

    def range_in(self, radius_px):
        """Range (in) of a mean radius (px); array or scalar."""
        p0, p1, p2, p3, p4 = self.p
        r = np.asarray(radius_px, float)
        return p0 * np.exp(p1 * r) + p2 * r**2 + p3 * r + p4

    def range_m(self, radius_px):
        return self.range_in(radius_px) * IN_M


EDGE_CALIBRATION = CircleCalibration((210.044493, -0.368823114, 0.0466638416, -3.08006328, 55.4876863), "edge")
"""The authors' fit on their EDGE renderer and ISS target (inches from px)."""


def read_calibration(path) -> CircleCalibration:
    """A calibration JSON written by `proxops camera-calibrate` (errors name the file and field)."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise ValueError(f"cannot read the circle calibration file {path}: {e}") from None
    if not isinstance(doc, dict) or doc.get("format") != CALIBRATION_FORMAT:
        raise ValueError(f"{path}: field 'format' must be {CALIBRATION_FORMAT!r}")
    p = doc.get("p")
    if not (isinstance(p, list) and len(p) == 5 and all(isinstance(v, (int, float)) for v in p)):
        raise ValueError(f"{path}: field 'p' must be a list of five numbers, got {p!r}")
    return CircleCalibration(tuple(float(v) for v in p), str(path))


@lru_cache(maxsize=4)
def calibration(name: str) -> CircleCalibration:
    """The calibration called `name`: "proxops" (the shipped fit on this renderer), "edge" (the authors'),
    or the path of a calibration JSON."""
    if name == "edge":
        return EDGE_CALIBRATION
    if name == "proxops":
        with resources.as_file(resources.files("proxops.data") / CALIBRATION_FILE) as f:
            cal = read_calibration(f)
        return CircleCalibration(cal.p, "proxops")
    return read_calibration(name)


@dataclass(frozen=True)
class CirclesOptions:
    """The circle pipeline's own settings (the rendering ones are `CameraOptions`')."""

    calibration: str = "proxops"
    """"proxops" (fitted on this renderer, shipped), "edge" (the authors' EDGE fit) or a calibration JSON path."""
    focal_px: float = PAPER_FOCAL_PX
    max_gap_px: float = 0.5
    gap_step_px: float = 0.01
    max_tries: int = 100
    n_largest: int = 10
    fallback: bool = False
    """Replace a failed detection by the true position (the paper's truth leak; `paper` profile only)."""

    def __post_init__(self):
        for name in ("focal_px", "max_gap_px", "gap_step_px"):
            if not 0 < getattr(self, name) < np.inf:
                raise ValueError(f"circles {name} must be positive and finite, got {getattr(self, name)}")
        if self.max_tries < 0 or self.n_largest < 4:
            raise ValueError(f"circles max_tries must be >= 0 and n_largest >= 4, got {self.max_tries}, {self.n_largest}")


@dataclass(frozen=True)
class CircleDetection(Detection):
    """A `Detection` with the circle pipeline's measurements: ``centroids_px[0]`` is the central marker's
    `minAreaRect` centre, rows 1-4 the outer group's circle centres (full-frame px, largest radius first)."""

    mean_radius_px: float = float("nan")
    """The outer group's mean `minEnclosingCircle` radius (px); NaN if failed."""
    radii_px: np.ndarray | None = None
    """(4,) the outer group's radii, px."""


def _failed(reason: Dropout, n_blobs: int) -> CircleDetection:
    return CircleDetection(int(reason), np.full((5, 2), np.nan), np.full(5, np.nan), n_blobs)


def group_radii(radii_px, max_gap_px: float = 0.5, step_px: float = 0.01, max_tries: int = 100) -> np.ndarray:
    """Indices into `radii_px` (sorted, largest first) of the outer-marker group.

    The largest run whose successive radii differ by at most the gap (the first on
    ties); the gap is widened by `step_px` while the run has fewer than four, narrowed
    while it has more, at most `max_tries` times. Returns the last run found (its length
    is four on success).
    """
    r = np.asarray(radii_px, float)
    gap = max_gap_px
    best = np.arange(min(1, r.size))
    for attempt in range(max_tries + 1):
        breaks = np.flatnonzero(np.abs(np.diff(r)) > gap) + 1
        starts = np.concatenate([[0], breaks])
        ends = np.concatenate([breaks, [r.size]])
        j = int(np.argmax(ends - starts))
        best = np.arange(starts[j], ends[j])
        if best.size == 4 or attempt == max_tries:
            break
        gap = gap + step_px if best.size < 4 else gap - step_px
    return best


def detect_circles(on_rgb, off_rgb, classes: tuple[ColourClass, ...], origin_px=(0, 0),
                   opts: CirclesOptions = CirclesOptions()) -> CircleDetection:
    """The authors' detection on one image pair (module docstring, steps 1-4); failures have a `Dropout` reason.

    Parameters
    ----------
    on_rgb, off_rgb : (h, w, 3) uint8 lights-on and lights-off images.
    classes : the marker colour masks (`colour_classes`).
    origin_px : (col, row) of the images' top-left pixel in the full frame.
    """
    hsv = cv2.cvtColor(cv2.subtract(on_rgb, off_rgb), cv2.COLOR_RGB2HSV)
    mask = None
    for cc in classes:
        for lo, hi in cc.hsv_ranges:
            m = cv2.inRange(hsv, lo, hi)
            mask = m if mask is None else cv2.bitwise_or(mask, m)
    contours, _ = cv2.findContours(mask, cv2.RETR_TREE, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return _failed(Dropout.NO_MARKERS, 0)
    circles = {}  # the authors' set(): identical circles once
    best_area, central = 0.0, None
    for cnt in contours:
        (cx, cy), radius = cv2.minEnclosingCircle(cnt)
        circles[(cx, cy, radius)] = None
        area = cv2.contourArea(cnt)
        if area > best_area:  # the first of equal areas, as a stable sort would keep it
            best_area, central = area, cnt
    if central is None:
        return _failed(Dropout.NO_MARKERS, len(contours))
    c = np.array(sorted(circles, key=lambda t: -t[2]))[: opts.n_largest]  # (k, 3) cx, cy, r
    if c.shape[0] < 4:
        return _failed(Dropout.WRONG_COUNT, len(contours))
    idx = group_radii(c[:, 2], opts.max_gap_px, opts.gap_step_px, opts.max_tries)
    if idx.size != 4:
        return _failed(Dropout.WRONG_COUNT, len(contours))
    o = np.asarray(origin_px, float)
    (mx, my), _, _ = cv2.minAreaRect(central)
    centres = np.vstack([[mx, my], c[idx, :2]]) + o
    radii = c[idx, 2]
    areas = np.concatenate([[best_area], np.pi * radii**2])
    return CircleDetection(int(Dropout.NONE), centres, areas, len(contours), float(radii.mean()), radii)


def estimate_circles(det: CircleDetection, marker_center_m, width_px: int, height_px: int, cal: CircleCalibration,
                     focal_px: float = PAPER_FOCAL_PX) -> np.ndarray:
    """Camera position (3,) LVLH m from a circle detection (module docstring, steps 5-6); NaN if failed.

    The image centre is (width / 2, height / 2) px, as the authors took it; the camera
    looks along -x with image columns along +y and rows along -z (`geometry`).
    """
    if det.reason != Dropout.NONE:
        return np.full(3, np.nan)
    range_in = float(cal.range_in(det.mean_radius_px))
    d = det.centroids_px[0] - np.array([0.5 * width_px, 0.5 * height_px])
    if abs(d[0]) <= 1.0 and abs(d[1]) <= 1.0:
        d = np.zeros(2)
    lateral_m = range_in * d / focal_px * IN_M
    m = np.asarray(marker_center_m, float)
    return np.array([m[0] + range_in * IN_M, m[1] - lateral_m[0], m[2] + lateral_m[1]])


class CameraCirclesSensor(CameraSensor):
    """The authors' circle pipeline on the rendered images (module docstring), with their optional fallback.

    Parameters
    ----------
    options : `CameraOptions` (rendering, visibility); None = defaults.
    circles : `CirclesOptions`; None = defaults (the shipped calibration, no fallback).
    """

    name = "camera-circles"
    covariance_estimator = "circles"
    """It states the error its own pipeline makes (whole-pixel radii), not the centroids'."""
    velocity_check = False
    """Whole-pixel radii step the range by centimetres between frames: no velocity check from its fixes."""
    # It renders the union window, not each marker's (`CameraSensor.uses_marker_windows`): every contour in the
    # window enters its radius list, and in the paper profile's noise a few port-plate pixels between the
    # markers pass the colour mask each frame, which changes the outer group it picks.

    def __init__(self, options=None, circles: CirclesOptions | None = None, **kwargs):
        super().__init__(options, **kwargs)
        self.circles = CirclesOptions() if circles is None else circles
        self.calibration = calibration(self.circles.calibration)

    def detect_images(self, on, off, origin) -> CircleDetection:
        """`detect_circles` on the pair; a lights-off frame saturated by the sun (with the image formation
        on) is a SUN_GLARE failure, as for the centroid pipeline. Lens distortion is not undone: the
        authors' pipeline reads radii and centres on the image as it is. The test is skipped where no
        lights-off pixel can saturate (`CameraSensor.glare_possible`)."""
        if self.glare_possible and glare_saturated(off):
            return _failed(Dropout.SUN_GLARE, 0)
        return detect_circles(on, off, self.classes, origin, self.circles)

    def estimate(self, det) -> np.ndarray:
        if not isinstance(det, CircleDetection):
            return np.full(3, np.nan)
        return estimate_circles(det, self.model.central.center_m, self.k.width_px, self.k.height_px,
                                self.calibration, self.circles.focal_px)

    def measure(self, r_lvlh_m, v_lvlh_mps, stream, step) -> MeasurementBatch:
        """`CameraSensor.measure`; with the fallback, each failed row is the true position, valid, its
        `reason` kept (module docstring)."""
        batch = super().measure(r_lvlh_m, v_lvlh_mps, stream, step)
        if not self.circles.fallback or batch.valid.all():
            return batch
        r = np.where(batch.valid[:, None], batch.r_lvlh_m, np.asarray(r_lvlh_m, float))
        return MeasurementBatch(r, np.ones_like(batch.valid), self._sigma(r), batch.reason)
