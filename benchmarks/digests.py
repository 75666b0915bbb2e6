"""Per-trial results of many configurations and routes as digests, to compare two trees bit for bit.

Run it with each tree's ``src`` first on the path and compare the JSON files (every value must match):

    PYTHONPATH=/path/to/previous/src python benchmarks/digests.py engine /tmp/before.json
    PYTHONPATH=src python benchmarks/digests.py engine /tmp/after.json

``engine``: both profiles, exact and laser, the three filters, the six controllers, R-bar and V-bar,
fused, stepped, coast and recorded routes, the lidar sensors, ``--set``, ``v0`` and 200-trial batches (494
digests, about 10 minutes on two cores). ``dispersed``: every dispersible parameter drawn per trial (96 digests). A third
argument keeps only the cells whose name contains it (``engine /tmp/a.json cw-kalman``).
"""

import hashlib
import json
import sys

import numpy as np

from proxops import params as P
from proxops import profiles
from proxops.sim import RunConfig, simulate


def digest(res):
    h = hashlib.sha256()
    for a in (res.trial_id, res.outcome, res.collision, res.r_final_lvlh_m, res.v_final_lvlh_mps):
        h.update(np.ascontiguousarray(a).tobytes())
    for m in sorted(res.metrics):
        h.update(np.ascontiguousarray(res.metrics[m]).tobytes())
    if res.trajectory is not None:
        for k in sorted(res.trajectory):
            a = np.asarray(res.trajectory[k])
            h.update((a.astype(str) if a.dtype == object else a).tobytes())
    return h.hexdigest()[:16]


def engine(only: str = "") -> dict:
    out = {}
    rng = np.random.default_rng(1)
    R0 = {"rbar": np.array([[12.7, 1.27, 0.94], [10.16, -2.54, 1.27], [7.62, 0.0, -2.54], [12.0, 3.0, 2.0]]),
          "vbar": np.array([[1.27, 12.7, 0.94], [-2.54, 10.16, 1.27], [0.0, 7.62, -2.54], [3.0, 12.0, 2.0]])}
    ctls = ["deliberative", "reactive", "hybrid", "reactive-axis", "glideslope", "lqr"]
    for prof in ("paper", "physical"):
        for sensor in ("exact", "laser"):
            for filt in ("none", "kalman", "cw-kalman"):
                for arch in ctls:
                    for appr in ("rbar", "vbar"):
                        cfg = RunConfig(profile=prof, arch=arch, sensor=sensor, filter=filt, approach=appr, max_time_s=1500.0)
                        for route, kw in (("fused", {}), ("stepped", dict(fused=False, coast_jumps=False)), ("coast", dict(fused=False)),
                                          ("rec", dict(record=np.array([True, False, False, True])))):
                            if route == "rec" and (appr == "vbar" or filt == "kalman"):
                                continue
                            if only not in f"{prof}/{sensor}/{filt}/{arch}/{appr}/{route}":
                                continue
                            try:
                                out[f"{prof}/{sensor}/{filt}/{arch}/{appr}/{route}"] = digest(simulate(cfg, R0[appr], seed=7, **kw))
                            except Exception as e:
                                out[f"{prof}/{sensor}/{filt}/{arch}/{appr}/{route}"] = "ERR " + type(e).__name__ + str(e)[:80]
    for sensor in ("lidar", "lidar+laser"):  # the per-step route (no fused part)
        for filt in ("kalman", "cw-kalman"):
            name = f"physical/{sensor}/{filt}/lqr/rbar/stepped"
            if only in name:
                cfg = RunConfig(profile="physical", arch="lqr", sensor=sensor, filter=filt, max_time_s=1500.0)
                out[name] = digest(simulate(cfg, R0["rbar"], seed=7))
    if only:
        return out
    # dispersions, --set and v0
    cfg = RunConfig(profile="physical", arch="deliberative", sensor="laser", max_time_s=1500.0, params=(("laser_dropout_prob", 0.2),))
    out["set"] = digest(simulate(cfg, R0["rbar"], seed=3))
    cfg = RunConfig(profile="physical", arch="deliberative", sensor="laser", filter="kalman", max_time_s=1500.0)
    out["v0"] = digest(simulate(cfg, R0["rbar"], np.full((4, 3), 0.003), seed=3))
    big = np.column_stack([rng.uniform(5, 12.7, 200), rng.uniform(-2, 2, 200), rng.uniform(-2, 2, 200)])
    for prof in ("paper", "physical"):
        for arch in ("deliberative", "reactive"):
            cfg = RunConfig(profile=prof, arch=arch, sensor="laser", filter="kalman")
            out[f"big/{prof}/{arch}"] = digest(simulate(cfg, big, seed=11))
            out[f"big/{prof}/{arch}/serial"] = digest(simulate(cfg, big, seed=11, parallel=False))
    return out


def dispersed(only: str = "") -> dict:
    g = np.random.default_rng(5)
    n = 96
    r0 = np.column_stack([g.uniform(3, 12.7, n), g.uniform(-2, 2, n), g.uniform(-2, 2, n)])
    _stream = {  # not used: drawn so that the draws after it are those of the recorded digests
        "laser_abs_error_in": g.uniform(0.0, 0.3, n), "laser_rel_error": g.uniform(0.0, 0.2, n),
        "laser_dropout_prob": g.uniform(0.0, 0.3, n), "thruster_error": g.uniform(0.0, 1e-3, n),
        "imu_vrw_mps_per_sqrt_s": g.uniform(0, 5e-4, n), "imu_thrust_accel_mps2": g.uniform(0.02, 0.2, n)}
    out = {}
    for prof in ("paper", "physical"):
        names = [q.name for q in P.available(profiles.get(prof)) if q.per_trial is not None]
        for arch in ("deliberative", "reactive", "lqr"):
            for sensor, filt in (("laser", "none"), ("laser", "kalman")):
                cfg = RunConfig(profile=prof, arch=arch, sensor=sensor, filter=filt, max_time_s=1500.0)
                for name in names:
                    lo, hi = P.lookup(name, profiles.get(prof)).lo, P.lookup(name, profiles.get(prof)).hi
                    hi = min(hi, lo + 1.0) if hi is not None else lo + 1.0
                    vals = g.uniform(lo, lo + 0.2 * (hi - lo), n) if "accel" not in name else g.uniform(0.02, 0.2, n)
                    if name.startswith("laser_error") or only not in f"{prof}/{arch}/{sensor}/{filt}/{name}":
                        continue
                    try:
                        out[f"{prof}/{arch}/{sensor}/{filt}/{name}"] = digest(simulate(cfg, r0, seed=4, params={name: vals}))
                    except Exception as e:
                        out[f"{prof}/{arch}/{sensor}/{filt}/{name}"] = "ERR " + type(e).__name__ + str(e)[:100]
    return out


if __name__ == "__main__":
    which, path = sys.argv[1], sys.argv[2]
    result = {"engine": engine, "dispersed": dispersed}[which](*sys.argv[3:4])
    json.dump(result, open(path, "w"), indent=0, sort_keys=True)
    print(len(result), "digests", sum(v.startswith("ERR") for v in result.values()), "errors")
