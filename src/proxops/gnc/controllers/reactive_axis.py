"""The reactive architecture with per-axis behaviour weights (paper section IX).

The paper's reactive controller averages all five behaviours' proposals with one
normaliser, eq. (4) ``T = sum(T_i w_i) / sum(w_i)``. Far from the port the move-closer
weight ``|d| + 1`` dominates that sum, so the path-keeping behaviours (stay on orbit,
stay in plane) propose almost nothing until the approach is nearly over. Section IX
proposes weighting the behaviours per axis instead; here each axis runs eq. (4) over
the behaviours that act on it:

- approach axis: move closer (eq. 5), don't hit (eq. 6), station keeping (eq. 7),
  exactly as in `reactive`;
- each lateral axis: its path-keeping behaviour (eq. 8 or 9, weight times
  ``path_scale``) and a station keeping of its own, eq. (7) on that axis's offset
  (amplitude ``lateral_b``, width ``lateral_sigma_in``), which proposes zero and
  damps the lateral motion near the axis.

Lengths in the weights are in inches, as the paper's constants assume. The recorded
mode is the behaviour with the largest share of its own axis's weights.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

from proxops._jit import loop
from proxops.gnc.controllers import ControllerContext, PerTrial, per_trial, register
from proxops.gnc.controllers.reactive import BEHAVIOURS, Reactive, ReactiveParams
from proxops.gnc.records import Command
from proxops.models import controllers
from proxops.units import IN_M


@dataclass(frozen=True)
class ReactiveAxisParams:
    """The reactive behaviours' constants, and the lateral axes' own weights."""

    a: float = 39.0 / 40.0
    """Eq. (6) base of the don't-hit weight."""
    b: float = 10.0
    """Eq. (7) amplitude of the approach axis's station keeping."""
    sigma_in: float = 2.0
    """Eq. (7) width on the approach axis, in."""
    lateral_b: float = 10.0
    """Eq. (7) amplitude of each lateral axis's station keeping."""
    lateral_sigma_in: float = 2.0
    """Eq. (7) width on each lateral axis, in."""
    path_scale: float = 1.0
    """Multiplies the path-keeping weights (eqs. 8-9)."""
    unit_speed_mps: float = 1.0 * IN_M
    """The speed every behaviour proposes, m/s."""

    def __post_init__(self):
        if not 0 < self.a < 1:
            raise ValueError(f"a must lie in (0, 1), got {self.a}")
        for name in ("b", "sigma_in", "lateral_b", "lateral_sigma_in", "path_scale", "unit_speed_mps"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")


@dataclass(frozen=True)
class ReactiveAxis(PerTrial):
    ctx: ControllerContext
    params: ReactiveAxisParams
    name: str = "reactive-axis"
    mode_names: tuple[str, ...] = BEHAVIOURS

    def init_memory(self, n_trials):
        return {}

    @cached_property
    def settings(self) -> controllers.ReactiveAxisSettings:
        """The per-trial law's settings (`proxops.models.controllers.reactive_axis_command`); the axes are
        `reactive`'s."""
        axes = Reactive(self.ctx, ReactiveParams()).axes
        return controllers.reactive_axis_settings(self.params, self.ctx, axes, IN_M)

    def fused_part(self) -> tuple:
        """This controller on the fused route (`proxops._fused`): its kind, its packed settings and the memory
        it keeps, by name."""
        return controllers.REACTIVE_AXIS, self.packed, ()

    def command(self, nav, memory) -> Command:
        return per_trial(_loop, self.packed, nav)


_loop = loop("reactive_axis")
"""`proxops.models.controllers.reactive_axis_command` of every trial."""


@register("reactive-axis", params=ReactiveAxisParams)
def _make(ctx: ControllerContext) -> ReactiveAxis:
    return ReactiveAxis(ctx, ctx.params if ctx.params is not None else ReactiveAxisParams())
