"""Truth beyond CW (two-body, J2, an eccentric target, drag): the engine's propagator against an independent
DOP853 integration of both absolute orbits (`oracles.perturbed_relative`), the CW model's own error against the
published table, its parameters, the fused trials that run it with the step loop's bits, and the coasts that must
not run it as CW."""

import dataclasses
import math

import numpy as np
import pytest

import oracles
from proxops import _fused, cw, profiles
from proxops.models import orbits
from proxops.params import ParamError
from proxops.sim import Model, RunConfig, can_coast, init_state, simulate, step
from proxops.truth.dynamics import OrbitPropagator, TruthSettings
from route_helpers import fused_against_step_loop

A_M = profiles.PAPER_TARGET_SMA_M
N = cw.mean_motion(A_M)
ORBIT_S = 2 * math.pi / N
DRAG = dict(density_kg_per_m3=3e-11, chaser_ballistic_m2_per_kg=0.01, target_ballistic_m2_per_kg=0.002)
CASES = {  # name: (TruthSettings, the oracle's arguments)
    "two-body": (TruthSettings("two-body"), {}),
    "j2": (TruthSettings("j2"), dict(j2=orbits.J2_EARTH)),
    "eccentric": (TruthSettings("two-body", eccentricity=0.005), dict(e=0.005)),
    "drag": (TruthSettings("two-body", **DRAG), dict(density=3e-11, b_chaser=0.01, b_target=0.002)),
    "j2-eccentric-drag": (TruthSettings("j2", eccentricity=0.005, inclination_deg=97.0, **DRAG),
                          dict(j2=orbits.J2_EARTH, e=0.005, inc_deg=97.0, density=3e-11, b_chaser=0.01, b_target=0.002)),
    # the table's band edge at 300 km is not crossed (an adaptive reference stepping over it is not converged)
    "exponential": (TruthSettings("j2", atmosphere="exponential", chaser_ballistic_m2_per_kg=0.02),
                    dict(j2=orbits.J2_EARTH, atmosphere="exponential", density=1.0, b_chaser=0.02, b_target=0.005)),
}
STARTS_M = np.array([[1000.0, 0.0, 0.0], [100.0, -1000.0, 50.0]])
V0_MPS = np.array([[0.0, 0.0, 0.0], [0.01, 0.02, 0.1]])


def drift(prop, r0, v0, steps):
    r, v, mem = r0.copy(), v0.copy(), prop.init_memory(len(r0))
    for _ in range(steps):
        r, v, mem = prop.advance(r, v, mem)
    return r, v


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
def test_one_orbit_matches_dop853_of_both_orbits(case):
    truth, ref_args = CASES[case]
    dt = 2.0
    steps = int(round(ORBIT_S / dt))
    prop = OrbitPropagator.build(truth, N, dt)
    r, _ = drift(prop, STARTS_M, V0_MPS, steps)
    for i in range(len(STARTS_M)):
        ref = oracles.perturbed_relative(STARTS_M[i], V0_MPS[i], np.array([0.0, steps * dt]), A_M, **ref_args)[-1]
        assert np.linalg.norm(r[i] - ref) < 1e-3, (case, i, r[i], ref)
        assert np.linalg.norm(ref - STARTS_M[i]) > 10.0  # it moved


def test_the_model_matters():
    # each effect moves the inspector by far more than the tolerance above over one orbit from 1 km
    base = drift(OrbitPropagator.build(TruthSettings("two-body"), N, 10.0), STARTS_M[:1], V0_MPS[:1], 542)[0]
    for case in ("j2", "eccentric", "drag"):
        other = drift(OrbitPropagator.build(CASES[case][0], N, 10.0), STARTS_M[:1], V0_MPS[:1], 542)[0]
        assert np.linalg.norm(other - base) > 0.5, case


