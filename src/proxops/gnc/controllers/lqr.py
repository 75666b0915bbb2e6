"""Discrete LQR tracking of the approach corridor on the CW model, with integral action.

Every control period ``T`` the controller fires one impulse ``u`` (a velocity
change) and coasts, so the error state ``e = [r - r_ref, v - v_ref]`` follows the
discrete CW model ``e_{k+1} = A e_k + B u_k`` with ``A = Phi(T)`` and
``B = Phi(T)[:, 3:]`` (the impulse at the start of the period; `proxops.cw.stm`),
augmented with the integrated position error ``z_{k+1} = z_k + T e_r``. The gain
``K = (R + B' P B)^-1 B' P A`` comes from the discrete algebraic Riccati equation
(`scipy.linalg.solve_discrete_are`) with Bryson-rule weights ``Q = diag(1/r_max^2,
1/v_max^2, 1/z_max^2)``, ``R = 1/dv_max^2``, once per controller (standard discrete
LQR with integral action, e.g. Franklin, Powell & Workman, *Digital Control of
Dynamic Systems*, 3rd ed., ch. 9).

The reference is the corridor along the docking axis (`glideslope.Corridor`):
``r_ref`` is the point of the axis nearest the estimate (so the lateral offset is
the position error), and ``v_ref`` closes on the port along the axis at
``clip(gain * range, min_speed, max_speed)``, scaled down to zero while the lateral
offset is outside the corridor (between one and two half-widths), so a trial first
regains the corridor and then closes. The impulse is
``u = u_ff - K [sat(e_r), e_v, z]``: ``u_ff = -T a_CW(r_ref, v_ref)`` cancels the CW
acceleration of the straight reference, ``sat`` clips the lateral offset fed back to
a length (bounding the speed of a large correction), and ``z`` integrates only near
the axis (no wind-up); the integral removes the steady offset a bias in the
dead-reckoned velocity would leave. The thrusters turn ``v_des = v_known + u`` into
the burn.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from proxops._rows import l2, rowmap
from proxops.cw import cw_rhs, stm
from proxops.gnc.controllers import ControllerContext, register
from proxops.gnc.controllers.glideslope import Corridor, safe_position
from proxops.gnc.records import Command
from proxops.units import IN_M


@dataclass(frozen=True)
class LQRParams:
    """Control period, Bryson-rule weights and the corridor's reference speed."""

    period_s: float = 1.0
    """Time between impulses (the discrete model's step), s."""
    max_position_error_m: float = 0.1
    """Bryson weight of each position error axis: Q = 1 / this^2, m."""
    max_velocity_error_mps: float = 0.005
    """Bryson weight of each velocity error axis, m/s."""
    max_integral_error_ms: float = 1.0
    """Bryson weight of each integrated position error axis, m s."""
    error_limit_m: float = 0.25
    """The lateral offset fed back is clipped to this length, which bounds the speed of a large correction, m."""
    integral_zone_m: float = 0.1
    """The position error is integrated only while the lateral offset is within this, m (no wind-up on the way in)."""
    max_dv_mps: float = 0.002
    """Bryson weight of each impulse axis: R = 1 / this^2, m/s."""
    approach_gain_per_s: float = 0.01
    """Reference closing speed per metre of range along the axis, 1/s."""
    min_speed_mps: float = 0.01
    """Reference closing speed at the port, m/s (within the 3 cm/s contact limit)."""
    max_speed_mps: float = 1.0 * IN_M
    """Reference closing speed far out, m/s."""
    corridor_deg: float = 20.0
    """Half-angle of the corridor about the docking axis, seen from the port, deg."""
    corridor_min_halfwidth_m: float = 0.005
    """The corridor's half-width at the port, m."""

    def __post_init__(self):
        for name in ("period_s", "max_position_error_m", "max_velocity_error_mps", "max_integral_error_ms", "error_limit_m", "integral_zone_m",
                     "max_dv_mps", "approach_gain_per_s",
                     "min_speed_mps", "corridor_min_halfwidth_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if not self.min_speed_mps <= self.max_speed_mps:
            raise ValueError(f"need min_speed_mps <= max_speed_mps, got {self.min_speed_mps} > {self.max_speed_mps}")
        if not 0 < self.corridor_deg < 90:
            raise ValueError(f"corridor_deg must lie in (0, 90), got {self.corridor_deg}")


def lqr_gain(n_radps: float, period_s: float, params: LQRParams) -> np.ndarray:
    """The (3, 9) discrete LQR gain of the impulsive CW model over one period, with integral action.

    State ``[e_r, e_v, z]`` with ``z_{k+1} = z_k + T e_r`` (the integrated position error, m s),
    so a constant disturbance (the CW drift of a straight reference, a bias in the velocity
    navigation dead-reckons) leaves no steady offset; ``u = -K [e_r, e_v, z]``.
    """
    import scipy.linalg  # only when a controller is built: importing proxops stays light

    phi = stm(n_radps, period_s)
    a = np.zeros((9, 9))
    a[:6, :6] = phi
    a[6:, :3] = period_s * np.eye(3)
    a[6:, 6:] = np.eye(3)
    b = np.zeros((9, 3))
    b[:6] = phi[:, 3:]
    q = np.diag([1.0 / params.max_position_error_m**2] * 3 + [1.0 / params.max_velocity_error_mps**2] * 3
                + [1.0 / params.max_integral_error_ms**2] * 3)
    r = np.eye(3) / params.max_dv_mps**2
    p = scipy.linalg.solve_discrete_are(a, b, q, r)
    return np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)


