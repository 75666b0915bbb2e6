"""Run a study: plan its chunks, execute the missing ones, store each as it finishes.

Trial identities are fixed by the spec alone: trials are numbered through the
cells in the order profile, architecture, sensor configuration, initial
state, repetition. Each trial's randomness comes from
``SeedSequence([seed, draw_id])`` with ``draw_id = state * REPS_STRIDE + repetition``:
the same state and repetition get the same noise in every cell (common random
numbers, so architectures compare pairwise), results do not depend on chunk
size, worker count or order, and a killed study resumes to the same rows.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from proxops import params as model_params
from proxops.gnc import controllers, plugins
from proxops.io import write_table
from proxops.sim import RunConfig
from proxops.study import resume, store, watchdog
from proxops.study.chunk import PARAM_PREFIX, ChunkTask, result_rows, run_chunk
from proxops.study.spec import REPS_STRIDE, SpecError, StudySpec, from_dict

__all__ = [  # ChunkTask, run_chunk and result_rows live in proxops.study.chunk (what workers import), re-exported here
    "ChunkTask", "Group", "StudyFolderError", "groups", "plan", "prepare", "rerun_trial", "result_rows", "run_chunk",
    "run_study", "stored_trial", "trial_task", "unused_settings", "used_settings",
]


@dataclass(frozen=True)
class Group:
    """Trials sharing one configuration: batched together."""

    index: int
    cfg: RunConfig
    label: str
    plugin_source: str | None
    ics_m: np.ndarray  # (n_states, 3)
    v0_mps: np.ndarray  # (n_states, 3)
    trials_per_ic: int
    first_trial: int
    ic_first: int = 0
    """The study's index of this group's first initial state (a start group's place among the study's states)."""
    start: str | None = None
    """The start group its trials come from (None without `[[starts]]`)."""

    @property
    def n_trials(self) -> int:
        return len(self.ics_m) * self.trials_per_ic


def groups(spec: StudySpec) -> list[Group]:
    v0 = spec.initial_velocities_cm_s() / 100.0
    out, first = [], 0
    for profile in spec.profiles:
        for arch_cell, source in spec.arch_configs():
            arch, model = arch_cell.entry, tuple(sorted(arch_cell.model.items()))
            for cell in spec.sensors:
                for approach, ics_m, v0_mps, ic_first, start in _state_sets(spec, cell, v0):
                    cfg = RunConfig(profile=profile, arch=arch.name, sensor=cell.sensor, filter=cell.filter,
                                    dt_s=spec.dt_s, max_time_s=spec.max_time_s, approach=approach,
                                    camera_target=spec.camera_target, params=model,
                                    arch_params=controllers.freeze_params(arch.params), plugin=arch.plugin)
                    g = Group(len(out), cfg, arch_cell.key, source, ics_m, v0_mps, cell.trials, first, ic_first, start)
                    out.append(g)
                    first += g.n_trials
    return out


def _state_sets(spec: StudySpec, cell, v0_mps: np.ndarray) -> list[tuple]:
    """A sensor cell's initial states, as (approach, positions m, velocities m/s, index of the first, start group):
    the whole grid or drawn states on the cell's approach, or each start group's states on the group's."""
    if not spec.starts:
        approach = spec.cell_approach(cell)
        return [(approach, spec.initial_conditions_cm(approach) / 100.0, v0_mps, 0, None)]
    ics_m = spec.initial_conditions_cm() / 100.0
    return [(spec.start_approach(g), ics_m[first:first + g.n], v0_mps[first:first + g.n], first, g.name)
            for g, first in zip(spec.starts, spec.start_firsts())]


