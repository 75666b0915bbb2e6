"""Coast jumps: a waiting trial advanced in one compiled loop gives the bits of the per-step loop.

`proxops.sim.coast` runs the steps between a controller's calls (propagation, diagnostics,
capture, collision, the time limit) for each trial in one compiled loop; `simulate`
uses it unless `coast_jumps=False`. Everything here compares the two, bit for bit,
on every grid cell of both profiles and on coasts that end in each outcome. The last
tests check the fused loop's quiet coasts (`proxops._nb.quiet`) against stepped truth.
"""

import dataclasses
import itertools

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from proxops import sim
from proxops.gnc.records import Command
from proxops.paper_data import GRID_X_CM, GRID_Y_CM, GRID_Z_CM
from proxops.sim import Collision, Model, Outcome, RunConfig, can_coast, coast, init_state, simulate, step

pytest.importorskip("numba")

GRID_M = np.array(list(itertools.product(GRID_X_CM, GRID_Y_CM, GRID_Z_CM)), float) / 100.0


@pytest.fixture(autouse=True)
def _numba_always(monkeypatch):
    monkeypatch.setenv("PROXOPS_NUMBA", "1")  # coast jumps at every batch size


def _assert_same(a, b):
    np.testing.assert_array_equal(a.outcome, b.outcome)
    np.testing.assert_array_equal(a.collision, b.collision)
    np.testing.assert_array_equal(a.r_final_lvlh_m, b.r_final_lvlh_m)
    np.testing.assert_array_equal(a.v_final_lvlh_mps, b.v_final_lvlh_mps)
    assert a.metrics.keys() == b.metrics.keys()
    for m in a.metrics:
        np.testing.assert_array_equal(a.metrics[m], b.metrics[m], err_msg=m)


def _grid(approach):
    return GRID_M if approach == "rbar" else GRID_M[:, [1, 0, 2]]  # V-bar: the grid along +y


@pytest.mark.slow
@pytest.mark.parametrize("approach", ["rbar", "vbar"])
@pytest.mark.parametrize("profile,sensor,filt", [("paper", "exact", "none"), ("paper", "laser", "kalman"),
                                                 ("physical", "exact", "none"), ("physical", "laser", "kalman"),
                                                 ("physical", "laser", "none")])
def test_every_grid_cell_same_with_and_without_coast_jumps(profile, sensor, filt, approach, monkeypatch):
    cfg = RunConfig(profile=profile, arch="deliberative", sensor=sensor, filter=filt, approach=approach)
    assert can_coast(Model.build(cfg))
    r0 = np.repeat(_grid(approach), 3, axis=0)
    # fused=False on both sides: these configurations would otherwise run as fused whole trials and never coast
    ref = simulate(cfg, r0, seed=11, coast_jumps=False, fused=False)
    calls = []
    monkeypatch.setattr(sim.driver, "coast", lambda *a, **k: calls.append(1) or coast(*a, **k))
    fast = simulate(cfg, r0, seed=11, fused=False)
    assert len(calls) > 10  # the jumps did run
    _assert_same(ref, fast)
    assert (ref.outcome == Outcome.DOCKED).mean() > 0.5  # the comparison covers whole approaches


@pytest.mark.slow
@pytest.mark.parametrize("arch", ["glideslope", "lqr", "hybrid", "none"])
def test_other_controllers_same_with_and_without_coast_jumps(arch):
    for profile in ("paper", "physical"):
        cfg = RunConfig(profile=profile, arch=arch, sensor="laser", max_time_s=300.0)
        r0 = GRID_M[::4]
        _assert_same(simulate(cfg, r0, seed=2, coast_jumps=False), simulate(cfg, r0, seed=2))


def _snapshot(state):
    out = {}
    for f in dataclasses.fields(state):
        value = getattr(state, f.name)
        if isinstance(value, dict):
            out.update({f"{f.name}.{k}": a for k, a in value.items()})
        elif isinstance(value, np.ndarray):
            out[f.name] = value
    return out


class Holder:
    """A user's numpy controller: fires once toward `v_des` (one per trial, or one for all) at the first
    call, then coasts `hold` steps per call."""

    name = "holder"
    mode_names = ("hold",)

    def __init__(self, v_des, hold):
        self.v_des, self.hold = np.asarray(v_des, float), hold

    def init_memory(self, n):
        return {"calls": np.zeros(n, np.int64), "v_des": np.broadcast_to(self.v_des, (n, 3)).copy()}

    def command(self, nav, memory):
        n = nav.r_lvlh_m.shape[0]
        first = memory["calls"] == 0
        return Command(memory["v_des"], first, np.full(n, self.hold, np.int64), np.zeros(n, np.int8),
                       {**memory, "calls": memory["calls"] + 1})


