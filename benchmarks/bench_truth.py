"""Truth beyond CW: the cost of a trial under J2 + drag against the same trial under CW truth, on the per-step route
and on the default route (whole fused trials, for both truth models).

Every side runs the same batch (the paper's 27 grid initial conditions, cycled) with the same controller, sensor
and filter, one after the other in the same process (kernels compiled and warmed first), alternating for
``--repeat`` rounds; each side's CPU seconds are summed over the rounds. Reported: trial-steps/s of each side and
the two ratios of J2 + drag to CW, route by route. With ``--passive-safety ORBITS`` two more sides run the default
route with passive safety checked (free drift over ORBITS orbits, every ``--check-s`` seconds, against a sphere of
``--radius`` m: 0 the keep-out sphere), and what the check costs is reported for both truth models.

    python benchmarks/bench_truth.py [--trials 64] [--max-time 300] [--repeat 3] [--arch deliberative] [--filter kalman]
        [--passive-safety 1 --check-s 60 --radius 0] [--start 0,1000,0 --approach vbar]

``--start`` puts every trial at one start (m, LVLH; with ``--approach``) instead of the paper's grid.
"""

from __future__ import annotations

import argparse
import itertools
import platform
import time

import numpy as np

from proxops.paper_data import GRID_X_CM, GRID_Y_CM, GRID_Z_CM
from proxops.sim import RunConfig, simulate

GRID_M = np.array(list(itertools.product(GRID_X_CM, GRID_Y_CM, GRID_Z_CM))) / 100.0
J2_DRAG = (("truth_model", "j2"), ("atmosphere_density_kg_per_m3", 3e-11))


def timed(cfg: RunConfig, r0: np.ndarray, **kw) -> tuple[float, int]:
    t0 = time.process_time()
    res = simulate(cfg, r0, seed=1, parallel=False, **kw)
    return time.process_time() - t0, int(res.metrics["n_steps"].sum())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=64)
    ap.add_argument("--max-time", type=float, default=300.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--arch", default="deliberative")
    ap.add_argument("--sensor", default="laser")
    ap.add_argument("--filter", default="kalman")
    ap.add_argument("--passive-safety", type=float, default=0.0, metavar="ORBITS")
    ap.add_argument("--check-s", type=float, default=60.0)
    ap.add_argument("--radius", type=float, default=0.0)
    ap.add_argument("--start", default=None, metavar="X,Y,Z")
    ap.add_argument("--approach", default="rbar")
    a = ap.parse_args()
    r0 = GRID_M[np.arange(a.trials) % len(GRID_M)]
    if a.start:
        r0 = np.tile([float(c) for c in a.start.split(",")], (a.trials, 1))
    base = dict(arch=a.arch, sensor=a.sensor, filter=a.filter, max_time_s=a.max_time, approach=a.approach)
    sides = {
        "cw, per step": (RunConfig(**base), dict(fused=False, coast_jumps=False)),
        "j2 + drag, per step": (RunConfig(**base, params=J2_DRAG), dict(fused=False, coast_jumps=False)),
        "cw, default route": (RunConfig(**base), {}),
        "j2 + drag, default route": (RunConfig(**base, params=J2_DRAG), {}),
    }
    if a.passive_safety > 0:
        check = (("passive_safety_orbits", a.passive_safety), ("passive_safety_check_s", a.check_s),
                 ("passive_safety_radius_m", a.radius))
        sides["cw, passive safety"] = (RunConfig(**base, params=check), {})
        sides["j2 + drag, passive safety"] = (RunConfig(**base, params=J2_DRAG + check), {})
    for cfg, kw in sides.values():  # compile and warm up
        simulate(cfg, r0, seed=1, parallel=False, **kw)
    cpu = dict.fromkeys(sides, 0.0)
    steps = dict.fromkeys(sides, 0)
    for _ in range(a.repeat):
        for name, (cfg, kw) in sides.items():
            s, n = timed(cfg, r0, **kw)
            cpu[name] += s
            steps[name] += n
    where = f"from {a.start} m ({a.approach})" if a.start else "from the paper's grid"
    print(f"{a.trials} trials of {a.arch} / {a.sensor} / {a.filter} {where}, {a.max_time:g} s, {a.repeat} alternating rounds, "
          f"{platform.processor() or platform.machine()}, one thread")
    for name in sides:
        print(f"  {name:22s} {steps[name] / cpu[name]:12,.0f} trial-steps/s  ({cpu[name]:.2f} CPU s)")
    for route in ("per step", "default route"):
        j2, cw = f"j2 + drag, {route}", f"cw, {route}"
        ratio = (cpu[j2] / steps[j2]) / (cpu[cw] / steps[cw])
        print(f"  {route}: a trial-step under j2 + drag costs {ratio:.2f}x one under cw")
    for truth in ("cw", "j2 + drag") if a.passive_safety > 0 else ():
        on, off = f"{truth}, passive safety", f"{truth}, default route"
        ratio = (cpu[on] / steps[on]) / (cpu[off] / steps[off])
        print(f"  {truth}: a trial-step with passive safety checked costs {ratio:.2f}x one without")


if __name__ == "__main__":
    main()
