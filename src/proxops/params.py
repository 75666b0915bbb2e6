"""Every model parameter as a named, validated, documented setting.

A profile is a preset; `apply(profile, {name: value})` returns it with the
named settings changed, each checked against its type and range. Parameters
marked *per trial* can also be dispersed: each trial gets its own value
(`State.params`), which the engine hands to the sensor, thrusters and IMU of
that trial (`trial_components`). The rest (the orbit, the time step, capture
criteria, filter tuning) hold for a whole run.

``proxops params --profile P`` lists them; ``--set NAME=VALUE`` on the command
line and a ``[model]`` table in a study file set them.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from proxops.cw import MU_EARTH_M3PS2, mean_motion
from proxops.truth.camera.optics import BACKGROUNDS, Optics, read_distortion_file
from proxops.truth.dynamics import ATMOSPHERES, MIN_PERIGEE_ALTITUDE_M, TRUTH_MODELS, OrbitPropagator
from proxops.truth.imu import MemsIMU
from proxops.truth.sensors import FusedSensor, HandoverSensor, LaserSensor, LidarSensor
from proxops.truth.thrusters import PaperThruster, PhysicalThruster
from proxops.units import IN_M

EARTH_RADIUS_M = 6_378_137.0
"""WGS-84 equatorial radius, for `altitude_km`."""

_OPTICS_OFF = Optics()
_SUN_DEFAULT = (0.3, 0.6, 0.75)
"""`CameraOptions.sun_dir_lvlh`'s default (107.4 deg from the optical axis: behind the camera, to one side)."""


class ParamError(ValueError):
    """A model parameter name or value that cannot be used; the message names it (and `name` holds it)."""

    def __init__(self, message: str, name: str | None = None):
        super().__init__(message)
        self.name = name
        """The parameter's name, where the error concerns one."""


@dataclass(frozen=True)
class Param:
    """One model parameter: its name, unit, meaning, valid range and where it lives in a profile."""

    name: str
    """The name `--set`, `[model]` and `[dispersions]` use."""
    unit: str
    """Its unit: SI, or a word such as "fraction" (or nothing) for a dimensionless number."""
    meaning: str
    """One line saying what it is."""
    get: Callable
    """profile -> value, or None where the profile's model has no such parameter."""
    set: Callable
    """(profile, value) -> profile."""
    lo: float
    """The lower bound of the valid range (in `unit`)."""
    hi: float
    """The upper bound (inclusive)."""
    lo_open: bool = False
    """Whether the lower bound is excluded (a positive quantity: (0, hi])."""
    kind: type = float
    """float, bool or str."""
    per_trial: Callable | None = None
    """(components dict, (n, 1) values) -> components, for parameters that may differ per trial."""
    check_text: Callable | None = None
    """str parameters: raises ValueError (its message names what is wrong) for a value that cannot be used."""
    text_range: str = "text"
    """str parameters: the accepted values, as `proxops params` lists them."""

    def check(self, value) -> float | bool | str:
        """The value, validated (ParamError naming the parameter otherwise)."""
        if self.kind is bool:
            if not isinstance(value, bool):
                raise ParamError(f"{self.name} must be true or false, got {value!r}")
            return value
        if self.kind is str:
            if not isinstance(value, str):
                raise ParamError(f"{self.name} must be text ({self.text_range}), got {value!r}")
            try:
                if self.check_text is not None:
                    self.check_text(value)
            except ValueError as e:
                raise ParamError(f"{self.name} = {value!r}: {e}") from None
            return value
        if isinstance(value, str):
            raise ParamError(f"{self.name}: expected a number ({self.unit}), got {value!r}")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParamError(f"{self.name} must be a number ({self.unit}), got {value!r}")
        v = float(value)
        low_ok = v > self.lo if self.lo_open else v >= self.lo
        if not (math.isfinite(v) and low_ok and v <= self.hi):
            lo = "(" if self.lo_open else "["
            raise ParamError(f"{self.name} = {value!r} is out of range: it must lie in {lo}{self.lo:g}, {self.hi:g}] {self.unit}")
        return v

    @property
    def range_text(self) -> str:
        """The valid range as `proxops params` prints it ("(0, 1]", "true | false", ...)."""
        if self.kind is bool:
            return "true | false"
        if self.kind is str:
            return self.text_range
        return f"{'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}]"


def _field(obj_attr: str, field: str, types=None):
    """get/set of `profile.<obj_attr>.<field>` (where the object is one of `types`)."""

    def get(p):
        obj = getattr(p, obj_attr)
        return getattr(obj, field) if types is None or isinstance(obj, types) else None

    def set_(p, v):
        return replace(p, **{obj_attr: replace(getattr(p, obj_attr), **{field: v})})

    return get, set_


def _top(field: str):
    return (lambda p: getattr(p, field)), (lambda p, v: replace(p, **{field: v}))


