"""Truth beyond Clohessy-Wiltshire for one trial: two-body gravity, J2 and drag, integrated at a fixed step.

The state the engine keeps is the inspector's offset from the target in the target's LVLH frame
(``r``, ``v``), plus the target's own inertial state ``t = (x, y, z, vx, vy, vz)`` (Earth-centred,
z along the Earth's axis). Over one step `propagate`

1. builds the LVLH frame from the target's actual state (x = r/|r|, z = (r x v)/|r x v|, y = z x x)
   and its angular velocity, ``w = (|r| (a_p . z) / |r x v|, 0, |r x v| / |r|^2)`` (``a_p``: the
   target's perturbing acceleration, J2 and drag; without it ``w`` is the orbit's rate about z);
2. turns the LVLH offset into an inertial one: ``d = R rho``, ``dv = R (w x rho + rhodot)``;
3. integrates the target's state and the inertial offset together with the classical fourth-order
   Runge-Kutta scheme, `Orbit.n_sub` substeps of `Orbit.h` seconds. The offset's gravity is
   differenced without cancellation (Encke's method, Battin's ``f(q)``): the offset never becomes
   the small difference of two Earth-centred positions;
4. turns the offset back into LVLH with the frame at the step's end: ``rho = R^T d``,
   ``rhodot = R^T dv - w x rho``.

Accelerations: central gravity ``-mu r / |r|^3``; J2 (`Orbit.j2` = 0: none);
drag ``-1/2 rho_atm B |v_a| v_a`` with ``v_a = v - w_E x r`` (an atmosphere co-rotating with the
Earth), ``B = C_D A / m`` per craft, the density constant or from the exponential model (`density`).
Numbers in, numbers out (the settings as the record `Orbit`): no arrays, no allocation.
"""

import math
from collections import namedtuple

KERNELS = ("density", "perturbation", "gravity_difference", "accelerations", "moved", "rk4", "frame", "to_inertial",
           "to_lvlh", "propagate")
"""The functions compiled code may call (`proxops.models.register`)."""

INLINE = "never"
"""numba compiles these as functions of their own (LLVM still inlines what pays): inlined into one another at
numba's level, one step's tree (two frames, four stages of both craft's accelerations) takes minutes to compile."""

MU_M3PS2 = 3.986004418e14
"""The Earth's gravitational parameter (EGM-96 / WGS-84)."""
R_EARTH_M = 6_378_137.0
"""The Earth's equatorial radius (WGS-84): J2's reference radius and the exponential model's altitude origin."""
J2_EARTH = 1.08262668e-3
"""The Earth's J2 (EGM-96)."""
W_EARTH_RADPS = 7.292115e-5
"""The Earth's rotation rate (WGS-84): the co-rotating atmosphere."""

CONSTANT, EXPONENTIAL = 0, 1
"""`Orbit.atmosphere` codes."""

CW, ORBIT = 0, 1
"""The truth's kinds on the fused route (`proxops._records.Truth.kind`): Clohessy-Wiltshire's step map, or
`propagate`."""

# The exponential atmosphere of Vallado, Fundamentals of Astrodynamics and Applications (4th ed., 2013),
# Table 8-4 (from CIRA-72 and the U.S. Standard Atmosphere 1976): in the band whose base altitude h0 is the
# highest below h, rho = rho0 exp(-(h - h0) / H).
EXP_BASE_KM = (0.0, 25.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0, 90.0, 100.0, 110.0, 120.0, 130.0, 140.0, 150.0, 180.0,
               200.0, 250.0, 300.0, 350.0, 400.0, 450.0, 500.0, 600.0, 700.0, 800.0, 900.0, 1000.0)
"""Base altitude of each band, km."""
EXP_RHO0_KGPM3 = (1.225, 3.899e-2, 1.774e-2, 3.972e-3, 1.057e-3, 3.206e-4, 8.770e-5, 1.905e-5, 3.396e-6, 5.297e-7,
                  9.661e-8, 2.438e-8, 8.484e-9, 3.845e-9, 2.070e-9, 5.464e-10, 2.789e-10, 7.248e-11, 2.418e-11,
                  9.518e-12, 3.725e-12, 1.585e-12, 6.967e-13, 1.454e-13, 3.614e-14, 1.170e-14, 5.245e-15, 3.019e-15)
"""Density at each band's base, kg/m^3."""
EXP_SCALE_KM = (7.249, 6.349, 6.682, 7.554, 8.382, 7.714, 6.549, 5.799, 5.382, 5.877, 7.263, 9.473, 12.636, 16.149,
                22.523, 29.740, 37.105, 45.546, 53.628, 53.298, 58.515, 60.828, 63.822, 71.835, 88.667, 124.64,
                181.05, 268.00)
"""Scale height of each band, km."""

Orbit = namedtuple("Orbit", "j2 atmosphere density chaser_b target_b h n_sub")
"""One trial's truth settings: the J2 coefficient (0: two-body), the atmosphere (`CONSTANT`: `density` kg/m^3
everywhere; `EXPONENTIAL`: the table's density times `density`), the ballistic coefficients C_D A / m of the
inspector and the target, m^2/kg, and the integration: `n_sub` Runge-Kutta substeps of `h` s per step."""


