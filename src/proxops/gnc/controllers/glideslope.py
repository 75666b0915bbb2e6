"""The glideslope approach along the docking axis (Hablani, Tapper & Dana-Bashian 2002).

Hablani, Tapper & Dana-Bashian, "Guidance and Relative Navigation for Autonomous
Rendezvous in a Circular Orbit", J. Guidance, Control, and Dynamics 25(3), 2002,
section "Glideslope guidance": the range to the target falls along a straight line
with a range rate proportional to the range plus a terminal rate,
``rho' = -(a rho + c)``, so ``rho(t) = (rho0 + c/a) exp(-a t) - c/a`` and the
approach lasts ``T = ln((a rho0 + c) / c) / a``. ``N`` pulses, ``T / N`` apart,
each carry the chaser by a CW coast (the STM, `proxops.models.controllers.targeting`) to the
next waypoint ``rho(m T / N)``; the last one targets the port itself.

Here the line is the docking axis. A trial that starts off the axis first transfers
to the corridor's entry point at its own range along the axis ("align"), then flies
the glideslope. From the last pulse on, the trial re-aims every terminal period (shrinking to the sense
period over the last ``c`` x period of range), closing at the terminal rate: each re-aim targets the axis point
``c`` times the period closer ("terminal").

From far out the law's first rate ``a rho0 + c`` exceeds what one burn gives, so the rate is capped
(``max_rate_mps``: at the cap down to the range where the law's own rate is lower), a long glideslope
fires a pulse at least every ``max_pulse_period_s``, and a burn that asks more than the thrusters' per-burn
limit (``max_pulse_dv_mps``) is planned again one sense later instead of being counted.

This module also holds `Corridor`, the docking-axis geometry the corridor-tracking
controllers (`lqr`, `hybrid`) share.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from proxops._jit import loop
from proxops.gnc.controllers import ControllerContext, PerTrial, per_trial, register
from proxops.gnc.records import Command
from proxops.models import controllers
from proxops.models.controllers import ALIGN, GLIDE, START, TERMINAL, glideslope_duration_s, glideslope_range  # noqa: F401 - the phases and the law, public here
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
    terminal_period_s: float = 2.0
    """After the last pulse, a trial not yet docked re-aims this often (and regains the axis in that time), s; the
    period shrinks to `sense_s` over the last ``c`` x this of range."""
    max_rate_mps: float = 1.0 * IN_M
    """The highest range rate, m/s: from a range where a rho + c exceeds it, the range falls at this rate until the
    law's own rate is lower (the `physical` thrusters' per-burn limit: a pulse from rest asks about this much)."""
    max_pulse_period_s: float = 45.0
    """The longest time between pulses, s: a long glideslope fires more than `n_pulses` (each pulse then cancels
    only that long a drift of the CW accelerations)."""
    max_pulse_dv_mps: float = 1.0 * IN_M
    """The largest change per axis one burn gives (set it to the thrusters' `max_dv_per_axis_mps`), m/s: a burn
    that asks more is planned again one sense later, from where the short burn left the trial."""

    def __post_init__(self):
        for name in ("slope_per_s", "final_rate_mps", "align_speed_mps", "align_min_s", "sense_s", "terminal_period_s",
                     "max_pulse_period_s", "max_pulse_dv_mps"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if not self.max_rate_mps > self.final_rate_mps:
            raise ValueError(f"max_rate_mps must exceed final_rate_mps, got {self.max_rate_mps} and {self.final_rate_mps}")
        if self.n_pulses < 1:
            raise ValueError(f"n_pulses must be at least 1, got {self.n_pulses}")
        if not self.align_tolerance_m >= 0:
            raise ValueError(f"align_tolerance_m must be >= 0, got {self.align_tolerance_m}")


MODE_NAMES = ("align", "glideslope", "terminal")
"""Recorded modes: the phase a trial is in (START reports as "align")."""


@dataclass(frozen=True)
class Glideslope(PerTrial):
    ctx: ControllerContext
    params: GlideslopeParams
    name: str = "glideslope"
    mode_names: tuple[str, ...] = MODE_NAMES

    @property
    def corridor(self) -> Corridor:
        return Corridor.from_context(self.ctx)

    def init_memory(self, n_trials):
        return {
            "phase": np.zeros(n_trials, np.int8),
            "pulse": np.zeros(n_trials, np.int64),  # glideslope pulses fired
            "rho0_m": np.zeros(n_trials),  # range along the axis where the glideslope began
            "pulse_steps": np.ones(n_trials, np.int64),  # steps between glideslope pulses
            "next_pulse": np.zeros(n_trials, np.int64),  # step of the next pulse
        }

    @cached_property
    def settings(self) -> controllers.GlideslopeSettings:
        """The per-trial law's settings (`proxops.models.controllers.glideslope_command`)."""
        return controllers.glideslope_settings(self.params, self.ctx, self.corridor.axis)

    def fused_part(self) -> tuple:
        """This controller on the fused route (`proxops._fused`): its kind, its packed settings and the memory
        it keeps, by name."""
        return controllers.GLIDESLOPE, self.packed, ("phase", "pulse", "rho0_m", "pulse_steps", "next_pulse")

    def command(self, nav, memory) -> Command:
        new = {key: np.array(memory[key], dtype) for key, dtype in _MEMORY.items()}  # copies, updated in place
        out = per_trial(_loop, self.packed, nav, *new.values())
        return Command(out.v_des_lvlh_mps, out.fire, out.hold_steps, out.mode, new)


_MEMORY = {"phase": np.int8, "pulse": np.int64, "rho0_m": np.float64, "pulse_steps": np.int64, "next_pulse": np.int64}
"""The memory's arrays, in the order the per-trial function takes them."""

_loop = loop("glideslope")
"""`proxops.models.controllers.glideslope_command` of every trial."""


@register("glideslope", params=GlideslopeParams)
def _make(ctx: ControllerContext) -> Glideslope:
    return Glideslope(ctx, ctx.params if ctx.params is not None else GlideslopeParams())
