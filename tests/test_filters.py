"""The 6-state CW Kalman filter and sensor fusion: why the filter's model is right.

- Properties (hypothesis): the covariance stays exactly symmetric and positive
  semi-definite over any sequence of predicts, updates, dropouts and burns.
- The burn noise the filter adds equals the spread of the IMU's reports (the model
  `MemsIMU` draws from), and a coast adds none because the truth moves by the same
  CW transition the filter predicts with.
- Consistency: over a Monte Carlo of laser trials (physical profile, deliberative
  controller) the mean normalised estimation error squared of position and velocity
  lies in the chi-square 95 % band for 6 degrees of freedom and that many trials.
- The 6-state filter's position error is lower than the paper's per-axis filter's on
  the same trials (same draws).
- Batched equals single-trial, bit for bit.
- Fusion: a fused batch carries each sensor's part; a camera dropout leaves the laser
  update exactly.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.stats import chi2

from egl_helpers import renderer_or_skip
from proxops import profiles
from proxops.gnc.cw_kalman import CWKalman, fuse_position, propagate_cov
from proxops.gnc.estimators import ESTIMATORS, PassThrough, RandomWalkKalman
from proxops.gnc.navigation import Navigator
from proxops.rng import Stream, trial_keys
from proxops.sim import Model, RunConfig, init_state, simulate, step
from proxops.truth.sensors import Dropout, FusedSensor, MeasurementBatch, fuse_batches

PHYS = profiles.PHYSICAL
IC_M = (2.54, 1.27, 0.94)
"""The paper's Tables II-III initial offset (254, 127, 94 cm)."""


def _batch(z, valid, sigma, sigma_rel=None):
    z = np.asarray(z, float)
    valid = np.asarray(valid, bool)
    return MeasurementBatch(np.where(valid[:, None], z, np.nan), valid, np.broadcast_to(sigma, z.shape).copy(),
                            np.where(valid, 0, int(Dropout.NO_MARKERS)).astype(np.int8), sigma_rel)


def _navigator():
    return Navigator(CWKalman.for_profile(PHYS), PHYS.n_radps, PHYS.dt_s)


def _psd_ok(p, scale):
    """Exactly symmetric; eigenvalues non-negative up to rounding of the largest entry the
    trial's covariance has held (`scale`, (n,)): an exact fix (sigma 0) zeroes a variance,
    leaving rounding residue of what was there."""
    assert np.array_equal(p, p.transpose(0, 2, 1)), "covariance not exactly symmetric"
    eig = np.linalg.eigvalsh(p)
    assert (eig >= -1e-12 * scale[:, None]).all(), (eig.min(axis=1), scale)


def test_registered_and_built_from_the_profile():
    assert "cw-kalman" in ESTIMATORS
    kf = PHYS.estimator("cw-kalman")
    imu = PHYS.imu
    assert (kf.vrw_mps_per_sqrt_s, kf.bias_mps2, kf.scale_error, kf.thrust_accel_mps2) == (
        imu.vrw_mps_per_sqrt_s, imu.bias_mps2, imu.scale_error, imu.thrust_accel_mps2)
    tuned = PHYS.with_params({"imu_vrw_mps_per_sqrt_s": 1e-3}).estimator("cw-kalman")
    assert tuned.vrw_mps_per_sqrt_s == 1e-3  # --set reaches the filter's model
    with pytest.raises(ValueError, match="paper profile"):
        profiles.PAPER.estimator("cw-kalman")


SIGMA_M = st.one_of(st.just(0.0), st.floats(1e-6, 0.5))
SIGMA_REL = st.one_of(st.just(0.0), st.floats(1e-6, 0.1))
DV_MPS = st.one_of(st.just(0.0), st.floats(1e-9, 0.03), st.floats(-0.03, -1e-9))
OPS = st.lists(
    st.one_of(
        st.tuples(st.just("predict"), st.integers(1, 60)),
        st.tuples(st.just("burn"), st.lists(DV_MPS, min_size=9, max_size=9)),
        st.tuples(st.just("update"), st.lists(st.floats(-10.0, 10.0), min_size=9, max_size=9),
                  st.lists(st.booleans(), min_size=3, max_size=3), SIGMA_M, SIGMA_REL),
    ),
    min_size=1, max_size=25,
)
"""Filter operations in any order. A fix's sigma is exact (0) or a sensor's, a micrometre up: between the two the
Kalman gain of a fix after an exact one is rounding over rounding (a sigma of 1e-38 m is no sensor). A burn's
components are 0 or from a nanometre per second up: a burn of 1e-306 m/s (no thruster) leaves variances in the
subnormal range, where the rounding bound relative to the largest entry underflows to 0."""


