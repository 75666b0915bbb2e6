"""Over-size studies and chunkings are refused from their sizes alone: exit 2, the limit named, nothing written."""

import pytest
from typer.testing import CliRunner

from proxops.cli import app
from proxops.study import runner, spec
from proxops.study.spec import SpecError, from_dict
from toml_helpers import to_toml

cli = CliRunner()

BASE = {
    "name": "limits", "archs": ["deliberative"],
    "grid": {"approach_cm": [254.0], "lateral_cm": [0.0], "cross_cm": [94.0]},
    "sensors": [{"sensor": "exact", "trials": 2}],
}


class Enumerated(Exception):
    """Raised by the patched enumerations: a size check must not need them."""


@pytest.fixture()
def no_enumeration(monkeypatch):
    def refuse(*_args, **_kwargs):
        raise Enumerated("the initial states were enumerated or drawn")

    monkeypatch.setattr(spec.StudySpec, "initial_conditions_cm", refuse)
    monkeypatch.setattr(spec, "_draw_positions", refuse)


def _axis(n: int, start: float = 300.0) -> list[float]:
    return [start + i for i in range(n)]


OVERSIZE = {
    "1e9-state grid": {"grid": {"approach_cm": _axis(1000), "lateral_cm": _axis(1000), "cross_cm": _axis(1000)}},
    "1e8-state grid": {"grid": {"approach_cm": _axis(1000), "lateral_cm": _axis(100), "cross_cm": _axis(1000)}},
    "1e7 drawn states": {"grid": None, "trajectory_ics_cm": [],
                         "ics": {"sampler": "uniform", "n": 10_000_000, "center_cm": [762.0, 0.0, 0.0],
                                 "half_width_cm": [100.0, 100.0, 100.0]}},
}


@pytest.mark.parametrize("case", list(OVERSIZE))
def test_over_size_studies_are_refused_from_their_sizes_alone(case, no_enumeration):
    data = {k: v for k, v in {**BASE, **OVERSIZE[case]}.items() if v is not None}
    with pytest.raises(SpecError, match=f"over the cap of {spec.MAX_STATES:,} initial states"):
        from_dict(data, "file big.toml")


def test_too_many_trials_and_dispersed_draws_are_refused_from_their_sizes_alone(no_enumeration):
    grid = {"approach_cm": _axis(100), "lateral_cm": _axis(10), "cross_cm": _axis(10)}  # 10,000 states
    many = {**BASE, "grid": grid, "sensors": [{"sensor": "exact", "trials": 20_000}], "chunk_trials": 10_000_000}
    with pytest.raises(SpecError, match=f"over the cap of {spec.MAX_TRIALS:,} trials"):
        from_dict(many)
    dispersed = {**BASE, "grid": grid, "sensors": [{"sensor": "exact", "trials": 200}], "chunk_trials": 10_000,
                 "dispersions": {"laser_error": {"normal": [0.1, 0.01]}}}
    with pytest.raises(SpecError, match=f"over the cap of {spec.MAX_DISPERSED_DRAWS:,}"):
        from_dict(dispersed)


def test_an_over_size_study_file_exits_2_naming_the_limit_and_writes_nothing(tmp_path, no_enumeration):
    f = tmp_path / "big.toml"
    f.write_text(to_toml({**BASE, **OVERSIZE["1e9-state grid"]}))
    out = tmp_path / "out"
    res = cli.invoke(app, ["study", str(f), "--out", str(out)])
    assert res.exit_code == 2, res.output
    text = " ".join(res.output.split())
    assert "100,000 initial states" in text and "big.toml" in text and "Traceback" not in text
    assert not out.exists()


def test_chunk_trials_on_the_command_line_has_the_study_files_cap(tmp_path, monkeypatch):
    def refuse(*_args, **_kwargs):
        raise Enumerated("the chunks were planned")

    monkeypatch.setattr(runner, "plan", refuse)
    f = tmp_path / "s.toml"
    f.write_text(to_toml({**BASE, "sensors": [{"sensor": "exact", "trials": 200_000}]}))  # 200,000 trials
    out = tmp_path / "out"
    res = cli.invoke(app, ["study", str(f), "--out", str(out), "--chunk-trials", "1"])
    assert res.exit_code == 2, res.output
    text = " ".join(res.output.split())
    assert "--chunk-trials" in text and f"over the cap of {spec.MAX_CHUNKS:,}" in text and "Traceback" not in text
    assert not out.exists()
    from_dict({**BASE, "sensors": [{"sensor": "exact", "trials": 200_000}]})  # the file's own chunking is fine


def test_a_study_whose_plan_cannot_fit_in_memory_exits_2_before_planning(tmp_path, monkeypatch):
    from proxops import cli_options

    def refuse(*_args, **_kwargs):
        raise Enumerated("the chunks were planned")

    monkeypatch.setattr(runner, "plan", refuse)
    monkeypatch.setattr(cli_options, "available_memory_bytes", lambda: 2**30)  # a machine with 1 GiB free
    f = tmp_path / "s.toml"
    f.write_text(to_toml({**BASE, "sensors": [{"sensor": "exact", "trials": 10_000_000}], "chunk_trials": 10_000}))
    out = tmp_path / "out"
    res = cli.invoke(app, ["study", str(f), "--out", str(out)])
    assert res.exit_code == 2, res.output
    text = " ".join(res.output.translate({ord(c): " " for c in "│╭╮╰╯─"}).split())
    assert "to plan" in text and "GiB available" in text and "Traceback" not in text
    assert not out.exists()
