"""proxops/Docking-v1: the learning task's API conformance, semantics, reward, safety signals (no Stable-Baselines3 needed)."""

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import proxops.gym as pg
from proxops.gym.safety import SimplexRTA, SpeedLimit
from proxops.sim import Model, init_state, step

R0 = (2.54, 1.27, 0.94)


@pytest.mark.slow
def test_v1_passes_the_gymnasium_checker_and_renders():
    env = gymnasium.make(pg.ENV_ID_V1, render_mode="rgb_array", sensor="laser", filter="kalman")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs.shape == (12,) and env.observation_space.contains(obs)
    first = env.render()
    assert first.ndim == 3 and first.shape[2] == 3 and first.dtype == np.uint8
    for _ in range(20):
        env.step(np.array([-1.0, 0.0, 0.0], np.float32))
    assert not np.array_equal(env.render(), first)  # the chaser moved in the picture


def _policy(obs):
    """A fixed policy of the observation: toward the port, slowing with the log-distance features."""
    return np.clip(-3.0 * obs[:, 3:6] - 0.5 * obs[:, 6:9], -1.0, 1.0)


def test_observations_are_what_a_controller_sees_in_the_engine():
    # The vector env's episodes, flown by a policy, are bit for bit the engine's trials with that policy as controller.
    opts = dict(sensor="laser", filter="kalman", r0_lvlh_m=R0, decision_dt_s=1.0)
    core = pg.TaskBatch(pg.TaskOptions.from_kwargs(opts), 3)
    core.seed(4)
    core.start()
    seen = []
    ctrl = pg.PolicyController(lambda o: seen.append(o) or _policy(o), opts)
    model = Model.build(core.opts.config())
    ref = init_state(model, np.tile(R0, (3, 1)), seed=core.engine_seed, trial_ids=core.state.trial_id)
    for k in range(40):
        obs = core.observe(core.nav)
        core.advance(_policy(obs))
        for _ in range(ctrl.hold_steps):
            ref = step(model, ref, ctrl)
        np.testing.assert_array_equal(seen[k], obs)  # the controller saw the env's observation
        np.testing.assert_array_equal(core.state.r_lvlh_m, ref.r_lvlh_m)
        np.testing.assert_array_equal(core.state.nav["x_m"], ref.nav["x_m"])
    assert np.abs(core.observe(core.nav)[:, 9] - 40.0 / 1500.0).max() < 1e-6  # 40 decisions of 1 s


def test_reward_parts_speed_limit_and_docking():
    env = gymnasium.make(pg.ENV_ID_V1, r0_lvlh_m=(6.0, 0.0, 0.0), dock_bonus=7.0).unwrapped
    env.reset(seed=1)
    n = env.core.model.profile.n_radps
    port = env.core.model.port_lvlh_m
    outcome, violated = None, []
    obs, _ = env.reset(seed=1)
    for _ in range(300):
        lateral = -obs[1:3] * 20.0 / 0.5  # null the lateral offset (obs: offset / 20 m) in about 20 s
        obs, r, term, trunc, info = env.step(np.r_[-0.6, lateral].astype(np.float32))  # 1.5 cm/s toward the port
        parts = info["reward_components"]
        assert set(parts) == set(pg.REWARD_COMPONENTS) and r == pytest.approx(sum(parts.values()))
        d = np.linalg.norm(env.core.state.r_lvlh_m[0] - port)
        assert info["speed_limit_mps"] == pytest.approx(0.01 + 2.0 * n * d)
        violated.append(info["speed_limit_violated"])
        assert (parts["speed_limit"] < 0) == info["speed_limit_violated"]
        if term or trunc:
            outcome = info["outcome"]
            break
    assert outcome == "docked" and parts["docking"] == 7.0 and term
    assert violated[-1] and not violated[0]  # 1.5 cm/s breaks the limit only near the port (1 cm/s + 2 n d)