@pytest.mark.slow
@given(OPS)
def test_covariance_stays_symmetric_positive_semidefinite(ops):
    nav = _navigator()
    mem = nav.init_memory(np.tile(IC_M, (3, 1)), np.zeros((3, 3)))
    scale = np.zeros(3)
    for op in ops:
        if op[0] == "predict":
            for _ in range(op[1]):
                mem = nav.propagate(mem)
        elif op[0] == "burn":
            mem = nav.burn(mem, np.reshape(op[1], (3, 3)))
        else:
            _, z, valid, sigma, rel = op
            mem = nav.sense(mem, _batch(np.reshape(z, (3, 3)), valid, sigma, np.full((3, 3), rel)))
        scale = np.maximum(scale, np.abs(mem["cov_rv"]).max(axis=(1, 2)))
        _psd_ok(mem["cov_rv"], scale)
        assert np.isfinite(mem["v_mps"]).all()
        assert np.isfinite(mem["x_m"][mem["started"]]).all()


def test_a_dropout_predicts_only_and_the_first_fix_initialises():
    nav = _navigator()
    mem = nav.burn(nav.init_memory(np.tile(IC_M, (2, 1)), np.zeros((2, 3))), np.full((2, 3), 0.01))
    mem = nav.propagate(mem)
    out = nav.sense(mem, _batch([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]], [True, False], 0.05))
    assert out["started"].tolist() == [True, False]
    np.testing.assert_array_equal(out["x_m"][0], [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(out["cov_rv"][0, :3, :3], np.diag([0.05**2] * 3))
    assert not out["cov_rv"][0, :3, 3:].any()  # the fix is independent of the velocity error
    np.testing.assert_array_equal(out["cov_rv"][0, 3:, 3:], mem["cov_rv"][0, 3:, 3:])
    for key in ("x_m", "v_mps", "cov_rv"):  # the dropout: nothing changes
        np.testing.assert_array_equal(out[key][1], mem[key][1])


def test_burn_variance_is_the_spread_of_the_imu_reports():
    # The filter's q = (dv s_sigma)^2 + (tau b_sigma)^2 + vrw^2 tau must be the variance of
    # dv_reported - dv over the IMU's own draws (scale and bias fresh per trial here).
    prof = PHYS.with_params({"imu_scale_error": 0.01})  # a poor scale factor, so its term shows beside the random walk
    imu, kf, n = prof.imu, prof.estimator("cw-kalman"), 200_000
    dv = np.tile([0.0254, -0.004, 0.0], (n, 1))
    keys = trial_keys(5, np.arange(n))
    mem = imu.init_memory(Stream(keys["imu"]))
    err = imu.report(dv, mem, Stream(keys["imu"]), np.full(n, 3)) - dv
    q = kf.burn_variance(dv[:1])[0]
    np.testing.assert_allclose(err.var(axis=0), q, rtol=0.02)
    assert err.var(axis=0)[0] > 2.0 * err.var(axis=0)[2]  # the scale-factor term shows on the burn's own axis
    np.testing.assert_array_equal(kf.burn_variance(np.zeros((1, 3))), 0.0)  # no burn, no noise


def test_predict_is_the_cw_transition_of_the_covariance():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(4, 6, 6))
    p = a @ a.transpose(0, 2, 1)
    phi = CWKalman.for_profile(PHYS).phi
    np.testing.assert_allclose(propagate_cov(p, phi), phi @ p @ phi.T, rtol=1e-12, atol=1e-12)


def test_kernels_batched_equal_single_trial_bit_for_bit():
    rng = np.random.default_rng(2)
    n = 7
    a = rng.normal(size=(n, 6, 6))
    p = a @ a.transpose(0, 2, 1)
    x, v, z = rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    sigma, rel = rng.uniform(0.01, 0.2, (n, 3)), np.full((n, 3), 0.05)
    valid, started = rng.random(n) < 0.7, rng.random(n) < 0.7
    phi = CWKalman.for_profile(PHYS).phi
    batch = fuse_position(x, v, propagate_cov(p, phi), started, z, sigma, valid, rel)
    for i in range(n):
        one = fuse_position(x[i:i + 1], v[i:i + 1], propagate_cov(p[i:i + 1], phi), started[i:i + 1], z[i:i + 1],
                            sigma[i:i + 1], valid[i:i + 1], rel[i:i + 1])
        for b, o in zip(batch, one):
            assert np.array_equal(b[i:i + 1], o, equal_nan=True)


def test_engine_batched_equals_single_trial():
    cfg = RunConfig(profile="physical", arch="deliberative", sensor="laser", filter="cw-kalman", max_time_s=40.0)
    r0 = np.array([IC_M, (2.0, -0.5, 0.3), (1.0, 0.2, -0.2)])
    ids = np.array([4, 9, 17])
    both = simulate(cfg, r0, seed=3, trial_ids=ids, record=True).trajectory
    for i in range(3):
        one = simulate(cfg, r0[i:i + 1], seed=3, trial_ids=ids[i:i + 1], record=True).trajectory
        rows = both["trial_id"] == ids[i]
        for col in ("est_x_m", "est_y_m", "est_z_m", "est_vx_mps", "est_vy_mps", "est_vz_mps", "x_m", "vz_mps"):
            assert np.array_equal(both[col][rows], one[col], equal_nan=True), col


N_MC = 200
NEES_TIMES_S = (10.0, 40.0, 80.0)
"""Before the first trial docks (about 110 s from the initial offset)."""


@pytest.fixture(scope="module")
def laser_mc():
    """Position and velocity errors and covariances at `NEES_TIMES_S` of `N_MC` laser trials (cw-kalman)."""
    model = Model.build(RunConfig(profile="physical", arch="deliberative", sensor="laser", filter="cw-kalman"))
    s = init_state(model, np.tile(IC_M, (N_MC, 1)), seed=2026)
    at = {int(round(t / model.dt_s)): t for t in NEES_TIMES_S}
    out = {}
    while len(out) < len(at):
        s = step(model, s)
        k = int(s.step[0])
        if k in at:
            assert (s.outcome == 0).all(), "a trial finished before the NEES times"
            e = np.concatenate([s.nav["x_m"] - s.r_lvlh_m, s.nav["v_mps"] - s.v_lvlh_mps], axis=1)
            out[at[k]] = (e, s.nav["cov_rv"].copy())
    return out


@pytest.mark.parametrize("t_s", NEES_TIMES_S)
def test_nees_is_consistent(laser_mc, t_s):
    # Mean NEES of N trials is chi2(6 N) / N when the filter's covariance is right
    # (the errors are independent across trials): its 95 % band.
    e, p = laser_mc[t_s]
    nees = np.einsum("ni,ni->n", e, np.linalg.solve(p, e[:, :, None])[:, :, 0])
    lo, hi = chi2.ppf([0.025, 0.975], 6 * N_MC) / N_MC
    assert lo <= nees.mean() <= hi, (t_s, nees.mean(), lo, hi)


@pytest.mark.slow
def test_position_error_lower_than_the_per_axis_filter():
    # The same 200 trials (same seed and draw ids: the same laser and IMU noise at the start).
    r0 = np.tile(IC_M, (N_MC, 1))
    rms = {}
    for filt in ("kalman", "cw-kalman"):
        tr = simulate(RunConfig(profile="physical", arch="deliberative", sensor="laser", filter=filt), r0, seed=2026,
                      record=True).trajectory
        e = np.stack([tr["est_x_m"] - tr["x_m"], tr["est_y_m"] - tr["y_m"], tr["est_z_m"] - tr["z_m"]], axis=1)
        rms[filt] = float(np.sqrt(np.nanmean(np.sum(e * e, axis=1))))
    assert rms["cw-kalman"] < 0.8 * rms["kalman"], rms


# ---- fusion
def test_fused_batch_takes_the_most_precise_valid_part():
    laser = _batch([[1.0, 0, 0], [2.0, 0, 0], [3.0, 0, 0]], [True, True, True], 0.1, np.full((3, 3), 0.05))
    camera = _batch([[1.1, 0, 0], [2.1, 0, 0], [3.1, 0, 0]], [True, False, True], np.array([[0.01] * 3, [0.01] * 3, [1.0] * 3]))
    fused = fuse_batches((laser, camera))
    assert fused.parts == (laser, camera)
    np.testing.assert_array_equal(fused.r_lvlh_m[:, 0], [1.1, 2.0, 3.0])
    assert fused.valid.all() and not fused.reason.any()
    np.testing.assert_array_equal(fused.sigma_rel, [[0.0] * 3, [0.05] * 3, [0.05] * 3])
    none = fuse_batches((_batch(np.zeros((1, 3)), [False], 0.1), _batch(np.zeros((1, 3)), [False], 0.1)))
    assert not none.valid[0] and none.reason[0] == Dropout.NO_MARKERS
    held = PassThrough().update(PassThrough().init_memory(3), fused)
    np.testing.assert_array_equal(held["x_m"], fused.r_lvlh_m)


@pytest.mark.parametrize("filt", ["cw-kalman", "kalman"])
def test_camera_dropout_leaves_the_laser_update(filt):
    est = PHYS.estimator(filt)
    nav = Navigator(est, PHYS.n_radps, PHYS.dt_s)
    mem = nav.propagate(nav.init_memory(np.tile(IC_M, (2, 1)), np.zeros((2, 3))))
    mem = nav.sense(mem, _batch(np.tile(IC_M, (2, 1)), [True, True], 0.05))
    mem = nav.propagate(nav.burn(mem, np.full((2, 3), 0.01)))
    laser = _batch([[2.5, 1.2, 0.9], [2.6, 1.3, 1.0]], [True, True], 0.04, np.full((2, 3), 0.05))
    camera_out = _batch(np.zeros((2, 3)), [False, False], np.nan)
    alone, fused = nav.sense(mem, laser), nav.sense(mem, fuse_batches((laser, camera_out)))
    for key in alone:
        np.testing.assert_array_equal(alone[key], fused[key])
    camera = _batch([[2.55, 1.25, 0.95], [2.55, 1.25, 0.95]], [True, True], 0.002)
    both = nav.sense(mem, fuse_batches((laser, camera)))
    assert np.all(np.abs(both["x_m"] - camera.r_lvlh_m) < np.abs(alone["x_m"] - camera.r_lvlh_m))


def test_per_axis_filter_on_one_part_is_its_plain_update():
    kf = RandomWalkKalman(use_reported_sigma=True)
    mem = kf.init_memory(3)
    for z in ([1.0, 2.0, 3.0], [1.1, 2.1, 2.9]):
        m = _batch(np.tile(z, (3, 1)), [True, False, True], 0.05)
        a, b = kf.update(mem, m), kf.update(mem, fuse_batches((m,)))
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])
        mem = a


