"""The far-range lidar (`proxops.truth.sensors.LidarSensor`) and its hand-over to the laser (`lidar+laser`).

The lidar states its noise as range and bearing sigmas; these tests read its fixes back into range, azimuth and
elevation with their own conversion and check the errors' means, spreads and independence against the stated
sigmas, the Cartesian spread against the sigmas the batch states, the maximum range, the hand-over range, and
closed-loop approaches that dock from 100 m.
"""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from proxops import _fused, profiles
from proxops.cli import app
from proxops.rng import Stream, trial_keys
from proxops.sim import RunConfig, simulate
from proxops.sim.model import Model
from proxops.sim.step import init_state
from proxops.truth.measurements import Dropout
from proxops.truth.sensors import HandoverSensor, LaserSensor, LidarSensor
from route_helpers import fused_against_step_loop

cli = CliRunner()


def _stream(n: int, seed: int = 3) -> Stream:
    return Stream(trial_keys(seed, np.arange(n))["sensor"])


def _polar(p: np.ndarray):
    """Range, azimuth about z from x, elevation from the x-y plane: this test's own conversion."""
    rho = np.linalg.norm(p, axis=1)
    return rho, np.arctan2(p[:, 1], p[:, 0]), np.arcsin(p[:, 2] / rho)


@pytest.mark.slow  # 40,000 draws: the compiled loop
@pytest.mark.parametrize("where,lidar", [
    # far: the range's proportional part dominates; an off-axis line of sight (every LVLH axis sees each error)
    ((1200.0, -900.0, 500.0), LidarSensor()),
    # near: the constant part dominates
    ((6.0, 3.0, -2.0), LidarSensor()),
    # other settings, each part of a size the others cannot hide
    ((300.0, 400.0, -1200.0), LidarSensor(range_sigma_m=0.3, range_sigma_rel=1e-3, bearing_sigma_rad=2e-3)),
])
def test_the_lidar_errors_have_the_stated_means_and_sigmas(where, lidar):
    n = 40000
    p = np.tile(where, (n, 1))
    m = lidar.measure(p, 0 * p, _stream(n), 5)
    assert m.valid.all() and m.sigma_rel is None
    rho0, az0, el0 = _polar(p[:1])
    rho, az, el = _polar(m.r_lvlh_m)
    s_rho = np.hypot(lidar.range_sigma_m, lidar.range_sigma_rel * rho0[0])
    errors = np.column_stack([rho - rho0, az - az0, el - el0])
    sigmas = np.array([s_rho, lidar.bearing_sigma_rad, lidar.bearing_sigma_rad])
    z = errors / sigmas
    assert np.all(np.abs(z.mean(axis=0)) < 4.0 / np.sqrt(n)), z.mean(axis=0)  # unbiased (4 standard errors)
    cov = np.cov(z.T)
    assert np.all(np.abs(np.diag(cov) - 1.0) < 0.03), np.diag(cov)  # the stated sigmas (1.5 % each way on the sd)
    assert np.all(np.abs(cov[np.triu_indices(3, 1)]) < 0.03), cov  # independent
    assert np.abs(z).max() < 6.0 and (np.abs(z) > 2.0).mean() == pytest.approx(0.0455, abs=0.006)  # Gaussian tails
    # the stated per-axis sigma is the Cartesian spread of the fixes
    assert np.all(np.abs(m.r_lvlh_m.std(axis=0) / np.median(m.sigma_m, axis=0) - 1.0) < 0.03)


def test_lidar_draws_are_the_trials_own():
    """Another step or another trial: other noise; the same step and trial: the same bits."""
    p = np.tile((500.0, 20.0, -30.0), (4, 1))
    a = LidarSensor().measure(p, 0 * p, _stream(4), 7).r_lvlh_m
    assert np.array_equal(a, LidarSensor().measure(p, 0 * p, _stream(4), 7).r_lvlh_m)
    assert not np.any(a == LidarSensor().measure(p, 0 * p, _stream(4), 8).r_lvlh_m)
    assert len({tuple(row) for row in a.tolist()}) == 4