def density(m, r):
    """Air density, kg/m^3, at `r` m from the Earth's centre."""
    if m.atmosphere == CONSTANT:
        return m.density
    h_km = (r - R_EARTH_M) / 1000.0
    k = len(EXP_BASE_KM) - 1
    while k > 0 and h_km < EXP_BASE_KM[k]:
        k -= 1
    return m.density * (EXP_RHO0_KGPM3[k] * math.exp(-(h_km - EXP_BASE_KM[k]) / EXP_SCALE_KM[k]))


def perturbation(m, b, r, ir, x, y, z, vx, vy, vz):
    """J2 and drag (ballistic coefficient `b`) on a craft at inertial (x, y, z), `r` m from the Earth's centre
    (`ir` = 1 / r), moving at (vx, vy, vz)."""
    ax = ay = az = 0.0
    if m.j2 != 0.0:
        ir2 = ir * ir
        k = (-1.5 * m.j2 * MU_M3PS2 * R_EARTH_M * R_EARTH_M) * ((ir2 * ir2) * ir)
        s = 5.0 * (z * z) * ir2
        ax, ay, az = k * x * (1.0 - s), k * y * (1.0 - s), k * z * (3.0 - s)
    if b != 0.0 and m.density != 0.0:
        wx, wy = vx + W_EARTH_RADPS * y, vy - W_EARTH_RADPS * x  # v - w_E x r
        q = -0.5 * density(m, r) * b * math.sqrt((wx * wx + wy * wy) + vz * vz)
        ax, ay, az = ax + q * wx, ay + q * wy, az + q * vz
    return ax, ay, az


def gravity_difference(tx, ty, tz, rt, irt, dx, dy, dz):
    """Central gravity at the target plus offset (dx, dy, dz) less that at the target (`rt` m from the Earth's
    centre, `irt` = 1 / rt), without cancellation: ``-mu / |r_c|^3 (d - f(q) r_t)`` with
    ``|r_c|^2 = |r_t|^2 (1 + q)`` and ``f(q) = (1 + q)^(3/2) - 1 = q (3 + 3q + q^2) / (1 + (1 + q)^(3/2))`` (Battin);
    with the offset craft's distance from the Earth's centre and its inverse, ``(ax, ay, az, r_c, 1 / r_c)``."""
    irt2 = irt * irt
    q = ((dx * (2.0 * tx + dx) + dy * (2.0 * ty + dy)) + dz * (2.0 * tz + dz)) * irt2
    s = 1.0 + q
    sq = math.sqrt(s)
    ss = s * sq  # (1 + q)^(3/2) = (|r_c| / |r_t|)^3
    f = q * (3.0 + q * (3.0 + q)) / (1.0 + ss)
    iss = 1.0 / ss
    c = -MU_M3PS2 * ((irt2 * irt) * iss)
    return c * (dx - f * tx), c * (dy - f * ty), c * (dz - f * tz), rt * sq, irt * (s * iss)


def accelerations(m, t, d):
    """The target's acceleration and the offset's (the inspector's less the target's), for the target state `t`
    and the inertial offset `d` (6-tuples: position, velocity)."""
    tx, ty, tz, tvx, tvy, tvz = t
    rt = math.sqrt((tx * tx + ty * ty) + tz * tz)
    irt = 1.0 / rt
    g = -MU_M3PS2 * ((irt * irt) * irt)
    px, py, pz = perturbation(m, m.target_b, rt, irt, tx, ty, tz, tvx, tvy, tvz)
    ex, ey, ez, rc, irc = gravity_difference(tx, ty, tz, rt, irt, d[0], d[1], d[2])
    cx, cy, cz = perturbation(m, m.chaser_b, rc, irc, tx + d[0], ty + d[1], tz + d[2], tvx + d[3], tvy + d[4],
                              tvz + d[5])
    return g * tx + px, g * ty + py, g * tz + pz, ex + (cx - px), ey + (cy - py), ez + (cz - pz)


def moved(s, c, vx, vy, vz, ax, ay, az):
    """State `s` moved by `c` times the derivative (velocity, acceleration)."""
    return (s[0] + c * vx, s[1] + c * vy, s[2] + c * vz, s[3] + c * ax, s[4] + c * ay, s[5] + c * az)


