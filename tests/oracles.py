"""Independent numpy formulations of the engine's models, whole batches at a time: the oracles the per-trial
functions of `proxops.models` are tested against (`test_models.py`).

Each is written from the model's statement (docs/model.md), vectorised with masks and ``np.where``, with its
random draws passed in, so that none of it shares code with the functions under test.
"""

import math

import numpy as np

GOLDEN = np.uint64(0x9E3779B97F4A7C15)
M1, M2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)


def uniform(keys, steps, k, max_draws=16):
    """Draws 0..k-1 of each trial's step, U[0, 1): SplitMix64's output function of key + counter * golden."""
    counter = steps.astype(np.uint64)[:, None] * np.uint64(max_draws) + np.arange(1, k + 1, dtype=np.uint64)[None, :]
    z = keys[:, None] + counter * GOLDEN
    z = (z ^ (z >> np.uint64(30))) * M1
    z = (z ^ (z >> np.uint64(27))) * M2
    z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(11)).astype(np.float64) * 2.0**-53


def symmetric(keys, steps, k, offset=0, max_draws=16):
    return 2.0 * uniform(keys, steps, k + offset, max_draws)[:, offset:] - 1.0


def rowmap(a, m):
    return a[:, 0:1] * m[0] + a[:, 1:2] * m[1] + a[:, 2:3] * m[2]


def cw6(r, v, phi_t):
    """Rows of ``[r v] @ phi_t``, position's terms summed first, then velocity's."""
    return rowmap(r, phi_t[:3, :3]) + rowmap(v, phi_t[3:, :3]), rowmap(r, phi_t[:3, 3:]) + rowmap(v, phi_t[3:, 3:])


def l1(a):
    b = np.abs(a)
    return b[:, 0] + b[:, 1] + b[:, 2]


def l2(a):
    b = a * a
    return np.sqrt(b[:, 0] + b[:, 1] + b[:, 2])


def paper_thruster(v, v_des, u, m, rel, abs_err, vmax):
    """The paper's rules: the L1 scaling, then per axis a desired speed below m gives U(-e_abs, e_abs), a change
    below m holds (a pulse of m from m/2), else desired x U(1-e, 1+e)."""
    norm = l1(v_des)[:, None]
    v_des = v_des * np.where(norm > vmax, vmax / np.where(norm > 0, norm, 1.0), 1.0)
    gain = 1.0 + rel * u[:, :3]
    change = v_des - v
    small = np.abs(change) < m
    pulse = small & (np.abs(change) >= 0.5 * m)
    out = np.where(small, v, v_des * gain)
    out = np.where(pulse, v + np.sign(change) * m * gain, out)
    return np.where(np.abs(v_des) < m, abs_err * u[:, 3:], out)


def physical_thruster(dv_cmd, u, m, rel, abs_err, vmax):
    fire = np.abs(dv_cmd) >= m
    dv = np.clip(dv_cmd, -vmax, vmax) * (1.0 + rel * u[:, :3]) + abs_err * u[:, 3:]
    return np.where(fire, dv, 0.0)


def mems_report(dv, scale, bias, u, accel, vrw):
    b = np.abs(dv)
    tau = (np.maximum(np.maximum(b[:, 0], b[:, 1]), b[:, 2]) / accel)[:, None]
    rep = dv * (1.0 + scale) + bias * tau + (float(np.sqrt(3.0)) * vrw) * np.sqrt(tau) * u
    return np.where((l1(dv) > 0.0)[:, None], rep, 0.0)


def laser(r, u, abs_err, rel, dropout_prob):
    """(measured, sigma, dropped) of the two-step uniform error, the sigma stated at the measured value."""
    z = (r + abs_err * u[:, :3]) * (1.0 + rel * u[:, 3:6])
    sigma = np.sqrt(abs_err**2 / 3.0 + (z * rel) ** 2 / 3.0)
    return z, sigma, 0.5 * (u[:, 6] + 1.0) < dropout_prob


def random_walk(x, p, started, z, sigma, valid, q, r, p0, reported):
    """One call of the per-axis random-walk filter on one measurement batch."""
    first = (valid & ~started)[:, None]
    started = started | valid
    x = np.where(first, z, x)
    p = np.where(first, p0, p)
    p = np.where(started[:, None], p + q, p)
    upd = (started & valid)[:, None]
    var = np.where(upd, sigma, 0.0) ** 2 if reported else r
    k = p / (p + var)
    return np.where(upd, x + k * (np.where(upd, z, 0.0) - x), x), np.where(upd, (1.0 - k) * p, p), started


