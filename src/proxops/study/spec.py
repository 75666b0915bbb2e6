"""Study definitions: a TOML file (or a built-in name) validated into frozen models.

A study is the grid initial conditions x architectures x sensor configurations x
profiles, with a number of trials per cell. Unknown keys, wrong types and
impossible values are errors that name the field and the file.

Example (``my-study.toml``)::

    name = "my-study"
    seed = 7
    profiles = ["physical"]
    archs = ["deliberative", "reactive"]
    approach = "rbar"              # or "vbar": offsets along y, port facing +y
    chunk_trials = 1000            # trials per chunk (does not change results)

    [grid]                         # initial offsets from the CW origin, cm
    approach_cm = [254, 762, 1270] # along the approach axis (x for rbar, y for vbar)
    lateral_cm = [0, 127, -127]    # the other in-plane axis
    cross_cm = [0, 94, -94]        # z

    [[sensors]]
    sensor = "laser"
    filter = "kalman"
    trials = 100
"""

from __future__ import annotations

import hashlib
import itertools
import json
import tomllib
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from proxops.paper_data import GRID_X_CM, GRID_Y_CM, GRID_Z_CM

MAX_CHUNKS = 100_000
"""The most chunks a study may have (the plan and the manifest hold one entry per chunk)."""


class SpecError(ValueError):
    """A study file or name that cannot be used; the message names the field and the file."""


class _Frozen(BaseModel):
    # strict: `true` is not a number and "5" is not an integer (integers still pass as floats)
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


MAX_OFFSET_CM = 1e8
"""The largest initial offset from the target, cm (1000 km, as `--ic`)."""


def _finite_list(v: list[float], what: str) -> list[float]:
    if not v:
        raise ValueError(f"{what} must not be empty")
    if not all(np.isfinite(x) for x in v):
        raise ValueError(f"{what} must hold finite numbers")
    if any(abs(x) > MAX_OFFSET_CM for x in v):
        raise ValueError(f"{what} holds offsets beyond {MAX_OFFSET_CM:g} cm (1000 km), where the CW model means nothing")
    return v


class Grid(_Frozen):
    approach_cm: list[float] = Field(min_length=1)
    lateral_cm: list[float] = Field(min_length=1)
    cross_cm: list[float] = Field(min_length=1)

    @field_validator("approach_cm", "lateral_cm", "cross_cm")
    @classmethod
    def _finite(cls, v, info):
        v = _finite_list(v, info.field_name)
        dup = sorted({x for x in v if v.count(x) > 1})  # -0.0 == 0.0
        if dup:
            raise ValueError(f"{info.field_name} lists {dup} more than once (its trials would be pooled)")
        return v


class SensorCell(_Frozen):
    sensor: str
    filter: str = "none"
    trials: int = Field(gt=0, le=10_000_000)

    @field_validator("filter")
    @classmethod
    def _known_filter(cls, v):
        from proxops.gnc.estimators import ESTIMATORS

        if v not in ESTIMATORS:
            raise ValueError(f"unknown filter {v!r}; available: {', '.join(ESTIMATORS)}")
        return v


