"""The 6-state linear Kalman filter on the Clohessy-Wiltshire model (position and velocity, LVLH).

State ``[x, y, z, vx, vy, vz]`` (m, m/s) per trial, covariance (n_trials, 6, 6) in
m^2, m^2/s and m^2/s^2; with the optional drag bias state, ``[.., bx, by, bz]`` (m/s^2)
and (n_trials, 9, 9). The filter lives inside navigation's memory: the
navigator propagates the mean every step with the CW transition (as it does
for every estimator) and calls `CWKalman.predict` for the covariance (and the bias's
share of the mean), adds each
burn the IMU reports to the velocity and calls `CWKalman.burn` for the
uncertainty that report carries, and feeds each measurement batch to
`CWKalman.update`.

The arithmetic is one trial's, written once in `proxops.models.kalman` (sums over the
state axis in a fixed order, no BLAS), so a trial's bits do not depend on the
batch or the route it runs in.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from proxops._jit import compiled, loop, select
from proxops._rows import COLUMNS_FROM
from proxops.cw import cw_rhs, stm
from proxops.models import batch, kalman
from proxops.models.estimators import CW_KALMAN

DEFAULT_ACCEL_PSD_M2_PER_S3 = 3e-10
"""The white acceleration's power spectral density per axis the filter assumes under truth beyond CW without the
bias state (a profile's `CWKalmanSettings.accel_psd_m2_per_s3` left unset), m^2/s^3 (`CWKalman`'s docstring)."""

DEFAULT_BIASED_ACCEL_PSD_M2_PER_S3 = 0.0
"""The same with the bias state, which takes the unmodelled acceleration (constant, at the paper's ranges)."""

DEFAULT_DRAG_BIAS_SIGMA_MPS2 = 5e-6
"""The prior 1-sigma of the acceleration bias state along-track, m/s^2 (differential drag of craft whose ballistic
coefficients differ by 0.005 m^2/kg at about 280 km; a tenth of it across, `BIAS_PRIOR_SHAPE`)."""


BIAS_PRIOR_SHAPE = (0.1, 1.0, 0.1)
"""The bias's prior 1-sigma per LVLH axis (radial, along-track, cross-track) as fractions of the along-track one:
drag acts against the air's velocity relative to the craft, along-track but for the few percent by which the
co-rotating atmosphere turns it."""


@dataclass(frozen=True)
class CWKalmanSettings:
    """A profile's tuning of the cw-kalman filter (`proxops.params` names each field)."""

    accel_psd_m2_per_s3: float | None = None
    """White acceleration noise per axis, m^2/s^3; None: 0 under the CW truth (its model is exact),
    `DEFAULT_ACCEL_PSD_M2_PER_S3` under the others (`DEFAULT_BIASED_ACCEL_PSD_M2_PER_S3` with the bias)."""
    drag_bias: bool = False
    """Estimate a constant acceleration bias (differential drag) as three more states."""
    drag_bias_sigma_mps2: float = DEFAULT_DRAG_BIAS_SIGMA_MPS2
    """The bias's prior 1-sigma along-track (`BIAS_PRIOR_SHAPE` across)."""

    def accel_psd(self, truth_model: str) -> float:
        """The process noise the filter runs with under `truth_model`."""
        if self.accel_psd_m2_per_s3 is not None:
            return float(self.accel_psd_m2_per_s3)
        if truth_model == "cw":
            return 0.0
        return DEFAULT_BIASED_ACCEL_PSD_M2_PER_S3 if self.drag_bias else DEFAULT_ACCEL_PSD_M2_PER_S3


@dataclass(frozen=True)
class CWKalman:
    """Linear Kalman filter of position and velocity with the exact CW transition.

    Model
    -----
    *Prediction.* Under the CW truth the state moves by the CW transition ``Phi(dt)``
    (`proxops.cw.stm`), the same closed form the filter predicts with, so a coast adds no
    process noise by default: ``x <- Phi x``, ``P <- Phi P Phi^T``. Truth beyond CW (two-body,
    J2, an eccentric target, drag) adds accelerations the CW model lacks; the filter takes
    them as white acceleration noise of power spectral density ``q`` per axis
    (`accel_psd_m2_per_s3`, m^2/s^3), ``P <- Phi P Phi^T + Q`` with the exact discretisation
    ``Q = int_0^dt Phi(s) B q B^T Phi(s)^T ds`` (``B = [0; I]``: the noise drives the
    velocity; Van Loan's matrix exponential): a velocity random walk of ``sqrt(q t)`` over a
    coast of ``t``. The default under truth beyond CW, ``q = 3e-10 m^2/s^3``, is 0.11 mm/s over
    40 s, about what differential drag of 3.6e-6 m/s^2 (a 289 km orbit, ballistic coefficients
    0.015 and 0.01 m^2/kg) gives over the same time (0.14 mm/s). A constant acceleration is not
    white noise: with that drag the filter is then conservative (mean NEES 3.7-5.7 of 6 over
    an approach from the paper's grid), where zero noise makes it overconfident (NEES over
    100 after five minutes).

    *Drag bias* (`drag_bias`). Differential drag is nearly constant in LVLH over an
    approach; with the bias on, the state gains a constant acceleration ``b`` (3 more
    states, a zero-mean prior, its along-track 1-sigma `drag_bias_sigma_mps2`). The transition becomes
    ``[[Phi, Gamma], [0, I]]`` with ``Gamma = int_0^dt Phi(s) B ds``; the navigator
    propagates the mean of ``[x, v]`` with ``Phi`` and `predict` adds ``Gamma b``
    (`proxops.models.kalman.bias_drift`); the fixes update ``b`` through its correlation
    with the position. Drag acts against the air's velocity relative to the craft, along-track
    but for the few percent by which the co-rotating atmosphere turns it, so the prior's
    1-sigma across is a tenth of the along-track one (`BIAS_PRIOR_SHAPE`). With the bias the
    default white noise is none, and the filter is consistent over whole approaches from the
    paper's grid under J2 and drag (`tests/test_cw_kalman_truth.py`); from farther out, where
    J2 and the orbit's curvature add accelerations that change along the path, give it some.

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
    positive semi-definite. A part whose errors are independent along directions of its own
    (`MeasurementBatch.axes_lvlh`: the lidar's line of sight and the two across it) updates
    along those directions instead, one scalar update each, which is exact for its full
    covariance (`proxops.models.kalman.fuse_directions`). A part that dropped out updates nothing.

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
    accel_psd_m2_per_s3 : float
        The white acceleration's power spectral density per axis (0: none).
    drag_bias : bool
        Estimate a constant acceleration bias too (9 states).
    drag_bias_sigma_mps2 : float
        The bias's prior 1-sigma along-track (`BIAS_PRIOR_SHAPE` across).
    """

    n_radps: float
    dt_s: float
    vrw_mps_per_sqrt_s: float = 0.0
    bias_mps2: float = 0.0
    scale_error: float = 0.0
    thrust_accel_mps2: float = 0.0
    accel_psd_m2_per_s3: float = 0.0
    drag_bias: bool = False
    drag_bias_sigma_mps2: float = DEFAULT_DRAG_BIAS_SIGMA_MPS2
    name: str = "cw-kalman"
    """The estimator's name (`--filter cw-kalman`)."""

    @classmethod
    def for_profile(cls, profile) -> CWKalman:
        """The filter for a `proxops.profiles.Profile`: its orbit, time step and IMU model."""
        if profile.frozen_velocity:
            raise ValueError(
                "the cw-kalman filter needs navigation that propagates with the CW transition; the "
                f"{profile.name} profile does not propagate velocity between burns (use the physical profile)")
        imu, tuning = profile.imu, profile.cw_kalman
        return cls(
            n_radps=float(profile.n_radps),
            dt_s=float(profile.dt_s),
            vrw_mps_per_sqrt_s=float(getattr(imu, "vrw_mps_per_sqrt_s", 0.0)),
            bias_mps2=float(getattr(imu, "bias_mps2", 0.0)),
            scale_error=float(getattr(imu, "scale_error", 0.0)),
            thrust_accel_mps2=float(getattr(imu, "thrust_accel_mps2", 0.0)),
            accel_psd_m2_per_s3=tuning.accel_psd(profile.truth.model),
            drag_bias=bool(tuning.drag_bias),
            drag_bias_sigma_mps2=float(tuning.drag_bias_sigma_mps2),
        )

    @property
    def n_states(self) -> int:
        """6 (position, velocity), or 9 with the bias."""
        return 9 if self.drag_bias else 6

    @cached_property
    def _discrete(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The augmented transition's bias block ``Gamma`` (6, 3) and the process noise ``Q`` (m, m) over one step
        (Van Loan: the exponential of ``[[-A, G q G^T], [0, A^T]] dt``); the transition itself (m, m), its (6, 6)
        block the closed-form `stm`."""
        m = self.n_states
        a = np.zeros((m, m))
        a[:6, :6] = cw_rhs(self.n_radps, np.eye(6)).T  # column j: the CW derivative of the unit state j
        a[3:6, 6:] = np.eye(3)[:, : m - 6]  # the bias drives the velocity
        g = np.zeros((m, 3))
        g[3:6] = np.eye(3)
        vl = np.zeros((2 * m, 2 * m))
        vl[:m, :m], vl[:m, m:], vl[m:, m:] = -a, self.accel_psd_m2_per_s3 * (g @ g.T), a.T
        from scipy.linalg import expm  # (here: scipy stays out of the start-up)

        e = expm(vl * self.dt_s)
        phi_m = e[m:, m:].T
        q = phi_m @ e[:m, m:]
        phi = np.eye(m)
        phi[:6, :6] = stm(self.n_radps, self.dt_s)
        phi[:6, 6:] = phi_m[:6, 6:]
        return np.ascontiguousarray(phi[:6, 6:]), np.ascontiguousarray(0.5 * (q + q.T)), phi

    @cached_property
    def phi(self) -> np.ndarray:
        """The filter's transition over one step, (m, m): the CW transition (6, 6), augmented by the bias."""
        return stm(self.n_radps, self.dt_s) if not self.drag_bias else self._discrete[2]

    @property
    def q(self) -> np.ndarray:
        """The process noise over one step, (m, m) (zeros without the white acceleration)."""
        return self._discrete[1]

    @property
    def gamma(self) -> np.ndarray:
        """The bias's share of one step's transition of ``[x, v]``, (6, 3); (6, 0) without the bias."""
        return self._discrete[0]

    def fused_part(self) -> tuple[int, tuple] | None:
        """This filter on the fused route (`proxops._fused`): `proxops.models.estimators.Estimator`'s kind and
        settings (it weighs every fix by its stated sigma; its IMU model, `burn_settings`; that route adds the
        process noise `q` at each step where `accel_psd_m2_per_s3` is not 0). None with the bias state, which that
        route does not run (the per-step route does)."""
        if self.drag_bias:
            return None
        return CW_KALMAN, (0.0, 0.0, 0.0, True, *self.burn_settings)

    # ---- the estimator protocol
    def init_memory(self, n_trials: int) -> dict[str, np.ndarray]:
        """``x_m`` (n, 3) NaN until the first fix, ``started`` (n,), ``cov_rv`` (n, m, m) zeros (the bias's block
        its prior variance); with the bias, ``bias_mps2`` (n, 3) zeros.

        Navigation adds ``v_mps`` (the velocity of the state) and ``prior_m``.
        """
        m = self.n_states
        cov = np.zeros((n_trials, m, m))
        mem = {"x_m": np.full((n_trials, 3), np.nan), "started": np.zeros(n_trials, bool), "cov_rv": cov}
        if self.drag_bias:
            cov[:, 6:, 6:] = np.diag(np.square(self.drag_bias_sigma_mps2 * np.array(BIAS_PRIOR_SHAPE)))
            mem["bias_mps2"] = np.zeros((n_trials, 3))
        return mem

    def update(self, mem: dict, meas) -> dict:
        """Fuse one measurement batch (every part of a fused batch in turn); returns the new memory. A part with
        error directions of its own (`MeasurementBatch.axes_lvlh`, the lidar's) is fused with its full
        covariance (`fuse_directions`)."""
        batches = getattr(meas, "parts", ()) or (meas,)
        state = mem["x_m"], self._rest(mem), mem["cov_rv"], mem["started"]
        if all(getattr(b, "axes_lvlh", None) is None for b in batches):
            state = fuse_parts(*state, [_part(b) for b in batches])
        else:  # part by part, in order (each trial's arithmetic is the same as in one call)
            for b in batches:
                state = fuse_parts(*state, [_part(b)]) if getattr(b, "axes_lvlh", None) is None else \
                    fuse_directions(*state, b.r_lvlh_m, b.axes_lvlh, b.sigma_axes_m, b.valid)
        x, v, p, started = state
        return {**mem, "x_m": x, "cov_rv": p, "started": started, **self._split(v)}

    def _rest(self, mem: dict) -> np.ndarray:
        """The state after the position, (n, 3) or (n, 6): the velocity (and the bias)."""
        return np.hstack((mem["v_mps"], mem["bias_mps2"])) if self.drag_bias else mem["v_mps"]

    def _split(self, rest: np.ndarray) -> dict:
        if not self.drag_bias:
            return {"v_mps": rest}
        return {"v_mps": np.ascontiguousarray(rest[:, :3]), "bias_mps2": np.ascontiguousarray(rest[:, 3:])}

    # ---- navigation hooks
    def predict(self, mem: dict) -> dict:
        """Propagate the covariance over one step, with the process noise (the navigator propagates the mean of
        ``[x, v]`` with the CW transition; with the bias, the bias's share is added here)."""
        noise = self.accel_psd_m2_per_s3 > 0.0
        if not self.drag_bias:
            return {**mem, "cov_rv": propagate_cov(mem["cov_rv"], self.phi, self.q if noise else None)}
        p = np.array(mem["cov_rv"], np.float64, order="C", copy=True)
        x, rest = np.array(mem["x_m"], np.float64, copy=True), self._rest(mem)
        m = self.n_states
        _predict(p, self.phi, np.empty((m, m)), self.q, noise, self.gamma, x, rest)
        return {**mem, "x_m": x, "cov_rv": p, **self._split(rest)}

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


def _part(b) -> tuple:
    """A measurement batch as `fuse_parts` takes it."""
    return b.r_lvlh_m, b.sigma_m, b.valid, getattr(b, "sigma_rel", None)


def _checked_dv(dv_reported_lvlh_mps) -> np.ndarray:
    dv = np.ascontiguousarray(dv_reported_lvlh_mps, np.float64)
    if dv.ndim != 2 or dv.shape[1] != 3:
        raise ValueError(f"dv_reported_lvlh_mps must have shape (n_trials, 3), got {dv.shape}")
    return dv


_NO_BIAS = np.zeros((6, 0))
_NO_STATE = np.zeros((0, 3))


def propagate_cov(p: np.ndarray, phi: np.ndarray, q: np.ndarray | None = None) -> np.ndarray:
    """``(Phi P Phi^T + its transpose) / 2`` (``+ Q`` where `q` is given) for a batch (n, m, m) and one
    transition (m, m) (`proxops.models.kalman.cov_predict`, `cov_add`); a new array."""
    out = np.array(p, np.float64, order="C", copy=True)
    m = out.shape[1]
    noise = np.zeros((m, m)) if q is None else np.ascontiguousarray(q, np.float64)
    _predict(out, np.ascontiguousarray(phi, np.float64), np.empty((m, m)), noise, q is not None, _NO_BIAS, _NO_STATE,
             _NO_STATE)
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
    _fuse(x, v, cov, s, z, sigma, rel, valid, np.zeros((3, cov.shape[1])))
    return x, v, cov, s


def fuse_directions(x_m, v_mps, p, started, z_m, axes_lvlh, sigma_axes_m, valid):
    """One position fix whose errors are independent along its own directions fused into the state
    (`proxops.models.kalman.fuse_directions`); returns new ``(x_m, v_mps, cov_rv, started)``.

    Parameters
    ----------
    x_m, v_mps, p, started : as `fuse_position`.
    z_m : (n, 3) the measured position, m (NaN where invalid).
    axes_lvlh : (n, 3, 3) row k the fix's error direction k, LVLH unit vectors.
    sigma_axes_m : (n, 3) the 1-sigma along each direction, m.
    valid : (n,) bool.
    """
    n = np.shape(x_m)[0]
    x, v = np.array(x_m, np.float64, copy=True), np.array(v_mps, np.float64, copy=True)
    cov, s = np.array(p, np.float64, order="C", copy=True), np.array(started, np.bool_, copy=True)
    _fuse_directions(x, v, cov, s, np.ascontiguousarray(np.broadcast_to(z_m, (n, 3)), np.float64),
                     np.ascontiguousarray(np.broadcast_to(axes_lvlh, (n, 3, 3)), np.float64),
                     np.ascontiguousarray(np.broadcast_to(sigma_axes_m, (n, 3)), np.float64),
                     np.ascontiguousarray(np.broadcast_to(valid, (n,)), np.bool_), np.zeros((3, cov.shape[1])))
    return x, v, cov, s


def _predict_plain(p, phi, fp, q, noise, gamma, x, v):
    """`batch.cw_kalman_predict` as plain Python: on whole columns of the batch from `COLUMNS_FROM` trials
    (`cov_predict`, `cov_add` and `bias_drift` have no branch, so (m, m, n) stacks broadcast), else trial by
    trial; the same bits."""
    if p.shape[0] >= COLUMNS_FROM:
        if gamma.shape[1] > 0:
            kalman.bias_drift(gamma, x.T, v.T)  # views: the columns are written into x and v
        pt = p.transpose(1, 2, 0)  # a view: the columns are written into p
        kalman.cov_predict(phi, pt, np.empty_like(pt))
        if noise:
            kalman.cov_add(pt, q)
    else:
        batch.cw_kalman_predict(p, phi, fp, q, noise, gamma, x, v)


_predict = select(_predict_plain, lambda: compiled("cw_kalman_predict"), aot=True, eager=True)
_burn = loop("cw_kalman_burn", eager=True)
_fuse = loop("cw_kalman_fuse", eager=True)
_fuse_directions = loop("cw_kalman_fuse_directions", eager=True)
