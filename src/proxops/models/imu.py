"""The MEMS IMU's report of one trial's burn (`proxops.truth.imu.MemsIMU` states the model)."""

import numpy as np

from proxops.models.draws import symmetric

KERNELS = ("burn_time", "mems_axis")
"""The functions compiled code may call (`proxops.models.register`)."""

SQRT3 = 1.7320508075688772
"""sqrt(3): the velocity random walk's uniform draws on [-sqrt 3, sqrt 3] have unit variance."""


def burn_time(dv0, dv1, dv2, thrust_accel):
    """The thrust arc of a burn, s: its largest axis over the thrusters' acceleration (0: no burn)."""
    return max(max(np.abs(dv0), np.abs(dv1)), np.abs(dv2)) / thrust_accel


def mems_axis(dv, tau, scale, bias, key, step, a, vrw):
    """Axis `a` of the reported change for the delivered `dv` of a burn lasting `tau`: the trial's scale
    factor and bias, and the velocity random walk `vrw` (m/s/sqrt s) over the arc (draw `a` of the step)."""
    return (dv * (1.0 + scale) + bias * tau) + ((SQRT3 * vrw) * np.sqrt(tau)) * symmetric(key, step, a)
