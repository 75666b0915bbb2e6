"""Passive safety: the free-drift check against independent integrations, the per-trial counts, both routes."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import oracles
from proxops import cw, profiles
from proxops.models import decisions, orbits
from proxops.params import ParamError
from proxops.sim import Model, RunConfig, simulate
from route_helpers import fused_against_step_loop

N = cw.mean_motion(profiles.PAPER_TARGET_SMA_M)
ORBIT_S = 2 * math.pi / N
KEEPOUT_M = profiles.PHYSICAL.keepout_radius_m
MARGIN_M = 0.02
"""A pass this close to the sphere's surface may be judged either way (the check's prediction step is 10 s)."""


def cw_rhs(_t, y):  # eq. (1) of the paper: the CW equations, free drift
    x, y_, z, vx, vy, vz = y
    return [vx, vy, vz, 3 * N * N * x + 2 * N * vy, -2 * N * vx, -N * N * z]


def closest_to_origin(states, t_end):
    """The least distance from the CW origin of each state's free drift over [0, t_end], by DOP853 at rtol 1e-12 and
    a dense 0.05 s grid refined about its least sample."""
    out = []
    for s in states:
        sol = solve_ivp(cw_rhs, (0.0, t_end), s, method="DOP853", rtol=1e-12, atol=1e-12, dense_output=True)
        t = np.arange(0.0, t_end, 0.05)
        d = np.linalg.norm(sol.sol(t)[:3], axis=0)
        j = int(np.argmin(d))
        fine = np.linspace(t[max(j - 1, 0)], t[min(j + 1, len(t) - 1)], 201)
        out.append(min(d[j], np.linalg.norm(sol.sol(fine)[:3], axis=0).min()))
    return np.array(out)


def aimed_states(rng, n, range_m, miss_m):
    """States `range_m` from the target whose CW transfer (proxops.cw.targeting_velocity) reaches a point up to
    `miss_m` off the origin in 0.1-0.9 orbits: about half of their drifts enter the keep-out sphere."""
    r0 = rng.normal(size=(n, 3))
    r0 *= range_m / np.linalg.norm(r0, axis=1, keepdims=True)
    out = []
    for i in range(n):
        u = rng.normal(size=3)
        aim = rng.uniform(0.0, miss_m) * u / np.linalg.norm(u)
        t = rng.uniform(0.1, 0.9) * ORBIT_S
        v = cw.targeting_velocity(N, t, r0[i:i + 1], aim)[0]
        out.append(np.concatenate([r0[i], v]))
    return np.array(out)


def check_of(params):
    """`decisions.drift_enters` of a physical configuration with `params`, as a function of (r, v) (its plain
    Python functions, with the limits and maps the routes build)."""
    m = Model.build(RunConfig(profile="physical", params=tuple(params.items())))
    lim = decisions.limits(*m.decisions, m.port_lvlh_m, m.docking_axis)
    prop = m.propagator
    if prop.kind == "cw":
        orbit, settings, target = False, orbits.Orbit(0.0, 0, 0.0, 0.0, 0.0, lim.safe_h, 1), (0.0,) * 6
    else:
        o = prop.orbit()
        orbit, settings, target = True, orbits.Orbit(o.j2, o.atmosphere, 0.0, 0.0, 0.0, lim.safe_h, 1), tuple(
            prop.initial_target())
    return lambda s: decisions.drift_enters(lim, orbit, settings, target, m.drift_map, *s)


def test_the_free_drift_check_agrees_with_an_integration_of_the_cw_equations():
    rng = np.random.default_rng(7)
    states = np.concatenate([aimed_states(rng, 40, 30.0, 0.25), aimed_states(rng, 20, 300.0, 0.25)])
    closest = closest_to_origin(states, ORBIT_S)
    clear = np.abs(closest - KEEPOUT_M) > MARGIN_M
    check = check_of({"passive_safety_orbits": 1.0})
    verdicts = np.array([check(s) for s in states])
    assert clear.sum() >= 45 and 10 <= (closest[clear] < KEEPOUT_M).sum() <= clear.sum() - 10  # both kinds tested
    np.testing.assert_array_equal(verdicts[clear], closest[clear] < KEEPOUT_M)
    # the horizon: a drift that enters the sphere after 0.6 orbits is safe over half an orbit
    later = cw.targeting_velocity(N, 0.6 * ORBIT_S, np.array([[40.0, 0.0, 0.0]]), np.zeros(3))[0]
    s = np.concatenate([[40.0, 0.0, 0.0], later])
    assert check_of({"passive_safety_orbits": 1.0})(s) and not check_of({"passive_safety_orbits": 0.5})(s)


def j2_offsets(s, times, rtol=1e-13):
    return oracles.perturbed_relative(s[:3], s[3:], times, profiles.PAPER_TARGET_SMA_M, j2=orbits.J2_EARTH, rtol=rtol)


def j2_aimed(r0, t, aim):
    """A state at `r0` whose drift under J2 (both orbits, DOP853) passes `aim` at time `t`: the CW transfer's
    velocity, corrected by CW's sensitivity until it does (to 1 mm)."""
    v = cw.targeting_velocity(N, t, r0[None], aim)[0]
    rv = np.linalg.inv(cw.stm(N, t)[:3, 3:])
    for _ in range(8):
        miss = j2_offsets(np.concatenate([r0, v]), np.array([0.0, t]), rtol=1e-12)[-1] - aim
        if np.linalg.norm(miss) < 1e-3:
            break
        v = v - rv @ miss
    return np.concatenate([r0, v])


