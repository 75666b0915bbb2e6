"""Consistency of the cw-kalman filter under J2 and differential drag: the mean NEES of position and velocity.

    python examples/truth/nees.py [TRIALS_PER_START]

Physical profile, laser, truth_model = j2 with drag (289 km, density 2.4e-11 kg/m^3, ballistic coefficients
0.015 and 0.01 m^2/kg); the deliberative, reactive, glideslope and LQR controllers from two points of the
paper's grid, 30 trials each by default, seed 11. Prints, per filter setting and sample time, the range over the
controllers of the mean NEES of the six states (6 when the filter's covariance is right) with the 95 % band of
one controller's mean, and the bias state's mean along-track estimate (the numbers of docs/navigation.md).
"""

from __future__ import annotations

import sys

import numpy as np
from scipy.stats import chi2

from proxops.sim import Model, RunConfig, init_state, step

DRAG = (("truth_model", "j2"), ("atmosphere_density_kg_per_m3", 2.4e-11), ("chaser_ballistic_m2_per_kg", 0.015),
        ("target_ballistic_m2_per_kg", 0.01))
ARCHS = ("deliberative", "reactive", "glideslope", "lqr")
STARTS_M = ((12.7, 1.27, 0.94), (7.62, -1.27, 0.0))
TIMES_S = (30.0, 100.0, 200.0, 300.0)
FILTERS = {"no process noise": (("cw_kalman_accel_psd_m2_per_s3", 0.0),),
           "white noise (default)": (),
           "drag bias state": (("cw_kalman_drag_bias", True),)}


def approach(arch: str, extra, per_start: int) -> dict:
    """Per sample time: the mean NEES of the running trials, their count and the mean along-track bias estimate."""
    model = Model.build(RunConfig(profile="physical", arch=arch, sensor="laser", filter="cw-kalman",
                                  params=DRAG + tuple(extra)))
    s = init_state(model, np.repeat(np.array(STARTS_M), per_start, axis=0), seed=11)
    at = {int(round(t / model.dt_s)): t for t in TIMES_S}
    out = {}
    while len(out) < len(at):
        s = step(model, s)
        k = int(s.step.max())
        if k in at:
            run = s.outcome == 0
            e = np.concatenate([s.nav["x_m"] - s.r_lvlh_m, s.nav["v_mps"] - s.v_lvlh_mps], axis=1)[run]
            p = s.nav["cov_rv"][run][:, :6, :6]
            nees = np.einsum("ni,ni->n", e, np.linalg.solve(p, e[:, :, None])[:, :, 0])
            bias = s.nav["bias_mps2"][run, 1].mean() if "bias_mps2" in s.nav else np.nan
            out[at[k]] = (nees.mean(), int(run.sum()), bias)
    return out


def main(per_start: int) -> None:
    n = per_start * len(STARTS_M)
    lo, hi = chi2.ppf([0.025, 0.975], 6 * n) / n
    print(f"95 % band of one controller's mean NEES over {n} trials: [{lo:.2f}, {hi:.2f}]")
    for label, extra in FILTERS.items():
        runs = {arch: approach(arch, extra, per_start) for arch in ARCHS}
        cells = []
        for t in TIMES_S:
            q = [runs[a][t][0] for a in ARCHS]
            cells.append(f"{t:.0f} s: {min(q):.1f}-{max(q):.1f}")
        print(f"{label:22s} " + "  ".join(cells))
        if label == "drag bias state":
            b = [runs[a][TIMES_S[-1]][2] for a in ARCHS]
            print(f"{'':22s} along-track bias at {TIMES_S[-1]:.0f} s: {min(b):.3g} to {max(b):.3g} m/s^2")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 30)
