"""A user controller written once, as a per-trial function: it runs on the fused whole-trial loop.

Run it alone:        python examples/kernel_controller.py
Or through proxops:  proxops run --controller examples/kernel_controller.py --sensor laser --filter kalman --trials 1000
"""

import math
from dataclasses import dataclass

import numpy as np

from proxops.gnc.controllers import register
from proxops.gnc.controllers.kernel import KernelController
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
    final_m: float = 1.0
    """Within this distance of the port the mode reads "final"."""

    def __post_init__(self):
        if not 0 < self.min_speed_mps <= self.max_speed_mps:
            raise ValueError("need 0 < min_speed_mps <= max_speed_mps")
        if not self.gain_per_s > 0 or not self.replan_s > 0:
            raise ValueError("gain_per_s and replan_s must be positive")


def pd_command(s, step, ok, x0, x1, x2, v0, v1, v2, mem):
    """One trial's command: toward the port, max_speed far out, slowing to min_speed near it.

    s: gain, min and max speed, steps between calls, the port (x, y, z), the final range; mem[0] counts the plans.
    """
    if not ok:  # no fix yet: coast a step
        return 0.0, 0.0, 0.0, 0, False, 1, mem
    t0, t1, t2 = s[4] - x0, s[5] - x1, s[6] - x2
    dist = math.sqrt((t0 * t0 + t1 * t1) + t2 * t2)
    speed = min(max(s[0] * dist, s[1]), s[2])
    f = speed / max(dist, 1e-9)
    mode = 1 if dist <= s[7] else 0
    return t0 * f, t1 * f, t2 * f, mode, True, int(s[3]), (mem[0] + 1.0, mem[1], mem[2], mem[3], mem[4])


@register("pd-kernel", params=PDParams)
def make(ctx):
    p = ctx.params or PDParams()
    hold = max(1, round(p.replan_s / ctx.dt_s))
    settings = (p.gain_per_s, p.min_speed_mps, p.max_speed_mps, hold, *ctx.port_lvlh_m, p.final_m)
    return KernelController("pd-kernel", pd_command, settings, memory=("n_plans",), mode_names=("approach", "final"))


if __name__ == "__main__":
    r0 = np.tile([2.54, 1.27, 0.94], (1000, 1))
    res = simulate(RunConfig(profile="physical", arch="pd-kernel", sensor="laser", filter="kalman"), r0, seed=1)
    s = summarize(res.outcome, res.metrics)
    print(s["outcomes"], {k: round(v, 3) for k, v in s["summary"].items() if v is not None})
