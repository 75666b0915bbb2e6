"""Writing files atomically and durably: column tables (Parquet or CSV) and any other file.

A file is written under a temporary name that does not end in its real suffix,
fsync'ed, moved into place with ``os.replace`` and its folder fsync'ed, so a reader
sees it whole or not at all, even after a crash.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

TMP_SUFFIX = ".tmp"


def fsync_dir(path: Path) -> None:
    """Flush a folder's entries (a new or renamed file in it) to disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_atomic(path: Path, write) -> None:
    """Write a file through `write(tmp_path)` under a temporary name, then move it into place durably."""
    path = Path(path).absolute()  # a relative name like "s3:x" must not read as a URI to pyarrow
    tmp = path.with_name(f".{path.name}.{os.getpid()}{TMP_SUFFIX}")
    try:
        write(tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:  # a full disk, a kill signal: leave no temporary file behind
        tmp.unlink(missing_ok=True)
        raise
    fsync_dir(path.parent)


def write_table(columns: dict[str, np.ndarray], path: Path, metadata: dict[bytes, bytes] | None = None) -> None:
    """Write equal-length columns to `path` (CSV if it ends in .csv, else Parquet), atomically.

    `metadata` goes into the Parquet schema's key-value metadata (ignored for CSV).
    """
    path = Path(path)
    table = pa.table({k: _arrow(v) for k, v in columns.items()})
    if metadata:
        table = table.replace_schema_metadata({**(table.schema.metadata or {}), **metadata})
    if path.suffix.lower() == ".csv":
        write_atomic(path, lambda tmp: pacsv.write_csv(table, tmp))
    else:
        write_atomic(path, lambda tmp: pq.write_table(table, tmp))


def _arrow(values) -> pa.Array:
    a = np.asarray(values)
    return pa.array(a.tolist() if a.dtype == object else a, type=pa.string() if a.dtype == object else None)
