"""The authors' circle pipeline, its calibration, the paper's fallback, and flying blind near the port.

Why these hold:
- the outer-marker group is the run of successive radii within the gap, the gap
  moved 0.01 px a try until the run has four (so the radii lists below have one
  answer each, worked out by hand);
- the lateral offsets come from one focal constant, 566.9 px, on both axes, so
  the estimated offset over the estimated range is the true one times
  f_true / 566.9 (720.3 / 566.9 across, 630.9 / 566.9 down), whatever the
  calibration's range error;
- the camera goes blind (TOO_CLOSE) for the last ~17 cm; a navigator that
  dead-reckons through it lands as softly as one that always sees, where one
  that steers by the last fix lands at the speed it had there (~2 cm/s).
"""

from __future__ import annotations

import json
from dataclasses import replace
from importlib import resources

import numpy as np
import pytest
from typer.testing import CliRunner

from egl_helpers import renderer_or_skip
from proxops import profiles
from proxops.cli import app
from proxops.gnc.estimators import PassThrough
from proxops.gnc.navigation import Navigator
from proxops.sim import Outcome, RunConfig, simulate
from proxops.truth.camera.circles import (
    EDGE_CALIBRATION,
    PAPER_FOCAL_PX,
    CameraCirclesSensor,
    CircleCalibration,
    CirclesOptions,
    calibration,
    group_radii,
    read_calibration,
)
from proxops.truth.camera.sensor import CameraSensor
from proxops.truth.sensors import SENSORS, Dropout, MeasurementBatch
from proxops.units import CM_M

runner = CliRunner()


@pytest.fixture(scope="module")
def circles():
    return renderer_or_skip(CameraCirclesSensor())


# ---- the grouping rule
@pytest.mark.parametrize("radii, expected", [
    ([10.0, 5.0, 4.8, 4.6, 4.4, 2.0], [1, 2, 3, 4]),  # four within 0.5 px at once
    ([10.0, 5.0, 4.45, 3.9, 3.35, 1.0], [1, 2, 3, 4]),  # successive gaps 0.55: widened six times
    ([5.0, 4.9, 4.8, 4.7, 4.3, 1.0], [0, 1, 2, 3]),  # five within 0.5: narrowed below 0.4
])
def test_group_of_four(radii, expected):
    assert group_radii(radii).tolist() == expected


def test_group_fails_when_no_gap_gives_four():
    # five radii 0.1 px apart: any gap >= 0.1 groups five, any smaller groups one
    assert group_radii([5.0, 4.9, 4.8, 4.7, 4.6]).size != 4
    assert group_radii([9.0, 5.0, 1.0]).size != 4


# ---- the calibration curve
def test_edge_curve_is_the_authors_fit():
    # p0 exp(p1 r) + p2 r^2 + p3 r + p4 at r = 3 px, evaluated by hand from the published coefficients
    expected_in = 210.044493 * np.exp(-0.368823114 * 3) + 0.0466638416 * 9 - 3.08006328 * 3 + 55.4876863
    assert EDGE_CALIBRATION.range_in(3.0) == pytest.approx(expected_in, rel=1e-12)
    assert EDGE_CALIBRATION.range_m(3.0) == pytest.approx(expected_in * 0.0254, rel=1e-12)


