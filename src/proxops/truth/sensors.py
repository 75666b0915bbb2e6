"""Position sensors and the measurement batch they emit.

A sensor sees the truth and returns a `MeasurementBatch`: values, a validity
mask (dropouts, each with a reason code) and the sensor's stated noise. This is
the only thing about the truth the GNC side ever receives. The camera sensor and
fused sensors implement the same `measure` signature.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from proxops._jit import loop, per_trial
from proxops.models import sensors as models_sensors
from proxops.models.sensors import EXACT, LASER, LIDAR
from proxops.truth.measurements import Dropout as Dropout  # re-exported: where sensors' users look for it
from proxops.truth.measurements import MeasurementBatch as MeasurementBatch
from proxops.truth.measurements import Sensor as Sensor
from proxops.truth.measurements import _batch
from proxops.units import IN_M


@dataclass(frozen=True)
class ExactSensor:
    """Perfect position knowledge: no error, no dropouts (the paper's "exact laser")."""

    name: str = "exact"
    """The sensor's name."""

    def measure(self, r_lvlh_m, v_lvlh_mps, stream, step):
        """The true positions, with zero stated noise (see `Sensor.measure`)."""
        return _batch(r_lvlh_m.copy(), np.zeros_like(r_lvlh_m))

    def fused_part(self) -> tuple[int, tuple]:
        """This sensor on the fused route (`proxops._fused`): `EXACT`, no settings (the laser's as zeros)."""
        return EXACT, (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class LaserSensor:
    """The paper's laser range finder with its two-step uniform noise (section V-B2).

    Per axis independently: ``(p + U(-abs_error, abs_error)) * U(1 - rel_error, 1 + rel_error)``
    (`proxops.models.sensors`), stated with the sigma of that product to first order at the measured value.
    The paper's code uses one number, ``error = 0.1``, for both steps with
    positions in inches: 0.1 in additive and 10 % multiplicative; `from_paper_error`
    builds that. `dropout_prob` drops a measurement at random (0 in the paper).
    """

    abs_error_m: float = 0.1 * IN_M
    """Half-width of the additive uniform error, m (the paper's 0.1 in)."""
    rel_error: float = 0.1
    """Half-width of the multiplicative uniform error, a fraction (the paper's 10 %)."""
    dropout_prob: float = 0.0
    """Probability that a measurement drops out, per measurement."""
    name: str = "laser"
    """The sensor's name."""

    @classmethod
    def from_paper_error(cls, error: float, dropout_prob: float = 0.0) -> LaserSensor:
        """The paper's single error level `error` (additive in inches, multiplicative as a fraction)."""
        return cls(abs_error_m=error * IN_M, rel_error=error, dropout_prob=dropout_prob)

    def fused_part(self) -> tuple[int, tuple]:
        """This sensor on the fused route (`proxops._fused`): `LASER`, its additive and relative errors and dropout
        probability (numbers, or per-trial columns of dispersed ones)."""
        return LASER, (self.abs_error_m, self.rel_error, self.dropout_prob)

    def measure(self, r_lvlh_m, v_lvlh_mps, stream, step):
        """Noisy positions, m, each with its stated sigma from the measured value (see `Sensor.measure`)."""
        n = r_lvlh_m.shape[0]
        r, sigma, dropped = np.empty_like(r_lvlh_m), np.empty_like(r_lvlh_m), np.empty(n, np.bool_)
        _laser_kernel(r_lvlh_m, stream.keys, stream.steps(step, 7), *per_trial(n, self.abs_error_m, self.rel_error,
               self.dropout_prob), r, sigma, dropped)
        # the multiplicative step's share, for estimators that evaluate it at their own prediction
        sigma_rel = np.broadcast_to(models_sensors.laser_sigma_rel(np.asarray(self.rel_error, np.float64)), r.shape)
        if np.any(self.dropout_prob > 0.0):  # settings may be (n, 1) per-trial columns (`proxops.params`)
            return _batch(r, sigma, dropped, sigma_rel=sigma_rel)
        return _batch(r, sigma, sigma_rel=sigma_rel)


_laser_kernel = loop("laser")


@dataclass(frozen=True)
class LidarSensor:
    """A scanning rendezvous lidar: range and bearing (azimuth, elevation) of the target, out to `max_range_m`.

    The reading of the true position is its range ``rho``, azimuth ``atan2(y, x)`` and elevation
    ``atan2(z, hypot(x, y))`` in LVLH, each with an independent Gaussian error: the range's 1-sigma
    ``sqrt(range_sigma_m^2 + (range_sigma_rel rho)^2)``, the angles' `bearing_sigma_rad`
    (`proxops.models.sensors`). The batch carries the Cartesian fix of that reading, its error directions
    (`MeasurementBatch.axes_lvlh`: the line of sight and the two across it) with the 1-sigma along each (the
    range's, ``bearing_sigma_rad rho cos(el)``, ``bearing_sigma_rad rho``) and, per LVLH axis, the 1-sigma of
    the fix's covariance diagonal, all evaluated at the reading. Beyond `max_range_m` (of the true range) nothing
    returns (`Dropout.TOO_FAR`).
    """

    range_sigma_m: float = 0.01
    """The range's 1-sigma, constant part, m."""
    range_sigma_rel: float = 2e-4
    """The range's 1-sigma, part proportional to the range (a fraction of it)."""
    bearing_sigma_rad: float = 1e-4
    """The 1-sigma of the azimuth and of the elevation, rad."""
    max_range_m: float = 3000.0
    """No return beyond this range, m."""
    name: str = "lidar"
    """The sensor's name."""

    def measure(self, r_lvlh_m, v_lvlh_mps, stream, step):
        """Cartesian fixes, m, each with its stated sigma per axis; beyond the maximum range none (see
        `Sensor.measure`)."""
        n = r_lvlh_m.shape[0]
        r, sigma, dropped = np.empty_like(r_lvlh_m), np.empty_like(r_lvlh_m), np.empty(n, np.bool_)
        axes, sigma_axes = np.empty((n, 3, 3)), np.empty((n, 3))
        _lidar_kernel(np.ascontiguousarray(r_lvlh_m, np.float64), stream.keys, stream.steps(step, 13),
                      *per_trial(n, self.range_sigma_m, self.range_sigma_rel, self.bearing_sigma_rad,
                                 self.max_range_m), r, sigma, axes, sigma_axes, dropped)
        return replace(_batch(r, sigma, dropped, reason=Dropout.TOO_FAR), axes_lvlh=axes, sigma_axes_m=sigma_axes)

    def fused_part(self) -> tuple[int, tuple]:
        """This sensor on the fused route (`proxops._fused`): `LIDAR`, the range's constant and relative sigmas,
        the bearing's sigma and the maximum range (numbers, or per-trial columns of dispersed ones)."""
        return LIDAR, (self.range_sigma_m, self.range_sigma_rel, self.bearing_sigma_rad, self.max_range_m)


_lidar_kernel = loop("lidar")


@dataclass(frozen=True)
class HandoverSensor:
    """The lidar throughout, and the laser too once the lidar reads a range inside `handover_range_m`.

    Each time a measurement is due both measure (the lidar draws 7-12 of the trial's sensor stream, the laser
    0-6: independent noises); the laser's part is valid only where the lidar returned a fix whose range is at
    most `handover_range_m` (else it is missing, `Dropout.TOO_FAR`). The batch is fused (`fuse_batches`: its
    parts the lidar's and the laser's), so a filter fuses both parts in turn inside the hand-over range, the
    lidar's alone outside it. It declares no fused part: its trials take the per-step route.
    """

    lidar: LidarSensor
    """The far-range lidar."""
    laser: LaserSensor
    """The laser that joins it."""
    handover_range_m: float = 15.0
    """The laser joins inside this range (as the lidar reads it), m."""
    name: str = "lidar+laser"
    """The sensor's name."""

    def measure(self, r_lvlh_m, v_lvlh_mps, stream, step):
        """The lidar's and the laser's batches, fused; the laser's valid only inside the hand-over range."""
        far = self.lidar.measure(r_lvlh_m, v_lvlh_mps, stream, step)
        near = self.laser.measure(r_lvlh_m, v_lvlh_mps, stream, step)
        rho = np.sqrt(np.sum(np.square(far.r_lvlh_m), axis=1))  # NaN where the lidar returned nothing
        inside = far.valid & (rho <= np.reshape(self.handover_range_m, -1))
        valid = near.valid & inside
        reason = np.where(valid, np.int8(0), np.where(near.valid, np.int8(Dropout.TOO_FAR), near.reason)).astype(np.int8)
        near = MeasurementBatch(np.where(valid[:, None], near.r_lvlh_m, np.nan), valid, near.sigma_m, reason,
                                near.sigma_rel)
        return fuse_batches((far, near))


def fuse_batches(parts: tuple[MeasurementBatch, ...]) -> MeasurementBatch:
    """One batch carrying every part (`MeasurementBatch.parts`); its own fields are, per trial, the
    valid part with the smallest stated variance (the first on a tie), or the first part where none is valid."""
    if not parts:
        raise ValueError("a fused measurement needs at least one part")
    best = parts[0]
    r, sigma, valid, reason = best.r_lvlh_m, best.sigma_m, best.valid, best.reason
    rel = best.sigma_rel
    var = np.where(valid, _total_variance(best), np.inf)
    for part in parts[1:]:
        v = np.where(part.valid, _total_variance(part), np.inf)
        take = part.valid & (v < var)
        col = take[:, None]
        r, sigma = np.where(col, part.r_lvlh_m, r), np.where(col, part.sigma_m, sigma)
        if rel is not None or part.sigma_rel is not None:
            rel = np.where(col, _rel_or_zero(part), _rel_or_zero(best) if rel is None else rel)
        var, valid = np.where(take, v, var), valid | part.valid
    reason = np.where(valid, np.int8(0), reason).astype(np.int8)
    return MeasurementBatch(r, valid, sigma, reason, rel, tuple(parts))


def _total_variance(b: MeasurementBatch) -> np.ndarray:
    s2 = np.where(b.valid[:, None], b.sigma_m, 0.0) ** 2
    return s2[:, 0] + s2[:, 1] + s2[:, 2]


def _rel_or_zero(b: MeasurementBatch) -> np.ndarray:
    return np.zeros_like(b.sigma_m) if b.sigma_rel is None else b.sigma_rel


@dataclass(frozen=True)
class FusedSensor:
    """Several sensors measuring at once: each is read every time the measurement is due.

    `measure` returns a fused `MeasurementBatch` (`fuse_batches`) whose `parts` are the
    sensors' own batches, each with its own stated noise and dropouts; a filter fuses the
    valid parts in turn (`proxops.gnc.estimators`). Every part reads the trial's sensor
    stream: the camera draws nothing from it, so the laser's noise in ``laser+camera`` is
    exactly its noise alone (common random numbers). Two noisy parts would draw the same
    numbers; give such a pair distinct streams before fusing them.

    Attributes
    ----------
    sensors : tuple of Sensor
        The sensors, in the order of the batch's `parts`.
    name : str
        The fused sensor's name.
    """

    sensors: tuple
    name: str = "fused"

    def measure(self, r_lvlh_m, v_lvlh_mps, stream, step):
        """Every sensor's batch, fused (see `Sensor.measure` and `fuse_batches`)."""
        return fuse_batches(tuple(s.measure(r_lvlh_m, v_lvlh_mps, stream, step) for s in self.sensors))


@dataclass(frozen=True)
class SensorEntry:
    """A registered sensor: its one-line meaning and how a profile builds it.

    ``build(profile, camera_target)`` returns the sensor for a `proxops.profiles.Profile`
    (camera sensors render `camera_target`, a model file, or the default target).

    Attributes
    ----------
    summary : str
        One line saying what the sensor is (listed by the CLI's help and the docs).
    build : callable
        ``build(profile, camera_target=None) -> Sensor``.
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


@register_sensor("lidar", "far-range scanning lidar: range and bearing, Gaussian noise, no return beyond its "
                           "maximum range")
def _lidar(profile, camera_target=None):
    return profile.lidar


@register_sensor("lidar+laser", "the lidar, and the laser fused with it inside lidar_handover_range_m")
def _lidar_laser(profile, camera_target=None):
    return HandoverSensor(profile.lidar, profile.laser, profile.lidar_handover_range_m)


def _camera(name: str):
    """The build of camera sensor `name`; plain "camera" is the profile's pipeline (`Profile.camera_pipeline`)."""

    def build(profile, camera_target=None):
        port = profile.port_lvlh_m
        if not (port[0] > 0 and port[1] == 0 and port[2] == 0):
            raise ValueError(f"the {name} sensor supports the R-bar approach only (its camera looks along -x)")
        from proxops import extras

        extras.require("camera", f"the {name} sensor")
        from proxops.truth.camera import make_sensor  # imported here: OpenCV and GL load only when used
        from proxops.truth.camera.sensor import CameraOptions

        settings = dict(profile.camera)
        if camera_target is not None:
            settings["model_path"] = str(camera_target)
        if settings.get("frame_rate_hz"):
            settings["dt_s"] = profile.dt_s  # frame times on the simulation clock
        options = CameraOptions(**settings) if settings else None
        pipeline = profile.camera_pipeline if name == "camera" else name
        if pipeline == "camera-circles":
            from proxops.truth.camera.circles import CirclesOptions

            return make_sensor(pipeline, options, CirclesOptions(**dict(profile.camera_circles)))
        return make_sensor(pipeline, options)

    return build


register_sensor("camera", "rendered camera images; the profile's pipeline (paper: camera-circles, "
                          "physical: camera-centroids)")(_camera("camera"))
register_sensor("camera-centroids", "rendered camera images, sub-pixel marker centroids, range from the markers' "
                                    "spread with the true intrinsics")(_camera("camera-centroids"))
register_sensor("camera-circles", "rendered camera images, the authors' enclosing-circle pipeline and calibration "
                                  "curve (with their fallback in the paper profile)")(_camera("camera-circles"))
register_sensor("camera-pnp", "rendered camera images, pose from cv2.solvePnP on the five markers")(_camera("camera-pnp"))


@register_sensor("laser+camera", "the laser and the camera each time a measurement is due, fused in the filter")
def _laser_camera(profile, camera_target=None):
    return FusedSensor((profile.laser, _camera("camera")(profile, camera_target)), name="laser+camera")
