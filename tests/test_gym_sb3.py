"""proxops/Docking-v1 with Stable-Baselines3 (the `rl` extra): SB3's checker, SB3VecEnv's semantics, PPO runs on both."""

import runpy
import warnings
from pathlib import Path

import gymnasium
import gymnasium.utils.passive_env_checker
import numpy as np
import pytest

import proxops.gym as pg

EXAMPLES = Path(__file__).parents[1] / "examples" / "rl"

pytest.importorskip("stable_baselines3")


def test_single_env_passes_sb3s_checker():
    from stable_baselines3.common.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gymnasium.make(pg.ENV_ID_V1).unwrapped, warn=True)


def test_sb3_semantics_reset_within_the_step_with_the_terminal_observation():
    env = pg.SB3VecEnv(num_envs=4, seed=0, r0_lvlh_m=(2.54, 0.0, 0.0), max_time_s=20.0)
    obs = env.reset()
    total = np.zeros(4)
    for k in range(10):
        obs_new, rew, done, infos = env.step(np.zeros((4, 3), np.float32))
        total += rew
        if k < 9:
            assert not done.any() and "terminal_observation" not in infos[0]
        obs = obs_new
    assert done.all()  # 20 s, 2 s per decision
    for i in range(4):
        assert infos[i]["TimeLimit.truncated"] and infos[i]["truncated_by"] == "time" and infos[i]["outcome"] == "timeout"
        assert infos[i]["terminal_observation"][9] == pytest.approx(20.0 / 20.0)
        assert infos[i]["episode"]["l"] == 10 and infos[i]["episode"]["r"] == pytest.approx(total[i], rel=1e-5)
    assert (obs[:, 9] == 0.0).all()  # the returned observation starts the next episode
    assert (env.core.state.step == 0).all()


def test_sb3vecenv_bad_actions_step_nothing():
    env = pg.SB3VecEnv(num_envs=3, seed=0)
    env.reset()
    before = env.core.state
    bad = np.zeros((3, 3), np.float32)
    bad[1, 0] = np.nan
    with pytest.raises(ValueError, match=r"NaN.*\[1\]"):
        env.step(bad)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((2, 3)))
    assert env.core.state is before
    with pytest.raises(ValueError, match="num_envs"):
        pg.SB3VecEnv(num_envs=0)


def test_seeded_resets_repeat_the_episodes():
    a, b = pg.SB3VecEnv(num_envs=4, seed=9, sensor="laser"), pg.SB3VecEnv(num_envs=4, seed=9, sensor="laser")
    np.testing.assert_array_equal(a.reset(), b.reset())
    act = np.full((4, 3), 0.3, np.float32)
    np.testing.assert_array_equal(a.step(act)[0], b.step(act)[0])
    a.seed(5)
    assert not np.array_equal(a.reset(), b.reset())


def _env_warnings(n_steps):
    """The example check script's checks (check_env, render, PPO on both vector envs): failures and env warnings."""
    check = runpy.run_path(str(EXAMPLES / "check_sb3.py"))
    rows = check["run"](n_steps)
    assert len(rows) == 5
    failed = [(name, result) for name, result, _, _ in rows if result.startswith("FAILED")]
    warned = [(name, str(w.message)) for name, _, _, seen in rows for w in seen if check["is_env_warning"](w)]
    return failed, warned


@pytest.mark.slow
def test_ppo_learns_on_both_vector_envs_without_warnings_about_the_env():
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # tiny networks: more threads only wait on each other on a shared machine
    try:
        assert _env_warnings(16) == ([], [])
    finally:
        torch.set_num_threads(threads)


def test_env_warnings_are_told_from_others():
    check = runpy.run_path(str(EXAMPLES / "check_sb3.py"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gymnasium.utils.passive_env_checker.check_obs(np.zeros(2, np.float64), gymnasium.spaces.Box(-1, 1, (2,), np.float32),
                                                      "step")  # float64 for a float32 space: Gymnasium warns
        warnings.warn("not about the env", UserWarning, stacklevel=1)
    flags = [check["is_env_warning"](w) for w in caught]
    assert len(flags) >= 2 and all(flags[:-1]) and not flags[-1]  # Gymnasium's (one or more), then ours


@pytest.mark.slow
def test_the_shipped_policy_docks_as_a_study_controller():
    # The tutorial's trained policy, flown by the engine (not the env) through the plugin, from starts it never saw.
    from proxops.sim import RunConfig, simulate

    root = EXAMPLES
    cfg = RunConfig(arch="ppo-policy", plugin=str(root / "policy_controller.py"),
                    arch_params=(("policy_dir", str(root / "trained")),))
    g = np.random.default_rng(123)
    r0 = g.uniform((2.54, -1.27, -0.94), (12.7, 1.27, 0.94), (12, 3))
    res = simulate(cfg, r0, seed=5)
    assert (res.outcome == 1).sum() >= 11  # docked (all 500 of the tutorial's study did)
