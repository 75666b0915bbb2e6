"""Aggregate a study's trial rows (DuckDB) into per-cell statistics, paired differences and the paper's Tables I-III.

A cell is one (profile, label, sensor, filter, approach, initial-condition group): on a
grid every initial condition is its own group; in a dispersed study (initial states
drawn by a sampler) all drawn states of a cell form one group, ``"dispersed"``.
"""

from __future__ import annotations

import itertools
import math
import zlib
from dataclasses import dataclass

import numpy as np

from proxops.paper_data import TABLE_COLUMNS, TABLE_I, TABLE_II, TABLE_III, TABLES_IC_CM
from proxops.report.stats import Z95, bootstrap_mean_interval, pareto_front, wilson_interval
from proxops.study.spec import swept_labels

SENSOR_ROWS = (("exact", "none"), ("laser", "none"), ("laser", "kalman"), ("camera", "none"), ("camera", "kalman"))
PAPER_ARCHS = ("deliberative", "reactive")
DISPERSED = "dispersed"
"""The initial-condition group of every drawn state in a dispersed study."""
VIEW = "report_trials"
"""The temporary view `prepare_trials` makes: the trials with the report's derived columns."""


@dataclass(frozen=True)
class Metric:
    key: str
    """The report's key, with the display unit (cm, cm/s, s; counts have none)."""
    column: str
    """The trials column (SI)."""
    scale: float
    """Display value = column value x scale."""
    title: str
    """Column header: the quantity, its norm and its unit."""
    all_trials: bool = False
    """Statistics over every trial (else over docked trials only)."""


METRICS = (
    Metric("fuel_l1_cm_s", "fuel_l1_mps", 100.0, "fuel, L1 (cm/s)"),
    Metric("fuel_l2_cm_s", "fuel_l2_mps", 100.0, "fuel, L2 (cm/s)"),
    Metric("propellant_g", "propellant_kg", 1000.0, "propellant (g)"),
    Metric("time_s", "time_s", 1.0, "time (s)"),
    Metric("miss_l2_cm", "miss_l2_m", 100.0, "miss, L2 (cm)"),
    Metric("miss_yz_l1_cm", "miss_yz_l1_m", 100.0, "lateral miss, L1 (cm)"),
    Metric("contact_speed_l2_cm_s", "contact_speed_l2_mps", 100.0, "contact speed, L2 (cm/s)"),
    Metric("contact_speed_l1_cm_s", "contact_speed_l1_mps", 100.0, "contact speed, L1 (cm/s)"),
    Metric("n_burns", "n_burns", 1.0, "burns"),
    Metric("n_dropouts", "n_dropouts", 1.0, "dropouts"),
    Metric("closest_approach_cm", "closest_approach_m", 100.0, "closest approach (cm)", all_trials=True),
)
METRIC_BY_KEY = {m.key: m for m in METRICS}
STAT_SUFFIXES = ("", "__se", "__sd", "__p05", "__p50", "__p95", "__max")
PAIRED_METRICS = ("fuel_l1_cm_s", "fuel_l2_cm_s", "time_s")
"""Metrics whose mean paired difference the report bootstraps."""

_OPTIONAL = {  # column: SQL for it when an older study folder lacks it
    "label": "arch",
    "draw_id": "CAST(NULL AS BIGINT)",
    "collision_reason": "''",
    "closest_approach_m": "CAST(NULL AS DOUBLE)",
    "propellant_kg": "CAST(NULL AS DOUBLE)",
    "x0_m": "x0_cm / 100.0",
    "y0_m": "y0_cm / 100.0",
    "z0_m": "z0_cm / 100.0",
}


def row_label(sensor: str, filt: str) -> str:
    return sensor if filt == "none" else f"{sensor}+{filt}"


def ic_label(x, y, z) -> str:
    return f"{x:g},{y:g},{z:g}"


def cm(x_m: float) -> float:
    """Metres to centimetres, rounded to 1e-6 cm so grid values read as they were written (2.54 m -> 254)."""
    return round(float(x_m) * 100.0, 6) + 0.0  # + 0.0: no "-0"


def is_dispersed(study: dict) -> bool:
    """Whether the study draws its initial states (a sampler other than the grid, or start groups)."""
    ics = study.get("ics")
    return bool(study.get("starts")) or isinstance(ics, dict) and ics.get("sampler", "grid") != "grid"


