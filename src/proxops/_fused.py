"""Whole trials of the built-in models in one compiled loop per trial.

Where every part of a configuration is one of proxops's own models with scalar settings
(the deliberative or reactive controller; the exact or laser sensor; no filter or the
per-axis Kalman filter; the paper or physical thrusters; the perfect or MEMS IMU), a
trial's steps are the same arithmetic for every trial, so `run` advances each trial
from its state to its outcome in one numba loop instead of one `proxops.sim.step`
call per time step: sense, estimate, command, actuate, report, propagate, diagnostics,
capture, collision and the time limit, each written as the numpy path writes it.

Equality with the step loop (`tests/test_kernels.py`):

- deliberative: the same bits (every operation is IEEE arithmetic, a square root, or
  the C library's sine and cosine, which numpy's float64 ones are too);
- reactive: its weights take a power and an exponential, which numpy computes with its
  own vectorised routines: those differ from the C library's by at most 1 ulp
  (measured: a few percent of arguments differ, none by more than 1 ulp), so a reactive
  trial agrees with the step loop to about 1e-13 relative, not to the bit.

Either way a trial gives the same bits alone, in any batch, chunk or worker, because
the fused path is chosen from the configuration, never from the batch size.
"""

from __future__ import annotations

import numpy as np

from proxops import _jit
from proxops.gnc.controllers.deliberative import Deliberative
from proxops.gnc.controllers.reactive import Reactive
from proxops.gnc.estimators import PassThrough, RandomWalkKalman
from proxops.truth.imu import MemsIMU, PerfectIMU
from proxops.truth.sensors import ExactSensor, LaserSensor
from proxops.truth.thrusters import PaperThruster, PhysicalThruster
from proxops.units import IN_M

_DELIBERATIVE, _REACTIVE = 0, 1

FUSED_CONTROLLERS = (Deliberative,)
"""The controllers `run` takes (the reactive one's loop is written but waits for its per-step weights to
use the same power and exponential, so that both paths give the same bits)."""


def _scalars(obj, names) -> bool:
    return all(isinstance(getattr(obj, f), (int, float)) and not isinstance(getattr(obj, f), bool) for f in names)


def eligible(model, state) -> bool:
    """True where `run` can advance this model's trials (every part built in, scalar settings, no per-trial
    parameters, navigation without filter hooks) and numba can run."""
    prof, ctl = model.profile, model.controller
    if state.params or state.ctrl or type(ctl) not in FUSED_CONTROLLERS:
        return False
    if type(ctl) is Deliberative and not (ctl.params.plan_from_fix or ctl.params.approach_speed_mps is not None):
        return False
    sensor, est, th, imu = model.sensor, model.navigator.estimator, prof.thruster, prof.imu
    if not ((type(sensor) is ExactSensor) or (type(sensor) is LaserSensor
                                               and _scalars(sensor, ("abs_error_m", "rel_error", "dropout_prob")))):
        return False
    if not (type(est) is PassThrough or (type(est) is RandomWalkKalman and _scalars(est, ("q_m2", "r_m2", "p0_m2")))):
        return False
    if model.navigator._predict is not None or model.navigator._burn is not None:
        return False
    from proxops.sim import _velocity_check

    if _velocity_check(model.navigator) is False:
        return False
    if not ((type(th) is PaperThruster and _scalars(th, ("min_speed_mps", "rel_error", "abs_error_mps", "max_speed_l1_mps")))
            or (type(th) is PhysicalThruster
                and _scalars(th, ("min_impulse_mps", "rel_error", "abs_error_mps", "max_dv_per_burn_mps")))):
        return False
    if not (type(imu) is PerfectIMU or (type(imu) is MemsIMU and _scalars(imu, ("vrw_mps_per_sqrt_s", "thrust_accel_mps2")))):
        return False
    return _kernel.numba_impl() is not None


