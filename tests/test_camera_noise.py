"""The camera's image formation (`proxops.truth.camera.optics`) and its calibrated stated covariance.

Why these hold:
- the sensor model is counting statistics: electrons are Poisson with the mean the light and
  exposure give, plus Gaussian read noise, clipped at the full well, then scaled by the gain and
  rounded by an 8-bit ADC; so a flat field's mean and variance in DN follow in closed form;
- a line kernel spreads a point evenly along the image motion, and the motion of a point seen
  from a camera translating sideways is f v T / z exactly (a pinhole at fixed depth is linear);
- OpenCV's distortion model is invertible on the field of view: distorting then undistorting a
  point returns it, and the sensor that undistorts its centroids measures as well through a
  distorting lens as without one;
- the background is in both the lights-on and the lights-off frame and cancels in the difference;
- noise draws come from a generator seeded by the trial's key and the frame, so a trial measured
  alone and in a batch sees the same pixels.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from egl_helpers import renderer_or_skip
from proxops import profiles
from proxops.cli import app
from proxops.rng import Stream, trial_keys
from proxops.sim import RunConfig, simulate
from proxops.truth.camera import covariance
from proxops.truth.camera.detect import detect_markers
from proxops.truth.camera.geometry import Intrinsics
from proxops.truth.camera.optics import (
    Optics,
    distort_image,
    distort_points,
    expose,
    form_pair,
    image_motion_px,
    line_kernel,
    read_distortion_file,
    sun_glare_level,
    sun_offfield_deg,
    undistort_points,
)
from proxops.truth.camera.sensor import CameraOptions, CameraSensor
from proxops.truth.sensors import Dropout

K = Intrinsics()
ON = Optics(enabled=True)
PLANE_X_M = 0.128  # the marker plane (the port plate's face is 0.127 m; markers stand 1 mm proud)


def flat(output: str) -> str:
    return " ".join(output.translate({ord(c): " " for c in "│╭╮╰╯─"}).split())


@pytest.fixture(scope="module")
def gl():
    renderer_or_skip()


def _sensor(**optics) -> CameraSensor:
    return CameraSensor(CameraOptions(optics=replace(ON, **optics)))


# ---- the sensor: counting statistics
@pytest.mark.parametrize("read_noise_e", [0.0, 20.0])
@pytest.mark.parametrize("radiance, gain", [(0.05, 5.0), (0.5, 1.0)])  # 500 e-, 5000 e- (the skew-corrected Gaussian)
def test_a_flat_fields_mean_and_variance_follow_shot_and_read_noise(read_noise_e, radiance, gain):
    o = replace(ON, read_noise_e=read_noise_e, gain=gain)
    mean_e = radiance * o.full_well_e  # in the reference exposure, full scale fills the well
    dn = expose(np.full((300, 300, 3), radiance), o, np.random.default_rng(1)).astype(float)
    per_e = o.gain * 255.0 / o.full_well_e
    assert dn.mean() == pytest.approx(mean_e * per_e, rel=2e-3)
    want_var = (mean_e + read_noise_e**2) * per_e**2 + 1.0 / 12.0  # Poisson + read, then rounding
    assert dn.var() == pytest.approx(want_var, rel=0.03)


ONE_DN_PER_E = replace(ON, gain=ON.full_well_e / 255.0)
"""A gain of one DN per electron: the ADC's output is the electron count itself (up to 255)."""


def _counts(mean_e: float, o: Optics, seed: int = 11, shape=(240, 250)) -> np.ndarray:
    dn = expose(np.full((*shape, 3), mean_e / o.full_well_e, np.float32), o, np.random.default_rng(seed))
    assert np.float32(o.gain * 255.0 / o.full_well_e) == 1.0
    return dn.ravel().astype(np.int64)


def _chi2_pvalue(counts: np.ndarray, pmf: np.ndarray) -> float:
    """Pearson's chi-square p-value of integer `counts` against `pmf` (over 0..len-1, the rest lumped into
    the last bin), merging tail bins until each expects at least 20."""
    from scipy import stats

    n = counts.size
    observed = np.bincount(np.minimum(counts, len(pmf) - 1), minlength=len(pmf)).astype(float)
    expected = np.append(pmf[:-1], 1.0 - pmf[:-1].sum()) * n
    obs, exp, acc_o, acc_e = [], [], 0.0, 0.0
    for o_, e_ in zip(observed, expected):
        acc_o, acc_e = acc_o + o_, acc_e + e_
        if acc_e >= 20.0:
            obs.append(acc_o)
            exp.append(acc_e)
            acc_o = acc_e = 0.0
    obs[-1] += acc_o
    exp[-1] += acc_e
    return float(stats.chisquare(obs, exp).pvalue)


