"""A user controller in one file: a proportional approach along the estimate.

Run it alone:        python examples/my_controller.py
Or through proxops:  proxops run --controller examples/my_controller.py --sensor laser --filter kalman
"""

from dataclasses import dataclass

import numpy as np

from proxops.gnc.controllers import register
from proxops.gnc.records import Command
from proxops.sim import RunConfig, simulate
from proxops.summary import summarize


@dataclass(frozen=True)
class PDParams:
    """The controller's parameters: a study's `params = {...}` is checked against these fields."""

    gain_per_s: float = 0.02
    """Desired speed per metre of distance to the port."""
    min_speed_mps: float = 0.01
    max_speed_mps: float = 0.02
    replan_s: float = 1.0

    def __post_init__(self):
        if not 0 < self.min_speed_mps <= self.max_speed_mps:
            raise ValueError("need 0 < min_speed_mps <= max_speed_mps")
        if not self.gain_per_s > 0 or not self.replan_s > 0:
            raise ValueError("gain_per_s and replan_s must be positive")


@register("pd-approach", params=PDParams)
def make(ctx):
    p = ctx.params or PDParams()
    port = np.asarray(ctx.port_lvlh_m)
    hold = max(1, round(p.replan_s / ctx.dt_s))

    class PDApproach:
        name = "pd-approach"

        def init_memory(self, n_trials):
            return {}

        def command(self, nav, memory):
            # Desired velocity: toward the port, max_speed far out, slowing to min_speed near it.
            n = nav.r_lvlh_m.shape[0]
            to_port = port - np.nan_to_num(nav.r_lvlh_m)
            dist = np.linalg.norm(to_port, axis=1, keepdims=True)
            speed = np.clip(p.gain_per_s * dist, p.min_speed_mps, p.max_speed_mps)
            v_des = speed * to_port / np.maximum(dist, 1e-9)
            fire = nav.valid.copy()
            return Command(v_des, fire, np.full(n, hold), np.zeros(n, np.int8))

    return PDApproach()


if __name__ == "__main__":
    r0 = np.tile([2.54, 1.27, 0.94], (50, 1))
    res = simulate(RunConfig(profile="physical", arch="pd-approach", sensor="laser", filter="kalman"), r0, seed=1)
    s = summarize(res.outcome, res.metrics)
    print(s["outcomes"], {k: round(v, 3) for k, v in s["summary"].items() if v is not None})
