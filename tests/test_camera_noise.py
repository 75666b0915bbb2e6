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
@pytest.mark.parametrize("radiance, gain", [(0.05, 5.0), (0.5, 1.0)])  # 500 e- (exact Poisson), 5000 e- (Gaussian)
def test_a_flat_fields_mean_and_variance_follow_shot_and_read_noise(read_noise_e, radiance, gain):
    o = replace(ON, read_noise_e=read_noise_e, gain=gain)
    mean_e = radiance * o.full_well_e  # in the reference exposure, full scale fills the well
    dn = expose(np.full((300, 300, 3), radiance), o, np.random.default_rng(1)).astype(float)
    per_e = o.gain * 255.0 / o.full_well_e
    assert dn.mean() == pytest.approx(mean_e * per_e, rel=2e-3)
    want_var = (mean_e + read_noise_e**2) * per_e**2 + 1.0 / 12.0  # Poisson + read, then rounding
    assert dn.var() == pytest.approx(want_var, rel=0.03)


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
