"""The batched engine: a typed trial state, one pure step, and the driver that runs trials to their outcomes.

All trials of a batch advance together as arrays shaped (n_trials, ...). One
`step(model, state) -> state` does, for every running trial,
sense -> estimate -> command -> actuate -> propagate -> decide the outcome;
a trial's controller is called when its own hold time expires (a mask).
`simulate` drives `step` until every trial has finished; the Gymnasium
environments (`proxops.gym`) drive the same step one action at a time.

The truth side (state, thrusters, IMU, sensors) and the GNC side (navigation
and controller memory) meet only through `MeasurementBatch`, `NavState`,
`Command` records and the delta-v the IMU reports.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import IntEnum
from functools import cached_property

import numpy as np

from proxops import _jit, profiles
from proxops._jit import select
from proxops._rows import l1, l2
from proxops.gnc import controllers
from proxops.gnc.navigation import Navigator
from proxops.gnc.records import Command
from proxops.rng import Stream, trial_keys
from proxops.truth.dynamics import CWPropagator
from proxops.truth.sensors import Dropout


class Collision(IntEnum):
    """Why a trial's outcome is COLLISION."""

    NONE = 0
    """No collision (the trial did not collide)."""
    KEEPOUT = 1
    """It entered the target's keep-out sphere."""
    HARD_CONTACT = 2
    """It reached the port faster than the profile's contact speed limit."""


COLLISION_NAMES = {c.value: ("" if c is Collision.NONE else c.name.lower()) for c in Collision}
"""`collision_reason` labels by `Collision` code: "", "keepout", "hard_contact"."""

NEAR_PORT_M = 1.0
"""`max_speed_within_1m_mps` is the highest speed within this distance of the port."""

GLIDE_STEPS = 128
"""The longest coast the compiled loops clear in one piece (a longer one is cleared piece by piece)."""


class Outcome(IntEnum):
    """How a trial ended."""

    RUNNING = 0
    """Not finished yet."""
    DOCKED = 1
    """Captured at the port within the profile's capture criteria."""
    COLLISION = 2
    """Collided: see its `Collision` reason."""
    TIMEOUT = 3
    """Reached the time limit without docking."""
    DIVERGED = 4
    """The state became non-finite."""


OUTCOME_NAMES = {o.value: o.name.lower() for o in Outcome if o is not Outcome.RUNNING}
"""Outcome names by code (finished outcomes only): "docked", "collision", "timeout", "diverged"."""

_RUNNING, _DOCKED, _COLLISION, _TIMEOUT, _DIVERGED = (int(o) for o in Outcome)  # plain ints for the hot loop

METRICS = (
    "time_s",
    "fuel_l1_mps",
    "fuel_l2_mps",
    "miss_l2_m",
    "miss_yz_l1_m",
    "contact_speed_l2_mps",
    "contact_speed_l1_mps",
    "n_burns",
    "n_dropouts",
    "n_steps",
    "closest_approach_m",
    "t_closest_s",
    "max_speed_within_1m_mps",
    "n_cone_violations",
)
"""Per-trial metrics, all evaluated at the end of the trial (capture for docked trials).
The last four are diagnostics over the whole trial: the closest approach to the port
and when, the highest speed within 1 m of it (0 if never that close), and the
steps spent inside the approach-cone range but outside the cone.
``miss_yz_l1_m`` is the paper's "distance": the L1 miss across the approach axis
(|y|+|z| for the R-bar approach, |x|+|z| for V-bar)."""

COUNT_METRICS = ("n_burns", "n_dropouts", "n_steps", "n_cone_violations")
"""The integer-valued metrics."""

MAX_STEPS = 10_000_000
"""The most steps one trial may take (its time limit over the time step); more is refused before any work."""

class StepCapError(ValueError):
    """A time limit over a time step that is more steps than `MAX_STEPS`."""


MAX_SEED = 2**63 - 1
"""The largest study seed."""

DROPOUT_NAMES = ("",) + tuple(d.name.lower().replace("_", " ") for d in Dropout if d is not Dropout.NONE)
"""Recorded `dropout` labels by `Dropout` code ("" where a measurement arrived or none was due)."""