@pytest.mark.slow
def test_the_free_drift_check_agrees_with_both_orbits_integrated_under_j2():
    # 1 km off: CW's own error over half an orbit (metres) is far above the sphere; the check must drift with the
    # truth model. States aimed through the sphere (miss 0-8 cm) and past it (20-50 cm), judged by the reference's
    # least distance: 10 s samples over the orbit, 0.2 s within 60 s of the aimed time.
    rng = np.random.default_rng(11)
    misses = np.array([0.0, 0.04, 0.08, 0.2, 0.35, 0.5])
    check = check_of({"passive_safety_orbits": 1.0, "truth_model": "j2"})
    cw_check = check_of({"passive_safety_orbits": 1.0})
    closest, verdicts, cw_verdicts = [], [], []
    for miss in misses:
        r0 = rng.normal(size=3)
        r0 *= 1000.0 / np.linalg.norm(r0)
        u = rng.normal(size=3)
        t = rng.uniform(0.3, 0.6) * ORBIT_S
        s = j2_aimed(r0, t, miss * u / np.linalg.norm(u))
        times = np.unique(np.concatenate([np.arange(0.0, ORBIT_S, 10.0), np.arange(t - 60.0, t + 60.0, 0.2)]))
        closest.append(np.linalg.norm(j2_offsets(s, times), axis=1).min())
        verdicts.append(check(s))
        cw_verdicts.append(cw_check(s))
    closest = np.array(closest)
    np.testing.assert_array_equal(np.array(verdicts), closest < KEEPOUT_M)
    assert (closest < KEEPOUT_M).sum() == 3  # both kinds tested
    assert not any(cw_verdicts)  # the CW map misses every drift the orbits' motion brings in


def free_drift(r0, v0, max_time_s, **settings):
    params = {"passive_safety_orbits": 1.0, "passive_safety_range_m": 0.0, **settings}
    cfg = RunConfig(profile="physical", arch="none", max_time_s=max_time_s, dt_s=1.0, params=tuple(params.items()))
    return simulate(cfg, np.atleast_2d(r0), np.atleast_2d(v0))


def hit_time(s):
    """When the free drift from `s` first enters the keep-out sphere (DOP853 of eq. (1), 0.01 s)."""
    sol = solve_ivp(cw_rhs, (0.0, 2 * ORBIT_S), s, method="DOP853", rtol=1e-12, atol=1e-12, dense_output=True)
    t = np.arange(0.0, 2 * ORBIT_S, 0.01)
    return t[np.argmax(np.linalg.norm(sol.sol(t)[:3], axis=0) < KEEPOUT_M)]


def test_the_trials_unsafe_steps_and_first_unsafe_time():
    r0 = np.array([[0.0, -30.0, 5.0]])
    # on a collision course from the start: every step is unsafe, from t = 0 until it hits
    v_hit = cw.targeting_velocity(N, 900.0, r0, np.zeros(3))
    res = free_drift(r0, v_hit, 3000.0)
    assert res.collision[0] == 1 and res.metrics["t_first_unsafe_s"][0] == 0.0
    assert res.metrics["n_unsafe_steps"][0] == res.metrics["n_steps"][0]
    # at rest on V-bar: no drift at all, never unsafe
    res = free_drift(r0, np.zeros((1, 3)), 3000.0)
    assert res.metrics["n_unsafe_steps"][0] == 0 and res.metrics["t_first_unsafe_s"][0] == -1.0
    # entering the sphere 1.4 orbits on: unsafe from the first check within one orbit of the hit (60 s apart)
    v_late = cw.targeting_velocity(N, 1.4 * ORBIT_S, r0, np.zeros(3))
    t_hit = hit_time(np.concatenate([r0[0], v_late[0]]))
    res = free_drift(r0, v_late, 2 * ORBIT_S)
    first, steps = res.metrics["t_first_unsafe_s"][0], res.metrics["n_unsafe_steps"][0]
    assert res.collision[0] == 1 and t_hit - ORBIT_S - 10.0 <= first < t_hit - ORBIT_S + 60.0  # (the horizon: whole
    # prediction steps, up to 10 s over)
    assert steps == res.metrics["n_steps"][0] - first  # (dt 1 s) unsafe from then on
    # checks less often: the first unsafe check comes later, on its own grid
    res = free_drift(r0, v_late, 2 * ORBIT_S, passive_safety_check_s=600.0)
    assert t_hit - ORBIT_S - 10.0 <= res.metrics["t_first_unsafe_s"][0] < t_hit - ORBIT_S + 600.0
    assert res.metrics["t_first_unsafe_s"][0] % 600.0 == 0.0