@pytest.mark.parametrize("mean_e", [0.3, 2.5, 8.0, 17.0])
def test_shot_noise_at_small_means_is_poisson(mean_e):
    """Below `POISSON_EXACT_BELOW_E` the electrons are an exact Poisson draw: without read noise and at one DN
    per electron, the counts pass a chi-square test against the Poisson pmf that the Gaussian of the same
    mean and variance (rounded to whole electrons) and a Poisson of a 5 % larger mean both fail."""
    from scipy import stats

    from proxops.truth.camera.optics import POISSON_EXACT_BELOW_E

    assert mean_e < POISSON_EXACT_BELOW_E
    counts = _counts(mean_e, replace(ONE_DN_PER_E, read_noise_e=0.0))
    k = np.arange(int(mean_e + 12 * np.sqrt(mean_e) + 12))
    assert _chi2_pvalue(counts, stats.poisson.pmf(k, mean_e)) > 1e-3
    gauss = np.diff(stats.norm.cdf(np.append(k - 0.5, k[-1] + 0.5), mean_e, np.sqrt(mean_e)))
    gauss[0] += stats.norm.cdf(-0.5, mean_e, np.sqrt(mean_e))  # negative draws clip to zero electrons
    assert _chi2_pvalue(counts, gauss) < 1e-6
    if mean_e > 1.0:  # at 0.3 e- a 5 % shift is within what 180,000 draws can resolve
        assert _chi2_pvalue(counts, stats.poisson.pmf(k, 1.05 * mean_e)) < 1e-6


def _poisson_plus_read_pmf(mean_e: float, read_e: float, k: np.ndarray) -> np.ndarray:
    """Exact pmf of round(Poisson(mean) + N(0, read^2)) clipped at zero, at integers k (the ADC at one DN/e)."""
    from scipy import stats

    n = np.arange(int(mean_e + 15 * np.sqrt(mean_e) + 30))
    pois = stats.poisson.pmf(n, mean_e)
    upper = stats.norm.cdf((k[:, None] + 0.5 - n[None, :]) / read_e)
    lower = np.where(k[:, None] == 0, 0.0, stats.norm.cdf((k[:, None] - 0.5 - n[None, :]) / read_e))
    return ((upper - lower) * pois[None, :]).sum(axis=1)


@pytest.mark.parametrize("mean_e", [20.0, 45.0, 150.0])
def test_above_the_threshold_the_skew_corrected_gaussian_matches_poisson_plus_read_noise(mean_e):
    """At and above `POISSON_EXACT_BELOW_E` one skew-corrected Gaussian stands for shot plus read noise: its
    counts (one DN per electron, 3 e- read noise) pass a chi-square test against the exact distribution of
    Poisson plus Gaussian read noise; mean, variance and skewness are the theory's."""
    from scipy import stats

    o = ONE_DN_PER_E
    counts = _counts(mean_e, o, seed=5)
    k = np.arange(int(mean_e + 12 * np.sqrt(mean_e) + 20))
    assert _chi2_pvalue(counts, _poisson_plus_read_pmf(mean_e, o.read_noise_e, k)) > 1e-3
    var_e = mean_e + o.read_noise_e**2
    n = counts.size
    assert counts.mean() == pytest.approx(mean_e, abs=4 * np.sqrt(var_e / n))
    assert counts.var() == pytest.approx(var_e + 1 / 12, rel=4 * np.sqrt(2 / n))  # + the ADC's rounding
    skew = mean_e / var_e**1.5  # the third cumulant is the Poisson's (mean); the read noise adds none
    assert stats.skew(counts) == pytest.approx(skew, abs=4 * np.sqrt(6 / n))
    assert stats.skew(counts) > 0.5 * skew  # a plain Gaussian (skewness 0) fails this at these means


def _cornish_fisher_cdf(x, mean_e, read_e):
    """CDF of ``m + s (z + g (z^2 - 1)) c`` (the approximation `expose` documents), by solving for z."""
    from scipy import stats

    s = np.sqrt(mean_e + read_e**2)
    g = mean_e / (6 * s**3)
    c = 1 - g * g + 1.5 * g**4
    w = (np.asarray(x, float) - mean_e) / (s * c)
    disc = 1 + 4 * g * (g + w)
    z = np.where(disc > 0, (-1 + np.sqrt(np.maximum(disc, 0))) / (2 * g), -np.inf)
    return stats.norm.cdf(z)


