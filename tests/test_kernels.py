"""The compiled kernels: the same bits with and without numba, numba's cache folders."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

import oracles
from proxops import rng
from proxops.cw import stm
from route_helpers import fused_against_step_loop

numba = pytest.importorskip("numba")


def compiled(kernel):
    """The numba kernel of a `proxops._jit.Kernel` (whatever PROXOPS_NUMBA says, and at any batch size)."""
    impl = kernel.numba_impl()
    assert impl is not None
    return impl


SCRIPT = """
import json, numpy as np
from proxops.sim import RunConfig, simulate
out = {}
for profile in ("paper", "physical"):
    for arch in ("deliberative", "reactive"):
        res = simulate(RunConfig(profile=profile, arch=arch, sensor="laser", filter="kalman", max_time_s=120.0),
                       np.array([[2.54, 1.27, 0.94], [2.54, 0.0, 0.0]]), seed=3)
        out[profile + arch] = {k: v.tolist() for k, v in res.metrics.items()}
# the CW filter: one trial (trial by trial), and 20 (the plain route's covariance prediction on whole columns)
for n in (1, 20):
    res = simulate(RunConfig(profile="physical", arch="deliberative", sensor="laser", filter="cw-kalman", max_time_s=120.0),
                   np.repeat([[2.54, 1.27, 0.94]], n, axis=0), seed=3)
    out[f"cw-kalman{n}"] = {k: v.tolist() for k, v in res.metrics.items()}
print(json.dumps(out))
"""


@pytest.mark.slow
def test_whole_trials_identical_with_and_without_numba():
    runs = []
    for flag in ("1", "0"):
        env = dict(os.environ, PROXOPS_NUMBA=flag)
        out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, check=True)
        runs.append(json.loads(out.stdout))
    for key in runs[0]:  # (the reactive weights' pow and exp: the C library's on both routes)
        assert runs[0][key] == runs[1][key], key


CACHE_SCRIPT = """
import json, os, numpy as np
from proxops import _rows, rng
from proxops.cw import stm
g = np.random.default_rng(4)
r, v = g.normal(size=(200, 3)), g.normal(size=(200, 3)) * 0.01
out = _rows.cw6(r, v, stm(0.0011, 0.1).T.copy())
print(json.dumps({"compiled": _rows.cw6.numba_impl() is not None, "cache": os.environ.get("NUMBA_CACHE_DIR"),
                  "r": out[0].tolist(), "v": out[1].tolist()}))
