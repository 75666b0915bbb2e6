"""Navigation: turns measurement batches and reported burns into the `NavState` controllers see."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from proxops._jit import loop
from proxops._rows import cw6
from proxops.cw import stm
from proxops.gnc.records import NavState


@dataclass(frozen=True)
class VelocityCheck:
    """How far the IMU's dead-reckoned velocity is off, per axis, as successive fixes show it.

    Between two valid fixes the last fix is dead-reckoned with the navigator's velocity
    (``fix_dr_m``); at the next, ``(z - fix_dr) / elapsed`` measures the velocity error with
    the running mean square of the innovations as its variance (``(s_prev^2 + s^2) / elapsed^2``
    from the sensors' stated sigmas before the first innovation). A per-axis
    scalar Kalman filter with a random-walk model (``q_m2ps3`` per second, of the order of a MEMS
    IMU's velocity random walk and bias) averages those into ``v_err_mps`` (held between fixes: over a
    blind spell of tens of seconds the CW coupling changes it by a few per cent). Navigation moves a blind
    trial's position with it, and takes it into the dead-reckoned velocity when the trial goes blind
    (`Navigator.sense`); while the trial sees, the velocity controllers see stays the IMU's.

    Attributes
    ----------
    q_m2ps3 : float
        Growth of the velocity error's variance per second, (m/s)^2/s (a tuning value: a random walk
        of 6.3 um/s per root second).
    p0_m2ps2 : float
        Initial variance of the velocity error, (m/s)^2.
    """

    q_m2ps3: float = 4e-11
    p0_m2ps2: float = (1e-3) ** 2
    q_burn_mps: float = (0.008 / 60.0) ** 2 / 0.05
    """Growth of the velocity error's variance per m/s of a reported burn's largest axis, (m/s)^2 per m/s:
    a MEMS IMU's velocity random walk (0.008 m/s/sqrt(h)) over the thrust arc of a 0.05 m/s^2 thruster
    (the `physical` profile's `MemsIMU`), so the check follows the errors burns add instead of lagging them."""
    innovation_gain: float = 0.05
    """Weight of each new squared innovation in their running mean (``v_err_s2``), the measurement variance."""

    def init_memory(self, n: int) -> dict[str, np.ndarray]:
        return {
            "fix_dr_m": np.full((n, 3), np.nan), "fix_sigma_m": np.zeros((n, 3)), "fix_age": np.zeros(n, np.int64),
            "v_err_mps": np.zeros((n, 3)), "v_err_p": np.full((n, 3), self.p0_m2ps2), "v_err_s2": np.zeros((n, 3)),
        }

    def update(self, mem: dict, meas, dt_s: float) -> dict:
        """Every trial's fix (`proxops.models.navigation.check_fix_axis`); returns the new memory."""
        # The variance of the velocity a fix shows: what the innovations show (their running mean square, from
        # the first one on), the stated sigmas only until there is one. A fix-to-fix difference sees the
        # pipeline's jitter, not the slowly varying part of its error that the stated sigma also covers: at the
        # camera's last 40 cm it states 0.14-0.33 mm laterally where the jitter is about 0.01 mm, and a check
        # weighing by that lags the errors the braking burns there add by tens of seconds (up to 0.07 mm/s off
        # as the camera goes blind). A pipeline whose errors exceed its stated sigma, such as solvePnP, is not
        # believed blindly either.
        valid = np.ascontiguousarray(meas.valid, np.bool_)
        if not valid.any():
            return mem
        new = {key: np.array(mem[key], copy=True) for key in
               ("fix_dr_m", "fix_age", "fix_sigma_m", "v_err_mps", "v_err_p", "v_err_s2")}
        _check_fix(valid, new["fix_dr_m"], new["fix_age"], np.ascontiguousarray(meas.r_lvlh_m, np.float64),
                   np.ascontiguousarray(meas.sigma_m, np.float64), new["fix_sigma_m"], new["v_err_mps"], new["v_err_p"],
                   new["v_err_s2"], float(dt_s), float(self.innovation_gain))
        return {**mem, **new}

    def burn(self, mem: dict, dv_reported_lvlh_mps: np.ndarray) -> dict:
        """A reported burn: the velocity error's variance grows by the IMU's random walk over its arc."""
        arc = np.abs(dv_reported_lvlh_mps).max(axis=1, keepdims=True)
        return {**mem, "v_err_p": mem["v_err_p"] + self.q_burn_mps * arc}

    def propagate(self, mem: dict, phi_t: np.ndarray, dt_s: float) -> dict:
        """One dt: the last fix dead-reckoned with the navigator's velocity; the error's variance grows
        (`proxops.models.navigation.check_propagate`)."""
        fix, age, p = (np.array(mem[key], copy=True) for key in ("fix_dr_m", "fix_age", "v_err_p"))
        _check_propagate(fix, np.ascontiguousarray(mem["v_mps"], np.float64), age, p, phi_t,
                         float(self.q_m2ps3 * dt_s))
        return {**mem, "fix_dr_m": fix, "fix_age": age, "v_err_p": p}


_check_fix = loop("velocity_check_fix")
_check_propagate = loop("velocity_check_propagate")
_blind_position = loop("blind_position")

_DEFAULT_CHECK = VelocityCheck()


class Navigator:
    """Position from the estimator; velocity by dead reckoning with the CW model.

    Velocity: the known initial velocity, plus each burn's delta-v as the IMU
    reports it, propagated each step with the CW transition from the current
    position estimate. Controllers that ignore dynamics (reactive) still get a
    velocity, as an IMU-aided navigation system would give them. Between
    measurements (and through dropouts) the position estimate is predicted with
    the same transition, so a controller never plans from a stale fix
    (`physical` profile). The `paper` profile holds the estimate between
    measurements, as the authors' code did, except while the sensor is blind:
    a trial whose latest measurement dropped out coasts (`coast`), its position
    dead-reckoned each step with the profile's own motion model, so a
    controller that cannot see does not steer by a fix that grows stale
    (near the port the camera is blind for the last ~17 cm). In the
    `physical` profile a blind trial dead-reckons its position with the IMU's
    velocity corrected by the velocity error its fixes have shown
    (`VelocityCheck`): the IMU's integral since deployment drifts by tenths
    of a millimetre per second, enough to miss a 1 cm capture sphere over the
    ~30 s a reactive approach flies blind. As a trial goes blind, that error is
    taken into its dead-reckoned velocity (so the burns it makes blind start from
    the corrected velocity), and its blind fixes are counted (``blind_fixes``,
    `NavState.blind_fixes`). Navigation is
    given the deployment state (as ground tracking would give it) and uses its
    position only to dead-reckon the velocity until the first fix; controllers
    never see it.

    An estimator that models the dynamics (`proxops.gnc.cw_kalman.CWKalman`) holds
    position and velocity together: the navigator still propagates the mean and
    adds the reported burns as above, and calls the estimator's optional
    ``predict(memory)`` after each propagation and ``burn(memory, dv)`` after each
    burn for its covariance; its ``update`` corrects both ``x_m`` and ``v_mps``.

    Memory (per trial): the estimator's arrays (``x_m`` is the position
    estimate, ``started`` its validity) plus ``v_mps``, ``prior_m`` and
    ``blind`` (the latest due measurement dropped out after a first fix), and
    `VelocityCheck`'s ``fix_dr_m``, ``fix_sigma_m``, ``fix_age``, ``v_err_mps``, ``v_err_p`` and ``v_err_s2``
    and ``blind_fixes`` (the due measurements in a row that dropped out) where the check is kept.
    Every method is pure: it returns a new memory dict.
    """

    def __init__(self, estimator, n_radps: float, dt_s: float, check: VelocityCheck | None = None):
        self.estimator = estimator
        self.dt_s = dt_s
        self._phi_t = stm(n_radps, dt_s).T.copy()  # transposed for row batches
        self._predict = getattr(estimator, "predict", None)
        self._burn = getattr(estimator, "burn", None)
        # an estimator of its own velocity (cw-kalman) needs no check; None: none
        self.check = check if self._predict is None else None

    @classmethod
    def for_sensor(cls, estimator, n_radps: float, dt_s: float, sensor, frozen_velocity: bool = False) -> Navigator:
        """The navigator for `sensor`: with the velocity check where the sensor asks for it
        (``sensor.velocity_check``: blind near the port, fixes consistent from frame to frame, as the
        centroid camera's), without it elsewhere (it costs every step) and under the `paper` profile's
        frozen-velocity model (`frozen_velocity`), whose blind trials `coast` without it."""
        wanted = getattr(sensor, "velocity_check", False) and not frozen_velocity
        return cls(estimator, n_radps, dt_s, _DEFAULT_CHECK if wanted else None)

    def init_memory(self, r0_lvlh_m: np.ndarray, v0_lvlh_mps: np.ndarray) -> dict[str, np.ndarray]:
        mem = self.estimator.init_memory(v0_lvlh_mps.shape[0])
        mem["v_mps"] = np.array(v0_lvlh_mps, dtype=np.float64, copy=True)
        mem["prior_m"] = np.array(r0_lvlh_m, dtype=np.float64, copy=True)
        n = v0_lvlh_mps.shape[0]
        mem["blind"] = np.zeros(n, bool)
        if self.check is not None:
            mem.update(self.check.init_memory(n))
            mem["blind_fixes"] = np.zeros(n, np.int64)
        return mem

    def sense(self, mem: dict, meas) -> dict:
        """Feed one measurement batch (for the trials in `mem`) to the estimator; a trial with a fix
        whose measurement dropped out is marked ``blind`` until its next valid one."""
        if self.check is not None:
            mem = self.check.update(mem, meas, self.dt_s)
        mem = self.estimator.update(mem, meas)
        blind = mem["started"] & ~meas.valid
        if self.check is None:
            return {**mem, "blind": blind}
        # A trial going blind takes the velocity error its fixes showed into the velocity it dead-reckons
        # (an error-state reset), so the burns it makes from here on start from the corrected velocity;
        # its position moves the same way as before (with v_mps + v_err, now v_err = 0).
        going = blind & (mem["blind_fixes"] == 0)
        mem = {**mem, "blind": blind, "blind_fixes": np.where(blind, mem["blind_fixes"] + 1, 0)}
        if going.any():
            col = going[:, None]
            mem["v_mps"] = np.where(col, mem["v_mps"] + mem["v_err_mps"], mem["v_mps"])
            mem["v_err_mps"] = np.where(col, 0.0, mem["v_err_mps"])
        return mem

    def burn(self, mem: dict, dv_reported_lvlh_mps: np.ndarray) -> dict:
        """Add a reported velocity change to the dead-reckoned velocity (and its uncertainty, where modelled)."""
        mem = {**mem, "v_mps": mem["v_mps"] + dv_reported_lvlh_mps}
        if self.check is not None:
            mem = self.check.burn(mem, dv_reported_lvlh_mps)
        return mem if self._burn is None else self._burn(mem, dv_reported_lvlh_mps)

    @staticmethod
    def state(mem: dict, t_s, step, r_plan=None) -> NavState:
        return NavState(t_s, step, mem["x_m"], mem["v_mps"], mem["started"], r_plan, mem.get("blind_fixes"))

    @staticmethod
    def best_position(mem: dict) -> np.ndarray:
        """The estimate where there is one, else the dead-reckoned deployment prior (n, 3)."""
        return np.where(mem["started"][:, None], mem["x_m"], mem["prior_m"])

    def propagate(self, mem: dict) -> dict:
        """Predict the position estimate and dead-reckon the velocity over one dt (CW transition)."""
        mem = self._propagate_mean(mem)
        return mem if self._predict is None else self._predict(mem)

    def coast(self, mem: dict) -> dict:
        """`paper` profile, one dt: the blind trials dead-reckon their position estimate with the
        profile's frozen-velocity model (the CW closed form maps the position from the estimate and
        the dead-reckoned velocity; the velocity changes only at burns); the others hold theirs."""
        blind = mem["blind"]
        if not blind.any():  # the common case: every trial saw its latest measurement
            return mem
        r_new, _ = cw6(np.where(blind[:, None], mem["x_m"], 0.0), mem["v_mps"], self._phi_t)
        return {**mem, "x_m": np.where(blind[:, None], r_new, mem["x_m"])}

    def _propagate_mean(self, mem: dict) -> dict:
        if self.check is not None:
            mem = self.check.propagate(mem, self._phi_t, self.dt_s)
        if mem["started"].all():  # the common case: every trial has its fix (no prior to carry)
            r_new, v_new = cw6(mem["x_m"], mem["v_mps"], self._phi_t)
            return self._blind_position({**mem, "v_mps": v_new, "x_m": r_new}, mem)
        started = mem["started"][:, None]
        r_new, v_new = cw6(self.best_position(mem), mem["v_mps"], self._phi_t)
        out = {
            **mem,
            "v_mps": v_new,
            "x_m": np.where(started, r_new, mem["x_m"]),  # NaN until the first fix
            "prior_m": np.where(started, mem["prior_m"], r_new),
        }
        return self._blind_position(out, mem)

    def _blind_position(self, new: dict, old: dict) -> dict:
        """Blind trials: the position moved with the IMU's velocity plus the error the fixes showed."""
        if self.check is None or not old["blind"].any():
            return new
        x = np.array(new["x_m"], np.float64, copy=True)
        _blind_position(x, np.ascontiguousarray(old["blind"], np.bool_), np.ascontiguousarray(old["v_err_mps"], np.float64),
                        self._phi_t)
        return {**new, "x_m": x}
