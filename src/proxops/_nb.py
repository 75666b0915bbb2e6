"""The compiled kernels: `proxops.models`' per-trial functions inlined into numba loops.

Imported only where numba's JIT runs. The batched step's loops (`proxops.models.batch`) are compiled
as they are; whole coasts (`coast`, `proxops.sim.coast`) and whole fused trials (`fused`,
`proxops._fused`) are the routes written here, each composed from the same per-trial functions. Every
kernel is a module-level function, so that numba's cache reloads it across processes, and so that
``proxops compile`` can build the ones Python calls ahead of time (`AOT_KERNELS`, `proxops._aot`); a
process with that build never imports this module.

numba's cache checks only the file a cached function is defined in; here a kernel's code comes from
several files, so every kernel of proxops's is stamped with the digest of all of them (`_stamp`):
a change to any model recompiles them all.
"""

import hashlib
import os
from pathlib import Path

import numba
import numpy as np
from numba.core import caching

from proxops import models
from proxops.models import batch, controllers, cw, decisions, estimators, imu, kalman, navigation, orbits, sensors, thrusters

SOURCES = [Path(__file__)] + models.sources()
"""Every file the kernels here are compiled from."""


def _stamp() -> None:
    """Stamp the cache of every kernel defined in `SOURCES` with all of their digest (numba's own stamp is
    the digest of the defining file alone, which would reload a kernel compiled from an older model)."""
    digest = hashlib.sha256(b"".join(p.read_bytes() for p in SOURCES)).digest()
    ours = {os.path.realpath(p) for p in SOURCES}

    def stamped(base):
        class Locator(base):
            def get_source_stamp(self):
                return digest

            @classmethod
            def from_function(cls, py_func, py_file):
                return super().from_function(py_func, py_file) if os.path.realpath(py_file) in ours else None

        Locator.__name__ = f"Proxops{base.__name__}"
        return Locator

    bases = (caching.UserProvidedCacheLocator, caching.InTreeCacheLocator, caching.UserWideCacheLocator)
    caching.CacheImpl._locator_classes[:0] = [stamped(b) for b in bases]


_stamp()
models.register(numba)


AOT_KERNELS = ("uniform", "symmetric", "after_step", "passive_check", "cw_step", "orbit_step", "paper_thruster", "physical_thruster",
               "mems_report", "laser", "lidar", "hold", "random_walk", "cw_kalman_predict", "cw_kalman_burn",
               "cw_kalman_fuse", "cw_kalman_fuse_directions",
               "velocity_check_fix", "velocity_check_propagate", "blind_position", "cw_targeting", "reactive",
               "reactive_axis", "deliberative", "glideslope", "hybrid", "lqr", "coast", "fused")
"""The kernels `proxops compile` builds ahead of time (the ones Python calls; `fused_parallel` is
replaced there by `fused` on threads)."""


def _kernel(fn):
    return numba.njit(cache=True, nogil=True)(fn)


uniform = _kernel(batch.uniform)
symmetric = _kernel(batch.symmetric)
after_step = _kernel(batch.after_step)
passive_check = _kernel(batch.passive_check)
cw_step = _kernel(batch.cw_step)
orbit_step = _kernel(batch.orbit_step)
paper_thruster = _kernel(batch.paper_thruster)
physical_thruster = _kernel(batch.physical_thruster)
mems_report = _kernel(batch.mems_report)
laser = _kernel(batch.laser)
lidar = _kernel(batch.lidar)
cw_kalman_fuse_directions = _kernel(batch.cw_kalman_fuse_directions)
hold = _kernel(batch.hold)
random_walk = _kernel(batch.random_walk)
cw_kalman_predict = _kernel(batch.cw_kalman_predict)
cw_kalman_burn = _kernel(batch.cw_kalman_burn)
cw_kalman_fuse = _kernel(batch.cw_kalman_fuse)
velocity_check_fix = _kernel(batch.velocity_check_fix)
velocity_check_propagate = _kernel(batch.velocity_check_propagate)
blind_position = _kernel(batch.blind_position)
cw_targeting = _kernel(batch.cw_targeting)
reactive = _kernel(batch.reactive)
reactive_axis = _kernel(batch.reactive_axis)
deliberative = _kernel(batch.deliberative)
glideslope = _kernel(batch.glideslope)
hybrid = _kernel(batch.hybrid)
lqr = _kernel(batch.lqr)


