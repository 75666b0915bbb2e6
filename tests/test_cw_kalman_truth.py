"""The CW Kalman filter under truth beyond CW: process noise, the drag bias state, and consistency.

- The discrete process noise and the bias's column of the transition equal their defining integrals,
  evaluated independently (quadrature of the closed-form CW transition).
- A 9-state fix whose bias is uncorrelated with the rest updates position and velocity exactly as
  the 6-state one and leaves the bias alone.
- Consistency under J2 and differential drag (a 289 km orbit, density 2.4e-11 kg/m^3, ballistic
  coefficients 0.015 and 0.01 m^2/kg: 3.6e-6 m/s^2 along-track) over whole approaches of four
  controllers from two starts of the paper's grid: with the bias state, the mean NEES of position and
  velocity lies in its chi-square band at every sample time; the white noise alone (the default
  without the bias) is never overconfident, and no noise at all is; the bias estimate finds the drag.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad_vec
from scipy.stats import chi2

from proxops import profiles
from proxops.cw import stm
from proxops.gnc.cw_kalman import CWKalman, fuse_parts
from proxops.models.orbits import MU_M3PS2, R_EARTH_M, W_EARTH_RADPS
from proxops.sim import Model, RunConfig, init_state, step

DENSITY, CHASER_B, TARGET_B = 2.4e-11, 0.015, 0.01
DRAG = (("truth_model", "j2"), ("atmosphere_density_kg_per_m3", DENSITY), ("chaser_ballistic_m2_per_kg", CHASER_B),
        ("target_ballistic_m2_per_kg", TARGET_B))
ARCHS = ("deliberative", "reactive", "glideslope", "lqr")
STARTS_M = ((12.7, 1.27, 0.94), (7.62, -1.27, 0.0))
"""Two initial conditions of the paper's R-bar grid."""
PER_START = 30
TIMES_S = (30.0, 100.0, 200.0, 300.0)
"""Through the approach (the first trials dock after about 300 s)."""


def test_process_noise_and_bias_column_are_their_integrals():
    n, dt, q = 0.00113, 2.0, 3e-10
    kf = CWKalman(n_radps=n, dt_s=dt, accel_psd_m2_per_s3=q, drag_bias=True)
    b = np.zeros((9, 3))
    b[3:6] = np.eye(3)

    def phi9(s):
        out = np.eye(9)
        out[:6, :6] = stm(n, s)
        out[:6, 6:] = quad_vec(lambda u: stm(n, u)[:, 3:], 0.0, s, epsabs=1e-15, epsrel=1e-12)[0]
        return out

    ref_q = quad_vec(lambda s: q * phi9(s) @ b @ b.T @ phi9(s).T, 0.0, dt, epsabs=1e-20, epsrel=1e-10)[0]
    np.testing.assert_allclose(kf.q, ref_q, rtol=1e-8, atol=1e-22)
    np.testing.assert_allclose(kf.gamma, phi9(dt)[:6, 6:], rtol=1e-10, atol=1e-16)
    np.testing.assert_array_equal(kf.phi[:6, :6], stm(n, dt))  # the navigator's mean transition exactly
    assert CWKalman(n_radps=n, dt_s=dt).gamma.shape == (6, 0)


def test_uncorrelated_bias_leaves_the_six_state_fix_unchanged():
    g = np.random.default_rng(4)
    k = 12
    a = g.normal(size=(k, 6, 6)) * 1e-2
    p6 = a @ a.transpose(0, 2, 1) + 1e-6 * np.eye(6)
    p9 = np.zeros((k, 9, 9))
    p9[:, :6, :6] = p6
    p9[:, 6:, 6:] = 1e-10 * np.eye(3)
    x, v, b = g.normal(size=(k, 3)), g.normal(size=(k, 3)) * 1e-3, g.normal(size=(k, 3)) * 1e-6
    started = np.arange(k) % 3 != 0
    z = x + 0.01 * g.normal(size=(k, 3))
    parts = ((z, np.full((k, 3), 0.02), np.arange(k) % 4 != 1, None),)
    x6, v6, c6, s6 = fuse_parts(np.where(started[:, None], x, np.nan), v, p6, started, parts)
    x9, vb9, c9, s9 = fuse_parts(np.where(started[:, None], x, np.nan), np.hstack((v, b)), p9, started, parts)
    np.testing.assert_array_equal(x9, x6)
    np.testing.assert_array_equal(vb9[:, :3], v6)
    np.testing.assert_array_equal(vb9[:, 3:], b)
    np.testing.assert_array_equal(c9[:, :6, :6], c6)
    np.testing.assert_array_equal(s9, s6)


