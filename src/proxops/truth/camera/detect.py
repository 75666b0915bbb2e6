"""Marker detection and position estimation from a lights-on / lights-off image pair (paper section V-B1).

The pipeline, as the paper describes it, on OpenCV:

1. difference = lights-on minus lights-off (`cv2.subtract`, saturating): only
   what the inspector's LED lights remains, the sunlit background cancels;
2. one `cv2.inRange` colour mask (in HSV) per marker colour of the model;
3. `cv2.findContours` (Suzuki's border following) on each mask;
4. sort the blobs by area; the largest is the central marker; the next four
   must be of similar size (the outer markers), else the count is wrong;
5. range from the apparent size of the outer markers' square (the RMS spread
   of their centroids, pinhole model: size_px = f * size_m / range), through
   a `RangeCalibration` the user can fit as the authors did;
6. lateral offsets from the central marker's pixel offset times the range.

`estimate_pnp` is the variant that solves the full pose with `cv2.solvePnP`
on the five known marker centres.

Centroids are intensity weighted (`cv2.moments` of the colour excess, e.g.
G - max(R, B) for a green marker, over the contour's box grown by one pixel).
The excess is linear in a pixel's marker coverage, so the centroid is
sub-pixel; at 12.7 m an outer marker is only ~2 px across.

Failures return a `Dropout` code, never raise.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from proxops.scene.target import TargetModel
from proxops.truth.camera.geometry import R_CAM_FROM_LVLH, Intrinsics
from proxops.truth.measurements import Dropout


@dataclass(frozen=True)
class ColourClass:
    """A colour mask on the difference image: inclusive HSV bounds (OpenCV 8-bit HSV, hue 0..179).

    ``hsv_ranges`` holds one or two (lower, upper) pairs (red wraps around hue 0);
    ``channel`` is the RGB channel that dominates the colour (0 = R, 1 = G, 2 = B).
    """

    hsv_ranges: tuple[tuple[tuple[int, int, int], tuple[int, int, int]], ...]
    channel: int


def colour_classes(model: TargetModel, hue_tol: int = 12, min_saturation: int = 110, min_value: int = 50) -> tuple[ColourClass, ...]:
    """One mask per distinct marker colour of the model.

    A pixel of the difference image belongs to a class when its hue is within
    `hue_tol` of the marker material's hue and it is saturated and bright enough
    (the white specular glare of the port plate and the grey or gold body fail
    the saturation test).
    """
    mats = {m.name: m for m in model.materials}
    out, seen = [], set()
    for mk in model.markers:
        rgb = np.asarray(mats[mk.material].diffuse_rgb)
        px = np.uint8(np.round(255 * rgb / rgb.max()))[None, None, :]
        hue = int(cv2.cvtColor(px, cv2.COLOR_RGB2HSV)[0, 0, 0])
        if hue in seen:
            continue
        seen.add(hue)
        lo, hi = hue - hue_tol, hue + hue_tol
        spans = [(max(lo, 0), min(hi, 179))]
        if lo < 0:
            spans.append((180 + lo, 179))
        if hi > 179:
            spans.append((0, hi - 180))
        ranges = tuple(((a, min_saturation, min_value), (b, 255, 255)) for a, b in spans)
        out.append(ColourClass(ranges, int(np.argmax(rgb))))
    return tuple(out)


@dataclass(frozen=True)
class RangeCalibration:
    """range_m = gain * (pinhole range) + offset_m. Identity by default; fit with `fit_range_calibration`."""

    gain: float = 1.0
    offset_m: float = 0.0

    def apply(self, pinhole_range_m):
        return self.gain * pinhole_range_m + self.offset_m


def fit_range_calibration(pinhole_range_m, true_range_m) -> RangeCalibration:
    """Least-squares line from pinhole ranges to true ranges, (k,) arrays of matching samples (m)."""
    x = np.asarray(pinhole_range_m, float)
    y = np.asarray(true_range_m, float)
    if x.shape != y.shape or x.ndim != 1 or x.size < 2:
        raise ValueError(f"need two (k,) arrays with k >= 2, got {x.shape} and {y.shape}")
    gain, offset = np.polyfit(x, y, 1)
    return RangeCalibration(float(gain), float(offset))


@dataclass(frozen=True)
class Detection:
    """Five marker centroids in full-image pixels (col, row): central first, outer in the model's `outer` order.

    ``reason`` is a `Dropout` code; when it is not NONE the arrays are NaN.
    """

    reason: int
    centroids_px: np.ndarray  # (5, 2)
    areas_px: np.ndarray  # (5,)
    n_blobs: int


def _failed(reason: Dropout, n_blobs: int) -> Detection:
    return Detection(int(reason), np.full((5, 2), np.nan), np.full(5, np.nan), n_blobs)


def detect_markers(
    on_rgb: np.ndarray,
    off_rgb: np.ndarray,
    classes: tuple[ColourClass, ...],
    k: Intrinsics,
    origin_px: tuple[int, int] = (0, 0),
    size_ratio_max: float = 3.0,
) -> Detection:
    """Find the five markers in one image pair.

    Parameters
    ----------
    on_rgb, off_rgb : (h, w, 3) uint8 images with the LED on and off.
    classes : the colour masks (`colour_classes`).
    k : intrinsics (used to order the outer markers in metric directions).
    origin_px : (col, row) of the images' top-left pixel in the full frame (region rendering).
    size_ratio_max : largest/smallest area allowed among the four outer markers.
    """
    diff = cv2.subtract(on_rgb, off_rgb)
    hsv = cv2.cvtColor(diff, cv2.COLOR_RGB2HSV)
    blobs = []  # (area, cx, cy)
    for cc in classes:
        mask = cv2.inRange(hsv, *cc.hsv_ranges[0])
        for extra in cc.hsv_ranges[1:]:
            mask = cv2.bitwise_or(mask, cv2.inRange(hsv, *extra))
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        if not contours:
            continue
        others = [i for i in range(3) if i != cc.channel]
        excess = cv2.subtract(diff[..., cc.channel], cv2.max(diff[..., others[0]], diff[..., others[1]]))
        h, w = mask.shape
        for cnt in contours:
            x, y, bw, bh = cv2.boundingRect(cnt)
            x0, y0, x1, y1 = max(x - 1, 0), max(y - 1, 0), min(x + bw + 1, w), min(y + bh + 1, h)
            area = float(cv2.countNonZero(mask[y0:y1, x0:x1]))
            mo = cv2.moments(excess[y0:y1, x0:x1])
            if mo["m00"] <= 0.0:
                continue
            blobs.append((area, x0 + mo["m10"] / mo["m00"], y0 + mo["m01"] / mo["m00"]))
    n = len(blobs)
    if n == 0:
        return _failed(Dropout.NO_MARKERS, 0)
    if n < 5:
        return _failed(Dropout.WRONG_COUNT, n)
    blobs.sort(key=lambda b: -b[0])
    outer = blobs[1:5]
    a_outer = [b[0] for b in outer]
    if max(a_outer) > size_ratio_max * min(a_outer) or blobs[0][0] <= max(a_outer):
        return _failed(Dropout.WRONG_COUNT, n)
    if n > 5 and blobs[5][0] * size_ratio_max >= min(a_outer):
        return _failed(Dropout.WRONG_COUNT, n)  # a fifth "outer" candidate of similar size: ambiguous
    c = np.array([b[1:] for b in blobs[:5]]) + np.asarray(origin_px, float)
    # order the outer markers like the model: by angle in the (y, z) plane (image col ~ +y, row ~ -z)
    d = c[1:] - c[0]
    order = np.argsort(np.arctan2(-d[:, 1] / k.fy_px, d[:, 0] / k.fx_px))
    idx = np.concatenate([[0], 1 + order])
    return Detection(int(Dropout.NONE), c[idx], np.array([b[0] for b in blobs[:5]])[idx], n)


def estimate_position(det: Detection, model: TargetModel, k: Intrinsics, cal: RangeCalibration = RangeCalibration()) -> np.ndarray:
    """Camera position (3,) in LVLH (m) from a detection, by the paper's size + offset method; NaN if failed."""
    if det.reason != Dropout.NONE:
        return np.full(3, np.nan)
    xn = (det.centroids_px[:, 0] - k.cx_px) / k.fx_px
    yn = (det.centroids_px[:, 1] - k.cy_px) / k.fy_px
    o = np.stack([xn[1:], yn[1:]], axis=1)
    spread = np.sqrt(np.mean(np.sum((o - o.mean(axis=0)) ** 2, axis=1)))
    z = cal.apply(model.outer_spread_m / spread)
    m = np.asarray(model.central.center_m)
    # camera frame of the central marker: X = m_y - c_y = xn Z, Y = -(m_z - c_z) = yn Z, Z = c_x - m_x
    return np.array([m[0] + z, m[1] - xn[0] * z, m[2] + yn[0] * z])


