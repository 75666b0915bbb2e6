"""A user controller in one file: a proportional-derivative approach along the estimate.

Run it:  python examples/my_controller.py
"""

import numpy as np

from proxops.gnc.controllers import register
from proxops.gnc.records import Command
from proxops.sim import RunConfig, simulate
from proxops.summary import summarize


@register("pd-approach")
def make(ctx):
    port = np.asarray(ctx.port_lvlh_m)

    class PDApproach:
        name = "pd-approach"

        def init_memory(self, n_trials):
            return {}

        def command(self, nav, memory):
            # Desired velocity: toward the port, 2 cm/s far out, slowing to 1 cm/s near it.
            n = nav.r_lvlh_m.shape[0]
            to_port = port - np.nan_to_num(nav.r_lvlh_m)
            dist = np.linalg.norm(to_port, axis=1, keepdims=True)
            speed = np.clip(0.02 * dist, 0.01, 0.02)
            v_des = speed * to_port / np.maximum(dist, 1e-9)
            fire = nav.valid.copy()
            return Command(v_des, fire, np.full(n, 10), np.zeros(n, np.int8))  # re-plan every 1 s

    return PDApproach()


if __name__ == "__main__":
    r0 = np.tile([2.54, 1.27, 0.94], (50, 1))
    res = simulate(RunConfig(profile="physical", arch="pd-approach", sensor="laser", filter="kalman"), r0, seed=1)
    s = summarize(res.outcome, res.metrics)
    print(s["outcomes"], {k: round(v, 3) for k, v in s["summary"].items() if v is not None})
