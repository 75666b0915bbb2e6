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
   noise (Poisson; exact below `POISSON_EXACT_BELOW_E`, a skew-corrected Gaussian
   above), read noise (Gaussian), saturation at the full well, then the analogue
   gain and an 8-bit ADC (rounding, clipping at 255).

Each colour channel is treated as its own pixel (no Bayer mosaic). The lights-on
and lights-off frames are two exposures of the same scene: the background and
the glare are in both and cancel in the difference, except for their shot
noise; a lights-off frame saturated over more than `GLARE_SATURATED_FRACTION`
of its window cannot be differenced and is a `Dropout.SUN_GLARE`.

Every function here is pure (arrays and a `numpy.random.Generator` in, arrays
out); the generator the sensor passes is seeded per trial and frame, and a frame
pair takes one seed from it; each pixel value's noise is a counter-based draw keyed
by that seed, its full-frame position, channel and frame (`expose`), so it depends
neither on the batch it was measured in nor on the window it was rendered in.

Speed: the per-pixel work (composing the scene, the sensor) runs in numba kernels
(`_optics_nb`) wherever numba can, each with a numpy twin here that gives the same
bits (tested); the blur and distortion are OpenCV's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

from proxops import _jit
from proxops._jit import select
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
    """The PSF convolved with the motion line (odd, centred, sums to one; read-only). The last few are kept:
    a frame pair and each of its marker windows blur with the same one."""
    d = np.asarray(motion_px, float).reshape(2)
    return _blur_kernel(float(psf_sigma_px), float(d[0]), float(d[1]))


@lru_cache(maxsize=8)
def _blur_kernel(psf_sigma_px: float, dcol_px: float, drow_px: float) -> np.ndarray:
    ker = _make_blur_kernel(psf_sigma_px, (dcol_px, drow_px))
    ker.flags.writeable = False
    return ker


def _make_blur_kernel(psf_sigma_px: float, motion_px) -> np.ndarray:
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


def _value_noise_grid(x_cols: np.ndarray, y_rows: np.ndarray, seed: int) -> np.ndarray:
    """`_value_noise` on the grid of every (x_cols[j], y_rows[i]), shape (h, w), to the same bits: the lattice
    values are hashed once per lattice point (not four times per pixel) and interpolated along x on each
    lattice row before the rows are interpolated along y, which is the order `_value_noise` adds in."""
    x0, y0 = np.floor(x_cols), np.floor(y_rows)
    fx, fy = x_cols - x0, y_rows - y0
    sx, sy = fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy)
    ix, iy = x0.astype(np.int64) + (1 << 40), y0.astype(np.int64) + (1 << 40)
    lat_x = np.arange(ix.min(), ix.max() + 2, dtype=np.int64)
    lat_y = np.arange(iy.min(), iy.max() + 2, dtype=np.int64)
    lattice = _hash2(lat_x[None, :], lat_y[:, None], seed)
    ci, ri = ix - lat_x[0], iy - lat_y[0]
    along_x = lattice[:, ci] + (lattice[:, ci + 1] - lattice[:, ci]) * sx  # (lattice rows, w)
    a, c = along_x[ri], along_x[ri + 1]
    return a + (c - a) * sy[:, None]


def earth_texture(xn: np.ndarray, yn: np.ndarray) -> np.ndarray:
    """Reflectance pattern in [0, 1] of the ground seen along normalised image rays (xn, yn): fractal value
    noise (five octaves, 20 km to 1.25 km) laid on the ground `EARTH_ALTITUDE_M` below. Given 1-D `xn` (w,)
    and `yn` (h,), the (h, w) grid of every pair (the same values, made much faster)."""
    grid = np.ndim(xn) == 1 and np.ndim(yn) == 1
    gx, gy = EARTH_ALTITUDE_M * xn / 20e3, EARTH_ALTITUDE_M * yn / 20e3
    t, amp, total = np.zeros((len(yn), len(xn)) if grid else np.shape(gx)), 1.0, 0.0
    for octave in range(5):
        if grid:
            t += amp * _value_noise_grid(gx * 2**octave, gy * 2**octave, 7 + octave)
        else:
            t += amp * _value_noise(gx * 2**octave, gy * 2**octave, 7 + octave)
        total += amp
        amp *= 0.5
    return t / total


