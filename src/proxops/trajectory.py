"""Recorded trajectories: every step of selected trials, as the engine saw it, and their files.

One row per trial and step (sorted by trial, then time). The engine records
the truth, the navigation estimate, the delivered burn, the controller's mode,
the raw measurement and any dropout, so the viewer and every figure read
what happened instead of re-deriving it. A trial's last row is the state its
outcome was decided on (no burn, no measurement).

A trajectory file (Parquet, or CSV with a ``.json`` sidecar) carries in its
metadata the run configuration, seed, profile, controller mode names and each
recorded trial's outcome and metrics, so a replay needs no retyped options.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

COLUMNS = (
    "trial_id", "t_s",
    "x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps",
    "est_x_m", "est_y_m", "est_z_m", "est_vx_mps", "est_vy_mps", "est_vz_mps",
    "dv_x_mps", "dv_y_mps", "dv_z_mps", "fire", "mode",
    "meas_x_m", "meas_y_m", "meas_z_m", "dropout",
)
"""Columns of a trajectory table. Velocities are after the step's burn; `mode` is the
controller's own mode name; `dropout` the reason a due measurement did not arrive ("" if none)."""

META_KEY = b"proxops"
"""Parquet key-value metadata key holding the JSON description of the run."""


class Recorder:
    """Collects `Telemetry` rows of the recorded trials while `simulate` runs."""

    def __init__(self, model):
        self.model = model
        self._parts: list[tuple] = []

    def add(self, tel, trial_id: np.ndarray, mask: np.ndarray) -> None:
        if mask.any():
            self._parts.append((
                trial_id[mask], tel.step[mask], tel.r_lvlh_m[mask], tel.v_lvlh_mps[mask], tel.est_r_lvlh_m[mask],
                tel.est_v_lvlh_mps[mask], tel.dv_lvlh_mps[mask], tel.fire[mask], tel.mode[mask], tel.meas_lvlh_m[mask],
                tel.dropout[mask],
            ))

    def add_final(self, state, mask: np.ndarray) -> None:
        """The state each finished trial's outcome was decided on (no burn, no measurement)."""
        if mask.any():
            m = int(mask.sum())
            self._parts.append((
                state.trial_id[mask], state.step[mask], state.r_lvlh_m[mask], state.v_lvlh_mps[mask],
                state.nav["x_m"][mask], state.nav["v_mps"][mask], np.zeros((m, 3)), np.zeros(m, bool), state.mode[mask],
                np.full((m, 3), np.nan), np.zeros(m, np.int8),
            ))

    def columns(self) -> dict[str, np.ndarray]:
        from proxops.truth.measurements import DROPOUT_NAMES

        if not self._parts:
            return empty_columns()
        cat = [np.concatenate([p[j] for p in self._parts]) for j in range(11)]
        trial, step_, r, v, er, ev, dv, fire, mode, meas, dropout = cat
        order = np.lexsort((step_, trial))
        out = {"trial_id": trial[order], "t_s": step_[order] * self.model.dt_s}
        for prefix, a, names in (("", r, ("x_m", "y_m", "z_m")), ("", v, ("vx_mps", "vy_mps", "vz_mps")),
                                 ("est_", er, ("x_m", "y_m", "z_m")), ("est_", ev, ("vx_mps", "vy_mps", "vz_mps")),
                                 ("dv_", dv, ("x_mps", "y_mps", "z_mps"))):
            for j, name in enumerate(names):
                out[prefix + name] = a[order, j]
        out["fire"] = fire[order]
        out["mode"] = mode_labels(self.model.mode_names, mode[order])
        for j, a in enumerate("xyz"):
            out[f"meas_{a}_m"] = meas[order, j]
        out["dropout"] = np.asarray(DROPOUT_NAMES, dtype=object)[dropout[order].astype(np.int64)]
        return out


