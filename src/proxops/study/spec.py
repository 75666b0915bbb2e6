"""Study definitions: a TOML file (or a built-in name) validated into frozen models.

A study is initial states x architectures x sensor configurations x profiles,
with a number of trials (repetitions) per cell. The initial states are a grid
or drawn (`[ics]`); model parameters can be set (`[model]`) or drawn per trial
(`[dispersions]`); architectures are registered controllers, plugin files and
parameter settings (`[[archs]]`). Unknown keys, wrong types and impossible
values are errors that name the field and the file.

Example (``my-study.toml``):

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

Dispersed (the study file format: the Studies guide):

    archs = [{ name = "deliberative" }, { name = "deliberative", label = "slow", params = { approach_speed_mps = 0.01 } },
             { name = "pd-approach", plugin = "my_controller.py" }]

    [ics]
    sampler = "sobol"              # grid | uniform | normal | lhs | sobol
    n = 64
    center_cm = [762, 0, 0]
    half_width_cm = [508, 127, 94]
    velocity_sigma_cm_s = [0.05, 0.05, 0.05]

    [model]
    altitude_km = 500

    [dispersions]
    laser_error = { uniform = [0.05, 0.15] }

Swept (each value, or each combination of values, is a cell of its own on the same draws):

    [sweep]
    laser_rel_error = [0.0, 0.05, 0.1]      # a model parameter
    approach_speed_mps = [0.01, 0.02]       # a controller parameter every architecture declares
"""

from __future__ import annotations

import hashlib
import itertools
import json
import re
import tomllib
import zlib
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from proxops.paper_data import GRID_X_CM, GRID_Y_CM, GRID_Z_CM

MAX_CHUNKS = 100_000
"""The most chunks a study may have (the plan and the manifest hold one entry per chunk)."""

MAX_STATES = 100_000
"""The most initial states a study may have, grid or drawn (each drawn state costs its own seeded draw)."""

MAX_TRIALS = 100_000_000
"""The most trials a study may plan (the plan holds about a hundred bytes per trial)."""

MAX_DISPERSED_DRAWS = 1_000_000
"""The most (state, repetition) pairs of a study with `[dispersions]`: each pair draws each parameter from its own seed."""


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
    """The `[grid]` table: initial offsets from the CW origin, cm; every combination of the three lists is a state."""

    approach_cm: list[float] = Field(min_length=1)
    """Offsets along the approach axis (LVLH x for R-bar, y for V-bar), cm."""
    lateral_cm: list[float] = Field(min_length=1)
    """Offsets along the other in-plane axis (y for R-bar, x for V-bar), cm."""
    cross_cm: list[float] = Field(min_length=1)
    """Cross-track offsets (LVLH z), cm."""

    @field_validator("approach_cm", "lateral_cm", "cross_cm")
    @classmethod
    def _finite(cls, v, info):
        v = _finite_list(v, info.field_name)
        seen, dup = set(), set()
        for x in v:  # -0.0 == 0.0; a set, so that a long list costs its length, not its square
            (dup if x in seen else seen).add(x)
        dup = sorted(dup)
        if dup:
            raise ValueError(f"{info.field_name} lists {dup} more than once (its trials would be pooled)")
        return v


class SensorCell(_Frozen):
    """One `[[sensors]]` entry: a sensor, a filter and the trials per initial state; one cell per architecture."""

    sensor: str
    """A registered sensor: exact, laser, camera, camera-pnp, laser+camera, ..."""
    filter: str = "none"
    """A registered estimator: none, kalman, cw-kalman."""
    trials: int = Field(gt=0, le=10_000_000)
    """Repetitions per initial state (each with its own draws)."""
    approach: Literal["rbar", "vbar"] | None = None
    """This cell's approach (None: the study's); the grid turns with it, drawn states do not."""

    @field_validator("filter")
    @classmethod
    def _known_filter(cls, v):
        from proxops.gnc.estimators import ESTIMATORS

        if v not in ESTIMATORS:
            raise ValueError(f"unknown filter {v!r}; available: {', '.join(ESTIMATORS)}")
        return v


SAMPLERS = ("grid", "uniform", "normal", "lhs", "sobol")
"""The ways `[ics]` makes initial states."""

MAX_SPEED_CM_S = 1e4
"""The largest initial relative speed, cm/s (100 m/s, as `run --v0`); a velocity sigma may be a tenth of it."""

REPS_STRIDE = 10_000_000
"""draw_id = state index * REPS_STRIDE + repetition: the same state and repetition share every draw in every cell."""


def _triple(v, what, positive=False):
    if v is None:
        return v
    if len(v) != 3:
        raise ValueError(f"{what} needs three numbers (x, y, z), got {v}")
    _finite_list(v, what)
    if positive and any(x < 0 for x in v):
        raise ValueError(f"{what} must not be negative, got {v}")
    return v


