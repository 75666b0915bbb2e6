"""Image formation: what a real camera makes of the rendered scene.

The renderer gives the light reaching each pixel (its 8-bit output read as a
linear fraction of full scale). `Optics` turns that into the frame a machine-vision
camera would deliver, in this order:

1. the background: where the target does not cover a pixel (the renderer's
   per-pixel coverage), the scene behind it shows through: a sunlit textured
   Earth (the R-bar camera looks down at it), a starfield, or black;
2. stray sunlight: a veiling glare over the whole frame when the sun is in or
   near the field of view (unless the Earth hides it);
3. the lens: optional radial-tangential distortion (OpenCV's model k1, k2, p1,
   p2, k3, applied with `cv2.remap`), a Gaussian point-spread function
   (defocus and diffraction) and motion blur, a line kernel along the image
   motion of the target during the exposure (from the relative velocity);
4. the sensor: exposure time scales the light into electrons, photon shot
   noise (Poisson), read noise (Gaussian), saturation at the full well, then
   the analogue gain and an 8-bit ADC (rounding, clipping at 255).

Each colour channel is treated as its own pixel (no Bayer mosaic). The lights-on
and lights-off frames are two exposures of the same scene: the background and
the glare are in both and cancel in the difference, except for their shot
noise; a lights-off frame saturated over more than `GLARE_SATURATED_FRACTION`
of its window cannot be differenced and is a `Dropout.SUN_GLARE`.

Every function here is pure (arrays and a `numpy.random.Generator` in, arrays
out); the generator the sensor passes is seeded per trial and frame, so a frame's
noise does not depend on the batch it was measured in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

from proxops.truth.camera.geometry import R_CAM_FROM_LVLH, Intrinsics

REFERENCE_EXPOSURE_S = 5e-3
"""The renderer's full scale is the light that fills the full well in this exposure (5 ms)."""

GLARE_SATURATED_FRACTION = 0.02
"""A lights-off frame with more than this fraction of its pixels saturated is a SUN_GLARE dropout."""

EARTH_ALTITUDE_M = 400e3
"""Altitude used to lay the Earth's texture out on the ground below the camera (flat-Earth patch)."""

EARTH_RADIUS_M = 6_378_137.0

BACKGROUNDS = ("black", "earth", "stars")

DISTORTION_KEYS = ("k1", "k2", "p1", "p2", "k3")


@dataclass(frozen=True)
class Optics:
    """Image-formation settings (SI; electrons, pixels where named). `enabled` False: images pass unchanged.

    The defaults describe a datasheet-class global-shutter CMOS machine-vision camera
    (3.45 um pixels, as EMVA 1288 data sheets give them: about 10 ke- full well and
    2-5 e- read noise, 8-bit output); see docs/camera.md for each source.
    """

    enabled: bool = False
    exposure_s: float = REFERENCE_EXPOSURE_S
    full_well_e: float = 10_000.0
    read_noise_e: float = 3.0
    gain: float = 1.0
    """Analogue gain: 1 maps the full well onto the ADC's 255."""
    psf_sigma_px: float = 0.5
    motion_blur: bool = True
    distortion: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    """OpenCV's (k1, k2, p1, p2, k3)."""
    distortion_file: str | None = None
    """Where `distortion` was read from (recorded; the coefficients are already in `distortion`)."""
    background: str = "earth"
    earth_albedo: float = 0.3
    sun_glare: float = 1.0
    """Veiling glare, as a fraction of full scale, with the sun at the edge of the field of view (or in it)."""
    sun_glare_falloff_deg: float = 5.0
    """Outside the field the glare falls tenfold for every this many degrees."""

    def __post_init__(self):
        if self.background not in BACKGROUNDS:
            raise ValueError(f"background must be one of {', '.join(BACKGROUNDS)}, got {self.background!r}")
        if len(self.distortion) != 5:
            raise ValueError(f"distortion needs the five coefficients {DISTORTION_KEYS}, got {self.distortion!r}")

    @property
    def distorted(self) -> bool:
        return self.enabled and any(c != 0.0 for c in self.distortion)

    def with_distortion_file(self, path: str) -> Optics:
        return replace(self, distortion=read_distortion_file(path), distortion_file=str(path))


