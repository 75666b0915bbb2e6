"""The 6-state linear Kalman filter on the Clohessy-Wiltshire model (position and velocity, LVLH).

State ``[x, y, z, vx, vy, vz]`` (m, m/s) per trial, covariance (n_trials, 6, 6) in
m^2, m^2/s and m^2/s^2. The filter lives inside navigation's memory: the
navigator propagates the mean every step with the CW transition (as it does
for every estimator) and calls `CWKalman.predict` for the covariance, adds each
burn the IMU reports to the velocity and calls `CWKalman.burn` for the
uncertainty that report carries, and feeds each measurement batch to
`CWKalman.update`.

Every kernel here is elementwise arithmetic over the trial axis with sums over
the fixed 6-long state axis written out in a fixed order (no BLAS, no einsum),
so a trial's bits do not depend on the batch it is in (`proxops._rows`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from proxops.cw import stm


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
        x, v, p, started = mem["x_m"], mem["v_mps"], mem["cov_rv"], mem["started"]
        for part in getattr(meas, "parts", ()) or (meas,):
            x, v, p, started = fuse_position(x, v, p, started, part.r_lvlh_m, part.sigma_m, part.valid,
                                             getattr(part, "sigma_rel", None))
        return {**mem, "x_m": x, "v_mps": v, "cov_rv": p, "started": started}

    # ---- navigation hooks
    def predict(self, mem: dict) -> dict:
        """Propagate the covariance over one step (the navigator propagates the mean)."""
        return {**mem, "cov_rv": propagate_cov(mem["cov_rv"], self.phi)}

    def burn(self, mem: dict, dv_reported_lvlh_mps: np.ndarray) -> dict:
        """Add the velocity variance of a reported burn (the navigator adds the burn to the velocity)."""
        q = self.burn_variance(dv_reported_lvlh_mps)
        p = mem["cov_rv"].copy()
        for a in range(3):
            p[:, 3 + a, 3 + a] += q[:, a]
        return {**mem, "cov_rv": p}

    def burn_variance(self, dv_reported_lvlh_mps: np.ndarray) -> np.ndarray:
        """Variance (n, 3) m^2/s^2 of the velocity error each axis of a reported burn carries (class docstring)."""
        dv = np.asarray(dv_reported_lvlh_mps, np.float64)
        if dv.ndim != 2 or dv.shape[1] != 3:
            raise ValueError(f"dv_reported_lvlh_mps must have shape (n_trials, 3), got {dv.shape}")
        b = np.abs(dv)
        peak = np.maximum(np.maximum(b[:, 0], b[:, 1]), b[:, 2])
        tau = (peak / self.thrust_accel_mps2 if self.thrust_accel_mps2 > 0 else np.zeros_like(peak))[:, None]
        scale = dv * self.scale_error
        bias = tau * self.bias_mps2
        return scale * scale + (bias * bias + (self.vrw_mps_per_sqrt_s**2) * tau)


def propagate_cov(p: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """``Phi P Phi^T`` for a batch (n, 6, 6) and one transition (6, 6), symmetrised; deterministic per trial."""
    fp = phi[None, :, 0, None] * p[:, None, 0, :]
    for j in range(1, 6):
        fp = fp + phi[None, :, j, None] * p[:, None, j, :]
    out = fp[:, :, 0, None] * phi[None, None, :, 0]
    for k in range(1, 6):
        out = out + fp[:, :, k, None] * phi[None, None, :, k]
    return 0.5 * (out + out.transpose(0, 2, 1))


def fuse_position(x_m, v_mps, p, started, z_m, sigma_m, valid, sigma_rel=None):
    """One position measurement part fused into the state; returns ``(x_m, v_mps, cov_rv, started)``.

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
    first = valid & ~started
    upd = valid & started
    r_m2 = np.where(valid[:, None], sigma_m, 0.0) ** 2
    if sigma_rel is not None:
        rel = np.where(valid[:, None], sigma_rel, 0.0)
        z = np.where(valid[:, None], z_m, 0.0)
        x_pred = np.where(upd[:, None], x_m, z)  # the first fix: no prediction, the stated variance
        r_m2 = np.maximum(r_m2 - (rel * z) ** 2, 0.0) + (rel * x_pred) ** 2
    if first.any():  # the first fix is the position and its variance (see `CWKalman`)
        x_m = np.where(first[:, None], z_m, x_m)
        reset = p.copy()
        reset[:, :3, :] = 0.0
        reset[:, :, :3] = 0.0
        for a in range(3):
            reset[:, a, a] = r_m2[:, a]
        p = np.where(first[:, None, None], reset, p)
    if upd.any():
        z = np.where(upd[:, None], z_m, x_m)  # NaN-free where nothing is fused
        for a in range(3):
            x_m, v_mps, p = _scalar_update(x_m, v_mps, p, a, z[:, a], r_m2[:, a], upd)
    return x_m, v_mps, p, started | valid


def _scalar_update(x_m, v_mps, p, axis, z, r_m2, upd):
    """Kalman update with one position component ``z = x[axis] + noise(r_m2)``, Joseph form.

    With ``c = P[:, axis]`` (the covariance column), ``s = c[axis] + r`` and gain ``k = c / s``:
    ``x += k (z - x[axis])`` and ``P <- (I - k h) P (I - k h)^T + k r k^T = P - k c^T - c k^T + s k k^T``,
    written with exactly symmetric terms so ``P`` stays exactly symmetric. A trial with
    ``s = 0`` (an exact sensor on an exact estimate) keeps its state.
    """
    c = p[:, :, axis]
    s = c[:, axis] + r_m2
    ok = upd & (s > 0.0)
    k = c / np.where(ok, s, 1.0)[:, None]
    k = np.where(ok[:, None], k, 0.0)
    innov = np.where(ok, z - x_m[:, axis], 0.0)[:, None]
    x_new = np.where(ok[:, None], x_m + k[:, :3] * innov, x_m)
    v_new = np.where(ok[:, None], v_mps + k[:, 3:] * innov, v_mps)
    kc = k[:, :, None] * c[:, None, :]
    kk = k[:, :, None] * k[:, None, :]
    p_new = (p - (kc + kc.transpose(0, 2, 1))) + s[:, None, None] * kk
    return x_new, v_new, np.where(ok[:, None, None], p_new, p)
