"""The testbed surface: named model parameters, drawn initial states and dispersions, controller plugins and their
parameter models, and the bad input each of them can meet (exit 2 naming the file and field, nothing written)."""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from proxops import params, profiles
from proxops.cli import app
from proxops.cw import MU_EARTH_M3PS2
from proxops.sim import RunConfig, simulate
from proxops.study import executors, runner, store
from proxops.study.spec import SpecError, from_dict
from toml_helpers import to_toml

cli = CliRunner()
R0 = np.array([[2.54, 1.27, 0.94]])

DRAWN = {
    "name": "drawn", "seed": 5, "archs": ["deliberative"],
    "ics": {"sampler": "uniform", "n": 6, "center_cm": [762.0, 0.0, 0.0], "half_width_cm": [508.0, 127.0, 94.0]},
    "sensors": [{"sensor": "laser", "trials": 2}],
}

PLUGIN = '''
from dataclasses import dataclass
import numpy as np
from proxops.gnc.controllers import register
from proxops.gnc.records import Command

@dataclass(frozen=True)
class HopParams:
    speed_mps: float = 0.01

    def __post_init__(self):
        if not 0 < self.speed_mps <= 0.05:
            raise ValueError("speed_mps must lie in (0, 0.05]")

@register("{name}", params=HopParams)
def make(ctx):
    p = ctx.params or HopParams()
    port = np.asarray(ctx.port_lvlh_m)

    class Hop:
        name = "{name}"
        def init_memory(self, n):
            return {}
        def command(self, nav, memory):
            n = nav.r_lvlh_m.shape[0]
            d = port - np.nan_to_num(nav.r_lvlh_m)
            dist = np.linalg.norm(d, axis=1, keepdims=True)
            v = np.minimum(p.speed_mps, 0.05 * dist) * d / np.maximum(dist, 1e-9)
            return Command(v, nav.valid.copy(), np.full(n, 10), np.zeros(n, np.int8))
    return Hop()
'''


def flat(output: str) -> str:
    """The output's words on one line, without the error box's frame."""
    return " ".join(output.translate({ord(c): " " for c in "│╭╮╰╯─"}).split())


def write_plugin(folder: Path, name: str) -> Path:
    path = folder / f"{name.replace('-', '_')}.py"
    path.write_text(PLUGIN.replace("{name}", name))
    return path


# ---- named parameters
def test_every_issue_named_parameter_is_listed_with_unit_and_meaning():
    res = cli.invoke(app, ["params", "--json"])
    assert res.exit_code == 0, res.output
    rows = {r["name"]: r for r in json.loads(res.output)}
    for name in ("mean_motion_radps", "altitude_km", "dt_s", "max_time_s", "laser_error", "thruster_error", "min_impulse_mps",
                 "max_dv_per_axis_mps", "imu_vrw_mps_per_sqrt_s", "capture_radius_m", "contact_speed_max_mps",
                 "keepout_radius_m", "approach_cone_deg", "kalman_q_m2", "camera_sigma_scale"):
        assert rows[name]["unit"] and rows[name]["meaning"] and rows[name]["range"].startswith(("[", "(")), name
    assert rows["capture_radius_m"]["value"] == pytest.approx(0.01)
    paper = {r["name"] for r in json.loads(cli.invoke(app, ["params", "--profile", "paper", "--json"]).output)}
    assert "capture_l1_m" in paper and "capture_radius_m" not in paper  # each profile lists what its models have


@pytest.mark.parametrize("profile", ["physical", "paper"])
def test_the_params_table_prints_every_kind_of_value(profile):
    """The table (not --json) prints numbers, flags and text values (a background name) alike; a number format on text once crashed it."""
    res = cli.invoke(app, ["params", "--profile", profile, "--set", "camera_background=stars"], terminal_width=240)
    assert res.exit_code == 0, res.output
    row = next(line for line in res.output.splitlines() if "camera_background" in line)
    assert "stars" in row
    assert "true" in next(line for line in res.output.splitlines() if "camera_motion_blur" in line)