def study_labels(study: dict) -> list[str]:
    """The architecture labels in the order the study lists them (with a `[sweep]`, each one's swept labels)."""
    swept = swept_labels(study)
    if swept:
        return list(swept)
    out = []
    for a in study.get("archs", []):
        out.append(a if isinstance(a, str) else (a.get("label") or a["name"]))
    return out


def prepare_trials(con, dispersed: bool) -> set[str]:
    """Make the temporary view `VIEW` over ``trials`` with ``ic_group`` (and defaults for columns an
    older study lacks); returns the trials' column names."""
    cols = {r[0] for r in con.execute("DESCRIBE trials").fetchall()}
    extra = [f"{sql} AS {name}" for name, sql in _OPTIONAL.items() if name not in cols]
    group = "CAST(-1 AS BIGINT)" if dispersed else "ic_index"
    con.execute(f"CREATE OR REPLACE TEMP VIEW {VIEW} AS SELECT *, {', '.join(extra + [f'{group} AS ic_group'])} FROM trials")
    return cols


def _none_if_nan(v):
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def cell_stats(con, study: dict | None = None) -> list[dict]:
    """One dict per cell, in the study's label order; see docs/report.md for every key.

    `con` has a ``trials`` view (`proxops.study.store.connect`); `study` is the manifest's
    study spec (its ``ics`` sampler and label order), None for a grid study in name order.
    """
    study = study or {}
    dispersed = is_dispersed(study)
    prepare_trials(con, dispersed)
    docked = "outcome_name = 'docked'"
    aggs = []
    for m in METRICS:
        w = "" if m.all_trials else f" FILTER (WHERE {docked})"
        v = f"CAST({m.column} AS DOUBLE) * {m.scale!r}"  # a bare 1.0 is a DECIMAL in SQL
        aggs.append(f"avg({v}){w} AS {m.key}, stddev_samp({v}){w} AS {m.key}__sd, count({v}){w} AS {m.key}__n, "
                    f"quantile_cont({v}, [0.05, 0.5, 0.95]){w} AS {m.key}__q, max({v}){w} AS {m.key}__max")
    q = f"""
        SELECT profile, label, arch, sensor, filter, approach, ic_group,
               min(x0_m) AS x0_m, min(y0_m) AS y0_m, min(z0_m) AS z0_m,
               count(*) AS n_trials,
               count(*) FILTER (WHERE {docked}) AS n_docked,
               count(*) FILTER (WHERE outcome_name = 'collision') AS n_collision,
               count(*) FILTER (WHERE outcome_name = 'collision' AND collision_reason = 'keepout') AS n_keepout,
               count(*) FILTER (WHERE outcome_name = 'collision' AND collision_reason = 'hard_contact') AS n_hard_contact,
               count(*) FILTER (WHERE outcome_name = 'timeout') AS n_timeout,
               count(*) FILTER (WHERE outcome_name = 'diverged') AS n_diverged,
               {', '.join(aggs)}
        FROM {VIEW} GROUP BY profile, label, arch, sensor, filter, approach, ic_group
    """
    rel = con.execute(q)
    names = [d[0] for d in rel.description]
    order = {lab: i for i, lab in enumerate(study_labels(study))}
    swept = swept_labels(study)
    out = []
    for rec in rel.fetchall():
        raw = dict(zip(names, rec))
        c = {k: raw[k] for k in ("profile", "label", "arch", "sensor", "filter", "approach")}
        c["arch_label"], c["sweep"] = swept.get(c["label"], (c["label"], {}))
        c["ic_group"] = DISPERSED if dispersed else int(raw["ic_group"])
        if dispersed:
            c["x0_cm"] = c["y0_cm"] = c["z0_cm"] = None
            c["ic_label"] = DISPERSED
        else:
            c["x0_cm"], c["y0_cm"], c["z0_cm"] = cm(raw["x0_m"]), cm(raw["y0_m"]), cm(raw["z0_m"])
            c["ic_label"] = ic_label(c["x0_cm"], c["y0_cm"], c["z0_cm"])
        for k in ("n_trials", "n_docked", "n_collision", "n_keepout", "n_hard_contact", "n_timeout", "n_diverged"):
            c[k] = int(raw[k])
        c["capture_rate"] = c["n_docked"] / c["n_trials"]
        c["capture_rate_ci95"] = list(wilson_interval(c["n_docked"], c["n_trials"], Z95))
        for m in METRICS:
            n = int(raw[m.key + "__n"])
            sd = _none_if_nan(raw[m.key + "__sd"]) if n > 1 else None
            qs = raw[m.key + "__q"] or [None, None, None]
            c[m.key] = _none_if_nan(raw[m.key])
            c[m.key + "__se"] = None if sd is None else sd / math.sqrt(n)
            c[m.key + "__sd"] = sd
            c[m.key + "__p05"], c[m.key + "__p50"], c[m.key + "__p95"] = (_none_if_nan(v) for v in qs)
            c[m.key + "__max"] = _none_if_nan(raw[m.key + "__max"])
        out.append(c)
    ic_sort = (lambda c: 0) if dispersed else (lambda c: c["ic_group"])
    out.sort(key=lambda c: (c["profile"], c["approach"], _sensor_rank(c["sensor"], c["filter"]), ic_sort(c),
                            order.get(c["label"], len(order)), c["label"]))
    return out


