"""A plugin controller for the comparison study: null the lateral offset first, then close along the docking axis.

Its parameters are a pydantic model, so a study's `params = {...}` is validated
(types, ranges, unknown names) before anything runs.
"""

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from proxops.gnc.controllers import register
from proxops.gnc.records import Command

LATERAL, CLOSING = 0, 1


class LateralFirstParams(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    lateral_gain_per_s: float = Field(0.1, gt=0, description="lateral speed per metre of lateral offset")
    max_lateral_speed_mps: float = Field(0.02, gt=0)
    approach_speed_mps: float = Field(0.015, gt=0, le=0.0254, description="closing speed along the docking axis")
    corridor_m: float = Field(0.05, gt=0, description="lateral offset below which the closing starts")
    dock_tolerance_m: float = Field(0.006, gt=0, description="lateral offset allowed for the last 5 cm")
    replan_s: float = Field(1.0, gt=0)


@register("lateral-first", params=LateralFirstParams)
def make(ctx):
    p = ctx.params or LateralFirstParams()
    port = np.asarray(ctx.port_lvlh_m)
    axis = int(np.argmax(np.abs(port)))
    lateral = [i for i in range(3) if i != axis]
    hold = max(1, round(p.replan_s / ctx.dt_s))

    class LateralFirst:
        name = "lateral-first"
        mode_names = ("lateral", "closing")

        def init_memory(self, n_trials):
            return {}

        def command(self, nav, memory):
            n = nav.r_lvlh_m.shape[0]
            rel = np.nan_to_num(nav.r_lvlh_m) - port
            v_des = np.zeros((n, 3))
            v_des[:, lateral] = np.clip(-p.lateral_gain_per_s * rel[:, lateral], -p.max_lateral_speed_mps, p.max_lateral_speed_mps)
            off = np.hypot(rel[:, lateral[0]], rel[:, lateral[1]])
            along = rel[:, axis] * np.sign(port[axis])
            # close inside the corridor; in the last 5 cm only once the lateral offset is within the dock's tolerance
            closing = (off < p.corridor_m) & ((along > 0.05) | (off < p.dock_tolerance_m))
            speed = np.minimum(p.approach_speed_mps, np.maximum(0.5 * along, 0.005))  # slowing within a few cm
            v_des[:, axis] = np.where(closing, -np.sign(port[axis]) * speed, 0.0)
            mode = np.where(closing, CLOSING, LATERAL).astype(np.int8)
            return Command(v_des, nav.valid.copy(), np.full(n, hold), mode)

    return LateralFirst()