@dataclass(frozen=True)
class RunConfig:
    """One cell of a study: which models run, and for how long."""

    profile: str = "physical"
    """The model profile: "paper" or "physical" (`proxops.profiles`)."""
    arch: str = "deliberative"
    """A registered controller's name (`proxops.gnc.controllers.available`)."""
    sensor: str = "exact"
    """A registered sensor's name (`proxops.truth.sensors.SENSORS`)."""
    filter: str = "none"
    """A registered estimator's name (`proxops.gnc.estimators.ESTIMATORS`)."""
    dt_s: float | None = None
    """The time step, s (None: the profile's)."""
    max_time_s: float | None = None
    """The time limit per trial, s (None: the profile's)."""
    approach: str = "rbar"
    """"rbar": the port faces +x (radial), as the authors' code ran the grid; "vbar": +y (along-track)."""
    camera_target: str | None = None
    """Camera sensors: the target model file (JSON, `proxops.scene.target`); None for the shipped one."""
    params: tuple[tuple[str, float | bool], ...] = ()
    """Model parameters set over the profile's values, as (name, value) pairs (`proxops.params`)."""
    arch_params: tuple[tuple[str, object], ...] = ()
    """The controller's parameters set over the profile's, as (name, value) pairs (its declared parameter model)."""
    plugin: str | None = None
    """A Python file that registers the controller `arch` (`proxops.gnc.plugins`)."""

    def resolved_profile(self) -> profiles.Profile:
        """The profile with this configuration's parameters, time step and approach applied."""
        return profiles.get(self.profile).with_params(dict(self.params)).with_dt(self.dt_s).with_approach(self.approach)

    def to_dict(self) -> dict:
        """The configuration as a JSON-ready dict (parameters as {name: value})."""
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d["params"], d["arch_params"] = dict(self.params), dict(self.arch_params)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> RunConfig:
        """The inverse of `to_dict` (as read back from JSON)."""
        d = dict(d)
        d["params"] = tuple(sorted((d.get("params") or {}).items()))
        d["arch_params"] = controllers.freeze_params(d.get("arch_params") or {})
        return cls(**d)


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
    propagator: CWPropagator
    """The truth propagator (the CW state transition over one step)."""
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
            propagator=CWPropagator(prof.n_radps, prof.dt_s, prof.frozen_velocity),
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
    def cone_cos(self) -> float:
        """Cosine of the approach cone's half-angle (the cone-violation diagnostic)."""
        return math.cos(math.radians(self.profile.approach_cone_deg))

    @property
    def mode_names(self) -> tuple[str, ...]:
        """The names of the controller's mode codes."""
        return controllers.mode_names(self.controller)

    def components(self, trial_params: dict[str, np.ndarray] | None = None) -> dict:
        """The sensor, thrusters and IMU ({"sensor", "thruster", "imu"}), with per-trial parameter values
        ({name: (n,) array}) in place of their settings where given."""
        parts = {"sensor": self.sensor, "thruster": self.profile.thruster, "imu": self.profile.imu}
        if not trial_params:
            return parts
        from proxops import params

        return params.trial_components(parts, trial_params)


class Telemetry:
    """What happened in the step just taken, per trial of the state ((n_trials, ...) arrays).

    Attributes
    ----------
    step : (n,) int
        The step these values belong to (t = step * dt).
    r_lvlh_m, v_lvlh_mps : (n, 3)
        Truth at that step, the velocity after its burn.
    est_r_lvlh_m, est_v_lvlh_mps : (n, 3)
        The navigation estimate the controller acted on (velocity after the reported burn).
    mode : (n,) int8
        The controller's mode (index into `Model.mode_names`): of this step's command, or of the last one while it holds.
    dv_lvlh_mps : (n, 3)
        Delivered velocity change (0 where no burn).
    fire : (n,) bool
        The thrusters delivered a non-zero change.
    meas_lvlh_m : (n, 3)
        The raw measurement (NaN where none was taken or it dropped out).
    dropout : (n,) int8
        `Dropout` code of a due measurement that did not arrive (0 otherwise).

    The last four are built from the due trials' values when first read, so a
    run that records nothing pays nothing for them.
    """

    __slots__ = ("step", "r_lvlh_m", "v_lvlh_mps", "est_r_lvlh_m", "est_v_lvlh_mps", "mode", "_n", "_sel", "_due", "_cache")

    def __init__(self, step, r, v, est_r, est_v, mode, n, sel=None, dv=None, meas=None):
        self.step, self.r_lvlh_m, self.v_lvlh_mps = step, r, v
        self.est_r_lvlh_m, self.est_v_lvlh_mps, self.mode = est_r, est_v, mode
        self._n, self._sel, self._due, self._cache = n, sel, (dv, meas), {}

    def _due_part(self, j: int):
        dv, meas = self._due
        if j == 0:
            return dv
        if j == 1:
            return np.where(meas.valid[:, None], meas.r_lvlh_m, np.nan)
        return np.where(meas.valid, 0, meas.reason).astype(np.int8)

    def _full(self, j: int, fill, dtype, width: int | None):
        if j not in self._cache:
            shape = (self._n,) if width is None else (self._n, width)
            out = np.full(shape, fill, dtype)
            if self._sel is not None:
                out[self._sel] = self._due_part(j)
            self._cache[j] = out
        return self._cache[j]

    @property
    def dv_lvlh_mps(self) -> np.ndarray:
        return self._full(0, 0.0, np.float64, 3)

    @property
    def fire(self) -> np.ndarray:
        return l1(self.dv_lvlh_mps) > 0.0

    @property
    def meas_lvlh_m(self) -> np.ndarray:
        return self._full(1, np.nan, np.float64, 3)

    @property
    def dropout(self) -> np.ndarray:
        return self._full(2, 0, np.int8, None)


