"""Outcomes against what a study draws per trial: capture rate and fuel per bin of each drawn input, and each
metric's global sensitivity to the drawn inputs (`proxops.report.sensitivity`).

The drawn inputs are the model parameters a ``[dispersions]`` table draws (``param__<name>`` columns) and, in a
dispersed study, the components of the initial state its sampler draws. Every function here reads the
`proxops.report.tables.VIEW` that `proxops.report.tables.prepare_trials` makes (`drawn_inputs` makes it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from proxops.report import sensitivity as sa
from proxops.report.stats import Z95, quantile_bins, wilson_interval
from proxops.report.tables import METRIC_BY_KEY, VIEW, is_dispersed, prepare_trials, study_labels
from proxops.study.store import PARAM_PREFIX

GROUP = ("profile", "approach", "sensor", "filter")
"""What the labels compared in one figure or table share."""
BIN_TRIALS = 40
"""Trials per bin the binned figures aim at (each bin's capture rate then has an interval of about +- 15 %) ..."""
BINS_MAX = 8
"""... with at most this many bins and at least two."""


@dataclass(frozen=True)
class DrawnInput:
    """One input drawn per trial: its report name, its trials column and display scale, and its axis title."""

    name: str
    column: str
    scale: float
    title: str


@dataclass(frozen=True)
class Outcome:
    """One metric whose sensitivity is analysed: its key, its SQL value and whether it is over every trial."""

    key: str
    sql: str
    title: str
    all_trials: bool


OUTCOMES = (
    Outcome("captured", "CAST(outcome_name = 'docked' AS DOUBLE)", "captured (1 docked, 0 not)", True),
    *(Outcome(k, f"CAST({METRIC_BY_KEY[k].column} AS DOUBLE) * {METRIC_BY_KEY[k].scale!r}", METRIC_BY_KEY[k].title,
              METRIC_BY_KEY[k].all_trials)
      for k in ("fuel_l1_cm_s", "time_s", "contact_speed_l2_cm_s", "miss_l2_cm", "closest_approach_cm")),
)
"""The metrics of the sensitivity analysis: capture over every trial, the others as `proxops.report.tables.METRICS`
computes them (over docked trials, closest approach over every trial)."""

_STATE = (("x0_m", 100.0, "initial x (cm)"), ("y0_m", 100.0, "initial y (cm)"), ("z0_m", 100.0, "initial z (cm)"),
          ("vx0_mps", 100.0, "initial vx (cm/s)"), ("vy0_mps", 100.0, "initial vy (cm/s)"), ("vz0_mps", 100.0, "initial vz (cm/s)"))


def drawn_inputs(con, study: dict) -> list[DrawnInput]:
    """The inputs that differ between trials: every ``param__`` column, then (dispersed studies) the drawn initial-state
    components; an input with one value over the whole study is left out."""
    from proxops.params import PARAMS

    prepare_trials(con, is_dispersed(study))
    cols = [r[0] for r in con.execute(f"DESCRIBE {VIEW}").fetchall()]
    found = []
    for c in cols:
        if c.startswith(PARAM_PREFIX):
            name = c[len(PARAM_PREFIX):]
            unit = PARAMS[name].unit if name in PARAMS else ""
            found.append(DrawnInput(name, c, 1.0, f"{name} ({unit})" if unit else name))
    if is_dispersed(study):
        found += [DrawnInput(col.replace("_mps", "_cm_s").replace("_m", "_cm"), col, scale, title)
                  for col, scale, title in _STATE if col in cols]
    if not found:
        return []
    spans = con.execute("SELECT " + ", ".join(f'max("{d.column}") - min("{d.column}")' for d in found) + f" FROM {VIEW}").fetchone()
    return [d for d, span in zip(found, spans) if span is not None and span > 0]


def _samples(con, inputs: list[DrawnInput], study: dict) -> dict[tuple, dict[str, dict[str, np.ndarray]]]:
    """{(profile, approach, sensor, filter): {label: {"docked", input names..., outcome keys...: (n,)}}}, groups in
    sorted order and labels in the study's order."""
    sel = ", ".join(["outcome_name = 'docked' AS docked"]
                    + [f'CAST("{d.column}" AS DOUBLE) * {d.scale!r} AS "in__{d.name}"' for d in inputs]
                    + [f"{o.sql} AS out__{o.key}" for o in OUTCOMES])
    where = " AND ".join(f"{g} = ?" for g in GROUP) + " AND label = ?"
    order = {lab: i for i, lab in enumerate(study_labels(study))}
    cells = con.execute(f"SELECT DISTINCT {', '.join(GROUP)}, label FROM {VIEW}").fetchall()
    out: dict[tuple, dict] = {}
    for *key, lab in sorted(cells, key=lambda r: (r[:4], order.get(r[4], len(order)), r[4])):
        res = con.execute(f"SELECT {sel} FROM {VIEW} WHERE {where} ORDER BY trial_id", [*key, lab]).fetchnumpy()
        s = {"docked": np.asarray(res["docked"]).astype(bool)}
        for d in inputs:
            s[d.name] = _floats(res[f"in__{d.name}"])
        for o in OUTCOMES:
            s[o.key] = _floats(res[f"out__{o.key}"])
        out.setdefault(tuple(key), {})[lab] = s
    return out


def _floats(column) -> np.ndarray:
    """A fetched column as float64 with NaN where it is NULL (DuckDB hands such a column back as a masked array)."""
    return np.ma.filled(np.ma.asarray(column, dtype=np.float64), np.nan)


def _varies(values: np.ndarray) -> bool:
    """Whether the finite values of `values` (n,) take more than one value."""
    finite = values[np.isfinite(values)]
    return finite.size > 1 and bool(np.ptp(finite) > 0)


def n_bins(n_trials: int) -> int:
    """Bins of a binned figure for a label with `n_trials` trials: about `BIN_TRIALS` each, 2 to `BINS_MAX`."""
    return int(min(BINS_MAX, max(2, n_trials // BIN_TRIALS)))


def parameter_effects(con, study: dict, inputs: list[DrawnInput] | None = None) -> list[dict]:
    """Capture rate and fuel per equal-count bin of each drawn input, per (profile, approach, sensor, filter) and label.

    One entry per group and input: the group's keys, ``input``, ``title``, ``edges`` (the bins' edges, common to
    every label: the labels meet the same draws) and ``labels``: {label: [one dict per bin: ``lo, hi, centre``
    (the median of the bin's values), ``n_trials, n_docked, capture_rate, capture_rate_ci95`` (Wilson),
    ``fuel_l1_cm_s`` (mean over the bin's docked trials) and ``fuel_l1_cm_s__ci95`` (+- 1.96 standard errors)]}.
    """
    inputs = drawn_inputs(con, study) if inputs is None else inputs
    if not inputs:
        return []
    out = []
    for key, group in _samples(con, inputs, study).items():
        for d in inputs:
            values = np.concatenate([s[d.name] for s in group.values()])
            if not _varies(values):
                continue
            finite = values[np.isfinite(values)]
            edges, _ = quantile_bins(finite, n_bins(min(s[d.name].size for s in group.values())))
            per_label = {}
            for lab, s in group.items():
                ok = np.isfinite(s[d.name])
                v, docked, fuel = s[d.name][ok], s["docked"][ok], s["fuel_l1_cm_s"][ok]
                index = np.clip(np.searchsorted(edges, v, side="right") - 1, 0, edges.size - 2)
                bins = []
                for i in range(edges.size - 1):
                    m = index == i
                    n, k = int(m.sum()), int((m & docked).sum())
                    f = fuel[m & docked]
                    f = f[np.isfinite(f)]
                    half = Z95 * f.std(ddof=1) / math.sqrt(f.size) if f.size > 1 else None
                    bins.append({"lo": float(edges[i]), "hi": float(edges[i + 1]), "centre": float(np.median(v[m])) if n else None,
                                 "n_trials": n, "n_docked": k, "capture_rate": k / n if n else None,
                                 "capture_rate_ci95": list(wilson_interval(k, n)) if n else None,
                                 "fuel_l1_cm_s": float(f.mean()) if f.size else None,
                                 "fuel_l1_cm_s__ci95": None if half is None else [float(f.mean() - half), float(f.mean() + half)]})
                per_label[lab] = bins
            out.append(dict(zip(GROUP, key)) | {"input": d.name, "title": d.title, "edges": edges.tolist(), "labels": per_label})
    return out


def sensitivity(con, study: dict, inputs: list[DrawnInput] | None = None) -> dict:
    """Each metric's first-order sensitivity index to each drawn input, per cell (group and label), with SALib's RBD-FAST.

    Returns ``{"method", "inputs": [names], "outcomes": {key: title}, "cells": [...], "note"}``; each cell has the
    group's keys, ``label``, ``n_trials`` and ``metrics``: {outcome key: `sensitivity.first_order_indices`'s dict}.
    Metrics over docked trials are analysed on the docked trials. ``note`` says why there are no cells, else null.
    """
    inputs = drawn_inputs(con, study) if inputs is None else inputs
    base = {"method": sa.METHOD, "inputs": [d.name for d in inputs], "outcomes": {o.key: o.title for o in OUTCOMES}, "cells": []}
    if not inputs:
        return base | {"note": "the study draws no parameter or initial state per trial"}
    from proxops.report.figures import Deferred  # the report's worker pool, where one is open

    for key, group in _samples(con, inputs, study).items():
        for lab, s in group.items():
            varying = [d.name for d in inputs if _varies(s[d.name])]
            metrics = {}
            for o in OUTCOMES:
                rows = np.ones(s["docked"].size, bool) if o.all_trials else s["docked"]
                if not varying:
                    metrics[o.key] = {"n": int(rows.sum()), "note": "no drawn input varies in this cell"}
                    continue
                x = np.column_stack([s[name][rows] for name in varying])
                metrics[o.key] = Deferred(sa.first_order_indices, x, s[o.key][rows], varying)
            base["cells"].append(dict(zip(GROUP, key)) | {"label": lab, "n_trials": int(s["docked"].size), "metrics": metrics})
    for c in base["cells"]:
        c["metrics"] = {k: m.result() if isinstance(m, Deferred) else m for k, m in c["metrics"].items()}
    return base | {"note": None}
