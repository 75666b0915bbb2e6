"""The batched state of n trials (`State`) and what happened in the step that made it (`Telemetry`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from proxops._rows import l1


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
    passive_safety: np.ndarray
    """(n, 4) int: passive safety's record (`proxops.models.decisions.account`): the step the trial's unsafe run
    began (-1 while safe), the steps of its closed unsafe runs, its first unsafe step (-1 before), and the step
    from which the next check is due."""
    truth: dict[str, np.ndarray] = field(default_factory=dict)
    """The truth propagator's per-trial state besides the relative one (its ``init_memory``: none for CW; the
    target's inertial state for truth beyond CW)."""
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
