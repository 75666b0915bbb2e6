"""Run a study: plan its chunks, execute the missing ones, store each as it finishes.

Trial identities are fixed by the spec alone: trials are numbered through the
cells in the order profile, architecture, sensor configuration, initial
condition, repetition. Each trial's randomness comes from
``SeedSequence([seed, trial_id])``, so results do not depend on chunk size,
worker count or order, and a killed study resumes to the same rows.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from proxops.io import write_table
from proxops.sim import OUTCOME_NAMES, RunConfig, simulate
from proxops.study import store
from proxops.study.spec import SpecError, StudySpec


@dataclass(frozen=True)
class Group:
    """Trials sharing one configuration: batched together."""

    index: int
    cfg: RunConfig
    ics_cm: np.ndarray  # (n_ics, 3)
    trials_per_ic: int
    first_trial: int

    @property
    def n_trials(self) -> int:
        return len(self.ics_cm) * self.trials_per_ic


@dataclass(frozen=True)
class ChunkTask:
    """A picklable unit of work for an executor."""

    name: str
    cfg: RunConfig
    seed: int
    trial_ids: np.ndarray
    ic_index: np.ndarray
    r0_cm: np.ndarray
    record: np.ndarray


def groups(spec: StudySpec) -> list[Group]:
    ics = spec.initial_conditions_cm()
    out, first = [], 0
    for profile in spec.profiles:
        for arch in spec.archs:
            for cell in spec.sensors:
                cfg = RunConfig(profile=profile, arch=arch, sensor=cell.sensor, filter=cell.filter,
                                dt_s=spec.dt_s, max_time_s=spec.max_time_s, approach=spec.approach,
                                camera_target=spec.camera_target)
                g = Group(len(out), cfg, ics, cell.trials, first)
                out.append(g)
                first += g.n_trials
    return out


def plan(spec: StudySpec, chunk_trials: int | None = None) -> list[ChunkTask]:
    """Every chunk of the study, in order."""
    size = chunk_trials or spec.chunk_trials
    record_ics = {tuple(ic) for ic in spec.trajectory_ics_cm}
    tasks = []
    for g in groups(spec):
        ic_index = np.repeat(np.arange(len(g.ics_cm)), g.trials_per_ic)
        rep = np.tile(np.arange(g.trials_per_ic), len(g.ics_cm))
        ids = g.first_trial + np.arange(g.n_trials)
        is_rec_ic = np.array([tuple(ic) in record_ics for ic in g.ics_cm.tolist()])
        record = is_rec_ic[ic_index] & (rep < spec.trajectories_per_cell)
        for start in range(0, g.n_trials, size):
            sl = slice(start, min(start + size, g.n_trials))
            name = f"chunk-{ids[sl][0]:09d}-{ids[sl][-1]:09d}"
            tasks.append(ChunkTask(name, g.cfg, spec.seed, ids[sl], ic_index[sl], g.ics_cm[ic_index[sl]], record[sl]))
    return tasks


def run_chunk(task: ChunkTask) -> tuple[str, dict, dict | None]:
    """Simulate one chunk; returns (name, trial rows, trajectory rows or None). Runs on workers."""
    cfg = task.cfg
    res = simulate(cfg, task.r0_cm / 100.0, seed=task.seed, trial_ids=task.trial_ids, record=task.record)
    n = len(res)
    rows = {
        "trial_id": task.trial_ids.astype(np.int64),
        "profile": np.full(n, cfg.profile),
        "arch": np.full(n, cfg.arch),
        "sensor": np.full(n, cfg.sensor),
        "filter": np.full(n, cfg.filter),
        "approach": np.full(n, cfg.approach),
        "ic_index": task.ic_index.astype(np.int64),
        "x0_cm": task.r0_cm[:, 0],
        "y0_cm": task.r0_cm[:, 1],
        "z0_cm": task.r0_cm[:, 2],
        "seed": np.full(n, task.seed, np.int64),
        "outcome": res.outcome.astype(np.int8),
        "outcome_name": np.array([OUTCOME_NAMES[int(o)] for o in res.outcome]),
    }
    for m, vals in res.metrics.items():
        rows[m] = vals
    for j, a in enumerate("xyz"):
        rows[f"{a}f_m"] = res.r_final_lvlh_m[:, j]
    for j, a in enumerate("xyz"):
        rows[f"v{a}f_mps"] = res.v_final_lvlh_mps[:, j]
    traj = res.trajectory if task.record.any() else None
    return task.name, rows, traj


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
        if manifest["digest"] != spec.digest():
            raise StudyFolderError(
                f"output folder {out} holds a different study ({manifest.get('study', {}).get('name')!r}, "
                f"digest {manifest.get('digest')}) than {spec.name!r} (digest {spec.digest()}); "
                "use another folder or remove it."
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
        "digest": spec.digest(),
        "study": json.loads(spec.canonical_json()),
        "inputs": spec.input_hashes(),
        "seed": spec.seed,
        "n_trials": spec.n_trials,
        "chunk_trials": spec.chunk_trials,
        "environment": store.environment(),
        "created_unix_s": time.time(),
        "chunks": {},
    }
    return manifest, plan(spec, spec.chunk_trials), {}


def run_study(spec: StudySpec, out: Path, executor, progress=None, notify=None) -> dict:
    """Run the study's missing chunks into `out`; returns the manifest.

    Holds the folder's lock throughout (a second run into the same folder is
    refused at once). `progress(trials_done, trials_total)` is called as chunks
    finish; `notify(message)` hears about chunks that failed verification and are re-run.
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
        store.write_manifest(out, manifest)
        total = spec.n_trials
        done = total - sum(t.trial_ids.size for t in missing)
        if progress:
            progress(done, total)
        for name, rows, traj in executor.map_unordered(run_chunk, missing):
            entry = {"trajectories": None}
            if traj is not None:
                rel = f"{store.TRAJECTORIES}/{name}.parquet"
                write_table(traj, out / rel)
                entry["trajectories"] = store.describe_file(out, rel, len(traj["trial"]))
            rel = f"{store.TRIALS}/{name}.parquet"
            write_table(rows, out / rel)
            ids = rows["trial_id"]
            entry["trials"] = store.describe_file(out, rel, ids.size, ids.min(), ids.max())
            manifest["chunks"][name] = entry
            store.write_manifest(out, manifest)  # the chunk counts as done from here on
            done += ids.size
            if progress:
                progress(done, total)
    return manifest


