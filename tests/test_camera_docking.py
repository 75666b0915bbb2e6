"""Reactive camera trials dock although the camera is blind for the last ~17 cm (issue 12).

Why these hold: inside ~17 cm the marker pattern no longer fits the image (dropout TOO_CLOSE) and
navigation dead-reckons. Every burn the behaviours make from a dead-reckoned state carries the IMU's
errors of the burns before it (velocity random walk, bias, scale factor) into the flown path: the
reactive controller brakes from ~2 cm/s to ~0.1 cm/s there, and that braking alone adds about
1e-4 m/s of unseen velocity error on every axis, enough to carry a trial off the 1 cm capture
sphere. The `physical` reactive controller therefore flies the blind part as one CW transfer burn,
planned from the last corrected state, and coasts: the IMU's later errors then spoil only the
estimate, never the path. Navigation makes that state as good as the fixes allow, by taking the
velocity error its fixes showed (`VelocityCheck`) into the dead-reckoned velocity as the trial goes
blind.
"""

from __future__ import annotations

import numpy as np
import pytest

from proxops import profiles
from proxops.cw import stm
from proxops.gnc.controllers import ControllerContext, make
from proxops.gnc.controllers.reactive import BLIND_LEG, PAPER_PARAMS, PHYSICAL_PARAMS, ReactiveParams
from proxops.gnc.estimators import PassThrough
from proxops.gnc.navigation import Navigator, VelocityCheck
from proxops.gnc.records import NavState
from proxops.truth.sensors import Dropout, MeasurementBatch

PORT_M = np.asarray(profiles.PHYSICAL.port_lvlh_m)
N_RADPS = profiles.PHYSICAL.n_radps
DT_S = profiles.PHYSICAL.dt_s


def _reactive(params=PHYSICAL_PARAMS):
    return make("reactive", ControllerContext("physical", N_RADPS, DT_S, tuple(PORT_M), params))


def _nav(r, v, blind_fixes=None):
    n = len(r)
    return NavState(np.zeros(n), np.zeros(n, np.int64), np.asarray(r, float), np.asarray(v, float), np.ones(n, bool),
                    None, None if blind_fixes is None else np.asarray(blind_fixes, np.int64))


def _coast(r0, v0, t_s):
    """CW coast by the state transition matrix (the truth model of the `physical` profile)."""
    x = stm(N_RADPS, t_s) @ np.concatenate([r0, v0])
    return x[:3], x[3:]


def test_blind_leg_is_one_cw_transfer_to_the_port_at_the_blind_speed():
    ctl = _reactive()
    r = PORT_M + np.array([[0.16, 0.004, -0.003], [0.12, -0.002, 0.001]])
    v = np.array([[-0.02, 0.0001, 0.0], [-0.015, 0.0, 0.0002]])
    cmd = ctl.command(_nav(r, v, [1, 1]), {})
    assert cmd.fire.all() and (cmd.mode == BLIND_LEG).all()
    assert ctl.mode_names[BLIND_LEG] == "blind leg"
    speed = PHYSICAL_PARAMS.blind_speed_mps
    for i in range(2):
        t_s = (r[i, 0] - PORT_M[0]) / speed
        r_end, v_end = _coast(r[i], cmd.v_des_lvlh_mps[i], t_s)
        np.testing.assert_allclose(r_end, PORT_M, atol=1e-9)  # it arrives at the port ...
        # ... closing at about the blind speed (the CW coupling over ~100 s: a few per cent on the approach
        # axis, and the along-track velocity that cancels the Coriolis drift, +-0.15 mm/s, at either end)
        assert -v_end[0] == pytest.approx(speed, rel=0.05)
        assert np.hypot(v_end[1], v_end[2]) < 0.15 * speed
    # later blind steps coast: no burn from a dead-reckoned state, even past the port plane
    later = ctl.command(_nav(r - [0.01, 0, 0], v, [2, 30]), {})
    assert not later.fire.any() and (later.mode == BLIND_LEG).all()
    past = ctl.command(_nav(PORT_M - [[0.002, 0.0, 0.0]], [[-0.002, 0, 0]], [200]), {})
    assert not past.fire.any()


