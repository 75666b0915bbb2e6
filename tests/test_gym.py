"""The Gymnasium environments: API conformance, the engine's physics, batching, autoreset, bad input."""

import re

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import proxops.gym as pg
from proxops.gnc.records import Command
from proxops.sim import Model, RunConfig, init_state, step

R0 = (2.54, 1.27, 0.94)

# Gymnasium tells every user of v0 that v1 exists: expected here, where v0 itself is under test
pytestmark = pytest.mark.filterwarnings("ignore:.*proxops/Docking-v0 is out of date:DeprecationWarning")


def make_vec(n, **kw):
    return gymnasium.make_vec(pg.ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **kw)


def test_single_env_passes_the_gymnasium_checker():
    env = gymnasium.make(pg.ENV_ID, profile="physical", sensor="laser", filter="kalman")
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=3)
    assert obs.shape == (7,) and obs.dtype == np.float64 and info["outcome"] == "running"
    assert env.observation_space.contains(obs)


def test_make_vec_uses_the_native_vector_env():
    envs = make_vec(5)
    assert isinstance(envs.unwrapped, pg.DockingVectorEnv)
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (5, 7)
    assert envs.action_space.shape == (5, 3)


def test_zero_actions_are_free_drift_through_the_engine():
    # Coasting agents follow exactly what the engine's own `none` controller does.
    envs = make_vec(3, r0_lvlh_m=R0, max_time_s=30.0).unwrapped
    envs.reset(seed=5)
    model = Model.build(RunConfig(arch="none", max_time_s=30.0))
    ref = init_state(model, np.tile(R0, (3, 1)), seed=envs._core.engine_seed, trial_ids=np.arange(3))
    for _ in range(50):
        obs, reward, term, trunc, _ = envs.step(np.zeros((3, 3)))
        ref = step(model, ref)
    np.testing.assert_array_equal(envs._core.state.r_lvlh_m, ref.r_lvlh_m)
    np.testing.assert_array_equal(obs[:, :3], ref.nav["x_m"])
    np.testing.assert_allclose(obs[:, 6], 5.0)
    # progress reward is the drop of the true distance to the port
    assert reward.shape == (3,) and np.isfinite(reward).all()


class _Agent:
    """The documented action semantics, written out: command navigation's velocity plus the delta-v."""

    def __init__(self, dv):
        self.dv = dv

    def command(self, nav, memory):
        n = nav.r_lvlh_m.shape[0]
        fire = np.abs(self.dv).sum(axis=1) > 0
        return Command(nav.v_lvlh_mps + self.dv, fire, np.ones(n, np.int64), np.zeros(n, np.int8))


def _observation(state, dt):
    nav = state.nav
    r = np.where(nav["started"][:, None], nav["x_m"], nav["prior_m"])
    return np.hstack([r, nav["v_mps"], state.step[:, None] * dt])


def test_vector_env_equals_each_trial_through_the_engine():
    # Every environment of the batch gives the bits of its own trial run alone through step().
    vec = make_vec(4, profile="paper", sensor="laser", filter="kalman").unwrapped
    obs0, info = vec.reset(seed=11)
    g = np.random.default_rng(0)
    actions = g.uniform(-0.003, 0.003, (60, 4, 3))
    outs = [vec.step(a)[0] for a in actions]
    model = Model.build(RunConfig(profile="paper", sensor="laser", filter="kalman", arch="none"))
    seed = vec._core.engine_seed
    for i in range(4):
        one = init_state(model, obs0[i : i + 1, :3], seed=seed, trial_ids=info["trial_id"][i : i + 1])
        for k, a in enumerate(actions):
            one = step(model, one, _Agent(a[i : i + 1]))
            np.testing.assert_array_equal(_observation(one, model.dt_s)[0], outs[k][i])


@pytest.mark.slow
def test_autoreset_next_step_and_docking_with_a_builtin_controller():
    envs = make_vec(6, r0_lvlh_m=R0)
    obs, _ = envs.reset(seed=2)
    policy = pg.ControllerPolicy(envs, "deliberative")
    outcomes, rewards = [], np.zeros(6)
    pending = np.zeros(6, bool)
    for _ in range(3000):
        obs, r, term, trunc, info = envs.step(policy(obs))
        assert (r[pending] == 0).all() and np.allclose(obs[pending, :3], R0)  # reset step: first observation
        assert not (term[pending] | trunc[pending]).any()
        rewards += np.where(pending, 0.0, r)
        ended = term | trunc
        outcomes += list(info["outcome"][ended])
        assert (info["_outcome"] == (ended | pending)).all()  # final info, or the reset info on the reset step
        assert (info["outcome"][pending] == "running").all()
        policy.reset(ended)
        pending = ended
        if len(outcomes) >= 6:
            break
    assert outcomes[:6] == ["docked"] * 6
    assert (rewards > 9.0).all()  # the docking bonus (10) plus net progress, less fuel