def test_velocity_is_the_rate_of_the_lvlh_offset():
    # the LVLH velocity is d(rho)/dt in the rotating frame (J2 turns the frame about x too)
    prop = OrbitPropagator.build(CASES["j2"][0], N, 0.5)
    r, v, mem = STARTS_M.copy(), V0_MPS.copy(), prop.init_memory(len(STARTS_M))
    for _ in range(1000):  # away from the node, where J2 tilts the orbit plane
        r, v, mem = prop.advance(r, v, mem)
    r1, v1, _ = prop.advance(r, v, mem)
    rate = (r1 - r) / 0.5
    np.testing.assert_allclose(rate, 0.5 * (v + v1), rtol=0, atol=2e-6)


# The CW model's position error starting at rest on R-bar (289 km orbit), as filed from independent integrations
# of both absolute orbits checked against Basilisk 2.12: start m -> errors m after 600 s two-body, one orbit
# two-body, 600 s J2, 600 s target e = 0.001, 600 s differential drag 3.6e-6 m/s^2
CW_ERROR_TABLE = {
    12.7: (23e-6, 1.8e-2, 2.3e-2, 3.3e-2, 0.62),
    100.0: (1.4e-3, 1.1, 0.18, 0.26, 0.62),
    1000.0: (0.14, 111.0, 1.65, 2.4, 0.64),
    10000.0: (14.0, 11e3, 6.0, 12.0, 14.0),
}
# Entries the stated conventions do not give (a target at perigee of the osculating orbit of the profile's
# semi-major axis): there, the values of this file's own DOP853 integration (`oracles.perturbed_relative`, run
# with those conventions). The filed J2 column is 11 % higher at up to 1 km: it matches (to 2 %) a target
# launched at the circular speed of the J2 field, sqrt(mu / a (1 + 3/2 J2 (R_E / a)^2)), instead.
MEASURED = {(12.7, 2): 2.0348e-2, (100.0, 2): 0.15901, (1000.0, 2): 1.4657, (10000.0, 2): 4.7471, (10000.0, 3): 12.601}
DRAG_3P6 = 3.6e-6  # the table's differential drag, m/s^2 (on the inspector alone, at t = 0)


def _drag_column_truth():
    # a constant density whose drag on the inspector (the target has none) is 3.6e-6 m/s^2 at t = 0
    truth = TruthSettings("two-body", density_kg_per_m3=1e-11, chaser_ballistic_m2_per_kg=1.0, target_ballistic_m2_per_kg=0.0)
    t0 = OrbitPropagator.build(truth, N, 1.0).initial_target()
    r, v = t0[:3], t0[3:]
    va = v - np.cross([0.0, 0.0, orbits.W_EARTH_RADPS], r)
    return TruthSettings("two-body", density_kg_per_m3=2 * DRAG_3P6 / np.dot(va, va), chaser_ballistic_m2_per_kg=1.0,
                         target_ballistic_m2_per_kg=0.0)


def test_cw_error_table():
    columns = ((TruthSettings("two-body"), 600.0), (TruthSettings("two-body"), ORBIT_S), (TruthSettings("j2"), 600.0),
               (TruthSettings("two-body", eccentricity=0.001), 600.0), (_drag_column_truth(), 600.0))
    starts = sorted(CW_ERROR_TABLE)
    r0 = np.array([[x, 0.0, 0.0] for x in starts])
    for j, (truth, t) in enumerate(columns):
        steps = int(round(t / 2.0))
        prop = OrbitPropagator.build(truth, N, t / steps)
        r, _ = drift(prop, r0, np.zeros_like(r0), steps)
        r_cw = (cw.stm(N, t) @ np.column_stack([r0, np.zeros_like(r0)]).T).T[:, :3]
        for i, x in enumerate(starts):
            err, want = np.linalg.norm(r[i] - r_cw[i]), MEASURED.get((x, j), CW_ERROR_TABLE[x][j])
            assert abs(err / want - 1) < 0.05, (x, j, err, want)


