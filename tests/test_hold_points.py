"""Controllers that start from hold points, 50 m to 1 km out: the far legs of the deliberative and hybrid plans stay
near the docking axis at a bounded speed and never plan over half an orbit, the glideslope caps its rate and plans
again after a burn the thrusters cut short, and whole trials from 50 and 100 m dock without entering the keep-out
sphere (the `physical` profile, the exact sensor)."""

import math

import numpy as np
import pytest

from proxops import _fused
from proxops.gnc.controllers import ControllerContext, make
from proxops.gnc.controllers.glideslope import GlideslopeParams
from proxops.gnc.records import NavState
from proxops.models import controllers as ctl
from proxops.sim import Model, Outcome, RunConfig, init_state, simulate
from proxops.units import IN_M

N_RADPS, DT_S = 0.0011596575, 0.1
PORTS = {"rbar": (0.127, 0.0, 0.0), "vbar": (0.0, 0.127, 0.0)}
APPROACH_MPS = 1.0 * IN_M


def _start(approach, range_m, n=1):
    r0 = np.zeros((n, 3))
    r0[:, 0 if approach == "rbar" else 1] = range_m
    return r0


@pytest.mark.parametrize("approach", ["rbar", "vbar"])
@pytest.mark.parametrize("range_m", [50.0, 100.0, 250.0, 1000.0])
@pytest.mark.parametrize("arch", ["deliberative", "hybrid"])
def test_a_far_start_plans_toward_the_port_at_the_approach_speed(arch, range_m, approach):
    # from rest on the docking axis, the first plan closes on the port along the axis at no more than the approach
    # speed, and barely sideways: a horizon near half an orbit (distance / approach speed from 100 m) asked 4 cm/s
    # that carried the trial away from the target, to x = 128 m and z = 68 m
    c = make(arch, ControllerContext("physical", N_RADPS, DT_S, PORTS[approach]))
    memory = c.init_memory(1)

    r0 = _start(approach, range_m)
    nav = NavState(t_s=np.zeros(1), step=np.zeros(1, np.int64), r_lvlh_m=r0, v_lvlh_mps=np.zeros((1, 3)),
                   valid=np.ones(1, bool))
    v = c.command(nav, memory).v_des_lvlh_mps[0]
    axis = np.asarray(PORTS[approach]) / np.linalg.norm(PORTS[approach])
    along = v @ axis
    assert -APPROACH_MPS * (1 + 1e-9) <= along < -0.8 * APPROACH_MPS
    assert np.linalg.norm(v - along * axis) < 0.3 * APPROACH_MPS


def test_no_transfer_is_planned_near_half_an_orbit():
    # the longest horizon is max_transfer_s or (pi - guard) / n, whichever is shorter
    half_orbit_s = math.pi / N_RADPS
    assert ctl.max_horizon_s(N_RADPS, 1e9, 0.5) == pytest.approx((math.pi - 0.5) / N_RADPS)
    assert ctl.max_horizon_s(N_RADPS, 600.0, 0.5) == 600.0
    assert ctl.max_horizon_s(N_RADPS, 1e9, 0.5) < half_orbit_s - 0.49 / N_RADPS


def test_the_glideslope_rate_is_capped():
    # a rho0 + c is 0.11 m/s from 100 m: the capped law falls at the cap first, then as Hablani's law
    a, c, cap = 0.001, 0.01, APPROACH_MPS
    rho_s = (cap - c) / a
    assert ctl.capped_range(100.0, a, c, cap, 10.0) == pytest.approx(100.0 - 10.0 * cap)
    duration = ctl.capped_duration_s(100.0, a, c, cap)
    assert duration == pytest.approx((100.0 - rho_s) / cap + math.log((a * rho_s + c) / c) / a)
    assert abs(ctl.capped_range(100.0, a, c, cap, duration)) < 1e-9
    times = np.linspace(0.0, duration, 2001)
    rates = -np.diff([ctl.capped_range(100.0, a, c, cap, t) for t in times]) / np.diff(times)
    assert rates.max() <= cap * (1 + 1e-9)
    # below the cap's range the law is the glideslope's own
    assert ctl.capped_range(12.0, a, c, cap, 100.0) == ctl.glideslope_range(12.0, a, c, 100.0)