# whole coasts: `step`'s per-trial functions, step after step, for a trial whose controller is not due; a trial's
# steps depend on nothing but its own values
@numba.njit(cache=True, nogil=True)
def coast(idx, tr, sc, chk, bnd):  # pragma: no cover - compiled: the records of `proxops._records`
    r, v, x, nv, prior, started, blind, k, next_due, outcome, collision, closest, closest_step, vmax, n_cone = tr
    p, q, port, axis, values, flags, _ = sc  # (passive safety is checked where the controller is due, never here)
    checked, fix_dr, fix_age, v_err, v_err_p, q_check = chk
    lim = decisions.limits(values, flags, port, axis)
    frozen = lim.frozen
    for i in idx:
        r0, r1, r2, v0, v1, v2 = r[i, 0], r[i, 1], r[i, 2], v[i, 0], v[i, 1], v[i, 2]
        x0, x1, x2, w0, w1, w2 = x[i, 0], x[i, 1], x[i, 2], nv[i, 0], nv[i, 1], nv[i, 2]
        if not started[i]:
            x0, x1, x2 = prior[i, 0], prior[i, 1], prior[i, 2]
        ki, nd, out, why = k[i], next_due[i], outcome[i], collision[i]
        cl, cls, vm, nc = closest[i], closest_step[i], vmax[i], n_cone[i]
        tried = checked  # a coast is tried once (and again after each quiet piece); never with the velocity check
        while ki < nd:
            # a quiet coast (`quiet`): its steps but the last propagated with nothing decided between them
            span = 0 if tried else min(min(nd, lim.max_steps) - ki, bnd.shape[0] - 1)
            if span >= 2:
                tried = True
                n0, n1, n2 = cw.position(p, r0, r1, r2, v0, v1, v2)
                if quiet(r0, r1, r2, v0, v1, v2, n0, n1, n2, port, bnd, span, lim.event_m, lim.keepout):
                    r0, r1, r2, v0, v1, v2, x0, x1, x2, w0, w1, w2 = glide(
                        span - 1, (r0, r1, r2, v0, v1, v2), (x0, x1, x2, w0, w1, w2), p, q, frozen,
                        not frozen or blind[i])
                    ki += span - 1
                    tried = False
            r0, r1, r2, v0, v1, v2 = cw.propagate(p, frozen, r0, r1, r2, v0, v1, v2)
            # navigation (physical): the velocity check's last fix, dead-reckoned with the velocity before this step
            if checked and not frozen:
                fix_dr[i, 0], fix_dr[i, 1], fix_dr[i, 2] = navigation.check_propagate(
                    q, fix_dr[i, 0], fix_dr[i, 1], fix_dr[i, 2], w0, w1, w2)
                fix_age[i] += 1
                for a in range(3):
                    v_err_p[i, a] = v_err_p[i, a] + q_check
            # navigation: the mean (physical), or the blind trials' position (paper)
            if not frozen or blind[i]:
                m0, m1, m2, w0, w1, w2 = cw.propagate(q, frozen, x0, x1, x2, w0, w1, w2)
                if checked and not frozen and blind[i]:  # moved by the velocity error the fixes showed
                    c0, c1, c2 = navigation.blind_shift(q, v_err[i, 0], v_err[i, 1], v_err[i, 2])
                    m0, m1, m2 = m0 + c0, m1 + c1, m2 + c2
                x0, x1, x2 = m0, m1, m2
            ki += 1
            out, why, cl, cls, vm, nc = decisions.after_step(lim, ki, nd == ki, True, r0, r1, r2, v0, v1, v2, cl, cls,
                                                             vm, nc)
            if out != 0:
                break
        r[i, 0], r[i, 1], r[i, 2], v[i, 0], v[i, 1], v[i, 2] = r0, r1, r2, v0, v1, v2
        if started[i]:
            x[i, 0], x[i, 1], x[i, 2] = x0, x1, x2
        else:
            prior[i, 0], prior[i, 1], prior[i, 2] = x0, x1, x2
        nv[i, 0], nv[i, 1], nv[i, 2] = w0, w1, w2
        k[i], outcome[i], collision[i] = ki, out, why
        closest[i], closest_step[i], vmax[i], n_cone[i] = cl, cls, vm, nc


@numba.njit(inline="always")
def quiet(r0, r1, r2, v0, v1, v2, n0, n1, n2, port, bnd, span, event_m, keepout):  # pragma: no cover - compiled
    # True where the `span` steps of a coast from (r, v), whose first step ends at n, can decide nothing but the
    # closest approach, and that only at their last step: every step stays farther than `event_m` from the port
    # and outside the keep-out sphere, and the distance to the port moves one way throughout (so its least value
    # over the steps is the first's or the last's). `bnd[j]`: the largest norms over 1..j steps of the
    # displacement maps (position from position less one, from velocity; velocity from position, less one).
    rn = np.sqrt((r0 * r0 + r1 * r1) + r2 * r2)
    vn = np.sqrt((v0 * v0 + v1 * v1) + v2 * v2)
    moved = (bnd[span, 0] * rn + bnd[span, 1] * vn) * (1.0 + 1e-6) + 1e-9  # |r_j - r_0| over the coast
    turned = (bnd[span, 2] * rn + bnd[span, 3] * vn) * (1.0 + 1e-6) + 1e-12  # |v_j - v_0|
    e0, e1, e2 = r0 - port[0], r1 - port[1], r2 - port[2]
    d0 = np.sqrt((e0 * e0 + e1 * e1) + e2 * e2)
    if not d0 - moved > event_m:  # (a NaN fails too)
        return False
    if keepout > 0.0 and not rn - moved > keepout:
        return False
    # f_j = |r_j - port|^2 steps by 2 e_j . D_j + |D_j|^2 (D_j the j-th step's displacement), which differs from
    # the first step's by at most `wobble` (D_j - D_0 is at most `drift`); a first step larger than that sets the sign
    c0, c1, c2 = n0 - r0, n1 - r1, n2 - r2
    dn = np.sqrt((c0 * c0 + c1 * c1) + c2 * c2)
    drift = (bnd[1, 0] * moved + bnd[1, 1] * turned) * (1.0 + 1e-6)
    first = 2.0 * ((e0 * c0 + e1 * c1) + e2 * c2) + dn * dn
    wobble = 2.0 * d0 * drift + 2.0 * moved * dn + 2.0 * moved * drift + 2.0 * dn * drift + drift * drift
    return np.abs(first) > wobble + 1e-12 * (d0 * d0)


