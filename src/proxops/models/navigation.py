"""Navigation's velocity check of one trial (`proxops.gnc.navigation.VelocityCheck` states it): how far the
IMU's dead-reckoned velocity is off, per axis, from the fixes it sees, and the blind trials' position moved by
that error."""

import math

from proxops.models import cw
from proxops.models.controllers import nan_to_num

KERNELS = ("check_fix_axis", "check_propagate", "blind_shift")
"""The functions compiled code may call (`proxops.models.register`)."""


def check_fix_axis(valid, seen, elapsed, z, sigma, fix, fix_sigma, v_err, p, s2, gain):
    """One axis of a fix: the velocity the fix shows against the last one dead-reckoned (`fix`, `elapsed`
    seconds ago; where `seen`: the trial has such a fix), weighed by the innovations' running mean square
    (weight `gain`; before the first, the stated sigmas), into the velocity error `v_err` of variance `p`.
    Returns the new ``(v_err, p, s2, fix, fix_sigma)``; a fix that is not `valid` changes nothing."""
    # (statements, not conditional expressions: numba inlines calls inside those badly)
    s = 0.0
    if valid:
        s = nan_to_num(sigma)
    d = 0.0
    if seen:
        d = nan_to_num(z) - nan_to_num(fix)
    y = d / elapsed
    innov = y - v_err
    if seen:
        s2 = (1.0 - gain) * s2 + gain * (innov * innov) if s2 > 0.0 else innov * innov
    r = s2 if s2 > 0.0 else (fix_sigma * fix_sigma + s * s) / (elapsed * elapsed)
    k = p / (p + r + 1e-300) if seen else 0.0
    if valid:
        fix, fix_sigma = z, s
    return v_err + k * innov, (1.0 - k) * p, s2, fix, fix_sigma


def check_propagate(phi_t, f0, f1, f2, w0, w1, w2):
    """The last fix `f` dead-reckoned over one step with the velocity `w` (a NaN component stays NaN)."""
    h0, h1, h2 = cw.position(phi_t, nan_to_num(f0), nan_to_num(f1), nan_to_num(f2), w0, w1, w2)
    if not math.isfinite(f0):
        h0 = math.nan
    if not math.isfinite(f1):
        h1 = math.nan
    if not math.isfinite(f2):
        h2 = math.nan
    return h0, h1, h2


def blind_shift(phi_t, e0, e1, e2):
    """How far a blind trial's position moves in one step by the velocity error `e` its fixes showed."""
    return cw.position(phi_t, 0.0, 0.0, 0.0, e0, e1, e2)
