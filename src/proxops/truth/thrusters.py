"""Thruster models: impulsive velocity changes with the paper's and physical limits.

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

from proxops._jit import select
from proxops._rows import l1
from proxops.rng import Stream
from proxops.units import IN_M


def _per_trial(*settings) -> bool:
    """True where a setting holds per-trial values ((n, 1) columns, `proxops.params`): the numpy path takes those."""
    return any(np.ndim(x) for x in settings)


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

    def actuate(self, v_lvlh_mps, v_known_lvlh_mps, v_des_lvlh_mps, fire, stream: Stream, step):
        """The paper's semantics: the desired velocity is compared with the TRUE velocity."""
        u = stream.symmetric(step, 6)
        v_new = np.where(fire[:, None], _paper_thruster(self, v_lvlh_mps, v_des_lvlh_mps, u), v_lvlh_mps)
        return v_new, v_new - v_lvlh_mps

    def apply(self, v_lvlh_mps: np.ndarray, v_des_lvlh_mps: np.ndarray, u: np.ndarray) -> np.ndarray:
        """New velocity (n_trials, 3) of trials that fire, given the step's six U(-1, 1) draws per trial."""
        return _paper_thruster(self, v_lvlh_mps, v_des_lvlh_mps, u)

    def apply_numpy(self, v_lvlh_mps: np.ndarray, v_des_lvlh_mps: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The plain numpy path of `apply`, given the step's six U(-1, 1) draws per trial."""
        v_des = v_des_lvlh_mps
        norm = l1(v_des)[:, None]
        scale = np.where(norm > self.max_speed_l1_mps, self.max_speed_l1_mps / np.where(norm > 0, norm, 1.0), 1.0)
        v_des = v_des * scale
        gain = 1.0 + self.rel_error * u[:, :3]
        m = self.min_speed_mps
        change = v_des - v_lvlh_mps
        small_change = np.abs(change) < m
        pulse = small_change & (np.abs(change) >= 0.5 * m)
        v_new = np.where(small_change, v_lvlh_mps, v_des * gain)
        v_new = np.where(pulse, v_lvlh_mps + np.sign(change) * m * gain, v_new)
        return np.where(np.abs(v_des) < m, self.abs_error_mps * u[:, 3:], v_new)


def _make_paper_thruster_numba():
    import numba

    @numba.njit(cache=True, nogil=True)
    def kernel(v, v_des, u, m, rel, abs_err, vmax, out):  # pragma: no cover - compiled
        # the numpy path's arithmetic in the same order, so both give identical bits
        for i in range(v.shape[0]):
            norm = abs(v_des[i, 0]) + abs(v_des[i, 1]) + abs(v_des[i, 2])
            scale = vmax / norm if norm > vmax else 1.0
            for a in range(3):
                d = v_des[i, a] * scale
                gain = 1.0 + rel * u[i, a]
                change = d - v[i, a]
                if abs(d) < m:
                    out[i, a] = abs_err * u[i, 3 + a]
                elif abs(change) < m:
                    if abs(change) >= 0.5 * m:
                        out[i, a] = v[i, a] + (np.sign(change) * m) * gain
                    else:
                        out[i, a] = v[i, a]
                else:
                    out[i, a] = d * gain

    def apply(th, v, v_des, u):
        if _per_trial(th.min_speed_mps, th.rel_error, th.abs_error_mps, th.max_speed_l1_mps):
            return th.apply_numpy(v, v_des, u)
        out = np.empty_like(v)
        kernel(np.ascontiguousarray(v), np.ascontiguousarray(v_des), u, th.min_speed_mps, th.rel_error,
               th.abs_error_mps, th.max_speed_l1_mps, out)
        return out

    return apply


_paper_thruster = select(PaperThruster.apply_numpy, _make_paper_thruster_numba)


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

    def actuate(self, v_lvlh_mps, v_known_lvlh_mps, v_des_lvlh_mps, fire, stream: Stream, step):
        """The commanded change is the desired velocity minus the velocity navigation knows."""
        dv_cmd = v_des_lvlh_mps - v_known_lvlh_mps
        if not fire.all():
            dv_cmd = np.where(fire[:, None], dv_cmd, 0.0)
        dv = self.apply(dv_cmd, stream.symmetric(step, 6))
        return v_lvlh_mps + dv, dv

    def apply(self, dv_cmd_lvlh_mps: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Delivered velocity change (n_trials, 3) for the commanded change, given six U(-1, 1) draws per trial."""
        return _physical_thruster(self, dv_cmd_lvlh_mps, u)

    def apply_numpy(self, dv_cmd_lvlh_mps: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The plain numpy path of `apply`."""
        fire = np.abs(dv_cmd_lvlh_mps) >= self.min_impulse_mps
        dv = np.clip(dv_cmd_lvlh_mps, -self.max_dv_per_burn_mps, self.max_dv_per_burn_mps)
        dv = dv * (1.0 + self.rel_error * u[:, :3]) + self.abs_error_mps * u[:, 3:]
        return np.where(fire, dv, 0.0)


def _make_physical_thruster_numba():
    import numba

    @numba.njit(cache=True, nogil=True)
    def kernel(dv_cmd, u, m, rel, abs_err, vmax, out):  # pragma: no cover - compiled
        # the numpy path's arithmetic in the same order, so both give identical bits
        for i in range(dv_cmd.shape[0]):
            for a in range(3):
                c = dv_cmd[i, a]
                if abs(c) >= m:
                    d = min(max(c, -vmax), vmax)
                    out[i, a] = d * (1.0 + rel * u[i, a]) + abs_err * u[i, 3 + a]
                else:
                    out[i, a] = 0.0

    def apply(th, dv_cmd, u):
        if _per_trial(th.min_impulse_mps, th.rel_error, th.abs_error_mps, th.max_dv_per_burn_mps):
            return th.apply_numpy(dv_cmd, u)
        out = np.empty_like(dv_cmd)
        kernel(np.ascontiguousarray(dv_cmd), u, th.min_impulse_mps, th.rel_error, th.abs_error_mps, th.max_dv_per_burn_mps, out)
        return out

    return apply


_physical_thruster = select(PhysicalThruster.apply_numpy, _make_physical_thruster_numba)

Thruster = PaperThruster | PhysicalThruster