# ---- distortion
def read_distortion_file(path) -> tuple[float, float, float, float, float]:
    """The five coefficients (k1, k2, p1, p2, k3) from an OpenCV FileStorage file (YAML, XML or JSON, as
    `cv2.FileStorage` and OpenCV's calibration tools write it) holding ``distortion_coefficients`` (or
    ``dist_coeffs``). Raises ValueError naming the file and what is wrong."""
    import cv2

    p = str(path)
    try:
        with open(p, "rb"):
            pass
    except OSError as e:
        raise ValueError(f"cannot read the distortion file {p!r}: {e.strerror or e}") from None
    try:
        fs = cv2.FileStorage(p, cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError):  # OpenCV's parser raises either on a malformed file
        raise ValueError(f"the distortion file {p!r} is not an OpenCV FileStorage file (YAML, XML or JSON) "
                         "that OpenCV can parse") from None
    try:
        if not fs.isOpened():
            raise ValueError(f"the distortion file {p!r} is not an OpenCV FileStorage file (YAML, XML or JSON)")
        node = fs.getNode("distortion_coefficients")
        if node.empty():
            node = fs.getNode("dist_coeffs")
        if node.empty():
            raise ValueError(f"the distortion file {p!r} has no distortion_coefficients (or dist_coeffs) entry")
        try:
            if node.isSeq():  # a plain list of numbers
                vals = np.array([node.at(i).real() for i in range(node.size())], float)
            elif node.isMap():  # an opencv-matrix, as cv2.FileStorage writes an array
                m = node.mat()
                vals = np.asarray(m if m is not None else [], float).ravel()
            else:
                vals = np.array([node.real()], float)
        except cv2.error:
            raise ValueError(f"the distortion file {p!r}: distortion_coefficients is neither a list nor a "
                             "matrix of numbers") from None
    finally:
        fs.release()
    if vals.size != 5 or not np.isfinite(vals).all():
        raise ValueError(f"the distortion file {p!r}: distortion_coefficients must be five finite numbers "
                         f"(k1, k2, p1, p2, k3), got {vals.tolist()}")
    return tuple(float(v) for v in vals)


def distort_points(uv_px: np.ndarray, k: Intrinsics, coeffs) -> np.ndarray:
    """Ideal pixel positions (m, 2) -> where the lens puts them (OpenCV's model; `cv2.projectPoints`)."""
    import cv2

    uv = np.asarray(uv_px, np.float64).reshape(-1, 2)
    rays = np.stack([(uv[:, 0] - k.cx_px) / k.fx_px, (uv[:, 1] - k.cy_px) / k.fy_px, np.ones(len(uv))], axis=1)
    out, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), k.matrix, np.asarray(coeffs, np.float64))
    return out.reshape(-1, 2)


def undistort_points(uv_px: np.ndarray, k: Intrinsics, coeffs) -> np.ndarray:
    """Distorted pixel positions (m, 2) -> ideal (pinhole) pixel positions (`cv2.undistortPoints`, P = K)."""
    import cv2

    uv = np.asarray(uv_px, np.float64).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)
    # iterate to convergence: the default five fixed iterations leave errors toward the corners
    out = cv2.undistortPoints(uv, k.matrix, np.asarray(coeffs, np.float64), None, None, k.matrix, crit)
    return out.reshape(-1, 2)


