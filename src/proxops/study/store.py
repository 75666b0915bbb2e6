"""The results store: a manifest and one Parquet file per chunk, written atomically; DuckDB queries.

Layout of a study folder::

    manifest.json              study spec, digest, seed, versions, CPU
    trials/chunk-*.parquet     one row per trial: configuration, seed identity, outcome, metrics
    trajectories/chunk-*.parquet   every step of the sampled trials

A chunk file is written under a temporary name that does not end in ``.parquet``,
fsync'ed, renamed into place with ``os.replace`` and the folder fsync'ed, so a
reader sees a chunk whole or not at all. A chunk is complete when its trials
file exists; its trajectories file is written first.
"""

from __future__ import annotations

import json
import os
import platform
from pathlib import Path

import numpy as np
import pyarrow as pa

import proxops
from proxops.io import TMP_SUFFIX, write_atomic

TRIALS = "trials"
TRAJECTORIES = "trajectories"
MANIFEST = "manifest.json"


def write_json_atomic(path: Path, obj) -> None:
    write_atomic(path, lambda tmp: Path(tmp).write_text(json.dumps(obj, indent=2, sort_keys=True) + "\n"))


def remove_stale_temps(root: Path) -> int:
    """Delete temporary files left by a crashed writer; returns how many."""
    n = 0
    for sub in (root, root / TRIALS, root / TRAJECTORIES):
        if sub.is_dir():
            for p in sub.iterdir():
                if p.name.endswith(TMP_SUFFIX):
                    p.unlink()
                    n += 1
    return n


def environment() -> dict:
    """Versions and machine facts for the manifest."""
    blas = "unknown"
    try:
        cfg = np.show_config(mode="dicts")
        b = cfg.get("Build Dependencies", {}).get("blas", {})
        blas = f"{b.get('name', '?')} {b.get('version', '')}".strip()
    except Exception:  # numpy's config API varies between versions; the name is informative only
        pass
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "proxops": proxops.__version__,
        "numpy": np.__version__,
        "blas": blas,
        "python": platform.python_version(),
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
    }


def read_manifest(root: Path) -> dict | None:
    p = Path(root) / MANIFEST
    if not p.exists():
        return None
    return json.loads(p.read_text())


def completed_chunks(root: Path) -> set[str]:
    d = Path(root) / TRIALS
    if not d.is_dir():
        return set()
    return {p.name[: -len(".parquet")] for p in d.iterdir() if p.name.endswith(".parquet")}


def connect(root: Path):
    """A DuckDB connection with views ``trials`` and ``trajectories`` over the study's Parquet files."""
    import duckdb

    root = Path(root)
    con = duckdb.connect()
    t = (root / TRIALS).as_posix()
    con.execute(f"CREATE VIEW trials AS SELECT * FROM read_parquet('{t}/*.parquet')")
    if any((root / TRAJECTORIES).glob("*.parquet")):
        j = (root / TRAJECTORIES).as_posix()
        con.execute(f"CREATE VIEW trajectories AS SELECT * FROM read_parquet('{j}/*.parquet')")
    return con


def read_trials(root: Path) -> pa.Table:
    """All trial rows sorted by trial id."""
    return connect(root).sql("SELECT * FROM trials ORDER BY trial_id").to_arrow_table()