@dataclass(slots=True)
class State:
    """The batched state of n trials: truth, navigation, controller memory, counters, RNG keys.

    Every array has n_trials first. `step` never mutates a State or its arrays; it
    returns a new one (treat a State as immutable: it is a plain slotted record
    rather than a frozen one because it is built at every step). Trials whose
    `outcome` is not RUNNING are frozen.
    """

    trial_id: np.ndarray
    """(n,) int: each trial's id (as in a study's trials table)."""
    step: np.ndarray
    """(n,) int: each trial's step count (time = step * dt)."""
    r_lvlh_m: np.ndarray
    """(n, 3): true position relative to the CW origin, target LVLH frame, m."""
    v_lvlh_mps: np.ndarray
    """(n, 3): true velocity, LVLH, m/s."""
    nav: dict[str, np.ndarray]
    """Navigation's memory: the estimator's arrays (``x_m``, ``started``, ...) and the velocity ``v_mps``."""
    ctrl: dict[str, np.ndarray]
    """The controller's per-trial memory (its ``init_memory``)."""
    imu: dict[str, np.ndarray]
    """The IMU's per-trial constants (scale factor and bias)."""
    keys: dict[str, np.ndarray]
    """Per-trial random keys by subsystem (sensor, thruster, IMU): every draw is a function of key, step and index."""
    next_due: np.ndarray
    """(n,) int: the step at which each trial's controller is called next."""
    mode: np.ndarray
    """(n,) int8: the controller's last mode code."""
    fuel_l1_mps: np.ndarray
    """(n,): delta-v delivered so far, sum of per-axis |dv|, m/s."""
    fuel_l2_mps: np.ndarray
    """(n,): delta-v delivered so far, sum of Euclidean |dv|, m/s."""
    n_burns: np.ndarray
    """(n,) int: burns delivered so far."""
    n_dropouts: np.ndarray
    """(n,) int: due measurements that did not arrive so far."""
    outcome: np.ndarray
    """(n,) int8: the `Outcome` code (RUNNING until decided)."""
    collision: np.ndarray
    """`Collision` code of a trial whose outcome is COLLISION (0 otherwise)."""
    params: dict[str, np.ndarray]
    """Per-trial values of dispersed model parameters (`proxops.params`), (n_trials,) each."""
    closest_m: np.ndarray
    """Closest approach to the docking port so far, m, and the step it happened at (`closest_step`)."""
    closest_step: np.ndarray
    """(n,) int: the step of the closest approach."""
    vmax_near_mps: np.ndarray
    """Highest truth speed within `NEAR_PORT_M` of the port so far (0 until the first such step)."""
    n_cone_violations: np.ndarray
    """Steps taken within the profile's approach-cone range of the port but outside the cone."""
    telemetry: Telemetry | None = field(default=None, repr=False)
    """What happened in the step that made this state (None for an initial state or a selection)."""

    def __len__(self) -> int:
        return self.trial_id.size

    def take(self, index) -> State:
        """The trials selected by `index` (integer indices or a boolean mask), as a new State (telemetry dropped)."""
        return State(**{name: _take(getattr(self, name), index) for name in _STATE_ARRAYS})

    def put(self, index: np.ndarray, rows: State) -> State:
        """A new State with the trials at `index` (integer indices) replaced by `rows` (telemetry dropped)."""
        return State(**{name: _put(getattr(self, name), index, getattr(rows, name)) for name in _STATE_ARRAYS})


_ALL = slice(None)

_STATE_ARRAYS = tuple(f for f in State.__dataclass_fields__ if f != "telemetry")


def _take(value, index):
    if index is _ALL:  # every trial: the arrays themselves (they are never mutated)
        return value
    return {k: a[index] for k, a in value.items()} if isinstance(value, dict) else value[index]


def _put(full, index, part):
    if isinstance(full, dict):
        return {k: _put(a, index, part[k]) for k, a in full.items()}
    out = full.copy()
    out[index] = part
    return out


def _check_shape(name, a, n):
    a = np.asarray(a, dtype=np.float64)
    if a.shape != (n, 3):
        raise ValueError(f"{name} must have shape (n_trials, 3) = ({n}, 3), got {a.shape}")
    return a