_OCEAN_RGB = np.array([0.35, 0.55, 1.0])
_CLOUD_RGB = np.array([1.0, 1.0, 1.0])


def earth_radiance(xn: np.ndarray, yn: np.ndarray, albedo: float, sun_light: float) -> np.ndarray:
    """(.., 3) linear radiance of the Earth along rays (xn, yn), in renderer units: the renderer's Lambert model
    (reflectance x sunlight x cos of the sun's zenith angle, `sun_light`) with a reflectance averaging `albedo`,
    ocean-blue where the texture is low and white cloud where it is high. 1-D `xn` (w,) and `yn` (h,): the
    (h, w, 3) grid of every pair (`earth_texture`)."""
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
        cols, rows = np.arange(k.width_px), np.arange(k.height_px)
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
    return _sun_glare_level(o, k, tuple(float(x) for x in np.ravel(sun_dir_lvlh)))


@lru_cache(maxsize=16)
def _sun_glare_level(o: Optics, k: Intrinsics, sun_dir_lvlh: tuple) -> float:
    if o.background == "earth" and sun_hidden_by_earth(sun_dir_lvlh):
        return 0.0
    off = max(sun_offfield_deg(k, sun_dir_lvlh), 0.0)
    return float(o.sun_glare * 10.0 ** (-off / o.sun_glare_falloff_deg))


# ---- the sensor
POISSON_EXACT_BELOW_E = 20.0
"""Shot noise is drawn exactly (Poisson, by inversion) below this mean, in electrons; at and above it from
the skew-corrected Gaussian of the same mean and variance (`expose`), rounded to whole electrons. That
approximation's total-variation distance from the Poisson is under 7e-4 at 20 e- and falls as 1/mean, and
every quantile is within one electron of the Poisson's (tested): far below one DN (39 e- at the default
gain, 2.4 e- at the paper profile's)."""

_MAX_POISSON_K = 200.0
"""Safety stop of the Poisson inversion (a mean under 20 e- never gets near it)."""

# Every constant the noise kernels use, passed to the numba kernels as one array (`_optics_nb`'s module doc).
# Normal quantiles: Acklam's rational approximation of the inverse normal CDF (relative error under 1.2e-9);
# its tails need a logarithm, and the Poisson inversion exp(-mean): both are written here with arithmetic only
# (frexp/ldexp and polynomials), so that numpy and numba give the same bits on every machine (their own
# vectorised log and exp differ from the C library's in the last bit on some).
_ACKLAM_A = (-3.969683028665376e+01, 2.209460984245205e+02, -2.759285104469687e+02, 1.383577518672690e+02,
             -3.066479806614716e+01, 2.506628277459239e+00)
_ACKLAM_B = (-5.447609879822406e+01, 1.615858368580409e+02, -1.556989798598866e+02, 6.680131188771972e+01,
             -1.328068155288572e+01)
_ACKLAM_C = (-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e+00, -2.549732539343734e+00,
             4.374664141464968e+00, 2.938163982698783e+00)
