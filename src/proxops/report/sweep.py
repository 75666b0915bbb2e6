"""A `[sweep]` study's metrics against each swept value: capture rate and means per value, pooled over the
initial conditions of each comparison (profile, approach, sensor, filter), one series per architecture and
combination of the other swept values."""

from __future__ import annotations

import math

from proxops.report.stats import Z95, wilson_interval

SWEEP_METRICS = ("fuel_l1_cm_s", "time_s", "contact_speed_l2_cm_s")
"""The metrics (means over docked trials, with 95 % intervals) reported against each swept value."""


def _pooled(cells: list[dict], key: str) -> tuple[float | None, list[float] | None]:
    """The mean of `key` over the docked trials of `cells` together, with its 95 % normal interval (from each
    cell's mean, standard deviation and docked count)."""
    parts = [(c["n_docked"], c[key], c[key + "__sd"]) for c in cells if c["n_docked"] and c[key] is not None]
    n = sum(p[0] for p in parts)
    if not n:
        return None, None
    mean = sum(k * m for k, m, _ in parts) / n
    if n < 2:
        return mean, None
    ss = sum((k - 1) * (sd or 0.0) ** 2 + k * (m - mean) ** 2 for k, m, sd in parts)
    half = Z95 * math.sqrt(ss / (n - 1) / n)
    return mean, [mean - half, mean + half]


def sweep_effects(cells: list[dict]) -> list[dict]:
    """Per comparison and swept name: {"profile", "approach", "sensor", "filter", "name", "numeric", "series":
    {series label: [{"value", "n_trials", "n_docked", "capture_rate", "capture_rate_ci95", <metric>,
    <metric>__ci95, ...}, in the sweep's order]}}; [] for a study without a sweep. A series is an
    architecture at one combination of the other swept values (its label: the architecture and those values)."""
    out = []
    groups: dict[tuple, list[dict]] = {}
    for c in cells:
        if c.get("sweep"):
            groups.setdefault((c["profile"], c["approach"], c["sensor"], c["filter"]), []).append(c)
    for (profile, approach, sensor, filt), gc in groups.items():
        for name in gc[0]["sweep"]:
            series: dict[str, dict] = {}
            for c in gc:
                others = " ".join(f"{k}={v}" for k, v in c["sweep"].items() if k != name)
                key = " ".join(x for x in (c["arch_label"], others) if x)
                series.setdefault(key, {}).setdefault(_hashable(c["sweep"][name]), []).append(c)
            entry = {"profile": profile, "approach": approach, "sensor": sensor, "filter": filt, "name": name,
                     "numeric": all(isinstance(c["sweep"][name], int | float) and not isinstance(c["sweep"][name], bool)
                                    for c in gc),
                     "series": {}}
            for key, by_value in series.items():
                points = []
                for value, vc in by_value.items():
                    k, n = sum(c["n_docked"] for c in vc), sum(c["n_trials"] for c in vc)
                    p = {"value": value, "n_trials": n, "n_docked": k, "capture_rate": k / n,
                         "capture_rate_ci95": list(wilson_interval(k, n, Z95))}
                    for m in SWEEP_METRICS:
                        p[m], p[m + "__ci95"] = _pooled(vc, m)
                    points.append(p)
                entry["series"][key] = points
            out.append(entry)
    return out


def _hashable(v):
    return tuple(v) if isinstance(v, list) else v
