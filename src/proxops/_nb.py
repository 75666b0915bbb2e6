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
from proxops.models import batch, cw, decisions, estimators, imu, sensors, thrusters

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


@numba.njit(inline="always")
def _nan_to_num(a):  # pragma: no cover - compiled: numpy's nan_to_num of one float64
    if a != a:
        return 0.0
    if a == np.inf:
        return 1.7976931348623157e308
    if a == -np.inf:
        return -1.7976931348623157e308
    return a


AOT_KERNELS = ("uniform", "symmetric", "after_step", "cw_step", "orbit_step", "paper_thruster", "physical_thruster",
               "mems_report", "laser", "hold", "random_walk", "coast", "pow_exp", "fused")
"""The kernels `proxops compile` builds ahead of time (the ones Python calls; `fused_parallel` is
replaced there by `fused` on threads)."""


def _kernel(fn):
    return numba.njit(cache=True, nogil=True)(fn)


uniform = _kernel(batch.uniform)
symmetric = _kernel(batch.symmetric)
after_step = _kernel(batch.after_step)
cw_step = _kernel(batch.cw_step)
orbit_step = _kernel(batch.orbit_step)
paper_thruster = _kernel(batch.paper_thruster)
physical_thruster = _kernel(batch.physical_thruster)
mems_report = _kernel(batch.mems_report)
laser = _kernel(batch.laser)
hold = _kernel(batch.hold)
random_walk = _kernel(batch.random_walk)


# whole coasts: `step`'s per-trial functions, step after step, for a trial whose controller is not due; a trial's
# steps depend on nothing but its own values
@numba.njit(cache=True, nogil=True)
def coast(checked, fix_dr, fix_age, v_err, v_err_p, q_check, idx, r, v, x, nv, prior, started, blind, k, next_due,
          outcome, collision, closest, closest_step, vmax, n_cone, p, q, values, flags, port, axis,
          bnd):  # pragma: no cover - compiled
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
                        span - 1, r0, r1, r2, v0, v1, v2, x0, x1, x2, w0, w1, w2, p, q, frozen, not frozen or blind[i])
                    ki += span - 1
                    tried = False
            r0, r1, r2, v0, v1, v2 = cw.propagate(p, frozen, r0, r1, r2, v0, v1, v2)
            # navigation (physical): the velocity check's last fix, dead-reckoned with the velocity before this step
            if checked and not frozen:
                f0, f1, f2 = fix_dr[i, 0], fix_dr[i, 1], fix_dr[i, 2]
                h0, h1, h2 = cw.position(q, _nan_to_num(f0), _nan_to_num(f1), _nan_to_num(f2), w0, w1, w2)
                fix_dr[i, 0] = h0 if np.isfinite(f0) else np.nan
                fix_dr[i, 1] = h1 if np.isfinite(f1) else np.nan
                fix_dr[i, 2] = h2 if np.isfinite(f2) else np.nan
                fix_age[i] += 1
                for a in range(3):
                    v_err_p[i, a] = v_err_p[i, a] + q_check
            # navigation: the mean (physical), or the blind trials' position (paper)
            if not frozen or blind[i]:
                m0, m1, m2, w0, w1, w2 = cw.propagate(q, frozen, x0, x1, x2, w0, w1, w2)
                if checked and not frozen and blind[i]:  # moved by the velocity error the fixes showed
                    c0, c1, c2 = cw.position(q, 0.0, 0.0, 0.0, v_err[i, 0], v_err[i, 1], v_err[i, 2])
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


@numba.njit(cache=True, nogil=True)
def pow_exp(base, x, g, p, e):  # pragma: no cover - compiled: proxops._rows.pow_exp
    for i in range(x.shape[0]):
        p[i] = base ** x[i]
        e[i] = np.exp(-g[i]) if not g[i] >= 746.0 else 0.0  # exactly 0 there; skips libm's slow underflow path


@numba.njit(inline="always")
def targeting(n, t, x0, y0, z0, port):  # pragma: no cover - compiled: proxops.cw.targeting_velocity
    nt = n * t
    return aimed(n, nt, np.sin(nt), np.cos(nt), np.sin(0.5 * nt), x0, y0, z0, port)


