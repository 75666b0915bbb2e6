"""`SB3VecEnv`: ``proxops/Docking-v1`` as a Stable-Baselines3 `VecEnv` over one batched engine state.

Needs the ``rl`` extra (``pip install "proxops[rl]"``: stable-baselines3 and torch).

    from stable_baselines3 import PPO
    from proxops.gym import SB3VecEnv

    env = SB3VecEnv(num_envs=64, sensor="laser", filter="kalman")
    PPO("MlpPolicy", env).learn(100_000)

SB3's semantics: `step_wait` returns (obs, rewards, dones, infos); an
environment whose episode ended is reset within the same step, its returned
observation is the new episode's first one and ``infos[i]["terminal_observation"]``
holds the last one; ``infos[i]["TimeLimit.truncated"]`` is True where the episode
was truncated (time limit or bounds) rather than terminated. ``infos[i]["episode"]``
gives the ended episode's return ``r``, length ``l`` (decisions) and time ``t`` (s),
as SB3's `Monitor` does, so ``ep_rew_mean`` is logged without a wrapper.
"""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from proxops.gym import task as T
from proxops.gym.docking import TaskBatch, row_info, rows_info, spaces_v1
from proxops.gym.episodes import check_num_envs


class SB3VecEnv(VecEnv):
    """`num_envs` episodes of ``proxops/Docking-v1`` advanced together, with SB3's `VecEnv` semantics.

    Parameters
    ----------
    num_envs : int
        Number of environments.
    seed : int or None
        Seed of the first reset (None: drawn from the OS); `seed()` sets the next reset's.
    **options
        The fields of `TaskOptions`.

    Attributes
    ----------
    num_envs : int
        Number of environments.
    observation_space, action_space : gymnasium.spaces.Box
        One environment's spaces (as SB3 expects): (12,) and (3,) float32 in [-1, 1].
    options : TaskOptions
        The task's options, as validated.
    core : TaskBatch
        The batched task (its engine `model`, `state` and `nav`).
    """

    def __init__(self, num_envs: int = 64, seed: int | None = None, **options):
        num_envs = check_num_envs(num_envs, T.ENV_ID_V1)
        self.options = T.TaskOptions.from_kwargs(options)
        self.core = TaskBatch(self.options, num_envs)
        self._render_mode = self.options.render_mode
        obs_space, act_space = spaces_v1()
        super().__init__(num_envs, obs_space, act_space)
        self._first_seed = seed
        self._actions = None
        self._lengths = np.zeros(self.num_envs, np.int64)
        self._traces: list[list[np.ndarray]] = [[] for _ in range(self.num_envs)]

    # ---- the VecEnv interface
    def reset(self) -> np.ndarray:
        """Start new episodes in every environment; returns observations (num_envs, 12).

        The seed set by `seed()` (or given to the constructor, for the first reset) re-seeds the
        start draws and the engine's noise; otherwise the streams continue.
        """
        seed = self._seeds[0] if self._seeds[0] is not None else self._first_seed
        if seed is not None or self.core.state is None:
            self.core.seed(int(np.random.SeedSequence(seed).generate_state(1, np.uint64)[0] >> np.uint64(2)))
        self._first_seed = None
        self.core.start()
        self._lengths[:] = 0
        self.reset_infos = rows_info(self.core.outcome_info(), self.num_envs)
        self._reset_seeds()
        self._reset_options()
        self._traces = [[r.copy()] for r in self.core.state.r_lvlh_m] if self._render_mode else self._traces
        return self.core.observe(self.core.nav)

    def step_async(self, actions: np.ndarray) -> None:
        """Remember the actions (num_envs, 3) for `step_wait` (ValueError for a wrong shape or NaN)."""
        self.core.check_stepping()
        self._actions = self.core.check_actions(actions, (self.num_envs, 3))

    def step_wait(self):
        """One decision of every environment: (obs, rewards, dones, infos), ended episodes reset in place."""
        core = self.core
        reward, term, trunc, info = core.advance(self._actions)
        self._lengths += 1
        done = term | trunc
        obs = core.observe(core.nav)
        infos = rows_info(info, self.num_envs)
        if self._render_mode:
            for i, r in enumerate(core.state.r_lvlh_m):
                self._traces[i].append(r.copy())
        if done.any():
            idx = np.flatnonzero(done)
            t_end = core.state.step[idx] * core.model.dt_s
            returns = core.returns[idx].copy()
            final = core.outcome_info()
            for j, i in enumerate(idx):
                infos[i].update(row_info(final, i))
                infos[i]["terminal_observation"] = obs[i].copy()
                infos[i]["TimeLimit.truncated"] = bool(trunc[i])
                infos[i]["episode"] = {"r": float(returns[j]), "l": int(self._lengths[i]), "t": float(t_end[j])}
            core.start(idx)
            self._lengths[idx] = 0
            obs[idx] = core.observe(core.nav)[idx]
            for i in idx:
                self._traces[i] = [core.state.r_lvlh_m[i].copy()]
        return obs, reward.astype(np.float32), done, infos

    def close(self) -> None:
        """Nothing to release (one process, no subprocesses)."""

    def get_attr(self, attr_name: str, indices=None) -> list:
        """The attribute of each indexed environment: ``render_mode``, ``options`` or any `TaskOptions` field."""
        n = len(self._get_indices(indices))
        if attr_name == "render_mode":
            return [self._render_mode] * n
        if attr_name == "options":
            return [self.options] * n
        if hasattr(self.options, attr_name):
            return [getattr(self.options, attr_name)] * n
        raise AttributeError(f"{T.ENV_ID_V1}: the environments have no attribute {attr_name!r}")

    def set_attr(self, attr_name: str, value, indices=None) -> None:
        """Refused: the environments share one batched model; make a new `SB3VecEnv` with other options."""
        raise AttributeError(f"{T.ENV_ID_V1}: SB3VecEnv's environments share one model; cannot set {attr_name!r} "
                             "(make a new SB3VecEnv with the option)")

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list:
        """``render`` per environment is the only method (its image); others raise AttributeError."""
        if method_name == "render":
            return [self._image(i) for i in self._get_indices(indices)]
        raise AttributeError(f"{T.ENV_ID_V1}: SB3VecEnv's environments have no method {method_name!r}")

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        """False for every environment: they are rows of one batch, not wrapped Gymnasium envs."""
        return [False] * len(self._get_indices(indices))

    def get_images(self) -> list:
        """One (H, W, 3) uint8 image per environment (``render_mode="rgb_array"``; Nones otherwise)."""
        return [self._image(i) for i in range(self.num_envs)]

    def _image(self, i: int):
        if self._render_mode != "rgb_array" or self.core.state is None:
            return None
        from proxops.gym.render import approach_image

        return approach_image(self.core.model, np.array(self._traces[i]), self.core.state.take(np.array([i])), self.core.limit)