class Ics(_Frozen):
    """How the initial states are made: the `[grid]` (default) or drawn, in LVLH (x, y, z) cm."""

    sampler: Literal["grid", "uniform", "normal", "lhs", "sobol"] = "grid"
    """grid (the `[grid]` table), uniform, normal, lhs (Latin hypercube) or sobol (scrambled Sobol points)."""
    n: int | None = Field(default=None, gt=0)
    """Drawn samplers: the number of states (at most `MAX_STATES`)."""
    center_cm: list[float] | None = None
    """Drawn samplers: the centre of the box or of the normal distribution, LVLH (x, y, z) cm."""
    half_width_cm: list[float] | None = None
    """uniform, lhs, sobol: the box is center +- half_width, cm."""
    sigma_cm: list[float] | None = None
    """normal: the per-axis standard deviation, cm."""
    velocity_sigma_cm_s: list[float] = [0.0, 0.0, 0.0]
    """Any sampler: each state's initial velocity is drawn N(0, sigma) per LVLH axis, cm/s."""

    @field_validator("center_cm", "half_width_cm", "sigma_cm", "velocity_sigma_cm_s")
    @classmethod
    def _triples(cls, v, info):
        v = _triple(v, info.field_name, positive=info.field_name != "center_cm")
        if info.field_name == "velocity_sigma_cm_s" and max(v) > MAX_SPEED_CM_S / 10:
            raise ValueError(f"velocity_sigma_cm_s {v} would draw speeds beyond the {MAX_SPEED_CM_S / 100:g} m/s of a "
                             "proximity operation")
        return v

    @model_validator(mode="after")
    def _complete(self):
        if self.sampler == "grid":
            extra = [k for k in ("n", "center_cm", "half_width_cm", "sigma_cm") if getattr(self, k) is not None]
            if extra:
                raise ValueError(f"sampler 'grid' takes its states from [grid]; {', '.join(extra)} belong to the drawn samplers")
            return self
        if self.n is not None and self.n > MAX_STATES:
            raise ValueError(f"ics.n: {self.n:,} drawn states is over the cap of {MAX_STATES:,} initial states per study; "
                             "draw fewer (or split the study)")
        width = "sigma_cm" if self.sampler == "normal" else "half_width_cm"
        other = "half_width_cm" if width == "sigma_cm" else "sigma_cm"
        missing = [k for k in ("n", "center_cm", width) if getattr(self, k) is None]
        if missing:
            raise ValueError(f"sampler {self.sampler!r} needs {', '.join(missing)}")
        if getattr(self, other) is not None:
            raise ValueError(f"sampler {self.sampler!r} takes {width}, not {other}")
        return self


class StartGroup(Ics):
    """One `[[starts]]` entry: initial states drawn around a hold point, flown on the group's own approach.

    The keys of `[ics]` (a drawing sampler, `n`, `center_cm` the hold point, `half_width_cm` or `sigma_cm`,
    `velocity_sigma_cm_s`), a `name` and an `approach`."""

    name: str = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")
    """The group's name (its trials' `start` column and the report's rows): letters, digits and ``_ . + -``."""
    approach: Literal["rbar", "vbar"] | None = None
    """The docking axis its trials fly (None: the study's)."""
    sampler: Literal["uniform", "normal", "lhs", "sobol"]
    """How the states are drawn around the hold point (as in `[ics]`; the grid sampler has no hold point)."""
    n: int = Field(gt=0)
    """The number of states drawn."""
    center_cm: list[float]
    """The hold point the states are dispersed about, LVLH (x, y, z) cm."""


class ArchEntry(_Frozen):
    """One architecture of a study: a registered controller (or one from a plugin file) at a parameter setting."""

    name: str = Field(min_length=1)
    """The registered controller's name (or the name the plugin file registers)."""
    label: str | None = Field(default=None, min_length=1)
    """The name its rows and report use (default: `name`); labels differ within a study."""
    plugin: str | None = None
    """A Python file that registers the controller (relative to the study file when loaded from one)."""
    params: dict[str, object] = {}
    """Settings validated against the controller's declared parameter model, over the profile's preset."""

    @property
    def key(self) -> str:
        """The label the study's rows and report use (the controller's name unless a label is given)."""
        return self.label or self.name


