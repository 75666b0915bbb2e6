"""Aggregate a study's trial rows (DuckDB) into per-cell statistics and the paper's Tables I-III."""

from __future__ import annotations

import math

from proxops.paper_data import TABLE_COLUMNS, TABLE_I, TABLE_II, TABLE_III, TABLES_IC_CM
from proxops.summary import SUMMARY_COLUMNS

SENSOR_ROWS = (("exact", "none"), ("laser", "none"), ("laser", "kalman"), ("camera", "none"), ("camera", "kalman"))


def row_label(sensor: str, filt: str) -> str:
    return sensor if filt == "none" else f"{sensor}+{filt}"


def ic_label(x, y, z) -> str:
    return f"{x:g},{y:g},{z:g}"


def cell_stats(con) -> list[dict]:
    """One dict per cell (profile, arch, sensor, filter, approach, initial condition)."""
    means = ", ".join(
        f"avg({m}) FILTER (WHERE outcome_name = 'docked') * {s} AS {k}, "
        f"stddev_samp({m}) FILTER (WHERE outcome_name = 'docked') * {s} / sqrt(count(*) FILTER (WHERE outcome_name = 'docked')) AS {k}__se"
        for k, (m, s) in SUMMARY_COLUMNS.items()
    )
    q = f"""
        SELECT profile, arch, sensor, filter, approach, x0_cm, y0_cm, z0_cm,
               count(*) AS n_trials,
               count(*) FILTER (WHERE outcome_name = 'docked') AS n_docked,
               count(*) FILTER (WHERE outcome_name = 'collision') AS n_collision,
               count(*) FILTER (WHERE outcome_name = 'timeout') AS n_timeout,
               count(*) FILTER (WHERE outcome_name = 'diverged') AS n_diverged,
               avg(n_burns) AS n_burns, avg(n_dropouts) AS n_dropouts,
               {means}
        FROM trials GROUP BY ALL ORDER BY profile, arch, sensor, filter, approach, ic_index_min
    """.replace("ic_index_min", "min(ic_index)")
    rel = con.execute(q)
    cols = [d[0] for d in rel.description]
    out = []
    for rec in rel.fetchall():
        d = dict(zip(cols, rec))
        for k, v in d.items():
            if isinstance(v, float) and math.isnan(v):
                d[k] = None
        d["capture_rate"] = d["n_docked"] / d["n_trials"]
        out.append(d)
    return out


def _entry(value, se, paper):
    return {
        "value": value,
        "stderr": se,
        "paper": paper,
        "diff": None if value is None or paper is None else value - paper,
    }


def paper_tables(cells: list[dict]) -> dict:
    """Tables I-III for each profile run, keyed by table, row and column, beside the paper's values."""
    by = {}
    for c in cells:
        if c["approach"] != "rbar":
            continue
        by[(c["profile"], c["arch"], c["sensor"], c["filter"], (c["x0_cm"], c["y0_cm"], c["z0_cm"]))] = c
    out = {}
    for profile in sorted({c["profile"] for c in cells}):
        t1 = {}
        for ic, pub in TABLE_I.items():
            row = {}
            for arch, (t_pub, f_pub) in (("deliberative", pub[:2]), ("reactive", pub[2:])):
                c = by.get((profile, arch, "exact", "none", ic))
                if c is None:
                    continue
                row[f"{arch}_time_s"] = _entry(c["time_s"], c["time_s__se"], t_pub)
                row[f"{arch}_fuel_l1_cm_s"] = _entry(c["fuel_l1_cm_s"], c["fuel_l1_cm_s__se"], f_pub)
            if row:
                t1[ic_label(*ic)] = row
        tabs = {"table_I": t1}
        for key, arch, pub_table in (("table_II", "deliberative", TABLE_II), ("table_III", "reactive", TABLE_III)):
            t = {}
            for sensor, filt in SENSOR_ROWS:
                c = by.get((profile, arch, sensor, filt, TABLES_IC_CM))
                if c is None:
                    continue
                pub = pub_table.get((sensor, filt))
                t[row_label(sensor, filt)] = {
                    col: _entry(c[col], c[col + "__se"], None if pub is None else pub[i]) for i, col in enumerate(TABLE_COLUMNS)
                } | {"n_trials": c["n_trials"], "capture_rate": c["capture_rate"]}
            tabs[key] = t
        out[profile] = tabs
    return out