def _camera(field: str, default):
    def get(p):
        return dict(p.camera).get(field, default)

    def set_(p, v):
        return replace(p, camera=tuple(sorted({**dict(p.camera), field: v}.items())))

    return get, set_


def _thruster_error_get(p):
    th = p.thruster
    return th.rel_error if math.isclose(th.abs_error_mps, th.rel_error * IN_M) else None


def _thruster_error_set(p, v):
    th = p.thruster
    return replace(p, thruster=replace(th, rel_error=v, abs_error_mps=v * IN_M))


def _min_impulse_get(p):
    th = p.thruster
    return th.min_speed_mps if isinstance(th, PaperThruster) else th.min_impulse_mps


def _min_impulse_set(p, v):
    th = p.thruster
    key = "min_speed_mps" if isinstance(th, PaperThruster) else "min_impulse_mps"
    return replace(p, thruster=replace(th, **{key: v}))


# ---- per-trial application onto the components of a batch (values are (n, 1) columns)
def _laser_parts(**fields):
    def apply(parts, col):
        sensor, values = parts["sensor"], {k: f(col) for k, f in fields.items()}
        if isinstance(sensor, LaserSensor):
            parts = {**parts, "sensor": replace(sensor, **values)}
        elif isinstance(sensor, FusedSensor):  # laser+camera: its laser part
            inner = tuple(replace(s, **values) if isinstance(s, LaserSensor) else s for s in sensor.sensors)
            parts = {**parts, "sensor": replace(sensor, sensors=inner)}
        elif isinstance(sensor, HandoverSensor):  # lidar+laser: its laser part
            parts = {**parts, "sensor": replace(sensor, laser=replace(sensor.laser, **values))}
        return parts

    return apply


def _lidar_parts(field):
    def apply(parts, col):
        sensor = parts["sensor"]
        if isinstance(sensor, LidarSensor):
            parts = {**parts, "sensor": replace(sensor, **{field: col})}
        elif isinstance(sensor, HandoverSensor):  # lidar+laser: its lidar part
            parts = {**parts, "sensor": replace(sensor, lidar=replace(sensor.lidar, **{field: col}))}
        return parts

    return apply


def _thruster_parts(fields_of):
    def apply(parts, col):
        return {**parts, "thruster": replace(parts["thruster"], **fields_of(parts["thruster"], col))}

    return apply


def _imu_parts(field):
    def apply(parts, col):
        if isinstance(parts["imu"], MemsIMU):
            parts = {**parts, "imu": replace(parts["imu"], **{field: col})}
        return parts

    return apply


def _orbit_n_get(p):
    return p.n_radps


def _altitude_get(p):
    return ((MU_EARTH_M3PS2 / p.n_radps**2) ** (1.0 / 3.0) - EARTH_RADIUS_M) / 1000.0


def _altitude_set(p, v):
    return replace(p, n_radps=mean_motion(EARTH_RADIUS_M + v * 1000.0))


def _truth(field: str):
    """get/set of `profile.truth.<field>`, in the profiles that propagate the velocity (not `paper`'s frozen one)."""
    get, set_ = _field("truth", field)
    return (lambda p: None if p.frozen_velocity else get(p)), set_


def _truth_parts(field: str):
    def apply(parts, col):
        if isinstance(parts.get("propagator"), OrbitPropagator):
            parts = {**parts, "propagator": replace(parts["propagator"], **{field: col[:, 0]})}
        return parts

    return apply


def _choice(options):
    def check(v):
        if v not in options:
            raise ValueError(f"available: {', '.join(options)}")

    return check


def _paper_only(fn):
    return lambda p: fn(p) if p.capture_l1_m is not None else None


def _physical_only(fn):
    return lambda p: fn(p) if p.capture_l1_m is None else None


_P = []

ALIAS_UNIT = "(alias)"
"""The unit column of a parameter that sets others (each with its own unit) at once."""


def _add(name, unit, meaning, getset, lo, hi, *, lo_open=False, kind=float, per_trial=None, check_text=None,
         text_range="text"):
    _P.append(Param(name, unit, meaning, getset[0], getset[1], lo, hi, lo_open, kind, per_trial, check_text, text_range))


def _optics(field: str):
    """get/set of one `Optics` field of the camera (`CameraOptions.optics`)."""

    def get(p):
        return getattr(dict(p.camera).get("optics", _OPTICS_OFF), field)

    def set_(p, v):
        o = replace(dict(p.camera).get("optics", _OPTICS_OFF), **{field: v})
        return replace(p, camera=tuple(sorted({**dict(p.camera), "optics": o}.items())))

    return get, set_


def _distortion(i: int):
    get_o, set_o = _optics("distortion")

    def set_(p, v):
        d = list(get_o(p))
        d[i] = v
        return set_o(p, tuple(d))

    return (lambda p: get_o(p)[i]), set_