class StudySpec(_Frozen):
    name: str = Field(min_length=1)
    seed: int = Field(default=2015, ge=0, le=2**63 - 1)
    profiles: list[str] = Field(default=["physical"], min_length=1)
    archs: list[str] = Field(min_length=1)
    approach: Literal["rbar", "vbar"] = "rbar"
    grid: Grid
    sensors: list[SensorCell] = Field(min_length=1)
    dt_s: float | None = Field(default=None, ge=1e-6, le=10.0)  # the same limits as `--dt` (cli_options.MIN_DT_S, MAX_DT_S)
    max_time_s: float | None = Field(default=None, gt=0)
    chunk_trials: int = Field(default=2700, gt=0)
    trajectory_ics_cm: list[list[float]] = Field(default=[[254.0, 127.0, 94.0]])
    """Initial conditions (x, y, z cm) whose first `trajectories_per_cell` trials store every step.
    Default: the paper's (254, 127, 94) cm cell in the study's approach frame ((127, 254, 94)
    for V-bar), if the grid has it, else none."""

    @model_validator(mode="before")
    @classmethod
    def _default_trajectory_cell(cls, data):
        if isinstance(data, dict) and "trajectory_ics_cm" not in data and isinstance(data.get("grid"), (dict, Grid)):
            g = data["grid"] if isinstance(data["grid"], dict) else data["grid"].model_dump()
            a, lat, cross = 254.0, 127.0, 94.0

            def has(key, value):  # the grid is not validated yet: anything may stand here
                axis = g.get(key)
                return isinstance(axis, list) and any(type(x) in (int, float) and x == value for x in axis)

            inside = has("approach_cm", a) and has("lateral_cm", lat) and has("cross_cm", cross)
            ic = [a, lat, cross] if data.get("approach", "rbar") == "rbar" else [lat, a, cross]
            data = {**data, "trajectory_ics_cm": [ic] if inside else []}
        return data
    trajectories_per_cell: int = Field(default=1, ge=0, le=1000)
    camera_target: str | None = None
    """Camera sensors: the target model file (JSON); None for the shipped target."""

    @field_validator("profiles")
    @classmethod
    def _known_profiles(cls, v):
        from proxops.profiles import PROFILES

        bad = [p for p in v if p not in PROFILES]
        if bad:
            raise ValueError(f"unknown profile(s) {bad}; available: {', '.join(PROFILES)}")
        return v

    @field_validator("archs")
    @classmethod
    def _known_archs(cls, v):
        from proxops.gnc import controllers

        known = controllers.available()
        bad = [a for a in v if a not in known]
        if bad:
            raise ValueError(f"unknown architecture(s) {bad}; available: {', '.join(known)}")
        return v

    @field_validator("sensors")
    @classmethod
    def _known_sensors(cls, v):
        from proxops.truth.sensors import SENSORS

        bad = [c.sensor for c in v if c.sensor not in SENSORS]
        if bad:
            raise ValueError(f"unknown sensor(s) {bad}; available: {', '.join(SENSORS)}")
        return v

    @field_validator("camera_target")
    @classmethod
    def _loadable_target(cls, v):
        if v is not None:
            from proxops.scene.target import load_target

            load_target(v)  # its ValueError names the file and the field inside it
        return v

    @field_validator("trajectory_ics_cm")
    @classmethod
    def _ic_triples(cls, v):
        for ic in v:
            if len(ic) != 3:
                raise ValueError(f"each initial condition needs three numbers (x, y, z cm), got {ic}")
        return v

    @model_validator(mode="after")
    def _consistent(self):
        from proxops import profiles
        from proxops.sim import MAX_STEPS

        if self.max_time_s is not None and not np.isfinite(self.max_time_s):
            raise ValueError("max_time_s must be finite")
        for what, items in (("profiles", self.profiles), ("archs", self.archs),
                            ("sensors", [(c.sensor, c.filter) for c in self.sensors])):
            dup = sorted({str(x) for x in items if items.count(x) > 1})
            if dup:
                raise ValueError(f"{what} lists {', '.join(dup)} more than once (its trials would be pooled)")
        for name in self.profiles:
            prof = profiles.get(name)
            dt = self.dt_s or prof.dt_s
            steps = (self.max_time_s or prof.max_time_s) / dt
            if steps > MAX_STEPS:
                raise ValueError(f"max_time_s / dt_s is {steps:.3g} steps, over the cap of {MAX_STEPS:,} steps per trial")
            if prof.keepout_radius_m is not None:
                inside = [ic for ic in self.initial_conditions_cm().tolist() if np.linalg.norm(ic) / 100.0 < prof.keepout_radius_m]
                if inside:
                    raise ValueError(f"grid: the initial condition {inside[0]} cm is inside the target's keep-out sphere "
                                     f"({prof.keepout_radius_m * 100:g} cm) of the {name} profile")
        n_chunks = sum(-(-len(self.archs) * len(self.initial_conditions_cm()) * c.trials // self.chunk_trials)
                       for c in self.sensors) * len(self.profiles)
        if n_chunks > MAX_CHUNKS:
            raise ValueError(f"chunk_trials = {self.chunk_trials} makes {n_chunks:,} chunks, over the cap of {MAX_CHUNKS:,}; "
                             "use larger chunks (results do not depend on the chunk size)")
        cameras = [c.sensor for c in self.sensors if c.sensor.startswith("camera")]
        if cameras and self.approach != "rbar":
            raise ValueError(f"sensors: the {cameras[0]} sensor supports the R-bar approach only (its camera looks along -x)")
        cells = {tuple(ic) for ic in self.initial_conditions_cm().tolist()}
        for ic in self.trajectory_ics_cm:
            if not all(np.isfinite(ic)):
                raise ValueError(f"trajectory_ics_cm: {ic} must hold finite numbers")
            if tuple(float(x) for x in ic) not in cells:
                raise ValueError(f"trajectory_ics_cm: {ic} is not an initial condition of the grid, so nothing would be stored")
        return self

    # ---- derived
    def initial_conditions_cm(self) -> np.ndarray:
        """(n_ics, 3) initial offsets (x, y, z cm), in grid order."""
        g = self.grid
        rows = []
        for a, lat, cross in itertools.product(g.approach_cm, g.lateral_cm, g.cross_cm):
            rows.append((a, lat, cross) if self.approach == "rbar" else (lat, a, cross))
        return np.array(rows, dtype=np.float64)

    def with_profiles(self, profiles: list[str]) -> StudySpec:
        return self.model_copy(update={"profiles": list(profiles)})

    def canonical_json(self) -> str:
        return json.dumps(self.model_dump(mode="json"), sort_keys=True)

    def input_hashes(self) -> dict[str, str]:
        """SHA-256 of the content of every input file the study reads (the camera target model)."""
        if self.camera_target is None:
            return {}
        return {"camera_target": hashlib.sha256(Path(self.camera_target).read_bytes()).hexdigest()}

    def digest(self) -> str:
        """Hash of everything that determines the study's results, input files' contents included
        (the chunk size does not)."""
        d = self.model_dump(mode="json")
        d.pop("chunk_trials")
        d["inputs"] = self.input_hashes()
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]

    @property
    def n_trials(self) -> int:
        return len(self.profiles) * len(self.archs) * len(self.initial_conditions_cm()) * sum(c.trials for c in self.sensors)


