"""What a misbehaving plugin, an upgraded proxops or a changed helper file does to runs, studies and tunes."""

import dataclasses
import shutil
import textwrap
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import proxops
from proxops import profiles
from proxops.cli import app
from proxops.sim import RunConfig, simulate
from proxops.sim.commands import ControllerError
from proxops.study import executors, resume, runner, store
from proxops.study.spec import SpecError, from_dict
from toml_helpers import to_toml

cli = CliRunner()

TINY = {
    "name": "tiny", "seed": 5, "archs": ["deliberative"],
    "grid": {"approach_cm": [254.0], "lateral_cm": [0.0, 127.0], "cross_cm": [94.0]},
    "sensors": [{"sensor": "exact", "trials": 2}], "max_time_s": 300.0, "chunk_trials": 2,
}


def flat(text: str) -> str:
    return " ".join(text.translate({ord(c): " " for c in "│╭╮╰╯─"}).split())


HEAD = """\
import sys
import numpy as np
from proxops.gnc.controllers import register
from proxops.gnc.records import Command


@register("bad")
def make(ctx):
    class Bad:
        name = "bad"

        def init_memory(self, n):
            return MEMORY

        def command(self, nav, memory):
            n = nav.r_lvlh_m.shape[0]
            cmd = Command(np.zeros((n, 3)), np.zeros(n, bool), np.ones(n, np.int64), np.zeros(n, np.int8))
"""
BODY_LINE = HEAD.count("\n") + 1
"""The line of a plugin's file where the body `plugin` is given starts."""


def plugin(tmp_path, body: str, name: str = "bad.py", memory: str = "{}") -> str:
    """A plugin registering controller 'bad' whose command() runs `body` (n, nav, memory, cmd in scope; cmd a coast
    unless the body replaces it) and returns cmd."""
    path = tmp_path / name
    path.write_text(HEAD.replace("MEMORY", memory) + textwrap.indent(body, " " * 12) + "\n            return cmd\n\n"
                    "    return Bad()\n")
    return str(path)


# ---- what a controller is handed, what it must return --------------------------------------------------------

BAD_COMMANDS = [
    ("nav.r_lvlh_m[:] += 0.5", "wrote into its inputs"),
    ("nav.valid[0] = False", "wrote into its inputs"),
    ("memory['k'][:] = 1.0", "wrote into its inputs"),
    ("cmd = Command(np.full((n, 3), np.nan), np.ones(n, bool), np.ones(n, np.int64), np.zeros(n, np.int8))",
     "v_des_lvlh_mps = [nan, nan, nan] m/s is not finite"),
    ("cmd = Command(np.full((n, 3), np.inf), np.ones(n, bool), np.ones(n, np.int64), np.zeros(n, np.int8))",
     "v_des_lvlh_mps = [inf, inf, inf] m/s is not finite"),
    ("cmd = Command(np.zeros((n, 3)), np.ones(n, np.int64), np.ones(n, np.int64), np.zeros(n, np.int8))",
     "fire must be a bool array of shape"),
    ("cmd = Command(np.zeros((n, 2)), np.ones(n, bool), np.ones(n, np.int64), np.zeros(n, np.int8))",
     "v_des_lvlh_mps must be a float array of shape"),
    ("cmd = Command(np.zeros((n, 3)).astype(str), np.ones(n, bool), np.ones(n, np.int64), np.zeros(n, np.int8))",
     "v_des_lvlh_mps must be a float array of shape"),
    ("cmd = Command(np.zeros((n, 3)), np.ones(n, bool), np.ones(n, np.int64), np.full(n, 300))",
     "mode = 300 is outside int8's range"),
    ("cmd = Command(np.zeros((n, 3)), np.ones(n, bool), np.ones(n), np.zeros(n, np.int8))",
     "hold_steps must be an integer array"),
    ("cmd = (1, 2)", "must return a proxops Command, got tuple"),
    ("cmd = Command(np.zeros((n, 3)), np.ones(n, bool), np.ones(n, np.int64), np.zeros(n, np.int8), {'j': 1})",
     "memory must be None or a dict of the arrays init_memory() declared (k)"),
    ("raise RuntimeError('lost the target')", f"raised RuntimeError (line {BODY_LINE}) at step 0 of trial 0: lost the target"),
    ("sys.exit(3)", f"called sys.exit(3) (line {BODY_LINE})"),
    ("raise KeyboardInterrupt", f"raised KeyboardInterrupt (line {BODY_LINE})"),
]


