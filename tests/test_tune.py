"""`proxops tune`: a small search that resumes, writes its outputs, holds states out, and refuses bad settings."""

import json
import tomllib

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from proxops.cli import app
from proxops.study.spec import from_dict
from toml_helpers import to_toml

cli = CliRunner()

STUDY = {
    "name": "tune-small", "seed": 3, "profiles": ["physical"], "archs": ["reactive"],
    "grid": {"approach_cm": [254.0, 762.0], "lateral_cm": [0.0, 127.0], "cross_cm": [94.0]},
    "sensors": [{"sensor": "exact", "trials": 1}],
}
ARGS = ["--budget", "8", "--pop-size", "4", "--workers", "1", "--space", "a=0.9:0.99", "--space", "b=5:20"]


def flat(output: str) -> str:
    return " ".join(output.translate({ord(c): " " for c in "│╭╮╰╯─"}).split())


@pytest.fixture()
def study(tmp_path):
    path = tmp_path / "study.toml"
    path.write_text(to_toml(STUDY))
    return path


@pytest.mark.slow
def test_a_tune_writes_its_front_best_entry_and_report_and_resumes(tmp_path, study):
    out = tmp_path / "t"
    res = cli.invoke(app, ["tune", "reactive", "--study", str(study), "--out", str(out), *ARGS])
    assert res.exit_code == 0, res.output
    front = pq.read_table(out / "front.parquet").to_pylist()
    assert len(front) == 8 and {"a", "b", "fuel", "time", "capture_rate", "on_front"} <= set(front[0])
    assert all(0.9 <= r["a"] <= 0.99 and 5 <= r["b"] <= 20 for r in front)
    on = [r for r in front if r["on_front"]]
    assert on and all(r["feasible"] for r in on)
    for r in on:  # no evaluated feasible candidate dominates a front member
        assert not any(o["feasible"] and o["fuel"] <= r["fuel"] and o["time"] <= r["time"]
                       and (o["fuel"] < r["fuel"] or o["time"] < r["time"]) for o in front)
    best = tomllib.loads((out / "best.toml").read_text())["archs"][0]
    assert best["name"] == "reactive" and best["params"]["a"] == min((r for r in front if r["feasible"]),
                                                                     key=lambda r: r["fuel"])["a"]
    spec = from_dict({**STUDY, "archs": [best]})  # the entry loads in any study
    assert spec.archs[0].label == "reactive-tuned"
    summary = json.loads((out / "tune.json").read_text())["result"]
    held = set(summary["held_out_states"])
    assert held and len(held) < 4  # some of the four states were held out of the search
    assert [h["label"] for h in summary["held_out"]] == ["starting settings", "tuned"]
    assert "Pareto front" in (out / "tune.html").read_text()

    again = cli.invoke(app, ["tune", "reactive", "--study", str(study), "--out", str(out), *ARGS])
    assert again.exit_code == 0, again.output
    assert pq.read_table(out / "front.parquet").to_pylist() == front  # replayed from the stored evaluations
    more = cli.invoke(app, ["tune", "reactive", "--study", str(study), "--out", str(out),
                            *[x if x != "8" else "12" for x in ARGS]])
    assert more.exit_code == 0, more.output
    grown = pq.read_table(out / "front.parquet").to_pylist()
    assert len(grown) == 12 and grown[:8] == [r | {"on_front": g["on_front"]} for r, g in zip(front, grown[:8])]


@pytest.mark.parametrize("extra,words", [
    (["--objective", "fule"], "unknown objective(s) fule"),
    (["--space", "nothing=1:2"], "is not a float parameter"),
    (["--space", "a=2:1"], "finite LOW < HIGH"),
    (["--space", "a=x"], "NAME=LOW:HIGH"),
    (["--budget", "2"], "less than one generation"),
])
def test_bad_tune_settings_exit_2_writing_nothing(tmp_path, study, extra, words):
    out = tmp_path / "t"
    res = cli.invoke(app, ["tune", "reactive", "--study", str(study), "--out", str(out), "--pop-size", "4", *extra])
    assert res.exit_code == 2 and words in flat(res.output), res.output
    assert not out.exists()


def test_a_controller_without_parameters_has_an_empty_search_space(tmp_path, study):
    res = cli.invoke(app, ["tune", "none", "--study", str(study), "--out", str(tmp_path / "t")])
    assert res.exit_code == 2 and "nothing to tune" in flat(res.output), res.output


