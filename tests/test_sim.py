"""The batched loop: batched equals single-trial, seeds are split-invariant, outcomes, truth isolation."""

import dataclasses

import numpy as np
import pytest

from proxops.gnc import controllers
from proxops.gnc.records import NavState
from proxops.sim import METRICS, Outcome, RunConfig, simulate
from proxops.truth.sensors import LaserSensor, MeasurementBatch

R0 = np.array([[2.54, 1.27, 0.94], [2.54, -1.27, 0.0], [7.62, 0.0, -0.94], [2.54, 0.0, 0.0]])
SHORT = dict(max_time_s=250.0)


def same(a, b):
    np.testing.assert_array_equal(a.outcome, b.outcome)
    for m in METRICS:
        np.testing.assert_array_equal(a.metrics[m], b.metrics[m], err_msg=m)
    np.testing.assert_array_equal(a.r_final_lvlh_m, b.r_final_lvlh_m)


CASES = [
    (p, a, s, f)
    for p in ("paper", "physical")
    for a in ("deliberative", "reactive", "none")
    for s, f in (("exact", "none"), ("laser", "none"), ("laser", "kalman"))
]


@pytest.mark.slow
@pytest.mark.parametrize("profile,arch,sensor,filt", CASES)
def test_batched_equals_single_trial(profile, arch, sensor, filt):
    cfg = RunConfig(profile=profile, arch=arch, sensor=sensor, filter=filt, **SHORT)
    ids = np.array([3, 10, 11, 42])
    batch = simulate(cfg, R0, seed=9, trial_ids=ids)
    for i in range(len(R0)):
        one = simulate(cfg, R0[i : i + 1], seed=9, trial_ids=ids[i : i + 1])
        assert one.outcome[0] == batch.outcome[i]
        for m in METRICS:
            np.testing.assert_array_equal(one.metrics[m][0], batch.metrics[m][i], err_msg=f"{m} {i}")


@pytest.mark.parametrize("profile", ["paper", "physical"])
def test_same_seed_any_split(profile):
    cfg = RunConfig(profile=profile, arch="reactive", sensor="laser", filter="kalman", **SHORT)
    r0 = np.repeat(R0, 3, axis=0)
    ids = np.arange(len(r0))
    whole = simulate(cfg, r0, seed=4, trial_ids=ids)
    order = np.random.default_rng(0).permutation(len(r0))
    parts = [simulate(cfg, r0[c], seed=4, trial_ids=ids[c]) for c in np.array_split(order, 4)]
    pos = np.concatenate([p.trial_id for p in parts])
    for m in METRICS:
        np.testing.assert_array_equal(np.concatenate([p.metrics[m] for p in parts])[np.argsort(pos)], whole.metrics[m])
    again = simulate(cfg, r0, seed=4, trial_ids=ids)
    same(whole, again)
    other = simulate(cfg, r0, seed=5, trial_ids=ids)
    assert not np.array_equal(other.metrics["fuel_l1_mps"], whole.metrics["fuel_l1_mps"])


def test_outcomes_timeout_diverged_and_frozen():
    r0 = np.array([[2.54, 0, 0], [np.nan, 0, 0], [2.54, 0, 0]])
    res = simulate(RunConfig(profile="physical", arch="none", max_time_s=20.0), r0)
    assert list(res.outcome) == [Outcome.TIMEOUT, Outcome.DIVERGED, Outcome.TIMEOUT]
    assert res.metrics["time_s"][0] == pytest.approx(20.0)
    assert res.metrics["n_burns"][0] == 0 and res.metrics["fuel_l1_mps"][0] == 0


def test_collision_when_contact_too_fast():
    # Straight at the port at 5 cm/s, beyond the 3 cm/s contact limit, with no control.
    res = simulate(RunConfig(profile="physical", arch="none", max_time_s=100.0), np.array([[0.5, 0, 0]]), np.array([[-0.05, 0, 0]]))
    assert res.outcome[0] == Outcome.COLLISION


def test_docking_metrics_paper_criteria():
    res = simulate(RunConfig(profile="physical", arch="deliberative"), R0[:1])
    assert res.outcome[0] == Outcome.DOCKED
    assert res.metrics["miss_l2_m"][0] <= 0.01 and res.metrics["contact_speed_l2_mps"][0] <= 0.03
    assert res.metrics["fuel_l1_mps"][0] >= res.metrics["fuel_l2_mps"][0] > 0
    assert res.metrics["n_burns"][0] > 0


class ConstantSensor:
    """Reports the same position whatever the truth."""

    name = "constant"

    def measure(self, r_lvlh_m, v_lvlh_mps, stream, step):
        n = r_lvlh_m.shape[0]
        return MeasurementBatch(np.tile([3.0, 0.2, 0.1], (n, 1)), np.ones(n, bool), np.zeros((n, 3)), np.zeros(n, np.int8))