@pytest.mark.slow
@pytest.mark.parametrize("read_e", [0.0, 3.0])
def test_the_gaussian_approximations_quantiles_are_within_an_electron_of_the_exact(read_e):
    """The documented bound on the approximation above the threshold: every quantile (1e-5 to 1 - 1e-5) lies
    within one electron of the exact Poisson-plus-read-noise distribution's, far below one DN (39 e- at the
    default gain, 2.4 e- at the paper profile's); the unskewed Gaussian misses by several electrons."""
    from scipy import stats

    from proxops.truth.camera.optics import POISSON_EXACT_BELOW_E

    qs = np.linspace(1e-5, 1 - 1e-5, 2001)
    for mean_e in (POISSON_EXACT_BELOW_E, 50.0, 700.0, 5000.0):
        s = np.sqrt(mean_e + read_e**2)
        x = np.linspace(mean_e - 7 * s, mean_e + 8 * s, 6001)
        n = np.arange(int(mean_e + 30 * np.sqrt(mean_e) + 60))
        pois = stats.poisson.pmf(n, mean_e)
        if read_e > 0:
            exact = (pois[None, :] * stats.norm.cdf((x[:, None] - n[None, :]) / read_e)).sum(axis=1)
        else:
            exact = np.cumsum(pois)[np.clip(np.floor(x).astype(int), 0, n[-1])] * (x >= 0)
        q_exact = x[np.minimum(np.searchsorted(exact, qs), x.size - 1)]
        q_cf = np.interp(qs, _cornish_fisher_cdf(x, mean_e, read_e), x)
        assert np.abs(q_cf - q_exact).max() < 1.0, mean_e
        q_plain = np.interp(qs, stats.norm.cdf(x, mean_e, s), x)
        assert np.abs(q_plain - q_exact).max() > 1.5, mean_e


def test_a_pixels_noise_depends_on_its_full_frame_position_seed_and_frame_only():
    """Counter-based noise: a window exposed at its full-frame origin gets exactly the pixels the whole
    frame gets there; the lights-off frame and another seed draw afresh."""
    rng = np.random.default_rng(2)
    lin = rng.uniform(0.0, 0.8, (90, 120, 3)).astype(np.float32)
    lin[:30, :40] *= 1e-3  # dark values: the exact Poisson branch
    whole = expose(lin, ON, None, (0, 0), 0, seed=99)
    part = expose(lin[20:70, 30:100], ON, None, (30, 20), 0, seed=99)
    np.testing.assert_array_equal(part, whole[20:70, 30:100])
    assert np.mean(expose(lin, ON, None, (0, 0), 1, seed=99) != whole) > 0.3
    assert np.mean(expose(lin, ON, None, (0, 0), 0, seed=100) != whole) > 0.3
    # the generator form: one draw from it, so the same generator state gives the same frame
    np.testing.assert_array_equal(expose(lin, ON, np.random.default_rng(4)), expose(lin, ON, np.random.default_rng(4)))


def test_the_compiled_sensor_kernels_give_the_numpy_twins_bits():
    pytest.importorskip("numba")
    from proxops.truth.camera import optics

    rng = np.random.default_rng(8)
    lin = (rng.uniform(0.0, 1.0, (70, 90, 3)) ** 3).astype(np.float32)
    lin[:20] *= 3e-3  # 0 to 30 e-: the Poisson inversion and the threshold
    lin[20:25] = 0.0
    lin[25:30] = 1.7  # past the full well
    lin[30:32] = -0.1  # negative light clips to zero
    for o in (ON, replace(ON, read_noise_e=0.0), profiles.PAPER.sensor("camera").options.optics):
        for seed, origin, frame in ((7, (0, 0), 0), (2**63 - 5, (1500, 800), 1), (None, (3, 4), 0)):
            args = optics._expose_args(lin, o, seed, origin, frame)
            a, b = np.empty(lin.shape, np.uint8), np.empty(lin.shape, np.uint8)
            optics._expose_kernel.numba_impl()(*args, a)
            optics._expose_kernel.plain_impl(*args, b)
            np.testing.assert_array_equal(a, b)
    img = rng.integers(0, 256, (40, 50, 3), dtype=np.uint8)
    cov = rng.uniform(0.0, 1.0, (40, 50)).astype(np.float32)
    bg = rng.uniform(0.0, 0.2, (60, 80, 3)).astype(np.float32)[10:50, 5:55]  # a window of the frame's background
    for has_bg in (True, False):
        a, b = np.empty((40, 50, 3), np.float32), np.empty((40, 50, 3), np.float32)
        optics._compose_kernel.numba_impl()(img, cov, bg, has_bg, np.float32(0.013), a)
        optics._compose_kernel.plain_impl(img, cov, bg, has_bg, np.float32(0.013), b)
        np.testing.assert_array_equal(a.view(np.uint32), b.view(np.uint32))