def estimate_pnp(det: Detection, model: TargetModel, k: Intrinsics) -> np.ndarray:
    """Camera position (3,) in LVLH (m) from `cv2.solvePnPGeneric` (planar IPPE) on the five marker centres.

    A small planar target seen nearly face-on has two pose solutions that fit
    the image almost equally (the planar ambiguity); of IPPE's two, the one
    whose attitude is nearer the nominal mount (`R_CAM_FROM_LVLH`) is taken.
    The remaining tilt/position trade-off makes this variant much less precise
    than the size + offset method at range (see CAMERA_NOTES / Fig. 7). NaN if failed.
    """
    if det.reason != Dropout.NONE:
        return np.full(3, np.nan)
    obj = model.marker_centers_m.astype(np.float64)
    try:
        n, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, det.centroids_px.astype(np.float64), k.matrix, None, flags=cv2.SOLVEPNP_IPPE)
    except cv2.error:
        return np.full(3, np.nan)
    best, best_angle = None, np.inf
    for rvec, tvec in zip(rvecs, tvecs):
        rot, _ = cv2.Rodrigues(rvec)
        cos_angle = 0.5 * (np.trace(rot.T @ R_CAM_FROM_LVLH) - 1.0)
        angle = np.arccos(np.clip(cos_angle, -1.0, 1.0))
        if angle < best_angle:
            best, best_angle = (-rot.T @ tvec).ravel(), angle
    return best if best is not None else np.full(3, np.nan)