def test_altitude_sets_the_mean_motion_of_that_circular_orbit():
    prof = profiles.PHYSICAL.with_params({"altitude_km": 500.0})
    assert prof.n_radps == pytest.approx(math.sqrt(MU_EARTH_M3PS2 / (6_378_137.0 + 500e3) ** 3), rel=1e-12)
    assert params.values(prof)["altitude_km"] == pytest.approx(500.0)


def test_a_set_parameter_changes_the_run_it_names():
    base = simulate(RunConfig(sensor="exact"), R0, seed=1)
    looser = simulate(RunConfig(sensor="exact", params=(("capture_radius_m", 0.05),)), R0, seed=1)
    assert base.outcome[0] == looser.outcome[0] == 1
    assert looser.metrics["time_s"][0] < base.metrics["time_s"][0]  # captured earlier with a larger radius
    assert 0.01 < looser.metrics["miss_l2_m"][0] <= 0.05


def test_a_dispersed_value_acts_like_the_same_value_set_for_the_whole_run():
    values = np.array([0.02, 0.3, 0.12])
    cfg = RunConfig(sensor="laser", filter="kalman")
    disp = simulate(cfg, np.repeat(R0, 3, axis=0), seed=4, params={"laser_error": values, "thruster_error": values / 10})
    for i, v in enumerate(values):
        one = simulate(RunConfig(sensor="laser", filter="kalman", params=(("laser_error", v), ("thruster_error", v / 10))),
                       R0, seed=4, trial_ids=[i])
        for m in ("fuel_l1_mps", "time_s", "n_burns", "closest_approach_m"):
            assert one.metrics[m][0] == disp.metrics[m][i], (m, i)
    assert len(set(disp.metrics["fuel_l1_mps"].tolist())) == 3


def test_whole_run_parameters_cannot_be_dispersed():
    with pytest.raises(params.ParamError, match="cannot differ per trial"):
        simulate(RunConfig(), R0, params={"dt_s": np.array([0.1])})


@pytest.mark.parametrize("setting,words", [
    ("laser_eror=0.1", "unknown model parameter 'laser_eror'"),
    ("laser_error=7", "out of range"),
    ("laser_error=abc", "expected a number"),
    ("capture_radius_m=true", "must be a number"),
    ("capture_l1_m=0.01", "does not exist in the physical profile"),
    ("noequals", "NAME=VALUE"),
])
def test_run_refuses_bad_settings_naming_them(tmp_path, setting, words):
    res = cli.invoke(app, ["run", "--set", setting, "--trajectory", str(tmp_path / "t.parquet")])
    assert res.exit_code == 2 and "--set" in res.output and words in flat(res.output), res.output
    assert list(tmp_path.iterdir()) == []


