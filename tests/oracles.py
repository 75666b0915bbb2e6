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
