"""Controllers: a small batched protocol and a registry by name.

A controller is a frozen object built from a `ControllerContext` with one
batched method::

    command(nav: NavState, memory: dict[str, ndarray]) -> Command

``memory`` holds whatever per-trial arrays (n_trials first) the controller
declared in ``init_memory(n_trials)``; a controller that keeps memory returns
the new arrays in ``Command.memory`` (its input is never to be mutated). The
loop calls a trial's controller again after ``hold_steps`` steps. A controller
sees only a `NavState`: estimates, never the truth. ``mode_names`` (optional)
names the values of ``Command.mode``, which the engine records at every step.

Register a new controller with ``@register("name")`` on a factory taking the
context, or from another package through the ``proxops.controllers`` entry
point group (the entry point loads such a factory). A profile may carry a
parameter object for a controller name (`Profile.controller_params`); the
factory receives it as ``ctx.params`` (None when the profile has none).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Protocol

import numpy as np

from proxops.gnc.records import Command, NavState


@dataclass(frozen=True)
class ControllerContext:
    """What a controller is built from: the scenario constants and the profile's parameters for it.

    Attributes
    ----------
    profile : str
        The model profile's name (for labels; parameters come in `params`).
    n_radps : float
        Mean motion of the target's orbit, rad/s.
    dt_s : float
        Time step, s.
    port_lvlh_m : (3,) tuple
        Docking port position in the target's LVLH frame, m.
    params : object or None
        The profile's parameter object for this controller (None: the controller's defaults).
    """

    profile: str
    n_radps: float
    dt_s: float
    port_lvlh_m: tuple[float, float, float]
    params: object = None


class Controller(Protocol):
    name: str
    mode_names: tuple[str, ...]

    def init_memory(self, n_trials: int) -> dict[str, np.ndarray]: ...

    def command(self, nav: NavState, memory: dict[str, np.ndarray]) -> Command: ...


_REGISTRY: dict[str, Callable[[ControllerContext], Controller]] = {}


def register(name: str):
    """Decorator: register a controller factory ``f(ctx) -> Controller`` under `name`."""

    def deco(factory):
        if name in _REGISTRY:
            raise ValueError(f"controller {name!r} is already registered")
        _REGISTRY[name] = factory
        return factory

    return deco


def _load_entry_points() -> None:
    for ep in entry_points(group="proxops.controllers"):
        if ep.name not in _REGISTRY:
            _REGISTRY[ep.name] = ep.load()


def available() -> list[str]:
    """Names of all registered controllers."""
    _load_entry_points()
    return sorted(_REGISTRY)


def make(name: str, ctx: ControllerContext) -> Controller:
    """Build the controller registered as `name` for the given context."""
    _load_entry_points()
    if name not in _REGISTRY:
        raise KeyError(f"unknown controller {name!r}; available: {', '.join(sorted(_REGISTRY))}")
    return _REGISTRY[name](ctx)


def mode_names(ctrl) -> tuple[str, ...]:
    """The names of a controller's mode codes (its own name alone if it declares none)."""
    return tuple(getattr(ctrl, "mode_names", None) or (getattr(ctrl, "name", type(ctrl).__name__),))


def coast(n: int, hold: int = 1) -> Command:
    """A command that fires nothing for `n` trials and asks again after `hold` steps."""
    return Command(np.zeros((n, 3)), np.zeros(n, bool), np.full(n, hold, np.int64), np.zeros(n, np.int8))


from proxops.gnc.controllers import deliberative, none, reactive  # noqa: E402,F401  (registers the built-ins)