@pytest.mark.parametrize("body,words", BAD_COMMANDS)
def test_a_misbehaving_plugin_controller_stops_the_run_naming_it(tmp_path, body, words):
    path = plugin(tmp_path, body, memory="{'k': np.zeros(n)}")
    res = cli.invoke(app, ["run", "--controller", path, "--trials", "3", "--max-time", "20"])
    text = flat(res.output)
    assert res.exit_code == 2, text
    assert "Traceback" not in text and f"controller 'bad' (plugin {path})" in text
    assert words in text and "trial 0" in text


def test_a_bad_command_names_the_first_bad_trial_and_step(tmp_path):
    path = plugin(tmp_path, "if nav.step[0] >= 7:\n    cmd.v_des_lvlh_mps[1:] = np.nan\n    cmd.fire[:] = True")
    from proxops.gnc import plugins

    plugins.load(path)
    cfg = RunConfig(profile="physical", arch="bad", plugin=path, max_time_s=20.0)
    with pytest.raises(ControllerError, match=r"at step 7 of trial 11: v_des_lvlh_mps = \[nan, nan, nan\]"):
        simulate(cfg, np.tile([2.54, 1.27, 0.94], (3, 1)), trial_ids=[10, 11, 12])


def test_a_controller_object_passed_to_simulate_is_handed_read_only_estimates(tmp_path):
    """Not only plugin files: any controller proxops does not ship (here one passed to simulate) is guarded."""
    seen = []

    class Peek:
        name = "peek"

        def init_memory(self, n):
            return {}

        def command(self, nav, memory):
            seen.append(nav.r_lvlh_m.flags.writeable)
            n = nav.r_lvlh_m.shape[0]
            return Command(np.zeros((n, 3)), np.zeros(n, bool), np.ones(n, np.int64), np.zeros(n, np.int8))

    from proxops.gnc.records import Command

    cfg = RunConfig(profile="physical", arch="none", max_time_s=2.0)
    simulate(cfg, np.tile([2.54, 1.27, 0.94], (2, 1)), controller=Peek(), fused=False, coast_jumps=False)
    assert seen and not any(seen)


def test_a_study_stops_at_a_bad_plugin_command_keeping_finished_chunks(tmp_path):
    path = plugin(tmp_path, "if nav.r_lvlh_m[0, 1] < 0.5:\n    cmd.v_des_lvlh_mps[:] = np.nan\n    cmd.fire[:] = True")
    study = tmp_path / "s.toml"
    study.write_text(to_toml({**TINY, "archs": [{"name": "bad", "plugin": path}], "max_time_s": 30.0}))
    out = tmp_path / "out"
    res = cli.invoke(app, ["study", str(study), "--out", str(out), "--workers", "1", "--no-report"])
    text = flat(res.output)
    assert res.exit_code == 2, text
    assert f"plugin {path}" in text and "at step 0 of trial 0: v_des_lvlh_mps" in text and "not finite" in text
    assert "run the same command again" in text
    rows = store.read_trials(out).to_pylist()  # the chunk of the states at 127 cm lateral ran; none is a timeout of NaNs
    assert rows and all(r["y0_m"] > 0.5 for r in rows)


# ---- resuming after an upgrade ----------------------------------------------------------------------------------

