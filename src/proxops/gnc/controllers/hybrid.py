"""A hybrid architecture: a deliberative CW plan through waypoints, with reactive safety behaviours blended in.

The deliberative layer (as the paper's section VI-A, re-planned from the estimate)
flies CW transfers (`proxops.models.controllers.targeting`) through a sequence of waypoints
on the docking axis (`glideslope.Corridor`) and then to the port: each re-plan aims at
the current waypoint over ``max(replan period, distance / approach speed)`` (to the port:
at least ``port_min_horizon_s``), never over more than ``max_transfer_s`` nor near half an
orbit (``horizon_guard_rad``), with the speed capped at the approach speed; a waypoint
farther than ``max_transfer_s`` of flight is reached through far legs to points on the axis
(``leg_time_s``); a waypoint is passed once the estimate is within its radius. The reactive
layer (in the spirit of section VI-B) holds three behaviours,
each with a condition under which it fires:

- keep-out: inside ``keepout_radius_m + keepout_margin_m`` of the CW origin and outside
  the corridor, it proposes a radial velocity away from the target (weight
  ``keepout_weight``);
- path keeping: past the first waypoint and outside the corridor, it proposes a
  lateral velocity back to the axis, ``-lateral / path_time_s`` (weight ``path_weight``,
  lateral components only);
- speed limit: when the blended speed exceeds ``clip(speed_gain * distance to port,
  port_speed, approach_speed)``, it scales the velocity down to that limit.

Blending rule, as eq. (4) with the plan's weight 1: per component,
``v = (v_plan + sum_f w_f v_f) / (1 + sum_f w_f)`` over the behaviours that fired (a
behaviour that proposes no component leaves it out of that component's sum), and the
speed limit then scales the result. With no behaviour firing the plan flies alone. The
recorded mode is the highest-priority behaviour that fired (keep-out, path keeping,
speed limit), else the plan's leg.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from proxops._jit import loop
from proxops.gnc.controllers import ControllerContext, PerTrial, per_trial, register
from proxops.gnc.controllers.glideslope import Corridor
from proxops.gnc.records import Command
from proxops.models import controllers
from proxops.models.controllers import FINAL, KEEPOUT, LIMIT, MAX_WAYPOINTS, PATH, TRANSFER  # noqa: F401 - public here
from proxops.units import IN_M


@dataclass(frozen=True)
class HybridParams:
    """The plan's waypoints and speeds, and the safety behaviours' triggers and weights."""

    waypoints_m: tuple[float, ...] = (2.0, 0.5)
    """Ranges from the port along the docking axis of the plan's waypoints, outermost first (at most eight), m."""
    waypoint_radius_m: float = 0.05
    """A waypoint is passed once the estimate is this close to it, m."""
    approach_speed_mps: float = 1.0 * IN_M
    """The plan's speed (the paper's 1 in/s), m/s."""
    replan_s: float = 2.0
    """Time between re-plans (and burns), s."""
    corridor_deg: float = 20.0
    """Half-angle of the corridor about the docking axis, seen from the port, deg."""
    corridor_min_halfwidth_m: float = 0.05
    """The corridor's half-width at the port, m (5 cm: after a long approach under drag a bias in the dead-reckoned
    velocity sets the approach centimetres beside the axis, where at 1 cm keep-out and the plan cycled)."""
    keepout_radius_m: float = 4.5 * IN_M
    """Radius of the target's keep-out sphere about the CW origin (the physical profile's), m."""
    keepout_margin_m: float = 0.05
    """The keep-out behaviour fires this far outside the sphere, m."""
    keepout_speed_mps: float = 0.01
    """Speed the keep-out behaviour proposes away from the target, m/s."""
    keepout_weight: float = 10.0
    """The keep-out behaviour's weight in the blend (dimensionless)."""
    path_time_s: float = 20.0
    """Path keeping proposes to null the lateral offset in this time, s."""
    path_weight: float = 1.0
    """Path keeping's weight in the blend (dimensionless)."""
    speed_gain_per_s: float = 0.05
    """Speed limit per metre of distance to the port, 1/s."""
    port_speed_mps: float = 0.015
    """Speed limit at the port, m/s (within the 3 cm/s contact limit)."""
    max_transfer_s: float = 600.0
    """The longest transfer planned, s: a waypoint farther than approach speed times this is reached through
    intermediate points on the docking axis (each re-plan aims at the axis point one far leg ahead, `leg_time_s`)."""
    horizon_guard_rad: float = 0.5
    """No transfer is planned over a horizon with n t within this of pi or beyond, rad."""
    port_min_horizon_s: float = 0.2
    """The shortest horizon of the plan to the port, s (a bias in the dead-reckoned velocity parks the plan about
    that bias times its horizon off the port: after a long approach under drag, outside the corridor at the port)."""
    leg_time_s: float = 150.0
    """A far leg's longest horizon, s (a leg is the approach speed times its horizon; shorter legs keep closer
    to the docking axis, longer ones ride the CW drift for less delta-v)."""
    leg_speed_margin: float = 0.25
    """A far leg along the docking axis may start at up to (1 + this) times the approach speed; its horizon is the longest
    that does (down to the re-plan period): far out on R-bar the gravity gradient asks more of a long leg."""

    def __post_init__(self):
        w = self.waypoints_m
        if any(not x > 0 for x in w) or any(a <= b for a, b in zip(w, w[1:])):
            raise ValueError(f"waypoints_m must be positive and decreasing, got {w}")
        if len(w) > MAX_WAYPOINTS:
            raise ValueError(f"waypoints_m takes at most {MAX_WAYPOINTS} waypoints, got {len(w)}")
        for name in ("waypoint_radius_m", "approach_speed_mps", "replan_s", "corridor_min_halfwidth_m", "keepout_speed_mps",
                     "path_time_s", "speed_gain_per_s", "port_speed_mps", "port_min_horizon_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if not 0 < self.max_transfer_s < math.inf:
            raise ValueError(f"max_transfer_s must be positive and finite, got {self.max_transfer_s}")
        for name in ("keepout_radius_m", "keepout_margin_m", "keepout_weight", "path_weight"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0 < self.leg_time_s < math.inf:
            raise ValueError(f"leg_time_s must be positive and finite, got {self.leg_time_s}")
        if not 0 <= self.leg_speed_margin < math.inf:
            raise ValueError(f"leg_speed_margin must be >= 0 and finite, got {self.leg_speed_margin}")
        if not 0 < self.horizon_guard_rad < np.pi:
            raise ValueError(f"horizon_guard_rad must lie in (0, pi), got {self.horizon_guard_rad}")
        if not 0 < self.corridor_deg < 90:
            raise ValueError(f"corridor_deg must lie in (0, 90), got {self.corridor_deg}")
        if not self.port_speed_mps <= self.approach_speed_mps:
            raise ValueError("need port_speed_mps <= approach_speed_mps")


MODE_NAMES = ("transfer", "final approach", "path keeping", "keep-out", "speed limit")


@dataclass(frozen=True)
class Hybrid(PerTrial):
    ctx: ControllerContext
    params: HybridParams
    name: str = "hybrid"
    mode_names: tuple[str, ...] = MODE_NAMES

    @cached_property
    def replan_steps(self) -> int:
        return max(1, round(self.params.replan_s / self.ctx.dt_s))

    def init_memory(self, n_trials):
        return {"leg": np.full(n_trials, -1, np.int64)}  # index of the waypoint aimed at (len: the port); -1 not started

    @cached_property
    def settings(self) -> controllers.HybridSettings:
        """The per-trial law's settings (`proxops.models.controllers.hybrid_command`)."""
        return controllers.hybrid_settings(self.params, self.ctx, Corridor.from_context(self.ctx).axis,
                                           self.replan_steps)

    def fused_part(self) -> tuple:
        """This controller on the fused route (`proxops._fused`): its kind, its packed settings and the memory
        it keeps, by name."""
        return controllers.HYBRID, self.packed, ("leg",)

    def command(self, nav, memory) -> Command:
        leg = np.array(memory["leg"], np.int64)  # a copy, updated in place
        out = per_trial(_loop, self.packed, nav, leg)
        return Command(out.v_des_lvlh_mps, out.fire, out.hold_steps, out.mode, {"leg": leg})


_loop = loop("hybrid")
"""`proxops.models.controllers.hybrid_command` of every trial."""


@register("hybrid", params=HybridParams)
def _make(ctx: ControllerContext) -> Hybrid:
    return Hybrid(ctx, ctx.params if ctx.params is not None else HybridParams())