def _distortion_file_set(p, v):
    o = dict(p.camera).get("optics", _OPTICS_OFF).with_distortion_file(v)
    return replace(p, camera=tuple(sorted({**dict(p.camera), "optics": o}.items())))


def _sun_get(p):
    s = np.asarray(dict(p.camera).get("sun_dir_lvlh", _SUN_DEFAULT), float)
    return math.degrees(math.acos(float(np.clip(-s[0] / np.linalg.norm(s), -1.0, 1.0))))  # optical axis: -x


def _sun_set(p, v):
    s = np.asarray(dict(p.camera).get("sun_dir_lvlh", _SUN_DEFAULT), float)
    az = s[1:] if np.hypot(*s[1:]) > 0 else np.asarray(_SUN_DEFAULT[1:])
    az = az / np.hypot(*az)
    t = math.radians(v)
    d = (-math.cos(t), math.sin(t) * float(az[0]), math.sin(t) * float(az[1]))
    return replace(p, camera=tuple(sorted({**dict(p.camera), "sun_dir_lvlh": d}.items())))


def _check_background(v):
    if v not in BACKGROUNDS:
        raise ValueError(f"unknown background; available: {', '.join(BACKGROUNDS)}")


def _check_renderer(v):
    if v not in ("fast", "moderngl"):
        raise ValueError("unknown camera renderer; available: fast, moderngl")


def _check_distortion_file(v):
    read_distortion_file(v)


_add("mean_motion_radps", "rad/s", "mean motion n of the target's circular orbit (CW model)", (_orbit_n_get, _top("n_radps")[1]),
     0.0, 0.01, lo_open=True)
_add("altitude_km", "km", "altitude of a circular orbit about the Earth (sets mean_motion_radps)", (_altitude_get, _altitude_set),
     100.0, 400_000.0)
_add("dt_s", "s", "simulation time step", _top("dt_s"), 1e-6, 10.0)
_add("max_time_s", "s", "time limit per trial (a trial still running then is a timeout)", _top("max_time_s"), 0.0, 1e9, lo_open=True)
_add("laser_abs_error_m", "m", "laser additive error half-width (uniform)", _field("laser", "abs_error_m"), 0.0, 10.0,
     per_trial=_laser_parts(abs_error_m=lambda c: c))
_add("laser_abs_error_in", "in", "laser additive error half-width (uniform), in inches as the paper gives it",
     (lambda p: p.laser.abs_error_m / IN_M, lambda p, v: replace(p, laser=replace(p.laser, abs_error_m=v * IN_M))),
     0.0, 10.0 / IN_M, per_trial=_laser_parts(abs_error_m=lambda c: c * IN_M))
_add("laser_rel_error", "fraction", "laser multiplicative error half-width (uniform)", _field("laser", "rel_error"), 0.0, 1.0,
     per_trial=_laser_parts(rel_error=lambda c: c))
_add("laser_error", ALIAS_UNIT, "alias: laser_abs_error_in and laser_rel_error set to this one number at once (the paper's "
     "single laser error level: e = 0.1 is +-0.1 in additive and +-10 % multiplicative; drawn once per trial when dispersed)",
     (lambda p: p.laser.rel_error if math.isclose(p.laser.abs_error_m, p.laser.rel_error * IN_M) else None,
      lambda p, v: replace(p, laser=replace(p.laser, abs_error_m=v * IN_M, rel_error=v))),
     0.0, 1.0, per_trial=_laser_parts(abs_error_m=lambda c: c * IN_M, rel_error=lambda c: c))
_add("laser_dropout_prob", "probability", "chance that a laser measurement is lost", _field("laser", "dropout_prob"), 0.0, 1.0,
     per_trial=_laser_parts(dropout_prob=lambda c: c))
_add("thruster_rel_error", "fraction", "thruster relative magnitude error of each burn, half-width (uniform)",
     _field("thruster", "rel_error"), 0.0, 0.5, per_trial=_thruster_parts(lambda th, c: {"rel_error": c}))
_add("thruster_abs_error_mps", "m/s", "thruster additive error of each burn per axis, half-width (uniform)",
     _field("thruster", "abs_error_mps"), 0.0, 1.0, per_trial=_thruster_parts(lambda th, c: {"abs_error_mps": c}))
_add("thruster_abs_error_in_s", "in/s", "thruster additive error of each burn per axis, half-width (uniform), in in/s as the "
     "paper gives it", (lambda p: p.thruster.abs_error_mps / IN_M,
                        lambda p, v: replace(p, thruster=replace(p.thruster, abs_error_mps=v * IN_M))),
     0.0, 1.0 / IN_M, per_trial=_thruster_parts(lambda th, c: {"abs_error_mps": c * IN_M}))
