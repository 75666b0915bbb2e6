"""The numba kernels of the counter-based draws (`proxops.rng`), the running diagnostics
(`proxops.sim._track`), whole coasts (`proxops.sim.coast`) and whole fused trials (`proxops._fused`).

A separate module, imported only where numba's JIT runs: every kernel and helper is a module-level
function, so that numba's cache (keyed on a function's closure) reloads them across processes, and
so that `proxops compile` can build the kernels ahead of time (`proxops._aot`, `AOT_KERNELS`); a
process with that build never imports this module.
"""

import numba
import numpy as np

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


AOT_KERNELS = ("uniform", "symmetric", "closest", "near", "coast", "pow_exp", "fused")
"""The kernels `proxops compile` builds ahead of time (the ones Python calls; `fused_parallel` is
replaced there by `fused` on threads)."""


@numba.njit(cache=True, nogil=True)
def uniform(keys, steps, k, max_draws, out):  # pragma: no cover - compiled: proxops.rng's uniform draws
    for i in range(keys.shape[0]):
        base = np.uint64(steps[i]) * np.uint64(max_draws)
        for j in range(k):
            z = keys[i] + (base + np.uint64(j + 1)) * np.uint64(0x9E3779B97F4A7C15)
            z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
            z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
            z = z ^ (z >> np.uint64(31))
            out[i, j] = np.float64(z >> np.uint64(11)) * 1.1102230246251565e-16  # 2**-53


@numba.njit(cache=True, nogil=True)
def symmetric(keys, steps, k, offset, max_draws, out):  # pragma: no cover - compiled: proxops.rng's U(-1, 1) draws
    for i in range(keys.shape[0]):
        base = np.uint64(steps[i]) * np.uint64(max_draws)
        for j in range(k):
            z = keys[i] + (base + np.uint64(offset + j + 1)) * np.uint64(0x9E3779B97F4A7C15)
            z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
            z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
            z = z ^ (z >> np.uint64(31))
            out[i, j] = 2.0 * (np.float64(z >> np.uint64(11)) * 1.1102230246251565e-16) - 1.0


# `proxops.sim._track_numpy`'s arithmetic in the same order, so both give identical bits
@numba.njit(cache=True, nogil=True)
def closest(r, port, k_next, running, all_running, closest, closest_step, reach2, o_closest, o_step):  # pragma: no cover
    near_any = False
    for i in range(r.shape[0]):
        a0, a1, a2 = r[i, 0] - port[0], r[i, 1] - port[1], r[i, 2] - port[2]
        d2 = (a0 * a0 + a1 * a1) + a2 * a2
        c = closest[i]
        run = all_running or running[i]
        if run and d2 < c * c:
            o_closest[i], o_step[i] = np.sqrt(d2), k_next[i]
        else:
            o_closest[i], o_step[i] = c, closest_step[i]
        if run and d2 <= reach2:
            near_any = True
    return near_any


@numba.njit(cache=True, nogil=True)
def near(r, v, port, axis, cone_cos, cone_range, near_m, running, all_running, vmax, n_cone,
         o_vmax, o_cone):  # pragma: no cover - compiled
    for i in range(r.shape[0]):
        a0, a1, a2 = r[i, 0] - port[0], r[i, 1] - port[1], r[i, 2] - port[2]
        d = np.sqrt((a0 * a0 + a1 * a1) + a2 * a2)
        along = (a0 * axis[0] + a1 * axis[1]) + a2 * axis[2]
        run = all_running or running[i]
        o_vmax[i], o_cone[i] = vmax[i], n_cone[i]
        if run and d <= near_m:
            b0, b1, b2 = v[i, 0] * v[i, 0], v[i, 1] * v[i, 1], v[i, 2] * v[i, 2]
            s = np.sqrt((b0 + b1) + b2)
            if s > vmax[i]:
                o_vmax[i] = s
        if run and d <= cone_range and along < d * cone_cos:
            o_cone[i] += 1