def init_state(model: Model, r0_lvlh_m, v0_lvlh_mps=None, *, seed: int = 0, trial_ids=None, draw_ids=None,
               params: dict | None = None) -> State:
    """The state of trials at step 0 (their outcome decided if they start captured).

    Parameters
    ----------
    model : Model
    r0_lvlh_m, v0_lvlh_mps : (n_trials, 3)
        Initial truth position, m, and velocity, m/s (zero if omitted), target LVLH.
    seed : int
        Study seed; with `trial_ids` it fixes every random draw of every trial.
    trial_ids : (n_trials,) int, default 0..n-1
    draw_ids : (n_trials,) int, default `trial_ids`
        What the random draws are keyed on with the seed: trials with the same draw id
        get the same noise (common random numbers: architectures compared pairwise).
    params : {name: (n_trials,) array}, optional
        Per-trial values of model parameters (`proxops.params`, those that may differ per trial).
    """
    n = np.asarray(r0_lvlh_m).shape[0]
    r = _check_shape("r0_lvlh_m", r0_lvlh_m, n).copy()
    v = np.zeros((n, 3)) if v0_lvlh_mps is None else _check_shape("v0_lvlh_mps", v0_lvlh_mps, n).copy()
    ids = np.arange(n, dtype=np.int64) if trial_ids is None else np.asarray(trial_ids, dtype=np.int64)
    if ids.shape != (n,):
        raise ValueError(f"trial_ids must have shape ({n},), got {ids.shape}")
    keepout = model.profile.keepout_radius_m
    if keepout is not None and (l2(r) < keepout).any():
        i = int(np.flatnonzero(l2(r) < keepout)[0])
        raise ValueError(f"initial position {r[i].tolist()} m (trial {int(ids[i])}) is inside the target's keep-out sphere "
                         f"({keepout:g} m around the CW origin)")
    if not 0 <= int(seed) <= MAX_SEED:
        raise ValueError(f"seed must lie in 0..2**63-1, got {seed}")
    draws = ids if draw_ids is None else np.asarray(draw_ids, dtype=np.int64)
    if draws.shape != (n,):
        raise ValueError(f"draw_ids must have shape ({n},), got {draws.shape}")
    trial_params = {}
    if params:
        from proxops import params as model_params

        model_params.check_exclusive(params)
    for name, vals in (params or {}).items():
        p = model_params.check_dispersible(name, model.profile)
        vals = np.asarray(vals, dtype=np.float64)
        if vals.shape != (n,):
            raise ValueError(f"params[{name!r}] must have shape ({n},), got {vals.shape}")
        for value in np.unique(vals).tolist():
            p.check(value)
        trial_params[name] = vals
    keys = trial_keys(seed, draws)
    imu = model.profile.imu
    if trial_params:
        imu = model.components(trial_params)["imu"]
    zeros = np.zeros(n, np.int64)
    closest, closest_step, vmax_near, n_cone = _diagnostics(model, r, v, zeros, None, np.full(n, np.inf), zeros, np.zeros(n), zeros)
    state = State(
        trial_id=ids,
        step=np.zeros(n, np.int64),
        r_lvlh_m=r,
        v_lvlh_mps=v,
        nav=model.navigator.init_memory(r, v),
        ctrl=dict(model.controller.init_memory(n)),
        imu=imu.init_memory(Stream(keys["imu"])),
        keys=keys,
        next_due=np.zeros(n, np.int64),
        mode=np.zeros(n, np.int8),
        fuel_l1_mps=np.zeros(n),
        fuel_l2_mps=np.zeros(n),
        n_burns=np.zeros(n, np.int64),
        n_dropouts=np.zeros(n, np.int64),
        outcome=np.zeros(n, np.int8),
        collision=np.zeros(n, np.int8),
        params=trial_params,
        closest_m=closest,
        closest_step=closest_step,
        vmax_near_mps=vmax_near,
        n_cone_violations=n_cone,
    )
    outcome, collision = _decide(model, state.r_lvlh_m, state.v_lvlh_mps, state.step, state.next_due, state.outcome,
                                 state.collision, None)
    return replace(state, outcome=outcome, collision=collision)


def _decide(model: Model, r, v, steps, next_due, outcome, collision, running) -> tuple[np.ndarray, np.ndarray]:
    """Outcome and `Collision` codes after a step: capture and collision on the truth, then the time limit.

    `running` is the mask of trials still running, or None when all are. The `paper`
    profile tests capture only when a trial's controller is due (after each
    Sense-Plan-Act cycle); the `physical` profile at every step.
    """
    prof = model.profile
    out, why = outcome, collision
    if prof.capture_every_step:
        check = running
    else:
        check = next_due == steps if running is None else running & (next_due == steps)
    if check is None or check.any():
        idx = None if check is None or check.all() else np.flatnonzero(check)
        docked, keepout, hard = _contact(prof, r if idx is None else r[idx], v if idx is None else v[idx], model.port_lvlh_m)
        hit = None if keepout is None else keepout | hard
        if docked.any() or (hit is not None and hit.any()):
            out, why = out.copy(), why.copy()
            at = (lambda m: m) if idx is None else (lambda m: idx[m])
            if hit is not None:
                out[at(hit)] = _COLLISION
                why[at(hard)] = Collision.HARD_CONTACT
                why[at(keepout)] = Collision.KEEPOUT
            out[at(docked)] = _DOCKED
            if hit is not None:
                why[at(docked)] = Collision.NONE
    if steps.size and steps.max() >= model.max_steps:
        late = (steps >= model.max_steps) & (out == _RUNNING)
        if running is not None:
            late &= running
        if late.any():
            out = out.copy() if out is outcome else out
            out[late] = _TIMEOUT
    return out, why


def _contact(prof, r, v, port):
    """(docked, keepout, hard contact) masks for truth positions and velocities (n, 3); the last two None where
    the profile has no collisions (paper)."""
    d = r - port
    if prof.capture_l1_m is not None:  # paper: L1 distance, no speed condition, no collisions
        return l1(d) < prof.capture_l1_m, None, None
    near = l2(d) <= prof.capture_radius_m
    fast = l2(v) > prof.contact_speed_max_mps
    return near & ~fast, l2(r) < prof.keepout_radius_m, near & fast


def _diagnostics(model: Model, r, v, steps, running, closest, closest_step, vmax, n_cone):
    """The running diagnostics (`State.closest_m` ... `n_cone_violations`) updated with the truth at `steps`."""
    return _track(r, v, model.port_lvlh_m, model.docking_axis, model.cone_cos, model.profile.approach_cone_range_m,
                  NEAR_PORT_M, steps, running, closest, closest_step, vmax, n_cone)


