"""The named model profiles: `paper` reproduces the published tables, `physical` does the study right.

Each default lives here once; docs/model.md gives the reasons for the `paper` reading.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from proxops.cw import mean_motion
from proxops.gnc.controllers import deliberative, reactive
from proxops.gnc.cw_kalman import CWKalmanSettings
from proxops.gnc.estimators import ESTIMATORS, RandomWalkKalman
from proxops.truth.camera.optics import REFERENCE_EXPOSURE_S, Optics
from proxops.truth.dynamics import TruthSettings
from proxops.truth.imu import MemsIMU, PerfectIMU
from proxops.truth.sensors import SENSORS, LaserSensor, LidarSensor
from proxops.truth.thrusters import PaperThruster, PhysicalThruster, Thruster
from proxops.units import CM_M, IN_M


@dataclass(frozen=True)
class Profile:
    """A complete set of model choices and constants (SI)."""

    name: str
    n_radps: float
    dt_s: float
    port_lvlh_m: tuple[float, float, float]
    frozen_velocity: bool
    """True: the position is mapped with the CW closed form but the velocity changes only at burns."""
    thruster: Thruster
    imu: PerfectIMU | MemsIMU = field(default_factory=PerfectIMU)
    """How each burn's delta-v is reported to navigation."""
    laser: LaserSensor = field(default_factory=LaserSensor)
    lidar: LidarSensor = field(default_factory=LidarSensor)
    """The far-range lidar (`lidar` and `lidar+laser` sensors)."""
    lidar_handover_range_m: float = 15.0
    """`lidar+laser`: the laser joins the lidar inside this range, m."""
    isp_s: float = 70.0
    """The thrusters' specific impulse, s (the `propellant_kg` metric): cold-gas nitrogen's class."""
    chaser_mass_kg: float = 50.0
    """The inspector's initial mass, kg (the `propellant_kg` metric): a small inspector satellite."""
    kalman: RandomWalkKalman = field(default_factory=RandomWalkKalman)
    controller_params: dict = field(default_factory=dict)
    """Controller name -> the parameter object its factory receives (`ControllerContext.params`)."""
    max_time_s: float = 1500.0
    capture_every_step: bool = True
    """False: capture is tested only when the controller is called (after each Sense-Plan-Act cycle)."""
    capture_l1_m: float | None = None
    """Paper capture: L1 distance to the port below this, no speed condition."""
    capture_radius_m: float = 1.0 * CM_M
    contact_speed_max_mps: float = 3.0 * CM_M
    keepout_radius_m: float | None = None
    """Penetrating this sphere around the CW origin (the target body) is a collision."""
    approach_cone_deg: float = 30.0
    """Half-angle of the approach cone about the docking axis (a diagnostic: violations are counted, not enforced)."""
    approach_cone_range_m: float = 1.0
    """The cone is checked within this distance of the port."""
    passive_safety_orbits: float = 0.0
    """Passive safety: a state is unsafe when its free drift (no further burn) enters the keep-out sphere (or the
    sphere of `passive_safety_radius_m`) within
    this many orbits (0: not checked; `proxops.models.decisions.passive_check`)."""
    passive_safety_check_s: float = 60.0
    """Passive safety is checked at the controller's steps, at most once in this time (between checks a step counts
    as the last check found it)."""
    passive_safety_range_m: float = 1.0
    """Within this distance of the port nothing is unsafe (the final approach): passive safety is not checked there."""
    passive_safety_radius_m: float = 0.0
    """The sphere about the CW origin the free drift must stay out of (0: the keep-out sphere)."""
    camera: tuple[tuple[str, float], ...] = ()
    """Camera sensor settings that differ from `CameraOptions`' defaults, as sorted (name, value) pairs."""
    camera_pipeline: str = "camera-centroids"
    """The pipeline the sensor named plain ``camera`` runs: "camera-centroids" or "camera-circles"."""
    camera_circles: tuple[tuple[str, object], ...] = ()
    """`CirclesOptions` settings that differ from their defaults (the circle pipeline), as (name, value) pairs."""
    truth: TruthSettings = field(default_factory=TruthSettings)
    """The truth model and the target's orbit (CW by default; `proxops.truth.dynamics`)."""
    cw_kalman: CWKalmanSettings = field(default_factory=CWKalmanSettings)
    """The cw-kalman filter's process noise and bias state (`proxops.gnc.cw_kalman`)."""

    def with_params(self, settings: dict) -> Profile:
        """The same profile with named model parameters changed (`proxops.params`; validated)."""
        from proxops import params

        return params.apply(self, settings) if settings else self

    def with_dt(self, dt_s: float | None) -> Profile:
        return self if dt_s is None else replace(self, dt_s=dt_s)

    def with_approach(self, approach: str) -> Profile:
        """The same profile with the docking port facing +x ("rbar") or +y ("vbar")."""
        if approach not in APPROACH_PORTS_M:
            raise KeyError(f"unknown approach {approach!r}; available: {', '.join(APPROACH_PORTS_M)}")
        return replace(self, port_lvlh_m=APPROACH_PORTS_M[approach])

    def estimator(self, name: str):
        """The estimator registered as `name` (`proxops.gnc.estimators.ESTIMATORS`), with this profile's tuning."""
        if name not in ESTIMATORS:
            raise KeyError(f"unknown filter {name!r}; available: {', '.join(ESTIMATORS)}")
        return ESTIMATORS[name].build(self)

    def sensor(self, name: str, camera_target: str | None = None):
        """The sensor registered as `name` (`proxops.truth.sensors.SENSORS`); camera sensors render
        `camera_target` (a model file) or the default target."""
        if name not in SENSORS:
            raise KeyError(f"unknown sensor {name!r}; available: {', '.join(SENSORS)}")
        return SENSORS[name].build(self, camera_target)


