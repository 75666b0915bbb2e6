"""Position estimators: the paper's per-axis random-walk Kalman filter, pass-through, and the registry.

An estimator is a frozen object with two pure batched methods:

    init_memory(n_trials) -> dict[str, ndarray]
    update(memory, meas: MeasurementBatch) -> dict[str, ndarray]   # a new dict

and, where it models the dynamics, two optional hooks the navigator calls:

    predict(memory) -> dict          # after each step's CW propagation of the mean
    burn(memory, dv_reported) -> dict  # after each reported burn is added to the velocity

``memory["x_m"]`` is the position estimate (n_trials, 3), NaN until the first
fix, and ``memory["started"]`` its validity; ``update`` receives navigation's
whole memory (``v_mps`` included). A fused batch (``meas.parts`` not empty)
carries one batch per sensor; its own fields are the most precise valid part per
trial, which is what `PassThrough` holds; `RandomWalkKalman` and
`proxops.gnc.cw_kalman.CWKalman` fuse every valid part in turn, each with its own
variance. `ESTIMATORS` is the registry by name.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from proxops._jit import loop, per_trial
from proxops.gnc.cw_kalman import CWKalman
from proxops.models.estimators import HOLD, RANDOM_WALK
from proxops.units import IN_M


@dataclass(frozen=True)
class RandomWalkKalman:
    """Per-axis scalar Kalman filter with a random-walk process model (paper section V-D).

    Each axis: predict ``P += Q``; update ``K = P / (P + R)``,
    ``x += K (z - x)``, ``P = (1 - K) P``. Initialised on the first valid
    measurement (x = z, P = P0). A due trial without a valid measurement (a
    dropout) predicts only. Defaults are the paper's values in in^2, in SI.

    Attributes
    ----------
    q_m2, p0_m2 : float
        Process noise per call and initial variance, m^2.
    r_m2 : float
        Measurement variance, m^2, used when `use_reported_sigma` is False (the paper's R = 1 in^2).
    use_reported_sigma : bool
        True: each measurement's variance is the square of the sigma the sensor
        reports with it (`MeasurementBatch.sigma_m`), per trial and axis.
    """

    q_m2: float = 0.032 * IN_M**2
    r_m2: float = 1.0 * IN_M**2
    p0_m2: float = 1.0 * IN_M**2
    use_reported_sigma: bool = False
    name: str = "kalman"
    """The estimator's name (`--filter kalman`)."""

    def fused_part(self) -> tuple[int, tuple]:
        """This filter on the fused route (`proxops._fused`): `proxops.models.estimators.Estimator`'s kind and
        settings (without its transition and covariances)."""
        return RANDOM_WALK, (self.q_m2, self.r_m2, self.p0_m2, bool(self.use_reported_sigma), 0.0, 0.0, 0.0, 0.0)

    def init_memory(self, n_trials: int) -> dict[str, np.ndarray]:
        """Fresh memory: position ``x_m`` (n, 3) m and variance ``p_m2`` (n, 3) m^2, NaN until the first fix."""
        return {
            "x_m": np.full((n_trials, 3), np.nan),
            "p_m2": np.full((n_trials, 3), np.nan),
            "started": np.zeros(n_trials, bool),
        }

    def update(self, mem: dict, meas) -> dict:
        """One filter call for the trials of `mem`; returns their new memory.

        The first valid measurement becomes the prior (x = z, P = P0) and is then
        processed like every later one; this reading reproduces the paper's
        filtered rows (Tables II-III) better than skipping that first update.
        A fused batch (several parts) is initialised on its first valid part, predicted once, then
        updated with every valid part in order (sequential scalar updates, each with its own variance).
        """
        parts = getattr(meas, "parts", ()) or (meas,)
        x, n = mem["x_m"], mem["x_m"].shape[0]
        x_new, p_new, started = np.empty_like(x), np.empty_like(x), np.empty(n, np.bool_)
        _random_walk(x, mem["p_m2"], mem["started"], np.stack([b.r_lvlh_m for b in parts]),
                     np.stack([b.sigma_m for b in parts]), np.stack([b.valid for b in parts]),
                     *per_trial(n, self.q_m2, self.r_m2, self.p0_m2), bool(self.use_reported_sigma), x_new, p_new, started)
        return {**mem, "x_m": x_new, "p_m2": p_new, "started": started}


@dataclass(frozen=True)
class PassThrough:
    """No filter: the estimate is the latest valid measurement (held through dropouts).

    Of a fused batch it holds the batch's own fields: per trial, the valid part with the
    smallest stated variance.
    """

    name: str = "none"
    """The estimator's name (`--filter none`)."""

    def fused_part(self) -> tuple[int, tuple]:
        """No filter on the fused route (`proxops._fused`): `proxops.models.estimators.Estimator`'s kind."""
        return HOLD, (0.0, 0.0, 0.0, False, 0.0, 0.0, 0.0, 0.0)

    def init_memory(self, n_trials: int) -> dict[str, np.ndarray]:
        """Fresh memory: position ``x_m`` (n, 3) m, NaN until the first fix."""
        return {"x_m": np.full((n_trials, 3), np.nan), "started": np.zeros(n_trials, bool)}

    def update(self, mem: dict, meas) -> dict:
        """The latest valid measurement per trial, the previous estimate where it dropped out."""
        x = mem["x_m"]
        x_new, started = np.empty_like(x), np.empty(x.shape[0], np.bool_)
        _hold(x, mem["started"], meas.r_lvlh_m, meas.valid, x_new, started)
        return {**mem, "x_m": x_new, "started": started}


_random_walk = loop("random_walk")
_hold = loop("hold")


@dataclass(frozen=True)
class EstimatorEntry:
    """A registered estimator: its one-line meaning and ``build(profile) -> estimator``.

    Attributes
    ----------
    summary : str
        One line saying what the estimator is.
    build : callable
        ``build(profile) -> estimator`` for a `proxops.profiles.Profile` (its tuning).
    """

    summary: str
    build: Callable


ESTIMATORS: dict[str, EstimatorEntry] = {
    "none": EstimatorEntry("no filter: the latest valid measurement", lambda profile: PassThrough()),
    "kalman": EstimatorEntry("the paper's per-axis random-walk Kalman filter (the profile's tuning)", lambda profile: profile.kalman),
    "cw-kalman": EstimatorEntry("6-state Kalman filter of position and velocity on the CW model (physical profile)",
                                CWKalman.for_profile),
}
"""The estimator registry by name. `Profile.estimator`, the CLI choices and study validation use it."""