def test_collision_terminates_with_its_penalty_and_leaving_the_region_truncates():
    env = gymnasium.make(pg.ENV_ID_V1, r0_lvlh_m=(0.2, 0.2, 0.0)).unwrapped
    env.reset(seed=0)
    for _ in range(100):
        *_, term, trunc, info = env.step(np.array([-1.0, -1.0, 0.0], np.float32))
        if term or trunc:
            break
    assert term and info["outcome"] == "collision" and info["reward_components"]["collision"] == -20.0
    env = gymnasium.make(pg.ENV_ID_V1, r0_lvlh_m=(12.0, 0.0, 0.0), max_distance_m=13.0).unwrapped
    env.reset(seed=0)
    decisions = 0
    while not (decisions and (term or trunc)) and decisions < 100:
        *_, term, trunc, info = env.step(np.array([1.0, 0.0, 0.0], np.float32))
        decisions += 1
    assert trunc and not term and info["truncated_by"] == "bounds" and info["outcome"] == "running"
    assert 15 < decisions < 25  # 1 m at 2.54 cm/s: about 40 s, 20 decisions of 2 s


def test_simplex_rta_takes_over_before_the_keep_out_sphere_and_the_speed_limit():
    # The same headlong dive at the target: without the safety layer it collides, with it not.
    for safety in ("none", "simplex"):
        env = gymnasium.make(pg.ENV_ID_V1, r0_lvlh_m=(0.2, 0.2, 0.0), safety=safety, max_time_s=60.0).unwrapped
        env.reset(seed=0)
        done = False
        while not done:
            *_, term, trunc, info = env.step(np.array([-1.0, -1.0, 0.0], np.float32))
            done = term or trunc
        assert (info["outcome"] == "collision") == (safety == "none")
    assert info["rta_overrides"] > 0 and info["max_speed_within_1m_mps"] <= 0.0105 + 2 * 0.0012 * 0.3


def test_simplex_monitor_geometry():
    rta = SimplexRTA(SpeedLimit(0.01, 2.0, 0.001), (0.127, 0.0, 0.0), 0.1143, 0.01, 2.0)
    r = np.array([[0.3, 0.0, 0.0], [0.3, 0.0, 0.0], [0.3, 0.5, 0.0], [0.13, 0.0, 0.0]])
    v = np.array([[-0.1, 0.0, 0.0], [-0.005, 0.0, 0.0], [-0.005, 0.0, 0.0], [-0.01, 0.0, 0.0]])
    out, fast, keep = rta.filter(r, v)
    assert fast.tolist() == [True, False, False, False]
    assert keep.tolist() == [False, False, False, False]  # 1: reaches the port's capture sphere first
    assert np.linalg.norm(out[0]) == pytest.approx(0.01 + 2 * 0.001 * 0.173)
    r2 = np.array([[0.2, 0.05, 0.0]])
    out2, _, keep2 = rta.filter(r2, np.array([[-0.05, -0.02, 0.0]]))  # aimed beside the port, into the sphere
    assert keep2[0] and out2[0] @ r2[0] >= -1e-15  # no velocity into the sphere left


def test_bad_options_and_actions_are_clear_errors():
    with pytest.raises(ValueError, match="wobble"):
        gymnasium.make(pg.ENV_ID_V1, wobble=1)
    with pytest.raises(ValueError, match="action='thrust'"):
        gymnasium.make(pg.ENV_ID_V1, action="thrust")
    with pytest.raises(ValueError, match="decision_dt_s"):
        gymnasium.make(pg.ENV_ID_V1, decision_dt_s=0.0)
    with pytest.raises(ValueError, match=r"^proxops/Docking-v1: option r0_lvlh_m .* keep-out"):  # the engine options' check
        gymnasium.make(pg.ENV_ID_V1, r0_lvlh_m=(0.05, 0.0, 0.0))
    with pytest.raises(ValueError, match=r"^proxops/Docking-v1: option sensor='sonar' is unknown"):
        gymnasium.make(pg.ENV_ID_V1, sensor="sonar")
    with pytest.raises(ValueError, match="dispersions"):
        gymnasium.make(pg.ENV_ID_V1, dispersions={"laser_error": (0.2, 0.1)})
    env = gymnasium.make(pg.ENV_ID_V1).unwrapped
    env.reset(seed=0)
    before = env.core.state
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.array([0.0, np.nan, 0.0], np.float32))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(2))
    assert env.core.state is before


def test_dispersions_and_params_pass_through():
    core = pg.TaskBatch(pg.TaskOptions.from_kwargs(dict(sensor="laser", params={"laser_abs_error_m": 0.0},
                                                        dispersions={"thruster_error": (0.01, 0.02)})), 8)
    core.seed(3)
    core.start()
    tp = core.state.params["thruster_error"]
    assert tp.shape == (8,) and (tp >= 0.01).all() and (tp <= 0.02).all() and np.unique(tp).size == 8
    assert core.model.profile.laser.abs_error_m == 0.0
