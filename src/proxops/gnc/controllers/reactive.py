"""The reactive architecture: five weighted behaviours combined by eq. (4) (paper section VI-B).

Each behaviour proposes a unit speed along one axis; the desired velocity is
the weight-averaged proposal ``T = sum(T_i w_i) / sum(w_i)``. Lengths in the
weights are in inches, as the paper's constants assume.

`physical` profile, near the port with the sensor blind (the camera's last
~17 cm): a blind leg instead of the behaviours (`ReactiveParams.blind_speed_mps`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from proxops._jit import select
from proxops._rows import pow_exp
from proxops.cw import targeting_velocity
from proxops.gnc.controllers import ControllerContext, register
from proxops.gnc.records import Command
from proxops.units import IN_M

BEHAVIOURS = ("move closer", "don't hit", "station keeping", "stay on orbit", "stay in plane")
BLIND_LEG = len(BEHAVIOURS)
"""Mode code of the blind leg (`ReactiveParams.blind_speed_mps`)."""


@dataclass(frozen=True)
class ReactiveParams:
    """The behaviours' weights (paper section VI-B, lengths in inches as the paper's equations take them)."""

    a: float = 39.0 / 40.0  # eq. (6) base
    """Base A of "don't hit"'s weight A^d, eq. (6) (dimensionless, in (0, 1))."""
    b: float = 10.0  # eq. (7) amplitude
    """Amplitude B of "station keeping"'s Gaussian weight, eq. (7) (dimensionless)."""
    sigma_in: float = 2.0  # eq. (7) width
    """Width sigma of that Gaussian, in."""
    unit_speed_mps: float = 1.0 * IN_M
    """The speed each behaviour proposes along its axis, m/s (the paper's 1 in/s)."""
    gaussian_as_coded: bool = False
    """Paper profile: the authors' ``exp(-d^2 / 2 * sigma^2)`` (= exp(-2 d^2) for sigma = 2)
    instead of eq. (7)'s ``exp(-d^2 / (2 sigma^2))``."""
    blind_speed_mps: float | None = 0.0015
    """Closing speed of the blind leg, m/s (None: the behaviours fly blind too, as in the paper).

    Where navigation counts its blind fixes (`NavState.blind_fixes`, the camera sensors) and a
    trial's sensor goes blind within `blind_range_m` of the port on the approach axis, the
    controller makes one burn, the CW transfer from its dead-reckoned position to the port at
    this speed along the approach axis, and then coasts (no burn) until a fix returns or its
    estimate reaches the port. Burns decided from a dead-reckoned state feed the IMU's errors of
    every blind burn into the flown path; one burn from the last corrected state does not."""
    blind_range_m: float = 0.3
    """The blind leg starts only within this estimated distance of the port along the approach axis, m."""

    def __post_init__(self):
        if not 0 < self.a < 1:
            raise ValueError(f"a (eq. 6 base) must lie in (0, 1), got {self.a}")
        for name in ("b", "sigma_in", "unit_speed_mps", "blind_range_m"):
            if not 0 < getattr(self, name) < math.inf:
                raise ValueError(f"{name} must be positive and finite, got {getattr(self, name)}")
        if self.blind_speed_mps is not None and not 0 < self.blind_speed_mps < math.inf:
            raise ValueError(f"blind_speed_mps must be positive and finite (or None), got {self.blind_speed_mps}")



PAPER_PARAMS = ReactiveParams(gaussian_as_coded=True, blind_speed_mps=None)
"""The `paper` profile's reactive weights: the Gaussian as the authors coded it; no blind leg."""

PHYSICAL_PARAMS = ReactiveParams()
"""The `physical` profile's: eq. (7) as printed, and the blind leg."""


