"""Each per-trial model of `proxops.models`, through both routes the batched step runs it by (compiled, and the
same functions as plain Python), against an independent numpy oracle (`oracles.py`), bit for bit."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import oracles
from proxops import _rows, rng, sim
from proxops._jit import per_trial
from proxops.cw import stm
from proxops.gnc import cw_kalman, estimators, navigation
from proxops.sim.step import _after_step
from proxops.truth import imu as imu_mod
from proxops.truth import sensors, thrusters

pytest.importorskip("numba")

FAST = settings(max_examples=40, deadline=None)


def routes(kernel):
    """The plain-Python and the compiled implementation of a `proxops._jit.Kernel`."""
    impl = kernel.numba_impl()
    assert impl is not None
    return {"plain": kernel.plain_impl, "compiled": impl}


def rows(n_max=40, scales=(0.0, 1e-6, 1e-3, 0.1, 10.0)):
    """(n, 3) float arrays whose rows mix magnitudes (branch thresholds sit between them)."""
    return st.integers(1, n_max).flatmap(lambda n: st.tuples(
        hnp.arrays(np.float64, (n, 3), elements=st.floats(-1, 1)),
        hnp.arrays(np.float64, (n, 3), elements=st.sampled_from(scales)))).map(lambda t: t[0] * t[1])


def keys_steps(n, seed):
    g = np.random.default_rng(seed)
    return rng.trial_keys(seed, np.arange(n))["thruster"], g.integers(0, 10**9, n).astype(np.int64)


@pytest.mark.slow
@FAST
@given(r=rows(), v=rows(), dt=st.sampled_from([0.1, 1.0, 60.0]))
def test_cw_step(r, v, dt):
    v = v[: len(r)] if len(v) >= len(r) else np.resize(v, r.shape)
    phi_t = stm(0.0011, dt).T.copy()
    ref = oracles.cw6(r, v, phi_t)
    for name, f in routes(_rows.cw6).items():
        out = f(r, v, phi_t)
        np.testing.assert_array_equal(out[0], ref[0], err_msg=name)
        np.testing.assert_array_equal(out[1], ref[1], err_msg=name)


@pytest.mark.slow
@FAST
@given(n=st.integers(1, 50), seed=st.integers(0, 2**40), k=st.integers(1, 7), offset=st.integers(0, 9))
def test_draws(n, seed, k, offset):
    keys, steps = keys_steps(n, seed)
    for name, f in routes(rng._uniform).items():
        np.testing.assert_array_equal(f(keys, steps, k, 16), oracles.uniform(keys, steps, k), err_msg=name)
    for name, f in routes(rng._symmetric).items():
        np.testing.assert_array_equal(f(keys, steps, k, offset, 16), oracles.symmetric(keys, steps, k, offset), err_msg=name)


def _thruster_cases(v, seed, m):
    g = np.random.default_rng(seed)
    des = v + g.choice([0.0, 0.3 * m, 0.7 * m, -0.6 * m, 5 * m, 0.05, 1.0], v.shape)  # every branch of the rules
    fire = g.random(len(v)) < 0.8
    return des, fire


@FAST
@given(v=rows(), seed=st.integers(0, 2**31))
def test_paper_thruster(v, seed):
    th = thrusters.PaperThruster()
    des, fire = _thruster_cases(v, seed, th.min_speed_mps)
    keys, steps = keys_steps(len(v), seed)
    u = oracles.symmetric(keys, steps, 6)
    ref = np.where(fire[:, None], oracles.paper_thruster(v, des, u, th.min_speed_mps, th.rel_error, th.abs_error_mps,
                                                         th.max_speed_l1_mps), v)
    for name, f in routes(thrusters._paper).items():
        v_new, dv = np.empty_like(v), np.empty_like(v)
        f(v, v, des, fire, keys, steps, *per_trial(len(v), th.min_speed_mps, th.rel_error, th.abs_error_mps,
                                                          th.max_speed_l1_mps), v_new, dv)
        np.testing.assert_array_equal(v_new, ref, err_msg=name)
        np.testing.assert_array_equal(dv, ref - v, err_msg=name)


@pytest.mark.slow
@FAST
@given(v=rows(), known=rows(), seed=st.integers(0, 2**31))
def test_physical_thruster(v, known, seed):
    th = thrusters.PhysicalThruster()
    known = np.resize(known, v.shape)
    des, fire = _thruster_cases(known, seed, th.min_impulse_mps)
    keys, steps = keys_steps(len(v), seed)
    u = oracles.symmetric(keys, steps, 6)
    dv_ref = oracles.physical_thruster(np.where(fire[:, None], des - known, 0.0), u, th.min_impulse_mps, th.rel_error,
                                       th.abs_error_mps, th.max_dv_per_burn_mps)
    for name, f in routes(thrusters._physical).items():
        v_new, dv = np.empty_like(v), np.empty_like(v)
        f(v, known, des, fire, keys, steps, *per_trial(len(v), th.min_impulse_mps, th.rel_error,
                                                                 th.abs_error_mps, th.max_dv_per_burn_mps), v_new, dv)
        np.testing.assert_array_equal(dv, dv_ref, err_msg=name)
        np.testing.assert_array_equal(v_new, v + dv_ref, err_msg=name)


@FAST
@given(dv=rows(scales=(0.0, 1e-6, 1e-3, 0.02)), seed=st.integers(0, 2**31))
def test_mems_imu(dv, seed):
    imu = imu_mod.MemsIMU()
    g = np.random.default_rng(seed)
    scale, bias = g.normal(size=dv.shape) * 1e-3, g.normal(size=dv.shape) * 3e-5
    keys, steps = keys_steps(len(dv), seed)
    ref = oracles.mems_report(dv, scale, bias, oracles.symmetric(keys, steps, 3), imu.thrust_accel_mps2,
                              imu.vrw_mps_per_sqrt_s)
    for name, f in routes(imu_mod._report).items():
        out = np.empty_like(dv)
        f(dv, scale, bias, keys, steps, *per_trial(len(dv), imu.thrust_accel_mps2, imu.vrw_mps_per_sqrt_s), out)
        np.testing.assert_array_equal(out, ref, err_msg=name)


@pytest.mark.slow
@FAST
@given(r=rows(scales=(0.0, 0.1, 3.0, 300.0)), seed=st.integers(0, 2**31), prob=st.sampled_from([0.0, 0.3, 1.0]))
def test_laser(r, seed, prob):
    laser = sensors.LaserSensor(dropout_prob=prob)
    keys, steps = keys_steps(len(r), seed)
    z_ref, s_ref, d_ref = oracles.laser(r, oracles.symmetric(keys, steps, 7), laser.abs_error_m, laser.rel_error, prob)
    for name, f in routes(sensors._laser_kernel).items():
        z, s, d = np.empty_like(r), np.empty_like(r), np.empty(len(r), bool)
        f(r, keys, steps, *per_trial(len(r), laser.abs_error_m, laser.rel_error, prob), z, s, d)
        np.testing.assert_array_equal(z, z_ref, err_msg=name)
        np.testing.assert_array_equal(s, s_ref, err_msg=name)
        np.testing.assert_array_equal(d, d_ref, err_msg=name)


@pytest.mark.slow
@FAST
@given(z=rows(scales=(0.01, 1.0, 10.0)), seed=st.integers(0, 2**31), reported=st.booleans())
def test_random_walk_kalman(z, seed, reported):
    kf = estimators.RandomWalkKalman(use_reported_sigma=reported)
    g = np.random.default_rng(seed)
    n = len(z)
    started = g.random(n) < 0.5
    x = np.where(started[:, None], z + g.normal(size=z.shape), np.nan)
    p = np.where(started[:, None], np.abs(g.normal(size=z.shape)) * 1e-3, np.nan)
    valid = g.random(n) < 0.7
    zm = np.where(valid[:, None], z, np.nan)
    sigma = np.abs(g.normal(size=z.shape)) * 1e-2
    ref = oracles.random_walk(x, p, started, zm, sigma, valid, kf.q_m2, kf.r_m2, kf.p0_m2, reported)
    for name, f in routes(estimators._random_walk).items():
        x_new, p_new, s_new = np.empty_like(x), np.empty_like(p), np.empty(n, bool)
        f(x, p, started, zm[None], sigma[None], valid[None], *per_trial(n, kf.q_m2, kf.r_m2, kf.p0_m2), reported,
          x_new, p_new, s_new)
        for a, b in zip((x_new, p_new, s_new), ref):
            np.testing.assert_array_equal(a, b, err_msg=name)


def spd(g, n, scale=1e-2):
    """n random symmetric positive definite 6x6 covariances with position and velocity scales apart."""
    a = g.normal(size=(n, 6, 6)) * np.array([scale] * 3 + [scale * 1e-2] * 3)[None, :, None]
    return a @ a.transpose(0, 2, 1) + 1e-12 * np.eye(6)


@FAST
@given(n=st.integers(1, 40), seed=st.integers(0, 2**31), dt=st.sampled_from([0.1, 1.0, 30.0]))
def test_cw_kalman_predict(n, seed, dt):
    p = spd(np.random.default_rng(seed), n)
    phi = stm(0.0011, dt)
    ref = oracles.cw_kalman_predict(p, phi)
    none = np.zeros((0, 3))
    for name, f in routes(cw_kalman._predict).items():  # plain: trial by trial below 16 trials, columns above
        out = p.copy()
        f(out, phi, np.empty((6, 6)), np.zeros((6, 6)), False, np.zeros((6, 0)), none, none)
        np.testing.assert_array_equal(out, ref, err_msg=name)


@FAST
@given(n=st.integers(1, 40), seed=st.integers(0, 2**31), bias=st.booleans())
def test_cw_kalman_predict_with_noise_and_bias(n, seed, bias):
    # the 9-state filter's transition [[Phi, Gamma], [0, I]] on the covariance, plus Q; the mean moved by Gamma b
    g = np.random.default_rng(seed)
    m = 9 if bias else 6
    a = g.normal(size=(n, m, m)) * 1e-3
    p = a @ a.transpose(0, 2, 1)
    phi = np.eye(m)
    phi[:6, :6] = stm(0.0011, 1.0)
    gamma = g.normal(size=(6, m - 6))
    phi[:6, 6:] = gamma
    q = g.normal(size=(m, m)) * 1e-6
    q = q @ q.T
    x, v = g.normal(size=(n, 3)), g.normal(size=(n, m - 3))
    ref_p = np.einsum("ab,nbc,dc->nad", phi, p, phi) + q
    ref_x, ref_v = x.copy(), v.copy()
    if bias:
        ref_x += v[:, 3:] @ gamma[:3].T
        ref_v[:, :3] += v[:, 3:] @ gamma[3:].T
    outs = {}
    for name, f in routes(cw_kalman._predict).items():
        out, xo, vo = p.copy(), x.copy(), v.copy()
        f(out, phi, np.empty((m, m)), q, True, np.ascontiguousarray(gamma), xo, vo)
        assert np.array_equal(out, out.transpose(0, 2, 1)), name
        np.testing.assert_allclose(out, ref_p, rtol=1e-10, atol=1e-18, err_msg=name)
        np.testing.assert_allclose(xo, ref_x, rtol=1e-12, atol=1e-15, err_msg=name)
        np.testing.assert_allclose(vo, ref_v, rtol=1e-12, atol=1e-15, err_msg=name)
        outs[name] = (out, xo, vo)
    for a_, b_ in zip(outs["plain"], outs["compiled"]):  # the same bits on both routes
        np.testing.assert_array_equal(a_, b_)


@FAST
@given(dv=rows(scales=(0.0, 1e-4, 0.01, 0.1)), accel=st.sampled_from([0.0, 0.05]))
def test_cw_kalman_burn(dv, accel):
    settings = (accel, 1e-3, 3e-5, 2.2e-6)  # thrust acceleration, scale error, bias, random walk
    ref = oracles.cw_kalman_burn_variance(dv, *settings)
    for name, f in routes(cw_kalman._burn).items():
        p = np.zeros((len(dv), 6, 6))
        f(p, dv, *settings[:3], settings[3] ** 2)
        np.testing.assert_array_equal(p[:, 3:, 3:].diagonal(axis1=1, axis2=2), ref, err_msg=name)
        assert not p[:, :3].any() and not p[:, 3:, :3].any()


@pytest.mark.slow
@FAST
@given(z=rows(scales=(0.01, 1.0, 10.0)), seed=st.integers(0, 2**31), with_rel=st.booleans())
def test_cw_kalman_fuse(z, seed, with_rel):
    g = np.random.default_rng(seed)
    n = len(z)
    started = g.random(n) < 0.6
    x = np.where(started[:, None], z + 0.01 * g.normal(size=z.shape), np.nan)
    v = 1e-3 * g.normal(size=z.shape)
    p = spd(g, n)
    valid = g.random(n) < 0.7
    zm = np.where(valid[:, None], z, np.nan)
    sigma = np.abs(g.normal(size=z.shape)) * 1e-2 + np.where(g.random((n, 1)) < 0.2, 0.0, 1e-4)
    rel = np.full((n, 3), 0.1 / np.sqrt(3.0)) if with_rel else None
    ref = oracles.cw_kalman_fuse(x, v, p, started, zm, sigma, valid, rel)
    for name, f in routes(cw_kalman._fuse).items():
        out = [x.copy(), v.copy(), p.copy(), started.copy()]
        f(*out, zm[None], sigma[None], (np.zeros((n, 3)) if rel is None else rel)[None], valid[None], np.zeros((3, 6)))
        for a, b in zip(out, ref):
            np.testing.assert_array_equal(a, b, err_msg=name)


@FAST
@given(z=rows(scales=(0.01, 1.0, 10.0)), seed=st.integers(0, 2**31))
def test_cw_kalman_fuse_with_bias_state(z, seed):
    # 9 states (position, velocity, acceleration bias): the same bits on both routes, and the bias moved by its
    # correlation with the position (the 6-state oracle's position and velocity where there is none)
    g = np.random.default_rng(seed)
    n = len(z)
    started = g.random(n) < 0.6
    x = np.where(started[:, None], z + 0.01 * g.normal(size=z.shape), np.nan)
    vb = np.hstack((1e-3 * g.normal(size=z.shape), 1e-6 * g.normal(size=z.shape)))
    a = g.normal(size=(n, 9, 9)) * 1e-2
    p = a @ a.transpose(0, 2, 1) + 1e-9 * np.eye(9)
    valid = g.random(n) < 0.7
    zm = np.where(valid[:, None], z, np.nan)
    sigma = np.abs(g.normal(size=z.shape)) * 1e-2 + 1e-4
    outs = {}
    for name, f in routes(cw_kalman._fuse).items():
        out = [x.copy(), vb.copy(), p.copy(), started.copy()]
        f(*out, zm[None], sigma[None], np.zeros((1, n, 3)), valid[None], np.zeros((3, 9)))
        outs[name] = out
    for a_, b_ in zip(outs["plain"], outs["compiled"]):
        np.testing.assert_array_equal(a_, b_)
    moved = valid & started
    assert (outs["plain"][1][moved, 3:] != vb[moved, 3:]).all() and (outs["plain"][1][~moved, 3:] == vb[~moved, 3:]).all()
    p6 = p[:, :6, :6].copy()
    p6_ref = oracles.cw_kalman_fuse(x, vb[:, :3], p6, started, zm, sigma, valid, None)
    first = valid & ~started  # a first fix reads nothing of the bias
    np.testing.assert_array_equal(outs["plain"][0][first], p6_ref[0][first])


@FAST
@given(z=rows(scales=(0.01, 1.0, 10.0)), seed=st.integers(0, 2**31))
def test_velocity_check(z, seed):
    g = np.random.default_rng(seed)
    n = len(z)
    mem = {"fix_dr_m": np.where(g.random((n, 1)) < 0.3, np.nan, z + 1e-3 * g.normal(size=z.shape)),
           "fix_age": g.integers(0, 4, n), "fix_sigma_m": np.abs(g.normal(size=z.shape)) * 1e-3,
           "v_err_mps": 1e-4 * g.normal(size=z.shape), "v_err_p": np.full((n, 3), 1e-6),
           "v_err_s2": np.where(g.random((n, 3)) < 0.5, 0.0, 1e-8)}
    valid = g.random(n) < 0.7
    zm, sigma = np.where(valid[:, None], z, np.nan), np.where(valid[:, None], np.full((n, 3), 1e-3), np.nan)
    ref = oracles.velocity_check_fix(mem, zm, sigma, valid, 0.5, 0.05)
    phi_t = stm(0.0011, 0.5).T.copy()
    ref_dr = oracles.velocity_check_propagate(ref["fix_dr_m"], mem["v_err_mps"] * 10.0, phi_t)
    for name in ("plain", "compiled"):
        new = {k: a.copy() for k, a in mem.items()}
        routes(navigation._check_fix)[name](valid, new["fix_dr_m"], new["fix_age"], zm, sigma, new["fix_sigma_m"],
                                            new["v_err_mps"], new["v_err_p"], new["v_err_s2"], 0.5, 0.05)
        for k in ref:
            np.testing.assert_array_equal(new[k], ref[k], err_msg=f"{name} {k}")
        p = new["v_err_p"].copy()
        routes(navigation._check_propagate)[name](new["fix_dr_m"], mem["v_err_mps"] * 10.0, new["fix_age"], p, phi_t,
                                                  2e-11)
        np.testing.assert_array_equal(new["fix_dr_m"], ref_dr, err_msg=name)
        np.testing.assert_array_equal(new["fix_age"], ref["fix_age"] + 1, err_msg=name)
        np.testing.assert_array_equal(p, ref["v_err_p"] + 2e-11, err_msg=name)


@pytest.mark.parametrize("profile", ["paper", "physical"])
@given(seed=st.integers(0, 2**31), n=st.integers(1, 60))
@FAST
def test_decisions(profile, seed, n):
    model = sim.Model.build(sim.RunConfig(profile=profile, sensor="exact", max_time_s=100.0))
    prof, port = model.profile, model.port_lvlh_m
    g = np.random.default_rng(seed)
    r = port + g.normal(size=(n, 3)) * g.choice([0.01, 0.05, 0.5, 5.0], size=(n, 1))  # at, near and far from the port
    v = g.normal(size=(n, 3)) * g.choice([0.001, 0.02, 0.2], size=(n, 1))
    r[g.random(n) < 0.1] = g.normal(size=3) * 0.1  # some inside the keep-out sphere
    closest = np.abs(g.normal(size=n)) * 2.0
    k = g.integers(model.max_steps - 3, model.max_steps + 1, n)  # some at the time limit
    next_due = np.where(g.random(n) < 0.5, k, k + 1)
    step0 = k - 1
    vmax = np.where(g.random(n) < 0.5, 0.0, np.abs(g.normal(size=n)) * 0.02)
    cone = g.integers(0, 5, n)
    running = g.random(n) < 0.8
    zeros = np.zeros(n, np.int8)
    res = _after_step(model, k, next_due, r, v, running, zeros, zeros, closest, step0, vmax, cone)
    ref = oracles.track(r, v, port, model.docking_axis, model.cone_cos, prof.approach_cone_range_m, sim.NEAR_PORT_M, k,
                        closest, step0, vmax, cone)
    checked = running & ((next_due == k) | prof.capture_every_step)
    out, why = oracles.contact(r, v, port, prof.capture_l1_m, prof.capture_radius_m, prof.contact_speed_max_mps,
                               -1.0 if prof.keepout_radius_m is None else prof.keepout_radius_m)
    out, why = np.where(checked, out, 0), np.where(checked, why, 0)
    out = np.where(running & (out == 0) & (k >= model.max_steps), 3, out)
    np.testing.assert_array_equal(res[0], out)
    np.testing.assert_array_equal(res[1], why)
    for got, want, was in zip(res[2:], ref, (closest, step0, vmax, cone)):
        np.testing.assert_array_equal(got, np.where(running, want, was))


def test_a_non_finite_state_diverges_and_nothing_else_is_decided():
    model = sim.Model.build(sim.RunConfig(profile="physical", max_time_s=100.0))
    r = np.array([[np.nan, 0.0, 0.0], [1e308, 1e308, 0.0], [0.1, 0.0, 0.0]])
    v = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, np.inf, 0.0]])
    z = np.zeros(3, np.int64)
    out = _after_step(model, z + 1, z + 1, r, v, None, np.zeros(3, np.int8), np.zeros(3, np.int8),
                          np.full(3, np.inf), z, np.zeros(3), z)
    np.testing.assert_array_equal(out[0], [4, 0, 4])  # the finite sum overflowing to inf is no divergence
    assert np.isinf(out[2][0]) and np.isinf(out[2][2])  # diverged trials get no diagnostics


# ---- the controllers: each per-trial function, through both routes of its batched loop, against its former
# numpy statement (`oracles.py`), bit for bit

from proxops.gnc import controllers as ctl_registry  # noqa: E402
from proxops.gnc.controllers import glideslope as glideslope_mod  # noqa: E402
from proxops.gnc.controllers import reactive as reactive_mod  # noqa: E402
from proxops.models import controllers as ctl  # noqa: E402
from proxops.units import IN_M  # noqa: E402

N_RADPS, DT = 0.0011596575, 0.1
PORTS = {"rbar": (0.127, 0.0, 0.0), "vbar": (0.0, 0.127, 0.0)}


def _ctx(approach, params=None):
    return ctl_registry.ControllerContext("physical", N_RADPS, DT, PORTS[approach], params)


def nav_cases(n_max=30):
    """Positions from the port out to 1.5 km (on and off the docking axis, some past the port), velocities, some
    trials without an estimate."""
    return st.tuples(st.integers(1, n_max), st.integers(0, 2**31), st.sampled_from(["rbar", "vbar"]))


def _nav(n, seed, approach):
    g = np.random.default_rng(seed)
    port = np.asarray(PORTS[approach])
    axis = port / np.linalg.norm(port)
    rho = g.choice([-0.05, 0.0, 0.01, 0.2, 0.5, 2.0, 8.0, 15.0, 100.0, 1000.0], n) * g.uniform(0.5, 1.5, n)
    lateral = g.normal(size=(n, 3)) * g.choice([0.0, 1e-3, 0.05, 0.5, 3.0, 30.0], (n, 1))
    r = port + rho[:, None] * axis + lateral - (lateral @ axis)[:, None] * axis
    v = g.normal(size=(n, 3)) * g.choice([0.0, 1e-3, 0.02], (n, 1))
    valid = g.random(n) < 0.85
    return r, v, valid, g


def _loop_routes(kernel, values, step, valid, r, v, *inputs):
    """The command of each route of the controller's batched loop (inputs copied: the loop updates memory)."""
    out = {}
    for name, f in routes(kernel).items():
        n = len(r)
        got = (np.empty((n, 3)), np.empty(n, bool), np.empty(n, np.int64), np.empty(n, np.int8))
        mem = [np.array(x) for x in inputs]
        f(values, step, valid, r, v, *mem, *got)
        out[name] = got + tuple(mem)
    return out


