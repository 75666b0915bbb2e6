"""Summaries of trial results: outcome counts and means over captured trials, in the paper's units."""

from __future__ import annotations

import numpy as np

from proxops.sim import OUTCOME_NAMES, Outcome

SUMMARY_COLUMNS = {
    # summary key: (metric, scale from SI)
    "time_s": ("time_s", 1.0),
    "fuel_l1_cm_s": ("fuel_l1_mps", 100.0),
    "fuel_l2_cm_s": ("fuel_l2_mps", 100.0),
    "propellant_kg": ("propellant_kg", 1.0),
    "miss_l2_cm": ("miss_l2_m", 100.0),
    "miss_yz_l1_cm": ("miss_yz_l1_m", 100.0),
    "contact_speed_l2_cm_s": ("contact_speed_l2_mps", 100.0),
    "contact_speed_l1_cm_s": ("contact_speed_l1_mps", 100.0),
}


def outcome_counts(outcome: np.ndarray) -> dict[str, int]:
    """Count per outcome name (every name present, zeros included)."""
    return {name: int(np.count_nonzero(outcome == code)) for code, name in OUTCOME_NAMES.items()}


def summarize(outcome: np.ndarray, metrics: dict[str, np.ndarray]) -> dict:
    """Means and standard errors over captured (docked) trials.

    Returns ``{"n_trials", "n_captured", "outcomes", "summary", "stderr"}``; means are
    None when no trial was captured.
    """
    docked = outcome == Outcome.DOCKED
    n_cap = int(docked.sum())
    mean, se = {}, {}
    for key, (metric, scale) in SUMMARY_COLUMNS.items():
        vals = np.asarray(metrics[metric])[docked] * scale
        mean[key] = float(vals.mean()) if n_cap else None
        se[key] = float(vals.std(ddof=1) / np.sqrt(n_cap)) if n_cap > 1 else None
    for key in ("n_burns", "n_dropouts"):  # counts: means over captured trials, no unit
        vals = np.asarray(metrics[key])[docked]
        mean[key] = float(vals.mean()) if n_cap else None
        se[key] = float(vals.std(ddof=1) / np.sqrt(n_cap)) if n_cap > 1 else None
    return {
        "n_trials": int(outcome.size),
        "n_captured": n_cap,
        "outcomes": outcome_counts(outcome),
        "summary": mean,
        "stderr": se,
    }
