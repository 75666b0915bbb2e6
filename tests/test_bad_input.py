"""Bad input exits 2 with one paragraph naming the option or field, before any work, writing nothing."""

import errno
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from proxops.cli import app
from toml_helpers import to_toml

cli = CliRunner()

BASE = {
    "name": "bad", "archs": ["deliberative"],
    "grid": {"approach_cm": [254.0], "lateral_cm": [0.0], "cross_cm": [94.0]},
    "sensors": [{"sensor": "exact", "trials": 2}],
}


def _one_paragraph(output: str) -> None:
    assert "Traceback" not in output
    assert output.strip()


@pytest.mark.parametrize("args,names", [
    (["--dt", "1e-6", "--max-time", "1000"], "steps"),
    (["--dt", "11"], "must lie in"),  # the same limits as dt_s in a study file
    (["--dt", "1e-300", "--max-time", "1e-300"], "must lie in"),
    (["--max-time", "1e12"], "steps"),
    (["--ic", "5,0,0"], "keep-out"),
    (["--ic", "1e300,0,0"], "--ic"),
    (["--seed", str(2**63)], "--seed"),
    (["--trials", "100000000000"], "--trials"),
    (["--trials", "5000000"], "GiB"),  # recorded: every step of five million trials cannot fit in memory
    (["--set", "isp_s=-300"], "isp_s"),
    (["--set", "chaser_mass_kg=0"], "chaser_mass_kg"),
    (["--sensor", "lidar", "--set", "lidar_bearing_sigma_rad=-1e-4"], "lidar_bearing_sigma_rad"),
    (["--sensor", "lidar", "--set", "lidar_max_range_m=0"], "lidar_max_range_m"),
    (["--sensor", "lidar+laser", "--set", "lidar_handover_range_m=4000"], "lidar_handover_range_m"),
])
def test_run_refuses_impossible_values_at_once(tmp_path, args, names):
    t0 = time.monotonic()
    res = cli.invoke(app, ["run", *args, "--trajectory", str(tmp_path / "t.parquet")])
    assert res.exit_code == 2, res.output
    assert names in res.output
    _one_paragraph(res.output)
    assert time.monotonic() - t0 < 10  # before any simulation
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("where", ["missing", "folder"])
def test_output_files_are_checked_before_the_work(tmp_path, where):
    target = tmp_path / "nope" / "t.parquet" if where == "missing" else tmp_path / "t.parquet"
    if where == "folder":
        target.mkdir()
    t0 = time.monotonic()
    res = cli.invoke(app, ["run", "--trials", "20000", "--trajectory", str(target)])  # would take a while to simulate
    assert res.exit_code == 2 and "--trajectory" in res.output, res.output
    assert time.monotonic() - t0 < 10
    assert not any(p.name.endswith(".tmp") for p in tmp_path.rglob("*"))
    res = cli.invoke(app, ["view", "--state-file", str(tmp_path / "nope" / "s.json")])
    assert res.exit_code == 2 and "--state-file" in res.output, res.output