def test_the_earth_backgrounds_grid_is_the_per_pixel_texture_to_the_bit():
    from proxops.truth.camera.optics import earth_radiance

    cols, rows = np.arange(300.0, 520.0), np.arange(100.0, 230.0)
    xn, yn = (cols - K.cx_px) / K.fx_px, (rows - K.cy_px) / K.fy_px
    grid = earth_radiance(xn, yn, 0.3, 0.2)
    per_pixel = earth_radiance(*np.meshgrid(xn, yn), 0.3, 0.2)
    assert grid.shape == (130, 220, 3)
    np.testing.assert_array_equal(grid, per_pixel)


def test_exposure_scales_the_light_and_the_full_well_clips_before_the_adc():
    img = np.full((50, 50, 3), 0.2)
    base = expose(img, ON, None)
    assert np.all(base == 51)  # 0.2 x 255
    assert np.all(expose(img, replace(ON, exposure_s=2 * ON.exposure_s), None) == 102)
    # three times full scale at a gain of 0.4: the electrons stop at the full well (102 DN), not at 255
    sat = expose(np.full((50, 50, 3), 3.0), replace(ON, gain=0.4), np.random.default_rng(0))
    assert np.all(sat == 102)
    assert np.all(expose(np.full((5, 5, 3), 3.0), ON, np.random.default_rng(0)) == 255)


def test_without_blur_background_or_noise_the_renders_pass_unchanged():
    rng = np.random.default_rng(3)
    on = rng.integers(0, 256, (20, 30, 3), dtype=np.uint8)
    off = rng.integers(0, 256, (20, 30, 3), dtype=np.uint8)
    o = replace(ON, psf_sigma_px=0.0, background="black")
    a, b = form_pair(on, off, np.ones((20, 30), np.float32), o, K, (0, 0), (0.3, 0.6, 0.75))
    np.testing.assert_array_equal(a, on)
    np.testing.assert_array_equal(b, off)


# ---- blur
def test_the_line_kernel_spreads_a_point_evenly_along_the_motion():
    assert line_kernel((0.0, 0.0)).tolist() == [[0, 0, 0], [0, 1, 0], [0, 0, 0]]
    ker = line_kernel((6.0, 0.0))
    h = ker.shape[0] // 2
    cols = np.arange(ker.shape[1]) - h
    assert ker.sum() == pytest.approx(1.0, abs=1e-12)
    assert np.count_nonzero(ker.sum(axis=1)) == 1  # all in the centre row
    assert (ker.sum(axis=0) * cols).sum() == pytest.approx(0.0, abs=1e-12)  # centred: mid-exposure position
    var = (ker.sum(axis=0) * cols**2).sum()
    assert 3.0 <= var <= 3.0 + 0.25  # uniform over 6 px: L^2 / 12, plus at most the splat's quarter pixel


def test_motion_blur_smears_a_point_over_the_image_motion():
    on = np.zeros((21, 41, 3), np.uint8)
    on[10, 20] = 255
    o = replace(ON, psf_sigma_px=0.0, background="black")
    a, _ = form_pair(on, on, np.zeros((21, 41), np.float32), o, K, (0, 0), (0.3, 0.6, 0.75), motion_px=(8.0, 0.0))
    lit = np.argwhere(a[..., 0] > 0)
    assert set(lit[:, 0]) == {10} and lit[:, 1].min() == 16 and lit[:, 1].max() == 24


def test_the_image_motion_of_a_sideways_translation_is_f_v_t_over_z():
    r, v, t = np.array([2.5, 0.1, -0.2]), np.array([0.0, 0.05, 0.0]), 0.01
    point = np.array([PLANE_X_M, 0.0, 0.0])
    d = image_motion_px(r, v, point, K, t)
    z = r[0] - point[0]
    assert d[0] == pytest.approx(-K.fx_px * v[1] * t / z, rel=1e-9)  # camera right (+y): the scene moves left
    assert d[1] == pytest.approx(0.0, abs=1e-9)


# ---- distortion
COEFFS = (-0.08, 0.012, 4e-4, -3e-4, -0.001)