def _sensor_rank(sensor: str, filt: str) -> tuple:
    key = (sensor, filt)
    return (SENSOR_ROWS.index(key), "", "") if key in SENSOR_ROWS else (len(SENSOR_ROWS), sensor, filt)


def group_key(c: dict) -> tuple:
    """The comparison group of a cell: what the labels in one table share."""
    return (c["profile"], c["approach"], c["sensor"], c["filter"], c["ic_group"])


def paired_differences(con, study: dict | None = None, n_resamples: int | None = None) -> dict:
    """Paired differences between every two labels on common trials, with bootstrap 95 % intervals.

    Two trials are a pair when they share profile, approach, sensor, filter and
    ``draw_id`` (the same initial state and noise draws) and both docked. The difference
    is the later label (study order) minus the earlier one. Returns ``{"pairs": [...],
    "note": str | None}``; `prepare_trials` must have run on `con` (`cell_stats` does).
    """
    study = study or {}
    cols = {r[0] for r in con.execute(f"DESCRIBE {VIEW}").fetchall()}
    if "draw_id" not in cols or con.execute(f"SELECT count(draw_id) FROM {VIEW}").fetchone()[0] == 0:
        return {"pairs": [], "note": "the trials carry no draw_id, so no trials can be paired"}
    key = "profile, approach, sensor, filter, label, draw_id"
    n, n_distinct = con.execute(f"SELECT count(*), count(DISTINCT ({key})) FROM {VIEW}").fetchone()
    if n != n_distinct:
        return {"pairs": [], "note": "some trials share a label and a draw_id, so pairs are ambiguous; none are formed"}
    present = [r[0] for r in con.execute(f"SELECT DISTINCT label FROM {VIEW}").fetchall()]
    order = study_labels(study)
    labels = [lab for lab in order if lab in present] + sorted(lab for lab in present if lab not in order)
    kw = {} if n_resamples is None else {"n_resamples": n_resamples}
    diffs = ", ".join(f"CAST(b.{METRIC_BY_KEY[k].column} - a.{METRIC_BY_KEY[k].column} AS DOUBLE) * {METRIC_BY_KEY[k].scale!r} AS d_{k}"
                      for k in PAIRED_METRICS)
    q = f"""
        SELECT a.profile, a.approach, a.sensor, a.filter, a.ic_group,
               a.outcome_name = 'docked' AS a_docked, b.outcome_name = 'docked' AS b_docked, {diffs}
        FROM {VIEW} a JOIN {VIEW} b
          ON a.profile = b.profile AND a.approach = b.approach AND a.sensor = b.sensor AND a.filter = b.filter
         AND a.draw_id = b.draw_id
        WHERE a.label = ? AND b.label = ?
        ORDER BY a.profile, a.approach, a.sensor, a.filter, a.ic_group, a.draw_id
    """
    dispersed = is_dispersed(study)
    pairs = []
    for la, lb in itertools.combinations(labels, 2):
        res = con.execute(q, [la, lb]).fetchnumpy()
        if len(res["profile"]) == 0:
            continue
        groups = list(zip(res["profile"], res["approach"], res["sensor"], res["filter"], res["ic_group"]))
        idx_by_group: dict[tuple, list[int]] = {}
        for i, g in enumerate(groups):
            idx_by_group.setdefault(g, []).append(i)
        for (profile, approach, sensor, filt, icg), idx in idx_by_group.items():
            idx = np.asarray(idx)
            a_dock = np.asarray(res["a_docked"])[idx].astype(bool)
            b_dock = np.asarray(res["b_docked"])[idx].astype(bool)
            both = a_dock & b_dock
            entry = {
                "profile": str(profile), "approach": str(approach), "sensor": str(sensor), "filter": str(filt),
                "ic_group": DISPERSED if dispersed else int(icg),
                "label_a": la, "label_b": lb,
                "n_common": int(idx.size), "n_both_docked": int(both.sum()),
                "n_only_a_docked": int((a_dock & ~b_dock).sum()), "n_only_b_docked": int((b_dock & ~a_dock).sum()),
            }
            # one Generator per comparison, seeded from its identity: the same whatever else the study holds
            ident = f"{profile}|{approach}|{sensor}|{filt}|{icg}|{la}|{lb}".encode()
            for k in PAIRED_METRICS:
                d = np.asarray(res[f"d_{k}"], dtype=np.float64)[idx][both]
                rng = np.random.default_rng([zlib.crc32(ident), zlib.crc32(k.encode())])
                ci = bootstrap_mean_interval(d, rng, **kw)
                entry[k] = {"mean": float(d.mean()) if d.size else None, "ci95": None if ci is None else list(ci)}
            pairs.append(entry)
    ic_of = {}
    if not dispersed:
        for row in con.execute(f"SELECT DISTINCT ic_group, min(x0_m), min(y0_m), min(z0_m) FROM {VIEW} GROUP BY ic_group").fetchall():
            ic_of[int(row[0])] = ic_label(cm(row[1]), cm(row[2]), cm(row[3]))
    for p in pairs:
        p["ic_label"] = DISPERSED if dispersed else ic_of.get(p["ic_group"], str(p["ic_group"]))
    pairs.sort(key=lambda p: (p["profile"], p["approach"], _sensor_rank(p["sensor"], p["filter"]),
                              0 if dispersed else p["ic_group"], labels.index(p["label_a"]), labels.index(p["label_b"])))
    return {"pairs": pairs, "note": None}


