"""The laser range finder of one trial, one axis at a time (`proxops.truth.sensors.LaserSensor` states it).

It draws from the trial's sensor stream (`key`) at `step`: draws 0-2 the axes' additive errors,
3-5 their multiplicative errors, 6 the dropout.
"""

import math

from proxops.models.draws import symmetric

SQRT3 = math.sqrt(3.0)
"""The square root of 3: a uniform error of half-width w has the standard deviation w / SQRT3."""

KERNELS = ("laser_axis", "laser_sigma", "laser_sigma_rel", "laser_dropped")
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
