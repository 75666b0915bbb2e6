"""The web viewer: derived series, the served scene tree, loopback binding, 404s and a real browser.

The browser test opens the page in headless Debian Chromium (WebGL through
SwiftShader), checks the picture is not blank and that the scene tree the server
holds at the shown step is the simulation's truth at that step.
"""

import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from browser_helpers import CHROMIUM
from proxops.sim import RunConfig, simulate
from proxops.viewer.track import LiveTrial, from_file, run_trial

R0_M = np.array([2.54, 1.27, 0.94])  # the paper's (254, 127, 94) cm condition
STEP = 600
CHROMIUM_ARGS = ["--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-sandbox", "--headless"]


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _truth(cfg, seed=0):
    res = simulate(cfg, R0_M[None, :], seed=seed, record=True)
    return res, res.trajectory


def _assert_tree_matches_truth(state, traj, k, port_m):
    nodes = state["tree"]["nodes"]
    truth = np.array([traj["x_m"][k], traj["y_m"][k], traj["z_m"][k]])
    est = np.array([traj["est_x_m"][k], traj["est_y_m"][k], traj["est_z_m"][k]])
    assert state["step"] == k
    assert np.allclose(nodes["/inspector"]["world_position_m"], truth, rtol=0, atol=1e-12)
    assert np.allclose(nodes["/estimate"]["world_position_m"], est, rtol=0, atol=1e-12)
    assert np.allclose(nodes["/target/port"]["world_position_m"], port_m, rtol=0, atol=1e-12)
    # the inspector's boresight (+x body) points at the port
    w, x, y, z = nodes["/inspector"]["world_wxyz"]
    boresight = np.array([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)])
    to_port = np.asarray(port_m) - truth
    assert np.allclose(boresight, to_port / np.linalg.norm(to_port), atol=1e-9)


# ---------------------------------------------------------------- series (no server)
@pytest.mark.parametrize("cfg", [RunConfig(), RunConfig(profile="paper", arch="reactive", sensor="laser", filter="kalman")])
def test_track_shows_the_recorded_burns_and_keeps_the_truth(cfg):
    res, traj = _truth(cfg, seed=3)
    tr = run_trial(cfg, R0_M, seed=3)
    assert tr.outcome == "docked" and tr.end_time_s == res.metrics["time_s"][0]
    assert np.array_equal(tr.r_lvlh_m[:, 0], traj["x_m"])
    # the shown fuel and burn count are the engine's, to the bit
    assert tr.dv_cum_l2_mps[-1] == res.metrics["fuel_l2_mps"][0]
    assert tr.dv_cum_l1_mps[-1] == res.metrics["fuel_l1_mps"][0]
    assert tr.burns_cum[-1] == res.metrics["n_burns"][0]
    assert [tr.mode_names[m] for m in tr.mode] == list(traj["mode"])


def test_deliberative_modes_change_only_when_the_controller_acts():
    # The recorded mode is the controller's own: it changes only at a step where the
    # controller was called (every call of the deliberative controller fires).
    traj = simulate(RunConfig(profile="paper"), np.array([[12.7, 1.27, 0.94]]), record=True).trajectory
    modes, fire = traj["mode"], traj["fire"]
    changed = np.flatnonzero(modes[1:] != modes[:-1]) + 1
    assert changed.size == 2  # homing -> closing -> final approach
    assert fire[changed].all()
    assert list(dict.fromkeys(modes)) == ["homing", "closing", "final approach"]


@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_replayed_file_shows_the_runs_fuel_and_burns_with_no_flags(tmp_path, suffix):
    from typer.testing import CliRunner

    from proxops.cli import app

    path = tmp_path / f"traj{suffix}"
    out = CliRunner().invoke(app, ["run", "--profile", "paper", "--ic", "254,127,94", "--seed", "4", "--json", "--trajectory", str(path)])
    assert out.exit_code == 0, out.output
    summary = json.loads(out.output.strip().splitlines()[-1])["summary"]
    tr = from_file(path, 0)  # no profile, seed or architecture given: the file says
    assert tr.cfg.profile == "paper" and tr.outcome == "docked"
    assert tr.dv_cum_l1_mps[-1] * 100 == summary["fuel_l1_cm_s"]
    assert tr.dv_cum_l2_mps[-1] * 100 == summary["fuel_l2_cm_s"]
    assert tr.burns_cum[-1] == summary["n_burns"]
    assert tr.end_time_s == summary["time_s"]
    with pytest.raises(KeyError, match="trial 7"):
        from_file(path, 7)


