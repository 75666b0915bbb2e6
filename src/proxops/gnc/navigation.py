"""Navigation: turns measurement batches and reported burns into the `NavState` controllers see."""

from __future__ import annotations

import numpy as np

from proxops._rows import rowmap
from proxops.cw import stm
from proxops.gnc.records import NavState


class Navigator:
    """Position from the estimator; velocity by dead reckoning with the CW model.

    Velocity: the known initial velocity, plus each burn's delivered delta-v as
    the thrusters report it, propagated each step with the CW transition from
    the current position estimate. Controllers that ignore dynamics (reactive)
    still get a velocity, as an IMU-aided navigation system would give them.

    Memory (per trial): the estimator's arrays (``x_m`` is the position
    estimate, ``started`` its validity) plus ``v_mps``.
    """

    def __init__(self, estimator, n_radps: float, dt_s: float):
        self.estimator = estimator
        phi = stm(n_radps, dt_s)
        self._vr_t = phi[3:, :3].T.copy()
        self._vv_t = phi[3:, 3:].T.copy()

    def init_memory(self, v0_lvlh_mps: np.ndarray) -> dict[str, np.ndarray]:
        mem = self.estimator.init_memory(v0_lvlh_mps.shape[0])
        mem["v_mps"] = np.array(v0_lvlh_mps, dtype=np.float64, copy=True)
        return mem

    def sense(self, mem: dict, meas) -> None:
        """Feed one measurement batch (for the trials in `mem`) to the estimator."""
        self.estimator.update(mem, meas.r_lvlh_m, meas.valid)

    @staticmethod
    def state(mem: dict, t_s: float, step: int, r_plan=None) -> NavState:
        return NavState(t_s, step, mem["x_m"], mem["v_mps"], mem["started"], r_plan)

    def propagate(self, mem: dict) -> None:
        """Dead-reckon the velocity over one dt (position terms from the current estimate)."""
        r = np.nan_to_num(mem["x_m"])
        mem["v_mps"] = rowmap(r, self._vr_t) + rowmap(mem["v_mps"], self._vv_t)