class Dispersion(_Frozen):
    """A per-trial distribution of one model parameter: ``{ uniform = [lo, hi] }`` or ``{ normal = [mean, sigma] }``."""

    uniform: list[float] | None = None
    """[low, high]: drawn uniformly between them."""
    normal: list[float] | None = None
    """[mean, sigma]: drawn from a normal distribution (draws outside the parameter's range are refused)."""

    @model_validator(mode="after")
    def _one(self):
        given = [k for k in ("uniform", "normal") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError("give exactly one of uniform = [low, high] or normal = [mean, sigma]")
        v = getattr(self, given[0])
        if len(v) != 2 or not all(np.isfinite(v)):
            raise ValueError(f"{given[0]} needs two finite numbers, got {v}")
        if self.uniform is not None and not v[0] < v[1]:
            raise ValueError(f"uniform = [low, high] needs low < high, got {v}")
        if self.normal is not None and not v[1] > 0:
            raise ValueError(f"normal = [mean, sigma] needs sigma > 0, got {v}")
        return self

    def draw(self, seed: int, name: str, draw_ids: np.ndarray) -> np.ndarray:
        """One value per draw id, from (seed, parameter name, draw id) alone."""
        tag = zlib.crc32(name.encode())
        out = np.empty(len(draw_ids))
        for i, d in enumerate(np.asarray(draw_ids).tolist()):
            rng = np.random.default_rng([int(seed), _DISPERSION_TAG, tag, int(d)])
            out[i] = rng.uniform(*self.uniform) if self.uniform is not None else rng.normal(*self.normal)
        return out


_DISPERSION_TAG, _VELOCITY_TAG, _QMC_TAG = 0x50415241, 0x56454C4F, 0x514D4331  # fixed stream tags ("PARA", "VELO", "QMC1")
_STARTS_TAG = 0x53545254  # "STRT": a start group's joint design (lhs, sobol)


MAX_SWEEP_CELLS = 1000
"""The most combinations of swept values a study may have (each one multiplies its cells)."""


@dataclass(frozen=True)
class ArchCell:
    """One architecture at one combination of the `[sweep]` values: a label of its own in the rows and the report."""

    index: int
    """The architecture's place in the study's `archs`."""
    entry: ArchEntry
    """The architecture, with any swept controller parameters in its `params`."""
    key: str
    """Its label: the architecture's, then each swept value (``deliberative laser_rel_error=0.05``)."""
    model: dict
    """The model settings it runs with: the study's `[model]` and the swept model parameters' values."""
    sweep: dict
    """The swept values of this cell ({name: value}; empty without a `[sweep]`)."""


def sweep_text(value) -> str:
    """A swept value as a label shows it."""
    if isinstance(value, bool):
        return str(value).lower()
    return f"{value:.12g}" if isinstance(value, int | float) else str(value)


def sweep_label(key: str, values: dict) -> str:
    """The label of architecture `key` at the swept `values`."""
    return " ".join([key, *(f"{n}={sweep_text(v)}" for n, v in values.items())])


def cell_model(model: dict, swept: dict) -> dict:
    """The model settings of a cell: the study's `[model]` with the cell's swept model values `swept`; where those
    set ``truth_model = "cw"``, without `[model]`'s settings of truth beyond CW (`proxops.params.TRUTH_PARAMS`: the
    CW truth has none), so that one `[model]` serves a sweep of the truth model over ``cw`` and the others."""
    from proxops import params

    out = {**model, **swept}
    if swept.get("truth_model") == "cw":
        out = {k: v for k, v in out.items() if k not in params.TRUTH_PARAMS or k in swept}
    return out


def sweep_combinations(sweep: dict) -> list[dict]:
    """Every combination of the swept values, the names in alphabetical order (the last varies fastest; a
    manifest's JSON sorts them too), each name's values in the file's order; [{}] without a sweep."""
    names = sorted(sweep)
    return [dict(zip(names, combo)) for combo in itertools.product(*(sweep[n] for n in names))]


def swept_labels(study: dict) -> dict[str, tuple[str, dict]]:
    """{label: (the architecture's own label, its swept values)} of a study as its manifest holds it
    (`model_dump`), in the study's order; empty without a sweep."""
    sweep = study.get("sweep") or {}
    if not sweep:
        return {}
    out = {}
    for a in study.get("archs", []):
        key = a if isinstance(a, str) else (a.get("label") or a["name"])
        for combo in sweep_combinations(sweep):
            out[sweep_label(key, combo)] = (key, combo)
    return out


def _archs_as_tables(v):
    if isinstance(v, list):
        return [{"name": a} if isinstance(a, str) else a for a in v]
    return v


class StudySpec(_Frozen):
    """A validated study file: what to compare (architectures x sensor cells x profiles) over which initial states.

    Loaded with `load` (a TOML file) or `from_dict`; a built-in study with `builtin`. Frozen: derive a
    variant with `with_profiles` or by validating a changed ``model_dump()``. The keys are those of
    the study file (`docs/studies.md`).
    """

    name: str = Field(min_length=1)
    """The study's name (in the report and the manifest)."""
    seed: int = Field(default=2015, ge=0, le=2**63 - 1)
    """With each trial's draw id, it fixes every random draw of the study."""
    profiles: list[str] = Field(default=["physical"], min_length=1)
    """The model profiles to run: paper and/or physical."""
    archs: list[ArchEntry] = Field(min_length=1)
    """The architectures compared (a name alone is a table with only `name`)."""
    approach: Literal["rbar", "vbar"] = "rbar"
    """The docking axis: rbar (port facing +x) or vbar (+y); a sensor cell may name its own."""
    grid: Grid | None = None
    """The grid of initial offsets (with the grid sampler)."""
    ics: Ics = Ics()
    """How the initial states are made: the grid, or drawn."""
    model: dict[str, float | bool | str] = {}
    """Model parameters set over every profile's values (`proxops params`; text for the few text parameters)."""
    dispersions: dict[str, Dispersion] = {}
    """Model parameters drawn per trial."""
    sweep: dict[str, list[float | bool | str]] = {}
    """Model or controller parameters, each with a list of values: every value (every combination, with several)
    is a cell of each architecture, on the same initial states and draws (`arch_cells`)."""
    starts: list[StartGroup] = []
    """Start groups (`[[starts]]`): initial states drawn around each group's hold point and flown on its approach,
    instead of `[grid]` or `[ics]`; the study's states are the groups' states, group after group."""
    sensors: list[SensorCell] = Field(min_length=1)
    """The sensor cells, each with its own trial count."""
    dt_s: float | None = Field(default=None, ge=1e-6, le=10.0)  # the same limits as `--dt` (cli_options.MIN_DT_S, MAX_DT_S)
    """The time step, s (None: each profile's)."""
    max_time_s: float | None = Field(default=None, gt=0)
    """The time limit per trial, s (None: each profile's)."""
    chunk_trials: int = Field(default=2700, gt=0)
    """Trials per chunk: affects speed and resume granularity, never results."""
    trajectory_ics_cm: list[list[float]] = Field(default=[[254.0, 127.0, 94.0]])
    """Initial conditions (x, y, z cm) whose first `trajectories_per_cell` trials store every step.
    Default: the paper's (254, 127, 94) cm cell in the study's approach frame ((127, 254, 94)
    for V-bar), if the grid has it, else none."""

    @model_validator(mode="before")
    @classmethod
    def _default_trajectory_cell(cls, data):
        if isinstance(data, dict) and "trajectory_ics_cm" not in data and not isinstance(data.get("grid"), (dict, Grid)):
            return {**data, "trajectory_ics_cm": []}  # drawn states (or no grid): nothing to default to
        if isinstance(data, dict) and "trajectory_ics_cm" not in data:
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
    """How many trials per cell store every step (at `trajectory_ics_cm`, or the first drawn states)."""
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

    @field_validator("archs", mode="before")
    @classmethod
    def _archs_tables(cls, v):
        return _archs_as_tables(v)

    @field_validator("archs")
    @classmethod
    def _known_archs(cls, v):
        from proxops.gnc import controllers, plugins

        sources = {}
        for i, a in enumerate(v):
            if sources.setdefault(a.name, a.plugin) != a.plugin:
                raise ValueError(f"archs.{i}.plugin: controller {a.name!r} would come from two files "
                                 f"({sources[a.name] or 'built in'} and {a.plugin or 'built in'}); give it one")
        for i, a in enumerate(v):
            if a.plugin is not None:
                try:
                    names = plugins.load(a.plugin)
                except plugins.PluginError as e:
                    raise ValueError(f"archs.{i}.plugin: {e}") from None
                if a.name not in names:
                    raise ValueError(f"archs.{i}.name: plugin {a.plugin} registers {', '.join(names)}, not {a.name!r}")
        for i, a in enumerate(v):
            if a.plugin is None and a.name in controllers._FROM_FILES:
                raise ValueError(f"archs.{i}.plugin: {a.name!r} comes from a plugin file; give its plugin = \"FILE.py\" "
                                 "here too, so that every worker loads it")
        known = controllers.available()
        bad = [a.name for a in v if a.name not in known]
        if bad:
            raise ValueError(f"unknown architecture(s) {bad}; available: {', '.join(known)} "
                             "(a controller from a file needs plugin = \"FILE.py\")")
        return v

    @field_validator("sensors")
    @classmethod
    def _known_sensors(cls, v):
        from proxops.truth.sensors import SENSORS

        bad = [c.sensor for c in v if c.sensor not in SENSORS]
        if bad:
            raise ValueError(f"unknown sensor(s) {bad}; available: {', '.join(SENSORS)}")
        from proxops import extras

        for i, c in enumerate(v):
            if extras.camera_sensor(c.sensor):
                try:
                    extras.require("camera", f"the {c.sensor} sensor")
                except extras.MissingExtra as e:
                    raise ValueError(f"sensors.{i}.sensor: {e}") from None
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
        if self.max_time_s is not None and not np.isfinite(self.max_time_s):
            raise ValueError("max_time_s must be finite")
        for what, items in (("profiles", self.profiles), ("archs (labels)", [a.key for a in self.archs]),
                            ("sensors", [(c.sensor, c.filter, self.cell_approach(c)) for c in self.sensors])):
            dup = sorted({str(x) for x in items if items.count(x) > 1})
            if dup:
                raise ValueError(f"{what} lists {', '.join(dup)} more than once (its trials would be pooled)")
        from proxops import params

        if self.starts:
            self._check_starts()
        elif self.ics.sampler == "grid" and self.grid is None:
            raise ValueError("grid: a study needs a [grid] table, or an [ics] table with a drawing sampler (uniform, normal, lhs, sobol)")
        if self.ics.sampler != "grid" and self.grid is not None:
            raise ValueError(f"grid: the [ics] sampler {self.ics.sampler!r} draws the initial states; remove the [grid] table")
        self._check_sizes()  # from the sizes alone, before anything enumerates the states or draws
        for key, top in (("dt_s", self.dt_s), ("max_time_s", self.max_time_s)):
            if key in self.model and top is not None:
                raise ValueError(f"model.{key}: also given as the top-level {key}; give it once")
        both = sorted(set(self.model) & set(self.dispersions))
        if both:
            raise ValueError(f"dispersions.{both[0]}: also set in [model]; a parameter is either set or dispersed")
        try:
            params.check_exclusive([*self.model, *self.dispersions])
        except params.ParamError as e:
            where = "dispersions" if e.name in self.dispersions else "model"
            raise ValueError(f"{where}.{e.name}: {e}") from None
        self._check_sweep()
        normal_draws = {}  # drawn once: the draws do not depend on the profile
        for name in self.profiles:
            for variant in self._model_variants():
                self._check_profile(name, variant, normal_draws)
        self.check_chunks(self.chunk_trials)
        for i, c in enumerate(self.sensors):
            if "camera" in c.sensor and self.starts and self.approaches() != ["rbar"]:
                raise ValueError(f"sensors.{i}: the {c.sensor} sensor supports the R-bar approach only (its camera looks "
                                 "along -x), and a start group flies the V-bar")
            if "camera" in c.sensor and self.cell_approach(c) != "rbar":
                raise ValueError(f"sensors.{i}: the {c.sensor} sensor supports the R-bar approach only (its camera looks along -x)")
        if (self.ics.sampler != "grid" or self.starts) and self.trajectory_ics_cm:
            raise ValueError("trajectory_ics_cm: drawn initial states store the trajectories of the first "
                             "trajectories_per_cell states; remove trajectory_ics_cm")
        cells = set()
        if self.ics.sampler == "grid":
            for approach in self.approaches():
                cells |= {tuple(ic) for ic in self.initial_conditions_cm(approach).tolist()}
        for ic in self.trajectory_ics_cm:
            if not all(np.isfinite(ic)):
                raise ValueError(f"trajectory_ics_cm: {ic} must hold finite numbers")
            if tuple(float(x) for x in ic) not in cells:
                raise ValueError(f"trajectory_ics_cm: {ic} is not an initial condition of the grid, so nothing would be stored")
        return self

    def _check_starts(self) -> None:
        """Start groups replace `[grid]` and `[ics]` and name the approach of their trials; their names differ."""
        if self.grid is not None or self.ics != Ics():
            raise ValueError(f"starts: the [[starts]] groups make the initial states; remove the "
                             f"{'[grid]' if self.grid is not None else '[ics]'} table")
        for i, c in enumerate(self.sensors):
            if c.approach is not None:
                raise ValueError(f"sensors.{i}.approach: each start group names the approach its trials fly "
                                 "(starts.N.approach); remove it here")
        names = [g.name for g in self.starts]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"starts: the name {dup[0]!r} is given to more than one start group (its trials would be pooled)")

    def _check_profile(self, name: str, variant: dict, normal_draws: dict) -> None:
        """The study's settings with the swept model values `variant` in profile `name`: dispersions, filters,
        controllers, steps per trial, initial states outside the keep-out sphere."""
        from proxops import params, profiles
        from proxops.gnc import controllers
        from proxops.sim import MAX_STEPS

        base = profiles.get(name)
        settings = cell_model(self.model, variant)
        try:
            params.validate(base, settings)
            prof = base.with_params(settings)  # the settings together (a keep-out sphere that reaches the port)
        except params.ParamError as e:
            where = "sweep" if e.name in variant else "model"
            raise ValueError(f"{where}.{e.name}: {e} ({name} profile)" if e.name else f"{where}: {e}") from None
        for pname, disp in self.dispersions.items():
            try:
                p = params.check_dispersible(pname, prof)
                bounds = disp.uniform or []
                for b in bounds:
                    p.check(b)
            except params.ParamError as e:
                raise ValueError(f"dispersions.{pname}: {e} ({name} profile)") from None
            if disp.normal is not None:
                if pname not in normal_draws:
                    normal_draws[pname] = disp.draw(self.seed, pname, self.all_draw_ids())
                vals = normal_draws[pname]
                bad = [x for x in vals.tolist() if not _accepts(p, x)]
                if bad:
                    raise ValueError(f"dispersions.{pname}: {len(bad)} of the {vals.size} normal draws fall outside the "
                                     f"parameter's range {p.range_text} {p.unit} (e.g. {bad[0]:.4g}); use a smaller sigma "
                                     "or a uniform range")
        for i, c in enumerate(self.sensors):
            try:  # a filter a profile's navigation cannot run
                prof.estimator(c.filter)
            except ValueError as e:
                raise ValueError(f"sensors.{i}.filter: {e}") from None
        cells = [c for c in self.arch_cells() if c.model == settings]
        for cell, approach in ((c, ap) for ap in self.approaches() for c in cells):
            i, a = cell.index, cell.entry
            port = profiles.APPROACH_PORTS_M[approach]
            try:
                p = controllers.resolve_params(a.name, prof.controller_params.get(a.name), a.params)
            except ValueError as e:
                swept = [k for k in cell.sweep if k not in params.PARAMS]
                where = f"sweep.{swept[0]}" if len(swept) == 1 else "sweep" if swept else f"archs.{i}.params"
                raise ValueError(f"{where}: {cell.key}: {e}") from None
            try:  # the factory itself may refuse a setting its model let through
                ctx = controllers.ControllerContext(prof.name, prof.n_radps, self.dt_s or prof.dt_s, port, p)
                controllers.make(a.name, ctx).init_memory(1)
            except Exception as e:
                raise ValueError(f"archs.{i}: controller {a.name!r} cannot be built with these parameters in the "
                                 f"{name} profile: {type(e).__name__}: {e}") from None
        dt = self.dt_s or prof.dt_s
        steps = (self.max_time_s or prof.max_time_s) / dt
        if steps > MAX_STEPS:
            raise ValueError(f"max_time_s / dt_s is {steps:.3g} steps, over the cap of {MAX_STEPS:,} steps per trial")
        if prof.keepout_radius_m is not None:
            ics = self.initial_conditions_cm()
            inside = ics[np.linalg.norm(ics, axis=1) / 100.0 < prof.keepout_radius_m].tolist()
            if inside:
                where = "starts" if self.starts else "grid" if self.ics.sampler == "grid" else "ics"
                raise ValueError(f"{where}: the initial condition {[round(x, 3) for x in inside[0]]} cm is inside the target's "
                                 f"keep-out sphere ({prof.keepout_radius_m * 100:g} cm) of the {name} profile"
                                 + ("" if where == "grid" else f" ({len(inside)} of {self.n_states} drawn states are); "
                                    "move center_cm or narrow the spread"))

    def _check_sweep(self) -> None:
        """Each swept name a model parameter (set neither in [model] nor in [dispersions]) or a controller parameter
        every architecture declares (and none sets); each list non-empty and without repeats; not too many cells."""
        from proxops import params
        from proxops.gnc import controllers

        n = 1
        for name, values in self.sweep.items():
            if not values:
                raise ValueError(f"sweep.{name}: give a list of at least one value")
            if len({(type(v), v) for v in values}) != len(values):
                raise ValueError(f"sweep.{name}: lists a value more than once (its trials would be pooled)")
            if any(isinstance(v, float) and not np.isfinite(v) for v in values):
                raise ValueError(f"sweep.{name}: values must be finite")
            n *= len(values)
            if name in params.PARAMS:
                if name in ("dt_s", "max_time_s") and getattr(self, name) is not None:
                    raise ValueError(f"sweep.{name}: also given as the top-level {name}; give it once")
                for table in ("model", "dispersions"):
                    if name in getattr(self, table):
                        raise ValueError(f"sweep.{name}: also given in [{table}]; a parameter is set, dispersed or swept")
                continue
            for i, a in enumerate(self.archs):
                model = controllers.params_model(a.name)
                fields = _param_fields(model)
                if name not in fields:
                    raise ValueError(f"sweep.{name}: neither a model parameter (`proxops params`) nor a parameter of "
                                     f"archs.{i} ({a.key!r}: " + (", ".join(fields) or "it declares none") + ")")
                if name in a.params:
                    raise ValueError(f"sweep.{name}: also set in archs.{i}.params; a parameter is set or swept")
        if n > MAX_SWEEP_CELLS:
            raise ValueError(f"sweep: {n:,} combinations of values, over the cap of {MAX_SWEEP_CELLS:,}")
        try:
            params.check_exclusive([*self.model, *self.dispersions, *(k for k in self.sweep if k in params.PARAMS)])
        except params.ParamError as e:
            raise ValueError(f"sweep.{e.name}: {e}") from None

    def _model_variants(self) -> list[dict]:
        """Every combination of the swept model parameters' values ([{}] where none is swept)."""
        from proxops import params

        return sweep_combinations({k: v for k, v in self.sweep.items() if k in params.PARAMS})

    def arch_cells(self) -> list[ArchCell]:
        """Each architecture at each combination of the swept values (`sweep_combinations`), the architectures
        in the study's order."""
        from proxops import params

        out = []
        for i, a in enumerate(self.archs):
            for combo in sweep_combinations(self.sweep):
                model = cell_model(self.model, {k: v for k, v in combo.items() if k in params.PARAMS})
                ctrl = {k: v for k, v in combo.items() if k not in params.PARAMS}
                entry = a.model_copy(update={"params": {**a.params, **ctrl}}) if ctrl else a
                out.append(ArchCell(i, entry, sweep_label(a.key, combo), model, combo))
        return out

    def _check_sizes(self) -> None:
        """Refuse a study too large to plan, from its sizes alone (arithmetic: nothing is enumerated or drawn)."""
        n = self.n_states
        if n > MAX_STATES:
            where = "starts" if self.starts else "grid" if self.ics.sampler == "grid" else "ics.n"
            shape = " + ".join(f"{g.n:,}" for g in self.starts) if self.starts else \
                " x ".join(f"{len(getattr(self.grid, k)):,}" for k in ("approach_cm", "lateral_cm", "cross_cm")) \
                if self.ics.sampler == "grid" else f"{n:,}"
            raise ValueError(f"{where}: the study has {shape} = {n:,} initial states, over the cap of {MAX_STATES:,} "
                             "initial states per study; use fewer (or split the study)")
        if self.n_trials > MAX_TRIALS:
            raise ValueError(f"sensors: the study plans {self.n_trials:,} trials (profiles x archs x initial states x trials "
                             f"per cell), over the cap of {MAX_TRIALS:,} trials per study; run fewer (or split the study)")
        pairs = n * max(c.trials for c in self.sensors)
        if self.dispersions and pairs > MAX_DISPERSED_DRAWS:
            raise ValueError(f"dispersions: {n:,} initial states x {max(c.trials for c in self.sensors):,} repetitions = "
                             f"{pairs:,} draws per dispersed parameter, over the cap of {MAX_DISPERSED_DRAWS:,}; use fewer "
                             "states or trials")

    def n_chunks(self, chunk_trials: int | None = None) -> int:
        """How many chunks the study plans with `chunk_trials` trials per chunk (default: its own), from its sizes."""
        size = chunk_trials or self.chunk_trials
        if self.starts:  # a chunk never spans two start groups (they fly different approaches)
            return sum(-(-g.n * c.trials // size) for g in self.starts for c in self.sensors) * self.n_arch_cells \
                * len(self.profiles)
        per_state = self.n_arch_cells * self.n_states
        return sum(-(-per_state * c.trials // size) for c in self.sensors) * len(self.profiles)

    def check_chunks(self, chunk_trials: int) -> None:
        """Refuse a chunk size that makes more than `MAX_CHUNKS` chunks (ValueError naming chunk_trials and the cap)."""
        n_chunks = self.n_chunks(chunk_trials)
        if n_chunks > MAX_CHUNKS:
            raise ValueError(f"chunk_trials = {chunk_trials:,} makes {n_chunks:,} chunks, over the cap of {MAX_CHUNKS:,}; "
                             "use larger chunks (results do not depend on the chunk size)")

    # ---- derived
    @property
    def n_states(self) -> int:
        """The number of initial states (the grid's combinations, the drawn `n` or the start groups' `n`s), from the
        sizes alone."""
        if self.starts:
            return sum(g.n for g in self.starts)
        if self.ics.sampler != "grid":
            return int(self.ics.n)
        g = self.grid
        return len(g.approach_cm) * len(g.lateral_cm) * len(g.cross_cm)

    def initial_conditions_cm(self, approach: str | None = None) -> np.ndarray:
        """(n_states, 3) initial offsets (x, y, z cm): the grid in grid order for `approach` (default: the
        study's), or the drawn states (the same for every approach; with start groups, group after group)."""
        if self.ics.sampler != "grid" or self.starts:
            return self._drawn_cm.copy()
        g, approach = self.grid, approach or self.approach
        rows = []
        for a, lat, cross in itertools.product(g.approach_cm, g.lateral_cm, g.cross_cm):
            rows.append((a, lat, cross) if approach == "rbar" else (lat, a, cross))
        return np.array(rows, dtype=np.float64)

    @cached_property
    def _drawn_cm(self) -> np.ndarray:  # drawn once per spec (validation and planning read it often)
        if self.starts:  # each group from its own states' indices (uniform, normal) or its own stream (lhs, sobol)
            return np.concatenate([_draw_positions(g, self.seed, first, k) for k, (g, first)
                                   in enumerate(zip(self.starts, self.start_firsts()))])
        return _draw_positions(self.ics, self.seed)

    def start_firsts(self) -> list[int]:
        """The index of each start group's first state among the study's states ([] without start groups)."""
        return np.cumsum([0] + [g.n for g in self.starts])[:-1].tolist()

    def start_approach(self, group: StartGroup) -> str:
        """The approach ("rbar" or "vbar") a start group's trials fly: its own, else the study's."""
        return group.approach or self.approach

    def cell_approach(self, cell: SensorCell) -> str:
        """The approach ("rbar" or "vbar") a sensor cell flies: its own, else the study's."""
        return cell.approach or self.approach

    def approaches(self) -> list[str]:
        """The approaches the study's cells (or its start groups) use."""
        if self.starts:
            return sorted({self.start_approach(g) for g in self.starts})
        return sorted({self.cell_approach(c) for c in self.sensors})

    def initial_velocities_cm_s(self) -> np.ndarray:
        """(n_states, 3) initial velocities (cm/s): zero, or N(0, velocity_sigma_cm_s) per state from (seed, state index)."""
        n = self.n_states
        if self.starts:  # each state with its group's sigma
            sig = np.repeat([g.velocity_sigma_cm_s for g in self.starts], [g.n for g in self.starts], axis=0)
        else:
            sig = np.broadcast_to(np.asarray(self.ics.velocity_sigma_cm_s, dtype=np.float64), (n, 3))
        if not sig.any():
            return np.zeros((n, 3))
        return np.array([sig[i] * np.random.default_rng([self.seed, _VELOCITY_TAG, i]).standard_normal(3) for i in range(n)])

    def all_draw_ids(self) -> np.ndarray:
        """Every (state, repetition) draw id of the study, sorted."""
        n = self.n_states
        reps = max(c.trials for c in self.sensors)
        return (np.arange(n)[:, None] * REPS_STRIDE + np.arange(reps)[None, :]).ravel()

    def trial_params(self, draw_ids: np.ndarray) -> dict[str, np.ndarray]:
        """The dispersed parameters' values for `draw_ids` ({name: (n,) array}; empty if none are dispersed)."""
        return {name: d.draw(self.seed, name, draw_ids) for name, d in sorted(self.dispersions.items())}

    def arch_configs(self) -> list[tuple[ArchCell, str | None]]:
        """Each architecture cell (`arch_cells`) with its plugin file's text (None for registered controllers)."""
        from proxops.gnc import plugins

        texts = {}
        for a in self.archs:
            if a.plugin is not None and a.plugin not in texts:
                texts[a.plugin] = plugins.read(a.plugin)
        return [(c, texts.get(c.entry.plugin)) for c in self.arch_cells()]

    def with_profiles(self, profiles: list[str], source: str = "<dict>") -> StudySpec:
        """The same study in other profiles, validated again (its settings must hold in each)."""
        return from_dict({**self.model_dump(mode="json"), "profiles": list(profiles)}, source)

    def _dump(self) -> dict:
        """`model_dump` without an empty sweep (so a study without one keeps the digest it had before sweeps)."""
        d = self.model_dump(mode="json")
        for key in ("sweep", "starts"):  # a study without them keeps the digest it had before they existed
            if not d[key]:
                d.pop(key)
        return d

    def canonical_json(self) -> str:
        """The spec as JSON with sorted keys: the same study always gives the same text (the digest's input)."""
        return json.dumps(self._dump(), sort_keys=True)

    def input_hashes(self) -> dict[str, str]:
        """SHA-256 of the content of every input file the study reads (the camera target model, plugin files and
        the modules next to them that they import)."""
        from proxops.gnc import plugins

        out = {}
        if self.camera_target is not None:
            out["camera_target"] = hashlib.sha256(Path(self.camera_target).read_bytes()).hexdigest()
        lens = self.model.get("camera_distortion_file")
        if isinstance(lens, str):
            out["camera_distortion_file"] = hashlib.sha256(Path(lens).read_bytes()).hexdigest()
        for a in self.archs:
            if a.plugin is not None:
                out[f"plugin:{a.plugin}"] = hashlib.sha256(Path(a.plugin).read_bytes()).hexdigest()
                for m in plugins.local_modules(a.plugin):  # the files next to it that it imports
                    out[f"plugin-module:{m}"] = hashlib.sha256(m.read_bytes()).hexdigest()
        return out

    def digest(self) -> str:
        """Hash of everything that determines the study's results, input files' contents included
        (the chunk size does not)."""
        d = self._dump()
        d.pop("chunk_trials")
        d["inputs"] = self.input_hashes()
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]

    @property
    def n_trials(self) -> int:
        """The number of trials the study plans: profiles x architectures (x swept values) x initial states x trials per cell."""
        return len(self.profiles) * self.n_arch_cells * self.n_states * sum(c.trials for c in self.sensors)

    @property
    def n_arch_cells(self) -> int:
        """Architectures times combinations of swept values (`arch_cells`), from the sizes alone."""
        return len(self.archs) * int(np.prod([len(v) for v in self.sweep.values()], dtype=np.int64))


def _param_fields(model) -> list[str]:
    """The field names of a controller's parameter model (a dataclass or a pydantic model; [] for None)."""
    import dataclasses

    if model is None:
        return []
    if dataclasses.is_dataclass(model):
        return [f.name for f in dataclasses.fields(model)]
    return list(getattr(model, "model_fields", {}))


def _accepts(p, value) -> bool:
    from proxops.params import ParamError

    try:
        p.check(value)
    except ParamError:
        return False
    return True


def _draw_positions(ics: Ics, seed: int, first: int = 0, stream: int | None = None) -> np.ndarray:
    """The drawn initial positions (n, 3) cm: uniform and normal per state from (seed, state index); lhs and sobol
    a joint design over the n states (scipy.stats.qmc, scrambled, seeded by the study seed). A start group's states
    are the study's states `first`, `first` + 1, ..., and its joint design has its own `stream` (its place)."""
    from scipy.stats import qmc

    c = np.asarray(ics.center_cm, dtype=np.float64)
    design = [seed, _QMC_TAG] + ([] if stream is None else [_STARTS_TAG, stream])
    if ics.sampler == "normal":
        sig = np.asarray(ics.sigma_cm, dtype=np.float64)
        return np.array([c + sig * np.random.default_rng([seed, _QMC_TAG, first + i]).standard_normal(3) for i in range(ics.n)])
    hw = np.asarray(ics.half_width_cm, dtype=np.float64)
    if ics.sampler == "uniform":
        u = np.array([np.random.default_rng([seed, _QMC_TAG, first + i]).random(3) for i in range(ics.n)])
    elif ics.sampler == "lhs":
        u = qmc.LatinHypercube(d=3, rng=np.random.default_rng(design)).random(ics.n)
    else:  # sobol: the first n points of a scrambled base-2 sequence (balanced when n is a power of two)
        m = max(0, int(np.ceil(np.log2(ics.n))))
        u = qmc.Sobol(d=3, scramble=True, rng=np.random.default_rng(design)).random_base2(m)[: ics.n]
    return c + (2.0 * u - 1.0) * hw


def _format_error(e: ValidationError, source: str) -> str:
    parts = []
    for err in e.errors():
        loc = ".".join(str(x) for x in err["loc"])
        msg = err["msg"].removeprefix("Value error, ")
        named = re.match(r"^([a-z_][\w.:]*): (.*)$", msg, re.S)
        if named and (not loc or named[1].startswith(loc + ".")):  # the check named the field itself
            loc, msg = named[1], named[2]
        loc = loc or "(top level)"
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        parts.append(f"field '{loc}': {msg}")
    return f"invalid study {source}: " + "; ".join(parts) + "."


def from_dict(data: dict, source: str = "<dict>") -> StudySpec:
    """Validate a study given as a dict (the TOML file's tables); `source` names it in errors.

    Raises
    ------
    SpecError
        One paragraph naming every bad field and the source.
    """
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
    model = data.get("model")
    if isinstance(model, dict) and isinstance(model.get("camera_distortion_file"), str) \
            and not Path(model["camera_distortion_file"]).is_absolute():
        model["camera_distortion_file"] = str((Path(path).parent / model["camera_distortion_file"]).resolve())
    archs = _archs_as_tables(data.get("archs"))
    if isinstance(archs, list):
        for a in archs:
            if isinstance(a, dict) and isinstance(a.get("plugin"), str):
                a["plugin"] = str((Path(path).parent / a["plugin"]).resolve())  # relative to the study file's folder
        data["archs"] = archs
    return from_dict(data, f"file {path}")


_PAPER_GRID = Grid(approach_cm=list(GRID_X_CM), lateral_cm=list(GRID_Y_CM), cross_cm=list(GRID_Z_CM))
_NONCAMERA = [SensorCell(sensor="exact", trials=100), SensorCell(sensor="laser", trials=100), SensorCell(sensor="laser", filter="kalman", trials=100)]
_CAMERA = [SensorCell(sensor="camera", trials=10), SensorCell(sensor="camera", filter="kalman", trials=10)]
_ARCHS = ["deliberative", "reactive"]
_ARCHITECTURES = ["deliberative", "reactive", "hybrid", "reactive-axis", "glideslope", "lqr"]
_ARCHITECTURE_CELLS = [
    *(SensorCell(sensor=s, filter=f, trials=n, approach=a) for a in ("rbar", "vbar")
      for s, f, n in (("exact", "none", 1), ("laser", "none", 2), ("laser", "cw-kalman", 2))),
    SensorCell(sensor="laser", filter="kalman", trials=2, approach="rbar"),
    SensorCell(sensor="camera", filter="cw-kalman", trials=1, approach="rbar"),
    SensorCell(sensor="laser+camera", filter="cw-kalman", trials=1, approach="rbar"),
]
"""The `architectures` study's cells: both grids with the exact sensor, the laser and the laser with the 6-state
filter; the R-bar grid also with the laser and the paper's filter, the camera alone, and laser and camera fused
(so the report compares the filters and the fusion on the same initial conditions)."""


FAR_RANGE_TRUTH = {"truth_model": "j2", "atmosphere_density_kg_per_m3": 2.4e-11, "chaser_ballistic_m2_per_kg": 0.015,
                   "target_ballistic_m2_per_kg": 0.01}
"""The `far-range` study's truth: J2 and differential drag (the inspector's ballistic coefficient above the target's)."""
FAR_RANGE_CORRIDOR_M = 300.0
"""The `far-range` study's corridor: the approach cone is checked within this range of the port (both hold points)."""
FAR_RANGE_PASSIVE_SAFETY = {"passive_safety_orbits": 1.0, "passive_safety_radius_m": 50.0, "passive_safety_range_m": 50.0}
"""The `far-range` study's passive safety: each checked state's free drift must stay out of a 50 m keep-out sphere for
an orbit, until the final approach inside it."""
FAR_RANGE_STARTS = (
    StartGroup(name="vbar-1km", approach="vbar", sampler="sobol", n=64, center_cm=[0.0, 100_000.0, 0.0],
               half_width_cm=[1000.0, 5000.0, 500.0], velocity_sigma_cm_s=[0.02, 0.02, 0.02]),
    StartGroup(name="rbar-250m", approach="rbar", sampler="sobol", n=64, center_cm=[25_000.0, 0.0, 0.0],
               half_width_cm=[1250.0, 1250.0, 500.0], velocity_sigma_cm_s=[0.02, 0.02, 0.02]),
)
"""The `far-range` study's start groups: dispersed about a 1 km V-bar hold point (+-10 m radial, +-50 m along-track,
+-5 m cross-track) and a 250 m R-bar hold point (+-12.5 m, +-12.5 m, +-5 m), with 0.2 mm/s of velocity per axis."""


def _far_range() -> StudySpec:
    """The `far-range` study: the four far-range controllers from both hold points, on the lidar and the 6-state
    filter under J2 and drag; 45,000 s of simulated time per trial covers the 1 km start at 2.54 cm/s."""
    return StudySpec(name="far-range", archs=["deliberative", "glideslope", "hybrid", "lqr"],
                     starts=list(FAR_RANGE_STARTS), sensors=[SensorCell(sensor="lidar", filter="cw-kalman", trials=1)],
                     model={**FAR_RANGE_TRUTH, "approach_cone_range_m": FAR_RANGE_CORRIDOR_M, **FAR_RANGE_PASSIVE_SAFETY},
                     max_time_s=50_000.0,
                     chunk_trials=16)


def builtin(name: str) -> StudySpec:
    """The built-in studies by name (see `BUILTIN`)."""

    def spec(**kw):
        return StudySpec(archs=_ARCHS, grid=_PAPER_GRID, **kw)

    studies = {
        # chunks of a third of a cell (nine initial states): a reactive chunk costs several deliberative ones, and
        # smaller chunks even out what each worker gets
        "paper": lambda: spec(name="paper", sensors=_NONCAMERA, chunk_trials=900),
        "paper-vbar": lambda: spec(name="paper-vbar", sensors=_NONCAMERA, approach="vbar", chunk_trials=900),
        "quick": lambda: StudySpec(
            name="quick",
            archs=_ARCHS,
            grid=Grid(approach_cm=[254.0], lateral_cm=[0.0, 127.0], cross_cm=[94.0]),
            sensors=[SensorCell(sensor="exact", trials=4), SensorCell(sensor="laser", filter="kalman", trials=6)],
            chunk_trials=7,
        ),
        "paper-camera": lambda: spec(name="paper-camera", sensors=_CAMERA, chunk_trials=10),
        # chunks of 27 trials: a camera trial costs seconds, so a camera cell (270 trials) in one chunk would
        # keep one worker busy for most of an hour and resume only whole cells
        "paper-full": lambda: spec(name="paper-full", sensors=_NONCAMERA + _CAMERA, chunk_trials=27),
        "architectures": lambda: StudySpec(name="architectures", archs=_ARCHITECTURES, grid=_PAPER_GRID,
                                           sensors=_ARCHITECTURE_CELLS, chunk_trials=27),
        "far-range": _far_range,
    }
    if name not in studies:
        raise SpecError(f"unknown study {name!r}: not a file, and not a built-in study ({', '.join(studies)}).")
    return studies[name]()


BUILTIN = ("paper", "paper-vbar", "quick", "paper-camera", "paper-full", "architectures", "far-range")
"""The built-in studies' names (`builtin`, `proxops study NAME`)."""


def resolve(name_or_file: str) -> StudySpec:
    """A built-in study name, or the path of a TOML study file."""
    p = Path(name_or_file)
    if p.suffix == ".toml" or p.exists():
        return load(p)
    return builtin(name_or_file)