"""


def _run_unprivileged(tmp_path, tmpdir, no_temp=False, extra_env=None):
    """CACHE_SCRIPT on a read-only copy of the package with a read-only HOME, as a user who cannot write there.

    Run as root, the child drops the capabilities that let root write anywhere (so file modes bind it
    as they bind any other user). `no_temp`: the system's temporary folders are read-only too (a
    private mount namespace; skipped where one cannot be made)."""
    import shutil
    from pathlib import Path

    import proxops

    pkg = tmp_path / "site"
    shutil.copytree(Path(proxops.__file__).parent, pkg / "proxops", ignore=shutil.ignore_patterns("__pycache__"))
    home = tmp_path / "home"
    home.mkdir()
    for d in [home, *pkg.rglob("*"), pkg]:
        if d.is_dir():
            d.chmod(0o555)
    env = {k: val for k, val in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME", "PYTHONPATH")}
    env.update(HOME=str(home), TMPDIR=str(tmpdir), PYTHONPATH=str(pkg), PROXOPS_NUMBA="1", **(extra_env or {}))
    cmd = [sys.executable, "-c", CACHE_SCRIPT]
    if os.geteuid() == 0:
        if shutil.which("setpriv") is None:
            pytest.skip("running as root without setpriv: cannot run a child that file modes bind")
        cmd = ["setpriv", "--bounding-set=-dac_override,-dac_read_search", *cmd]
    if no_temp:
        if os.geteuid() != 0 or shutil.which("unshare") is None:
            pytest.skip("needs root and unshare to make the temporary folders read-only")
        ro = " && ".join(f"mount --bind -o ro {d} {d}" for d in ("/tmp", "/var/tmp") if os.path.isdir(d))
        if subprocess.run(["unshare", "-m", "sh", "-c", ro], capture_output=True).returncode != 0:
            pytest.skip("cannot make a private mount namespace here")
        cmd = ["unshare", "-m", "sh", "-c", ro + ' && exec "$@"', "sh", *cmd]
    try:
        probe = subprocess.run([*cmd[:-1], f"open({str(home / 'x')!r}, 'w')"], env=env, capture_output=True)
        assert probe.returncode != 0, "the child could write into a read-only HOME"
        return [subprocess.run(cmd, env=env, capture_output=True, text=True, check=True, cwd=tmp_path) for _ in range(2)]
    finally:
        for d in [home, pkg, *pkg.rglob("*")]:
            if d.is_dir():
                d.chmod(0o755)


def _expected():
    g = np.random.default_rng(4)
    r, v = g.normal(size=(200, 3)), g.normal(size=(200, 3)) * 0.01
    return oracles.cw6(r, v, stm(0.0011, 0.1).T.copy())


@pytest.mark.slow
def test_unwritable_home_and_package_cache_in_a_per_user_temporary_folder(tmp_path):
    tmpdir = tmp_path / "tmp"
    tmpdir.mkdir()
    first, second = _run_unprivileged(tmp_path, tmpdir)
    a, b = json.loads(first.stdout), json.loads(second.stdout)
    assert a["compiled"] and b["compiled"]
    assert a["cache"] == b["cache"] == str(tmpdir / f"proxops-numba-{os.getuid()}")
    cached = sorted(p for p in (tmpdir / f"proxops-numba-{os.getuid()}").rglob("*") if p.suffix in (".nbi", ".nbc"))
    assert cached, "numba cached nothing"
    r, v = _expected()
    assert a["r"] == r.tolist() and a["v"] == v.tolist() and b["r"] == a["r"]
    assert first.stderr == second.stderr == ""


@pytest.mark.slow
def test_unwritable_numba_cache_dir_is_passed_over(tmp_path):
    tmpdir, ro = tmp_path / "tmp", tmp_path / "ro"
    tmpdir.mkdir()
    ro.mkdir()
    ro.chmod(0o555)
    try:
        first, _ = _run_unprivileged(tmp_path, tmpdir, extra_env={"NUMBA_CACHE_DIR": str(ro)})
    finally:
        ro.chmod(0o755)
    out = json.loads(first.stdout)
    assert out["compiled"] and out["cache"] == str(tmpdir / f"proxops-numba-{os.getuid()}")
    assert not list(ro.iterdir())


@pytest.mark.slow
def test_no_writable_cache_folder_runs_the_numpy_path_with_one_warning(tmp_path):
    tmpdir = tmp_path / "tmp"
    tmpdir.mkdir()
    first, _ = _run_unprivileged(tmp_path, tmpdir, no_temp=True)
    out = json.loads(first.stdout)
    assert not out["compiled"]
    r, v = _expected()
    assert out["r"] == r.tolist() and out["v"] == v.tolist()
    assert first.stderr.count("no writable folder for numba's cache") == 1 and "NUMBA_CACHE_DIR" in first.stderr


LAZY_SCRIPT = """
import json, sys
import numpy as np
import proxops.cli
from proxops.sim import RunConfig, simulate
heavy = ("numba", "scipy", "cv2", "moderngl", "viser", "dask", "matplotlib", "duckdb", "pyarrow")
at_import = [m for m in heavy if m in sys.modules]
one = simulate(RunConfig(), np.array([[2.54, 1.27, 0.94]]), seed=1)
after_one = "numba" in sys.modules
many = simulate(RunConfig(), np.tile([[2.54, 1.27, 0.94]], (80, 1)), seed=1, trial_ids=np.zeros(80, np.int64))
print(json.dumps({"at_import": at_import, "after_one": after_one, "after_many": "numba" in sys.modules,
                  "one": one.metrics["fuel_l1_mps"].tolist(), "many": many.metrics["fuel_l1_mps"].tolist()}))
