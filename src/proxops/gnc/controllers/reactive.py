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

from proxops._jit import loop
from proxops.gnc.controllers import ControllerContext, PerTrial, per_trial, register
from proxops.gnc.records import Command
from proxops.models import controllers
from proxops.units import IN_M

BEHAVIOURS = ("move closer", "don't hit", "station keeping", "stay on orbit", "stay in plane")
BLIND_LEG = controllers.BLIND_LEG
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
class Reactive(PerTrial):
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

    @cached_property
    def settings(self) -> controllers.ReactiveSettings:
        """The per-trial law's settings (`proxops.models.controllers.reactive_command`)."""
        return controllers.reactive_settings(self.params, self.ctx, self.axes, IN_M)

    def fused_part(self) -> tuple:
        """This controller on the fused route (`proxops._fused`): its kind, its packed settings and the memory
        it keeps, by name."""
        return controllers.REACTIVE, self.packed, ()

    def command(self, nav, memory) -> Command:
        """The behaviours' command; where navigation counts blind fixes (`NavState.blind_fixes`), the blind
        leg near the port: one CW transfer burn to the port at `blind_speed_mps` on a trial's first blind step
        within `blind_range_m` (or the first step its estimate enters that range while blind), then coasting,
        also once the estimate has passed the port plane (the estimate drifts on the IMU's errors of that burn,
        the flown coast does not, and the capture sphere is reached before the plane). A valid fix hands the
        trial back to the behaviours."""
        blind_fixes = getattr(nav, "blind_fixes", None)
        n = nav.r_lvlh_m.shape[0]
        blind_fixes = np.zeros(n, np.int64) if blind_fixes is None else np.ascontiguousarray(blind_fixes, np.int64)
        return per_trial(_loop, self.packed, nav, blind_fixes)


_loop = loop("reactive")
"""`proxops.models.controllers.reactive_command` of every trial."""


@register("reactive", params=ReactiveParams)
def _make(ctx: ControllerContext) -> Reactive:
    return Reactive(ctx, ctx.params if ctx.params is not None else PHYSICAL_PARAMS)