@numba.njit(inline="always")
def aimed(n, nt, s, c, h, x0, y0, z0, port):  # pragma: no cover - compiled: `targeting` with its sines given
    one_minus_c = 2.0 * (h * h)
    b1 = port[0] - (4.0 - 3.0 * c) * x0
    b2 = port[1] - (6.0 * (s - nt) * x0 + y0)
    b3 = port[2] - c * z0
    a, b, d = s / n, 2.0 * one_minus_c / n, (4.0 * s - 3.0 * nt) / n
    det = a * d + b * b
    return (d * b1 - b * b2) / det, (a * b2 + b * b1) / det, b3 / a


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
def glide(steps, r0, r1, r2, v0, v1, v2, x0, x1, x2, w0, w1, w2, p, q, frozen,
          navigate):  # pragma: no cover - compiled
    # `steps` steps of the truth (r, v) and, where `navigate`, of navigation's mean (x, w), each propagated as
    # `proxops.sim.step` propagates one (with `frozen`, the paper's: the velocities held)
    for _ in range(steps):
        r0, r1, r2, v0, v1, v2 = cw.propagate(p, frozen, r0, r1, r2, v0, v1, v2)
        if navigate:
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
def _reactive(a, b, g_scale, as_coded, unit, inch, ax, lat1, lat2, ok, e0, e1, e2, p0, p1,
              p2):  # pragma: no cover - compiled
    # the reactive law (`proxops.gnc.controllers.reactive`: A, B, the Gaussian's scale, as the authors coded it,
    # the unit speed, the inch) from the estimate e and the port p: (desired velocity, mode, fire)
    if not ok:
        e0 = e1 = e2 = 0.0
    rel = ((e0 - p0) / inch, (e1 - p1) / inch, (e2 - p2) / inch)
    dx = rel[ax]
    w0 = np.abs(dx) + 1.0
    w1 = a ** (dx if (dx >= -700.0 or dx != dx) else -700.0)  # np.maximum(dx, -700)
    if as_coded:
        g = dx * dx / 2.0 * g_scale
    else:
        g = dx * dx / g_scale
    # exp(-g) is exactly 0 from g = 746 on (below half the smallest subnormal): skip the C
    # library's slow underflow path, which most steps far from the port would take
    w2 = b * (np.exp(-g) if not g >= 746.0 else 0.0)
    f1, f2 = -rel[lat1], -rel[lat2]
    w3, w4 = f1 * f1 + np.abs(f1), f2 * f2 + np.abs(f2)
    total = (((w0 + w1) + w2) + w3) + w4
    t_ax = (w0 * -np.sign(dx) + w1 * np.sign(dx)) / total
    t_1, t_2 = w3 * np.sign(f1) / total, w4 * np.sign(f2) / total
    out0 = t_ax if ax == 0 else (t_1 if lat1 == 0 else t_2)
    out1 = t_ax if ax == 1 else (t_1 if lat1 == 1 else t_2)
    out2 = t_ax if ax == 2 else (t_1 if lat1 == 2 else t_2)
    # the dominant behaviour (numpy's argmax: the first maximum, a NaN first)
    best, md = w0, 0
    if best == best:
        for j, wj in enumerate((w1, w2, w3, w4)):
            if wj != wj:
                md = j + 1
                break
            if wj > best:
                best, md = wj, j + 1
    return out0 * unit, out1 * unit, out2 * unit, (md if ok else 0), ok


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
def _record(b, ki, r, v, x, nv, i, md, due, dv, z, valid):  # pragma: no cover - compiled
    # a recorded trial's telemetry row b of step ki (`proxops.sim.Telemetry`'s fields)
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