def run(model, state):
    """Every running trial of `state` advanced to its outcome (a new State; check `eligible` first)."""
    from proxops.sim import NEAR_PORT_M, State, _velocity_check

    prof, ctl, nav = model.profile, model.controller, state.nav
    sensor, est, th, imu = model.sensor, model.navigator.estimator, prof.thruster, prof.imu
    n = len(state)
    idx = np.flatnonzero(state.outcome == 0)
    r, v = state.r_lvlh_m.copy(), state.v_lvlh_mps.copy()
    x, nv, prior = nav["x_m"].copy(), nav["v_mps"].copy(), nav["prior_m"].copy()
    started, blind = nav["started"].copy(), nav["blind"].copy()
    kalman = type(est) is RandomWalkKalman
    p_m2 = nav["p_m2"].copy() if kalman else np.zeros((n, 3))
    k, next_due, mode = state.step.copy(), state.next_due.copy(), state.mode.copy()
    fuel1, fuel2, burns, drops = state.fuel_l1_mps.copy(), state.fuel_l2_mps.copy(), state.n_burns.copy(), state.n_dropouts.copy()
    outcome, collision = state.outcome.copy(), state.collision.copy()
    closest, closest_step = state.closest_m.copy(), state.closest_step.copy()
    vmax, n_cone = state.vmax_near_mps.copy(), state.n_cone_violations.copy()
    mems = type(imu) is MemsIMU
    imu_scale = state.imu["imu_scale"] if mems else np.zeros((n, 3))
    imu_bias = state.imu["imu_bias_mps2"] if mems else np.zeros((n, 3))
    laser = type(sensor) is LaserSensor
    # sensor: kind (0 exact, 1 laser), abs error, rel error, abs^2 / 3, dropout probability
    sens = np.array([1.0 if laser else 0.0, sensor.abs_error_m if laser else 0.0, sensor.rel_error if laser else 0.0,
                     (sensor.abs_error_m**2 / 3.0) if laser else 0.0, sensor.dropout_prob if laser else 0.0])
    # estimator: kind (0 none, 1 kalman), q, r, p0, reported sigma
    estp = np.array([1.0 if kalman else 0.0, est.q_m2 if kalman else 0.0, est.r_m2 if kalman else 0.0,
                     est.p0_m2 if kalman else 0.0, 1.0 if kalman and est.use_reported_sigma else 0.0])
    paper_th = type(th) is PaperThruster
    thp = np.array([1.0 if paper_th else 0.0, th.min_speed_mps if paper_th else th.min_impulse_mps, th.rel_error,
                    th.abs_error_mps, th.max_speed_l1_mps if paper_th else th.max_dv_per_burn_mps])
    imup = np.array([1.0 if mems else 0.0, imu.thrust_accel_mps2 if mems else 1.0,
                     (float(np.sqrt(3.0)) * imu.vrw_mps_per_sqrt_s) if mems else 0.0])
    ax, lat1, lat2 = ((int(np.argmax(np.abs(ctl.ctx.port_lvlh_m))),) * 3)
    if type(ctl) is Reactive:
        kind = _REACTIVE
        ax, lat1, lat2 = ctl.axes
        rp = ctl.params
        g_scale = (rp.sigma_in**2) if rp.gaussian_as_coded else (2.0 * rp.sigma_in**2)
        ctlp = np.array([rp.a, rp.b, g_scale, 1.0 if rp.gaussian_as_coded else 0.0, rp.unit_speed_mps, IN_M,
                         0.0, 0.0, 0.0, 0.0, 0.0])
        holds = np.ones(3, np.int64)
    else:
        kind = _DELIBERATIVE
        dp = ctl.params
        tol = 1.0 + 1e-9
        ctlp = np.array([dp.final_approach_m * tol, dp.closing_m * tol, dp.burn_time_s[0], dp.burn_time_s[1],
                         dp.burn_time_s[2], 1.0 if dp.plan_from_fix else 0.0,
                         0.0 if dp.approach_speed_mps is None else dp.approach_speed_mps, 0.0, 0.0, 0.0, 0.0])
        holds = np.asarray(ctl.hold_steps, np.int64)
    keepout = -1.0 if prof.keepout_radius_m is None else prof.keepout_radius_m
    capture_l1 = -1.0 if prof.capture_l1_m is None else prof.capture_l1_m
    decide = np.array([model.cone_cos, float(prof.approach_cone_range_m), NEAR_PORT_M, capture_l1,
                       float(prof.capture_radius_m), float(prof.contact_speed_max_mps), keepout])
    flags = np.array([prof.frozen_velocity, prof.capture_every_step, prof.capture_l1_m is not None], np.bool_)
    check = _velocity_check(model.navigator)
    if check is not None:
        names = ("fix_dr_m", "fix_sigma_m", "fix_age", "v_err_mps", "v_err_p")
        vc = {key: nav[key].copy() for key in names}
        checkp = np.array([1.0, check.q_mps2, model.dt_s])
    else:
        vc = {"fix_dr_m": np.zeros((n, 3)), "fix_sigma_m": np.zeros((n, 3)), "fix_age": np.zeros(n, np.int64),
              "v_err_mps": np.zeros((n, 3)), "v_err_p": np.zeros((n, 3))}
        checkp = np.zeros(3)
    _kernel.numba_impl()(
        checkp, vc["fix_dr_m"], vc["fix_sigma_m"], vc["fix_age"], vc["v_err_mps"], vc["v_err_p"],
        idx, kind, ax, lat1, lat2, r, v, x, nv, prior, started, blind, p_m2, k, next_due, mode, fuel1, fuel2, burns, drops,
        outcome, collision, closest, closest_step, vmax, n_cone, imu_scale, imu_bias, state.keys["sensor"],
        state.keys["thruster"], state.keys["imu"], model.propagator._phi_t, model.navigator._phi_t, model.port_lvlh_m,
        model.docking_axis, float(prof.n_radps), sens, estp, thp, imup, ctlp, holds, decide, flags, int(model.max_steps))
    new_nav = {**nav, "x_m": x, "v_mps": nv, "prior_m": prior, "started": started, "blind": blind}
    if kalman:
        new_nav["p_m2"] = p_m2
    if check is not None:
        new_nav.update(vc)
    return State(
        trial_id=state.trial_id, step=k, r_lvlh_m=r, v_lvlh_mps=v, nav=new_nav, ctrl=state.ctrl, imu=state.imu,
        keys=state.keys, next_due=next_due, mode=mode, fuel_l1_mps=fuel1, fuel_l2_mps=fuel2, n_burns=burns,
        n_dropouts=drops, outcome=outcome, collision=collision, params=state.params, closest_m=closest,
        closest_step=closest_step, vmax_near_mps=vmax, n_cone_violations=n_cone,
    )


