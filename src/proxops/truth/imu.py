"""Inertial measurement of each burn: what the navigation system is told the thrusters delivered.

Navigation dead-reckons the velocity from the burns it is told about; the IMU
is how it is told. The accelerometers are read during the thrust arc only (a
coast is predicted with the CW model, not integrated from accelerometer
output), so each burn's report carries the integration errors of that arc.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from proxops._jit import loop, per_trial
from proxops.rng import Stream

_CONSTANTS_STEP = 2**40
"""The stream step whose draws fix each trial's constant IMU errors (no trial runs this many steps)."""


@dataclass(frozen=True)
class PerfectIMU:
    """Reports each burn's delta-v exactly (the `paper` profile: the authors' simulation knew it)."""

    name: str = "perfect"

    def fused_part(self) -> tuple[int, tuple]:
        """This IMU on the fused route (`proxops._fused`): kind 0 (the MEMS settings as a unit acceleration and
        no random walk)."""
        return 0, (1.0, 0.0)

    def init_memory(self, stream: Stream) -> dict[str, np.ndarray]:
        return {}

    def report(self, dv_lvlh_mps: np.ndarray, memory: dict, stream: Stream, step) -> np.ndarray:
        return dv_lvlh_mps


@dataclass(frozen=True)
class MemsIMU:
    """A small-satellite MEMS accelerometer integrating each burn over its thrust arc.

    Each burn of delivered change ``dv`` (per axis) lasts ``tau = max_axis |dv| / thrust_accel``
    and is reported as::

        dv_reported = dv * (1 + s) + b * tau + vrw * sqrt(tau) * w

    per axis, with a scale-factor error ``s ~ N(0, scale_error)`` and a bias
    ``b ~ N(0, bias_mps2)`` fixed per trial and axis (the turn-on bias of one
    mission) and fresh white noise ``w`` per burn and axis (velocity random
    walk) of unit variance, drawn uniformly on [-sqrt 3, sqrt 3] like the
    thruster's and laser's errors (a Gaussian per step would cost a cosine per
    draw, the largest item of a reactive step). A step without a burn reports nothing.

    The defaults are datasheet figures of the high-end MEMS IMUs flown on small
    satellites (the Analog Devices ADIS16495 class): velocity random walk
    0.008 m/s/sqrt(h) (1.3e-4 m/s/sqrt(s)), in-run bias stability ~3 micro-g
    (3e-5 m/s^2), scale-factor error 1000 ppm; `thrust_accel_mps2` 0.05 m/s^2 is
    a cold-gas system on a ~10 kg inspector. Tactical-grade parts (STIM300
    class, ~0.03-0.06 m/s/sqrt(h)) are a `vrw_mps_per_sqrt_s` away; the
    reactive architecture, which has no velocity feedback from position fixes,
    is the one that feels the difference.

    Attributes
    ----------
    vrw_mps_per_sqrt_s : float
        Velocity random walk, m/s/sqrt(s).
    bias_mps2 : float
        1-sigma accelerometer bias, m/s^2.
    scale_error : float
        1-sigma scale-factor error (fraction).
    thrust_accel_mps2 : float
        Acceleration the thrusters give the inspector, m/s^2 (sets each burn's duration).
    """

    vrw_mps_per_sqrt_s: float = 0.008 / 60.0
    bias_mps2: float = 3e-5
    scale_error: float = 1e-3
    thrust_accel_mps2: float = 0.05
    name: str = "mems"

    def fused_part(self) -> tuple[int, tuple]:
        """This IMU on the fused route (`proxops._fused`): kind 1, its thrust acceleration and random walk (its
        scale and bias errors are per-trial memory)."""
        return 1, (self.thrust_accel_mps2, self.vrw_mps_per_sqrt_s)

    def init_memory(self, stream: Stream) -> dict[str, np.ndarray]:
        """Per-trial constant errors, drawn from the trial's IMU stream."""
        z = stream.normal(_CONSTANTS_STEP, 6)
        return {"imu_scale": self.scale_error * z[:, :3], "imu_bias_mps2": self.bias_mps2 * z[:, 3:]}

    def report(self, dv_lvlh_mps: np.ndarray, memory: dict, stream: Stream, step) -> np.ndarray:
        """The reported delta-v (n_trials, 3) of the delivered `dv_lvlh_mps` (n_trials, 3) (`proxops.models.imu`)."""
        out = np.empty_like(dv_lvlh_mps)
        accel, vrw = per_trial(dv_lvlh_mps.shape[0], self.thrust_accel_mps2, self.vrw_mps_per_sqrt_s)
        _report(dv_lvlh_mps, memory["imu_scale"], memory["imu_bias_mps2"], stream.keys, stream.steps(step, 3), accel, vrw,
                out)
        return out


_report = loop("mems_report")
