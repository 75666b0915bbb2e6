"""A study's unit of work on a worker: `ChunkTask` in, its trials-table rows out (`run_chunk`).

Kept apart from the runner so that a worker process imports only the engine: unpickling
a task and running it needs neither the study spec (pydantic) nor the results store
(pyarrow, DuckDB), which the driver alone uses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from proxops.gnc import plugins
from proxops.sim import COLLISION_NAMES, OUTCOME_NAMES, RunConfig, simulate
from proxops.study import watchdog

PARAM_PREFIX = "param__"
"""Trials-table columns holding each trial's value of a dispersed model parameter."""


@dataclass(frozen=True)
class ChunkTask:
    """A picklable unit of work for an executor (it carries a plugin's text, so workers need not have the file)."""

    name: str
    cfg: RunConfig
    label: str
    seed: int
    trial_ids: np.ndarray
    draw_ids: np.ndarray
    ic_index: np.ndarray
    rep: np.ndarray
    r0_m: np.ndarray
    v0_mps: np.ndarray
    params: dict[str, np.ndarray]
    record: np.ndarray
    plugin_source: str | None = None
    stall_s: float | None = None
    """Stop the chunk when its trials make no progress for this long (`proxops.study.watchdog`); None: never."""
    start: str | None = None
    """The start group of the chunk's trials (their `start` column, after `approach`); None: no such column."""


def describe(task: ChunkTask) -> str:
    """'chunk NAME (trials A-B, controller C, plugin FILE)': how messages name a chunk."""
    ids = task.trial_ids
    plugin = f", plugin {task.cfg.plugin}" if task.cfg.plugin else ""
    return f"chunk {task.name} (trials {int(ids[0])}-{int(ids[-1])}, controller {task.cfg.arch!r}{plugin})"


def run_chunk(task: ChunkTask) -> tuple[str, dict, dict | None]:
    """Simulate one chunk; returns (name, trial rows, trajectory rows or None). Runs on workers."""
    cfg = task.cfg
    with watchdog.watch(describe(task), task.stall_s) as beat:
        if task.plugin_source is not None:
            plugins.load(cfg.plugin, source=task.plugin_source)
        res = simulate(cfg, task.r0_m, task.v0_mps, seed=task.seed, trial_ids=task.trial_ids, draw_ids=task.draw_ids,
                       params=task.params, record=task.record, parallel=False,  # the executor runs a chunk per core
                       progress=beat if task.stall_s else None)
    rows = result_rows(res, cfg, task.label, task.seed, task.trial_ids, task.draw_ids, task.ic_index, task.rep,
                       task.r0_m, task.v0_mps, task.params)
    if task.start is not None:  # a study with start groups: each row names its group, beside its approach
        rows = _with_start(rows, task.start)
    traj = res.trajectory if task.record.any() else None
    return task.name, rows, traj


def _with_start(rows: dict[str, np.ndarray], start: str) -> dict[str, np.ndarray]:
    """The rows with a `start` column (the start group's name) after `approach`."""
    out = {}
    for k, v in rows.items():
        out[k] = v
        if k == "approach":
            out["start"] = np.full(len(v), start)
    return out


def result_rows(res, cfg: RunConfig, label: str, seed: int, trial_ids, draw_ids, ic_index, rep, r0_m, v0_mps,
                params: dict) -> dict[str, np.ndarray]:
    """The trials-table columns of simulated trials (one naming scheme for studies and `proxops run --json`)."""
    n = len(res)
    rows = {
        "trial_id": np.asarray(trial_ids, np.int64),
        "draw_id": np.asarray(draw_ids, np.int64),
        "profile": np.full(n, cfg.profile),
        "arch": np.full(n, cfg.arch),
        "label": np.full(n, label),
        "sensor": np.full(n, cfg.sensor),
        "filter": np.full(n, cfg.filter),
        "approach": np.full(n, cfg.approach),
        "ic_index": np.asarray(ic_index, np.int64),
        "rep": np.asarray(rep, np.int64),
    }
    for j, a in enumerate("xyz"):
        rows[f"{a}0_m"] = r0_m[:, j]
    for j, a in enumerate("xyz"):
        rows[f"v{a}0_mps"] = v0_mps[:, j]
    rows |= {
        "seed": np.full(n, seed, np.int64),
        "outcome": res.outcome.astype(np.int8),
        "outcome_name": np.array([OUTCOME_NAMES[int(o)] for o in res.outcome]),
        "collision_reason": np.array([COLLISION_NAMES[int(c)] for c in res.collision]),
    }
    for m, vals in res.metrics.items():
        rows[m] = vals
    for j, a in enumerate("xyz"):
        rows[f"{a}f_m"] = res.r_final_lvlh_m[:, j]
    for j, a in enumerate("xyz"):
        rows[f"v{a}f_mps"] = res.v_final_lvlh_mps[:, j]
    for name, vals in params.items():
        rows[PARAM_PREFIX + name] = np.asarray(vals, np.float64)
    return rows