def _assert_same(got, want, name):
    for i, (a, b) in enumerate(zip(got, want)):
        np.testing.assert_array_equal(a, b, err_msg=f"{name}: output {i}")


@FAST
@given(case=nav_cases(), as_coded=st.booleans(), blind=st.booleans())
def test_reactive(case, as_coded, blind):
    r, v, valid, g = _nav(*case)
    p = reactive_mod.ReactiveParams(gaussian_as_coded=as_coded, blind_speed_mps=0.0015 if blind else None)
    c = reactive_mod.Reactive(_ctx(case[2]), p)
    fixes = g.choice([0, 0, 1, 2, 5], len(r))
    r = np.where(g.random((len(r), 1)) < 0.1, np.nan, r) if blind else r  # a blind trial's estimate may be NaN
    step = g.integers(0, 1000, len(r))
    want = oracles.reactive(p, c.ctx.port_lvlh_m, c.axes, N_RADPS, DT, IN_M, r, v, valid, fixes)
    for name, got in _loop_routes(reactive_mod._loop, c.packed, step, valid, r, v, fixes).items():
        _assert_same(got[:4], want, name)


@FAST
@given(case=nav_cases(), lateral_b=st.sampled_from([10.0, 0.5]), path=st.sampled_from([1.0, 3.0]))
def test_reactive_axis(case, lateral_b, path):
    from proxops.gnc.controllers import reactive_axis

    r, v, valid, g = _nav(*case)
    p = reactive_axis.ReactiveAxisParams(lateral_b=lateral_b, path_scale=path)
    c = reactive_axis.ReactiveAxis(_ctx(case[2]), p)
    want = oracles.reactive_axis(p, c.ctx.port_lvlh_m, reactive_mod.Reactive(c.ctx, reactive_mod.ReactiveParams()).axes,
                                 IN_M, r, valid)
    for name, got in _loop_routes(reactive_axis._loop, c.packed, np.zeros(len(r), np.int64), valid, r, v).items():
        _assert_same(got, want, name)