def test_live_trial_steps_the_engine_on_demand_and_equals_the_run():
    cfg = RunConfig(profile="paper", arch="reactive")
    live = LiveTrial(cfg, R0_M, seed=2)
    assert len(live.track) == 1 and live.track.outcome == "running"
    tr = live.advance_to(40)
    assert len(tr) == 41 and int(live.state.step[0]) == 41  # computed up to the shown step, not beyond
    while not live.finished:
        live.advance_to(len(live.track) + 500)
    whole = run_trial(cfg, R0_M, seed=2)
    assert live.track.outcome == whole.outcome == "docked"
    np.testing.assert_array_equal(live.track.r_lvlh_m, whole.r_lvlh_m)
    np.testing.assert_array_equal(live.track.dv_mps, whole.dv_mps)
    np.testing.assert_array_equal(live.track.mode, whole.mode)


def test_in_process_replay_serves_the_tree_of_the_shown_step(tmp_path):
    from proxops.viewer.app import SceneViewer

    cfg = RunConfig(profile="paper")
    _, traj = _truth(cfg)
    viewer = SceneViewer(run_trial(cfg, R0_M), state_file=tmp_path / "state.json")
    try:
        for k in (0, 17, len(viewer.track) - 1):
            viewer.show(k)
            state = json.loads((tmp_path / "state.json").read_text())
            _assert_tree_matches_truth(state, traj, k, cfg.resolved_profile().port_lvlh_m)
    finally:
        viewer.close()


def test_in_process_live_view_steps_as_it_shows(tmp_path):
    from proxops.viewer.app import SceneViewer

    cfg = RunConfig(profile="paper")
    _, traj = _truth(cfg)
    live = LiveTrial(cfg, R0_M)
    viewer = SceneViewer(live.track, source=live, state_file=tmp_path / "state.json")
    try:
        for k in (5, 300):
            viewer.show(k)
            assert int(live.state.step[0]) == k + 1
            state = json.loads((tmp_path / "state.json").read_text())
            _assert_tree_matches_truth(state, traj, k, cfg.resolved_profile().port_lvlh_m)
            assert state["outcome"] == "running"
        viewer.show(10**6)  # past the end: runs to the outcome and stops there
        state = json.loads((tmp_path / "state.json").read_text())
        assert state["outcome"] == "docked" and state["step"] == len(traj["t_s"]) - 1
    finally:
        viewer.close()


# ---------------------------------------------------------------- the served page (subprocess)
@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """`python -m proxops.viewer` (live trial, paused at STEP) on a free loopback port; stopped by its pid."""
    state = tmp_path_factory.mktemp("viewer") / "state.json"
    port = _free_port()
    cmd = [sys.executable, "-m", "proxops.viewer", "--port", str(port), "--paused", "--step", str(STEP), "--state-file", str(state)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 60
        while not state.exists():
            if proc.poll() is not None:
                pytest.fail(f"viewer exited with {proc.returncode}: {proc.stdout.read()}")
            if time.monotonic() > deadline:
                pytest.fail("viewer did not start within 60 s")
            time.sleep(0.1)
        yield {"url": f"http://127.0.0.1:{port}/", "port": port, "state": state, "pid": proc.pid}
    finally:
        os.kill(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()


def _status(url):
    try:
        with urllib.request.urlopen(url, timeout=10) as r:
            return r.status
    except urllib.error.HTTPError as e:
        return e.code


@pytest.mark.slow
def test_serves_the_page_and_404s_outside_the_assets(served):
    base = served["url"].rstrip("/")
    assert _status(base + "/") == 200
    for path in ("/no-such-file.js", "/../../../../etc/passwd", "/%2e%2e/%2e%2e/%2e%2e/etc/passwd", "/assets/", "/..%2f..%2fpyproject.toml"):
        assert _status(base + path) == 404, path


def test_binds_loopback_only(served):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect(("10.255.255.255", 1))  # no packet is sent: this only picks the outward interface
            ip = s.getsockname()[0]
        except OSError:
            ip = None
    if not ip or ip.startswith("127."):
        pytest.skip("no non-loopback interface to probe")
    with pytest.raises(OSError):
        socket.create_connection((ip, served["port"]), timeout=2).close()


def _chromium_or_skip():
    pw = pytest.importorskip("playwright.sync_api")
    if not Path(CHROMIUM).exists():
        pytest.skip("Debian chromium is not installed (apt-get install -y chromium)")
    return pw


@pytest.mark.slow
def test_browser_shows_a_scene_that_matches_the_truth(served, tmp_path):
    pw = _chromium_or_skip()
    with pw.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 720})
            page.goto(served["url"])
            page.wait_for_selector("canvas", timeout=60_000)
            deadline = time.monotonic() + 60
            while json.loads(served["state"].read_text())["clients"] < 1:
                assert time.monotonic() < deadline, "the page never connected to the server"
                time.sleep(0.2)
            page.wait_for_timeout(4000)  # let the scene messages arrive and a few frames render
            shot = tmp_path / "viewer.png"
            page.screenshot(path=str(shot))
            canvas = page.locator("canvas").first.bounding_box()
        finally:
            browser.close()
    out_dir = os.environ.get("PROXOPS_SCREENSHOT_DIR")
    if out_dir:
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        (Path(out_dir) / "viewer.png").write_bytes(shot.read_bytes())
    from PIL import Image

    img = np.asarray(Image.open(shot).convert("L"), dtype=np.float64)
    x0, y0 = int(canvas["x"]), int(canvas["y"])
    region = img[y0 : y0 + int(canvas["height"]), x0 : x0 + int(canvas["width"])]
    assert region.size > 0 and region.std() > 10.0, f"blank scene (std {region.std():.2f})"
    # The tree the server holds at the shown step is the simulation's truth at that step.
    state = json.loads(served["state"].read_text())
    cfg = RunConfig()
    _, traj = _truth(cfg)
    _assert_tree_matches_truth(state, traj, STEP, cfg.resolved_profile().port_lvlh_m)
    assert state["mode"] == traj["mode"][STEP] == "closing"
    assert state["outcome"] == "running"  # live: the engine has stepped only as far as the shown step