@pytest.mark.slow
def test_calibration_regenerated_equals_the_shipped_file(tmp_path, circles):
    out = tmp_path / "cal.json"
    res = runner.invoke(app, ["camera-calibrate", "--out", str(out)])
    assert res.exit_code == 0, res.output
    new = json.loads(out.read_text())
    with resources.as_file(resources.files("proxops.data") / "camera_circles_calibration.json") as f:
        shipped = json.loads(f.read_text())
    assert new["samples"]["range_m"] == shipped["samples"]["range_m"]
    np.testing.assert_allclose(new["samples"]["radius_px"], shipped["samples"]["radius_px"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(new["p"], shipped["p"], rtol=1e-6)
    assert calibration("proxops").p == tuple(shipped["p"])
    # the fit is a calibration of this renderer: inside 5 m typically within 10 % of the true range (at
    # worst 25 %, where whole-pixel radii step), where the EDGE coefficients are 20-60 % off
    cal = CircleCalibration(tuple(new["p"]))
    r_m, radius = np.array(new["samples"]["range_m"]), np.array(new["samples"]["radius_px"])
    near = r_m <= 5.0
    rel = np.abs(cal.range_m(radius[near]) - r_m[near]) / r_m[near]
    assert np.median(rel) < 0.1 and rel.max() < 0.25
    rel_edge = np.abs(EDGE_CALIBRATION.range_m(radius[near]) - r_m[near]) / r_m[near]
    assert np.median(rel_edge) > 0.2


def test_calibrate_refuses_bad_output_and_target(tmp_path):
    res = runner.invoke(app, ["camera-calibrate", "--out", str(tmp_path / "missing" / "cal.json")])
    assert res.exit_code == 2 and "--out" in res.output
    res = runner.invoke(app, ["camera-calibrate", "--out", str(tmp_path / "c.json"), "--target", str(tmp_path / "no.json")])
    assert res.exit_code == 2 and "--target" in res.output
    assert not (tmp_path / "c.json").exists()


def test_unreadable_calibration_file_names_it(tmp_path):
    bad = tmp_path / "cal.json"
    bad.write_text('{"format": "proxops-circles-calibration/1", "p": [1, 2, 3]}')
    with pytest.raises(ValueError, match=r"cal\.json.*'p'"):
        read_calibration(bad)
    with pytest.raises(ValueError, match="cannot read"):
        read_calibration(tmp_path / "none.json")


# ---- the pipeline on rendered images
@pytest.mark.parametrize("r", [(3.128, 0.30, 0.20), (6.128, -0.50, 0.35), (1.128, 0.05, -0.08)])
def test_lateral_offsets_use_one_focal_constant(circles, r):
    r = np.array(r)
    det = circles.detect(r)
    assert det.reason == Dropout.NONE and det.radii_px.shape == (4,)
    est = circles.estimate(det)
    rng_true = r[0] - circles.model.central.center_m[0]
    rng_est = est[0] - circles.model.central.center_m[0]
    # the central marker's pixel offset is f * offset / range; the pipeline divides it by 566.9
    k = circles.k
    np.testing.assert_allclose(est[1] / rng_est, r[1] / rng_true * k.fx_px / PAPER_FOCAL_PX, rtol=0.03, atol=1.5 / PAPER_FOCAL_PX)
    np.testing.assert_allclose(est[2] / rng_est, r[2] / rng_true * k.fy_px / PAPER_FOCAL_PX, rtol=0.03, atol=1.5 / PAPER_FOCAL_PX)


def test_range_follows_the_calibration(circles):
    # the range is the curve at the group's mean radius; with the shipped fit within 15 % at 0.5-5 m
    # (the curve form's residual there); the EDGE coefficients (fitted to another target) far off
    edge = CameraCirclesSensor(circles.options, CirclesOptions(calibration="edge"))
    edge._renderer = circles.renderer
    x0 = circles.model.central.center_m[0]
    for rng in (0.5, 1.5, 3.0, 5.0):
        r = np.array([x0 + rng, 0.0, 0.0])
        det = circles.detect(r)
        est = circles.estimate(det)
        assert est[0] - x0 == pytest.approx(float(circles.calibration.range_m(det.mean_radius_px)), rel=1e-12)
        assert det.mean_radius_px == pytest.approx(np.mean(det.radii_px), rel=1e-12)
        assert abs(est[0] - r[0]) < 0.15 * rng
    far = np.array([x0 + 8.0, 0.0, 0.0])
    assert edge.estimate(edge.detect(far))[0] - x0 < 6.0  # EDGE's curve reads our 8 m markers as under 6 m


def test_fallback_is_the_truth_only_where_asked(circles):
    x0 = circles.model.central.center_m[0]
    r = np.array([[x0 + 0.05, 0.01, -0.01], [x0 + 3.0, 0.1, 0.1]])  # too close to see; in view
    plain = circles.measure(r, np.zeros((2, 3)), None, 0)
    assert plain.valid.tolist() == [False, True] and plain.reason[0] == Dropout.TOO_CLOSE
    leak = CameraCirclesSensor(circles.options, CirclesOptions(fallback=True))
    leak._renderer = circles.renderer
    m = leak.measure(r, np.zeros((2, 3)), None, 0)
    assert m.valid.all() and m.reason[0] == Dropout.TOO_CLOSE  # reported, its cause kept
    np.testing.assert_array_equal(m.r_lvlh_m[0], r[0])
    np.testing.assert_array_equal(m.r_lvlh_m[1], plain.r_lvlh_m[1])


# ---- the registry and the profiles
def test_camera_means_each_profile_pipeline():
    paper = SENSORS["camera"].build(profiles.PAPER)
    assert isinstance(paper, CameraCirclesSensor) and paper.circles.fallback
    phys = SENSORS["camera"].build(profiles.PHYSICAL)
    assert type(phys) is CameraSensor
    for prof in (profiles.PAPER, profiles.PHYSICAL):
        assert type(SENSORS["camera-centroids"].build(prof)) is CameraSensor
        c = SENSORS["camera-circles"].build(prof)
        assert isinstance(c, CameraCirclesSensor) and c.circles.fallback == (prof.name == "paper")


# ---- flying blind near the port
def test_navigator_coasts_only_blind_trials():
    nav = Navigator(PassThrough(), profiles.PAPER.n_radps, profiles.PAPER.dt_s)
    r0 = np.array([[1.0, 0.1, 0.0], [2.0, 0.0, 0.2]])
    v = np.array([[-0.02, 0.001, 0.0], [-0.01, 0.0, -0.002]])
    mem = nav.init_memory(r0, v)
    mem = nav.sense(mem, MeasurementBatch(r0.copy(), np.ones(2, bool), np.zeros((2, 3)), np.zeros(2, np.int8)))
    blind = MeasurementBatch(np.full((2, 3), np.nan), np.array([True, False]), np.zeros((2, 3)),
                             np.array([0, Dropout.TOO_CLOSE], np.int8))
    blind = replace(blind, r_lvlh_m=np.where(blind.valid[:, None], r0, np.nan))
    mem = nav.sense(mem, blind)
    assert mem["blind"].tolist() == [False, True]
    out = nav.coast(mem)
    np.testing.assert_array_equal(out["x_m"][0], r0[0])  # saw its fix: held, as the paper holds it
    # blind: moved by the paper's own position map over one step (the truth's frozen-velocity propagator)
    from proxops.truth.dynamics import CWPropagator

    r_true, v_true = CWPropagator(profiles.PAPER.n_radps, profiles.PAPER.dt_s, True).step(r0, v)
    np.testing.assert_allclose(out["x_m"][1], r_true[1], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(out["v_mps"], v_true)


def _contact(profile: str, sensor: str) -> tuple[float, int, int]:
    cfg = RunConfig(profile=profile, arch="reactive", sensor=sensor)
    res = simulate(cfg, np.array([[2.54, 1.27, 0.94]]), seed=3)
    return float(res.metrics["contact_speed_l1_mps"][0]), int(res.metrics["n_dropouts"][0]), int(res.outcome[0])


@pytest.mark.slow
@pytest.mark.parametrize("profile, sensor", [("paper", "camera-centroids")])
def test_reactive_lands_blind_as_softly_as_seeing(circles, profile, sensor):
    # the centroid pipeline has no fallback: the last ~17 cm are flown on navigation alone
    exact, _, _ = _contact(profile, "exact")
    cam, dropouts, outcome = _contact(profile, sensor)
    assert outcome == Outcome.DOCKED
    assert dropouts > 50  # it did fly the last centimetres blind (TOO_CLOSE)
    assert cam < profiles.get(profile).contact_speed_max_mps
    assert abs(cam - exact) < 0.1 * CM_M, (cam, exact)  # a stale fix lands at ~2 cm/s; exact ~0.1-0.15


def test_velocity_check_learns_the_imu_error_and_coasts_on_it():
    # physical navigation whose dead-reckoned velocity is off by delta; exact fixes for 30 s, then 30 s blind
    from proxops.gnc.navigation import VelocityCheck
    from proxops.truth.dynamics import CWPropagator

    prof = profiles.PHYSICAL
    truth = CWPropagator(prof.n_radps, prof.dt_s, False)
    delta = np.array([[1e-4, -2e-4, 3e-4]])
    r, v = np.array([[1.0, 0.05, -0.03]]), np.array([[-0.01, 0.0005, 0.0]])
    navs = {"check": Navigator(PassThrough(), prof.n_radps, prof.dt_s, VelocityCheck()),
            "plain": Navigator(PassThrough(), prof.n_radps, prof.dt_s, None)}
    mems = {k: n.init_memory(r, v + delta) for k, n in navs.items()}
    sigma = np.full((1, 3), 1e-4)
    for step_k in range(600):
        seen = step_k < 300
        z = r.copy() if seen else np.full((1, 3), np.nan)
        meas = MeasurementBatch(z, np.array([seen]), sigma, np.array([0 if seen else Dropout.TOO_CLOSE], np.int8))
        for k, nav in navs.items():
            mems[k] = nav.propagate(nav.sense(mems[k], meas))
        r, v = truth.step(r, v)
        if step_k == 299:  # what the fixes showed: the velocity error (truth minus navigation), averaged over
            # the ~30 s in which the CW coupling moved it by up to 1.4e-5 m/s
            np.testing.assert_allclose(mems["check"]["v_err_mps"], v - mems["check"]["v_mps"], rtol=0, atol=1e-5)
    err = {k: np.abs(m["x_m"] - r).max() for k, m in mems.items()}
    assert err["plain"] > 5e-3  # 30 s on a velocity 0.1-0.3 mm/s off
    assert err["check"] < 5e-4, err


# ---- the paper's camera rows (Tables II-III, IC (1270, 127, 94) cm): one trial each
def _paper_row(arch: str, filt: str) -> dict:
    cfg = RunConfig(profile="paper", arch=arch, sensor="camera", filter=filt)
    res = simulate(cfg, np.array([[12.70, 1.27, 0.94]]), seed=7)
    assert res.outcome[0] == Outcome.DOCKED
    return {k: float(v[0]) / CM_M for k, v in res.metrics.items() if k in ("fuel_l1_mps", "contact_speed_l1_mps")}


@pytest.mark.slow
@pytest.mark.parametrize("filt, paper_fuel_cm_s", [("none", 2.65), ("kalman", 2.60)])
def test_deliberative_camera_rows(circles, filt, paper_fuel_cm_s):
    assert abs(_paper_row("deliberative", filt)["fuel_l1_mps"] - paper_fuel_cm_s) < 0.1


def _reactive_fuel_cm_s(sensor: str, filt: str) -> float:
    res = simulate(RunConfig(profile="paper", arch="reactive", sensor=sensor, filter=filt),
                   np.array([[12.70, 1.27, 0.94]]), seed=7)
    return float(res.metrics["fuel_l1_mps"][0]) / CM_M


@pytest.mark.slow
def test_reactive_camera_kalman_row(circles):
    row = _paper_row("reactive", "kalman")
    assert 26.44 / 2 < row["fuel_l1_mps"] < 26.44 * 2  # Table III: 26.44 cm/s
    assert row["contact_speed_l1_mps"] < 1.0  # Table III: 0.70 cm/s; exact 0.15
    # Table III's order at the filtered end: laser+Kalman > camera+Kalman > exact
    assert _reactive_fuel_cm_s("laser", "kalman") > row["fuel_l1_mps"] > _reactive_fuel_cm_s("exact", "none")


@pytest.mark.slow
def test_reactive_camera_row_has_the_papers_fuel_and_order(circles):
    # the image noise fitted to the authors' log is what makes the reactive camera row: noise-free
    # frames give 30 cm/s, under half the paper's 116.65
    row = _paper_row("reactive", "none")
    assert 116.65 / 2 < row["fuel_l1_mps"] < 116.65 * 2  # Table III: 116.65 cm/s
    assert row["contact_speed_l1_mps"] < 1.0  # Table III: 0.16 cm/s
    # Table III's order: laser > camera > laser+Kalman
    assert _reactive_fuel_cm_s("laser", "none") > row["fuel_l1_mps"] > _reactive_fuel_cm_s("laser", "kalman")


def test_velocity_check_only_where_fixes_can_show_it():
    from proxops.sim import Model

    for sensor, checked in (("camera-centroids", True), ("camera-circles", False), ("camera-pnp", False),
                            ("laser", False), ("exact", False)):
        nav = Model.build(RunConfig(profile="physical", arch="reactive", sensor=sensor)).navigator
        assert (nav.check is not None) == checked, sensor
    nav = Model.build(RunConfig(profile="physical", arch="reactive", sensor="camera", filter="cw-kalman")).navigator
    assert nav.check is None  # the 6-state filter estimates the velocity from the fixes itself


# ---- the image noise fitted to a logged trial (`proxops.truth.camera.calibrate`)
def test_range_error_stats_by_hand():
    from proxops.truth.camera.calibrate import range_error_stats
    from proxops.units import IN_M

    x_in = np.array([150.0, 150.0, 150.0, 250.0, 250.0, 450.0])
    est_in = np.array([140.0, 144.0, 145.0, 250.0, 254.0, 0.0])  # steps of 4, 1, 105, 4, 254 in: a jump is > 2 in
    st = range_error_stats(x_in * IN_M, est_in * IN_M, ((100.0, 200.0), (200.0, 300.0), (300.0, 400.0)))
    np.testing.assert_allclose(st[0], [-7.0, np.std([-10.0, -6.0, -5.0]), 1 / 3], rtol=1e-12)
    # 250 after 145: a jump; 254 after 250: a jump
    np.testing.assert_allclose(st[1], [2.0, 2.0, 1.0], rtol=1e-12)
    assert np.isnan(st[2]).all()  # no step in the band
    from proxops.truth.camera.calibrate import stats_misfit

    log = np.array([[-7.0, 10.0, 0.5], [2.0, 2.0, 0.0], [np.nan] * 3])  # a log that never reached the third band
    sim = np.array([[-2.0, 5.0, 0.25], [2.0, 2.0, 0.0], [1.0, 1.0, 1.0]])
    # first band: ((5/10)^2 + (5/10)^2 + (0.25/0.5)^2); second: 0; the third left out
    assert stats_misfit(sim, log) == pytest.approx(0.75 / 2, rel=1e-12)
    assert stats_misfit(np.full((3, 3), np.nan), log) == pytest.approx(1e6, rel=1e-12)


def test_read_log_names_the_file_and_columns(tmp_path):
    from proxops.truth.camera.calibrate import read_log

    bad = tmp_path / "log.csv"
    bad.write_text("step_index,x_in\n0,1\n")
    with pytest.raises(ValueError, match=r"log\.csv.*est_x_in"):
        read_log(bad)
    with pytest.raises(ValueError, match="none.csv"):
        read_log(tmp_path / "none.csv")
    good = tmp_path / "good.csv"
    good.write_text("step_index,x_in,y_in,z_in,vx_in_s,vy_in_s,vz_in_s,est_x_in,est_y_in,est_z_in\n"
                    "3,100,10,-5,-1,0,0,98,10,-5\n")
    log = read_log(good)
    np.testing.assert_allclose(log["r_m"], [[2.54, 0.254, -0.127]], rtol=1e-12)
    np.testing.assert_allclose(log["est_r_m"][0, 0], 2.4892, rtol=1e-12)
    assert log["step"].tolist() == [3]


@pytest.mark.slow
def test_fit_exposure_recovers_the_noise_of_a_log_made_with_it(circles):
    # a "log" made by this camera + filter at one exposure, along a straight approach from 3.5 m;
    # the fit must pick that exposure out of three an order of magnitude apart
    from proxops import params
    from proxops.truth.camera.calibrate import filtered_estimates, fit_exposure
    from proxops.truth.camera.optics import REFERENCE_EXPOSURE_S

    k = 240
    x = np.linspace(3.5, 0.6, k)
    r = np.stack([x, 0.08 + 0.0 * x, -0.05 + 0.0 * x], axis=1)
    v = np.tile([-(3.5 - 0.6) / (0.1 * k), 0.0, 0.0], (k, 1))
    step = np.arange(k, dtype=np.int64)
    true_exposure = 1e-4
    p = params.apply(profiles.PAPER, {"camera_optics": True, "camera_exposure_s": true_exposure,
                                      "camera_gain": REFERENCE_EXPOSURE_S / true_exposure})
    est = filtered_estimates(p.sensor("camera"), p.estimator("kalman"), r, v, step, key=11)
    log = {"step": step, "r_m": r, "v_mps": v, "est_r_m": est}
    fit = fit_exposure(profiles.PAPER, log, [5e-3, 1e-4, 1e-5], key=12)  # other frames' noise than the log's
    assert fit["exposure_s"] == true_exposure, fit["table"]


@pytest.mark.slow
@pytest.mark.parametrize("exposure, own_process", [("0", True), ("-1e-3", False), ("1e-6", False)])  # not positive; a gain past its range
def test_the_exposure_fit_refuses_impossible_exposures_with_exit_2(tmp_path, exposure, own_process, monkeypatch, capsys):
    # one through a Python of its own (`python -m`, as a user runs it); the others in this process: the same code
    import runpy
    import subprocess
    import sys
    import warnings

    log = tmp_path / "log.csv"
    log.write_text("step_index,x_in,y_in,z_in,vx_in_s,vy_in_s,vz_in_s,est_x_in,est_y_in,est_z_in\n"
                   "3,100,10,-5,-1,0,0,98,10,-5\n")
    module = "proxops.truth.camera.calibrate"
    if own_process:
        res = subprocess.run([sys.executable, "-m", module, str(log), "5e-3", exposure], capture_output=True, text=True, timeout=120)
        status, out, err = res.returncode, res.stdout, res.stderr
    else:
        monkeypatch.setattr(sys, "argv", [module, str(log), "5e-3", exposure])
        with pytest.raises(SystemExit) as exited, warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # runpy: the module is imported already
            runpy.run_module(module, run_name="__main__")
        status = exited.value.code
        out, err = capsys.readouterr()
    assert status == 2, err
    assert "Traceback" not in err and "exposure" in err and out == ""
