"""`proxops view`: the live view of one trial, or the replay of a stored one.

Register on the main app with ``app.command("view")(view)``; also runs alone as
``python -m proxops.viewer``. Options and their defaults are the `run` command's.
"""

from __future__ import annotations

import signal
import threading
from pathlib import Path

import typer

from proxops.cli_options import (
    Approach,
    FilterName,
    ProfileName,
    SensorName,
    Units,
    check_output_file,
    need_extra,
    parse_ic,
    positive_finite,
    run_config,
)


def view(
    trajectory: Path | None = typer.Argument(None, help="Replay a study folder's trial (with --trial), or a trajectory file (Parquet or CSV, from `proxops run --trajectory`: its run options come from the file); omit for a live trial."),
    trial: int = typer.Option(0, min=0, help="Trial to replay (its `trial_id`) or the live trial's number."),
    profile: ProfileName = typer.Option(ProfileName.physical, help="Model profile."),
    arch: str | None = typer.Option(None, help="Controller architecture (default deliberative, or the one --controller registers)."),
    controller: Path | None = typer.Option(None, "--controller", help="A Python file that registers your controller(s)."),
    approach: Approach = typer.Option(Approach.rbar, help="Docking axis: rbar (port facing +x) or vbar (+y)."),
    settings: list[str] = typer.Option([], "--set", help="Set a model parameter, NAME=VALUE (repeatable; `proxops params`)."),
    sensor: SensorName = typer.Option(SensorName.exact, help="Position sensor."),
    filter: FilterName = typer.Option(FilterName.none, "--filter", help="Estimator."),
    ic: str = typer.Option("254,127,94", help="Live: initial offset X,Y,Z from the CW origin (LVLH)."),
    units: Units = typer.Option(Units.cm, help="Units of --ic."),
    seed: int = typer.Option(0, min=0, max=2**63 - 1, help="Live: the seed; with --trial it fixes every draw."),
    dt: float | None = typer.Option(None, help="Time step in s (default: the profile's)."),
    max_time: float | None = typer.Option(None, help="Time limit in s (default: the profile's)."),
    host: str = typer.Option("127.0.0.1", help="Interface to listen on. Anything but loopback exposes the viewer: do it deliberately."),
    port: int = typer.Option(0, min=0, max=65535, help="TCP port (0: a free one)."),
    speed: float = typer.Option(1.0, help="Playback speed factor (1 = real time)."),
    step: int = typer.Option(0, min=0, help="Step shown first."),
    camera: str = typer.Option("overview", help="Initial camera: overview, port (close-up of the docking port) or follow (inspector and port)."),
    paused: bool = typer.Option(False, help="Live: start paused at --step instead of playing."),
    state_file: Path | None = typer.Option(None, help="Rewrite this JSON file with the served scene tree at every shown step."),
    target: Path | None = typer.Option(None, help="The target model file (JSON) to draw and, with a camera sensor, to render."),
) -> None:
    """Serve a 3D web view of one trial: live (run now, played in real time) or replayed from a file."""
    need_extra("viewer", "proxops view")
    from proxops.viewer.track import LiveTrial, from_file, from_study, hold_points

    cfg = run_config(profile, arch, sensor, filter, dt, max_time, target, settings, approach.value, controller)
    positive_finite(speed, "--speed")
    check_output_file(state_file, "--state-file")
    from proxops.viewer.app import CAMERAS, check_port

    try:
        check_port(host, port)  # before any work: a bad address or a taken port is an error, not a silent move
    except OSError as e:
        raise typer.BadParameter(str(e), param_hint="'--host' / '--port'") from None

    if camera not in CAMERAS:
        raise typer.BadParameter(f"unknown camera {camera!r}; available: {', '.join(CAMERAS)}", param_hint="'--camera'")
    live_trial, holds = None, []
    if trajectory is None:
        live_trial = LiveTrial(cfg, parse_ic(ic, units.value), seed=seed, trial=trial)
        track = live_trial.track
        live = not paused
    elif trajectory.is_dir():
        try:
            track = from_study(trajectory, trial)
            holds = hold_points(trajectory)
        except (KeyError, ValueError) as e:
            raise typer.BadParameter(str(e).strip("'\""), param_hint="'TRAJECTORY'") from None
        live = False
    else:
        if not trajectory.is_file():
            raise typer.BadParameter(f"no such file: {trajectory}", param_hint="'TRAJECTORY'")
        try:
            track = from_file(trajectory, trial)
        except (KeyError, ValueError) as e:
            raise typer.BadParameter(str(e).strip("'\""), param_hint="'TRAJECTORY'") from None
        live = False
    from proxops.viewer.app import SceneViewer

    try:
        viewer = SceneViewer(track, host=host, port=port, live=live, speed=speed, start_step=step, camera=camera,
                             state_file=state_file, source=live_trial, hold_points=holds)
    except OSError as e:
        raise typer.BadParameter(str(e), param_hint="'--host' / '--port'") from None
    what = f"replay, {len(track)} steps, outcome {track.outcome}" if live_trial is None else f"live, up to {live_trial.max_steps} steps"
    typer.echo(f"proxops view: serving http://{host}:{viewer.port}/ ({what})")
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    try:
        while not done.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        viewer.close()


def main() -> None:  # pragma: no cover
    typer.run(view)
