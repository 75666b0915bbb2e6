"""Truth propagation of the relative state: the two profiles' CW steps, and truth beyond CW (two-body, J2, an
eccentric target, drag: `OrbitPropagator`, whose per-trial model is `proxops.models.orbits`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from proxops import _jit
from proxops._rows import cw6
from proxops.cw import MU_EARTH_M3PS2, stm
from proxops.models import orbits

TRUTH_MODELS = ("cw", "two-body", "j2")
"""The truth models: the CW state transition (a circular target, no perturbation), two-body motion of both craft,
two-body plus the Earth's J2 (drag is added to either by a non-zero density)."""

ATMOSPHERES = ("constant", "exponential")
"""The density models of drag: one density everywhere, or Vallado's exponential table (`proxops.models.orbits`)."""

MAX_SUBSTEP_S = 1.0
"""The longest Runge-Kutta substep of `OrbitPropagator` (a longer time step is split into equal substeps)."""

MIN_PERIGEE_ALTITUDE_M = 100_000.0
"""The lowest perigee altitude an eccentric target may have."""


@dataclass(frozen=True)
class TruthSettings:
    """The truth model and the target's orbit (a profile's ``truth``; `proxops.params` names each field)."""

    model: str = "cw"
    """One of `TRUTH_MODELS`."""
    eccentricity: float = 0.0
    """Of the target's osculating orbit at t = 0 (it starts at perigee)."""
    inclination_deg: float = 51.6
    """Of the target's orbit (RAAN 0, argument of perigee 0: it starts at the ascending node)."""
    atmosphere: str = "constant"
    """One of `ATMOSPHERES`."""
    density_kg_per_m3: float = 0.0
    """constant: the density (0: no drag); exponential: the table's density at the target's initial altitude
    scaled to this (0: the table as it is)."""
    chaser_ballistic_m2_per_kg: float = 0.01
    """C_D A / m of the inspector (a 100 kg craft of 0.45 m^2 cross-section, C_D = 2.2)."""
    target_ballistic_m2_per_kg: float = 0.005
    """C_D A / m of the target (a large station's, of the order of the ISS's)."""


