"""The thrusters of one trial, one axis at a time (`proxops.truth.thrusters` states the models).

Each draws its own noise from the trial's thruster stream (`key`) at `step`: draws 0-2 the axes'
relative (gain) errors, 3-5 their absolute errors.
"""

import numpy as np

from proxops.models.draws import symmetric

KERNELS = ("paper_scale", "paper_axis", "physical_axis")
"""The functions compiled code may call (`proxops.models.register`)."""


def paper_scale(d0, d1, d2, max_speed_l1):
    """The factor that brings a desired velocity's L1 norm down to `max_speed_l1` (1 where it is within)."""
    norm = (np.abs(d0) + np.abs(d1)) + np.abs(d2)
    return max_speed_l1 / norm if norm > max_speed_l1 else 1.0


def paper_axis(v, desired, key, step, a, min_speed, rel_error, abs_error):
    """The `paper` thruster's new velocity on axis `a` from the true velocity `v` and the (scaled) desired one:
    a desired speed below `min_speed` gives U(-abs_error, abs_error); a change below it holds the velocity,
    but one of at least half of it gives one pulse of `min_speed`; otherwise the desired velocity, each
    with the relative error U(1 - rel_error, 1 + rel_error)."""
    gain = 1.0 + rel_error * symmetric(key, step, a)
    change = desired - v
    if np.abs(desired) < min_speed:
        return abs_error * symmetric(key, step, 3 + a)
    if np.abs(change) < min_speed:
        if np.abs(change) >= 0.5 * min_speed:
            return v + (np.sign(change) * min_speed) * gain
        return v
    return desired * gain


def physical_axis(dv_cmd, key, step, a, min_impulse, rel_error, abs_error, max_dv):
    """The `physical` thruster's delivered change on axis `a` for the commanded change: nothing below the
    minimum impulse bit, else the command clipped to +-`max_dv` with its relative and absolute errors."""
    if not np.abs(dv_cmd) >= min_impulse:
        return 0.0
    clipped = min(max(dv_cmd, -max_dv), max_dv)
    return clipped * (1.0 + rel_error * symmetric(key, step, a)) + abs_error * symmetric(key, step, 3 + a)