_add("thruster_error", ALIAS_UNIT, "alias: thruster_rel_error and thruster_abs_error_in_s set to this one number at once "
     "(the paper's single thruster error level; drawn once per trial when dispersed)",
     (_thruster_error_get, _thruster_error_set), 0.0, 0.5,
     per_trial=_thruster_parts(lambda th, c: {"rel_error": c, "abs_error_mps": c * IN_M}))
_add("min_impulse_mps", "m/s", "smallest velocity change the thrusters deliver per axis", (_min_impulse_get, _min_impulse_set),
     0.0, 1.0,
     per_trial=_thruster_parts(lambda th, c: {"min_speed_mps" if isinstance(th, PaperThruster) else "min_impulse_mps": c}))
_add("max_dv_per_axis_mps", "m/s", "largest velocity change per burn and axis (physical thrusters)",
     _field("thruster", "max_dv_per_burn_mps", PhysicalThruster), 0.0, 100.0, lo_open=True,
     per_trial=_thruster_parts(lambda th, c: {"max_dv_per_burn_mps": c}))
_add("max_speed_l1_mps", "m/s", "largest commanded speed, L1 norm (the paper's thruster clips to it)",
     _field("thruster", "max_speed_l1_mps", PaperThruster), 0.0, 100.0, lo_open=True,
     per_trial=_thruster_parts(lambda th, c: {"max_speed_l1_mps": c}))
_add("imu_vrw_mps_per_sqrt_s", "m/s/sqrt(s)", "accelerometer velocity random walk (MEMS IMU)",
     _field("imu", "vrw_mps_per_sqrt_s", MemsIMU), 0.0, 1.0, per_trial=_imu_parts("vrw_mps_per_sqrt_s"))
_add("imu_bias_mps2", "m/s^2", "1-sigma accelerometer bias, fixed per trial (MEMS IMU)", _field("imu", "bias_mps2", MemsIMU),
     0.0, 1.0, per_trial=_imu_parts("bias_mps2"))
_add("imu_scale_error", "fraction", "1-sigma accelerometer scale-factor error, fixed per trial (MEMS IMU)",
     _field("imu", "scale_error", MemsIMU), 0.0, 0.5, per_trial=_imu_parts("scale_error"))
_add("thrust_accel_mps2", "m/s^2", "acceleration the thrusters give the inspector (sets each burn's duration)",
     _field("imu", "thrust_accel_mps2", MemsIMU), 0.0, 100.0, lo_open=True, per_trial=_imu_parts("thrust_accel_mps2"))
_add("camera_max_range_m", "m", "camera: beyond this range the markers are too small (TOO_FAR dropout)",
     _camera("max_range_m", 15.0), 0.0, 1000.0, lo_open=True)
_add("camera_frame_rate_hz", "Hz", "camera frames per second; a measurement is the latest frame, up to one period old "
     "(0: a frame exactly when measured)", _camera("frame_rate_hz", 0.0), 0.0, 1000.0)
_add("camera_sigma_scale", "factor", "camera: factor on the stated sigma of its calibrated covariance model (weighs the "
     "measurement in the filter; 1 = the fitted model)", _camera("sigma_scale", 1.0), 0.0, 1000.0, lo_open=True)
_add("camera_sun_intensity", "fraction", "camera: sunlight on the target", _camera("sun_intensity", 0.25), 0.0, 10.0)
_add("camera_led_intensity", "fraction", "camera: the inspector's LED on the markers", _camera("led_intensity", 0.9), 0.0, 10.0,
     lo_open=True)
_add("camera_optics", "", "camera: image formation on the rendered frames (exposure, shot and read noise, saturation, "
     "blur, background, sun glare, distortion); off: the renders as they are", _optics("enabled"), 0.0, 1.0, kind=bool)
_add("camera_exposure_s", "s", "camera: exposure time (the renderer's full scale fills the well in 5 ms)",
     _optics("exposure_s"), 0.0, 1.0, lo_open=True)
_add("camera_full_well_e", "e-", "camera: pixel full-well capacity (saturation)", _optics("full_well_e"), 0.0, 1e7,
     lo_open=True)
_add("camera_read_noise_e", "e-", "camera: read noise, 1-sigma per pixel and frame", _optics("read_noise_e"), 0.0, 1e4)
_add("camera_gain", "factor", "camera: analogue gain (1 maps the full well onto the 8-bit ADC's 255)", _optics("gain"),
     0.0, 1000.0, lo_open=True)
_add("camera_psf_sigma_px", "px", "camera: Gaussian point-spread function (defocus, diffraction), 1-sigma",
     _optics("psf_sigma_px"), 0.0, 20.0)
_add("camera_motion_blur", "", "camera: blur along the target's image motion during the exposure",
     _optics("motion_blur"), 0.0, 1.0, kind=bool)
for _i, _k in enumerate(("k1", "k2", "p1", "p2", "k3")):
    _add(f"camera_{_k}", "coefficient", f"camera: lens distortion coefficient {_k} (OpenCV's model; 0 = none)", _distortion(_i),
         -10.0, 10.0)
