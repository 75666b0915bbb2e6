"""The `proxops` command: parses and validates options, calls the engine, prints. No physics here."""

from __future__ import annotations

import functools
import json
import os
import sys
from pathlib import Path

import numpy as np
import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from proxops.cli_options import (
    Approach,
    FilterName,
    ProfileName,
    SensorName,
    Units,
    check_chunk_memory,
    check_output_file,
    check_output_folder,
    check_plan_memory,
    check_run,
    need_extra,
    parse_ic,
    parse_v0,
    run_config,
)
from proxops.study.watchdog import DEFAULT_S as STALL_S

app = typer.Typer(add_completion=False, no_args_is_help=True, help="proxops: batched rendezvous and docking testbed.")
err = Console(stderr=True)


@app.callback()
def _root() -> None:
    """proxops: batched rendezvous, proximity operations and docking testbed."""


def _progress_callback(enabled: bool):
    if not enabled:
        return None, None
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn  # only for a terminal: start-up

    prog = Progress(
        TextColumn("[bold]simulating"), BarColumn(), TextColumn("step {task.completed}/{task.total}"),
        TextColumn("{task.fields[active]} active"), TimeRemainingColumn(), console=err, transient=True,
    )
    task = prog.add_task("sim", total=1, active=0)

    def cb(step, max_steps, n_active):
        prog.update(task, completed=step, total=max_steps, active=n_active)

    return prog, cb


@app.command()
def run(
    profile: ProfileName = typer.Option(ProfileName.physical, help="Model profile (the preset that --set changes)."),
    arch: str | None = typer.Option(None, help="Controller architecture: deliberative (default), reactive, none, a registered name, "
                                    "or one that --controller registers."),
    controller: Path | None = typer.Option(None, "--controller", help="A Python file that registers your controller(s) "
                                           "with @proxops.gnc.controllers.register."),
    sensor: SensorName = typer.Option(SensorName.exact, help="Position sensor."),
    filter: FilterName = typer.Option(FilterName.none, "--filter", help="Estimator."),
    ic: str = typer.Option("254,127,94", help="Initial offset X,Y,Z from the CW origin (LVLH)."),
    v0: str | None = typer.Option(None, "--v0", help="Initial velocity VX,VY,VZ (LVLH), in --units per second (default: at rest)."),
    units: Units = typer.Option(Units.cm, help="Units of --ic and --v0."),
    approach: Approach = typer.Option(Approach.rbar, help="Docking axis: rbar (port facing +x) or vbar (+y)."),
    settings: list[str] = typer.Option([], "--set", help="Set a model parameter, NAME=VALUE (repeatable; `proxops params` lists them)."),
    trials: int = typer.Option(1, min=1, max=10_000_000, help="Number of trials (at most 10,000,000, as per study cell)."),
    seed: int = typer.Option(0, min=0, max=2**63 - 1, help="Seed; with the trial number it fixes every draw."),
    dt: float | None = typer.Option(None, help="Time step in s (default: the profile's)."),
    max_time: float | None = typer.Option(None, help="Time limit per trial in s (default: the profile's)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object instead of tables."),
    per_trial: bool = typer.Option(False, "--per-trial", help="With --json: one row per trial too (the trials-table columns)."),
    trajectory: Path | None = typer.Option(None, help="Write every step of every trial (Parquet, or CSV if *.csv)."),
    target: Path | None = typer.Option(None, help="Camera sensors: the target model file (JSON; default: the shipped target)."),
) -> None:
    """Run N trials of one configuration from one initial state and summarise them."""
    from proxops import params as model_params
    from proxops.sim import Collision, simulate
    from proxops.summary import summarize

    cfg = run_config(profile, arch, sensor, filter, dt, max_time, target, settings, approach.value, controller)
    idle = model_params.unused_by(dict(cfg.params), cfg.sensor, cfg.filter)
    if idle:
        err.print(f"[yellow]note:[/] {', '.join(idle)} {'is' if len(idle) == 1 else 'are'} set but the {cfg.sensor} sensor "
                  f"with filter {cfg.filter} never reads {'it' if len(idle) == 1 else 'them'}.", highlight=False)
    r0 = parse_ic(ic, units.value)
    v = parse_v0(v0, units.value)
    if per_trial and not as_json:
        raise typer.BadParameter("prints rows only with --json", param_hint="'--per-trial'")
    if trajectory is not None and trajectory.suffix.lower() not in (".parquet", ".csv"):
        raise typer.BadParameter("must end in .parquet or .csv", param_hint="'--trajectory'")
    check_output_file(trajectory, "--trajectory")
    check_run(cfg, r0, trials, record=trajectory is not None)
    from proxops._jit import MIN_BATCH

    if trials >= MIN_BATCH:  # a batch that runs compiled kernels
        _auto_build()
    prog, cb = _progress_callback(not as_json and sys.stderr.isatty())
    if prog:
        prog.start()
    r0s, v0s = np.tile(r0, (trials, 1)), np.tile(v, (trials, 1))
    from proxops.sim.commands import ControllerError

    try:
        res = simulate(cfg, r0s, v0s, seed=seed, record=trajectory is not None, progress=cb)
    except ControllerError as e:  # a user's controller that raised or returned a bad Command
        _fail(str(e))
    finally:
        if prog:
            prog.stop()
    out = {"profile": cfg.profile, "arch": cfg.arch, "sensor": cfg.sensor, "filter": cfg.filter, "approach": cfg.approach,
           "seed": seed, "initial_state": dict(zip(IC_COLUMNS, [*r0.tolist(), *v.tolist()])),
           "settings": dict(cfg.params)}
    out.update(summarize(res.outcome, res.metrics))
    out["n_burns_total"] = int(res.metrics["n_burns"].sum())
    out["n_dropouts_total"] = int(res.metrics["n_dropouts"].sum())
    out["collisions"] = {"keepout": int((res.collision == Collision.KEEPOUT).sum()),
                         "hard_contact": int((res.collision == Collision.HARD_CONTACT).sum())}
    out["model"] = model_params.values(cfg.resolved_profile())
    if per_trial:
        from proxops.study.runner import result_rows  # imported here: pyarrow and pydantic cost start-up

        ids = res.trial_id
        rows = result_rows(res, cfg, cfg.arch, seed, ids, ids, np.zeros_like(ids), ids, r0s, v0s, {})
        out["trials"] = [dict(zip(rows, vals)) for vals in zip(*(np.asarray(c).tolist() for c in rows.values()))]
    if trajectory is not None:
        from proxops import trajectory as traj_file

        try:
            traj_file.write(res.trajectory, trajectory, traj_file.run_metadata(cfg, seed, res))
        except OSError as e:
            _fail(f"option '--trajectory': cannot write {trajectory}: {e.strerror or e}.")
    if as_json:
        typer.echo(json.dumps(out))
        return
    _print_summary(out, trajectory)


