"""Start groups (`[[starts]]`): one study holds initial states drawn about several hold points, each group on its own
approach; bad groups exit 2 naming the field and the file; the `far-range` study; its report section and figure."""

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from proxops.cli import app
from proxops.profiles import APPROACH_PORTS_M
from proxops.study import executors, runner, store
from proxops.study.spec import SpecError, builtin, from_dict, load
from toml_helpers import to_toml

cli = CliRunner()

VBAR = {"name": "vbar-far", "approach": "vbar", "sampler": "uniform", "n": 3, "center_cm": [0.0, 5000.0, 0.0],
        "half_width_cm": [300.0, 800.0, 200.0]}
RBAR = {"name": "rbar-near", "approach": "rbar", "sampler": "sobol", "n": 2, "center_cm": [1500.0, 0.0, 0.0],
        "half_width_cm": [200.0, 150.0, 100.0], "velocity_sigma_cm_s": [0.05, 0.05, 0.05]}
SMALL = {"name": "two-holds", "seed": 5, "archs": ["lqr"], "max_time_s": 30.0, "chunk_trials": 4,
         "sensors": [{"sensor": "exact", "trials": 2}], "starts": [VBAR, RBAR]}


def test_group_starts_lie_in_their_boxes_and_fly_their_approach():
    spec = from_dict(SMALL)
    assert spec.n_states == 5 and spec.n_trials == 10
    ics = spec.initial_conditions_cm()
    for g, sl in ((VBAR, slice(0, 3)), (RBAR, slice(3, 5))):
        off = np.abs(ics[sl] - np.array(g["center_cm"]))
        assert np.all(off <= np.array(g["half_width_cm"]))  # inside the group's box about its hold point
        assert np.all(off > 0)  # and drawn, not the hold point itself
    v0 = spec.initial_velocities_cm_s()
    assert np.all(v0[:3] == 0) and np.all(v0[3:] != 0)  # each group its own velocity sigma
    tasks = runner.plan(spec)
    seen = {}
    for t in tasks:
        assert t.start in ("vbar-far", "rbar-near")
        assert t.cfg.approach == {"vbar-far": "vbar", "rbar-near": "rbar"}[t.start]
        np.testing.assert_array_equal(t.r0_m, ics[t.ic_index] / 100.0)
        seen.setdefault(t.start, set()).update(t.ic_index.tolist())
    assert seen == {"vbar-far": {0, 1, 2}, "rbar-near": {3, 4}}
    ids = np.concatenate([t.trial_ids for t in tasks])
    assert sorted(ids.tolist()) == list(range(10))


def test_two_groups_with_the_same_dispersion_draw_different_states():
    twin = {**VBAR, "name": "twin"}
    for sampler in ("uniform", "normal", "lhs", "sobol"):
        width = {"sigma_cm": [300.0, 800.0, 200.0]} if sampler == "normal" else {"half_width_cm": [300.0, 800.0, 200.0]}
        a = {k: v for k, v in VBAR.items() if k != "half_width_cm"} | {"sampler": sampler} | width
        b = {**a, "name": "twin"}
        ics = from_dict({**SMALL, "starts": [a, b]}).initial_conditions_cm()
        assert not np.allclose(ics[:3], ics[3:]), sampler
    assert twin["center_cm"] == VBAR["center_cm"]


def test_a_study_without_start_groups_keeps_its_states_and_digest():
    # the digests of main before start groups existed (f2bc0a3): every existing study keeps its folder and results
    assert builtin("paper").digest() == "7b0ed4b7ac34e0a7"
    assert builtin("quick").digest() == "f506008e320de4fd"
    drawn = from_dict({"name": "d", "archs": ["lqr"], "sensors": [{"sensor": "exact", "trials": 1}],
                       "ics": {"sampler": "sobol", "n": 4, "center_cm": [762.0, 0.0, 0.0], "half_width_cm": [508.0, 127.0, 94.0]}})
    assert drawn.digest() == "eac43be4cd578e24"
    np.testing.assert_array_equal(drawn.initial_conditions_cm()[0],
                                  [1163.4912083223462, -45.79466478340328, -45.30351535230875])
    assert "starts" not in json.loads(drawn.canonical_json())