def _track_numpy(r, v, port, axis, cone_cos, cone_range, near_m, k_next, running, closest, closest_step, vmax, n_cone):
    """Closest approach, speed near the port and cone violations, updated with the new truth (plain numpy path).

    The last two change only while a trial is near the port; otherwise their arrays are returned as they were.
    """
    rel = r - port
    d2 = (rel[:, 0] * rel[:, 0] + rel[:, 1] * rel[:, 1]) + rel[:, 2] * rel[:, 2]
    closer = d2 < closest * closest
    reach = max(near_m, cone_range)
    near_any = d2 <= reach * reach
    if running is not None:
        closer &= running
        near_any &= running
    closest, closest_step = np.where(closer, np.sqrt(d2), closest), np.where(closer, k_next, closest_step)
    if not near_any.any():
        return closest, closest_step, vmax, n_cone
    d = np.sqrt(d2)
    along = rel[:, 0] * axis[0] + rel[:, 1] * axis[1] + rel[:, 2] * axis[2]
    near = d <= near_m
    outside = (d <= cone_range) & (along < d * cone_cos)
    if running is not None:
        near &= running
        outside &= running
    return closest, closest_step, np.where(near, np.maximum(vmax, l2(v)), vmax), n_cone + outside


def _make_track_numba():
    closest_kernel, near_kernel = _jit.compiled("closest"), _jit.compiled("near")

    def track(r, v, port, axis, cone_cos, cone_range, near_m, k_next, running, closest, closest_step, vmax, n_cone):
        n = r.shape[0]
        mask = np.ones(0, np.bool_) if running is None else running
        o_closest, o_step = np.empty(n), np.empty(n, np.int64)
        reach = max(near_m, cone_range)
        if not closest_kernel(r, port, k_next, mask, running is None, closest, closest_step, reach * reach, o_closest, o_step):
            return o_closest, o_step, vmax, n_cone
        o_vmax, o_cone = np.empty(n), np.empty(n, np.int64)
        near_kernel(r, v, port, axis, cone_cos, cone_range, near_m, mask, running is None, vmax, n_cone, o_vmax, o_cone)
        return o_closest, o_step, o_vmax, o_cone

    return track


_track = select(_track_numpy, _make_track_numba, aot=True)


def _scatter(full: np.ndarray, sel, part: np.ndarray) -> np.ndarray:
    if sel is _ALL:
        return part
    out = full.copy()
    out[sel] = part
    return out


def _scatter_dict(full: dict, sel, part: dict) -> dict:
    if sel is _ALL:
        return part
    return {k: _scatter(full[k], sel, part[k]) for k in full}