def test_nothing_returns_beyond_the_maximum_range():
    d = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.6, 0.0, 0.8]])
    ranges = np.array([10.0, 1999.0, 2000.5, 2999.0, 3001.0, 5000.0])
    p = np.concatenate([d * r for r in ranges])
    m = LidarSensor().measure(p, 0 * p, _stream(len(p)), 0)
    inside = np.repeat(ranges <= 3000.0, 3)
    assert np.array_equal(m.valid, inside)  # usable to 3 km by default, 2 km included
    assert np.all(m.reason[~inside] == Dropout.TOO_FAR) and np.isnan(m.r_lvlh_m[~inside]).all()
    near = LidarSensor(max_range_m=2000.0).measure(p, 0 * p, _stream(len(p)), 0)
    assert np.array_equal(near.valid, np.repeat(ranges <= 2000.0, 3))
    prof = profiles.PHYSICAL.with_params({"lidar_max_range_m": 2000.0})
    assert prof.sensor("lidar").max_range_m == 2000.0 and prof.sensor("lidar+laser").lidar.max_range_m == 2000.0


def test_the_laser_joins_inside_the_handover_range():
    n = 6
    ranges = np.array([14.8, 15.2, 100.0, 2.0, 9.0, 3500.0])
    p = ranges[:, None] * np.array([0.0, 1.0, 0.0])  # V-bar
    sensor = HandoverSensor(LidarSensor(), LaserSensor(), handover_range_m=15.0)
    m = sensor.measure(p, 0 * p, _stream(n), 2)
    far, near = m.parts
    assert np.array_equal(far.valid, ranges <= 3000.0)
    assert np.array_equal(near.valid, ranges <= 15.0)
    assert np.all(near.reason[~near.valid] == Dropout.TOO_FAR)
    # each part is its sensor alone (the laser's draws 0-6, the lidar's 7-12 of the same stream)
    alone = LaserSensor().measure(p, 0 * p, _stream(n), 2)
    assert np.array_equal(near.r_lvlh_m[near.valid], alone.r_lvlh_m[near.valid])
    assert np.array_equal(far.r_lvlh_m, LidarSensor().measure(p, 0 * p, _stream(n), 2).r_lvlh_m, equal_nan=True)
    assert np.array_equal(m.valid, ranges <= 3000.0)
    # the setting moves the switch
    wide = profiles.PHYSICAL.with_params({"lidar_handover_range_m": 50.0}).sensor("lidar+laser")
    assert np.array_equal(wide.measure(p, 0 * p, _stream(n), 2).parts[1].valid, ranges <= 50.0)


@pytest.mark.slow
def test_the_laser_and_lidar_noises_of_one_step_are_independent():
    n = 20000
    p = np.tile((0.0, 10.0, 0.0), (n, 1))
    m = HandoverSensor(LidarSensor(), LaserSensor()).measure(p, 0 * p, _stream(n), 4)
    lidar_err, laser_err = m.parts[0].r_lvlh_m - p, m.parts[1].r_lvlh_m - p
    for a in range(3):
        assert abs(np.corrcoef(lidar_err[:, a], laser_err[:, a])[0, 1]) < 0.03


def test_the_handover_takes_the_per_step_route():
    """No fused part: `_fused.eligible` sends the trials to the per-step route, never to another sensor's model."""
    model = Model.build(RunConfig(sensor="lidar+laser", filter="cw-kalman"))
    assert _fused.part(model.sensor) is None
    assert not _fused.eligible(model, init_state(model, np.array([[50.0, 0.0, 0.0]])))


@pytest.mark.parametrize("filt, truth", [
    ("cw-kalman", (("truth_model", "j2"), ("atmosphere_density_kg_per_m3", 2.4e-11))),
    ("kalman", ()),
    ("none", ()),
])
def test_fused_lidar_trials_give_the_step_loops_bits(monkeypatch, filt, truth):
    """The lidar on the fused route: every filter, beyond the maximum range at first (no return, counted as
    dropouts), a dispersed setting and a recorded trial, bit for bit the per-step route's."""
    monkeypatch.setenv("PROXOPS_NUMBA", "1")
    cfg = RunConfig(arch="lqr", sensor="lidar", filter=filt, max_time_s=400.0,
                    params=(*truth, ("lidar_max_range_m", 70.0)))
    r0 = np.array([[100.0, 5.0, -3.0], [60.0, -2.0, 1.0], [20.0, 0.0, 0.0]])
    disp = {"lidar_range_sigma_m": np.array([0.005, 0.01, 0.05])}
    record = np.array([False, True, False])
    model = Model.build(cfg)
    assert _fused.eligible(model, init_state(model, r0))
    _, fused = fused_against_step_loop(cfg, r0, 6, disp, record)
    assert fused.metrics["n_dropouts"][0] > 0 and fused.metrics["n_dropouts"][2] == 0


