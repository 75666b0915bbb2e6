"""The results store cannot be fooled: verified chunks only, a sealed manifest, input contents in the
digest, our own temporary files only, one process per folder, and any folder name."""

import fcntl
import json
import os
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from proxops.cli import app
from proxops.study import executors, runner, store
from proxops.study.spec import SpecError, from_dict, load
from toml_helpers import to_toml

cli = CliRunner()

SMALL = {
    "name": "store", "seed": 5, "archs": ["deliberative"],
    "grid": {"approach_cm": [254.0], "lateral_cm": [0.0, 127.0], "cross_cm": [94.0]},
    "sensors": [{"sensor": "exact", "trials": 4}], "max_time_s": 300.0, "chunk_trials": 3,
    "trajectory_ics_cm": [[254.0, 0.0, 94.0]], "trajectories_per_cell": 1,
}


def _run(out, spec=None, notes=None):
    return runner.run_study(spec or from_dict(SMALL), out, executors.InlineExecutor(), notify=None if notes is None else notes.append)


def _ids(out):
    return sorted(r["trial_id"] for r in store.read_trials(out).to_pylist())


@pytest.mark.slow
@pytest.mark.parametrize("damage", ["truncate", "empty", "garbage"])
def test_a_damaged_chunk_is_rerun_and_never_read(tmp_path, damage):
    out = tmp_path / "s"
    _run(out)
    victim = sorted((out / "trials").glob("*.parquet"))[1]
    data = victim.read_bytes()
    victim.write_bytes({"truncate": data[: len(data) // 2], "empty": b"", "garbage": os.urandom(len(data))}[damage])
    assert victim.stem not in store.completed_chunks(out)
    assert _ids(out) == sorted(set(range(8)) - set(range(3, 6)))  # queries skip it: no crash, no bad rows
    notes = []
    _run(out, notes=notes)
    assert any(victim.stem in n and "re-running" in n for n in notes)
    assert _ids(out) == list(range(8))
    res = cli.invoke(app, ["report", str(out)])
    assert res.exit_code == 0, res.output


def test_a_damaged_trajectory_chunk_is_rerun(tmp_path):
    out = tmp_path / "s"
    _run(out)
    traj = next((out / "trajectories").glob("*.parquet"))
    traj.write_bytes(b"not parquet")
    _, missing, bad = runner.prepare(from_dict(SMALL), out)
    assert [t.name for t in missing] == [traj.stem] and traj.stem in bad
    _run(out)
    assert store.completed_chunks(out) == {t.name for t in runner.plan(from_dict(SMALL))}


@pytest.mark.slow
def test_foreign_and_copied_files_are_ignored(tmp_path):
    out = tmp_path / "s"
    _run(out)
    first = sorted((out / "trials").glob("*.parquet"))[0]
    shutil.copy(first, out / "trials" / "chunk-000000100-000000102.parquet")  # a copy under another name
    shutil.copy(first, out / "trials" / "mine.parquet")
    assert _ids(out) == list(range(8))  # 8 trials, no duplicates pooled in
    res = cli.invoke(app, ["report", str(out)])
    assert res.exit_code == 0, res.output
    assert json.loads((out / "report.json").read_text())["n_trials"] == 8


@pytest.mark.parametrize("edit", ["chunk_trials", "seed", "garbage", "incomplete", "stray_chunk"])
def test_an_edited_manifest_is_refused_with_exit_2(tmp_path, edit):
    out = tmp_path / "s"
    _run(out)
    path = out / store.MANIFEST
    m = json.loads(path.read_text())
    if edit == "garbage":
        path.write_text("{ not json")
    elif edit == "incomplete":
        path.write_text(json.dumps({"digest": m["digest"]}))
    elif edit == "stray_chunk":
        m["chunks"]["chunk-000000900-000000901"] = m["chunks"][sorted(m["chunks"])[0]]
        store.write_manifest(out, m)  # resealed: still not this study's chunks
    else:
        m[edit] = m[edit] + 1
        path.write_text(json.dumps(m))
    spec_file = tmp_path / "s.toml"
    spec_file.write_text(to_toml(SMALL))
    before = sorted(p.name for p in (out / "trials").iterdir())
    res = cli.invoke(app, ["study", str(spec_file), "--out", str(out), "--workers", "1", "--no-report"])
    assert res.exit_code == 2, res.output
    assert "manifest" in res.output and str(out) in res.output.replace("\n", "")
    assert sorted(p.name for p in (out / "trials").iterdir()) == before  # nothing written
    if edit != "stray_chunk":
        assert cli.invoke(app, ["report", str(out)]).exit_code == 2
        assert cli.invoke(app, ["rerun", str(out), "--trial", "1"]).exit_code == 2


def test_the_digest_holds_the_camera_target_content_and_relative_paths_follow_the_study_file(tmp_path):
    src = Path(__file__).parents[1] / "src" / "proxops" / "data" / "target_default.json"
    (tmp_path / "models").mkdir()
    target = tmp_path / "models" / "t.json"
    target.write_text(src.read_text())
    study = dict(SMALL, camera_target="models/t.json")
    f = tmp_path / "study.toml"
    f.write_text(to_toml(study))
    elsewhere = tmp_path / "cwd"
    elsewhere.mkdir()
    old = os.getcwd()
    os.chdir(elsewhere)  # a relative target is the study file's, not the working folder's
    try:
        spec = load(f)
    finally:
        os.chdir(old)
    assert Path(spec.camera_target) == target.resolve()
    d1 = spec.digest()
    model = json.loads(target.read_text())
    model["markers"][0]["diameter_m"] *= 1.01
    target.write_text(json.dumps(model))
    assert load(f).digest() != d1  # same path, new content: a different study


def test_resume_deletes_only_its_own_temporary_files(tmp_path):
    out = tmp_path / "s"
    _run(out)
    mine = out / "notes.tmp"
    mine.write_text("the user's own file")
    theirs = out / "trials" / "draft.tmp"
    theirs.write_text("another program's file")
    ours = out / "trials" / ".chunk-000000003-000000005.parquet.4242.tmp"
    ours.write_bytes(b"torn")
    _run(out)
    assert mine.read_text() == "the user's own file" and theirs.exists()
    assert not ours.exists()


def test_a_second_run_into_a_locked_folder_exits_2_naming_the_holder(tmp_path):
    out = tmp_path / "s"
    _run(out)
    fd = os.open(out / store.LOCK, os.O_RDWR)
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    os.pwrite(fd, b"424242", 0)
    try:
        spec_file = tmp_path / "s.toml"
        spec_file.write_text(to_toml(SMALL))
        res = cli.invoke(app, ["study", str(spec_file), "--out", str(out), "--workers", "1", "--no-report"])
        assert res.exit_code == 2, res.output
        text = res.output.replace("\n", "")
        assert "424242" in text and str(out) in text
        with pytest.raises(store.StoreError, match="424242"):
            _run(out)
    finally:
        os.close(fd)
    _run(out)  # released: runs (nothing left to do)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["it's", "run [1]", "with space", "données-é", "a*b?c"])
def test_any_folder_name_works_for_study_report_rerun_and_view(tmp_path, name):
    out = tmp_path / name / "s"
    spec_file = tmp_path / "s.toml"
    spec_file.write_text(to_toml(SMALL))
    res = cli.invoke(app, ["study", str(spec_file), "--out", str(out), "--workers", "1"])
    assert res.exit_code == 0, res.output
    assert json.loads((out / "report.json").read_text())["n_trials"] == 8
    res = cli.invoke(app, ["rerun", str(out), "--trial", "4"])
    assert res.exit_code == 0 and "identical" in res.output, res.output
    from proxops.viewer.track import from_study

    assert from_study(out, 3).outcome == "docked"  # the stored trajectory of (254, 0, 94)


def test_a_study_file_folder_with_only_our_lock_is_usable(tmp_path):
    out = tmp_path / "s"
    out.mkdir()
    (out / store.LOCK).write_text("")  # a run that died before writing its manifest
    _run(out)
    assert _ids(out) == list(range(8))
    (tmp_path / "t").mkdir()
    (tmp_path / "t" / "x.txt").write_text("not a study")
    with pytest.raises(SpecError, match="not empty"):
        _run(tmp_path / "t")


@pytest.mark.parametrize("edit", [
    "swap_entry", "null_trials", "empty_trials", "outside_file", "no_hash", "chunks_list", "manifest_null", "manifest_number",
])
def test_chunk_entries_cannot_be_forged_or_broken(tmp_path, edit):
    out = tmp_path / "s"
    _run(out)
    path = out / store.MANIFEST
    m = json.loads(path.read_text())
    names = sorted(m["chunks"])
    c = m["chunks"]
    if edit == "swap_entry":
        c[names[2]]["trials"] = c[names[0]]["trials"]
    elif edit == "null_trials":
        c[names[1]]["trials"] = None
    elif edit == "empty_trials":
        c[names[1]]["trials"] = {}
    elif edit == "outside_file":
        c[names[1]]["trials"]["file"] = "../elsewhere/trials/x.parquet"
    elif edit == "no_hash":
        del c[names[1]]["trials"]["sha256"]
    elif edit == "chunks_list":
        m["chunks"] = []
    if edit == "manifest_null":
        text = "null"
    elif edit == "manifest_number":
        text = "5"
    else:
        text = json.dumps(m)
    path.write_text(text)
    spec_file = tmp_path / "s.toml"
    spec_file.write_text(to_toml(SMALL))
    for args in (["study", str(spec_file), "--out", str(out), "--workers", "1", "--no-report"], ["report", str(out)],
                 ["rerun", str(out), "--trial", "1"]):
        res = cli.invoke(app, args)
        assert res.exit_code == 2, (args, res.output, res.exception)
        assert "manifest" in res.output


def test_resealing_a_forged_entry_still_fails_verification(tmp_path):
    out = tmp_path / "s"
    _run(out)
    m = json.loads((out / store.MANIFEST).read_text())
    names = sorted(m["chunks"])
    m["chunks"][names[2]]["trials"] = m["chunks"][names[0]]["trials"]  # another chunk's file, resealed
    store.write_manifest(out, m)
    with pytest.raises(store.StoreError, match="malformed"):
        store.read_manifest(out)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["gs:", "s3:", "file:"])
def test_folder_names_that_look_like_uris_are_local_folders(tmp_path, name, monkeypatch):
    monkeypatch.chdir(tmp_path)
    spec_file = tmp_path / "s.toml"
    spec_file.write_text(to_toml(SMALL))
    res = cli.invoke(app, ["study", str(spec_file), "--out", name, "--workers", "1"])
    assert res.exit_code == 0, res.output
    res = cli.invoke(app, ["rerun", name, "--trial", "2"])
    assert res.exit_code == 0 and "identical" in res.output, res.output


def test_duplicate_grid_values_are_refused():
    with pytest.raises(SpecError, match="more than once"):
        from_dict({**SMALL, "grid": {"approach_cm": [254.0, 254.0], "lateral_cm": [0.0], "cross_cm": [94.0]}})
    with pytest.raises(SpecError, match="more than once"):
        from_dict({**SMALL, "grid": {"approach_cm": [254.0], "lateral_cm": [0.0, -0.0], "cross_cm": [94.0]}})


def test_too_many_chunks_are_refused():
    with pytest.raises(SpecError, match="chunks"):
        from_dict({**SMALL, "sensors": [{"sensor": "exact", "trials": 10_000_000}], "chunk_trials": 1})


def test_rerun_refuses_a_changed_camera_target(tmp_path):
    src = Path(__file__).parents[1] / "src" / "proxops" / "data" / "target_default.json"
    target = tmp_path / "t.json"
    target.write_text(src.read_text())
    out = tmp_path / "s"
    _run(out, from_dict({**SMALL, "camera_target": str(target)}))  # exact sensor: the target is only recorded
    assert cli.invoke(app, ["rerun", str(out), "--trial", "1"]).exit_code == 0
    model = json.loads(target.read_text())
    model["markers"][0]["diameter_m"] *= 1.01
    target.write_text(json.dumps(model))
    res = cli.invoke(app, ["rerun", str(out), "--trial", "1"])
    assert res.exit_code == 2 and "changed" in res.output, res.output


class _StopAfter(executors.InlineExecutor):
    """Runs `k` chunks, then stops as a crash or Ctrl-C would stop the driver."""

    def __init__(self, k):
        self.k = k

    def map_unordered(self, fn, tasks):
        for i, t in enumerate(tasks):
            if i == self.k:
                raise KeyboardInterrupt
            yield fn(t)


def test_chunk_bookkeeping_appends_to_a_journal_instead_of_rewriting_the_manifest(tmp_path, monkeypatch):
    written = []
    real = store.write_json_atomic
    monkeypatch.setattr(store, "write_json_atomic", lambda path, obj: (written.append(Path(path).name), real(path, obj)))
    spec = from_dict({**SMALL, "chunk_trials": 1})  # 8 chunks
    out = tmp_path / "s"
    runner.run_study(spec, out, executors.InlineExecutor())
    assert written.count(store.MANIFEST) == 2  # once at the start, once compacted at the end: never per chunk
    assert not (out / store.JOURNAL).exists()
    assert len(store.read_manifest(out)["chunks"]) == 8 and _ids(out) == list(range(8))


@pytest.mark.slow
def test_an_interrupted_journal_is_read_and_a_resumed_study_ends_identical(tmp_path):
    spec = from_dict({**SMALL, "chunk_trials": 1})
    clean, broken = tmp_path / "clean", tmp_path / "broken"
    runner.run_study(spec, clean, executors.InlineExecutor())
    with pytest.raises(KeyboardInterrupt):
        runner.run_study(spec, broken, _StopAfter(3))
    journal = broken / store.JOURNAL
    assert len(journal.read_bytes().splitlines()) == 3
    assert len(store.completed_chunks(broken)) == 3  # readers see the manifest and its journal as one
    assert len(_ids(broken)) == 3
    line = journal.read_bytes().splitlines()[0]
    with open(journal, "ab") as f:  # an append cut short by a crash: ignored, its chunk runs again
        f.write(line[: len(line) // 2])
    assert len(store.completed_chunks(broken)) == 3
    runner.run_study(spec, broken, executors.InlineExecutor())
    assert not journal.exists()
    a, b = store.read_manifest(clean), store.read_manifest(broken)
    assert a["chunks"] == b["chunks"]
    assert store.read_trials(clean) == store.read_trials(broken)


def test_a_damaged_journal_line_is_refused_with_exit_2(tmp_path):
    spec = from_dict({**SMALL, "chunk_trials": 1})
    out = tmp_path / "s"
    with pytest.raises(KeyboardInterrupt):
        runner.run_study(spec, out, _StopAfter(2))
    journal = out / store.JOURNAL
    lines = journal.read_bytes().splitlines(keepends=True)
    journal.write_bytes(lines[0].replace(b'"rows": 1', b'"rows": 2') + lines[1])
    res = cli.invoke(app, ["report", str(out)])
    assert res.exit_code == 2 and "journal" in res.output and "line 1" in res.output, res.output


@pytest.mark.slow
def test_a_resealed_forged_manifest_cannot_put_markup_into_the_report(tmp_path):
    out = tmp_path / "s"
    _run(out)
    m = json.loads((out / store.MANIFEST).read_text())
    script = "<script>alert(1)</script>"
    m["digest"] = script  # the seal is unkeyed: whoever can write the folder can recompute it
    m["n_trials"] = script
    m["study"]["name"] = "forged " + script
    m["environment"]["cpu"] = script
    store.write_manifest(out, m)
    res = cli.invoke(app, ["report", str(out)])
    assert res.exit_code == 0, res.output
    page = (out / "report.html").read_text()
    assert "<script" not in page
    assert page.count("&lt;script&gt;alert(1)&lt;/script&gt;") >= 4