@pytest.mark.slow
@pytest.mark.parametrize("arch", ["deliberative", "reactive"])
def test_controller_sees_only_estimates(arch, monkeypatch):
    # Spy on what the controller receives: a NavState built from the measurement alone.
    # With a sensor that ignores the truth, two very different true states must give the
    # controller identical inputs and so identical commands.
    seen = []
    real_make = controllers.make

    def spy_make(name, ctx):
        inner = real_make(name, ctx)

        class Spy:
            def init_memory(self, n):
                return inner.init_memory(n)

            def command(self, nav, memory):
                assert isinstance(nav, NavState)
                assert {f.name for f in dataclasses.fields(nav)} == {"t_s", "step", "r_lvlh_m", "v_lvlh_mps", "valid", "r_plan_lvlh_m",
                                                                    "blind_fixes"}
                assert nav.r_plan_lvlh_m is None  # physical profile: no planning fix from the truth
                assert nav.blind_fixes is None  # counted only with the camera's velocity check
                cmd = inner.command(nav, memory)
                seen.append((nav.step, nav.r_lvlh_m.copy(), nav.v_lvlh_mps.copy(), cmd.v_des_lvlh_mps.copy()))
                return cmd

        return Spy()

    monkeypatch.setattr(controllers, "make", spy_make)
    cfg = RunConfig(profile="physical", arch=arch, max_time_s=3.0)
    simulate(cfg, np.array([[2.54, 0.0, 0.0]]), sensor=ConstantSensor())
    first = list(seen)
    seen.clear()
    simulate(cfg, np.array([[9.0, -4.0, 2.0]]), sensor=ConstantSensor())
    assert len(first) == len(seen) > 0
    for a, b in zip(first, seen):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(first[0][1], [[3.0, 0.2, 0.1]])


def test_sensor_dropouts_counted_and_trial_finishes():
    cfg = RunConfig(profile="physical", arch="reactive", sensor="laser", filter="kalman")
    sensor = LaserSensor(dropout_prob=0.3)
    res = simulate(cfg, R0[:2], sensor=sensor)
    # the reactive controller senses every step: about 30 % of those measurements drop out
    rate = res.metrics["n_dropouts"] / res.metrics["n_steps"]
    n = res.metrics["n_steps"]
    assert (np.abs(rate - 0.3) < 4 * np.sqrt(0.3 * 0.7 / n)).all(), rate


def test_trajectory_record():
    res = simulate(RunConfig(profile="paper", arch="deliberative", max_time_s=5.0), R0[:2], record=True)
    tr = res.trajectory
    assert set(tr) >= {"trial_id", "t_s", "x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps", "est_x_m"}
    assert len(tr["t_s"]) == 2 * 51  # steps 0..49, and the final state at 5.0 s
    first = tr["trial_id"] == 0
    np.testing.assert_allclose(tr["x_m"][first][0], 2.54)
    np.testing.assert_array_equal(tr["x_m"][first][-1], res.r_final_lvlh_m[0, 0])
    assert tr["t_s"][first][-1] == pytest.approx(res.metrics["time_s"][0])


def test_bad_shapes_rejected():
    with pytest.raises(ValueError, match="shape"):
        simulate(RunConfig(), np.zeros(3))
    with pytest.raises(KeyError, match="unknown controller"):
        simulate(RunConfig(arch="nope"), np.zeros((1, 3)))


def test_user_controller_registry():
    # Writing a new controller needs one class and one registration.
    from proxops.gnc.records import Command

    @controllers.register("test-brake")
    def make(ctx):
        class Brake:
            name = "test-brake"

            def init_memory(self, n):
                return {}

            def command(self, nav, memory):
                n = nav.r_lvlh_m.shape[0]
                return Command(np.zeros((n, 3)), np.ones(n, bool), np.ones(n, np.int64), np.zeros(n, np.int8))

        return Brake()

    assert "test-brake" in controllers.available()
    res = simulate(RunConfig(arch="test-brake", max_time_s=10.0), np.array([[2.54, 0, 0]]), np.array([[0.01, 0, 0]]))
    # one stop of 1 cm/s, then small burns holding zero velocity against the CW accelerations;
    # the velocity is known through the IMU, so the stop leaves the IMU's error (~1e-4 m/s), not 1 cm/s
    assert 0.01 * (1 - 1e-3) <= res.metrics["fuel_l1_mps"][0] < 0.0105
    assert res.metrics["contact_speed_l2_mps"][0] < 5e-4