def test_distorting_then_undistorting_points_is_the_identity():
    cols, rows = np.meshgrid(np.linspace(40, 1560, 12), np.linspace(30, 870, 9))
    uv = np.stack([cols.ravel(), rows.ravel()], axis=1)
    d = distort_points(uv, K, COEFFS)
    assert np.abs(d - uv).max() > 10.0  # the lens moves the corners by tens of pixels
    np.testing.assert_allclose(undistort_points(d, K, COEFFS), uv, atol=1e-6)


@pytest.mark.slow
def test_a_distorted_image_puts_a_spot_where_the_lens_model_says():
    u0, v0 = 1200.3, 250.7
    cols, rows = np.meshgrid(np.arange(K.width_px), np.arange(K.height_px))
    spot = np.exp(-0.5 * ((cols - u0) ** 2 + (rows - v0) ** 2) / 2.0**2).astype(np.float32)
    out = distort_image(spot, K, COEFFS)
    m = out.sum()
    got = np.array([(out * cols).sum() / m, (out * rows).sum() / m])
    np.testing.assert_allclose(got, distort_points(np.array([[u0, v0]]), K, COEFFS)[0], atol=0.05)


def _write_distortion(path: Path, coeffs) -> Path:
    import cv2

    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("distortion_coefficients", np.array([coeffs], np.float64))
    fs.release()
    return path


def test_the_distortion_file_round_trips_into_the_sensor(tmp_path):
    f = _write_distortion(tmp_path / "lens.yml", COEFFS)
    assert read_distortion_file(f) == pytest.approx(COEFFS, abs=1e-15)
    prof = profiles.PHYSICAL.with_params({"camera_distortion_file": str(f)})
    sensor = prof.sensor("camera")
    assert sensor.options.optics.distortion == pytest.approx(COEFFS, abs=1e-15)
    assert sensor.options.region_only is False  # the lens moves markers off their pinhole window: whole frames


def test_the_sensor_undistorts_its_centroids(gl):
    r = np.array([PLANE_X_M + 2.5, 0.8, -0.5])  # well off the axis, where the lens bends most
    plain = _sensor(psf_sigma_px=0.0, background="black")
    lens = _sensor(psf_sigma_px=0.0, background="black", distortion=COEFFS)
    err_plain = plain.estimate(plain.detect(r)) - r
    det = lens.detect(r)
    assert det.reason == Dropout.NONE
    err_lens = lens.estimate(det) - r
    assert np.abs(err_lens - err_plain).max() < 1e-3, (err_lens, err_plain)
    # the same distorted frames without the undistortion step land far off
    on, off = lens.render_pair(r)
    on, off = lens.form_images(on, off, np.ones(on.shape[:2], np.float32), r, None, None, 0)
    raw = detect_markers(on, off, lens.classes, lens.k)
    assert np.abs(plain.estimate(raw) - r).max() > 1e-2


# ---- the scene behind the target, the sun
def test_the_earth_behind_the_target_cancels_in_the_difference(gl):
    r = np.array([PLANE_X_M + 2.5, 0.1, 0.05])
    black, earth = _sensor(background="black"), _sensor(background="earth")
    on, off, cov = earth.render_pair(r, with_coverage=True)
    _, off_earth = earth.form_images(on, off, cov, r, None, None, 0)
    assert np.median(off_earth[cov == 0]) >= 3  # the sunlit Earth does show where the target does not cover
    e_black = black.estimate(black.detect(r))  # no generator: the noise-free frames
    e_earth = earth.estimate(earth.detect(r))
    assert np.abs(e_earth - e_black).max() < 5e-5, (e_earth - r, e_black - r)  # only the ADC's rounding differs


def test_glare_saturation_counts_pixels_with_any_channel_at_full_scale():
    from proxops.truth.camera.optics import GLARE_SATURATED_FRACTION, glare_saturated

    off = np.full((100, 100, 3), 40, np.uint8)
    n_limit = int(GLARE_SATURATED_FRACTION * off.shape[0] * off.shape[1])  # 200 pixels
    flat = off.reshape(-1, 3)
    flat[:n_limit, 1] = 255  # one channel each: exactly the limit, not over it
    assert not glare_saturated(off)
    flat[:n_limit, [0, 2]] = 255  # the same pixels in every channel: still 200 pixels
    assert not glare_saturated(off)
    flat[n_limit, 2] = 255  # one more pixel, in its blue channel only
    assert glare_saturated(off)


def _sun(angle_deg: float, **optics) -> CameraSensor:
    prof = profiles.PHYSICAL.with_params({"camera_sun_angle_deg": angle_deg})
    o = dict(prof.camera)
    return CameraSensor(CameraOptions(sun_dir_lvlh=o["sun_dir_lvlh"], optics=replace(ON, **optics)))


