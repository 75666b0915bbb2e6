"""Truth propagation of the relative state: the two profiles' CW steps and full two-body motion."""

from __future__ import annotations

import numpy as np

from proxops._rows import cw6
from proxops.cw import MU_EARTH_M3PS2, stm


class CWPropagator:
    """One fixed-dt CW step for a batch of trials.

    ``frozen_velocity=True`` is the `paper` profile: the position is mapped with
    the CW closed form (eq. 2) from the current position and velocity, but the
    velocity is not propagated (it changes only at burns). ``False`` is the
    `physical` profile's full state transition.
    """

    def __init__(self, n_radps: float, dt_s: float, frozen_velocity: bool):
        self.n_radps = n_radps
        self.dt_s = dt_s
        self.frozen_velocity = frozen_velocity
        self._phi_t = stm(n_radps, dt_s).T.copy()  # (6, 6), transposed for row-vector batches

    def step(self, r_lvlh_m: np.ndarray, v_lvlh_mps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Advance (n_trials, 3) position and velocity by one dt; returns new arrays."""
        r_new, v_new = cw6(r_lvlh_m, v_lvlh_mps, self._phi_t)
        return (r_new, v_lvlh_mps) if self.frozen_velocity else (r_new, v_new)


def two_body_relative(
    state0_lvlh: np.ndarray, t_s: float, a_m: float, mu_m3ps2: float = MU_EARTH_M3PS2, rtol: float = 1e-12
) -> np.ndarray:
    """Relative state after time t under full (nonlinear) two-body motion of both craft.

    The target is on a circular orbit of radius `a_m`; the chaser starts at the
    given LVLH offset. Both are integrated in the inertial frame (scipy DOP853)
    and the chaser's state is expressed back in the target's rotating LVLH frame.
    This is the reference the CW model's own error is measured against.

    Parameters
    ----------
    state0_lvlh : (6,) array, metres and m/s.

    Returns
    -------
    (6,) array in LVLH.
    """
    from scipy.integrate import solve_ivp  # imported here: half a second of start-up that a run does not need

    n = np.sqrt(mu_m3ps2 / a_m**3)
    x0 = np.asarray(state0_lvlh, dtype=np.float64)
    # Target at (a, 0, 0) moving along +y inertial at t = 0; LVLH axes coincide with inertial then.
    omega = np.array([0.0, 0.0, n])
    r_t0 = np.array([a_m, 0.0, 0.0])
    v_t0 = np.array([0.0, n * a_m, 0.0])
    r_c0 = r_t0 + x0[:3]
    v_c0 = v_t0 + x0[3:] + np.cross(omega, x0[:3])

    def rhs(_t, y):
        r = y[:3]
        return np.concatenate([y[3:], -mu_m3ps2 * r / np.linalg.norm(r) ** 3])

    sol = solve_ivp(rhs, (0.0, t_s), np.concatenate([r_c0, v_c0]), method="DOP853", rtol=rtol, atol=1e-9)
    r_c, v_c = sol.y[:3, -1], sol.y[3:, -1]
    th = n * t_s
    r_t = a_m * np.array([np.cos(th), np.sin(th), 0.0])
    v_t = n * a_m * np.array([-np.sin(th), np.cos(th), 0.0])
    # rotation inertial -> LVLH at time t (x radial, y along-track, z normal)
    rot = np.array([[np.cos(th), np.sin(th), 0.0], [-np.sin(th), np.cos(th), 0.0], [0.0, 0.0, 1.0]])
    dr = r_c - r_t
    dv = v_c - v_t - np.cross(omega, dr)
    return np.concatenate([rot @ dr, rot @ dv])