def test_nothing_is_unsafe_near_the_port():
    # the collision course again, with the final 5 m exempt: its unsafe run ends at the first step within 5 m of
    # the port (the controller is due every step), when the reference's drift first comes that close
    r0 = np.array([[0.0, -30.0, 5.0]])
    v_hit = cw.targeting_velocity(N, 900.0, r0, np.zeros(3))
    sol = solve_ivp(cw_rhs, (0.0, 900.0), np.concatenate([r0[0], v_hit[0]]), method="DOP853", rtol=1e-12, atol=1e-12,
                    dense_output=True)
    t = np.arange(0.0, 900.0, 1.0)
    port = profiles.PHYSICAL.port_lvlh_m
    near = int(np.argmax(np.linalg.norm(sol.sol(t)[:3].T - port, axis=1) <= 5.0))
    res = free_drift(r0, v_hit, 3000.0, passive_safety_range_m=5.0)
    assert res.collision[0] == 1 and res.metrics["t_first_unsafe_s"][0] == 0.0
    assert res.metrics["n_unsafe_steps"][0] == near < res.metrics["n_steps"][0]


@pytest.mark.parametrize("arch, truth", [("deliberative", "cw"), ("hybrid", "j2")])
def test_the_check_changes_nothing_but_its_own_columns(arch, truth):
    params = (("truth_model", "j2"),) if truth == "j2" else ()
    base = dict(profile="physical", arch=arch, sensor="laser", filter="kalman", max_time_s=400.0)
    r0 = np.array([[12.7, 1.27, 0.94], [6.35, -3.81, 1.27], [1.27, 12.7, -2.54]])
    off = simulate(RunConfig(**base, params=params), r0, seed=3)
    on = simulate(RunConfig(**base, params=params + (("passive_safety_orbits", 1.0),)), r0, seed=3)
    assert on.metrics["n_unsafe_steps"].any() and not off.metrics["n_unsafe_steps"].any()
    for name in ("outcome", "collision", "r_final_lvlh_m", "v_final_lvlh_mps"):
        np.testing.assert_array_equal(getattr(on, name), getattr(off, name), err_msg=name)
    for m in set(off.metrics) - {"n_unsafe_steps", "t_first_unsafe_s"}:
        np.testing.assert_array_equal(on.metrics[m], off.metrics[m], err_msg=m)


def test_a_larger_sphere_for_the_check_alone():
    # a V-bar approach at 2.54 cm/s from 60 m: its free drift passes the target at a distance the reference finds
    s = np.array([0.0, 60.0, 0.0, 0.0, -0.0254, 0.0])
    closest = closest_to_origin(s[None], ORBIT_S)[0]
    assert 1.0 < closest < 59.0  # (it comes closer than it starts)
    for radius, unsafe in ((closest - 0.1, False), (closest + 0.1, True)):
        res = free_drift(s[:3], s[3:], 30.0, passive_safety_radius_m=radius)
        assert res.outcome[0] == 3 and res.metrics["n_unsafe_steps"][0] == (30 if unsafe else 0)


@pytest.mark.parametrize("arch, truth", [("deliberative", "cw"), ("glideslope", "cw"), ("lqr", "j2"),
                                         ("hybrid", "j2")])
def test_fused_trials_give_the_step_loops_passive_safety_bits(arch, truth):
    params = (("passive_safety_orbits", 1.0), ("passive_safety_check_s", 20.0))
    if truth == "j2":
        params += (("truth_model", "j2"), ("atmosphere_density_kg_per_m3", 2.4e-11))
    cfg = RunConfig(profile="physical", arch=arch, sensor="laser", filter="kalman", max_time_s=400.0, params=params)
    r0 = np.array([[12.7, 1.27, 0.94], [6.35, -3.81, 1.27], [1.27, 12.7, -2.54], [-8.89, 6.35, 0.0]])
    # hybrid: a dispersed ballistic coefficient (the check drifts each trial with its own) and a recorded trial
    dispersed = {"chaser_ballistic_m2_per_kg": np.linspace(0.005, 0.03, 4)} if arch == "hybrid" else None
    record = np.array([False, True, False, False]) if arch == "hybrid" else None
    step_loop, _ = fused_against_step_loop(cfg, r0, 5, dispersed, record)
    assert step_loop.metrics["n_unsafe_steps"].any()  # (something to compare)


@pytest.mark.parametrize("profile, params, field", [
    ("paper", {"passive_safety_orbits": 1.0}, "passive_safety_orbits"),  # no keep-out sphere, velocities held
    ("physical", {"passive_safety_radius_m": 50.0}, "passive_safety_radius_m"),  # without passive_safety_orbits
    ("physical", {"passive_safety_orbits": 1.0, "passive_safety_radius_m": 0.05}, "passive_safety_radius_m"),  # inside
    ("physical", {"passive_safety_orbits": 1.0, "keepout_radius_m": 0.0}, "passive_safety_orbits"),  # no sphere at all
])
def test_passive_safety_is_refused_where_it_cannot_be_checked(profile, params, field):
    with pytest.raises(ParamError, match=field) as e:
        Model.build(RunConfig(profile=profile, params=tuple(params.items())))
    assert e.value.name == field