def test_the_sun_angle_parameter_points_the_sun_from_the_optical_axis():
    for deg in (0.0, 30.0, 107.0, 180.0):
        s = np.asarray(dict(profiles.PHYSICAL.with_params({"camera_sun_angle_deg": deg}).camera)["sun_dir_lvlh"])
        assert np.degrees(np.arccos(-s[0] / np.linalg.norm(s))) == pytest.approx(deg, abs=1e-9)
    assert sun_offfield_deg(K, (-1.0, 0.0, 0.0)) < 0  # on the axis: in the field
    assert sun_offfield_deg(K, (-np.cos(np.radians(50)), np.sin(np.radians(50)), 0.0)) == pytest.approx(50 - 48, abs=0.05)


@pytest.mark.slow
def test_sun_in_the_field_is_a_glare_dropout_and_far_from_it_is_harmless(gl):
    r = np.array([PLANE_X_M + 2.5, 0.05, 0.0])
    rng = np.random.default_rng(0)
    in_field = _sun(20.0, background="stars")
    assert in_field.detect(r, None, rng).reason == Dropout.SUN_GLARE
    stream = Stream(trial_keys(1, np.array([0]))["sensor"])
    assert in_field.measure(r[None], None, stream, 0).reason.tolist() == [Dropout.SUN_GLARE]
    assert _sun(75.0, background="stars").detect(r, None, rng).reason == Dropout.NONE
    # looking down at the Earth, a sun ahead of the camera is behind the planet: no glare, and a night-side Earth
    hidden = _sun(20.0, background="earth")
    assert sun_glare_level(hidden.options.optics, K, hidden.options.sun_dir_lvlh) == 0.0
    assert hidden.detect(r, None, rng).reason == Dropout.NONE


# ---- reproducible per trial
def test_a_trial_sees_the_same_noise_alone_and_in_a_batch(gl):
    sensor = profiles.PHYSICAL.sensor("camera")
    r = np.array([[PLANE_X_M + 2.5, 0.1, 0.0], [PLANE_X_M + 7.6, -0.3, 0.2], [PLANE_X_M + 1.0, 0.02, 0.03]])
    stream = Stream(trial_keys(5, np.array([10, 11, 12]))["sensor"])
    both = sensor.measure(r, np.zeros_like(r), stream, 40)
    assert both.valid.all()
    for i in range(3):
        one = sensor.measure(r[i:i + 1], np.zeros((1, 3)), stream.take([i]), 40)
        np.testing.assert_array_equal(one.r_lvlh_m[0], both.r_lvlh_m[i])
    later = sensor.measure(r, np.zeros_like(r), stream, 41)
    assert not np.array_equal(later.r_lvlh_m, both.r_lvlh_m)  # the noise is drawn afresh each frame
    plain = profiles.PHYSICAL.with_params({"camera_optics": False}).sensor("camera")
    assert np.array_equal(plain.measure(r, None, stream, 40).r_lvlh_m, plain.measure(r, None, stream, 41).r_lvlh_m)


@pytest.mark.slow
def test_simulated_camera_trials_do_not_depend_on_their_batch(gl):
    cfg = RunConfig(profile="physical", sensor="camera", max_time_s=12.0)
    r0 = np.array([[2.54, 0.3, 0.1], [2.0, -0.2, 0.15]])
    both = simulate(cfg, r0, seed=7, trial_ids=[3, 4], record=True)
    for i, tid in enumerate((3, 4)):
        one = simulate(cfg, r0[i:i + 1], seed=7, trial_ids=[tid], record=True)
        for col in ("x_m", "y_m", "z_m", "meas_x_m", "meas_y_m"):
            np.testing.assert_array_equal(one.trajectory[col], both.trajectory[col][both.trajectory["trial_id"] == tid])


def test_both_profiles_form_images_the_paper_profile_at_its_fitted_exposure():
    from proxops.truth.camera.optics import REFERENCE_EXPOSURE_S

    assert profiles.PHYSICAL.sensor("camera").options.optics == Optics(enabled=True)
    o = profiles.PAPER.sensor("camera").options.optics
    assert o.enabled and o.exposure_s == profiles.PAPER_CAMERA_EXPOSURE_S < REFERENCE_EXPOSURE_S
    assert o.gain * o.exposure_s == pytest.approx(REFERENCE_EXPOSURE_S, rel=1e-12)  # the same brightness


