"""Accuracy of the navigation filters on the same laser trials: NEES of cw-kalman, and error RMS of both.

    python examples/filter_accuracy.py [N_TRIALS]

Physical profile, from (254, 127, 94) cm, seed 2026. Prints the mean NEES of the six
states at 10, 40 and 80 s with its chi-square 95 % band, then per controller and filter
the outcome, fuel and the RMS position and velocity error over every step after the
first fix (the numbers quoted in docs/navigation.md).
"""

from __future__ import annotations

import sys

import numpy as np
from scipy.stats import chi2

from proxops.sim import Model, RunConfig, init_state, simulate, step

IC_M, SEED = (2.54, 1.27, 0.94), 2026


def nees(n: int) -> None:
    model = Model.build(RunConfig(profile="physical", arch="deliberative", sensor="laser", filter="cw-kalman"))
    s = init_state(model, np.tile(IC_M, (n, 1)), seed=SEED)
    lo, hi = chi2.ppf([0.025, 0.975], 6 * n) / n
    print(f"cw-kalman, {n} trials: 95 % band of the mean NEES [{lo:.3f}, {hi:.3f}]")
    while int(s.step[0]) < 800:
        s = step(model, s)
        if int(s.step[0]) in (100, 400, 800):
            e = np.concatenate([s.nav["x_m"] - s.r_lvlh_m, s.nav["v_mps"] - s.v_lvlh_mps], axis=1)
            q = np.einsum("ni,ni->n", e, np.linalg.solve(s.nav["cov_rv"], e[:, :, None])[:, :, 0])
            print(f"  t = {s.step[0] * model.dt_s:4.0f} s: mean NEES {q.mean():.3f} ({(s.outcome == 0).sum()} running)")


def errors(n: int) -> None:
    for arch in ("deliberative", "reactive"):
        for filt in ("kalman", "cw-kalman"):
            res = simulate(RunConfig(profile="physical", arch=arch, sensor="laser", filter=filt), np.tile(IC_M, (n, 1)),
                           seed=SEED, record=True)
            tr = res.trajectory
            e = np.stack([tr[f"est_{a}_m"] - tr[f"{a}_m"] for a in "xyz"], axis=1)
            ev = np.stack([tr[f"est_v{a}_mps"] - tr[f"v{a}_mps"] for a in "xyz"], axis=1)
            print(f"{arch:12s} {filt:9s} docked {np.mean(res.outcome == 1):4.0%}  time {res.metrics['time_s'].mean():6.1f} s  "
                  f"fuel {100 * res.metrics['fuel_l1_mps'].mean():6.2f} cm/s  "
                  f"position RMS {100 * np.sqrt(np.nanmean(np.sum(e * e, axis=1))):.2f} cm  "
                  f"velocity RMS {1000 * np.sqrt(np.nanmean(np.sum(ev * ev, axis=1))):.3f} mm/s")


if __name__ == "__main__":
    n_trials = int(sys.argv[1]) if len(sys.argv) > 1 else 200
    nees(n_trials)
    errors(n_trials)