def step(model: Model, state: State, controller=None) -> State:
    """Advance every running trial by one dt; returns the new state (with this step's `telemetry`).

    For the trials whose controller is due: sense, estimate, command, actuate
    (thrusters, then the IMU's report to navigation). Then every running trial
    propagates; non-finite states are `DIVERGED`; capture, collision and the
    time limit are decided on the new step. Finished trials are left unchanged.

    Parameters
    ----------
    model : Model
    state : State
    controller : object with ``command(nav, memory) -> Command``, optional
        Used instead of `model.controller` for this step (the Gymnasium
        environments pass the agent's action this way).
    """
    ctrl = model.controller if controller is None else controller
    prof, dt = model.profile, model.dt_s
    k = state.step
    running = (state.outcome == _RUNNING) if state.outcome.any() else None  # None: every trial is running
    due = state.next_due == k if running is None else running & (state.next_due == k)
    n = len(state)
    r, v, nav, cmem = state.r_lvlh_m, state.v_lvlh_mps, state.nav, state.ctrl
    mode, next_due = state.mode, state.next_due
    fuel_l1, fuel_l2, n_burns, n_dropouts = state.fuel_l1_mps, state.fuel_l2_mps, state.n_burns, state.n_dropouts
    sel = None
    if due.any():
        sel = _ALL if due.all() else np.flatnonzero(due)
        r_d, v_d, k_d = r[sel], v[sel], k[sel]
        if state.params:
            parts = model.components(_take(state.params, sel))
            sensor, thruster, imu = parts["sensor"], parts["thruster"], parts["imu"]
        else:
            sensor, thruster, imu = model.sensor, prof.thruster, prof.imu
        meas = sensor.measure(r_d, v_d, Stream(state.keys["sensor"][sel]), k_d)
        nav_d = model.navigator.sense(_take(nav, sel), meas)
        plan = r_d.copy() if getattr(ctrl, "needs_planning_fix", False) else None
        cmd = ctrl.command(model.navigator.state(nav_d, k_d * dt, k_d, plan), _take(cmem, sel))
        _check_command(cmd, r_d.shape[0])
        v_new, dv_d = thruster.actuate(v_d, nav_d["v_mps"], cmd.v_des_lvlh_mps, cmd.fire,
                                       Stream(state.keys["thruster"][sel]), k_d)
        dv_rep = imu.report(dv_d, _take(state.imu, sel), Stream(state.keys["imu"][sel]), k_d)
        nav_d = model.navigator.burn(nav_d, dv_rep)
        dv_l1 = l1(dv_d)
        v = _scatter(v, sel, v_new)
        nav = _scatter_dict(nav, sel, nav_d)
        if cmd.memory is not None:
            cmem = _scatter_dict(cmem, sel, cmd.memory)
        mode = _scatter(mode, sel, np.asarray(cmd.mode, np.int8))
        next_due = _scatter(next_due, sel, k_d + np.maximum(np.asarray(cmd.hold_steps, np.int64), 1))
        fuel_l1 = _scatter(fuel_l1, sel, fuel_l1[sel] + dv_l1)
        fuel_l2 = _scatter(fuel_l2, sel, fuel_l2[sel] + l2(dv_d))
        n_burns = _scatter(n_burns, sel, n_burns[sel] + (dv_l1 > 0.0))
        n_dropouts = _scatter(n_dropouts, sel, n_dropouts[sel] + ~meas.valid)
        tel = Telemetry(k, r, v, nav["x_m"], nav["v_mps"], mode, n, sel, dv_d, meas)
    else:
        tel = Telemetry(k, r, v, nav["x_m"], nav["v_mps"], mode, n)

    # ---- truth: propagate; GNC: predict the estimate and dead-reckon the velocity (physical),
    # or dead-reckon only the trials whose sensor is blind (paper)
    r_next, v_next = model.propagator.step(r, v)
    nav_next = model.navigator.coast(nav) if prof.frozen_velocity else model.navigator.propagate(nav)
    outcome = state.outcome
    if running is None:
        k_next = k + 1
    else:  # finished trials stay as they were
        col = running[:, None]
        r_next, v_next = np.where(col, r_next, r), np.where(col, v_next, v)
        nav_next = {key: np.where(running.reshape((-1,) + (1,) * (a.ndim - 1)), a, nav[key]) for key, a in nav_next.items()}
        k_next = np.where(running, k + 1, k)
    if not math.isfinite(r_next.sum() + v_next.sum()):  # any NaN or infinity in the batch (one cheap test)
        diverged = ~(np.isfinite(r_next).all(axis=1) & np.isfinite(v_next).all(axis=1))  # a component of its own
        if running is not None:
            diverged &= running
        outcome = outcome.copy()
        outcome[diverged] = _DIVERGED
        running = outcome == _RUNNING
    closest, closest_step, vmax_near, n_cone = _diagnostics(model, r_next, v_next, k_next, running, state.closest_m,
                                                            state.closest_step, state.vmax_near_mps, state.n_cone_violations)
    outcome, collision = _decide(model, r_next, v_next, k_next, next_due, outcome, state.collision, running)
    return State(
        trial_id=state.trial_id, step=k_next, r_lvlh_m=r_next, v_lvlh_mps=v_next, nav=nav_next,
        ctrl=cmem, imu=state.imu, keys=state.keys, next_due=next_due, mode=mode, fuel_l1_mps=fuel_l1,
        fuel_l2_mps=fuel_l2, n_burns=n_burns, n_dropouts=n_dropouts, outcome=outcome, collision=collision,
        params=state.params, closest_m=closest, closest_step=closest_step, vmax_near_mps=vmax_near,
        n_cone_violations=n_cone, telemetry=tel,
    )


def can_coast(model: Model) -> bool:
    """True where `coast` can advance this model's waiting trials: navigation propagates only its mean
    (no estimator with a per-step ``predict``, such as cw-kalman's covariance) and numba can run."""
    nav = model.navigator
    return nav._predict is None and _velocity_check(nav) is not False and _coast_kernel.numba_impl() is not None


def _velocity_check(navigator):
    """Navigation's `VelocityCheck` (None where it has none; False where it has one of another kind)."""
    from proxops.gnc import navigation

    check = getattr(navigator, "check", None)
    if check is None:
        return None
    return check if type(check) is getattr(navigation, "VelocityCheck", None) else False