_add("camera_distortion_file", "", "camera: lens distortion (k1, k2, p1, p2, k3) from an OpenCV FileStorage file "
     "(YAML/XML/JSON with distortion_coefficients)", (lambda p: _optics("distortion_file")[0](p) or "", _distortion_file_set), 0.0, 0.0,
     kind=str, check_text=_check_distortion_file, text_range="file")
_add("camera_background", "", "camera: what shows behind the target (the R-bar camera looks down at the Earth)",
     _optics("background"), 0.0, 0.0, kind=str, check_text=_check_background, text_range=" | ".join(BACKGROUNDS))
_add("camera_renderer", "", "camera: what renders the scene (fast: the analytic ray caster; moderngl: the GL "
     "rasterizer it is tested against, on llvmpipe or a GPU)", _camera("renderer", "fast"), 0.0, 0.0, kind=str,
     check_text=_check_renderer, text_range="fast | moderngl")
_add("camera_earth_albedo", "fraction", "camera: mean reflectance of the Earth behind the target", _optics("earth_albedo"),
     0.0, 1.0)
_add("camera_sun_angle_deg", "deg", "camera: angle between the optical axis and the sun (lights the target and Earth; "
     "in or near the field: glare)", (_sun_get, _sun_set), 0.0, 180.0)
_add("camera_sun_glare", "fraction", "camera: veiling glare (fraction of full scale) with the sun at the field's edge",
     _optics("sun_glare"), 0.0, 100.0)
_add("camera_sun_glare_falloff_deg", "deg", "camera: outside the field the glare falls tenfold per this angle",
     _optics("sun_glare_falloff_deg"), 0.0, 90.0, lo_open=True)
_add("capture_l1_m", "m", "capture: L1 distance to the port below this, no speed condition (paper)",
     (_paper_only(lambda p: p.capture_l1_m), _top("capture_l1_m")[1]), 0.0, 10.0, lo_open=True)
_add("capture_radius_m", "m", "capture: within this distance of the port (Euclidean)",
     (_physical_only(lambda p: p.capture_radius_m), _top("capture_radius_m")[1]), 0.0, 10.0, lo_open=True)
_add("contact_speed_max_mps", "m/s", "capture: at no more than this speed (faster is a hard-contact collision)",
     (_physical_only(lambda p: p.contact_speed_max_mps), _top("contact_speed_max_mps")[1]), 0.0, 10.0, lo_open=True)
_add("keepout_radius_m", "m", "entering this sphere about the CW origin (the target body) is a collision",
     (_physical_only(lambda p: p.keepout_radius_m), _top("keepout_radius_m")[1]), 0.0, 100.0)
_add("approach_cone_deg", "deg", "approach-cone half-angle about the docking axis (diagnostic: counted, not enforced)",
     _top("approach_cone_deg"), 0.0, 90.0, lo_open=True)
_add("approach_cone_range_m", "m", "the approach cone is checked within this distance of the port", _top("approach_cone_range_m"),
     0.0, 1e6)
_add("kalman_q_m2", "m^2", "Kalman filter: process noise per call", _field("kalman", "q_m2"), 0.0, 1e6)
_add("kalman_r_m2", "m^2", "Kalman filter: measurement variance (where it does not use the sensor's stated sigma)",
     _field("kalman", "r_m2"), 0.0, 1e6, lo_open=True)
_add("kalman_p0_m2", "m^2", "Kalman filter: initial variance", _field("kalman", "p0_m2"), 0.0, 1e6, lo_open=True)
_add("kalman_use_reported_sigma", "", "Kalman filter: weigh each measurement by the sigma the sensor states with it",
     _field("kalman", "use_reported_sigma"), 0.0, 1.0, kind=bool)

# truth beyond CW (listed last: a study's per-trial draws of the parameters above are made in listing order)
_add("truth_model", "", "truth dynamics: cw (the CW state transition), two-body (both orbits, the target's possibly eccentric) "
     "or j2 (two-body plus the Earth's J2); drag is on where atmosphere_density_kg_per_m3 or atmosphere_model says",
     _truth("model"), 0.0, 0.0, kind=str, check_text=_choice(TRUTH_MODELS), text_range=" | ".join(TRUTH_MODELS))
_add("eccentricity", "", "eccentricity of the target's orbit (it starts at perigee; two-body and j2 truth)",
     _truth("eccentricity"), 0.0, 0.5)
_add("inclination_deg", "deg", "inclination of the target's orbit (RAAN 0; matters for J2 and the rotating atmosphere)",
     _truth("inclination_deg"), 0.0, 180.0)
_add("atmosphere_model", "", "drag's air density: constant (atmosphere_density_kg_per_m3 everywhere) or exponential "
     "(Vallado's table of density against altitude)", _truth("atmosphere"), 0.0, 0.0, kind=str,
     check_text=_choice(ATMOSPHERES), text_range=" | ".join(ATMOSPHERES))