@numba.njit(inline="always")
def glide(steps, truth, mean, p, q, frozen, navigate):  # pragma: no cover - compiled
    # `steps` steps of the truth (r, v) and, where `navigate`, of navigation's mean (x, w), each propagated as
    # `proxops.sim.step` propagates one (with `frozen`, the paper's: the velocities held)
    # (two loops: one state's six numbers fit the registers, both states' do not, and spilling one onto the stack
    # at every step lengthens each step's chain of dependent operations)
    r0, r1, r2, v0, v1, v2 = truth
    for _ in range(steps):
        r0, r1, r2, v0, v1, v2 = cw.propagate(p, frozen, r0, r1, r2, v0, v1, v2)
    x0, x1, x2, w0, w1, w2 = mean
    for _ in range(steps if navigate else 0):
        x0, x1, x2, w0, w1, w2 = cw.propagate(q, frozen, x0, x1, x2, w0, w1, w2)
    return r0, r1, r2, v0, v1, v2, x0, x1, x2, w0, w1, w2


@numba.njit(inline="always")
def _measure(laser, ab, rel, dropout_prob, reported, key, ki, r0, r1, r2):  # pragma: no cover - compiled
    # the exact sensor, or the laser (abs error, rel error, dropout probability): (z, its stated sigma where a
    # filter weighs it, valid). Helpers here take numbers only: an array argument costs reference counting
    # at every call, which the hot loop would pay at every step
    if not laser:
        return r0, r1, r2, 0.0, 0.0, 0.0, True
    z0 = sensors.laser_axis(r0, key, ki, 0, ab, rel)
    z1 = sensors.laser_axis(r1, key, ki, 1, ab, rel)
    z2 = sensors.laser_axis(r2, key, ki, 2, ab, rel)
    s0 = s1 = s2 = 0.0
    if reported:
        s0, s1, s2 = sensors.laser_sigma(z0, ab, rel), sensors.laser_sigma(z1, ab, rel), sensors.laser_sigma(z2, ab, rel)
    if sensors.laser_dropped(key, ki, dropout_prob):
        return np.nan, np.nan, np.nan, s0, s1, s2, False
    return z0, z1, z2, s0, s1, s2, True


@numba.njit(inline="always")
def _sense(row, reported, key, ki, r0, r1, r2, dirs):  # pragma: no cover - compiled
    # the sensor of settings row `row` (`_measure`'s exact sensor or laser, or `_lidar`): (z, its stated sigma per
    # axis, valid, the lidar's sigmas along its error directions, zeros for the others)
    if row[0] == sensors.LIDAR:
        return _lidar(row[1], row[2], row[3], row[4], key, ki, r0, r1, r2, dirs)
    mz0, mz1, mz2, ms0, ms1, ms2, ok = _measure(row[0] == sensors.LASER, row[1], row[2], row[3], reported, key, ki, r0,
                                                r1, r2)
    return mz0, mz1, mz2, ms0, ms1, ms2, ok, 0.0, 0.0, 0.0


@numba.njit(inline="always")
def _lidar(range_sigma, range_sigma_rel, bearing_sigma, max_range, key, ki, r0, r1, r2, dirs):  # pragma: no cover
    # the lidar (`proxops.models.batch.lidar`'s trial): (z, its stated sigma per axis, valid, the sigmas along its
    # error directions), the directions written to the rows of `dirs` (3, 3)
    rho, az, el = sensors.lidar_measure(r0, r1, r2, key, ki, range_sigma, range_sigma_rel, bearing_sigma)
    fx0, fx1, fx2 = sensors.lidar_fix(rho, az, el)
    sg0, sg1, sg2 = sensors.lidar_sigma(rho, az, el, range_sigma, range_sigma_rel, bearing_sigma)
    sa0, sa1, sa2 = sensors.lidar_principal_sigma(rho, el, range_sigma, range_sigma_rel, bearing_sigma)
    (dirs[0, 0], dirs[0, 1], dirs[0, 2], dirs[1, 0], dirs[1, 1], dirs[1, 2], dirs[2, 0], dirs[2, 1],
     dirs[2, 2]) = sensors.lidar_directions(az, el)
    if sensors.lidar_polar(r0, r1, r2)[0] > max_range:
        return np.nan, np.nan, np.nan, sg0, sg1, sg2, False, sa0, sa1, sa2
    return fx0, fx1, fx2, sg0, sg1, sg2, True, sa0, sa1, sa2