@pytest.fixture()
def half_done(tmp_path):
    spec = from_dict(TINY)
    out = tmp_path / "s"
    runner.run_study(spec, out, executors.InlineExecutor())
    sorted((out / "trials").iterdir())[0].unlink()  # a chunk for the resume to run
    return spec, out


def test_a_resume_refuses_a_changed_model_default(half_done, monkeypatch):
    spec, out = half_done
    phys = profiles.PROFILES["physical"]
    monkeypatch.setitem(profiles.PROFILES, "physical",
                        dataclasses.replace(phys, thruster=dataclasses.replace(phys.thruster, rel_error=0.05)))
    with pytest.raises(SpecError, match=r"another model .*physical\.params\.thruster_rel_error: 1e-05 then, 0\.05 now"):
        runner.prepare(spec, out)


def test_a_resume_refuses_another_version_or_engine(half_done, monkeypatch, tmp_path):
    spec, out = half_done
    runner.prepare(spec, out)  # the same installation resumes
    monkeypatch.setattr(proxops, "__version__", "99.0")
    with pytest.raises(SpecError, match=r"proxops version: .* then, 99\.0 now"):
        runner.prepare(spec, out)
    monkeypatch.undo()
    copy = tmp_path / "pkg"
    shutil.copytree(resume._ROOT, copy, ignore=shutil.ignore_patterns("__pycache__", "*.so"))
    with open(copy / "models" / "thrusters.py", "a") as f:
        f.write("\n# an edit\n")
    monkeypatch.setattr(resume, "_ROOT", copy)
    with pytest.raises(SpecError, match=r"engine code: digest \w+ then, \w+ now"):
        runner.prepare(spec, out)


def test_the_cli_refuses_to_resume_across_versions_and_writes_nothing(half_done, monkeypatch, tmp_path):
    spec, out = half_done
    study = tmp_path / "tiny.toml"
    study.write_text(to_toml(TINY))
    before = sorted(p.name for p in (out / "trials").iterdir())
    monkeypatch.setattr(proxops, "__version__", "99.0")
    res = cli.invoke(app, ["study", str(study), "--out", str(out), "--workers", "1"])
    text = flat(res.output)
    assert res.exit_code == 2, text
    assert "99.0 now" in text and "new folder" in text and "pool" in text
    assert sorted(p.name for p in (out / "trials").iterdir()) == before


@pytest.mark.slow
def test_a_changed_helper_module_of_a_plugin_is_another_study(tmp_path, monkeypatch):
    (tmp_path / "helpers").mkdir()
    (tmp_path / "helpers" / "__init__.py").write_text("")
    (tmp_path / "helpers" / "gains.py").write_text("GAIN = 0.0\n")
    (tmp_path / "speeds.py").write_text("from helpers.gains import GAIN\n")
    path = Path(plugin(tmp_path, "import speeds  # noqa: F401", name="p.py"))
    monkeypatch.syspath_prepend(str(tmp_path))
    spec = from_dict({**TINY, "archs": [{"name": "bad", "plugin": str(path)}], "max_time_s": 30.0})
    from proxops.gnc import plugins

    assert plugins.local_modules(path) == sorted(
        [tmp_path / "helpers" / "__init__.py", tmp_path / "helpers" / "gains.py", tmp_path / "speeds.py"])
    out = tmp_path / "out"
    runner.run_study(spec, out, executors.InlineExecutor())
    (tmp_path / "helpers" / "gains.py").write_text("GAIN = 1.0\n")
    changed = from_dict({**TINY, "archs": [{"name": "bad", "plugin": str(path)}], "max_time_s": 30.0})
    with pytest.raises(SpecError, match=r"different study .*gains\.py changed"):
        runner.prepare(changed, out)


# ---- tune: the same front whatever order the workers finish in ------------------------------------------------

class _Shuffled(executors.InlineExecutor):
    """Chunks finish in a shuffled order (as a pool's workers may finish them)."""

    def map_unordered(self, fn, tasks):
        done = [fn(t) for t in tasks]
        for i in np.random.default_rng(7).permutation(len(done)):
            yield done[i]