# every expression as `step` evaluates it (cw6, _track, _contact, _decide), in the same order, so the
# bits are the same; a trial's steps depend on nothing but its own values
@numba.njit(cache=True, nogil=True)
def coast(checked, fix_dr, fix_age, v_err, v_err_p, q_check,
          idx, r, v, x, nv, prior, started, blind, k, next_due, outcome, collision, closest, closest_step, vmax,
          n_cone, p, q, port, axis, cone_cos, cone_range, near_m, frozen, every_step, paper_capture, capture_l1,
          capture_radius, contact_max, keepout, max_steps, bnd):  # pragma: no cover - compiled
    reach = max(near_m, cone_range)
    reach2 = reach * reach
    capture2 = capture_radius * capture_radius * (1.0 + 1e-6)
    keepout2 = keepout * keepout * (1.0 + 1e-6) if keepout > 0.0 else -1.0
    event_m = max(reach, capture_radius, capture_l1)  # nothing but the closest approach is decided farther out
    for i in idx:
        r0, r1, r2, v0, v1, v2 = r[i, 0], r[i, 1], r[i, 2], v[i, 0], v[i, 1], v[i, 2]
        x0, x1, x2, w0, w1, w2 = x[i, 0], x[i, 1], x[i, 2], nv[i, 0], nv[i, 1], nv[i, 2]
        if not started[i]:
            x0, x1, x2 = prior[i, 0], prior[i, 1], prior[i, 2]
        ki, nd, out, why = k[i], next_due[i], outcome[i], collision[i]
        cl, cls, vm, nc = closest[i], closest_step[i], vmax[i], n_cone[i]
        tried = checked  # a coast is tried once (and again after each quiet piece); never with the velocity check
        while ki < nd:
            # a quiet coast (`quiet`): its steps but the last propagated with nothing decided between them (the
            # same arithmetic as below, so the same bits)
            span = 0 if tried else min(min(nd, max_steps) - ki, bnd.shape[0] - 1)
            if span >= 2:
                tried = True
                n0 = (r0 * p[0, 0] + r1 * p[1, 0] + r2 * p[2, 0]) + (v0 * p[3, 0] + v1 * p[4, 0] + v2 * p[5, 0])
                n1 = (r0 * p[0, 1] + r1 * p[1, 1] + r2 * p[2, 1]) + (v0 * p[3, 1] + v1 * p[4, 1] + v2 * p[5, 1])
                n2 = (r0 * p[0, 2] + r1 * p[1, 2] + r2 * p[2, 2]) + (v0 * p[3, 2] + v1 * p[4, 2] + v2 * p[5, 2])
                if quiet(r0, r1, r2, v0, v1, v2, n0, n1, n2, port, bnd, span, event_m, keepout):
                    r0, r1, r2, v0, v1, v2, x0, x1, x2, w0, w1, w2 = glide(
                        span - 1, r0, r1, r2, v0, v1, v2, x0, x1, x2, w0, w1, w2, p, q, frozen, not frozen or blind[i])
                    ki += span - 1
                    tried = False
            # truth
            n0 = (r0 * p[0, 0] + r1 * p[1, 0] + r2 * p[2, 0]) + (v0 * p[3, 0] + v1 * p[4, 0] + v2 * p[5, 0])
            n1 = (r0 * p[0, 1] + r1 * p[1, 1] + r2 * p[2, 1]) + (v0 * p[3, 1] + v1 * p[4, 1] + v2 * p[5, 1])
            n2 = (r0 * p[0, 2] + r1 * p[1, 2] + r2 * p[2, 2]) + (v0 * p[3, 2] + v1 * p[4, 2] + v2 * p[5, 2])
            if not frozen:
                u0 = (r0 * p[0, 3] + r1 * p[1, 3] + r2 * p[2, 3]) + (v0 * p[3, 3] + v1 * p[4, 3] + v2 * p[5, 3])
                u1 = (r0 * p[0, 4] + r1 * p[1, 4] + r2 * p[2, 4]) + (v0 * p[3, 4] + v1 * p[4, 4] + v2 * p[5, 4])
                u2 = (r0 * p[0, 5] + r1 * p[1, 5] + r2 * p[2, 5]) + (v0 * p[3, 5] + v1 * p[4, 5] + v2 * p[5, 5])
                v0, v1, v2 = u0, u1, u2
            r0, r1, r2 = n0, n1, n2
            # navigation (physical): the velocity check's last fix, dead-reckoned with the velocity before this step
            if checked and not frozen:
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
                    v_err_p[i, a] = v_err_p[i, a] + q_check
            # navigation: the mean (physical), or the blind trials' position (paper)
            if not frozen or blind[i]:
                m0 = (x0 * q[0, 0] + x1 * q[1, 0] + x2 * q[2, 0]) + (w0 * q[3, 0] + w1 * q[4, 0] + w2 * q[5, 0])
                m1 = (x0 * q[0, 1] + x1 * q[1, 1] + x2 * q[2, 1]) + (w0 * q[3, 1] + w1 * q[4, 1] + w2 * q[5, 1])
                m2 = (x0 * q[0, 2] + x1 * q[1, 2] + x2 * q[2, 2]) + (w0 * q[3, 2] + w1 * q[4, 2] + w2 * q[5, 2])
                if not frozen:
                    e0 = (x0 * q[0, 3] + x1 * q[1, 3] + x2 * q[2, 3]) + (w0 * q[3, 3] + w1 * q[4, 3] + w2 * q[5, 3])
                    e1 = (x0 * q[0, 4] + x1 * q[1, 4] + x2 * q[2, 4]) + (w0 * q[3, 4] + w1 * q[4, 4] + w2 * q[5, 4])
                    e2 = (x0 * q[0, 5] + x1 * q[1, 5] + x2 * q[2, 5]) + (w0 * q[3, 5] + w1 * q[4, 5] + w2 * q[5, 5])
                    w0, w1, w2 = e0, e1, e2
                if checked and not frozen and blind[i]:  # moved by the velocity error the fixes showed
                    c0, c1, c2 = v_err[i, 0], v_err[i, 1], v_err[i, 2]
                    m0 = m0 + ((0.0 * q[0, 0] + 0.0 * q[1, 0] + 0.0 * q[2, 0]) + (c0 * q[3, 0] + c1 * q[4, 0] + c2 * q[5, 0]))
                    m1 = m1 + ((0.0 * q[0, 1] + 0.0 * q[1, 1] + 0.0 * q[2, 1]) + (c0 * q[3, 1] + c1 * q[4, 1] + c2 * q[5, 1]))
                    m2 = m2 + ((0.0 * q[0, 2] + 0.0 * q[1, 2] + 0.0 * q[2, 2]) + (c0 * q[3, 2] + c1 * q[4, 2] + c2 * q[5, 2]))
                x0, x1, x2 = m0, m1, m2
            ki += 1
            # a non-finite state diverges (nothing else is decided for it); the sum is a cheap first test
            if not np.isfinite(((r0 + r1) + (r2 + v0)) + (v1 + v2)) and not (
                    np.isfinite(r0) and np.isfinite(r1) and np.isfinite(r2) and np.isfinite(v0)
                    and np.isfinite(v1) and np.isfinite(v2)):
                out = 4
                break
            # diagnostics
            a0, a1, a2 = r0 - port[0], r1 - port[1], r2 - port[2]
            d2 = (a0 * a0 + a1 * a1) + a2 * a2
            if d2 < cl * cl:
                cl, cls = np.sqrt(d2), ki
            if d2 <= reach2:
                d = np.sqrt(d2)
                if d <= near_m:
                    sp = np.sqrt((v0 * v0 + v1 * v1) + v2 * v2)
                    if sp > vm:
                        vm = sp
                along = (a0 * axis[0] + a1 * axis[1]) + a2 * axis[2]
                if d <= cone_range and along < d * cone_cos:
                    nc += 1
            # capture and collision, then the time limit; a square root only where its test can hold
            # (above the widened squares, the root is surely above the radius)
            if every_step or nd == ki:
                if paper_capture:
                    if (abs(a0) + abs(a1)) + abs(a2) < capture_l1:
                        out = 1
                else:
                    near = d2 <= capture2 and np.sqrt(d2) <= capture_radius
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
def sym(key, step, j):  # pragma: no cover - compiled: draw j of a step, U(-1, 1), as proxops.rng draws it
    z = key + (u64(step) * u64(16) + u64(j + 1)) * u64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> u64(30))) * u64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> u64(27))) * u64(0x94D049BB133111EB)
    z = z ^ (z >> u64(31))
    return 2.0 * (np.float64(z >> u64(11)) * 1.1102230246251565e-16) - 1.0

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
        n0 = (r0 * p[0, 0] + r1 * p[1, 0] + r2 * p[2, 0]) + (v0 * p[3, 0] + v1 * p[4, 0] + v2 * p[5, 0])
        n1 = (r0 * p[0, 1] + r1 * p[1, 1] + r2 * p[2, 1]) + (v0 * p[3, 1] + v1 * p[4, 1] + v2 * p[5, 1])
        n2 = (r0 * p[0, 2] + r1 * p[1, 2] + r2 * p[2, 2]) + (v0 * p[3, 2] + v1 * p[4, 2] + v2 * p[5, 2])
        if not frozen:
            u0 = (r0 * p[0, 3] + r1 * p[1, 3] + r2 * p[2, 3]) + (v0 * p[3, 3] + v1 * p[4, 3] + v2 * p[5, 3])
            u1 = (r0 * p[0, 4] + r1 * p[1, 4] + r2 * p[2, 4]) + (v0 * p[3, 4] + v1 * p[4, 4] + v2 * p[5, 4])
            u2 = (r0 * p[0, 5] + r1 * p[1, 5] + r2 * p[2, 5]) + (v0 * p[3, 5] + v1 * p[4, 5] + v2 * p[5, 5])
            v0, v1, v2 = u0, u1, u2
        r0, r1, r2 = n0, n1, n2
        if navigate:
            m0 = (x0 * q[0, 0] + x1 * q[1, 0] + x2 * q[2, 0]) + (w0 * q[3, 0] + w1 * q[4, 0] + w2 * q[5, 0])
            m1 = (x0 * q[0, 1] + x1 * q[1, 1] + x2 * q[2, 1]) + (w0 * q[3, 1] + w1 * q[4, 1] + w2 * q[5, 1])
            m2 = (x0 * q[0, 2] + x1 * q[1, 2] + x2 * q[2, 2]) + (w0 * q[3, 2] + w1 * q[4, 2] + w2 * q[5, 2])
            if not frozen:
                e0 = (x0 * q[0, 3] + x1 * q[1, 3] + x2 * q[2, 3]) + (w0 * q[3, 3] + w1 * q[4, 3] + w2 * q[5, 3])
                e1 = (x0 * q[0, 4] + x1 * q[1, 4] + x2 * q[2, 4]) + (w0 * q[3, 4] + w1 * q[4, 4] + w2 * q[5, 4])
                e2 = (x0 * q[0, 5] + x1 * q[1, 5] + x2 * q[2, 5]) + (w0 * q[3, 5] + w1 * q[4, 5] + w2 * q[5, 5])
                w0, w1, w2 = e0, e1, e2
            x0, x1, x2 = m0, m1, m2
    return r0, r1, r2, v0, v1, v2, x0, x1, x2, w0, w1, w2


