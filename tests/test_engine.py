"""The engine's centre: a pure step over a typed state, and bit-identity whatever the batch.

A trial's results may depend only on its seed, id and initial state: never on
which trials share its batch, how a study chunks it, or which worker runs it.
"""

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from proxops.sim import METRICS, Model, Outcome, RunConfig, State, init_state, simulate, step
from proxops.study import executors, runner
from proxops.study.spec import from_dict

COMBOS = [
    (p, a, s, f)
    for p in ("paper", "physical")
    for a in ("deliberative", "reactive")
    for s, f in (("exact", "none"), ("laser", "none"), ("laser", "kalman"))
]


def _snapshot(state: State):
    out = {}
    for f in dataclasses.fields(state):
        v = getattr(state, f.name)
        if isinstance(v, dict):
            out.update({f"{f.name}.{k}": a.copy() for k, a in v.items()})
        elif isinstance(v, np.ndarray):
            out[f.name] = v.copy()
    return out


@pytest.mark.parametrize("profile,arch,sensor,filt", COMBOS[::2])
def test_step_is_pure(profile, arch, sensor, filt):
    model = Model.build(RunConfig(profile=profile, arch=arch, sensor=sensor, filter=filt))
    s = init_state(model, np.array([[2.54, 1.27, 0.94], [7.62, 0.0, -0.94], [12.7, -1.27, 0.0]]), seed=3)
    for _ in range(60):
        before = _snapshot(s)
        new = step(model, s)
        after = _snapshot(s)
        for k, a in before.items():
            np.testing.assert_array_equal(a, after[k], err_msg=k)
        assert (new.step == s.step + 1).all()
        s = new


def test_step_freezes_finished_trials_and_decides_outcomes():
    model = Model.build(RunConfig(profile="physical", arch="none", max_time_s=10.0))
    s = init_state(model, np.array([[2.54, 0.0, 0.0], [0.1270, 0.0, 0.0], [0.5, 0.0, 0.0]]),
                   np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [-0.05, 0.0, 0.0]]))
    assert list(s.outcome) == [Outcome.RUNNING, Outcome.DOCKED, Outcome.RUNNING]  # starts on the port
    frozen = s.r_lvlh_m[1].copy()
    for _ in range(120):
        s = step(model, s)
    np.testing.assert_array_equal(s.r_lvlh_m[1], frozen)
    # 0.373 m from the port at 5 cm/s: inside the 1 cm capture sphere after ~7.3 s, too fast to dock
    assert s.step[1] == 0 and s.step[0] == 100 and 72 <= s.step[2] <= 74
    assert list(s.outcome) == [Outcome.TIMEOUT, Outcome.DOCKED, Outcome.COLLISION]


def _alone_vs_batched(cfg, r0, ids, seed, chunk):
    whole = [simulate(cfg, r0[i : i + chunk], seed=seed, trial_ids=ids[i : i + chunk]) for i in range(0, len(ids), chunk)]
    alone = simulate(cfg, r0[:1], seed=seed, trial_ids=ids[:1])
    first = whole[0]
    assert alone.outcome[0] == first.outcome[0]
    for m in METRICS:
        np.testing.assert_array_equal(alone.metrics[m][0], first.metrics[m][0], err_msg=m)
    np.testing.assert_array_equal(alone.r_final_lvlh_m[0], first.r_final_lvlh_m[0])
    return whole


@pytest.mark.parametrize("combo", COMBOS, ids=["-".join(c) for c in COMBOS])
@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(
    n_others=st.integers(0, 199),
    chunk=st.integers(1, 200),
    trial=st.integers(0, 10**6),
    seed=st.integers(0, 2**32),
    data=st.data(),
)
def test_a_trial_gives_identical_bits_alone_in_any_batch_and_chunking(combo, n_others, chunk, trial, seed, data):
    # every profile x architecture x sensor configuration; 60 s covers the deliberative
    # controller's first re-plans and, near the port, captures
    profile, arch, sensor, filt = combo
    cfg = RunConfig(profile=profile, arch=arch, sensor=sensor, filter=filt, max_time_s=60.0)
    g = np.random.default_rng(data.draw(st.integers(0, 2**32), label="batch"))
    r0 = np.vstack([[data.draw(st.floats(0.3, 12.7)), data.draw(st.floats(-1.3, 1.3)), data.draw(st.floats(-1.0, 1.0))],
                    g.uniform([0.3, -1.3, -1.0], [12.7, 1.3, 1.0], (n_others, 3))])
    ids = np.r_[trial, trial + 1 + g.permutation(n_others)]
    _alone_vs_batched(cfg, r0, ids, seed, chunk)