def plan(spec: StudySpec, chunk_trials: int | None = None) -> list[ChunkTask]:
    """Every chunk of the study, in order."""
    size = chunk_trials or spec.chunk_trials
    record_ics = {tuple(ic) for ic in spec.trajectory_ics_cm}
    drawn = spec.ics.sampler != "grid" or bool(spec.starts)
    every_id = spec.all_draw_ids()
    every_value = spec.trial_params(every_id)  # drawn once for all cells (they share draw ids)
    tasks = []
    for g in groups(spec):
        local = np.repeat(np.arange(len(g.ics_m)), g.trials_per_ic)  # the state's place in the group
        ic_index = g.ic_first + local
        rep = np.tile(np.arange(g.trials_per_ic), len(g.ics_m))
        ids = g.first_trial + np.arange(g.n_trials)
        draw_ids = ic_index * REPS_STRIDE + rep
        if drawn:  # the first states' (of each start group) first repetitions
            record = (local < spec.trajectories_per_cell) & (rep == 0)
        else:
            is_rec_ic = np.array([tuple(ic) in record_ics for ic in spec.initial_conditions_cm(g.cfg.approach).tolist()])
            record = is_rec_ic[ic_index] & (rep < spec.trajectories_per_cell)
        at = np.searchsorted(every_id, draw_ids)
        for start in range(0, g.n_trials, size):
            sl = slice(start, min(start + size, g.n_trials))
            name = f"chunk-{ids[sl][0]:09d}-{ids[sl][-1]:09d}"
            values = {k: v[at[sl]] for k, v in every_value.items()}
            tasks.append(ChunkTask(name, g.cfg, g.label, spec.seed, ids[sl], draw_ids[sl], ic_index[sl], rep[sl],
                                   g.ics_m[local[sl]], g.v0_mps[local[sl]], values, record[sl], g.plugin_source,
                                   start=g.start))
    return tasks


def expected_work(task: ChunkTask) -> float:
    """A rough measure of a chunk's work, to start the longest chunks first (it orders, it never changes results).

    The trials' summed distance to the port (a trial's steps grow with it) times a step's cost: rendering
    camera sensors about a thousand times a laser step, controllers that act at every step (all but the
    deliberative one, which coasts between burns) about six times the deliberative controller's (measured on the paper study).
    Started longest first, the chunks leave no worker with a long chunk to finish alone at the end.
    """
    cfg = task.cfg
    per_step = 1000.0 if "camera" in cfg.sensor else 1.0
    per_step *= 1.0 if cfg.arch == "deliberative" else 6.0
    return per_step * float(np.sqrt((task.r0_m * task.r0_m).sum(axis=1)).sum())


class StudyFolderError(SpecError):
    """The output folder cannot hold this study."""


def prepare(spec: StudySpec, out: Path) -> tuple[dict, list[ChunkTask], dict[str, str]]:
    """Check the folder against the spec (refusing a different study or an edited manifest).

    Returns (manifest, chunks to run, {chunk: reason} of listed chunks that failed
    verification and will be re-run). Writes nothing; `run_study` creates the folder.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise StudyFolderError(f"output {out} exists and is not a folder.")
    try:
        manifest = store.read_manifest(out) if out.is_dir() else None
    except store.StoreError as e:
        raise StudyFolderError(str(e)) from None
    if manifest is None and out.is_dir() and any(not store.is_own_file(p.name) for p in out.iterdir()):
        raise StudyFolderError(f"output folder {out} is not empty and holds no study manifest; choose another folder.")
    if manifest is not None:
        try:
            store.check_format(out, manifest)
        except store.StoreError as e:
            raise StudyFolderError(str(e)) from None
        if manifest["digest"] != spec.digest():
            raise StudyFolderError(
                f"output folder {out} holds a different study ({manifest.get('study', {}).get('name')!r}, "
                f"digest {manifest.get('digest')}) than {spec.name!r} (digest {spec.digest()}){_changed_inputs(manifest, spec)}; "
                "use another folder or remove it."
            )
        changed = resume.changes(manifest, resume.fingerprint(used_settings(spec)))
        if changed:
            raise StudyFolderError(
                f"output folder {out} was started with another model ({'; '.join(changed)}); resuming would pool "
                "trials of two models in one study. Run the study into a new folder (--out NEW_FOLDER), or remove "
                f"{out} to start it afresh."
            )
        tasks = plan(spec, manifest["chunk_trials"])  # resume with the chunking the folder was started with
        good, bad = store.verify_chunks(out, manifest)
        planned = {t.name for t in tasks}
        stray = sorted(set(manifest["chunks"]) - planned)
        if stray:
            raise StudyFolderError(f"the study manifest {out / store.MANIFEST} lists chunks this study does not have "
                                   f"({', '.join(stray[:3])}); it was edited. Restore it or use another folder.")
        done = set(good)
        return manifest, [t for t in tasks if t.name not in done], bad
    manifest = {
        "format": store.FORMAT,
        "digest": spec.digest(),
        "study": json.loads(spec.canonical_json()),
        "inputs": spec.input_hashes(),
        "seed": spec.seed,
        "n_trials": spec.n_trials,
        "chunk_trials": spec.chunk_trials,
        "model": used_settings(spec),
        "engine": resume.engine_digest(),
        "environment": store.environment(),
        "created_unix_s": time.time(),
        "chunks": {},
    }
    return manifest, plan(spec, spec.chunk_trials), {}


def _changed_inputs(manifest: dict, spec: StudySpec) -> str:
    """' (FILE changed, ...)': the input files whose content differs from the folder's record ('' if none does)."""
    then, now = manifest.get("inputs") or {}, spec.input_hashes()
    names = sorted({k for k in then.keys() | now.keys() if then.get(k) != now.get(k)})
    names = [k.split(":", 1)[1] if ":" in k else k.replace("_", " ") for k in names]
    return f" ({', '.join(names[:3])} changed)" if names else ""


