"""Option types and parsers shared by the `proxops` commands (the main CLI and the viewer's)."""

from __future__ import annotations

import math
import os
from enum import Enum
from pathlib import Path

import numpy as np
import typer

from proxops.gnc.estimators import ESTIMATORS
from proxops.profiles import PROFILES
from proxops.sim.config import MAX_DT_S as MAX_DT_S  # the limits live with the run's configuration
from proxops.sim.config import MAX_OFFSET_M as MAX_OFFSET_M
from proxops.sim.config import MIN_DT_S as MIN_DT_S
from proxops.truth.sensors import SENSORS
from proxops.units import UNIT_M

# The choices come from the registries, so a new profile, sensor or estimator appears everywhere at once.
ProfileName = Enum("ProfileName", {name: name for name in PROFILES}, type=str)
SensorName = Enum("SensorName", {name: name for name in SENSORS}, type=str)
FilterName = Enum("FilterName", {name: name for name in ESTIMATORS}, type=str)


class Approach(str, Enum):
    rbar = "rbar"
    vbar = "vbar"


class Units(str, Enum):
    cm = "cm"
    m = "m"
    inch = "in"


def _vector(text: str, units: str, option: str) -> np.ndarray:
    parts = text.split(",")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise typer.BadParameter(f"expected three numbers X,Y,Z, got {text!r}", param_hint=f"'{option}'") from None
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise typer.BadParameter(f"expected three finite numbers X,Y,Z, got {text!r}", param_hint=f"'{option}'")
    # divide by the per-metre count for round values (1270 cm -> exactly 12.7 m)
    per_m = {"cm": 100.0, "m": 1.0}.get(units)
    return np.array([v / per_m for v in vals]) if per_m else np.array(vals) * UNIT_M[units]


def parse_ic(text: str, units: str) -> np.ndarray:
    """An initial offset X,Y,Z in `units`, m."""
    r = _vector(text, units, "--ic")
    if np.abs(r).max() > MAX_OFFSET_M:
        raise typer.BadParameter(f"an offset of {np.abs(r).max():.3g} m is beyond the {MAX_OFFSET_M:g} m a relative-motion "
                                 "(CW) model can mean anything for", param_hint="'--ic'")
    return r


MAX_SPEED_MPS = 100.0
"""The largest initial relative speed, m/s (a proximity operation, not an orbit transfer)."""


def parse_v0(text: str | None, units: str) -> np.ndarray:
    """An initial velocity VX,VY,VZ in `units` per second, m/s (zero if None)."""
    if text is None:
        return np.zeros(3)
    v = _vector(text, units, "--v0")
    if np.abs(v).max() > MAX_SPEED_MPS:
        raise typer.BadParameter(f"a speed of {np.abs(v).max():.3g} m/s is beyond the {MAX_SPEED_MPS:g} m/s of a proximity "
                                 "operation", param_hint="'--v0'")
    return v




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


def run_config(profile: ProfileName, arch: str | None, sensor: SensorName, filter: FilterName, dt, max_time, target,
               settings: list[str] | None = None, approach: str = "rbar", controller: Path | None = None):
    """The `RunConfig` of the common options, validated (exit 2 naming the option).

    `arch` None: the controller `controller` (a plugin file) registers, if it registers one; else deliberative.
    """
    from proxops.sim import RunConfig

    plugin = None
    if controller is not None:
        from proxops.gnc import plugins

        try:
            names = plugins.load(controller)
        except plugins.PluginError as e:
            raise typer.BadParameter(str(e), param_hint="'--controller'") from None
        plugin = str(Path(controller).resolve())
        if arch is None:
            if len(names) > 1:
                raise typer.BadParameter(f"{controller} registers {', '.join(names)}; choose one with --arch", param_hint="'--arch'")
            arch = names[0]
    arch = arch or "deliberative"
    check_arch(arch)
    positive_finite(dt, "--dt")
    if dt is not None and not MIN_DT_S <= dt <= MAX_DT_S:
        raise typer.BadParameter(f"must lie in [{MIN_DT_S:g}, {MAX_DT_S:g}] s (as dt_s in study files), got {dt}", param_hint="'--dt'")
    positive_finite(max_time, "--max-time")
    model = parse_settings(settings or [], PROFILES[profile.value])
    for key, option, value in (("dt_s", "--dt", dt), ("max_time_s", "--max-time", max_time)):
        if key in model and value is not None:
            raise typer.BadParameter(f"{key} is given twice, as {option} and --set {key}=...; give it once", param_hint="'--set'")
    try:
        PROFILES[profile.value].estimator(filter.value)
    except ValueError as e:
        raise typer.BadParameter(str(e), param_hint="'--filter'") from None
    if "camera" in sensor.value:
        need_extra("camera", f"option '--sensor': the {sensor.value} sensor")
    if approach != "rbar" and "camera" in sensor.value:
        raise typer.BadParameter(f"the {sensor.value} sensor supports the R-bar approach only (its camera looks along -x)",
                                 param_hint="'--approach'")
    return RunConfig(profile=profile.value, arch=arch, sensor=sensor.value, filter=filter.value, dt_s=dt, max_time_s=max_time,
                     approach=approach, camera_target=check_target(target), params=tuple(sorted(model.items())), plugin=plugin)


def parse_settings(settings: list[str], profile) -> dict:
    """``--set NAME=VALUE`` options, validated against the profile (exit 2 naming --set)."""
    from proxops import params

    out = {}
    try:
        for text in settings:
            name, value = params.parse_assignment(text)
            if name in out:
                raise params.ParamError(f"{name} is set twice")
            out[name] = value
        return params.validate(profile, out)
    except params.ParamError as e:
        raise typer.BadParameter(str(e), param_hint="'--set'") from None


