"""The camera sensor: rendered geometry against the analytic pinhole model, the detection pipeline, dropouts.

Why these hold: the markers are flat discs facing +x and the camera looks
along -x with a fixed attitude, so each disc projects to an ellipse centred
exactly on the pinhole projection of its centre (fronto-parallel plane). The
rendered, multisampled centroid must therefore match `project` to well under
a pixel (issue 4 asks 1.5 px), and range from the outer markers' spread must
follow the pinhole law size_px = f size_m / range.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from egl_helpers import renderer_or_skip
from proxops.scene.target import TargetModel, load_target
from proxops.sim import Outcome, RunConfig, simulate
from proxops.truth.camera.detect import colour_classes, detect_markers, fit_range_calibration
from proxops.truth.camera.geometry import Intrinsics, project
from proxops.truth.camera.sensor import CameraPnPSensor, CameraSensor, plan_views
from proxops.truth.sensors import Dropout

RANGES_M = (2.5, 7.6, 12.7)
"""Camera to marker plane; the issue's 100, 300 and 500 in."""


@pytest.fixture(scope="module")
def sensor():
    return renderer_or_skip(CameraSensor())


@pytest.fixture(scope="module")
def gl():
    """The reference renderer's sensor (moderngl), for what is about the GL renderer itself."""
    return renderer_or_skip(CameraSensor(renderer="moderngl"))


@pytest.fixture(scope="module")
def pnp(sensor):
    p = CameraPnPSensor()
    p._renderer = sensor.renderer  # same options: share the context
    return p


def _pose(range_m: float, off_axis: bool) -> np.ndarray:
    plane_x = 0.128
    lat = (0.12 * range_m, -0.08 * range_m) if off_axis else (0.0, 0.0)
    return np.array([plane_x + range_m, *lat])


def test_intrinsics_from_the_lens_data():
    k = Intrinsics.from_fov()
    assert k == Intrinsics()
    assert k.fx_px == pytest.approx(800 / np.tan(np.radians(48)))  # SPEC.md: ~720.3 px
    assert k.fy_px == pytest.approx(630.9, abs=0.05)


@pytest.mark.parametrize("range_m", RANGES_M)
@pytest.mark.parametrize("off_axis", [False, True])
def test_rendered_centroids_match_pinhole_projection(sensor, range_m, off_axis):
    r = _pose(range_m, off_axis)
    det = sensor.detect(r)
    assert det.reason == Dropout.NONE
    assert det.n_blobs == 5
    expected = project(sensor.model.marker_centers_m, r[None], sensor.k)[0]
    assert np.abs(det.centroids_px - expected).max() < 1.5


@pytest.mark.parametrize("range_m, tol", [(2.5, 0.02), (7.6, 0.05), (12.7, 0.05)])
@pytest.mark.parametrize("off_axis", [False, True])
def test_range_and_lateral_error(sensor, range_m, tol, off_axis):
    r = _pose(range_m, off_axis)
    m = sensor.measure(r[None], None, None, 0)
    assert m.valid[0] and m.reason[0] == Dropout.NONE
    est = m.r_lvlh_m[0]
    assert abs((est[0] - r[0]) / range_m) < tol
    # lateral error: centroid error (<0.2 px) times range over f, plus range error times the offset
    assert np.abs(est[1:] - r[1:]).max() < 0.01 * range_m


@pytest.mark.parametrize("range_m, bound", [(2.5, 0.055), (7.6, 0.21), (12.7, 0.28)])
def test_pnp_position_error_is_bounded(pnp, range_m, bound):
    """The full-pose variant trades tilt against position (planar ambiguity): much worse than size + offset at range.

    The renders are deterministic; the bounds are about 1.3 times the errors measured
    (0.104, 1.23 and 2.75 m on axis), so a worse pose solution fails here."""
    errs = []
    for off_axis in (False, True):
        r = _pose(range_m, off_axis)
        m = pnp.measure(r[None], None, None, 0)
        assert m.valid[0]
        errs.append(np.linalg.norm(m.r_lvlh_m[0] - r))
    print(f"PnP position error at {range_m} m: {np.round(errs, 4)} m")
    assert max(errs) < bound * range_m