@numba.njit(cache=True, nogil=True)
def fused(idx, kind, ax, lat1, lat2, r, v, x, nv, prior, started,
          blind, p_m2, k, next_due, mode, fuel1, fuel2, burns, drops, outcome, collision, closest, closest_step, vmax,
          n_cone, imu_scale, imu_bias, k_sensor, k_thruster, k_imu, p, q, port, axis, n_radps, sens, estp, thp, imup,
          ctlp, holds, decide, flags, max_steps, slot, buf, rows, bnd):  # pragma: no cover - compiled
    cone_cos, cone_range, near_m, capture_l1 = decide[0], decide[1], decide[2], decide[3]
    capture_radius, contact_max, keepout = decide[4], decide[5], decide[6]
    frozen, every_step, paper_capture = flags[0], flags[1], flags[2]
    reach = max(near_m, cone_range)
    reach2 = reach * reach
    capture2 = capture_radius * capture_radius * (1.0 + 1e-6)
    keepout2 = keepout * keepout * (1.0 + 1e-6) if keepout > 0.0 else -1.0
    event_m = max(reach, capture_radius, capture_l1)  # nothing but the closest approach is decided farther out
    rv = np.empty(6)
    trig = np.empty((3, 4))  # the deliberative modes' fixed horizons: n t and its sines, once for all trials
    for md in range(3):
        nt = n_radps * ctlp[2 + md]
        trig[md, 0], trig[md, 1], trig[md, 2], trig[md, 3] = nt, np.sin(nt), np.cos(nt), np.sin(0.5 * nt)
    for i in idx:
        ki, nd, out, why = k[i], next_due[i], outcome[i], collision[i]
        cl, cls, vm, nc = closest[i], closest_step[i], vmax[i], n_cone[i]
        fresh = True  # the coast under way has not been tried for quiet
        while True:
            due = ki == nd
            if due:  # ---- the controller is due: sense, estimate, command, actuate, report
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
                    if estp[4] != 0.0:  # the reported sigma: only a filter weighing it reads it
                        t0, t1, t2 = z0 * rel, z1 * rel, z2 * rel
                        s0, s1, s2 = (np.sqrt(ab2 + t0 * t0 / 3.0), np.sqrt(ab2 + t1 * t1 / 3.0),
                                      np.sqrt(ab2 + t2 * t2 / 3.0))
                    else:
                        s0 = s1 = s2 = 0.0
                    if sens[4] > 0.0 and 0.5 * (sym(k_sensor[i], ki, 6) + 1.0) < sens[4]:
                        valid = False
                        z0 = z1 = z2 = np.nan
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
                    w1 = ctlp[0] ** (dx if (dx >= -700.0 or dx != dx) else -700.0)  # np.maximum(dx, -700)
                    if ctlp[3] != 0.0:
                        g = dx * dx / 2.0 * ctlp[2]
                    else:
                        g = dx * dx / ctlp[2]
                    # exp(-g) is exactly 0 from g = 746 on (below half the smallest subnormal): skip the C
                    # library's slow underflow path, which most steps far from the port would take
                    w2 = ctlp[1] * (np.exp(-g) if not g >= 746.0 else 0.0)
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
                    if ctlp[5] != 0.0:  # plan from the exact fix, over the mode's fixed horizon
                        d0, d1, d2v = aimed(n_radps, trig[md, 0], trig[md, 1], trig[md, 2], trig[md, 3], r[i, 0],
                                            r[i, 1], r[i, 2], port)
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
                fresh = True
            if slot[i] >= 0:  # a recorded trial: this step's telemetry row (`proxops.sim.Telemetry`)
                j, row = slot[i], rows[slot[i]]
                b = buf[j, row]
                b[0] = ki
                for a in range(3):
                    b[1 + a], b[4 + a], b[7 + a], b[10 + a] = r[i, a], v[i, a], x[i, a], nv[i, a]
                b[16] = mode[i]
                if due:
                    b[13], b[14], b[15] = dv0, dv1, dv2
                    b[17], b[18], b[19] = z0, z1, z2
                    b[20] = 0.0 if valid else 1.0
                else:
                    b[13] = b[14] = b[15] = 0.0
                    b[17] = b[18] = b[19] = np.nan
                    b[20] = 0.0
                rows[j] = row + 1
            # ---- a quiet coast (`quiet`): every step but its last propagated here, with nothing to decide between
            # them (the same arithmetic as a step's, so the same bits as the step loop). `bnd` None: never (a
            # compiled version of its own, without this code, so a reactive trial's loop stays as it was)
            if bnd is not None:
                if fresh and not due:  # a coast is tried once, at its first step
                    fresh = False
                    span = 0 if slot[i] >= 0 else min(min(nd, max_steps) - ki, bnd.shape[0] - 1)
                    if span >= 2:
                        r0, r1, r2, v0, v1, v2 = r[i, 0], r[i, 1], r[i, 2], v[i, 0], v[i, 1], v[i, 2]
                        n0 = (r0 * p[0, 0] + r1 * p[1, 0] + r2 * p[2, 0]) + (v0 * p[3, 0] + v1 * p[4, 0] + v2 * p[5, 0])
                        n1 = (r0 * p[0, 1] + r1 * p[1, 1] + r2 * p[2, 1]) + (v0 * p[3, 1] + v1 * p[4, 1] + v2 * p[5, 1])
                        n2 = (r0 * p[0, 2] + r1 * p[1, 2] + r2 * p[2, 2]) + (v0 * p[3, 2] + v1 * p[4, 2] + v2 * p[5, 2])
                        if quiet(r0, r1, r2, v0, v1, v2, n0, n1, n2, port, bnd, span, event_m, keepout):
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