# ---- the stated covariance
@pytest.mark.slow
def test_the_covariance_model_regenerates_at_small_size_and_states_the_error(gl, tmp_path):
    from proxops.truth.camera.figures import DEFAULT_RANGES_M, camera_errors

    ranges = DEFAULT_RANGES_M  # the shipped fit's ranges and angles, one noisy frame per pose instead of three
    paths = camera_errors(tmp_path, ranges_m=ranges, pipelines=("camera-centroids",), draws=1, fit=tmp_path / "c.json")
    small = covariance.read_covariance(paths["fit"])
    assert covariance.read_covariance(paths["fit"], "pnp").a != small.a  # one model per estimator
    shipped = covariance.packaged()
    z = np.asarray(ranges)
    rms = np.asarray(small.rms_m)
    ratio_fit = small.sigma(z) / shipped.sigma(z)
    assert np.all((ratio_fit > 0.6) & (ratio_fit < 1.6)), ratio_fit  # the same model, regenerated
    np.testing.assert_allclose(small.ranges_m, shipped.ranges_m, rtol=1e-12)
    per_range = rms / np.asarray(shipped.rms_m)  # 3 angles x 1 noisy frame against 3 x 3
    assert np.all((per_range > 0.5) & (per_range < 2.0)), per_range  # the far ranges vary with the draws
    # the shipped statement is the camera's actual error: on the geometric mean over ranges within 40 %
    # (the previous analytic statement was 3 to 14 times too large), and at no range more than 2.5 times
    # too confident (it does overstate the error at ranges where the pipeline happens to err little)
    ratio = shipped.sigma(z) / rms
    gmean = np.exp(np.log(ratio).mean(axis=0))
    assert np.all((gmean > 0.7) & (gmean < 1.4)), gmean
    assert np.all(ratio > 0.4), ratio


def test_the_camera_states_the_calibrated_sigma(gl):
    sensor = profiles.PHYSICAL.sensor("camera")
    r = np.array([[PLANE_X_M + 2.5, 0.0, 0.0], [PLANE_X_M + 7.6, 0.2, 0.1]])
    m = sensor.measure(r, None, Stream(trial_keys(0, np.array([0, 1]))["sensor"]), 0)
    z = m.r_lvlh_m[:, 0] - sensor.model.central.center_m[0]
    np.testing.assert_allclose(m.sigma_m, covariance.packaged().sigma(z), rtol=1e-12)
    scaled = profiles.PHYSICAL.with_params({"camera_sigma_scale": 3.0}).sensor("camera")
    np.testing.assert_allclose(scaled._sigma(m.r_lvlh_m), 3.0 * m.sigma_m, rtol=1e-12)
    # solvePnP errs far more on this small planar pattern, and says so
    pnp = profiles.PHYSICAL.sensor("camera-pnp")
    np.testing.assert_allclose(pnp._sigma(m.r_lvlh_m), covariance.packaged("pnp").sigma(z), rtol=1e-12)
    assert np.all(pnp._sigma(m.r_lvlh_m)[:, 1:] > 10 * m.sigma_m[:, 1:])


def test_a_covariance_file_that_is_not_one_is_refused(tmp_path):
    bad = tmp_path / "c.json"
    bad.write_text(json.dumps({"format": covariance.FORMAT, "axes": {"x": {"a": 1}}}))
    with pytest.raises(ValueError, match="c.json"):
        covariance.read_covariance(bad)
    with pytest.raises(ValueError, match="at least 4"):
        covariance.fit_covariance([1.0, 2.0, 3.0], [[1e-3] * 3, [2e-3] * 3, [3e-3] * 3])


# ---- bad camera parameters
@pytest.mark.parametrize("setting,words", [
    ("camera_read_noise_e=-1", "camera_read_noise_e = -1 is out of range"),
    ("camera_psf_sigma_px=-0.5", "camera_psf_sigma_px = -0.5 is out of range"),
    ("camera_full_well_e=0", "camera_full_well_e = 0 is out of range"),
    ("camera_sun_angle_deg=181", "camera_sun_angle_deg = 181 is out of range"),
    ("camera_sun_angle_deg=-5", "camera_sun_angle_deg = -5 is out of range"),
    ("camera_background=moon", "camera_background = 'moon': unknown background"),
    ("camera_distortion_file=/no/such/lens.yml", "cannot read the distortion file '/no/such/lens.yml'"),
    ("camera_exposure_s=fast", "camera_exposure_s: expected a number"),
])
def test_bad_camera_parameters_exit_2_naming_them(tmp_path, setting, words):
    res = CliRunner().invoke(app, ["run", "--sensor", "camera", "--set", setting, "--trajectory", str(tmp_path / "t.parquet")])
    assert res.exit_code == 2 and "--set" in res.output and words in flat(res.output), res.output
    assert "Traceback" not in res.output
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("content,words", [
    ("not: [a, closed", "not an OpenCV FileStorage file"),
    ("%YAML:1.0\nother: 1\n", "has no distortion_coefficients"),
    ("%YAML:1.0\ndistortion_coefficients: [1.0, 2.0]\n", "must be five finite numbers"),
])
def test_an_unreadable_distortion_file_exits_2_naming_it(tmp_path, content, words):
    f = tmp_path / "lens.yml"
    f.write_text(content)
    res = CliRunner().invoke(app, ["camera-errors", "--out", str(tmp_path / "o"), "--set", f"camera_distortion_file={f}"])
    assert res.exit_code == 2 and "camera_distortion_file" in flat(res.output) and words in flat(res.output), res.output
    assert "lens.yml" in flat(res.output)
    assert not (tmp_path / "o").exists()