"""


@pytest.mark.slow
def test_start_up_imports_no_heavy_module_and_one_trial_no_numba():
    env = {k: v for k, v in os.environ.items() if k != "PROXOPS_NUMBA"}
    out = json.loads(subprocess.run([sys.executable, "-c", LAZY_SCRIPT], env=env, capture_output=True, text=True,
                                    check=True).stdout)
    assert out["at_import"] == []
    assert out["after_one"] is False and out["after_many"] is True  # numba loads for the first large batch only
    assert set(out["many"]) == set(out["one"])  # same trial (id 0): same bits on either path


RUN_ONE_SCRIPT = """
import contextlib, io, sys
from proxops.cli import app
with contextlib.redirect_stdout(io.StringIO()) as out:
    app(["run", "--trials", "1"], standalone_mode=False)
assert "captured" in out.getvalue()
print(" ".join(m for m in ("numba", "scipy", "pydantic", "pyarrow", "importlib.metadata", "rich.progress")
               if m in sys.modules))
"""


@pytest.mark.slow
def test_run_of_one_trial_imports_no_start_up_weight():
    # a one-trial command: no compiler, no validation library (typer 0.29 built one per option), no scan of the
    # installed packages' entry points (only a name not built in needs it), no progress bar (not a terminal)
    env = {k: v for k, v in os.environ.items() if k != "PROXOPS_NUMBA"}
    out = subprocess.run([sys.executable, "-c", RUN_ONE_SCRIPT], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split() == []


BLAS_SCRIPT = """
import json, sys
import numpy as np
from proxops.sim import RunConfig, simulate
simulate(RunConfig(), np.tile([[2.54, 1.27, 0.94]], (64, 1)), seed=1)  # loads numba and the kernels
loaded = {"numba": "numba" in sys.modules, "linalg": "scipy.linalg" in sys.modules,
          "blas": "scipy.linalg.cython_blas" in sys.modules}
import numba
@numba.njit
def product(a, b):
    return np.dot(a, b)  # numba's BLAS call: it imports scipy.linalg now, as it would have
a = np.arange(1.0, 26.0).reshape(5, 5)
dot_ok = bool(np.array_equal(product(a, a), a @ a))
import scipy.linalg
print(json.dumps({**loaded, "dot": dot_ok, "attr": hasattr(scipy.linalg.cython_blas, "__pyx_capi__"),
                  "inv": scipy.linalg.inv(np.eye(2) * 2.0).tolist()}))