_ACKLAM_D = (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e+00, 3.754408661907416e+00)
_INV_K = 51
"""Offset in `_NOISE_COEF` of 1/k, k = 0..200 (k = 0 unused) for the Poisson inversion."""
_POW2 = _INV_K + 201
"""Offset in `_NOISE_COEF` of 2^-n, n = 0..63 (exact)."""
_NOISE_COEF = np.array(
    [math.sqrt(0.5), math.log(2.0)]  # 0, 1
    + [1.0 / (2 * i + 1) for i in range(7)]  # 2..8: log(m) = 2 s (1 + s^2/3 + s^4/5 + ...), s = (m-1)/(m+1)
    + [1.0 / math.log(2.0), 6.93147180369123816490e-01, 1.90821492927058770002e-10]  # 9..11: 1/ln2, ln2 hi, lo
    + [1.0 / math.factorial(i) for i in range(11)] + [0.0, 0.0]  # 12..24: exp(r), |r| <= ln2 / 2, degree 10
    + list(_ACKLAM_A) + list(_ACKLAM_B) + list(_ACKLAM_C) + list(_ACKLAM_D)  # 25..45
    + [0.02425, POISSON_EXACT_BELOW_E, 1.0 / 6.0, 2.0**-32, _MAX_POISSON_K]  # 46..50
    + [0.0] + [1.0 / k for k in range(1, 201)]  # _INV_K + k
    + [2.0**-n for n in range(64)],  # _POW2 + n
    np.float64)
_NOISE_COEF.flags.writeable = False
_C = _NOISE_COEF

def _mix(z: np.ndarray) -> np.ndarray:
    """SplitMix64's finaliser (Stafford's mix 13) of uint64 values."""
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


def noise_keys(seed: int) -> np.ndarray:
    """The four 32-bit keys (as uint64) of a frame pair's noise, from the seed drawn for it (SplitMix64;
    the last few kept, shared: both frames and every marker window of a pair use them; not to be written)."""
    return _noise_keys(int(seed))


@lru_cache(maxsize=8)
def _noise_keys(seed: int) -> np.ndarray:
    s = np.array([seed], np.uint64)
    m1, m2 = _mix(s)[0], _mix(s ^ np.uint64(0xD1B54A32D192ED03))[0]
    low = np.uint64(0xFFFFFFFF)
    return np.array([m1 & low, m1 >> np.uint64(32), m2 & low, m2 >> np.uint64(32)], np.uint64)


_LOW32 = np.uint64(0xFFFFFFFF)


def _h32(x: np.ndarray) -> np.ndarray:
    """Wellons' "lowbias32" integer hash of 32-bit values held in uint64."""
    x = x ^ (x >> np.uint64(16))
    x = (x * np.uint64(0x7FEB352D)) & _LOW32
    x = x ^ (x >> np.uint64(15))
    x = (x * np.uint64(0x846CA68B)) & _LOW32
    return x ^ (x >> np.uint64(16))


def noise_counters(rows, cols, channels, frame: int) -> np.ndarray:
    """The counter (uint64, under 2^32 for frames up to 8192 px wide) of full-frame pixel values (broadcast
    `rows`, `cols`, `channels`) in frame `frame` (0 lights-on, 1 lights-off):
    ``((row * 8192 + col) * 3 + channel) * 2 + frame``."""
    rows, cols, channels = (np.asarray(v, np.int64) for v in (rows, cols, channels))
    return (((rows * 8192 + cols) * 3 + channels).astype(np.uint64) << np.uint64(1)) | np.uint64(frame)


def noise_hash(counter: np.ndarray, key_a, key_b) -> np.ndarray:
    """32-bit draws (uint64) of `counter` under two keys: ``h(h(counter ^ key_a) + key_b)`` (`_h32`), one
    Feistel-free keyed permutation of the 32-bit counters per key pair."""
    return _h32((_h32(counter ^ key_a) + key_b) & _LOW32)


def _log_numpy(x: np.ndarray) -> np.ndarray:
    """Natural log of positive finite values, arithmetic only (see `_NOISE_COEF`); error ~1e-16 relative."""
    m, e = np.frexp(x)
    low = m < _C[0]
    m = np.where(low, m * 2.0, m)
    e = np.where(low, e - 1, e)
    s = (m - 1.0) / (m + 1.0)
    s2 = s * s
    t = np.full_like(s, _C[8])
    for i in range(7, 1, -1):
        t = t * s2 + _C[i]
    return e * _C[1] + (2.0 * s) * t