class CWPropagator:
    """One fixed-dt CW step for a batch of trials.

    ``frozen_velocity=True`` is the `paper` profile: the position is mapped with
    the CW closed form (eq. 2) from the current position and velocity, but the
    velocity is not propagated (it changes only at burns). ``False`` is the
    `physical` profile's full state transition.
    """

    kind = "cw"
    """The truth model (`TRUTH_MODELS`): the compiled coasts run only this one."""

    def __init__(self, n_radps: float, dt_s: float, frozen_velocity: bool):
        self.n_radps = n_radps
        self.dt_s = dt_s
        self.frozen_velocity = frozen_velocity
        self._phi_t = stm(n_radps, dt_s).T.copy()  # (6, 6), transposed for row-vector batches

    def step(self, r_lvlh_m: np.ndarray, v_lvlh_mps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Advance (n_trials, 3) position and velocity by one dt; returns new arrays."""
        r_new, v_new = cw6(r_lvlh_m, v_lvlh_mps, self._phi_t)
        return (r_new, v_lvlh_mps) if self.frozen_velocity else (r_new, v_new)

    def init_memory(self, n: int) -> dict[str, np.ndarray]:
        """The per-trial truth state besides the relative one: none."""
        return {}

    def advance(self, r_lvlh_m: np.ndarray, v_lvlh_mps: np.ndarray, memory: dict) -> tuple[np.ndarray, np.ndarray, dict]:
        """`step`, with the (empty) truth memory passed through."""
        return (*self.step(r_lvlh_m, v_lvlh_mps), memory)

    def fused_part(self) -> tuple[int, tuple]:
        """This truth on the fused route (`proxops._fused`): the scene's step map (`proxops._records.Truth`)."""
        return orbits.CW, ()


@dataclass(frozen=True)
class OrbitPropagator:
    """Truth beyond CW for a batch: the target's inertial orbit and the inspector's LVLH offset, integrated
    together at a fixed step (`proxops.models.orbits.propagate`: two-body, J2, drag).

    The target starts at perigee of the osculating orbit of semi-major axis `a_m`, eccentricity `eccentricity`
    and inclination `inclination_deg`, RAAN 0 and argument of perigee 0. The density and the ballistic
    coefficients may be (n_trials,) arrays (per-trial values, `proxops.params`)."""

    kind: str
    """"two-body" or "j2" (`TRUTH_MODELS`)."""
    dt_s: float
    a_m: float
    eccentricity: float
    inclination_deg: float
    atmosphere: str
    density_kg_per_m3: float | np.ndarray
    chaser_ballistic_m2_per_kg: float | np.ndarray
    target_ballistic_m2_per_kg: float | np.ndarray

    @classmethod
    def build(cls, truth: TruthSettings, n_radps: float, dt_s: float) -> OrbitPropagator:
        """The propagator of a profile's truth settings, its orbit's semi-major axis from the mean motion."""
        return cls(truth.model, dt_s, (MU_EARTH_M3PS2 / n_radps**2) ** (1.0 / 3.0), truth.eccentricity,
                   truth.inclination_deg, truth.atmosphere, truth.density_kg_per_m3, truth.chaser_ballistic_m2_per_kg,
                   truth.target_ballistic_m2_per_kg)

    def initial_target(self) -> np.ndarray:
        """(6,): the target's inertial position, m, and velocity, m/s, at t = 0 (perigee)."""
        rp = self.a_m * (1.0 - self.eccentricity)
        vp = math.sqrt(orbits.MU_M3PS2 * (1.0 + self.eccentricity) / rp)
        i = math.radians(self.inclination_deg)
        return np.array([rp, 0.0, 0.0, 0.0, vp * math.cos(i), vp * math.sin(i)])

    def init_memory(self, n: int) -> dict[str, np.ndarray]:
        """The per-trial truth state besides the relative one: ``target_eci`` (n, 6), the target's inertial
        position, m, and velocity, m/s."""
        return {"target_eci": np.tile(self.initial_target(), (n, 1))}

    def density_setting(self) -> float | np.ndarray:
        """`proxops.models.orbits.Orbit.density`: the density (constant), or the factor on the table's (exponential)."""
        if self.atmosphere == "constant":
            return self.density_kg_per_m3
        table = orbits.density(self.orbit(1.0), self.a_m * (1.0 - self.eccentricity))
        d = np.asarray(self.density_kg_per_m3, np.float64)
        return np.where(d == 0.0, 1.0, d / table) if d.ndim else (1.0 if d == 0.0 else float(d) / table)

    def orbit(self, density=0.0, chaser_b=0.0, target_b=0.0) -> orbits.Orbit:
        """The per-trial record (`proxops.models.orbits.Orbit`) with the values given."""
        n_sub = max(1, math.ceil(self.dt_s / MAX_SUBSTEP_S - 1e-9))
        return orbits.Orbit(orbits.J2_EARTH if self.kind == "j2" else 0.0,
                            orbits.EXPONENTIAL if self.atmosphere == "exponential" else orbits.CONSTANT,
                            density, chaser_b, target_b, self.dt_s / n_sub, n_sub)

    def fused_part(self) -> tuple[int, tuple]:
        """This truth on the fused route (`proxops._fused`, `proxops._records.Truth`): ``orbits.propagate`` with
        `orbit`'s J2 coefficient, atmosphere code, substep and substeps, then the density setting and the two
        ballistic coefficients (per-trial columns where dispersed)."""
        m = self.orbit()
        return orbits.ORBIT, (m.j2, m.atmosphere, m.h, m.n_sub, self.density_setting(), self.chaser_ballistic_m2_per_kg,
                              self.target_ballistic_m2_per_kg)

    def advance(self, r_lvlh_m: np.ndarray, v_lvlh_mps: np.ndarray, memory: dict) -> tuple[np.ndarray, np.ndarray, dict]:
        """Advance (n_trials, 3) position and velocity and the target's state (`init_memory`) by one dt; new arrays."""
        n = r_lvlh_m.shape[0]
        m = self.orbit()
        dens, bc, bt = _jit.per_trial(n, self.density_setting(), self.chaser_ballistic_m2_per_kg,
                                      self.target_ballistic_m2_per_kg)
        target, r_new, v_new = np.empty((n, 6)), np.empty((n, 3)), np.empty((n, 3))
        _orbit_step(np.ascontiguousarray(memory["target_eci"]), np.ascontiguousarray(r_lvlh_m),
                    np.ascontiguousarray(v_lvlh_mps), m.j2, m.atmosphere, dens, bc, bt, m.h, m.n_sub, target, r_new, v_new)
        return r_new, v_new, {"target_eci": target}


def propagator(truth: TruthSettings, n_radps: float, dt_s: float, frozen_velocity: bool) -> CWPropagator | OrbitPropagator:
    """The truth propagator of a profile's settings."""
    if truth.model == "cw":
        return CWPropagator(n_radps, dt_s, frozen_velocity)
    return OrbitPropagator.build(truth, n_radps, dt_s)


_orbit_step = _jit.loop("orbit_step")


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