@pytest.mark.slow
def test_region_rendering_gives_the_full_frame_result(sensor):
    """The window is a scissored part of the full frame's draw: the same pixels, so the same blobs and centroids
    (marker windows close in included)."""
    full = CameraSensor(region_only=False)
    full._renderer = sensor.renderer
    rng = np.random.default_rng(4)  # the sub-frustum windows of before differed at 4 of these 40 (by <= 0.003 px)
    for range_m in np.geomspace(0.3, 12.0, 40):
        r = np.array([0.128 + range_m, *(rng.uniform(-1.0, 1.0, 2) * np.array([0.3, 0.2]) * range_m)])
        a, b = sensor.detect(r), full.detect(r)
        assert a.reason == b.reason == Dropout.NONE
        np.testing.assert_array_equal(a.areas_px, b.areas_px)  # the same blobs, pixel for pixel
        # the same moments; only where the window's origin is added differs, in the last bit
        np.testing.assert_allclose(a.centroids_px, b.centroids_px, rtol=0, atol=1e-9)


@pytest.mark.parametrize(
    "r, reason",
    [
        ((0.128 + 2.5, 3.5, 0.0), Dropout.OUT_OF_VIEW),  # far outside the 96 deg field
        ((0.128 + 2.5, 0.0, 1.8), Dropout.OUT_OF_VIEW),  # the upper markers leave the top edge
        ((0.128 + 20.0, 0.0, 0.0), Dropout.TOO_FAR),  # past the detection range
        ((0.128 + 0.1, 0.0, 0.0), Dropout.TOO_CLOSE),  # pattern larger than the image
        ((0.05, 0.0, 0.0), Dropout.TOO_CLOSE),  # behind the marker plane
    ],
)
def test_unseeable_poses_are_dropouts_with_a_reason(sensor, r, reason):
    m = sensor.measure(np.array([r]), None, None, 0)
    assert not m.valid[0]
    assert m.reason[0] == reason
    assert np.isnan(m.r_lvlh_m[0]).all()


def test_batch_equals_single_trials(sensor):
    r = np.array([_pose(2.5, True), (0.128 + 2.5, 3.5, 0.0), _pose(7.6, False)])
    batch = sensor.measure(r, None, None, 0)
    assert batch.r_lvlh_m.shape == (3, 3) and batch.sigma_m.shape == (3, 3)
    for i in range(3):
        one = sensor.measure(r[i : i + 1], None, None, 0)
        np.testing.assert_array_equal(one.reason, batch.reason[i : i + 1])
        np.testing.assert_allclose(one.r_lvlh_m, batch.r_lvlh_m[i : i + 1], rtol=0, atol=1e-12)
    with pytest.raises(ValueError):
        sensor.measure(r[0], None, None, 0)


@pytest.mark.slow
@pytest.mark.parametrize("arch", ["deliberative", "reactive"])
def test_camera_trials_from_254_cm_dock(sensor, pnp, arch, monkeypatch):
    """A short camera trial (both architectures, both camera variants) from 254 cm docks (physical profile).

    The camera goes blind in the last centimetres (TOO_CLOSE) and navigation dead-reckons
    from the IMU there. The reactive controller has no velocity feedback, so for it the
    burns are reported exactly here: with the MEMS IMU's errors its blind final metres
    drift off the port in some trials (`test_reactive_blind_approach_feels_the_imu`).
    """
    if arch == "reactive":
        from dataclasses import replace

        from proxops import profiles
        from proxops.truth.imu import PerfectIMU

        monkeypatch.setitem(profiles.PROFILES, "physical", replace(profiles.PHYSICAL, imu=PerfectIMU()))
    r0 = np.array([[2.54, 0.0, 0.0]])
    for s in (sensor, pnp):
        res = simulate(RunConfig(profile="physical", arch=arch), r0, sensor=s)
        assert res.outcome[0] == Outcome.DOCKED, s.name
        assert res.metrics["miss_l2_m"][0] <= 0.01 and res.metrics["contact_speed_l2_mps"][0] <= 0.03
        assert res.metrics["n_dropouts"][0] > 0  # the last centimetres are flown blind (TOO_CLOSE)