def test_a_full_disk_is_a_clean_error_and_leaves_no_temporary_file(tmp_path, monkeypatch):
    import pyarrow.parquet as pq

    def full(table, where, **kw):
        Path(where).write_bytes(b"partial")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(pq, "write_table", full)
    res = cli.invoke(app, ["run", "--trajectory", str(tmp_path / "t.parquet")])
    assert res.exit_code == 2, res.output
    assert "No space left on device" in res.output and "--trajectory" in res.output
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("change,field", [
    ({"sensors": [{"sensor": "exact", "trials": True}]}, "trials"),
    ({"grid": {"approach_cm": [True], "lateral_cm": [0.0], "cross_cm": [94.0]}}, "approach_cm"),
    ({"seed": "7"}, "seed"),
    ({"archs": ["deliberative", "deliberative"]}, "archs"),
    ({"profiles": ["paper", "paper"]}, "profiles"),
    ({"sensors": [{"sensor": "exact", "trials": 2}, {"sensor": "exact", "trials": 3}]}, "sensors"),
    ({"trajectory_ics_cm": [[762.0, 0.0, 94.0]]}, "trajectory_ics_cm"),
    ({"trajectory_ics_cm": [[float("nan"), 0.0, 94.0]]}, "trajectory_ics_cm"),
    ({"approach": "vbar", "sensors": [{"sensor": "camera", "trials": 1}]}, "R-bar"),
    ({"seed": 2**63}, "seed"),
    ({"dt_s": 1e-6, "max_time_s": 1e6}, "steps"),
    ({"dt_s": 11.0}, "dt_s"),  # the same limits as --dt
    ({"dt_s": 1e-300, "max_time_s": 1e-300}, "dt_s"),
    ({"trajectories_per_cell": 10**15}, "trajectories_per_cell"),
    ({"grid": {"approach_cm": [5.0], "lateral_cm": [0.0], "cross_cm": [0.0]}}, "keep-out"),
    ({"grid": {"approach_cm": [1e300], "lateral_cm": [0.0], "cross_cm": [0.0]}}, "approach_cm"),
    ({"model": {"isp_s": -220.0}}, "isp_s"),
    ({"model": {"chaser_mass_kg": 0.0}}, "chaser_mass_kg"),
    ({"model": {"lidar_range_sigma_m": -0.01}}, "lidar_range_sigma_m"),
])
def test_bad_study_values_exit_2_naming_the_field_and_write_nothing(tmp_path, change, field):
    f = tmp_path / "bad.toml"
    f.write_text(to_toml({**BASE, **change}))
    out = tmp_path / "out"
    res = cli.invoke(app, ["study", str(f), "--out", str(out), "--workers", "1"])
    assert res.exit_code == 2, res.output
    text = " ".join(res.output.split())
    assert field in text and "bad.toml" in text, text
    _one_paragraph(res.output)
    assert not out.exists()


