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