@pytest.mark.slow
def test_a_tune_gives_the_same_front_and_best_entry_whatever_order_chunks_finish_in(tmp_path, monkeypatch):
    study = tmp_path / "study.toml"
    study.write_text(to_toml({
        "name": "tune-order", "seed": 3, "profiles": ["physical"], "archs": ["deliberative"], "chunk_trials": 1,
        "grid": {"approach_cm": [254.0, 381.0], "lateral_cm": [0.0, 63.0, 127.0], "cross_cm": [94.0]},
        "sensors": [{"sensor": "laser", "trials": 4}], "max_time_s": 300.0,
    }))
    args = ["--budget", "4", "--pop-size", "4", "--workers", "1", "--space", "final_approach_m=0.8:1.5"]
    outs = []
    for name, executor in (("in-order", executors.InlineExecutor), ("shuffled", _Shuffled)):
        monkeypatch.setattr(executors, "make_executor", lambda *a, _e=executor, **k: _e())
        out = tmp_path / name
        res = cli.invoke(app, ["tune", "deliberative", "--study", str(study), "--out", str(out), *args])
        assert res.exit_code == 0, res.output
        outs.append(out)
    import pyarrow.parquet as pq

    assert pq.read_table(outs[0] / "front.parquet").to_pylist() == pq.read_table(outs[1] / "front.parquet").to_pylist()
    assert (outs[0] / "best.toml").read_text() == (outs[1] / "best.toml").read_text()


# ---- folders compiled code is loaded from ----------------------------------------------------------------------

def test_a_cache_folder_others_can_write_or_own_is_passed_over_with_a_message(tmp_path, monkeypatch, capsys):
    import os

    from proxops import _aot, _cache

    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setattr(_cache, "__file__", str(tmp_path / "ro" / "_cache.py"))  # no writable package __pycache__
    (tmp_path / "ro").mkdir()
    (tmp_path / "ro" / "__pycache__").write_text("")  # a file: no folder can be made there, even by root
    monkeypatch.setattr(_cache, "_WARNED", set())
    xdg = tmp_path / "xdg"
    planted = xdg / "proxops" / "numba"
    planted.mkdir(parents=True)
    planted.chmod(0o777)  # world-writable: another user may have put a kernel build there
    monkeypatch.setenv("XDG_CACHE_HOME", str(xdg))
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    chosen = _cache.cache_dir()
    assert chosen == tmp_path / "home" / ".cache" / "proxops" / "numba"
    assert chosen.stat().st_mode & 0o777 == 0o700  # created for this user alone
    said = capsys.readouterr().err
    assert f"not using {planted}" in said and "world-writable (mode 777)" in said

    monkeypatch.setenv("PROXOPS_AOT_DIR", str(planted))
    assert _aot.folder() is None  # never loaded from
    if os.getuid() == 0:  # only root can give a folder to another user
        theirs = tmp_path / "theirs"
        theirs.mkdir(mode=0o700)
        os.chown(theirs, 12345, 12345)
        monkeypatch.setenv("PROXOPS_AOT_DIR", str(theirs))
        assert _aot.folder() is None
        assert "owned by another user (uid 12345)" in capsys.readouterr().err


def test_a_build_whose_file_does_not_match_its_manifest_is_not_loaded(tmp_path, capsys, monkeypatch):
    """A planted or damaged module beside a manifest naming this machine's identity: never imported."""
    import json

    from proxops import _aot

    monkeypatch.setenv(_aot.WARNED, "")  # (not yet reported; and restored after, not left set for later tests)
    tag = _aot._tag(_aot.identity())
    so, manifest = _aot._paths(tmp_path, tag)
    so.write_bytes(b"\x7fELF planted")
    manifest.write_text(json.dumps({"identity": _aot.identity(), "sha256": "0" * 64, "exports": []}))
    assert _aot.load(tmp_path) is None
    said = capsys.readouterr().err
    assert "does not match the hash its manifest records" in said and "proxops compile" in said


