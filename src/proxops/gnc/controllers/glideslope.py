"""The glideslope approach along the docking axis (Hablani, Tapper & Dana-Bashian 2002).

Hablani, Tapper & Dana-Bashian, "Guidance and Relative Navigation for Autonomous
Rendezvous in a Circular Orbit", J. Guidance, Control, and Dynamics 25(3), 2002,
section "Glideslope guidance": the range to the target falls along a straight line
with a range rate proportional to the range plus a terminal rate,
``rho' = -(a rho + c)``, so ``rho(t) = (rho0 + c/a) exp(-a t) - c/a`` and the
approach lasts ``T = ln((a rho0 + c) / c) / a``. ``N`` pulses, ``T / N`` apart,
each carry the chaser by a CW coast (the STM, `proxops.cw.targeting_velocity`) to the
next waypoint ``rho(m T / N)``; the last one targets the port itself.

Here the line is the docking axis. A trial that starts off the axis first transfers
to the corridor's entry point at its own range along the axis ("align"), then flies
the glideslope. From the last pulse on, the trial re-aims every terminal period, closing at the terminal
rate: each re-aim targets the axis point ``c`` times the period closer ("terminal").

This module also holds `Corridor`, the docking-axis geometry the corridor-tracking
controllers (`lqr`, `hybrid`) share.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from proxops._rows import l2
from proxops.cw import targeting_velocity
from proxops.gnc.controllers import ControllerContext, register
from proxops.gnc.records import Command, NavState
from proxops.units import IN_M


@dataclass(frozen=True)
class Corridor:
    """The docking axis: the line through the port along the port's direction from the CW origin.

    ``rho`` is the range from the port along the axis (positive outside, toward the
    approaching chaser); the lateral offset is the rest of the offset from the port.
    """

    port_lvlh_m: tuple[float, float, float]

    @classmethod
    def from_context(cls, ctx: ControllerContext) -> Corridor:
        port = tuple(float(x) for x in ctx.port_lvlh_m)
        if not np.linalg.norm(port) > 0:
            raise ValueError(f"the docking axis needs a port away from the CW origin, got {port}")
        return cls(port)

    @property
    def port(self) -> np.ndarray:
        """(3,) port position, m."""
        return np.asarray(self.port_lvlh_m)

    @property
    def axis(self) -> np.ndarray:
        """(3,) unit vector of the docking axis (outward from the target through the port)."""
        p = self.port
        return p / np.linalg.norm(p)

    def split(self, r_lvlh_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Range along the axis (n,) and lateral offset (n, 3) of positions (n, 3), m (elementwise per row)."""
        u = self.axis
        rel = r_lvlh_m - self.port
        rho = rel[:, 0] * u[0] + rel[:, 1] * u[1] + rel[:, 2] * u[2]
        return rho, rel - rho[:, None] * u

    def point(self, rho_m: np.ndarray) -> np.ndarray:
        """Points (n, 3) on the axis at ranges `rho_m` (n,) from the port, m."""
        return self.port + rho_m[:, None] * self.axis


def safe_position(nav: NavState) -> np.ndarray:
    """The position estimate, with zeros where a trial has no estimate yet (those trials coast)."""
    return nav.r_lvlh_m if nav.valid.all() else np.where(nav.valid[:, None], nav.r_lvlh_m, 0.0)