IC_COLUMNS = ("x0_m", "y0_m", "z0_m", "vx0_mps", "vy0_mps", "vz0_mps")
"""The initial state's names, as in a study's trials table."""


def _print_summary(out: dict, trajectory: Path | None) -> None:
    con = Console()
    s = out["initial_state"]
    ic_cm = ", ".join(f"{s[k] * 100:g}" for k in IC_COLUMNS[:3])
    v_cm = ", ".join(f"{s[k] * 100:g}" for k in IC_COLUMNS[3:])
    moving = any(s[k] for k in IC_COLUMNS[3:])
    con.print(f"[bold]{out['arch']}[/] | sensor {out['sensor']} | filter {out['filter']} | profile {out['profile']} | "
              f"{out['approach']} | IC ({ic_cm}) cm" + (f", v0 ({v_cm}) cm/s" if moving else ""), highlight=False)
    if out["settings"]:
        con.print("with --set " + ", ".join(f"{k}={_param_text(v)}" for k, v in out["settings"].items()), highlight=False,
                  markup=False)
    oc = ", ".join(f"{k} {v}" for k, v in out["outcomes"].items() if v)
    why = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in out["collisions"].items() if v)
    con.print(f"{out['n_captured']}/{out['n_trials']} captured ({oc}{'; ' + why if why else ''}); "
              f"{out['n_burns_total']:,} burns, {out['n_dropouts_total']:,} dropouts", highlight=False)
    if out["n_captured"]:
        t = Table("metric (means over captured trials)", "mean", "std. error")
        for key, val in out["summary"].items():
            se = out["stderr"][key]
            t.add_row(key, f"{val:.4f}", "" if se is None else f"{se:.4f}")
        con.print(t)
    if trajectory is not None:
        con.print(f"trajectory written to {trajectory}")


@app.command("params")
def params_cmd(
    profile: ProfileName = typer.Option(ProfileName.physical, help="Model profile whose values are listed."),
    settings: list[str] = typer.Option([], "--set", help="Show the values with these NAME=VALUE settings applied."),
    as_json: bool = typer.Option(False, "--json", help="Print a JSON list instead of a table."),
) -> None:
    """List every model parameter of a profile: name, value, unit, range and meaning."""
    from proxops import params as model_params
    from proxops.cli_options import parse_settings
    from proxops.profiles import PROFILES

    base = PROFILES[profile.value]
    prof = base.with_params(parse_settings(settings, base))
    rows = [{"name": p.name, "value": model_params.values(prof)[p.name], "unit": p.unit, "range": p.range_text,
             "per_trial": p.per_trial is not None, "meaning": p.meaning} for p in model_params.available(prof)]
    if as_json:
        typer.echo(json.dumps(rows))
        return
    console = Console()
    cells = [(r["name"], _param_text(r["value"]), r["unit"], r["range"], "yes" if r["per_trial"] else "", r["meaning"]) for r in rows]
    if console.width >= _params_table_width(cells):
        t = Table(title=f"model parameters of the {prof.name} profile")
        for col in ("name", "value", "unit", "range", "per trial"):
            t.add_column(col, no_wrap=True)
        t.add_column("meaning", min_width=PARAMS_MEANING_MIN_WIDTH)
        for c in cells:
            t.add_row(*c)
        console.print(t)
    else:  # a narrow or piped terminal: one block per parameter, so no column is lost and no value cut
        typer.echo(f"model parameters of the {prof.name} profile")
        for block in _params_blocks(cells, console.width):
            typer.echo(block)
    console.print(escape("Set them with `proxops run --set NAME=VALUE` or a [model] table in a study file; per-trial ones "
                         "can be dispersed in a study's [dispersions] table."), highlight=False)


