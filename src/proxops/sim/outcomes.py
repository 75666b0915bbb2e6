"""How trials end and what is measured of them: outcome and collision codes, the per-trial metrics."""

from enum import IntEnum

from proxops.truth.measurements import DROPOUT_NAMES as DROPOUT_NAMES  # re-exported beside the outcome names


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
    "propellant_kg",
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
    "n_unsafe_steps",
    "t_first_unsafe_s",
)
"""Per-trial metrics, all evaluated at the end of the trial (capture for docked trials).
The last six are diagnostics over the whole trial: the closest approach to the port
and when, the highest speed within 1 m of it (0 if never that close), the
steps spent inside the approach-cone range but outside the cone, and passive safety's:
the steps not passively safe (`proxops.models.decisions.passive_check`: the free drift of the
last check's state would enter the keep-out sphere, or the larger one of
``passive_safety_radius_m``, within ``passive_safety_orbits``; nothing within
``passive_safety_range_m`` of the port) and the first such step's time (-1 if none; both only
where passive safety is checked, else 0 and -1).
``propellant_kg`` is the propellant the L1 delta-v costs by the rocket equation (the profile's ``isp_s`` and
``chaser_mass_kg``; `proxops.truth.thrusters.propellant_kg`).
``miss_yz_l1_m`` is the paper's "distance": the L1 miss across the approach axis
(|y|+|z| for the R-bar approach, |x|+|z| for V-bar)."""

COUNT_METRICS = ("n_burns", "n_dropouts", "n_steps", "n_cone_violations", "n_unsafe_steps")
"""The integer-valued metrics."""
