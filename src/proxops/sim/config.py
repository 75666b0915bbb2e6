"""One cell of a study: which models run, and for how long (`RunConfig`), and the limits on it."""

from __future__ import annotations

from dataclasses import dataclass

from proxops import profiles
from proxops.gnc import controllers

MAX_STEPS = 10_000_000
"""The most steps one trial may take (its time limit over the time step); more is refused before any work."""

class StepCapError(ValueError):
    """A time limit over a time step that is more steps than `MAX_STEPS`."""


MAX_SEED = 2**63 - 1
"""The largest study seed."""

MAX_OFFSET_M = 1e6
"""The largest initial offset from the target, m (1000 km; the CW model is a proximity model)."""

MAX_DT_S = 10.0
"""The largest time step, s, for `run`, `view`, study files and the Gymnasium environments alike."""

MIN_DT_S = 1e-6
"""The smallest time step, s (burn durations in steps must stay representable)."""

@dataclass(frozen=True)
class RunConfig:
    """One cell of a study: which models run, and for how long."""

    profile: str = "physical"
    """The model profile: "paper" or "physical" (`proxops.profiles`)."""
    arch: str = "deliberative"
    """A registered controller's name (`proxops.gnc.controllers.available`)."""
    sensor: str = "exact"
    """A registered sensor's name (`proxops.truth.sensors.SENSORS`)."""
    filter: str = "none"
    """A registered estimator's name (`proxops.gnc.estimators.ESTIMATORS`)."""
    dt_s: float | None = None
    """The time step, s (None: the profile's)."""
    max_time_s: float | None = None
    """The time limit per trial, s (None: the profile's)."""
    approach: str = "rbar"
    """"rbar": the port faces +x (radial), as the authors' code ran the grid; "vbar": +y (along-track)."""
    camera_target: str | None = None
    """Camera sensors: the target model file (JSON, `proxops.scene.target`); None for the shipped one."""
    params: tuple[tuple[str, float | bool], ...] = ()
    """Model parameters set over the profile's values, as (name, value) pairs (`proxops.params`)."""
    arch_params: tuple[tuple[str, object], ...] = ()
    """The controller's parameters set over the profile's, as (name, value) pairs (its declared parameter model)."""
    plugin: str | None = None
    """A Python file that registers the controller `arch` (`proxops.gnc.plugins`)."""

    def resolved_profile(self) -> profiles.Profile:
        """The profile with this configuration's parameters, time step and approach applied."""
        return profiles.get(self.profile).with_params(dict(self.params)).with_dt(self.dt_s).with_approach(self.approach)

    def to_dict(self) -> dict:
        """The configuration as a JSON-ready dict (parameters as {name: value})."""
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d["params"], d["arch_params"] = dict(self.params), dict(self.arch_params)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> RunConfig:
        """The inverse of `to_dict` (as read back from JSON)."""
        d = dict(d)
        d["params"] = tuple(sorted((d.get("params") or {}).items()))
        d["arch_params"] = controllers.freeze_params(d.get("arch_params") or {})
        return cls(**d)