def track(r, v, port, axis, cone_cos, cone_range, near_m, k, closest, closest_step, vmax, n_cone):
    """The closest approach and its step, the highest speed within near_m, the steps in range outside the cone."""
    rel = r - port
    d2 = (rel[:, 0] * rel[:, 0] + rel[:, 1] * rel[:, 1]) + rel[:, 2] * rel[:, 2]
    closer = d2 < closest * closest
    d = np.sqrt(d2)
    along = rel[:, 0] * axis[0] + rel[:, 1] * axis[1] + rel[:, 2] * axis[2]
    outside = (d <= cone_range) & (along < d * cone_cos)
    return (np.where(closer, d, closest), np.where(closer, k, closest_step),
            np.where(d <= near_m, np.maximum(vmax, l2(v)), vmax), n_cone + outside)


def contact(r, v, port, capture_l1, capture_radius, contact_max, keepout):
    """(outcome, collision): 1 docked, 2 collision (1 keep-out, 2 hard contact), 0 running."""
    n = r.shape[0]
    if capture_l1 is not None:
        return np.where(l1(r - port) < capture_l1, 1, 0), np.zeros(n, int)
    near = l2(r - port) <= capture_radius
    fast = l2(v) > contact_max
    inside = l2(r) < keepout
    docked = near & ~fast
    out = np.where(docked, 1, np.where(inside | (near & fast), 2, 0))
    why = np.where(docked, 0, np.where(inside, 1, np.where(near & fast, 2, 0)))
    return out, why