@lru_cache(maxsize=4)
def _distortion_maps(k: Intrinsics, coeffs: tuple, origin: tuple[int, int], shape: tuple[int, int]):
    """remap tables for a window: for each output (distorted) pixel, the window pixel of the ideal image it shows."""
    h, w = shape
    cols, rows = np.meshgrid(np.arange(w, dtype=np.float64) + origin[0], np.arange(h, dtype=np.float64) + origin[1])
    ideal = undistort_points(np.stack([cols.ravel(), rows.ravel()], axis=1), k, coeffs)
    map_x = (ideal[:, 0] - origin[0]).reshape(h, w).astype(np.float32)
    map_y = (ideal[:, 1] - origin[1]).reshape(h, w).astype(np.float32)
    return map_x, map_y


def distort_image(img: np.ndarray, k: Intrinsics, coeffs, origin=(0, 0)) -> np.ndarray:
    """The image (h, w[, c]) float32 of window `origin` as the lens distorts it (`cv2.remap`, bilinear; black
    where the ideal pixel lies outside the window)."""
    import cv2

    map_x, map_y = _distortion_maps(k, tuple(float(c) for c in coeffs), tuple(int(o) for o in origin), img.shape[:2])
    return cv2.remap(img, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)


# ---- blur
def line_kernel(d_px) -> np.ndarray:
    """Motion-blur kernel: unit weight spread evenly along the segment from -d/2 to +d/2 (d = (dcol, drow) px),
    bilinearly splatted; odd-sized, centred (a zero-length segment is the identity)."""
    d = np.asarray(d_px, float)
    length = float(np.hypot(*d))
    half = int(math.ceil(0.5 * length)) + 1
    size = 2 * half + 1
    n = max(1, int(math.ceil(8.0 * length)))  # sample points 1/8 px apart or closer, at the midpoints of n equal parts
    t = (np.arange(n) + 0.5) / n - 0.5
    x, y = half + t * d[0], half + t * d[1]
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    ker = np.zeros((size, size))
    for dx, dy, wgt in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
        np.add.at(ker, (y0 + dy, x0 + dx), wgt)
    return ker / ker.sum()


def gaussian_kernel(sigma_px: float) -> np.ndarray:
    """Normalised 2-D Gaussian, odd size covering +-4 sigma (the identity for sigma 0)."""
    if sigma_px <= 0.0:
        return np.ones((1, 1))
    half = max(1, int(math.ceil(4.0 * sigma_px)))
    x = np.arange(-half, half + 1, dtype=float)
    g = np.exp(-0.5 * (x / sigma_px) ** 2)
    g /= g.sum()
    return np.outer(g, g)


def blur_kernel(psf_sigma_px: float, motion_px) -> np.ndarray:
    """The PSF convolved with the motion line (odd, centred, sums to one)."""
    import cv2

    g = gaussian_kernel(psf_sigma_px)
    m = line_kernel(motion_px)
    if m.shape == (3, 3) and m[1, 1] == 1.0:
        return g
    if g.shape == (1, 1):
        return m
    pad = m.shape[0] // 2
    big = np.pad(g, pad)
    return cv2.filter2D(big, -1, m[::-1, ::-1], borderType=cv2.BORDER_CONSTANT)


def image_motion_px(r_lvlh_m, v_lvlh_mps, point_lvlh_m, k: Intrinsics, exposure_s: float) -> np.ndarray:
    """(dcol, drow) px that `point_lvlh_m` moves across the image during the exposure (camera at r moving at v)."""
    from proxops.truth.camera.geometry import project

    r, v = np.asarray(r_lvlh_m, float), np.asarray(v_lvlh_mps, float)
    ends = np.stack([r - 0.5 * exposure_s * v, r + 0.5 * exposure_s * v])
    uv = project(np.asarray(point_lvlh_m, float).reshape(1, 3), ends, k)[:, 0]
    d = uv[1] - uv[0]
    return np.where(np.isfinite(d), d, 0.0)


def apply_kernel(img: np.ndarray, ker: np.ndarray) -> np.ndarray:
    import cv2

    if ker.shape == (1, 1):
        return img
    return cv2.filter2D(img, -1, ker[::-1, ::-1].astype(np.float32), borderType=cv2.BORDER_REPLICATE)


