"""Thruster models: impulsive velocity changes with the paper's and physical limits.

Each model is written once, per trial and axis, in `proxops.models.thrusters`.

Translation thrusters act on each LVLH axis without cross-coupling (the paper's
section V-C: perfect constant attitude). Every thruster has one interface::

    actuate(v_lvlh_mps, v_known_lvlh_mps, v_des_lvlh_mps, fire, stream, step) -> (v_new, dv)

given the true velocity, the velocity navigation believes, the commanded
desired velocity and the fire mask, it returns the new true velocity and the
delivered change (both (n_trials, 3)); trials that do not fire keep their
velocity exactly. `max_command_mps` bounds a command per axis (the Gymnasium
environment's action space).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from proxops._jit import loop, per_trial
from proxops.rng import Stream
from proxops.units import IN_M


@dataclass(frozen=True)
class PaperThruster:
    """The `paper` profile's thruster, exactly as docs/model.md states it.

    A command is a desired velocity. If its L1 norm exceeds `max_speed_l1_mps` it
    is scaled down to that norm. Per axis, with min thrust m and errors e:
    a desired component below m gives a velocity drawn from U(-e_abs, e_abs);
    otherwise a change from the current velocity below m holds the velocity,
    except that a change between m/2 and m gives one pulse of m (times
    U(1-e, 1+e)); otherwise the new velocity is desired x U(1-e, 1+e).
    """

    min_speed_mps: float = 1e-4 * IN_M
    rel_error: float = 1e-5
    abs_error_mps: float = 1e-5 * IN_M
    max_speed_l1_mps: float = 1.0 * IN_M

    @property
    def max_command_mps(self) -> float:
        return self.max_speed_l1_mps

    def fused_part(self) -> tuple[int, tuple]:
        """These thrusters on the fused route (`proxops._fused`): kind 1 and their settings."""
        return 1, (self.min_speed_mps, self.rel_error, self.abs_error_mps, self.max_speed_l1_mps)

    def actuate(self, v_lvlh_mps, v_known_lvlh_mps, v_des_lvlh_mps, fire, stream: Stream, step):
        """The paper's semantics: the desired velocity is compared with the TRUE velocity."""
        settings = (self.min_speed_mps, self.rel_error, self.abs_error_mps, self.max_speed_l1_mps)
        return _actuate(_paper, settings, v_lvlh_mps, v_known_lvlh_mps, v_des_lvlh_mps, fire, stream, step)


@dataclass(frozen=True)
class PhysicalThruster:
    """Impulsive thrusters with a minimum impulse bit, magnitude error and saturation.

    A command is a velocity change per axis. Per axis: a request below
    `min_impulse_mps` fires nothing; otherwise the delivered change is the request
    clipped to +-`max_dv_per_burn_mps` times U(1-e, 1+e), plus U(-e_abs, e_abs).
    Defaults are the paper's thruster figures in SI.
    """

    min_impulse_mps: float = 1e-4 * IN_M
    rel_error: float = 1e-5
    abs_error_mps: float = 1e-5 * IN_M
    max_dv_per_burn_mps: float = 1.0 * IN_M

    @property
    def max_command_mps(self) -> float:
        return self.max_dv_per_burn_mps

    def fused_part(self) -> tuple[int, tuple]:
        """These thrusters on the fused route (`proxops._fused`): kind 0 and their settings."""
        return 0, (self.min_impulse_mps, self.rel_error, self.abs_error_mps, self.max_dv_per_burn_mps)

    def actuate(self, v_lvlh_mps, v_known_lvlh_mps, v_des_lvlh_mps, fire, stream: Stream, step):
        """The commanded change is the desired velocity minus the velocity navigation knows."""
        settings = (self.min_impulse_mps, self.rel_error, self.abs_error_mps, self.max_dv_per_burn_mps)
        return _actuate(_physical, settings, v_lvlh_mps, v_known_lvlh_mps, v_des_lvlh_mps, fire, stream, step)


def _actuate(kernel, settings, v, v_known, v_des, fire, stream: Stream, step):
    """(new true velocity, delivered change) of a thruster's batched loop (`proxops.models.batch`), each setting
    broadcast to one value per trial; the step's six draws come from the stream's keys."""
    v_new, dv = np.empty_like(v), np.empty_like(v)
    kernel(v, v_known, v_des, fire, stream.keys, stream.steps(step, 6), *per_trial(v.shape[0], *settings), v_new, dv)
    return v_new, dv


_paper = loop("paper_thruster")
_physical = loop("physical_thruster")


Thruster = PaperThruster | PhysicalThruster


G0_MPS2 = 9.80665
"""Standard gravity, m/s^2: the specific impulse's exhaust velocity is ``isp_s * G0_MPS2``."""


def propellant_kg(dv_mps, isp_s: float, mass0_kg: float) -> np.ndarray:
    """Propellant spent for a total velocity change `dv_mps` ((n,) m/s) by a craft of initial mass `mass0_kg` with
    thrusters of specific impulse `isp_s`: Tsiolkovsky's rocket equation, ``m0 (1 - exp(-dv / (isp g0)))``, kg.

    The thrusters fire per axis, each axis's burn from its own propellant, so the velocity change the
    propellant pays for is the trial's per-axis (L1) total, `fuel_l1_mps`."""
    return -mass0_kg * np.expm1(-np.asarray(dv_mps, np.float64) / (isp_s * G0_MPS2))
