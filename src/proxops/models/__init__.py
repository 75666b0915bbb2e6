"""Every built-in model of one time step, written once, as functions of one trial's values.

A model here is a plain Python function of one trial's floats and integers (and small read-only
arrays shared by every trial, such as a step map): the counter-based draws (`draws`), the CW
propagation of truth and of navigation's estimate (`cw`), truth beyond CW (`orbits`: two-body, J2
and drag), the step's decisions (`decisions`:
divergence, the running diagnostics, capture, collision and the time limit), the laser sensor
(`sensors`), the per-axis estimators (`estimators`), the thrusters (`thrusters`) and the IMU
(`imu`). Nothing in them loops over trials, allocates, or knows which
route calls it.

Every route is composed from these same functions:

- compiled (`proxops._nb`): numba compiles each function inlined into the kernels that call it:
  the batched step's per-trial loops, whole coasts, whole fused trials, and the ahead-of-time build
  of those (`proxops compile`);
- plain Python, where numba does not run (``PROXOPS_NUMBA=0``, or a small batch before numba
  loads): the batched step calls the same functions, on whole columns of the batch where a function
  has no branch (the draws, the CW step), else trial by trial (`proxops.models.batch`).

IEEE arithmetic in the same order gives the same bits either way; only the C library's ``pow`` and
``exp`` (the reactive controller) may differ from numpy's vectorised ones in the last bit.
"""

from __future__ import annotations

import importlib
from pathlib import Path

MODULES = ("draws", "cw", "orbits", "decisions", "sensors", "estimators", "thrusters", "imu", "batch")
"""The modules of per-trial functions (`register` compiles every function they list in ``KERNELS``)."""


def sources() -> list[Path]:
    """The files the compiled kernels are made from (a build or a cache of them is stale when one changes)."""
    here = Path(__file__).parent
    return [here / f"{name}.py" for name in MODULES]


_registered = False


def register(numba) -> None:
    """Make every listed function callable from numba-compiled code (inlined where called, unless its module's
    ``INLINE`` says "never": then LLVM decides); the functions themselves stay plain Python. Called once, by `proxops._nb`, before any kernel compiles."""
    global _registered
    if _registered:
        return
    from numba.extending import register_jitable

    for name in MODULES:
        module = importlib.import_module(f"{__name__}.{name}")
        inline = getattr(module, "INLINE", "always")
        for fn in module.KERNELS:
            register_jitable(inline=inline)(getattr(module, fn))
    _registered = True