_add("atmosphere_density_kg_per_m3", "kg/m^3", "air density for drag (constant model; 0: no drag), or the exponential "
     "model's density at the target's initial altitude (0: the table's own)", _truth("density_kg_per_m3"), 0.0, 1.0,
     per_trial=_truth_parts("density_kg_per_m3"))
_add("chaser_ballistic_m2_per_kg", "m^2/kg", "the inspector's ballistic coefficient C_D A / m (drag)",
     _truth("chaser_ballistic_m2_per_kg"), 0.0, 100.0, per_trial=_truth_parts("chaser_ballistic_m2_per_kg"))
_add("target_ballistic_m2_per_kg", "m^2/kg", "the target's ballistic coefficient C_D A / m (drag)",
     _truth("target_ballistic_m2_per_kg"), 0.0, 100.0, per_trial=_truth_parts("target_ballistic_m2_per_kg"))



def _cw_kalman(field: str):
    """get/set of `profile.cw_kalman.<field>`, in the profiles whose navigation can run the filter (not `paper`'s
    frozen velocity); the process noise as the filter runs with it (its default depends on the truth model)."""
    get, set_ = _field("cw_kalman", field)

    def value(p):
        if p.frozen_velocity:
            return None
        return p.cw_kalman.accel_psd(p.truth.model) if field == "accel_psd_m2_per_s3" else get(p)

    return value, set_


# the cw-kalman filter's tuning for truth beyond CW
_add("cw_kalman_accel_psd_m2_per_s3", "m^2/s^3", "cw-kalman: white acceleration noise per axis, power spectral density "
     "(accelerations its CW model lacks; default 0 under truth_model = cw, under the others 3e-10, or 0 with "
     "cw_kalman_drag_bias)",
     _cw_kalman("accel_psd_m2_per_s3"), 0.0, 1.0)
_add("cw_kalman_drag_bias", "", "cw-kalman: estimate a constant acceleration bias (differential drag) as three more states",
     _cw_kalman("drag_bias"), 0.0, 1.0, kind=bool)
_add("cw_kalman_drag_bias_sigma_mps2", "m/s^2", "cw-kalman: prior 1-sigma of the acceleration bias state along-track "
     "(a tenth of it radially and cross-track)",
     _cw_kalman("drag_bias_sigma_mps2"), 0.0, 1.0, lo_open=True)

# propellant and the far-range lidar (listed after the others: a study's per-trial draws are made in listing order,
# so the draws of the parameters above stay what they were)
_add("isp_s", "s", "thrusters' specific impulse (propellant_kg by the rocket equation; 70 s: cold-gas nitrogen)",
     _top("isp_s"), 0.0, 1e5, lo_open=True)
_add("chaser_mass_kg", "kg", "the inspector's initial mass (propellant_kg by the rocket equation)", _top("chaser_mass_kg"),
     0.0, 1e6, lo_open=True)
_add("lidar_range_sigma_m", "m", "lidar: 1-sigma of the range, constant part (Gaussian)", _field("lidar", "range_sigma_m"),
     0.0, 100.0, per_trial=_lidar_parts("range_sigma_m"))
_add("lidar_range_sigma_rel", "fraction", "lidar: 1-sigma of the range, part proportional to the range (in quadrature "
     "with the constant part)", _field("lidar", "range_sigma_rel"), 0.0, 0.5, per_trial=_lidar_parts("range_sigma_rel"))
_add("lidar_bearing_sigma_rad", "rad", "lidar: 1-sigma of the azimuth and of the elevation (Gaussian)",
     _field("lidar", "bearing_sigma_rad"), 0.0, 0.1, per_trial=_lidar_parts("bearing_sigma_rad"))
_add("lidar_max_range_m", "m", "lidar: no return beyond this range", _field("lidar", "max_range_m"), 0.0, 1e6,
     lo_open=True, per_trial=_lidar_parts("max_range_m"))
_add("lidar_handover_range_m", "m", "lidar+laser: the laser's fixes join the lidar's once the lidar reads a range "
     "inside this", _top("lidar_handover_range_m"), 0.0, 1e6)
_add("passive_safety_orbits", "orbits", "passive safety: a state is unsafe when its free drift (no further burn, the "
     "truth model) enters the keep-out sphere (or passive_safety_radius_m's) within this many orbits (0: not checked)",
     _top("passive_safety_orbits"),
     0.0, 10.0)
_add("passive_safety_check_s", "s", "passive safety: checked at the controller's steps, at most once in this time",
     _top("passive_safety_check_s"), 0.0, 1e5, lo_open=True)
_add("passive_safety_range_m", "m", "passive safety: nothing is unsafe within this distance of the port (the final approach)",
     _top("passive_safety_range_m"), 0.0, 1e6)