def test_detection_failures_are_reasons_not_exceptions(sensor):
    classes = colour_classes(sensor.model)
    black = np.zeros((120, 160, 3), np.uint8)
    assert detect_markers(black, black, classes, sensor.k).reason == Dropout.NO_MARKERS
    r = _pose(2.5, False)
    on, off = (a.copy() for a in sensor.render_pair(r))
    u, v = project(sensor.model.marker_centers_m, r[None], sensor.k)[0, 1].round().astype(int)
    on[v - 12 : v + 13, u - 12 : u + 13] = off[v - 12 : v + 13, u - 12 : u + 13]  # hide one outer marker
    assert detect_markers(on, off, classes, sensor.k).reason == Dropout.WRONG_COUNT


def test_range_calibration_fit_recovers_a_line():
    rng = np.array([1.0, 2.0, 5.0, 10.0])
    cal = fit_range_calibration(rng, 1.03 * rng - 0.02)
    assert cal.gain == pytest.approx(1.03) and cal.offset_m == pytest.approx(-0.02)


def test_target_model_round_trips_and_rejects_mistakes(tmp_path):
    model = load_target()
    assert TargetModel.from_dict(model.to_dict()) == model
    assert model.port_m == (0.127, 0.0, 0.0)
    path = tmp_path / "t.json"
    d = model.to_dict()
    path.write_text(json.dumps(d))
    assert load_target(path) == model
    bad = json.loads(json.dumps(d))
    bad["markers"][0]["diameter"] = 0.1  # misspelt key
    with pytest.raises(ValueError, match="diameter"):
        TargetModel.from_dict(bad, "bad.json")
    bad = json.loads(json.dumps(d))
    bad["markers"][0]["role"] = "outer"
    with pytest.raises(ValueError, match="central"):
        TargetModel.from_dict(bad)


@pytest.mark.slow
def test_trial_starting_out_of_view_runs_to_an_outcome(sensor):
    """Issue 4: a trial that starts with dropouts coasts through them and runs to an outcome.

    It starts with the markers outside the field of view, drifts blind, and docks once
    they come into view (navigation dead-reckons through the dropouts).
    """
    r0 = np.array([[2.54, 3.0, 0.0]])  # 3 m to the side at 2.4 m range: the markers are outside the 96 deg field
    res = simulate(RunConfig(profile="physical", arch="deliberative"), r0, sensor=sensor)
    assert res.metrics["n_dropouts"][0] > 100
    assert res.outcome[0] == Outcome.DOCKED


@pytest.mark.slow
def test_camera_cells_fill_the_report_tables(sensor, tmp_path):
    """Issue 4: camera and camera+Kalman rows of Table II, from a (one-trial) camera study, and Fig. 7."""
    import json as _json

    from proxops.report.build import build_report
    from proxops.study import executors, runner
    from proxops.study.spec import from_dict

    spec = from_dict({
        "name": "camera-rows", "archs": ["deliberative"], "chunk_trials": 1,
        "grid": {"approach_cm": [1270.0], "lateral_cm": [127.0], "cross_cm": [94.0]},
        "sensors": [{"sensor": "camera", "trials": 1}, {"sensor": "camera", "filter": "kalman", "trials": 1}],
    })
    runner.run_study(spec, tmp_path / "s", executors.InlineExecutor())
    build_report(tmp_path / "s")
    rep = _json.loads((tmp_path / "s" / "report.json").read_text())
    rows = rep["tables"]["physical"]["table_II"]
    assert set(rows) == {"camera", "camera+kalman"}
    for row in rows.values():
        assert row["capture_rate"] == 1.0
        assert row["fuel_l1_cm_s"]["paper"] is not None and row["fuel_l1_cm_s"]["value"] > 0
    assert rep["camera_characterisation"] == "camera/camera_errors.png"
    assert "Fig. 7" in (tmp_path / "s" / "report.html").read_text()