# ---- a worker that dies, a plugin that raises inside a tune ------------------------------------------------------

@pytest.mark.slow
def test_a_worker_killed_mid_chunk_says_which_chunk_and_how_to_resume(tmp_path):
    path = plugin(tmp_path, "if nav.r_lvlh_m[0, 1] < 0.5:\n    import os, signal\n    os.kill(os.getpid(), signal.SIGKILL)")
    study = tmp_path / "s.toml"
    study.write_text(to_toml({**TINY, "archs": [{"name": "bad", "plugin": path}]}))
    out = tmp_path / "out"
    res = cli.invoke(app, ["study", str(study), "--out", str(out), "--workers", "2", "--no-report"])
    text = flat(res.output)
    assert res.exit_code == 2, text
    assert "a worker process died while running chunk chunk-000000000-000000001" in text
    assert "run the same command again to resume" in text and "--workers" in text and "--chunk-trials, now 2" in text


def test_a_plugin_raising_inside_a_tune_exits_2_naming_it(tmp_path):
    path = plugin(tmp_path, "raise ZeroDivisionError('gain')")
    path_text = (tmp_path / "bad.py").read_text().replace('@register("bad")',
                                                           '@register("bad", params=P)').replace(
        "import sys\n", "import sys\nfrom dataclasses import dataclass\n\n\n@dataclass(frozen=True)\nclass P:\n    k: float = 1.0\n")
    (tmp_path / "bad.py").write_text(path_text)
    study = tmp_path / "s.toml"
    study.write_text(to_toml({**TINY, "archs": [{"name": "bad", "plugin": path}]}))
    res = cli.invoke(app, ["tune", "bad", "--study", str(study), "--out", str(tmp_path / "t"), "--budget", "4",
                           "--pop-size", "4", "--workers", "1", "--space", "k=0.5:2"])
    text = flat(res.output)
    assert res.exit_code == 2, text
    assert f"controller 'bad' (plugin {path}) raised ZeroDivisionError" in text and "gain" in text
    assert "evaluations so far are kept" in text and "Traceback" not in text


def test_a_study_notes_model_settings_and_dispersions_no_cell_reads(tmp_path):
    study = tmp_path / "s.toml"
    study.write_text(to_toml({**TINY, "model": {"kalman_q_m2": 1e-5},
                              "dispersions": {"laser_rel_error": {"uniform": [0.0, 0.01]}}}))
    res = cli.invoke(app, ["study", str(study), "--out", str(tmp_path / "o"), "--workers", "1", "--no-report"])
    text = flat(res.output)
    assert res.exit_code == 0, text
    assert "note: kalman_q_m2, laser_rel_error are set but no cell's sensor and filter (exact/none) reads them" in text


# ---- the live viewer ---------------------------------------------------------------------------------------------

@pytest.mark.slow
def test_the_live_viewer_shows_a_plugin_error_in_the_page_and_the_terminal(tmp_path, capfd):
    pytest.importorskip("viser")
    import json
    import time

    from proxops.gnc import plugins
    from proxops.viewer.app import SceneViewer
    from proxops.viewer.track import LiveTrial

    path = plugin(tmp_path, "if nav.step[0] >= 40:\n    raise RuntimeError('<b>lost</b> the port')")
    plugins.load(path)
    live = LiveTrial(RunConfig(profile="physical", arch="bad", plugin=path), np.array([2.54, 1.27, 0.94]))
    viewer = SceneViewer(live.track, source=live, live=True, speed=100.0, state_file=tmp_path / "state.json")
    try:
        deadline = time.monotonic() + 20
        while json.loads((tmp_path / "state.json").read_text())["error"] is None:  # played by the player thread
            assert time.monotonic() < deadline, "the error never reached the page"
            time.sleep(0.05)
        state = json.loads((tmp_path / "state.json").read_text())
        assert f"controller 'bad' (plugin {path}) raised RuntimeError" in state["error"] and "at step 40" in state["error"]
        assert state["step"] == 39 and state["outcome"] == "running"  # the steps before it stay shown
        assert "&lt;b&gt;lost&lt;/b&gt; the port" in viewer._error_md.content
        assert viewer._player.is_alive() and not viewer.playing
        viewer.toggle_play()  # playing on does not call the controller again
        time.sleep(0.2)
        assert json.loads((tmp_path / "state.json").read_text())["step"] == 39
    finally:
        viewer.close()
    assert "proxops view: the live trial stopped after step 39" in capfd.readouterr().err