@numba.njit(inline="always")
def _report(mems, accel, vrw, key, ki, dv0, dv1, dv2, s0, s1, s2, b0, b1, b2):  # pragma: no cover - compiled
    # the perfect IMU, or the MEMS one (thrust acceleration, random walk; the trial's scale factors s and biases
    # b): the reported change
    if not mems:
        return dv0, dv1, dv2
    if not (np.abs(dv0) + np.abs(dv1)) + np.abs(dv2) > 0.0:
        return 0.0, 0.0, 0.0
    tau = imu.burn_time(dv0, dv1, dv2, accel)
    return (imu.mems_axis(dv0, tau, s0, b0, key, ki, 0, vrw), imu.mems_axis(dv1, tau, s1, b1, key, ki, 1, vrw),
            imu.mems_axis(dv2, tau, s2, b2, key, ki, 2, vrw))


@numba.njit(inline="always")
def _record(buf, rows, j, ki, r, v, x, nv, i, md, due, dv, z, valid):  # pragma: no cover - compiled
    # the next telemetry row of the recorded trial i (`buf[j]`, `rows[j]` of them written) at step ki
    # (`proxops.sim.Telemetry`'s fields)
    b = buf[j, rows[j]]
    rows[j] += 1
    b[0] = ki
    for a in range(3):
        b[1 + a], b[4 + a], b[7 + a], b[10 + a] = r[i, a], v[i, a], x[i, a], nv[i, a]
    b[16] = md
    if due:
        b[13], b[14], b[15] = dv[0], dv[1], dv[2]
        b[17], b[18], b[19] = z[0], z[1], z[2]
        b[20] = 0.0 if valid else 1.0
    else:
        b[13] = b[14] = b[15] = 0.0
        b[17] = b[18] = b[19] = np.nan
        b[20] = 0.0


@numba.njit(inline="always")
def _axis(hold, x, p, z, sigma, valid, first, started, q, r, p0, reported):  # pragma: no cover - compiled
    # one axis of the estimator: no filter (`hold`: the latest fix), or the per-axis random-walk Kalman filter
    # (`started`: after this fix's start): the new estimate and variance
    if hold:
        return estimators.hold_axis(x, z, valid), p
    update = started and valid
    x, p = estimators.random_walk_start(x, p, z, first, p0)
    p = estimators.random_walk_predict(p, started, q)
    return estimators.random_walk_update(x, p, z, estimators.random_walk_variance(sigma, update, r, reported), update)


@numba.njit(inline="always")
def _settings(cv):  # pragma: no cover - compiled
    # every controller kind's settings record, read from one padded array (`_command` takes the one of its kind)
    return (controllers.reactive_record(cv), controllers.reactive_axis_record(cv), controllers.deliberative_record(cv),
            controllers.glideslope_record(cv), controllers.hybrid_record(cv), controllers.lqr_record(cv))


@numba.njit(inline="always")
def _count(fuel1, fuel2, burns, drops, dv0, dv1, dv2, valid):  # pragma: no cover - compiled
    # the counters after a due step's change dv: L1 and L2 fuel, burns, dropped measurements
    l1dv = (np.abs(dv0) + np.abs(dv1)) + np.abs(dv2)
    return (fuel1 + l1dv, fuel2 + np.sqrt((dv0 * dv0 + dv1 * dv1) + dv2 * dv2), burns + (1 if l1dv > 0.0 else 0),
            drops + (0 if valid else 1))


@numba.njit(inline="always")
def _command(kind, recs, ki, ok, e0, e1, e2, w0, w1, w2, f0, f1, f2, mem):  # pragma: no cover - compiled
    # the controller of kind `kind` (`controllers.KINDS`; `recs`: every kind's settings record, `mem`: its memory,
    # f the exact fix): (desired velocity, mode, fire, hold steps, new memory). Numbers only, as `_measure`
    m0, m1, m2, m3, m4 = mem
    if kind == controllers.REACTIVE:
        d0, d1, d2, md, fire, hold = controllers.reactive_command(recs[0], ki, ok, e0, e1, e2, w0, w1, w2, 0)
    elif kind == controllers.REACTIVE_AXIS:
        d0, d1, d2, md, fire, hold = controllers.reactive_axis_command(recs[1], ki, ok, e0, e1, e2, w0, w1, w2)
    elif kind == controllers.DELIBERATIVE:
        d0, d1, d2, md, fire, hold = controllers.deliberative_command(recs[2], ki, ok, e0, e1, e2, w0, w1, w2, f0, f1,
                                                                      f2)
    elif kind == controllers.GLIDESLOPE:
        d0, d1, d2, md, fire, hold, ph, pu, rho0, ps, nxt = controllers.glideslope_command(
            recs[3], ki, ok, e0, e1, e2, w0, w1, w2, int(m0), int(m1), m2, int(m3), int(m4))
        m0, m1, m2, m3, m4 = float(ph), float(pu), rho0, float(ps), float(nxt)
    elif kind == controllers.HYBRID:
        d0, d1, d2, md, fire, hold, leg = controllers.hybrid_command(recs[4], ki, ok, e0, e1, e2, w0, w1, w2, int(m0))
        m0 = float(leg)
    else:
        d0, d1, d2, md, fire, hold, m0, m1, m2 = controllers.lqr_command(recs[5], ki, ok, e0, e1, e2, w0, w1, w2, m0, m1,
                                                                         m2)
    return d0, d1, d2, md, fire, hold, (m0, m1, m2, m3, m4)