_add("passive_safety_radius_m", "m", "passive safety: the sphere about the target the free drift must stay out of (0: "
     "the keep-out sphere; operations use tens to hundreds of metres)", _top("passive_safety_radius_m"), 0.0, 1e5)

TRUTH_PARAMS = ("eccentricity", "inclination_deg", "atmosphere_model", "atmosphere_density_kg_per_m3",
                "chaser_ballistic_m2_per_kg", "target_ballistic_m2_per_kg")
"""The settings of truth beyond CW (meaningless, and refused, with ``truth_model = cw``)."""

PARAMS: dict[str, Param] = {p.name: p for p in _P}
"""Every model parameter by name."""

_EXCLUSIVE = (("mean_motion_radps", "altitude_km"), ("laser_error", "laser_abs_error_m"), ("laser_error", "laser_rel_error"),
              ("laser_error", "laser_abs_error_in"), ("laser_abs_error_m", "laser_abs_error_in"),
              *itertools.combinations(("thruster_abs_error_mps", "thruster_abs_error_in_s", "thruster_error"), 2),
              ("thruster_error", "thruster_rel_error"),
              *(("camera_distortion_file", f"camera_{k}") for k in ("k1", "k2", "p1", "p2", "k3")))


def lookup(name: str, profile) -> Param:
    """The parameter `name` of `profile` (ParamError if unknown, or absent from that profile's models)."""
    if name not in PARAMS:
        near = [n for n in PARAMS if name.split("_")[0] in n] or list(PARAMS)
        raise ParamError(f"unknown model parameter {name!r}; parameters include {', '.join(near[:8])} "
                         "(`proxops params` lists them all)")
    p = PARAMS[name]
    if p.get(profile) is None:
        raise ParamError(f"model parameter {name!r} does not exist in the {profile.name} profile's models "
                         f"(`proxops params --profile {profile.name}` lists its parameters)")
    return p


def available(profile) -> list[Param]:
    """The parameters `profile` has, in listing order."""
    return [p for p in _P if p.get(profile) is not None]


def values(profile) -> dict[str, float | bool]:
    """Every parameter's value in `profile` (what a run actually used)."""
    return {p.name: _plain(p.get(profile)) for p in available(profile)}


def _plain(v):
    return v if isinstance(v, (bool, str)) or v is None else float(v)


def check_exclusive(names) -> None:
    """Refuse two names that set the same model setting (e.g. mean_motion_radps and altitude_km)."""
    names = set(names)
    for a, b in _EXCLUSIVE:
        if a in names and b in names:
            raise ParamError(f"{a} and {b} set the same model setting; give one", b)


def validate(profile, settings: dict) -> dict:
    """The settings, each checked against `profile` (ParamError naming the first bad one)."""
    check_exclusive(settings)
    out = {}
    for name, v in settings.items():
        try:
            out[name] = lookup(name, profile).check(v)
        except ParamError as e:
            raise ParamError(str(e), name) from None
    return out


def apply(profile, settings: dict):
    """`profile` with `settings` ({name: value}) applied, validated (each alone, then together)."""
    for name, v in validate(profile, settings).items():
        profile = PARAMS[name].set(profile, v)
    port_m = math.hypot(*profile.port_lvlh_m)
    if profile.keepout_radius_m is not None and profile.keepout_radius_m >= port_m and "keepout_radius_m" in settings:
        raise ParamError(f"keepout_radius_m = {profile.keepout_radius_m:g} m reaches the docking port ({port_m:g} m from the "
                         "CW origin): no trial could dock", "keepout_radius_m")
    _check_truth(profile, settings)
    _check_passive_safety(profile, settings)
    given = [n for n in ("lidar_handover_range_m", "lidar_max_range_m") if n in settings]
    if given and profile.lidar_handover_range_m > profile.lidar.max_range_m:
        raise ParamError(f"lidar_handover_range_m = {profile.lidar_handover_range_m:g} m exceeds lidar_max_range_m = "
                         f"{profile.lidar.max_range_m:g} m: the lidar never reads a range that far", given[0])
    th = profile.thruster
    top = getattr(th, "max_dv_per_burn_mps", None) or getattr(th, "max_speed_l1_mps", None)
    if ("min_impulse_mps" in settings or "max_dv_per_axis_mps" in settings) and _min_impulse_get(profile) > top:
        raise ParamError(f"min_impulse_mps = {_min_impulse_get(profile):g} m/s exceeds the largest burn ({top:g} m/s): "
                         "the thrusters could never fire", "min_impulse_mps")
    return profile