@dataclass(frozen=True)
class Reactive:
    """Behaviours act on the approach axis (the port's dominant axis: x for R-bar,
    y for V-bar) and the two lateral axes ("stay on orbit", "stay in plane").
    The recorded mode is the dominant (largest-weight) behaviour, or "blind leg"."""

    ctx: ControllerContext
    params: ReactiveParams
    name: str = "reactive"
    mode_names: tuple[str, ...] = BEHAVIOURS + ("blind leg",)

    def init_memory(self, n_trials):
        return {}

    @cached_property
    def axes(self) -> tuple[int, int, int]:
        """(approach, first lateral, second lateral) axis indices."""
        a = int(np.argmax(np.abs(self.ctx.port_lvlh_m)))
        return (a,) + tuple(i for i in range(3) if i != a)

    def weights(self, r_lvlh_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Behaviour weights (n, 5) and each behaviour's signed unit proposal along its axis (n, 5)."""
        p = self.params
        ax, lat1, lat2 = self.axes
        d = (r_lvlh_m - np.asarray(self.ctx.port_lvlh_m)) / IN_M  # offset from the port, inches
        dx = d[:, ax]
        w = np.empty((d.shape[0], 5))
        s = np.zeros_like(w)
        w[:, 0] = np.abs(dx) + 1.0  # eq. (5) move closer
        s[:, 0] = -np.sign(dx)
        s[:, 1] = np.sign(dx)
        g = dx**2 / 2.0 * p.sigma_in**2 if p.gaussian_as_coded else dx**2 / (2.0 * p.sigma_in**2)
        power, gauss = pow_exp(p.a, np.maximum(dx, -700.0), g)  # the C library's pow and exp (proxops._rows.pow_exp)
        w[:, 1] = power  # eq. (6) don't hit (exponent capped against overflow)
        w[:, 2] = p.b * gauss  # eq. (7) station keeping: proposes zero
        for j, axis in ((3, lat1), (4, lat2)):  # eqs. (8), (9)
            e = -d[:, axis]
            w[:, j] = e**2 + np.abs(e)
            s[:, j] = np.sign(e)
        return w, s

    def command(self, nav, memory) -> Command:
        n = nav.r_lvlh_m.shape[0]
        ok = nav.valid
        all_ok = bool(ok.all())
        w, s = self.weights(nav.r_lvlh_m if all_ok else np.where(ok[:, None], nav.r_lvlh_m, 0.0))
        ax, lat1, lat2 = self.axes
        total = w[:, 0] + w[:, 1] + w[:, 2] + w[:, 3] + w[:, 4]
        v = np.zeros((n, 3))
        v[:, ax] = (w[:, 0] * s[:, 0] + w[:, 1] * s[:, 1]) / total
        v[:, lat1] = w[:, 3] * s[:, 3] / total
        v[:, lat2] = w[:, 4] * s[:, 4] / total
        mode = _dominant(w)
        out = Command(v * self.params.unit_speed_mps, ok.copy(), np.ones(n, np.int64), mode)
        out = out if all_ok else Command(out.v_des_lvlh_mps, ok, out.hold_steps, np.where(ok, mode, 0))
        blind_fixes = getattr(nav, "blind_fixes", None)
        if self.params.blind_speed_mps is None or blind_fixes is None or not (blind_fixes > 0).any():
            return out
        return self._blind_leg(nav, blind_fixes, out)

    def _blind_leg(self, nav, blind_fixes: np.ndarray, out: Command) -> Command:
        """Blind near the port: one CW transfer burn to the port at `blind_speed_mps`, then coast.

        The burn is made on a trial's first blind step within `blind_range_m` (or the first step
        its estimate enters that range while blind); later blind steps fire nothing, also once the
        estimate has passed the port plane: the estimate drifts on the IMU's errors of that burn,
        the flown coast does not, and the capture sphere is reached before the plane. A valid fix
        hands the trial back to the behaviours.
        """
        p = self.params
        ax = self.axes[0]
        port = np.asarray(self.ctx.port_lvlh_m)
        side = np.sign(port[ax])  # the approach comes from this side of the port
        r = np.nan_to_num(nav.r_lvlh_m)
        ahead_m = side * (r[:, ax] - port[ax])  # estimated distance to the port plane, m
        r_prev = r - nav.v_lvlh_mps * self.ctx.dt_s
        ahead_prev_m = side * (r_prev[:, ax] - port[ax])
        blind = (blind_fixes > 0) & nav.valid & (ahead_m <= p.blind_range_m)
        if not blind.any():
            return out
        start = blind & ((blind_fixes == 1) | (ahead_prev_m > p.blind_range_m))
        v_des = out.v_des_lvlh_mps.copy()
        if start.any():  # (an estimate already at the port plane aims 1 cm of closing ahead)
            t_s = np.maximum(ahead_m[start], 0.01) / p.blind_speed_mps
            v_des[start] = targeting_velocity(self.ctx.n_radps, t_s, r[start], port)
        fire = np.where(blind, start, out.fire)
        mode = np.where(blind, np.int8(BLIND_LEG), out.mode).astype(np.int8)
        return Command(v_des, fire, out.hold_steps, mode)


def _dominant_numpy(w: np.ndarray) -> np.ndarray:
    """Index of each row's largest weight (the first on ties; a NaN counts as the largest), as int8."""
    return np.argmax(w, axis=1).astype(np.int8)


def _make_dominant_numba():
    import numba

    @numba.njit(cache=True, nogil=True)
    def kernel(w, out):  # pragma: no cover - compiled
        for i in range(w.shape[0]):
            best, idx = w[i, 0], 0
            if best == best:  # numpy's argmax: the first NaN wins
                for j in range(1, w.shape[1]):
                    v = w[i, j]
                    if v != v:
                        idx = j
                        break
                    if v > best:
                        best, idx = v, j
            out[i] = idx

    def dominant(w):
        out = np.empty(w.shape[0], np.int8)
        kernel(np.ascontiguousarray(w), out)
        return out

    return dominant


_dominant = select(_dominant_numpy, _make_dominant_numba)
"""The dominant behaviour per row (a row-wise argmax over five columns is slow in numpy)."""


@register("reactive", params=ReactiveParams)
def _make(ctx: ControllerContext) -> Reactive:
    return Reactive(ctx, ctx.params if ctx.params is not None else PHYSICAL_PARAMS)
