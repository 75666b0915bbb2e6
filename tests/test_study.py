"""Studies: chunk/worker invariance (process pool and Dask), crash safety, bad files, the report."""

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from proxops.cli import app
from proxops.paper_data import TABLE_I
from proxops.study import executors, runner, store
from proxops.study.spec import SpecError, builtin, from_dict, load
from toml_helpers import to_toml

runner_cli = CliRunner()

SMALL = {
    "name": "small",
    "seed": 11,
    "archs": ["deliberative", "reactive"],
    "grid": {"approach_cm": [254.0], "lateral_cm": [0.0, 127.0], "cross_cm": [94.0]},
    "sensors": [{"sensor": "exact", "trials": 3}, {"sensor": "laser", "filter": "kalman", "trials": 4}],
    "max_time_s": 400.0,
    "chunk_trials": 5,
}


def rows_of(out: Path) -> list[dict]:
    t = store.read_trials(out).to_pylist()
    return sorted(t, key=lambda r: r["trial_id"])


def content_hash(out: Path) -> str:
    return hashlib.sha256(json.dumps(rows_of(out), sort_keys=True, default=str).encode()).hexdigest()


@pytest.mark.slow
def test_chunk_size_and_executor_invariance(tmp_path):
    spec = from_dict(SMALL)
    runner.run_study(spec, tmp_path / "a", executors.InlineExecutor())
    runner.run_study(spec.model_copy(update={"chunk_trials": 2}), tmp_path / "b", executors.InlineExecutor())
    pool = executors.ProcessExecutor(2)
    try:
        runner.run_study(spec.model_copy(update={"chunk_trials": 3}), tmp_path / "c", pool)
    finally:
        pool.close()
    ref = rows_of(tmp_path / "a")
    assert len(ref) == spec.n_trials == 28
    assert rows_of(tmp_path / "b") == ref
    assert rows_of(tmp_path / "c") == ref
    assert len(store.completed_chunks(tmp_path / "b")) > len(store.completed_chunks(tmp_path / "a"))


class _OrderSpy(executors.InlineExecutor):
    """The inline executor, noting the order it is handed chunks in."""

    def __init__(self):
        self.order = []

    def map_unordered(self, fn, tasks):
        for t in tasks:
            self.order.append(t.name)
            yield fn(t)


def test_chunks_start_longest_first(tmp_path):
    spec = from_dict({**SMALL, "grid": {"approach_cm": [254.0, 1270.0], "lateral_cm": [0.0], "cross_cm": [94.0]},
                      "sensors": [{"sensor": "exact", "trials": 2}], "chunk_trials": 2})
    tasks = {t.name: t for t in runner.plan(spec)}
    spy = _OrderSpy()
    runner.run_study(spec, tmp_path / "s", spy)
    order = [(tasks[n].cfg.arch, round(float(tasks[n].r0_m[0, 0]), 2)) for n in spy.order]
    # the reactive controller acts at every step: its chunks first, each arch's far initial condition first
    assert order == [("reactive", 12.7), ("reactive", 2.54), ("deliberative", 12.7), ("deliberative", 2.54)]
    camera = runner.plan(from_dict({**SMALL, "sensors": [{"sensor": "camera-centroids", "trials": 1}], "chunk_trials": 1}))
    assert min(map(runner.expected_work, camera)) > max(map(runner.expected_work, tasks.values()))
    assert len(rows_of(tmp_path / "s")) == spec.n_trials


@pytest.mark.slow
def test_dask_local_cluster_matches_process_pool(tmp_path):
    from distributed import LocalCluster

    spec = from_dict(SMALL)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None) as cluster:
        ex = executors.DaskExecutor(cluster=cluster)
        try:
            runner.run_study(spec, tmp_path / "dask", ex)
        finally:
            ex.close()
    runner.run_study(spec, tmp_path / "local", executors.InlineExecutor())
    assert rows_of(tmp_path / "dask") == rows_of(tmp_path / "local")


def test_resume_runs_only_missing_chunks(tmp_path):
    spec = from_dict(SMALL)
    out = tmp_path / "s"
    runner.run_study(spec, out, executors.InlineExecutor())
    first = sorted((out / "trials").iterdir())
    victim = first[1]
    victim.unlink()
    _, missing, bad = runner.prepare(spec, out)
    assert [t.name + ".parquet" for t in missing] == [victim.name]
    assert list(bad) == [victim.name[: -len(".parquet")]] and "missing" in bad[victim.stem]
    runner.run_study(spec, out, executors.InlineExecutor())
    assert len(rows_of(out)) == spec.n_trials