def rk4(m, h, t, d):
    """One classical Runge-Kutta step of `h` s of the target state `t` and the inertial offset `d`."""
    a1 = accelerations(m, t, d)
    t2 = moved(t, 0.5 * h, t[3], t[4], t[5], a1[0], a1[1], a1[2])
    d2 = moved(d, 0.5 * h, d[3], d[4], d[5], a1[3], a1[4], a1[5])
    a2 = accelerations(m, t2, d2)
    t3 = moved(t, 0.5 * h, t2[3], t2[4], t2[5], a2[0], a2[1], a2[2])
    d3 = moved(d, 0.5 * h, d2[3], d2[4], d2[5], a2[3], a2[4], a2[5])
    a3 = accelerations(m, t3, d3)
    t4 = moved(t, h, t3[3], t3[4], t3[5], a3[0], a3[1], a3[2])
    d4 = moved(d, h, d3[3], d3[4], d3[5], a3[3], a3[4], a3[5])
    a4 = accelerations(m, t4, d4)
    c = h / 6.0
    t_new = moved(t, c, (t[3] + 2.0 * (t2[3] + t3[3])) + t4[3], (t[4] + 2.0 * (t2[4] + t3[4])) + t4[4],
                   (t[5] + 2.0 * (t2[5] + t3[5])) + t4[5], (a1[0] + 2.0 * (a2[0] + a3[0])) + a4[0],
                   (a1[1] + 2.0 * (a2[1] + a3[1])) + a4[1], (a1[2] + 2.0 * (a2[2] + a3[2])) + a4[2])
    d_new = moved(d, c, (d[3] + 2.0 * (d2[3] + d3[3])) + d4[3], (d[4] + 2.0 * (d2[4] + d3[4])) + d4[4],
                   (d[5] + 2.0 * (d2[5] + d3[5])) + d4[5], (a1[3] + 2.0 * (a2[3] + a3[3])) + a4[3],
                   (a1[4] + 2.0 * (a2[4] + a3[4])) + a4[4], (a1[5] + 2.0 * (a2[5] + a3[5])) + a4[5])
    return t_new, d_new


def frame(m, t):
    """The LVLH axes of the target state `t` (x, y, z: each a 3-tuple of inertial components) and the frame's
    angular velocity about its x and z axes, rad/s (about y it is zero)."""
    x0, x1, x2, v0, v1, v2 = t
    r = math.sqrt((x0 * x0 + x1 * x1) + x2 * x2)
    h0, h1, h2 = x1 * v2 - x2 * v1, x2 * v0 - x0 * v2, x0 * v1 - x1 * v0
    h = math.sqrt((h0 * h0 + h1 * h1) + h2 * h2)
    ir, ih = 1.0 / r, 1.0 / h
    ex = (x0 * ir, x1 * ir, x2 * ir)
    ez = (h0 * ih, h1 * ih, h2 * ih)
    ey = (ez[1] * ex[2] - ez[2] * ex[1], ez[2] * ex[0] - ez[0] * ex[2], ez[0] * ex[1] - ez[1] * ex[0])
    px, py, pz = perturbation(m, m.target_b, r, ir, x0, x1, x2, v0, v1, v2)
    w_x = (r * ih) * ((px * ez[0] + py * ez[1]) + pz * ez[2])
    return ex, ey, ez, w_x, h * (ir * ir)


def to_inertial(ex, ey, ez, w_x, w_z, r0, r1, r2, v0, v1, v2):
    """The inertial offset (position, velocity: a 6-tuple) of the LVLH offset (r, v) in the frame given."""
    u0, u1, u2 = v0 - w_z * r1, v1 + (w_z * r0 - w_x * r2), v2 + w_x * r1  # rhodot + w x rho
    return ((ex[0] * r0 + ey[0] * r1) + ez[0] * r2, (ex[1] * r0 + ey[1] * r1) + ez[1] * r2,
            (ex[2] * r0 + ey[2] * r1) + ez[2] * r2, (ex[0] * u0 + ey[0] * u1) + ez[0] * u2,
            (ex[1] * u0 + ey[1] * u1) + ez[1] * u2, (ex[2] * u0 + ey[2] * u1) + ez[2] * u2)


def to_lvlh(ex, ey, ez, w_x, w_z, d):
    """The LVLH offset (position, velocity) of the inertial offset `d` in the frame given."""
    r0 = (ex[0] * d[0] + ex[1] * d[1]) + ex[2] * d[2]
    r1 = (ey[0] * d[0] + ey[1] * d[1]) + ey[2] * d[2]
    r2 = (ez[0] * d[0] + ez[1] * d[1]) + ez[2] * d[2]
    u0 = (ex[0] * d[3] + ex[1] * d[4]) + ex[2] * d[5]
    u1 = (ey[0] * d[3] + ey[1] * d[4]) + ey[2] * d[5]
    u2 = (ez[0] * d[3] + ez[1] * d[4]) + ez[2] * d[5]
    return r0, r1, r2, u0 + w_z * r1, u1 - (w_z * r0 - w_x * r2), u2 - w_x * r1


def propagate(m, t, r0, r1, r2, v0, v1, v2):
    """The target's state `t` (6-tuple, inertial) and the inspector's LVLH offset (r, v) one step later
    (`m.n_sub` substeps of `m.h` s): ``(t_new, r0, r1, r2, v0, v1, v2)``."""
    ex, ey, ez, w_x, w_z = frame(m, t)
    d = to_inertial(ex, ey, ez, w_x, w_z, r0, r1, r2, v0, v1, v2)
    for _ in range(m.n_sub):
        t, d = rk4(m, m.h, t, d)
    ex, ey, ez, w_x, w_z = frame(m, t)
    n0, n1, n2, u0, u1, u2 = to_lvlh(ex, ey, ez, w_x, w_z, d)
    return t, n0, n1, n2, u0, u1, u2