def _coast_against_steps(cfg, r0, controller, n_calls=6, v0=None):
    """After each step, `coast` against `step` repeated until every trial is due again: the same states."""
    model = Model.build(cfg, controller=controller)
    s = init_state(model, r0, v0, seed=4)
    jumped = 0
    for _ in range(n_calls):
        s = step(model, s)
        jump = coast(model, s)
        for i in range(len(s)):  # each trial alone: `step` until its controller is due (or it finished)
            ref = s.take(np.array([i]))
            while ref.outcome[0] == 0 and ref.next_due[0] > ref.step[0]:
                ref = step(model, ref)
            a, b = _snapshot(ref), _snapshot(jump.take(np.array([i])))
            assert a.keys() == b.keys()
            for key in a:
                np.testing.assert_array_equal(a[key], b[key], err_msg=f"{key} of trial {i}")
        jumped += int((jump.step - s.step).max())
        s = jump
    assert jumped > 0  # the coasts were not empty
    return s


@pytest.mark.slow
def test_coasts_ending_in_every_outcome_physical():
    cfg = RunConfig(profile="physical", arch="none", max_time_s=30.0)
    r0 = np.array([[0.5, 0.0, 0.0], [0.55, 0.0, 0.0], [0.5, 0.05, 0.0], [3.0, 0.0, 0.0], [2.0, 0.3, 0.2]])
    # docks mid-coast (slow onto the port), hard contact (fast onto it), keep-out (beside it), timeout, and one drifting;
    # the controller asks for the velocity each trial has (no burn) but the last, which fires
    v0 = np.array([[-0.02, 0.0, 0.0], [-0.1, 0.0, 0.0], [-0.1, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    v_des = v0.copy()
    v_des[4] = [-0.01, 0.001, 0.0]
    s = _coast_against_steps(cfg, r0, Holder(v_des, 37), n_calls=12, v0=v0)
    assert list(s.outcome[:4]) == [Outcome.DOCKED, Outcome.COLLISION, Outcome.COLLISION, Outcome.TIMEOUT]
    assert list(s.collision[:3]) == [Collision.NONE, Collision.HARD_CONTACT, Collision.KEEPOUT]
    assert (s.step[:3] % 37 != 0).all()  # decided inside a coast, not at a controller call
    assert s.vmax_near_mps[0] > 0 and s.n_cone_violations[2] > 0


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:overflow encountered")
def test_coasts_paper_capture_only_at_calls_and_divergence():
    cfg = RunConfig(profile="paper", arch="none", max_time_s=60.0)
    r0 = np.array([[0.3, 0.0, 0.0], [0.3, 0.0, 0.0], [1.0, 0.0, 0.0]])
    v_des = np.array([[-0.0254, 0.0, 0.0], [-0.0254, 0.0, 0.0], [0.0, 0.0, 0.0]])
    s = _coast_against_steps(cfg, r0, Holder(v_des, 11), n_calls=8)
    assert s.outcome[0] == Outcome.DOCKED and s.step[0] % 11 == 0  # the paper tests capture when the controller is due
    # divergence inside a coast: a velocity that overflows the position within the coast
    model = Model.build(RunConfig(profile="physical", arch="none", max_time_s=100.0), controller=Holder([0.0, 0.0, 0.0], 500))
    s0 = init_state(model, np.array([[1.0, 0.0, 0.0]]), np.array([[1e307, 0.0, 0.0]]))
    s1 = step(model, s0)
    jump, ref = coast(model, s1), s1
    while ref.outcome[0] == 0 and ref.next_due[0] > ref.step[0]:
        ref = step(model, ref)
    assert jump.outcome[0] == ref.outcome[0] == Outcome.DIVERGED and jump.step[0] == ref.step[0] < 500
    np.testing.assert_array_equal(jump.r_lvlh_m, ref.r_lvlh_m)


@pytest.mark.slow
def test_physical_navigation_before_the_first_fix_and_through_dropouts():
    cfg = RunConfig(profile="physical", arch="deliberative", sensor="laser",
                    params=(("laser_dropout_prob", 0.3),))
    _coast_against_steps(cfg, GRID_M[::3], None, n_calls=20)
    # a controller that waits whatever navigation knows: some trials coast with no fix yet (the prior is dead-reckoned)
    cfg = RunConfig(profile="physical", arch="none", sensor="laser", params=(("laser_dropout_prob", 0.8),))
    s = _coast_against_steps(cfg, GRID_M[::3], Holder([-0.01, 0.0, 0.0], 23), n_calls=2)
    assert not s.nav["started"].all() and s.nav["started"].any()


def test_a_filter_with_per_step_prediction_is_not_jumped():
    model = Model.build(RunConfig(profile="physical", sensor="laser", filter="cw-kalman"))
    assert not can_coast(model)
    cfg = RunConfig(profile="physical", sensor="laser", filter="cw-kalman", max_time_s=100.0)
    _assert_same(simulate(cfg, GRID_M[:5], coast_jumps=False), simulate(cfg, GRID_M[:5]))


@pytest.mark.slow
@pytest.mark.parametrize("profile,arch,filt", [("physical", "deliberative", "kalman"), ("paper", "reactive", "none"),
                                               ("physical", "reactive", "kalman"), ("physical", "lqr", "none")])
def test_recording_some_trials_changes_no_result(profile, arch, filt):
    """Recorded trials step (or, built in, record from the fused loop); the rest jump: nothing changes."""
    cfg = RunConfig(profile=profile, arch=arch, sensor="laser", filter=filt, max_time_s=200.0,
                    params=(("laser_dropout_prob", 0.2),))
    r0 = GRID_M[::2]
    mask = np.zeros(len(r0), bool)
    mask[[1, 5]] = True
    ref = simulate(cfg, r0, seed=3, coast_jumps=False, fused=False)
    some = simulate(cfg, r0, seed=3, record=mask)
    _assert_same(ref, some)
    assert set(np.unique(some.trajectory["trial_id"]).tolist()) == {1, 5}
    assert (some.trajectory["dropout"] != "").any() and some.trajectory["fire"].any()
    alone = simulate(cfg, r0[[5]], seed=3, trial_ids=np.array([5]), record=True, coast_jumps=False, fused=False)
    for col, vals in alone.trajectory.items():
        np.testing.assert_array_equal(vals, some.trajectory[col][some.trajectory["trial_id"] == 5], err_msg=col)


@pytest.mark.slow
def test_coasts_with_navigations_velocity_check():
    """A sensor that asks for navigation's velocity check (the camera's, here given to a laser with dropouts, so
    that trials coast blind): the check's dead-reckoned fix and the blind trials' corrected position, bit for bit."""
    from proxops.gnc.navigation import Navigator, VelocityCheck

    cfg = RunConfig(profile="physical", arch="deliberative", sensor="laser", params=(("laser_dropout_prob", 0.4),))
    model = Model.build(cfg)
    nav = Navigator(model.navigator.estimator, model.profile.n_radps, model.dt_s, VelocityCheck())
    model = dataclasses.replace(model, navigator=nav)
    assert can_coast(model)
    s = init_state(model, GRID_M[::3], seed=6)
    blind_jumps = 0
    for _ in range(40):
        s = step(model, s)
        jump = coast(model, s)
        blind_jumps += int((s.nav["blind"] & (jump.step > s.step + 1)).sum())
        for i in range(len(s)):
            ref = s.take(np.array([i]))
            while ref.outcome[0] == 0 and ref.next_due[0] > ref.step[0]:
                ref = step(model, ref)
            a, b = _snapshot(ref), _snapshot(jump.take(np.array([i])))
            for key in a:
                np.testing.assert_array_equal(a[key], b[key], err_msg=f"{key} of trial {i}")
        s = jump
    assert blind_jumps > 0 and (s.nav["v_err_mps"] != 0).any()


def test_the_paper_profiles_frozen_velocity_takes_no_velocity_check():
    """Its blind trials coast on the frozen-velocity model, which never propagates the check: attaching it
    would cost every step and do nothing."""
    physical = Model.build(RunConfig(profile="physical", arch="reactive", sensor="camera-centroids")).navigator
    paper = Model.build(RunConfig(profile="paper", arch="reactive", sensor="camera-centroids")).navigator
    assert physical.check is not None and paper.check is None


def test_the_velocity_checks_variance_grows_per_second_not_per_step():
    from proxops.cw import stm
    from proxops.gnc.navigation import VelocityCheck

    check = VelocityCheck()
    grown = {}
    for dt_s in (0.1, 1.0):
        mem = {**check.init_memory(1), "v_mps": np.zeros((1, 3))}
        for _ in range(round(10.0 / dt_s)):  # ten seconds
            mem = check.propagate(mem, stm(0.0011, dt_s).T.copy(), dt_s)
        grown[dt_s] = mem["v_err_p"][0, 0] - check.p0_m2ps2
    assert grown[0.1] == pytest.approx(10.0 * check.q_m2ps3, rel=1e-9)
    assert grown[1.0] == pytest.approx(grown[0.1], rel=1e-9)


# ---- quiet coasts in the fused loop: the steps between the first and the last decide nothing


def _event_radius_m(model):
    prof = model.profile
    return max(sim.NEAR_PORT_M, prof.approach_cone_range_m, prof.capture_radius_m, prof.capture_l1_m or 0.0)


def _coast_truth(model, r, v, steps):
    """The truth over `steps` steps of a coast, each as `step` propagates it: (steps + 1, 3) positions."""
    out = [r]
    for _ in range(steps):
        r_next, v_next = model.propagator.step(r[None], v[None])
        r, v = r_next[0], (v if model.profile.frozen_velocity else v_next[0])
        out.append(r)
    return np.array(out)


@pytest.mark.slow
@pytest.mark.parametrize("profile", ["paper", "physical"])
@given(direction=st.tuples(*[st.floats(-1.0, 1.0)] * 3), range_m=st.floats(0.5, 20.0),
       velocity=st.tuples(*[st.floats(-0.2, 0.2)] * 3), steps=st.integers(2, 51))
@settings(max_examples=300, deadline=None)
def test_a_coast_cleared_as_quiet_decides_nothing_inside(profile, direction, range_m, velocity, steps):
    from proxops import _nb

    model = Model.build(RunConfig(profile=profile, arch="deliberative"))
    u = np.array(direction)
    assume(np.linalg.norm(u) > 0.1)
    r0 = model.port_lvlh_m + range_m * u / np.linalg.norm(u)
    v0 = np.array(velocity)
    bnd = model.coast_bounds
    n = _coast_truth(model, r0, v0, 1)[1]
    keepout = model.profile.keepout_radius_m or -1.0
    quiet = _nb.quiet(*r0, *v0, *n, model.port_lvlh_m, bnd, steps, _event_radius_m(model), keepout)
    if not quiet:
        return
    path = _coast_truth(model, r0, v0, steps)
    d = np.linalg.norm(path - model.port_lvlh_m, axis=1)
    assert (d > _event_radius_m(model)).all()  # no capture, speed near the port, cone or collision test can hold
    if keepout > 0:
        assert (np.linalg.norm(path, axis=1) > keepout).all()
    steps_d = np.diff(d * d)
    assert (steps_d < 0).all() or (steps_d > 0).all()  # the closest approach is the first or the last step's


@pytest.mark.slow
@pytest.mark.parametrize("profile", ["paper", "physical"])
def test_most_coasts_of_a_deliberative_approach_are_quiet(profile):
    """What the fused loop's quiet coasts save is real: most of a trial's coast steps far from the port clear."""
    from proxops import _nb

    cfg = RunConfig(profile=profile, arch="deliberative", sensor="exact")
    model = Model.build(cfg)
    tr = simulate(cfg, np.array([[12.7, 1.27, 0.94]]), record=True, fused=False).trajectory
    r = np.column_stack([tr["x_m"], tr["y_m"], tr["z_m"]])
    v = np.column_stack([tr["vx_mps"], tr["vy_mps"], tr["vz_mps"]])
    due = np.flatnonzero(np.isfinite(tr["meas_x_m"]))
    bnd = model.coast_bounds
    keepout = model.profile.keepout_radius_m or -1.0
    cleared = coasting = 0
    for a, b in zip(due[:-1], due[1:]):
        start = a + 1  # the coast's first waiting step; `b - start` steps to the next call
        if b - start < 2:
            continue
        coasting += b - start
        n = r[start + 1]
        if _nb.quiet(*r[start], *v[start], *n, model.port_lvlh_m, bnd, b - start, _event_radius_m(model), keepout):
            cleared += b - start
    assert coasting > 3000
    assert cleared > 0.6 * coasting
