"""No orphans: a study's pool workers and a report's figure workers die with their driver, and SIGTERM stops a study like Ctrl-C."""

import signal
import subprocess
import sys
import time

import psutil
import pytest

from proxops.study import store
from toml_helpers import to_toml

pytestmark = pytest.mark.slow

STUDY = {
    "name": "long", "seed": 3, "archs": ["reactive"], "max_time_s": 1500.0, "chunk_trials": 2,
    "grid": {"approach_cm": [1270.0], "lateral_cm": [127.0], "cross_cm": [94.0]},
    "sensors": [{"sensor": "laser", "filter": "kalman", "trials": 200}],
}


def _start(tmp_path):
    toml = tmp_path / "long.toml"
    toml.write_text(to_toml(STUDY))
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "proxops", "study", str(toml), "--out", str(out), "--workers", "2", "--no-report"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:  # wait for the pool to be working: a chunk stored
        if proc.poll() is not None:
            pytest.fail(f"study ended early: {proc.stdout.read()}")
        if (out / store.MANIFEST).exists() and store.completed_chunks(out):
            break
        time.sleep(0.1)
    else:
        pytest.fail("no chunk finished within 90 s")
    kids = psutil.Process(proc.pid).children(recursive=True)
    assert len(kids) >= 2  # the forkserver and its workers (and the resource tracker)
    return proc, kids, cmd, out


def _gone_within(procs, seconds):
    _, alive = psutil.wait_procs(procs, timeout=seconds)
    return [p.pid for p in alive]


def test_pool_workers_die_when_the_driver_is_killed(tmp_path):
    proc, kids, _, _ = _start(tmp_path)
    proc.kill()
    proc.wait()
    alive = _gone_within(kids, 5.0)
    for pid in alive:  # do not leave them behind even when the test fails
        psutil.Process(pid).kill()
    assert not alive, f"orphaned processes after SIGKILL of the driver: {alive}"


def test_sigterm_stops_the_study_like_ctrl_c_and_it_resumes(tmp_path):
    proc, kids, cmd, out = _start(tmp_path)
    proc.send_signal(signal.SIGTERM)
    try:
        output, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, output
    assert "Resume with the same command" in output and "Traceback" not in output
    assert not _gone_within(kids, 5.0)
    done = len(store.completed_chunks(out))
    assert 0 < done < 100


def test_pool_workers_die_when_the_driver_is_killed_and_not_yet_reaped(tmp_path):
    # A killed driver whose parent has not waited for it yet is a zombie: its PID still exists.
    proc, kids, _, _ = _start(tmp_path)
    proc.kill()
    try:
        alive = _gone_within(kids, 5.0)
        for pid in alive:
            psutil.Process(pid).kill()
        assert not alive, f"orphaned processes while the driver is a zombie: {alive}"
    finally:
        proc.wait()


SMALL = {
    "name": "small", "seed": 3, "archs": ["deliberative", "reactive"], "max_time_s": 400.0,
    "grid": {"approach_cm": [254.0], "lateral_cm": [0.0], "cross_cm": [94.0]},
    "sensors": [{"sensor": "exact", "trials": 2}],
}


def test_report_figure_workers_die_when_the_report_is_killed(tmp_path):
    toml = tmp_path / "small.toml"
    toml.write_text(to_toml(SMALL))
    out = tmp_path / "out"
    subprocess.run([sys.executable, "-m", "proxops", "study", str(toml), "--out", str(out), "--workers", "1", "--no-report"],
                   check=True, capture_output=True)
    proc = subprocess.Popen([sys.executable, "-m", "proxops", "report", str(out)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline, kids = time.monotonic() + 60, []
    while time.monotonic() < deadline and proc.poll() is None:  # wait for the figure workers to start
        kids = psutil.Process(proc.pid).children(recursive=True)
        if len(kids) >= 3:  # the forkserver and its two workers
            break
        time.sleep(0.05)
    if proc.poll() is not None:
        pytest.skip("the report finished before its workers could be seen (a machine with one core has none)")
    proc.kill()
    proc.wait()
    alive = _gone_within(kids, 5.0)
    for pid in alive:
        psutil.Process(pid).kill()
    assert not alive, f"orphaned report workers after SIGKILL of the report: {alive}"
    assert not (out / "report.html").exists()
