"""Every component of one configuration, built once: what a step runs (`Model`)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from proxops import profiles
from proxops.gnc import controllers
from proxops.gnc.navigation import Navigator
from proxops.sim.config import MAX_STEPS, RunConfig, StepCapError
from proxops.sim.outcomes import NEAR_PORT_M
from proxops.truth.dynamics import CWPropagator, OrbitPropagator, propagator

GLIDE_STEPS = 128
"""The longest coast the compiled loops clear in one piece (a longer one is cleared piece by piece)."""

PASSIVE_STEP_S = 10.0
"""Passive safety's prediction step, s: the CW map over it, or one Runge-Kutta step of truth beyond CW
(`proxops.models.decisions.drift_enters`)."""


@dataclass(frozen=True)
class Model:
    """Every component of one configuration, built once: what `step` runs.

    Build it with `Model.build(cfg)`; `sensor` and `controller` may be replaced
    by your own objects (`dataclasses.replace`).
    """

    cfg: RunConfig
    """The configuration it was built from."""
    profile: profiles.Profile
    """The resolved profile: every model constant, with the configuration's settings applied."""
    sensor: object
    """The position sensor (``measure(r_lvlh_m, v_lvlh_mps, stream, step) -> MeasurementBatch``)."""
    navigator: Navigator
    """Navigation: the estimator and the dead-reckoned velocity."""
    controller: object
    """The controller (`proxops.gnc.controllers.Controller`)."""
    propagator: CWPropagator | OrbitPropagator
    """The truth propagator: the CW state transition over one step, or truth beyond CW (its ``kind`` says which)."""
    max_steps: int
    """The time limit in steps."""

    @classmethod
    def build(cls, cfg: RunConfig, *, sensor=None, controller=None) -> Model:
        """Build every component of `cfg` once (loading its plugin file if it names one).

        Parameters
        ----------
        cfg : RunConfig
            The configuration.
        sensor, controller : object, optional
            Your own sensor or controller object instead of the ones `cfg` names.

        Raises
        ------
        StepCapError
            When the time limit over the time step is more than `MAX_STEPS` steps.
        ValueError
            When the controller's parameters are rejected by its parameter model.
        """
        prof = cfg.resolved_profile()
        max_time = prof.max_time_s if cfg.max_time_s is None else cfg.max_time_s
        steps = max_time / prof.dt_s
        if not (np.isfinite(steps) and steps <= MAX_STEPS):
            raise StepCapError(f"max_time_s / dt_s = {max_time:g} / {prof.dt_s:g} s is {steps:.3g} steps, over the cap of "
                             f"{MAX_STEPS:,} steps per trial; use a larger dt or a shorter time limit")
        if cfg.plugin is not None and controller is None:
            from proxops.gnc import plugins

            plugins.load(cfg.plugin)
        ctl_params = controllers.resolve_params(cfg.arch, prof.controller_params.get(cfg.arch), dict(cfg.arch_params))
        ctx = controllers.ControllerContext(prof.name, prof.n_radps, prof.dt_s, prof.port_lvlh_m, ctl_params)
        sensor = prof.sensor(cfg.sensor, cfg.camera_target) if sensor is None else sensor
        return cls(
            cfg=cfg,
            profile=prof,
            sensor=sensor,
            navigator=Navigator.for_sensor(prof.estimator(cfg.filter), prof.n_radps, prof.dt_s, sensor, prof.frozen_velocity),
            controller=controllers.make(cfg.arch, ctx) if controller is None else controller,
            propagator=propagator(prof.truth, prof.n_radps, prof.dt_s, prof.frozen_velocity),
            max_steps=int(round(max_time / prof.dt_s)),
        )

    @property
    def dt_s(self) -> float:
        """The time step, s."""
        return self.profile.dt_s

    @cached_property
    def port_lvlh_m(self) -> np.ndarray:
        """The docking port, m (built once: the capture test reads it every step)."""
        return np.asarray(self.profile.port_lvlh_m, dtype=np.float64)

    @cached_property
    def docking_axis(self) -> np.ndarray:
        """Unit vector from the CW origin through the port: the approach cone's axis."""
        return self.port_lvlh_m / np.linalg.norm(self.port_lvlh_m)

    @cached_property
    def coast_bounds(self) -> np.ndarray:
        """How far coasts of up to `GLIDE_STEPS` steps can move a state (`proxops.cw.coast_bounds`): what the
        compiled loops need to tell a coast with nothing to decide before its last step (`proxops._nb.quiet`)."""
        from proxops.cw import coast_bounds

        return coast_bounds(self.propagator._phi_t, self.profile.frozen_velocity, GLIDE_STEPS)

    @cached_property
    def decisions(self) -> tuple[np.ndarray, np.ndarray]:
        """``(values, flags)``: what `proxops.models.decisions.limits` builds the step's decisions from (the cone,
        the speed diagnostic's reach, the capture criteria, the keep-out radius, the time limit)."""
        prof = self.profile
        values = np.array([self.cone_cos, float(prof.approach_cone_range_m), NEAR_PORT_M,
                           -1.0 if prof.capture_l1_m is None else prof.capture_l1_m, float(prof.capture_radius_m),
                           float(prof.contact_speed_max_mps), -1.0 if prof.keepout_radius_m is None else prof.keepout_radius_m,
                           float(self.max_steps), *self.passive_safety])
        flags = np.array([prof.frozen_velocity, prof.capture_every_step, prof.capture_l1_m is not None], np.bool_)
        return values, flags

    @cached_property
    def passive_safety(self) -> tuple[float, float, float, float, float]:
        """Passive safety's limits (`proxops.models.decisions.Limits`): the free drift's length in prediction steps
        (0: not checked), the steps between checks, the range of the port within which nothing is unsafe, the
        prediction step, s (`PASSIVE_STEP_S`), and the radius of the sphere the drift must stay out of (the keep-out
        sphere's, or `Profile.passive_safety_radius_m`)."""
        prof = self.profile
        radius = prof.passive_safety_radius_m or prof.keepout_radius_m or 0.0
        horizon_s = prof.passive_safety_orbits * 2.0 * math.pi / prof.n_radps
        steps = math.ceil(horizon_s / PASSIVE_STEP_S - 1e-9) if prof.passive_safety_orbits > 0.0 else 0
        every = max(1, math.ceil(prof.passive_safety_check_s / prof.dt_s - 1e-9))
        return float(steps), float(every), float(prof.passive_safety_range_m), PASSIVE_STEP_S, float(radius)

    @property
    def passive_safety_on(self) -> bool:
        """Whether passive safety is checked (`Profile.passive_safety_orbits` > 0)."""
        return self.passive_safety[0] > 0

    @cached_property
    def drift_map(self) -> np.ndarray:
        """The CW state transition over `PASSIVE_STEP_S`, transposed for row vectors (`proxops.cw.stm`): passive
        safety's free drift under CW truth."""
        from proxops.cw import stm

        return stm(self.profile.n_radps, PASSIVE_STEP_S).T.copy()

    @cached_property
    def cone_cos(self) -> float:
        """Cosine of the approach cone's half-angle (the cone-violation diagnostic)."""
        return math.cos(math.radians(self.profile.approach_cone_deg))

    @property
    def mode_names(self) -> tuple[str, ...]:
        """The names of the controller's mode codes."""
        return controllers.mode_names(self.controller)

    def components(self, trial_params: dict[str, np.ndarray] | None = None) -> dict:
        """The sensor, thrusters, IMU and truth propagator ({"sensor", "thruster", "imu", "propagator"}), with
        per-trial parameter values ({name: (n,) array}) in place of their settings where given."""
        parts = {"sensor": self.sensor, "thruster": self.profile.thruster, "imu": self.profile.imu,
                 "propagator": self.propagator}
        if not trial_params:
            return parts
        from proxops import params

        return params.trial_components(parts, trial_params)