def test_bad_input_is_a_clear_value_error():
    envs = make_vec(4).unwrapped
    envs.reset(seed=0)
    before = envs._core.state
    with pytest.raises(ValueError, match="shape"):
        envs.step(np.zeros((3, 3)))
    bad = np.zeros((4, 3))
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match=r"NaN.*\[2\]"):
        envs.step(bad)
    assert envs._core.state is before  # nothing was stepped: no environment corrupted
    obs, *_ = envs.step(np.zeros((4, 3)))
    assert np.isfinite(obs).all()
    with pytest.raises(ValueError, match="wobble"):
        gymnasium.make(pg.ENV_ID, wobble=3)
    with pytest.raises(ValueError, match="sensor='sonar'"):
        make_vec(2, sensor="sonar")
    env = gymnasium.make(pg.ENV_ID).unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(2))
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.array([0.0, np.inf, 0.0]))


def test_actions_are_clipped_to_the_thruster_limit():
    env = gymnasium.make(pg.ENV_ID, r0_lvlh_m=R0).unwrapped
    env.reset(seed=1)
    _, _, _, _, info = env.step(np.array([5.0, -5.0, 0.0]))
    limit = env._core.model.profile.thruster.max_dv_per_burn_mps
    assert info["fuel_l1_mps"] == pytest.approx(2 * limit, rel=1e-4)


def test_a_single_environment_vector_autoresets():
    # num_envs = 1: the reset step has no environment to advance
    envs = make_vec(1, r0_lvlh_m=(0.5, 0.0, 0.0), max_time_s=0.3)
    obs, _ = envs.reset(seed=0)
    seen = []
    for _ in range(8):
        obs, r, term, trunc, info = envs.step(np.zeros((1, 3)))
        seen.append(bool(trunc[0]))
    assert seen == [False, False, True, False, False, False, True, False]  # 3 steps, reset step, 3 steps, reset
    np.testing.assert_allclose(obs[0, :3], (0.5, 0.0, 0.0))


def test_controller_policy_starts_each_new_episode_afresh():
    # Every episode from 12.7 m begins with a homing burn, also after an autoreset.
    envs = make_vec(1, r0_lvlh_m=(12.7, 1.27, 0.94), max_time_s=3.0)
    obs, _ = envs.reset(seed=0)
    policy = pg.ControllerPolicy(envs, "deliberative")
    first_actions, new_episode = [], True
    for _ in range(3 * 32):
        act = policy(obs)
        if new_episode:
            first_actions.append(np.abs(act).sum())
        obs, r, term, trunc, info = envs.step(act)
        ended = term | trunc
        policy.reset(ended)
        new_episode = bool(info["_outcome"][0] and not ended[0])  # this step was a reset step
    assert len(first_actions) >= 3 and all(a > 0 for a in first_actions)


def test_zero_action_is_a_coast_in_the_paper_profile():
    env = gymnasium.make(pg.ENV_ID, profile="paper", r0_lvlh_m=R0).unwrapped
    env.reset(seed=0)
    for _ in range(20):
        *_, info = env.step(np.zeros(3))
    assert info["n_burns"] == 0 and info["fuel_l1_mps"] == 0.0


@pytest.mark.parametrize("options,words", [
    ({"r0_low_m": (-1.0, -1.0, -1.0), "r0_high_m": (1.0, 1.0, 1.0)}, "keep-out sphere"),  # the box holds the target
    ({"r0_low_m": (0.05, -0.01, -0.01), "r0_high_m": (12.7, 0.01, 0.01)}, "keep-out sphere"),  # a corner reaches in
    ({"r0_lvlh_m": (0.05, 0.0, 0.0)}, "keep-out sphere"),
    ({"r0_lvlh_m": (2e6, 0.0, 0.0)}, "beyond the 1e+06 m"),
    ({"r0_high_m": (12.7, 1.27, 5e6)}, "r0_high_m"),
    ({"dt_s": 11.0}, "dt_s must lie in [1e-06, 10] s"),
    ({"dt_s": 1e-9}, "dt_s must lie in"),
])
def test_vector_env_options_have_the_cli_limits_at_construction(options, words):
    with pytest.raises(ValueError, match=re.escape(words)):
        make_vec(8, **options)
    with pytest.raises(ValueError, match=re.escape(words)):
        gymnasium.make(pg.ENV_ID, **options)


def test_a_box_beside_the_keep_out_sphere_is_accepted_and_every_autoreset_starts_outside_it():
    envs = make_vec(64, r0_low_m=(0.2, -0.05, -0.05), r0_high_m=(0.3, 0.05, 0.05)).unwrapped
    envs.reset(seed=1)
    r = envs._core.state.r_lvlh_m
    assert (np.linalg.norm(r, axis=1) > 0.2).all()
