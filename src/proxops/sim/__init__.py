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

# one module a job: the configuration, the outcomes, the model, the state, the step, the compiled routes, the driver
from proxops.sim.config import MAX_SEED, MAX_STEPS, RunConfig, StepCapError
from proxops.sim.driver import TrialResults, simulate
from proxops.sim.model import GLIDE_STEPS, Model
from proxops.sim.outcomes import COLLISION_NAMES, COUNT_METRICS, DROPOUT_NAMES, METRICS, NEAR_PORT_M, OUTCOME_NAMES, Collision, Outcome
from proxops.sim.routes import can_coast, coast
from proxops.sim.state import State, Telemetry
from proxops.sim.step import init_state, metrics, step

__all__ = [
    "MAX_SEED",
    "MAX_STEPS",
    "RunConfig",
    "StepCapError",
    "TrialResults",
    "simulate",
    "GLIDE_STEPS",
    "Model",
    "COLLISION_NAMES",
    "COUNT_METRICS",
    "DROPOUT_NAMES",
    "METRICS",
    "NEAR_PORT_M",
    "OUTCOME_NAMES",
    "Collision",
    "Outcome",
    "can_coast",
    "coast",
    "State",
    "Telemetry",
    "init_state",
    "metrics",
    "step",
]