PARAMS_MEANING_MIN_WIDTH = 30
"""The least width of the meaning column of `proxops params`'s table; narrower terminals get one block per parameter."""


def _params_table_width(cells: list[tuple[str, ...]]) -> int:
    """The terminal width `proxops params`'s table needs to show every name, value, unit and range whole."""
    heads = ("name", "value", "unit", "range", "per trial")
    fixed = sum(max(len(h), *(len(c[i]) for c in cells)) for i, h in enumerate(heads))
    return fixed + PARAMS_MEANING_MIN_WIDTH + 3 * (len(heads) + 1) + 1  # rich's box: a border and a pad each side per column


def _params_blocks(cells: list[tuple[str, ...]], width: int) -> list[str]:
    """`proxops params` for a narrow terminal: per parameter, ``name = value unit, range R[, per trial]`` and its
    meaning below, indented, wrapped to `width` between words (a value or a range is never split)."""
    import textwrap

    wrap = functools.partial(textwrap.fill, width=max(width, 40), subsequent_indent="    ", break_long_words=False,
                             break_on_hyphens=False)
    out = []
    for name, value, unit, rng, per_trial, meaning in cells:
        head = f"{name} = {value}" + (f" {unit}" if unit else "") + f", range {rng}" + (", per trial" if per_trial else "")
        out.append(wrap(head) + "\n" + wrap(meaning, initial_indent="    "))
    return out


def _param_text(value) -> str:
    """A parameter value as `proxops params` prints it: numbers to 6 significant digits, flags as true/false,
    text (a background name, a file) as it is, an unset one as `-`."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, int | float):
        return f"{value:.6g}"
    return str(value) if value else "-"


def _fail(message: str) -> None:
    err.print(f"[bold red]error:[/] {escape(message)}", highlight=False, soft_wrap=True)
    raise typer.Exit(2)


@app.command()
def study(
    name: str = typer.Argument(..., help="A built-in study (paper, paper-vbar, quick, ...) or a TOML study file."),
    out: Path = typer.Option(..., "--out", help="Results folder (created; an existing one of the same study resumes)."),
    profile: str | None = typer.Option(None, help="Model profile(s), comma-separated: paper, physical (default: the study's, physical for built-ins)."),
    workers: int | None = typer.Option(None, min=1, help="Local worker processes (default: all cores)."),
    scheduler: str | None = typer.Option(None, help="Dask scheduler address, e.g. tcp://HOST:8786."),
    scheduler_file: Path | None = typer.Option(None, help="Dask scheduler file (e.g. from dask-jobqueue or dask-mpi)."),
    chunk_trials: int | None = typer.Option(None, min=1, help="Trials per chunk (results do not depend on it)."),
    trials: int | None = typer.Option(None, min=1, max=10_000_000, help="Trials per initial state in every sensor cell "
                                      "(default: the study's); a different number makes a different study."),
    report: bool = typer.Option(True, help="Write the report when the study is complete."),
    stall_timeout: float = typer.Option(STALL_S, min=0.0, help="Stop the study when a chunk's trials make no progress "
                                        "for this many seconds (a controller that hangs); 0: never."),
) -> None:
    """Run a Monte Carlo study into a results folder (resumable), then write its report."""
    import time

    spec = _study_spec(name, out, profile, workers, scheduler, scheduler_file, chunk_trials, trials)
    _auto_build()  # before the workers start, so that they load it
    from proxops import _jit

    _jit.aot_build()  # a damaged kernel build is said once, here, not again by each worker it starts
    executor = _make_executor(workers, scheduler, scheduler_file)
    _announce_study(spec, out, executor, bool(scheduler or scheduler_file))
    wall = time.perf_counter()
    stopped = _StopSignals()
    if _run_study(spec, out, executor, stopped, stall_timeout):
        again = " ".join(["proxops", *sys.argv[1:]]) if sys.argv[1:2] == ["study"] else f"proxops study {name} --out {out}"
        err.print(f"interrupted ({stopped.name}); the finished chunks are kept in {out}. Resume with the same command:\n  {again}",
                  highlight=False, soft_wrap=True)
        raise typer.Exit(128 + stopped.signum)
    err.print(f"done in {time.perf_counter() - wall:.1f} s; results in {out}/trials (query with DuckDB: proxops.study.store.connect)")
    if report:
        _write_report(out)


def _study_spec(name: str, out: Path, profile: str | None, workers: int | None, scheduler: str | None,
                scheduler_file: Path | None, chunk_trials: int | None, trials: int | None = None):
    """`study`'s options checked: the study spec to run into `out` (prepared, nothing run yet); exit 2 on bad input."""
    from proxops.study import runner
    from proxops.study.spec import SpecError, from_dict, resolve

    try:
        spec = resolve(name)
        if trials is not None:  # validated again: the sizes' caps hold for the new count
            d = spec.model_dump(mode="json")
            spec = from_dict({**d, "sensors": [{**c, "trials": trials} for c in d["sensors"]]}, f"{name} with --trials {trials}")
        if profile is not None:
            names = [p.strip() for p in profile.split(",") if p.strip()]
            from proxops.profiles import PROFILES

            bad = [p for p in names if p not in PROFILES]
            if bad or not names:
                _fail(f"option '--profile': unknown profile(s) {bad or profile!r}; available: {', '.join(PROFILES)}.")
            spec = spec.with_profiles(names, f"{name} with --profile {profile}")
        if chunk_trials is not None:
            try:  # the study file's cap on the number of chunks, from the sizes alone
                spec.check_chunks(chunk_trials)
            except ValueError as e:
                _fail(f"option '--chunk-trials': {e} (study {name}).")
            spec = spec.model_copy(update={"chunk_trials": chunk_trials})
        if scheduler_file is not None and not scheduler_file.is_file():
            _fail(f"option '--scheduler-file': cannot read {scheduler_file}.")
        check_output_folder(out, "--out")
        check_chunk_memory(spec.chunk_trials, workers or os.cpu_count() or 1)
        check_plan_memory(spec.n_trials)
        runner.prepare(spec, out)  # validates the folder before anything is written
    except SpecError as e:
        _fail(str(e))
    if scheduler is not None and not scheduler.strip():
        _fail("option '--scheduler': empty address; give e.g. tcp://HOST:8786, or leave the option out to run locally.")
    return spec