def run_study(spec: StudySpec, out: Path, executor, progress=None, notify=None,
              stall_s: float | None = watchdog.DEFAULT_S) -> dict:
    """Run the study's missing chunks into `out`; returns the manifest.

    Holds the folder's lock throughout (a second run into the same folder is
    refused at once). Each finished chunk is appended to the folder's journal
    (`store.append_journal`: constant time per chunk), which is compacted into the
    manifest when the run starts and when it ends. `progress(trials_done, trials_total)` is called as chunks
    finish; `notify(message)` hears about chunks that failed verification and are re-run. A chunk whose trials
    make no progress for `stall_s` seconds stops the study with `watchdog.ChunkStalled` (None or 0: no limit).
    """
    out = Path(out)
    prepare(spec, out)  # refuse before creating anything
    out.mkdir(parents=True, exist_ok=True)
    with store.locked(out):
        manifest, missing, bad = prepare(spec, out)  # again, now that no one else can write
        for name, reason in bad.items():
            if notify:
                notify(f"chunk {name} failed verification ({reason}); re-running it")
            manifest["chunks"].pop(name, None)
        (out / store.TRIALS).mkdir(exist_ok=True)
        (out / store.TRAJECTORIES).mkdir(exist_ok=True)
        store.remove_stale_temps(out)
        base = store.compact(out, manifest)  # the journal's lines extend this manifest
        total = spec.n_trials
        done = total - sum(t.trial_ids.size for t in missing)
        if progress:
            progress(done, total)
        missing = sorted(missing, key=expected_work, reverse=True)  # longest first; ties in plan order
        missing = [dataclasses.replace(t, stall_s=stall_s) for t in missing]
        for name, rows, traj in executor.map_unordered(run_chunk, missing):
            entry = {"trajectories": None}
            if traj is not None:
                rel = f"{store.TRAJECTORIES}/{name}.parquet"
                write_table(traj, out / rel)
                entry["trajectories"] = store.describe_file(out, rel, len(traj["trial_id"]))
            rel = f"{store.TRIALS}/{name}.parquet"
            write_table(rows, out / rel)
            ids = rows["trial_id"]
            entry["trials"] = store.describe_file(out, rel, ids.size, ids.min(), ids.max())
            manifest["chunks"][name] = entry
            store.append_journal(out, base, name, entry)  # the chunk counts as done from here on
            done += ids.size
            if progress:
                progress(done, total)
        store.compact(out, manifest)
    return manifest


def used_settings(spec: StudySpec) -> dict:
    """Every model parameter and every architecture's controller parameters, per profile, as the study runs them
    (with a `[sweep]`, each label's swept values and its own model values too)."""
    out, swept = {}, {c.key: c.sweep for c in spec.arch_cells()}
    for g in groups(spec):
        entry = out.setdefault(g.cfg.profile, {"params": model_params.values(g.cfg.resolved_profile()), "archs": {}})
        if g.label not in entry["archs"]:
            if g.plugin_source is not None:
                plugins.load(g.cfg.plugin, source=g.plugin_source)
            prof = g.cfg.resolved_profile()
            p = controllers.resolve_params(g.cfg.arch, prof.controller_params.get(g.cfg.arch), dict(g.cfg.arch_params))
            entry["archs"][g.label] = {"controller": g.cfg.arch, "plugin": g.cfg.plugin, "params": _as_dict(p)}
            if spec.sweep:  # the values this label sweeps, and the model it runs where a model parameter is swept
                entry["archs"][g.label]["sweep"] = swept[g.label]
                entry["archs"][g.label]["model"] = model_params.values(prof)
    return out