def mode_labels(names, codes: np.ndarray) -> np.ndarray:
    """Mode names for mode codes; a code the controller gave no name is labelled "mode K"."""
    codes = np.asarray(codes, dtype=np.int64)
    names = list(names)
    top = int(codes.max()) + 1 if codes.size else 0
    names += [f"mode {k}" for k in range(len(names), top)]
    return np.asarray(names, dtype=object)[codes] if codes.size else np.zeros(0, dtype=object)


def empty_columns() -> dict[str, np.ndarray]:
    out = {c: np.zeros(0) for c in COLUMNS}
    out["trial_id"] = np.zeros(0, np.int64)
    out["fire"] = np.zeros(0, bool)
    out["mode"] = out["dropout"] = np.zeros(0, dtype=object)
    return out


def run_metadata(cfg, seed: int, results) -> dict:
    """The description a trajectory file carries: configuration, seed and each recorded trial's result."""
    from proxops.sim.outcomes import OUTCOME_NAMES

    traj = results.trajectory
    kept = set(np.unique(traj["trial_id"]).tolist()) if traj is not None else set()
    trials = {}
    for i, tid in enumerate(results.trial_id.tolist()):
        if tid in kept:
            row = {"outcome": OUTCOME_NAMES.get(int(results.outcome[i]), "running")}
            row.update({m: v[i].item() for m, v in results.metrics.items()})
            trials[str(tid)] = row
    return {"format": FORMAT, "config": cfg.to_dict(), "seed": int(seed), "profile": cfg.profile,
            "mode_names": list(results.mode_names), "trials": trials}


FORMAT = "proxops-trajectory/1"
"""The `format` of the description `run_metadata` writes."""

_META_KEYS = {"format", "config", "seed", "profile", "mode_names", "trials"}
_CONFIG_TEXT = ("profile", "arch", "sensor", "filter", "approach")
_CONFIG_OPTIONAL_TEXT = ("camera_target", "plugin")
_CONFIG_OPTIONAL_NUMBER = ("dt_s", "max_time_s")
_CONFIG_TABLES = ("params", "arch_params")


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def check_metadata(meta, path) -> dict:
    """A trajectory file's description as `run_metadata` writes it, or a ValueError naming the file and what is wrong.

    Checks the keys (no unknown ones, none missing), their types (no nulls where a value belongs), the
    configuration's names against the registries, and that the file records at least one trial.
    """
    from proxops.gnc.estimators import ESTIMATORS
    from proxops.profiles import APPROACH_PORTS_M, PROFILES
    from proxops.truth.sensors import SENSORS

    def bad(what: str):
        return ValueError(f"{path}: the file's run description {what}; re-record it with `proxops run --trajectory`")

    if not isinstance(meta, dict):
        raise bad(f"is a JSON {type(meta).__name__ if meta is not None else 'null'}, not an object")
    unknown = sorted(set(meta) - _META_KEYS)
    if unknown:
        raise bad(f"has unknown key(s) {', '.join(map(repr, unknown))} (known: {', '.join(sorted(_META_KEYS))})")
    missing = [k for k in ("config", "mode_names", "trials") if k not in meta]
    if missing:
        raise bad(f"has no {', '.join(map(repr, missing))}" + (" (the recorded trials' outcomes)" if "trials" in missing else ""))
    if "format" in meta and meta["format"] != FORMAT:
        raise bad(f"has format {meta['format']!r}; this proxops reads {FORMAT!r}")
    if "seed" in meta and not (isinstance(meta["seed"], int) and not isinstance(meta["seed"], bool) and meta["seed"] >= 0):
        raise bad(f"has seed {meta['seed']!r}, not a non-negative integer")
    cfg = meta["config"]
    if not isinstance(cfg, dict):
        raise bad(f"has config {cfg!r}, not an object")
    fields = {*_CONFIG_TEXT, *_CONFIG_OPTIONAL_TEXT, *_CONFIG_OPTIONAL_NUMBER, *_CONFIG_TABLES}
    unknown = sorted(set(cfg) - fields)
    if unknown:
        raise bad(f"has unknown config key(s) {', '.join(map(repr, unknown))} (known: {', '.join(sorted(fields))})")
    for key in _CONFIG_TEXT:
        if key in cfg and not isinstance(cfg[key], str):
            raise bad(f"has config.{key} {cfg[key]!r}, not text")
    for key, known in (("profile", PROFILES), ("sensor", SENSORS), ("filter", ESTIMATORS), ("approach", APPROACH_PORTS_M)):
        if key in cfg and cfg[key] not in known:
            raise bad(f"has config.{key} {cfg[key]!r}, not one of {', '.join(known)}")
    for key in _CONFIG_OPTIONAL_TEXT:
        if cfg.get(key) is not None and not isinstance(cfg[key], str):
            raise bad(f"has config.{key} {cfg[key]!r}, not text or null")
    for key in _CONFIG_OPTIONAL_NUMBER:
        v = cfg.get(key)
        if v is not None and not (_is_number(v) and np.isfinite(v) and v > 0):
            raise bad(f"has config.{key} {v!r}, not a positive number or null")
    for key in _CONFIG_TABLES:
        if cfg.get(key) is not None and not isinstance(cfg[key], dict):
            raise bad(f"has config.{key} {cfg[key]!r}, not an object")
    names = meta["mode_names"]
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise bad(f"has mode_names {names!r}, not a list of text")
    trials = meta["trials"]
    if not isinstance(trials, dict):
        raise bad(f"has trials {trials!r}, not an object of trial id: outcome")
    if not trials:
        raise bad("records no trials")
    for tid, row in trials.items():
        if not tid.lstrip("-").isdigit():
            raise bad(f"has trial id {tid!r}, not an integer")
        if not isinstance(row, dict) or not isinstance(row.get("outcome"), str) or not _is_number(row.get("time_s")):
            raise bad(f"has trial {tid} as {row!r}, not an object with an outcome (text) and time_s (a number)")
    return meta