@numba.njit(cache=True, nogil=True, parallel=True)
def fused_parallel(parts, idx, kind, ax, lat1, lat2, r, v, x, nv, prior, started,
                   blind, p_m2, k, next_due, mode, fuel1, fuel2, burns, drops, outcome, collision, closest,
                   closest_step, vmax, n_cone, imu_scale, imu_bias, k_sensor, k_thruster, k_imu, p, q, port, axis,
                   n_radps, sens, estp, thp, imup, ctlp, holds, decide, flags, max_steps, slot, buf,
                   rows, bnd):  # pragma: no cover - compiled
    # `fused` on `parts` contiguous shares of the trials, on numba's threads: a trial's arithmetic is its own
    # (every array row it touches is its own), so the bits are those of `fused` over all of them
    m = idx.shape[0]
    for c in numba.prange(parts):
        fused(idx[m * c // parts: m * (c + 1) // parts], kind, ax, lat1, lat2, r, v, x, nv, prior, started, blind,
              p_m2, k, next_due, mode, fuel1, fuel2, burns, drops, outcome, collision, closest, closest_step, vmax,
              n_cone, imu_scale, imu_bias, k_sensor, k_thruster, k_imu, p, q, port, axis, n_radps, sens, estp, thp,
              imup, ctlp, holds, decide, flags, max_steps, slot, buf, rows, bnd)