def coast(model: Model, state: State, only: np.ndarray | None = None) -> State:
    """Advance every running trial whose controller is not due to the step it is due at (or its outcome).

    Between its controller's calls a trial only propagates (truth and navigation's mean) and has its
    diagnostics, capture, collision and time limit decided at each step: this runs those steps in one
    compiled loop per trial, with the same arithmetic in the same order as `step`, so the result is
    bit for bit that of calling `step` until the trial is due (`tests/test_coast.py`). Where the rest of
    a coast can decide nothing before its last step (`proxops._nb.quiet`), the steps before the last
    propagate without the tests (not with navigation's velocity check, which runs at every step). Sensors
    and controllers are untouched (they run only when due). Check `can_coast(model)` first. `only`: a
    mask of the trials that may jump (the others are left as they are).
    """
    wait = (state.outcome == _RUNNING) & (state.next_due > state.step)
    if only is not None:
        wait &= only
    if not wait.any():
        return state
    prof, nav = model.profile, state.nav
    r, v = state.r_lvlh_m.copy(), state.v_lvlh_mps.copy()
    x, nv, prior, blind = nav["x_m"].copy(), nav["v_mps"].copy(), nav["prior_m"].copy(), nav["blind"]
    k, outcome, collision = state.step.copy(), state.outcome.copy(), state.collision.copy()
    closest, closest_step = state.closest_m.copy(), state.closest_step.copy()
    vmax, n_cone = state.vmax_near_mps.copy(), state.n_cone_violations.copy()
    keepout = -1.0 if prof.keepout_radius_m is None else prof.keepout_radius_m
    capture_l1 = -1.0 if prof.capture_l1_m is None else prof.capture_l1_m
    check = _velocity_check(model.navigator)
    if check is not None:  # its last fix dead-reckoned each step, the blind trials' position corrected by its error
        fix_dr, fix_age, v_err_p = nav["fix_dr_m"].copy(), nav["fix_age"].copy(), nav["v_err_p"].copy()
        v_err, q_check = nav["v_err_mps"], float(check.q_m2ps3 * model.navigator.dt_s)
    else:
        fix_dr, fix_age, v_err_p, v_err, q_check = np.zeros((n := len(state), 3)), np.zeros(n, np.int64), np.zeros((n, 3)), np.zeros((n, 3)), 0.0
    _coast_kernel.numba_impl()(
        check is not None, fix_dr, fix_age, v_err, v_err_p, q_check,
        np.flatnonzero(wait), r, v, x, nv, prior, nav["started"], blind, k, state.next_due, outcome, collision,
        closest, closest_step, vmax, n_cone, model.propagator._phi_t, model.navigator._phi_t, model.port_lvlh_m,
        model.docking_axis, model.cone_cos, float(prof.approach_cone_range_m), NEAR_PORT_M, bool(prof.frozen_velocity),
        bool(prof.capture_every_step), prof.capture_l1_m is not None, capture_l1, float(prof.capture_radius_m),
        float(prof.contact_speed_max_mps), keepout, int(model.max_steps), model.coast_bounds)
    nav = {**nav, "x_m": x, "v_mps": nv, "prior_m": prior}
    if check is not None:
        nav.update(fix_dr_m=fix_dr, fix_age=fix_age, v_err_p=v_err_p)
    return State(
        trial_id=state.trial_id, step=k, r_lvlh_m=r, v_lvlh_mps=v, nav=nav, ctrl=state.ctrl, imu=state.imu,
        keys=state.keys, next_due=state.next_due, mode=state.mode, fuel_l1_mps=state.fuel_l1_mps,
        fuel_l2_mps=state.fuel_l2_mps, n_burns=state.n_burns, n_dropouts=state.n_dropouts, outcome=outcome,
        collision=collision, params=state.params, closest_m=closest, closest_step=closest_step, vmax_near_mps=vmax,
        n_cone_violations=n_cone,
    )


_coast_kernel = select(None, lambda: _jit.compiled("coast"), aot=True)


def _check_command(cmd: Command, n: int) -> None:
    if not isinstance(cmd, Command):
        raise TypeError(f"a controller's command() must return a proxops Command, got {type(cmd).__name__}")
    if np.shape(cmd.v_des_lvlh_mps) != (n, 3) or np.shape(cmd.fire) != (n,) or np.shape(cmd.hold_steps) != (n,):
        raise ValueError(
            f"the controller's Command for {n} trials must hold v_des_lvlh_mps ({n}, 3), fire ({n},) and hold_steps ({n},); "
            f"got {np.shape(cmd.v_des_lvlh_mps)}, {np.shape(cmd.fire)}, {np.shape(cmd.hold_steps)}"
        )


def metrics(model: Model, state: State) -> dict[str, np.ndarray]:
    """The per-trial metrics (`METRICS`) of a state, evaluated on its current truth."""
    d = state.r_lvlh_m - model.port_lvlh_m
    lat = [i for i in range(3) if i != int(np.argmax(np.abs(model.port_lvlh_m)))]  # the paper's "distance": lateral miss
    return {
        "time_s": state.step * model.dt_s,
        "fuel_l1_mps": state.fuel_l1_mps,
        "fuel_l2_mps": state.fuel_l2_mps,
        "miss_l2_m": l2(d),
        "miss_yz_l1_m": np.abs(d[:, lat[0]]) + np.abs(d[:, lat[1]]),
        "contact_speed_l2_mps": l2(state.v_lvlh_mps),
        "contact_speed_l1_mps": l1(state.v_lvlh_mps),
        "n_burns": state.n_burns,
        "n_dropouts": state.n_dropouts,
        "n_steps": state.step,
        "closest_approach_m": state.closest_m,
        "t_closest_s": state.closest_step * model.dt_s,
        "max_speed_within_1m_mps": state.vmax_near_mps,
        "n_cone_violations": state.n_cone_violations,
    }


@dataclass
class TrialResults:
    """Outcome, metrics and final truth state per trial (arrays of length n_trials)."""

    trial_id: np.ndarray
    """(n,) int: the trial ids."""
    outcome: np.ndarray
    """(n,) int8: each trial's `Outcome` code."""
    collision: np.ndarray
    """`Collision` code per trial (0 unless the outcome is COLLISION)."""
    metrics: dict[str, np.ndarray]
    """Each of `METRICS` by name, (n,) per trial, in SI units (the unit is in the name)."""
    r_final_lvlh_m: np.ndarray
    """(n, 3): true position at the end of each trial, LVLH, m."""
    v_final_lvlh_mps: np.ndarray
    """(n, 3): true velocity at the end of each trial, LVLH, m/s."""
    trajectory: dict[str, np.ndarray] | None = field(default=None, repr=False)
    """With ``record``: every step of the recorded trials as columns (`proxops.trajectory.COLUMNS`); else None."""
    mode_names: tuple[str, ...] = ()
    """The names of the controller's mode codes (the trajectory's ``mode`` column holds these names)."""

    def __len__(self) -> int:
        return self.trial_id.size


