"""The results store: a manifest and one Parquet file per chunk, written atomically; DuckDB queries.

Layout of a study folder:

    manifest.json              study spec, digest, seed, versions, CPU, and every finished chunk
    chunks.jsonl               while a study runs: the chunks finished since manifest.json was written
    trials/chunk-*.parquet     one row per trial: configuration, seed identity, outcome, metrics
    trajectories/chunk-*.parquet   every step of the sampled trials
    .proxops.lock              held (flock) by the process running the study

A chunk file is written under a temporary name that does not end in ``.parquet``,
fsync'ed, renamed into place with ``os.replace`` and the folder fsync'ed, so a
reader sees a chunk whole or not at all. A chunk is complete when the manifest
lists it, with its files' row counts, trial-id range and SHA-256 hashes. While a
study runs, each finished chunk's entry is appended to the journal ``chunks.jsonl``
as one sealed line and fsync'ed (constant time per chunk, however many chunks the
folder holds); the journal is compacted into the manifest, written atomically,
when a run starts and when it ends. A line cut short by a crash is ignored (its
chunk runs again), and lines written against an earlier manifest are ignored (the
manifest already holds what they said). Readers (`connect`, reports, `rerun`,
`view`) see the manifest and its journal as one, and use only listed chunks whose
files still match their hashes; any other file in the folder is ignored. The
manifest and each journal line carry a seal (an unkeyed SHA-256 over their content),
so a hand-edited or damaged manifest is refused: the seal guards against accidents,
not against someone with write access to the folder, who can recompute it.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import platform
import re
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pyarrow as pa

import proxops
from proxops.io import TMP_SUFFIX, fsync_dir, write_atomic

TRIALS = "trials"
"""The folder of trial-row chunk files (one Parquet file per chunk), and the view `connect` names after it."""
TRAJECTORIES = "trajectories"
"""The folder of stored step-by-step trajectories per chunk, and its view."""
MANIFEST = "manifest.json"
"""The study's manifest: spec, digest, seed, versions, CPU and every finished chunk with its hash."""
JOURNAL = "chunks.jsonl"
"""The chunks finished since the manifest was last written, one sealed JSON line each (appended, then compacted)."""
LOCK = ".proxops.lock"
"""The lock file held by the process running a study in the folder."""

_CHUNK_NAME = re.compile(r"^chunk-(\d{9})-(\d{9})$")

_OWN_TEMP = re.compile(r"^\.(chunk-\d{9}-\d{9}\.parquet|manifest\.json|report\.json|report\.html)\.\d+" + re.escape(TMP_SUFFIX) + "$")
"""Temporary names this program writes (`proxops.io.write_atomic`): the only ones a resume deletes."""


class StoreError(ValueError):
    """A study folder that cannot be read or used as it is (malformed, edited or in use)."""


def write_json_atomic(path: Path, obj) -> None:
    """Write `obj` as indented JSON to `path` atomically (a temporary name, fsync, rename)."""
    write_atomic(path, lambda tmp: Path(tmp).write_text(json.dumps(obj, indent=2, sort_keys=True) + "\n"))


def remove_stale_temps(root: Path) -> int:
    """Delete this program's temporary files left by a crashed writer (never anyone else's); returns how many."""
    n = 0
    for sub in (root, root / TRIALS, root / TRAJECTORIES):
        if sub.is_dir():
            for p in sub.iterdir():
                if _OWN_TEMP.match(p.name):
                    p.unlink(missing_ok=True)
                    n += 1
    return n


def is_own_file(name: str) -> bool:
    """True for the names a study folder may hold before its manifest exists (the lock, our temporaries)."""
    return name == LOCK or bool(_OWN_TEMP.match(name))