@FAST
@given(case=nav_cases(), paper=st.booleans())
def test_deliberative(case, paper):
    from proxops.gnc.controllers import deliberative

    r, v, valid, g = _nav(*case)
    p = deliberative.PAPER_PARAMS if paper else deliberative.PHYSICAL_PARAMS
    c = deliberative.Deliberative(_ctx(case[2]), p)
    plan = r + g.normal(size=r.shape) * 0.01
    want = oracles.deliberative(p, c.ctx.port_lvlh_m, N_RADPS, c.hold_steps, r, valid, plan)
    for name, got in _loop_routes(deliberative._loop, c.packed, np.zeros(len(r), np.int64), valid, r, v, plan).items():
        _assert_same(got, want, name)


@FAST
@given(case=nav_cases(), n_pulses=st.sampled_from([1, 3, 20]))
def test_glideslope(case, n_pulses):
    r, v, valid, g = _nav(*case)
    n = len(r)
    p = glideslope_mod.GlideslopeParams(n_pulses=n_pulses)
    c = glideslope_mod.Glideslope(_ctx(case[2]), p)
    step = g.integers(0, 3000, n)
    mem = {"phase": g.integers(0, 4, n).astype(np.int8), "pulse": g.integers(0, n_pulses + 1, n),
           "rho0_m": g.choice([0.0, 0.3, 5.0, 12.0, 100.0, 1000.0], n), "pulse_steps": g.integers(1, 900, n),
           "next_pulse": step + g.integers(-3, 3, n)}
    want = oracles.glideslope(p, c.ctx.port_lvlh_m, c.corridor.axis, N_RADPS, DT, step, r, v, valid, mem)
    for name, got in _loop_routes(glideslope_mod._loop, c.packed, step, valid, r, v, *mem.values()).items():
        _assert_same(got[:4], want[:4], name)
        _assert_same(got[4:], want[4].values(), name)