TRACKING, CLOSING, REGAIN = 0, 1, 2
MODE_NAMES = ("tracking", "final closing", "regaining corridor")
"""Recorded modes: closing at the reference speed, closing at the minimum speed near the port,
or held along the axis while the lateral offset is outside the corridor."""


@dataclass(frozen=True)
class LQR:
    ctx: ControllerContext
    params: LQRParams
    name: str = "lqr"
    mode_names: tuple[str, ...] = MODE_NAMES

    @cached_property
    def period_steps(self) -> int:
        return max(1, round(self.params.period_s / self.ctx.dt_s))

    @cached_property
    def gain_t(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The gain's position, velocity and integral blocks, transposed for `rowmap` (3, 3) each."""
        k = lqr_gain(self.ctx.n_radps, self.period_steps * self.ctx.dt_s, self.params)
        return tuple(np.ascontiguousarray(k[:, i:i + 3].T) for i in (0, 3, 6))

    def init_memory(self, n_trials):
        return {"integral_ms": np.zeros((n_trials, 3))}

    def reference(self, r_lvlh_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position error (n, 3), reference velocity (n, 3) and mode (n,) for position estimates (n, 3)."""
        p, cor = self.params, Corridor.from_context(self.ctx)
        rho, lat = cor.split(r_lvlh_m)
        speed = np.clip(p.approach_gain_per_s * np.abs(rho), p.min_speed_mps, p.max_speed_mps)
        halfwidth = np.maximum(p.corridor_min_halfwidth_m, np.abs(rho) * np.tan(np.radians(p.corridor_deg)))
        inside = np.clip(2.0 - l2(lat) / halfwidth, 0.0, 1.0)  # 1 inside the corridor, 0 beyond twice its half-width
        v_ref = (-np.sign(rho) * speed * inside)[:, None] * cor.axis
        mode = np.where(inside < 1.0, REGAIN, np.where(speed <= p.min_speed_mps, CLOSING, TRACKING))
        return lat, v_ref, mode.astype(np.int8)

    def command(self, nav, memory) -> Command:
        n = nav.r_lvlh_m.shape[0]
        r = safe_position(nav)
        e_r, v_ref, mode = self.reference(r)
        k_r, k_v, k_z = self.gain_t
        period_s = self.period_steps * self.ctx.dt_s
        z = memory["integral_ms"]
        # Feedforward: cancel the CW acceleration of the reference motion over the period.
        u_ff = -period_s * cw_rhs(self.ctx.n_radps, np.concatenate([r - e_r, v_ref], axis=1))[:, 3:]
        e_len = l2(e_r)
        e_fb = e_r * (self.params.error_limit_m / np.maximum(e_len, self.params.error_limit_m))[:, None]
        u = u_ff - (rowmap(e_fb, k_r) + rowmap(nav.v_lvlh_mps - v_ref, k_v) + rowmap(z, k_z))  # u_ff - K e, row by row
        integrate = nav.valid & (e_len < self.params.integral_zone_m)
        z = np.where(integrate[:, None], z + period_s * e_r, z)
        return Command(nav.v_lvlh_mps + u, nav.valid.copy(), np.full(n, self.period_steps, np.int64),
                       np.where(nav.valid, mode, 0).astype(np.int8), {"integral_ms": z})


@register("lqr", params=LQRParams)
def _make(ctx: ControllerContext) -> LQR:
    return LQR(ctx, ctx.params if ctx.params is not None else LQRParams())
