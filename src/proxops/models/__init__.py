"""Every built-in model of one time step, written once, as functions of one trial's values.

A model here is a plain Python function of one trial's floats and integers (and small read-only
arrays shared by every trial, such as a step map): the counter-based draws (`draws`), the CW
propagation of truth and of navigation's estimate (`cw`), truth beyond CW (`orbits`: two-body, J2
and drag), the step's decisions (`decisions`:
divergence, the running diagnostics, capture, collision and the time limit), the laser sensor
(`sensors`), the per-axis estimators (`estimators`), the CW Kalman filter (`kalman`), navigation's
velocity check (`navigation`), the thrusters (`thrusters`), the IMU (`imu`) and the six built-in
controllers with the CW targeting they plan with (`controllers`). Nothing in them loops over trials,
allocates, or knows which route calls it.

Every route is composed from these same functions:

- compiled (`proxops._nb`): numba compiles each function inlined into the kernels that call it:
  the batched step's per-trial loops, whole coasts, whole fused trials, and the ahead-of-time build
  of those (`proxops compile`);
- plain Python, where numba does not run (``PROXOPS_NUMBA=0``, or a small batch before numba
  loads): the batched step calls the same functions, on whole columns of the batch where a function
  has no branch (the draws, the CW step), else trial by trial (`proxops.models.batch`).

IEEE arithmetic in the same order gives the same bits either way. Compiled code calls the C library's
``pow``, ``exp``, ``sin`` ...; plain Python calls ``math.exp`` and ``math.log1p`` (the C library's too) and
numpy's scalar ``**``, ``sin`` and ``cos`` (the C library's on the machines we know of), never numpy's
vectorised routines over a whole column, which may differ in the last bit.
"""

from __future__ import annotations

import importlib
from pathlib import Path

MODULES = ("draws", "cw", "orbits", "decisions", "sensors", "estimators", "kalman", "navigation", "thrusters",
           "imu", "controllers", "batch")
"""The modules of per-trial functions (`register` compiles every function they list in ``KERNELS``)."""


def sources() -> list[Path]:
    """The files the compiled kernels are made from (a build or a cache of them is stale when one changes)."""
    here = Path(__file__).parent
    return [here / f"{name}.py" for name in MODULES]


_registered = False


def register(numba) -> None:
    """Make every listed function callable from numba-compiled code, inlined where called (numba's IR inlining),
    but for a module's ``OUTLINED`` functions (loops over small arrays, which numba's inliner mis-scopes) and every
    function of a module whose ``INLINE`` is "never" (a large kernel numba's inlining would take minutes to compile):
    those LLVM inlines where it pays. The functions themselves stay plain Python. Called once, by `proxops._nb`,
    before any kernel compiles."""
    global _registered
    if _registered:
        return
    from numba.extending import register_jitable

    for name in MODULES:
        module = importlib.import_module(f"{__name__}.{name}")
        outlined = getattr(module, "OUTLINED", ())
        inline = getattr(module, "INLINE", "always")
        for fn in module.KERNELS:
            if fn in outlined or inline == "never":
                register_jitable(getattr(module, fn))
            else:
                register_jitable(inline=inline)(getattr(module, fn))
    _registered = True