@pytest.mark.slow
def test_the_compiled_lidar_loop_gives_the_plain_loops_bits():
    pytest.importorskip("numba")
    from proxops import _nb
    from proxops.models import batch

    n = 64
    g = np.random.default_rng(2)
    r = g.uniform(-2500.0, 2500.0, (n, 3))
    keys, steps = _stream(n).keys, np.arange(n, dtype=np.int64)
    settings = [np.full(n, v) for v in (0.01, 2e-4, 1e-4, 3000.0)]
    outs = []
    for fn in (batch.lidar, _nb.lidar):
        z, s, u, su, d = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3, 3)), np.empty((n, 3)), np.empty(n, np.bool_)
        with np.errstate(over="ignore"):  # the draws' wrapping arithmetic
            fn(r, keys, steps, *settings, z, s, u, su, d)
        outs.append((z, s, u, su, d))
    for a, b in zip(*outs):
        assert np.array_equal(a, b)
    assert outs[0][4].sum() > 0 and not outs[0][4].all()  # some beyond the maximum range, not all


@pytest.mark.slow
def test_the_compiled_directional_update_gives_the_plain_loops_bits():
    pytest.importorskip("numba")
    from proxops import _nb
    from proxops.models import batch

    n = 16
    g = np.random.default_rng(4)
    p = g.uniform(-1500.0, 1500.0, (n, 3))
    m = LidarSensor().measure(p, 0 * p, _stream(n), 9)
    a = g.normal(size=(n, 6, 6))
    cov0 = np.einsum("nij,nkj->nik", a, a)
    outs = []
    for fn in (batch.cw_kalman_fuse_directions, _nb.cw_kalman_fuse_directions):
        x, v, cov, started = p + 1.0, np.zeros((n, 3)), cov0.copy(), np.arange(n) % 3 > 0
        fn(x, v, cov, started, m.r_lvlh_m, m.axes_lvlh, m.sigma_axes_m, m.valid, np.zeros((3, 6)))
        outs.append((x, v, cov, started))
    for a, b in zip(*outs):
        assert np.array_equal(a, b)