# whole trials of the built-in models: every part of a step in the step's order, each the per-trial function
# the batched step calls (settings rows of `_fused.run`'s tables); a trial's steps depend only on its own values
@numba.njit(cache=True, nogil=True)
def fused(idx, kind, ax, lat1, lat2, r, v, x, nv, prior, started,
          blind, p_m2, k, next_due, mode, fuel1, fuel2, burns, drops, outcome, collision, closest, closest_step, vmax,
          n_cone, imu_scale, imu_bias, k_sensor, k_thruster, k_imu, p, q, port, axis, n_radps, sens, estp, thp, imup,
          ctlp, holds, values, flags, slot, buf, rows, bnd):  # pragma: no cover - compiled
    lim = decisions.limits(values, flags, port, axis)
    frozen = lim.frozen
    trig = np.empty((3, 4))  # the deliberative modes' fixed horizons: n t and its sines, once for all trials
    for md in range(3):
        nt = n_radps * ctlp[2 + md]
        trig[md, 0], trig[md, 1], trig[md, 2], trig[md, 3] = nt, np.sin(nt), np.cos(nt), np.sin(0.5 * nt)
    for i in idx:
        ki, nd, out, why = k[i], next_due[i], outcome[i], collision[i]
        cl, cls, vm, nc = closest[i], closest_step[i], vmax[i], n_cone[i]
        fresh = True  # the coast under way has not been tried for quiet
        dv0 = dv1 = dv2 = 0.0  # (a recorded row of a step that is not due reads none of these)
        z0 = z1 = z2 = np.nan
        valid = True
        while True:
            due = ki == nd
            if due:  # ---- the controller is due: sense, estimate, command, actuate, report
                j = i if sens.shape[0] > 1 else 0  # the settings' tables: one row per trial, or one for all
                z0, z1, z2, s0, s1, s2, valid = _measure(sens[j, 0] != 0.0, sens[j, 1], sens[j, 2], sens[j, 3],
                                                         estp[4] != 0.0, k_sensor[i], ki, r[i, 0], r[i, 1], r[i, 2])
                # estimator: none (hold the latest fix), or the per-axis random-walk Kalman filter
                zs, ss = (z0, z1, z2), (s0, s1, s2)
                first = valid and not started[i]
                started[i] = started[i] or valid
                update = started[i] and valid
                for a in range(3):
                    if estp[0] == 0.0:
                        x[i, a] = estimators.hold_axis(x[i, a], zs[a], valid)
                    else:
                        xa, pa = estimators.random_walk_start(x[i, a], p_m2[i, a], zs[a], first, estp[3])
                        pa = estimators.random_walk_predict(pa, started[i], estp[1])
                        ra = estimators.random_walk_variance(ss[a], update, estp[2], estp[4] != 0.0)
                        x[i, a], p_m2[i, a] = estimators.random_walk_update(xa, pa, zs[a], ra, update)
                blind[i] = started[i] and not valid
                ok = started[i]
                e0, e1, e2 = x[i, 0], x[i, 1], x[i, 2]
                fire, hold, md = False, 1, 0
                d0 = d1 = d2 = 0.0
                if kind == 1:
                    d0, d1, d2, md, fire = _reactive(ctlp[0], ctlp[1], ctlp[2], ctlp[3] != 0.0, ctlp[4], ctlp[5], ax,
                                                     lat1, lat2, ok, e0, e1, e2, port[0], port[1], port[2])
                elif ok:  # the deliberative planner (`proxops.gnc.controllers.deliberative`; ctlp: the final-approach
                    # and closing distances, the modes' burn times, plans from the exact fix, the approach speed)
                    dist0 = np.sqrt((e0 * e0 + e1 * e1) + e2 * e2)
                    md = 2 if dist0 <= ctlp[0] else (1 if dist0 <= ctlp[1] else 0)
                    if ctlp[5] != 0.0:  # plan from the exact fix, over the mode's fixed horizon
                        d0, d1, d2 = aimed(n_radps, trig[md, 0], trig[md, 1], trig[md, 2], trig[md, 3], r[i, 0], r[i, 1],
                                           r[i, 2], port)
                    else:
                        c0, c1, c2 = e0 - port[0], e1 - port[1], e2 - port[2]
                        horizon = max(ctlp[2 + md], np.sqrt((c0 * c0 + c1 * c1) + c2 * c2) / ctlp[6])
                        d0, d1, d2 = targeting(n_radps, horizon, e0, e1, e2, port)
                        speed = np.sqrt((d0 * d0 + d1 * d1) + d2 * d2)
                        f = min(1.0, ctlp[6] / max(speed, 1e-300))
                        d0, d1, d2 = d0 * f, d1 * f, d2 * f
                    fire, hold = True, holds[md]
                # thrusters: the paper's (the desired velocity against the true one), or the physical ones (the
                # change from the velocity navigation knows)
                j = i if thp.shape[0] > 1 else 0
                m, rel_e, abs_e, vcap, key = thp[j, 1], thp[j, 2], thp[j, 3], thp[j, 4], k_thruster[i]
                dv0 = dv1 = dv2 = 0.0
                if thp[j, 0] != 0.0:
                    if fire:
                        scale = thrusters.paper_scale(d0, d1, d2, vcap)
                        v0, v1, v2 = v[i, 0], v[i, 1], v[i, 2]
                        v[i, 0] = thrusters.paper_axis(v0, d0 * scale, key, ki, 0, m, rel_e, abs_e)
                        v[i, 1] = thrusters.paper_axis(v1, d1 * scale, key, ki, 1, m, rel_e, abs_e)
                        v[i, 2] = thrusters.paper_axis(v2, d2 * scale, key, ki, 2, m, rel_e, abs_e)
                        dv0, dv1, dv2 = v[i, 0] - v0, v[i, 1] - v1, v[i, 2] - v2
                else:
                    c0, c1, c2 = (d0 - nv[i, 0], d1 - nv[i, 1], d2 - nv[i, 2]) if fire else (0.0, 0.0, 0.0)
                    dv0 = thrusters.physical_axis(c0, key, ki, 0, m, rel_e, abs_e, vcap)
                    dv1 = thrusters.physical_axis(c1, key, ki, 1, m, rel_e, abs_e, vcap)
                    dv2 = thrusters.physical_axis(c2, key, ki, 2, m, rel_e, abs_e, vcap)
                    v[i, 0], v[i, 1], v[i, 2] = v[i, 0] + dv0, v[i, 1] + dv1, v[i, 2] + dv2
                j = i if imup.shape[0] > 1 else 0
                q0, q1, q2 = _report(imup[j, 0] != 0.0, imup[j, 1], imup[j, 2], k_imu[i], ki, dv0, dv1, dv2,
                                     imu_scale[i, 0], imu_scale[i, 1], imu_scale[i, 2], imu_bias[i, 0], imu_bias[i, 1],
                                     imu_bias[i, 2])
                nv[i, 0], nv[i, 1], nv[i, 2] = nv[i, 0] + q0, nv[i, 1] + q1, nv[i, 2] + q2
                # counters
                l1dv = (np.abs(dv0) + np.abs(dv1)) + np.abs(dv2)
                fuel1[i] = fuel1[i] + l1dv
                fuel2[i] = fuel2[i] + np.sqrt((dv0 * dv0 + dv1 * dv1) + dv2 * dv2)
                if l1dv > 0.0:
                    burns[i] += 1
                if not valid:
                    drops[i] += 1
                mode[i] = md
                nd = ki + max(hold, 1)
                fresh = True
            if slot[i] >= 0:  # a recorded trial: this step's telemetry row
                j = slot[i]
                _record(buf[j, rows[j]], ki, r, v, x, nv, i, mode[i], due, (dv0, dv1, dv2), (z0, z1, z2), valid)
                rows[j] += 1
            # `bnd` None: never a quiet coast (a compiled version of its own, without this code, so a reactive
            # trial's loop stays as it was); a coast is tried once, at its first step
            elif bnd is not None and fresh and not due:
                fresh = False
                span = min(min(nd, lim.max_steps) - ki, bnd.shape[0] - 1)
                if span >= 2:
                    r0, r1, r2, v0, v1, v2 = r[i, 0], r[i, 1], r[i, 2], v[i, 0], v[i, 1], v[i, 2]
                    n0, n1, n2 = cw.position(p, r0, r1, r2, v0, v1, v2)
                    if quiet(r0, r1, r2, v0, v1, v2, n0, n1, n2, port, bnd, span, lim.event_m, lim.keepout):
                        own = frozen or started[i]
                        if own:
                            x0, x1, x2 = x[i, 0], x[i, 1], x[i, 2]
                        else:
                            x0, x1, x2 = prior[i, 0], prior[i, 1], prior[i, 2]
                        navigate = not frozen or blind[i]
                        r0, r1, r2, v0, v1, v2, x0, x1, x2, w0, w1, w2 = glide(
                            span - 1, r0, r1, r2, v0, v1, v2, x0, x1, x2, nv[i, 0], nv[i, 1], nv[i, 2], p, q, frozen,
                            navigate)
                        r[i, 0], r[i, 1], r[i, 2], v[i, 0], v[i, 1], v[i, 2] = r0, r1, r2, v0, v1, v2
                        if navigate:
                            if own:
                                x[i, 0], x[i, 1], x[i, 2] = x0, x1, x2
                            else:
                                prior[i, 0], prior[i, 1], prior[i, 2] = x0, x1, x2
                            nv[i, 0], nv[i, 1], nv[i, 2] = w0, w1, w2
                        ki += span - 1
            # ---- propagate the truth, and navigation's mean (physical) or the blind trials' position (paper)
            r0, r1, r2, v0, v1, v2 = cw.propagate(p, frozen, r[i, 0], r[i, 1], r[i, 2], v[i, 0], v[i, 1], v[i, 2])
            r[i, 0], r[i, 1], r[i, 2], v[i, 0], v[i, 1], v[i, 2] = r0, r1, r2, v0, v1, v2
            if not frozen or blind[i]:
                own = frozen or started[i]
                if own:
                    x0, x1, x2 = x[i, 0], x[i, 1], x[i, 2]
                else:
                    x0, x1, x2 = prior[i, 0], prior[i, 1], prior[i, 2]
                x0, x1, x2, nv[i, 0], nv[i, 1], nv[i, 2] = cw.propagate(q, frozen, x0, x1, x2, nv[i, 0], nv[i, 1],
                                                                        nv[i, 2])
                if own:
                    x[i, 0], x[i, 1], x[i, 2] = x0, x1, x2
                else:
                    prior[i, 0], prior[i, 1], prior[i, 2] = x0, x1, x2
            ki += 1
            # ---- divergence, diagnostics, capture and collision, the time limit
            out, why, cl, cls, vm, nc = decisions.after_step(lim, ki, nd == ki, True, r0, r1, r2, v0, v1, v2, cl, cls,
                                                             vm, nc)
            if out != 0:
                break
        k[i], next_due[i], outcome[i], collision[i] = ki, nd, out, why
        closest[i], closest_step[i], vmax[i], n_cone[i] = cl, cls, vm, nc