def _entry(value, se, paper):
    return {
        "value": value,
        "stderr": se,
        "paper": paper,
        "diff": None if value is None or paper is None else value - paper,
    }


def _default_builtins(study: dict | None) -> set[str]:
    """Labels of the study's built-in paper controllers at their default settings (no label of their own,
    no parameters); all of `PAPER_ARCHS` when no study spec is given."""
    if not study or "archs" not in study:
        return set(PAPER_ARCHS)
    if study.get("model") or study.get("dispersions"):  # another model than the paper's: nothing to compare with
        return set()
    out = set()
    for a in study["archs"]:
        if isinstance(a, str):
            out.add(a)
        elif a.get("label") in (None, a["name"]) and not a.get("params"):
            out.add(a["name"])
    return out & set(PAPER_ARCHS)


def paper_cells(cells: list[dict], study: dict | None = None) -> list[dict]:
    """The cells the paper's tables and figures can use: the built-in deliberative and reactive controllers
    without a label or parameters of their own, R-bar, on grid initial conditions."""
    builtins = _default_builtins(study)
    return [c for c in cells if c["label"] == c["arch"] and c["arch"] in builtins and c["approach"] == "rbar"
            and c["ic_group"] != DISPERSED]


def paper_tables(cells: list[dict], study: dict | None = None) -> dict:
    """Tables I-III beside the paper's values, for each profile holding cells they use.

    ``{profile: {"table_I": {ic: {arch_column: entry}}, "table_II": {sensor: ...}, "table_III": ...}}``;
    a profile none of whose tables has a row is left out, so a study of other controllers
    or another approach has ``{}``.
    """
    by = {}
    for c in paper_cells(cells, study):
        by[(c["profile"], c["arch"], c["sensor"], c["filter"], (c["x0_cm"], c["y0_cm"], c["z0_cm"]))] = c
    out = {}
    for profile in sorted({k[0] for k in by}):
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
        if any(tabs.values()):
            out[profile] = tabs
    return out


RANK_METRICS = (("fuel_l1_cm_s", "fuel_l1_mps", 100.0), ("time_s", "time_s", 1.0), ("contact_speed_l2_cm_s", "contact_speed_l2_mps", 100.0))
"""What the ranking compares (lower is better), over docked trials, pooled over a group's initial conditions."""


