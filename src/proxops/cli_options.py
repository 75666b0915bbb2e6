"""Option types and parsers shared by the `proxops` commands (the main CLI and the viewer's)."""

from __future__ import annotations

import math
from enum import Enum
from pathlib import Path

import numpy as np
import typer

from proxops.gnc.estimators import ESTIMATORS
from proxops.profiles import PROFILES
from proxops.truth.sensors import SENSORS
from proxops.units import UNIT_M

# The choices come from the registries, so a new profile, sensor or estimator appears everywhere at once.
ProfileName = Enum("ProfileName", {name: name for name in PROFILES}, type=str)
SensorName = Enum("SensorName", {name: name for name in SENSORS}, type=str)
FilterName = Enum("FilterName", {name: name for name in ESTIMATORS}, type=str)


class Units(str, Enum):
    cm = "cm"
    m = "m"
    inch = "in"


def parse_ic(text: str, units: str) -> np.ndarray:
    parts = text.split(",")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise typer.BadParameter(f"expected three numbers X,Y,Z, got {text!r}", param_hint="'--ic'") from None
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise typer.BadParameter(f"expected three finite numbers X,Y,Z, got {text!r}", param_hint="'--ic'")
    # divide by the per-metre count for round values (1270 cm -> exactly 12.7 m)
    per_m = {"cm": 100.0, "m": 1.0}.get(units)
    return np.array([v / per_m for v in vals]) if per_m else np.array(vals) * UNIT_M[units]


def positive_finite(value: float | None, name: str) -> None:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise typer.BadParameter(f"must be a positive finite number, got {value}", param_hint=f"'{name}'")


def check_target(path) -> str | None:
    """Validate a camera target model file (exit 2, naming --target); returns it as a string."""
    if path is None:
        return None
    from proxops.scene.target import load_target

    try:
        load_target(path)
    except ValueError as e:
        raise typer.BadParameter(str(e), param_hint="'--target'") from None
    return str(Path(path).resolve())  # absolute: a recorded run replays from any folder


def run_config(profile: ProfileName, arch: str, sensor: SensorName, filter: FilterName, dt, max_time, target):
    """The `RunConfig` of the common options, validated (exit 2 naming the option)."""
    from proxops.sim import RunConfig

    check_arch(arch)
    positive_finite(dt, "--dt")
    positive_finite(max_time, "--max-time")
    return RunConfig(profile=profile.value, arch=arch, sensor=sensor.value, filter=filter.value, dt_s=dt, max_time_s=max_time,
                     camera_target=check_target(target))


def check_arch(arch: str) -> None:
    """Reject an architecture no controller is registered under (exit 2, naming --arch)."""
    from proxops.gnc import controllers

    if arch not in controllers.available():
        raise typer.BadParameter(f"unknown architecture {arch!r}; available: {', '.join(controllers.available())}", param_hint="'--arch'")
