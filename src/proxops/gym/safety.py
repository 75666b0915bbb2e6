"""Safety signals of the docking task: the distance-dependent speed limit and a run-time-assurance filter.

The speed limit is the one the docking literature puts on an approach (e.g. the
AFRL safe-autonomy docking benchmarks): the relative speed may not exceed

    v_max(d) = v0 + k n d

where d is the distance to the docking port, n the target's mean motion and
`v0`, `k` its two constants. The run-time assurance (`SimplexRTA`) is a simplex
architecture on the desired velocity a policy commands: a monitor checks the
command against the speed limit and against the keep-out sphere around the
target, and where the command fails, a backup controller's command is flown
instead. Both act on what navigation knows (the estimate), never on the truth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from proxops._rows import l2


@dataclass(frozen=True)
class SpeedLimit:
    """The speed limit ``v0 + k n d`` (m/s) at a distance `d` (m) from the docking port.

    Attributes
    ----------
    v0_mps : float
        The limit at the port, m/s.
    k : float
        How fast the limit grows with distance, in units of the mean motion.
    n_radps : float
        The target's mean motion, rad/s.
    """

    v0_mps: float
    k: float
    n_radps: float

    def __call__(self, d_m) -> np.ndarray:
        """The limit, m/s, at distance(s) `d_m` from the port."""
        return self.v0_mps + self.k * self.n_radps * np.asarray(d_m, dtype=np.float64)


def _first_hit(r: np.ndarray, v: np.ndarray, centre: np.ndarray, radius: float, horizon_s: float) -> np.ndarray:
    """Earliest time in [0, horizon_s] at which ``r + v t`` lies within `radius` of `centre` (inf where never)."""
    p = r - centre
    a = np.einsum("ij,ij->i", v, v)
    b = np.einsum("ij,ij->i", p, v)
    c = np.einsum("ij,ij->i", p, p) - radius * radius
    disc = b * b - a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-b - np.sqrt(np.maximum(disc, 0.0))) / a
    t = np.where(c <= 0.0, 0.0, t)  # already inside
    hit = (c <= 0.0) | ((disc >= 0.0) & (a > 0.0) & (t >= 0.0) & (t <= horizon_s))
    return np.where(hit, t, np.inf)


@dataclass(frozen=True)
class SimplexRTA:
    """Run-time assurance on a desired velocity: a monitor, and a backup controller that takes over.

    The monitor accepts a desired velocity `v` at the estimated position `r` when

    - its speed is within the speed limit at the estimated distance to the port, and
    - the straight path ``r + v t`` over the next `horizon_s` does not enter the keep-out sphere
      (radius `keepout_radius_m` about the CW origin) before it reaches the capture sphere
      (radius `capture_radius_m` about the port).

    Where it fails, the backup controller commands the policy's velocity with its component into
    the keep-out sphere removed (a path tangent to the sphere moves away from it) and scaled down
    to the speed limit: the safe velocity nearest the policy's direction.

    Attributes
    ----------
    limit : SpeedLimit
        The speed limit enforced.
    port_lvlh_m : (3,) tuple
        The docking port, m.
    keepout_radius_m : float or None
        The keep-out sphere's radius about the CW origin, m (None: no keep-out check).
    capture_radius_m : float
        The capture sphere's radius about the port, m.
    horizon_s : float
        How far ahead the keep-out monitor looks, s (the task's decision interval).
    """

    limit: SpeedLimit
    port_lvlh_m: tuple[float, float, float]
    keepout_radius_m: float | None
    capture_radius_m: float
    horizon_s: float

    def filter(self, r_lvlh_m: np.ndarray, v_des_lvlh_mps: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The velocity to fly (n, 3) and where the backup took over: (v, speed_override (n,), keepout_override (n,)).

        Parameters
        ----------
        r_lvlh_m : (n, 3)
            Estimated positions, m (rows with NaN, before a first fix, are left to the policy).
        v_des_lvlh_mps : (n, 3)
            The policy's desired velocities, m/s.
        """
        r = np.asarray(r_lvlh_m, dtype=np.float64)
        v = np.array(v_des_lvlh_mps, dtype=np.float64)
        known = np.isfinite(r).all(axis=1)
        r = np.where(known[:, None], r, 1e9)
        port = np.asarray(self.port_lvlh_m, dtype=np.float64)
        keepout = np.zeros(len(v), bool)
        if self.keepout_radius_m is not None:
            t_in = _first_hit(r, v, np.zeros(3), self.keepout_radius_m, self.horizon_s)
            t_cap = _first_hit(r, v, port, self.capture_radius_m, self.horizon_s)
            keepout = known & np.isfinite(t_in) & ~(t_cap <= t_in)
            if keepout.any():
                u = r[keepout] / np.maximum(l2(r[keepout]), 1e-12)[:, None]
                inward = np.minimum(np.einsum("ij,ij->i", v[keepout], u), 0.0)
                v[keepout] = v[keepout] - inward[:, None] * u
        vmax = self.limit(l2(r - port))
        speed = l2(v)
        fast = known & (speed > vmax)
        if fast.any():
            v[fast] *= (vmax[fast] / speed[fast])[:, None]
        return v, fast, keepout
