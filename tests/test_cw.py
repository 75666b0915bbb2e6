"""The CW closed form against numerical integration of eq. (1), and against two-body motion."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from proxops.cw import cw_rhs, mean_motion, stm, targeting_velocity
from proxops.profiles import PAPER
from proxops.truth.dynamics import CWPropagator, two_body_relative

N = PAPER.n_radps


def integrate(state0, t, n=N):
    sol = solve_ivp(lambda _t, y: cw_rhs(n, y), (0.0, t), state0, method="DOP853", rtol=1e-12, atol=1e-15)
    return sol.y[:, -1]


def test_closed_form_matches_tight_integration():
    # Reference: scipy DOP853 at rtol 1e-12 of eq. (1) (typo corrected), random states and times.
    rng = np.random.default_rng(1)
    for _ in range(25):
        x0 = np.concatenate([rng.uniform(-20, 20, 3), rng.uniform(-0.05, 0.05, 3)])
        t = rng.uniform(1.0, 2.0 * np.pi / N)  # up to one orbit
        ref = integrate(x0, t)
        got = stm(N, t) @ x0
        assert np.linalg.norm(got - ref) <= 1e-8 * np.linalg.norm(ref)


def test_derivative_of_stm_is_eq1():
    # d/dt Phi(t) x0 at t = 0 equals the right-hand side of eq. (1).
    x0 = np.array([3.0, -2.0, 1.0, 0.01, -0.02, 0.005])
    h = 1e-3
    num = (stm(N, h) @ x0 - stm(N, -h) @ x0) / (2 * h)
    np.testing.assert_allclose(num, cw_rhs(N, x0), rtol=1e-6, atol=1e-12)


@given(st.floats(0.0, 1e4), st.floats(0.0, 1e4), st.floats(1e-4, 2e-3))
def test_stm_composition(t1, t2, n):
    np.testing.assert_allclose(stm(n, t1 + t2), stm(n, t1) @ stm(n, t2), rtol=1e-7, atol=1e-7 * max(1.0, (t1 + t2)))


@pytest.mark.slow
@given(st.floats(0.0, 1e5), st.floats(-50.0, 50.0))
def test_an_along_track_offset_at_rest_is_an_equilibrium(t, y0):
    # CW equilibria: any point on the target's orbit (x = z = 0) with zero relative velocity stays put;
    # the same offset radially drifts (x'' = 3 n^2 x).
    np.testing.assert_allclose(stm(N, t) @ np.array([0.0, y0, 0.0, 0.0, 0.0, 0.0]), [0.0, y0, 0.0, 0.0, 0.0, 0.0], atol=1e-9)
    prop = CWPropagator(N, 0.1, frozen_velocity=False)
    r, v = prop.step(np.array([[0.0, y0, 0.0], [y0, 0.0, 0.0]]), np.zeros((2, 3)))
    np.testing.assert_allclose(r[0], [0.0, y0, 0.0], atol=1e-12)
    assert abs(y0) < 1e-6 or abs(r[1, 0]) > abs(y0)  # radial offsets drift away (3 n^2 x dt^2 / 2 resolvable)


def test_batched_stm_shapes():
    t = np.linspace(0, 100, 7)
    phi = stm(N, t)
    assert phi.shape == (7, 6, 6)
    np.testing.assert_allclose(phi[3], stm(N, t[3]))


def test_propagator_full_and_frozen():
    rng = np.random.default_rng(2)
    r, v = rng.normal(size=(5, 3)), rng.normal(size=(5, 3)) * 0.01
    full = CWPropagator(N, 0.1, frozen_velocity=False)
    frozen = CWPropagator(N, 0.1, frozen_velocity=True)
    r1, v1 = full.step(r, v)
    ref = (stm(N, 0.1) @ np.hstack([r, v]).T).T
    np.testing.assert_allclose(np.hstack([r1, v1]), ref, rtol=1e-13, atol=1e-16)
    r2, v2 = frozen.step(r, v)
    np.testing.assert_allclose(r2, r1, rtol=1e-13)
    assert v2 is v  # paper profile: velocity not propagated


@pytest.mark.slow
def test_targeting_reaches_target():
    rng = np.random.default_rng(3)
    r0 = rng.uniform(-10, 10, (6, 3))
    target = np.array([0.127, 0.0, 0.0])
    t = rng.uniform(0.2, 500, 6)
    v0 = targeting_velocity(N, t, r0, target)
    for i in range(6):
        end = stm(N, t[i]) @ np.concatenate([r0[i], v0[i]])
        np.testing.assert_allclose(end[:3], target, atol=1e-9)


def test_targeting_rejects_bad_shape():
    with pytest.raises(ValueError, match="shape"):
        targeting_velocity(N, 1.0, np.zeros(3), np.zeros(3))


def test_mean_motion_eq3():
    # ISS-like orbit: a = 6778 km gives a period of about 92.6 minutes.
    n = mean_motion(6_778_000.0)
    assert abs(2 * np.pi / n / 60 - 92.6) < 0.1
    with pytest.raises(ValueError):
        mean_motion(-1.0)


@pytest.mark.parametrize("offset_m", [10.0, 100.0])
def test_cw_against_two_body(offset_m):
    # The CW model's own error against full two-body motion of both craft (circular target):
    # second order in offset / radius, so it grows with the offset.
    a = 6_778_000.0
    n = mean_motion(a)
    x0 = np.array([offset_m, offset_m, offset_m / 2, 0.0, 0.0, 0.0])
    t = 600.0
    ref = two_body_relative(x0, t, a)
    cw = stm(n, t) @ x0
    err = np.linalg.norm(cw[:3] - ref[:3])
    scale = np.linalg.norm(ref[:3])
    assert err / scale < 20 * offset_m / a  # nonlinear error ~ offset / a
    assert err / scale > 1e-3 * offset_m / a  # and it is really there