def test_the_simulation_runs_without_the_viewer():
    """Zero cost when no viewer is attached: the engine never imports the viewer, and the CLI loads viser only for `view`."""
    code = (
        "import sys, proxops.sim; bad = [m for m in ('viser', 'proxops.viewer', 'playwright') if m in sys.modules]; "
        "import proxops.cli; bad += [m for m in ('viser', 'playwright') if m in sys.modules]; sys.exit(str(bad) if bad else 0)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_replay_from_study_folder(tmp_path):
    """`proxops view DIR --trial ID`: the stored trajectory if kept, else a re-run from the seed."""
    from proxops.study import executors, runner, store
    from proxops.study.spec import from_dict
    from proxops.viewer.track import from_study, run_trial

    spec = from_dict({
        "name": "view", "archs": ["deliberative"], "max_time_s": 300.0,
        "grid": {"approach_cm": [254.0], "lateral_cm": [0.0, 127.0], "cross_cm": [94.0]},
        "sensors": [{"sensor": "laser", "filter": "kalman", "trials": 2}],
    })
    runner.run_study(spec, tmp_path / "s", executors.InlineExecutor())
    rows = {r["trial_id"]: r for r in store.read_trials(tmp_path / "s").to_pylist()}
    stored_ids = set(store.connect(tmp_path / "s").execute("SELECT DISTINCT trial_id FROM trajectories").fetchnumpy()["trial_id"].tolist())
    assert stored_ids == {2}  # first trial at (254, 127, 94)
    for trial in (2, 1):  # stored, then re-run from its seed
        track = from_study(tmp_path / "s", trial)
        row = rows[trial]
        assert track.outcome == row["outcome_name"] == "docked"
        assert track.end_time_s == pytest.approx(row["time_s"])
        again = run_trial(track.cfg, np.array([row["x0_m"], row["y0_m"], row["z0_m"]]), seed=row["seed"], trial=trial,
                          draw_id=row["draw_id"])
        np.testing.assert_array_equal(again.r_lvlh_m, track.r_lvlh_m)


def _flat(output: str) -> str:
    return " ".join(output.translate({ord(c): " " for c in "│╭╮╰╯─"}).split())


def _without(d: dict, key: str) -> dict:
    return {k: v for k, v in d.items() if k != key}


@pytest.mark.parametrize("edit,words", [
    (lambda m: {**m, "colour": "red"}, "unknown key(s) 'colour'"),
    (lambda m: {**m, "config": {**m["config"], "wobble": 1}}, "unknown config key(s) 'wobble'"),
    (lambda m: {**m, "config": {**m["config"], "profile": 5}}, "config.profile 5, not text"),
    (lambda m: {**m, "config": {**m["config"], "sensor": "sonar"}}, "config.sensor 'sonar', not one of"),
    (lambda m: {**m, "config": {**m["config"], "dt_s": "fast"}}, "config.dt_s 'fast'"),
    (lambda m: {**m, "seed": "seven"}, "seed 'seven'"),
    (lambda m: {**m, "mode_names": "coast"}, "mode_names 'coast'"),
    (lambda m: {**m, "config": None}, "config None, not an object"),
    (lambda m: {**m, "trials": {"0": {**m["trials"]["0"], "time_s": None}}}, "has trial 0 as"),
    (lambda m: [m], "is a JSON list, not an object"),
    (lambda m: _without(m, "trials"), "has no 'trials'"),
    (lambda m: {**m, "trials": {}}, "records no trials"),
    ("{ not json", "is not JSON"),
])
def test_view_of_a_file_with_a_bad_description_exits_2_naming_the_file(tmp_path, monkeypatch, edit, words):
    from typer.testing import CliRunner

    import proxops.viewer.app as viewer_app
    from proxops.cli import app

    def refuse(*_args, **_kwargs):
        raise AssertionError("a bad description must be refused before anything is served")

    monkeypatch.setattr(viewer_app, "SceneViewer", refuse)
    cli = CliRunner()
    path = tmp_path / "traj.csv"
    res = cli.invoke(app, ["run", "--trajectory", str(path)])
    assert res.exit_code == 0, res.output
    side = tmp_path / "traj.csv.json"
    side.write_text(edit if isinstance(edit, str) else json.dumps(edit(json.loads(side.read_text()))))
    before = sorted(p.name for p in tmp_path.iterdir())
    res = cli.invoke(app, ["view", str(path), "--state-file", str(tmp_path / "state.json")])
    text = _flat(res.output)
    assert res.exit_code == 2, res.output
    assert words in text and "traj.csv" in text and "Traceback" not in text, res.output
    assert sorted(p.name for p in tmp_path.iterdir()) == before


@pytest.mark.parametrize("speed,shown", [(20.0, "20x"), (0.5, "0.5x"), (25.0, "25x")])
def test_the_speed_menu_shows_the_speed_it_plays_at(speed, shown):
    """--speed 20 (not on the menu's list) plays at 20x and the menu says 20x, among the usual choices."""
    from proxops.viewer.app import SceneViewer

    cfg = RunConfig(profile="paper")
    viewer = SceneViewer(run_trial(cfg, R0_M), speed=speed)
    try:
        assert viewer._speed.value == shown and viewer.speed == speed
        assert {"1x", "5x", "10x", "25x", "100x", shown} == set(viewer._speed.options)
    finally:
        viewer.close()


def test_the_viewer_draws_the_keep_out_sphere_the_corridor_and_the_hold_points(tmp_path):
    """A far-range trial's scene: the keep-out sphere and the approach corridor of its profile, the hold points given
    (a study's start groups), all in view of the overview camera."""
    from proxops.viewer.app import SceneViewer, corridor_segments

    cfg = RunConfig(approach="vbar", max_time_s=5.0, params=(("approach_cone_range_m", 300.0),))
    holds = [("vbar-1km", np.array([0.0, 1000.0, 0.0])), ("rbar-250m", np.array([250.0, 0.0, 0.0]))]
    prof = cfg.resolved_profile()
    viewer = SceneViewer(run_trial(cfg, np.array([0.0, 40.0, 0.0])), state_file=tmp_path / "state.json", hold_points=holds)
    try:
        viewer.show(3)
        refs = json.loads((tmp_path / "state.json").read_text())["references"]
        h = viewer.reference_handles
        assert refs["keepout"]["radius_m"] == prof.keepout_radius_m == h["/references/keepout"].radius
        assert tuple(h["/references/keepout"].position) == (0.0, 0.0, 0.0)
        port = np.asarray(prof.port_lvlh_m)
        assert refs["corridor"]["apex_m"] == port.tolist() and refs["corridor"]["range_m"] == 300.0
        np.testing.assert_allclose(h["/references/corridor"].points, corridor_segments(port, prof.approach_cone_deg, 300.0),
                                   rtol=1e-6, atol=1e-6)  # sent as float32
        assert [p["name"] for p in refs["hold_points"]] == ["vbar-1km", "rbar-250m"]
        for i, (_, r) in enumerate(holds):
            np.testing.assert_allclose(h[f"/references/hold_{i}"].position, r)
        assert viewer.server.initial_camera.far > 1000.0  # the hold point 1 km out is inside the view
    finally:
        viewer.close()


def test_the_corridor_is_the_approach_cone_about_the_docking_axis():
    from proxops.viewer.app import corridor_segments

    port = np.array([0.0, 0.127, 0.0])
    segs = corridor_segments(port, 30.0, 300.0)
    pts = segs.reshape(-1, 3)
    rel = pts - port
    d = np.linalg.norm(rel, axis=1)
    far = d > 1e-9
    angle = np.degrees(np.arccos(rel[far, 1] / d[far]))  # from the +y docking axis
    np.testing.assert_allclose(angle, 30.0, atol=1e-9)  # every drawn point on the cone's surface
    assert {round(x, 6) for x in d[far]} == {150.0, 300.0}
    assert np.sum(np.all(np.isclose(segs[:, 0], port), axis=1)) == 8  # eight generators from the apex