BAD = [
    ({"starts": [{**VBAR, "colour": "red"}]}, "starts.0.colour"),
    ({"starts": [{**VBAR, "n": "3"}]}, "starts.0.n"),
    ({"starts": [VBAR, {**RBAR, "sampler": "grid"}]}, "starts.1.sampler"),
    ({"starts": [{k: v for k, v in VBAR.items() if k != "center_cm"}]}, "starts.0.center_cm"),
    ({"starts": [{**VBAR, "approach": "hbar"}]}, "starts.0.approach"),
    ({"starts": [{**VBAR, "half_width_cm": [1.0, 2.0]}]}, "starts.0.half_width_cm"),
    ({"starts": [VBAR, {**RBAR, "name": "vbar-far"}]}, "starts"),
    ({"grid": {"approach_cm": [254.0], "lateral_cm": [0.0], "cross_cm": [0.0]}}, "starts"),
    ({"sensors": [{"sensor": "exact", "trials": 2, "approach": "vbar"}]}, "sensors.0.approach"),
    ({"starts": [{**RBAR, "center_cm": [0.0, 0.0, 0.0], "half_width_cm": [1.0, 1.0, 1.0]}]}, "starts"),  # keep-out
    ({"trajectory_ics_cm": [[1500.0, 0.0, 0.0]]}, "trajectory_ics_cm"),
]


@pytest.mark.parametrize("change,field", BAD)
def test_a_bad_start_group_exits_2_naming_the_field_and_the_file(tmp_path, change, field):
    p = tmp_path / "bad.toml"
    p.write_text(to_toml({**SMALL, **change}))
    out = tmp_path / "out"
    res = cli.invoke(app, ["study", str(p), "--out", str(out)])
    assert res.exit_code == 2, res.output
    text = " ".join(res.output.split())
    assert f"field '{field}'" in text and "bad.toml" in text
    assert not out.exists()