@numba.njit(cache=True, nogil=True, parallel=True)
def fused_parallel(parts, idx, kind, ax, lat1, lat2, r, v, x, nv, prior, started,
                   blind, p_m2, k, next_due, mode, fuel1, fuel2, burns, drops, outcome, collision, closest,
                   closest_step, vmax, n_cone, imu_scale, imu_bias, k_sensor, k_thruster, k_imu, p, q, port, axis,
                   n_radps, sens, estp, thp, imup, ctlp, holds, values, flags, slot, buf, rows,
                   bnd):  # pragma: no cover - compiled
    # `fused` on `parts` contiguous shares of the trials, on numba's threads: a trial's arithmetic is its own
    # (every array row it touches is its own), so the bits are those of `fused` over all of them
    m = idx.shape[0]
    for c in numba.prange(parts):
        fused(idx[m * c // parts: m * (c + 1) // parts], kind, ax, lat1, lat2, r, v, x, nv, prior, started, blind,
              p_m2, k, next_due, mode, fuel1, fuel2, burns, drops, outcome, collision, closest, closest_step, vmax,
              n_cone, imu_scale, imu_bias, k_sensor, k_thruster, k_imu, p, q, port, axis, n_radps, sens, estp, thp,
              imup, ctlp, holds, values, flags, slot, buf, rows, bnd)
