"""A hybrid architecture: a deliberative CW plan through waypoints, with reactive safety behaviours blended in.

The deliberative layer (as the paper's section VI-A, re-planned from the estimate)
flies CW transfers (`proxops.cw.targeting_velocity`) through a sequence of waypoints
on the docking axis (`glideslope.Corridor`) and then to the port: each re-plan aims at
the current waypoint over ``max(replan period, distance / approach speed)`` with the
speed capped at the approach speed; a waypoint is passed once the estimate is within
its radius. The reactive layer (in the spirit of section VI-B) holds three behaviours,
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

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from proxops._rows import l2
from proxops.cw import targeting_velocity
from proxops.gnc.controllers import ControllerContext, register
from proxops.gnc.controllers.glideslope import Corridor, safe_position
from proxops.gnc.records import Command
from proxops.units import IN_M


@dataclass(frozen=True)
class HybridParams:
    """The plan's waypoints and speeds, and the safety behaviours' triggers and weights."""

    waypoints_m: tuple[float, ...] = (2.0, 0.5)
    """Ranges from the port along the docking axis of the plan's waypoints, outermost first, m."""
    waypoint_radius_m: float = 0.05
    """A waypoint is passed once the estimate is this close to it, m."""
    approach_speed_mps: float = 1.0 * IN_M
    """The plan's speed (the paper's 1 in/s), m/s."""
    replan_s: float = 2.0
    """Time between re-plans (and burns), s."""
    corridor_deg: float = 20.0
    """Half-angle of the corridor about the docking axis, seen from the port, deg."""
    corridor_min_halfwidth_m: float = 0.01
    """The corridor's half-width at the port, m."""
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

    def __post_init__(self):
        w = self.waypoints_m
        if any(not x > 0 for x in w) or any(a <= b for a, b in zip(w, w[1:])):
            raise ValueError(f"waypoints_m must be positive and decreasing, got {w}")
        for name in ("waypoint_radius_m", "approach_speed_mps", "replan_s", "corridor_min_halfwidth_m", "keepout_speed_mps",
                     "path_time_s", "speed_gain_per_s", "port_speed_mps"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("keepout_radius_m", "keepout_margin_m", "keepout_weight", "path_weight"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0 < self.corridor_deg < 90:
            raise ValueError(f"corridor_deg must lie in (0, 90), got {self.corridor_deg}")
        if not self.port_speed_mps <= self.approach_speed_mps:
            raise ValueError("need port_speed_mps <= approach_speed_mps")


TRANSFER, FINAL, PATH, KEEPOUT, LIMIT = 0, 1, 2, 3, 4
MODE_NAMES = ("transfer", "final approach", "path keeping", "keep-out", "speed limit")


@dataclass(frozen=True)
class Hybrid:
    ctx: ControllerContext
    params: HybridParams
    name: str = "hybrid"
    mode_names: tuple[str, ...] = MODE_NAMES

    @cached_property
    def replan_steps(self) -> int:
        return max(1, round(self.params.replan_s / self.ctx.dt_s))

    def init_memory(self, n_trials):
        return {"leg": np.full(n_trials, -1, np.int64)}  # index of the waypoint aimed at (len: the port); -1 not started

    def command(self, nav, memory) -> Command:
        p, cor = self.params, Corridor.from_context(self.ctx)
        n = nav.r_lvlh_m.shape[0]
        ok = nav.valid
        r = safe_position(nav)
        rho, lat = cor.split(r)
        lat_m = l2(lat)
        ranges = np.asarray(p.waypoints_m + (0.0,))
        n_wp = len(p.waypoints_m)

        # Deliberative layer: the waypoint aimed at, then a speed-capped CW transfer to it.
        first = np.searchsorted(-ranges[:n_wp], -(rho - p.waypoint_radius_m), side="right")  # first waypoint inside
        leg = np.where(memory["leg"] < 0, first, memory["leg"])
        for _ in range(n_wp):  # pass every waypoint the estimate has reached (at most all of them)
            target = cor.point(ranges[leg])
            reached = (leg < n_wp) & (l2(r - target) < p.waypoint_radius_m)
            leg = np.where(reached, leg + 1, leg)
        target = cor.point(ranges[leg])
        dist = l2(r - target)
        horizon = np.maximum(self.replan_steps * self.ctx.dt_s, dist / p.approach_speed_mps)
        v_plan = targeting_velocity(self.ctx.n_radps, horizon, r, target)
        v_plan = v_plan * np.minimum(1.0, p.approach_speed_mps / np.maximum(l2(v_plan), 1e-300))[:, None]

        # Reactive layer: which safety behaviours fire, and the blend of eq. (4).
        halfwidth = np.maximum(p.corridor_min_halfwidth_m, np.maximum(rho, 0.0) * np.tan(np.radians(p.corridor_deg)))
        outside = lat_m > halfwidth
        r_m = l2(r)
        keepout = ok & outside & (r_m < p.keepout_radius_m + p.keepout_margin_m)
        path = ok & outside & (leg >= 1)
        w_ko = np.where(keepout, p.keepout_weight, 0.0)
        w_path = np.where(path, p.path_weight, 0.0)
        v_ko = (p.keepout_speed_mps / np.maximum(r_m, 1e-300))[:, None] * r
        v_path = -lat / p.path_time_s
        u = cor.axis
        plan_along = v_plan[:, 0] * u[0] + v_plan[:, 1] * u[1] + v_plan[:, 2] * u[2]
        plan_lat = v_plan - plan_along[:, None] * u
        ko_along = v_ko[:, 0] * u[0] + v_ko[:, 1] * u[1] + v_ko[:, 2] * u[2]
        ko_lat = v_ko - ko_along[:, None] * u
        along = (plan_along + w_ko * ko_along) / (1.0 + w_ko)
        lateral = (plan_lat + w_ko[:, None] * ko_lat + w_path[:, None] * v_path) / (1.0 + w_ko + w_path)[:, None]
        v = along[:, None] * u + lateral

        d_port = l2(r - cor.port)
        limit = np.clip(p.speed_gain_per_s * d_port, p.port_speed_mps, p.approach_speed_mps)
        speed = l2(v)
        limited = ok & (speed > limit * (1.0 + 1e-9))  # the plan's own cap at the approach speed is not a firing
        v = v * np.where(limited, limit / np.maximum(speed, 1e-300), 1.0)[:, None]

        mode = np.where(keepout, KEEPOUT, np.where(path, PATH, np.where(limited, LIMIT,
                        np.where(leg >= n_wp, FINAL, TRANSFER))))
        leg = np.where(ok, leg, memory["leg"])
        return Command(v, ok.copy(), np.full(n, self.replan_steps, np.int64), np.where(ok, mode, 0).astype(np.int8),
                       {"leg": leg})


@register("hybrid", params=HybridParams)
def _make(ctx: ControllerContext) -> Hybrid:
    return Hybrid(ctx, ctx.params if ctx.params is not None else HybridParams())