# ---- the scene behind the target
def _hash2(ix: np.ndarray, iy: np.ndarray, seed: int) -> np.ndarray:
    """Uniform [0, 1) per integer lattice point (SplitMix64 of the point's coordinates)."""
    with np.errstate(over="ignore"):
        z = (ix.astype(np.uint64) * np.uint64(0x9E3779B97F4A7C15)) ^ (iy.astype(np.uint64) * np.uint64(0xC2B2AE3D27D4EB4F))
        z = z + np.uint64(seed) * np.uint64(0x165667B19E3779F9)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(11)).astype(np.float64) * 2.0**-53


def _value_noise(x: np.ndarray, y: np.ndarray, seed: int) -> np.ndarray:
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = x - x0, y - y0
    sx, sy = fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy)
    ix, iy = x0.astype(np.int64) + (1 << 40), y0.astype(np.int64) + (1 << 40)
    a, b = _hash2(ix, iy, seed), _hash2(ix + 1, iy, seed)
    c, d = _hash2(ix, iy + 1, seed), _hash2(ix + 1, iy + 1, seed)
    return (a + (b - a) * sx) + ((c + (d - c) * sx) - (a + (b - a) * sx)) * sy


def earth_texture(xn: np.ndarray, yn: np.ndarray) -> np.ndarray:
    """Reflectance pattern in [0, 1] of the ground seen along normalised image rays (xn, yn): fractal value
    noise (five octaves, 20 km to 1.25 km) laid on the ground `EARTH_ALTITUDE_M` below."""
    gx, gy = EARTH_ALTITUDE_M * xn / 20e3, EARTH_ALTITUDE_M * yn / 20e3
    t, amp, total = np.zeros_like(gx), 1.0, 0.0
    for octave in range(5):
        t += amp * _value_noise(gx * 2**octave, gy * 2**octave, 7 + octave)
        total += amp
        amp *= 0.5
    return t / total


_OCEAN_RGB = np.array([0.35, 0.55, 1.0])
_CLOUD_RGB = np.array([1.0, 1.0, 1.0])


def earth_radiance(xn: np.ndarray, yn: np.ndarray, albedo: float, sun_light: float) -> np.ndarray:
    """(.., 3) linear radiance of the Earth along rays (xn, yn), in renderer units: the renderer's Lambert model
    (reflectance x sunlight x cos of the sun's zenith angle, `sun_light`) with a reflectance averaging `albedo`,
    ocean-blue where the texture is low and white cloud where it is high."""
    t = earth_texture(xn, yn)
    cloud = np.clip((t - 0.45) / 0.2, 0.0, 1.0)[..., None]
    tint = _OCEAN_RGB * (1.0 - cloud) + _CLOUD_RGB * cloud
    refl = albedo * (0.25 + 1.5 * t)[..., None] * tint / np.array([0.78, 0.85, 1.0])
    return refl * sun_light


def star_image(shape: tuple[int, int], origin=(0, 0), density_per_px: float = 4e-4) -> np.ndarray:
    """(h, w) linear brightness of a synthetic starfield on the full frame's pixel grid: each pixel holds a star
    with probability `density_per_px` (a hash of its full-frame position, so every window agrees), brightness
    0.5 x 10^(-0.4 m) of full scale with magnitudes m drawn as N(< m) ~ 10^(0.5 m), brightest -1.5, faintest 6."""
    h, w = shape
    cols, rows = np.meshgrid(np.arange(w) + origin[0], np.arange(h) + origin[1])
    u = _hash2(cols + (1 << 40), rows + (1 << 40), 99)
    star = u < density_per_px
    mag = np.maximum(6.0 + 2.0 * np.log10(np.maximum(_hash2(cols + (1 << 40), rows + (1 << 40), 100), 1e-300)), -1.5)
    return np.where(star, 0.5 * 10.0 ** (-0.4 * mag), 0.0)