def _make_executor(workers: int | None, scheduler: str | None, scheduler_file: Path | None):
    """The executor (local processes or a Dask cluster) of the `--workers`, `--scheduler` and `--scheduler-file` options;
    exit 2 where it cannot start."""
    from proxops.study import executors

    try:
        return executors.make_executor(workers, scheduler, str(scheduler_file) if scheduler_file else None)
    except executors.ExecutorError as e:
        _fail(f"option '--scheduler{'-file' if scheduler_file else ''}': {e}.")


def _announce_study(spec, out: Path, executor, on_cluster: bool) -> None:
    """Say what the study runs, where, and which of its settings no cell reads."""
    from proxops.study import runner

    where = f"Dask cluster ({executor.workers} threads)" if on_cluster else f"{executor.workers} local worker(s)"
    idle = runner.unused_settings(spec)
    if idle:
        cells = ", ".join(sorted({f"{c.sensor}/{c.filter}" for c in spec.sensors}))
        err.print(f"[yellow]note:[/] {', '.join(idle)} {'is' if len(idle) == 1 else 'are'} set but no cell's sensor and "
                  f"filter ({cells}) reads {'it' if len(idle) == 1 else 'them'}.", highlight=False)
    err.print(f"study [bold]{spec.name}[/]: {spec.n_trials:,} trials, profiles {', '.join(spec.profiles)}, on {where} -> {out}")


def _trials_progress(n_trials: int):
    """A progress bar over a study's trials, and its callback (done, total), which shows the rate since its first call."""
    import time

    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    prog = Progress(
        TextColumn("[bold]trials"), BarColumn(), TextColumn("{task.completed:,.0f}/{task.total:,.0f}"),
        TextColumn("{task.fields[rate]}"), TimeRemainingColumn(), console=err,
    )
    task = prog.add_task("study", total=n_trials, rate="")
    t0, start_done = [None], [0]

    def cb(done, total):
        if t0[0] is None:
            t0[0], start_done[0] = time.perf_counter(), done
        dt = time.perf_counter() - t0[0]
        rate = (done - start_done[0]) / dt if dt > 0 else 0.0
        prog.update(task, completed=done, total=total, rate=f"{rate:,.0f} trials/s")

    return prog, cb


