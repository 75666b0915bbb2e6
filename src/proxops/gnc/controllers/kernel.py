"""A user's controller written once, as a per-trial function (its kernel), that runs on every route.

`KernelController` wraps a plain Python function of one trial's numbers::

    def command(s, step, ok, x0, x1, x2, v0, v1, v2, mem):
        ...
        return vx, vy, vz, mode, fire, hold_steps, mem

``s``: the controller's settings (a float64 array); ``step``: the step; ``ok``: whether navigation has a
fix yet; ``x``: the estimated position (m, LVLH); ``v``: navigation's velocity (m/s); ``mem``: the trial's
memory, five floats (a controller that keeps none passes it back). It returns the desired velocity (m/s),
the mode's index, whether to fire, the steps until it wants to be called again (>= 1) and the new memory.

Where numba runs, the function is compiled (once per process, in a second or so; a function numba cannot
compile stops the run naming the file and the reason) and the fused whole-trial loop calls it in place of a
built-in controller (that loop is compiled once, for every kernel, and kept in numba's cache); the per-step route calls it trial by trial, compiled or as plain Python. Every route runs the
same function, so the results are the same.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Sequence

import numpy as np

from proxops import _jit
from proxops.gnc.records import Command
from proxops.models import batch
from proxops.models.controllers import MEMORY_COLUMNS as MEMORY
from proxops.models.controllers import SETTINGS_SIZE as SETTINGS

_compiled: dict[Callable, object] = {}
"""Each kernel function, compiled (numba compiles a function once per process)."""


class KernelError(ValueError):
    """A kernel function numba cannot compile, or one that breaks the contract; the message names its file."""


def _where(fn) -> str:
    try:
        return f"{inspect.getsourcefile(fn)}:{fn.__code__.co_firstlineno}"
    except (TypeError, AttributeError):
        return repr(fn)


def compiled(fn: Callable):
    """`fn` compiled by numba for the kernel's argument types, as the loops call it (`proxops._nb.USER_FUNCTION`),
    or None where numba does not run here.

    Raises
    ------
    KernelError
        When numba cannot compile it (naming the function, its file and numba's reason).
    """
    if fn in _compiled:
        return _compiled[fn]
    numba = _jit.numba_module()
    if numba is None:
        return None
    from numba import types

    f8 = types.float64
    sig = (types.Array(f8, 1, "C"), types.int64, types.boolean, f8, f8, f8, f8, f8, f8, types.UniTuple(f8, MEMORY))
    try:
        jitted = numba.njit(sig, nogil=True)(fn)
    except Exception as e:  # numba's typing and lowering errors: no common base class
        reason = " ".join(str(e).split())
        raise KernelError(f"the kernel {fn.__qualname__} ({_where(fn)}) does not compile with numba: "
                          f"{reason[:600]}") from None
    out = jitted.nopython_signatures[0].return_type
    if not _command_type(out, types):
        raise KernelError(f"the kernel {fn.__qualname__} ({_where(fn)}) returns {out}, not (vx, vy, vz, mode, fire, "
                          f"hold_steps, mem): three floats, an integer, a boolean, an integer and {MEMORY} floats")
    from proxops import _nb

    _compiled[fn] = _nb.user_command(jitted)
    return _compiled[fn]


def _command_type(t, types) -> bool:
    """True where numba's type `t` is the kernel's return: (3 numbers, an integer, a boolean or number, an integer,
    `MEMORY` numbers)."""
    if not isinstance(t, types.BaseTuple) or len(t) != 7 or not isinstance(t[6], types.BaseTuple) or len(t[6]) != MEMORY:
        return False
    numbers = (*t[:3], t[4], *t[6])
    return (all(isinstance(x, (types.Number, types.Boolean)) for x in numbers)
            and all(isinstance(x, (types.Integer, types.Boolean)) for x in (t[3], t[5])))


class KernelController:
    """A controller from a per-trial function (the module doc's contract), on every route.

    Parameters
    ----------
    name : str
        The controller's name (as registered).
    kernel : callable
        The per-trial function.
    settings : sequence of float
        The numbers the kernel reads as ``s`` (at most `SETTINGS`).
    memory : sequence of str
        Names of the memory floats the kernel keeps (at most `MEMORY`), recorded in the trial state.
    mode_names : sequence of str
        The names of the modes the kernel returns.
    """

    def __init__(self, name: str, kernel: Callable, settings: Sequence[float] = (), memory: Sequence[str] = (),
                 mode_names: Sequence[str] = ()):
        values = np.ascontiguousarray(settings, np.float64).reshape(-1)
        if values.size > SETTINGS:
            raise KernelError(f"controller {name!r}: {values.size} settings, more than the {SETTINGS} a kernel takes")
        if len(memory) > MEMORY or len(set(memory)) != len(memory):
            raise KernelError(f"controller {name!r}: memory {tuple(memory)} must be at most {MEMORY} distinct names")
        self.name, self.kernel, self.values, self.memory = name, kernel, values, tuple(memory)
        self.mode_names = tuple(mode_names) or (name,)
        self.compiled = compiled(kernel)  # (compile errors surface here, when the controller is built)
        self._loop = _jit.select(self._plain, lambda: self._numba)

    def _plain(self, *args):
        with np.errstate(over="ignore", invalid="ignore"):
            batch.kernel_controller(self.kernel, *args)

    def _numba(self, *args):
        from proxops import _nb

        _nb.kernel_controller(self.compiled, *args)

    def init_memory(self, n_trials: int) -> dict[str, np.ndarray]:
        return {key: np.zeros(n_trials) for key in self.memory}

    def fused_part(self) -> tuple:
        """This controller on the fused route (`proxops._fused`): its kind, its settings and the memory it keeps."""
        from proxops.models.controllers import USER

        return USER, self.values, self.memory

    def command(self, nav, memory) -> Command:
        n = nav.r_lvlh_m.shape[0]
        mem = np.zeros((n, MEMORY))
        for j, key in enumerate(self.memory):
            mem[:, j] = memory[key]
        v_des, fire, hold, mode = np.empty((n, 3)), np.empty(n, bool), np.empty(n, np.int64), np.empty(n, np.int8)
        self._loop(self.values, np.ascontiguousarray(nav.step, np.int64), np.ascontiguousarray(nav.valid, np.bool_),
                   np.ascontiguousarray(nav.r_lvlh_m, np.float64), np.ascontiguousarray(nav.v_lvlh_mps, np.float64), mem,
                   v_des, fire, hold, mode)
        return Command(v_des, fire, hold, mode, {key: mem[:, j].copy() for j, key in enumerate(self.memory)} or None)