def test_blind_leg_only_near_the_port_and_only_blind():
    ctl = _reactive()
    r = PORT_M + np.array([[0.16, 0.004, -0.003], [1.5, 0.05, 0.02], [0.16, 0.004, -0.003]])
    v = np.array([[-0.02, 0.0, 0.0], [-0.02, 0.0, 0.0], [-0.02, 0.0, 0.0]])
    behaviours = ctl.command(_nav(r, v), {})  # no blind count: the behaviours everywhere
    assert (behaviours.mode != BLIND_LEG).all() and behaviours.fire.all()
    cmd = ctl.command(_nav(r, v, [1, 1, 0]), {})  # near and blind / blind far out / near, a fix this step
    assert cmd.mode[0] == BLIND_LEG
    for i in (1, 2):
        assert cmd.mode[i] == behaviours.mode[i] and cmd.fire[i]
        np.testing.assert_array_equal(cmd.v_des_lvlh_mps[i], behaviours.v_des_lvlh_mps[i])
    # a trial blind since far out starts its leg on the step its estimate enters the range
    enter = PORT_M + [[PHYSICAL_PARAMS.blind_range_m - 0.001, 0.0, 0.0]]
    assert ctl.command(_nav(enter, [[-0.02, 0, 0]], [500]), {}).fire[0]
    # the paper's reactive controller (and blind_speed_mps=None) keeps its behaviours blind too
    for params in (PAPER_PARAMS, ReactiveParams(blind_speed_mps=None)):
        ctl_p = _reactive(params)
        np.testing.assert_array_equal(ctl_p.command(_nav(r, v, [1, 1, 0]), {}).v_des_lvlh_mps,
                                      ctl_p.command(_nav(r, v), {}).v_des_lvlh_mps)


def test_reactive_params_reject_bad_blind_settings():
    with pytest.raises(ValueError, match="blind_speed_mps"):
        ReactiveParams(blind_speed_mps=0.0)
    with pytest.raises(ValueError, match="blind_range_m"):
        ReactiveParams(blind_range_m=-0.1)


def _batch(r, valid, sigma_m=1e-4):
    r = np.where(np.asarray(valid)[:, None], r, np.nan)
    n = len(r)
    reason = np.where(valid, 0, int(Dropout.TOO_CLOSE)).astype(np.int8)
    return MeasurementBatch(r, np.asarray(valid, bool), np.full((n, 3), sigma_m), reason)


