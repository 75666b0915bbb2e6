"""The deliberative Sense-Plan-Act architecture (paper section VI-A).

Plan picks a trajectory type from the sensed distance to the CW origin
(final approach, closing, homing), each with its burn time; the burn's desired
velocity is the first impulse of the CW two-impulse transfer to the docking
port; Act then coasts for the burn's duration before sensing again. In the
`physical` profile a start farther from the port than the approach speed x
`max_transfer_s` flies far legs: each plan aims at the docking-axis point one
leg (the approach speed x a horizon of at most `leg_time_s`) ahead, and no
horizon comes within `horizon_guard_rad` of half an orbit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from proxops._jit import loop
from proxops.gnc.controllers import ControllerContext, PerTrial, per_trial, register
from proxops.gnc.records import Command
from proxops.models import controllers
from proxops.models.controllers import CLOSING, FINAL_APPROACH, HOMING
from proxops.units import IN_M

MODE_NAMES = {HOMING: "homing", CLOSING: "closing", FINAL_APPROACH: "final approach"}


def float_loop_steps(burn_time_s: float, dt_s: float) -> int:
    """Steps the paper's ``while t < T: t += dt`` loop takes (2, 11, 51 for 0.2, 1, 5 s at 0.1 s)."""
    t, k = 0.0, 0
    while t < burn_time_s:
        t += dt_s
        k += 1
    return k


@dataclass(frozen=True)
class DeliberativeParams:
    """Mode thresholds on distance to the CW origin and burn times per mode (paper VI-A2)."""

    final_approach_m: float = 50 * IN_M
    """Final approach at or inside this estimated distance from the CW origin, m (the paper's 50 in)."""
    closing_m: float = 500 * IN_M
    """Closing at or inside this distance, homing beyond, m (the paper's 500 in)."""
    burn_time_s: tuple[float, float, float] = (5.0, 1.0, 0.2)  # homing, closing, final approach
    """Burn (planning) time per mode, s: homing, closing, final approach."""
    plan_from_fix: bool = False
    """Paper profile: solve from the exact planning fix (the paper's reading), the sensed state only picks the mode."""
    paper_step_count: bool = False
    """Paper profile: a burn lasts as many steps as the float loop takes; else round(T / dt)."""
    approach_speed_mps: float | None = None
    """Physical profile: plan over max(burn time, distance / approach speed) and cap the speed there."""
    max_transfer_s: float = 600.0
    """Physical profile: the longest transfer planned, s. A start farther than approach speed times this from the
    port flies far legs to intermediate waypoints on the docking axis (each re-plan aims at the axis point one leg
    ahead, `leg_time_s`), so a far start follows the corridor at the approach speed."""
    horizon_guard_rad: float = 0.5
    """Physical profile: no transfer is planned over a horizon with n t within this of pi or beyond (there the CW
    transfer's cross-track solution divides by sin(n t) = 0 and its in-plane arc swings far off the line), rad."""
    leg_time_s: float = 150.0
    """Physical profile: a far leg's longest horizon, s (a leg is the approach speed times its horizon; shorter legs keep closer
    to the docking axis, longer ones ride the CW drift for less delta-v)."""
    leg_speed_margin: float = 0.25
    """Physical profile: a far leg along the docking axis may start at up to (1 + this) times the approach speed; its horizon is the longest
    that does (down to the re-plan period): far out on R-bar the gravity gradient asks more of a long leg."""

    def __post_init__(self):
        if not 0 < self.final_approach_m <= self.closing_m < math.inf:
            raise ValueError("need 0 < final_approach_m <= closing_m (finite), "
                             f"got {self.final_approach_m} and {self.closing_m}")
        if len(self.burn_time_s) != 3 or not all(0 < t < math.inf for t in self.burn_time_s):
            raise ValueError(f"burn_time_s needs three positive finite times (homing, closing, final approach), got {self.burn_time_s}")
        if self.approach_speed_mps is not None and not 0 < self.approach_speed_mps < math.inf:
            raise ValueError(f"approach_speed_mps must be positive and finite, got {self.approach_speed_mps}")
        if not 0 < self.max_transfer_s < math.inf:
            raise ValueError(f"max_transfer_s must be positive and finite, got {self.max_transfer_s}")
        if not 0 < self.leg_time_s < math.inf:
            raise ValueError(f"leg_time_s must be positive and finite, got {self.leg_time_s}")
        if not 0 <= self.leg_speed_margin < math.inf:
            raise ValueError(f"leg_speed_margin must be >= 0 and finite, got {self.leg_speed_margin}")
        if not 0 < self.horizon_guard_rad < math.pi:
            raise ValueError(f"horizon_guard_rad must lie in (0, pi), got {self.horizon_guard_rad}")



PAPER_PARAMS = DeliberativeParams(plan_from_fix=True, paper_step_count=True)
"""The `paper` profile's deliberative controller (the paper's reading: docs/model.md)."""

PHYSICAL_PARAMS = DeliberativeParams(approach_speed_mps=1.0 * IN_M)
"""The `physical` profile's: re-plan from the estimate each cycle, over a horizon that
gives the paper's 1 in/s approach instead of relying on thruster clipping."""


@dataclass(frozen=True)
class Deliberative(PerTrial):
    ctx: ControllerContext
    params: DeliberativeParams
    name: str = "deliberative"
    mode_names: tuple[str, ...] = tuple(MODE_NAMES[i] for i in sorted(MODE_NAMES))

    def init_memory(self, n_trials):
        return {}

    @property
    def needs_planning_fix(self) -> bool:
        """True: the engine hands the planner the exact position (`NavState.r_plan_lvlh_m`), as the paper's code did."""
        return self.params.plan_from_fix

    @cached_property
    def hold_steps(self) -> np.ndarray:
        p, dt = self.params, self.ctx.dt_s
        if p.paper_step_count:
            return np.array([float_loop_steps(t, dt) for t in p.burn_time_s])
        return np.array([max(1, round(t / dt)) for t in p.burn_time_s])

    @cached_property
    def settings(self) -> controllers.DeliberativeSettings:
        """The per-trial planner's settings (`proxops.models.controllers.deliberative_command`)."""
        return controllers.deliberative_settings(self.params, self.ctx, self.hold_steps)

    def fused_part(self) -> tuple:
        """This controller on the fused route (`proxops._fused`): its kind, its packed settings and the memory
        it keeps, by name."""
        return controllers.DELIBERATIVE, self.packed, ()

    def command(self, nav, memory) -> Command:
        """Coasts one step where a trial has no estimate yet."""
        plan = nav.r_lvlh_m  # (read only where the settings plan from the exact fix)
        if self.params.plan_from_fix:
            if nav.r_plan_lvlh_m is None:
                raise ValueError("deliberative: plan_from_fix plans from the exact fix, NavState.r_plan_lvlh_m, "
                                 "which this navigation state lacks")
            plan = nav.r_plan_lvlh_m
        return per_trial(_loop, self.packed, nav, np.ascontiguousarray(plan, np.float64))


_loop = loop("deliberative")
"""`proxops.models.controllers.deliberative_command` of every trial."""


@register("deliberative", params=DeliberativeParams)
def _make(ctx: ControllerContext) -> Deliberative:
    return Deliberative(ctx, ctx.params if ctx.params is not None else PHYSICAL_PARAMS)
