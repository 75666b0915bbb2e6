"""Kernels built ahead of time (`proxops compile`) give the JIT's bits, without importing numba."""

import hashlib
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("numba")


def _env(**extra) -> dict:
    # (PROXOPS_AOT_WARNED: set by an earlier test's damaged build in this process, it would silence the report)
    env = {k: v for k, v in os.environ.items()
           if k not in ("PROXOPS_AOT", "PROXOPS_AOT_DIR", "PROXOPS_NUMBA", "PROXOPS_AOT_WARNED")}
    return {**env, **extra}


@pytest.fixture(scope="module")
def damaged(tmp_path_factory):
    """A folder holding a damaged build (its module cut short, as by a full disk or a killed copy), a run and a study
    in it, then `proxops compile` repairing it: (folder, the module's path, run, study, compile). The build it
    leaves is the one the other tests read: the kernels are compiled once for this module."""
    from proxops import _aot, _jit

    where = tmp_path_factory.mktemp("aot")
    so, manifest = _aot._paths(where, _aot._tag(_aot.identity()))
    whole = bytes(range(256)) * 64
    so.write_bytes(whole[: len(whole) // 3])  # its manifest records the hash of the whole file, as a build writes it
    manifest.write_text(json.dumps({"identity": _aot.identity(), "sha256": hashlib.sha256(whole).hexdigest(), "exports": []}))
    env = _env(PROXOPS_AOT_DIR=str(where))
    run = subprocess.run([sys.executable, "-m", "proxops", "run", "--trials", str(2 * _jit.MIN_BATCH), "--json"],
                         env=env, capture_output=True, text=True, timeout=600)
    study = subprocess.run([sys.executable, "-m", "proxops", "study", "quick", "--out", str(tmp_path_factory.mktemp("study") / "s"),
                            "--workers", "2", "--no-report"], env=env, capture_output=True, text=True, timeout=600)
    fix = subprocess.run([sys.executable, "-m", "proxops", "compile"], env=env, capture_output=True, text=True, timeout=900)
    return where, so, run, study, fix


@pytest.fixture(scope="module")
def build(damaged):
    """A build made by `proxops compile` into a folder of its own."""
    where, _, _, _, done = damaged
    assert done.returncode == 0, done.stderr
    assert "wrote" in done.stderr
    return where


SCRIPT = """
import json, sys
import numpy as np
from proxops import _fused
from proxops.sim import RunConfig, simulate
grid = np.array([[x, y, z] for x in (2.54, 7.62, 12.70) for y in (-1.27, 0.0, 1.27) for z in (-0.94, 0.0, 0.94)])
out = {}
for profile in ("paper", "physical"):
    for arch in ("deliberative", "reactive"):
        for sensor, filt in (("exact", "none"), ("laser", "none"), ("laser", "kalman")):
            cfg = RunConfig(profile=profile, arch=arch, sensor=sensor, filter=filt,
                            max_time_s=None if arch == "deliberative" else 150.0)
            runs = {"threads": simulate(cfg, np.repeat(grid, 12, axis=0), seed=5),  # 324 trials on threads
                    "one": simulate(cfg, grid[4:5], seed=5, trial_ids=np.array([48]))}
            if sensor == "laser" and filt == "none":  # the step loop: draws, diagnostics, coasts, reactive weights
                runs["stepped"] = simulate(cfg, grid[::3], seed=5, fused=False)
            for name, res in runs.items():
                out[f"{profile} {arch} {sensor} {filt} {name}"] = {
                    "outcome": res.outcome.tolist(), "r": res.r_final_lvlh_m.tolist(),
                    **{m: v.tolist() for m, v in res.metrics.items()}}
print(json.dumps({"runs": out, "numba": "numba" in sys.modules, "threads": _fused._threads()}))
"""


@pytest.mark.slow
def test_build_gives_the_jit_bits_and_never_imports_numba(build):
    ahead = subprocess.run([sys.executable, "-c", SCRIPT], env=_env(PROXOPS_AOT_DIR=str(build), NUMBA_NUM_THREADS="3"),
                           capture_output=True, text=True, check=True)
    jit = subprocess.run([sys.executable, "-c", SCRIPT], env=_env(PROXOPS_AOT="0", PROXOPS_NUMBA="1", NUMBA_NUM_THREADS="3"),
                         capture_output=True, text=True, check=True)
    a, j = json.loads(ahead.stdout), json.loads(jit.stdout)
    assert a["numba"] is False and j["numba"] is True
    assert a["threads"] == j["threads"] == 3  # both spread the 324-trial batches over three threads
    assert a["runs"].keys() == j["runs"].keys()
    for key in j["runs"]:
        assert a["runs"][key] == j["runs"][key], key  # every value, to the bit (JSON floats round-trip exactly)
    reactive = [v for k, v in j["runs"].items() if "reactive" in k and k.endswith("threads")]
    assert all(max(r["n_steps"]) > 100 for r in reactive)  # the reactive trials ran (and drew, and weighed)


@pytest.mark.slow
def test_a_stale_build_is_not_loaded(build, tmp_path):
    from proxops import _aot

    assert _aot.load(build) is not None
    manifest = next(build.glob(_aot.PREFIX + "*.json"))
    for field in ("kernels", "numba", "cpu"):
        copy = tmp_path / field
        copy.mkdir()
        for f in build.glob(_aot.PREFIX + "*"):
            shutil.copy(f, copy / f.name)
        meta = json.loads(manifest.read_text())
        meta["identity"][field] = "something else"
        (copy / manifest.name).write_text(json.dumps(meta))
        assert _aot.load(copy) is None, field


MISMATCH_SCRIPT = """
import json, sys
import numpy as np
from proxops import _jit, rng
keys = np.ascontiguousarray(rng.trial_keys(3, np.arange(50))["sensor"])
steps = np.arange(50, dtype=np.int64) * 7
ro = keys.copy()
ro.flags.writeable = False  # a read-only array is another numba type: not one the build holds
kernel = _jit.compiled("uniform")
out = np.empty((50, 4))
kernel(keys, steps, 4, 16, out)
before = "numba" in sys.modules
out_ro = np.empty((50, 4))
kernel(ro, steps, 4, 16, out_ro)
print(json.dumps({"ahead": type(kernel).__module__, "before": before, "after": "numba" in sys.modules,
                  "same": bool(np.array_equal(out, out_ro)),
                  "numpy": bool(np.array_equal(out, rng._uniform.plain_impl(keys, steps, 4, 16)))}))
"""


@pytest.mark.slow
def test_arguments_the_build_lacks_go_to_the_jit(build):
    out = json.loads(subprocess.run([sys.executable, "-c", MISMATCH_SCRIPT], env=_env(PROXOPS_AOT_DIR=str(build)),
                                    capture_output=True, text=True, check=True).stdout)
    assert out["ahead"] == "proxops._aot"
    assert out["before"] is False and out["after"] is True  # the read-only keys loaded numba
    assert out["same"] and out["numpy"]


def test_arg_keys_name_numbas_types():
    """The key a call is dispatched on tells apart what numba's types tell apart."""
    from numba import typeof

    from proxops import _aot

    a = np.zeros((4, 3))
    ro = a.copy()
    ro.flags.writeable = False
    cases = [a, a[:, 0], a.T, ro, np.zeros(4, np.int64), np.zeros(4, np.uint64), np.zeros(4, bool), None, True, 3, 2.5,
             np.float64(1.0), np.int64(2)]
    for x in cases:
        assert _aot.arg_key(x) == _aot._type_key(typeof(x)), x
    arrays = [_aot.arg_key(x) for x in cases[:7]]
    assert len(set(arrays)) == len(arrays)


@pytest.mark.slow
def test_compile_again_is_up_to_date_and_an_unusable_folder_exits_2(build, tmp_path):
    again = subprocess.run([sys.executable, "-m", "proxops", "compile"], env=_env(PROXOPS_AOT_DIR=str(build)),
                           capture_output=True, text=True, timeout=120)
    assert again.returncode == 0 and "up to date" in again.stderr
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    bad = subprocess.run([sys.executable, "-m", "proxops", "compile"], env=_env(PROXOPS_AOT_DIR=str(blocker / "sub")),
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2
    assert "cannot create" in bad.stderr and str(blocker / "sub") in bad.stderr.replace("\n", "")


STUDY_SCRIPT = """
import sys, tempfile
from pathlib import Path
from proxops.study import executors, runner, store
from proxops.study.spec import builtin
for name in ("quick", "paper-vbar"):
    spec = builtin(name)
    if name == "paper-vbar":  # a study's chunk as a pool worker runs it, for each cell of both profiles
        spec = spec.with_profiles(["paper", "physical"])
    runner.run_study(spec, Path(tempfile.mkdtemp()) / "s", executors.InlineExecutor())
print("numba" in sys.modules)
"""


@pytest.mark.slow
def test_study_chunks_run_from_the_build(build):
    out = subprocess.run([sys.executable, "-c", STUDY_SCRIPT], env=_env(PROXOPS_AOT_DIR=str(build)),
                         capture_output=True, text=True, check=True, timeout=600)
    assert out.stdout.split() == ["False"]  # no argument types the build lacks, no numba to load


@pytest.mark.slow
def test_a_damaged_build_is_reported_once_the_jit_runs_and_compile_repairs_it(damaged):
    from proxops import _aot, _jit

    where, so, run, study, fix = damaged
    assert run.returncode == 0, run.stderr
    said = [line for line in run.stderr.splitlines() if "compiled kernel build" in line]
    assert len(said) == 1 and str(so) in said[0] and "does not match" in said[0] and "proxops compile" in said[0]
    assert json.loads(run.stdout)["n_trials"] == 2 * _jit.MIN_BATCH
    assert study.returncode == 0, study.stderr
    assert study.stderr.count("compiled kernel build") == 1  # said by the driver, not again by each worker
    assert fix.returncode == 0 and "wrote" in fix.stderr, fix.stderr
    assert _aot.load(where) is not None


LOCK_HOLDER = """
import fcntl, os, sys, time
fd = os.open(sys.argv[1], os.O_CREAT | os.O_RDWR)
fcntl.flock(fd, fcntl.LOCK_EX)
print("locked", flush=True)
time.sleep(float(sys.argv[2]))
"""


@pytest.mark.slow
def test_a_second_builder_waits_for_the_first_and_takes_its_build(build, tmp_path, monkeypatch):
    """`build.ensure` while another process holds the folder's build lock: it waits, then loads that process's build
    instead of building again."""
    pytest.importorskip("fcntl")
    from proxops import build as aot_build

    where = tmp_path / "shared"
    shutil.copytree(build, where)
    so = next(where.glob("*.so"))
    holder = subprocess.Popen([sys.executable, "-c", LOCK_HOLDER, str(where / aot_build.LOCK_FILE), "1.5"],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"

        def no_second_build(*args, **kwargs):
            raise AssertionError("built again although a current build is there")

        monkeypatch.setattr(aot_build, "build", no_second_build)
        waited = []
        assert aot_build.ensure(where, waiting=lambda: waited.append(holder.poll()), auto=True) == so
        assert waited == [None]  # told while the holder still ran
    finally:
        holder.wait(timeout=30)


def test_a_command_that_cannot_build_says_so_once_and_runs(tmp_path, monkeypatch):
    """Where no build can be made (here: no C compiler), a command that would build says why and runs with the JIT;
    the commands do not try again for the same sources and machine, `proxops compile` does."""
    from typer.testing import CliRunner

    from proxops import _jit
    from proxops import build as aot_build
    from proxops.cli import app

    monkeypatch.setattr(aot_build, "missing_tools", lambda: "no C compiler (cc) to link the build with")
    monkeypatch.setattr(_jit, "_aot_build", None)
    for name in ("PROXOPS_AOT", aot_build.AUTO_ENV, "PROXOPS_NUMBA"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("PROXOPS_AOT_DIR", str(tmp_path))
    first = CliRunner().invoke(app, ["run", "--trials", "64", "--json"])
    assert first.exit_code == 0, first.output
    assert "building the engine's compiled kernels" in first.stderr
    assert "not built (no C compiler (cc) to link the build with" in first.stderr
    assert json.loads(first.stdout)["n_trials"] == 64
    assert list(tmp_path.glob("*.failed"))
    again = CliRunner().invoke(app, ["run", "--trials", "64", "--json"])
    assert again.exit_code == 0 and "not built" not in again.stderr
    explicit = CliRunner().invoke(app, ["compile"])
    assert explicit.exit_code == 2 and "no C compiler" in explicit.stderr
    monkeypatch.setenv(aot_build.AUTO_ENV, "0")
    off = CliRunner().invoke(app, ["run", "--trials", "64", "--json"])
    assert off.exit_code == 0 and "building" not in off.stderr