def check_arch(arch: str) -> None:
    """Reject an architecture no controller is registered under (exit 2, naming --arch)."""
    from proxops.gnc import controllers

    if not controllers.is_registered(arch):
        raise typer.BadParameter(f"unknown architecture {arch!r}; available: {', '.join(controllers.available())} "
                                 "(a controller in your own file: --controller FILE.py)", param_hint="'--arch'")


def check_output_file(path, option: str) -> None:
    """Refuse, before any work, an output file that cannot be written (exit 2 naming the option)."""
    if path is None:
        return
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise typer.BadParameter(f"{path} is a folder, not a file", param_hint=f"'{option}'")
    if not parent.is_dir():
        raise typer.BadParameter(f"the folder {parent} does not exist", param_hint=f"'{option}'")
    if not os.access(parent, os.W_OK | os.X_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise typer.BadParameter(f"cannot write {path} (permission denied)", param_hint=f"'{option}'")


BYTES_PER_TRIAL = 2_000
"""About what one trial costs the engine in memory (its state arrays and a step's temporaries)."""

BYTES_PER_PLANNED_TRIAL = 100
"""About what one trial costs the study's plan (its ids, draw ids and initial state; measured: 97 bytes)."""

BYTES_PER_RECORDED_STEP = 200
"""About what one recorded step costs (23 trajectory columns)."""


def available_memory_bytes() -> int:
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError):
        return 2**62


def check_run(cfg, r0, trials: int, record: bool = False) -> None:
    """Refuse a run that cannot work before it starts: too many steps, a start inside the target,
    more memory than the machine has (exit 2 naming the option)."""
    from proxops.gnc.controllers.kernel import KernelError
    from proxops.sim import Model, StepCapError, init_state

    try:
        model = Model.build(cfg)
    except StepCapError as e:
        raise typer.BadParameter(str(e), param_hint="'--max-time' / '--dt'") from None
    except KernelError as e:  # a plugin controller's kernel numba cannot compile
        raise typer.BadParameter(str(e), param_hint="'--controller'") from None
    except ValueError as e:
        raise typer.BadParameter(str(e), param_hint="'--set'") from None
    except Exception as e:  # a controller's own factory refusing (a plugin's, say)
        raise typer.BadParameter(f"controller {cfg.arch!r} cannot be built: {type(e).__name__}: {e}", param_hint="'--arch'") from None
    need = trials * BYTES_PER_TRIAL + (trials * (model.max_steps + 1) * BYTES_PER_RECORDED_STEP if record else 0)
    have = available_memory_bytes()
    if need > have // 2:
        raise typer.BadParameter(f"{trials:,} trials{' recorded' if record else ''} need about {need / 2**30:.1f} GiB, "
                                 f"more than half of the {have / 2**30:.1f} GiB available; run fewer (or use a study, "
                                 "which streams chunks)", param_hint="'--trials'")
    try:
        init_state(model, np.asarray(r0, dtype=np.float64)[None, :])
    except ValueError as e:
        raise typer.BadParameter(str(e), param_hint="'--ic'") from None


def check_output_folder(path, option: str) -> None:
    """Refuse, before any work, an output folder that exists as a file or cannot be created or written."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise typer.BadParameter(f"{path} exists and is not a folder", param_hint=f"'{option}'")
    probe = path
    while not probe.exists():  # the nearest existing ancestor must let us create the rest
        probe = probe.parent
    if not probe.is_dir() or not os.access(probe, os.W_OK | os.X_OK):
        raise typer.BadParameter(f"cannot write into {probe} (permission denied)", param_hint=f"'{option}'")


def check_chunk_memory(chunk_trials: int, workers: int) -> None:
    """Refuse a study whose chunks, one per worker at a time, cannot fit in memory (exit 2 naming the field)."""
    need = chunk_trials * BYTES_PER_TRIAL * max(1, workers)
    have = available_memory_bytes()
    if need > have // 2:
        raise typer.BadParameter(f"chunk_trials = {chunk_trials:,} on {workers} worker(s) needs about {need / 2**30:.1f} GiB, "
                                 f"more than half of the {have / 2**30:.1f} GiB available; use smaller chunks (results do not "
                                 "depend on the chunk size)", param_hint="'--chunk-trials' / chunk_trials")


def check_plan_memory(n_trials: int) -> None:
    """Refuse a study whose plan (every chunk's trials, made before the first chunk runs) cannot fit in memory."""
    need = n_trials * BYTES_PER_PLANNED_TRIAL
    have = available_memory_bytes()
    if need > have // 2:
        raise typer.BadParameter(f"the study's {n_trials:,} trials need about {need / 2**30:.1f} GiB to plan, more than half "
                                 f"of the {have / 2**30:.1f} GiB available; split the study into smaller ones",
                                 param_hint="NAME")


def need_extra(extra: str, what: str) -> None:
    """Exit 2 naming the install line where the optional dependencies `extra` (`proxops.extras`) are missing."""
    from proxops import extras

    try:
        extras.require(extra, what)
    except extras.MissingExtra as e:
        from rich.console import Console
        from rich.markup import escape

        Console(stderr=True).print(f"[bold red]error:[/] {escape(str(e))}.", highlight=False, soft_wrap=True)
        raise typer.Exit(2) from None
