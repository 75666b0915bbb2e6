"""The baseline controllers (glideslope, LQR, hybrid, reactive-axis): each docks the whole
physical grid in R-bar and V-bar with the exact sensor, gives each trial the same bits alone
as in a batch, takes its declared parameters, and (hybrid) fires its safety behaviours."""

import dataclasses

import numpy as np
import pytest

from proxops import profiles
from proxops.gnc import controllers
from proxops.gnc.controllers import ControllerContext
from proxops.gnc.controllers.glideslope import GlideslopeParams, glideslope_duration_s, glideslope_range
from proxops.gnc.controllers.hybrid import HybridParams
from proxops.gnc.controllers.lqr import LQRParams
from proxops.gnc.controllers.reactive_axis import ReactiveAxisParams
from proxops.gnc.records import NavState
from proxops.sim import METRICS, Outcome, RunConfig, simulate
from proxops.study.spec import builtin

BASELINES = {"glideslope": GlideslopeParams, "lqr": LQRParams, "hybrid": HybridParams, "reactive-axis": ReactiveAxisParams}


@pytest.mark.parametrize("approach", ["rbar", "vbar"])
@pytest.mark.parametrize("arch", sorted(BASELINES))
def test_docks_every_grid_initial_condition_with_the_exact_sensor(arch, approach):
    grid = builtin("paper" if approach == "rbar" else "paper-vbar").initial_conditions_cm() / 100.0
    res = simulate(RunConfig(profile="physical", arch=arch, sensor="exact", approach=approach), grid, seed=1)
    limit = profiles.get("physical").contact_speed_max_mps
    assert (res.outcome == Outcome.DOCKED).all(), grid[res.outcome != Outcome.DOCKED]
    assert (res.metrics["contact_speed_l2_mps"] <= limit).all()
    assert (res.metrics["miss_l2_m"] <= profiles.get("physical").capture_radius_m).all()


@pytest.mark.parametrize("arch", sorted(BASELINES))
def test_a_trial_gives_identical_bits_alone_and_in_a_batch(arch):
    # laser + Kalman: noisy estimates drive every per-trial branch; 300 s reaches the port from the near ranges
    cfg = RunConfig(profile="physical", arch=arch, sensor="laser", filter="kalman", approach="vbar", max_time_s=300.0)
    g = np.random.default_rng(11)
    r0 = np.vstack([[0.4, 2.54, -0.3], [-1.27, 3.5, 0.94], g.uniform([-1.3, 0.5, -1.0], [1.3, 12.7, 1.0], (22, 3))])
    ids = np.arange(500, 524)
    batch = simulate(cfg, r0, seed=3, trial_ids=ids)
    assert (batch.outcome == Outcome.DOCKED).any()
    for i in (0, 1):
        alone = simulate(cfg, r0[i:i + 1], seed=3, trial_ids=ids[i:i + 1])
        assert alone.outcome[0] == batch.outcome[i]
        for m in METRICS:
            np.testing.assert_array_equal(alone.metrics[m][0], batch.metrics[m][i], err_msg=m)


@pytest.mark.parametrize(("arch", "settings", "metric"), [
    ("glideslope", {"slope_per_s": 0.002}, "time_s"),
    ("lqr", {"min_speed_mps": 0.015}, "contact_speed_l2_mps"),
    ("hybrid", {"port_speed_mps": 0.02}, "contact_speed_l2_mps"),
    ("reactive-axis", {"path_scale": 0.3}, "time_s"),
])
def test_declared_parameters_change_the_behaviour(arch, settings, metric):
    r0 = np.array([[2.54, 1.27, 0.94], [7.62, -1.27, 0.0]])
    base = simulate(RunConfig(profile="physical", arch=arch), r0, seed=1)
    cfg = RunConfig(profile="physical", arch=arch, arch_params=controllers.freeze_params(settings))
    got = simulate(cfg, r0, seed=1)
    assert (base.outcome == Outcome.DOCKED).all() and (got.outcome == Outcome.DOCKED).all()
    assert (got.metrics[metric] != base.metrics[metric]).all()