# ---- the engine: the per-step route and fused trials run it, the coasts refuse it, the CLI sets it
def test_coasts_refuse_truth_beyond_cw_and_fused_trials_take_only_a_declared_model():
    r0 = np.ones((2, 3))
    for model_name in ("two-body", "j2"):
        m = Model.build(RunConfig(arch="deliberative", params=(("truth_model", model_name),)))
        assert m.propagator.kind == model_name
        assert not can_coast(m)
        assert _fused.eligible(m, init_state(m, r0))
    cw_model = Model.build(RunConfig(arch="deliberative"))
    assert cw_model.propagator.kind == "cw" and can_coast(cw_model) == (cw_model.navigator._predict is None)

    class Other(OrbitPropagator):  # a propagator that changes the model declares no fused part of its own
        def advance(self, r_lvlh_m, v_lvlh_mps, memory):
            return super().advance(r_lvlh_m * 1.001, v_lvlh_mps, memory)

    m = Model.build(RunConfig(arch="deliberative", params=(("truth_model", "j2"),)))
    m = dataclasses.replace(m, propagator=Other(**vars(m.propagator)))
    assert _fused.part(m.propagator) is None and not _fused.eligible(m, init_state(m, r0))


@pytest.mark.parametrize("arch, sensor, filt, truth", [
    ("deliberative", "laser", "kalman", (("truth_model", "j2"), ("atmosphere_density_kg_per_m3", 3e-11))),
    ("lqr", "laser", "cw-kalman", (("truth_model", "j2"), ("atmosphere_density_kg_per_m3", 3e-11))),
    ("hybrid", "exact", "cw-kalman", (("truth_model", "two-body"), ("eccentricity", 0.005))),
    ("glideslope", "laser", "none", (("truth_model", "j2"), ("atmosphere_model", "exponential"), ("inclination_deg", 97.0))),
    ("reactive", "laser", "kalman", (("truth_model", "two-body"), ("atmosphere_density_kg_per_m3", 3e-11))),
])
def test_fused_trials_under_truth_beyond_cw_give_the_step_loops_bits(monkeypatch, arch, sensor, filt, truth):
    monkeypatch.setenv("PROXOPS_NUMBA", "1")
    cfg = RunConfig(arch=arch, sensor=sensor, filter=filt, max_time_s=150.0, params=truth)
    r0 = np.array([[12.7, 1.27, 0.94], [2.54, -1.27, 0.5], [7.62, 0.0, -0.9], [40.0, 3.0, 1.0]])
    drag = "atmosphere_model" in dict(truth) or "atmosphere_density_kg_per_m3" in dict(truth)
    dispersed = {"chaser_ballistic_m2_per_kg": np.array([0.0, 0.01, 0.02, 0.03])} if drag else None
    record = np.array([False, True, False, False])
    m = Model.build(cfg)
    assert _fused.eligible(m, init_state(m, r0))
    _, fused = fused_against_step_loop(cfg, r0, 4, dispersed, record)
    # the truth model acts: the same trials under CW truth end elsewhere
    under_cw = simulate(RunConfig(arch=arch, sensor=sensor, filter=filt, max_time_s=150.0), r0, seed=4)
    assert not np.array_equal(under_cw.r_final_lvlh_m, fused.r_final_lvlh_m)


def test_simulate_drifts_like_the_reference_and_finished_trials_hold():
    cfg = RunConfig(arch="none", max_time_s=300.0, dt_s=1.0, params=(("truth_model", "j2"), ("eccentricity", 0.005)))
    res = simulate(cfg, STARTS_M, V0_MPS)
    for i in range(len(STARTS_M)):
        ref = oracles.perturbed_relative(STARTS_M[i], V0_MPS[i], np.array([0.0, 300.0]), A_M, j2=orbits.J2_EARTH, e=0.005)[-1]
        assert np.linalg.norm(res.r_final_lvlh_m[i] - ref) < 1e-4
    # a trial that stops (time limit of a shorter run) keeps its state while the others advance
    m = Model.build(cfg)
    s = init_state(m, STARTS_M, V0_MPS)
    s.outcome[1] = 3
    s2 = step(m, s)
    np.testing.assert_array_equal(s2.r_lvlh_m[1], s.r_lvlh_m[1])
    np.testing.assert_array_equal(s2.truth["target_eci"][1], s.truth["target_eci"][1])
    assert not np.array_equal(s2.truth["target_eci"][0], s.truth["target_eci"][0])


