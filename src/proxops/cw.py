"""The Clohessy-Wiltshire (Hill) model of relative motion: pure batched functions.

Frame: LVLH/Hill with x radial (away from Earth), y along-track, z cross-track,
as in the paper's eq. (1) (whose first line has a typo; the correct form is
``x'' = 3 n^2 x + 2 n y'``). State ``[x, y, z, vx, vy, vz]`` in metres and m/s.

This is model knowledge, shared by the truth side (which propagates with it)
and the GNC side (which plans with it); it imports nothing from either.
"""

from __future__ import annotations

import numpy as np

from proxops._jit import loop

MU_EARTH_M3PS2 = 3.986004418e14
"""Earth's standard gravitational parameter (m^3/s^2)."""


def mean_motion(a_m: float, mu_m3ps2: float = MU_EARTH_M3PS2) -> float:
    """Mean motion n = sqrt(mu / a^3) of the target's circular orbit (paper eq. 3), rad/s."""
    if not a_m > 0:
        raise ValueError(f"semi-major axis must be positive, got {a_m}")
    return float(np.sqrt(mu_m3ps2 / a_m**3))


def stm(n_radps: float, t_s) -> np.ndarray:
    """CW state transition matrix Phi(t), exact for any t (paper eq. 2 with its velocity rows).

    Parameters
    ----------
    n_radps : float
        Mean motion.
    t_s : float or array of shape (...)
        Elapsed time(s).

    Returns
    -------
    (..., 6, 6) array such that ``x(t) = Phi(t) @ x(0)``.
    """
    t = np.asarray(t_s, dtype=np.float64)
    nt = n_radps * t
    s, c = np.sin(nt), np.cos(nt)
    n = n_radps
    phi = np.zeros(t.shape + (6, 6))
    # position rows
    phi[..., 0, 0] = 4.0 - 3.0 * c
    phi[..., 0, 3] = s / n
    phi[..., 0, 4] = 2.0 / n * (1.0 - c)
    phi[..., 1, 0] = 6.0 * (s - nt)
    phi[..., 1, 1] = 1.0
    phi[..., 1, 3] = -2.0 / n * (1.0 - c)
    phi[..., 1, 4] = (4.0 * s - 3.0 * nt) / n
    phi[..., 2, 2] = c
    phi[..., 2, 5] = s / n
    # velocity rows (time derivatives of the position rows)
    phi[..., 3, 0] = 3.0 * n * s
    phi[..., 3, 3] = c
    phi[..., 3, 4] = 2.0 * s
    phi[..., 4, 0] = -6.0 * n * (1.0 - c)
    phi[..., 4, 3] = -2.0 * s
    phi[..., 4, 4] = 4.0 * c - 3.0
    phi[..., 5, 2] = -n * s
    phi[..., 5, 5] = c
    return phi


def cw_rhs(n_radps: float, state: np.ndarray) -> np.ndarray:
    """Time derivative of CW states, shape (..., 6) -> (..., 6) (paper eq. 1, corrected)."""
    x, vx, vy, z = state[..., 0], state[..., 3], state[..., 4], state[..., 2]
    out = np.empty_like(state)
    out[..., :3] = state[..., 3:]
    out[..., 3] = 3.0 * n_radps**2 * x + 2.0 * n_radps * vy
    out[..., 4] = -2.0 * n_radps * vx
    out[..., 5] = -(n_radps**2) * z
    return out


def targeting_velocity(n_radps: float, t_s, r0_m: np.ndarray, r_target_m: np.ndarray) -> np.ndarray:
    """Velocity that carries a CW coast from r0 to r_target in time t (the first impulse
    of the two-impulse transfer).

    Solves ``Phi_rr(t) r0 + Phi_rv(t) v0 = r_target`` for v0 in closed form: the
    in-plane 2x2 block by Cramer's rule, the cross-track axis alone
    (`proxops.models.controllers.targeting`, trial by trial), so a trial's result
    does not depend on the batch it is in.

    Parameters
    ----------
    n_radps : float
        Mean motion, rad/s.
    t_s : float or (n_trials,) array
        Transfer time(s), s, > 0 (and not a multiple of half an orbit, where the
        cross-track transfer is singular).
    r0_m, r_target_m : (n_trials, 3) arrays, m (r_target may also be (3,)).

    Returns
    -------
    (n_trials, 3) array, m/s.
    """
    r0 = np.asarray(r0_m, dtype=np.float64)
    if r0.ndim != 2 or r0.shape[1] != 3:
        raise ValueError(f"r0_m must have shape (n_trials, 3), got {r0.shape}")
    target = np.broadcast_to(np.asarray(r_target_m, dtype=np.float64), r0.shape)
    t = np.broadcast_to(np.asarray(t_s, dtype=np.float64), r0.shape[:1])
    out = np.empty(r0.shape)
    _targeting(float(n_radps), np.ascontiguousarray(t), np.ascontiguousarray(r0), np.ascontiguousarray(target), out)
    return out


_targeting = loop("cw_targeting")
"""`proxops.models.controllers.targeting` of every trial (`proxops.models.batch.cw_targeting`)."""


def coast_bounds(phi_t: np.ndarray, frozen: bool, longest: int) -> np.ndarray:
    """How far a coast of 1..`longest` steps can move a state: what `proxops._nb.quiet` needs to clear a coast.

    Returns a (longest + 1, 4) array whose row j holds the largest Frobenius norms, over 1..j steps of the
    step map `phi_t` (a row state ``[r_m, v_mps]`` advances as ``state @ phi_t``), of its position-from-position
    block less the identity, position-from-velocity, velocity-from-position and velocity-from-velocity less the
    identity. So over any k <= j steps ``|r_k - r_0| <= b[j, 0] |r_0| + b[j, 1] |v_0|`` and
    ``|v_k - v_0| <= b[j, 2] |r_0| + b[j, 3] |v_0|``. With `frozen` (the paper's velocity held between burns)
    a step keeps the velocity, and the last two columns are 0.
    """
    step_map = np.array(phi_t, float)
    if frozen:
        step_map[:3, 3:], step_map[3:, 3:] = 0.0, np.eye(3)
    m, eye3 = np.eye(6), np.eye(3)
    norms = np.zeros((longest + 1, 4))
    for j in range(1, longest + 1):
        m = m @ step_map
        norms[j] = (np.linalg.norm(m[:3, :3] - eye3), np.linalg.norm(m[3:, :3]), np.linalg.norm(m[:3, 3:]),
                    np.linalg.norm(m[3:, 3:] - eye3))
    return np.maximum.accumulate(norms, axis=0)