def test_the_viewer_websocket_refuses_other_sites_pages(tmp_path):
    viser = pytest.importorskip("viser")
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    from proxops.viewer.app import SceneViewer
    from proxops.viewer.track import run_trial

    viewer = SceneViewer(run_trial(RunConfig(profile="paper", max_time_s=5.0), np.array([2.54, 1.27, 0.94])))
    try:
        url = f"ws://127.0.0.1:{viewer.port}/"
        proto = [f"viser-v{viser.__version__}"]
        for origin in ("http://evil.example", f"http://127.0.0.1:{viewer.port + 1}", "null"):
            with pytest.raises(InvalidStatus, match="403"):
                connect(url, origin=origin, subprotocols=proto, open_timeout=5)
        for origin in (f"http://127.0.0.1:{viewer.port}", f"http://localhost:{viewer.port}", None):
            connect(url, origin=origin, subprotocols=proto, open_timeout=5).close()
    finally:
        viewer.close()


# ---- a controller that hangs -------------------------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("workers", ["1", "2"])
def test_a_hanging_plugin_stops_the_study_at_the_stall_timeout_naming_it(tmp_path, workers):
    import time

    path = plugin(tmp_path, "if nav.r_lvlh_m[0, 1] < 0.5:\n    import time\n    time.sleep(60)")
    study = tmp_path / "s.toml"
    study.write_text(to_toml({**TINY, "archs": [{"name": "bad", "plugin": path}], "max_time_s": 30.0}))
    out = tmp_path / "out"
    t0 = time.monotonic()
    res = cli.invoke(app, ["study", str(study), "--out", str(out), "--workers", workers, "--no-report",
                           "--stall-timeout", "2"])
    text = flat(res.output)
    assert res.exit_code == 2, text
    assert time.monotonic() - t0 < 30
    assert f"chunk chunk-000000000-000000001 (trials 0-1, controller 'bad', plugin {path}) made no progress for 2 s" in text
    assert "--stall-timeout (now 2 s)" in text and "run the same command again" in text
    if workers == "1":  # the other chunk (started first: it is the longer) finished and stays
        assert [r["trial_id"] for r in store.read_trials(out).to_pylist()] == [2, 3]


@pytest.mark.parametrize("top,words", [
    ("import time\ntime.sleep(60)\n", "did not finish importing within 1 s (line 2); it hangs"),
    ("raise KeyboardInterrupt\n", "failed to import (line 1): KeyboardInterrupt"),
])
def test_a_plugin_that_hangs_or_interrupts_itself_at_import_exits_2_naming_it(tmp_path, monkeypatch, top, words):
    from proxops.study import watchdog

    monkeypatch.setattr(watchdog, "DEFAULT_S", 1.0)
    path = tmp_path / "hangs.py"
    path.write_text(top + HEAD[len("import sys\n"):].replace("MEMORY", "{}") + "            return cmd\n\n    return Bad()\n")
    res = cli.invoke(app, ["run", "--controller", str(path)])
    text = flat(res.output)
    assert res.exit_code == 2, text
    assert f"plugin {path} {words}" in text