def test_per_trial_ballistic_coefficients_act_as_run_wide_ones():
    base = (("truth_model", "two-body"), ("atmosphere_density_kg_per_m3", 3e-11))
    r0 = np.tile([[200.0, 0.0, 0.0]], (2, 1))
    cfg = RunConfig(arch="none", max_time_s=200.0, dt_s=1.0, params=base)
    per = simulate(cfg, r0, params={"chaser_ballistic_m2_per_kg": np.array([0.0, 0.05])})
    for i, b in enumerate((0.0, 0.05)):
        one = simulate(RunConfig(arch="none", max_time_s=200.0, dt_s=1.0, params=(*base, ("chaser_ballistic_m2_per_kg", b))),
                       r0[:1])
        np.testing.assert_array_equal(per.r_final_lvlh_m[i], one.r_final_lvlh_m[0])
    assert not np.array_equal(per.r_final_lvlh_m[0], per.r_final_lvlh_m[1])


def test_both_routes_of_the_loop_give_the_same_bits():
    from proxops.truth import dynamics

    prop = OrbitPropagator.build(CASES["exponential"][0], N, 0.1)
    m = prop.orbit()
    n = 5
    g = np.random.default_rng(3)
    target = np.tile(prop.initial_target(), (n, 1))
    r, v = g.normal(0, 300, (n, 3)), g.normal(0, 0.1, (n, 3))
    dens, bc, bt = np.full(n, prop.density_setting()), g.uniform(0, 0.05, n), g.uniform(0, 0.05, n)
    outs = []
    for impl in (dynamics._orbit_step.plain_impl, dynamics._orbit_step.numba_impl()):
        out = np.empty((n, 6)), np.empty((n, 3)), np.empty((n, 3))
        impl(target, r, v, m.j2, m.atmosphere, dens, bc, bt, m.h, m.n_sub, *out)
        outs.append(out)
    for a, b in zip(*outs):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("settings, field", [
    ({"eccentricity": 0.01}, "eccentricity"),  # the CW truth has no eccentric target
    ({"truth_model": "j2", "eccentricity": 0.2}, "eccentricity"),  # perigee inside the Earth
    ({"truth_model": "j2", "eccentricity": -0.1}, "eccentricity"),
    ({"truth_model": "kepler"}, "truth_model"),
    ({"truth_model": "j2", "atmosphere_model": "jacchia"}, "atmosphere_model"),
    ({"truth_model": "j2", "atmosphere_density_kg_per_m3": -1e-12}, "atmosphere_density_kg_per_m3"),
    ({"truth_model": "two-body", "chaser_ballistic_m2_per_kg": -0.01}, "chaser_ballistic_m2_per_kg"),
    ({"truth_model": "two-body", "inclination_deg": 200.0}, "inclination_deg"),
])
def test_impossible_truth_settings_name_the_field(settings, field):
    with pytest.raises(ParamError) as e:
        profiles.PHYSICAL.with_params(settings)
    assert e.value.name == field and field in str(e.value)


def test_cw_truth_refuses_dispersed_drag():
    m = Model.build(RunConfig())
    with pytest.raises(ParamError, match="truth_model is cw"):
        init_state(m, np.ones((2, 3)), params={"chaser_ballistic_m2_per_kg": np.array([0.01, 0.02])})