def background_image(o: Optics, k: Intrinsics, origin, shape, sun_dir_lvlh, sun_intensity: float = 0.25) -> np.ndarray:
    """(h, w, 3) linear radiance behind the target in the window (`o.background`); zeros for black. The Earth is
    lit by the renderer's sunlight (`sun_intensity`, `CameraOptions.sun_intensity`) from `sun_dir_lvlh`.

    The scene is static in the camera's fixed attitude, so it is made once per setting for the whole
    frame (`full_background`) and the window is a slice of it."""
    h, w = shape
    if o.background == "black":
        return np.zeros((h, w, 3), np.float32)
    sun = np.asarray(sun_dir_lvlh, float)
    light = sun_intensity * max(float(sun[0] / np.linalg.norm(sun)), 0.0) if o.background == "earth" else 0.0
    full = full_background(o.background, float(o.earth_albedo), light, k)
    c0, r0 = int(origin[0]), int(origin[1])
    return full[r0:r0 + h, c0:c0 + w]


@lru_cache(maxsize=4)
def full_background(kind: str, albedo: float, sun_light: float, k: Intrinsics) -> np.ndarray:
    """(height, width, 3) float32 radiance of the whole frame's background (read-only)."""
    shape = (k.height_px, k.width_px)
    if kind == "stars":
        img = np.repeat(star_image(shape)[..., None], 3, axis=2).astype(np.float32)
    else:
        cols, rows = np.meshgrid(np.arange(k.width_px), np.arange(k.height_px))
        # the camera looks at the nadir (-x): the ground below is lit at the cosine of the sun's zenith angle
        img = earth_radiance((cols - k.cx_px) / k.fx_px, (rows - k.cy_px) / k.fy_px, albedo, sun_light).astype(np.float32)
    img.flags.writeable = False
    return img


# ---- the sun
def sun_offfield_deg(k: Intrinsics, sun_dir_lvlh) -> float:
    """Angle of the sun outside the field of view, deg (<= 0: in the field)."""
    s = R_CAM_FROM_LVLH @ (np.asarray(sun_dir_lvlh, float) / np.linalg.norm(sun_dir_lvlh))
    theta = math.degrees(math.acos(float(np.clip(s[2], -1.0, 1.0))))
    az = np.array([s[0], s[1]])  # direction in the normalised image plane
    half_w, half_h = (k.cx_px + 0.5) / k.fx_px, (k.cy_px + 0.5) / k.fy_px  # normalised half extents
    if np.hypot(*az) < 1e-12:
        return theta - math.degrees(math.atan(min(half_w, half_h)))  # on the axis: the nearest edge
    az = az / np.hypot(*az)
    t_edge = min(half_w / abs(az[0]) if az[0] else np.inf, half_h / abs(az[1]) if az[1] else np.inf)
    return theta - math.degrees(math.atan(t_edge))


def sun_hidden_by_earth(sun_dir_lvlh) -> bool:
    """The Earth (below, filling the view's lower hemisphere out to its limb) hides the sun."""
    s = np.asarray(sun_dir_lvlh, float) / np.linalg.norm(sun_dir_lvlh)
    limb = math.asin(EARTH_RADIUS_M / (EARTH_RADIUS_M + EARTH_ALTITUDE_M))  # angular radius from nadir
    return math.acos(float(np.clip(-s[0], -1.0, 1.0))) < limb


def sun_glare_level(o: Optics, k: Intrinsics, sun_dir_lvlh) -> float:
    """Veiling glare over the frame, fraction of full scale: `o.sun_glare` with the sun in the field or at
    its edge, falling tenfold per `o.sun_glare_falloff_deg` outside; 0 where the Earth background hides the sun."""
    if o.background == "earth" and sun_hidden_by_earth(sun_dir_lvlh):
        return 0.0
    off = max(sun_offfield_deg(k, sun_dir_lvlh), 0.0)
    return float(o.sun_glare * 10.0 ** (-off / o.sun_glare_falloff_deg))