def test_going_blind_takes_the_velocity_error_the_fixes_showed_into_the_velocity():
    # Truth coasts with v_true; navigation was told v_true + bias (an IMU error). Exact fixes every
    # step for 30 s: the velocity check learns the error; on the first dropout the navigator's velocity
    # becomes v_true (to the check's accuracy) and its held error is zeroed, and the dead-reckoned
    # position keeps following the truth through the blind spell.
    nav = Navigator(PassThrough(), N_RADPS, DT_S, VelocityCheck())
    r0, v_true = PORT_M + np.array([0.4, 0.003, -0.002]), np.array([-0.004, 0.0, 0.0])
    bias = np.array([6e-5, -8e-5, 5e-5])
    mem = nav.init_memory(r0[None], (v_true + bias)[None])
    r, v = r0.copy(), v_true.copy()
    for _ in range(300):
        mem = nav.propagate(nav.sense(mem, _batch(r[None], [True])))
        r, v = _coast(r, v, DT_S)
    # what the fixes showed: truth minus navigation, averaged over 30 s in which the CW coupling moved it
    np.testing.assert_allclose(mem["v_err_mps"][0], v - mem["v_mps"][0], atol=1e-5)
    assert np.abs(v - mem["v_mps"][0]).min() > 4e-5  # (an error worth correcting)
    assert mem["blind_fixes"][0] == 0
    mem = nav.sense(mem, _batch(r[None], [False]))
    assert mem["blind"][0] and mem["blind_fixes"][0] == 1
    np.testing.assert_allclose(mem["v_mps"][0], v, atol=1e-5)  # the IMU's bias is gone from the velocity
    np.testing.assert_array_equal(mem["v_err_mps"][0], 0.0)
    state = nav.state(mem, np.zeros(1), np.zeros(1, np.int64))
    assert state.blind_fixes[0] == 1
    for k in range(2, 301):  # 30 s blind
        mem = nav.propagate(mem)
        r, v = _coast(r, v, DT_S)
        mem = nav.sense(mem, _batch(r[None], [False]))
        assert mem["blind_fixes"][0] == k
    assert np.abs(mem["x_m"][0] - r).max() < 5e-4  # 30 s x 1e-5 m/s, against 30 s x 8e-5 = 2.4 mm uncorrected
    mem = nav.sense(nav.propagate(mem), _batch(r[None], [True]))  # a fix: the count restarts
    assert mem["blind_fixes"][0] == 0 and not mem["blind"][0]


def test_without_the_velocity_check_navigation_counts_nothing():
    # the exact sensor and the laser: no count, so the controllers (and the fused kernels) act as before
    nav = Navigator(PassThrough(), N_RADPS, DT_S, None)
    mem = nav.init_memory(PORT_M[None] + 0.5, np.zeros((1, 3)))
    mem = nav.sense(mem, _batch(PORT_M[None] + 0.5, [True]))
    mem = nav.sense(nav.propagate(mem), _batch(PORT_M[None] + 0.5, [False]))
    assert "blind_fixes" not in mem and nav.state(mem, np.zeros(1), np.zeros(1, np.int64)).blind_fixes is None


@pytest.mark.slow
def test_reactive_camera_trial_that_drifted_off_blind_now_docks():
    """A real camera trial (rendered, image formation on): reactive from (254, 0, 0) cm, seed 0, trial 1.

    Before the blind leg this trial went blind 17 cm out with its dead-reckoned velocity 0.1-0.27 mm/s
    off, kept braking and steering on that estimate, and drifted off the port into a timeout (0.54 m
    away at 1500 s). Now it docks: one burn after the camera goes blind, capture slower than the
    profile's 3 cm/s limit and within a few times the exact sensor's (~0.09 cm/s on the grid).
    """
    from egl_helpers import renderer_or_skip
    from proxops.sim import Outcome, RunConfig, simulate

    renderer_or_skip()
    r0 = np.array([[2.54, 0.0, 0.0]])
    res = simulate(RunConfig(profile="physical", arch="reactive", sensor="camera"), r0, seed=0, trial_ids=[1], record=True)
    exact = simulate(RunConfig(profile="physical", arch="reactive"), r0, seed=0, trial_ids=[1])
    assert res.outcome[0] == Outcome.DOCKED, res.metrics["miss_l2_m"][0]
    contact = res.metrics["contact_speed_l2_mps"][0]
    assert contact <= profiles.PHYSICAL.contact_speed_max_mps
    assert 0.5 * PHYSICAL_PARAMS.blind_speed_mps < contact < 1.5 * PHYSICAL_PARAMS.blind_speed_mps
    assert contact < 3.0 * exact.metrics["contact_speed_l2_mps"][0]
    traj = res.trajectory
    blind = np.flatnonzero(traj["dropout"] == "too close")
    assert blind.size > 100  # the last ~17 cm really are flown blind
    after = slice(blind[0], None)
    assert int(traj["fire"][after].sum()) == 1  # the leg's one burn, none from the dead-reckoned estimate
    assert set(traj["mode"][blind]) == {"blind leg"}