def test_paper_profile_has_only_cw_truth():
    with pytest.raises(ParamError, match="paper"):
        profiles.PAPER.with_params({"truth_model": "j2"})


@pytest.mark.slow
@pytest.mark.parametrize("model", ["two-body", "j2"])
def test_cli_free_drift_over_one_orbit_matches_the_reference(model):
    # from 100 m and 1 km, circular and e = 0.005, drag off and on: the final state `proxops run` reports
    import json

    from typer.testing import CliRunner

    from proxops.cli import app

    t = round(ORBIT_S)
    cases = (((100.0, 0.0, 0.0), 0.0, 0.0), ((0.0, 1000.0, 20.0), 0.005, 3e-11))
    if model == "j2":  # the other pairings of start, eccentricity and drag
        cases = (((-700.0, 700.0, 0.0), 0.0, 3e-11), ((60.0, -80.0, 0.0), 0.005, 0.0))
    for (x, y, z), e, density in cases:
        sets = [f"truth_model={model}", f"eccentricity={e}", f"atmosphere_density_kg_per_m3={density}"]
        res = CliRunner().invoke(app, ["run", "--arch", "none", "--sensor", "exact", "--ic", f"{x},{y},{z}", "--units", "m",
                                       "--max-time", str(t), "--dt", "1", "--json", "--per-trial",
                                       *[a for s in sets for a in ("--set", s)]])
        assert res.exit_code == 0, res.output
        row = json.loads(res.stdout)["trials"][0]
        ref = oracles.perturbed_relative(np.array([x, y, z]), np.zeros(3), np.array([0.0, float(t)]), A_M,
                                         j2=orbits.J2_EARTH if model == "j2" else 0.0, e=e, density=density,
                                         b_chaser=0.01, b_target=0.005)[-1]
        assert np.linalg.norm([row["xf_m"] - ref[0], row["yf_m"] - ref[1], row["zf_m"] - ref[2]]) < 0.01


def test_cli_refuses_impossible_truth_settings():
    from typer.testing import CliRunner

    from proxops.cli import app

    for sets, field in ((["eccentricity=0.001"], "eccentricity"), (["truth_model=j2", "eccentricity=0.3"], "eccentricity"),
                        (["truth_model=hill"], "truth_model"), (["truth_model=j2", "chaser_ballistic_m2_per_kg=-1"],
                                                                "chaser_ballistic_m2_per_kg")):
        res = CliRunner().invoke(app, ["run", "--arch", "none", "--max-time", "10", *[a for s in sets for a in ("--set", s)]])
        assert res.exit_code == 2 and field in res.output, res.output
    res = CliRunner().invoke(app, ["params"])
    assert res.exit_code == 0
    for name in ("truth_model", "eccentricity", "inclination_deg", "atmosphere_model", "atmosphere_density_kg_per_m3",
                 "chaser_ballistic_m2_per_kg", "target_ballistic_m2_per_kg"):
        assert name in res.output


def test_a_study_sets_and_disperses_truth_beyond_cw(tmp_path):
    from proxops.study.spec import SpecError, from_dict

    study = {"name": "drag", "seed": 1, "archs": ["deliberative"], "max_time_s": 100.0,
             "grid": {"approach_cm": [254.0], "lateral_cm": [0.0], "cross_cm": [0.0]},
             "sensors": [{"sensor": "exact", "trials": 2}],
             "model": {"truth_model": "j2", "atmosphere_model": "exponential"},
             "dispersions": {"chaser_ballistic_m2_per_kg": {"uniform": [0.005, 0.02]}}}
    spec = from_dict(study)
    assert spec.model["truth_model"] == "j2"
    with pytest.raises(SpecError, match="eccentricity"):
        from_dict({**study, "model": {"eccentricity": 0.01}})  # under the CW truth
    with pytest.raises(SpecError, match="chaser_ballistic_m2_per_kg"):
        from_dict({**study, "model": {}})  # drawn per trial under the CW truth
