"""Controllers: a small batched protocol and a registry by name.

A controller is a frozen object built from a `ControllerContext` with one
batched method:

    command(nav: NavState, memory: dict[str, ndarray]) -> Command

``memory`` holds whatever per-trial arrays (n_trials first) the controller
declared in ``init_memory(n_trials)``; a controller that keeps memory returns
the new arrays in ``Command.memory`` (its input is never to be mutated). The
loop calls a trial's controller again after ``hold_steps`` steps. A controller
sees only a `NavState`: estimates, never the truth. ``mode_names`` (optional)
names the values of ``Command.mode``, which the engine records at every step.

Register a new controller with ``@register("name", params=Model)`` on a factory
taking the context: in a Python file that ``proxops run --controller FILE`` or a
study's ``plugin = "FILE"`` loads (`proxops.gnc.plugins`), or from another
package through the ``proxops.controllers`` entry point group (the entry point
loads such a factory). ``params`` declares the controller's parameter model, a
dataclass or a pydantic model whose every field has a default: a study's
``params = {...}`` is validated against it and the factory receives the
validated object as ``ctx.params``. A profile may carry its own preset for a
controller name (`Profile.controller_params`), which such settings start from.
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from typing import Protocol

import numpy as np

from proxops.gnc.records import Command, NavState
from proxops.models.controllers import pack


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
    """What a controller is: a name, optional mode names, its per-trial memory and one batched decision."""

    name: str
    """The controller's name (as registered)."""
    mode_names: tuple[str, ...]
    """Optional: the names of the codes `Command.mode` takes (recorded at every step)."""

    def init_memory(self, n_trials: int) -> dict[str, np.ndarray]:
        """Fresh per-trial memory: arrays with `n_trials` rows (an empty dict for a memoryless controller)."""
        ...

    def command(self, nav: NavState, memory: dict[str, np.ndarray]) -> Command:
        """Decide for every trial given at once.

        Parameters
        ----------
        nav : NavState
            The navigation estimates of the trials that are due (n, ...): LVLH position (m) and
            velocity (m/s), time (s), validity. Never the truth.
        memory : dict of (n, ...) arrays
            Those trials' rows of the controller's memory; not to be mutated.

        Returns
        -------
        Command
            Desired LVLH velocity (m/s), fire, hold steps and mode per trial, and the new memory if it changed.
        """
        ...


_REGISTRY: dict[str, Callable[[ControllerContext], Controller]] = {}
_PARAMS: dict[str, type] = {}
_FROM_FILES: set[str] = set()
"""Names registered by plugin files (`proxops.gnc.plugins`): a later file may register them again."""


def register(name: str, params: type | None = None):
    """Decorator: register a controller factory ``f(ctx) -> Controller`` under `name`.

    `params`: the controller's parameter model (a dataclass or pydantic model, every
    field with a default), which study settings are validated against.
    """
    if params is not None and not (dataclasses.is_dataclass(params) or _is_pydantic(params)):
        raise TypeError(f"controller {name!r}: params must be a dataclass or a pydantic model class, got {params!r}")

    def deco(factory):
        if name in _REGISTRY and name not in _FROM_FILES:
            raise ValueError(f"controller {name!r} is already registered")
        _REGISTRY[name] = factory  # a name a plugin file registered may be taken over by another file
        _PARAMS.pop(name, None)
        if params is not None:
            _PARAMS[name] = params
        return factory

    return deco


def _as_sequence(annotation, value):
    """A TOML array (list) or a stored setting (tuple) as the sequence type the field declares."""
    if isinstance(value, (list, tuple)):
        origin = typing.get_origin(annotation) or annotation
        if origin in (list, tuple):
            return origin(value)
    return value


def unregister(name: str) -> None:
    """Remove the controller `name` (a plugin being reloaded)."""
    _REGISTRY.pop(name, None)
    _PARAMS.pop(name, None)
    _FROM_FILES.discard(name)


def _is_pydantic(cls) -> bool:
    return isinstance(cls, type) and hasattr(cls, "model_validate") and hasattr(cls, "model_fields")


def params_model(name: str) -> type | None:
    """The parameter model the controller `name` declared (None if it declared none)."""
    _load_entry_points(name)
    return _PARAMS.get(name)


def freeze_params(settings: dict) -> tuple:
    """Settings as sorted (name, value) pairs with lists as tuples (hashable, for `RunConfig`)."""
    def frozen(v):
        return tuple(frozen(x) for x in v) if isinstance(v, (list, tuple)) else v

    return tuple(sorted((k, frozen(v)) for k, v in settings.items()))