@pytest.mark.slow
@pytest.mark.parametrize("sensor,filt,ic,approach", [
    ("lidar", "cw-kalman", "100,0,0", "rbar"),
    ("lidar", "kalman", "100,0,0", "rbar"),
    ("lidar+laser", "cw-kalman", "0,100,0", "vbar"),
])
def test_lqr_docks_from_100_m_with_the_lidar(sensor, filt, ic, approach):
    res = cli.invoke(app, ["run", "--profile", "physical", "--arch", "lqr", "--sensor", sensor, "--filter", filt,
                           "--ic", ic, "--units", "m", "--approach", approach, "--max-time", "6000", "--trials", "2",
                           "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["outcomes"]["docked"] == 2, out["outcomes"]
    assert out["collisions"] == {"keepout": 0, "hard_contact": 0}


@pytest.mark.slow
def test_the_handover_fixes_reach_the_filter():
    """With lidar+laser the laser's fixes count inside the hand-over range and only there (its dropouts do not
    change the lidar's trials outside it)."""
    r0 = np.array([[40.0, 0.0, 0.0]])
    cfg = dict(profile="physical", arch="lqr", filter="cw-kalman", max_time_s=6000.0)
    never = simulate(RunConfig(sensor="lidar+laser", params=(("lidar_handover_range_m", 0.0),), **cfg), r0, seed=2)
    lidar = simulate(RunConfig(sensor="lidar", **cfg), r0, seed=2)
    both = simulate(RunConfig(sensor="lidar+laser", **cfg), r0, seed=2)
    for m in ("time_s", "fuel_l1_mps", "n_burns"):
        assert never.metrics[m][0] == lidar.metrics[m][0], m  # no hand-over: the lidar alone, bit for bit
    assert both.metrics["fuel_l1_mps"][0] != lidar.metrics["fuel_l1_mps"][0]
    assert both.outcome[0] == lidar.outcome[0] == 1


@pytest.mark.slow
def test_a_dispersed_lidar_setting_acts_like_the_same_value_set_for_the_whole_run():
    values = np.array([0.005, 0.05, 0.2])
    r0 = np.tile([[30.0, 2.0, -1.0]], (3, 1))
    cfg = dict(profile="physical", arch="lqr", sensor="lidar+laser", filter="cw-kalman", max_time_s=300.0)
    disp = simulate(RunConfig(**cfg), r0, seed=4, params={"lidar_range_sigma_m": values, "laser_rel_error": values})
    for i, v in enumerate(values):
        one = simulate(RunConfig(**cfg, params=(("lidar_range_sigma_m", v), ("laser_rel_error", v))), r0[:1], seed=4,
                       trial_ids=[i])
        for m in ("fuel_l1_mps", "closest_approach_m", "n_burns"):
            assert one.metrics[m][0] == disp.metrics[m][i], (m, i)
    assert len(set(disp.metrics["fuel_l1_mps"].tolist())) == 3


def _lidar_covariance(batch) -> np.ndarray:
    """The fix's covariance from its stated directions and sigmas, (n, 3, 3)."""
    u, s = batch.axes_lvlh, batch.sigma_axes_m
    return np.einsum("nki,nk,nkj->nij", u, s**2, u)


def test_the_stated_directions_are_orthonormal_and_give_the_stated_diagonal():
    g = np.random.default_rng(8)
    p = g.uniform(-1700.0, 1700.0, (200, 3))  # all within the maximum range
    m = LidarSensor().measure(p, 0 * p, _stream(200), 1)
    u = m.axes_lvlh
    np.testing.assert_allclose(np.einsum("nki,nli->nkl", u, u), np.broadcast_to(np.eye(3), (200, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(u[:, 0], m.r_lvlh_m / np.linalg.norm(m.r_lvlh_m, axis=1)[:, None], atol=1e-12)
    cov = _lidar_covariance(m)
    np.testing.assert_allclose(np.sqrt(np.einsum("nii->ni", cov)), m.sigma_m, rtol=1e-12)


def test_cw_kalman_fuses_a_lidar_fix_with_its_full_covariance():
    """The filter's update against the textbook one, K = P H^T (H P H^T + R)^-1 with the fix's full R."""
    from proxops.gnc.cw_kalman import CWKalman

    n = 5
    g = np.random.default_rng(3)
    truth = g.uniform(-1500.0, 1500.0, (n, 3))
    meas = LidarSensor(range_sigma_m=0.5, bearing_sigma_rad=2e-3).measure(truth, 0 * truth, _stream(n), 3)
    a = g.normal(size=(n, 6, 6))
    p0 = np.einsum("nij,nkj->nik", a, a) + 0.1 * np.eye(6)
    x0, v0 = truth + g.normal(0.0, 2.0, (n, 3)), g.normal(0.0, 0.01, (n, 3))
    filt = CWKalman(n_radps=0.0011, dt_s=0.1)
    mem = {"x_m": x0, "v_mps": v0, "cov_rv": p0, "started": np.ones(n, bool)}
    out = filt.update(mem, meas)
    h = np.hstack([np.eye(3), np.zeros((3, 3))])
    r = _lidar_covariance(meas)
    k = p0 @ h.T @ np.linalg.inv(h @ p0 @ h.T + r)
    state = np.hstack([x0, v0])[..., None] + k @ (meas.r_lvlh_m - x0)[..., None]
    i_kh = np.eye(6) - k @ h
    p_new = i_kh @ p0 @ i_kh.transpose(0, 2, 1) + k @ r @ k.transpose(0, 2, 1)
    np.testing.assert_allclose(out["x_m"], state[:, :3, 0], rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(out["v_mps"], state[:, 3:, 0], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(out["cov_rv"], p_new, rtol=1e-8, atol=1e-10)
    # the first fix: the position and its full covariance, no correlation with the velocity
    first = filt.update({**mem, "started": np.zeros(n, bool)}, meas)
    np.testing.assert_allclose(first["cov_rv"][:, :3, :3], r, rtol=1e-12, atol=1e-15)
    assert np.all(first["cov_rv"][:, :3, 3:] == 0.0) and np.array_equal(first["x_m"], meas.r_lvlh_m)
    assert np.array_equal(first["cov_rv"][:, 3:, 3:], p0[:, 3:, 3:])
