"""Thrusters, sensors, the Kalman filter and the random streams, each against its stated rule."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from proxops.gnc.estimators import PassThrough, RandomWalkKalman
from proxops.rng import Stream, trial_keys
from proxops.truth.imu import MemsIMU
from proxops.truth.sensors import ExactSensor, LaserSensor, MeasurementBatch
from proxops.truth.thrusters import PaperThruster, PhysicalThruster
from proxops.units import IN_M


def stream(n, seed=0):
    return Stream(trial_keys(seed, np.arange(n))["thruster"])


def meas(z, valid, sigma=None):
    z = np.asarray(z, dtype=float)
    valid = np.asarray(valid, bool)
    sig = np.zeros_like(z) if sigma is None else np.broadcast_to(sigma, z.shape)
    return MeasurementBatch(np.where(valid[:, None], z, np.nan), valid, sig, np.where(valid, 0, 1).astype(np.int8))


def test_streams_are_addressable():
    keys = trial_keys(5, np.arange(10))
    s = Stream(keys["sensor"])
    full = s.uniform(3, 4)
    sub = s.take(np.array([7, 2])).uniform(3, 4)
    np.testing.assert_array_equal(sub, full[[7, 2]])
    # a trial's key does not depend on which batch it is in
    np.testing.assert_array_equal(trial_keys(5, np.array([7]))["sensor"], keys["sensor"][[7]])
    assert not np.array_equal(keys["sensor"], keys["thruster"])
    u = Stream(trial_keys(1, np.arange(20000))["sensor"]).uniform(0, 2)
    assert 0.0 <= u.min() and u.max() < 1.0 and abs(u.mean() - 0.5) < 0.01


@pytest.mark.slow
def test_paper_thruster_rules():
    th = PaperThruster()
    m = th.min_speed_mps
    v = np.zeros((6, 3))
    v[:, 0] = 0.01
    des = np.zeros((6, 3))
    des[0] = [0.02, 0.0, 0.0]  # real change: desired x (1 +- 1e-5)
    des[1] = [0.01 + 0.3 * m, 0.0, 0.0]  # change below m/2: held
    des[2] = [0.01 + 0.7 * m, 0.0, 0.0]  # change in [m/2, m): one pulse of m
    des[3] = [0.5 * m, 0.0, 0.0]  # desired below m: U(-e_abs, e_abs)
    des[4] = [1.0, 1.0, 0.0]  # L1 above 1 in/s: scaled to 1 in/s
    des[5] = [-0.01, 0.0, 0.0]
    out, _ = th.actuate(v, v, des, np.ones(6, bool), stream(6), 0)
    assert abs(out[0, 0] / 0.02 - 1) <= 1e-5
    assert out[1, 0] == 0.01
    assert abs((out[2, 0] - 0.01) / m - 1) <= 1e-5
    assert abs(out[3, 0]) <= th.abs_error_mps
    np.testing.assert_allclose(np.abs(out[4]).sum(), IN_M, rtol=2e-5)
    assert abs(out[5, 0] / -0.01 - 1) <= 1e-5
    assert np.all(np.abs(out[:4, 1:]) <= th.abs_error_mps)  # zero desired axes jitter within e_abs


@pytest.mark.slow
def test_physical_thruster_limits():
    th = PhysicalThruster()
    dv = np.array([[0.5 * th.min_impulse_mps, 0.001, -1.0]])
    out, _ = th.actuate(np.zeros((1, 3)), np.zeros((1, 3)), dv, np.ones(1, bool), stream(1), 0)
    assert out[0, 0] == 0.0  # below the minimum impulse bit
    assert abs(out[0, 1] - 0.001) <= 1e-5 * 0.001 + th.abs_error_mps
    assert abs(out[0, 2] + th.max_dv_per_burn_mps) <= 1e-5 * th.max_dv_per_burn_mps + th.abs_error_mps


def test_exact_sensor():
    r = np.random.default_rng(0).normal(size=(4, 3))
    m = ExactSensor().measure(r, r * 0, stream(4), 0)
    np.testing.assert_array_equal(m.r_lvlh_m, r)
    assert m.valid.all() and not m.reason.any()


@pytest.mark.slow
def test_laser_two_step_uniform_noise():
    # paper V-B2: (p + U(-e, e)) * U(1 - e, 1 + e), e = 0.1 (inches for the additive step)
    n = 40000
    p = np.tile([10.0, 0.0, -1.0], (n, 1))
    m = LaserSensor().measure(p, p * 0, Stream(trial_keys(3, np.arange(n))["sensor"]), 0)
    err = m.r_lvlh_m - p
    assert np.all(np.abs(err[:, 1]) <= 0.1 * IN_M * 1.1 + 1e-15)
    assert np.all(np.abs(err[:, 0]) <= 0.1 * IN_M * 1.1 + 1.0 + 1e-12)
    sd_expected = np.sqrt((0.1 * IN_M) ** 2 / 3 + (10 * 0.1) ** 2 / 3)
    assert abs(err[:, 0].std() / sd_expected - 1) < 0.02
    assert abs(err[:, 0].mean()) < 0.01
    assert abs(np.median(m.sigma_m[:, 0]) / sd_expected - 1) < 0.02  # stated from the measured range, close to the truth's


def test_laser_dropouts():
    n = 20000
    laser = LaserSensor(dropout_prob=0.25)
    m = laser.measure(np.ones((n, 3)), np.zeros((n, 3)), Stream(trial_keys(3, np.arange(n))["sensor"]), 0)
    assert abs((~m.valid).mean() - 0.25) < 0.02
    assert np.isnan(m.r_lvlh_m[~m.valid]).all()
    assert (m.reason[~m.valid] > 0).all() and (m.reason[m.valid] == 0).all()


def test_kalman_initialises_on_first_measurement_and_coasts_through_dropouts():
    kf = RandomWalkKalman()
    mem = kf.init_memory(2)
    z = np.array([[1.0, 2.0, 3.0], [np.nan, np.nan, np.nan]])
    mem = kf.update(mem, meas(z, [True, False]))
    x = mem["x_m"]
    np.testing.assert_array_equal(x[0], z[0])
    assert np.isnan(x[1]).all() and not mem["started"][1]
    p_before = mem["p_m2"][0].copy()
    mem = kf.update(mem, meas(z, [False, False]))  # dropout: predict only
    np.testing.assert_array_equal(mem["x_m"][0], z[0])
    np.testing.assert_allclose(mem["p_m2"][0], p_before + kf.q_m2)


def test_kalman_is_pure():
    kf = RandomWalkKalman()
    mem = kf.init_memory(1)
    before = {k: a.copy() for k, a in mem.items()}
    kf.update(mem, meas([[1.0, 2.0, 3.0]], [True]))
    for k, a in mem.items():
        np.testing.assert_array_equal(a, before[k])


def test_kalman_uses_the_reported_sigma():
    # Weighing by the stated sigma must equal the fixed-R filter with R = sigma^2, trial by trial:
    # two trials with different stated noise follow two different fixed-R filters.
    g = np.random.default_rng(4)
    zs = g.normal(size=(40, 2, 3))
    sig = np.array([[0.01, 0.02, 0.03], [0.5, 0.5, 0.5]])
    kf = RandomWalkKalman(use_reported_sigma=True)
    mem = kf.init_memory(2)
    for z in zs:
        mem = kf.update(mem, meas(z, [True, True], sig))
    for i in range(2):
        for axis in range(3):
            fixed = RandomWalkKalman(r_m2=sig[i, axis] ** 2)
            ref = fixed.init_memory(1)
            for z in zs:
                ref = fixed.update(ref, meas(np.full((1, 3), z[i, axis]), [True]))
            assert mem["x_m"][i, axis] == pytest.approx(ref["x_m"][0, 0], rel=1e-12)
            assert mem["p_m2"][i, axis] == pytest.approx(ref["p_m2"][0, 0], rel=1e-12)
    assert abs(mem["x_m"][0, 0] - zs[-1, 0, 0]) < abs(mem["x_m"][1, 0] - zs[-1, 1, 0])  # the precise sensor is followed closely
    plain = RandomWalkKalman()  # the paper's filter ignores the stated sigma
    a = plain.update(plain.init_memory(2), meas(np.zeros((2, 3)), [True, True], sig))
    a = plain.update(a, meas(np.ones((2, 3)), [True, True], sig))
    assert a["x_m"][0, 0] == a["x_m"][1, 0]


def test_laser_states_its_noise_from_the_measurement_not_the_truth():
    laser = LaserSensor()
    n = 2000
    r = np.tile([10.0, 0.0, 0.0], (n, 1))
    m = laser.measure(r, r * 0, Stream(trial_keys(3, np.arange(n))["sensor"]), 0)
    expect = np.sqrt(laser.abs_error_m**2 / 3 + (m.r_lvlh_m * laser.rel_error) ** 2 / 3)
    np.testing.assert_allclose(m.sigma_m, expect, rtol=1e-12)
    assert np.ptp(m.sigma_m[:, 0]) > 0.01  # varies with the measured range, though the truth is fixed


@pytest.mark.slow
def test_mems_imu_reports_burns_with_errors_of_the_stated_size():
    imu = MemsIMU()
    n = 20000
    keys = trial_keys(2, np.arange(n))["imu"]
    mem = imu.init_memory(Stream(keys))
    assert abs(np.std(mem["imu_scale"]) / imu.scale_error - 1) < 0.03
    assert abs(np.std(mem["imu_bias_mps2"]) / imu.bias_mps2 - 1) < 0.03
    dv = np.zeros((n, 3))
    dv[:, 0] = 0.01  # a 0.2 s burn at 0.05 m/s^2
    dv[: n // 2] = 0.0  # half the trials do not burn: nothing reported
    rep = imu.report(dv, mem, Stream(keys), 7)
    assert (rep[: n // 2] == 0.0).all()
    err = rep[n // 2 :] - dv[n // 2 :]
    tau = 0.01 / imu.thrust_accel_mps2
    # y and z: bias * tau plus white noise of sigma vrw * sqrt(tau); x adds the scale-factor error
    expect_yz = np.sqrt((imu.bias_mps2 * tau) ** 2 + imu.vrw_mps_per_sqrt_s**2 * tau)
    assert abs(np.std(err[:, 1]) / expect_yz - 1) < 0.05
    expect_x = np.sqrt(expect_yz**2 + (imu.scale_error * 0.01) ** 2)
    assert abs(np.std(err[:, 0]) / expect_x - 1) < 0.05
    # the noise is fresh per burn, the bias and scale are fixed per trial
    rep2 = imu.report(dv, mem, Stream(keys), 8)
    assert not np.array_equal(rep, rep2)
    quiet = MemsIMU(vrw_mps_per_sqrt_s=0.0)  # bias and scale only: the same error at every burn of a trial
    a, b = quiet.report(dv, mem, Stream(keys), 7), quiet.report(dv, mem, Stream(keys), 8)
    np.testing.assert_array_equal(a, b)
    assert (a[n // 2 :] != dv[n // 2 :]).all()


@pytest.mark.slow
@given(st.lists(st.floats(-50, 50), min_size=1, max_size=60), st.lists(st.booleans(), min_size=60, max_size=60))
def test_kalman_variance_stays_positive_and_bounded(zs, valid):
    # Per-axis filter: its covariance is diagonal, so symmetric; it must stay positive and
    # never exceed the prior plus accumulated process noise.
    kf = RandomWalkKalman()
    mem = kf.init_memory(1)
    for i, z in enumerate(zs):
        mem = kf.update(mem, meas(np.full((1, 3), z), [valid[i] or i == 0]))
        p = mem["p_m2"]
        assert np.all(p > 0) and np.all(np.isfinite(mem["x_m"]))
        assert np.all(p <= kf.p0_m2 + (i + 1) * kf.q_m2 + 1e-18)


def test_kalman_steady_state_gain():
    kf = RandomWalkKalman()
    mem = kf.init_memory(1)
    for _ in range(500):
        mem = kf.update(mem, meas(np.zeros((1, 3)), [True]))
    q, r = kf.q_m2, kf.r_m2
    s = (q + np.sqrt(q * q + 4 * q * r)) / 2  # steady-state predicted variance
    np.testing.assert_allclose(mem["p_m2"][0, 0], s * r / (s + r), rtol=1e-9)


def test_passthrough_holds_last_valid():
    pt = PassThrough()
    mem = pt.init_memory(1)
    mem = pt.update(mem, meas(np.ones((1, 3)), [True]))
    mem = pt.update(mem, meas(np.full((1, 3), np.nan), [False]))
    np.testing.assert_array_equal(mem["x_m"], np.ones((1, 3)))


def test_stream_limit():
    with pytest.raises(ValueError):
        stream(1).uniform(0, 99)