def _run_study(spec, out: Path, executor, stopped: _StopSignals, stall_timeout: float) -> bool:
    """Run the study on `executor` with a progress bar, then close it; True where a signal (`stopped`) interrupted
    it. A failure exits 2 with what to do next; the finished chunks are kept."""
    from proxops.gnc.plugins import PluginError
    from proxops.sim.commands import ControllerError
    from proxops.study import executors, runner, store
    from proxops.study.spec import SpecError
    from proxops.study.watchdog import ChunkStalled

    prog, cb = _trials_progress(spec.n_trials)
    interrupted = False
    try:
        with stopped, prog:
            runner.run_study(spec, out, executor, progress=cb, notify=lambda m: err.print(f"[yellow]{m}[/]", highlight=False),
                             stall_s=stall_timeout)
    except (store.StoreError, SpecError) as e:
        _fail(str(e))
    except ControllerError as e:
        interrupted = True  # the other workers' chunks are abandoned, not waited for
        _fail(f"{e}. The finished chunks are kept in {out}; fix the controller and run the same command again.")
    except ChunkStalled as e:
        interrupted = True
        _fail(f"{e}; stopped. The finished chunks are kept in {out}; fix the controller, or allow more time with "
              f"--stall-timeout (now {stall_timeout:g} s), and run the same command again.")
    except (executors.WorkerLost, MemoryError) as e:
        interrupted = True
        what = str(e) if isinstance(e, executors.WorkerLost) else "a chunk ran out of memory (MemoryError)"
        _fail(f"{what}. The finished chunks are kept in {out}: run the same command again to resume, with fewer "
              f"workers (--workers) or smaller chunks (--chunk-trials, now {spec.chunk_trials}) to need less memory.")
    except PluginError as e:  # a worker without what a plugin imports
        _fail(f"a worker could not import a plugin: {e}. Install what the plugin imports on every worker; the finished "
              "chunks are kept, so run the same command again.")
    except OSError as e:  # a full disk, a folder made read-only under us: a clean error, finished chunks kept
        _fail(f"option '--out': cannot write the study into {out}: {e.strerror or e} ({e.filename or out}). "
              "The finished chunks are kept; free the space or fix the folder and run the same command again.")
    except KeyboardInterrupt:
        interrupted = True
    finally:
        executor.close(now=interrupted)
    return interrupted


class _StopSignals:
    """Within the block, SIGTERM stops the program like Ctrl-C (SIGINT) does; remembers which came."""

    def __init__(self):
        import signal

        self.signum, self.name = signal.SIGINT.value, "SIGINT"
        self._old = {}

    def __enter__(self):
        import signal

        def stop(signum, _frame):
            self.signum, self.name = signum, signal.Signals(signum).name
            raise KeyboardInterrupt

        for s in (signal.SIGINT, signal.SIGTERM):
            self._old[s] = signal.signal(s, stop)
        return self

    def __exit__(self, *exc):
        import signal

        for s, h in self._old.items():
            signal.signal(s, h)
        return False


def _write_report(out: Path) -> None:
    from proxops.report.build import build_report

    if not os.access(out, os.W_OK | os.X_OK):
        _fail(f"cannot write the report into {out} (permission denied).")
    try:
        html, js = build_report(out)
    except OSError as e:
        _fail(f"cannot write the report into {out}: {e.strerror or e}.")
    err.print(f"report: {html}\n        {js}")


@app.command("report")
def report_cmd(out: Path = typer.Argument(..., help="A study results folder.")) -> None:
    """Write DIR/report.html (self-contained) and DIR/report.json from a study folder."""
    _study_folder(out)
    from proxops.study import store

    if not store.completed_chunks(out):
        _fail(f"{out} holds no completed chunks yet.")
    _write_report(out)


def _study_folder(out: Path) -> None:
    """Exit 2 unless `out` is a readable study results folder."""
    from proxops.study import store

    try:
        if not out.is_dir() or store.read_manifest(out) is None:
            _fail(f"{out} is not a study results folder (no {store.MANIFEST}).")
    except store.StoreError as e:
        _fail(str(e))


@app.command()
def rerun(
    out: Path = typer.Argument(..., help="A study results folder."),
    trial: int = typer.Option(..., "--trial", min=0, help="Trial id to re-run alone."),
) -> None:
    """Re-run one trial alone from its stored row and show that it matches."""
    from proxops.study import runner, store

    _study_folder(out)
    try:
        stored, fresh = runner.rerun_trial(out, trial)
    except KeyError as e:
        _fail(f"option '--trial': {e.args[0]}.")
    except store.StoreError as e:
        _fail(str(e))
    t = Table("column", "stored", "re-run", "match")
    ok = True
    for k, v in stored.items():
        same = v == fresh[k]
        ok &= bool(same)
        t.add_row(k, str(v), str(fresh[k]), "[green]yes[/]" if same else "[red]NO[/]")
    Console().print(t)
    Console().print("[bold green]identical[/]" if ok else "[bold red]differs[/]")
    if not ok:
        raise typer.Exit(1)


