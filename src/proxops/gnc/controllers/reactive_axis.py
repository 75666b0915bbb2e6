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

import numpy as np

from proxops.gnc.controllers import ControllerContext, register
from proxops.gnc.controllers.reactive import BEHAVIOURS, Reactive, ReactiveParams, _dominant
from proxops.gnc.records import Command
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
class ReactiveAxis:
    ctx: ControllerContext
    params: ReactiveAxisParams
    name: str = "reactive-axis"
    mode_names: tuple[str, ...] = BEHAVIOURS

    def init_memory(self, n_trials):
        return {}

    @cached_property
    def reactive(self) -> Reactive:
        """The paper's behaviours (weights and proposals), shared with `reactive`."""
        p = self.params
        return Reactive(self.ctx, ReactiveParams(a=p.a, b=p.b, sigma_in=p.sigma_in, unit_speed_mps=p.unit_speed_mps))

    def command(self, nav, memory) -> Command:
        p, rc = self.params, self.reactive
        n = nav.r_lvlh_m.shape[0]
        ok = nav.valid
        all_ok = bool(ok.all())
        r = nav.r_lvlh_m if all_ok else np.where(ok[:, None], nav.r_lvlh_m, 0.0)
        w, s = rc.weights(r)
        ax, lat1, lat2 = rc.axes
        d = (r - np.asarray(self.ctx.port_lvlh_m)) / IN_M
        v = np.zeros((n, 3))
        approach_total = w[:, 0] + w[:, 1] + w[:, 2]
        v[:, ax] = (w[:, 0] * s[:, 0] + w[:, 1] * s[:, 1]) / approach_total
        share = np.empty((n, 5))
        share[:, 0], share[:, 1], share[:, 2] = w[:, 0] / approach_total, w[:, 1] / approach_total, w[:, 2] / approach_total
        for j, axis in ((3, lat1), (4, lat2)):
            e = d[:, axis]
            hold = p.lateral_b * np.exp(-(e**2) / (2.0 * p.lateral_sigma_in**2))  # eq. (7) on this axis
            path = p.path_scale * w[:, j]
            v[:, axis] = path * s[:, j] / (path + hold)
            share[:, j] = path / (path + hold)
            share[:, 2] = np.maximum(share[:, 2], hold / (path + hold))
        mode = _dominant(share)
        v_des = v * p.unit_speed_mps
        return Command(v_des, ok.copy(), np.ones(n, np.int64), np.where(ok, mode, 0).astype(np.int8))


@register("reactive-axis", params=ReactiveAxisParams)
def _make(ctx: ControllerContext) -> ReactiveAxis:
    return ReactiveAxis(ctx, ctx.params if ctx.params is not None else ReactiveAxisParams())