def cw_kalman_predict(p: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """``Phi P Phi^T`` for a batch (n, 6, 6) and one transition (6, 6), symmetrised, as sums over the batch."""
    fp = phi[None, :, 0, None] * p[:, None, 0, :]
    for j in range(1, 6):
        fp = fp + phi[None, :, j, None] * p[:, None, j, :]
    out = fp[:, :, 0, None] * phi[None, None, :, 0]
    for k in range(1, 6):
        out = out + fp[:, :, k, None] * phi[None, None, :, k]
    return 0.5 * (out + out.transpose(0, 2, 1))


def cw_kalman_fuse(x_m, v_mps, p, started, z_m, sigma_m, valid, sigma_rel=None):
    """One position fix fused into a batch, with masks: the first fix resets, later ones update axis by axis
    (Joseph form); the relative sigma evaluated at the prediction."""
    first = valid & ~started
    upd = valid & started
    r_m2 = np.where(valid[:, None], sigma_m, 0.0) ** 2
    if sigma_rel is not None:
        rel = np.where(valid[:, None], sigma_rel, 0.0)
        z = np.where(valid[:, None], z_m, 0.0)
        x_pred = np.where(upd[:, None], x_m, z)  # the first fix: no prediction, the stated variance
        r_m2 = np.maximum(r_m2 - (rel * z) ** 2, 0.0) + (rel * x_pred) ** 2
    if first.any():  # the first fix is the position and its variance (see `CWKalman`)
        x_m = np.where(first[:, None], z_m, x_m)
        reset = p.copy()
        reset[:, :3, :] = 0.0
        reset[:, :, :3] = 0.0
        for a in range(3):
            reset[:, a, a] = r_m2[:, a]
        p = np.where(first[:, None, None], reset, p)
    if upd.any():
        z = np.where(upd[:, None], z_m, x_m)  # NaN-free where nothing is fused
        for a in range(3):
            x_m, v_mps, p = _kalman_scalar_update(x_m, v_mps, p, a, z[:, a], r_m2[:, a], upd)
    return x_m, v_mps, p, started | valid


def _kalman_scalar_update(x_m, v_mps, p, axis, z, r_m2, upd):
    """The scalar update of one position component, Joseph form, on a batch."""
    c = p[:, :, axis]
    s = c[:, axis] + r_m2
    ok = upd & (s > 0.0)
    k = c / np.where(ok, s, 1.0)[:, None]
    k = np.where(ok[:, None], k, 0.0)
    innov = np.where(ok, z - x_m[:, axis], 0.0)[:, None]
    x_new = np.where(ok[:, None], x_m + k[:, :3] * innov, x_m)
    v_new = np.where(ok[:, None], v_mps + k[:, 3:] * innov, v_mps)
    kc = k[:, :, None] * c[:, None, :]
    kk = k[:, :, None] * k[:, None, :]
    p_new = (p - (kc + kc.transpose(0, 2, 1))) + s[:, None, None] * kk
    return x_new, v_new, np.where(ok[:, None, None], p_new, p)


def cw_kalman_burn_variance(dv, accel, scale_error, bias, vrw):
    """Per axis: (dv s)^2 + (tau b)^2 + vrw^2 tau, tau the largest axis over the thrust acceleration."""
    b = np.abs(dv)
    peak = np.maximum(np.maximum(b[:, 0], b[:, 1]), b[:, 2])
    tau = (peak / accel if accel > 0 else np.zeros_like(peak))[:, None]
    scale = dv * scale_error
    bias_part = tau * bias
    return scale * scale + (bias_part * bias_part + (vrw**2) * tau)


def velocity_check_fix(mem, z, sigma, valid, dt, gain):
    """Navigation's velocity check of a batch of fixes, with masks (the memory's arrays by name)."""
    seen = valid & np.isfinite(mem["fix_dr_m"][:, 0]) & (mem["fix_age"] > 0)
    col = seen[:, None]
    elapsed = np.maximum(mem["fix_age"], 1)[:, None] * dt
    sigma = np.where(valid[:, None], np.nan_to_num(sigma), 0.0)
    y = np.where(col, np.nan_to_num(z) - np.nan_to_num(mem["fix_dr_m"]), 0.0) / elapsed
    innov = y - mem["v_err_mps"]
    prev = mem["v_err_s2"]
    s2 = np.where(col, np.where(prev > 0.0, (1.0 - gain) * prev + gain * innov**2, innov**2), prev)
    r = np.where(s2 > 0.0, s2, (mem["fix_sigma_m"] ** 2 + sigma**2) / elapsed**2)
    k = np.where(col, mem["v_err_p"] / (mem["v_err_p"] + r + 1e-300), 0.0)
    vcol = valid[:, None]
    return {"v_err_mps": mem["v_err_mps"] + k * innov, "v_err_p": (1.0 - k) * mem["v_err_p"], "v_err_s2": s2,
            "fix_dr_m": np.where(vcol, z, mem["fix_dr_m"]), "fix_sigma_m": np.where(vcol, sigma, mem["fix_sigma_m"]),
            "fix_age": np.where(valid, 0, mem["fix_age"])}


def velocity_check_propagate(fix_dr, v, phi_t):
    """The last fixes dead-reckoned one step (NaN components stay NaN)."""
    r_new, _ = cw6(np.nan_to_num(fix_dr), v, phi_t)
    return np.where(np.isfinite(fix_dr), r_new, np.nan)


# ---- the controllers (their former numpy statements), each for a batch of trials

def libm_pow(base, x):
    """``base ** x`` elementwise by the C library's pow (numpy's own vectorised one may differ in the last bit)."""
    return np.array([float(base) ** v for v in np.asarray(x, float).tolist()])


def libm_exp(x):
    return np.array([math.exp(v) for v in np.asarray(x, float).tolist()])


def targeting(n, t, r0, target):
    """The first impulse of the CW two-impulse transfer: Phi_rv(t) v0 = target - Phi_rr(t) r0 in closed form."""
    t = np.broadcast_to(np.asarray(t, float), r0.shape[:1])
    target = np.broadcast_to(np.asarray(target, float), r0.shape)
    nt = n * t
    s, c = np.sin(nt), np.cos(nt)
    one_minus_c = 2.0 * np.sin(0.5 * nt) ** 2
    x0, y0, z0 = r0[:, 0], r0[:, 1], r0[:, 2]
    b1 = target[:, 0] - (4.0 - 3.0 * c) * x0
    b2 = target[:, 1] - (6.0 * (s - nt) * x0 + y0)
    b3 = target[:, 2] - c * z0
    a, b, d = s / n, 2.0 * one_minus_c / n, (4.0 * s - 3.0 * nt) / n
    det = a * d + b * b
    return np.column_stack([(d * b1 - b * b2) / det, (a * b2 + b * b1) / det, b3 / a])


def argmax_first(w):
    """numpy's argmax per row: the first maximum, a NaN first."""
    return np.argmax(w, axis=1).astype(np.int8)


def reactive_weights(p, port, axes, r, inch):
    """The five behaviours' weights (n, 5) and signed unit proposals (n, 5), eqs. (5)-(9)."""
    ax, lat1, lat2 = axes
    d = (r - np.asarray(port)) / inch
    dx = d[:, ax]
    w, s = np.empty((d.shape[0], 5)), np.zeros((d.shape[0], 5))
    w[:, 0], s[:, 0], s[:, 1] = np.abs(dx) + 1.0, -np.sign(dx), np.sign(dx)
    g = dx**2 / 2.0 * p.sigma_in**2 if p.gaussian_as_coded else dx**2 / (2.0 * p.sigma_in**2)
    w[:, 1] = libm_pow(p.a, np.maximum(dx, -700.0))
    w[:, 2] = p.b * np.where(g >= 746.0, 0.0, libm_exp(-np.minimum(g, 746.0)))
    for j, axis in ((3, lat1), (4, lat2)):
        e = -d[:, axis]
        w[:, j], s[:, j] = e**2 + np.abs(e), np.sign(e)
    return w, s


def reactive(p, port, axes, n_radps, dt, inch, r, v, valid, blind_fixes):
    """(v_des, fire, hold, mode) of the reactive behaviours, and the blind leg where `blind_fixes` > 0."""
    n = len(r)
    w, s = reactive_weights(p, port, axes, np.where(valid[:, None], r, 0.0), inch)
    ax, lat1, lat2 = axes
    total = w[:, 0] + w[:, 1] + w[:, 2] + w[:, 3] + w[:, 4]
    out = np.zeros((n, 3))
    out[:, ax] = (w[:, 0] * s[:, 0] + w[:, 1] * s[:, 1]) / total
    out[:, lat1], out[:, lat2] = w[:, 3] * s[:, 3] / total, w[:, 4] * s[:, 4] / total
    v_des, fire, mode = out * p.unit_speed_mps, valid.copy(), np.where(valid, argmax_first(w), 0).astype(np.int8)
    if p.blind_speed_mps is not None:
        port = np.asarray(port)
        side = np.sign(port[ax])
        rr = np.nan_to_num(r)
        ahead = side * (rr[:, ax] - port[ax])
        ahead_prev = side * ((rr - v * dt)[:, ax] - port[ax])
        blind = (blind_fixes > 0) & valid & (ahead <= p.blind_range_m)
        start = blind & ((blind_fixes == 1) | (ahead_prev > p.blind_range_m))
        if start.any():
            v_des[start] = targeting(n_radps, np.maximum(ahead[start], 0.01) / p.blind_speed_mps, rr[start], port)
        fire, mode = np.where(blind, start, fire), np.where(blind, 5, mode).astype(np.int8)
    return v_des, fire, np.ones(n, np.int64), mode


def reactive_axis(p, port, axes, inch, r, valid):
    """(v_des, fire, hold, mode) of the behaviours weighted per axis."""
    from types import SimpleNamespace

    n = len(r)
    r = np.where(valid[:, None], r, 0.0)
    w, s = reactive_weights(SimpleNamespace(a=p.a, b=p.b, sigma_in=p.sigma_in, gaussian_as_coded=False), port, axes,
                            r, inch)
    ax, lat1, lat2 = axes
    d = (r - np.asarray(port)) / inch
    out = np.zeros((n, 3))
    approach = w[:, 0] + w[:, 1] + w[:, 2]
    out[:, ax] = (w[:, 0] * s[:, 0] + w[:, 1] * s[:, 1]) / approach
    share = np.empty((n, 5))
    share[:, 0], share[:, 1], share[:, 2] = w[:, 0] / approach, w[:, 1] / approach, w[:, 2] / approach
    for j, axis in ((3, lat1), (4, lat2)):
        e = d[:, axis]
        hold = p.lateral_b * libm_exp(-(e**2) / (2.0 * p.lateral_sigma_in**2))
        path = p.path_scale * w[:, j]
        out[:, axis] = path * s[:, j] / (path + hold)
        share[:, j] = path / (path + hold)
        share[:, 2] = np.maximum(share[:, 2], hold / (path + hold))
    return out * p.unit_speed_mps, valid.copy(), np.ones(n, np.int64), np.where(valid, argmax_first(share), 0).astype(np.int8)


def leg_target(port, u, leg_m, r, aim_range):
    """The axis point `leg_m` from r toward the axis point at `aim_range` (not nearer the port than it; abreast of r
    past a lateral offset of `leg_m`)."""
    port = np.asarray(port)
    rho, lat = corridor_split(port, u, r)
    sq = lat * lat
    back = np.sqrt(np.maximum(leg_m * leg_m - (sq[:, 0] + sq[:, 1] + sq[:, 2]), 0.0))
    return port + np.maximum(rho - back, aim_range)[:, None] * u


def max_horizon(n_radps, max_transfer_s, guard_rad):
    return min(max_transfer_s, (math.pi - guard_rad) / n_radps)


def far_leg(n_radps, port, u, approach, speed_max, t_max, t_min, r, aim_range, bisections=20):
    """Each far trial's leg: the transfer one leg (approach x horizon) ahead, over the longest horizon in [t_min,
    t_max] over which a leg along the axis from r's range starts at no more than speed_max (t_max where it does,
    else bisected from t_min)."""
    port = np.asarray(port)
    t_min = np.broadcast_to(np.asarray(t_min, float), r.shape[:1])
    rho, _ = corridor_split(port, u, r)

    def axis_speed(t):
        return l2(targeting(n_radps, t, port + rho[:, None] * u, port + (rho - approach * t)[:, None] * u))

    hi = np.full(len(r), float(t_max))
    lo = t_min.copy()
    for _ in range(bisections):
        mid = 0.5 * (lo + hi)
        ok = axis_speed(mid) <= speed_max
        lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
    t = np.where((axis_speed(np.full(len(r), float(t_max))) <= speed_max) | ~(t_min < t_max), t_max, lo)
    return targeting(n_radps, t, r, leg_target(port, u, approach * t, r, aim_range))


def deliberative(p, port, n_radps, hold_steps, r, valid, plan):
    """(v_des, fire, hold, mode) of Sense-Plan-Act: coast where not valid; far from the port, legs to the axis point
    a leg (approach speed x longest horizon) ahead."""
    d = l2(r)
    tol = 1.0 + 1e-9
    mode = np.where(d <= p.final_approach_m * tol, 2, np.where(d <= p.closing_m * tol, 1, 0))
    burn_t = np.asarray(p.burn_time_s)[mode]
    port = np.asarray(port)
    if p.plan_from_fix:
        v_des = targeting(n_radps, burn_t, plan, port)
    else:
        t_max = max_horizon(n_radps, p.max_transfer_s, p.horizon_guard_rad)
        u = port / np.linalg.norm(port)
        v, far = p.approach_speed_mps, l2(r - port) > p.approach_speed_mps * t_max
        v_des = targeting(n_radps, np.minimum(np.maximum(burn_t, l2(r - port) / v), t_max), r, port)
        if far.any():
            v_des[far] = far_leg(n_radps, port, u, v, v * (1.0 + p.leg_speed_margin), min(p.leg_time_s, t_max),
                                 burn_t[far], r[far], np.zeros(far.sum()))
        v_des = v_des * np.minimum(1.0, p.approach_speed_mps / np.maximum(l2(v_des), 1e-300))[:, None]
    return (np.where(valid[:, None], v_des, 0.0), valid.copy(), np.where(valid, np.asarray(hold_steps)[mode], 1),
            np.where(valid, mode, 0).astype(np.int8))


def corridor_split(port, u, r):
    rel = r - np.asarray(port)
    rho = rel[:, 0] * u[0] + rel[:, 1] * u[1] + rel[:, 2] * u[2]
    return rho, rel - rho[:, None] * u


def glideslope_law(p, rho0, t):
    """The range along the glideslope after t from rho0 (Hablani et al.), its rate capped at `max_rate_mps`: at the
    cap down to ``rho_s = (cap - c) / a``, then ``(rho_s + c/a) exp(-a t') - c/a``; and its duration."""
    a, c, vmax = p.slope_per_s, p.final_rate_mps, p.max_rate_mps
    k, rho_s = c / a, (vmax - c) / a
    capped = rho0 > rho_s
    start = np.where(capped, rho_s, rho0)
    t1 = np.where(capped, (rho0 - rho_s) / vmax, 0.0)
    log_part = np.array([math.log1p(x) for x in (a * np.maximum(start, 0.0) / c).tolist()]) / a
    duration = np.where(capped, t1 + log_part, log_part)
    rho = np.where(capped & (t <= t1), rho0 - vmax * t,
                   (start + k) * libm_exp(-a * np.where(capped, t - t1, t)) - k)
    return rho, duration


def glideslope(p, port, u, n_radps, dt, step, r, v, valid, mem):
    """(v_des, fire, hold, mode, memory) of the glideslope with its alignment and terminal legs; a burn asking more
    than `max_pulse_dv_mps` on an axis is planned again one sense later (the pulse not counted, an alignment begun
    again)."""
    def steps(t):
        return np.maximum(1, np.rint(np.asarray(t) / dt)).astype(np.int64)

    r = np.where(valid[:, None], r, 0.0)
    rho, lat = corridor_split(port, u, r)
    lat_m = l2(lat)
    phase, pulse, rho0, pulse_steps, next_pulse = (mem[k] for k in ("phase", "pulse", "rho0_m", "pulse_steps",
                                                                    "next_pulse"))
    due = valid & (step >= next_pulse)
    start_align = due & (phase == 0) & (lat_m > p.align_tolerance_m)
    start_glide = due & (((phase == 0) & ~start_align) | (phase == 1))
    rho0 = np.where(start_glide, np.maximum(rho, 0.0), rho0)
    _, duration = glideslope_law(p, rho0, np.zeros(len(r)))
    n_p = np.maximum(p.n_pulses, np.ceil(duration / p.max_pulse_period_s)).astype(np.int64)
    pulse_steps = np.where(start_glide, steps(duration / n_p), pulse_steps)
    pulse = np.where(start_glide, 0, pulse)
    phase = np.where(start_align, 1, np.where(start_glide, 2, phase)).astype(np.int8)
    gliding, terminal = due & (phase == 2), due & (phase == 3)
    align_steps = steps(np.maximum(p.align_min_s, lat_m / p.align_speed_mps))
    law, _ = glideslope_law(p, rho0, (pulse + 1) * (duration / n_p))
    wp = np.where(pulse + 1 >= n_p, 0.0, law)
    term_steps = steps(np.clip(rho / p.final_rate_mps, steps(p.sense_s) * dt, steps(p.terminal_period_s) * dt))
    term_rho = np.maximum(rho - p.final_rate_mps * term_steps * dt, 0.0)
    rho_t = np.where(start_align, rho, np.where(gliding, wp, term_rho))
    leg = np.where(start_align, align_steps, np.where(gliding, pulse_steps, term_steps))
    v_des = targeting(n_radps, leg * dt, r, np.asarray(port) + rho_t[:, None] * u)
    fire = start_align | gliding | terminal
    saturated = fire & (np.abs(v_des - v) > p.max_pulse_dv_mps).any(axis=1)
    phase = np.where(saturated & start_align, 0, phase).astype(np.int8)
    pulse = np.where(gliding & ~saturated, pulse + 1, pulse)
    ended = gliding & ~saturated & (pulse >= n_p)
    phase = np.where(ended, 3, phase).astype(np.int8)
    period = np.where(start_align, align_steps, np.where(gliding & ~ended, pulse_steps,
                                                         np.where(ended, steps(p.terminal_period_s), term_steps)))
    period = np.where(saturated, steps(p.sense_s), period)
    next_pulse = np.where(fire, step + period, next_pulse)
    hold = np.where(valid, np.clip(next_pulse - step, 1, steps(p.sense_s)), 1)
    memory = {"phase": phase, "pulse": pulse, "rho0_m": rho0, "pulse_steps": pulse_steps, "next_pulse": next_pulse}
    return (np.where(fire[:, None], v_des, v), fire, hold.astype(np.int64), np.maximum(phase - 1, 0).astype(np.int8),
            memory)


def hybrid(p, port, u, n_radps, replan_s, replan_steps, r, valid, leg0):
    """(v_des, fire, hold, mode, leg) of the waypoint plan with its blended safety behaviours."""
    n = len(r)
    port = np.asarray(port)
    r = np.where(valid[:, None], r, 0.0)
    rho, lat = corridor_split(port, u, r)
    ranges, n_wp = np.asarray(p.waypoints_m + (0.0,)), len(p.waypoints_m)
    leg = np.where(leg0 < 0, np.searchsorted(-ranges[:n_wp], -(rho - p.waypoint_radius_m), side="right"), leg0)
    for _ in range(n_wp):
        reached = (leg < n_wp) & (l2(r - (port + ranges[leg][:, None] * u)) < p.waypoint_radius_m)
        leg = np.where(reached, leg + 1, leg)
    t_max = max_horizon(n_radps, p.max_transfer_s, p.horizon_guard_rad)
    target = port + ranges[leg][:, None] * u
    v, far = p.approach_speed_mps, l2(r - target) > p.approach_speed_mps * t_max
    shortest = np.where(leg >= n_wp, p.port_min_horizon_s, replan_s)
    v_plan = targeting(n_radps, np.minimum(np.maximum(shortest, l2(r - target) / v), t_max), r, target)
    if far.any():
        v_plan[far] = far_leg(n_radps, port, u, v, v * (1.0 + p.leg_speed_margin), min(p.leg_time_s, t_max),
                              replan_s, r[far], ranges[leg][far])
    v_plan = v_plan * np.minimum(1.0, p.approach_speed_mps / np.maximum(l2(v_plan), 1e-300))[:, None]
    outside = l2(lat) > np.maximum(p.corridor_min_halfwidth_m, np.maximum(rho, 0.0) * np.tan(np.radians(p.corridor_deg)))
    r_m = l2(r)
    keepout = valid & outside & (r_m < p.keepout_radius_m + p.keepout_margin_m)
    path = valid & outside & (leg >= 1)
    w_ko, w_path = np.where(keepout, p.keepout_weight, 0.0), np.where(path, p.path_weight, 0.0)
    v_ko = (p.keepout_speed_mps / np.maximum(r_m, 1e-300))[:, None] * r
    plan_along = v_plan[:, 0] * u[0] + v_plan[:, 1] * u[1] + v_plan[:, 2] * u[2]
    ko_along = v_ko[:, 0] * u[0] + v_ko[:, 1] * u[1] + v_ko[:, 2] * u[2]
    along = (plan_along + w_ko * ko_along) / (1.0 + w_ko)
    lateral = ((v_plan - plan_along[:, None] * u) + w_ko[:, None] * (v_ko - ko_along[:, None] * u)
               + w_path[:, None] * (-lat / p.path_time_s)) / (1.0 + w_ko + w_path)[:, None]
    out = along[:, None] * u + lateral
    limit = np.clip(p.speed_gain_per_s * l2(r - port), p.port_speed_mps, p.approach_speed_mps)
    speed = l2(out)
    limited = valid & (speed > limit * (1.0 + 1e-9))
    out = out * np.where(limited, limit / np.maximum(speed, 1e-300), 1.0)[:, None]
    mode = np.where(keepout, 3, np.where(path, 2, np.where(limited, 4, np.where(leg >= n_wp, 1, 0))))
    return (out, valid.copy(), np.full(n, replan_steps, np.int64), np.where(valid, mode, 0).astype(np.int8),
            np.where(valid, leg, leg0))


def lqr(p, port, u, n_radps, period_s, period_steps, gain_t, r, v, valid, z):
    """(v_des, fire, hold, mode, z) of the corridor's LQR: u = u_ff - K [sat(e_r), e_v, z] on the velocity known."""
    n = len(r)
    r = np.where(valid[:, None], r, 0.0)
    rho, lat = corridor_split(port, u, r)
    speed = np.clip(p.approach_gain_per_s * np.abs(rho), p.min_speed_mps, p.max_speed_mps)
    halfwidth = np.maximum(p.corridor_min_halfwidth_m, np.abs(rho) * np.tan(np.radians(p.corridor_deg)))
    inside = np.clip(2.0 - l2(lat) / halfwidth, 0.0, 1.0)
    v_ref = (-np.sign(rho) * speed * inside)[:, None] * u
    mode = np.where(inside < 1.0, 2, np.where(speed <= p.min_speed_mps, 1, 0))
    x = r - lat  # the reference point; its CW acceleration, cancelled over the period
    acc = np.column_stack([3.0 * n_radps**2 * x[:, 0] + 2.0 * n_radps * v_ref[:, 1], -2.0 * n_radps * v_ref[:, 0],
                           -(n_radps**2) * x[:, 2]])
    e_len = l2(lat)
    e_fb = lat * (p.error_limit_m / np.maximum(e_len, p.error_limit_m))[:, None]
    k_r, k_v, k_z = gain_t
    du = -period_s * acc - (rowmap(e_fb, k_r) + rowmap(v - v_ref, k_v) + rowmap(z, k_z))
    z = np.where((valid & (e_len < p.integral_zone_m))[:, None], z + period_s * lat, z)
    return v + du, valid.copy(), np.full(n, period_steps, np.int64), np.where(valid, mode, 0).astype(np.int8), z


# ---- perturbed truth: both absolute orbits integrated independently (scipy DOP853), the offset read in LVLH
EARTH = dict(mu=3.986004418e14, r_e=6378137.0, j2=1.08262668e-3, w_e=7.292115e-5)
VALLADO_EXP = np.array([  # Vallado (2013) Table 8-4: base altitude km, density kg/m^3, scale height km
    (0, 1.225, 7.249), (25, 3.899e-2, 6.349), (30, 1.774e-2, 6.682), (40, 3.972e-3, 7.554), (50, 1.057e-3, 8.382),
    (60, 3.206e-4, 7.714), (70, 8.770e-5, 6.549), (80, 1.905e-5, 5.799), (90, 3.396e-6, 5.382),
    (100, 5.297e-7, 5.877), (110, 9.661e-8, 7.263), (120, 2.438e-8, 9.473), (130, 8.484e-9, 12.636),
    (140, 3.845e-9, 16.149), (150, 2.070e-9, 22.523), (180, 5.464e-10, 29.740), (200, 2.789e-10, 37.105),
    (250, 7.248e-11, 45.546), (300, 2.418e-11, 53.628), (350, 9.518e-12, 53.298), (400, 3.725e-12, 58.515),
    (450, 1.585e-12, 60.828), (500, 6.967e-13, 63.822), (600, 1.454e-13, 71.835), (700, 3.614e-14, 88.667),
    (800, 1.170e-14, 124.64), (900, 5.245e-15, 181.05), (1000, 3.019e-15, 268.00)])


def air_density(r_m, model, value):
    """Constant `value`, or the exponential table (times `value`) at the altitude over the equatorial radius."""
    if model == "constant":
        return value
    h = (r_m - EARTH["r_e"]) / 1000.0
    row = VALLADO_EXP[max(np.searchsorted(VALLADO_EXP[:, 0], h, side="right") - 1, 0)]
    return value * row[1] * np.exp(-(h - row[0]) / row[2])


def orbit_acceleration(r, v, j2, b, model, value):
    """Total acceleration of one craft: central gravity, J2 (zonal, z the pole), drag in a co-rotating atmosphere."""
    mu, re = EARTH["mu"], EARTH["r_e"]
    rn = np.linalg.norm(r)
    a = -mu * r / rn**3
    zr2 = (r[2] / rn) ** 2
    a = a - 1.5 * j2 * mu * re**2 / rn**5 * r * np.array([1 - 5 * zr2, 1 - 5 * zr2, 3 - 5 * zr2])
    va = v - np.cross([0.0, 0.0, EARTH["w_e"]], r)
    return a - 0.5 * air_density(rn, model, value) * b * np.linalg.norm(va) * va


def lvlh_axes(r, v):
    x = r / np.linalg.norm(r)
    z = np.cross(r, v) / np.linalg.norm(np.cross(r, v))
    return np.array([x, np.cross(z, x), z])  # rows: inertial -> LVLH


def perturbed_relative(rho0, rhodot0, times, a_m, e=0.0, inc_deg=51.6, j2=0.0, atmosphere="constant", density=0.0,
                       b_chaser=0.0, b_target=0.0, rtol=1e-13):
    """The inspector's LVLH offset at `times` (n, 3) when both orbits are integrated with DOP853 from the stated
    conventions: target at perigee (RAAN 0, argument of perigee 0); inspector at v_t + R (w0 x rho0 + rhodot0),
    w0 = (0, 0, |r x v| / |r|^2)."""
    from scipy.integrate import solve_ivp

    mu, i = EARTH["mu"], np.radians(inc_deg)
    rp = a_m * (1 - e)
    vp = np.sqrt(mu * (1 + e) / rp)
    r_t, v_t = np.array([rp, 0.0, 0.0]), vp * np.array([0.0, np.cos(i), np.sin(i)])
    rot = lvlh_axes(r_t, v_t)
    w0 = np.array([0.0, 0.0, np.linalg.norm(np.cross(r_t, v_t)) / rp**2])
    r_c = r_t + rot.T @ rho0
    v_c = v_t + rot.T @ (np.cross(w0, rho0) + rhodot0)

    def rhs(_t, y):
        return np.concatenate([y[3:6], orbit_acceleration(y[:3], y[3:6], j2, b_target, atmosphere, density),
                               y[9:12], orbit_acceleration(y[6:9], y[9:12], j2, b_chaser, atmosphere, density)])

    sol = solve_ivp(rhs, (0.0, times[-1]), np.concatenate([r_t, v_t, r_c, v_c]), method="DOP853", rtol=rtol,
                    atol=1e-12, t_eval=times)
    return np.array([lvlh_axes(y[:3], y[3:6]) @ (y[6:9] - y[:3]) for y in sol.y.T])
