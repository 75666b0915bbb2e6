"""What a sensor hands the GNC side: a batch of measurements, their validity and stated noise, and why any
is missing (`proxops.truth.sensors` has the sensors; the camera's are in `proxops.truth.camera`)."""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Protocol

import numpy as np

from proxops.rng import Stream


class Dropout(IntEnum):
    """Why a measurement is missing (0 = valid)."""

    NONE = 0
    """A valid measurement."""
    RANDOM = 1
    """Dropped at random (the laser's `dropout_prob`)."""
    NO_MARKERS = 2
    """Camera: no marker found in the image."""
    WRONG_COUNT = 3
    """Camera: not the five markers, or an ambiguous pattern."""
    OUT_OF_VIEW = 4
    """Camera: a marker is outside the image."""
    TOO_CLOSE = 5
    """Camera: the pattern no longer fits the image (the last ~17 cm), or the camera is behind the marker plane."""
    TOO_FAR = 6
    """Beyond the sensor's maximum range (camera, lidar), or outside the laser's hand-over range (lidar+laser)."""
    SUN_GLARE = 7
    """The camera's lights-off frame is saturated (sunlight in or near the field): nothing can be differenced."""


@dataclass(frozen=True)
class MeasurementBatch:
    """A batch of position measurements in LVLH.

    Attributes
    ----------
    r_lvlh_m : (n_trials, 3) float
        Measured position relative to the CW origin, target LVLH frame, m (NaN where invalid).
    valid : (n_trials,) bool
        Whether each trial got a measurement.
    sigma_m : (n_trials, 3) float
        The sensor's stated 1-sigma noise per axis, m, computed from the measurement itself
        (never from the truth): estimators may weigh by it.
    reason : (n_trials,) int8
        `Dropout` code, 0 where valid.
    sigma_rel : (n_trials, 3) or None
        Where the noise has a part proportional to the position: its relative 1-sigma per
        axis, so that ``sigma_m^2 = sigma_abs^2 + (sigma_rel * r_lvlh_m)^2``. Evaluated at
        the measured position, that part grows with the measurement's own error and a
        filter weighing by it leans toward small readings; an estimator may evaluate it at
        its own predicted position instead (`proxops.gnc.cw_kalman`). None: no such part.
    parts : tuple of MeasurementBatch
        A fused batch (several sensors measuring at once, `FusedSensor`): one batch per
        sensor, in the sensor's order. The batch's own fields are then, per trial, those of
        the valid part with the smallest stated variance (``sum(sigma_m^2)``; the first on a
        tie): valid where any part is, with the first part's reason where none is. Empty
        for a single sensor.
    axes_lvlh : (n_trials, 3, 3) or None
        Where the error is independent along three orthonormal directions other than the
        LVLH axes (the lidar's range and bearing): row k of each trial's matrix is direction
        k, LVLH; `sigma_axes_m` holds the 1-sigma along each. `sigma_m` is then the square
        root of the covariance's diagonal, for estimators that weigh each LVLH axis alone;
        `proxops.gnc.cw_kalman` updates along the directions with the full covariance.
        None: the errors are independent per LVLH axis, as `sigma_m` states them.
    sigma_axes_m : (n_trials, 3) or None
        The 1-sigma along each of `axes_lvlh`, m.
    """

    r_lvlh_m: np.ndarray
    valid: np.ndarray
    sigma_m: np.ndarray
    reason: np.ndarray
    sigma_rel: np.ndarray | None = None
    parts: tuple = ()
    axes_lvlh: np.ndarray | None = None
    sigma_axes_m: np.ndarray | None = None


class Sensor(Protocol):
    """A position sensor: ``measure(r_lvlh_m, v_lvlh_mps, stream, step) -> MeasurementBatch``."""

    name: str
    """The sensor's name (as registered)."""

    def measure(self, r_lvlh_m: np.ndarray, v_lvlh_mps: np.ndarray, stream: Stream, step: int) -> MeasurementBatch:
        """Measure the due trials' true positions.

        Parameters
        ----------
        r_lvlh_m, v_lvlh_mps : (n, 3) float
            True position (m) and velocity (m/s) of the due trials, target LVLH frame.
        stream : Stream
            The trials' random streams (a draw is a function of key, step and index).
        step : int
            The step number, which keys the draws.
        """
        ...


def _batch(r: np.ndarray, sigma: np.ndarray, dropped: np.ndarray | None = None, reason: int = Dropout.RANDOM,
           sigma_rel: np.ndarray | None = None):
    n = r.shape[0]
    if dropped is None:
        return MeasurementBatch(r, np.ones(n, bool), sigma, np.zeros(n, np.int8), sigma_rel)
    r = np.where(dropped[:, None], np.nan, r)
    return MeasurementBatch(r, ~dropped, sigma, np.where(dropped, np.int8(reason), np.int8(0)), sigma_rel)


DROPOUT_NAMES = ("",) + tuple(d.name.lower().replace("_", " ") for d in Dropout if d is not Dropout.NONE)
"""Recorded `dropout` labels by `Dropout` code ("" where a measurement arrived or none was due)."""