def test_a_steeper_glideslope_is_faster_as_its_law_says():
    r0 = np.array([[7.62, 0.0, 0.0]])  # on the axis: no alignment transfer
    times = {}
    for slope in (0.001, 0.002):
        cfg = RunConfig(profile="physical", arch="glideslope", arch_params=(("slope_per_s", slope),))
        res = simulate(cfg, r0, seed=1)
        assert res.outcome[0] == Outcome.DOCKED
        times[slope] = res.metrics["time_s"][0]
        rho0 = 7.62 - profiles.PORT_RBAR_M[0]
        planned = glideslope_duration_s(rho0, slope, GlideslopeParams().final_rate_mps)
        assert abs(times[slope] - planned) < 0.02 * planned  # docks within 2 % of the planned T
        assert abs(glideslope_range(rho0, slope, 0.01, planned)) < 1e-12  # rho(T) = 0
    assert times[0.002] < times[0.001]


@pytest.mark.parametrize("arch", sorted(BASELINES))
def test_registered_with_their_parameter_models_and_mode_names(arch):
    assert arch in controllers.available()
    assert controllers.params_model(arch) is BASELINES[arch]
    ctrl = controllers.make(arch, ControllerContext("physical", 0.0011596575, 0.1, (0.127, 0.0, 0.0)))
    assert ctrl.name == arch and len(controllers.mode_names(ctrl)) >= 3
    assert all(dataclasses.is_dataclass(BASELINES[arch]) and f.default is not dataclasses.MISSING
               for f in dataclasses.fields(BASELINES[arch]))


@pytest.mark.parametrize(("arch", "settings"), [
    ("glideslope", {"n_pulses": 0}),
    ("glideslope", {"slope_per_s": -0.001}),
    ("lqr", {"min_speed_mps": 0.05}),
    ("hybrid", {"waypoints_m": [0.5, 2.0]}),
    ("reactive-axis", {"a": 1.5}),
    ("lqr", {"gain": 1.0}),
])
def test_impossible_parameters_are_refused_naming_them(arch, settings):
    with pytest.raises(ValueError, match=next(iter(settings))):
        controllers.resolve_params(arch, None, settings)


def _hybrid_command(r_lvlh_m, v_lvlh_mps, leg):
    ctrl = controllers.make("hybrid", ControllerContext("physical", 0.0011596575, 0.1, (0.127, 0.0, 0.0)))
    n = len(r_lvlh_m)
    nav = NavState(np.zeros(n), np.zeros(n, np.int64), np.asarray(r_lvlh_m, float), np.asarray(v_lvlh_mps, float),
                   np.ones(n, bool))
    cmd = ctrl.command(nav, {"leg": np.asarray(leg, np.int64)})
    return cmd, [ctrl.mode_names[m] for m in cmd.mode]


def test_hybrid_fires_its_safety_behaviours_where_their_conditions_hold():
    cmd, modes = _hybrid_command(
        [[0.0, 0.13, 0.0],   # beside the target, off the corridor: keep-out
         [1.0, 0.5, 0.0],    # past the first waypoint and off the corridor: path keeping
         [0.6, 0.0, 0.0],    # on the axis, near the port: the speed limit caps the plan
         [5.0, 0.0, 0.0]],   # on the axis far out: the plan alone
        np.zeros((4, 3)), [2, 1, 2, 0])
    assert modes == ["keep-out", "path keeping", "speed limit", "transfer"]
    v = cmd.v_des_lvlh_mps
    assert v[0, 1] > 0  # pushed away from the target
    assert v[1, 1] < 0  # back toward the axis
    assert np.linalg.norm(v[2]) == pytest.approx(HybridParams().speed_gain_per_s * (0.6 - 0.127))
    assert np.linalg.norm(v[3]) == pytest.approx(HybridParams().approach_speed_mps)