@numba.njit(inline="always")
def _user(command):  # pragma: no cover - compiled
    # a user kernel's command (`proxops.gnc.controllers.kernel`) in the types of `_command`'s
    d0, d1, d2, md, fire, hold, m = command
    return (float(d0), float(d1), float(d2), int(md), bool(fire), int(hold),
            (float(m[0]), float(m[1]), float(m[2]), float(m[3]), float(m[4])))


@numba.njit(inline="always")
def _thrust(th, key, ki, fire, d0, d1, d2, v0, v1, v2, n0, n1, n2):  # pragma: no cover - compiled
    # the thrusters (`th`: their settings row's numbers): the paper's (the desired velocity d against the true one v), or
    # the physical ones (the change from the velocity n navigation knows): (new true velocity, delivered change)
    paper, m, rel_e, abs_e, vcap = th[0] != 0.0, th[1], th[2], th[3], th[4]
    if paper:
        if not fire:
            return v0, v1, v2, 0.0, 0.0, 0.0
        scale = thrusters.paper_scale(d0, d1, d2, vcap)
        u0 = thrusters.paper_axis(v0, d0 * scale, key, ki, 0, m, rel_e, abs_e)
        u1 = thrusters.paper_axis(v1, d1 * scale, key, ki, 1, m, rel_e, abs_e)
        u2 = thrusters.paper_axis(v2, d2 * scale, key, ki, 2, m, rel_e, abs_e)
        return u0, u1, u2, u0 - v0, u1 - v1, u2 - v2
    c0, c1, c2 = (d0 - n0, d1 - n1, d2 - n2) if fire else (0.0, 0.0, 0.0)
    dv0 = thrusters.physical_axis(c0, key, ki, 0, m, rel_e, abs_e, vcap)
    dv1 = thrusters.physical_axis(c1, key, ki, 1, m, rel_e, abs_e, vcap)
    dv2 = thrusters.physical_axis(c2, key, ki, 2, m, rel_e, abs_e, vcap)
    return v0 + dv0, v1 + dv1, v2 + dv2, dv0, dv1, dv2


