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

from proxops._jit import loop
from proxops.cw import stm
from proxops.gnc.controllers import ControllerContext, PerTrial, per_trial, register
from proxops.gnc.controllers.glideslope import Corridor
from proxops.gnc.records import Command
from proxops.models import controllers
from proxops.models.controllers import REGAIN, TRACKING  # noqa: F401 - the modes, public here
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


CLOSING = controllers.FINAL_CLOSING
MODE_NAMES = ("tracking", "final closing", "regaining corridor")
"""Recorded modes: closing at the reference speed, closing at the minimum speed near the port,
or held along the axis while the lateral offset is outside the corridor."""


@dataclass(frozen=True)
class LQR(PerTrial):
    ctx: ControllerContext
    params: LQRParams
    name: str = "lqr"
    mode_names: tuple[str, ...] = MODE_NAMES

    @cached_property
    def period_steps(self) -> int:
        return max(1, round(self.params.period_s / self.ctx.dt_s))

    @cached_property
    def gain_t(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The gain's position, velocity and integral blocks, transposed (3, 3) each: ``u_c = sum_j e_j k[j, c]``."""
        k = lqr_gain(self.ctx.n_radps, self.period_steps * self.ctx.dt_s, self.params)
        return tuple(np.ascontiguousarray(k[:, i:i + 3].T) for i in (0, 3, 6))

    def init_memory(self, n_trials):
        return {"integral_ms": np.zeros((n_trials, 3))}

    @cached_property
    def settings(self) -> controllers.LQRSettings:
        """The per-trial law's settings (`proxops.models.controllers.lqr_command`)."""
        return controllers.lqr_settings(self.params, self.ctx, Corridor.from_context(self.ctx).axis, self.period_steps,
                                        self.gain_t)

    def fused_part(self) -> tuple:
        """This controller on the fused route (`proxops._fused`): its kind, its packed settings and the memory
        it keeps, by name."""
        return controllers.LQR, self.packed, ("integral_ms",)

    def command(self, nav, memory) -> Command:
        z = np.array(memory["integral_ms"], np.float64)  # a copy, updated in place
        out = per_trial(_loop, self.packed, nav, z)
        return Command(out.v_des_lvlh_mps, out.fire, out.hold_steps, out.mode, {"integral_ms": z})


_loop = loop("lqr")
"""`proxops.models.controllers.lqr_command` of every trial."""


@register("lqr", params=LQRParams)
def _make(ctx: ControllerContext) -> LQR:
    return LQR(ctx, ctx.params if ctx.params is not None else LQRParams())