@FAST
@given(case=nav_cases(), waypoints=st.sampled_from([(2.0, 0.5), (6.0, 3.0, 1.0, 0.3), (0.4,)]))
def test_hybrid(case, waypoints):
    from proxops.gnc.controllers import hybrid

    r, v, valid, g = _nav(*case)
    p = hybrid.HybridParams(waypoints_m=waypoints)
    c = hybrid.Hybrid(_ctx(case[2]), p)
    leg = g.integers(-1, len(waypoints) + 1, len(r))
    u = glideslope_mod.Corridor.from_context(c.ctx).axis
    want = oracles.hybrid(p, c.ctx.port_lvlh_m, u, N_RADPS, c.replan_steps * DT, c.replan_steps, r, valid, leg)
    for name, got in _loop_routes(hybrid._loop, c.packed, np.zeros(len(r), np.int64), valid, r, v, leg).items():
        _assert_same(got, want, name)


@pytest.mark.slow
@FAST
@given(case=nav_cases())
def test_lqr(case):
    from proxops.gnc.controllers import lqr

    r, v, valid, g = _nav(*case)
    c = lqr.LQR(_ctx(case[2]), lqr.LQRParams())
    z = g.normal(size=r.shape) * g.choice([0.0, 0.01, 1.0], (len(r), 1))
    u = glideslope_mod.Corridor.from_context(c.ctx).axis
    want = oracles.lqr(c.params, c.ctx.port_lvlh_m, u, N_RADPS, c.period_steps * DT, c.period_steps, c.gain_t, r, v,
                       valid, z)
    for name, got in _loop_routes(lqr._loop, c.packed, np.zeros(len(r), np.int64), valid, r, v, z).items():
        _assert_same(got, want, name)