@app.command("tune")
def tune_cmd(
    arch: str = typer.Argument(..., help="The controller whose declared parameters are tuned."),
    study: Path = typer.Option(..., "--study", help="The study file whose cells evaluate each candidate (its archs are ignored, "
                               "except an entry for ARCH, whose plugin and params are the starting point)."),
    out: Path = typer.Option(..., "--out", help="Tune folder (created; an existing one of the same tune resumes)."),
    budget: int = typer.Option(200, min=1, max=1_000_000, help="Candidates to evaluate."),
    objective: list[str] = typer.Option(["fuel", "time"], "--objective", help="What to minimise (repeatable): "
                                        "fuel, fuel_l2, time, contact, burns."),
    space: list[str] = typer.Option([], "--space", help="Search range NAME=LOW:HIGH (repeatable; default: half to twice "
                                    "the starting value of every positive float parameter)."),
    min_capture: float = typer.Option(1.0, min=0.0, max=1.0, help="Candidates must dock at least this share of their trials."),
    holdout: float = typer.Option(0.3, min=0.01, max=0.9, help="Share of the study's initial states kept out of the search "
                                  "for the final comparison."),
    pop_size: int = typer.Option(20, min=2, max=10_000, help="Candidates per generation (NSGA-II population)."),
    workers: int | None = typer.Option(None, min=1, help="Local worker processes (default: all cores)."),
    scheduler: str | None = typer.Option(None, help="Dask scheduler address, e.g. tcp://HOST:8786."),
    scheduler_file: Path | None = typer.Option(None, help="Dask scheduler file."),
) -> None:
    """Tune a controller's parameters on a study's cells (NSGA-II; resumable), checked on held-out initial states."""
    need_extra("tune", "proxops tune")
    settings = _tune_settings(arch, study, out, budget, objective, space, min_capture, holdout, pop_size)
    _auto_build()
    executor = _make_executor(workers, scheduler, scheduler_file)
    err.print(f"tune [bold]{arch}[/] on {escape(settings.study.name)}: {budget} candidates over "
              + escape(", ".join(f"{k} [{a:g}, {b:g}]" for k, (a, b) in settings.space.items())) + f" -> {out}", highlight=False)
    _print_tune_result(_run_tune(settings, out, executor), settings, out)


def _tune_settings(arch: str, study: Path, out: Path, budget: int, objective: list[str], space: list[str],
                   min_capture: float, holdout: float, pop_size: int):
    """`tune`'s options checked, the folder `out` included (one holding another tune is refused): the tune's settings;
    exit 2 on bad input."""
    from proxops import tune as tuning
    from proxops.gnc import controllers
    from proxops.study.spec import ArchEntry, SpecError, load

    try:
        spec = load(study)
    except SpecError as e:
        _fail(str(e))
    if spec.sweep:
        _fail(f"option '--study': {study} has a [sweep] table (field 'sweep'); a tune evaluates each candidate on the "
              "study's cells as they are: remove it (or set the values in [model]).")
    bad = [o for o in objective if o not in tuning.OBJECTIVES]
    if bad:
        _fail(f"option '--objective': unknown objective(s) {', '.join(bad)}; available: {', '.join(tuning.OBJECTIVES)}.")
    if len(set(objective)) != len(objective):
        _fail("option '--objective': an objective is given twice.")
    base = next((a for a in spec.archs if a.name == arch and a.label is None), None)
    base = base or next((a for a in spec.archs if a.name == arch), None)
    if base is None and arch not in controllers.available():
        _fail(f"argument 'ARCH': unknown controller {arch!r}; available: {', '.join(controllers.available())} "
              f"(or list it with its plugin in the study's archs).")
    if controllers.params_model(arch) is None:
        _fail(f"argument 'ARCH': controller {arch!r} declares no parameter model, so it has nothing to tune.")
    base = base or ArchEntry(name=arch)
    prof = spec.profiles[0]
    from proxops.profiles import PROFILES

    preset = PROFILES[prof].controller_params.get(arch)
    start = {**({k: getattr(preset, k) for k in tuning.numeric_fields(arch)} if preset is not None else {}), **base.params}
    try:
        box = tuning.parse_space(space, arch) if space else tuning.default_space(arch, start)
        if not box:
            raise tuning.TuneError(f"option '--space': {arch!r} has no positive float parameter to search; give "
                                   "NAME=LOW:HIGH ranges")
        tuning.split_states(spec, holdout)
    except tuning.TuneError as e:
        _fail(str(e))
    if budget < pop_size:
        _fail(f"option '--budget': {budget} is less than one generation (--pop-size {pop_size}).")
    check_output_folder(out, "--out")
    if out.is_dir() and any(out.iterdir()) and not (out / tuning.SETTINGS_FILE).exists():
        _fail(f"option '--out': {out} is not empty and holds no tune; choose another folder.")
    settings = tuning.TuneSettings(arch, spec, box, tuple(objective), min_capture, holdout, budget, pop_size, base)
    try:
        tuning._Store(out, settings)  # refuses a folder holding another tune before any work
    except tuning.TuneError as e:
        _fail(f"option '--out': {e}.")
    return settings


