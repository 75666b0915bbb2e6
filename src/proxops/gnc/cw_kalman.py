"""The 6-state linear Kalman filter on the Clohessy-Wiltshire model (position and velocity, LVLH).

State ``[x, y, z, vx, vy, vz]`` (m, m/s) per trial, covariance (n_trials, 6, 6) in
m^2, m^2/s and m^2/s^2. The filter lives inside navigation's memory: the
navigator propagates the mean every step with the CW transition (as it does
for every estimator) and calls `CWKalman.predict` for the covariance, adds each
burn the IMU reports to the velocity and calls `CWKalman.burn` for the
uncertainty that report carries, and feeds each measurement batch to
`CWKalman.update`.

The arithmetic is one trial's, written once in `proxops.models.kalman` (sums over the
6-long state axis in a fixed order, no BLAS), so a trial's bits do not depend on the
batch or the route it runs in.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from proxops._jit import compiled, loop, select
from proxops._rows import COLUMNS_FROM
from proxops.cw import stm
from proxops.models import batch, kalman
from proxops.models.estimators import CW_KALMAN


@dataclass(frozen=True)
class CWKalman:
    """Linear Kalman filter of position and velocity with the exact CW transition.

    Model
    -----
    *Prediction.* The truth moves by the CW transition ``Phi(dt)`` (`proxops.cw.stm`),
    the same closed form the filter predicts with, so a coast adds no process noise:
    ``x <- Phi x``, ``P <- Phi P Phi^T``.

    *Burns.* Navigation applies the velocity change the IMU reports,
    ``dv_rep = dv (1 + s) + b tau + vrw sqrt(tau) w`` per axis (`proxops.truth.imu.MemsIMU`),
    where ``dv`` is what the thrusters delivered, ``tau = max_axis |dv| / a_thrust``
    the burn's duration, ``s ~ N(0, sigma_s^2)`` the scale-factor error, ``b ~ N(0, sigma_b^2)``
    the bias and ``w`` unit-variance white noise. The velocity error the report adds
    is ``dv_rep - dv = dv s + b tau + vrw sqrt(tau) w``; its variance per axis, with
    ``dv`` and ``tau`` taken from the report (first order in the IMU errors), is:

        q_axis = (dv_axis sigma_s)^2 + (tau sigma_b)^2 + vrw^2 tau

    added to that axis's velocity variance (``P_vv``), the axes independent. The
    thrusters' own errors (magnitude and additive, `PhysicalThruster`) add nothing
    here: they make the delivered ``dv`` differ from the command, but the IMU
    measures the delivered change and navigation never uses the command. The scale
    factor and bias are constant over a trial, so their errors repeat from burn to
    burn; the filter treats each burn's share as independent (a 6-state filter has
    no room for them), which is good to the extent the velocity random walk
    dominates (it does for the defaults: a 1 in/s burn lasts 0.5 s, giving 9.4e-5
    m/s of random walk against 2.5e-5 m/s of scale and 1.5e-5 m/s of bias error).
    A perfect IMU (``vrw = sigma_b = sigma_s = 0``) adds nothing.

    *Measurements.* Each part of a measurement batch updates the position with its
    own stated variance, ``R = diag(sigma_m^2)`` (`MeasurementBatch.sigma_m`), one
    axis at a time (sequential scalar updates are exact for a diagonal R and need
    no matrix inverse), in Joseph form so the covariance stays symmetric and
    positive semi-definite. A part that dropped out updates nothing.

    *Start.* Navigation knows the deployment velocity exactly and is told the
    deployment position only to dead-reckon until the first fix (`Navigator`), so
    the covariance starts at zero and grows with each burn; the first valid fix of
    a trial replaces the position by the measurement, its variance by the
    measurement's own, and zeroes the position-velocity correlation (the
    measurement is independent of the velocity error); the velocity block is kept.

    Attributes
    ----------
    n_radps : float
        Mean motion of the CW model, rad/s.
    dt_s : float
        The navigator's propagation step, s.
    vrw_mps_per_sqrt_s, bias_mps2, scale_error, thrust_accel_mps2 : float
        The IMU model the filter assumes (the profile's nominal `MemsIMU` values;
        zero for a perfect IMU).
    """

    n_radps: float
    dt_s: float
    vrw_mps_per_sqrt_s: float = 0.0
    bias_mps2: float = 0.0
    scale_error: float = 0.0
    thrust_accel_mps2: float = 0.0
    name: str = "cw-kalman"
    """The estimator's name (`--filter cw-kalman`)."""

    @classmethod
    def for_profile(cls, profile) -> CWKalman:
        """The filter for a `proxops.profiles.Profile`: its orbit, time step and IMU model."""
        if profile.frozen_velocity:
            raise ValueError(
                "the cw-kalman filter needs navigation that propagates with the CW transition; the "
                f"{profile.name} profile does not propagate velocity between burns (use the physical profile)")
        imu = profile.imu
        return cls(
            n_radps=float(profile.n_radps),
            dt_s=float(profile.dt_s),
            vrw_mps_per_sqrt_s=float(getattr(imu, "vrw_mps_per_sqrt_s", 0.0)),
            bias_mps2=float(getattr(imu, "bias_mps2", 0.0)),
            scale_error=float(getattr(imu, "scale_error", 0.0)),
            thrust_accel_mps2=float(getattr(imu, "thrust_accel_mps2", 0.0)),
        )

    @cached_property
    def phi(self) -> np.ndarray:
        """The CW transition over one step, (6, 6)."""
        return stm(self.n_radps, self.dt_s)

    def fused_part(self) -> tuple[int, tuple]:
        """This filter on the fused route (`proxops._fused`): `proxops.models.estimators.Estimator`'s kind and
        settings (it weighs every fix by its stated sigma; its IMU model, `burn_settings`)."""
        return CW_KALMAN, (0.0, 0.0, 0.0, True, *self.burn_settings)

    # ---- the estimator protocol
    def init_memory(self, n_trials: int) -> dict[str, np.ndarray]:
        """``x_m`` (n, 3) NaN until the first fix, ``started`` (n,), ``cov_rv`` (n, 6, 6) zeros.

        Navigation adds ``v_mps`` (the velocity half of the state) and ``prior_m``.
        """
        return {
            "x_m": np.full((n_trials, 3), np.nan),
            "started": np.zeros(n_trials, bool),
            "cov_rv": np.zeros((n_trials, 6, 6)),
        }

    def update(self, mem: dict, meas) -> dict:
        """Fuse one measurement batch (every part of a fused batch in turn); returns the new memory."""
        parts = [(part.r_lvlh_m, part.sigma_m, part.valid, getattr(part, "sigma_rel", None))
                 for part in getattr(meas, "parts", ()) or (meas,)]
        x, v, p, started = fuse_parts(mem["x_m"], mem["v_mps"], mem["cov_rv"], mem["started"], parts)
        return {**mem, "x_m": x, "v_mps": v, "cov_rv": p, "started": started}

    # ---- navigation hooks
    def predict(self, mem: dict) -> dict:
        """Propagate the covariance over one step (the navigator propagates the mean)."""
        return {**mem, "cov_rv": propagate_cov(mem["cov_rv"], self.phi)}

    def burn(self, mem: dict, dv_reported_lvlh_mps: np.ndarray) -> dict:
        """Add the velocity variance of a reported burn (the navigator adds the burn to the velocity)."""
        dv = _checked_dv(dv_reported_lvlh_mps)
        p = np.array(mem["cov_rv"], np.float64, order="C", copy=True)
        _burn(p, dv, *self.burn_settings)
        return {**mem, "cov_rv": p}

    @property
    def burn_settings(self) -> tuple[float, float, float, float]:
        """The IMU model as `proxops.models.kalman.cov_burn` takes it: thrust acceleration, scale error, bias,
        the random walk's square."""
        return (float(self.thrust_accel_mps2), float(self.scale_error), float(self.bias_mps2),
                float(self.vrw_mps_per_sqrt_s**2))

    def burn_variance(self, dv_reported_lvlh_mps: np.ndarray) -> np.ndarray:
        """Variance (n, 3) m^2/s^2 of the velocity error each axis of a reported burn carries (class docstring)."""
        dv = _checked_dv(dv_reported_lvlh_mps)
        p = np.zeros((dv.shape[0], 6, 6))
        _burn(p, dv, *self.burn_settings)
        return np.ascontiguousarray(p[:, 3:, 3:].diagonal(axis1=1, axis2=2))