def test_non_utf8_study_file(tmp_path):
    f = tmp_path / "latin.toml"
    f.write_bytes(to_toml(BASE).replace('"bad"', '"caf\xe9"').encode("latin-1"))
    res = cli.invoke(app, ["study", str(f), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "latin.toml" in " ".join(res.output.split()), res.output
    _one_paragraph(res.output)


@pytest.mark.parametrize("command", [["snapshot"], ["camera-errors"], ["study", "quick"]])
def test_output_folders_that_are_files_are_refused(tmp_path, command):
    f = tmp_path / "afile"
    f.write_text("x")
    res = cli.invoke(app, [*command, "--out", str(f)])
    assert res.exit_code == 2 and "--out" in res.output, res.output
    assert f.read_text() == "x"


@pytest.mark.slow
@pytest.mark.parametrize("address", ["tcp://127.0.0.1:9", "not a url", "tcp://127.0.0.1:notaport"])
def test_an_unreachable_or_malformed_scheduler_exits_2_within_the_timeout(tmp_path, address, monkeypatch):
    from proxops.study import executors

    monkeypatch.setattr(executors, "CONNECT_TIMEOUT_S", 2.0)
    t0 = time.monotonic()
    res = cli.invoke(app, ["study", "quick", "--out", str(tmp_path / "o"), "--scheduler", address])
    assert res.exit_code == 2, res.output
    assert "--scheduler" in res.output and "Traceback" not in res.output
    assert time.monotonic() - t0 < 30


def test_a_malformed_scheduler_file_exits_2(tmp_path):
    f = tmp_path / "sched.json"
    f.write_text("{ not json")
    res = cli.invoke(app, ["study", "quick", "--out", str(tmp_path / "o"), "--scheduler-file", str(f)])
    assert res.exit_code == 2 and "--scheduler-file" in res.output, res.output


@pytest.mark.parametrize("content,words", [
    ("{ not json", "is not JSON"),
    ('{"foo": 1}', "names no scheduler address"),
    ('["tcp://127.0.0.1:8786"]', "names no scheduler address"),
    ('{"address": ""}', "names no scheduler address"),
])
@pytest.mark.parametrize("command", ["study", "tune"])
def test_a_bad_scheduler_file_says_what_is_wrong_with_it(tmp_path, content, words, command):
    f = tmp_path / "sched.json"
    f.write_text(content)
    out = tmp_path / "o"
    if command == "study":
        args = ["study", "quick", "--out", str(out)]
    else:
        study = tmp_path / "s.toml"
        study.write_text(to_toml({**BASE, "archs": ["reactive"], "grid": {**BASE["grid"], "lateral_cm": [0.0, 127.0]}}))
        args = ["tune", "reactive", "--study", str(study), "--out", str(out), "--budget", "4", "--pop-size", "4"]
    res = cli.invoke(app, [*args, "--scheduler-file", str(f)])
    text = " ".join(res.output.split())
    assert res.exit_code == 2, res.output
    assert "--scheduler-file" in text and words in text and "sched.json" in text, res.output
    assert "AssertionError" not in text and "Traceback" not in text
    assert not out.exists()


def test_viewer_host_and_port_are_checked(tmp_path):
    import socket

    res = cli.invoke(app, ["view", "--host", "no such host!", "--ic", "254,0,0"])
    assert res.exit_code == 2 and "--host" in res.output, res.output
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        taken = s.getsockname()[1]
        res = cli.invoke(app, ["view", "--port", str(taken)])
        assert res.exit_code == 2 and "in use" in res.output, res.output


def test_rerun_and_view_of_a_study_with_no_chunks_exit_2(tmp_path):
    from proxops.study import runner, store
    from proxops.study.spec import from_dict

    out = tmp_path / "s"
    out.mkdir()
    manifest, _, _ = runner.prepare(from_dict(BASE), out)
    store.write_manifest(out, manifest)  # started, nothing finished
    for args in (["rerun", str(out), "--trial", "0"], ["view", str(out), "--trial", "0"], ["report", str(out)]):
        res = cli.invoke(app, args)
        assert res.exit_code == 2 and "no completed chunks" in " ".join(res.output.replace("│", " ").split()), (args, res.output)


@pytest.mark.slow
def test_a_study_that_runs_out_of_disk_exits_2_and_keeps_its_chunks(tmp_path):
    import resource
    import subprocess
    import sys

    f = tmp_path / "s.toml"
    f.write_text(to_toml({**BASE, "sensors": [{"sensor": "exact", "trials": 40}], "chunk_trials": 4}))
    out = tmp_path / "out"

    def small_files():  # files over 8 KiB cannot be written (Python ignores SIGXFSZ: writes fail with EFBIG)
        resource.setrlimit(resource.RLIMIT_FSIZE, (8 * 1024, 8 * 1024))

    proc = subprocess.run([sys.executable, "-m", "proxops", "study", str(f), "--out", str(out), "--workers", "1"],
                          capture_output=True, text=True, preexec_fn=small_files, timeout=300)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr and "cannot write" in proc.stderr
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]


@pytest.mark.slow
def test_a_camera_sweep_too_sparse_to_fit_exits_2_and_writes_nothing(tmp_path):
    """With the markers in view at two ranges only, the covariance model cannot be fitted: exit 2, no folder."""
    pytest.importorskip("moderngl")
    out, fit = tmp_path / "errors", tmp_path / "fit.json"
    res = cli.invoke(app, ["camera-errors", "--out", str(out), "--fit", str(fit), "--draws", "1",
                           "--set", "camera_max_range_m=0.35"])
    assert res.exit_code == 2 and "--fit" in res.output and "need at least 4" in res.output, res.output
    _one_paragraph(res.output)
    assert not out.exists() and not fit.exists()