def _listing(folder):
    return {p.name: p.read_bytes() for p in folder.iterdir()}


@pytest.mark.parametrize("name,content,words", [
    ("tune.json", "{ not json", "tune.json is not valid JSON"),
    ("tune.json", "[1, 2]", "are not a tune's"),
    ("evaluations.json", "[{\"params\": ", "evaluations.json is not valid JSON"),
    ("evaluations.json", "{\"a\": 1}", "is not a list of evaluations"),
    ("evaluations.json", "[{\"params\": {\"a\": 0.95}, \"capture_rate\": null}]", "evaluation 0 is not a stored candidate"),
    ("evaluations.json", "[17]", "evaluation 0 is not a stored candidate"),
])
def test_a_damaged_tune_folder_exits_2_naming_the_file_and_writes_nothing(tmp_path, study, name, content, words):
    out = tmp_path / "t"
    res = cli.invoke(app, ["tune", "reactive", "--study", str(study), "--out", str(out), *ARGS])
    assert res.exit_code == 0, res.output
    (out / name).write_text(content)
    before = _listing(out)
    res = cli.invoke(app, ["tune", "reactive", "--study", str(study), "--out", str(out), *ARGS])
    assert res.exit_code == 2, res.output
    assert words in flat(res.output) and "Traceback" not in res.output, res.output
    assert _listing(out) == before


def test_a_second_tune_into_a_folder_in_use_exits_2_naming_it(tmp_path, study):
    from proxops.study import store

    out = tmp_path / "t"
    res = cli.invoke(app, ["tune", "reactive", "--study", str(study), "--out", str(out), *ARGS])
    assert res.exit_code == 0, res.output
    before = _listing(out)
    with store.locked(out):  # as the first tune holds it while it runs
        res = cli.invoke(app, ["tune", "reactive", "--study", str(study), "--out", str(out), *ARGS])
    assert res.exit_code == 2, res.output
    assert "tune folder" in flat(res.output) and "in use by another proxops process" in flat(res.output), res.output
    assert "Traceback" not in res.output
    assert {k: v for k, v in _listing(out).items() if k != store.LOCK} == {k: v for k, v in before.items() if k != store.LOCK}


@pytest.mark.slow
def test_best_toml_names_its_plugin_relative_to_itself(tmp_path):
    """A tuned plugin controller's best.toml gives the plugin's path relative to its own folder (as a study file
    does), so the folder can move with the plugin; a study file beside it loads the entry."""
    import shutil
    from pathlib import Path

    from proxops.study.spec import load

    (tmp_path / "ctl").mkdir()
    shutil.copy(Path(__file__).resolve().parents[1] / "examples" / "my_controller.py", tmp_path / "ctl" / "pd.py")
    study = {**STUDY, "archs": [{"name": "pd-approach", "plugin": "ctl/pd.py"}], "max_time_s": 600.0}
    (tmp_path / "study.toml").write_text(to_toml(study))
    out = tmp_path / "runs" / "t"
    res = cli.invoke(app, ["tune", "pd-approach", "--study", str(tmp_path / "study.toml"), "--out", str(out), "--budget", "4",
                           "--pop-size", "4", "--workers", "1", "--min-capture", "0", "--space", "gain_per_s=0.01:0.04"])
    assert res.exit_code == 0, res.output
    best = tomllib.loads((out / "best.toml").read_text())["archs"][0]
    assert best["plugin"] == "../../ctl/pd.py"
    (out / "again.toml").write_text(to_toml({**study, "archs": [best]}))
    assert load(out / "again.toml").archs[0].plugin == str((tmp_path / "ctl" / "pd.py").resolve())


def test_a_tuned_candidate_below_min_capture_on_held_out_states_is_warned_about():
    from proxops.tune import held_out_warning

    def result(rate, n=10):
        return {"held_out": [{"label": "starting settings", "capture_rate": 1.0, "n_docked": n, "n_trials": n},
                             {"label": "tuned", "capture_rate": rate, "n_docked": round(rate * n), "n_trials": n}]}

    warning = held_out_warning(result(0.8), 0.9)
    assert warning and "80.0%" in warning and "8 of 10" in warning and "90.0%" in warning
    assert held_out_warning(result(0.9), 0.9) is None
    assert held_out_warning({"held_out": result(0.5)["held_out"][:1]}, 0.9) is None  # no tuned candidate