@pytest.mark.slow
def test_user_target_model_file(sensor, tmp_path):
    """Users bring their own target: a JSON file given to `run --target` (and studies' camera_target)."""
    import json as _json

    from typer.testing import CliRunner

    from proxops.cli import app
    from proxops.profiles import PHYSICAL

    d = _json.loads((Path(__file__).parents[1] / "src/proxops/data/target_default.json").read_text())
    for m in d["markers"]:
        if m["role"] == "outer":
            m["center_m"] = [m["center_m"][0], 1.2 * m["center_m"][1], 1.2 * m["center_m"][2]]
    path = tmp_path / "wider.json"
    path.write_text(_json.dumps(d))
    cam = PHYSICAL.sensor("camera", str(path))
    assert max(abs(m.center_m[1]) for m in cam.model.markers) == pytest.approx(0.084)
    # the wider pattern is measured at the right range with the same pipeline
    meas = cam.measure(np.array([[2.6, 0.0, 0.0]]), np.zeros((1, 3)), None, 0)
    assert meas.valid[0] and abs(meas.r_lvlh_m[0, 0] - 2.6) < 0.02
    runner = CliRunner()
    res = runner.invoke(app, ["run", "--sensor", "camera", "--ic", "254,0,0", "--target", str(path), "--json"])
    assert res.exit_code == 0, res.output
    assert _json.loads(res.stdout)["outcomes"]["docked"] == 1
    bad = tmp_path / "bad.json"
    bad.write_text(_json.dumps({**d, "colour": "red"}))
    res = runner.invoke(app, ["run", "--sensor", "camera", "--target", str(bad)])
    assert res.exit_code == 2 and "--target" in res.output and "colour" in res.output


def test_a_frame_rate_reports_the_latest_frame(sensor):
    from proxops.rng import Stream, trial_keys
    from proxops.truth.camera.sensor import CameraOptions

    slow = CameraSensor(CameraOptions(frame_rate_hz=2.0, dt_s=0.1))
    sensor = CameraSensor()  # the fixture only proves GL works here; this test wants default options
    r = np.array([[2.6, 0.05, -0.03], [5.0, -0.1, 0.2]])
    v = np.array([[-0.02, 0.01, 0.0], [-0.03, 0.0, 0.01]])
    stream = Stream(trial_keys(0, np.arange(2))["sensor"])
    steps = np.array([7, 10])  # t = 0.7 s: the frame of 0.5 s (0.2 s old); t = 1.0 s: a frame right then
    np.testing.assert_allclose(slow.frame_age_s(steps), [0.2, 0.0], atol=1e-12)
    got = slow.measure(r, v, stream, steps)
    then = sensor.measure(r - v * np.array([[0.2], [0.0]]), v, stream, steps)
    np.testing.assert_array_equal(got.r_lvlh_m, then.r_lvlh_m)
    assert not np.array_equal(got.r_lvlh_m[0], sensor.measure(r, v, stream, steps).r_lvlh_m[0])  # the lag shows


def test_the_frame_rate_is_a_model_parameter():
    from proxops import profiles

    prof = profiles.PHYSICAL.with_params({"camera_frame_rate_hz": 5.0})
    cam = prof.sensor("camera")
    assert cam.options.frame_rate_hz == 5.0 and cam.options.dt_s == prof.dt_s