def rankings(con, study: dict | None = None) -> list[dict]:
    """Per (profile, approach, sensor, filter): every label pooled over the group's initial conditions, ranked.

    Each entry: the group's keys and ``rows``, one per label in rank order (capture rate, higher first; then
    fuel), with ``capture_rate`` and its Wilson ``capture_rate_ci95``, each of `RANK_METRICS` as mean, ``__ci95``
    (mean +- 1.96 standard errors) and ``__rank`` (1 = lowest; ``capture_rate__rank``: 1 = highest), and ``rank``.
    """
    prepare_trials(con, is_dispersed(study or {}))
    docked = "outcome_name = 'docked'"
    aggs = ", ".join(f"avg(CAST({col} AS DOUBLE) * {scale!r}) FILTER (WHERE {docked}) AS {key}, "
                     f"stddev_samp(CAST({col} AS DOUBLE) * {scale!r}) FILTER (WHERE {docked}) AS {key}__sd"
                     for key, col, scale in RANK_METRICS)
    rel = con.execute(f"""SELECT profile, approach, sensor, filter, label, count(*) AS n_trials,
                                 count(*) FILTER (WHERE {docked}) AS n_docked, {aggs}
                          FROM {VIEW} GROUP BY ALL""")
    names = [d[0] for d in rel.description]
    groups: dict[tuple, list[dict]] = {}
    for rec in rel.fetchall():
        r = dict(zip(names, rec))
        groups.setdefault((r["profile"], r["approach"], r["sensor"], r["filter"]), []).append(r)
    out = []
    for key in sorted(groups):
        rows = groups[key]
        for r in rows:
            r["capture_rate"] = r["n_docked"] / r["n_trials"]
            r["capture_rate_ci95"] = list(wilson_interval(r["n_docked"], r["n_trials"]))
            for k, _, _ in RANK_METRICS:
                mean, sd = _none_if_nan(r[k]), _none_if_nan(r.pop(k + "__sd"))
                r[k] = mean
                half = None if sd is None or r["n_docked"] < 2 else Z95 * sd / math.sqrt(r["n_docked"])
                r[k + "__ci95"] = None if mean is None or half is None else [mean - half, mean + half]
        _rank(rows, "capture_rate", reverse=True)
        for k, _, _ in RANK_METRICS:
            _rank(rows, k)
        rows.sort(key=lambda r: (-r["capture_rate"], math.inf if r["fuel_l1_cm_s"] is None else r["fuel_l1_cm_s"]))
        for i, r in enumerate(rows, 1):
            r["rank"] = i
        out.append({"profile": key[0], "approach": key[1], "sensor": key[2], "filter": key[3],
                    "rows": [{k: v for k, v in r.items() if k not in ("profile", "approach", "sensor", "filter")} for r in rows]})
    return out


def _rank(rows: list[dict], key: str, reverse: bool = False) -> None:
    """Dense ranks of `key` (1 = best; equal values share a rank; labels without a value rank last)."""
    values = sorted({r[key] for r in rows if r[key] is not None}, reverse=reverse)
    pos = {v: i + 1 for i, v in enumerate(values)}
    for r in rows:
        r[key + "__rank"] = pos.get(r[key], len(values) + 1)


def pareto_fronts(cells: list[dict]) -> list[dict]:
    """Per (profile, approach, sensor, filter, initial-condition group): the labels whose mean time and mean fuel (L1,
    over docked trials) no other label of the group beats in both.

    A front compares controllers on the same starting states (a grid's initial condition, or a dispersed study's
    drawn states), not single trials pooled over starting distances. Each entry: the group's keys, ``ic_label``,
    ``front`` (labels on the front, by mean time) and ``points``: [{"label", "time_s", "time_s__ci95",
    "fuel_l1_cm_s", "fuel_l1_cm_s__ci95", "on_front"}] (+- 1.96 standard errors; cells without a docked trial
    are left out).
    """
    groups: dict[tuple, list[dict]] = {}
    for c in cells:
        if c["time_s"] is not None and c["fuel_l1_cm_s"] is not None:
            groups.setdefault(group_key(c), []).append(c)
    out = []
    for key, gc in groups.items():
        front = pareto_front(np.array([c["time_s"] for c in gc]), np.array([c["fuel_l1_cm_s"] for c in gc]))
        on = set(front.tolist())
        points = [{"label": c["label"], "time_s": c["time_s"], "time_s__ci95": _ci95(c, "time_s"),
                   "fuel_l1_cm_s": c["fuel_l1_cm_s"], "fuel_l1_cm_s__ci95": _ci95(c, "fuel_l1_cm_s"), "on_front": i in on}
                  for i, c in enumerate(gc)]
        out.append({"profile": key[0], "approach": key[1], "sensor": key[2], "filter": key[3], "ic_group": key[4],
                    "ic_label": gc[0]["ic_label"], "front": [gc[i]["label"] for i in front], "points": points})
    return out


def _ci95(c: dict, key: str) -> list[float] | None:
    """A cell metric's mean +- 1.96 standard errors; None without a standard error."""
    se = c[key + "__se"]
    return None if se is None else [c[key] - Z95 * se, c[key] + Z95 * se]
