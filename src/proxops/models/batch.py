"""The batched step's loops: each model of `proxops.models` over the trials of a batch, trial by trial.

`proxops._nb` compiles each loop into one numba kernel; where numba does not run, the batched step
calls these same loops as plain Python (`proxops._jit`). Arrays are (n_trials, ...) and the outputs
are written in place; per-trial settings are (n_trials,) arrays (a setting shared by every trial is
broadcast).
"""

import math

import numpy as np

from proxops.models import controllers, cw, decisions, estimators, imu, kalman, navigation, orbits, sensors, thrusters
from proxops.models.draws import counter, unit

KERNELS = ()
"""Loops are kernels of their own, not inlined into others."""


def cw_step(r, v, p, r_new, v_new):
    """`cw.propagate` (the full map) of every trial."""
    for i in range(r.shape[0]):
        r_new[i, 0], r_new[i, 1], r_new[i, 2], v_new[i, 0], v_new[i, 1], v_new[i, 2] = cw.propagate(
            p, False, r[i, 0], r[i, 1], r[i, 2], v[i, 0], v[i, 1], v[i, 2])


def orbit_step(target, r, v, j2, atmosphere, density, chaser_b, target_b, h, n_sub, target_new, r_new, v_new):
    """`orbits.propagate` of every trial: the target's inertial state `target` (n, 6) and the LVLH offset one step
    later (`density`, `chaser_b`, `target_b`: (n,) per trial)."""
    for i in range(r.shape[0]):
        m = orbits.Orbit(j2, atmosphere, density[i], chaser_b[i], target_b[i], h, n_sub)
        t = (target[i, 0], target[i, 1], target[i, 2], target[i, 3], target[i, 4], target[i, 5])
        t, r_new[i, 0], r_new[i, 1], r_new[i, 2], v_new[i, 0], v_new[i, 1], v_new[i, 2] = orbits.propagate(
            m, t, r[i, 0], r[i, 1], r[i, 2], v[i, 0], v[i, 1], v[i, 2])
        for j in range(6):
            target_new[i, j] = t[j]


def uniform(keys, steps, k, max_draws, out):
    """Draws 0..k-1 of each trial's step, U[0, 1)."""
    for i in range(keys.shape[0]):
        for j in range(k):
            out[i, j] = unit(keys[i], counter(steps[i], j, max_draws))


def symmetric(keys, steps, k, offset, max_draws, out):
    """Draws `offset`..`offset` + k - 1 of each trial's step, U(-1, 1)."""
    for i in range(keys.shape[0]):
        for j in range(k):
            out[i, j] = 2.0 * unit(keys[i], counter(steps[i], offset + j, max_draws)) - 1.0


def after_step(k, next_due, r, v, running, outcome, collision, closest, closest_step, vmax, n_cone, values, flags,
               port, axis, finite_check):
    """`decisions.after_step` of every trial where `running`, in place: its outcome and collision codes and
    its diagnostics (`values`, `flags`, `port`, `axis`: `decisions.limits`')."""
    lim = decisions.limits(values, flags, port, axis)
    for i in range(r.shape[0]):
        if running[i]:
            out, why, closest[i], closest_step[i], vmax[i], n_cone[i] = decisions.after_step(
                lim, k[i], next_due[i] == k[i], finite_check, r[i, 0], r[i, 1], r[i, 2], v[i, 0], v[i, 1], v[i, 2],
                closest[i], closest_step[i], vmax[i], n_cone[i])
            if out != 0:
                outcome[i], collision[i] = out, why