"""


@pytest.mark.slow
def test_loading_numba_does_not_import_scipy_linalg_and_blas_still_works():
    env = {k: v for k, v in os.environ.items() if k != "PROXOPS_NUMBA"}
    out = json.loads(subprocess.run([sys.executable, "-c", BLAS_SCRIPT], env=env, capture_output=True, text=True,
                                    check=True).stdout)
    assert out["numba"] and not out["linalg"]  # numba's BLAS check passed without the package init
    assert not out["blas"]  # and the module left sys.modules again: scipy.linalg imports as it always does
    assert out["dot"] and out["attr"] and out["inv"] == [[0.5, 0.0], [0.0, 0.5]]


def test_blas_module_that_fails_to_load_leaves_nothing_behind(monkeypatch):
    import importlib.machinery

    from proxops import _jit

    monkeypatch.delitem(sys.modules, _jit.BLAS_MODULE, raising=False)
    monkeypatch.delitem(sys.modules, "scipy.linalg", raising=False)
    monkeypatch.setattr(importlib.machinery.ExtensionFileLoader, "exec_module",
                        lambda self, module: (_ for _ in ()).throw(ImportError("broken build")))
    with _jit._blas_module_for_numba():
        assert _jit.BLAS_MODULE not in sys.modules  # numba will import scipy.linalg itself, as without it
    assert _jit.BLAS_MODULE not in sys.modules


def test_targeting_kernel_equals_numpy():
    from proxops import cw

    g = np.random.default_rng(6)
    n = 20000
    r0 = g.normal(size=(n, 3)) * g.choice([0.01, 1.0, 12.7], (n, 1))
    t = g.choice([0.2, 1.0, 5.0, 37.3, 1e-3, 2000.0], n)
    a = oracles.targeting(0.0011, t, r0, [0.127, 0.0, 0.0])
    np.testing.assert_array_equal(a, cw.targeting_velocity(0.0011, t, r0, [0.127, 0.0, 0.0]))


GRID_M = np.array([[x, y, z] for x in (2.54, 7.62, 12.70) for y in (-1.27, 0.0, 1.27) for z in (-0.94, 0.0, 0.94)])


@pytest.mark.slow
@pytest.mark.parametrize("arch", ["deliberative", "reactive"])
@pytest.mark.parametrize("approach", ["rbar", "vbar"])
@pytest.mark.parametrize("profile,sensor,filt,params", [
    ("paper", "exact", "none", ()), ("paper", "laser", "kalman", ()), ("paper", "laser", "none", (("laser_dropout_prob", 0.2),)),
    ("physical", "exact", "none", ()), ("physical", "laser", "kalman", (("laser_dropout_prob", 0.2),)),
    ("physical", "laser", "none", ()), ("physical", "exact", "kalman", ()), ("physical", "laser", "cw-kalman", (("laser_dropout_prob", 0.2),)),
    ("physical", "exact", "cw-kalman", ())])
def test_fused_whole_trials_equal_the_step_loop(monkeypatch, profile, sensor, filt, params, approach, arch):
    from proxops import _fused
    from proxops.sim import Model, RunConfig, init_state, simulate

    monkeypatch.setenv("PROXOPS_NUMBA", "1")
    cfg = RunConfig(profile=profile, arch=arch, sensor=sensor, filter=filt, approach=approach, params=params,
                    max_time_s=None if arch == "deliberative" else 200.0)
    r0 = np.repeat(GRID_M if approach == "rbar" else GRID_M[:, [1, 0, 2]], 2, axis=0)
    model = Model.build(cfg)
    assert _fused.eligible(model, init_state(model, r0))
    ref, fused = fused_against_step_loop(cfg, r0, 9, coast_jumps=False)
    assert (ref.metrics["n_burns"] > 3).all()  # every trial steers
    if params:
        assert ref.metrics["n_dropouts"].sum() > 0
    # a trial alone gives the bits it gives in the batch
    alone = simulate(cfg, r0[5:6], seed=9, trial_ids=np.array([5]))
    for m in ref.metrics:
        assert alone.metrics[m][0] == fused.metrics[m][5], m


@pytest.mark.slow
@pytest.mark.parametrize("arch", ["glideslope", "hybrid", "lqr", "reactive-axis"])
@pytest.mark.parametrize("profile,filt", [("paper", "kalman"), ("physical", "cw-kalman")])
def test_fused_controllers_with_memory_equal_the_step_loop(monkeypatch, arch, profile, filt):
    from proxops import _fused
    from proxops.sim import Model, RunConfig, init_state

    monkeypatch.setenv("PROXOPS_NUMBA", "1")
    cfg = RunConfig(profile=profile, arch=arch, sensor="laser", filter=filt, params=(("laser_dropout_prob", 0.1),),
                    max_time_s=600.0)
    r0 = GRID_M[::3]
    model = Model.build(cfg)
    assert _fused.eligible(model, init_state(model, r0))
    ref, _ = fused_against_step_loop(cfg, r0, 9, coast_jumps=False)
    assert (ref.metrics["n_burns"] > 3).all()


@pytest.mark.slow
@pytest.mark.parametrize("arch,profile,sensor,filt", [("deliberative", "paper", "laser", "kalman"),
                                                       ("reactive", "physical", "laser", "none")])
def test_fused_trials_spread_over_threads_give_the_serial_bits(monkeypatch, arch, profile, sensor, filt):
    from proxops import _fused
    from proxops.sim import RunConfig, simulate

    monkeypatch.setenv("PROXOPS_NUMBA", "1")
    cfg = RunConfig(profile=profile, arch=arch, sensor=sensor, filter=filt, max_time_s=150.0)
    r0 = np.repeat(GRID_M, 12, axis=0)  # 324 trials of unequal lengths
    serial = simulate(cfg, r0, seed=4, parallel=False)
    monkeypatch.setattr(_fused, "_threads", lambda: 3)  # 24 shares, whatever the machine's cores
    spread = simulate(cfg, r0, seed=4, parallel=True)
    for name in ("outcome", "collision", "r_final_lvlh_m", "v_final_lvlh_mps"):
        np.testing.assert_array_equal(getattr(serial, name), getattr(spread, name), err_msg=name)
    for m in serial.metrics:
        np.testing.assert_array_equal(serial.metrics[m], spread.metrics[m], err_msg=m)
    assert len(set(serial.metrics["n_steps"].tolist())) > 3  # the shares really differ in length


def test_fused_path_not_taken_for_what_it_does_not_model():
    from proxops import _fused
    from proxops.sim import Model, RunConfig, init_state
    from proxops.truth.sensors import LaserSensor

    r0 = GRID_M[:2]
    for cfg in (RunConfig(arch="none"),):  # a controller without a fused model of its own
        model = Model.build(cfg)
        assert not _fused.eligible(model, init_state(model, r0))

    class OtherNoise(LaserSensor):  # a subclass that changes the model: the per-step loop runs it
        def measure(self, r_lvlh_m, v_lvlh_mps, stream, step):
            return super().measure(r_lvlh_m * 1.01, v_lvlh_mps, stream, step)

    assert _fused.part(LaserSensor()) is not None and _fused.part(OtherNoise()) is None
    model = Model.build(RunConfig(sensor="laser"), sensor=OtherNoise())
    assert not _fused.eligible(model, init_state(model, r0))
    assert _fused.eligible(Model.build(RunConfig(sensor="laser"), sensor=LaserSensor()), init_state(model, r0))


@pytest.mark.slow
@pytest.mark.parametrize("profile", ["paper", "physical"])
def test_dispersed_trials_run_fused_with_the_step_loops_bits(profile, monkeypatch):
    from proxops import _fused
    from proxops.sim import Model, RunConfig, init_state, simulate

    monkeypatch.setenv("PROXOPS_NUMBA", "1")
    g = np.random.default_rng(8)
    n = 24
    params = {"laser_error": g.uniform(0.0, 0.3, n), "thruster_error": g.uniform(0.0, 1e-3, n)}
    if profile == "physical":
        params["thrust_accel_mps2"] = g.uniform(0.02, 0.2, n)
    r0 = GRID_M[np.arange(n) % len(GRID_M)]
    for arch in ("deliberative", "reactive"):
        cfg = RunConfig(profile=profile, arch=arch, sensor="laser", filter="kalman", max_time_s=2000.0)
        model = Model.build(cfg)
        assert _fused.eligible(model, init_state(model, r0, params=params))
        fused = simulate(cfg, r0, seed=6, params=params)
        stepped = simulate(cfg, r0, seed=6, params=params, fused=False, coast_jumps=False)
        np.testing.assert_array_equal(fused.outcome, stepped.outcome)
        for m in fused.metrics:
            np.testing.assert_array_equal(fused.metrics[m], stepped.metrics[m], err_msg=f"{arch} {m}")
        # the dispersed values reach the fused loop: undispersed, the same trials fly otherwise
        plain = simulate(cfg, r0, seed=6)
        assert not np.array_equal(plain.metrics["fuel_l1_mps"], fused.metrics["fuel_l1_mps"])


def test_trial_keys_are_numpys_seed_sequence():
    tids = np.array([0, 1, 2, 12345, 2**31, 2**32 - 1, 2**32, 2**40 + 3, 2**62, 7, 0])
    for seed in (0, 1, 7, 2**32 - 1, 2**32, 2**40 + 5, 2**63 - 1):
        keys = rng.trial_keys(seed, tids)
        for i, t in enumerate(tids.tolist()):
            want = np.random.SeedSequence([seed, t]).generate_state(len(rng.SUBSYSTEMS), np.uint64)
            assert [int(keys[name][i]) for name in rng.SUBSYSTEMS] == want.tolist(), (seed, t)
