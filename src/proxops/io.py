"""Writing column tables: Parquet through pyarrow, or CSV."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq


def write_table(columns: dict[str, np.ndarray], path: Path) -> None:
    """Write equal-length columns to `path` (CSV if it ends in .csv, else Parquet), atomically."""
    path = Path(path)
    table = pa.table({k: np.asarray(v) for k, v in columns.items()})
    tmp = path.with_name(path.name + ".tmp")
    if path.suffix.lower() == ".csv":
        pacsv.write_csv(table, tmp)
    else:
        pq.write_table(table, tmp)
    os.replace(tmp, path)
