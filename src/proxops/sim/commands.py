"""Calling a controller: what a user's controller is handed (read-only inputs) and what its Command must hold.

A controller that proxops ships (`proxops.gnc.controllers`' built-ins, the Gymnasium environments'
action) is called as it is, with the shape check of `check_shape`. Any other controller (a plugin
file's, an installed package's, an object passed to `proxops.sim.simulate`) is called through
`call_user`: its `NavState` arrays and memory rows are read-only views, and its Command is checked
before anything uses it. Every refusal is a `ControllerError` naming the controller, its file, the
trial, the step and the offending value.
"""

from __future__ import annotations

import sys
import traceback

import numpy as np

from proxops.gnc import plugins
from proxops.gnc.records import Command, NavState

_INT8 = np.iinfo(np.int8)


class ControllerError(ValueError):
    """A controller that raised, wrote into its inputs or returned a malformed Command (the message says which)."""


def is_user(ctrl) -> bool:
    """True for a controller proxops does not ship (checked and handed read-only inputs)."""
    return not type(ctrl).__module__.startswith("proxops.")


def _source(ctrl) -> str | None:
    mod = sys.modules.get(type(ctrl).__module__)
    return getattr(mod, "__file__", None)


def describe(ctrl) -> str:
    """'controller NAME (plugin FILE)': how messages name a controller."""
    name = getattr(ctrl, "name", None) or type(ctrl).__name__
    file = _source(ctrl)
    return f"controller {name!r}" + (f" (plugin {file})" if file else f" ({type(ctrl).__module__}.{type(ctrl).__qualname__})")


def check_shape(cmd, n: int) -> None:
    """The check every controller's Command passes: a Command with one row per trial."""
    if not isinstance(cmd, Command):
        raise ControllerError(f"a controller's command() must return a proxops Command, got {type(cmd).__name__}")
    if np.shape(cmd.v_des_lvlh_mps) != (n, 3) or np.shape(cmd.fire) != (n,) or np.shape(cmd.hold_steps) != (n,):
        raise ControllerError(
            f"the controller's Command for {n} trials must hold v_des_lvlh_mps ({n}, 3), fire ({n},) and hold_steps ({n},); "
            f"got {np.shape(cmd.v_des_lvlh_mps)}, {np.shape(cmd.fire)}, {np.shape(cmd.hold_steps)}"
        )


def _frozen(a):
    if isinstance(a, np.ndarray):
        a = a.view()
        a.flags.writeable = False
    return a


def _read_only(nav: NavState) -> NavState:
    return NavState(*(_frozen(getattr(nav, f)) for f in NavState.__dataclass_fields__))


def _line(e: BaseException, file: str | None) -> int | None:
    frames = [f for f in traceback.extract_tb(e.__traceback__) if f.filename == file]
    return frames[-1].lineno if frames else None


def call_user(ctrl, nav: NavState, memory: dict, trial_ids: np.ndarray, steps: np.ndarray) -> Command:
    """`ctrl.command(nav, memory)` for a user's controller: read-only inputs, the Command checked (`check`).

    `trial_ids` and `steps`: the due trials' ids and steps, for the messages. Raises `ControllerError`.
    """
    file = _source(ctrl)
    who = describe(ctrl)
    at = f"at step {int(steps[0])} of trial {int(trial_ids[0])}" if len(trial_ids) else "on an empty batch"
    try:
        cmd = ctrl.command(_read_only(nav), {k: _frozen(v) for k, v in memory.items()})
    except KeyboardInterrupt as e:
        if not plugins.own_interrupt(e, file):
            raise  # Ctrl-C (or SIGTERM) while the controller ran: the run stops as it would anywhere else
        line = _line(e, file)
        raise ControllerError(f"{who} raised KeyboardInterrupt{f' (line {line})' if line else ''} {at}; a controller "
                              "must return a Command (this is not an interrupt from the keyboard)") from None
    except SystemExit as e:
        line = _line(e, file)
        raise ControllerError(f"{who} called sys.exit({e.code!r}){f' (line {line})' if line else ''} {at}; a controller "
                              "must return a Command, raise an exception to stop a run") from None
    except Exception as e:  # noqa: BLE001 - whatever the user's code raises becomes one sentence naming it
        line = _line(e, file)
        where = f" (line {line})" if line else ""
        if isinstance(e, ValueError) and "read-only" in str(e):
            raise ControllerError(f"{who} wrote into its inputs{where} {at}: the NavState arrays and the memory it "
                                  "is handed are read-only; copy an array before changing it, and return new memory "
                                  "in Command.memory") from None
        raise ControllerError(f"{who} raised {type(e).__name__}{where} {at}: {e}") from None
    check(cmd, memory, trial_ids, steps, who)
    return cmd