def _run_tune(settings, out: Path, executor) -> dict:
    """Run the tune on `executor` with a progress bar, then close it; its result. A failure exits 2, a signal
    128 + its number, each saying that the evaluations so far are kept."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    from proxops import tune as tuning
    from proxops.sim.commands import ControllerError
    from proxops.study import executors, store

    prog = Progress(TextColumn("[bold]candidates"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                    TimeRemainingColumn(), console=err)
    task = prog.add_task("tune", total=settings.budget)
    stopped, interrupted = _StopSignals(), False
    try:
        with stopped, prog:
            result = tuning.tune(settings, out, executor, progress=lambda d, t: prog.update(task, completed=d, total=t))
    except KeyboardInterrupt:
        interrupted = True
    except tuning.TuneError as e:
        _fail(str(e))
    except (ControllerError, executors.WorkerLost) as e:  # the tuned controller raised, or a worker died
        _fail(f"{e}. The evaluations so far are kept in {out}; run the same command to continue.")
    except store.StoreError as e:  # another tune holds the folder
        _fail(f"option '--out': {e}")
    finally:
        executor.close(now=interrupted)
    if interrupted:
        err.print(f"interrupted ({stopped.name}); evaluations so far are kept in {out}. Run the same command to continue.")
        raise typer.Exit(128 + stopped.signum)
    return result


def _print_tune_result(result: dict, settings, out: Path) -> None:
    """The held-out comparison as a table, a warning where it falls short, and the files written."""
    from proxops import tune as tuning

    objective = settings.objectives
    t = Table("held-out states", "trials", "captured", *objective, title=f"{settings.arch}: {result['n_evaluations']} candidates, "
              f"{result['n_feasible']} feasible, {result['n_front']} on the front")
    for h in result["held_out"]:
        t.add_row(h["label"], str(h["n_trials"]), f"{h['capture_rate']:.1%}",
                  *(f"{h[o]:.3f}" if h[o] < tuning.PENALTY else "-" for o in objective))
    Console().print(t)
    warning = tuning.held_out_warning(result, settings.min_capture)
    if warning:
        err.print(f"[yellow]warning:[/] {escape(warning)}", highlight=False, soft_wrap=True)
    where = f"{out / tuning.BEST_FILE}, " if result["best"] else "(no feasible candidate: no best.toml) "
    err.print(f"wrote {where}{out / tuning.FRONT_FILE}, {out / tuning.REPORT_FILE}", highlight=False)


@app.command("camera-errors")
def camera_errors_cmd(
    out: Path = typer.Option(Path("camera-errors"), "--out", help="Folder for the figure (PNG) and the sweep (CSV)."),
    profile: ProfileName = typer.Option(ProfileName.physical, help="Model profile whose camera is swept."),
    settings: list[str] = typer.Option([], "--set", help="Set a model parameter, NAME=VALUE (repeatable)."),
    draws: int = typer.Option(3, min=1, max=1000, help="Noisy frames per pose with the image formation on."),
    fit: Path | None = typer.Option(None, "--fit", help="Also fit the camera's covariance model (JSON) to the noisy "
                                    "centroid sweep and write it to this file."),
) -> None:
    """Render a sweep over range and lateral offset and plot the camera's estimate error (paper Fig. 7): both
    pipelines (camera-centroids, camera-circles), image formation off and on."""
    need_extra("camera", "proxops camera-errors")
    from proxops.cli_options import check_output_file, parse_settings
    from proxops.profiles import PROFILES
    from proxops.truth.camera.figures import camera_errors

    check_output_folder(out, "--out")
    check_output_file(fit, "--fit")
    base = PROFILES[profile.value]
    prof = base.with_params(parse_settings(settings, base))
    command = " ".join(["proxops camera-errors", f"--profile {profile.value}", *(f"--set {s}" for s in settings),
                        f"--draws {draws}", "--fit FILE"])
    try:
        paths = camera_errors(out, profile=prof, draws=draws, fit=fit, command=command)
    except RuntimeError as e:  # no EGL context on this machine
        _fail(str(e))
    except ValueError as e:  # a sweep the covariance model cannot be fitted to (too few ranges in view)
        _fail(f"--fit: {e}")
    err.print(f"wrote {', '.join(str(paths[k]) for k in ('png', 'csv', 'fit') if k in paths)}")


@app.command("camera-calibrate")
def camera_calibrate_cmd(
    out: Path = typer.Option(..., "--out", help="The calibration file to write (JSON)."),
    target: Path | None = typer.Option(None, "--target", help="Target model file (JSON; default: the shipped target)."),
) -> None:
    """Fit the circle pipeline's range curve (p0 exp(p1 r) + p2 r^2 + p3 r + p4) on images rendered at known ranges."""
    need_extra("camera", "proxops camera-calibrate")
    check_output_file(out, "--out")
    if target is not None and not target.is_file():
        _fail(f"--target: cannot read the target model file {target}")
    from proxops.truth.camera.calibrate import calibrate
    from proxops.truth.camera.sensor import CameraOptions

    try:
        doc = calibrate(CameraOptions(model_path=str(target)) if target is not None else None)
    except (RuntimeError, ValueError) as e:  # no EGL context; a bad target file
        _fail(str(e))
    out.write_text(json.dumps(doc, indent=1) + "\n")
    err.print(f"wrote {out}: rms range error {doc['rms_error_m']:.3f} m over {len(doc['samples']['range_m'])} ranges")


