"""The laser range finder and the far-range lidar of one trial (`proxops.truth.sensors` states them).

The laser, one axis at a time, draws from the trial's sensor stream (`key`) at `step`: draws 0-2 the axes' additive errors,
3-5 their multiplicative errors, 6 the dropout.
"""

import math

import numpy as np

from proxops.models.draws import MAX_DRAWS, counter, symmetric, unit

EXACT, LASER, LIDAR = 0, 1, 2
"""The sensors' kinds on the fused route (`proxops._fused.part`; the first entry of a sensor's settings row)."""

SQRT3 = math.sqrt(3.0)
"""The square root of 3: a uniform error of half-width w has the standard deviation w / SQRT3."""

KERNELS = ("laser_axis", "laser_sigma", "laser_sigma_rel", "laser_dropped", "lidar_normal", "lidar_range_sigma",
           "lidar_polar", "lidar_measure", "lidar_fix", "lidar_sigma", "lidar_principal_sigma", "lidar_directions")
"""The functions compiled code may call (`proxops.models.register`)."""


def laser_axis(r, key, step, a, abs_error, rel_error):
    """The measured position on axis `a`: ``(r + U(-abs_error, abs_error)) * U(1 - rel_error, 1 + rel_error)``."""
    return (r + abs_error * symmetric(key, step, a)) * (1.0 + rel_error * symmetric(key, step, 3 + a))


def laser_sigma(z, abs_error, rel_error):
    """The stated 1-sigma of a measured value `z`: the two uniform steps' variances, to first order, at `z`
    (a sensor does not know the true position it errs from)."""
    t = z * rel_error
    return math.sqrt(abs_error * abs_error / 3.0 + t * t / 3.0)


def laser_sigma_rel(rel_error):
    """The part of `laser_sigma` proportional to the measured value, per unit of it: the multiplicative step's
    ``rel_error / sqrt(3)`` (filters that evaluate it at their own prediction take it apart)."""
    return rel_error / SQRT3


def laser_dropped(key, step, dropout_prob):
    """True where the measurement of `step` drops out (with probability `dropout_prob`)."""
    return dropout_prob > 0.0 and 0.5 * (symmetric(key, step, 6) + 1.0) < dropout_prob


# ---- the far-range lidar (`proxops.truth.sensors.LidarSensor` states it): draws 7-12 of the trial's sensor stream
# at `step` (after the laser's seven, so that lidar+laser's two noises are independent)

LIDAR_FIRST_DRAW = 7
"""The lidar's first draw of a step: draws 7-9 the three normals' radii, 10-12 their angles (Box-Muller)."""


def lidar_normal(key, step, j):
    """Standard normal draw `j` (0 range, 1 azimuth, 2 elevation) of the lidar at `step` (Box-Muller of two
    uniforms, as `proxops.rng.Stream.normal`)."""
    u = unit(key, counter(step, LIDAR_FIRST_DRAW + j, MAX_DRAWS))
    w = unit(key, counter(step, LIDAR_FIRST_DRAW + 3 + j, MAX_DRAWS))
    return np.sqrt(-2.0 * np.log(1.0 - u)) * np.cos(2.0 * np.pi * w)  # 1 - u lies in (0, 1]


def lidar_range_sigma(rho, range_sigma, range_sigma_rel):
    """The range's 1-sigma at range `rho`, m: a constant part and one proportional to the range, independent
    (added in quadrature)."""
    t = range_sigma_rel * rho
    return np.sqrt(range_sigma * range_sigma + t * t)


def lidar_polar(r0, r1, r2):
    """Range (m), azimuth about LVLH z from x and elevation from the x-y plane (rad) of the position."""
    return np.sqrt((r0 * r0 + r1 * r1) + r2 * r2), np.arctan2(r1, r0), np.arctan2(r2, np.sqrt(r0 * r0 + r1 * r1))


def lidar_measure(r0, r1, r2, key, step, range_sigma, range_sigma_rel, bearing_sigma):
    """The lidar's reading of the true position: range, azimuth and elevation, each with its Gaussian error
    (the range's sigma at the true range), as ``(range_m, azimuth_rad, elevation_rad)``."""
    rho, az, el = lidar_polar(r0, r1, r2)
    return (rho + lidar_range_sigma(rho, range_sigma, range_sigma_rel) * lidar_normal(key, step, 0),
            az + bearing_sigma * lidar_normal(key, step, 1), el + bearing_sigma * lidar_normal(key, step, 2))


def lidar_fix(rho, az, el):
    """The Cartesian fix (LVLH, m) of a range, azimuth and elevation."""
    ce = np.cos(el)
    return rho * ce * np.cos(az), rho * ce * np.sin(az), rho * np.sin(el)


def lidar_sigma(rho, az, el, range_sigma, range_sigma_rel, bearing_sigma):
    """The stated 1-sigma per LVLH axis of the fix of a reading: the square roots of the diagonal of its covariance
    ``sum_k s_k^2 u_k u_k^T`` (to first order, at the measured values), the sigmas `lidar_principal_sigma` along
    the error directions `lidar_directions`."""
    s0, s1, s2 = lidar_principal_sigma(rho, el, range_sigma, range_sigma_rel, bearing_sigma)
    d00, d01, d02, d10, d11, d12, d20, d21, d22 = lidar_directions(az, el)
    return (np.sqrt(((s0 * d00) ** 2 + (s1 * d10) ** 2) + (s2 * d20) ** 2),
            np.sqrt(((s0 * d01) ** 2 + (s1 * d11) ** 2) + (s2 * d21) ** 2),
            np.sqrt(((s0 * d02) ** 2 + (s1 * d12) ** 2) + (s2 * d22) ** 2))


def lidar_principal_sigma(rho, el, range_sigma, range_sigma_rel, bearing_sigma):
    """The fix's 1-sigmas along its three error directions (`lidar_directions`), m: the range's, the azimuth's
    ``bearing_sigma rho cos(el)`` and the elevation's ``bearing_sigma rho``."""
    return lidar_range_sigma(rho, range_sigma, range_sigma_rel), bearing_sigma * rho * np.cos(el), bearing_sigma * rho


def lidar_directions(az, el):
    """The fix's error directions as 9 numbers, three LVLH unit vectors in turn: the line of sight, the azimuth's
    (horizontal, across it) and the elevation's (across both)."""
    ce, se, ca, sa = np.cos(el), np.sin(el), np.cos(az), np.sin(az)
    return ce * ca, ce * sa, se, -sa, ca, 0.0, -se * ca, -se * sa, ce