def _check_passive_safety(profile, settings) -> None:
    """Refuse passive safety where it cannot be checked (no keep-out sphere or free dynamics, a sphere of radius 0),
    its settings without it, and a sphere smaller than the keep-out sphere."""
    given = [n for n in ("passive_safety_check_s", "passive_safety_range_m", "passive_safety_radius_m") if n in settings]
    if profile.passive_safety_orbits <= 0.0:
        if given:
            raise ParamError(f"{given[0]} is set but passive_safety_orbits is 0, so passive safety is not checked; set "
                             "passive_safety_orbits as well", given[0])
        return
    if profile.keepout_radius_m is None or profile.frozen_velocity:
        raise ParamError(f"passive_safety_orbits = {profile.passive_safety_orbits:g} needs a keep-out sphere and free "
                         f"dynamics, and the {profile.name} profile has neither (no keepout_radius_m, velocities held "
                         "between burns)", "passive_safety_orbits")
    radius = profile.passive_safety_radius_m
    if 0.0 < radius < profile.keepout_radius_m:
        raise ParamError(f"passive_safety_radius_m = {radius:g} m is inside the keep-out sphere "
                         f"({profile.keepout_radius_m:g} m), which every trial must stay out of anyway; give a larger "
                         "sphere, or 0 for the keep-out sphere", "passive_safety_radius_m")
    if radius == 0.0 and profile.keepout_radius_m <= 0.0:
        raise ParamError("passive_safety_orbits is set but the keep-out sphere has radius 0 and passive_safety_radius_m "
                         "is 0: there is no sphere to keep the drift out of", "passive_safety_orbits")


def _check_truth(profile, settings) -> None:
    """Refuse settings of truth beyond CW under the CW truth (they would do nothing) and a target orbit whose
    perigee is inside the atmosphere's lowest layers."""
    truth = getattr(profile, "truth", None)
    if truth is None or profile.frozen_velocity:
        return
    given = [name for name in TRUTH_PARAMS if name in settings]
    if truth.model == "cw" and given:
        raise ParamError(f"{given[0]} is set but truth_model is cw, which has no such effect (a circular target, no "
                         "perturbation); set truth_model = two-body or j2 as well", given[0])
    a_m = (MU_EARTH_M3PS2 / profile.n_radps**2) ** (1.0 / 3.0)
    perigee = a_m * (1.0 - truth.eccentricity) - EARTH_RADIUS_M
    if perigee < MIN_PERIGEE_ALTITUDE_M and ("eccentricity" in settings or truth.eccentricity > 0.0):
        raise ParamError(f"eccentricity = {truth.eccentricity:g} puts the target's perigee at {perigee / 1000.0:.0f} km "
                         f"altitude (a = {a_m / 1000.0:.0f} km), below {MIN_PERIGEE_ALTITUDE_M / 1000.0:.0f} km",
                         "eccentricity")


def check_dispersible(name: str, profile) -> Param:
    """The parameter `name` of `profile` if it may be drawn per trial (ParamError naming the ones that may otherwise)."""
    p = lookup(name, profile)
    if name in TRUTH_PARAMS and profile.truth.model == "cw":
        raise ParamError(f"model parameter {name!r} is drawn per trial but truth_model is cw, which has no such effect; "
                         "set truth_model = two-body or j2", name)
    if p.per_trial is None:
        per = ", ".join(q.name for q in available(profile) if q.per_trial is not None)
        raise ParamError(f"model parameter {name!r} holds for a whole run and cannot differ per trial; "
                         f"parameters that can: {per}")
    return p


def trial_components(components: dict, trial_params: dict[str, np.ndarray]) -> dict:
    """The components ({"sensor", "thruster", "imu"}) with per-trial values ((n,) arrays) in place of their settings."""
    for name, vals in trial_params.items():
        components = PARAMS[name].per_trial(components, np.asarray(vals, np.float64)[:, None])
    return components


def unused_by(settings, sensor: str, filter: str) -> list[str]:
    """The names in `settings` that the chosen sensor and filter never read (set, recorded, but without effect)."""
    unused = []
    for name in settings:
        if (name.startswith("laser_") and "laser" not in sensor) or (name.startswith("camera_") and "camera" not in sensor) \
                or (name.startswith("lidar_") and "lidar" not in sensor) \
                or (name == "lidar_handover_range_m" and sensor != "lidar+laser") \
                or (name.startswith("kalman_") and filter != "kalman") \
                or (name.startswith("cw_kalman_") and filter != "cw-kalman"):
            unused.append(name)
    return unused


def parse_assignment(text: str) -> tuple[str, float | bool]:
    """``NAME=VALUE`` from the command line: VALUE a number, true or false."""
    name, sep, raw = text.partition("=")
    name, raw = name.strip(), raw.strip()
    if not sep or not name or not raw:
        raise ParamError(f"expected NAME=VALUE, got {text!r}")
    if raw.lower() in ("true", "false"):
        return name, raw.lower() == "true"
    try:
        value = int(raw) if raw.lstrip("+-").isdigit() else float(raw)
    except ValueError:
        return name, raw  # text: the parameter's own check says whether it takes text
    return name, value