def _format_error(e: ValidationError, source: str) -> str:
    parts = []
    for err in e.errors():
        loc = ".".join(str(x) for x in err["loc"]) or "(top level)"
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        parts.append(f"field '{loc}': {msg}")
    return f"invalid study {source}: " + "; ".join(parts) + "."


def from_dict(data: dict, source: str = "<dict>") -> StudySpec:
    try:
        return StudySpec.model_validate(data)
    except ValidationError as e:
        raise SpecError(_format_error(e, source)) from None


def load(path: Path) -> StudySpec:
    """Read and validate a TOML study file."""
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as e:
        raise SpecError(f"cannot read study file {path}: {e.strerror or e}.") from None
    except UnicodeDecodeError as e:
        raise SpecError(f"study file {path} is not UTF-8 text (byte {e.start}); TOML files must be UTF-8.") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SpecError(f"study file {path} is not valid TOML: {e}.") from None
    target = data.get("camera_target")
    if isinstance(target, str) and not Path(target).is_absolute():
        data["camera_target"] = str((Path(path).parent / target).resolve())  # relative to the study file's folder
    return from_dict(data, f"file {path}")


_PAPER_GRID = Grid(approach_cm=list(GRID_X_CM), lateral_cm=list(GRID_Y_CM), cross_cm=list(GRID_Z_CM))
_NONCAMERA = [SensorCell(sensor="exact", trials=100), SensorCell(sensor="laser", trials=100), SensorCell(sensor="laser", filter="kalman", trials=100)]
_CAMERA = [SensorCell(sensor="camera", trials=10), SensorCell(sensor="camera", filter="kalman", trials=10)]
_ARCHS = ["deliberative", "reactive"]


def builtin(name: str) -> StudySpec:
    """The built-in studies by name (see `BUILTIN`)."""

    def spec(**kw):
        return StudySpec(archs=_ARCHS, grid=_PAPER_GRID, **kw)

    studies = {
        "paper": lambda: spec(name="paper", sensors=_NONCAMERA),
        "paper-vbar": lambda: spec(name="paper-vbar", sensors=_NONCAMERA, approach="vbar"),
        "quick": lambda: StudySpec(
            name="quick",
            archs=_ARCHS,
            grid=Grid(approach_cm=[254.0], lateral_cm=[0.0, 127.0], cross_cm=[94.0]),
            sensors=[SensorCell(sensor="exact", trials=4), SensorCell(sensor="laser", filter="kalman", trials=6)],
            chunk_trials=7,
        ),
        "paper-camera": lambda: spec(name="paper-camera", sensors=_CAMERA, chunk_trials=10),
        "paper-full": lambda: spec(name="paper-full", sensors=_NONCAMERA + _CAMERA),
    }
    if name not in studies:
        raise SpecError(f"unknown study {name!r}: not a file, and not a built-in study ({', '.join(studies)}).")
    return studies[name]()


BUILTIN = ("paper", "paper-vbar", "quick", "paper-camera", "paper-full")


def resolve(name_or_file: str) -> StudySpec:
    """A built-in study name, or the path of a TOML study file."""
    p = Path(name_or_file)
    if p.suffix == ".toml" or p.exists():
        return load(p)
    return builtin(name_or_file)