def test_run_takes_an_initial_velocity_and_the_vbar_axis():
    res = cli.invoke(app, ["run", "--json", "--per-trial", "--v0", "0,0.5,0", "--approach", "vbar", "--ic", "127,254,94"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert out["initial_state"]["vy0_mps"] == 0.005 and out["approach"] == "vbar"
    row = out["trials"][0]
    assert row["vy0_mps"] == 0.005 and row["outcome_name"] == "docked"
    assert row["yf_m"] > 0.1 and abs(row["xf_m"]) < 0.02  # docked at the +y port
    alone = simulate(RunConfig(approach="vbar"), np.array([[1.27, 2.54, 0.94]]), np.array([[0.0, 0.005, 0.0]]))
    assert alone.metrics["fuel_l1_mps"][0] == row["fuel_l1_mps"]


# ---- drawn initial states
@pytest.mark.parametrize("sampler", ["uniform", "lhs", "sobol", "normal"])
def test_drawn_states_lie_where_their_sampler_puts_them(sampler):
    ics = {"sampler": sampler, "n": 64, "center_cm": [762.0, 10.0, 0.0]}
    ics |= {"sigma_cm": [50.0, 20.0, 10.0]} if sampler == "normal" else {"half_width_cm": [508.0, 127.0, 94.0]}
    spec = from_dict({**DRAWN, "ics": ics})
    r = spec.initial_conditions_cm()
    assert r.shape == (64, 3)
    if sampler == "normal":
        assert np.all(np.abs(r.mean(axis=0) - [762, 10, 0]) < 4 * np.array([50, 20, 10]) / 8)
    else:
        assert np.all(np.abs(r - [762, 10, 0]) <= [508, 127, 94])
        u = (r - ([762, 10, 0] - np.array([508, 127, 94]))) / (2 * np.array([508, 127, 94]))
        if sampler in ("lhs", "sobol"):  # stratified: each of 8 bins per axis holds 8 of the 64 points
            for k in range(3):
                assert np.all(np.bincount((u[:, k] * 8).astype(int), minlength=8) == 8)
    assert np.array_equal(r, from_dict({**DRAWN, "ics": ics}).initial_conditions_cm())  # the seed fixes them
    assert not np.array_equal(r, from_dict({**DRAWN, "seed": 6, "ics": ics}).initial_conditions_cm())


def test_per_state_draws_do_not_depend_on_how_many_states_are_drawn():
    few = from_dict({**DRAWN, "ics": {**DRAWN["ics"], "n": 3, "velocity_sigma_cm_s": [0.1, 0.1, 0.1]}})
    many = from_dict({**DRAWN, "ics": {**DRAWN["ics"], "n": 9, "velocity_sigma_cm_s": [0.1, 0.1, 0.1]}})
    assert np.array_equal(few.initial_conditions_cm(), many.initial_conditions_cm()[:3])
    assert np.array_equal(few.initial_velocities_cm_s(), many.initial_velocities_cm_s()[:3])


def test_labels_of_one_controller_share_every_draw(tmp_path):
    spec = from_dict({**DRAWN, "archs": [{"name": "deliberative"}, {"name": "deliberative", "label": "again"}],
                      "dispersions": {"laser_error": {"uniform": [0.05, 0.2]}}})
    runner.run_study(spec, tmp_path / "s", executors.InlineExecutor())
    rows = store.read_trials(tmp_path / "s").to_pylist()
    by = {}
    for r in rows:
        by.setdefault(r["label"], {})[r["draw_id"]] = r
    assert len(by["deliberative"]) == 12 and by["deliberative"].keys() == by["again"].keys()
    skip = {"trial_id", "label"}
    for d, a in by["deliberative"].items():
        assert {k: v for k, v in a.items() if k not in skip} == {k: v for k, v in by["again"][d].items() if k not in skip}
    fuels = {r["fuel_l1_mps"] for r in by["deliberative"].values()}
    assert len(fuels) == 12  # and the trials differ among themselves


# ---- bad study files: exit 2 naming the file and the field, nothing written
BAD = [
    ({"model": {"laser_eror": 0.1}}, "model.laser_eror"),
    ({"model": {"laser_error": "big"}}, "model.laser_error"),
    ({"model": {"keepout_radius_m": -1.0}}, "model.keepout_radius_m"),
    ({"model": {"dt_s": 0.2}, "dt_s": 0.1}, "model.dt_s"),
    ({"dispersions": {"laser_error": {"uniform": [0.2, 0.1]}}}, "dispersions.laser_error"),
    ({"dispersions": {"laser_error": {"uniform": [0.1, 3.0]}}}, "dispersions.laser_error"),
    ({"dispersions": {"thruster_error": {"normal": [0.0, 0.1]}}}, "dispersions.thruster_error"),
    ({"dispersions": {"altitude_km": {"uniform": [400.0, 500.0]}}}, "dispersions.altitude_km"),
    ({"ics": {"sampler": "sobol", "n": 8, "center_cm": [762.0, 0.0, 0.0]}}, "half_width_cm"),
    ({"ics": {"sampler": "halton", "n": 8}}, "ics.sampler"),
    ({"ics": {"sampler": "uniform", "n": 8, "center_cm": [0.0, 0.0, 0.0], "half_width_cm": [5.0, 5.0, 5.0]}}, "keep-out"),
    ({"archs": [{"name": "deliberative", "params": {"closing_mm": 1.0}}]}, "archs.0.params"),
    ({"archs": [{"name": "deliberative", "params": {"closing_m": "far"}}]}, "archs.0.params"),
    ({"archs": [{"name": "deliberative"}, {"name": "deliberative"}]}, "more than once"),
    ({"archs": [{"name": "hop", "plugin": "missing.py"}]}, "archs.0.plugin"),
    ({"archs": [{"name": "broken", "plugin": "broken.py"}]}, "archs.0.plugin"),
    ({"archs": [{"name": "hop-a", "plugin": "hop_b.py"}]}, "archs.0.name"),
    ({"archs": [{"name": "hop-b", "plugin": "hop_b.py", "params": {"speed_mps": 1.0}}]}, "archs.0.params"),
    ({"archs": [{"name": "hop-b", "plugin": "hop_b.py", "params": {"speed_mps": True}}]}, "archs.0.params"),
]


@pytest.mark.parametrize("change,field", BAD)
def test_bad_study_files_name_the_file_and_field(tmp_path, change, field):
    write_plugin(tmp_path, "hop-b")
    (tmp_path / "broken.py").write_text("import numpy as np\n\nraise RuntimeError('no thrusters today')\n")
    study = tmp_path / "study.toml"
    study.write_text(to_toml({**DRAWN, **change}))
    out = tmp_path / "out"
    res = cli.invoke(app, ["study", str(study), "--out", str(out)])
    text = flat(res.output)
    assert res.exit_code == 2, res.output
    assert str(study) in text.replace(" ", "") or str(study) in text, res.output
    assert field in text, res.output
    assert "Traceback" not in res.output
    assert not out.exists()


def test_a_plugin_import_error_says_where(tmp_path):
    (tmp_path / "broken.py").write_text("import numpy as np\n\nraise RuntimeError('no thrusters today')\n")
    res = cli.invoke(app, ["run", "--controller", str(tmp_path / "broken.py")])
    text = flat(res.output)
    assert res.exit_code == 2 and "--controller" in text and "line 3" in text and "no thrusters today" in text, res.output
    (tmp_path / "empty.py").write_text("x = 1\n")
    res = cli.invoke(app, ["run", "--controller", str(tmp_path / "empty.py")])
    assert res.exit_code == 2 and "registers no controller" in flat(res.output), res.output


@pytest.mark.slow
def test_a_plugin_from_a_file_runs_through_run_and_a_study_on_worker_processes(tmp_path):
    plugin = write_plugin(tmp_path, "hop-c")
    res = cli.invoke(app, ["run", "--controller", str(plugin), "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.output)["arch"] == "hop-c" and json.loads(res.output)["n_captured"] == 1
    study = tmp_path / "study.toml"
    near = {**DRAWN["ics"], "center_cm": [300.0, 0.0, 0.0], "half_width_cm": [50.0, 20.0, 20.0]}
    study.write_text(to_toml({**DRAWN, "ics": near, "archs": [{"name": "hop-c", "plugin": plugin.name},
                                                  {"name": "hop-c", "label": "slow", "plugin": plugin.name,
                                                   "params": {"speed_mps": 0.005}}]}))
    res = cli.invoke(app, ["study", str(study), "--out", str(tmp_path / "out"), "--workers", "2", "--no-report"])
    assert res.exit_code == 0, res.output
    con = store.connect(tmp_path / "out")
    t = dict(con.execute("SELECT label, avg(time_s) FROM trials WHERE outcome_name = 'docked' GROUP BY label").fetchall())
    assert t["slow"] > 1.5 * t["hop-c"]  # the label's parameters reached the workers
    plugin.write_text(plugin.read_text().replace("0.05 * dist", "0.04 * dist"))  # edited after the run
    res = cli.invoke(app, ["rerun", str(tmp_path / "out"), "--trial", "0"])
    assert res.exit_code == 2 and "changed since the study ran" in flat(res.output), res.output


def test_bad_spec_dict_errors_are_one_paragraph():
    with pytest.raises(SpecError) as e:
        from_dict({**DRAWN, "dispersions": {"laser_error": {"uniform": [0.1, 0.2], "normal": [0.1, 0.01]}}}, "file X")
    assert "dispersions.laser_error" in str(e.value) and "\n" not in str(e.value)


@pytest.mark.slow
def test_dask_workers_run_a_plugin_from_the_shipped_text(tmp_path):
    import dataclasses

    from distributed import LocalCluster

    plugin = write_plugin(tmp_path, "hop-d")
    spec = from_dict({**DRAWN, "archs": [{"name": "hop-d", "plugin": str(plugin)}]})
    tasks = runner.plan(spec)
    elsewhere = str(tmp_path / "not-on-the-workers" / plugin.name)  # a path no worker can read
    remote = [dataclasses.replace(t, cfg=dataclasses.replace(t.cfg, plugin=elsewhere)) for t in tasks]
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None) as cluster:
        ex = executors.DaskExecutor(cluster=cluster)
        try:
            got = {name: rows for name, rows, _ in ex.map_unordered(runner.run_chunk, remote)}
            broken = [dataclasses.replace(remote[0], plugin_source="import not_installed_anywhere\n")]
            with pytest.raises(Exception, match="not_installed_anywhere"):
                list(ex.map_unordered(runner.run_chunk, broken))
        finally:
            ex.close()
    for t in tasks:
        _, rows, _ = runner.run_chunk(t)
        for col, vals in rows.items():
            assert np.array_equal(got[t.name][col], vals), col
    assert sum((got[t.name]["outcome_name"] == "docked").sum() for t in tasks) >= 6  # the plugin really flew


def test_profiles_given_on_the_command_line_are_checked_like_the_files_own(tmp_path):
    study = tmp_path / "s.toml"
    study.write_text(to_toml({**DRAWN, "dispersions": {"max_dv_per_axis_mps": {"uniform": [0.01, 0.02]}}}))
    res = cli.invoke(app, ["study", str(study), "--out", str(tmp_path / "out"), "--profile", "paper"])
    assert res.exit_code == 2 and "dispersions.max_dv_per_axis_mps" in flat(res.output), res.output
    assert not (tmp_path / "out").exists()


def test_two_names_for_one_laser_setting_are_refused_in_dispersions():
    both = {"laser_error": {"uniform": [0.05, 0.1]}, "laser_abs_error_m": {"uniform": [0.001, 0.002]}}
    with pytest.raises(SpecError, match="laser_error and laser_abs_error_m"):
        from_dict({**DRAWN, "dispersions": both})
    with pytest.raises(params.ParamError, match="same model setting"):
        simulate(RunConfig(sensor="laser"), R0, params={"laser_error": [0.1], "laser_rel_error": [0.1]})


def test_a_plugin_controller_must_name_its_file_in_every_entry(tmp_path):
    two = tmp_path / "two.py"
    two.write_text(PLUGIN.replace("{name}", "alpha-x") + PLUGIN.replace("{name}", "beta-x").replace("HopParams", "HopParams2"))
    spec = {**DRAWN, "archs": [{"name": "alpha-x", "plugin": str(two)}, {"name": "beta-x"}]}
    with pytest.raises(SpecError, match="archs.1.plugin"):
        from_dict(spec)


@pytest.mark.parametrize("body,words", [
    ("import sys\nsys.exit(0)\n", "SystemExit"),
    (PLUGIN.replace("{name}", "hop-f").replace("    p = ctx.params or HopParams()", "    raise RuntimeError('no fuel')"),
     "cannot be built"),
])
def test_plugins_that_exit_or_whose_factory_fails_exit_2_before_writing(tmp_path, body, words):
    (tmp_path / "bad.py").write_text(body)
    name = "hop-f" if "hop-f" in body else "whatever"
    study = tmp_path / "s.toml"
    study.write_text(to_toml({**DRAWN, "archs": [{"name": name, "plugin": "bad.py"}]}))
    res = cli.invoke(app, ["study", str(study), "--out", str(tmp_path / "out")])
    assert res.exit_code == 2 and words in flat(res.output), res.output
    assert not (tmp_path / "out").exists()


def test_list_parameters_validate_from_toml_arrays(tmp_path):
    from proxops.gnc import controllers

    assert controllers.resolve_params("deliberative", None, {"burn_time_s": [4, 1, 0.5]}).burn_time_s == (4.0, 1.0, 0.5)
    with pytest.raises(ValueError, match=r"burn_time_s"):
        controllers.resolve_params("deliberative", None, {"burn_time_s": [4, 1]})
    with pytest.raises(ValueError, match="approach_speed_mps must be positive"):
        controllers.resolve_params("deliberative", None, {"approach_speed_mps": -0.01})


def test_settings_that_make_docking_impossible_are_refused():
    with pytest.raises(params.ParamError, match="reaches the docking port"):
        profiles.PHYSICAL.with_params({"keepout_radius_m": 0.2})
    with pytest.raises(params.ParamError, match="could never fire"):
        profiles.PHYSICAL.with_params({"min_impulse_mps": 0.5})


def test_run_notes_settings_the_chosen_sensor_never_reads():
    res = cli.invoke(app, ["run", "--set", "laser_error=0.3", "--set", "capture_radius_m=0.02"])
    assert res.exit_code == 0, res.output
    text = flat(res.output)
    assert "laser_error is set but the exact sensor" in text and "capture_radius_m" not in text.split("never reads")[0]
    quiet = cli.invoke(app, ["run", "--sensor", "laser", "--set", "laser_error=0.3"])
    assert quiet.exit_code == 0 and "never reads" not in quiet.output


EP_SCRIPT = """
import sys
import numpy as np
from proxops.gnc import controllers
from proxops.sim import RunConfig, simulate
builtin = simulate(RunConfig(arch="deliberative"), np.array([[2.54, 1.27, 0.94]]), seed=0)
scanned_for_builtin = "importlib.metadata" in sys.modules
res = simulate(RunConfig(arch="ep-coast"), np.array([[2.54, 1.27, 0.94]]), seed=0)
print(scanned_for_builtin, "ep-coast" in controllers.available(), int(res.metrics["n_burns"][0]))
"""


@pytest.mark.slow
def test_a_controller_an_installed_package_declares_loads_by_its_entry_point_name(tmp_path):
    # a package on the path declaring `ep-coast` in the proxops.controllers entry-point group, as pip installs one
    pkg = tmp_path / "epctl"
    pkg.mkdir()
    (pkg / "__init__.py").write_text(PLUGIN.replace("{name}", "ep-coast"))
    info = tmp_path / "epctl-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: epctl\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text("[proxops.controllers]\nep-coast = epctl:make\n")
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    out = subprocess.run([sys.executable, "-c", EP_SCRIPT], env=env, capture_output=True, text=True, check=True)
    scanned, listed, burns = out.stdout.split()
    # a built-in name is served without scanning the installed packages (start-up); the declared one loads by name
    assert scanned == "False" and listed == "True" and int(burns) > 0