@pytest.mark.slow
def test_render_coverage_is_the_targets_sample_fraction(sensor):
    """Alpha coverage: 1 on the target, 0 where the clear background shows, quarter steps at 4x MSAA edges."""
    r = _pose(12.7, False)
    rgb, cov = sensor.renderer.render(r, True, None, with_coverage=True)
    plain = sensor.renderer.render(r, True, None)
    np.testing.assert_array_equal(rgb, plain)  # asking for coverage leaves the image alone
    assert cov.shape == rgb.shape[:2] and cov.dtype == np.float32
    u, v = project(sensor.model.marker_centers_m, r[None], sensor.k)[0, 0].round().astype(int)
    assert cov[v, u] == 1.0  # the central marker
    assert cov[0, 0] == 0.0 and cov[-1, -1] == 0.0  # the target is ~1 m across, ~60 px at 12.7 m
    assert not rgb[cov == 0.0].any()  # clear background is black
    edge = np.unique(cov[(cov > 0) & (cov < 1)])
    np.testing.assert_allclose(edge, [0.25, 0.5, 0.75], atol=1.0 / 255)


class _Blinded(CameraSensor):
    """Image formation that wipes the markers: both paths must go through `form_images`."""

    def form_images(self, on, off, coverage, r_lvlh_m, v_lvlh_mps, stream_or_rng, index):
        self.seen.append((index, coverage.shape == on.shape[:2], tuple(self.window_origin_px)))
        return off, off


def test_measure_and_detect_go_through_the_overridable_stages(sensor):
    s = _Blinded()
    s._renderer = sensor.renderer
    s.seen = []
    r = np.array([_pose(2.5, True), (0.128 + 2.5, 3.5, 0.0), _pose(7.6, False)])
    m = s.measure(r, None, None, 0)
    assert m.reason.tolist() == [Dropout.NO_MARKERS, Dropout.OUT_OF_VIEW, Dropout.NO_MARKERS]
    assert [x[:2] for x in s.seen] == [(0, True), (2, True)]
    assert s.detect(r[0]).reason == Dropout.NO_MARKERS
    _, roi = plan_views(r[2:], s.model, s.k, s.min_range_m, s.options.max_range_m, s.options.margin_px)
    assert s.seen[1][2] == tuple(roi[0, :2])


def _varied_poses() -> np.ndarray:
    """24 camera positions: ranges 0.5-15 m, lateral offsets up to the field's edge, and dropouts mixed in."""
    rng = np.random.default_rng(20261214)
    range_m = np.geomspace(0.5, 15.0, 20)
    lateral = rng.uniform(-1.0, 1.0, (20, 2)) * np.array([0.35, 0.25]) * range_m[:, None]
    seen = np.column_stack([0.128 + range_m, lateral])
    unseen = np.array([(0.128 + 2.5, 3.5, 0.0), (0.128 + 20.0, 0.0, 0.0), (0.128 + 0.1, 0.0, 0.0), (0.128 + 1.0, 0.0, 0.7)])
    return np.concatenate([seen, unseen])[rng.permutation(24)]


@pytest.mark.slow
def test_batched_views_are_bit_identical_to_one_view_at_a_time(sensor):
    """A trial's images, detection and position do not depend on the other trials measured with it."""
    r = _varied_poses()
    o = sensor.options
    reason, roi = plan_views(r, sensor.model, sensor.k, sensor.min_range_m, o.max_range_m, o.margin_px)
    due = np.flatnonzero(reason == Dropout.NONE)
    assert due.size >= 16 and (reason != Dropout.NONE).sum() >= 4
    seen = set()
    for j, on, off, coverage in sensor.renderer.render_batch(r[due], roi[due]):
        alone = sensor.render_pair(r[due[j]], roi[due[j]], with_coverage=True)
        for got, want in zip((on, off, coverage), alone):
            np.testing.assert_array_equal(got, want)
        seen.add(j)
    assert seen == set(range(due.size))
    batch = sensor.measure(r, None, None, 0)
    assert batch.valid.sum() >= 14  # most seen poses detect (a few near the edge may not)
    for i in range(r.shape[0]):
        one = sensor.measure(r[i : i + 1], None, None, 0)
        np.testing.assert_array_equal(one.reason, batch.reason[i : i + 1])
        np.testing.assert_array_equal(one.r_lvlh_m, batch.r_lvlh_m[i : i + 1])  # NaN where both drop out
        det = sensor.detect(r[i])
        if batch.valid[i]:
            np.testing.assert_array_equal(sensor.estimate(det), batch.r_lvlh_m[i])


