"""Position sensors and the measurement batch they emit.

A sensor sees the truth and returns a `MeasurementBatch`: values, a validity
mask (dropouts, each with a reason code) and the sensor's stated noise. This is
the only thing about the truth the GNC side ever receives. The camera sensor and
fused sensors implement the same `measure` signature.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum
from typing import Protocol

import numpy as np

from proxops.rng import Stream
from proxops.units import IN_M


class Dropout(IntEnum):
    """Why a measurement is missing (0 = valid)."""

    NONE = 0
    RANDOM = 1
    NO_MARKERS = 2
    WRONG_COUNT = 3
    OUT_OF_VIEW = 4
    TOO_CLOSE = 5
    TOO_FAR = 6


@dataclass(frozen=True)
class MeasurementBatch:
    """A batch of position measurements in LVLH.

    Attributes
    ----------
    r_lvlh_m : (n_trials, 3) measured position (NaN where invalid).
    valid : (n_trials,) bool.
    sigma_m : (n_trials, 3) the sensor's stated 1-sigma noise per axis, computed from the
        measurement itself (never from the truth): estimators may weigh by it.
    reason : (n_trials,) int8 `Dropout` code, 0 where valid.
    """

    r_lvlh_m: np.ndarray
    valid: np.ndarray
    sigma_m: np.ndarray
    reason: np.ndarray


class Sensor(Protocol):
    """A position sensor: ``measure(r_lvlh_m, v_lvlh_mps, stream, step) -> MeasurementBatch``."""

    name: str

    def measure(self, r_lvlh_m: np.ndarray, v_lvlh_mps: np.ndarray, stream: Stream, step: int) -> MeasurementBatch: ...


def _batch(r: np.ndarray, sigma: np.ndarray, dropped: np.ndarray | None = None, reason: int = Dropout.RANDOM):
    n = r.shape[0]
    if dropped is None:
        return MeasurementBatch(r, np.ones(n, bool), sigma, np.zeros(n, np.int8))
    r = np.where(dropped[:, None], np.nan, r)
    return MeasurementBatch(r, ~dropped, sigma, np.where(dropped, np.int8(reason), np.int8(0)))


@dataclass(frozen=True)
class ExactSensor:
    """Perfect position knowledge: no error, no dropouts (the paper's "exact laser")."""

    name: str = "exact"

    def measure(self, r_lvlh_m, v_lvlh_mps, stream, step):
        return _batch(r_lvlh_m.copy(), np.zeros_like(r_lvlh_m))


@dataclass(frozen=True)
class LaserSensor:
    """The paper's laser range finder with its two-step uniform noise (section V-B2).

    Per axis independently: ``(p + U(-abs_error, abs_error)) * U(1 - rel_error, 1 + rel_error)``.
    The paper's code uses one number, ``error = 0.1``, for both steps with
    positions in inches: 0.1 in additive and 10 % multiplicative; `from_paper_error`
    builds that. `dropout_prob` drops a measurement at random (0 in the paper).
    """

    abs_error_m: float = 0.1 * IN_M
    rel_error: float = 0.1
    dropout_prob: float = 0.0
    name: str = "laser"

    @classmethod
    def from_paper_error(cls, error: float, dropout_prob: float = 0.0) -> LaserSensor:
        """The paper's single error level `error` (additive in inches, multiplicative as a fraction)."""
        return cls(abs_error_m=error * IN_M, rel_error=error, dropout_prob=dropout_prob)

    def measure(self, r_lvlh_m, v_lvlh_mps, stream, step):
        u = stream.symmetric(step, 7)
        r = (r_lvlh_m + self.abs_error_m * u[:, :3]) * (1.0 + self.rel_error * u[:, 3:6])
        # variance of the product of the two uniform steps, to first order, stated from what the
        # sensor measured (a sensor does not know the true position it errs from)
        sigma = np.sqrt(self.abs_error_m**2 / 3.0 + (r * self.rel_error) ** 2 / 3.0)
        if np.any(self.dropout_prob > 0.0):  # settings may be (n, 1) per-trial columns (`proxops.params`)
            return _batch(r, sigma, 0.5 * (u[:, 6] + 1.0) < np.reshape(self.dropout_prob, -1))
        return _batch(r, sigma)


@dataclass(frozen=True)
class SensorEntry:
    """A registered sensor: its one-line meaning and how a profile builds it.

    ``build(profile, camera_target)`` returns the sensor for a `proxops.profiles.Profile`
    (camera sensors render `camera_target`, a model file, or the default target).
    """

    summary: str
    build: Callable


SENSORS: dict[str, SensorEntry] = {}
"""The sensor registry by name. `Profile.sensor`, the CLI choices and study validation use it."""


def register_sensor(name: str, summary: str):
    """Decorator: register ``build(profile, camera_target) -> Sensor`` under `name`."""

    def deco(build):
        if name in SENSORS:
            raise ValueError(f"sensor {name!r} is already registered")
        SENSORS[name] = SensorEntry(summary, build)
        return build

    return deco


@register_sensor("exact", "perfect position knowledge, no noise, no dropouts")
def _exact(profile, camera_target=None):
    return ExactSensor()


@register_sensor("laser", "the paper's laser range finder (two-step uniform noise)")
def _laser(profile, camera_target=None):
    return profile.laser


def _camera(name: str):
    def build(profile, camera_target=None):
        port = profile.port_lvlh_m
        if not (port[0] > 0 and port[1] == 0 and port[2] == 0):
            raise ValueError(f"the {name} sensor supports the R-bar approach only (its camera looks along -x)")
        from proxops.truth.camera import make_sensor  # imported here: OpenCV and GL load only when used
        from proxops.truth.camera.sensor import CameraOptions

        settings = dict(profile.camera)
        if camera_target is not None:
            settings["model_path"] = str(camera_target)
        return make_sensor(name, CameraOptions(**settings) if settings else None)

    return build


register_sensor("camera", "rendered camera images, markers detected with OpenCV (range from marker size)")(_camera("camera"))
register_sensor("camera-pnp", "rendered camera images, pose from cv2.solvePnP on the five markers")(_camera("camera-pnp"))
