"""Independent numpy formulations of the engine's models, whole batches at a time: the oracles the per-trial
functions of `proxops.models` are tested against (`test_models.py`).

Each is written from the model's statement (docs/model.md), vectorised with masks and ``np.where``, with its
random draws passed in, so that none of it shares code with the functions under test.
"""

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
