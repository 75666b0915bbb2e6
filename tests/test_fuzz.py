"""Fuzz: random study files and option values end in exit 0 (valid) or 2 (named error), never a traceback."""

import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from proxops.cli import app
from toml_helpers import toml_value

cli = CliRunner()

junk = st.one_of(st.booleans(), st.integers(-3, 3), st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=6),
                 st.lists(st.integers(-2, 2), max_size=3))
small_cm = st.lists(st.one_of(st.sampled_from([254.0, 127.0, 0.0, -94.0, 5.0]), junk), min_size=0, max_size=2)


@st.composite
def study_files(draw):
    d = {}
    if draw(st.booleans()):
        d["name"] = draw(st.one_of(st.just("fuzz"), junk))
    d["archs"] = draw(st.one_of(st.lists(st.sampled_from(["deliberative", "reactive", "none", "nope"]), max_size=2), junk))
    d["max_time_s"] = draw(st.one_of(st.sampled_from([5.0, 12.0, 0.0, -1.0]), junk))
    for key in ("seed", "profiles", "approach", "dt_s", "chunk_trials", "trajectories_per_cell", "trajectory_ics_cm", "wobble"):
        if draw(st.integers(0, 3)) == 0:
            d[key] = draw(st.one_of(junk, st.sampled_from([["paper"], ["physical", "paper"], "vbar", 0.1, 3, [[254.0, 0.0, 0.0]]])))
    grid = {k: draw(st.one_of(small_cm, junk)) for k in ("approach_cm", "lateral_cm", "cross_cm") if draw(st.integers(0, 5))}
    sensors = draw(st.lists(st.fixed_dictionaries(
        {"sensor": st.sampled_from(["exact", "laser", "sonar"]), "trials": st.one_of(st.integers(-1, 2), junk)},
        optional={"filter": st.sampled_from(["none", "kalman", "magic"]), "extra": junk}), max_size=2))
    return d, grid, sensors


def _ok(res):
    assert res.exit_code in (0, 2), (res.exit_code, res.output, res.exception)
    assert "Traceback" not in res.output
    assert res.exception is None or isinstance(res.exception, SystemExit), repr(res.exception)


@pytest.mark.slow
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(study_files(), st.booleans())
def test_random_study_files_exit_0_or_2(spec, garble):
    d, grid, sensors = spec
    lines = [f"{k} = {toml_value(v)}" for k, v in d.items()]
    if grid:
        lines.append("[grid]")
        lines += [f"{k} = {toml_value(v)}" for k, v in grid.items()]
    for c in sensors:
        lines.append("[[sensors]]")
        lines += [f"{k} = {toml_value(v)}" for k, v in c.items()]
    text = "\n".join(lines) + "\n"
    if garble:
        text = text.replace("=", "", 1)
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "fuzz.toml"
        f.write_text(text)
        _ok(cli.invoke(app, ["study", str(f), "--out", str(Path(tmp) / "out"), "--workers", "1", "--no-report"]))


options = st.fixed_dictionaries({}, optional={
    "--dt": st.sampled_from(["0.1", "0", "-1", "nan", "inf", "x", "1e-300", "1e308"]),
    "--max-time": st.sampled_from(["5", "0", "-5", "nan", "1e400", "abc"]),
    "--trials": st.sampled_from(["1", "2", "0", "-3", "1.5", "true"]),
    "--ic": st.sampled_from(["254,0,0", "1,2", "a,b,c", "nan,0,0", "1e400,0,0", "0,0,0", "254,127,94,1", ""]),
    "--units": st.sampled_from(["cm", "m", "in", "furlong"]),
    "--seed": st.sampled_from(["0", "-1", str(2**63), str(2**63 - 1), "x"]),
    "--sensor": st.sampled_from(["exact", "laser", "sonar"]),
    "--filter": st.sampled_from(["none", "kalman", "magic"]),
    "--profile": st.sampled_from(["paper", "physical", "fancy"]),
    "--arch": st.sampled_from(["deliberative", "reactive", "none", "nope"]),
})


@pytest.mark.slow
@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(options)
def test_random_run_options_exit_0_or_2(opts):
    args = ["run", "--json"]
    for k, v in opts.items():
        args += [k, v]
    if "--max-time" not in opts:
        args += ["--max-time", "5"]
    _ok(cli.invoke(app, args))