def _checked_dv(dv_reported_lvlh_mps) -> np.ndarray:
    dv = np.ascontiguousarray(dv_reported_lvlh_mps, np.float64)
    if dv.ndim != 2 or dv.shape[1] != 3:
        raise ValueError(f"dv_reported_lvlh_mps must have shape (n_trials, 3), got {dv.shape}")
    return dv


def propagate_cov(p: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """``(Phi P Phi^T + its transpose) / 2`` for a batch (n, 6, 6) and one transition (6, 6)
    (`proxops.models.kalman.cov_predict`); a new array."""
    out = np.array(p, np.float64, order="C", copy=True)
    _predict(out, np.ascontiguousarray(phi, np.float64), np.empty((6, 6)))
    return out


def fuse_position(x_m, v_mps, p, started, z_m, sigma_m, valid, sigma_rel=None):
    """One position measurement part fused into the state (`proxops.models.kalman.fuse`); returns new
    ``(x_m, v_mps, cov_rv, started)``.

    The measurement variance is the stated one, ``sigma_m^2``, except that a part
    proportional to the position (`MeasurementBatch.sigma_rel`) is evaluated at the
    filter's predicted position rather than the measured one:
    ``R = (sigma_m^2 - (sigma_rel z)^2) + (sigma_rel x_pred)^2``. Evaluated at the
    measurement, it is larger exactly when the reading errs outward, so the filter
    would weigh outward errors less than inward ones and its estimate would creep
    toward the origin (with the laser's 10 % step, by about 2/3 % of the range,
    several standard deviations after a few hundred fixes); the prediction does
    not depend on this fix's noise. The first fix has no prediction and uses the
    stated variance.

    Parameters
    ----------
    x_m, v_mps : (n, 3) position (NaN before the first fix) and velocity, m and m/s.
    p : (n, 6, 6) covariance of ``[x_m, v_mps]``.
    started : (n,) bool, a fix has arrived before.
    z_m, sigma_m : (n, 3) the measured position and its stated 1-sigma per axis, m (NaN where invalid).
    valid : (n,) bool.
    sigma_rel : (n, 3) or None, the relative part of the stated sigma.
    """
    return fuse_parts(x_m, v_mps, p, started, ((z_m, sigma_m, valid, sigma_rel),))


def fuse_parts(x_m, v_mps, p, started, parts):
    """`fuse_position` of each ``(z_m, sigma_m, valid, sigma_rel)`` of `parts` in turn, in one kernel call."""
    n = np.shape(x_m)[0]
    x, v = np.array(x_m, np.float64, copy=True), np.array(v_mps, np.float64, copy=True)
    cov, s = np.array(p, np.float64, order="C", copy=True), np.array(started, np.bool_, copy=True)
    z = np.stack([np.broadcast_to(part[0], (n, 3)) for part in parts]).astype(np.float64)
    sigma = np.stack([np.broadcast_to(part[1], (n, 3)) for part in parts]).astype(np.float64)
    rel = np.stack([np.zeros((n, 3)) if part[3] is None else np.broadcast_to(part[3], (n, 3))
                    for part in parts]).astype(np.float64)
    valid = np.stack([np.broadcast_to(part[2], (n,)) for part in parts]).astype(np.bool_)
    _fuse(x, v, cov, s, z, sigma, rel, valid, np.zeros((3, 6)))
    return x, v, cov, s


def _predict_plain(p, phi, fp):
    """`batch.cw_kalman_predict` as plain Python: on whole columns of the batch from `COLUMNS_FROM` trials
    (`cov_predict` has no branch, so (6, 6, n) stacks broadcast), else trial by trial; the same bits."""
    if p.shape[0] >= COLUMNS_FROM:
        pt = p.transpose(1, 2, 0)  # a view: the columns are written into p
        kalman.cov_predict(phi, pt, np.empty_like(pt))
    else:
        batch.cw_kalman_predict(p, phi, fp)


_predict = select(_predict_plain, lambda: compiled("cw_kalman_predict"), aot=True, eager=True)
_burn = loop("cw_kalman_burn", eager=True)
_fuse = loop("cw_kalman_fuse", eager=True)