def unused_settings(spec: StudySpec) -> list[str]:
    """The `[model]` settings and `[dispersions]` no cell of the study reads (its sensor and filter never do)."""
    names = [*spec.model, *spec.dispersions]
    cells = [(c.sensor, c.filter) for c in spec.sensors]
    return [n for n in names if all(n in model_params.unused_by([n], sensor, filt) for sensor, filt in cells)]


def _as_dict(p) -> dict | None:
    if p is None:
        return None
    if dataclasses.is_dataclass(p):
        return json.loads(json.dumps(dataclasses.asdict(p), default=str))
    return p.model_dump(mode="json")


def _check_inputs(manifest: dict) -> None:
    """Refuse to re-run trials whose input files (camera target, plugins) are gone or changed since the study ran."""
    st = manifest["study"]
    paths = {"camera_target": st.get("camera_target")}
    paths |= {f"plugin:{a['plugin']}": a["plugin"] for a in st.get("archs", []) if isinstance(a, dict) and a.get("plugin")}
    what = {"camera_target": "camera target"} | {k: "plugin's module" for k in manifest.get("inputs") or {}
                                                  if k.startswith("plugin-module:")}
    for key, recorded in (manifest.get("inputs") or {}).items():
        path = key.split(":", 1)[1] if key.startswith("plugin-module:") else paths.get(key)
        if path is None:
            continue
        name = what.get(key, "plugin")
        try:
            now = store.file_sha256(Path(path))
        except OSError as e:
            raise store.StoreError(f"the study's {name} {path} cannot be read ({e.strerror or e}); "
                                   "its trials cannot be re-run") from None
        if now != recorded:
            raise store.StoreError(f"the study's {name} {path} changed since the study ran (its content hash "
                                   "differs); restore it to re-run the study's trials")


def stored_trial(out: Path, trial_id: int, con=None) -> tuple[dict, Group]:
    """One trial's stored row and the group (configuration) it ran in (`con`: a `store.connect` connection to reuse)."""
    out = Path(out)
    manifest = store.read_manifest(out)
    if manifest is None:
        raise ValueError(f"{out} is not a study results folder (no {store.MANIFEST})")
    rel = (con or store.connect(out)).execute("SELECT * FROM trials WHERE trial_id = ?", [int(trial_id)])
    cols = [d[0] for d in rel.description]
    rec = rel.fetchone()
    if rec is None:
        raise KeyError(f"no trial {trial_id} in {out}")
    row = dict(zip(cols, rec))
    store.check_format(out, manifest)
    _check_inputs(manifest)
    try:
        spec = from_dict(manifest["study"], f"manifest {out / store.MANIFEST}")
    except SpecError as e:
        raise store.StoreError(str(e)) from None
    for g in groups(spec):
        if g.first_trial <= int(trial_id) < g.first_trial + g.n_trials:
            return row, g
    raise store.StoreError(f"trial {trial_id} is not part of the study described by {out / store.MANIFEST}")


def trial_task(row: dict, group: Group, record: bool = False) -> ChunkTask:
    """The one-trial task that re-runs a stored row exactly (its stored initial state and parameter values)."""
    r0 = np.array([[row["x0_m"], row["y0_m"], row["z0_m"]]])
    v0 = np.array([[row["vx0_mps"], row["vy0_mps"], row["vz0_mps"]]])
    params = {k[len(PARAM_PREFIX):]: np.array([v]) for k, v in row.items() if k.startswith(PARAM_PREFIX)}
    return ChunkTask("rerun", group.cfg, group.label, int(row["seed"]), np.array([row["trial_id"]]), np.array([row["draw_id"]]),
                     np.array([row["ic_index"]]), np.array([row["rep"]]), r0, v0, params, np.array([record]),
                     group.plugin_source, start=group.start)


def rerun_trial(out: Path, trial_id: int) -> tuple[dict, dict]:
    """Re-run one stored trial alone from its row; returns (stored row, fresh row)."""
    stored, group = stored_trial(out, trial_id)
    _, rows, _ = run_chunk(trial_task(stored, group))
    fresh = {k: (v[0].item() if hasattr(v[0], "item") else v[0]) for k, v in rows.items()}
    return stored, fresh