def write(columns: dict[str, np.ndarray], path: str | Path, metadata: dict) -> None:
    """Write a trajectory table atomically: Parquet with `metadata` in its key-value metadata,
    or CSV (name ending in .csv) with `metadata` in ``<name>.json`` beside it."""
    from proxops.io import write_atomic, write_table

    path = Path(path)
    if path.suffix.lower() == ".csv":
        write_table(columns, path)
        write_atomic(sidecar(path), lambda tmp: Path(tmp).write_text(json.dumps(metadata, indent=1)))
    else:
        write_table(columns, path, metadata={META_KEY: json.dumps(metadata).encode()})


def sidecar(path: Path) -> Path:
    """The JSON description beside a CSV trajectory."""
    return path.with_name(path.name + ".json")


def _json(raw: bytes, where: Path):
    try:
        return json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{where}: the file's run description is not JSON ({e}); re-record it with "
                         "`proxops run --trajectory`") from None


def read(path: str | Path) -> tuple[dict[str, np.ndarray], dict | None]:
    """Read a trajectory table and its description (None when the file carries none; not checked: `check_metadata`)."""
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    path = Path(path).absolute()  # never read as a URI
    if path.suffix.lower() == ".csv":
        table = pacsv.read_csv(path, convert_options=pacsv.ConvertOptions(
            column_types={"mode": "string", "dropout": "string"}, strings_can_be_null=False, quoted_strings_can_be_null=False))
        side = sidecar(path)
        meta = _json(side.read_bytes(), side) if side.is_file() else None
    else:
        table = pq.read_table(path)
        raw = (table.schema.metadata or {}).get(META_KEY)
        meta = _json(raw, path) if raw else None
    cols = {name: table.column(name).to_numpy(zero_copy_only=False) for name in table.column_names}
    missing = [c for c in COLUMNS if c not in cols]
    if missing:
        raise ValueError(f"{path}: not a proxops trajectory, missing columns {', '.join(missing)}")
    cols["dropout"] = np.array(["" if x is None else x for x in cols["dropout"]], dtype=object)
    return cols, meta