def resolve_params(name: str, base, settings: dict):
    """The parameter object for controller `name`: `base` (the profile's preset, or the model's
    defaults when None) with `settings` applied, validated against the declared model.

    Raises ValueError naming the setting when the controller declares no model, a
    name is not a field of it, or the model rejects a value.
    """
    if not settings:
        return base
    model = params_model(name)
    if model is None:
        raise ValueError(f"controller {name!r} declares no parameter model, so it takes no params "
                         "(register it with @register(name, params=YourParams))")
    if dataclasses.is_dataclass(model):
        fields = [f.name for f in dataclasses.fields(model)]
        start = {} if base is None else {f: getattr(base, f) for f in fields}
    else:
        fields = list(model.model_fields)
        start = {} if base is None else base.model_dump()
    unknown = [k for k in settings if k not in fields]
    if unknown:
        raise ValueError(f"controller {name!r} has no parameter {unknown[0]!r}; its parameters: {', '.join(fields)}")
    import pydantic

    values = {**start, **settings}  # strict: true is not a number, "5" not a float
    if not dataclasses.is_dataclass(model):
        try:
            fields = model.model_fields
            return model.model_validate({k: _as_sequence(fields[k].annotation, v) for k, v in values.items()}, strict=True)
        except pydantic.ValidationError as e:
            first = e.errors()[0]
            where = ".".join(str(x) for x in first["loc"])
            raise ValueError(f"controller {name!r} parameter {where!r}: {first['msg']}" if where else
                             f"controller {name!r} parameters rejected: {first['msg']}") from None
    hints = typing.get_type_hints(model)  # a dataclass: each field against its annotation, then the class's own checks
    checked = {}
    for k, v in values.items():
        try:
            checked[k] = pydantic.TypeAdapter(hints[k]).validate_python(_as_sequence(hints[k], v), strict=True)
        except pydantic.ValidationError as e:
            first = e.errors()[0]
            inner = "".join(f"[{x}]" for x in first["loc"])
            raise ValueError(f"controller {name!r} parameter {k + inner!r}: {first['msg']} (got {v!r})") from None
    try:
        return model(**checked)
    except Exception as e:  # the model's own checks (its __post_init__)
        raise ValueError(f"controller {name!r} parameters rejected: {type(e).__name__}: {e}") from None


def _load_entry_points(name: str | None = None) -> None:
    """Register the controllers installed packages declare (entry-point group ``proxops.controllers``), unless
    `name` is already registered: a registered name wins over an entry point anyway, and the scan of every
    installed distribution (and importing importlib.metadata) is start-up a built-in controller need not pay."""
    if name is not None and name in _REGISTRY:
        return
    from importlib.metadata import entry_points

    for ep in entry_points(group="proxops.controllers"):
        if ep.name not in _REGISTRY:
            _REGISTRY[ep.name] = ep.load()


def is_registered(name: str) -> bool:
    """True where a controller is registered as `name` (by proxops, a file, or an installed package)."""
    _load_entry_points(name)
    return name in _REGISTRY


def available() -> list[str]:
    """Names of all registered controllers."""
    _load_entry_points()
    return sorted(_REGISTRY)


def make(name: str, ctx: ControllerContext) -> Controller:
    """Build the controller registered as `name` for the given context."""
    _load_entry_points(name)
    if name not in _REGISTRY:
        raise KeyError(f"unknown controller {name!r}; available: {', '.join(sorted(_REGISTRY))}")
    return _REGISTRY[name](ctx)


def mode_names(ctrl) -> tuple[str, ...]:
    """The names of a controller's mode codes (its own name alone if it declares none)."""
    return tuple(getattr(ctrl, "mode_names", None) or (getattr(ctrl, "name", type(ctrl).__name__),))


class PerTrial:
    """A controller written as a per-trial function (`proxops.models.controllers`): its ``settings`` record, and
    that record `packed` as the float64 array its batched loop takes (`per_trial`)."""

    @cached_property
    def packed(self) -> np.ndarray:
        """``settings`` as the float64 array the batched loop takes (`proxops.models.controllers.pack`)."""
        return pack(self.settings)


def per_trial(kernel, values: np.ndarray, nav: NavState, *inputs) -> Command:
    """The command of a controller written as a per-trial function (`proxops.models.controllers`), for every
    trial of `nav` at once: its batched loop `kernel` (a `proxops._jit.loop`) on `values` (the settings'
    `proxops.models.controllers.pack`), navigation's step, validity, position and velocity, then `inputs` (the
    controller's own, and its memory, which the loop updates in place: pass copies), writing the command."""
    n = nav.r_lvlh_m.shape[0]
    v_des, fire, hold, mode = np.empty((n, 3)), np.empty(n, bool), np.empty(n, np.int64), np.empty(n, np.int8)
    kernel(values, np.ascontiguousarray(nav.step, np.int64), np.ascontiguousarray(nav.valid, np.bool_),
           np.ascontiguousarray(nav.r_lvlh_m, np.float64), np.ascontiguousarray(nav.v_lvlh_mps, np.float64), *inputs,
           v_des, fire, hold, mode)
    return Command(v_des, fire, hold, mode)


def coast(n: int, hold: int = 1) -> Command:
    """A command that fires nothing for `n` trials and asks again after `hold` steps."""
    return Command(np.zeros((n, 3)), np.zeros(n, bool), np.full(n, hold, np.int64), np.zeros(n, np.int8))


from proxops.gnc.controllers import deliberative, glideslope, hybrid, lqr, none, reactive, reactive_axis  # noqa: E402,F401  (registers the built-ins)