@app.command()
def snapshot(
    ic: str = typer.Option("254,0,0", help="Inspector position X,Y,Z from the CW origin (LVLH)."),
    units: Units = typer.Option(Units.cm, help="Units of --ic."),
    out: Path = typer.Option(Path("snapshot"), "--out", help="Folder for the PNG images."),
) -> None:
    """Write what the camera sees at one pose: lights-on, lights-off, difference, mask and detection PNGs."""
    need_extra("camera", "proxops snapshot")
    from proxops.truth.camera.figures import snapshot as take
    from proxops.truth.sensors import Dropout

    r = parse_ic(ic, units.value)
    check_output_folder(out, "--out")
    try:
        paths = take(r, out)
    except RuntimeError as e:
        _fail(str(e))
    reason = Dropout(paths.pop("reason"))
    for p in paths.values():
        err.print(f"wrote {p}")
    err.print("markers detected" if reason == Dropout.NONE else f"no measurement: {reason.name.lower().replace('_', ' ')}")


@app.command("compile")
def compile_cmd(
    force: bool = typer.Option(False, "--force", help="Build again even where a current build exists."),
) -> None:
    """Build the engine's compiled kernels ahead of time, so that every later command starts without numba.

    About a minute, once per machine and proxops version (a changed kernel, numba or CPU makes
    the build stale, and the JIT runs until this runs again). The results are the same bits."""
    import time

    from proxops import _aot, build

    where = _aot.folder()
    if where is None:
        _fail("no writable folder for the build: set PROXOPS_AOT_DIR (or NUMBA_CACHE_DIR) to one.")
    current = None if force else _aot.load(where)
    if current is not None:
        err.print(f"up to date: {current.path}")
        return
    t0 = time.perf_counter()
    try:
        with err.status("compiling") as status:
            path = build.ensure(where, status=lambda text: status.update(text), force=force,
                                waiting=lambda: err.print("another process is building the kernels: waiting for it"))
    except build.BuildError as e:
        _fail(str(e))
    err.print(f"wrote {path} in {time.perf_counter() - t0:.0f} s")


def _auto_build() -> None:
    """Build the engine's kernels ahead of time, saying so, where a command about to run many trials finds no
    current build (`proxops.build.ensure`; ``PROXOPS_AUTO_BUILD=0`` turns this off). Once per machine and proxops
    version: every later command and study worker then starts without numba. A build that cannot be made here
    says why once and the command goes on with numba's JIT (the same results)."""
    from proxops import _jit, build

    if not build.auto_enabled() or _jit.aot_build() is not None:
        return
    import time

    from proxops import _aot

    where = _aot.folder()
    if where is None:
        return
    t0, waited = time.perf_counter(), []

    def waiting():
        waited.append(True)
        err.print("another process is building the kernels: waiting for it", highlight=False)

    err.print("building the engine's compiled kernels ahead of time: once per machine and proxops version, about a "
              "minute; later commands start without compiling (`proxops compile` does this on its own; "
              f"{build.AUTO_ENV}=0 skips it)", highlight=False, soft_wrap=True)
    try:
        with err.status("building the kernels") as status:
            path = build.ensure(where, status=lambda text: status.update(text), auto=True, waiting=waiting)
    except build.BuildError as e:
        err.print(f"[yellow]note:[/] the kernels were not built ({escape(str(e))}); numba's JIT runs them instead, "
                  "with the same results.", highlight=False, soft_wrap=True)
        return
    if path is not None:
        how = "another process built" if waited else "built"
        err.print(f"{how} {path} in {time.perf_counter() - t0:.0f} s", highlight=False, soft_wrap=True)


# `proxops view` lives in the viewer package (it imports this module's option types, so it comes last);
# viser itself loads only when the command runs.
from proxops.viewer.cli import view as _view  # noqa: E402

app.command("view")(_view)