def _approach(arch: str, extra=()) -> dict:
    """Per sample time: the NEES of position and velocity of every running trial, and the bias estimates."""
    model = Model.build(RunConfig(profile="physical", arch=arch, sensor="laser", filter="cw-kalman",
                                  params=DRAG + tuple(extra)))
    s = init_state(model, np.repeat(np.array(STARTS_M), PER_START, axis=0), seed=11)
    at = {int(round(t / model.dt_s)): t for t in TIMES_S}
    out = {}
    while len(out) < len(at):
        s = step(model, s)
        k = int(s.step.max())
        if k in at:
            run = s.outcome == 0
            e = np.concatenate([s.nav["x_m"] - s.r_lvlh_m, s.nav["v_mps"] - s.v_lvlh_mps], axis=1)[run]
            p = s.nav["cov_rv"][run][:, :6, :6]
            out[at[k]] = (np.einsum("ni,ni->n", e, np.linalg.solve(p, e[:, :, None])[:, :, 0]),
                          s.nav.get("bias_mps2", np.zeros((len(s), 3)))[run])
    return out


def _band(count: int, checks: int) -> tuple[float, float]:
    """The two-sided band of the mean of `count` independent chi2(6) values, at 95 % over `checks` tests together
    (each at 5 % / checks)."""
    alpha = 0.05 / checks
    lo, hi = chi2.ppf([alpha / 2, 1 - alpha / 2], 6 * count) / count
    return float(lo), float(hi)


@pytest.fixture(scope="module")
def with_bias():
    return {arch: _approach(arch, (("cw_kalman_drag_bias", True),)) for arch in ARCHS}


@pytest.mark.slow
def test_nees_in_band_under_j2_and_drag_with_the_bias_state(with_bias):
    checks = len(ARCHS) * len(TIMES_S)
    for arch, by_time in with_bias.items():
        for t, (nees, _) in by_time.items():
            assert nees.size >= PER_START, (arch, t, nees.size)
            lo, hi = _band(nees.size, checks)
            assert lo <= nees.mean() <= hi, (arch, t, nees.size, nees.mean(), lo, hi)


@pytest.mark.slow
def test_bias_state_finds_the_differential_drag(with_bias):
    # drag against the air's velocity relative to the craft (co-rotating air): along -y, of 1/2 rho v^2 dB
    a_m = (MU_M3PS2 / profiles.PHYSICAL.n_radps**2) ** (1.0 / 3.0)
    v_air = np.sqrt(MU_M3PS2 / a_m) - W_EARTH_RADPS * a_m * np.cos(np.radians(51.6))
    expected = -0.5 * DENSITY * v_air**2 * (CHASER_B - TARGET_B)
    assert a_m > R_EARTH_M
    for arch, by_time in with_bias.items():
        b = by_time[TIMES_S[-1]][1]
        assert abs(b[:, 1].mean() - expected) < 0.1 * abs(expected), (arch, b[:, 1].mean(), expected)
        assert np.abs(b[:, [0, 2]].mean(axis=0)).max() < 0.1 * abs(expected), (arch, b.mean(axis=0))


@pytest.mark.slow
def test_white_noise_alone_is_never_overconfident_and_none_is():
    checks = len(TIMES_S)
    for arch in ("deliberative", "lqr"):
        for t, (nees, _) in _approach(arch).items():  # the default noise under truth beyond CW
            assert nees.mean() <= _band(nees.size, checks)[1], (arch, t, nees.mean())
    late = _approach("deliberative", (("cw_kalman_accel_psd_m2_per_s3", 0.0),))[TIMES_S[-1]][0]
    assert late.mean() > 3 * _band(late.size, 1)[1], late.mean()
