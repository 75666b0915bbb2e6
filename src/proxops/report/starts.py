"""The start groups of a study (`[[starts]]`): per label and start group, capture rate with its interval, delta-v,
propellant, time and the corridor, keep-out and passive-safety counts the trials table records; the approach's figure
data.

Every number is read from the trials table (its `start` column names each trial's group) and the stored
trajectories; nothing is simulated again.
"""

from __future__ import annotations

import math

import numpy as np

from proxops.report.stats import Z95, wilson_interval

APPROACH_POINTS = 2500
"""A stored trajectory is thinned to about this many points for the approach figure (every step near the port kept)."""
NEAR_PORT_M = 2.0
"""Steps within this distance of the CW origin are all kept (the figure's close-up of the port)."""


def start_names(study: dict) -> list[str]:
    """The start groups' names in the study's order ([] for a study without `[[starts]]`)."""
    return [g["name"] for g in study.get("starts") or []]


def start_stats(con, study: dict) -> list[dict]:
    """One dict per (profile, label, sensor, filter, start group), in the study's order of groups and labels.

    Keys: the cell (`profile`, `label`, `arch`, `sensor`, `filter`, `start`, `approach`), `n_trials`, the outcome
    counts (`n_docked`, `n_keepout`: collisions inside the keep-out sphere, `n_hard_contact`, `n_timeout`,
    `n_diverged`), `capture_rate` with `capture_rate_ci95` (Wilson), over the docked trials the means (and
    standard errors, `__se`) of `dv_l1_mps` (delta-v, sum of per-axis |dv|), `propellant_kg` and `time_s` with
    `time_s__max`; over all trials `n_corridor` (trials with a step in the corridor's range outside its cone) and
    `cone_steps` (the mean number of such steps per trial), `n_unsafe` (trials with a step not passively safe) and
    `unsafe_s` (the mean time not passively safe per trial, s; both None for a folder written before these were
    recorded), and `closest_approach_m__min`.
    """
    names = start_names(study)
    if not names:
        return []
    docked = "outcome_name = 'docked'"
    columns = {d[0] for d in con.execute("SELECT * FROM trials LIMIT 0").description}
    unsafe = ("count(*) FILTER (WHERE n_unsafe_steps > 0) AS n_unsafe, "
              "avg(n_unsafe_steps * time_s / greatest(n_steps, 1)) AS unsafe_s" if "n_unsafe_steps" in columns
              else "NULL AS n_unsafe, NULL AS unsafe_s")  # (a folder written before passive safety was recorded)
    means = ", ".join(f"avg({c}) FILTER (WHERE {docked}) AS {k}, stddev_samp({c}) FILTER (WHERE {docked}) AS {k}__sd"
                      for k, c in (("dv_l1_mps", "fuel_l1_mps"), ("propellant_kg", "propellant_kg"), ("time_s", "time_s")))
    rel = con.execute(f"""
        SELECT profile, label, arch, sensor, filter, start, approach, count(*) AS n_trials,
               count(*) FILTER (WHERE {docked}) AS n_docked,
               count(*) FILTER (WHERE outcome_name = 'collision' AND collision_reason = 'keepout') AS n_keepout,
               count(*) FILTER (WHERE outcome_name = 'collision' AND collision_reason = 'hard_contact') AS n_hard_contact,
               count(*) FILTER (WHERE outcome_name = 'timeout') AS n_timeout,
               count(*) FILTER (WHERE outcome_name = 'diverged') AS n_diverged,
               {means}, max(time_s) FILTER (WHERE {docked}) AS time_s__max,
               count(*) FILTER (WHERE n_cone_violations > 0) AS n_corridor,
               avg(CAST(n_cone_violations AS DOUBLE)) AS cone_steps,
               {unsafe},
               min(closest_approach_m) AS closest_approach_m__min
        FROM trials GROUP BY ALL""")
    cols = [d[0] for d in rel.description]
    out = []
    for rec in rel.fetchall():
        c = dict(zip(cols, rec))
        n = c["n_docked"]
        c["capture_rate"] = n / c["n_trials"]
        c["capture_rate_ci95"] = list(wilson_interval(n, c["n_trials"], Z95))
        for k in ("dv_l1_mps", "propellant_kg", "time_s"):
            sd = c.pop(k + "__sd")
            c[k + "__se"] = None if n < 2 or sd is None or not math.isfinite(sd) else sd / math.sqrt(n)
        out.append({k: (int(v) if isinstance(v, np.integer) else v) for k, v in c.items()})
    labels = _label_order(study)
    out.sort(key=lambda c: (c["profile"], c["sensor"], c["filter"], names.index(c["start"]) if c["start"] in names
                            else len(names), labels.get(c["label"], len(labels)), c["label"]))
    return out


def _label_order(study: dict) -> dict[str, int]:
    from proxops.report.tables import study_labels

    return {lab: i for i, lab in enumerate(study_labels(study))}


def start_trajectories(con, profile: str, sensor: str, filt: str, start: str) -> dict[str, np.ndarray]:
    """The first stored trajectory of each label of one start group: {label: (k, 3) LVLH positions, m}, thinned to
    about `APPROACH_POINTS` points with every step within `NEAR_PORT_M` of the origin kept; {} where none is stored."""
    from proxops.study import store

    if not store.has_view(con, "trajectories"):
        return {}
    res = con.execute("""
        WITH firsts AS (
            SELECT label, min(trial_id) AS trial_id FROM trials
            WHERE profile = ? AND sensor = ? AND filter = ? AND start = ?
              AND trial_id IN (SELECT DISTINCT trial_id FROM trajectories)
            GROUP BY label)
        SELECT f.label, j.x_m, j.y_m, j.z_m FROM trajectories j JOIN firsts f ON j.trial_id = f.trial_id
        ORDER BY j.trial_id, j.t_s""", [profile, sensor, filt, start]).fetchnumpy()
    labels = np.asarray(res["label"]).astype(str)
    out = {}
    for lab in dict.fromkeys(labels.tolist()):
        r = np.stack([np.asarray(res[c], dtype=np.float64)[labels == lab] for c in ("x_m", "y_m", "z_m")], axis=1)
        every = max(1, len(r) // APPROACH_POINTS)
        keep = (np.arange(len(r)) % every == 0) | (np.linalg.norm(r, axis=1) < NEAR_PORT_M)
        keep[-1] = True
        out[lab] = r[keep]
    return out


def safety_geometry(manifest: dict, profile: str) -> dict:
    """The corridor and the keep-out sphere a profile's trials ran with (the manifest's recorded parameters):
    ``{"cone_deg", "cone_range_m", "keepout_radius_m", "passive_safety_orbits", "passive_safety_radius_m",
    "passive_safety_range_m"}`` (None where the profile has no keep-out sphere; 0 orbits where passive safety was not
    checked; a radius of 0: the keep-out sphere's)."""
    p = ((manifest.get("model") or {}).get(profile) or {}).get("params") or {}
    return {"cone_deg": p.get("approach_cone_deg"), "cone_range_m": p.get("approach_cone_range_m"),
            "keepout_radius_m": p.get("keepout_radius_m"), "passive_safety_orbits": p.get("passive_safety_orbits") or 0.0,
            "passive_safety_radius_m": p.get("passive_safety_radius_m") or 0.0,
            "passive_safety_range_m": p.get("passive_safety_range_m")}