@pytest.mark.slow
@FAST
@given(r=rows(scales=(0.0, 0.01, 1.0, 12.7)), seed=st.integers(0, 2**31))
def test_targeting(r, seed):
    from proxops import cw

    g = np.random.default_rng(seed)
    t = g.choice([0.2, 1.0, 5.0, 37.3, 1e-3, 2000.0], len(r))
    target = r + g.normal(size=r.shape)
    want = oracles.targeting(N_RADPS, t, r, target)
    for name, f in routes(cw._targeting).items():
        out = np.empty_like(r)
        f(N_RADPS, t, r, target, out)
        np.testing.assert_array_equal(out, want, err_msg=name)


@pytest.mark.parametrize("name", ["reactive", "reactive-axis", "deliberative", "glideslope", "hybrid", "lqr"])
def test_settings_records_round_trip(name):
    """What compiled code rebuilds from the packed settings is the record itself."""
    c = ctl_registry.make(name, _ctx("vbar"))
    record = getattr(ctl, name.replace("-", "_") + "_record")
    assert record(c.packed) == c.settings
    assert len(c.packed) == len(ctl.pack(c.settings))


def test_dominant_is_numpys_argmax():
    g = np.random.default_rng(5)
    w = g.choice([0.0, 0.5, 1.0, 2.0], (4000, 5))  # many ties: the first maximum wins
    w[::97, 3] = np.nan  # numpy's argmax: the first NaN wins
    w[::89, 0] = np.nan
    got = [ctl.dominant(*row) for row in w.tolist()]
    np.testing.assert_array_equal(got, oracles.argmax_first(w))