def _make_kernel():
    import numba

    u64 = np.uint64

    @numba.njit(inline="always")
    def _nan_to_num(a):  # pragma: no cover - compiled: numpy's nan_to_num of one float64
        if a != a:
            return 0.0
        if a == np.inf:
            return 1.7976931348623157e308
        if a == -np.inf:
            return -1.7976931348623157e308
        return a

    @numba.njit(inline="always")
    def sym(key, step, j):  # pragma: no cover - compiled: draw j of a step, U(-1, 1), as proxops.rng draws it
        z = key + (u64(step) * u64(16) + u64(j + 1)) * u64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> u64(30))) * u64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> u64(27))) * u64(0x94D049BB133111EB)
        z = z ^ (z >> u64(31))
        return 2.0 * (np.float64(z >> u64(11)) * 1.1102230246251565e-16) - 1.0

    @numba.njit(inline="always")
    def targeting(n, t, x0, y0, z0, port):  # pragma: no cover - compiled: proxops.cw.targeting_velocity
        nt = n * t
        s, c = np.sin(nt), np.cos(nt)
        h = np.sin(0.5 * nt)
        one_minus_c = 2.0 * (h * h)
        b1 = port[0] - (4.0 - 3.0 * c) * x0
        b2 = port[1] - (6.0 * (s - nt) * x0 + y0)
        b3 = port[2] - c * z0
        a, b, d = s / n, 2.0 * one_minus_c / n, (4.0 * s - 3.0 * nt) / n
        det = a * d + b * b
        return (d * b1 - b * b2) / det, (a * b2 + b * b1) / det, b3 / a

    @numba.njit(cache=True, nogil=True)
    def kernel(checkp, fix_dr, fix_sigma, fix_age, v_err, v_err_p, idx, kind, ax, lat1, lat2, r, v, x, nv, prior, started, blind, p_m2, k, next_due, mode, fuel1, fuel2,
               burns, drops, outcome, collision, closest, closest_step, vmax, n_cone, imu_scale, imu_bias, k_sensor,
               k_thruster, k_imu, p, q, port, axis, n_radps, sens, estp, thp, imup, ctlp, holds, decide, flags,
               max_steps):  # pragma: no cover - compiled
        cone_cos, cone_range, near_m, capture_l1 = decide[0], decide[1], decide[2], decide[3]
        capture_radius, contact_max, keepout = decide[4], decide[5], decide[6]
        frozen, every_step, paper_capture = flags[0], flags[1], flags[2]
        reach = max(near_m, cone_range)
        reach2 = reach * reach
        capture2 = capture_radius * capture_radius * (1.0 + 1e-6)
        keepout2 = keepout * keepout * (1.0 + 1e-6) if keepout > 0.0 else -1.0
        rv = np.empty(6)
        for i in idx:
            ki, nd, out, why = k[i], next_due[i], outcome[i], collision[i]
            cl, cls, vm, nc = closest[i], closest_step[i], vmax[i], n_cone[i]
            while True:
                if ki == nd:  # ---- the controller is due: sense, estimate, command, actuate, report
                    # sensor
                    valid = True
                    if sens[0] == 0.0:
                        z0, z1, z2 = r[i, 0], r[i, 1], r[i, 2]
                        s0 = s1 = s2 = 0.0
                    else:
                        ab, rel, ab2 = sens[1], sens[2], sens[3]
                        z0 = (r[i, 0] + ab * sym(k_sensor[i], ki, 0)) * (1.0 + rel * sym(k_sensor[i], ki, 3))
                        z1 = (r[i, 1] + ab * sym(k_sensor[i], ki, 1)) * (1.0 + rel * sym(k_sensor[i], ki, 4))
                        z2 = (r[i, 2] + ab * sym(k_sensor[i], ki, 2)) * (1.0 + rel * sym(k_sensor[i], ki, 5))
                        t0, t1, t2 = z0 * rel, z1 * rel, z2 * rel
                        s0, s1, s2 = np.sqrt(ab2 + t0 * t0 / 3.0), np.sqrt(ab2 + t1 * t1 / 3.0), np.sqrt(ab2 + t2 * t2 / 3.0)
                        if sens[4] > 0.0 and 0.5 * (sym(k_sensor[i], ki, 6) + 1.0) < sens[4]:
                            valid = False
                            z0 = z1 = z2 = np.nan
                    # navigation's velocity check: the error of the dead-reckoned velocity, from successive fixes
                    if checkp[0] != 0.0 and valid:
                        seen = np.isfinite(fix_dr[i, 0]) and fix_age[i] > 0
                        elapsed = max(fix_age[i], 1) * checkp[2]
                        zs = (z0, z1, z2)
                        ss = (s0, s1, s2)
                        for a in range(3):
                            sa = _nan_to_num(ss[a])
                            ya = (_nan_to_num(zs[a]) - _nan_to_num(fix_dr[i, a])) if seen else 0.0
                            ya = ya / elapsed
                            fs = fix_sigma[i, a]
                            ra = (fs * fs + sa * sa) / (elapsed * elapsed)
                            pa = v_err_p[i, a]
                            ka = pa / ((pa + ra) + 1e-300) if seen else 0.0
                            v_err[i, a] = v_err[i, a] + ka * (ya - v_err[i, a])
                            v_err_p[i, a] = (1.0 - ka) * pa
                            fix_dr[i, a], fix_sigma[i, a] = zs[a], sa
                        fix_age[i] = 0
                    # estimator
                    if estp[0] == 0.0:
                        if valid:
                            x[i, 0], x[i, 1], x[i, 2] = z0, z1, z2
                            started[i] = True
                    else:
                        first = valid and not started[i]
                        started[i] = started[i] or valid
                        zs = (z0, z1, z2)
                        ss = (s0, s1, s2)
                        for a in range(3):
                            xa, pa = x[i, a], p_m2[i, a]
                            if first:
                                xa, pa = zs[a], estp[3]
                            if started[i]:
                                pa = pa + estp[1]
                            upd = started[i] and valid
                            if estp[4] != 0.0:
                                sa = ss[a] if upd else 0.0
                                ra = sa * sa
                            else:
                                ra = estp[2]
                            ka = pa / (pa + ra)
                            if upd:
                                xa = xa + ka * (zs[a] - xa)
                                pa = (1.0 - ka) * pa
                            x[i, a], p_m2[i, a] = xa, pa
                    blind[i] = started[i] and not valid
                    ok = started[i]
                    e0, e1, e2 = x[i, 0], x[i, 1], x[i, 2]
                    # controller
                    fire, hold, md = False, 1, 0
                    d0 = d1 = d2v = 0.0
                    if kind == 1:  # reactive
                        if not ok:
                            e0 = e1 = e2 = 0.0
                        rv[0], rv[1], rv[2] = (e0 - port[0]) / ctlp[5], (e1 - port[1]) / ctlp[5], (e2 - port[2]) / ctlp[5]
                        dx = rv[ax]
                        w0 = np.abs(dx) + 1.0
                        w1 = ctlp[0] ** max(dx, -700.0)
                        if ctlp[3] != 0.0:
                            g = dx * dx / 2.0 * ctlp[2]
                        else:
                            g = dx * dx / ctlp[2]
                        w2 = ctlp[1] * np.exp(-g)
                        f1, f2 = -rv[lat1], -rv[lat2]
                        w3, w4 = f1 * f1 + np.abs(f1), f2 * f2 + np.abs(f2)
                        total = (((w0 + w1) + w2) + w3) + w4
                        rv[3 + ax] = (w0 * -np.sign(dx) + w1 * np.sign(dx)) / total
                        rv[3 + lat1] = w3 * np.sign(f1) / total
                        rv[3 + lat2] = w4 * np.sign(f2) / total
                        d0, d1, d2v = rv[3] * ctlp[4], rv[4] * ctlp[4], rv[5] * ctlp[4]
                        # the dominant behaviour (numpy's argmax: the first maximum, a NaN first)
                        best, md = w0, 0
                        if best == best:
                            for j, wj in enumerate((w1, w2, w3, w4)):
                                if wj != wj:
                                    md = j + 1
                                    break
                                if wj > best:
                                    best, md = wj, j + 1
                        if ok:
                            fire = True
                        else:
                            md = 0
                    elif ok:  # deliberative
                        dist0 = np.sqrt((e0 * e0 + e1 * e1) + e2 * e2)
                        md = 2 if dist0 <= ctlp[0] else (1 if dist0 <= ctlp[1] else 0)
                        burn_t = ctlp[2 + md]
                        if ctlp[5] != 0.0:  # plan from the exact fix
                            d0, d1, d2v = targeting(n_radps, burn_t, r[i, 0], r[i, 1], r[i, 2], port)
                        else:
                            c0, c1, c2 = e0 - port[0], e1 - port[1], e2 - port[2]
                            horizon = max(burn_t, np.sqrt((c0 * c0 + c1 * c1) + c2 * c2) / ctlp[6])
                            d0, d1, d2v = targeting(n_radps, horizon, e0, e1, e2, port)
                            speed = np.sqrt((d0 * d0 + d1 * d1) + d2v * d2v)
                            f = min(1.0, ctlp[6] / max(speed, 1e-300))
                            d0, d1, d2v = d0 * f, d1 * f, d2v * f
                        fire, hold = True, holds[md]
                    # thrusters
                    m, rel_e, abs_e, vcap = thp[1], thp[2], thp[3], thp[4]
                    dv0 = dv1 = dv2 = 0.0
                    if thp[0] != 0.0:  # paper: the desired velocity against the true one
                        if fire:
                            norm = (np.abs(d0) + np.abs(d1)) + np.abs(d2v)
                            scale = vcap / norm if norm > vcap else 1.0
                            des = (d0, d1, d2v)
                            for a in range(3):
                                da = des[a] * scale
                                gain = 1.0 + rel_e * sym(k_thruster[i], ki, a)
                                va = v[i, a]
                                change = da - va
                                if np.abs(da) < m:
                                    nva = abs_e * sym(k_thruster[i], ki, 3 + a)
                                elif np.abs(change) < m:
                                    if np.abs(change) >= 0.5 * m:
                                        nva = va + (np.sign(change) * m) * gain
                                    else:
                                        nva = va
                                else:
                                    nva = da * gain
                                dva = nva - va
                                v[i, a] = nva
                                if a == 0:
                                    dv0 = dva
                                elif a == 1:
                                    dv1 = dva
                                else:
                                    dv2 = dva
                    else:  # physical: the change from the velocity navigation knows
                        cmd = (d0 - nv[i, 0], d1 - nv[i, 1], d2v - nv[i, 2])
                        for a in range(3):
                            ca = cmd[a] if fire else 0.0
                            if np.abs(ca) >= m:
                                dd = min(max(ca, -vcap), vcap)
                                dva = dd * (1.0 + rel_e * sym(k_thruster[i], ki, a)) + abs_e * sym(k_thruster[i], ki, 3 + a)
                            else:
                                dva = 0.0
                            v[i, a] = v[i, a] + dva
                            if a == 0:
                                dv0 = dva
                            elif a == 1:
                                dv1 = dva
                            else:
                                dv2 = dva
                    # the IMU's report to navigation
                    l1dv = (np.abs(dv0) + np.abs(dv1)) + np.abs(dv2)
                    if imup[0] != 0.0:
                        if l1dv > 0.0:
                            tau = max(max(np.abs(dv0), np.abs(dv1)), np.abs(dv2)) / imup[1]
                            amp = imup[2] * np.sqrt(tau)
                            q0 = (dv0 * (1.0 + imu_scale[i, 0]) + imu_bias[i, 0] * tau) + amp * sym(k_imu[i], ki, 0)
                            q1 = (dv1 * (1.0 + imu_scale[i, 1]) + imu_bias[i, 1] * tau) + amp * sym(k_imu[i], ki, 1)
                            q2 = (dv2 * (1.0 + imu_scale[i, 2]) + imu_bias[i, 2] * tau) + amp * sym(k_imu[i], ki, 2)
                        else:
                            q0 = q1 = q2 = 0.0
                    else:
                        q0, q1, q2 = dv0, dv1, dv2
                    nv[i, 0], nv[i, 1], nv[i, 2] = nv[i, 0] + q0, nv[i, 1] + q1, nv[i, 2] + q2
                    # counters
                    fuel1[i] = fuel1[i] + l1dv
                    fuel2[i] = fuel2[i] + np.sqrt((dv0 * dv0 + dv1 * dv1) + dv2 * dv2)
                    if l1dv > 0.0:
                        burns[i] += 1
                    if not valid:
                        drops[i] += 1
                    mode[i] = md
                    nd = ki + max(hold, 1)
                # ---- propagate the truth and navigation
                r0, r1, r2, v0, v1, v2 = r[i, 0], r[i, 1], r[i, 2], v[i, 0], v[i, 1], v[i, 2]
                n0 = (r0 * p[0, 0] + r1 * p[1, 0] + r2 * p[2, 0]) + (v0 * p[3, 0] + v1 * p[4, 0] + v2 * p[5, 0])
                n1 = (r0 * p[0, 1] + r1 * p[1, 1] + r2 * p[2, 1]) + (v0 * p[3, 1] + v1 * p[4, 1] + v2 * p[5, 1])
                n2 = (r0 * p[0, 2] + r1 * p[1, 2] + r2 * p[2, 2]) + (v0 * p[3, 2] + v1 * p[4, 2] + v2 * p[5, 2])
                if not frozen:
                    u0 = (r0 * p[0, 3] + r1 * p[1, 3] + r2 * p[2, 3]) + (v0 * p[3, 3] + v1 * p[4, 3] + v2 * p[5, 3])
                    u1 = (r0 * p[0, 4] + r1 * p[1, 4] + r2 * p[2, 4]) + (v0 * p[3, 4] + v1 * p[4, 4] + v2 * p[5, 4])
                    u2 = (r0 * p[0, 5] + r1 * p[1, 5] + r2 * p[2, 5]) + (v0 * p[3, 5] + v1 * p[4, 5] + v2 * p[5, 5])
                    v0, v1, v2 = u0, u1, u2
                r0, r1, r2 = n0, n1, n2
                r[i, 0], r[i, 1], r[i, 2], v[i, 0], v[i, 1], v[i, 2] = r0, r1, r2, v0, v1, v2
                if checkp[0] != 0.0 and not frozen:  # the check's last fix, with the velocity before this step
                    w0, w1, w2 = nv[i, 0], nv[i, 1], nv[i, 2]
                    f0, f1, f2 = fix_dr[i, 0], fix_dr[i, 1], fix_dr[i, 2]
                    g0, g1, g2 = _nan_to_num(f0), _nan_to_num(f1), _nan_to_num(f2)
                    h0 = (g0 * q[0, 0] + g1 * q[1, 0] + g2 * q[2, 0]) + (w0 * q[3, 0] + w1 * q[4, 0] + w2 * q[5, 0])
                    h1 = (g0 * q[0, 1] + g1 * q[1, 1] + g2 * q[2, 1]) + (w0 * q[3, 1] + w1 * q[4, 1] + w2 * q[5, 1])
                    h2 = (g0 * q[0, 2] + g1 * q[1, 2] + g2 * q[2, 2]) + (w0 * q[3, 2] + w1 * q[4, 2] + w2 * q[5, 2])
                    fix_dr[i, 0] = h0 if np.isfinite(f0) else np.nan
                    fix_dr[i, 1] = h1 if np.isfinite(f1) else np.nan
                    fix_dr[i, 2] = h2 if np.isfinite(f2) else np.nan
                    fix_age[i] += 1
                    for a in range(3):
                        v_err_p[i, a] = v_err_p[i, a] + checkp[1]
                if not frozen or blind[i]:
                    if frozen or started[i]:
                        x0, x1, x2 = x[i, 0], x[i, 1], x[i, 2]
                    else:
                        x0, x1, x2 = prior[i, 0], prior[i, 1], prior[i, 2]
                    w0, w1, w2 = nv[i, 0], nv[i, 1], nv[i, 2]
                    m0 = (x0 * q[0, 0] + x1 * q[1, 0] + x2 * q[2, 0]) + (w0 * q[3, 0] + w1 * q[4, 0] + w2 * q[5, 0])
                    m1 = (x0 * q[0, 1] + x1 * q[1, 1] + x2 * q[2, 1]) + (w0 * q[3, 1] + w1 * q[4, 1] + w2 * q[5, 1])
                    m2 = (x0 * q[0, 2] + x1 * q[1, 2] + x2 * q[2, 2]) + (w0 * q[3, 2] + w1 * q[4, 2] + w2 * q[5, 2])
                    if not frozen:
                        e0 = (x0 * q[0, 3] + x1 * q[1, 3] + x2 * q[2, 3]) + (w0 * q[3, 3] + w1 * q[4, 3] + w2 * q[5, 3])
                        e1 = (x0 * q[0, 4] + x1 * q[1, 4] + x2 * q[2, 4]) + (w0 * q[3, 4] + w1 * q[4, 4] + w2 * q[5, 4])
                        e2 = (x0 * q[0, 5] + x1 * q[1, 5] + x2 * q[2, 5]) + (w0 * q[3, 5] + w1 * q[4, 5] + w2 * q[5, 5])
                        nv[i, 0], nv[i, 1], nv[i, 2] = e0, e1, e2
                    if checkp[0] != 0.0 and not frozen and blind[i]:  # moved by the velocity error the fixes showed
                        c0, c1, c2 = v_err[i, 0], v_err[i, 1], v_err[i, 2]
                        m0 = m0 + ((0.0 * q[0, 0] + 0.0 * q[1, 0] + 0.0 * q[2, 0]) + (c0 * q[3, 0] + c1 * q[4, 0] + c2 * q[5, 0]))
                        m1 = m1 + ((0.0 * q[0, 1] + 0.0 * q[1, 1] + 0.0 * q[2, 1]) + (c0 * q[3, 1] + c1 * q[4, 1] + c2 * q[5, 1]))
                        m2 = m2 + ((0.0 * q[0, 2] + 0.0 * q[1, 2] + 0.0 * q[2, 2]) + (c0 * q[3, 2] + c1 * q[4, 2] + c2 * q[5, 2]))
                    if frozen or started[i]:
                        x[i, 0], x[i, 1], x[i, 2] = m0, m1, m2
                    else:
                        prior[i, 0], prior[i, 1], prior[i, 2] = m0, m1, m2
                ki += 1
                # ---- divergence, diagnostics, capture and collision, the time limit (as proxops.sim.coast)
                if not np.isfinite(((r0 + r1) + (r2 + v0)) + (v1 + v2)) and not (
                        np.isfinite(r0) and np.isfinite(r1) and np.isfinite(r2) and np.isfinite(v0)
                        and np.isfinite(v1) and np.isfinite(v2)):
                    out = 4
                    break
                a0, a1, a2 = r0 - port[0], r1 - port[1], r2 - port[2]
                dd2 = (a0 * a0 + a1 * a1) + a2 * a2
                if dd2 < cl * cl:
                    cl, cls = np.sqrt(dd2), ki
                if dd2 <= reach2:
                    dd = np.sqrt(dd2)
                    if dd <= near_m:
                        sp = np.sqrt((v0 * v0 + v1 * v1) + v2 * v2)
                        if sp > vm:
                            vm = sp
                    along = (a0 * axis[0] + a1 * axis[1]) + a2 * axis[2]
                    if dd <= cone_range and along < dd * cone_cos:
                        nc += 1
                if every_step or nd == ki:
                    if paper_capture:
                        if (np.abs(a0) + np.abs(a1)) + np.abs(a2) < capture_l1:
                            out = 1
                    else:
                        near = dd2 <= capture2 and np.sqrt(dd2) <= capture_radius
                        rr = (r0 * r0 + r1 * r1) + r2 * r2
                        hit_keepout = rr < keepout2 and np.sqrt(rr) < keepout
                        if near or hit_keepout:
                            if near and not np.sqrt((v0 * v0 + v1 * v1) + v2 * v2) > contact_max:
                                out, why = 1, 0
                            else:
                                out, why = 2, (1 if hit_keepout else 2)
                if out == 0 and ki >= max_steps:
                    out = 3
                if out != 0:
                    break
            k[i], next_due[i], outcome[i], collision[i] = ki, nd, out, why
            closest[i], closest_step[i], vmax[i], n_cone[i] = cl, cls, vm, nc

    return kernel


_kernel = _jit.select(None, _make_kernel)
