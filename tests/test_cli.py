"""`proxops run`: JSON output, trajectory files, and bad input exiting 2 with the option named."""

import json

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
        "time_s", "fuel_l1_cm_s", "fuel_l2_cm_s", "miss_l2_cm", "miss_yz_l1_cm", "contact_speed_l2_cm_s", "contact_speed_l1_cm_s",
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
            after = text.split(r["name"], 1)[1].replace("=", " ").split()
            assert float(after[0]) == pytest.approx(r["value"], rel=1e-5), r["name"]  # six significant digits
    if columns < 120:  # a narrow terminal has no room for a table's meaning column: every meaning is there whole
        for r in rows:
            assert " ".join(r["meaning"].split()) in text, r["name"]
