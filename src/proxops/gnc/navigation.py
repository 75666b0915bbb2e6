"""Navigation: turns measurement batches and reported burns into the `NavState` controllers see."""

from __future__ import annotations

import numpy as np

from proxops._rows import cw6
from proxops.cw import stm
from proxops.gnc.records import NavState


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
    (near the port the camera is blind for the last ~17 cm). Navigation is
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
    ``blind`` (the latest due measurement dropped out after a first fix). Every
    method is pure: it returns a new memory dict.
    """

    def __init__(self, estimator, n_radps: float, dt_s: float):
        self.estimator = estimator
        self._phi_t = stm(n_radps, dt_s).T.copy()  # transposed for row batches
        self._predict = getattr(estimator, "predict", None)
        self._burn = getattr(estimator, "burn", None)

    def init_memory(self, r0_lvlh_m: np.ndarray, v0_lvlh_mps: np.ndarray) -> dict[str, np.ndarray]:
        mem = self.estimator.init_memory(v0_lvlh_mps.shape[0])
        mem["v_mps"] = np.array(v0_lvlh_mps, dtype=np.float64, copy=True)
        mem["prior_m"] = np.array(r0_lvlh_m, dtype=np.float64, copy=True)
        mem["blind"] = np.zeros(v0_lvlh_mps.shape[0], bool)
        return mem

    def sense(self, mem: dict, meas) -> dict:
        """Feed one measurement batch (for the trials in `mem`) to the estimator; a trial with a fix
        whose measurement dropped out is marked ``blind`` until its next valid one."""
        mem = self.estimator.update(mem, meas)
        return {**mem, "blind": mem["started"] & ~meas.valid}

    def burn(self, mem: dict, dv_reported_lvlh_mps: np.ndarray) -> dict:
        """Add a reported velocity change to the dead-reckoned velocity (and its uncertainty, where modelled)."""
        mem = {**mem, "v_mps": mem["v_mps"] + dv_reported_lvlh_mps}
        return mem if self._burn is None else self._burn(mem, dv_reported_lvlh_mps)

    @staticmethod
    def state(mem: dict, t_s, step, r_plan=None) -> NavState:
        return NavState(t_s, step, mem["x_m"], mem["v_mps"], mem["started"], r_plan)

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
        if mem["started"].all():  # the common case: every trial has its fix (no prior to carry)
            r_new, v_new = cw6(mem["x_m"], mem["v_mps"], self._phi_t)
            return {**mem, "v_mps": v_new, "x_m": r_new}
        started = mem["started"][:, None]
        r_new, v_new = cw6(self.best_position(mem), mem["v_mps"], self._phi_t)
        return {
            **mem,
            "v_mps": v_new,
            "x_m": np.where(started, r_new, mem["x_m"]),  # NaN until the first fix
            "prior_m": np.where(started, mem["prior_m"], r_new),
        }