def test_the_toml_form_of_start_groups_is_the_same_study(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(to_toml(SMALL))
    assert load(p).canonical_json() == from_dict(SMALL).canonical_json()
    assert load(p).digest() == from_dict(SMALL).digest()


def test_same_seed_same_rows_whatever_the_chunking_and_each_row_names_its_group(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    runner.run_study(from_dict(SMALL), a, executors.InlineExecutor())
    runner.run_study(from_dict({**SMALL, "chunk_trials": 3}), b, executors.InlineExecutor())
    rows_a, rows_b = store.read_trials(a).to_pylist(), store.read_trials(b).to_pylist()
    assert rows_a == rows_b and len(rows_a) == 10
    cols = list(rows_a[0])
    assert cols[cols.index("approach") + 1] == "start"
    ics = from_dict(SMALL).initial_conditions_cm() / 100.0
    for r in rows_a:
        assert r["start"] == ("vbar-far" if r["ic_index"] < 3 else "rbar-near")
        assert r["approach"] == ("vbar" if r["start"] == "vbar-far" else "rbar")
        np.testing.assert_allclose([r["x0_m"], r["y0_m"], r["z0_m"]], ics[r["ic_index"]], rtol=0, atol=0)
    other = from_dict({**SMALL, "seed": 6}).initial_conditions_cm()
    assert not np.allclose(other, ics * 100.0)
    stored, fresh = runner.rerun_trial(a, 7)  # a trial re-runs alone from its row, group and all
    assert fresh["start"] == stored["start"] == "rbar-near" and fresh["xf_m"] == stored["xf_m"]


def test_far_range_is_declared_from_both_hold_points_on_perturbed_truth():
    spec = builtin("far-range")
    holds = {g.name: (spec.start_approach(g), np.array(g.center_cm) / 100.0) for g in spec.starts}
    assert set(holds) == {"vbar-1km", "rbar-250m"}
    approach, c = holds["vbar-1km"]
    assert approach == "vbar" and c.tolist() == [0.0, 1000.0, 0.0]
    approach, c = holds["rbar-250m"]
    assert approach == "rbar" and c.tolist() == [250.0, 0.0, 0.0]
    assert spec.model["truth_model"] == "j2" and spec.model["atmosphere_density_kg_per_m3"] == 2.4e-11
    assert spec.model["chaser_ballistic_m2_per_kg"] == 0.015 and spec.model["target_ballistic_m2_per_kg"] == 0.01
    assert [(c.sensor, c.filter) for c in spec.sensors] == [("lidar", "cw-kalman")]
    assert [a.name for a in spec.archs] == ["deliberative", "glideslope", "hybrid", "lqr"]
    # 1 km at the approach speed of 2.54 cm/s is 39,370 s; the farthest drawn start is 50 m farther
    assert spec.max_time_s > (1050.0 / 0.0254) * 1.1
    assert spec.model["approach_cone_range_m"] >= 250.0 * 1.1  # the corridor's range covers the R-bar hold point


def test_the_far_range_example_file_is_the_built_in_study():
    from pathlib import Path

    assert load(Path(__file__).parents[1] / "examples" / "far-range" / "study.toml").digest() == builtin("far-range").digest()


def test_study_trials_option_sets_every_cells_trials_and_writes_nothing(tmp_path):
    from proxops.cli import _study_spec

    out = tmp_path / "out"
    spec = _study_spec("far-range", out, None, None, None, None, None, 5)
    assert [c.trials for c in spec.sensors] == [5] and spec.n_trials == 5 * builtin("far-range").n_trials
    assert spec.digest() != builtin("far-range").digest()
    assert not out.exists()


def _tiny_far_range() -> dict:
    d = builtin("far-range").model_dump(mode="json")
    d["starts"] = [{**g, "n": 1} for g in d["starts"]]
    return {**d, "max_time_s": 20.0, "archs": ["lqr", "glideslope"]}


@pytest.mark.slow
def test_far_range_at_a_tiny_size_runs_and_reports_its_start_groups(tmp_path):
    from proxops.report.build import build_report, load_report
    from proxops.viewer.track import hold_points

    out = tmp_path / "far"
    spec = from_dict(_tiny_far_range())
    runner.run_study(spec, out, executors.InlineExecutor())
    rows = store.read_trials(out).to_pylist()
    assert sorted((r["label"], r["start"], r["approach"]) for r in rows) == sorted(
        (lab, s, a) for lab in ("lqr", "glideslope") for s, a in (("vbar-1km", "vbar"), ("rbar-250m", "rbar")))
    build_report(out, workers=1)
    rep = load_report(out)
    got = {(r["label"], r["start"]): r for r in rep["starts"]}
    assert set(got) == {(r["label"], r["start"]) for r in rows}
    for r in rows:  # each row counted once, in its own group's cell
        c = got[(r["label"], r["start"])]
        assert c["n_trials"] == 1 and c["n_timeout"] == (r["outcome_name"] == "timeout")
        assert c["n_corridor"] == (r["n_cone_violations"] > 0) and c["capture_rate_ci95"][0] <= c["capture_rate"]
        assert c["n_unsafe"] == (r["n_unsafe_steps"] > 0)
    assert len(rep["figures"]["starts"]) == 1 and "corridor" in rep["figures"]["starts"][0]
    html = (out / "report.html").read_text()
    assert "id='starts'" in html and "rbar-250m (rbar)" in html and "keep-out entries" in html
    assert "free drift over 1.0 orbits out of a 50.0 m sphere" in html  # the study's passive-safety settings named
    # a folder written before passive safety was recorded: no counts, no error
    import duckdb

    from proxops.report.starts import start_stats

    old = duckdb.connect()
    old.register("trials", store.read_trials(out).drop(["n_unsafe_steps", "t_first_unsafe_s"]))
    cells = start_stats(old, store.read_manifest(out)["study"])
    assert len(cells) == len(rep["starts"]) and all(c["n_unsafe"] is None and c["unsafe_s"] is None for c in cells)
    assert [(n, r.tolist()) for n, r in hold_points(out)] == [("vbar-1km", [0.0, 1000.0, 0.0]), ("rbar-250m", [250.0, 0.0, 0.0])]


def test_the_approach_figure_draws_the_corridor_the_keep_out_sphere_and_the_hold_point():
    import matplotlib.pyplot as plt

    from proxops.report import figures

    port = np.asarray(APPROACH_PORTS_M["vbar"])
    path = np.stack([np.zeros(50), np.linspace(40.0, 0.2, 50), np.zeros(50)], axis=1)
    g = {"name": "hold", "approach": "vbar", "hold_point_m": np.array([0.0, 40.0, 0.0]), "half_width_m": np.array([1.0, 2.0, 1.0]),
         "port_m": port, "paths": {"lqr": path}}
    geometry = {"cone_deg": 20.0, "cone_range_m": 30.0, "keepout_radius_m": 0.1143}
    fig, ax = plt.subplots()
    side = np.array([1.0, 0.0, 0.0])
    figures._approach_panel(ax, g, geometry, port, port / np.linalg.norm(port), side, (1, 0), {"lqr": "k"}, close=False)
    cone = [ln for ln in ax.lines if ln.get_linestyle() == "--"][0].get_xydata()  # (y, x) points
    rel = cone - [port[1], port[0]]
    dist = np.hypot(rel[:, 0], rel[:, 1])
    rim = rel[dist > 1e-9]
    assert np.allclose(np.hypot(rim[:, 0], rim[:, 1]), 30.0)
    assert math.degrees(np.max(np.arctan2(np.abs(rim[:, 1]), rim[:, 0]))) == pytest.approx(20.0)
    circle = [p for p in ax.patches if isinstance(p, plt.Circle)][0]
    assert circle.get_radius() == 0.1143 and tuple(circle.center) == (0.0, 0.0)
    stars = [ln for ln in ax.lines if ln.get_marker() == "*"]
    assert stars and tuple(stars[0].get_xydata()[0]) == (40.0, 0.0)
    plt.close(fig)
    assert figures.approach_figure([g], geometry, "t") is not None
    assert figures.approach_figure([{**g, "paths": {}}], geometry, "t") is None


def test_far_range_refuses_what_it_cannot_fly():
    d = _tiny_far_range()
    with pytest.raises(SpecError, match="starts.0.sampler"):
        from_dict({**d, "starts": [{**d["starts"][0], "sampler": "grid"}]})