@pytest.mark.slow
def test_sigkill_mid_study_then_resume_loses_nothing(tmp_path):
    study = dict(SMALL, name="crash", chunk_trials=1)
    study["sensors"] = [{"sensor": "laser", "filter": "kalman", "trials": 10}]
    toml = tmp_path / "crash.toml"
    toml.write_text(to_toml(study))
    killed, clean = tmp_path / "killed", tmp_path / "clean"
    cmd = [sys.executable, "-m", "proxops", "study", str(toml), "--out", str(killed), "--workers", "1", "--no-report"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and len(store.completed_chunks(killed)) < 3:
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    n_before = len(store.completed_chunks(killed))
    assert 3 <= n_before < 40, "the kill must land mid-study"
    # a torn temp file, as a crash inside a write leaves: never read, removed on resume
    torn = killed / "trials" / ".chunk-000000999-000000999.parquet.12345.tmp"
    torn.write_bytes(b"PAR1 torn")
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    assert not torn.exists()
    subprocess.run([sys.executable, "-m", "proxops", "study", str(toml), "--out", str(clean), "--workers", "1", "--no-report"], check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    assert len(rows_of(killed)) == 40
    assert len({r["trial_id"] for r in rows_of(killed)}) == 40
    assert content_hash(killed) == content_hash(clean)


def test_toml_round_trip(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(to_toml(SMALL))
    assert load(p) == from_dict(SMALL)


BAD = [
    ({"bogus": 1}, "bogus"),
    ({"seed": "abc"}, "seed"),
    ({"sensors": [{"sensor": "exact", "trials": -5}]}, "sensors.0.trials"),
    ({"grid": {"approach_cm": [], "lateral_cm": [0.0], "cross_cm": [0.0]}}, "grid.approach_cm"),
    ({"archs": ["teleport"]}, "archs"),
    ({"sensors": [{"sensor": "exact", "trials": 3, "colour": "red"}]}, "sensors.0.colour"),
    ({"camera_target": "/no/such/target.json"}, "camera_target"),
    ({"sweep": {"no_such_parameter": [1.0, 2.0]}}, "sweep.no_such_parameter"),
    ({"sweep": {"laser_rel_error": [0.1, 3.0]}}, "sweep.laser_rel_error"),
    ({"sweep": {"laser_rel_error": []}}, "sweep.laser_rel_error"),
    ({"sweep": {"a": [0.9]}}, "sweep.a"),  # the reactive controller's, which the deliberative one lacks
    ({"sweep": {"laser_rel_error": [0.1]}, "model": {"laser_rel_error": 0.1}}, "sweep.laser_rel_error"),
]


@pytest.mark.parametrize("change,field", BAD)
def test_bad_study_file_exits_2_naming_field(tmp_path, change, field):
    p = tmp_path / "bad.toml"
    p.write_text(to_toml({**SMALL, **change}))
    out = tmp_path / "out"
    res = runner_cli.invoke(app, ["study", str(p), "--out", str(out)])
    assert res.exit_code == 2, res.output
    assert field in res.output and "bad.toml" in res.output
    assert not out.exists()


def test_unreadable_and_invalid_toml(tmp_path):
    out = tmp_path / "out"
    p = tmp_path / "broken.toml"
    p.write_text("name = [unclosed\n")
    res = runner_cli.invoke(app, ["study", str(p), "--out", str(out)])
    assert res.exit_code == 2 and "not valid TOML" in res.output
    q = tmp_path / "locked.toml"
    q.write_text(to_toml(SMALL))
    q.chmod(0)
    if os.access(q, os.R_OK):  # root reads anything: use a folder in its place instead
        q.chmod(0o644)
        q = tmp_path / "adir.toml"
        q.mkdir()
    res = runner_cli.invoke(app, ["study", str(q), "--out", str(out)])
    assert res.exit_code == 2 and "cannot read" in res.output
    res = runner_cli.invoke(app, ["study", "no-such-study", "--out", str(out)])
    assert res.exit_code == 2 and "unknown study" in res.output
    assert not out.exists()


def test_folder_with_a_different_study_is_refused(tmp_path):
    out = tmp_path / "out"
    runner.run_study(from_dict(SMALL), out, executors.InlineExecutor())
    before = sorted(p.name for p in (out / "trials").iterdir())
    p = tmp_path / "other.toml"
    p.write_text(to_toml({**SMALL, "seed": 12}))
    res = runner_cli.invoke(app, ["study", str(p), "--out", str(out)])
    assert res.exit_code == 2 and "different study" in res.output
    assert sorted(p.name for p in (out / "trials").iterdir()) == before
    with pytest.raises(SpecError):
        runner.prepare(from_dict({**SMALL, "seed": 12}), out)


def test_builtin_studies():
    paper = builtin("paper")
    assert paper.n_trials == 16_200 and paper.profiles == ["physical"]
    vbar = builtin("paper-vbar")
    ics = vbar.initial_conditions_cm()
    assert set(ics[:, 1]) == {254.0, 762.0, 1270.0} and set(ics[:, 0]) == {0.0, 127.0, -127.0}


def test_rerun_matches_stored_row(tmp_path):
    out = tmp_path / "r"
    runner.run_study(from_dict(SMALL), out, executors.InlineExecutor())
    res = runner_cli.invoke(app, ["rerun", str(out), "--trial", "17"])
    assert res.exit_code == 0, res.output
    assert "identical" in res.output
    res = runner_cli.invoke(app, ["rerun", str(out), "--trial", "9999"])
    assert res.exit_code == 2


@pytest.mark.slow
def test_report_paper_profile_table_i(tmp_path):
    # The paper profile on the Table I initial conditions: the report must show Table I
    # within the core tolerances (0.15 s, 0.015 cm/s beyond the printed digit).
    study = {
        "name": "table-i",
        "profiles": ["paper"],
        "archs": ["deliberative", "reactive"],
        "grid": {"approach_cm": [254.0, 762.0, 1270.0], "lateral_cm": [0.0, 127.0], "cross_cm": [0.0, 94.0]},
        "sensors": [{"sensor": "exact", "trials": 100}],
        "chunk_trials": 1200,
    }
    p = tmp_path / "t1.toml"
    p.write_text(to_toml(study))
    out = tmp_path / "rep"
    res = runner_cli.invoke(app, ["study", str(p), "--out", str(out), "--workers", "1"])
    assert res.exit_code == 0, res.output
    rep = json.loads((out / "report.json").read_text())
    assert rep["complete"] and rep["outcomes"] == {"docked": 2400}
    t1 = rep["tables"]["paper"]["table_I"]
    assert len(t1) == 6
    for (x, y, z), (dt, df, rt, rf) in TABLE_I.items():
        row = t1[f"{x:g},{y:g},{z:g}"]
        for key, pub in (("deliberative_time_s", dt), ("reactive_time_s", rt)):
            assert row[key]["paper"] == pub and abs(row[key]["value"] - pub) <= 0.15
        for key, pub in (("deliberative_fuel_l1_cm_s", df), ("reactive_fuel_l1_cm_s", rf)):
            assert pub - 0.005 <= row[key]["value"] <= pub + 0.015
            assert row[key]["diff"] == pytest.approx(row[key]["value"] - pub)
    html = (out / "report.html").read_text()
    assert "Table I" in html and "data:image/png;base64," in html
    assert "http://" not in html and "https://" not in html  # self-contained
    assert f"{t1['254,0,0']['deliberative_time_s']['value']:.2f}" in html
    cells = rep["cells"]
    assert all(c["capture_rate"] == 1.0 for c in cells) and len(cells) == 24


@pytest.mark.slow
def test_a_worker_running_a_chunk_imports_neither_the_spec_nor_the_store():
    # a pool worker unpickles a ChunkTask and runs it: pydantic (the spec) and pyarrow/DuckDB (the store) are the
    # driver's alone, and cost every worker a quarter of a second of start-up
    script = """
import pickle, sys
from proxops.study import runner
from proxops.study.spec import builtin
blob = pickle.dumps(runner.plan(builtin("quick"))[0])
import subprocess
code = "import pickle, sys; t = pickle.loads(sys.stdin.buffer.read()); from proxops.study.chunk import run_chunk; "
code += "name, rows, _ = run_chunk(t); "
code += "print(name, len(rows['trial_id']), sorted(m for m in ('pydantic', 'pyarrow', 'duckdb', 'proxops.study.spec', "
code += "'proxops.study.store') if m in sys.modules))"
print(subprocess.run([sys.executable, "-c", code], input=blob, capture_output=True, check=True).stdout.decode())
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True).stdout.split()
    assert out[1] == "7" and out[2:] == ["[]"], out


SWEPT = {**SMALL, "archs": ["deliberative"], "sensors": [{"sensor": "laser", "trials": 3}],
         "sweep": {"laser_rel_error": [0.0, 0.2], "approach_speed_mps": [0.01, 0.02]}}


@pytest.mark.slow
def test_a_sweep_is_one_cell_per_value_on_common_random_numbers(tmp_path):
    """Each combination of swept values is a cell of its own whose trials are those of a study that sets the values
    (the same draws, the same results); report.json's cells carry their swept values and the report plots them."""
    spec = from_dict(SWEPT)
    assert spec.n_trials == 4 * 2 * 3
    out = tmp_path / "swept"
    runner.run_study(spec, out, executors.InlineExecutor())
    rows = rows_of(out)
    labels = list(dict.fromkeys(r["label"] for r in rows))
    assert labels == [f"deliberative approach_speed_mps={b} laser_rel_error={a}" for b in ("0.01", "0.02") for a in ("0", "0.2")]
    one = {**SWEPT, "sweep": {}, "model": {"laser_rel_error": 0.2},
           "archs": [{"name": "deliberative", "params": {"approach_speed_mps": 0.01}}]}
    alone = tmp_path / "alone"
    runner.run_study(from_dict(one), alone, executors.InlineExecutor())
    keep = ("draw_id", "outcome_name", "time_s", "fuel_l1_mps", "n_burns", "miss_l2_m")
    mine = [{k: r[k] for k in keep} for r in rows if r["label"] == labels[1]]
    assert mine == [{k: r[k] for k in keep} for r in rows_of(alone)]
    assert len({r["fuel_l1_mps"] for r in rows if r["draw_id"] == rows[0]["draw_id"]}) == 4  # the values matter
    from proxops.report.build import build_report

    build_report(out, workers=1)
    rep = json.loads((out / "report.json").read_text())
    got = {c["label"]: c["sweep"] for c in rep["cells"]}
    assert got[labels[1]] == {"laser_rel_error": 0.2, "approach_speed_mps": 0.01}
    names = sorted(e["name"] for e in rep["sweep"])
    assert names == ["approach_speed_mps", "laser_rel_error"]
    entry = next(e for e in rep["sweep"] if e["name"] == "laser_rel_error")
    assert [p["value"] for p in entry["series"]["deliberative approach_speed_mps=0.01"]] == [0.0, 0.2]
    assert any("against each swept value" in t for t in rep["figures"]["physical"])
    manifest = store.read_manifest(out)
    assert manifest["model"]["physical"]["archs"][labels[1]]["model"]["laser_rel_error"] == 0.2


def test_a_truth_model_sweep_shares_the_model_table_and_runs_cw_without_it():
    drag = {"atmosphere_density_kg_per_m3": 2.4e-11, "chaser_ballistic_m2_per_kg": 0.015}
    base = {**SMALL, "archs": ["deliberative"], "sensors": [{"sensor": "exact", "trials": 1}], "model": drag}
    cells = {c.key: c.model for c in from_dict({**base, "sweep": {"truth_model": ["cw", "j2"]}}).arch_cells()}
    assert cells == {"deliberative truth_model=cw": {"truth_model": "cw"},
                     "deliberative truth_model=j2": {**drag, "truth_model": "j2"}}
    with pytest.raises(SpecError, match="atmosphere_density_kg_per_m3 is set but truth_model is cw"):
        from_dict(base)  # without the sweep the drag settings would do nothing: refused as before


def test_a_study_without_a_sweep_keeps_its_digest():
    assert "sweep" not in json.loads(from_dict(SMALL).canonical_json())
    assert from_dict(SMALL).digest() == from_dict({**SMALL, "sweep": {}}).digest()


@pytest.mark.slow
def test_the_trials_table_has_the_propellant_of_each_trials_delta_v(tmp_path):
    """The study's `[model]` sets the propellant's settings; propellant_kg is the rocket equation of fuel_l1_mps."""
    spec = from_dict({**SMALL, "archs": ["deliberative"], "sensors": [{"sensor": "laser", "filter": "kalman", "trials": 3}],
                      "model": {"isp_s": 150.0, "chaser_mass_kg": 8.0}})
    runner.run_study(spec, tmp_path / "s", executors.InlineExecutor())
    rows = rows_of(tmp_path / "s")
    dv = np.array([r["fuel_l1_mps"] for r in rows])
    assert dv.min() > 0.0
    np.testing.assert_allclose([r["propellant_kg"] for r in rows], 8.0 * (1.0 - np.exp(-dv / (150.0 * 9.80665))),
                               rtol=1e-9)