# ---- the sensor
POISSON_EXACT_BELOW_E = 1000.0
"""Shot noise is drawn exactly (Poisson) below this mean; above it as a Gaussian of the same variance (the
Poisson's skewness there is under 3 %, and one DN is 39 electrons at the default gain)."""


def expose(radiance: np.ndarray, o: Optics, rng: np.random.Generator | None) -> np.ndarray:
    """Linear radiance (.., 3) (1 = the renderer's full scale) -> uint8 frame: electrons for the exposure,
    photon shot noise, Gaussian read noise, full-well clip, gain, 8-bit ADC. Without `rng`, the noise-free
    expectation (the mean electrons, clipped and quantised).

    Draws: one standard normal per pixel (the read noise, and the shot noise of bright pixels, as one
    Gaussian of variance ``mean + read^2``), then one Poisson per pixel darker than `POISSON_EXACT_BELOW_E`
    (in the array's order), which replaces the Gaussian shot noise there."""
    mean_e = np.maximum(radiance.astype(np.float32), np.float32(0.0)) * np.float32(
        o.full_well_e * o.exposure_s / REFERENCE_EXPOSURE_S)
    if rng is None:
        e = mean_e
    else:
        z = rng.standard_normal(mean_e.shape, dtype=np.float32)
        read2 = np.float32(o.read_noise_e**2)
        e = mean_e + np.sqrt(mean_e + read2) * z
        dark = np.flatnonzero(mean_e < np.float32(POISSON_EXACT_BELOW_E))
        if dark.size:
            lam = mean_e.ravel()[dark]
            e.ravel()[dark] = rng.poisson(lam).astype(np.float32) + np.float32(o.read_noise_e) * z.ravel()[dark]
    e = np.clip(e, np.float32(0.0), np.float32(o.full_well_e))
    dn = np.floor(e * np.float32(o.gain * 255.0 / o.full_well_e) + np.float32(0.5))
    return np.clip(dn, 0, 255).astype(np.uint8)


def form_pair(
    on: np.ndarray,
    off: np.ndarray,
    coverage: np.ndarray,
    o: Optics,
    k: Intrinsics,
    origin,
    sun_dir_lvlh,
    sun_intensity: float = 0.25,
    motion_px=(0.0, 0.0),
    rng: np.random.Generator | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The camera's lights-on and lights-off frames of a rendered window.

    Parameters
    ----------
    on, off : (h, w, 3) uint8 renders (linear, 255 = full scale) of the window whose top-left full-frame pixel
        is `origin` (col, row).
    coverage : (h, w) target coverage per pixel (the background shows through 1 - coverage).
    o : the settings; k : the intrinsics; sun_dir_lvlh : (3,) toward the sun; sun_intensity : the renderer's
        sunlight (the Earth's illumination, in the renderer's units).
    motion_px : (dcol, drow) image motion during the exposure.
    rng : noise generator (draws: the lights-on frame's, then the lights-off frame's); None: noise-free.

    Returns ``(on, off)`` uint8 frames of the same shape.
    """
    shape = on.shape[:2]
    clear = (1.0 - np.asarray(coverage, np.float32))[..., None]
    scene = background_image(o, k, origin, shape, sun_dir_lvlh, sun_intensity) * clear + np.float32(
        sun_glare_level(o, k, sun_dir_lvlh))
    ker = blur_kernel(o.psf_sigma_px, motion_px if o.motion_blur else (0.0, 0.0))
    frames = []
    for img in (on, off):
        lin = img.astype(np.float32) * np.float32(1.0 / 255.0) + scene
        if o.distorted:
            lin = distort_image(lin, k, o.distortion, origin)
        frames.append(expose(apply_kernel(lin, ker), o, rng))
    return frames[0], frames[1]


def glare_saturated(off: np.ndarray) -> bool:
    """The lights-off frame is saturated (any channel at 255) over more than `GLARE_SATURATED_FRACTION` of it."""
    return bool(np.count_nonzero((off == 255).any(axis=-1)) > GLARE_SATURATED_FRACTION * off.shape[0] * off.shape[1])