def simulate(cfg: RunConfig, r0_lvlh_m, v0_lvlh_mps=None, *, seed: int = 0, trial_ids=None, draw_ids=None, params=None,
             record: bool | np.ndarray = False, progress=None, sensor=None, controller=None,
             coast_jumps: bool = True, fused: bool = True, parallel: bool = True) -> TrialResults:
    """Run a batch of trials to their outcomes (a driver over `step`).

    Parameters
    ----------
    cfg : RunConfig
    r0_lvlh_m, v0_lvlh_mps : (n_trials, 3)
        Initial truth state, m and m/s (velocity zero if omitted).
    seed : int
        Study seed; with `trial_ids` it fixes every random draw of every trial.
    trial_ids : (n_trials,) int, default 0..n-1
    draw_ids : (n_trials,) int, default `trial_ids`
        Keys of the random draws (equal draw ids: equal noise; see `init_state`).
    params : {name: (n_trials,) array}, optional
        Per-trial model parameter values (`proxops.params`).
    record : bool or (n_trials,) bool mask
        Keep every step of every trial (True) or of the trials the mask selects
        (`TrialResults.trajectory`, columns as in `proxops.trajectory.COLUMNS`).
    progress : callable(steps_done, max_steps, n_active) or None
    sensor, controller : objects to use instead of the ones `cfg` names (your own models).
    coast_jumps : bool
        Advance the trials whose controller is waiting in one compiled loop each (`coast`) instead of
        one `step` call per time step; the results are the same bits. Used where `can_coast` holds,
        for batches that run the numba kernels (`proxops._jit`); recorded trials step.
        False: the per-step loop throughout (the reference the tests compare against).
    fused : bool
        Run whole trials of the built-in models in one compiled loop each (`proxops._fused`) where
        every part is built in and no parameter varies per trial (recorded trials too: the loop
        writes their telemetry rows); the same bits as the per-step loop.
    parallel : bool
        Spread a fused batch of `proxops._fused.PARALLEL_MIN_TRIALS` trials or more over threads
        (``NUMBA_NUM_THREADS``, default every core: numba's, or Python's with the kernels built ahead
        of time by ``proxops compile``); the same bits. A study's chunks pass False: its
        executor already runs one chunk per core.
    """
    from proxops.trajectory import Recorder

    model = Model.build(cfg, sensor=sensor, controller=controller)
    s = init_state(model, r0_lvlh_m, v0_lvlh_mps, seed=seed, trial_ids=trial_ids, draw_ids=draw_ids, params=params)
    n, ids = len(s), s.trial_id
    collision = np.zeros(n, np.int8)
    outcome, res = np.zeros(n, np.int8), {m: np.zeros(n, np.int64 if m in COUNT_METRICS else np.float64) for m in METRICS}
    r_final, v_final = np.zeros((n, 3)), np.zeros((n, 3))
    pos = np.arange(n)  # each working row's index in the input batch
    record_mask = np.broadcast_to(np.asarray(record, bool), (n,))
    rec = Recorder(model) if record_mask.any() else None
    # the trials nothing records take the compiled routes; recorded ones step (the same bits either way)
    jumps = coast_jumps and _jit.wants_numba(n) and can_coast(model)
    if fused and _jit.wants_numba(n):
        from proxops import _fused

        if _fused.eligible(model, s):
            if rec is None:
                s = _fused.run(model, s, parallel=parallel)
            elif _fused.can_record(model, s, record_mask):
                s = _fused.run(model, s, record_mask, rec, parallel=parallel)
            elif not record_mask.all():
                free = np.flatnonzero(~record_mask)
                s = s.put(free, _fused.run(model, s.take(free), parallel=parallel))
    reported = -1
    while True:
        if s.outcome.any():  # store the finished trials' results, drop them from the working set
            done = s.outcome != _RUNNING
            idx, fin = pos[done], s.take(done)
            outcome[idx], collision[idx], r_final[idx], v_final[idx] = fin.outcome, fin.collision, fin.r_lvlh_m, fin.v_lvlh_mps
            for m, vals in metrics(model, fin).items():
                res[m][idx] = vals
            if rec is not None:
                rec.add_final(fin, record_mask[idx])
            s, pos = s.take(~done), pos[~done]
        if len(s) == 0:
            break
        if progress is not None and int(s.step.min()) // 100 > reported:
            reported = int(s.step.min()) // 100
            progress(int(s.step.min()), model.max_steps, len(s))
        s = step(model, s)
        if rec is not None:
            rec.add(s.telemetry, s.trial_id, record_mask[pos])
        if jumps:
            s = coast(model, s, None if rec is None else ~record_mask[pos])
    if progress is not None:
        progress(model.max_steps, model.max_steps, 0)
    traj = None if rec is None else rec.columns()
    return TrialResults(ids, outcome, collision, res, r_final, v_final, traj, model.mode_names)