def test_a_study_file_takes_the_text_parameters_and_hashes_the_lens_file(tmp_path):
    from proxops.study import spec

    _write_distortion(tmp_path / "lens.yml", COEFFS)
    study = tmp_path / "s.toml"
    study.write_text('name = "lens"\narchs = ["deliberative"]\n[grid]\napproach_cm = [254.0]\nlateral_cm = [0.0]\n'
                     'cross_cm = [0.0]\n[model]\ncamera_background = "stars"\ncamera_distortion_file = "lens.yml"\n'
                     '[[sensors]]\nsensor = "camera"\ntrials = 1\n')
    s = spec.load(study)
    assert s.model == {"camera_background": "stars", "camera_distortion_file": str(tmp_path / "lens.yml")}
    before = s.digest()
    _write_distortion(tmp_path / "lens.yml", (0.0, 0.0, 0.0, 0.0, 0.01))
    assert spec.load(study).digest() != before  # editing the lens file makes a different study
    (tmp_path / "lens.yml").unlink()
    res = CliRunner().invoke(app, ["study", str(study), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "model.camera_distortion_file" in flat(res.output) and "lens.yml" in flat(res.output)
    assert not (tmp_path / "o").exists()


def test_lens_coefficients_and_a_lens_file_are_not_given_together(tmp_path):
    from proxops import params

    f = _write_distortion(tmp_path / "lens.yml", COEFFS)
    with pytest.raises(params.ParamError, match="camera_distortion_file and camera_k1 set the same"):
        profiles.PHYSICAL.with_params({"camera_distortion_file": str(f), "camera_k1": 0.1})


def test_the_circle_pipeline_reports_sun_glare_too(gl):
    from proxops.truth.camera.circles import CameraCirclesSensor

    r = np.array([PLANE_X_M + 2.5, 0.05, 0.0])
    rng = np.random.default_rng(0)
    glare, clear = _sun(20.0, background="stars"), _sun(75.0, background="stars")
    assert CameraCirclesSensor(glare.options).detect(r, None, rng).reason == Dropout.SUN_GLARE
    assert CameraCirclesSensor(clear.options).detect(r, None, rng).reason == Dropout.NONE


def test_the_circle_pipeline_states_its_own_error_not_the_centroids(gl):
    """Its whole-pixel radii err by centimetres to metres in range: a filter weighing it by the centroid
    pipeline's sub-millimetre sigma would trust it over the laser."""
    circles, centroids = profiles.PHYSICAL.sensor("camera-circles"), profiles.PHYSICAL.sensor("camera-centroids")
    ranges = np.array([1.5, 2.5, 4.0, 6.0, 9.0])
    err, stated = [], []
    for deg in (0.0, 10.0, 25.0):  # off-axis angles as the calibration sweep has them
        lateral = np.tan(np.radians(deg))
        r = np.stack([PLANE_X_M + ranges, lateral * ranges, np.zeros_like(ranges)], axis=1)
        m = circles.measure(r, None, Stream(trial_keys(3, np.arange(len(ranges)))["sensor"]), 7)
        assert m.valid.all()
        err.append(np.abs(m.r_lvlh_m[:, 0] - r[:, 0]))
        stated.append(m.sigma_m[:, 0])
        assert np.all(m.sigma_m[:, 0] > 10 * centroids._sigma(m.r_lvlh_m)[:, 0])
    rms, stated = np.sqrt(np.mean(np.square(err), axis=0)), np.mean(stated, axis=0)
    ratio = stated / rms
    assert np.exp(np.log(ratio).mean()) == pytest.approx(1.0, abs=0.6), ratio  # the range error, as measured here