def test_laser_dispersions_reach_the_fused_laser():
    from proxops import params

    fused = FusedSensor((PHYS.laser, object()))
    parts = params.trial_components({"sensor": fused, "thruster": PHYS.thruster, "imu": PHYS.imu},
                                    {"laser_error": np.array([0.2, 0.3])})
    inner = parts["sensor"].sensors
    np.testing.assert_array_equal(inner[0].rel_error, [[0.2], [0.3]])
    assert inner[1] is fused.sensors[1]


@pytest.fixture(scope="module")
def gl_ok():
    renderer_or_skip()


@pytest.mark.slow
def test_laser_camera_docks_and_the_camera_tightens_the_estimate(gl_ok):
    cfg = {"profile": "physical", "arch": "deliberative", "filter": "cw-kalman"}
    r0 = np.array([IC_M])
    err = {}
    for sensor in ("laser", "laser+camera"):
        res = simulate(RunConfig(sensor=sensor, **cfg), r0, seed=3, record=True)
        assert res.outcome[0] == 1, sensor  # docked: the laser carries the blind last centimetres
        tr = res.trajectory
        e = np.stack([tr["est_x_m"] - tr["x_m"], tr["est_y_m"] - tr["y_m"], tr["est_z_m"] - tr["z_m"]], axis=1)
        err[sensor] = float(np.sqrt(np.nanmean(np.sum(e * e, axis=1))))
    assert err["laser+camera"] < 0.5 * err["laser"], err