@dataclass(frozen=True)
class GlideslopeParams:
    """The glideslope law and its pulse plan."""

    slope_per_s: float = 0.001
    """a: the range rate per metre of range along the axis, 1/s."""
    final_rate_mps: float = 0.01
    """c: the closing rate left at the port, m/s (within the 3 cm/s contact limit)."""
    n_pulses: int = 20
    """N: glideslope pulses from the corridor entry to the port."""
    align_speed_mps: float = 1.0 * IN_M
    """Mean speed of the transfer from an off-axis start to the corridor entry, m/s."""
    align_min_s: float = 10.0
    """Shortest transfer to the corridor entry, s."""
    align_tolerance_m: float = 0.01
    """A start closer than this to the docking axis begins the glideslope at once, m."""
    sense_s: float = 1.0
    """Between pulses the controller senses (and coasts) this often, s."""
    terminal_period_s: float = 5.0
    """After the last pulse, a trial not yet docked re-aims this often (and regains the axis in that time), s."""

    def __post_init__(self):
        for name in ("slope_per_s", "final_rate_mps", "align_speed_mps", "align_min_s", "sense_s", "terminal_period_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.n_pulses < 1:
            raise ValueError(f"n_pulses must be at least 1, got {self.n_pulses}")
        if not self.align_tolerance_m >= 0:
            raise ValueError(f"align_tolerance_m must be >= 0, got {self.align_tolerance_m}")


START, ALIGN, GLIDE, TERMINAL = 0, 1, 2, 3
MODE_NAMES = ("align", "glideslope", "terminal")
"""Recorded modes: the phase a trial is in (START reports as "align")."""


def glideslope_range(rho0_m, slope_per_s: float, final_rate_mps: float, t_s):
    """``rho(t) = (rho0 + c/a) exp(-a t) - c/a``: the range along the glideslope after t (Hablani et al. 2002)."""
    k = final_rate_mps / slope_per_s
    return (rho0_m + k) * np.exp(-slope_per_s * t_s) - k


def glideslope_duration_s(rho0_m, slope_per_s: float, final_rate_mps: float):
    """``T = ln((a rho0 + c) / c) / a``: the time the glideslope takes from range rho0 to the port."""
    return np.log1p(slope_per_s * np.maximum(rho0_m, 0.0) / final_rate_mps) / slope_per_s


@dataclass(frozen=True)
class Glideslope:
    ctx: ControllerContext
    params: GlideslopeParams
    name: str = "glideslope"
    mode_names: tuple[str, ...] = MODE_NAMES

    @property
    def corridor(self) -> Corridor:
        return Corridor.from_context(self.ctx)

    def steps(self, t_s) -> np.ndarray:
        """Whole steps (>= 1) nearest to durations `t_s`."""
        return np.maximum(1, np.rint(np.asarray(t_s) / self.ctx.dt_s)).astype(np.int64)

    def init_memory(self, n_trials):
        return {
            "phase": np.zeros(n_trials, np.int8),
            "pulse": np.zeros(n_trials, np.int64),  # glideslope pulses fired
            "rho0_m": np.zeros(n_trials),  # range along the axis where the glideslope began
            "pulse_steps": np.ones(n_trials, np.int64),  # steps between glideslope pulses
            "next_pulse": np.zeros(n_trials, np.int64),  # step of the next pulse
        }

    def command(self, nav, memory) -> Command:
        p, cor = self.params, self.corridor
        r = safe_position(nav)
        rho, lat = cor.split(r)
        lat_m = l2(lat)
        phase, pulse, rho0 = memory["phase"], memory["pulse"], memory["rho0_m"]
        pulse_steps, next_pulse = memory["pulse_steps"], memory["next_pulse"]
        due = nav.valid & (nav.step >= next_pulse)

        # A new trial on the axis, or one whose alignment transfer has ended, starts its glideslope here.
        start_align = due & (phase == START) & (lat_m > p.align_tolerance_m)
        start_glide = due & (((phase == START) & ~start_align) | (phase == ALIGN))
        rho0 = np.where(start_glide, np.maximum(rho, 0.0), rho0)
        duration = glideslope_duration_s(rho0, p.slope_per_s, p.final_rate_mps)
        pulse_steps = np.where(start_glide, self.steps(duration / p.n_pulses), pulse_steps)
        pulse = np.where(start_glide, 0, pulse)
        phase = np.where(start_align, ALIGN, np.where(start_glide, GLIDE, phase)).astype(np.int8)
        gliding = due & (phase == GLIDE)
        terminal = due & (phase == TERMINAL)

        # Targets and transfer times per branch (computed for every row, selected by the masks).
        align_steps = self.steps(np.maximum(p.align_min_s, lat_m / p.align_speed_mps))
        nominal_leg_s = duration / p.n_pulses
        wp = np.where(pulse + 1 >= p.n_pulses, 0.0,
                      glideslope_range(rho0, p.slope_per_s, p.final_rate_mps, (pulse + 1) * nominal_leg_s))
        # Terminal: close at c along the axis and regain the axis within one re-aim period.
        term_steps = self.steps(p.terminal_period_s)
        term_rho = np.maximum(rho - p.final_rate_mps * term_steps * self.ctx.dt_s, 0.0)
        rho_target = np.where(start_align, rho, np.where(gliding, wp, term_rho))
        leg_steps = np.where(start_align, align_steps, np.where(gliding, pulse_steps, term_steps))
        v_des = targeting_velocity(self.ctx.n_radps, leg_steps * self.ctx.dt_s, r, cor.point(rho_target))
        fire = start_align | gliding | terminal

        pulse = np.where(gliding, pulse + 1, pulse)
        ended = gliding & (pulse >= p.n_pulses)
        phase = np.where(ended, TERMINAL, phase).astype(np.int8)
        # the last pulse's leg is already flown with terminal re-aims: they catch the drift a bias in the
        # dead-reckoned velocity builds up over a whole leg, where it would miss the port
        period = np.where(start_align, align_steps, np.where(gliding & ~ended, pulse_steps, term_steps))
        next_pulse = np.where(fire, nav.step + period, next_pulse)
        sense = self.steps(p.sense_s)
        hold = np.where(nav.valid, np.clip(next_pulse - nav.step, 1, sense), 1)
        mode = np.maximum(phase - 1, 0).astype(np.int8)
        memory = {"phase": phase, "pulse": pulse, "rho0_m": rho0, "pulse_steps": pulse_steps, "next_pulse": next_pulse}
        return Command(np.where(fire[:, None], v_des, nav.v_lvlh_mps), fire, hold.astype(np.int64), mode, memory)


@register("glideslope", params=GlideslopeParams)
def _make(ctx: ControllerContext) -> Glideslope:
    return Glideslope(ctx, ctx.params if ctx.params is not None else GlideslopeParams())