def _exp_neg_numpy(lam: np.ndarray) -> np.ndarray:
    """exp(-lam) for 0 <= lam < 40, arithmetic only: Cody-Waite reduction to |r| <= ln2 / 2 and a degree-10
    Taylor polynomial (relative error ~3e-13; Estrin's scheme, a short dependency chain), times an exact
    power of two."""
    c = _C
    x = -lam
    n = np.floor(x * c[9] + 0.5)
    r = (x - n * c[10]) - n * c[11]
    r2 = r * r
    r4 = r2 * r2
    s0 = (c[12] + c[13] * r) + (c[14] + c[15] * r) * r2
    s1 = (c[16] + c[17] * r) + (c[18] + c[19] * r) * r2
    s2 = (c[20] + c[21] * r) + c[22] * r2
    return ((s0 + s1 * r4) + s2 * (r4 * r4)) * c[_POW2 + (-n).astype(np.int64)]


def _z32_numpy(u_bits: np.ndarray, c32: np.ndarray) -> np.ndarray:
    """float32 standard normal quantiles of 32-bit draws: Acklam's central branch in float32 from the top
    24 bits, the tails (|u - 1/2| > 0.47575) in float64 from all 32 (`_ppnd_numpy`)."""
    half, one = np.float32(0.5), np.float32(1.0)
    u = ((u_bits >> np.uint64(8)).astype(np.int32).astype(np.float32) + half) * c32[0]
    q = u - half
    r = q * q
    a, b = c32[4:10], c32[10:15]
    z = ((((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5]) * q
         / (((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + one))
    tail = np.abs(q) > c32[15]
    if tail.any():
        z[tail] = _ppnd_numpy((u_bits[tail].astype(np.int64).astype(np.float64) + 0.5) * _C[49]).astype(np.float32)
    return z


def _ppnd_numpy(p: np.ndarray) -> np.ndarray:
    """Standard normal quantiles of p in (0, 1) (Acklam's approximation; see `_NOISE_COEF`)."""
    a, b, c, d = (_C[i:i + n] for i, n in ((25, 6), (31, 5), (36, 6), (42, 4)))
    q = p - 0.5
    r = q * q
    out = ((((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5]) * q
           / (((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1.0))
    lo, hi = p < _C[46], p > 1.0 - _C[46]
    for mask, sign in ((lo, 1.0), (hi, -1.0)):
        if mask.any():
            pt = p[mask] if sign > 0 else 1.0 - p[mask]
            qt = np.sqrt(-2.0 * _log_numpy(pt))
            tail = ((((((c[0] * qt + c[1]) * qt + c[2]) * qt + c[3]) * qt + c[4]) * qt + c[5])
                    / ((((d[0] * qt + d[1]) * qt + d[2]) * qt + d[3]) * qt + 1.0))
            out[mask] = tail if sign > 0 else -tail
    return out


def _poisson_inversion_numpy(lam: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Poisson(lam) counts (float64) from uniforms u: the smallest k whose CDF reaches u (sequential search)."""
    p = _exp_neg_numpy(lam)
    cdf = p.copy()
    k = np.zeros_like(lam)
    active = np.flatnonzero(u > cdf)
    while active.size:
        k[active] = k[active] + 1.0
        p[active] = (p[active] * lam[active]) * _C[_INV_K + k[active].astype(np.int64)]
        cdf[active] = cdf[active] + p[active]
        active = active[(u[active] > cdf[active]) & (k[active] < _C[50])]
    return k


def _bright_e(lam, z, read2, sixth, one, three_halves, small_e):
    """The skew-corrected Gaussian's electrons of mean `lam` at the standard normal quantile `z` (float32)."""
    lam_g = np.maximum(lam, small_e)  # below it the value is redone: keep s > 0
    s = np.sqrt(lam_g + read2)
    g = (lam_g * sixth) / ((s * s) * s)
    g2 = g * g
    return lam + s * ((z + g * (z * z - one)) * ((one - g2) + (three_halves * g2) * g2))


def _expose_numpy(lin, scale_e, full_well_e, dn_per_e, read_e, keys, row0, col0, frame, noisy, c, c32, out):
    """`_optics_nb.expose`'s numpy twin (same arguments, same bits): see `expose`."""
    h, w = lin.shape[:2]
    zero, half, one, top = np.float32(0.0), np.float32(0.5), np.float32(1.0), np.float32(255.0)
    inv24, read2, sixth, three_halves = c32[0], c32[1], c32[2], c32[3]
    a, b = c32[4:10], c32[10:15]
    q_tail, small_e = c32[15], c32[16]
    lam = (np.maximum(lin, zero) * scale_e).reshape(h, 3 * w)
    if noisy:
        base = (((np.arange(h, dtype=np.int64) + row0) * 8192 + col0) * 3).astype(np.uint64)
        counter = ((base[:, None] + np.arange(3 * w, dtype=np.uint64)[None, :]) << np.uint64(1)) | np.uint64(frame)
        h1 = noise_hash(counter, keys[0], keys[1])
        u = ((h1 >> np.uint64(8)).astype(np.int32).astype(np.float32) + half) * inv24
        q = u - half
        r = q * q
        z = ((((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5]) * q
             / (((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + one))
        e = _bright_e(lam, z, read2, sixth, one, three_halves, small_e)
        redo = np.flatnonzero((np.abs(q) > q_tail) | (lam < small_e))
        if redo.size:
            e = e.ravel()
            lam_r, h1_r = lam.ravel()[redo], h1.ravel()[redo]
            u_shot = (h1_r.astype(np.int64).astype(np.float64) + 0.5) * c[49]
            dark = lam_r < small_e
            lam64 = lam_r[dark].astype(np.float64)
            shot = np.zeros_like(lam64)
            lit = lam64 > 0.0
            shot[lit] = _poisson_inversion_numpy(lam64[lit], u_shot[dark][lit])
            h2 = noise_hash(counter.ravel()[redo][dark], keys[2], keys[3])
            redone = np.empty(redo.size, np.float32)
            redone[dark] = shot.astype(np.float32) + c32[17] * _z32_numpy(h2, c32)
            tail = ~dark
            redone[tail] = _bright_e(lam_r[tail], _ppnd_numpy(u_shot[tail]).astype(np.float32), read2, sixth, one,
                                     three_halves, small_e)
            e[redo] = redone
            e = e.reshape(h, 3 * w)
    else:
        e = lam
    e = np.minimum(np.maximum(e, zero), full_well_e)
    dn = np.minimum(np.maximum(np.floor(e * dn_per_e + half), zero), top)
    out[...] = dn.astype(np.uint8).reshape(out.shape)


def _compose_numpy(img, coverage, background, has_background, glare, out):
    """`_optics_nb.compose`'s numpy twin: out = img / 255 + background * (1 - coverage) + glare (float32)."""
    clear = (np.float32(1.0) - coverage)[..., None]
    scene = (background if has_background else np.float32(0.0)) * clear + glare
    out[...] = img.astype(np.float32) * np.float32(1.0 / 255.0) + scene


def _make_numba():
    from proxops.truth.camera import _optics_nb

    return _optics_nb


_expose_kernel = select(_expose_numpy, lambda: _make_numba().expose)
_compose_kernel = select(_compose_numpy, lambda: _make_numba().compose)


def _impl(kernel):
    """The compiled kernel wherever numba can run, else the numpy twin (same bits). An image is many thousands
    of pixels, so loading numba (~0.4 s once per process) pays from the first frames; ``PROXOPS_NUMBA=0``
    runs the numpy twins."""
    if _jit.mode() == "0":
        return kernel.plain_impl
    return kernel.numba_impl() or kernel.plain_impl


def draw_noise_seed(rng: np.random.Generator) -> int:
    """The one draw a frame pair takes from its generator: the 64-bit seed of its counter-based noise."""
    return int(rng.integers(0, 2**63, dtype=np.int64))


@lru_cache(maxsize=8)
def _sensor_constants32(read_noise_e: float) -> np.ndarray:
    """The expose kernels' float32 constants for a read noise (shared, not to be written)."""
    return np.array([2.0**-24, read_noise_e**2, 1.0 / 6.0, 1.5, *_ACKLAM_A, *_ACKLAM_B, 0.5 - 0.02425,
                     POISSON_EXACT_BELOW_E, read_noise_e], np.float32)


def _expose_args(lin: np.ndarray, o: Optics, seed: int | None, origin, frame: int) -> tuple:
    """The arguments of the expose kernels (both twins) before `out`."""
    if seed is not None and int(origin[0]) + lin.shape[1] > 8192:
        raise ValueError("the noise counters cover frames up to 8192 pixels wide")
    keys = noise_keys(seed) if seed is not None else np.zeros(4, np.uint64)
    c32 = _sensor_constants32(float(o.read_noise_e))
    return (lin, np.float32(o.full_well_e * o.exposure_s / REFERENCE_EXPOSURE_S), np.float32(o.full_well_e),
            np.float32(o.gain * 255.0 / o.full_well_e), float(o.read_noise_e), keys, int(origin[1]),
            int(origin[0]), int(frame), seed is not None, _NOISE_COEF, c32)


def expose(radiance: np.ndarray, o: Optics, rng: np.random.Generator | None, origin=(0, 0), frame: int = 0,
           seed: int | None = None) -> np.ndarray:
    """Linear radiance (h, w, 3) (1 = the renderer's full scale) -> uint8 frame: electrons for the exposure,
    photon shot noise, Gaussian read noise, full-well clip, gain, 8-bit ADC. Without `rng` (and `seed`), the
    noise-free expectation (the mean electrons, clipped and quantised).

    Noise: each pixel and channel draws a shot-noise and a read-noise uniform from a counter-based generator
    keyed by the frame pair's seed (one draw from `rng`, `draw_noise_seed`, or `seed` itself), its full-frame
    position (`origin` is the window's top-left (col, row)), channel and `frame` (0 lights-on, 1 lights-off)
    (`noise_uniforms`); `sensor_electrons` makes the electrons of them: exact Poisson shot noise plus Gaussian
    read noise below `POISSON_EXACT_BELOW_E`, the skew-corrected Gaussian of the same mean, variance and
    skewness above.
    A pixel's value does not depend on the window or batch it is exposed in."""
    lin = np.ascontiguousarray(radiance, np.float32)
    if lin.ndim != 3 or lin.shape[2] != 3:
        raise ValueError(f"radiance must have shape (h, w, 3), got {lin.shape}")
    if seed is None and rng is not None:
        seed = draw_noise_seed(rng)
    out = np.empty(lin.shape, np.uint8)
    _impl(_expose_kernel)(*_expose_args(lin, o, seed, origin, frame), out)
    return out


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
    seed: int | None = None,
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
    rng : noise generator: one draw, the seed of both frames' counter-based noise (`expose`); None: noise-free.
    seed : that seed itself, in place of `rng` (the windows of one frame pair share it: each pixel's noise is
        keyed by the seed and its full-frame position, so a window's pixels equal those of any larger window).

    Returns ``(on, off)`` uint8 frames of the same shape.
    """
    h, w = on.shape[:2]
    cov = np.ascontiguousarray(coverage, np.float32)
    if cov.shape != (h, w) or on.shape != (h, w, 3) or off.shape != (h, w, 3):
        raise ValueError(f"on, off must be (h, w, 3) and coverage (h, w); got {on.shape}, {off.shape}, {cov.shape}")
    bg = background_image(o, k, origin, (h, w), sun_dir_lvlh, sun_intensity)
    glare = np.float32(sun_glare_level(o, k, sun_dir_lvlh))
    ker = blur_kernel(o.psf_sigma_px, motion_px if o.motion_blur else (0.0, 0.0))
    if seed is None and rng is not None:
        seed = draw_noise_seed(rng)  # one draw per frame pair; the frame index tells them apart
    compose = _impl(_compose_kernel)
    frames = []
    for frame, img in enumerate((on, off)):
        lin = np.empty((h, w, 3), np.float32)
        compose(np.ascontiguousarray(img, np.uint8), cov, bg, o.background != "black", glare, lin)
        if o.distorted:
            lin = distort_image(lin, k, o.distortion, origin)
        frames.append(expose(apply_kernel(lin, ker), o, None, origin, frame, seed))
    return frames[0], frames[1]


def glare_saturated(off: np.ndarray) -> bool:
    """The lights-off frame is saturated (any channel at 255) over more than `GLARE_SATURATED_FRACTION` of it."""
    saturated = (off[..., 0] == 255) | (off[..., 1] == 255) | (off[..., 2] == 255)  # numpy's any(axis=-1) is slow
    return bool(np.count_nonzero(saturated) > GLARE_SATURATED_FRACTION * off.shape[0] * off.shape[1])


def blur_half_px(o: Optics, motion_px=(0.0, 0.0)) -> int:
    """Half-size (px) of the blur kernel `form_pair` applies: how far a pixel's formed value reaches from the
    pixels it is computed from (0 with the image formation off)."""
    if not o.enabled:
        return 0
    return blur_kernel(o.psf_sigma_px, motion_px if o.motion_blur else (0.0, 0.0)).shape[0] // 2


NOISE_Z_BOUND = 6.5
"""No normal quantile the sensor noise draws exceeds this in magnitude: the central branch takes 24-bit uniforms
(|z| under 2), the tails 32-bit ones, whose most extreme, (0.5 / 2^32), has |z| = 6.47."""


def lights_off_max_dn(o: Optics, k: Intrinsics, off_radiance_max: float, sun_dir_lvlh, sun_intensity: float = 0.25) -> int:
    """An upper bound on any pixel value (DN) of a lights-off frame, whatever the pose, window and noise.

    The render is at most `off_radiance_max` (1 = full scale), the background at most its brightest
    pixel and the glare its level; the blur (a non-negative kernel summing to one) does not raise the
    maximum; the noise adds at most ``NOISE_Z_BOUND`` standard deviations plus the skew term above
    `POISSON_EXACT_BELOW_E`, and below it an exact Poisson count under `_MAX_POISSON_K`; the full well clips.
    With the image formation off, the render itself (255 at most)."""
    if not o.enabled:
        return int(math.ceil(255 * min(float(off_radiance_max), 1.0)))
    bg = 0.0
    if o.background != "black":
        full = background_image(o, k, (0, 0), (k.height_px, k.width_px), sun_dir_lvlh, sun_intensity)
        bg = float(full.max())
    lin = (min(float(off_radiance_max), 1.0) + bg + sun_glare_level(o, k, sun_dir_lvlh)) * (1.0 + 1e-5)
    lam = lin * o.full_well_e * o.exposure_s / REFERENCE_EXPOSURE_S
    z = NOISE_Z_BOUND
    skew = 1.0 / (6.0 * math.sqrt(POISSON_EXACT_BELOW_E))  # g = lam / (6 s^3) at most, at the smallest mean
    bright = lam + math.sqrt(lam + o.read_noise_e**2) * (z + skew * z * z)
    dark = _MAX_POISSON_K + z * o.read_noise_e
    e = min(max(bright, dark), o.full_well_e)
    return int(min(math.floor(e * o.gain * 255.0 / o.full_well_e + 0.5), 255))


def lights_off_can_saturate(o: Optics, k: Intrinsics, off_radiance_max: float, sun_dir_lvlh,
                            sun_intensity: float = 0.25) -> bool:
    """Whether any pixel value of a lights-off frame could reach 255 (`glare_saturated`'s test): False means
    none can, whatever the pose, the window and the noise (`lights_off_max_dn`)."""
    return o.enabled and lights_off_max_dn(o, k, off_radiance_max, sun_dir_lvlh, sun_intensity) >= 255