def stored_trial(out: Path, trial_id: int, con=None) -> tuple[dict, RunConfig]:
    """One trial's stored row and the configuration it ran with (`con`: a `store.connect` connection to reuse)."""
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
    st = manifest["study"]
    target = st.get("camera_target")
    recorded = (manifest.get("inputs") or {}).get("camera_target")
    if target is not None and recorded is not None:
        try:
            now = store.file_sha256(Path(target))
        except OSError as e:
            raise store.StoreError(f"the study's camera target {target} cannot be read ({e.strerror or e}); "
                                   "its trials cannot be re-run") from None
        if now != recorded:
            raise store.StoreError(f"the study's camera target {target} changed since the study ran (its content hash "
                                   "differs); restore it to re-run the study's trials")
    cfg = RunConfig(profile=row["profile"], arch=row["arch"], sensor=row["sensor"], filter=row["filter"],
                    dt_s=st.get("dt_s"), max_time_s=st.get("max_time_s"), approach=row["approach"],
                    camera_target=st.get("camera_target"))
    return row, cfg


def rerun_trial(out: Path, trial_id: int) -> tuple[dict, dict]:
    """Re-run one stored trial alone from its row; returns (stored row, fresh row)."""
    stored, cfg = stored_trial(out, trial_id)
    task = ChunkTask("rerun", cfg, int(stored["seed"]), np.array([trial_id]), np.array([stored["ic_index"]]),
                     np.array([[stored["x0_cm"], stored["y0_cm"], stored["z0_cm"]]]), np.array([False]))
    _, rows, _ = run_chunk(task)
    fresh = {k: (v[0].item() if hasattr(v[0], "item") else v[0]) for k, v in rows.items()}
    return stored, fresh