def test_the_reported_deliberative_case_is_batch_invariant():
    # A physical deliberative laser trial, alone, in a batch of 37 and in chunks of 1, 3, 5 and 80 (full length).
    cfg = RunConfig(profile="physical", arch="deliberative", sensor="laser")
    g = np.random.default_rng(7)
    r0 = np.vstack([[12.7, 1.27, 0.94], g.uniform([2.54, -1.27, -0.94], [12.7, 1.27, 0.94], (36, 3))])
    ids = np.arange(100, 137)
    ref = simulate(cfg, r0[:1], seed=2015, trial_ids=ids[:1])
    for chunk in (37, 1, 3, 5, 80):
        got = simulate(cfg, r0[:chunk], seed=2015, trial_ids=ids[:chunk])
        for m in METRICS:
            np.testing.assert_array_equal(got.metrics[m][0], ref.metrics[m][0], err_msg=f"{chunk} {m}")


SMALL_PAPER = {
    "name": "paper-sample", "archs": ["deliberative", "reactive"], "profiles": ["paper", "physical"],
    "grid": {"approach_cm": [254.0], "lateral_cm": [127.0, -127.0], "cross_cm": [94.0]},
    "sensors": [{"sensor": "exact", "trials": 2}, {"sensor": "laser", "trials": 2}, {"sensor": "laser", "filter": "kalman", "trials": 2}],
    "max_time_s": 250.0, "chunk_trials": 7, "trajectories_per_cell": 0,
}


@pytest.mark.slow
def test_workers_one_and_two_give_identical_rows_and_rerun_reproduces_them(tmp_path):
    spec = from_dict(SMALL_PAPER)
    runner.run_study(spec, tmp_path / "one", executors.ProcessExecutor(1))
    pool = executors.ProcessExecutor(2)
    try:
        runner.run_study(spec.model_copy(update={"chunk_trials": 5}), tmp_path / "two", pool)
    finally:
        pool.close()
    from proxops.study import store

    a = store.read_trials(tmp_path / "one").sort_by("trial_id").to_pylist()
    b = store.read_trials(tmp_path / "two").sort_by("trial_id").to_pylist()
    assert a == b and len(a) == spec.n_trials
    for trial in range(0, spec.n_trials, 7):  # `proxops rerun` on a sample: each alone equals its stored row
        stored, fresh = runner.rerun_trial(tmp_path / "one", trial)
        assert stored == fresh, trial


class _ChunksHolding:
    """An executor running only the chunks that hold any of `trials`, on `inner`: the others stay missing."""

    def __init__(self, trials, inner):
        self.trials, self.inner = set(trials), inner

    def map_unordered(self, fn, tasks):
        return self.inner.map_unordered(fn, [t for t in tasks if self.trials & set(t.trial_ids.tolist())])


@pytest.mark.slow
@pytest.mark.slow
def test_rerun_exits_0_on_sampled_trials_of_the_paper_study_in_both_profiles(tmp_path):
    # The README's main job (32,400 trials, chunks of 900 mixing initial conditions): the chunks that hold trials of
    # every cell kind, planned and run as the whole study runs them (two workers), then `proxops rerun` on those
    # trials: each alone equals its stored row. The whole study is timed by benchmarks/bench_study.py.
    from typer.testing import CliRunner

    from proxops.cli import app
    from proxops.study import store
    from proxops.study.spec import builtin

    sampled = (0, 2_777, 5_555, 8_333, 13_456, 16_199, 16_200, 19_001, 23_999, 27_123, 32_399)
    spec = builtin("paper").with_profiles(["paper", "physical"])
    assert spec.n_trials == 32_400
    out = tmp_path / "paper"
    pool = executors.ProcessExecutor(2)
    try:
        runner.run_study(spec, out, _ChunksHolding(sampled, pool))
    finally:
        pool.close()
    stored = {r["trial_id"] for r in store.read_trials(out).select(["trial_id"]).to_pylist()}
    assert set(sampled) <= stored and len(stored) < spec.n_trials / 2
    cli = CliRunner()
    for trial in sampled:
        res = cli.invoke(app, ["rerun", str(out), "--trial", str(trial)])
        assert res.exit_code == 0, (trial, res.output)
        assert "identical" in res.output


@pytest.mark.slow
def test_rerun_exits_0_on_sampled_trials_of_the_quick_study_in_both_profiles(tmp_path):
    from typer.testing import CliRunner

    from proxops.cli import app

    cli = CliRunner()
    out = tmp_path / "quick"
    res = cli.invoke(app, ["study", "quick", "--profile", "paper,physical", "--out", str(out), "--workers", "1", "--no-report"])
    assert res.exit_code == 0, res.output
    for trial in range(0, 80, 6):  # 40 trials per profile, chunks of 7 mixing cells
        res = cli.invoke(app, ["rerun", str(out), "--trial", str(trial)])
        assert res.exit_code == 0, (trial, res.output)
        assert "identical" in res.output