def _trials(user, idx, tr, sc, truth, sens, est, thp, imup, ctl, rec, bnd):  # pragma: no cover - compiled
    # `fused`, with `user` None, or a user's kernel in place of the built-in controller (numba prunes the other branch)
    (r, v, x, nv, prior, started, blind, p_m2, k, next_due, mode, fuel1, fuel2, burns, drops, outcome, collision,
     closest, closest_step, vmax, n_cone, imu_scale, imu_bias, k_sensor, k_thruster, k_imu, cmem, safety) = tr
    p, q, port, axis, values, flags, drift = sc
    slot, buf, rows = rec
    lim = decisions.limits(values, flags, port, axis)
    frozen, cw_kalman, beyond_cw = lim.frozen, est.kind == estimators.CW_KALMAN, truth.kind == orbits.ORBIT
    w, fp, dirs = np.empty((3, 6)), np.empty((6, 6)), np.empty((3, 3))  # scratch (this call's own: threads share none)
    recs = _settings(ctl.values)
    for i in idx:
        ki, nd, out, why = k[i], next_due[i], outcome[i], collision[i]
        cl, cls, vm, nc = closest[i], closest_step[i], vmax[i], n_cone[i]
        fresh = True  # the coast under way has not been tried for quiet
        dv0, dv1, dv2, z0, z1, z2, valid = 0.0, 0.0, 0.0, np.nan, np.nan, np.nan, True  # (read where due)
        while True:
            due = ki == nd
            if due:  # ---- sense, estimate, command, actuate, report (each table's row: the trial's, or the one)
                j, tj, ij = (i if sens.shape[0] > 1 else 0), (i if thp.shape[0] > 1 else 0), (i if imup.shape[0] > 1 else 0)
                is_lidar = sens[j, 0] == sensors.LIDAR  # (its error directions to `dirs`, the sigmas along them sd)
                z0, z1, z2, s0, s1, s2, valid, sd0, sd1, sd2 = _sense(sens[j], est.reported, k_sensor[i], ki, r[i, 0],
                                                                      r[i, 1], r[i, 2], dirs)
                zs, ss = (z0, z1, z2), (s0, s1, s2)  # the estimator: none (the latest fix), the random-walk or CW filter
                if cw_kalman and is_lidar:  # the fix's full covariance
                    started[i] = kalman.fuse_directions(x[i], nv[i], est.cov[i], started[i], valid, zs, dirs,
                                                        (sd0, sd1, sd2), w)
                elif cw_kalman:  # (the laser's sigma proportional to the position; 0 for the exact sensor's row)
                    rl = sensors.laser_sigma_rel(sens[j, 2])
                    started[i] = kalman.fuse(x[i], nv[i], est.cov[i], started[i], valid, zs, ss, (rl, rl, rl), w)
                else:
                    first, started[i] = valid and not started[i], started[i] or valid
                    for a in range(3):
                        x[i, a], p_m2[i, a] = _axis(est.kind == estimators.HOLD, x[i, a], p_m2[i, a], zs[a], ss[a], valid,
                                                    first, started[i], est.q_m2, est.r_m2, est.p0_m2, est.reported)
                blind[i] = started[i] and not valid
                mem = (cmem[i, 0], cmem[i, 1], cmem[i, 2], cmem[i, 3], cmem[i, 4])
                if user is None:
                    d0, d1, d2, md, fire, hold, mem = _command(ctl.kind, recs, ki, started[i], x[i, 0], x[i, 1], x[i, 2],
                                                               nv[i, 0], nv[i, 1], nv[i, 2], r[i, 0], r[i, 1], r[i, 2], mem)
                else:
                    d0, d1, d2, md, fire, hold, mem = user(ctl.values, ki, started[i], x[i, 0], x[i, 1], x[i, 2],
                                                           nv[i, 0], nv[i, 1], nv[i, 2], mem)
                cmem[i, 0], cmem[i, 1], cmem[i, 2], cmem[i, 3], cmem[i, 4] = mem
                v[i, 0], v[i, 1], v[i, 2], dv0, dv1, dv2 = _thrust((thp[tj, 0], thp[tj, 1], thp[tj, 2], thp[tj, 3], thp[tj, 4]),
                                                                   k_thruster[i], ki, fire, d0, d1, d2, v[i, 0], v[i, 1], v[i, 2],
                                                                   nv[i, 0], nv[i, 1], nv[i, 2])
                if lim.safe_steps > 0:  # passive safety, from the true state after the burn
                    _passive(lim, truth, i, ki, r, v, drift, safety)
                q0, q1, q2 = _report(imup[ij, 0] != 0.0, imup[ij, 1], imup[ij, 2], k_imu[i], ki, dv0, dv1, dv2, imu_scale[i, 0],
                                     imu_scale[i, 1], imu_scale[i, 2], imu_bias[i, 0], imu_bias[i, 1], imu_bias[i, 2])
                nv[i, 0], nv[i, 1], nv[i, 2] = nv[i, 0] + q0, nv[i, 1] + q1, nv[i, 2] + q2
                if cw_kalman:
                    kalman.cov_burn(est.cov[i], q0, q1, q2, est.accel, est.scale_error, est.bias, est.vrw2)
                fuel1[i], fuel2[i], burns[i], drops[i] = _count(fuel1[i], fuel2[i], burns[i], drops[i], dv0, dv1, dv2, valid)
                mode[i], nd, fresh = md, ki + max(hold, 1), True
            if slot[i] >= 0:  # a recorded trial: this step's telemetry row
                _record(buf, rows, slot[i], ki, r, v, x, nv, i, mode[i], due, (dv0, dv1, dv2), (z0, z1, z2), valid)
            # `bnd` None: never a quiet coast (compiled without this code); a coast is tried once, at its first step
            elif bnd is not None and fresh and not due:
                fresh = False
                span = min(min(nd, lim.max_steps) - ki, bnd.shape[0] - 1)
                if span >= 2:  # (`quiet` and `glide` called here, not from a helper: arrays passed on through a
                    # nested inlined call cost reference counting at every coast)
                    r0, r1, r2, v0, v1, v2 = r[i, 0], r[i, 1], r[i, 2], v[i, 0], v[i, 1], v[i, 2]
                    n0, n1, n2 = cw.position(p, r0, r1, r2, v0, v1, v2)
                    if quiet(r0, r1, r2, v0, v1, v2, n0, n1, n2, port, bnd, span, lim.event_m, lim.keepout):
                        own, navigate = frozen or started[i], not frozen or blind[i]
                        m0, m1, m2 = (x[i, 0], x[i, 1], x[i, 2]) if own else (prior[i, 0], prior[i, 1], prior[i, 2])
                        (r[i, 0], r[i, 1], r[i, 2], v[i, 0], v[i, 1], v[i, 2], m0, m1, m2, nv[i, 0], nv[i, 1], nv[i, 2]) = glide(
                            span - 1, (r0, r1, r2, v0, v1, v2), (m0, m1, m2, nv[i, 0], nv[i, 1], nv[i, 2]), p, q, frozen, navigate)
                        if own:  # (the mean as it was where not `navigate`)
                            x[i, 0], x[i, 1], x[i, 2] = m0, m1, m2
                        else:
                            prior[i, 0], prior[i, 1], prior[i, 2] = m0, m1, m2
                        for _ in range(span - 1 if cw_kalman else 0):
                            _cov_predict(est, i, fp)
                        ki += span - 1
            # ---- propagate the truth, and navigation's mean (physical) or the blind trials' position (paper)
            if beyond_cw:
                r0, r1, r2, v0, v1, v2 = _orbit(truth, i, r[i, 0], r[i, 1], r[i, 2], v[i, 0], v[i, 1], v[i, 2])
            else:
                r0, r1, r2, v0, v1, v2 = cw.propagate(p, frozen, r[i, 0], r[i, 1], r[i, 2], v[i, 0], v[i, 1], v[i, 2])
            r[i, 0], r[i, 1], r[i, 2], v[i, 0], v[i, 1], v[i, 2] = r0, r1, r2, v0, v1, v2
            if not frozen or blind[i]:
                own = frozen or started[i]
                x0, x1, x2 = (x[i, 0], x[i, 1], x[i, 2]) if own else (prior[i, 0], prior[i, 1], prior[i, 2])
                x0, x1, x2, nv[i, 0], nv[i, 1], nv[i, 2] = cw.propagate(q, frozen, x0, x1, x2, nv[i, 0], nv[i, 1], nv[i, 2])
                if own:
                    x[i, 0], x[i, 1], x[i, 2] = x0, x1, x2
                else:
                    prior[i, 0], prior[i, 1], prior[i, 2] = x0, x1, x2
                if cw_kalman:
                    _cov_predict(est, i, fp)
            ki += 1
            # ---- divergence, diagnostics, capture and collision, the time limit
            out, why, cl, cls, vm, nc = decisions.after_step(lim, ki, nd == ki, True, r0, r1, r2, v0, v1, v2, cl, cls, vm, nc)
            if out != 0:
                break
        k[i], next_due[i], outcome[i], collision[i] = ki, nd, out, why
        closest[i], closest_step[i], vmax[i], n_cone[i] = cl, cls, vm, nc