def passive_check(k, r, v, safety, target, j2, atmosphere, table, p, values, flags, port, axis):
    """`decisions.passive_check` of every trial at its controller's step `k`, in place: `safety` (n, 4), the trials'
    records (since, count, first) and the step of each one's next check. Under truth beyond CW `target`
    (n, 6) holds the targets' states and `j2`, `atmosphere` and `table` ((n, 3): the density setting and the
    ballistic coefficients) its settings; under CW `target` is (0, 6) and the CW map `p` drifts."""
    lim = decisions.limits(values, flags, port, axis)
    orbit = target.shape[0] > 0
    for i in range(r.shape[0]):
        m = orbits.Orbit(j2, atmosphere, table[i, 0], table[i, 1], table[i, 2], lim.safe_h, 1)
        t = ((target[i, 0], target[i, 1], target[i, 2], target[i, 3], target[i, 4], target[i, 5]) if orbit
             else (0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
        safety[i, 0], safety[i, 1], safety[i, 2], safety[i, 3] = decisions.passive_check(
            lim, k[i], orbit, m, t, p, r[i, 0], r[i, 1], r[i, 2], v[i, 0], v[i, 1], v[i, 2], safety[i, 0],
            safety[i, 1], safety[i, 2], safety[i, 3])


def paper_thruster(v, v_known, v_des, fire, keys, steps, min_speed, rel_error, abs_error, max_speed_l1, v_new, dv):
    """The `paper` thrusters of every trial: new true velocity and delivered change (trials not firing: kept). The
    desired velocity is compared with the true one (`v_known`, navigation's, is not read: `physical_thruster`'s
    arguments)."""
    for i in range(v.shape[0]):
        if not fire[i]:
            for a in range(3):
                v_new[i, a], dv[i, a] = v[i, a], 0.0
            continue
        scale = thrusters.paper_scale(v_des[i, 0], v_des[i, 1], v_des[i, 2], max_speed_l1[i])
        for a in range(3):
            v_new[i, a] = thrusters.paper_axis(v[i, a], v_des[i, a] * scale, keys[i], steps[i], a, min_speed[i],
                                               rel_error[i], abs_error[i])
            dv[i, a] = v_new[i, a] - v[i, a]


def physical_thruster(v, v_known, v_des, fire, keys, steps, min_impulse, rel_error, abs_error, max_dv, v_new, dv):
    """The `physical` thrusters of every trial, commanded the desired velocity less the one navigation knows."""
    for i in range(v.shape[0]):
        for a in range(3):
            cmd = v_des[i, a] - v_known[i, a] if fire[i] else 0.0
            dv[i, a] = thrusters.physical_axis(cmd, keys[i], steps[i], a, min_impulse[i], rel_error[i], abs_error[i],
                                               max_dv[i])
            v_new[i, a] = v[i, a] + dv[i, a]


def mems_report(dv, scale, bias, keys, steps, thrust_accel, vrw, out):
    """The MEMS IMU's report of every trial's burn (nothing where it did not burn)."""
    for i in range(dv.shape[0]):
        d0, d1, d2 = dv[i, 0], dv[i, 1], dv[i, 2]
        if (np.abs(d0) + np.abs(d1)) + np.abs(d2) > 0.0:
            tau = imu.burn_time(d0, d1, d2, thrust_accel[i])
            for a in range(3):
                out[i, a] = imu.mems_axis(dv[i, a], tau, scale[i, a], bias[i, a], keys[i], steps[i], a, vrw[i])
        else:
            for a in range(3):
                out[i, a] = 0.0


def laser(r, keys, steps, abs_error, rel_error, dropout_prob, z, sigma, dropped):
    """The laser's measurement of every trial: values, stated sigmas and dropouts."""
    for i in range(r.shape[0]):
        for a in range(3):
            z[i, a] = sensors.laser_axis(r[i, a], keys[i], steps[i], a, abs_error[i], rel_error[i])
            sigma[i, a] = sensors.laser_sigma(z[i, a], abs_error[i], rel_error[i])
        dropped[i] = sensors.laser_dropped(keys[i], steps[i], dropout_prob[i])


def lidar(r, keys, steps, range_sigma, range_sigma_rel, bearing_sigma, max_range, z, sigma, axes, sigma_axes, dropped):
    """The lidar's measurement of every trial: the Cartesian fixes, their stated sigmas per LVLH axis, the fixes'
    error directions `axes` (n, 3, 3: line of sight, azimuth, elevation) with the 1-sigma along each `sigma_axes`,
    and no return beyond `max_range` (m, of the true range)."""
    for i in range(r.shape[0]):
        rho, az, el = sensors.lidar_measure(r[i, 0], r[i, 1], r[i, 2], keys[i], steps[i], range_sigma[i],
                                            range_sigma_rel[i], bearing_sigma[i])
        z[i, 0], z[i, 1], z[i, 2] = sensors.lidar_fix(rho, az, el)
        sigma[i, 0], sigma[i, 1], sigma[i, 2] = sensors.lidar_sigma(rho, az, el, range_sigma[i], range_sigma_rel[i],
                                                                    bearing_sigma[i])
        sigma_axes[i, 0], sigma_axes[i, 1], sigma_axes[i, 2] = sensors.lidar_principal_sigma(
            rho, el, range_sigma[i], range_sigma_rel[i], bearing_sigma[i])
        d = sensors.lidar_directions(az, el)
        for k in range(3):
            for a in range(3):
                axes[i, k, a] = d[3 * k + a]
        dropped[i] = sensors.lidar_polar(r[i, 0], r[i, 1], r[i, 2])[0] > max_range[i]


def hold(x, started, z, valid, x_new, started_new):
    """No filter, for every trial: the latest valid measurement."""
    for i in range(x.shape[0]):
        for a in range(3):
            x_new[i, a] = estimators.hold_axis(x[i, a], z[i, a], valid[i])
        started_new[i] = started[i] or valid[i]


def random_walk(x, p, started, z, sigma, valid, q, r, p0, reported, x_new, p_new, started_new):
    """The random-walk Kalman filter's call for every trial, fusing the measurement parts `z`, `sigma`
    (m, n, 3) and `valid` (m, n) in turn: the prior from the first valid part of a trial without a fix, one
    prediction, then each valid part's update (one part: the filter's usual call)."""
    for i in range(x.shape[0]):
        s, any_valid = started[i], False
        for a in range(3):
            x_new[i, a], p_new[i, a] = x[i, a], p[i, a]
        for j in range(z.shape[0]):
            first = valid[j, i] and not s and not any_valid
            for a in range(3):
                x_new[i, a], p_new[i, a] = estimators.random_walk_start(x_new[i, a], p_new[i, a], z[j, i, a], first,
                                                                        p0[i])
            any_valid = any_valid or valid[j, i]
        s = s or any_valid
        for a in range(3):
            p_new[i, a] = estimators.random_walk_predict(p_new[i, a], s, q[i])
        for j in range(z.shape[0]):
            update = s and valid[j, i]
            for a in range(3):
                var = estimators.random_walk_variance(sigma[j, i, a], update, r[i], reported)
                x_new[i, a], p_new[i, a] = estimators.random_walk_update(x_new[i, a], p_new[i, a], z[j, i, a], var,
                                                                         update)
        started_new[i] = s


def cw_kalman_predict(p, phi, fp, q, noise, gamma, x, v):
    """`kalman.cov_predict` of every trial's covariance `p` (n, m, m), in place (`fp`: (m, m) scratch), plus the
    process noise `q` (m, m) where `noise`; where the state has a bias (`gamma` (6, 3), not (6, 0)), first
    `kalman.bias_drift` of every trial's mean `x` (n, 3) and `v` (n, 6)."""
    for i in range(p.shape[0]):
        if gamma.shape[1] > 0:
            kalman.bias_drift(gamma, x[i], v[i])
        kalman.cov_predict(phi, p[i], fp)
        if noise:
            kalman.cov_add(p[i], q)


def cw_kalman_burn(p, dv, accel, scale_error, bias, vrw2):
    """`kalman.cov_burn` of every trial's reported burn `dv` (n, 3), in place."""
    for i in range(p.shape[0]):
        kalman.cov_burn(p[i], dv[i, 0], dv[i, 1], dv[i, 2], accel, scale_error, bias, vrw2)


def cw_kalman_fuse(x, v, p, started, z, sigma, rel, valid, w):
    """`kalman.fuse` of every trial, in place, with the measurement parts `z`, `sigma`, `rel` (m, n, 3) and
    `valid` (m, n) in turn (`w`: (3, 6) scratch)."""
    for i in range(x.shape[0]):
        for j in range(z.shape[0]):
            started[i] = kalman.fuse(x[i], v[i], p[i], started[i], valid[j, i], (z[j, i, 0], z[j, i, 1], z[j, i, 2]),
                                     (sigma[j, i, 0], sigma[j, i, 1], sigma[j, i, 2]),
                                     (rel[j, i, 0], rel[j, i, 1], rel[j, i, 2]), w)


def cw_kalman_fuse_directions(x, v, p, started, z, axes, sigma_axes, valid, w):
    """`kalman.fuse_directions` of every trial, in place: one measurement part whose errors are independent along
    the directions `axes` (n, 3, 3) with the 1-sigmas `sigma_axes` (n, 3) (`w`: (3, m) scratch)."""
    for i in range(x.shape[0]):
        started[i] = kalman.fuse_directions(x[i], v[i], p[i], started[i], valid[i], (z[i, 0], z[i, 1], z[i, 2]),
                                            axes[i], (sigma_axes[i, 0], sigma_axes[i, 1], sigma_axes[i, 2]), w)


def velocity_check_fix(valid, fix_dr, fix_age, z, sigma, fix_sigma, v_err, p, s2, dt, gain):
    """`navigation.check_fix_axis` of every trial's fix, in place (`dt`: the step, s; `gain`: the innovations'
    weight)."""
    for i in range(z.shape[0]):
        seen = valid[i] and math.isfinite(fix_dr[i, 0]) and fix_age[i] > 0
        elapsed = max(fix_age[i], 1) * dt
        for a in range(3):
            v_err[i, a], p[i, a], s2[i, a], fix_dr[i, a], fix_sigma[i, a] = navigation.check_fix_axis(
                valid[i], seen, elapsed, z[i, a], sigma[i, a], fix_dr[i, a], fix_sigma[i, a], v_err[i, a], p[i, a],
                s2[i, a], gain)
        if valid[i]:
            fix_age[i] = 0


def velocity_check_propagate(fix_dr, v, fix_age, p, phi_t, q_dt):
    """One step of every trial's velocity check, in place: its last fix dead-reckoned with the velocity `v`,
    one step older, the error's variance grown by `q_dt`."""
    for i in range(fix_dr.shape[0]):
        fix_dr[i, 0], fix_dr[i, 1], fix_dr[i, 2] = navigation.check_propagate(
            phi_t, fix_dr[i, 0], fix_dr[i, 1], fix_dr[i, 2], v[i, 0], v[i, 1], v[i, 2])
        fix_age[i] += 1
        for a in range(3):
            p[i, a] = p[i, a] + q_dt


def blind_position(x, blind, v_err, phi_t):
    """The blind trials' positions moved, in place, by the velocity error their fixes showed
    (`navigation.blind_shift`)."""
    for i in range(x.shape[0]):
        if blind[i]:
            c0, c1, c2 = navigation.blind_shift(phi_t, v_err[i, 0], v_err[i, 1], v_err[i, 2])
            x[i, 0], x[i, 1], x[i, 2] = x[i, 0] + c0, x[i, 1] + c1, x[i, 2] + c2


def cw_targeting(n, t, r0, target, out):
    """`controllers.targeting` of every trial: the velocity carrying a CW coast from `r0` to `target` in `t`."""
    for i in range(r0.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = controllers.targeting(n, t[i], r0[i, 0], r0[i, 1], r0[i, 2], target[i, 0],
                                                                target[i, 1], target[i, 2])


def reactive(values, step, valid, r, v, blind_fixes, v_des, fire, hold, mode):
    """`controllers.reactive_command` of every trial (`values`: `controllers.pack` of its settings)."""
    s = controllers.reactive_record(values)
    for i in range(r.shape[0]):
        v_des[i, 0], v_des[i, 1], v_des[i, 2], mode[i], fire[i], hold[i] = controllers.reactive_command(
            s, step[i], valid[i], r[i, 0], r[i, 1], r[i, 2], v[i, 0], v[i, 1], v[i, 2], blind_fixes[i])


def reactive_axis(values, step, valid, r, v, v_des, fire, hold, mode):
    """`controllers.reactive_axis_command` of every trial."""
    s = controllers.reactive_axis_record(values)
    for i in range(r.shape[0]):
        v_des[i, 0], v_des[i, 1], v_des[i, 2], mode[i], fire[i], hold[i] = controllers.reactive_axis_command(
            s, step[i], valid[i], r[i, 0], r[i, 1], r[i, 2], v[i, 0], v[i, 1], v[i, 2])


def deliberative(values, step, valid, r, v, plan, v_des, fire, hold, mode):
    """`controllers.deliberative_command` of every trial (`plan`: the exact fixes, read where the settings plan
    from them)."""
    s = controllers.deliberative_record(values)
    for i in range(r.shape[0]):
        v_des[i, 0], v_des[i, 1], v_des[i, 2], mode[i], fire[i], hold[i] = controllers.deliberative_command(
            s, step[i], valid[i], r[i, 0], r[i, 1], r[i, 2], v[i, 0], v[i, 1], v[i, 2], plan[i, 0], plan[i, 1],
            plan[i, 2])


def kernel_controller(kernel, values, step, valid, r, v, mem, v_des, fire, hold, mode):
    """A user controller's per-trial function `kernel` (`proxops.gnc.controllers.kernel`) of every trial; its
    memory `mem` (n, 5) updated in place."""
    for i in range(r.shape[0]):
        d0, d1, d2, md, f, h, m = kernel(values, step[i], valid[i], r[i, 0], r[i, 1], r[i, 2], v[i, 0], v[i, 1], v[i, 2],
                                         (mem[i, 0], mem[i, 1], mem[i, 2], mem[i, 3], mem[i, 4]))
        v_des[i, 0], v_des[i, 1], v_des[i, 2], mode[i], fire[i], hold[i] = d0, d1, d2, md, f, h
        for j in range(5):
            mem[i, j] = m[j]


def glideslope(values, step, valid, r, v, phase, pulse, rho0, pulse_steps, next_pulse, v_des, fire, hold, mode):
    """`controllers.glideslope_command` of every trial; the memory (`phase` .. `next_pulse`) updated in place."""
    s = controllers.glideslope_record(values)
    for i in range(r.shape[0]):
        (v_des[i, 0], v_des[i, 1], v_des[i, 2], mode[i], fire[i], hold[i], phase[i], pulse[i], rho0[i],
         pulse_steps[i], next_pulse[i]) = controllers.glideslope_command(
            s, step[i], valid[i], r[i, 0], r[i, 1], r[i, 2], v[i, 0], v[i, 1], v[i, 2], phase[i], pulse[i], rho0[i],
            pulse_steps[i], next_pulse[i])


def hybrid(values, step, valid, r, v, leg, v_des, fire, hold, mode):
    """`controllers.hybrid_command` of every trial; the waypoint index `leg` updated in place."""
    s = controllers.hybrid_record(values)
    for i in range(r.shape[0]):
        v_des[i, 0], v_des[i, 1], v_des[i, 2], mode[i], fire[i], hold[i], leg[i] = controllers.hybrid_command(
            s, step[i], valid[i], r[i, 0], r[i, 1], r[i, 2], v[i, 0], v[i, 1], v[i, 2], leg[i])


def lqr(values, step, valid, r, v, z, v_des, fire, hold, mode):
    """`controllers.lqr_command` of every trial; the integrated error `z` updated in place."""
    s = controllers.lqr_record(values)
    for i in range(r.shape[0]):
        v_des[i, 0], v_des[i, 1], v_des[i, 2], mode[i], fire[i], hold[i], z[i, 0], z[i, 1], z[i, 2] = (
            controllers.lqr_command(s, step[i], valid[i], r[i, 0], r[i, 1], r[i, 2], v[i, 0], v[i, 1], v[i, 2],
                                    z[i, 0], z[i, 1], z[i, 2]))