def _bad(who: str, trial_ids, steps, i: int, what: str) -> ControllerError:
    return ControllerError(f"{who} returned a bad Command at step {int(steps[i])} of trial {int(trial_ids[i])}: {what}")


def _field(cmd: Command, name: str, shape: tuple, kinds: str, who: str, trial_ids, steps) -> np.ndarray:
    value = getattr(cmd, name)
    a = np.asarray(value) if isinstance(value, (np.ndarray, list, tuple, np.generic, int, float, bool)) else None
    if a is None or a.dtype.kind not in kinds or a.shape != shape:
        got = type(value).__name__ if a is None else f"{a.dtype} array of shape {a.shape}"
        want = {"b": "a bool", "iu": "an integer", "iuf": "a float"}[kinds]
        raise _bad(who, trial_ids, steps, 0, f"{name} must be {want} array of shape {shape}, got {got}")
    return a


def check(cmd, memory: dict, trial_ids: np.ndarray, steps: np.ndarray, who: str) -> None:
    """Refuse a malformed Command at its first bad value: wrong type, shape or dtype, a non-finite velocity in a
    trial that fires, hold_steps or mode out of their range, memory without the controller's arrays."""
    n = len(trial_ids)
    if not isinstance(cmd, Command):
        raise _bad(who, trial_ids, steps, 0, f"command() must return a proxops Command, got {type(cmd).__name__}") \
            if n else ControllerError(f"{who}: command() must return a proxops Command, got {type(cmd).__name__}")
    v = _field(cmd, "v_des_lvlh_mps", (n, 3), "iuf", who, trial_ids, steps)
    fire = _field(cmd, "fire", (n,), "b", who, trial_ids, steps)
    hold = _field(cmd, "hold_steps", (n,), "iu", who, trial_ids, steps)
    mode = _field(cmd, "mode", (n,), "iu", who, trial_ids, steps)
    if v.dtype.kind == "f" and not np.isfinite(v).all():  # the whole array first: the common case costs one pass
        bad = np.flatnonzero(fire & ~np.isfinite(v).all(axis=1))
        if bad.size:
            i = int(bad[0])
            raise _bad(who, trial_ids, steps, i, f"v_des_lvlh_mps = {v[i].tolist()} m/s is not finite (the trial fires)")
    if hold.dtype == np.uint64:
        bad = np.flatnonzero(hold > np.iinfo(np.int64).max)
        if bad.size:
            i = int(bad[0])
            raise _bad(who, trial_ids, steps, i, f"hold_steps = {hold[i]} does not fit int64")
    if mode.dtype != np.int8:
        bad = np.flatnonzero((mode < _INT8.min) | (mode > _INT8.max))
        if bad.size:
            i = int(bad[0])
            raise _bad(who, trial_ids, steps, i, f"mode = {mode[i]} is outside int8's range {_INT8.min}..{_INT8.max}")
    if cmd.memory is None:
        return
    if not isinstance(cmd.memory, dict) or set(cmd.memory) != set(memory):
        got = sorted(cmd.memory) if isinstance(cmd.memory, dict) else type(cmd.memory).__name__
        raise _bad(who, trial_ids, steps, 0, f"memory must be None or a dict of the arrays init_memory() declared "
                   f"({', '.join(sorted(memory)) or 'none'}), got {got}")
    for k, a in cmd.memory.items():
        if not isinstance(a, np.ndarray) or a.shape[:1] != (n,) or a.shape[1:] != memory[k].shape[1:]:
            got = f"shape {a.shape}" if isinstance(a, np.ndarray) else type(a).__name__
            raise _bad(who, trial_ids, steps, 0, f"memory[{k!r}] must be an array of shape {memory[k].shape}, got {got}")
