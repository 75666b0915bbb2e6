"""Comparing the results of two routes of the same trials (`proxops.sim.simulate` with and without its shortcuts)."""

import numpy as np


def fused_against_step_loop(cfg, r0, seed, params=None, record=None, coast_jumps=True):
    """`cfg`'s trials from `r0` on the per-step route (with the compiled coasts between a controller's calls, or
    without them: `coast_jumps`) and on the default (fused) route, checked equal bit for bit: outcomes, final states,
    every metric and every recorded step. Returns both results, the per-step route's first."""
    from proxops.sim import simulate

    step_loop = simulate(cfg, r0, seed=seed, fused=False, coast_jumps=coast_jumps, params=params, record=record)
    fused = simulate(cfg, r0, seed=seed, params=params, record=record)
    for name in ("outcome", "collision", "r_final_lvlh_m", "v_final_lvlh_mps"):
        np.testing.assert_array_equal(getattr(step_loop, name), getattr(fused, name), err_msg=name)
    for m in step_loop.metrics:
        np.testing.assert_array_equal(step_loop.metrics[m], fused.metrics[m], err_msg=m)
    for c in step_loop.trajectory or {}:
        np.testing.assert_array_equal(step_loop.trajectory[c], fused.trajectory[c], err_msg=c)
    return step_loop, fused
