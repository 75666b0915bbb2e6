"""`proxops run`: JSON output, trajectory files, and bad input exiting 2 with the option named."""

import json
import re

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from proxops.cli import app

runner = CliRunner()


def test_run_json_keys():
    res = runner.invoke(app, ["run", "--profile", "paper", "--trials", "5", "--ic", "254,0,0", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert {"profile", "arch", "sensor", "filter", "n_trials", "n_captured", "outcomes", "summary"} <= set(out)
    assert set(out["summary"]) == {
        "time_s", "fuel_l1_cm_s", "fuel_l2_cm_s", "propellant_kg", "miss_l2_cm", "miss_yz_l1_cm", "contact_speed_l2_cm_s", "contact_speed_l1_cm_s",
        "n_burns", "n_dropouts",
    }
    assert out["n_trials"] == 5 and out["outcomes"]["docked"] == 5
    assert abs(out["summary"]["time_s"] - 94.6) < 0.15


def test_run_units_inches_equal_cm():
    a = json.loads(runner.invoke(app, ["run", "--ic", "100,50,37", "--units", "in", "--json"]).stdout)
    b = json.loads(runner.invoke(app, ["run", "--ic", "254,127,93.98", "--units", "cm", "--json"]).stdout)
    assert a["summary"]["time_s"] == pytest.approx(b["summary"]["time_s"], abs=0.2)


@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_trajectory_file(tmp_path, suffix):
    path = tmp_path / ("traj" + suffix)
    res = runner.invoke(app, ["run", "--trials", "2", "--max-time", "3", "--sensor", "laser", "--filter", "kalman", "--trajectory", str(path)])
    assert res.exit_code == 0, res.output
    if suffix == ".parquet":
        cols = pq.read_table(path).column_names
    else:
        cols = path.read_text().splitlines()[0].replace('"', "").split(",")
    assert cols[:8] == ["trial_id", "t_s", "x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps"]
    assert "est_x_m" in cols


@pytest.mark.parametrize(
    "args,option",
    [
        (["--arch", "bogus"], "--arch"),
        (["--ic", "1,2"], "--ic"),
        (["--ic", "a,b,c"], "--ic"),
        (["--ic", "nan,0,0"], "--ic"),
        (["--trials", "-3"], "--trials"),
        (["--dt", "nan"], "--dt"),
        (["--dt", "-0.1"], "--dt"),
        (["--max-time", "inf"], "--max-time"),
        (["--sensor", "sonar"], "--sensor"),
        (["--profile", "fancy"], "--profile"),
        (["--trajectory", "out.txt"], "--trajectory"),
    ],
)
def test_bad_input_exits_2_naming_option(args, option, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a relative --trajectory lands here if anything is written
    res = runner.invoke(app, ["run", *args, "--trajectory", "out.parquet"] if "--trajectory" not in args else ["run", *args])
    assert res.exit_code == 2
    assert option in res.output
    assert list(tmp_path.iterdir()) == []


def _number(word: str):
    try:
        return float(word.rstrip(","))  # (a unitless value is followed by a comma: "name = 0, range [0, 1]")
    except ValueError:
        return None


@pytest.mark.parametrize("columns", [80, 100, 250])
def test_params_shows_every_column_whole_at_any_width(columns, monkeypatch):
    """`proxops params` in an 80-column or piped terminal keeps every parameter's value, unit, range and
    meaning whole, and no line is wider than the terminal."""
    rows = json.loads(runner.invoke(app, ["params", "--json"]).stdout)
    monkeypatch.setenv("COLUMNS", str(columns))
    res = runner.invoke(app, ["params"])
    assert res.exit_code == 0, res.output
    lines = res.stdout.splitlines()
    assert max(len(line) for line in lines) <= columns
    assert "\u2026" not in res.stdout  # rich's ellipsis: a cut value or column
    text = " ".join(" ".join(lines).replace("\u2502", " ").split())  # table cells and wrapped lines, as one run of words
    for r in rows:
        assert r["name"] in text and r["unit"] in text and r["range"] in text, r["name"]
        if isinstance(r["value"], float) and not isinstance(r["value"], bool):
            # the word after the name's own cell (the name may also appear in other parameters' meanings)
            shown = [_number(w) for w in re.findall(rf"(?<![\w.]){re.escape(r['name'])}(?:=|\s)+(\S+)", text)]
            assert any(x is not None and x == pytest.approx(r["value"], rel=1e-5) for x in shown), r["name"]
    if columns < 120:  # a narrow terminal has no room for a table's meaning column: every meaning is there whole
        for r in rows:
            assert " ".join(r["meaning"].split()) in text, r["name"]


NEEDS_EXTRA = [
    ("camera", ["run", "--sensor", "camera"], "the camera sensor"),
    ("camera", ["run", "--sensor", "laser+camera", "--filter", "cw-kalman"], "the laser+camera sensor"),
    ("camera", ["snapshot", "--out", "{tmp}/snap"], "proxops snapshot"),
    ("viewer", ["view"], "proxops view"),
    ("tune", ["tune", "reactive-axis", "--study", "{tmp}/s.toml", "--out", "{tmp}/t"], "proxops tune"),
    ("cluster", ["study", "quick", "--out", "{tmp}/q", "--scheduler", "tcp://127.0.0.1:1"], "a Dask cluster"),
    ("camera", ["study", "{tmp}/cam.toml", "--out", "{tmp}/c"], "sensors.0.sensor"),
]


@pytest.mark.parametrize("extra,args,what", NEEDS_EXTRA, ids=[" ".join(a[:2]) for _, a, _ in NEEDS_EXTRA])
def test_a_command_needing_a_missing_extra_exits_2_naming_the_install_line(tmp_path, monkeypatch, extra, args, what):
    """With the extra's modules absent (as in a core-only install), the command names it and its pip line, writes
    nothing and exits 2."""
    from proxops import extras

    real = extras.missing
    monkeypatch.setattr(extras, "missing", lambda name: list(extras.EXTRAS[name]) if name == extra else real(name))
    (tmp_path / "s.toml").write_text('name = "s"\narchs = ["reactive-axis"]\n[grid]\napproach_cm = [254]\nlateral_cm = [0]\n'
                                     'cross_cm = [94]\n[[sensors]]\nsensor = "exact"\ntrials = 1\n')
    (tmp_path / "cam.toml").write_text((tmp_path / "s.toml").read_text().replace('"exact"', '"camera"'))
    before = sorted(p.name for p in tmp_path.iterdir())
    res = runner.invoke(app, [a.format(tmp=tmp_path) for a in args])
    assert res.exit_code == 2, res.output
    text = " ".join(res.output.split())
    assert f'pip install "proxops[{extra}]"' in text and what in text
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_single_unit_names_give_the_alias_results_bit_for_bit():
    """laser_error and thruster_error (the paper's single error levels, each setting two quantities with different
    units) are aliases: the names with one unit each, set to the same level, give the same trials to the bit, set
    or drawn per trial; and `proxops params` shows every unit as one unit (or marks the alias)."""
    import numpy as np

    from proxops import params as P
    from proxops.sim import RunConfig, simulate

    r0 = np.array([[7.62, 1.27, 0.94], [12.7, -1.27, 0.0]] * 4)
    levels = np.linspace(0.02, 0.3, len(r0))

    def run(settings=(), per_trial=None):
        cfg = RunConfig(profile="paper", arch="deliberative", sensor="laser", filter="kalman", params=tuple(settings))
        res = simulate(cfg, r0, seed=5, params=per_trial)
        return np.concatenate([res.metrics["fuel_l1_mps"], res.metrics["time_s"], res.r_final_lvlh_m.ravel()])

    alias = run((("laser_error", 0.2), ("thruster_error", 0.01)))
    split = run((("laser_abs_error_in", 0.2), ("laser_rel_error", 0.2), ("thruster_abs_error_in_s", 0.01),
                 ("thruster_rel_error", 0.01)))
    assert alias.tobytes() == split.tobytes()
    assert alias.tobytes() != run().tobytes()
    assert run(per_trial={"laser_error": levels}).tobytes() == \
        run(per_trial={"laser_abs_error_in": levels, "laser_rel_error": levels}).tobytes()
    assert run((("thruster_abs_error_mps", 0.01 * 0.0254), ("thruster_rel_error", 0.01))).tobytes() == \
        run((("thruster_error", 0.01),)).tobytes()
    for p in P.PARAMS.values():
        assert "|" not in p.unit, p.name
    assert {p.name for p in P.PARAMS.values() if p.unit == P.ALIAS_UNIT} == {"laser_error", "thruster_error"}


def test_run_echoes_its_set_values():
    res = runner.invoke(app, ["run", "--sensor", "laser", "--set", "laser_rel_error=0.05", "--set", "altitude_km=500"])
    assert res.exit_code == 0, res.output
    assert "with --set altitude_km=500, laser_rel_error=0.05" in " ".join(res.stdout.split())
    plain = runner.invoke(app, ["run"])
    assert "--set" not in plain.stdout
    js = json.loads(runner.invoke(app, ["run", "--json", "--set", "laser_rel_error=0.05"]).stdout)
    assert js["settings"] == {"laser_rel_error": 0.05}


@pytest.mark.parametrize("settings,isp_s,mass_kg", [([], 70.0, 50.0), (["--set", "isp_s=220", "--set", "chaser_mass_kg=12.5"], 220.0, 12.5)])
def test_propellant_is_the_rocket_equation_of_each_trials_delta_v(settings, isp_s, mass_kg):
    """propellant_kg = m0 (1 - exp(-dv / (Isp g0))) of the trial's per-axis delta-v (its thrusters fire per axis)."""
    res = runner.invoke(app, ["run", "--sensor", "laser", "--filter", "kalman", "--trials", "3", "--json", "--per-trial",
                              *settings])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    dv = np.array([t["fuel_l1_mps"] for t in out["trials"]])
    expected = mass_kg * (1.0 - np.exp(-dv / (isp_s * 9.80665)))
    got = np.array([t["propellant_kg"] for t in out["trials"]])
    assert dv.min() > 0.05 and len(set(dv.tolist())) == 3
    np.testing.assert_allclose(got, expected, rtol=1e-9)
    assert out["summary"]["propellant_kg"] == pytest.approx(expected.mean(), rel=1e-9)
    params = {r["name"]: r for r in json.loads(runner.invoke(app, ["params", "--json", *settings]).stdout)}
    assert params["isp_s"]["value"] == isp_s and params["chaser_mass_kg"]["value"] == mass_kg
    assert params["isp_s"]["unit"] == "s" and params["chaser_mass_kg"]["unit"] == "kg"


def test_params_lists_the_lidar_settings():
    rows = {r["name"]: r for r in json.loads(runner.invoke(app, ["params", "--json"]).stdout)}
    for name, unit in (("lidar_range_sigma_m", "m"), ("lidar_range_sigma_rel", "fraction"),
                       ("lidar_bearing_sigma_rad", "rad"), ("lidar_max_range_m", "m"), ("lidar_handover_range_m", "m")):
        assert rows[name]["unit"] == unit and rows[name]["meaning"], name
    assert rows["lidar_max_range_m"]["value"] >= 2000.0