def file_sha256(path: Path) -> str:
    """The SHA-256 of a file's bytes, as hex."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def seal(manifest: dict) -> str:
    """Hash of everything in the manifest but the seal itself: any hand edit breaks it."""
    body = {k: v for k, v in manifest.items() if k != "seal"}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


@contextmanager
def locked(root: Path, what: str = "study folder"):
    """Hold the study folder's exclusive lock (released by the kernel if this process dies).

    Raises `StoreError` at once, naming the folder (`what`: a study or a tune folder) and the
    holder's PID, if another process holds it.
    """
    root = Path(root)
    fd = os.open(root / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            raise StoreError(
                f"{what} {root} is in use by another proxops process (PID {holder}); "
                "wait for it to finish or stop it, then run the same command again."
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        yield
    finally:
        os.close(fd)  # closing releases the flock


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
    """The folder's manifest (None if it has none); `StoreError` if it is unreadable, malformed or edited."""
    p = Path(root) / MANIFEST
    if not p.exists():
        return None
    try:
        m = json.loads(p.read_bytes().decode("utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise StoreError(f"cannot read the study manifest {p}: {e}.") from None
    missing = [k for k in ("digest", "study", "seed", "n_trials", "chunk_trials", "seal", "chunks") if k not in m] \
        if isinstance(m, dict) else ["everything"]
    if missing:
        raise StoreError(f"the study manifest {p} is incomplete (missing {', '.join(missing)}); "
                         "it was not written by this version of proxops or was edited.")
    if m["seal"] != seal(m):
        raise StoreError(f"the study manifest {p} was edited: it no longer matches its seal; "
                         "restore it or start the study in a new folder.")
    if not isinstance(m["chunks"], dict) or not all(_entry_ok(n, e) for n, e in m["chunks"].items()):
        raise StoreError(f"the study manifest {p} lists malformed chunks; restore it or start the study in a new folder.")
    m["chunks"].update(read_journal(root, m["seal"]))
    return m


def _journal_seal(record: dict) -> str:
    body = {k: v for k, v in record.items() if k != "seal"}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def read_journal(root: Path, base_seal: str) -> dict[str, dict]:
    """The chunk entries the journal adds to the manifest whose seal is `base_seal` ({name: entry}, later lines win).

    A last line without its newline (an append cut short by a crash) is ignored; so are lines written against
    another manifest (already compacted into it). A complete line that is not a sealed chunk entry is refused.
    """
    p = Path(root) / JOURNAL
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        return {}
    except OSError as e:
        raise StoreError(f"cannot read the chunk journal {p}: {e.strerror or e}.") from None
    lines = data.split(b"\n")
    lines.pop()  # b"" after the last newline, or a line a crash cut short: not a finished chunk
    out = {}
    for number, raw in enumerate(lines, 1):
        try:
            rec = json.loads(raw.decode("utf-8"))
            ok = isinstance(rec, dict) and set(rec) == {"base", "name", "entry", "seal"} and rec["seal"] == _journal_seal(rec)
        except (UnicodeDecodeError, json.JSONDecodeError):
            ok = False
        if not ok:
            raise StoreError(f"the chunk journal {p} was edited or damaged at line {number} (it no longer matches its "
                             "seal); restore it, or delete it to run the chunks it lists again.")
        if rec["base"] != base_seal:
            continue
        if not _entry_ok(rec["name"], rec["entry"]):
            raise StoreError(f"the chunk journal {p} lists a malformed chunk at line {number}; restore it, or delete it "
                             "to run the chunks it lists again.")
        out[rec["name"]] = rec["entry"]
    return out


def append_journal(root: Path, base_seal: str, name: str, entry: dict) -> None:
    """Append one finished chunk's entry to the journal durably (fsync'ed; constant time whatever the folder holds).

    `base_seal` is the seal `write_manifest` returned for the manifest on disk: the line extends that manifest only.
    """
    rec = {"base": base_seal, "name": name, "entry": entry}
    rec["seal"] = _journal_seal(rec)
    p = Path(root) / JOURNAL
    created = not p.exists()
    fd = os.open(p, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, (json.dumps(rec, sort_keys=True) + "\n").encode())
        os.fsync(fd)
    finally:
        os.close(fd)
    if created:
        fsync_dir(Path(root))


def compact(root: Path, manifest: dict) -> str:
    """Write `manifest` (holding every chunk) and drop the journal; returns the new manifest's seal.

    The manifest is written first: a crash before the journal is gone leaves lines whose base is the old
    seal, which readers ignore.
    """
    seal_now = write_manifest(root, manifest)
    p = Path(root) / JOURNAL
    if p.exists():
        p.unlink()
        fsync_dir(Path(root))
    return seal_now


def _entry_ok(name, entry) -> bool:
    """A chunk entry as `run_study` writes it: its own files, its own trial range."""
    match = _CHUNK_NAME.match(str(name))
    if not match or not isinstance(entry, dict):
        return False
    first, last = int(match[1]), int(match[2])
    t = entry.get("trials")
    ok = (isinstance(t, dict) and t.get("file") == f"{TRIALS}/{name}.parquet" and isinstance(t.get("sha256"), str)
          and t.get("first_trial") == first and t.get("last_trial") == last and t.get("rows") == last - first + 1)
    j = entry.get("trajectories")
    return ok and (j is None or (isinstance(j, dict) and j.get("file") == f"{TRAJECTORIES}/{name}.parquet"
                                 and isinstance(j.get("sha256"), str)))


def write_manifest(root: Path, manifest: dict) -> str:
    """Seal `manifest` (its hash over the content) and write it atomically into the folder `root`; returns the seal."""
    manifest = dict(manifest)
    manifest["seal"] = seal(manifest)
    write_json_atomic(Path(root) / MANIFEST, manifest)
    return manifest["seal"]


def describe_file(root: Path, rel: str, rows: int, first_trial: int | None = None, last_trial: int | None = None) -> dict:
    """A manifest entry for a written chunk file."""
    entry = {"file": rel, "rows": int(rows), "sha256": file_sha256(Path(root) / rel)}
    if first_trial is not None:
        entry.update(first_trial=int(first_trial), last_trial=int(last_trial))
    return entry


def _verify_entry(root: Path, entry: dict | None) -> str | None:
    """Why a listed file fails verification (None if it is intact)."""
    if entry is None:
        return None
    p = Path(root) / entry["file"]
    if not p.is_file():
        return f"{entry['file']} is missing"
    if file_sha256(p) != entry["sha256"]:
        return f"{entry['file']} does not match its recorded hash (truncated, replaced or edited)"
    return None


def verify_chunks(root: Path, manifest: dict) -> tuple[list[str], dict[str, str]]:
    """(names of intact chunks, {name: reason} of listed chunks that fail verification)."""
    good, bad = [], {}
    for name, entry in sorted(manifest.get("chunks", {}).items()):
        reason = _verify_entry(root, entry.get("trials")) or _verify_entry(root, entry.get("trajectories"))
        if reason:
            bad[name] = reason
        else:
            good.append(name)
    return good, bad


def completed_chunks(root: Path) -> set[str]:
    """Names of the chunks the manifest lists whose files are intact."""
    manifest = read_manifest(root)
    return set() if manifest is None else set(verify_chunks(root, manifest)[0])


from proxops.study.chunk import PARAM_PREFIX  # noqa: E402, F401 - defined where workers write the columns

FORMAT = 2
"""The results format this proxops writes: 2 keys draws on draw ids and names trajectories' trial column trial_id."""


def check_format(root: Path, manifest: dict) -> None:
    """Refuse to resume or re-run a study folder written in an older results format (its draws were keyed differently)."""
    if manifest.get("format", 1) != FORMAT:
        raise StoreError(f"{Path(root) / MANIFEST} was written by an older proxops (results format {manifest.get('format', 1)}, "
                         f"this version writes {FORMAT}); its trials cannot be resumed or re-run with this version. "
                         "Its report still works; run the study again into a new folder to continue.")


def connect(root: Path):
    """A DuckDB connection with views ``trials`` and ``trajectories`` over the study's verified chunk files.

    The files are handed to DuckDB as Arrow datasets, so folder names are never
    part of SQL text (quotes, brackets and globbing characters are safe).
    """
    import duckdb
    import pyarrow.dataset as ds

    root = Path(root)
    manifest = read_manifest(root)
    if manifest is None:
        raise StoreError(f"{root} is not a study results folder (no {MANIFEST}).")
    good, _ = verify_chunks(root, manifest)
    chunks = manifest["chunks"]
    con = duckdb.connect()
    root = root.absolute()  # a folder named like a URI ("s3:") must stay a local path for pyarrow
    trial_files = [str(root / chunks[n]["trials"]["file"]) for n in good]
    if not trial_files:
        raise StoreError(f"{root} holds no completed chunks yet.")
    con.register("trials", ds.dataset(trial_files, format="parquet"))
    traj_files = [str(root / chunks[n]["trajectories"]["file"]) for n in good if chunks[n].get("trajectories")]
    if traj_files:
        traj = ds.dataset(traj_files, format="parquet")
        if "trial_id" in traj.schema.names:
            con.register("trajectories", traj)
        else:  # an older folder's trajectories name the trial column `trial`
            con.register("_trajectories_v1", traj)
            con.execute("CREATE VIEW trajectories AS SELECT * EXCLUDE (trial), trial AS trial_id FROM _trajectories_v1")
    return con


def has_view(con, name: str) -> bool:
    """Whether a `connect` connection has the view `name` (a study that stored no trajectories has none)."""
    return name in {row[0] for row in con.execute("SHOW TABLES").fetchall()}


def read_trials(root: Path) -> pa.Table:
    """All trial rows sorted by trial id."""
    return connect(root).sql("SELECT * FROM trials ORDER BY trial_id").to_arrow_table()