@numba.njit(inline="always")
def _cov_predict(est, i, fp):  # pragma: no cover - compiled
    # the CW filter's covariance of trial i over one step: ``Phi P Phi^T`` (`kalman.cov_predict`), plus the process
    # noise where the filter has one (`kalman.cov_add`)
    kalman.cov_predict(est.phi, est.cov[i], fp)
    if est.noise:
        kalman.cov_add(est.cov[i], est.q)


@numba.njit(inline="always")
def _passive(lim, truth, i, ki, r, v, drift, safety):  # pragma: no cover - compiled
    # trial i's passive safety at its controller's step ki (`proxops.models.batch.passive_check`'s trial), its
    # record in place
    row, orbit, tg = (i if truth.table.shape[0] > 1 else 0), truth.kind == orbits.ORBIT, truth.target
    m = orbits.Orbit(truth.j2, truth.atmosphere, truth.table[row, 0], truth.table[row, 1], truth.table[row, 2],
                     lim.safe_h, 1)
    t = (tg[i, 0], tg[i, 1], tg[i, 2], tg[i, 3], tg[i, 4], tg[i, 5]) if orbit else (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    safety[i, 0], safety[i, 1], safety[i, 2], safety[i, 3] = decisions.passive_check(
        lim, ki, orbit, m, t, drift, r[i, 0], r[i, 1], r[i, 2], v[i, 0], v[i, 1], v[i, 2], safety[i, 0], safety[i, 1],
        safety[i, 2], safety[i, 3])


@numba.njit(inline="always")
def _orbit(truth, i, r0, r1, r2, v0, v1, v2):  # pragma: no cover - compiled
    # trial i's truth beyond CW over one step (`orbits.propagate`, with its row of `truth.table`): its LVLH offset,
    # its target state advanced in place
    row = i if truth.table.shape[0] > 1 else 0
    settings = orbits.Orbit(truth.j2, truth.atmosphere, truth.table[row, 0], truth.table[row, 1], truth.table[row, 2],
                            truth.h, truth.n_sub)
    tg = truth.target
    tn, o0, o1, o2, o3, o4, o5 = orbits.propagate(settings, (tg[i, 0], tg[i, 1], tg[i, 2], tg[i, 3], tg[i, 4], tg[i, 5]),
                                                  r0, r1, r2, v0, v1, v2)
    tg[i, 0], tg[i, 1], tg[i, 2], tg[i, 3], tg[i, 4], tg[i, 5] = tn
    return o0, o1, o2, o3, o4, o5


_loop = numba.njit(cache=True, nogil=True)(_trials)
"""`_trials`, compiled for the built-in controllers (`user` None) and for users' kernels (`user` a function of
type `USER_FUNCTION`)."""

_F8 = numba.types.float64
USER_COMMAND = numba.types.Tuple((_F8, _F8, _F8, numba.types.int64, numba.types.boolean, numba.types.int64,
                                  numba.types.UniTuple(_F8, controllers.MEMORY_COLUMNS)))(
    numba.types.Array(_F8, 1, "C"), numba.types.int64, numba.types.boolean, _F8, _F8, _F8, _F8, _F8, _F8,
    numba.types.UniTuple(_F8, controllers.MEMORY_COLUMNS))
"""The signature of every user kernel as the loops call it: `_command`'s types."""
USER_FUNCTION = numba.types.FunctionType(USER_COMMAND)
"""The type the loops take a user's kernel as: a function of that signature, whatever the user's file. The loops
are compiled once for it and cached; each process passes its own compilation of the user's file (`user_command`),
so an edited file never runs stale code."""


def user_command(compiled):
    """A user's kernel, compiled by numba (`proxops.gnc.controllers.kernel.compiled`), as a `USER_FUNCTION`:
    its results converted to `_command`'s types."""

    @numba.njit(USER_COMMAND, nogil=True)
    def command(s, step, ok, x0, x1, x2, v0, v1, v2, mem):  # pragma: no cover - compiled
        return _user(compiled(s, step, ok, x0, x1, x2, v0, v1, v2, mem))

    return command


@numba.njit(cache=True, nogil=True)
def fused(idx, tr, sc, truth, sens, est, thp, imup, ctl, rec, bnd):  # pragma: no cover - compiled
    # whole trials of the built-in models: every part of a step in the step's order, each the per-trial function
    # the batched step calls (`proxops._fused.run`'s records: the trials' state `tr`, the scene `sc`, the truth
    # model `truth`, each part's settings, the recorder `rec`; `bnd`: the coasts' bounds, None for no quiet coasts);
    # a trial's steps depend only on its own values
    _loop(None, idx, tr, sc, truth, sens, est, thp, imup, ctl, rec, bnd)


def _fused_kernel(user, idx, tr, sc, truth, sens, est, thp, imup, ctl, rec, bnd):  # pragma: no cover - compiled
    # `fused` with a user controller's kernel `user` in place of the built-in controller
    _loop(user, idx, tr, sc, truth, sens, est, thp, imup, ctl, rec, bnd)


@numba.njit(cache=True, nogil=True, parallel=True)
def fused_parallel(parts, idx, tr, sc, truth, sens, est, thp, imup, ctl, rec, bnd):  # pragma: no cover - compiled
    # `fused` on `parts` contiguous shares of the trials, on numba's threads: a trial's arithmetic is its own
    # (every array row it touches is its own), so the bits are those of `fused` over all of them
    m = idx.shape[0]
    for c in numba.prange(parts):
        _loop(None, idx[m * c // parts: m * (c + 1) // parts], tr, sc, truth, sens, est, thp, imup, ctl, rec, bnd)


def _fused_kernel_parallel(parts, user, idx, tr, sc, truth, sens, est, thp, imup, ctl, rec, bnd):  # pragma: no cover
    # `fused_parallel` with a user controller's kernel (`_fused_kernel`)
    m = idx.shape[0]
    for c in numba.prange(parts):
        _loop(user, idx[m * c // parts: m * (c + 1) // parts], tr, sc, truth, sens, est, thp, imup, ctl, rec, bnd)


_entries: dict = {}
"""The loops that take a user's kernel, compiled, by their function and argument types."""


def _entry(fn, args, user_at: int, parallel: bool = False):
    # `fn` compiled for `args` with an explicit signature in which the user's kernel (`args[user_at]`) is a
    # `USER_FUNCTION`: without one, numba would type the kernel by its own identity and compile (and cache) a
    # variant of the loop per kernel and process
    sig = tuple(USER_FUNCTION if j == user_at else numba.typeof(a) for j, a in enumerate(args))
    if (fn, sig) not in _entries:
        _entries[fn, sig] = numba.njit(sig, cache=True, nogil=True, parallel=parallel)(fn)
    return _entries[fn, sig]


def fused_kernel(user, idx, tr, sc, truth, sens, est, thp, imup, ctl, rec, bnd) -> None:
    """`fused` with a user controller's kernel (a `USER_FUNCTION`: `user_command`) in place of the built-in one."""
    args = (user, idx, tr, sc, truth, sens, est, thp, imup, ctl, rec, bnd)
    _entry(_fused_kernel, args, 0)(*args)


def fused_kernel_parallel(parts, user, idx, tr, sc, truth, sens, est, thp, imup, ctl, rec, bnd) -> None:
    """`fused_parallel` with a user controller's kernel (`fused_kernel`)."""
    args = (parts, user, idx, tr, sc, truth, sens, est, thp, imup, ctl, rec, bnd)
    _entry(_fused_kernel_parallel, args, 1, parallel=True)(*args)


def kernel_controller(user, values, step, valid, r, v, mem, v_des, fire, hold, mode) -> None:
    """`proxops.models.batch.kernel_controller`: a user's kernel (a `USER_FUNCTION`) over a batch. Its arguments
    always have the same types (`KernelController.command`'s arrays), so the loop is looked up once."""
    global _kernel_controller
    args = (user, values, step, valid, r, v, mem, v_des, fire, hold, mode)
    if _kernel_controller is None:
        _kernel_controller = _entry(batch.kernel_controller, args, 0)
    _kernel_controller(*args)


_kernel_controller = None
