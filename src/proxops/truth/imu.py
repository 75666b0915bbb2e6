"""Inertial measurement of each burn: what the navigation system is told the thrusters delivered.

Navigation dead-reckons the velocity from the burns it is told about; the IMU
is how it is told. The accelerometers are read during the thrust arc only (a
coast is predicted with the CW model, not integrated from accelerometer
output), so each burn's report carries the integration errors of that arc.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from proxops._jit import select
from proxops._rows import l1
from proxops.rng import Stream

_SQRT3 = float(np.sqrt(3.0))
_CONSTANTS_STEP = 2**40
"""The stream step whose draws fix each trial's constant IMU errors (no trial runs this many steps)."""


@dataclass(frozen=True)
class PerfectIMU:
    """Reports each burn's delta-v exactly (the `paper` profile: the authors' simulation knew it)."""

    name: str = "perfect"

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

    def init_memory(self, stream: Stream) -> dict[str, np.ndarray]:
        """Per-trial constant errors, drawn from the trial's IMU stream."""
        z = stream.normal(_CONSTANTS_STEP, 6)
        return {"imu_scale": self.scale_error * z[:, :3], "imu_bias_mps2": self.bias_mps2 * z[:, 3:]}

    def report(self, dv_lvlh_mps: np.ndarray, memory: dict, stream: Stream, step) -> np.ndarray:
        """The reported delta-v (n_trials, 3) of the delivered `dv_lvlh_mps` (n_trials, 3)."""
        return _report(self, dv_lvlh_mps, memory["imu_scale"], memory["imu_bias_mps2"], stream.symmetric(step, 3))

    def report_numpy(self, dv_lvlh_mps, scale, bias_mps2, u) -> np.ndarray:
        """The plain numpy path of `report`, given three U(-1, 1) draws per trial."""
        b = np.abs(dv_lvlh_mps)
        tau = (np.maximum(np.maximum(b[:, 0], b[:, 1]), b[:, 2]) / np.reshape(self.thrust_accel_mps2, -1))[:, None]
        noise = (_SQRT3 * self.vrw_mps_per_sqrt_s) * np.sqrt(tau) * u
        rep = dv_lvlh_mps * (1.0 + scale) + bias_mps2 * tau + noise
        return np.where((l1(dv_lvlh_mps) > 0.0)[:, None], rep, 0.0)


def _make_report_numba():
    import numba

    @numba.njit(cache=True, nogil=True)
    def kernel(dv, scale, bias, u, accel, c, out):  # pragma: no cover - compiled
        # the numpy path's arithmetic in the same order, so both give identical bits
        for i in range(dv.shape[0]):
            b0, b1, b2 = abs(dv[i, 0]), abs(dv[i, 1]), abs(dv[i, 2])
            if (b0 + b1) + b2 > 0.0:
                tau = max(max(b0, b1), b2) / accel
                amp = c * np.sqrt(tau)
                for a in range(3):
                    out[i, a] = (dv[i, a] * (1.0 + scale[i, a]) + bias[i, a] * tau) + amp * u[i, a]
            else:
                for a in range(3):
                    out[i, a] = 0.0

    def report(imu, dv, scale, bias, u):
        if np.ndim(imu.thrust_accel_mps2) or np.ndim(imu.vrw_mps_per_sqrt_s):  # per-trial settings: the numpy path
            return imu.report_numpy(dv, scale, bias, u)
        out = np.empty_like(dv)
        kernel(np.ascontiguousarray(dv), np.ascontiguousarray(scale), np.ascontiguousarray(bias), u,
               imu.thrust_accel_mps2, _SQRT3 * imu.vrw_mps_per_sqrt_s, out)
        return out

    return report


_report = select(MemsIMU.report_numpy, _make_report_numba)