def test_a_glideslope_pulse_the_thrusters_cut_short_is_planned_again():
    # a pulse asking more than the per-burn limit is not counted: the same waypoint is aimed at again a sense later
    p = GlideslopeParams(max_pulse_dv_mps=0.001)
    c = make("glideslope", ControllerContext("physical", N_RADPS, DT_S, PORTS["vbar"], p))
    s = c.settings
    out = ctl.glideslope_command(s, 100, True, 0.0, 20.127, 0.0, 0.0, 0.0, 0.0, ctl.START, 0, 0.0, 1, 0)
    d, phase, pulse, next_pulse = out[:3], out[6], out[7], out[10]
    assert max(abs(x) for x in d) > 0.001  # the pulse saturates
    assert (phase, pulse) == (ctl.GLIDE, 0)
    assert next_pulse == 100 + s.sense
    # within the limit it is counted, and the next pulse is a leg later
    c2 = make("glideslope", ControllerContext("physical", N_RADPS, DT_S, PORTS["vbar"]))
    out = ctl.glideslope_command(c2.settings, 100, True, 0.0, 10.127, 0.0, 0.0, 0.0, 0.0, ctl.START, 0, 0.0, 1, 0)
    assert out[7] == 1 and out[10] == 100 + out[9] and out[9] > c2.settings.sense


@pytest.mark.slow
@pytest.mark.parametrize(("arch", "approach", "range_m", "max_time_s"), [
    ("deliberative", "rbar", 50.0, 3000.0),  # swung to x = -7.5 m and entered the keep-out sphere from behind
    ("deliberative", "rbar", 100.0, 5000.0),  # 40 m/s of delta-v, out to z = 68 m, a timeout at 10,000 s
    ("glideslope", "rbar", 100.0, 5500.0),  # 79 m/s, 260 km away: its first pulse saturated and nothing re-planned
    ("hybrid", "rbar", 100.0, 5000.0),  # a timeout
    ("hybrid", "vbar", 100.0, 5000.0),
    ("lqr", "rbar", 100.0, 5000.0),  # docked before: keeps docking
])
def test_a_start_from_a_hold_point_docks_without_entering_the_keepout_sphere(arch, approach, range_m, max_time_s):
    res = simulate(RunConfig(profile="physical", arch=arch, approach=approach, max_time_s=max_time_s),
                   _start(approach, range_m, 2), seed=3)
    assert (res.outcome == Outcome.DOCKED).all(), (res.outcome, res.collision)
    assert (res.metrics["contact_speed_l2_mps"] <= 0.03).all()
    # an approach at about the approach speed: no swing, no excursion
    assert (res.metrics["time_s"] < 1.4 * range_m / APPROACH_MPS).all()
    assert (res.metrics["fuel_l1_mps"] < 0.03 * range_m).all()
    assert np.linalg.norm(res.r_final_lvlh_m, axis=1).max() < 0.2


@pytest.mark.slow
@pytest.mark.parametrize(("arch", "approach"), [("deliberative", "rbar"), ("glideslope", "vbar"), ("hybrid", "rbar")])
def test_far_legs_give_the_same_bits_fused_and_step_by_step(arch, approach):
    # the far legs' plans (bisected horizons, waypoints on the axis) are per-trial functions both routes call: the
    # fused whole-trial loop and the per-step route agree to the bit, the laser's noise and the filter included
    cfg = RunConfig(profile="physical", arch=arch, sensor="laser", filter="kalman", approach=approach, max_time_s=600.0)
    r0 = _start(approach, 100.0, 2) + np.array([[0.0, 0.0, 3.0], [2.0, 1.0, -3.0]])
    model = Model.build(cfg)
    assert _fused.eligible(model, init_state(model, r0))
    fused = simulate(cfg, r0, seed=4, parallel=False)
    stepped = simulate(cfg, r0, seed=4, fused=False, coast_jumps=False)
    assert (fused.metrics["n_burns"] > 10).all()  # the far legs flew (600 s: still far out, nothing decided yet)
    np.testing.assert_array_equal(fused.outcome, stepped.outcome)
    np.testing.assert_array_equal(fused.r_final_lvlh_m, stepped.r_final_lvlh_m)
    for name, col in fused.metrics.items():
        np.testing.assert_array_equal(col, stepped.metrics[name], err_msg=name)