PORT_RBAR_M = (5.0 * IN_M, 0.0, 0.0)
"""The docking port: 5 in from the CW origin on x (the paper's geometry)."""

APPROACH_PORTS_M = {"rbar": PORT_RBAR_M, "vbar": (0.0, 5.0 * IN_M, 0.0)}

PAPER_CAMERA_EXPOSURE_S = 3e-4
"""The paper profile's camera exposure (its gain keeps the 5 ms reference's brightness): the best fit of the
image noise to the authors' published reactive camera+Kalman log (docs/camera.md)."""

PAPER = Profile(
    name="paper",
    n_radps=0.0011596575,
    dt_s=0.1,
    port_lvlh_m=PORT_RBAR_M,
    frozen_velocity=True,
    thruster=PaperThruster(),
    controller_params={"deliberative": deliberative.PAPER_PARAMS, "reactive": reactive.PAPER_PARAMS},
    capture_every_step=False,
    capture_l1_m=0.5 * IN_M,
    camera_pipeline="camera-circles",  # the authors' pipeline, with its truth-leaking fallback
    camera_circles=(("fallback", True),),
    # image noise fitted to the authors' published camera+Kalman log (`proxops.truth.camera.calibrate.fit_exposure`):
    # 0.3 ms at gain 16.7: the 5 ms reference's brightness with 4.1 times its relative shot noise
    camera=(("optics", Optics(enabled=True, exposure_s=PAPER_CAMERA_EXPOSURE_S,
                              gain=REFERENCE_EXPOSURE_S / PAPER_CAMERA_EXPOSURE_S)),),
)

PAPER_TARGET_SMA_M = 6_667_445.0
"""Semi-major axis whose mean motion (eq. 3) is the paper's n = 0.0011596575 rad/s."""

PHYSICAL = Profile(
    name="physical",
    n_radps=mean_motion(PAPER_TARGET_SMA_M),
    dt_s=0.1,
    port_lvlh_m=PORT_RBAR_M,
    frozen_velocity=False,
    thruster=PhysicalThruster(),
    imu=MemsIMU(),
    kalman=RandomWalkKalman(use_reported_sigma=True),  # R from each measurement's stated sigma
    controller_params={"deliberative": deliberative.PHYSICAL_PARAMS, "reactive": reactive.PHYSICAL_PARAMS},
    keepout_radius_m=4.5 * IN_M,  # the port plate stands 0.5 in proud of a 4.5 in target body
    camera=(("optics", Optics(enabled=True)),),  # a real camera's exposure, noise, blur, Earth behind the target
)

PROFILES = {p.name: p for p in (PAPER, PHYSICAL)}


def get(name: str) -> Profile:
    if name not in PROFILES:
        raise KeyError(f"unknown profile {name!r}; available: {', '.join(PROFILES)}")
    return PROFILES[name]
