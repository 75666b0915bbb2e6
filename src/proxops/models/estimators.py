"""The position estimators of one trial, one axis at a time (`proxops.gnc.estimators` states them), and the
record that tells a fused trial which estimator runs with which settings."""

from collections import namedtuple

HOLD, RANDOM_WALK, CW_KALMAN = 0, 1, 2
"""`Estimator.kind`: no filter, the per-axis random-walk Kalman filter, the CW Kalman filter (`proxops.models.kalman`)."""

Estimator = namedtuple("Estimator", ("kind", "q_m2", "r_m2", "p0_m2", "reported", "accel", "scale_error", "bias", "vrw2",
                                     "phi", "noise", "q", "cov"))
"""An estimator's settings as compiled code reads them: `kind`; the random-walk filter's ``Q``, ``R``, ``P0`` and
whether it weighs by the stated sigmas (`reported`, always for the CW filter); the CW filter's IMU model
(`kalman.cov_burn`: `accel`, `scale_error`, `bias`, `vrw2`), its one-step transition `phi` (6, 6), whether it adds
the process noise `q` (6, 6) at each step (`noise`: `kalman.cov_add`), and every trial's covariance `cov`
(n, 6, 6; updated in place)."""

KERNELS = ("hold_axis", "random_walk_start", "random_walk_predict", "random_walk_variance", "random_walk_update")
"""The functions compiled code may call (`proxops.models.register`)."""


def hold_axis(x, z, valid):
    """No filter: the latest valid measurement, the previous estimate where it dropped out."""
    return z if valid else x


def random_walk_start(x, p, z, first, p0):
    """The random-walk filter's prior: the first valid measurement `z` with variance `p0` (where `first`)."""
    return (z, p0) if first else (x, p)


def random_walk_predict(p, started, q):
    """The random walk's prediction of a started filter: ``P += Q``."""
    return p + q if started else p


def random_walk_variance(sigma, update, r, reported):
    """The variance of a measurement: the square of its stated `sigma` where the filter weighs by it
    (`reported`; 0 where it does not update), else the filter's fixed `r`."""
    if reported:
        s = sigma if update else 0.0
        return s * s
    return r


def random_walk_update(x, p, z, r, update):
    """The scalar update with a measurement `z` of variance `r` (where `update`): ``K = P / (P + R)``,
    ``x += K (z - x)``, ``P = (1 - K) P``."""
    k = p / (p + r)
    if update:
        return x + k * (z - x), (1.0 - k) * p
    return x, p
