"""The records the compiled routes take (`proxops._nb.coast`, `proxops._nb.fused`): named groups of a batch's
arrays and settings, so that a kernel has a few arguments with names instead of dozens of positional ones.

Each is a namedtuple; numba compiles a kernel for the types of its fields, and the ahead-of-time build keys its
exports on them (`proxops._aot.arg_key`).
"""

from collections import namedtuple

Trials = namedtuple("Trials", ("r v x nv prior started blind p_m2 k next_due mode fuel1 fuel2 burns drops outcome "
                               "collision closest closest_step vmax n_cone imu_scale imu_bias k_sensor k_thruster k_imu "
                               "cmem safety"))
"""Every trial's state as a fused trial advances it in place: truth, navigation, counters, diagnostics, the IMU's
per-trial errors, the random streams' keys, the controller's memory (`cmem`, float columns) and passive safety's
record (`safety`, `proxops.sim.State.passive_safety`)."""

Coasting = namedtuple("Coasting", ("r v x nv prior started blind k next_due outcome collision closest closest_step vmax "
                                   "n_cone"))
"""What a coast reads and advances in place: truth, navigation's mean, the step and when the controller is due,
the outcome and the running diagnostics."""

Check = namedtuple("Check", "on fix_dr fix_age v_err v_err_p q_dt")
"""Navigation's velocity check in a coast (`on`: there is one): its last fixes, their ages, the velocity error
and its variance (advanced in place), and the variance's growth per step."""

Scene = namedtuple("Scene", "p q port axis values flags drift")
"""The truth's and navigation's step maps, the port and docking axis, the decisions' limits
(`proxops.models.decisions.limits`) and the CW map over passive safety's prediction step (`drift`). (The coasts' bounds, which may be None, go beside it: numba prunes a
branch on None only for an argument.)"""

Controller = namedtuple("Controller", "kind values")
"""A controller's kind (`proxops.models.controllers`) and its settings, padded to one length for every kind."""

Recording = namedtuple("Recording", "slot buf rows")
"""Each trial's row in `buf` (-1: not recorded), the telemetry buffer and the rows written."""

Truth = namedtuple("Truth", "kind j2 atmosphere h n_sub target table")
"""The truth model a fused trial propagates: `kind` (`proxops.models.orbits.CW`: the scene's step map; `ORBIT`:
`orbits.propagate` with the J2 coefficient `j2`, the `atmosphere` code and `n_sub` substeps of `h` s), every
trial's target state `target` (n, 6; advanced in place; (0, 6) under CW) and the per-trial settings `table`
((1 or n, 3): the density setting and the inspector's and the target's ballistic coefficients)."""
