"""The shipped comparison study (plugins, labels, drawn states, dispersions) at small size: runs, resumes, reports, re-runs."""

import json
import runpy
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from proxops.cli import app
from proxops.study import store

EXAMPLES = Path(__file__).parents[1] / "examples"
cli = CliRunner()


@pytest.fixture(scope="module")
def small_study(tmp_path_factory):
    """The example tree copied (the study refers to ../my_controller.py), shrunk to 6 states x 1 repetition."""
    root = tmp_path_factory.mktemp("ex")
    shutil.copytree(EXAMPLES, root / "examples")
    toml = root / "examples" / "comparison" / "study.toml"
    text = toml.read_text().replace("n = 64", "n = 6").replace("trials = 2 ", "trials = 1 ").replace("chunk_trials = 64", "chunk_trials = 4")
    assert "n = 6\n" in text and "trials = 1 " in text
    toml.write_text(text)
    out = root / "out"
    res = cli.invoke(app, ["study", str(toml), "--out", str(out), "--workers", "2"])
    assert res.exit_code == 0, res.output
    return toml, out


LABELS = {"deliberative", "deliberative-2cm/s", "pd-approach", "lateral-first"}


@pytest.mark.slow
def test_every_label_has_rows_intervals_percentiles_and_figures(small_study):
    _, out = small_study
    rep = json.loads((out / "report.json").read_text())
    assert rep["complete"] and rep["n_trials"] == 6 * 4
    cells = {c["label"]: c for c in rep["cells"]}
    assert set(cells) == LABELS
    for c in cells.values():
        assert c["n_trials"] == 6 and c["ic_group"] == "dispersed"
        lo, hi = c["capture_rate_ci95"]
        assert 0 <= lo <= c["capture_rate"] <= hi <= 1
        if c["n_docked"] >= 2:
            assert c["fuel_l1_cm_s__p05"] <= c["fuel_l1_cm_s__p50"] <= c["fuel_l1_cm_s__p95"] <= c["fuel_l1_cm_s__max"]
    assert rep["tables"] == {}  # no paper cells: no Tables I-III
    pairs = {(p["label_a"], p["label_b"]) for p in rep["paired"]}
    assert {("deliberative", b) for b in LABELS - {"deliberative"}} <= pairs
    html = (out / "report.html").read_text()
    for label in LABELS:
        assert label in html
    assert "Table I" not in html and "Reactive" not in html
    assert html.count("data:image/png;base64,") >= 4


@pytest.mark.slow
def test_the_trials_table_holds_states_dispersions_and_common_draws(small_study):
    _, out = small_study
    con = store.connect(out)
    # the same draw id: the same initial state and dispersed values for every label
    spread = con.execute("""SELECT count(DISTINCT (x0_m, vx0_mps, param__laser_error, param__thruster_error)) AS k
                            FROM trials GROUP BY draw_id""").fetchall()
    assert len(spread) == 6 and all(k == 1 for (k,) in spread)
    lo, hi = con.execute("SELECT min(param__laser_error), max(param__laser_error) FROM trials").fetchone()
    assert 0.05 <= lo < hi <= 0.15
    # drawn inside the box center +- half_width (cm), with velocities drawn too
    x_lo, x_hi, v = con.execute("SELECT min(x0_m), max(x0_m), max(abs(vy0_mps)) FROM trials").fetchone()
    assert 2.54 <= x_lo < x_hi <= 12.70 and v > 0
    manifest = store.read_manifest(out)
    used = manifest["model"]["physical"]
    assert used["archs"]["deliberative-2cm/s"]["params"]["approach_speed_mps"] == 0.02
    assert used["archs"]["pd-approach"]["params"]["max_speed_mps"] == 0.015
    assert used["params"]["capture_radius_m"] == 0.01


@pytest.mark.slow
def test_any_trial_reruns_alone(small_study):
    _, out = small_study
    con = store.connect(out)
    for label in sorted(LABELS):
        (trial,) = con.execute("SELECT max(trial_id) FROM trials WHERE label = ?", [label]).fetchone()
        res = cli.invoke(app, ["rerun", str(out), "--trial", str(trial)])
        assert res.exit_code == 0, (label, res.output)


def test_a_lost_chunk_is_rerun_to_the_same_rows(small_study, tmp_path):
    toml, out = small_study
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    before = store.read_trials(copy).sort_by("trial_id").to_pylist()
    victim = sorted((copy / store.TRIALS).glob("*.parquet"))[3]
    victim.unlink()
    res = cli.invoke(app, ["study", str(toml), "--out", str(copy), "--workers", "1", "--no-report"])
    assert res.exit_code == 0, res.output
    assert store.read_trials(copy).sort_by("trial_id").to_pylist() == before


def test_the_query_example_pairs_every_label_with_deliberative(small_study):
    _, out = small_study
    query = runpy.run_path(str(EXAMPLES / "comparison" / "query.py"))
    rows = {r[0]: r for r in query["paired_differences"](str(out))}
    assert set(rows) == LABELS - {"deliberative"}
    con = store.connect(out)
    for label, (_, pairs, fuel, _, capture) in rows.items():
        both = con.execute("""SELECT count(*), avg(b.fuel_l1_mps - a.fuel_l1_mps) * 100 FROM trials a JOIN trials b USING (draw_id)
                              WHERE a.label = 'deliberative' AND b.label = ? AND a.outcome_name = 'docked'
                              AND b.outcome_name = 'docked'""", [label]).fetchone()
        assert pairs == both[0] and fuel == pytest.approx(both[1])
        own = con.execute("SELECT avg((outcome_name = 'docked')::INT) FROM trials WHERE label = ?", [label]).fetchone()[0]
        assert capture == pytest.approx(own)