@pytest.mark.slow
def test_the_lights_off_image_is_a_render_without_the_led(gl):
    """The off attachment of the one draw equals what a renderer whose LED is dark draws as its on image."""
    from proxops.truth.camera.render import Renderer

    o = gl.options
    dark = Renderer(gl.model, gl.k, o.sun_dir_lvlh, o.sun_intensity, 0.0, samples=o.samples, ctx=gl.renderer.ctx)
    try:
        for range_m in (0.6, 2.5, 12.7):
            r = _pose(range_m, True)
            on, off = gl.render_pair(r)
            np.testing.assert_array_equal(off, dark.render(r, True))
            assert on.astype(int).sum() > off.astype(int).sum()  # the LED adds light
    finally:
        dark.release()


def test_the_frame_generator_depends_on_the_trial_and_frame_only():
    from proxops.rng import Stream

    cam = CameraSensor(frame_rate_hz=2.0, dt_s=0.1)
    keys = np.array([11, 22, 33], np.uint64)
    a = cam.frame_rng(Stream(keys), 7, 1).random(4)
    np.testing.assert_array_equal(a, cam.frame_rng(Stream(keys[1:2]), 7, 0).random(4))  # batch-independent
    np.testing.assert_array_equal(a, cam.frame_rng(Stream(keys), 5, 1).random(4))  # steps 5-9 show frame 1
    assert not np.array_equal(a, cam.frame_rng(Stream(keys), 10, 1).random(4))  # the next frame
    assert not np.array_equal(a, cam.frame_rng(Stream(keys), 7, 2).random(4))  # another trial
    assert cam.frame_rng(None, 7, 1) is None


@pytest.mark.slow
def test_a_view_does_not_depend_on_what_was_rendered_before(gl):
    """Neither the framebuffer's size (grown by a full frame) nor another renderer's context made current
    in between changes a view's pixels."""
    sensor = gl
    before = [a.copy() for a in sensor.render_pair(_pose(7.6, False))]
    fresh = CameraSensor(renderer="moderngl")  # its own context, current once made
    r = _pose(2.5, True)
    o = fresh.options
    _, rois = plan_views(r[None], fresh.model, fresh.k, fresh.min_range_m, o.max_range_m, o.margin_px)
    roi = tuple(int(v) for v in rois[0])
    first = [a.copy() for a in fresh.render_pair(r, roi, with_coverage=True)]  # the smallest framebuffer
    fresh.renderer.render(_pose(0.3, False), True)  # a full frame grows it
    after = sensor.render_pair(_pose(7.6, False))  # the other context is made current
    again = fresh.render_pair(r, roi, with_coverage=True)  # and this one again
    for a, b in zip(first + before, list(again) + list(after)):
        np.testing.assert_array_equal(a, b)
    fresh.renderer.release()


def test_the_window_resolve_equals_moderngls_whole_framebuffer_resolve(gl):
    """The glBlitFramebuffer of the window gives the pixels `copy_framebuffer` (the fallback) gives."""
    sensor = gl
    rnd = sensor.renderer
    assert rnd._blit is not None  # EGL gives the entry points on Mesa
    views = [(_pose(0.6, True), (500, 200, 400, 380)), (_pose(7.6, False), (780, 430, 40, 40))]
    blit = [[a.copy() for a in sensor.render_pair(r, roi, with_coverage=True)] for r, roi in views]
    saved, rnd._blit = rnd._blit, None
    try:
        whole = [sensor.render_pair(r, roi, with_coverage=True) for r, roi in views]
    finally:
        rnd._blit = saved
    for a, b in zip(blit, whole):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)
    assert blit[0][0].any() and blit[1][0].any()
